"""Multi-seed training as an Optuna study (``piezohyd train --seeds 0-9``; :func:`train_seeds`).

The seeds are the trials of a study with a ``GridSampler`` over ``seed``; each trial is the
normal resumable ``train()`` run of its seed (``runs/<algo>_s<seed>``,
``results/models/<algo>_s<seed>.zip``), so ``--seeds 0-2`` produces exactly what ``--seed
0``, ``--seed 1`` and ``--seed 2`` would.  Any number of workers (``--jobs`` processes, or
the same command on other machines with a shared ``--storage``) claim the seeds
(:mod:`piezohyd_gym.agents.hpo.workers`): each seed is trained once; a dead worker's seed is
queued again and resumes from its checkpoint.  The value of a trial is the settled RMSE of
its final evaluation (recorded, not optimized).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from piezohyd_gym._number_readers import check_values, nonnegative_int, positive_int, seed_int
from piezohyd_gym.agents.evaluation.tracks import load_track
from piezohyd_gym.agents.hpo.metric import evaluate_model, settle_steps, settled_rmse
from piezohyd_gym.agents.hpo.workers import (
    check_study_attrs,
    claim,
    default_storage,
    is_retry,
    make_storage,
    mark_worker,
    seed_of,
    skip,
    spawn,
    states,
    trial_of,
    work,
)
from piezohyd_gym.agents.rl import train as rl_train
from piezohyd_gym.agents.rl.zoo_config import load_algo_config
from piezohyd_gym.errors import InputError
from piezohyd_gym.package_data import default_results_dir

__all__ = ["SeedsSpec", "parse_seeds", "seeds_worker", "train_seeds"]


#: the most seeds one ``--seeds`` may name (each is a training run)
MAX_SEEDS = 10_000


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"0,3,5"``, ``"0-3,8"`` -> sorted distinct seeds (``InputError`` naming the bad part;
    each seed in the range of ``--seed``, at most :data:`MAX_SEEDS` of them)."""

    def seed(t: str) -> int:
        try:
            return seed_int(t)
        except InputError as exc:
            raise InputError(f"--seeds {text!r}: {exc}") from None

    out: set[int] = set()
    for part in str(text).split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)\s*-\s*(\d+)", part)
        if m:
            lo, hi = seed(m.group(1)), seed(m.group(2))
            if hi < lo:
                raise InputError(f"--seeds {text!r}: empty range {part!r}")
            if hi - lo + 1 > MAX_SEEDS:
                raise InputError(f"--seeds {text!r}: {part!r} names {hi - lo + 1} seeds, more than {MAX_SEEDS}")
            out.update(range(lo, hi + 1))
        elif re.fullmatch(r"\d+", part):
            out.add(seed(part))
        else:
            raise InputError(f"--seeds {text!r}: expected seeds like 0-9 or 0,3,5, got {part!r}")
        if len(out) > MAX_SEEDS:
            raise InputError(f"--seeds {text!r}: more than {MAX_SEEDS} seeds")
    return sorted(out)


@dataclass
class SeedsSpec:
    """A multi-seed training: the :class:`~piezohyd_gym.agents.rl.train.TrainArgs` of every seed, and the study.

    The fields with a ``help`` are the flags ``piezohyd train`` adds for ``--seeds``
    (:mod:`piezohyd_gym.cli._dataclass_args`).
    """

    train: Any  # TrainArgs (its seed, log_dir, model_out, curve_out are per seed)
    seeds: list[int] | None = field(
        default=None,
        metadata={
            "help": "train several seeds (0-9, 0,3,5) as the trials of an Optuna study (GridSampler over the seed): "
            "each seed once, on whichever worker claims it; replaces --seed",
            "type": parse_seeds,
            "metavar": "SEEDS",
        },
    )
    study_name: str | None = field(
        default=None,
        metadata={"help": "with --seeds: study name (default <algo>_seeds_<hash of the training arguments>)"},
    )
    storage: str | None = field(
        default=None,
        repr=False,  # it may hold a password
        metadata={"help": "with --seeds: Optuna storage URL (default sqlite:///<results>/seeds/<algo>.db)"},
    )
    jobs: int = field(
        default=1, metadata={"help": "with --seeds: local worker processes (default %(default)s)", "type": positive_int}
    )
    heartbeat: int = field(
        default=30,
        metadata={
            "help": "with --seeds: seconds between heartbeats (default %(default)s); see piezohyd tune --help",
            "type": positive_int,
        },
    )
    max_retry: int = field(
        default=3,
        metadata={
            "help": "with --seeds: times a dead worker's seed is queued again (default %(default)s)",
            "type": nonnegative_int,
        },
    )

    def resolved(self) -> SeedsSpec:
        check_values(self)
        t = self.train
        for name in ("log_dir", "model_out", "curve_out"):
            if getattr(t, name) is not None:
                raise InputError(
                    f"--{name.replace('_', '-')} names one run; with --seeds each seed has its own "
                    "(runs/<algo>_s<seed>, <results>/models/<algo>_s<seed>.zip)"
                )
        if not self.seeds:
            raise InputError("--seeds: no seeds")
        results = Path(t.results) if t.results else default_results_dir()
        t = dataclasses.replace(t, results=results)
        seeds = sorted(set(int(s) for s in self.seeds))
        for seed in seeds if t.init_policy is not None else seeds[:1]:  # each seed's --init-policy file
            a = dataclasses.replace(t, seed=seed).resolved()
        return dataclasses.replace(
            self,
            train=t,
            seeds=seeds,
            study_name=self.study_name or _seeds_study_name(a, self.seeds, t),
            storage=self.storage or default_storage(results, "seeds", a.algo),
        )


