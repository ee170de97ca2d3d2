# Best trial of the Optuna study 'sac_seat' (piezohyd tune --algo sac): trial 2,
# settled RMSE 0.17633 on the training-time evaluation episodes after 100000 steps.
# Base config configs/sac.yml (as of round 3, n_timesteps 1.5e5) with the trial's values (and the study's --env-kwarg / --n-envs);
# n_timesteps is the base's (the full run).
# Train it: piezohyd train --algo sac --config results/tuning/sac_seat_best.yml --seed 0
PiezoHydraulic-v0:
  n_timesteps: 150000.0
  policy: MlpPolicy
  env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage
  n_envs: 8
  normalize: dict(norm_obs=True, norm_reward=True, gamma=0.98)
  env_kwargs: {}
  buffer_size: 200000
  learning_starts: 5000
  batch_size: 512
  train_freq: 1
  gradient_steps: 1
  gamma: 0.98
  tau: 0.005
  learning_rate: 0.00026209443595516123
  ent_coef: '1.0e-5'
  target_entropy: -3.0
  policy_kwargs: dict(net_arch=[256, 256])
