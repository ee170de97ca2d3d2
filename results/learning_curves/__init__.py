"""Package data: the learning curves of the shipped models, installed as ``piezohyd_gym.learning_curves``."""
