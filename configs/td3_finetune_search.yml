# Search of the RL fine-tuning of the distilled residual students (issue 26): the two knobs of
# configs/td3_finetune.yml set by judgement, how fast the actor moves and how far it explores.
#   piezohyd tune --algo td3 --search configs/td3_finetune_search.yml --track deploy \
#     --init-policy 'results/models/deploy/td3_dagger_res_s{seed}.safetensors' \
#     --actor-warmup-steps 50000 --anchor-alpha 2.5 --trial-seeds 2 --n-trials 4 --jobs 2 \
#     --study-name td3_finetune_deploy --pruner none
# Each trial fine-tunes the students of seeds 0 and 1 (the file of each trial seed: {seed}) with
# the full budget of the shipped runs, 2e5 steps, and is scored on the training-time evaluation
# episodes (seeds 1000000+). The warm-up and the anchor are flags of the run, fixed in the study
# (recorded with the students' SHA-256 in its attributes). The format: configs/ppo_search.yml.
# Result (97 min, 2 workers): trial 2, learning rate 6.4e-5 and noise 0.057, 0.1178 against the
# baseline's 0.1487 -> configs/td3_finetune_tuned.yml (docs/design/learned-controllers.md).
base: td3_finetune.yml
n_timesteps: 200000
fixed: {}
search:
  learning_rate: {type: float, low: 1.0e-5, high: 1.0e-4, log: true}
  noise_std: {type: float, low: 0.01, high: 0.1, log: true}   # on the residual, in action units (100 V)
enqueue:
  # the shipped configs/td3_finetune.yml, the study's baseline
  - {learning_rate: 3.0e-5, noise_std: 0.03}
