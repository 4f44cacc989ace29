# MAAC hyperparameters, RL Zoo format (see qmix.yml for the keys).
#
# Origin: MAAC's training script (main.py), not its class defaults: Adam 1e-3, tau 0.001, gamma 0.99,
# batch 1024, 4 updates per 100 team steps over 12 teams (train_freq 8), temperature 0.01 (reward
# scale 100) on rewards centred and scaled by their std (as its replay normalises them; where our episodes
# end on success the end keeps its value, see JointReplayBuffer), attention critic 128 wide with 4 heads,
# critic weight decay 1e-3.
# Ours: a replay of 200k team transitions instead of 1M. Not tuned on our simulators.

default: &reference
  n_timesteps: !!float 1.25e6
  n_envs: 12
  policy: AttentionPolicy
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
  policy_kwargs: "dict(critic_kwargs=dict(hidden_dim=128, n_heads=4), critic_weight_decay=1e-3)"

# MPE-style tasks of the MAHGAC paper (success rate in `is_success`).
graphmarl/CooperativeNavigation-v0: *reference
graphmarl/LinearFormation-v0: *reference
graphmarl/PolygonFormation-v0: *reference
graphmarl/ConfrontingPursuit-v0: *reference

# Combat maps: the profile unchanged (MAAC was not run on SMAC in its paper).
graphmarl/Combat-2s3z-v0: *reference
graphmarl/Combat-3s5z-v0: *reference
graphmarl/Combat-8m-v0: *reference
graphmarl/Combat-8m_vs_9m-v0: *reference
graphmarl/Combat-3m-v0: *reference
graphmarl/Combat-5m_vs_6m-v0: *reference
graphmarl/Combat-3s_vs_5z-v0: *reference
