# PPO ablation: the agent acts on the env's voltage increments directly (no env_wrapper)
# with the first PPO settings. It settles on bang-bang tracking (held-out RMSE
# 0.264, flat from 2e5 to 2e6 steps): see README, "Why absolute voltage commands".
# Reproduce the shipped results/models/ppo_increment_s0.zip with
#   piezohyd train --algo ppo --seed 0 --config configs/ppo_increment.yml \
#     --log-dir runs/ppo_increment_s0 --model-out results/models/ppo_increment_s0.zip \
#     --curve-out results/learning_curves/ppo_increment_s0.csv
PiezoHydraulic-v0:
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  n_envs: 16
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.98)"
  env_kwargs: {}
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  use_sde: false
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"