def _start_identity(a: Any, t: Any, seeds: Sequence[int]) -> dict[str, Any]:
    """The track (its digest) and the fine-tuning start (each seed's file content, the warm-up and
    the anchor) that the seeds train from; ``None`` for each that is not given."""
    init = None
    if t.init_policy is not None:
        from piezohyd_gym.agents.rl.finetune import init_record
        from piezohyd_gym.agents.rl.train import seed_path

        files = [init_record(seed_path(t.init_policy, s))["sha256"] for s in sorted(seeds)]
        init = [files, a.actor_warmup_steps, a.anchor_alpha]
    return {"track": None if a.track is None else load_track(a.track).digest, "init_policy": init}


def _seeds_study_name(a: Any, seeds: Sequence[int], t: Any) -> str:
    """``<algo>_seeds_<hash>``: the same training arguments give the same study on every machine."""
    ident = {
        "algo": a.algo,
        "config": Path(a.config).read_text(encoding="utf-8"),
        "total_timesteps": a.total_timesteps,
        "n_envs": a.n_envs,
        "env_kwargs": a.env_kwargs,
        "eval": [a.eval_freq, a.n_eval_episodes, a.eval_seed],
        "checkpoint_freq": a.checkpoint_freq,
        "seeds": sorted(seeds),
    }
    # absent when None: the names of the studies made before these keys stay
    ident.update({k: v for k, v in _start_identity(a, t, seeds).items() if v is not None})
    digest = hashlib.sha1(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:10]
    return f"{a.algo}_seeds_{digest}"


class _FinalRMSE:
    def __init__(self, settle: int):
        self.settle = settle
        self.value: float | None = None

    def __call__(self, row: dict, ro: Any) -> None:
        self.value = settled_rmse(ro, self.settle)


class _SeedObjective:
    def __init__(self, spec: SeedsSpec, settle: int, env_kwargs: dict):
        self.spec, self.settle, self.env_kwargs = spec, settle, env_kwargs

    def __call__(self, trial: Any) -> float:
        spec = self.spec
        seed = int(trial.suggest_categorical("seed", spec.seeds))
        frozen = trial_of(trial.study, trial.number)
        reason = claim(trial.study, trial.number, seeds=spec.seeds, seed=seed)
        if reason:
            skip(trial, reason)
        mark_worker(trial)
        retry = is_retry(frozen)
        a = dataclasses.replace(spec.train, seed=seed, resume=spec.train.resume or retry, progress_bar=False)
        r = a.resolved()
        trial.set_user_attr("run_dir", str(r.log_dir))
        trial.set_user_attr("model", str(r.model_out))
        cap = _FinalRMSE(self.settle)
        res = rl_train.train(a, on_eval=cap)
        trial.set_user_attr("num_timesteps", int(res.num_timesteps))
        trial.set_user_attr("resumed_from", res.resumed_from)
        value = cap.value
        if value is None:  # nothing left to train (or no evaluations): evaluate the saved model once
            value = evaluate_model(res.model_path, a.n_eval_episodes or 16, a.eval_seed, self.env_kwargs, self.settle)
        return float(value) if math.isfinite(value) else 1.0


def _seeds_status(seeds: Sequence[int]) -> Callable[[list], tuple[bool, bool]]:
    S = states()

    def status(trials: list) -> tuple[bool, bool]:
        done = {seed_of(t, seeds) for t in trials if t.state == S.COMPLETE}
        held = done | {
            seed_of(t, seeds) for t in trials if t.state in (S.RUNNING, S.WAITING) and "skipped" not in t.user_attrs
        }
        waiting = any(t.state == S.WAITING for t in trials)
        return set(seeds) <= done, waiting or not set(seeds) <= held

    return status


