# Best trial of the Optuna study 'ppo_seat_1m' (piezohyd tune --algo ppo): trial 27,
# settled RMSE 0.061114 on the training-time evaluation episodes after 1000000 steps.
# Base config configs/ppo.yml with the trial's values (and the study's --env-kwarg / --n-envs);
# n_timesteps is the base's (the full run).
# Train it: piezohyd train --algo ppo --config results/tuning/ppo_seat_1m_best.yml --seed 0
PiezoHydraulic-v0:
  n_timesteps: 2000000.0
  policy: MlpPolicy
  env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage
  n_envs: 16
  normalize: dict(norm_obs=True, norm_reward=True, gamma=0.98)
  env_kwargs: {}
  n_steps: 512
  batch_size: 1024
  n_epochs: 19
  gamma: 0.98
  gae_lambda: 0.963282932112153
  learning_rate: 0.00017455938189553605
  clip_range: 0.3
  ent_coef: 0.0011097194688297358
  max_grad_norm: 0.8791330273958055
  use_sde: false
  policy_kwargs: dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-2.0)
