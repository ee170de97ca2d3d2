"""The control benchmark: every controller on the same seeded held-out episodes.

::

    piezohyd benchmark                 # shipped models + classical controllers -> ./results/benchmark/
    piezohyd benchmark --quick         # 8 short episodes (seconds) -> ./results/quick/benchmark/
    piezohyd benchmark --retrain       # retrain every algo/seed from scratch first (long)

Held-out episodes: ``n_episodes`` (default 100) run as one batch on the native vector
env; episode ``i`` is seeded ``seed + i`` (default base 10 000: disjoint from the
training envs, seeded ``s + i`` for a training seed ``s``, and from the evaluation
episodes during training, base 1 000 000) and gets an ambient pressure from
:func:`piezohyd_gym.agents.evaluation.rollout.stratified_ambient` -- uniform on 0-690 kPa, stratified so every
pressure bin has its share of episodes.  Every controller sees exactly these episodes.

Metrics per controller (``results/benchmark/benchmark.csv``, one row each):

* ``rmse_settled`` -- the headline: RMS of ``opening - target`` over the settled window,
  the steps after the first :data:`SETTLE_TIME_S` (2 ms) of every episode (each starts at
  rest at 0 V, valve fully open, ambient unknown); ``rmse_startup`` over the window before;
  ``cvar10_settled_rmse`` -- the mean per-episode settled RMSE of the worst 10 % episodes;
  ``iqm_settled_rmse`` -- the interquartile mean of the per-episode settled RMSE;
* ``rmse`` -- RMS of ``opening - target`` over all steps of all episodes; ``mae`` its mean
  absolute value; ``max_abs_error``;
* ``worst10_rmse`` -- mean of the per-episode RMSE over the worst 10 % of episodes;
* ``violations`` / ``violation_rate`` -- episodes ended by a physical limit, and
  ``viol_<name>`` per limit (an episode cut short by a limit is scored on its steps
  until then);
* ``effort_mean_abs_dv_v`` -- mean |dV| per step [V]; ``rms_voltage_v`` -- RMS voltage [V];
* ``mean_return`` -- mean undiscounted episode return;
* ``rmse_<lo>_<hi>kPa`` -- RMSE by ambient-pressure bin;
* ``predict_ms_per_step`` -- the controller's time per batched ``predict`` call.

Over training seeds (``<algo>_s<seed>`` models), ``benchmark.md`` reports the per-seed
settled RMSE, the IQM with a 95 % stratified-bootstrap interval, the probability of
improvement over the best classical controller, and the ratio of the seeds' mean settled RMSE
to feedforward + PI's with a paired bootstrap interval over the episodes (:func:`seed_statistics`).

Files, in ``<results>/benchmark/``, replaced as one set (written into a temporary
folder that then replaces the old one: an interrupted run leaves the old set or the new
one): ``benchmark.csv``, ``benchmark_episodes.csv`` (per-episode RMSE, ambient,
violations), ``benchmark.md`` (tables, the command, the plots), ``benchmark_traces.png``,
``benchmark_error_vs_ambient.png`` and ``learning_curves.png`` (from the models'
``learning_curves/<algo>_s<seed>.csv``, written by ``piezohyd train``); with
``generalization`` (the CLI's default, not with ``--quick``) also ``generalization.csv``:
every controller on the conditions outside the training distribution of
:mod:`piezohyd_gym.agents.benchmark.generalization`, tabled in ``benchmark.md`` beside the
in-distribution settled RMSE.  ``benchmark.md`` also has the training budget of each SB3
model (:func:`training_budget`, from its ``.json``); a model whose recorded env config
differs from the current env's, or that has none, gets one warning naming it
(:func:`warn_env_mismatch`).

A controller is any object with SB3's ``predict`` (:class:`piezohyd_gym.agents.evaluation.protocol.Controller`);
:func:`run_benchmark` takes a ``{name: controller}`` dict, so your own controller runs
through the same benchmark::

    from piezohyd_gym.agents.benchmark.run import run_benchmark, default_controllers
    ctrls = default_controllers()
    ctrls["mine"] = MyController()
    run_benchmark(ctrls)
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import re
import shlex
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from piezohyd_gym._atomic import atomic_dir, atomic_savefig, atomic_write_text
from piezohyd_gym.agents.evaluation.metrics import (
    AMBIENT_BINS_PA,
    DEFAULT_EPISODES,
    DEFAULT_SEED,
    SETTLE_STEPS,
    SETTLE_TIME_S,
    VIOLATION_NAMES,
    controller_metrics,
)
from piezohyd_gym.agents.evaluation.rollout import Rollout, make_eval_env, rollout, torch_single_thread
from piezohyd_gym.agents.evaluation.stats import (
    iqm,
    paired_rmse_ratio,
    probability_of_improvement,
    rmse_from_sums,
    stratified_bootstrap_ci,
    window_rmse,
    window_sums,
)

__all__ = [
    "DEFAULT_SEED",
    "AMBIENT_BINS_PA",
    "BenchmarkResult",
    "default_controllers",
    "controller_metrics",
    "run_benchmark",
    "add_benchmark_arguments",
    "main",
]

QUICK_EPISODES = 8
QUICK_STEPS = 200
_SEED_RE = re.compile(r"^(?P<group>.+)_s(?P<seed>\d+)$")


# ------------------------------------------------------------------ controllers
def classical_controllers(env_config: Any) -> dict[str, Any]:
    """The classical controllers of :mod:`piezohyd_gym.agents.controllers.classical`, built for ``env_config``,
    and the oracle's stored run where there is one for this config.

    The references first (``zero_action``: hold 0 V; ``constant_voltage``: the best constant
    voltage for 207 kPa), then the linear feedforward, feedforward + PI, the
    inverse-hysteresis feedforward + PI and the feedforward + disturbance observer, each
    with the gains of ``configs/classical.toml`` (``python -m piezohyd_gym.agents.controllers.gains``,
    training seeds only).  ``oracle_mpc``: the cached oracle
    (:class:`piezohyd_gym.agents.controllers.oracle.CachedOracle`, an upper reference that sees the true
    state, ambient and targets; its kind is ``oracle``, never "the best classical
    controller") when ``./results/oracle/`` holds a cache made for this env
    config (``python -m piezohyd_gym.agents.controllers.oracle``); it replays only the episodes it
    was made for; on other episodes (``--seed``, ``--episodes``) the benchmark leaves its row
    out with a warning.  ``PIEZOHYD_ORACLE=0`` leaves it out always.
    """
    import os

    from piezohyd_gym.agents.controllers import classical as ctl

    out: dict[str, Any] = {}
    for cls, default in ((ctl.ZeroAction, "zero_action"), (ctl.ConstantVoltage, "constant_voltage"),
                         (ctl.LinearFeedforward, "feedforward"), (ctl.FeedforwardPI, "feedforward_pi"),
                         (ctl.InverseFeedforwardPI, "inverse_ff_pi"), (ctl.InverseFeedforwardDOB, "inverse_ff_dob")):
        c = cls.from_env_config(env_config)
        name = getattr(c, "name", None)
        out[name if isinstance(name, str) and name else default] = c
    if os.environ.get("PIEZOHYD_ORACLE", "1").strip() not in ("0", "false", "no", "off"):
        from piezohyd_gym.agents.controllers.oracle import CachedOracle, find_cache

        caches = find_cache(env_config)
        if caches:
            out["oracle_mpc"] = CachedOracle(caches)
    return out


def sb3_controllers(models_dir: Path, env_kwargs: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Every ``models_dir/*.zip`` (algo from the prefix), with its VecNormalize statistics.

    A model whose observation shape differs from the benchmark env's (``env_kwargs``) as its
    own ``env_wrapper`` wraps it (an observation wrapper such as ``TrackingErrorFilter`` adds
    entries) is refused, ``ValueError`` naming it.
    """
    from piezohyd_gym.agents.evaluation.rollout import acting_observation_shape
    from piezohyd_gym.agents.rl.models import load_sb3_controller

    out: dict[str, Any] = {}
    for path in sorted(Path(models_dir).glob("*.zip")):
        ctrl = load_sb3_controller(path)
        shape = tuple(ctrl.model.observation_space.shape)
        expected = acting_observation_shape(ctrl, env_kwargs)
        if shape != expected:
            via = f" through its env_wrapper {ctrl.env_wrapper}" if ctrl.env_wrapper is not None else ""
            raise ValueError(
                f"{path}: the model expects observations of shape {shape}, the benchmark env gives "
                f"{expected}{via} (trained with other env_kwargs?)"
            )
        out[path.stem] = ctrl
        warn_env_mismatch(path.stem, getattr(ctrl, "metadata", {}), path.with_suffix(".json").name)
    return out


class ModelEnvWarning(UserWarning):
    """A model trained on another env config than the current code builds (or not known)."""


def warn_env_mismatch(name: str, meta: Mapping[str, Any], source: str = "its .json") -> list[str] | None:
    """Warn, in one line naming the model, when its stored env config differs from the
    current env's (:func:`piezohyd_gym.agents.rl.provenance.env_config_mismatch`) or when it
    has no record to check; returns the differences (``None``: no record)."""
    from piezohyd_gym.agents.rl.provenance import env_config_mismatch

    diff = env_config_mismatch(meta)
    if diff is None:
        warnings.warn(f"{name}: model predates the env-config record ({source} has no env_config): "
                      "cannot check it was trained on the current env; retrain", ModelEnvWarning, stacklevel=3)
    elif diff:
        warnings.warn(f"{name}: trained on another env config than the current env ({'; '.join(diff)}); retrain",
                      ModelEnvWarning, stacklevel=3)
    return diff


def default_controllers(
    env_kwargs: Mapping[str, Any] | None = None,
    models_dir: Path | str | None = None,
    classical: bool = True,
    sb3: bool = True,
) -> dict[str, Any]:
    """Classical controllers (for the benchmark env's config) plus every SB3 model of ``models_dir``.

    ``models_dir=None``: the shipped models (package data; ``results/models`` in the project).
    A ``models_dir`` that does not exist raises; ``sb3=False`` loads no model.
    """
    from piezohyd_gym.envs.config import EnvConfig
    from piezohyd_gym.package_data import shipped_models_dir

    cfg = EnvConfig.from_kwargs(dict(env_kwargs or {}))
    out: dict[str, Any] = {}
    if classical:
        out.update(classical_controllers(cfg))
    if sb3:
        d = shipped_models_dir() if models_dir is None else Path(models_dir)
        if not d.is_dir():
            raise FileNotFoundError(f"models folder {str(d)!r} does not exist")
        out.update(sb3_controllers(d, env_kwargs))
    return out


def _kind(ctrl: Any) -> str:
    from piezohyd_gym.agents.rl.models import NormalizedPolicy

    if isinstance(ctrl, NormalizedPolicy):
        return "sb3"
    mod = type(ctrl).__module__
    if mod.startswith("stable_baselines3"):
        return "sb3"
    if mod == "piezohyd_gym.agents.controllers.classical":
        return "classical"
    if mod == "piezohyd_gym.agents.controllers.oracle":
        return "oracle"  # sees the true state, ambient and targets: an upper reference, never "classical"
    return "user"


# ---------------------------------------------------------------------- metrics
# ---------------------------------------------------------------------- results
@dataclass
class BenchmarkResult:
    rows: list[dict[str, Any]]  # one per controller, sorted by rmse
    rollouts: dict[str, Rollout]
    files: dict[str, Path]
    wall_s: float
    generalization: Any = None  # a generalization.GeneralizationResult when run
    training: list[dict[str, Any]] | None = None  # training_budget() of the SB3 models


def _csv_text(rows: list[dict[str, Any]], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{r[k]:.6g}" if isinstance(r.get(k), float) else r.get(k)) for k in columns})
    return buf.getvalue()


def _md_table(rows: list[dict[str, Any]], cols: Sequence[tuple[str, str]]) -> str:
    head = "| " + " | ".join(h for _, h in cols) + " |"
    sep = "|" + "|".join("---" if i == 0 else "---:" for i in range(len(cols))) + "|"
    lines = [head, sep]
    for r in rows:
        cells = []
        for k, _ in cols:
            v = r.get(k)
            if isinstance(v, float):
                cells.append("-" if math.isnan(v) else (f"{v:.4f}" if abs(v) < 100 else f"{v:.1f}"))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _groups(names: Sequence[str]) -> dict[str, list[str]]:
    """``ppo_s0, ppo_s1 -> {"ppo": [...]}``; names without a seed suffix are their own group."""
    out: dict[str, list[str]] = {}
    for n in names:
        m = _SEED_RE.match(n)
        out.setdefault(m.group("group") if m else n, []).append(n)
    return out


def _representatives(rows: list[dict[str, Any]]) -> list[str]:
    """One controller per group: the best seed (lowest rmse) of each trained algorithm."""
    rmse = {r["controller"]: r["rmse_settled"] for r in rows}
    reps = []
    for g, members in _groups([r["controller"] for r in rows]).items():
        reps.append(min(members, key=lambda n: rmse[n]))
    order = {r["controller"]: i for i, r in enumerate(rows)}
    return sorted(reps, key=lambda n: order[n])


# ------------------------------------------------------------------------ plots
def _figure(w: float, h: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def plot_traces(rollouts: dict[str, Rollout], names: Sequence[str], dt: float, path: Path, n_show: int = 3) -> list[int]:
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


def plot_error_vs_ambient(rollouts: dict[str, Rollout], rows: list[dict[str, Any]], path: Path,
                          bins: Sequence[float] = AMBIENT_BINS_PA) -> None:
    """Per-episode RMSE against the ambient pressure; seeds of one algorithm averaged per episode."""
    fig = _figure(7.5, 4.5)
    ax = fig.subplots()
    names = [r["controller"] for r in rows]
    edges = np.linspace(bins[0], bins[-1], 7)
    for i, (g, members) in enumerate(_groups(names).items()):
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
        m = _SEED_RE.match(p.stem)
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
            ax.plot(grid, ys.mean(axis=0), color=f"C{i}", lw=1.8, label=f"{algo.upper()} ({len(seeds)} seed{'s' if len(seeds) > 1 else ''})")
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


# ------------------------------------------------------------------------- main
def _default_curves(models_dir: Path | None) -> Path:
    """Learning curves that go with ``models_dir``: the shipped ones, or ``<models>/../learning_curves``."""
    from piezohyd_gym.package_data import shipped_curves_dir

    return shipped_curves_dir() if models_dir is None else Path(models_dir).parent / "learning_curves"


def run_benchmark(
    controllers: Mapping[str, Any] | None = None,
    n_episodes: int | None = None,
    seed: int = DEFAULT_SEED,
    out_dir: Path | str = "results",
    quick: bool = False,
    env_kwargs: Mapping[str, Any] | None = None,
    curves_dir: Path | None = None,
    command: str | None = None,
    verbose: bool = False,
    generalization: bool | Sequence[Any] = False,
) -> BenchmarkResult:
    """Evaluate ``controllers`` (``{name: obj with predict}``; default :func:`default_controllers`).

    ``quick``: ``QUICK_EPISODES`` episodes of ``QUICK_STEPS`` steps (unless ``n_episodes`` /
    ``env_kwargs["max_episode_steps"]`` say otherwise).  The files go into
    ``out_dir/benchmark/`` (:data:`BENCHMARK_FILES`), replacing the previous set as one
    set; ``curves_dir`` (default: the shipped learning curves) feeds the learning-curve plot.
    ``generalization``: also run every controller on the conditions outside the training
    distribution (``True``: :data:`piezohyd_gym.agents.benchmark.generalization.CONDITIONS`, or a
    sequence of :class:`~piezohyd_gym.agents.benchmark.generalization.Condition`), into
    ``generalization.csv`` and a table of ``benchmark.md``.
    Returns the rows (sorted by ``rmse``), the rollouts and the files written.
    """
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    env_kwargs = dict(env_kwargs or {})
    if quick:
        env_kwargs.setdefault("max_episode_steps", QUICK_STEPS)
    n = int(n_episodes if n_episodes is not None else (QUICK_EPISODES if quick else DEFAULT_EPISODES))
    if controllers is None:
        controllers = default_controllers(env_kwargs)
    if not controllers:
        raise ValueError("no controllers to benchmark")
    for name, c in controllers.items():
        if not callable(getattr(c, "predict", None)):
            raise TypeError(f"controller {name!r} ({type(c).__name__}) has no predict(observation, state, episode_start, deterministic)")
    env = make_eval_env(n, env_kwargs)
    cfg = env.unwrapped.config
    settle = int(round(SETTLE_TIME_S / cfg.dt))
    rollouts: dict[str, Rollout] = {}
    rows: list[dict[str, Any]] = []
    from piezohyd_gym.agents.controllers.oracle import OracleCacheMismatch

    for name, ctrl in controllers.items():
        try:
            with torch_single_thread():
                ro = rollout(ctrl, n, seed, env=env)
        except OracleCacheMismatch as exc:  # a stored oracle run made for other episodes
            warnings.warn(f"{name} left out: {exc}", stacklevel=2)
            print(f"  {name:24s} left out: {str(exc).split(':')[0]}", flush=True)
            continue
        rollouts[name] = ro
        row = {"controller": name, "kind": _kind(ctrl), **controller_metrics(ro, settle_steps=settle)}
        rows.append(row)
        if verbose:
            print(f"  {name:24s} settled rmse {row['rmse_settled']:.4f}  rmse {row['rmse']:.4f}  "
                  f"violations {row['violations']}  ({ro.wall_s:.1f} s)", flush=True)
    env.close()
    rows.sort(key=lambda r: (r["rmse_settled"] if np.isfinite(r["rmse_settled"]) else np.inf))

    gen = None
    if generalization:
        from piezohyd_gym.agents.benchmark.generalization import CONDITIONS, run_generalization

        conds = CONDITIONS if generalization is True else list(generalization)
        gen = run_generalization(controllers, conds, quick=quick, base_env_kwargs=env_kwargs, verbose=verbose)
        if verbose:
            print(f"  generalization: {len(gen.conditions)} conditions in {gen.wall_s:.1f} s", flush=True)
    training = training_budget(controllers)
    files = _write_outputs(
        rows, rollouts, cfg, out_dir, n=n, seed=seed, quick=quick, env_kwargs=env_kwargs, gen=gen, training=training,
        curves_dir=Path(curves_dir) if curves_dir else _default_curves(None),
        command=command or ("piezohyd benchmark" + (" --quick" if quick else "")),
    )
    return BenchmarkResult(rows=rows, rollouts=rollouts, files=files, wall_s=time.perf_counter() - t0,
                           generalization=gen, training=training)


#: the benchmark's set of files, replaced as one set in ``<results>/benchmark/``
BENCHMARK_FILES = {
    "csv": "benchmark.csv",
    "episodes": "benchmark_episodes.csv",
    "md": "benchmark.md",
    "traces": "benchmark_traces.png",
    "ambient": "benchmark_error_vs_ambient.png",
    "curves": "learning_curves.png",
}
#: written into the same set when the generalization conditions run
GENERALIZATION_FILE = "generalization.csv"


def _write_outputs(rows, rollouts, cfg, out_dir: Path, *, n, seed, quick, env_kwargs, curves_dir, command,
                   gen=None, training=()) -> dict[str, Path]:
    """Write the set into ``out_dir/benchmark/``: all of it or (on any error) none of it."""
    final = out_dir / "benchmark"
    names = dict(BENCHMARK_FILES, **({"generalization": GENERALIZATION_FILE} if gen is not None else {}))
    files = {k: final / v for k, v in names.items()}
    columns = ["controller", "kind"] + [k for k in rows[0] if k not in ("controller", "kind")]
    # per-episode table
    ep_rows = []
    for r in rows:
        ro = rollouts[r["controller"]]
        er = ro.episode_rmse()
        es = window_rmse(ro.error, ro.active, int(round(SETTLE_TIME_S / cfg.dt)))[0]
        for i in range(ro.n_episodes):
            ep_rows.append({
                "controller": r["controller"], "episode": i, "seed": int(ro.seeds[i]),
                "ambient_kpa": float(ro.ambient[i] / 1e3), "rmse_settled": float(es[i]), "rmse": float(er[i]),
                "length": int(ro.length[i]),
                "return": float(ro.returns[i]), "violations": ";".join(ro.violations[i]),
            })
    reps = _representatives(rows)
    with atomic_dir(final) as tmp:
        at = {k: tmp / v for k, v in names.items()}
        picks = plot_traces(rollouts, reps, cfg.dt, at["traces"])
        plot_error_vs_ambient(rollouts, rows, at["ambient"])
        refs = {} if quick else {r["controller"]: r["rmse"] for r in rows if r["kind"] == "classical"}
        n_curves = plot_learning_curves(curves_dir, at["curves"], refs)
        atomic_write_text(at["episodes"], _csv_text(ep_rows, list(ep_rows[0])))
        atomic_write_text(at["md"], _markdown(rows, rollouts, cfg, n=n, seed=seed, quick=quick, env_kwargs=env_kwargs,
                                              command=command, picks=picks, reps=reps, n_curves=n_curves, files=files,
                                              out_dir=final, gen=gen, training=training))
        if gen is not None:
            from piezohyd_gym.agents.benchmark.generalization import CSV_COLUMNS, csv_rows

            g_rows = csv_rows(gen, rows, reference_seed=seed, reference_steps=cfg.max_episode_steps)
            atomic_write_text(at["generalization"], _csv_text(g_rows, CSV_COLUMNS))
        atomic_write_text(at["csv"], _csv_text(rows, columns))
    return files


#: the reference of the seed table's ratio column: the linear controller with feedback that the
#: learned agents are measured against (the issue's "below FF + PI")
RATIO_REFERENCE = "feedforward_pi"


def seed_statistics(rows, rollouts, settle_steps: int) -> list[dict[str, Any]]:
    """Per trained algorithm (``<algo>_s<seed>`` groups): per-seed settled RMSE, the IQM of the
    per-episode settled RMSE over seeds x episodes with its 95 % stratified-bootstrap interval,
    the probability that a seed beats the best classical controller on an episode, and the
    ratio of the seeds' mean settled RMSE to :data:`RATIO_REFERENCE`'s with a 95 % paired
    bootstrap interval over the episodes (NaN without that controller)."""
    kinds = {r["controller"]: r["kind"] for r in rows}
    sums = {name: window_sums(ro.error, ro.active, settle_steps) for name, ro in rollouts.items()}
    settled = {name: rmse_from_sums(*sq_cnt)[0] for name, sq_cnt in sums.items()}
    ref = RATIO_REFERENCE if RATIO_REFERENCE in sums else None
    classical = [r for r in rows if r["kind"] == "classical"]
    best_cl = min(classical, key=lambda r: r["rmse_settled"])["controller"] if classical else None
    out = []
    for g, members in _groups([r["controller"] for r in rows]).items():
        if not all(_SEED_RE.match(m) for m in members) or kinds[members[0]] == "classical":
            continue
        members = sorted(members, key=lambda m: int(_SEED_RE.match(m).group("seed")))
        scores = np.stack([settled[m] for m in members])  # (seeds, episodes)
        by = {r["controller"]: r for r in rows}
        lo, hi = stratified_bootstrap_ci(scores)
        out.append({
            "algorithm": g,
            "seeds": len(members),
            "per_seed": {int(_SEED_RE.match(m).group("seed")): by[m]["rmse_settled"] for m in members},
            "iqm": iqm(scores), "ci_low": lo, "ci_high": hi,
            "p_improvement": (probability_of_improvement(scores, settled[best_cl][None]) if best_cl else float("nan")),
            "versus": best_cl,
            **_ratio_to(ref, members, sums),
        })
    return out


def _ratio_to(ref: str | None, members: Sequence[str], sums: Mapping[str, tuple]) -> dict[str, Any]:
    if ref is None:
        return {"ratio_to": None, "ratio": float("nan"), "ratio_low": float("nan"), "ratio_high": float("nan")}
    sq = np.stack([sums[m][0] for m in members])
    cnt = np.stack([sums[m][1] for m in members])
    r, lo, hi = paired_rmse_ratio(sq, cnt, *sums[ref])
    return {"ratio_to": ref, "ratio": r, "ratio_low": lo, "ratio_high": hi}


def training_budget(controllers: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per SB3 model, from its ``.json`` (written by ``piezohyd train``): algorithm, seed,
    training steps, wall time, steps/s, sub-envs, machine, torch threads, code version and
    whether its env config matches the current env.  ``None`` where the json lacks a field
    (models trained before it was recorded)."""
    from piezohyd_gym.agents.rl.provenance import env_config_mismatch

    out = []
    for name, ctrl in controllers.items():
        if _kind(ctrl) != "sb3":
            continue
        meta = getattr(ctrl, "metadata", None) or {}
        m = _SEED_RE.match(name)
        steps, wall = meta.get("num_timesteps"), meta.get("wall_time_s")
        mach = meta.get("machine")
        machine = (f"{mach.get('cpu')}, {mach.get('cores')} cores ({mach.get('usable_cores')} usable), "
                   f"{mach.get('platform')}") if isinstance(mach, dict) else None
        commit = meta.get("git_commit")
        code = None
        if meta.get("package_version") or commit:
            code = f"{meta.get('package_version') or '?'}" + (f" @ {commit[:10]}" if commit else "") + (
                " (dirty)" if meta.get("git_dirty") else "")
        diff = env_config_mismatch(meta)
        out.append({
            "model": name,
            "algorithm": meta.get("algo") or (m.group("group") if m else None),
            "seed": meta.get("seed", int(m.group("seed")) if m else None),
            "steps": steps,
            "wall_time_s": wall,
            "steps_per_s": steps / wall if steps and wall else None,
            "resumed_from": meta.get("resumed_from"),
            "n_envs": meta.get("n_envs"),
            "machine": machine,
            "torch_threads": meta.get("torch_threads"),
            "code": code,
            "env_check": ("not recorded" if diff is None else "matches the current env" if not diff
                          else "differs: " + ", ".join(d.split(":", 1)[0] for d in diff)),
        })
    return out


def training_markdown(training: Sequence[Mapping[str, Any]]) -> list[str]:
    """The "Training budget" section of ``benchmark.md`` (nothing without SB3 models)."""
    if not training:
        return []

    def cell(v: Any, fmt: str = "{}") -> str:
        return "not recorded" if v is None else fmt.format(v)

    lines = [
        "## Training budget",
        "",
        "From each model's `.json` (`piezohyd train`): environment steps, wall time of the training (summed over "
        "resumed sessions), steps per second, the machine and torch threads of the run, the code version, and "
        "whether the env config it recorded is the one the current code builds from its config's `env_kwargs` "
        "(`piezohyd_gym.agents.rl.provenance`; \"not recorded\": the model predates the record, retrain to check).",
        "",
        "| model | algorithm | seed | training steps | sub-envs | wall time | steps/s | machine | torch threads | code "
        "| env config |",
        "|---|---|---:|---:|---:|---:|---:|---|---:|---|---|",
    ]
    for t in training:
        wall = t["wall_time_s"]
        wall_txt = "not recorded" if wall is None else (f"{wall:.0f} s" if wall < 600 else f"{wall / 60:.1f} min")
        if t.get("resumed_from") is not None and wall is not None:
            wall_txt += f" (resumed at {t['resumed_from']})"
        lines.append(
            f"| {t['model']} | {cell(t['algorithm'])} | {cell(t['seed'])} | {cell(t['steps'], '{:,}')} | "
            f"{cell(t['n_envs'])} | {wall_txt} | {cell(t['steps_per_s'], '{:,.0f}')} | {cell(t['machine'])} | "
            f"{cell(t['torch_threads'])} | {cell(t['code'])} | {t['env_check']} |")
    return lines + [""]


def _seed_statistics(rows, rollouts, settle) -> list[str]:
    stats = seed_statistics(rows, rollouts, settle)
    if not stats:
        return []
    vs = stats[0]["versus"]
    ref = stats[0]["ratio_to"]
    ratio_head = f" settled RMSE / {ref}'s [95 % CI] |" if ref else ""
    ratio_text = (f" Last column: the seeds' mean settled RMSE over {ref}'s on the same episodes, with a 95 % "
                  "paired bootstrap interval (episodes resampled, the same draw for both, 2000 resamples; "
                  "`stats.paired_rmse_ratio`): below 1 with the interval's top below 1 is better than "
                  f"{ref} beyond the choice of episodes.") if ref else ""
    lines = [
        "## Statistics over training seeds",
        "",
        "Per-episode settled RMSE of every seed on every episode: the interquartile mean (IQM) over seeds x "
        "episodes with a 95 % stratified-bootstrap interval (seeds resampled within each episode, 2000 "
        f"resamples), and the probability of improvement P(seed's episode RMSE < {vs}'s), the best classical "
        "controller here (`piezohyd_gym.agents.evaluation.stats`)." + ratio_text,
        "",
        "| algorithm | seeds | settled RMSE per seed | IQM | 95 % CI | P(improvement) |" + ratio_head,
        "|---|---:|---|---:|---|---:|" + ("---|" if ratio_head else ""),
    ]
    for s in stats:
        per = ", ".join(f"s{k}: {v:.4f}" for k, v in s["per_seed"].items())
        ratio = f" {s['ratio']:.3f} [{s['ratio_low']:.3f}, {s['ratio_high']:.3f}] |" if ratio_head else ""
        lines.append(f"| {s['algorithm']} | {s['seeds']} | {per} | {s['iqm']:.4f} | "
                     f"[{s['ci_low']:.4f}, {s['ci_high']:.4f}] | {s['p_improvement']:.3f} |" + ratio)
    return lines + [""]


def _markdown(rows, rollouts, cfg, *, n, seed, quick, env_kwargs, command, picks, reps, n_curves, files, out_dir,
              gen=None, training=()) -> str:
    bins = [k for k in rows[0] if k.startswith("rmse_") and k.endswith("kPa")]
    amb = next(iter(rollouts.values())).ambient
    counts = []
    for lo, hi in zip(AMBIENT_BINS_PA[:-1], AMBIENT_BINS_PA[1:]):
        last = hi == AMBIENT_BINS_PA[-1]
        counts.append(int(((amb >= lo) & ((amb <= hi) if last else (amb < hi))).sum()))
    main_cols = [
        ("controller", "controller"), ("kind", "kind"), ("rmse_settled", "settled RMSE"),
        ("rmse_startup", "start-up RMSE"), ("rmse", "RMSE (whole)"),
        ("cvar10_settled_rmse", "worst 10 % settled"), ("iqm_settled_rmse", "IQM episode settled"), ("mae", "MAE"),
        ("worst10_rmse", "worst 10 % RMSE"), ("max_abs_error", "max abs err"),
        ("violations", "violations"), ("effort_mean_abs_dv_v", "mean abs dV [V]"),
        ("rms_voltage_v", "RMS voltage [V]"), ("mean_return", "mean return"),
        ("predict_ms_per_step", "predict [ms/step]"),
    ]
    bin_cols = [("controller", "controller")] + [
        (k, f"{k[5:-3].replace('_', '-')} kPa ({c} ep.)") for k, c in zip(bins, counts)
    ]
    viol_rows = [r for r in rows if r["violations"]]
    settle = int(round(SETTLE_TIME_S / cfg.dt))
    kw = ", ".join(f"{k}={v!r}" for k, v in env_kwargs.items()) or "defaults"
    lines = [
        "# Control benchmark: tracking pulsed microjet openings under ambient-pressure randomization",
        "",
        f"{n} held-out episodes of {cfg.max_episode_steps} steps ({cfg.max_episode_steps * cfg.dt * 1e3:.0f} ms), "
        f"episode seeds {seed}-{seed + n - 1}, ambient pressure uniform on "
        f"{cfg.ambient_range[0] / 1e3:.0f}-{cfg.ambient_range[1] / 1e3:.0f} kPa (stratified, not observed), "
        f"env keyword arguments: {kw}. Every controller runs the same episodes (one batch on the native vector env)."
        + (" **Quick mode** (a smoke run: not comparable with the full benchmark)." if quick else ""),
        "",
        "Regenerate with:",
        "",
        "```",
        command,
        "```",
        "",
        "## Results (sorted by the settled RMSE)",
        "",
        f"Errors are `opening - target`. **Settled RMSE** (the headline): over the steps after the first "
        f"{SETTLE_TIME_S * 1e3:g} ms ({settle} steps) of every episode; **start-up RMSE**: over those first steps "
        "(every episode starts at rest at 0 V, valve fully open, ambient unknown); RMSE (whole) / MAE / max: over "
        "all steps; worst 10 % settled / worst 10 % RMSE: mean of the per-episode (settled / whole) RMSE over the "
        "worst 10 % of episodes (CVaR); IQM episode settled: interquartile mean of the per-episode settled RMSE; violations: episodes ended by a physical limit; effort: mean |dV| per "
        "step and RMS voltage.",
        "",
        _md_table(rows, main_cols),
        "",
        "## RMSE (whole episode) by ambient-pressure bin",
        "",
        _md_table(rows, bin_cols),
        "",
    ]
    lines += _seed_statistics(rows, rollouts, settle)
    if gen is not None:
        from piezohyd_gym.agents.benchmark.generalization import markdown as generalization_markdown

        lines += generalization_markdown(gen, [r["controller"] for r in rows] + [
            c for c in dict.fromkeys(g["controller"] for g in gen.rows) if c not in rollouts],
            {r["controller"]: r["rmse_settled"] for r in rows}, f"in distribution ({n} ep.)")
    lines += training_markdown(training)
    if viol_rows:
        lines += ["## Limit violations by name", "",
                  _md_table(viol_rows, [("controller", "controller")] + [(f"viol_{v}", v) for v in VIOLATION_NAMES]), ""]

    def rel(p: Path) -> str:
        try:
            return p.relative_to(out_dir).as_posix()
        except ValueError:
            return p.as_posix()

    curves_txt = ", ".join(f"{a.upper()}: {k} seed{'s' if k > 1 else ''}" for a, k in sorted(n_curves.items())) or "none found"
    lines += [
        "## Plots",
        "",
        f"Tracking traces (episodes {', '.join(map(str, picks))}; best seed of each trained algorithm):",
        "",
        f"![traces]({rel(files['traces'])})",
        "",
        "Per-episode RMSE against the ambient pressure:",
        "",
        f"![error vs ambient]({rel(files['ambient'])})",
        "",
        f"Learning curves ({curves_txt}):",
        "",
        f"![learning curves]({rel(files['curves'])})",
        "",
    ]
    return "\n".join(lines)


# -------------------------------------------------------------------------- CLI
def add_benchmark_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--models", type=Path, default=None,
                   help="folder of SB3 models <algo>_s<seed>.zip (default: the shipped models)")
    p.add_argument("--no-models", dest="sb3", action="store_false", help="benchmark no SB3 model")
    p.add_argument("--results", "--out", dest="results", type=Path, default=None,
                   help="results folder; the set goes into <results>/benchmark/ (default ./results, "
                   "with --quick ./results/quick)")
    p.add_argument("--episodes", type=int, default=None, help=f"held-out episodes (default {DEFAULT_EPISODES}, quick {QUICK_EPISODES})")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"base seed of the episodes (default {DEFAULT_SEED})")
    p.add_argument("--quick", action="store_true", help=f"{QUICK_EPISODES} episodes of {QUICK_STEPS} steps (seconds)")
    p.add_argument("--no-classical", dest="classical", action="store_false", help="skip the classical controllers")
    p.add_argument("--curves", type=Path, default=None,
                   help="learning-curve CSVs (default: those of the models, <models>/../learning_curves)")
    p.add_argument("--generalization", action=argparse.BooleanOptionalAction, default=None,
                   help="also run every controller on the conditions outside the training distribution "
                   "(piezohyd_gym.agents.benchmark.generalization.CONDITIONS, ~1 min; generalization.csv and a table in "
                   "benchmark.md); default on, off with --quick")
    p.add_argument("--retrain", action="store_true",
                   help="first train every --algos x --seeds from scratch into <results>/models (long)")
    p.add_argument("--algos", nargs="+", default=None,
                   help="algorithms for --retrain (default: ppo sac td3, those with a shipped config)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="training seeds for --retrain (default 0 1 2)")
    p.add_argument("--runs", type=Path, default=Path("runs"),
                   help="root of the run folders for --retrain (default ./runs; <runs>/<algo>_s<seed>)")
    p.add_argument("--retrain-timesteps", type=lambda s: int(float(s)), default=None,
                   help="override n_timesteps of the configs for --retrain")


def _command(a: argparse.Namespace) -> str:
    """The command line that regenerates this benchmark (without retraining)."""

    def path(p: Path) -> str:
        p = Path(p)
        return shlex.quote(p.as_posix() if not p.is_absolute() else str(p))

    parts = ["piezohyd benchmark"]
    if a.quick:
        parts.append("--quick")
    if a.episodes is not None:
        parts.append(f"--episodes {a.episodes}")
    if a.seed != DEFAULT_SEED:
        parts.append(f"--seed {a.seed}")
    if a.models is not None:
        parts.append(f"--models {path(a.models)}")
    if not a.sb3:
        parts.append("--no-models")
    if a.results is not None:
        parts.append(f"--results {path(a.results)}")
    if a.curves is not None:
        parts.append(f"--curves {path(a.curves)}")
    if not a.classical:
        parts.append("--no-classical")
    if a.generalization is not None and a.generalization == a.quick:  # not the default
        parts.append("--generalization" if a.generalization else "--no-generalization")
    return " ".join(parts)


def run_from_namespace(a: argparse.Namespace, argv: Sequence[str] | None = None) -> int:
    from piezohyd_gym.package_data import default_results_dir, shipped_config

    results = a.results if a.results is not None else default_results_dir(a.quick)
    models = a.models
    if a.retrain:
        from piezohyd_gym.agents.rl.train import TrainArgs, train

        models = models if models is not None else results / "models"
        curves = a.curves or models.parent / "learning_curves"
        algos = a.algos or ["ppo", "sac", "td3"]
        for algo in algos:
            shipped_config(f"{algo}.yml")  # a clear error before hours of training
        for algo in algos:
            for s in a.seeds:
                print(f"training {algo} seed {s} from scratch ...", flush=True)
                res = train(TrainArgs(algo=algo, seed=s, total_timesteps=a.retrain_timesteps, resume=False,
                                      log_dir=a.runs / f"{algo}_s{s}", model_out=models / f"{algo}_s{s}.zip",
                                      curve_out=curves / f"{algo}_s{s}.csv", progress_bar=sys.stdout.isatty()))
                print(f"  {res.num_timesteps} steps in {res.wall_s:.0f} s", flush=True)
    curves = a.curves or _default_curves(models)
    env_kwargs = {"max_episode_steps": QUICK_STEPS} if a.quick else {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ModelEnvWarning)
        ctrls = default_controllers(env_kwargs, models, classical=a.classical, sb3=a.sb3)
    for w in caught:  # one line each, naming the model
        if issubclass(w.category, ModelEnvWarning):
            print(f"warning: {w.message}", file=sys.stderr, flush=True)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    generalization = (not a.quick) if a.generalization is None else a.generalization
    command = _command(a)
    print(f"benchmarking {len(ctrls)} controllers: {', '.join(ctrls)}", flush=True)
    res = run_benchmark(ctrls, n_episodes=a.episodes, seed=a.seed, out_dir=results, quick=a.quick,
                        env_kwargs=env_kwargs, curves_dir=curves, command=command, verbose=True,
                        generalization=generalization)
    print(f"wrote {results / 'benchmark'}/ ({', '.join(p.name for p in res.files.values())}) in {res.wall_s:.1f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m piezohyd_gym.agents.benchmark.run", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_benchmark_arguments(p)
    argv = sys.argv[1:] if argv is None else argv
    return run_from_namespace(p.parse_args(argv), argv)


if __name__ == "__main__":
    sys.exit(main())
