"""How an agent's action reaches the env: the ``env_wrapper`` of a model, and the old names.

The environment's action is a voltage *increment*.  An agent may act on it directly (no
wrapper) or command an *absolute* voltage through
:class:`piezohyd_gym.wrappers.AbsoluteVoltage` (``env_wrapper:
piezohyd_gym.wrappers.AbsoluteVoltage`` in ``configs/<algo>.yml``; its vector form
:class:`~piezohyd_gym.wrappers.AbsoluteVoltageVector` for the native vector env) -- see
:mod:`piezohyd_gym.wrappers` for the conversion and why.

A trained model's metadata (``<model>.json`` beside the zip) names its wrapper under
``env_wrapper``.  Models written before the wrapper existed say ``action_mode:
absolute`` (or ``increment``, or nothing) instead; :func:`env_wrapper_from_metadata`
reads those as the wrapper they are.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["ABSOLUTE_VOLTAGE", "LEGACY_ACTION_MODES", "env_wrapper_from_metadata"]

#: the ``env_wrapper`` value of the absolute-voltage mode
ABSOLUTE_VOLTAGE = "piezohyd_gym.wrappers.AbsoluteVoltage"
#: the old ``action_mode`` entries and the wrapper each one means
LEGACY_ACTION_MODES = {"increment": None, "absolute": ABSOLUTE_VOLTAGE}


def env_wrapper_from_metadata(meta: Mapping[str, Any], where: str = "model metadata") -> Any:
    """The ``env_wrapper`` value of a model's metadata; an old ``action_mode`` is translated.

    ``env_wrapper`` wins when present; else ``action_mode`` (``"absolute"`` -> the
    absolute-voltage wrapper, ``"increment"`` -> none); neither -> none.
    """
    if "env_wrapper" in meta:
        return meta["env_wrapper"]
    mode = meta.get("action_mode", "increment")
    if mode not in LEGACY_ACTION_MODES:
        raise ValueError(f"{where}: action_mode must be one of {tuple(LEGACY_ACTION_MODES)}, got {mode!r}")
    return LEGACY_ACTION_MODES[mode]
