"""One track's table: every controller and the live oracle on the track's frozen test set.

::

    piezohyd benchmark                          # the ideal and deploy tracks -> ./runs/tracks/<track>/
    piezohyd benchmark --track deploy --quick   # 8 episodes of 200 steps -> ./results/quick/tracks/deploy/
    piezohyd benchmark --update-reference       # -> ./results/tracks/<track>/, scorecards and leaderboard

(the command line is :mod:`piezohyd_gym.cli.benchmark`; the tracks are
:mod:`piezohyd_gym.agents.evaluation.tracks`; ``--track legacy_v0`` is the first rounds'
benchmark, :mod:`piezohyd_gym.agents.benchmark.run`).

Every controller runs the same episodes: the track's ``test`` block (or ``test-extended``),
episode ``i`` seeded ``first + i``, the ambient pressure stratified over the track's range.
The controllers are the classical ones with the track's own gains (``configs/<gains>``,
``piezohyd gains --track <name>``, training seeds only), any given models, and the **oracle**
(:class:`~piezohyd_gym.agents.controllers.oracle.OracleMPC`, run live through the batched
core, every episode at once: it sees the true plant, state, ambient and future targets, and is
labelled so).  Its rollout is cached by the content hash of (the env's fingerprint, the track
file, the seeds and steps, the oracle's settings and source), :func:`oracle_key`; a table
without it (``--no-oracle``, or a failure) names the missing row and why, never drops it.

Headline metrics per controller (:func:`headline`): the settled RMSE, its ratio to the track's
reference classical controller with the paired 95 % interval over the episodes, the share of
the reference-to-oracle gap closed ``(ref - x) / (ref - oracle)`` with its paired interval, the
worst 10 % of episodes (mean settled RMSE) and the start-up RMSE.  Each controller gets a
scorecard (:mod:`piezohyd_gym.agents.benchmark.scorecard`).
"""

from __future__ import annotations

import hashlib
import inspect
import json
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from piezohyd_gym._atomic import atomic_write_text
from piezohyd_gym.agents.benchmark.report import _csv_text, seed_statistics
from piezohyd_gym.agents.benchmark.run import QUICK_EPISODES, QUICK_STEPS, classical_controllers, controller_kind
from piezohyd_gym.agents.benchmark.scorecard import scorecard, write_scorecard
from piezohyd_gym.agents.controllers import oracle as oracle_module
from piezohyd_gym.agents.evaluation.metrics import SETTLE_TIME_S, controller_metrics
from piezohyd_gym.agents.evaluation.rollout import Rollout, load_rollout, rollout, save_rollout, torch_single_thread
from piezohyd_gym.agents.evaluation.stats import paired_gap_closed, paired_rmse_ratio, window_sums
from piezohyd_gym.agents.evaluation.tracks import Track, load_track

__all__ = [
    "ORACLE",
    "TrackResult",
    "track_controllers",
    "oracle_key",
    "oracle_rollout",
    "headline",
    "run_track",
    "PENDING_RL",
    "APPROACHES",
    "pending_approaches",
    "track_models_dir",
]

#: the oracle's row name
ORACLE = "oracle_mpc"
#: the learned approaches of issue 26 (model names ``<approach>_s<seed>``), each trained on the
#: track it is scored on; a track's table names those without a shipped model on it as pending:
#: DAgger from the oracle (plain and residual on the DOB), the residual student fine-tuned with
#: TD3, and residual SAC, TQC and RecurrentPPO (sb3-contrib) trained by RL alone
APPROACHES = (
    "td3_dagger",
    "td3_dagger_res",
    "td3_dagger_res_ft",
    "sac_residual",
    "tqc_residual",
    "ppo_lstm_residual",
)
PENDING_RL = APPROACHES


@dataclass
class TrackResult:
    track: Track
    test_set: str
    rows: list[dict[str, Any]]
    rollouts: dict[str, Rollout]
    oracle_status: str
    files: dict[str, Path] = field(default_factory=dict)
    wall_s: float = 0.0


def track_models_dir(track: str) -> Path | None:
    """The shipped learned controllers of ``track``: ``results/models/<track>/`` when it holds models."""
    from piezohyd_gym.agents.rl.models import model_files
    from piezohyd_gym.package_data import shipped_models_dir

    d = shipped_models_dir() / track
    return d if d.is_dir() and model_files(d) else None


def pending_approaches(names) -> tuple[str, ...]:
    """The :data:`APPROACHES` none of ``names`` (controller names) is a seed of."""
    return tuple(ap for ap in APPROACHES if not any(re.match(rf"^{ap}_s\d+$", n) for n in names))


