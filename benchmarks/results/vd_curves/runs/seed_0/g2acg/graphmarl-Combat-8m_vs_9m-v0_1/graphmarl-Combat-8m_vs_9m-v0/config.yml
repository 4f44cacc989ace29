!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 32
  - - buffer_size
    - 5000
  - - double_q
    - true
  - - exploration_anneal_steps
    - 50000
  - - exploration_final_eps
    - 0.05
  - - exploration_initial_eps
    - 1.0
  - - gamma
    - 0.99
  - - learning_rate
    - 0.0005
  - - learning_starts
    - 0
  - - max_grad_norm
    - 10.0
  - - n_envs
    - 8
  - - n_timesteps
    - 2050000.0
  - - policy
    - GraphPolicy
  - - policy_kwargs
    - dict(hidden_dim=64, mixer='qmix', mixer_kwargs=dict(mixing_embed_dim=32, hypernet_layers=2,
      hypernet_embed=64), optimizer_class=th.optim.RMSprop, optimizer_kwargs=dict(alpha=0.99,
      eps=1e-5), coordination_kwargs=dict(mode='official', n_groups=2, window=10,
      embed_dim=10, edge_threshold=0.5, group_loss_weight=0.01, message_coef=0.3,
      heads=1, n_layers=2))
  - - target_update_interval
    - 200
  - - tau
    - 1.0
  - - td_lambda
    - null
