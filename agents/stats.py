"""Statistics of the benchmark: settled-window errors and aggregates over training seeds.

* :func:`window_rmse` -- RMS error over a window of steps (the settled window after the
  start-up transient, or the start-up window itself), per episode and overall.
* :func:`iqm` -- the interquartile mean (mean of the middle 50 %; Agarwal et al., 2021,
  "Deep RL at the edge of the statistical precipice", the aggregate rliable reports).
* :func:`stratified_bootstrap_ci` -- a percentile interval of a statistic of a
  ``(runs, tasks)`` score matrix, resampling the runs (training seeds) independently
  within each task (held-out episode), as rliable's ``get_interval_estimates`` does.
* :func:`probability_of_improvement` -- ``P(X < Y)`` for lower-is-better scores, the
  Mann-Whitney statistic per task averaged over tasks (rliable's
  ``probability_of_improvement`` with the sign flipped for errors).

Why not rliable itself: rliable 1.2.0 ships only as an sdist, and its pinned dependency
``arch<8`` fails to import against current pandas (``TypeError: deprecate_kwarg() missing
1 required positional argument``); the three estimators it would give us are a few lines
of NumPy each, tested here against known data (``tests/test_stats.py``).
"""

from __future__ import annotations

import numpy as np
from scipy import stats as sps

__all__ = ["window_rmse", "iqm", "stratified_bootstrap_ci", "probability_of_improvement"]


def window_rmse(error: np.ndarray, active: np.ndarray, start: int, stop: int | None = None) -> tuple[np.ndarray, float]:
    """RMS of ``error`` (T, N) over steps ``start <= t < stop`` where ``active``.

    Returns ``(per-episode RMSE (N,), overall RMSE)``; an episode with no active step in
    the window gets NaN (it is left out of the overall value).
    """
    t = np.arange(error.shape[0])[:, None]
    sel = active & (t >= start) & ((t < stop) if stop is not None else True)
    sq = np.where(sel, error**2, 0.0)
    cnt = sel.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_ep = np.sqrt(sq.sum(axis=0) / cnt)
    per_ep = np.where(cnt > 0, per_ep, np.nan)
    total = float(np.sqrt(sq.sum() / cnt.sum())) if cnt.sum() else float("nan")
    return per_ep, total


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of all entries (the 25 % trimmed mean)."""
    return float(sps.trim_mean(np.asarray(scores, float).ravel(), 0.25))


def stratified_bootstrap_ci(
    scores: np.ndarray, statistic=iqm, reps: int = 2000, confidence: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """Percentile interval of ``statistic`` of ``scores`` (runs, tasks), runs resampled per task."""
    s = np.asarray(scores, float)
    if s.ndim != 2 or s.shape[0] < 1:
        raise ValueError(f"scores must have shape (runs, tasks), got {s.shape}")
    n_runs, n_tasks = s.shape
    rng = np.random.default_rng(seed)
    cols = np.arange(n_tasks)
    est = np.empty(reps)
    for b in range(reps):
        idx = rng.integers(0, n_runs, size=(n_runs, n_tasks))
        est[b] = statistic(s[idx, cols])
    a = 0.5 * (1.0 - confidence)
    lo, hi = np.quantile(est, [a, 1.0 - a])
    return float(lo), float(hi)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """``P(X < Y)`` (ties count 1/2) of lower-is-better scores ``x`` (m, tasks), ``y`` (n, tasks)."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must be (runs, tasks) with the same tasks, got {x.shape} and {y.shape}")
    less = (x[:, None, :] < y[None, :, :]).mean(axis=(0, 1))
    ties = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(less + 0.5 * ties))
