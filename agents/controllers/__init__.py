"""Classical controllers of the actuator, their tuned gains, and the oracle (an upper reference).

The public controller classes are importable from here::

    from piezohyd_gym.agents.controllers import InverseFeedforwardDOB, FeedforwardPI
"""

from piezohyd_gym.agents.controllers.classical import (
    ConstantVoltage,
    FeedforwardPI,
    InverseFeedforwardDOB,
    InverseFeedforwardPI,
    LinearFeedforward,
    ZeroAction,
    load_gains,
)

__all__ = [
    "ConstantVoltage",
    "FeedforwardPI",
    "InverseFeedforwardDOB",
    "InverseFeedforwardPI",
    "LinearFeedforward",
    "ZeroAction",
    "load_gains",
]
