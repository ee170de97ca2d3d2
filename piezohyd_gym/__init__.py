"""piezohyd-gym: a piezohydraulic microjet actuator simulator and control benchmark."""

from piezohyd_gym.envs import register_envs as _register_envs
from piezohyd_gym.physics.model import load_params
from piezohyd_gym.physics.params import ActuatorParams, available_params, save_params
from piezohyd_gym.physics.valve import SeatParams
from piezohyd_gym.simulate import SimulationResult, simulate

__version__ = "0.1.0"
__all__ = [
    "ActuatorParams",
    "SeatParams",
    "SimulationResult",
    "available_params",
    "load_params",
    "save_params",
    "simulate",
]

_register_envs()  # gymnasium.make("PiezoHydraulic-v0") after `import piezohyd_gym`
