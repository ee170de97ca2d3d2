"""piezohyd-gym: a piezohydraulic microjet actuator simulator and control benchmark."""

from .physics.params import ActuatorParams, available_params, load_params, save_params
from .simulate import SimulationResult, simulate

__version__ = "0.1.0"
__all__ = ["ActuatorParams", "SimulationResult", "available_params", "load_params", "save_params", "simulate"]
