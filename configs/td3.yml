# TD3 on PiezoHydraulic-v0, in rl-baselines3-zoo's format: read by piezohyd train and rl_zoo3.train.
# Hyperparameters (round 6): the best trial (trial 1, settled RMSE 0.101 at 3e5 steps, on the
# training-time evaluation episodes) of study td3_seat (`piezohyd tune --algo td3 --n-trials 8
# --study-name td3_seat --n-evaluations 6 --n-startup-trials 4`, configs/td3_search.yml; results/tuning/td3_seat.*):
# 8 trials (5 complete, 3 pruned) in 35 min on one worker. The round-5 values, run as trial 0, scored
# 0.168: what changed is the target update (tau 0.001 -> 0.005) and the exploration noise (sd 0.458
# -> 0.1 in action units, 229 V -> 50 V). Trial 2, the same with a sharp target policy
# (target_policy_noise 0.05), scored 0.107: one seed each, no difference to read into.
# Round 3 found VecNormalize (observations and rewards) to be the difference between learning and the
# 0.26 bang-bang plateau; the round-6 search kept it fixed.
# The study recorded round 5's file as its base: to continue it, run the command with that file
# (git show e058153~1:configs/td3.yml > td3_r5.yml; add --config td3_r5.yml), else use a new study name.
PiezoHydraulic-v0:
  n_timesteps: !!float 1e6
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
  tau: 0.005
  learning_rate: !!float 4.87e-4
  noise_type: 'normal'
  noise_std: 0.1
  target_policy_noise: 0.2   # SB3's default, written out because td3_search.yml searches it
  policy_kwargs: "dict(net_arch=[128, 128])"
