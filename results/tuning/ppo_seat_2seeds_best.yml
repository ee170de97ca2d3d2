# Best trial of the Optuna study 'ppo_seat_2seeds' (piezohyd tune --algo ppo): trial 0,
# settled RMSE 0.075667 on the training-time evaluation episodes after 1000000 steps (mean of seeds 0, 1: 0.07455, 0.07679; sd 0.0016).
# Base config configs/ppo.yml with the trial's values (and the study's --env-kwarg / --n-envs);
# n_timesteps is the base's (the full run).
# Train it: piezohyd train --algo ppo --config results/tuning/ppo_seat_2seeds_best.yml --seeds 0-2
PiezoHydraulic-v0:
  n_timesteps: 2000000.0
  policy: MlpPolicy
  env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage
  n_envs: 16
  normalize: dict(norm_obs=True, norm_reward=True, gamma=0.98)
  env_kwargs: {}
  n_steps: 512
  batch_size: 1024
  n_epochs: 13
  gamma: 0.99
  gae_lambda: 0.8673667938505196
  learning_rate: 0.0004317742574195196
  clip_range: 0.3
  ent_coef: 0.007391113433597468
  max_grad_norm: 0.5142632692233545
  use_sde: false
  policy_kwargs: dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-2.0)
