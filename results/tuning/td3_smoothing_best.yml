# Best trial of the Optuna study 'td3_smoothing' (piezohyd tune --algo td3): trial 1,
# settled RMSE 0.092444 on the training-time evaluation episodes after 300000 steps (mean of seeds 0, 1: 0.09365, 0.09123; sd 0.0017).
# Base config configs/td3.yml with the trial's values (and the study's --env-kwarg / --n-envs);
# n_timesteps is the base's (the full run).
# Train it: piezohyd train --algo td3 --config results/tuning/td3_smoothing_best.yml --seeds 0-2
PiezoHydraulic-v0:
  n_timesteps: 1000000.0
  policy: MlpPolicy
  env_wrapper:
  - piezohyd_gym.wrappers.AbsoluteVoltage
  - piezohyd_gym.wrappers.TrackingErrorFilter
  n_envs: 8
  normalize: dict(norm_obs=True, norm_reward=True, gamma=0.98)
  env_kwargs: {}
  buffer_size: 200000
  learning_starts: 10000
  batch_size: 256
  train_freq: 1
  gradient_steps: 2
  gamma: 0.98
  tau: 0.005
  learning_rate: 0.000487
  noise_type: normal
  noise_std: 0.1
  target_policy_noise: 0.02
  policy_kwargs: dict(net_arch=[128, 128])
  target_noise_clip: 0.05
