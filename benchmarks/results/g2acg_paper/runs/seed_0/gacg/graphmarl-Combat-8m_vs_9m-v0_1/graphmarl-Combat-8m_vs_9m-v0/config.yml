!!python/object/apply:collections.OrderedDict
- - - n_timesteps
    - 2050000.0
  - - policy
    - GraphPolicy
  - - policy_kwargs
    - dict(coordination_kwargs=dict(mode='official', n_groups=2, window=10, embed_dim=10,
      edge_threshold=0.5, group_loss_weight=0.01, message_coef=0.3, n_layers=2))
  - - profile
    - pymarl2
