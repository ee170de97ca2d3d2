# PPO on PiezoHydraulic-v0, in rl-baselines3-zoo's format (its keys only): the same file trains with
#   piezohyd train --algo ppo --seed 0
#   python -m rl_zoo3.train --algo ppo --env PiezoHydraulic-v0 --gym-packages piezohyd_gym --conf-file configs/ppo.yml
# An episode is 1000 steps of 20 us; reward -(opening - target)^2 - 0.01 (dV / 100 V)^2.
# Round 4 re-tuned PPO on the valve-seat plant (study ppo_seat: 40 trials of 3e5 steps, 38 min; results/
# tuning/ppo_seat.*) and kept these values: the study's winner (n_steps 64, clip 0.1, 16 epochs, 128-wide
# net) reached a settled RMSE of 0.073 at 3e5 steps but then degraded (whole-episode evaluation RMSE
# 0.117 at 4e5 -> 0.130 at 2e6 steps); at 2e6 steps its seeds 0 and 2 scored 0.090 / 0.092 settled on 32
# held-out episodes (seeds 600000+), where these values' shipped seeds score 0.069-0.078. A search for
# this config must train its trials nearer the full budget (configs/ppo_search.yml: 1e6).
# A second study with 1e6-step trials (ppo_seat_1m, 28 trials in 24 min on two workers, these values
# enqueued as trial 2: 0.073) found trial 27 at 0.061, but its five seeds trained to 1e6 steps score 0.065-0.081
# (mean 0.074) on the 32 held-out episodes, against 0.069-0.078 (mean 0.072) for these values at 2e6: a
# single-seed study's winner's curse, so these values stay.
PiezoHydraulic-v0:
  n_timesteps: !!float 2e6  # wall time per seed: the model .json (benchmark.md, "Training budget")
  policy: 'MlpPolicy'
  # the agent commands an absolute voltage, converted to the env's increment action
  # (piezohyd_gym/wrappers.py); with increments PPO settles on bang-bang (RMSE 0.27)
  env_wrapper: piezohyd_gym.wrappers.AbsoluteVoltage
  n_envs: 16
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.98)"
  env_kwargs: {}
  n_steps: 256            # per env: 16 x 256 = 4096 steps per rollout
  batch_size: 1024
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  use_sde: false
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-2.0)"
