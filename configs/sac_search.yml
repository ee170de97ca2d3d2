# Optuna search space for SAC on PiezoHydraulic-v0, read by `piezohyd tune --algo sac`; the
# format is explained in configs/ppo_search.yml.
base: sac.yml
n_timesteps: 100000   # ~5-10 min per trial on one busy core (the full run is 6e5); 5e4 could not tell a
                      # learner from the 0.26 bang-bang plateau every trial of a first try sat on
fixed:
  # VecNormalize as PPO's config: TD3's search (configs/td3_search.yml) found it the difference between
  # the 0.26 plateau and learning (0.15 vs 0.27 at 1.5e5 steps)
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.98)"
search:
  learning_rate: {type: float, low: 1.0e-5, high: 1.0e-3, log: true}
  batch_size: {type: categorical, choices: [128, 256, 512]}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99]}
  learning_starts: {type: categorical, choices: [1000, 5000, 10000]}
  gradient_steps: {type: categorical, choices: [1, 2]}
  # the entropy: with SB3's default target entropy (-1 for one action) every trial of a first search
  # sat on the bang-bang plateau (0.26): tracking needs a narrow voltage band, entropy pushes the
  # squashed Gaussian to the bounds. Fixed small weights, or a lower target entropy.
  ent_coef: {type: categorical, choices: ["auto_0.01", "0.001", "0.0001", "1.0e-5"]}
  target_entropy: {type: categorical, choices: [-1.0, -3.0, -6.0]}
  policy_kwargs:
    type: categorical
    choices: ["dict(net_arch=[64, 64])", "dict(net_arch=[128, 128])", "dict(net_arch=[256, 256])"]
