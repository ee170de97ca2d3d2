"""The physics of the piezohydraulic actuator (see the modules; nothing here imports numba).

Re-exported for convenience: :class:`~piezohyd_gym.physics.valve.SeatParams` (the valve
seat) and :class:`~piezohyd_gym.physics.variation.Variation` /
:func:`~piezohyd_gym.physics.variation.make_variation` (per-actuator plant variation).
"""

from piezohyd_gym.physics.valve import SeatParams
from piezohyd_gym.physics.variation import VARIED, Variation, make_variation

__all__ = ["SeatParams", "VARIED", "Variation", "make_variation"]
