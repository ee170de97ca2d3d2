# RL fine-tuning of the distilled student (issue 26): TD3 starting from the actor of a residual
# DAgger student on the deploy track (piezohyd distill --residual-bound 2), with a fresh critic:
#   piezohyd train --algo td3 --config configs/td3_finetune.yml --track deploy --seed 0 \
#     --init-policy results/models/deploy/td3_dagger_res_s0.safetensors --actor-warmup-steps 50000 \
#     --anchor-alpha 2.5 --model-out results/models/deploy/td3_dagger_res_ft_s0.zip
# The residual's base takes --track's gains. The env_wrapper, net_arch and observation statistics
# must be the student's (checked; the
# statistics are copied from the file and held fixed, hence no reward normalization). The actor is
# held fixed for the first 50k steps while the critic learns the student's values; exploration
# noise sits on the student's action from the first step (learning_starts 0, no uniform random
# actions), and the actor then moves slowly (learning rate 3e-5, a tenth of TD3's usual) and on
# a leash: --anchor-alpha 2.5 is TD3+BC's loss with the student's actions as the data's. Without
# the leash (plain TD3, the rest as here) the student went from 0.18 to 0.61 training-time RMSE
# within 10k steps of the warm-up's end (results/learning_curves/deploy/td3_dagger_res_ft_plain_s0.csv).
# What it scored, with its budget: docs/design/learned-controllers.md.
PiezoHydraulic-v0:
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  env_wrapper:
    - piezohyd_gym.agents.rl.residual.ResidualOnClassical: {bound: 2.0}
    - piezohyd_gym.wrappers.ObservationHistory: {length: 4}
    - piezohyd_gym.wrappers.TrackingErrorFilter
  n_envs: 8
  normalize: "dict(norm_obs=True, norm_reward=False)"
  env_kwargs: {}
  buffer_size: 200000
  learning_starts: 0
  batch_size: 256
  train_freq: 1
  gradient_steps: 2
  gamma: 0.98
  tau: 0.005
  learning_rate: !!float 3e-5
  policy_delay: 2
  target_policy_noise: 0.05
  target_noise_clip: 0.1
  noise_type: normal
  noise_std: 0.03
  policy_kwargs: "dict(net_arch=[256, 256])"
