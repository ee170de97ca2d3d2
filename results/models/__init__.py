"""Package data: the shipped SB3 models (zip, VecNormalize statistics, metadata json), installed as ``piezohyd_gym.models``."""
