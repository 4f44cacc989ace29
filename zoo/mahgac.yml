# MAHGAC hyperparameters, RL Zoo format (see qmix.yml for the keys).
#
# Origin: the MAHGAC paper gives no hyperparameters; these are the constructor defaults of
# sb3_graphmarl.mahgac.MAHGAC, which follow MAAC's published training script: Adam 1e-3 (actor and
# critic), tau 0.001, gamma 0.99, batch 1024, 4 gradient steps per 100 team steps over 12 parallel
# teams (train_freq 8 with n_envs 12), temperature 0.01 on centred, std-scaled rewards, 50000 episodes of 25
# steps (1.25M team steps). Ours: a replay of 200k team transitions instead of MAAC's 1M (the entity
# graph makes each transition large), and HGAT critic width 128 with 4 heads. Not tuned.

default: &reference
  n_timesteps: !!float 1.25e6
  n_envs: 12
  policy: HGATPolicy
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
  policy_kwargs: "dict(net_arch=[128], critic_kwargs=dict(hidden_dim=128, n_heads=4), critic_weight_decay=1e-3)"

# MPE-style tasks of the MAHGAC paper (success rate in `is_success`).
graphmarl/CooperativeNavigation-v0: *reference
graphmarl/LinearFormation-v0: *reference
graphmarl/PolygonFormation-v0: *reference
graphmarl/ConfrontingPursuit-v0: *reference

# Combat maps: the profile unchanged (MAHGAC was not run on SMAC in its paper).
graphmarl/Combat-2s3z-v0: *reference
graphmarl/Combat-3s5z-v0: *reference
graphmarl/Combat-8m-v0: *reference
graphmarl/Combat-8m_vs_9m-v0: *reference
graphmarl/Combat-3m-v0: *reference
graphmarl/Combat-5m_vs_6m-v0: *reference
graphmarl/Combat-3s_vs_5z-v0: *reference
