# TD3 on PiezoHydraulic-v0, in rl-baselines3-zoo's format: read by piezohyd train and rl_zoo3.train.
# Hyperparameters: the best trial (trial 0, settled RMSE 0.155 at 1.5e5 steps) of the `piezohyd tune
# --algo td3` study of round 3 (results/tuning/td3.*; 2 trials finished, 2 killed, on a 2-core machine shared
# with the retraining: a thin search). What it found: VecNormalize (observations and rewards) is the
# difference between learning and the 0.26 bang-bang plateau (the unnormalized trial: 0.265).
PiezoHydraulic-v0:
  n_timesteps: !!float 1e6  # round 5: the round-4 models (5e5 steps) continued from their checkpoints (replay buffers included)
  policy: 'MlpPolicy'
  env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage   # absolute voltage commands, see configs/ppo.yml
  n_envs: 8
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.98)"
  env_kwargs: {}
  buffer_size: 200000
  learning_starts: 10000
  batch_size: 256
  train_freq: 1           # one vector step (8 env steps) ...
  gradient_steps: 2       # ... then 2 gradient steps
  gamma: 0.98
  tau: 0.001
  learning_rate: !!float 4.87e-4
  noise_type: 'normal'
  noise_std: 0.458
  policy_kwargs: "dict(net_arch=[128, 128])"
