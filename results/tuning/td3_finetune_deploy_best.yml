# Best trial of the Optuna study 'td3_finetune_deploy' (piezohyd tune --algo td3): trial 2,
# settled RMSE 0.1178 on the training-time evaluation episodes after 200000 steps (mean of seeds 0, 1: 0.1176, 0.118; sd 0.00029).
# Base config configs/td3_finetune.yml with the trial's values (and the study's --env-kwarg / --n-envs);
# n_timesteps is the base's (the full run).
# Train it: piezohyd train --algo td3 --config results/tuning/td3_finetune_deploy_best.yml --track deploy --init-policy 'results/models/deploy/td3_dagger_res_s{seed}.safetensors' --actor-warmup-steps 50000 --anchor-alpha 2.5 --seeds 0-1
PiezoHydraulic-v0:
  n_timesteps: 200000.0
  policy: MlpPolicy
  env_wrapper:
  - piezohyd_gym.agents.rl.residual.ResidualOnClassical:
      bound: 2.0
  - piezohyd_gym.wrappers.ObservationHistory:
      length: 4
  - piezohyd_gym.wrappers.TrackingErrorFilter
  n_envs: 8
  normalize: dict(norm_obs=True, norm_reward=False)
  env_kwargs: {}
  buffer_size: 200000
  learning_starts: 0
  batch_size: 256
  train_freq: 1
  gradient_steps: 2
  gamma: 0.98
  tau: 0.005
  learning_rate: 6.445081440614787e-05
  policy_delay: 2
  target_policy_noise: 0.05
  target_noise_clip: 0.1
  noise_type: normal
  noise_std: 0.05706947373627372
  policy_kwargs: dict(net_arch=[256, 256])
