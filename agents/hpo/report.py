"""The outputs of a search (``piezohyd tune``; :func:`write_report`, when a command's workers finish).

``<results>/tuning/<study>.csv`` (one row per trial: state, value, the per-seed values of a
study of several seeds per trial, reports, duration, retries, worker, parameters),
``<study>_best.yml`` (the best trial as a complete config for ``piezohyd train --config``)
and ``<study>.png`` (optimization history and parameter importances).
"""

from __future__ import annotations

import csv
import io
import math
import statistics
import warnings
from pathlib import Path
from typing import Any

from piezohyd_gym._atomic import atomic_savefig, atomic_write_text
from piezohyd_gym.agents.hpo.space import SearchSpace, config_yaml
from piezohyd_gym.agents.hpo.workers import states
from piezohyd_gym.agents.rl.provenance import display_path

__all__ = ["write_report", "seeds_note"]


def _trial_rows(study: Any) -> tuple[list[dict[str, Any]], list[str]]:
    trials = study.get_trials(deepcopy=False)
    pnames: list[str] = []
    for t in trials:
        for k in t.params:
            if k not in pnames:
                pnames.append(k)
    k, s0 = int(study.user_attrs.get("trial_seeds", 1)), int(study.user_attrs.get("seed", 0))
    seeds = range(s0, s0 + k) if k > 1 else ()  # one column per seed, and their spread
    rows = []
    for t in trials:
        vals = t.user_attrs.get("seed_values")  # a complete trial of several seeds
        per_seed = {f"value_seed_{s}": vals[i] if vals else "" for i, s in enumerate(seeds)}
        if seeds:
            per_seed["seed_sd"] = statistics.stdev(vals) if vals else ""  # their spread
        dur = (
            (t.datetime_complete - t.datetime_start).total_seconds()
            if t.datetime_complete and t.datetime_start
            else None
        )
        steps = sorted(t.intermediate_values)
        row = {
            "number": t.number,
            "state": t.state.name,
            "value": t.value if t.value is not None else "",
            **per_seed,
            "last_reported_step": steps[-1] if steps else "",
            "last_reported_value": t.intermediate_values[steps[-1]] if steps else "",
            "n_reports": len(steps),
            "duration_s": f"{dur:.1f}" if dur is not None else "",
            "retry_of": t.system_attrs.get("failed_trial", ""),
            "resumed_from": _resumed_cell(t.user_attrs.get("resumed_from")),
            "worker": t.user_attrs.get("worker", ""),
            "skipped": t.user_attrs.get("skipped", ""),
            "error": t.user_attrs.get("error", ""),
            "run_dir": t.user_attrs.get("run_dir", ""),
        }
        for k in pnames:
            row[f"params_{k}"] = t.params.get(k, "")
        rows.append(row)
    cols = list(rows[0]) if rows else ["number", "state", "value"]
    return rows, cols


def seeds_note(t: Any) -> str:
    """``" (mean of seeds 0, 1: 0.071, 0.074; sd 0.0021)"`` for a trial of several seeds, else ``""``."""
    vals = t.user_attrs.get("seed_values")
    if not vals:
        return ""
    return (
        f" (mean of seeds {', '.join(str(s) for s in t.user_attrs['seeds'])}: "
        f"{', '.join(f'{v:.4g}' for v in vals)}; sd {statistics.stdev(vals):.2g})"
    )


def _blank(v: Any) -> Any:
    return "" if v is None else v


def _resumed_cell(v: Any) -> Any:
    """The CSV cell of ``resumed_from``: a trial of several seeds has one entry per seed, ``;``-joined
    (``-`` for a seed that started from scratch)."""
    if isinstance(v, (list, tuple)):
        return ";".join("-" if x is None else str(x) for x in v)
    return _blank(v)


def _importances(study: Any) -> tuple[dict[str, float] | None, str]:
    """Parameter importances (Optuna's default evaluator, PED-ANOVA: no sklearn), or why not."""
    import optuna

    S = states()
    n = len(study.get_trials(deepcopy=False, states=(S.COMPLETE,)))
    if n < 2:
        return None, f"parameter importances need at least 2 complete trials (have {n})"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            imp = optuna.importance.get_param_importances(study)
    except Exception as exc:  # noqa: BLE001 - reported in the plot and the return value
        return None, f"parameter importances failed with {n} complete trials: {type(exc).__name__}: {exc}"
    if not imp or not all(math.isfinite(v) for v in imp.values()):
        return None, f"parameter importances undefined with {n} complete trials"
    few = " - few trials: indicative only" if n < 10 else ""
    return dict(imp), f"parameter importances from {n} complete trials (PED-ANOVA, Optuna's default){few}"