def track_controllers(track: Track | str, **config_overrides) -> dict[str, Any]:
    """The classical controllers built for ``track``'s env with the track's gains (no oracle:
    :func:`run_track` runs it live)."""
    tr = load_track(track)
    ctrls = classical_controllers(tr.config(**config_overrides), gains=tr.gains())
    ctrls.pop(ORACLE, None)
    return ctrls


def _oracle_settings() -> dict[str, Any]:
    sig = inspect.signature(oracle_module.OracleMPC.__init__)
    return {k: p.default for k, p in sig.parameters.items() if k not in ("self", "env", "backend")}


def oracle_key(track: Track, first: int, n: int, steps: int, fingerprint: str) -> str:
    """The content hash that names a cached oracle rollout: the env config's fingerprint, the
    track file's digest, the seeds, the episode length, the oracle's settings and the source of
    the oracle module (a change to the planner is a new key)."""
    src = hashlib.sha256(Path(oracle_module.__file__).read_bytes()).hexdigest()
    blob = json.dumps(
        {
            "fingerprint": fingerprint,
            "track": track.digest,
            "first": int(first),
            "n": int(n),
            "steps": int(steps),
            "settings": _oracle_settings(),
            "oracle_source": src,
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()


def oracle_rollout(
    track: Track,
    first: int,
    n: int,
    steps: int,
    cache_dir: Path | str | None,
    verbose: bool = False,
    read_dirs: tuple[Path | str, ...] = (),
) -> tuple[Rollout, dict[str, Any]]:
    """The oracle's rollout on episodes ``first .. first + n - 1`` of ``track``: read from
    ``cache_dir/<track>_<key>.npz`` when there, else run live (all episodes in one batch) and
    stored there (``cache_dir=None``: always live, nothing stored; ``read_dirs``: further folders
    searched first, e.g. the published ``results/oracle``).  ``meta`` has ``status``
    (``"cached"`` / ``"live"``), ``ms_per_env_step`` (the planning time per episode-step of the
    run that made it), ``key`` and the file."""
    env = track.make_vec(n, max_episode_steps=steps)
    key = oracle_key(track, first, n, steps, env.unwrapped.config.fingerprint())
    name = f"{track.name}_{key[:16]}.npz"
    path = None if cache_dir is None else Path(cache_dir) / name
    for d in (*read_dirs, *([] if cache_dir is None else [cache_dir])):
        found = Path(d) / name
        if found.is_file():
            ro, meta = load_rollout(found)
            if meta.get("key") == key:
                env.close()
                return ro, {**meta, "status": "cached", "file": str(found)}
    oracle = oracle_module.OracleMPC(env)
    t0 = time.perf_counter()
    ro = rollout(oracle, n, first, env=env)
    wall = time.perf_counter() - t0
    env.close()
    meta = {
        "key": key,
        "track": track.name,
        "seeds": f"{first}-{first + n - 1}",
        "steps": int(steps),
        "settings": _oracle_settings(),
        "wall_s": wall,
        "ms_per_env_step": 1e3 * oracle.plan_s / max(1, int(ro.active.sum())),
        "ms_per_batched_step": oracle.ms_per_step,
    }
    if path is not None:
        save_rollout(path, ro, meta)
    if verbose:
        print(
            f"  {ORACLE:24s} live: {n} episodes in {wall:.0f} s, {meta['ms_per_env_step']:.2f} ms planning per env-step"
            + (f" -> {path}" if path else ""),
            flush=True,
        )
    return ro, {**meta, "status": "live", "file": str(path) if path else None}


def headline(
    rollouts: Mapping[str, Rollout], settle: int, reference: str, oracle: str | None = ORACLE
) -> dict[str, dict[str, float]]:
    """Per controller: ``ratio`` to ``reference`` with ``ratio_low`` / ``ratio_high`` (paired 95 %
    interval over the episodes) and ``gap_closed`` with its interval (NaN without the oracle or
    the reference)."""
    sums = {name: window_sums(ro.error, ro.active, settle) for name, ro in rollouts.items()}
    out: dict[str, dict[str, float]] = {}
    nan = float("nan")
    for name, (sq, cnt) in sums.items():
        h = dict.fromkeys(("ratio", "ratio_low", "ratio_high", "gap_closed", "gap_low", "gap_high"), nan)
        if reference in sums and cnt.sum() > 0:
            h["ratio"], h["ratio_low"], h["ratio_high"] = paired_rmse_ratio(sq[None], cnt[None], *sums[reference])
            if oracle in sums:
                h["gap_closed"], h["gap_low"], h["gap_high"] = paired_gap_closed(
                    sq, cnt, *sums[reference], *sums[oracle]
                )
        out[name] = h
    return out


def _fmt(v: float, digits: int = 4) -> str:
    return "n/a" if not np.isfinite(v) else f"{v:.{digits}f}"


def _interval(r: Mapping[str, float], key: str, low: str, high: str) -> str:
    if not np.isfinite(r.get(key, float("nan"))):
        return "n/a"
    return f"{r[key]:.2f} [{r[low]:.2f}, {r[high]:.2f}]"


def _markdown(res: TrackResult, n: int, steps: int, settle: int, command: str, pending: list[str]) -> str:
    tr = res.track
    block = tr.block(res.test_set)
    lines = [
        f"# Track `{tr.name}`: {tr.title}",
        "",
        f"`{tr.env_id}` with {json.dumps(dict(tr.env_kwargs)) if tr.env_kwargs else 'its registered keywords'}; "
        f"test set `{res.test_set}`: {n} episodes from seed {block.first} (block {block}), {steps} steps each. "
        f"Settled RMSE after the first {SETTLE_TIME_S * 1e3:g} ms; ratio and gap closed against "
        f"`{tr.reference}` (the track's reference classical controller) and `{ORACLE}`, with paired 95 % "
        "bootstrap intervals over the episodes. Regenerate: `" + command + "`.",
        "",
        "| controller | kind | settled RMSE | ratio to reference [95 %] | gap to oracle closed [95 %] "
        "| worst 10 % | start-up RMSE | violations |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in res.rows:
        lines.append(
            f"| {r['controller']} | {r['kind']} | {_fmt(r['rmse_settled'])} | {_interval(r, 'ratio', 'ratio_low', 'ratio_high')} "
            f"| {_interval(r, 'gap_closed', 'gap_low', 'gap_high')} | {_fmt(r['cvar10_settled_rmse'])} "
            f"| {_fmt(r['rmse_startup'])} | {r['violations']} |"
        )
    if not any(r["controller"] == ORACLE for r in res.rows):
        lines.append(f"| {ORACLE} | oracle | missing: {res.oracle_status} | | | | | |")
    for name in pending:
        lines.append(f"| {name} | sb3 | pending: not trained on this track yet (issue 26) | | | | | |")
    seeds = seed_statistics(res.rows, res.rollouts, settle, tr.reference)
    if seeds:
        oracle = ORACLE if ORACLE in res.rollouts else None
        to_oracle = (
            {g["algorithm"]: g for g in seed_statistics(res.rows, res.rollouts, settle, oracle)} if oracle else {}
        )
        lines += [
            "",
            "Over training seeds (`<algo>_s<seed>`): the mean of the seeds' settled RMSE, the IQM of the per-episode "
            "settled RMSE over seeds x episodes with its 95 % stratified-bootstrap interval, and the seeds' mean "
            "settled RMSE over the reference's and over the oracle's, each with its paired 95 % interval.",
            "",
            "| algorithm | seeds | mean settled RMSE | IQM [95 %] | ratio to reference [95 %] | ratio to oracle [95 %] "
            "| P(a seed beats the best classical) |",
            "|---|---|---|---|---|---|---|",
        ]
        for g in seeds:
            o = to_oracle.get(g["algorithm"])
            to_o = f"{_fmt(o['ratio'], 2)} [{_fmt(o['ratio_low'], 2)}, {_fmt(o['ratio_high'], 2)}]" if o else "-"
            lines.append(
                f"| {g['algorithm']} | {g['seeds']} | {_fmt(float(np.mean(list(g['per_seed'].values()))))} "
                f"| {g['iqm']:.4f} [{g['ci_low']:.4f}, {g['ci_high']:.4f}] "
                f"| {_fmt(g['ratio'], 2)} [{_fmt(g['ratio_low'], 2)}, {_fmt(g['ratio_high'], 2)}] | {to_o} "
                f"| {_fmt(g['p_improvement'], 2)} |"
            )
    lines += [
        "",
        f"`{ORACLE}` is the declared exception to equal information: it plans with the true plant of each "
        "episode, its state, the ambient pressure and the whole target sequence. Oracle: " + res.oracle_status + ".",
        "",
    ]
    return "\n".join(lines)


CSV_COLUMNS = (
    "controller",
    "kind",
    "rmse_settled",
    "ratio",
    "ratio_low",
    "ratio_high",
    "gap_closed",
    "gap_low",
    "gap_high",
    "cvar10_settled_rmse",
    "iqm_settled_rmse",
    "rmse_startup",
    "rmse",
    "violations",
    "effort_mean_abs_dv_v",
    "predict_ms_per_step",
    "note",
)


def run_track(
    track: Track | str,
    controllers: Mapping[str, Any] | None = None,
    test_set: str = "test",
    out_dir: Path | str = Path("runs") / "tracks",
    scorecard_dir: Path | str | None = None,
    quick: bool = False,
    n_episodes: int | None = None,
    oracle: bool = True,
    oracle_cache: Path | str | None = Path("results") / "oracle",
    oracle_read: tuple[Path | str, ...] = (),
    pending: tuple[str, ...] = PENDING_RL,
    scorecards_for: tuple[str, ...] | None = None,
    command: str | None = None,
    verbose: bool = False,
) -> TrackResult:
    """Run ``controllers`` (default :func:`track_controllers`) and the oracle on ``track``'s
    ``test_set`` and write ``out_dir/<track>/`` (``track.md``, ``track.csv``) and a scorecard per
    controller into ``scorecard_dir/<track>/`` (default ``out_dir/<track>/scorecards``).

    ``quick``: the first :data:`QUICK_EPISODES` episodes of the block, :data:`QUICK_STEPS` steps
    each; ``n_episodes``: the first ``n`` of the block (at most its size).  ``pending``: learned
    rows the table names as not trained on the track yet.
    """
    t0 = time.perf_counter()
    tr = load_track(track)
    block = tr.block(test_set)
    n = block.count if n_episodes is None and not quick else int(n_episodes or QUICK_EPISODES)
    if not 1 <= n <= block.count:
        raise ValueError(f"n_episodes must be in 1..{block.count} (the {test_set} block {block}), got {n}")
    steps = QUICK_STEPS if quick else tr.config().max_episode_steps
    env = tr.make_vec(n, max_episode_steps=steps)
    cfg = env.unwrapped.config
    settle = int(round(SETTLE_TIME_S / cfg.dt))
    ctrls = dict(track_controllers(tr, max_episode_steps=steps) if controllers is None else controllers)
    rollouts: dict[str, Rollout] = {}
    kinds: dict[str, str] = {}
    for name, ctrl in ctrls.items():
        with torch_single_thread():
            rollouts[name] = rollout(ctrl, n, block.first, env=env)
        kind = controller_kind(ctrl)  # a user's policy may name its own kind (the evaluate forms: "user")
        kinds[name] = (getattr(ctrl, "kind", None) or kind) if kind == "user" else kind
        if verbose:
            m = controller_metrics(rollouts[name], settle_steps=settle)
            print(f"  {name:24s} settled rmse {m['rmse_settled']:.4f}  ({rollouts[name].wall_s:.1f} s)", flush=True)
    env.close()
    status = "not run (--no-oracle)"
    oracle_meta: dict[str, Any] = {}
    if oracle:
        try:
            ro, oracle_meta = oracle_rollout(
                tr, block.first, n, steps, oracle_cache, verbose=verbose, read_dirs=oracle_read
            )
        except Exception as exc:  # named in the table, never dropped silently
            status = f"failed: {type(exc).__name__}: {exc}"
        else:
            rollouts[ORACLE] = ro
            kinds[ORACLE] = "oracle"
            status = (
                f"{oracle_meta['status']} ({oracle_meta['ms_per_env_step']:.2f} ms of planning per env-step (wall, one process) when it ran live, "
                f"{oracle_meta['wall_s']:.0f} s for the set)"
            )
    stats = headline(rollouts, settle, tr.reference)
    rows = []
    for name, ro in rollouts.items():
        rows.append(
            {"controller": name, "kind": kinds[name], **controller_metrics(ro, settle_steps=settle), **stats[name]}
        )
    rows.sort(key=lambda r: r["rmse_settled"] if np.isfinite(r["rmse_settled"]) else np.inf)
    res = TrackResult(tr, test_set, rows, rollouts, status)
    out = Path(out_dir) / tr.name
    out.mkdir(parents=True, exist_ok=True)
    cmd = command or f"piezohyd benchmark --track {tr.name}" + (" --quick" if quick else "")
    missing = [] if ORACLE in rollouts else [ORACLE]
    md = out / "track.md"
    atomic_write_text(md, _markdown(res, n, steps, settle, cmd, list(pending)))
    csv = out / "track.csv"
    missing_rows = [{"controller": m, "kind": "oracle", "note": f"missing: {status}"} for m in missing]
    atomic_write_text(csv, _csv_text(rows + missing_rows, CSV_COLUMNS))
    res.files = {"markdown": md, "csv": csv}
    cards = Path(scorecard_dir) / tr.name if scorecard_dir is not None else out / "scorecards"
    for r in rows:
        if scorecards_for is not None and r["controller"] not in scorecards_for:
            continue
        card = scorecard(
            r,
            tr,
            test_set=test_set,
            n=n,
            first=block.first,
            steps=steps,
            config=cfg,
            reference=tr.reference,
            oracle_status=status,
            command=cmd,
            oracle_meta=oracle_meta if r["controller"] == ORACLE else None,
        )
        res.files[f"scorecard:{r['controller']}"] = write_scorecard(card, cards)
    res.wall_s = time.perf_counter() - t0
    return res
