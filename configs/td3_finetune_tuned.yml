# The RL fine-tuning of the distilled residual students with the values of the best trial (2) of
# the Optuna study td3_finetune_deploy (configs/td3_finetune_search.yml: 4 trials, each on the
# students of seeds 0 and 1, scored on the training-time evaluation episodes, seeds 1000000+;
# results/tuning/td3_finetune_deploy.csv): learning rate 6.4e-5 (configs/td3_finetune.yml: 3e-5)
# and exploration noise 0.057 (0.03). The rest, and why: configs/td3_finetune.yml. The five
# students (seeds 0 and 1 are the trial's own runs; this trains seeds 2-4 as the trial did them):
#   piezohyd train --algo td3 --config configs/td3_finetune_tuned.yml --track deploy --seeds 2-4 --jobs 2 \
#     --init-policy 'results/models/deploy/td3_dagger_res_s{seed}.safetensors' \
#     --actor-warmup-steps 50000 --anchor-alpha 2.5 --results runs/ft_tuned
# What it scored, with its budget: docs/design/learned-controllers.md.
PiezoHydraulic-v0:
  n_timesteps: 200000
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
