"""Package data: parameter sets (actuator_*.toml) and SB3 hyperparameters (*.yml), installed as ``piezohyd_gym.configs``."""
