"""The controller protocol: what the benchmark and the rollout need of a controller.

Any object with Stable-Baselines3's ``predict`` signature is a controller: the SB3 models, the
classical controllers of :mod:`piezohyd_gym.agents.controllers`, the oracle, and a user's own.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Controller"]


@runtime_checkable
class Controller(Protocol):
    """What the benchmark needs: SB3's ``predict`` signature."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]: ...
