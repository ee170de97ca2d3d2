# Optuna search space for SAC on PiezoHydraulic-v0, read by `piezohyd tune --algo sac`; the
# format is explained in configs/ppo_search.yml.
base: sac.yml
n_timesteps: 150000   # ~2-5 min per trial on one busy core (the full run is 6e5); 5e4 could not tell a
                      # learner from the 0.26 bang-bang plateau every trial of a first try sat on
fixed: {}
search:
  normalize:           # VecNormalize: PPO's config normalizes, the off-policy ones did not
    type: categorical
    choices: [false, "dict(norm_obs=True, norm_reward=False)", "dict(norm_obs=True, norm_reward=True, gamma=0.98)"]
  learning_rate: {type: float, low: 1.0e-5, high: 1.0e-3, log: true}
  batch_size: {type: categorical, choices: [128, 256, 512]}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99]}
  tau: {type: categorical, choices: [0.001, 0.005, 0.01, 0.02]}
  learning_starts: {type: categorical, choices: [1000, 5000, 10000]}
  gradient_steps: {type: categorical, choices: [1, 2]}
  use_sde: {type: categorical, choices: [false, true]}   # gSDE: smoother exploration of one actuator voltage
  ent_coef: {type: categorical, choices: ["auto", "auto_0.1", "auto_0.01", "auto_0.001"]}
  policy_kwargs:
    type: categorical
    choices: ["dict(net_arch=[64, 64])", "dict(net_arch=[128, 128])", "dict(net_arch=[256, 256])"]
