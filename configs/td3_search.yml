# Optuna search space for TD3 on PiezoHydraulic-v0, read by `piezohyd tune --algo td3`; the
# format is explained in configs/ppo_search.yml.
#
# Round 6 (study td3_seat): round 5's td3.yml came from 2 trials on the round-2 plant and sat
# at 2.2x FF + PI's settled RMSE after 1e6 steps. VecNormalize on observations and rewards,
# which round 3 found to be the difference between learning and the 0.26 bang-bang plateau, is
# kept fixed (the base's), and so is learning_starts. Two TD3-specific knobs are searched that
# SAC, which reaches FF + PI, does not have: the exploration noise and the target-policy
# smoothing noise. Both are in the action's units, where 2 spans the 0-1000 V range: SB3's default
# target-policy noise 0.2 blurs the critic's target by a 100 V sd (clipped at 250 V), and the
# round-5 exploration noise 0.458 is a 229 V sd.
base: td3.yml
n_timesteps: 300000   # a complete trial took 2.4-6.6 min on one core (the other training SAC); round 5's
                      # config at 3e5 steps read 0.16-0.21 (whole-episode) on the training-time
                      # evaluations, SAC's 0.12-0.14
fixed: {}
search:
  learning_rate: {type: float, low: 1.0e-4, high: 2.0e-3, log: true}
  batch_size: {type: categorical, choices: [128, 256, 512]}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99]}
  tau: {type: categorical, choices: [0.001, 0.005, 0.01, 0.02]}
  gradient_steps: {type: categorical, choices: [1, 2]}
  noise_std: {type: float, low: 0.05, high: 0.5, log: true}   # with the base's noise_type: normal
  target_policy_noise: {type: categorical, choices: [0.05, 0.1, 0.2]}
  policy_kwargs:
    type: categorical
    choices: ["dict(net_arch=[64, 64])", "dict(net_arch=[128, 128])", "dict(net_arch=[256, 256])"]
# The three entries below took three of the study's four start-up trials (--n-startup-trials 4):
# only trial 3 was a random one before TPE.
enqueue:
  # the round-5 td3.yml (SB3's default target-policy noise), the study's baseline
  - {learning_rate: 4.87e-4, batch_size: 256, gamma: 0.98, tau: 0.001, gradient_steps: 2, noise_std: 0.458,
     target_policy_noise: 0.2, policy_kwargs: "dict(net_arch=[128, 128])"}
  # SAC's shipped values where the two share a key (tau 0.005), small exploration noise
  - {learning_rate: 4.87e-4, batch_size: 256, gamma: 0.98, tau: 0.005, gradient_steps: 2, noise_std: 0.1,
     target_policy_noise: 0.2, policy_kwargs: "dict(net_arch=[128, 128])"}
  # the same with a sharp target policy
  - {learning_rate: 4.87e-4, batch_size: 256, gamma: 0.98, tau: 0.005, gradient_steps: 2, noise_std: 0.1,
     target_policy_noise: 0.05, policy_kwargs: "dict(net_arch=[128, 128])"}
