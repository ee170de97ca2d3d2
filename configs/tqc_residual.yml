# Residual TQC on the inverse FF + DOB (issue 26; sb3-contrib's TQC beside SAC, not tuned): the
# agent's action is a correction of at most 0.25 (25 V per step) of the classical command, which it
# observes (agents/rl/residual.py); the tracking error low-passed at 10 and 200 steps. The other
# values are configs/sac_residual.yml's; TQC adds a distributional critic whose top quantiles are
# dropped (less overestimation than SAC's twin minimum). Train it with --track (its base takes that track's gains):
#   piezohyd train --algo tqc --config configs/tqc_residual.yml --track deploy --seed 0 \
#     --model-out results/models/deploy/tqc_residual_s0.zip
# What it scored, with its budget: docs/design/learned-controllers.md.
PiezoHydraulic-v0:
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  env_wrapper:
    - piezohyd_gym.agents.rl.residual.ResidualOnClassical: {bound: 0.25}
    - piezohyd_gym.wrappers.TrackingErrorFilter
  n_envs: 8
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.98)"
  env_kwargs: {}
  buffer_size: 200000
  learning_starts: 10000
  batch_size: 256
  train_freq: 1
  gradient_steps: 2
  gamma: 0.98
  tau: 0.005
  learning_rate: !!float 4.87e-4
  ent_coef: 'auto_0.005'
  target_entropy: -3.0
  top_quantiles_to_drop_per_net: 2
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-2.0, n_quantiles=25, n_critics=2)"
