"""Classical controllers of the actuator, their tuned gains, and the oracle (an upper reference).

**Protocol.**  A controller is any object with SB3's ``predict``::

    action, state = controller.predict(observation, state=None, episode_start=None,
                                       deterministic=True)

``observation`` has shape ``(obs_dim,)`` or ``(n_envs, obs_dim)``; ``action`` comes back
with shape ``(1,)`` or ``(n_envs, 1)``; ``state`` is the controller's own memory (``None``
for memoryless ones), handed back on the next call; ``episode_start`` (bool, per env)
tells it to forget that env's memory.  Trained SB3 models satisfy it as they are, so the
benchmark runs agents, these baselines and a user's controller alike.

**The rows of the benchmark**, weakest first (``classical_controllers`` of
:mod:`piezohyd_gym.agents.benchmark.run`; gains from ``configs/classical.toml``, tuned on
training seeds only by ``piezohyd gains``):

* :class:`ZeroAction` -- holds 0 V: the valve stays fully open (calibrates the reader);
* :class:`ConstantVoltage` -- the best constant voltage for the nominal ambient (207 kPa);
* :class:`LinearFeedforward`, :class:`FeedforwardPI` -- the linear design
  (:class:`FeedforwardDesign`, :mod:`~piezohyd_gym.agents.controllers.linear`);
* :class:`InverseFeedforwardPI` -- the field's standard: invert the calibrated nonlinear
  quasi-static map -- the HEM stack with its minor-loop memory (:class:`HysteresisModel`,
  an internal copy of the hysteron state driven by the applied voltage the observation
  reports) and the hydraulics' static displacement(force) map (:class:`StaticMap`) --
  instead of a linear gain, with a dynamic inverse over the preview
  (:class:`PreviewInverse`, or a time advance and an optional :class:`InputShaper`) and
  PI feedback on the displacement added before the inversion;
* :class:`InverseFeedforwardDOB` -- the same feedforward with a disturbance observer: an
  internal copy of the calibrated model at 207 kPa runs beside the plant, and the slowly
  varying residual is read as the ambient pressure that explains it.

The oracle -- model-predictive control with the true plant, state, ambient and targets,
the upper reference -- is :mod:`piezohyd_gym.agents.controllers.oracle`, not a deployable controller.

Modules, one job each: ``base`` (observation reader, gains file), ``design`` (feedforward
design, dominant mode, step response, input shaping, preview inverse), ``models``
(hysteresis model, static map), ``linear`` (zero, constant, linear FF, FF + PI),
``inverse`` (inverse FF + PI, + DOB), ``oracle``, ``gains`` (tuning the gains: ``piezohyd gains``).
The public controller classes are importable from here::

    from piezohyd_gym.agents.controllers import InverseFeedforwardDOB, FeedforwardPI
"""

from piezohyd_gym.agents.controllers.base import GAINS_FILE, NOMINAL_AMBIENT_PA, load_gains
from piezohyd_gym.agents.controllers.design import (
    FeedforwardDesign,
    InputShaper,
    PreviewInverse,
    dominant_mode,
    step_response,
)
from piezohyd_gym.agents.controllers.inverse import InverseFeedforwardDOB, InverseFeedforwardPI
from piezohyd_gym.agents.controllers.linear import ConstantVoltage, FeedforwardPI, LinearFeedforward, ZeroAction
from piezohyd_gym.agents.controllers.models import HysteresisModel, StaticMap

__all__ = [
    "ConstantVoltage",
    "FeedforwardPI",
    "InverseFeedforwardDOB",
    "InverseFeedforwardPI",
    "LinearFeedforward",
    "ZeroAction",
    "FeedforwardDesign",
    "HysteresisModel",
    "StaticMap",
    "PreviewInverse",
    "InputShaper",
    "dominant_mode",
    "step_response",
    "load_gains",
    "GAINS_FILE",
    "NOMINAL_AMBIENT_PA",
]
