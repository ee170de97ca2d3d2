# Best trial of the Optuna study 'sac' (piezohyd tune --algo sac): trial 0,
# settled RMSE 0.26166 on the training-time evaluation episodes after 150000 steps.
# Base config configs/sac.yml with the trial's values (and the study's --env-kwarg / --n-envs);
# n_timesteps is the base's (the full run).
# Train it: piezohyd train --algo sac --config results/tuning/sac_best.yml --seed 0
PiezoHydraulic-v0:
  n_timesteps: 250000.0
  policy: MlpPolicy
  env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage
  n_envs: 8
  normalize: dict(norm_obs=True, norm_reward=True, gamma=0.98)
  env_kwargs: {}
  buffer_size: 200000
  learning_starts: 1000
  batch_size: 128
  train_freq: 1
  gradient_steps: 2
  gamma: 0.95
  tau: 0.01
  learning_rate: 0.0008092376397722168
  ent_coef: auto_0.001
  target_entropy: -3.0
  policy_kwargs: dict(net_arch=[64, 64])
  use_sde: true
