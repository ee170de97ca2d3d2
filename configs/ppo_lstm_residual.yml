# Residual RecurrentPPO on the inverse FF + DOB (issue 26; sb3-contrib's RecurrentPPO, rl-zoo's
# "ppo_lstm"; not tuned): an LSTM policy, so it can estimate the episode's unknown plant and
# ambient from what it has seen, correcting the classical command by at most 0.25 (25 V per
# step; agents/rl/residual.py), with the low-passed tracking error as in the other residual
# configs. The PPO values are configs/ppo.yml's, with fewer sub-envs and a smaller rollout
# (RecurrentPPO trains on whole sequences, slower per sample). Train it with --track (its base takes that track's gains):
#   piezohyd train --algo ppo_lstm --config configs/ppo_lstm_residual.yml --track deploy --seed 0 \
#     --model-out results/models/deploy/ppo_lstm_residual_s0.zip
# What it scored, with its budget: docs/design/learned-controllers.md.
PiezoHydraulic-v0:
  n_timesteps: !!float 1e6
  policy: 'MlpLstmPolicy'
  env_wrapper:
    - piezohyd_gym.agents.rl.residual.ResidualOnClassical: {bound: 0.25}
    - piezohyd_gym.wrappers.TrackingErrorFilter
  n_envs: 8
  normalize: "dict(norm_obs=True, norm_reward=True, gamma=0.98)"
  env_kwargs: {}
  n_steps: 256            # per env: 8 x 256 = 2048 steps per rollout
  batch_size: 512
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[64], vf=[64]), lstm_hidden_size=64, log_std_init=-2.0, ortho_init=False)"
