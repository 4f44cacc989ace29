# G2ANet (actor-critic form) hyperparameters, RL Zoo format (see qmix.yml for the keys).
#
# Origin: the G2ANet paper states no training settings for its actor-critic, which builds on MAAC, so the
# trainer is MAAC's training-script profile (as zoo/maac.yml: Adam 1e-3, tau 0.001, gamma 0.99, batch 1024,
# 4 updates per 100 team steps over 12 teams, temperature 0.01 on centred, std-scaled rewards, critic weight decay
# 1e-3). The critic is 128 wide like MAAC's, with G2ANet's single soft-attention head and a hard
# attention of a bi-LSTM of 64 per direction and Gumbel temperature 1. Not tuned on our simulators.

default: &reference
  n_timesteps: !!float 1.25e6
  n_envs: 12
  policy: G2ANetPolicy
  learning_rate: !!float 1e-3
  buffer_size: 200000
  learning_starts: 1000
  batch_size: 1024
  tau: 0.001
  gamma: 0.99
  train_freq: 8
  gradient_steps: 4
  ent_coef: 0.01
  reward_scaling: true
  reward_centering: true
  policy_kwargs: "dict(critic_kwargs=dict(hidden_dim=128, n_heads=1, gate_hidden_dim=64, tau=1.0), critic_weight_decay=1e-3)"

# MPE-style tasks of the MAHGAC paper (success rate in `is_success`).
graphmarl/CooperativeNavigation-v0: *reference
graphmarl/LinearFormation-v0: *reference
graphmarl/PolygonFormation-v0: *reference
graphmarl/ConfrontingPursuit-v0: *reference

# Combat maps: the profile unchanged (G2ANet's actor-critic was not run on SMAC in its paper).
graphmarl/Combat-2s3z-v0: *reference
graphmarl/Combat-3s5z-v0: *reference
graphmarl/Combat-8m-v0: *reference
graphmarl/Combat-8m_vs_9m-v0: *reference
graphmarl/Combat-3m-v0: *reference
graphmarl/Combat-5m_vs_6m-v0: *reference
graphmarl/Combat-3s_vs_5z-v0: *reference
