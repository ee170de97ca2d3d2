"""piezohyd-gym: a piezohydraulic microjet actuator simulator and control benchmark."""

from .physics.model import load_params
from .physics.params import ActuatorParams, available_params, save_params
from .physics.seat import SeatParams
from .simulate import SimulationResult, simulate
from .envs import register_envs as _register_envs

__version__ = "0.1.0"
__all__ = ["ActuatorParams", "SeatParams", "SimulationResult", "available_params", "load_params", "save_params", "simulate"]

_register_envs()  # gymnasium.make("PiezoHydraulic-v0") after `import piezohyd_gym`