def _requeue_failed_seeds(study: Any, seeds: Sequence[int], max_retry: int | None, retry: Callable) -> None:
    """Queue again (Optuna's retry callback) each seed whose only trials failed (a crash, Ctrl-C).

    A seed whose retries are used up stops the worker with an error naming its last trial.
    """
    S = states()
    trials = [t for t in study.get_trials(deepcopy=False) if "skipped" not in t.user_attrs]
    for s in seeds:
        mine = [t for t in trials if seed_of(t, seeds) == s]
        if not mine or any(t.state in (S.COMPLETE, S.RUNNING, S.WAITING) for t in mine):
            continue
        last = max((t for t in mine if t.state == S.FAIL), key=lambda t: t.number, default=None)
        if last is None:
            continue
        if max_retry is not None and len(last.system_attrs.get("retry_history", [])) >= max_retry:
            raise RuntimeError(
                f"seed {s} failed {max_retry + 1} times (last: trial {last.number}); "
                "see its run folder, or use another --study-name to start over"
            )
        retry(study, copy.deepcopy(last))


def _open_seeds_study(spec: SeedsSpec):
    import optuna

    default = spec.storage == default_storage(spec.train.results, "seeds", _first_seed(spec).algo)
    storage = make_storage(spec.storage, spec.heartbeat, max_retry=spec.max_retry, make_folder=default)
    study = optuna.create_study(
        study_name=spec.study_name,
        storage=storage,
        sampler=optuna.samplers.GridSampler({"seed": list(spec.seeds)}),
        direction="minimize",
        load_if_exists=True,
    )
    a = _first_seed(spec)
    check_study_attrs(
        study,
        {
            "kind": "seeds",
            "algo": a.algo,
            "seeds": list(spec.seeds),
            "metric": "settled RMSE of the final evaluation (not optimized)",
            **_start_identity(a, spec.train, spec.seeds),
        },
        older={"track": None, "init_policy": None},
    )
    return study, storage


def _first_seed(spec: SeedsSpec) -> Any:
    """The resolved training arguments of the first seed (its own ``--init-policy`` file)."""
    return dataclasses.replace(spec.train, seed=spec.seeds[0]).resolved()


def _seeds_setup(spec: SeedsSpec) -> tuple[int, dict]:
    """Settle steps and the env keywords a seed is scored on: the track's, the config's, ``--env-kwarg``."""
    a = _first_seed(spec)
    cfg = load_algo_config(a.config, a.algo)
    base = {**({} if a.track is None else dict(load_track(a.track).make_kwargs)), **cfg.env_kwargs}
    rl_train.check_env_kwargs(base, a.env_kwargs, str(a.config))
    env_kwargs = {**base, **a.env_kwargs}
    return settle_steps(env_kwargs), env_kwargs


def seeds_worker(spec: SeedsSpec) -> None:
    """One multi-seed worker: claim seeds of the study until every seed is trained."""
    spec = spec.resolved()
    settle, env_kwargs = _seeds_setup(spec)
    study, storage = _open_seeds_study(spec)
    retry = storage.get_heartbeat_stale_trial_callback()
    work(
        study,
        _SeedObjective(spec, settle, env_kwargs),
        _seeds_status(spec.seeds),
        poll_s=min(5.0, spec.heartbeat),
        retry=retry,
        before_each=lambda: _requeue_failed_seeds(study, spec.seeds, spec.max_retry, retry),
    )


def train_seeds(spec: SeedsSpec) -> list[dict[str, Any]]:
    """Train every seed once (``spec.jobs`` local workers); one summary row per seed."""
    spec = spec.resolved()
    _seeds_setup(spec)
    study, _ = _open_seeds_study(spec)
    spawn(seeds_worker, spec, spec.jobs)
    S = states()
    rows = []
    for s in spec.seeds:
        done = [t for t in study.get_trials(deepcopy=False, states=(S.COMPLETE,)) if seed_of(t, spec.seeds) == s]
        t = done[-1] if done else None
        rows.append(
            {
                "seed": s,
                "trial": t.number if t else None,
                "rmse_settled": t.value if t else None,
                "num_timesteps": t.user_attrs.get("num_timesteps") if t else None,
                "resumed_from": t.user_attrs.get("resumed_from") if t else None,
                "worker": t.user_attrs.get("worker") if t else None,
                "model": t.user_attrs.get("model") if t else None,
            }
        )
    return rows
