"""Generalization: every controller on conditions outside the training distribution.

The benchmark's episodes (:mod:`piezohyd_gym.agents.benchmark.run`) come from the training
distribution: ambient 0-690 kPa, pulse trains of 100-1000 Hz, 1000 steps.  Here each
controller -- as it is, built for and trained on that distribution -- runs a few episodes
of each condition of :data:`CONDITIONS`, on seeds of their own: the block
:data:`SEED_BLOCK` (20 000-29 999), disjoint from training (``s + i`` for a training seed
``s`` < 10 000 with at most a few dozen sub-envs), tuning (0-63), the benchmark (10 000+,
100 episodes) and the training-time evaluations (1 000 000+).  Each condition has its own
base seed in that block, 1000 apart.

**The table is data.**  A condition is one :class:`Condition` entry: a name, a one-line
description, its base seed, env keyword arguments, an episode-length factor and an
optional user target (``reset(options={"target": ...})``).  A condition whose env keyword
the current :class:`~piezohyd_gym.envs.config.EnvConfig` does not know is skipped with a
message naming the keyword; to add one, append an entry.

A controller that cannot run a condition is shown as ``n/a`` with the reason: the cached
oracle replays only the episodes it was stored for; an SB3 model whose observation size
differs from the condition's env.

Cost: :data:`EPISODES` episodes per condition in one batch (2 in quick mode), about 6 s
per condition of 1000 steps for the 12 shipped controllers on 2 cores.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from piezohyd_gym.agents.benchmark.progress import Progress
from piezohyd_gym.agents.controllers.oracle import OracleCacheMismatch
from piezohyd_gym.agents.evaluation.metrics import SETTLE_TIME_S, controller_metrics
from piezohyd_gym.agents.evaluation.rollout import acting_observation_shape, make_eval_env, rollout, torch_single_thread
from piezohyd_gym.envs.config import DEFAULT_MAX_EPISODE_STEPS, EnvConfig

__all__ = [
    "SEED_BLOCK",
    "EPISODES",
    "QUICK_EPISODES",
    "Condition",
    "CONDITIONS",
    "GeneralizationResult",
    "run_generalization",
    "sine_targets",
    "step_targets",
]

#: seeds of the generalization episodes: each condition's base seed lies in this block
SEED_BLOCK = (20_000, 29_999)
EPISODES = 8  # per condition
QUICK_EPISODES = 2
#: the metrics kept per controller x condition (from :func:`controller_metrics`)
METRICS = ("rmse_settled", "rmse_startup", "rmse", "cvar10_settled_rmse", "violations", "effort_mean_abs_dv_v")

TargetFn = Callable[[np.random.Generator, int, int, float], np.ndarray]


def sine_targets(rng: np.random.Generator, n: int, n_samples: int, dt: float) -> np.ndarray:
    """Sines instead of pulse trains: frequency log-uniform on 100-1000 Hz (the training band),
    mean opening uniform on 0.4-0.6, amplitude 0.2-0.4, random phase. ``(n, n_samples)``."""
    t = np.arange(n_samples) * dt
    f = np.exp(rng.uniform(np.log(100.0), np.log(1000.0), size=(n, 1)))
    mean = rng.uniform(0.4, 0.6, size=(n, 1))
    amp = rng.uniform(0.2, 0.4, size=(n, 1))
    phase = rng.uniform(0.0, 2 * np.pi, size=(n, 1))
    return np.clip(mean + amp * np.sin(2 * np.pi * f * t + phase), 0.0, 1.0)


def step_targets(rng: np.random.Generator, n: int, n_samples: int, dt: float) -> np.ndarray:
    """Random steps: levels uniform on [0, 1], each held 1-5 ms, with sharp edges (the pulse
    trains' edges are raised cosines). ``(n, n_samples)``."""
    out = np.empty((n, n_samples))
    lo, hi = (max(1, int(round(s / dt))) for s in (1e-3, 5e-3))
    for i in range(n):
        k = 0
        while k < n_samples:
            hold = int(rng.integers(lo, hi + 1))
            out[i, k : k + hold] = rng.uniform(0.0, 1.0)
            k += hold
    return out


@dataclass(frozen=True)
class Condition:
    """One generalization condition (a row of :data:`CONDITIONS`).

    ``env_kwargs``: keyword arguments of ``PiezoHydraulic-v0`` (over the benchmark's);
    ``steps_factor``: the episode length in multiples of the benchmark's; ``target``: a
    user target ``f(rng, n, n_samples, dt) -> (n, n_samples)`` openings, passed as
    ``reset(options={"target": ...})``, drawn from ``numpy.random.default_rng([seed, 1])``
    (``None``: the env's own pulse trains).  Episode ``i`` is seeded ``seed + i``; the ambient
    pressure, unless fixed, is stratified over the condition's ``ambient_range``.
    """

    name: str
    doc: str
    seed: int
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    steps_factor: int = 1
    target: TargetFn | None = None

    def missing_keywords(self) -> list[str]:
        """Env keywords of this condition that the current env does not have."""
        known = set(EnvConfig.field_names())
        return [k for k in self.env_kwargs if k not in known]


#: the conditions, in table order; each base seed in :data:`SEED_BLOCK`, 1000 apart
CONDITIONS: tuple[Condition, ...] = (
    Condition(
        "ambient_0.69-1.2MPa",
        "ambient pressure uniform on 690-1200 kPa (above the training range)",
        20_000,
        {"ambient_range": (690e3, 1.2e6)},
    ),
    Condition(
        "ambient_1.2MPa",
        "ambient pressure fixed at 1.2 MPa (1.7x the highest training value)",
        21_000,
        {"ambient_pressure": 1.2e6},
    ),
    Condition(
        "freq_20-100Hz",
        "pulse trains of 20-100 Hz (training: 100-1000 Hz)",
        22_000,
        {"target_frequency_range": (20.0, 100.0)},
    ),
    Condition(
        "freq_1-2.5kHz",
        "pulse trains of 1000-2500 Hz (training: 100-1000 Hz)",
        23_000,
        {"target_frequency_range": (1000.0, 2500.0)},
    ),
    Condition(
        "sines", "sines of 100-1000 Hz, mean 0.4-0.6, amplitude 0.2-0.4 (user targets)", 24_000, target=sine_targets
    ),
    Condition(
        "steps",
        "random steps, levels uniform on [0, 1], held 1-5 ms, sharp edges (user targets)",
        25_000,
        target=step_targets,
    ),
    Condition(
        "long_3x",
        "episodes 3x the benchmark's length (3000 steps, 60 ms, in the full run), training distribution",
        26_000,
        steps_factor=3,
    ),
    # the benchmark's robustness column: per-actuator plant parameters drawn from the documented
    # preset (piezohyd_gym.envs.randomization.PRESETS["robust"]), ambient as in training
    Condition(
        "robust",
        'per-actuator plant parameters randomized (randomize="robust": free air, oil volume, membrane, coercive field, damping, seat gap)',
        27_000,
        {"randomize": "robust"},
    ),
)


@dataclass
class GeneralizationResult:
    """``rows``: one per controller x condition run (``status`` ``"ok"`` or ``"n/a"`` with a
    ``note``); ``skipped``: ``{condition: why}`` for conditions not run; ``wall_s``."""

    rows: list[dict[str, Any]]
    skipped: dict[str, str]
    conditions: list[Condition]
    episodes: int
    wall_s: float


def _obs_shape(ctrl: Any) -> tuple[int, ...] | None:
    model = getattr(ctrl, "model", None)
    space = getattr(model, "observation_space", None)
    return None if space is None else tuple(space.shape)


def run_generalization(
    controllers: Mapping[str, Any],
    conditions: Sequence[Condition] = CONDITIONS,
    *,
    quick: bool = False,
    episodes: int | None = None,
    base_env_kwargs: Mapping[str, Any] | None = None,
    verbose: bool = False,
) -> GeneralizationResult:
    """Run every controller on every condition (see the module docstring).

    ``base_env_kwargs``: the benchmark's env keyword arguments (its ``max_episode_steps``
    is the length a ``steps_factor`` multiplies); ``episodes`` per condition (default
    :data:`EPISODES`, quick :data:`QUICK_EPISODES`).  ``verbose``: a line per condition, and
    a progress bar over conditions x controllers on a terminal.
    """
    t0 = time.perf_counter()
    n = int(episodes if episodes is not None else (QUICK_EPISODES if quick else EPISODES))
    base = dict(base_env_kwargs or {})
    base_steps = int(base.get("max_episode_steps", DEFAULT_MAX_EPISODE_STEPS))
    rows: list[dict[str, Any]] = []
    skipped: dict[str, str] = {}
    ran: list[Condition] = []
    with Progress(len(conditions) * len(controllers), "generalization", enabled=verbose) as progress:
        for cond in conditions:
            if not (SEED_BLOCK[0] <= cond.seed and cond.seed + n - 1 <= SEED_BLOCK[1]):
                raise ValueError(f"condition {cond.name!r}: seeds {cond.seed}+ outside the block {SEED_BLOCK}")
            missing = cond.missing_keywords()
            if missing:
                skipped[cond.name] = (
                    f"PiezoHydraulic-v0 has no keyword {', '.join(map(repr, missing))} yet "
                    "(the condition runs once the env has it)"
                )
                progress.write(f"  generalization {cond.name}: skipped, {skipped[cond.name]}")
                progress.step(n=len(controllers))
                continue
            kwargs = {**base, **dict(cond.env_kwargs), "max_episode_steps": base_steps * int(cond.steps_factor)}
            cfg = EnvConfig.from_kwargs(kwargs)
            options = None
            if cond.target is not None:
                tgt = cond.target(np.random.default_rng([cond.seed, 1]), n, cfg.n_target_samples, cfg.dt)
                options = {"target": np.asarray(tgt, float)}
            env = make_eval_env(n, kwargs)
            settle = int(round(SETTLE_TIME_S / cfg.dt))
            ran.append(cond)
            tc = time.perf_counter()
            for name, ctrl in controllers.items():
                progress.describe(f"{cond.name}: {name}")
                row: dict[str, Any] = {
                    "controller": name,
                    "condition": cond.name,
                    "seed": cond.seed,
                    "episodes": n,
                    "steps": cfg.max_episode_steps,
                    "status": "ok",
                    "note": "",
                }
                shape = _obs_shape(ctrl)
                acting = None if shape is None else acting_observation_shape(ctrl, kwargs)
                if shape is not None and shape != acting:
                    row.update(status="n/a", note=f"observes {shape}, the condition's env gives {acting}")
                else:
                    try:
                        with torch_single_thread():
                            ro = rollout(ctrl, n, cond.seed, env=env, reset_options=options)
                    except OracleCacheMismatch:
                        row.update(
                            status="n/a",
                            note="the oracle replays stored runs, made for the benchmark's episodes only "
                            "(live it costs ~2 ms per env-step: `agents.oracle.OracleMPC`)",
                        )
                    else:
                        m = controller_metrics(ro, settle_steps=settle)
                        row.update({k: m[k] for k in METRICS})
                rows.append(row)
                progress.step()
            env.close()
            progress.write(
                f"  generalization {cond.name}: {len(controllers)} controllers x {n} episodes of "
                f"{cfg.max_episode_steps} steps ({time.perf_counter() - tc:.1f} s)"
            )
    return GeneralizationResult(rows, skipped, ran, n, time.perf_counter() - t0)


# ------------------------------------------------------------------------ tables
def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.4f}"
    return str(v)


