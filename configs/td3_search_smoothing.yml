# TD3 search, round 7: the target-policy smoothing, sized to the valve's working band.
#   piezohyd tune --algo td3 --search configs/td3_search_smoothing.yml --study-name td3_smoothing \
#       --n-trials 2 --trial-seeds 2
# Why: SB3's target_policy_noise 0.2 (clip 0.5) is in action units, and an action unit is half the
# voltage range (500 V here): the Q targets are averaged over ~100 V of command while the valve works
# in a band ~70 V wide. The round-6 study (configs/td3_search.yml) tried 0.05 once, one seed, without the
# clip: 0.107 against 0.101, no difference to read; its seeds at 1e6 then spread 0.077-0.121. Here two
# seeds per trial (--trial-seeds 2) and the base td3.yml with TrackingErrorFilter.
# Result (27 min, one worker): 0.108 for SB3's smoothing, 0.092 for the sharp one (seeds 0.094 / 0.091);
# td3.yml took the sharp values, so the study's base is no longer td3.yml: continue it with the --config
# that configs/td3.yml's header gives.
base: td3.yml
n_timesteps: 300000
fixed: {}
search:
  target_policy_noise: {type: categorical, choices: [0.02, 0.05, 0.2]}
  target_noise_clip: {type: categorical, choices: [0.05, 0.1, 0.5]}
enqueue:
  # the shipped td3.yml: SB3's defaults, 0.2 clipped at 0.5 (100 V / 250 V)
  - {target_policy_noise: 0.2, target_noise_clip: 0.5}
  # sharp: 0.02 clipped at 0.05 (10 V / 25 V), the same ratio
  - {target_policy_noise: 0.02, target_noise_clip: 0.05}
