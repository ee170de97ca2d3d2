"""Gymnasium environments of the piezohydraulic microjet actuator.

``PiezoHydraulic-v0`` (:class:`PiezoHydraulicEnv`), with a native batched vector entry
point (:class:`PiezoHydraulicVectorEnv`) used by ``gymnasium.make_vec``.  Registration
happens on ``import piezohyd_gym`` (and on ``gymnasium.make("piezohyd_gym:PiezoHydraulic-v0")``).

The id is registered with ``disable_env_checker=True`` (see :func:`register_envs`): a
refused first ``reset()`` then leaves a ``gymnasium.make`` env usable, which Gymnasium's
``PassiveEnvChecker`` does not; ``gymnasium.make(ENV_ID, disable_env_checker=False)``
adds the checker back.

The environments truncate by themselves after their ``max_episode_steps`` keyword
(default 1000); the spec records the same default, so ``gymnasium.make`` also adds its
``TimeLimit(1000)`` (which then coincides).  ``gymnasium.make(id, max_episode_steps=K)``
is consumed by Gymnasium (``TimeLimit(K)``) and does not reach the env: for ``K > 1000``
construct :class:`PiezoHydraulicEnv` directly (``make_vec`` passes it through).
"""

from __future__ import annotations

import gymnasium as gym

from piezohyd_gym.envs.config import DEFAULT_DT, DEFAULT_MAX_EPISODE_STEPS, DEFAULT_SUBSTEPS, EnvConfig
from piezohyd_gym.envs.piezo_env import PiezoHydraulicEnv
from piezohyd_gym.envs.vector_env import PiezoHydraulicVectorEnv

__all__ = [
    "ENV_ID",
    "register_envs",
    "PiezoHydraulicEnv",
    "PiezoHydraulicVectorEnv",
    "EnvConfig",
    "DEFAULT_DT",
    "DEFAULT_SUBSTEPS",
    "DEFAULT_MAX_EPISODE_STEPS",
]

ENV_ID = "PiezoHydraulic-v0"


def register_envs() -> None:
    """Register ``PiezoHydraulic-v0`` with Gymnasium (idempotent)."""
    if ENV_ID in gym.envs.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="piezohyd_gym.envs.piezo_env:PiezoHydraulicEnv",
        vector_entry_point="piezohyd_gym.envs.vector_env:PiezoHydraulicVectorEnv",
        max_episode_steps=DEFAULT_MAX_EPISODE_STEPS,
        # Gymnasium's PassiveEnvChecker (1.x) marks its first-reset check done before that
        # reset returns: if it raises (a refused option or seed), the checker's first step
        # then fails on its own missing record ("cannot unpack non-iterable NoneType") after
        # any later good reset. Its checks are a subset of gymnasium.utils.env_checker.check_env,
        # which tests/test_env.py runs on this env; disable_env_checker=False adds it back.
        disable_env_checker=True,
    )
