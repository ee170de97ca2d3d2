# PPO on PiezoHydraulic-v0, in rl-baselines3-zoo's format (its keys only): the same file trains with
#   piezohyd train --algo ppo --seed 0
#   python -m rl_zoo3.train --algo ppo --env PiezoHydraulic-v0 --gym-packages piezohyd_gym --conf-file configs/ppo.yml
# An episode is 1000 steps of 20 us; reward -(opening - target)^2 - 0.01 (dV / 100 V)^2.
# Hyperparameters: the best of 40 trials (21 complete, 19 pruned; 38 min, one worker) of the Optuna
# study ppo_seat on the valve-seat plant (piezohyd tune --algo ppo --study-name ppo_seat --n-trials 40
# --total-timesteps 300000 --n-evaluations 4; results/tuning/ppo_seat.*): settled RMSE 0.073 at 3e5
# steps, where the round-3 config (tuned on the seatless plant) stood at 0.115-0.145. Short rollouts,
# a small clip range and a wider net.
PiezoHydraulic-v0:
  n_timesteps: !!float 2e6  # wall time per seed: the model .json (benchmark.md, "Training budget")
  policy: 'MlpPolicy'
  # the agent commands an absolute voltage, converted to the env's increment action
  # (piezohyd_gym/wrappers.py); with increments PPO settles on bang-bang (RMSE 0.27)
  env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage
  n_envs: 16
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.98)"
  env_kwargs: {}
  n_steps: 64             # per env: 16 x 64 = 1024 steps per rollout
  batch_size: 512
  n_epochs: 16
  gamma: 0.98
  gae_lambda: 0.829
  learning_rate: !!float 4.71e-4
  clip_range: 0.1
  ent_coef: !!float 2.54e-4
  max_grad_norm: 1.89
  use_sde: false
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-2.0)"