def csv_rows(
    res: GeneralizationResult,
    reference: Sequence[Mapping[str, Any]] = (),
    *,
    reference_seed: int | None = None,
    reference_steps: int | None = None,
) -> list[dict[str, Any]]:
    """Long-form rows for ``generalization.csv``: the reference rows (the benchmark's rows,
    condition ``in_distribution``) first, then every controller x condition."""
    out = [
        {
            "controller": r["controller"],
            "condition": "in_distribution",
            "status": "ok",
            "seed": reference_seed,
            "episodes": r.get("n_episodes"),
            "steps": reference_steps,
            "note": "the benchmark's episodes",
            **{k: r.get(k) for k in METRICS},
        }
        for r in reference
    ]
    return out + [dict(r) for r in res.rows]


CSV_COLUMNS = ("controller", "condition", "status", *METRICS, "seed", "episodes", "steps", "note")


def markdown(
    res: GeneralizationResult, order: Sequence[str], reference: Mapping[str, float], reference_label: str
) -> list[str]:
    """The section of ``benchmark.md``: settled RMSE per controller (rows, in ``order``) x
    condition (columns), the reference column first; ``n/a`` cells with footnotes."""
    conds = res.conditions
    notes: dict[str, int] = {}
    cell = {(r["controller"], r["condition"]): r for r in res.rows}
    head = ["controller", reference_label] + [f"`{c.name}`" for c in conds]
    lines = [
        "## Generalization: outside the training distribution",
        "",
        f"Settled RMSE (after the first {SETTLE_TIME_S * 1e3:g} ms) of each controller, as built and trained, on "
        f"{res.episodes} episodes per condition, on seeds of their own (block {SEED_BLOCK[0]}-{SEED_BLOCK[1]}: "
        "disjoint from training, tuning and the benchmark's). The first column is the benchmark's (the training "
        "distribution, its own episodes); `(k viol.)`: episodes ended by a physical limit. "
        f"{res.episodes} episodes per cell: read the large differences, not the last digits. "
        "`generalization.csv` has every metric.",
        "",
        "| " + " | ".join(head) + " |",
        "|---|" + "---:|" * (len(head) - 1),
    ]
    for name in order:
        cells = [name, _fmt(reference.get(name, float("nan")))]
        for c in conds:
            r = cell.get((name, c.name))
            if r is None:
                cells.append("")
            elif r["status"] != "ok":
                k = notes.setdefault(r["note"], len(notes) + 1)
                cells.append(f"n/a [{k}]")
            else:
                v = _fmt(r["rmse_settled"])
                cells.append(v + (f" ({r['violations']} viol.)" if r["violations"] else ""))
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for note, k in notes.items():
        lines.append(f"[{k}] n/a: {note}.")
    if notes:
        lines.append("")
    lines += [
        "Conditions (`piezohyd_gym.agents.benchmark.generalization.CONDITIONS`):",
        "",
        "| condition | what | episode seeds | steps | env keywords / targets |",
        "|---|---|---|---:|---|",
    ]
    steps = {r["condition"]: r["steps"] for r in res.rows}
    for c in conds:
        kw = ", ".join(f"`{k}={v!r}`" for k, v in c.env_kwargs.items())
        tgt = f"user targets `{c.target.__name__}`" if c.target is not None else ""
        what = "; ".join(
            x for x in (kw, tgt, f"`max_episode_steps` x{c.steps_factor}" if c.steps_factor != 1 else "") if x
        )
        lines.append(
            f"| `{c.name}` | {c.doc} | {c.seed}-{c.seed + res.episodes - 1} | {steps.get(c.name, '')} | "
            f"{what or 'defaults'} |"
        )
    for name, why in res.skipped.items():
        lines.append(f"| `{name}` | skipped: {why} | | | |")
    lines.append("")
    return lines
