"""What a controller's settled error is made of: edges, plateaus, offsets, ambient.

For each controller's rollout on a track's test set the settled window (after the start-up)
is split into

* **edges**: the ``edge_steps`` steps after each change of the target (default 15, 0.3 ms:
  where the membrane rings and the valve swings);
* **plateaus**: the other steps, and of them the **offset**: the RMS over plateaus of each
  plateau's mean error (what an integrator removes), and the **ripple**: the rest;
* **ambient bins**: the settled RMSE per ambient-pressure band (``AMBIENT_BINS_PA``).

The squared errors add: ``settled^2 = share_edges settled^2 + share_plateaus settled^2``,
``plateau^2 = offset^2 + ripple^2`` (both weighted by steps).

    python -m piezohyd_gym.agents.benchmark.error_parts --track deploy --out results/tracks/deploy/error_parts.md

runs the track's classical controllers, its shipped learned models (``results/models/<track>/``)
and the oracle's cached rollout on the test set, and writes the table.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from piezohyd_gym._atomic import atomic_write_text
from piezohyd_gym.agents.evaluation.metrics import AMBIENT_BINS_PA, SETTLE_STEPS
from piezohyd_gym.agents.evaluation.rollout import Rollout

__all__ = ["EDGE_STEPS", "error_parts", "main"]

#: steps after a target change counted as its edge (0.3 ms at 20 us)
EDGE_STEPS = 15


def error_parts(ro: Rollout, settle: int = SETTLE_STEPS, edge_steps: int = EDGE_STEPS) -> dict[str, float]:
    """The parts of ``ro``'s settled error (module docstring): RMS values and the edges' share of
    the squared error."""
    err, tgt = ro.error, ro.target
    T, n = err.shape
    win = ro.active & (np.arange(T)[:, None] >= settle)
    change = np.zeros((T, n), bool)
    change[1:] = np.abs(np.diff(np.nan_to_num(tgt), axis=0)) > 1e-12
    last = np.full(n, -(10**9))
    since = np.empty((T, n), np.int64)
    for t in range(T):
        last = np.where(change[t], t, last)
        since[t] = t - last
    edge = since < edge_steps
    sq = np.where(win, err, 0.0) ** 2

    def rms(mask):
        k = (win & mask).sum()
        return float(np.sqrt(sq[mask].sum() / k)) if k else float("nan")

    plateau = win & ~edge
    segment = np.cumsum(change, axis=0)  # plateau ids per episode
    means, weights = [], []
    for i in range(n):
        rows = np.flatnonzero(plateau[:, i])
        if rows.size:
            ids, inv, counts = np.unique(segment[rows, i], return_inverse=True, return_counts=True)
            m = np.bincount(inv, weights=err[rows, i]) / counts
            means.append(m)
            weights.append(counts)
    m, w = (np.concatenate(means), np.concatenate(weights)) if means else (np.zeros(1), np.zeros(1))
    offset = float(np.sqrt((w * m**2).sum() / max(w.sum(), 1)))
    plat = rms(~edge)
    out = {
        "settled": rms(np.ones_like(win)),
        "edges": rms(edge),
        "plateaus": plat,
        "offset": offset,
        "ripple": float(np.sqrt(max(plat**2 - offset**2, 0.0))),
        "edge_share": float(sq[edge].sum() / max(sq.sum(), 1e-300)),
        "edge_steps_share": float((win & edge).sum() / max(win.sum(), 1)),
    }
    amb = np.asarray(ro.ambient)
    for lo, hi in zip(AMBIENT_BINS_PA[:-1], AMBIENT_BINS_PA[1:]):
        cols = (amb >= lo) & (amb < hi if hi < AMBIENT_BINS_PA[-1] else amb <= hi)
        out[f"ambient_{lo / 1e3:.0f}_{hi / 1e3:.0f}kPa"] = rms(np.broadcast_to(cols[None, :], win.shape))
    return out


def _table(parts: Mapping[str, Mapping[str, float]], track: str, command: str) -> str:
    keys = [k for k in next(iter(parts.values())) if k.startswith("ambient_")]
    head = ["controller", "settled", "edges", "plateaus", "offset", "ripple", "edge share of sq. error"] + [
        k.removeprefix("ambient_").replace("_", "-") for k in keys
    ]
    lines = [
        f"# What the settled error is made of: track {track}",
        "",
        f"Regenerate: `{command}`",
        "",
        f"Edges: the {EDGE_STEPS} steps after each target change ({EDGE_STEPS * 20} us); plateaus: the rest; "
        "offset: RMS of each plateau's mean error; ripple: the rest of the plateau error. "
        "Settled window, test set; RMS of the opening error.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for name, p in sorted(parts.items(), key=lambda kv: kv[1]["settled"]):
        vals = [p["settled"], p["edges"], p["plateaus"], p["offset"], p["ripple"]]
        cells = [f"{v:.4f}" for v in vals] + [f"{p['edge_share']:.2f}"] + [f"{p[k]:.4f}" for k in keys]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    share = next(iter(parts.values()))["edge_steps_share"]
    lines += ["", f"Edges are {share:.0%} of the settled steps."]
    return "\n".join(lines) + "\n"


def run(track_name: str, out: Path | None, models: Path | None = None) -> dict[str, Any]:
    from piezohyd_gym.agents.benchmark.track_run import ORACLE, oracle_rollout, track_controllers, track_models_dir
    from piezohyd_gym.agents.evaluation.rollout import rollout, torch_single_thread
    from piezohyd_gym.agents.evaluation.tracks import load_track

    tr = load_track(track_name)
    block = tr.block("test")
    steps = tr.config().max_episode_steps
    ctrls = dict(track_controllers(tr))
    folder = models
    if folder is None:
        folder = track_models_dir(tr.name)
    if folder is not None:
        from piezohyd_gym.agents.benchmark.run import sb3_controllers

        ctrls.update(sb3_controllers(folder, dict(tr.make_kwargs)))  # as the benchmark loads them
    parts: dict[str, dict[str, float]] = {}
    for name, c in ctrls.items():
        if name in ("zero_action", "constant_voltage", "feedforward"):
            continue  # far behind: their parts say little
        env = tr.make_vec(block.count)
        with torch_single_thread():
            parts[name] = error_parts(rollout(c, block.count, block.first, env=env))
        env.close()
    ro, _ = oracle_rollout(tr, block.first, block.count, steps, None, read_dirs=(Path("results") / "oracle",))
    parts[ORACLE] = error_parts(ro)
    cmd = f"python -m piezohyd_gym.agents.benchmark.error_parts --track {tr.name}" + (
        f" --out {out.as_posix()}" if out else ""
    )
    text = _table(parts, tr.name, cmd)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out, text)
    print(text)
    return parts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m piezohyd_gym.agents.benchmark.error_parts", description=__doc__)
    ap.add_argument("--track", default="deploy", help="track (default %(default)s)")
    ap.add_argument("--out", type=Path, default=None, help="markdown file to write")
    ap.add_argument("--models", type=Path, default=None, help="folder of models (default: the track's shipped ones)")
    a = ap.parse_args(argv)
    run(a.track, a.out, a.models)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
