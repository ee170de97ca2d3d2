# SAC on PiezoHydraulic-v0, in rl-baselines3-zoo's format: read by piezohyd train and rl_zoo3.train.
# Round 7: TrackingErrorFilter in env_wrapper (the observation gains the tracking error low-passed at 10
# and 200 steps, see piezohyd_gym/wrappers.py), every seed trained from scratch to 1e6 steps
# (piezohyd train --algo sac --seeds 0-2). At 3e5 steps seed 0 read a whole-episode evaluation RMSE of
# 0.096 against 0.119 without the filter; seed 2's settled RMSE at 1e6 was 0.039 against 0.078 at 2e6
# without it (training-time evaluation episodes).
# The other values are not from a search: every trial of round 3's `piezohyd tune --algo sac` studies
# (results/tuning/sac.*) sat on the 0.26 bang-bang plateau, and the entropy study
# (configs/sac_search.yml) got no trial done on the shared 2-core machine. They are a judgement call
# carried over from the TD3 search (VecNormalize on observations and rewards, its learning rate, batch
# and replay settings) plus a lower target entropy (-3 instead of SB3's -1).
PiezoHydraulic-v0:
  n_timesteps: !!float 1e6  # round 7, with TrackingErrorFilter, from scratch (round 6 without it: 2e6)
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
  ent_coef: 'auto_0.01'   # start the entropy weight low: per-step rewards are small
  target_entropy: -3.0
  policy_kwargs: "dict(net_arch=[128, 128])"
