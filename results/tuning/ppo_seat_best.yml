# Best trial of the Optuna study 'ppo_seat' (piezohyd tune --algo ppo): trial 7,
# settled RMSE 0.073094 on the training-time evaluation episodes after 300000 steps.
# Base config configs/ppo.yml with the trial's values (and the study's --env-kwarg / --n-envs);
# n_timesteps is the base's (the full run).
# Train it: piezohyd train --algo ppo --config results/tuning/ppo_seat_best.yml --seed 0
PiezoHydraulic-v0:
  n_timesteps: 2000000.0
  policy: MlpPolicy
  env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage
  n_envs: 16
  normalize: dict(norm_obs=True, norm_reward=True, gamma=0.98)
  env_kwargs: {}
  n_steps: 64
  batch_size: 512
  n_epochs: 16
  gamma: 0.98
  gae_lambda: 0.8286180022867254
  learning_rate: 0.00047106954553952877
  clip_range: 0.1
  ent_coef: 0.0002542813444697523
  max_grad_norm: 1.8909508152941208
  use_sde: false
  policy_kwargs: dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-2.0)
