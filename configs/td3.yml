# TD3 on PiezoHydraulic-v0, in rl-baselines3-zoo's format: read by piezohyd train and rl_zoo3.train.
PiezoHydraulic-v0:
  n_timesteps: !!float 6e5  # SAC ~260, TD3 ~390 steps/s on 2 CPU cores: ~40 / 26 min
  policy: 'MlpPolicy'
  env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage   # absolute voltage commands, see configs/ppo.yml
  n_envs: 8
  normalize: false
  env_kwargs: {}
  buffer_size: 200000
  learning_starts: 5000
  batch_size: 256
  train_freq: 1           # one vector step (8 env steps) ...
  gradient_steps: 4       # ... then 4 gradient steps
  gamma: 0.98
  tau: 0.005
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[128, 128])"
