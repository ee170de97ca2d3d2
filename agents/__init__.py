"""Controllers: classical baselines and RL training/benchmark tools."""