def _plot(study: Any, imp: dict[str, float] | None, imp_note: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    S = states()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    comp = [t for t in study.get_trials(deepcopy=False) if t.state == S.COMPLETE]
    pruned = [t for t in study.get_trials(deepcopy=False) if t.state == S.PRUNED and t.intermediate_values]
    if comp:
        ax1.plot([t.number for t in comp], [t.value for t in comp], "o", color="C0", label="complete")
        order = sorted(comp, key=lambda t: t.number)
        best, xs, ys = math.inf, [], []
        for t in order:
            best = min(best, t.value)
            xs.append(t.number)
            ys.append(best)
        ax1.step(xs, ys, where="post", color="C3", label="best so far")
    if pruned:
        ax1.plot(
            [t.number for t in pruned],
            [t.intermediate_values[max(t.intermediate_values)] for t in pruned],
            "x",
            color="0.5",
            label="pruned (last report)",
        )
    from matplotlib.ticker import MaxNLocator

    ax1.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax1.set_xlabel("trial")
    ax1.set_ylabel("settled RMSE (evaluation episodes)")
    ax1.set_title(f"optimization history: {study.study_name}")
    if comp or pruned:
        ax1.legend(fontsize=8)
    if imp:
        names = list(imp)[::-1]
        ax2.barh(names, [imp[k] for k in names], color="C0")
        ax2.set_xlabel("importance")
        ax2.set_title("parameter importances", fontsize=10)
        ax2.text(0.99, 0.01, imp_note, transform=ax2.transAxes, ha="right", va="bottom", fontsize=7, color="0.4")
    else:
        ax2.axis("off")
        ax2.text(0.5, 0.5, imp_note, ha="center", va="center", wrap=True, fontsize=9)
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def write_report(
    study: Any, space: SearchSpace, out_dir: Path, name: str, train_flags: str = " --seeds 0-2"
) -> dict[str, Any]:
    """``<name>.csv`` (all trials), ``<name>_best.yml`` (the best trial's config), ``<name>.png``.

    The best config is the base config with the best trial's values, its ``n_timesteps`` the
    base's (a full run; ``piezohyd train --total-timesteps`` sets another).  ``train_flags``:
    the flags of ``piezohyd train`` that train it as the trials ran (``--track``, the
    fine-tuning's start, ``--seeds``), written into the best config's "Train it" line.  Returns the
    paths, the best trial (or ``None``) and the note on the importances.
    """
    S = states()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows, cols = _trial_rows(study)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    files = {"csv": out_dir / f"{name}.csv", "plot": out_dir / f"{name}.png"}
    atomic_write_text(files["csv"], buf.getvalue())
    best = None
    if study.get_trials(deepcopy=False, states=(S.COMPLETE,)):
        best = study.best_trial
        files["best"] = out_dir / f"{name}_best.yml"
        mapping = space.mapping(dict(best.params))
        # what the trials ran with beyond the file: the study's --env-kwarg and --n-envs (as recorded)
        env_over = study.user_attrs.get("env_kwargs") or {}
        if env_over:
            mapping["env_kwargs"] = {**(mapping.get("env_kwargs") or {}), **env_over}
        if study.user_attrs.get("n_envs") is not None:
            mapping["n_envs"] = int(study.user_attrs["n_envs"])
        header = (
            f"Best trial of the Optuna study {name!r} (piezohyd tune --algo {space.algo}): trial {best.number},\n"
            f"settled RMSE {best.value:.5g} on the training-time evaluation episodes after "
            f"{study.user_attrs.get('trial_timesteps', '?')} steps{seeds_note(best)}.\n"
            f"Base config {display_path(space.base)} with the trial's values (and the study's --env-kwarg / --n-envs);\n"
            "n_timesteps is the base's (the full run).\n"
            f"Train it: piezohyd train --algo {space.algo} --config {files['best']}{train_flags}"
        )
        atomic_write_text(files["best"], config_yaml(mapping, header))
    imp, note = _importances(study)
    _plot(study, imp, note, files["plot"])
    counts = {s.name: 0 for s in (S.COMPLETE, S.PRUNED, S.FAIL, S.RUNNING, S.WAITING)}
    for t in study.get_trials(deepcopy=False):
        counts[t.state.name] = counts.get(t.state.name, 0) + 1
    return {"files": files, "best": best, "importances": imp, "importances_note": note, "counts": counts}
