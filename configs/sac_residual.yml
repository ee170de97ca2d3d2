# Residual SAC on the inverse FF + DOB (issue 26, a first config; not tuned): the agent's action
# is a correction of at most 0.25 (25 V per step) of the classical command, which it observes
# (agents/rl/residual.py); the tracking error low-passed at 10 and 200 steps as in configs/sac.yml.
# Train it with --track: the base takes that track's gains (a config naming another track is refused):
#   piezohyd train --algo sac --config configs/sac_residual.yml --track deploy --seed 0
# The other values are configs/sac.yml's; the entropy starts lower still (a residual near 0 is
# the classical controller, the place to explore from). Measured (issue 26, one seed, 1e6 steps,
# results/models/deploy/sac_residual_s0): training-time evaluation 0.227 -> 0.216; test set 0.1698,
# 0.99x [0.94, 1.04] the DOB alone (docs/design/learned-controllers.md).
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
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-2.0)"
