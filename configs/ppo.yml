# PPO on PiezoHydraulic-v0, in rl-baselines3-zoo's format (its keys only): the same file trains with
#   piezohyd train --algo ppo --seed 0
#   python -m rl_zoo3.train --algo ppo --env PiezoHydraulic-v0 --gym-packages piezohyd_gym --conf-file configs/ppo.yml
# An episode is 1000 steps of 20 us; reward -(opening - target)^2 - 0.01 (dV / 100 V)^2.
PiezoHydraulic-v0:
  n_timesteps: !!float 2e6  # ~9000 steps/s on 2 CPU cores: ~4 min
  policy: 'MlpPolicy'
  # the agent commands an absolute voltage, converted to the env's increment action
  # (piezohyd_gym/wrappers.py); with increments PPO settles on bang-bang (RMSE 0.27)
  env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage
  n_envs: 16
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.98)"
  env_kwargs: {}
  n_steps: 256            # per env: 16 x 256 = 4096 steps per rollout
  batch_size: 1024
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  use_sde: false
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-2.0)"
