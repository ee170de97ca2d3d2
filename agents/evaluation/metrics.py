"""The benchmark's metrics of one controller's rollout, and the constants that define them.

Kept apart from :mod:`~piezohyd_gym.agents.benchmark.run` so that the oracle, the tuning of the
classical gains and the hyperparameter search score with the same definitions without
importing the benchmark (which imports them: no import circle).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from piezohyd_gym.agents.evaluation.rollout import Rollout
from piezohyd_gym.agents.evaluation.stats import iqm, window_rmse
from piezohyd_gym.envs.config import VIOLATIONS as VIOLATION_NAMES

__all__ = [
    "DEFAULT_SEED",
    "DEFAULT_EPISODES",
    "AMBIENT_BINS_PA",
    "SETTLE_TIME_S",
    "SETTLE_STEPS",
    "VIOLATION_NAMES",
    "controller_metrics",
]

DEFAULT_SEED = 10_000  # base seed of the benchmark's held-out episodes
DEFAULT_EPISODES = 100
AMBIENT_BINS_PA = (0.0, 230e3, 460e3, 690e3)
#: [s] start-up window: every episode starts at rest at 0 V, valve fully open, ambient
#: unknown; the headline metric is the RMSE after it (the settled window)
SETTLE_TIME_S = 2e-3
SETTLE_STEPS = 100  # SETTLE_TIME_S at the default dt of 20 us


def _bin_label(lo: float, hi: float) -> str:
    return f"{lo / 1e3:.0f}_{hi / 1e3:.0f}kPa"


def _cvar10(per_episode: np.ndarray) -> float:
    """Mean of the worst 10 % (at least one) of per-episode values (NaN left out)."""
    v = np.sort(per_episode[np.isfinite(per_episode)])[::-1]
    if v.size == 0:
        return float("nan")
    return float(v[: max(1, int(math.ceil(0.1 * v.size)))].mean())


def controller_metrics(
    ro: Rollout, bins: Sequence[float] = AMBIENT_BINS_PA, settle_steps: int = SETTLE_STEPS
) -> dict[str, float]:
    """The benchmark metrics of one controller's rollout (see the module docstring).

    ``settle_steps``: length of the start-up window; ``rmse_settled`` is the RMSE over the
    steps after it (the headline), ``rmse_startup`` over the steps before it.
    """
    err = ro.error[ro.active]
    ep_rmse = ro.episode_rmse()
    ep_settled, rmse_settled = window_rmse(ro.error, ro.active, settle_steps)
    _, rmse_startup = window_rmse(ro.error, ro.active, 0, settle_steps)
    row: dict[str, float] = {
        "rmse_settled": rmse_settled,
        "rmse_startup": rmse_startup,
        "cvar10_settled_rmse": _cvar10(ep_settled),
        "iqm_settled_rmse": iqm(ep_settled[np.isfinite(ep_settled)]) if np.isfinite(ep_settled).any() else float("nan"),
        "rmse": float(np.sqrt(np.mean(err**2))),
        "mae": float(np.mean(np.abs(err))),
        "worst10_rmse": _cvar10(ep_rmse),
        "max_abs_error": float(np.max(np.abs(err))),
        "mean_episode_rmse": float(ep_rmse.mean()),
        "violations": int(ro.terminated.sum()),
        "violation_rate": float(ro.terminated.mean()),
    }
    for name in VIOLATION_NAMES:
        row[f"viol_{name}"] = int(sum(name in v for v in ro.violations))
    row["effort_mean_abs_dv_v"] = float(np.mean(np.abs(ro.dv[ro.active])))
    row["rms_voltage_v"] = float(np.sqrt(np.mean(ro.voltage[ro.active] ** 2)))
    row["mean_return"] = float(ro.returns.mean())
    amb = ro.ambient
    for j, (lo, hi) in enumerate(zip(bins[:-1], bins[1:])):
        last = j == len(bins) - 2
        sel = (amb >= lo) & ((amb <= hi) if last else (amb < hi))
        if sel.any():
            e = ro.error[:, sel][ro.active[:, sel]]
            row[f"rmse_{_bin_label(lo, hi)}"] = float(np.sqrt(np.mean(e**2)))
        else:
            row[f"rmse_{_bin_label(lo, hi)}"] = float("nan")
    row["n_episodes"] = ro.n_episodes
    row["steps"] = int(ro.active.sum())
    n_calls = max(1, int(ro.length.max()))
    row["predict_ms_per_step"] = 1e3 * ro.predict_s / n_calls
    return row
