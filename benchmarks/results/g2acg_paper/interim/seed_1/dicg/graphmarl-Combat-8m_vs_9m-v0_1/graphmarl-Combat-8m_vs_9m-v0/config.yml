!!python/object/apply:collections.OrderedDict
- - - n_timesteps
    - 2050000.0
  - - policy
    - GraphPolicy
  - - policy_kwargs
    - dict(coordination_kwargs=dict(hidden_dim=128, n_layers=2, residual=True, train_aggregator=True))
  - - profile
    - pymarl2
