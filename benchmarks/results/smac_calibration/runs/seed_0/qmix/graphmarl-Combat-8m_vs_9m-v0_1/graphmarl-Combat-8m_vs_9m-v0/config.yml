!!python/object/apply:collections.OrderedDict
- - - n_timesteps
    - 2050000.0
  - - policy
    - GraphPolicy
  - - profile
    - pymarl2
