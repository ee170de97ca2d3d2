# Optuna search space for TD3 on PiezoHydraulic-v0, read by `piezohyd tune --algo td3`; the
# format is explained in configs/ppo_search.yml.
base: td3.yml
n_timesteps: 50000    # ~2 min per trial on 2 CPU cores (TD3 ~390 steps/s; the full run is 6e5)
fixed: {}
search:
  learning_rate: {type: float, low: 1.0e-5, high: 3.0e-3, log: true}
  batch_size: {type: categorical, choices: [128, 256, 512]}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99]}
  tau: {type: categorical, choices: [0.001, 0.005, 0.01, 0.02]}
  learning_starts: {type: categorical, choices: [1000, 5000, 10000]}
  gradient_steps: {type: categorical, choices: [1, 2, 4]}
  noise_std: {type: float, low: 0.05, high: 0.5, log: true}   # with the base's noise_type: normal
  policy_kwargs:
    type: categorical
    choices: ["dict(net_arch=[64, 64])", "dict(net_arch=[128, 128])", "dict(net_arch=[256, 256])"]
