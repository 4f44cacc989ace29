# MAHGAC at a CPU budget on the MPE-style tasks (the `mpe_tasks` and `mpe_scale` benchmark suites), RL Zoo
# format (see qmix.yml for the keys); read with `train --conf-file zoo/mahgac_mpe_cpu.yml`.
#
# Origin: the `cpu` profile of the MAHGAC/MAAC benchmark tables in benchmarks/results/mahgac/ (MAHGAC and
# MAAC share it): 12 parallel teams, one update of batch 256 per vector step (12 team steps), Adam 1e-3,
# tau 0.005, gamma 0.95, temperature 0.01 on std-scaled rewards (not centred, as recorded), a replay of 200k team transitions, the
# policy's default widths; the heads read no one-hot agent ids, as in the recorded runs (`-params
# "policy_kwargs:'dict(agent_id=True)'"` adds them). Twice MAAC's updates per team step, each a quarter of its
# batch (mahgac.yml keeps MAAC's script). The tables' `cpu_x4` variant, four updates per vector step:
# `-params gradient_steps:4`. Not tuned.

graphmarl/CooperativeNavigation-v0: &cpu
  n_timesteps: !!float 1e6
  n_envs: 12
  policy: HGATPolicy
  learning_rate: !!float 1e-3
  buffer_size: 200000
  learning_starts: 1024
  batch_size: 256
  tau: 0.005
  gamma: 0.95
  train_freq: 1
  gradient_steps: 1
  ent_coef: 0.01
  reward_scaling: true
  reward_centering: false
  policy_kwargs: "dict(agent_id=False)"
graphmarl/LinearFormation-v0: *cpu
graphmarl/PolygonFormation-v0: *cpu
graphmarl/ConfrontingPursuit-v0: *cpu
