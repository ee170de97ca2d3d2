# TD3 on PiezoHydraulic-v0, in rl-baselines3-zoo's format: read by piezohyd train and rl_zoo3.train.
# Round 7: TrackingErrorFilter in env_wrapper (the observation gains the tracking error low-passed at 10
# and 200 steps, see piezohyd_gym/wrappers.py) and a target-policy smoothing sized to the valve's ~70 V
# working band: target_policy_noise 0.02, clip 0.05 (10 V / 25 V of the 500 V action unit) instead of SB3's
# 0.2 / 0.5 (100 V / 250 V). Study td3_smoothing (`piezohyd tune --algo td3 --search
# configs/td3_search_smoothing.yml --study-name td3_smoothing --n-trials 2 --trial-seeds 2`, 27 min on one
# worker; results/tuning/td3_smoothing.*): the two enqueued entries, two seeds each, settled RMSE at 3e5
# steps on the training-time evaluation episodes 0.108 (SB3's smoothing) against 0.092 (seeds 0.094 / 0.091).
# The study's base was this file with SB3's smoothing; to continue it, pass that as --config:
#   sed -e 's/target_policy_noise: 0.02.*/target_policy_noise: 0.2/' -e '/target_noise_clip/d' configs/td3.yml > td3_base.yml
# (else use a new study name).
# Round 6: the best trial (trial 1, settled RMSE 0.101 at 3e5 steps) of study td3_seat (`piezohyd tune
# --algo td3 --n-trials 8 --study-name td3_seat --n-evaluations 6 --n-startup-trials 4`,
# configs/td3_search.yml; results/tuning/td3_seat.*): 8 trials (5 complete, 3 pruned) in 35 min on one
# worker. The round-5 values, run as trial 0, scored 0.168: what changed is the target update (tau 0.001 ->
# 0.005) and the exploration noise (sd 0.458 -> 0.1 in action units, 229 V -> 50 V). td3_seat recorded
# round 5's file as its base: to continue it, run the command with that file (git show
# e058153~1:configs/td3.yml > td3_r5.yml; add --config td3_r5.yml).
# Round 3 found VecNormalize (observations and rewards) to be the difference between learning and the
# 0.26 bang-bang plateau; the searches since kept it fixed.
PiezoHydraulic-v0:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  env_wrapper:
    - piezohyd_gym.wrappers.AbsoluteVoltage       # absolute voltage commands, see configs/ppo.yml
    - piezohyd_gym.wrappers.TrackingErrorFilter   # + target - opening low-passed at 10 and 200 steps (round 7)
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
  target_policy_noise: 0.02  # round 7 (td3_smoothing): 10 V of the 500 V action unit; SB3's default 0.2 is 100 V
  target_noise_clip: 0.05    # 25 V, SB3's 0.5 scaled alike
  policy_kwargs: "dict(net_arch=[128, 128])"
