"""The benchmark's figures: episode traces, error against ambient pressure, learning curves.

matplotlib is imported inside :func:`_figure` (an optional heavy dependency: the tables need
none of it).
"""

from __future__ import annotations

import csv
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from piezohyd_gym._atomic import atomic_savefig
from piezohyd_gym.agents.evaluation.metrics import AMBIENT_BINS_PA
from piezohyd_gym.agents.evaluation.rollout import Rollout

__all__ = ["SEED_RE", "groups", "plot_traces", "plot_error_vs_ambient", "read_learning_curves", "plot_learning_curves"]

#: a model's name, ``<algo>_s<seed>`` (the rows that :func:`groups` puts together)
SEED_RE = re.compile(r"^(?P<group>.+)_s(?P<seed>\d+)$")


def groups(names: Sequence[str]) -> dict[str, list[str]]:
    """``ppo_s0, ppo_s1 -> {"ppo": [...]}``; names without a seed suffix are their own group."""
    out: dict[str, list[str]] = {}
    for n in names:
        m = SEED_RE.match(n)
        out.setdefault(m.group("group") if m else n, []).append(n)
    return out


def _figure(w: float, h: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def plot_traces(
    rollouts: dict[str, Rollout], names: Sequence[str], dt: float, path: Path, n_show: int = 3
) -> list[int]:
    """Opening vs target of the same ``n_show`` episodes (low/mid/high ambient), controllers side by side."""
    ro0 = rollouts[names[0]]
    amb = ro0.ambient
    lo, hi = float(amb.min()), float(amb.max())
    n_show = min(n_show, len(amb))  # a benchmark of fewer episodes shows them all
    picks: list[int] = []
    for q in np.linspace(1 / 6, 5 / 6, n_show) if n_show > 1 else [0.5]:
        order = np.argsort(np.abs(amb - (lo + q * (hi - lo))))
        picks.append(int(next(i for i in order if i not in picks)))
    ncol = len(names)
    fig = _figure(2.6 * ncol + 0.8, 2.0 * len(picks) + 0.6)
    axes = fig.subplots(len(picks), ncol, sharex=True, sharey=True, squeeze=False)
    for c, name in enumerate(names):
        ro = rollouts[name]
        for r, ep in enumerate(picks):
            ax = axes[r][c]
            n = int(ro.length[ep])
            t = np.arange(1, n + 1) * dt * 1e3
            ax.plot(t, ro.target[:n, ep], color="0.2", lw=1.0, ls="--", label="target")
            ax.plot(t, ro.opening[:n, ep], color=f"C{c}", lw=1.0, label="opening")
            e = ro.error[:n, ep]
            title = f"P0 {ro.ambient[ep] / 1e3:.0f} kPa, RMSE {np.sqrt(np.mean(e**2)):.3f}"
            if ro.terminated[ep]:
                title += f"\nterminated: {', '.join(ro.violations[ep])}"
            ax.set_title(title, fontsize=8)
            ax.set_ylim(-0.05, 1.05)
            if r == 0:
                ax.text(0.5, 1.28, name, transform=ax.transAxes, ha="center", fontsize=10, weight="bold")
            if r == len(picks) - 1:
                ax.set_xlabel("time [ms]")
            if c == 0:
                ax.set_ylabel(f"episode {ep}\nopening [-]")
    axes[0][0].legend(fontsize=7, loc="lower right")
    atomic_savefig(fig, path, dpi=110)
    return picks


def plot_error_vs_ambient(
    rollouts: dict[str, Rollout], rows: list[dict[str, Any]], path: Path, bins: Sequence[float] = AMBIENT_BINS_PA
) -> None:
    """Per-episode RMSE against the ambient pressure; seeds of one algorithm averaged per episode."""
    fig = _figure(7.5, 4.5)
    ax = fig.subplots()
    names = [r["controller"] for r in rows]
    edges = np.linspace(bins[0], bins[-1], 7)
    for i, (g, members) in enumerate(groups(names).items()):
        ep = np.mean([rollouts[m].episode_rmse() for m in members], axis=0)
        amb = rollouts[members[0]].ambient / 1e3
        label = g if len(members) == 1 else f"{g} (mean of {len(members)} seeds)"
        ax.scatter(amb, ep, s=10, alpha=0.45, color=f"C{i}")
        centers, means = [], []
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = (amb >= lo / 1e3) & (amb <= hi / 1e3)
            if sel.any():
                centers.append(0.5 * (lo + hi) / 1e3)
                means.append(ep[sel].mean())
        ax.plot(centers, means, color=f"C{i}", lw=1.8, marker="o", ms=3, label=label)
    for b in bins[1:-1]:
        ax.axvline(b / 1e3, color="0.7", lw=0.8, ls=":")
    ax.set_xlabel("ambient pressure P0 [kPa]")
    ax.set_ylabel("episode RMSE of the opening [-]")
    ax.set_title("Tracking error against the (unobserved) ambient pressure\n(dots: episodes, lines: binned means)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    atomic_savefig(fig, path, dpi=110)


def read_learning_curves(curves_dir: Path) -> dict[str, dict[int, dict[str, np.ndarray]]]:
    """``{algo: {seed: {column: array}}}`` from ``<algo>_s<seed>.csv`` files."""
    out: dict[str, dict[int, dict[str, np.ndarray]]] = {}
    for p in sorted(Path(curves_dir).glob("*.csv")):
        m = SEED_RE.match(p.stem)
        if not m:
            continue
        with open(p, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
        if not rows:
            continue
        cols = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
        out.setdefault(m.group("group"), {})[int(m.group("seed"))] = cols
    return out


def plot_learning_curves(curves_dir: Path, path: Path, references: Mapping[str, float] | None = None) -> dict[str, int]:
    """Mean and min-max spread over seeds of the evaluation return and RMSE, per algorithm."""
    curves = read_learning_curves(curves_dir)
    fig = _figure(11, 4.2)
    ax_r, ax_e = fig.subplots(1, 2)
    for i, (algo, seeds) in enumerate(sorted(curves.items())):
        t_end = min(c["timesteps"].max() for c in seeds.values())
        grid = np.unique(np.concatenate([c["timesteps"] for c in seeds.values()]))
        grid = grid[grid <= t_end]
        for ax, col in ((ax_r, "mean_reward"), (ax_e, "rmse")):
            ys = np.array([np.interp(grid, c["timesteps"], c[col]) for c in seeds.values()])
            ax.plot(
                grid,
                ys.mean(axis=0),
                color=f"C{i}",
                lw=1.8,
                label=f"{algo.upper()} ({len(seeds)} seed{'s' if len(seeds) > 1 else ''})",
            )
            if len(seeds) > 1:
                ax.fill_between(grid, ys.min(axis=0), ys.max(axis=0), color=f"C{i}", alpha=0.2, lw=0)
    for j, (name, v) in enumerate((references or {}).items()):
        ax_e.axhline(v, color=f"C{len(curves) + j}", ls="--", lw=1.2, label=f"{name} (benchmark set)")
    if not curves:
        for ax in (ax_r, ax_e):
            ax.text(0.5, 0.5, f"no learning curves in\n{curves_dir}", ha="center", va="center", transform=ax.transAxes)
    ax_r.set_ylabel("mean evaluation return")
    ax_e.set_ylabel("evaluation RMSE of the opening [-]")
    for ax in (ax_r, ax_e):
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle("Learning curves: mean over seeds, shaded min-max (fixed held-out evaluation episodes)")
    atomic_savefig(fig, path, dpi=110)
    return {a: len(s) for a, s in curves.items()}


#: the benchmark's set of files, replaced as one set in ``<results>/benchmark/``
