# Optuna search space for PPO on PiezoHydraulic-v0, read by `piezohyd tune --algo ppo`
# (agents/hpo/). Each trial trains the base config with the values below substituted and
# is scored by the settled RMSE (the benchmark's headline: the RMSE after the first 2 ms of
# each episode) on the training-time evaluation episodes (seeds 1000000+, never the
# benchmark's 10000+). The best trial is written as a complete rl-baselines3-zoo config
# (results/tuning/<study>_best.yml) that `piezohyd train --config` reads.
#
#   base:        the config the trials change (a shipped name or a path)
#   n_timesteps: the training budget of one trial (--total-timesteps overrides it); the best
#                config keeps the base's n_timesteps, the full run
#   fixed:       keys set in every trial and in the best config
#   search:      key -> distribution, in the spirit of rl-baselines3-zoo's samplers:
#                {type: float, low, high, log: false, step: null}
#                {type: int, low, high, log: false, step: 1}
#                {type: categorical, choices: [...]}  (scalars: numbers, strings, booleans)
#                Keys are the config's own keys; nested values such as policy_kwargs are
#                searched as whole zoo strings. Write floats with a dot (1.0e-5): YAML 1.1
#                reads 1e-5 as a string (accepted here anyway).
#   enqueue:     optional list of trials run first, each a mapping of searched keys to values
#                inside the space (the keys it leaves out are sampled); e.g. the shipped config,
#                so that the study measures its baseline with the same budget and seeds
base: ppo.yml
n_timesteps: 1000000  # the full run is 2e6: the winner of a study of
                      # 3e5-step trials (ppo_seat) led at 3e5 steps and degraded after (configs/ppo.yml)
                      # (a trial takes ~2-2.5 min on an idle core; study ppo_seat_1m)
fixed: {}
search:
  learning_rate: {type: float, low: 1.0e-5, high: 1.0e-3, log: true}
  n_steps: {type: categorical, choices: [64, 128, 256, 512]}   # per env: x16 envs per rollout
  batch_size: {type: categorical, choices: [256, 512, 1024, 2048]}
  n_epochs: {type: int, low: 3, high: 20}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99, 0.995]}
  gae_lambda: {type: float, low: 0.8, high: 0.99}
  clip_range: {type: categorical, choices: [0.1, 0.2, 0.3]}
  ent_coef: {type: float, low: 1.0e-8, high: 1.0e-2, log: true}
  max_grad_norm: {type: float, low: 0.3, high: 2.0}
  policy_kwargs:
    type: categorical
    choices:
      - "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-2.0)"
      - "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"
      - "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-2.0)"
      - "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-2.0)"
