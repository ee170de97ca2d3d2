"""Hyperparameter search and multi-seed training as Optuna studies (``piezohyd tune``, ``train --seeds``).

::

    piezohyd tune --algo ppo --n-trials 50                     # study "ppo" in results/tuning/ppo.db
    piezohyd tune --algo ppo --n-trials 50 --jobs 2            # two local worker processes
    piezohyd tune --algo ppo --n-trials 50 --storage postgresql://user:pw@host/optuna  # on every machine
    piezohyd train --algo ppo --seeds 0-9 --jobs 2             # ten seeds, each trained once

**Search** (:func:`tune`): an Optuna study over the hyperparameters of one algorithm; the
search space is a YAML file (``configs/<algo>_search.yml``, see :func:`load_search_space`):
a base config, a per-trial budget and zoo-style distributions.  Each trial writes its
config (base + sampled values) as an rl-baselines3-zoo file and trains it with
:func:`piezohyd_gym.agents.rl.train.train` on the native vector env, in its own run folder
``runs/tune/<study>/trial_<k>``.  Its periodic evaluations (on the training-time
evaluation episodes, base seed 1 000 000, never the benchmark's 10 000+) are scored by the
benchmark's headline metric, the settled RMSE (the RMSE after the first
:data:`~piezohyd_gym.agents.benchmark.run.SETTLE_TIME_S` of each episode), and reported to the
trial, so the pruner (median or successive halving) stops bad trials early; the value of a
trial is the settled RMSE of its final evaluation (minimized).  Sampler: TPE (multivariate,
constant liar) or random.  Like rl-baselines3-zoo, a trial whose training raises
``ValueError`` / ``AssertionError`` (NaNs from a bad configuration) is pruned.

**Several seeds per trial** (``--trial-seeds K``, :attr:`TuneSpec.trial_seeds`; default 1,
one seed, ``--seed``): each trial trains its hyperparameters with the seeds ``--seed`` to
``--seed + K - 1`` (the same in every trial, so trials compare), each a ``train()`` run of
its own in ``<trial>/seed_<s>/`` (model, curve, ``reports.csv``, checkpoints), and is
scored by their mean: the value is the mean of the seeds' final settled RMSEs (each kept in
the user attribute ``seed_values``; the report's CSV adds a column per seed and their
standard deviation), and each intermediate report is the mean of the seeds' evaluations at
that step, so the pruner acts on the mean.  The seeds train in lockstep, one at a time
(:class:`_Lockstep`): each stops at each evaluation until the others have reached it, and
keeps its own random state, so each trains exactly as a one-seed trial of its seed would.
A retried trial resumes each seed from its own checkpoint.  K seeds cost K times the
training of a trial; the study records K, and a rerun with another K is refused.

**Multi-seed training** (:func:`train_seeds`): the seeds are the trials of a study with a
``GridSampler`` over ``seed``; each trial is the normal resumable ``train()`` run of its
seed (``runs/<algo>_s<seed>``, ``results/models/<algo>_s<seed>.zip``), so ``--seeds 0-2``
produces exactly what ``--seed 0``, ``--seed 1`` and ``--seed 2`` would.

**Workers.**  Every worker (a ``--jobs`` process, or the same command on another machine
with the same ``--storage`` and ``--study-name``) runs :func:`_work`: it claims trials until
the study holds ``--n-trials`` COMPLETE or PRUNED trials (every seed COMPLETE), then
returns; when all remaining trials are running elsewhere it waits for them, so it can take
over one whose worker dies.  Storage: an Optuna ``RDBStorage`` (SQLite by default, any
SQLAlchemy URL) with a heartbeat: a killed worker's trial stops beating, the next worker
to look (after the grace period, ``2 x --heartbeat``) marks it FAIL and Optuna's
``RetryHeartbeatStaleTrialCallback`` queues a copy (same parameters, same grid point) that
the next free worker pops; the copy trains in the dead trial's run folder and resumes from
its last checkpoint.  A Ctrl-C'd trial is queued again the same way.  FAIL trials are
never counted.

Two workers can ask for a trial at the same moment, and Optuna then creates one trial too
many (and a ``GridSampler`` may hand out a seed twice).  So before it trains, a trial
checks the storage: a trial with as many earlier live or finished trials as the target,
or whose seed an earlier live or finished trial holds, does not train and ends as FAIL
with the user attribute ``skipped`` (the reason) -- so no trial is counted twice and no
seed is trained twice.

Outputs of a search (each ``piezohyd tune`` command writes them when its workers finish;
:func:`write_report`):
``<results>/tuning/<study>.csv`` (one row per trial), ``<study>_best.yml`` (the best trial
as a complete config for ``piezohyd train --config``) and ``<study>.png`` (optimization
history and parameter importances).
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import hashlib
import io
import json
import math
import os
import queue
import re
import shutil
import socket
import statistics
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from piezohyd_gym.agents.rl.provenance import display_path as _display_path

__all__ = [
    "SearchSpace",
    "Skipped",
    "StorageError",
    "TuneSpec",
    "SeedsSpec",
    "load_search_space",
    "parse_seeds",
    "make_storage",
    "tune",
    "train_seeds",
    "write_report",
    "add_tune_arguments",
    "run_tune_from_namespace",
    "run_seeds_from_namespace",
]

ALGOS = ("ppo", "sac", "td3")
SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "halving", "none")
#: search-space keys that make no sense to search (the budget is the file's n_timesteps)
_NOT_SEARCHABLE = ("n_timesteps",)
_DIST_KEYS = {"float": {"low", "high", "log", "step"}, "int": {"low", "high", "log", "step"}, "categorical": {"choices"}}


class StorageError(ValueError):
    """A storage URL that cannot be opened (e.g. its database driver is missing)."""


class Skipped(Exception):
    """A trial that did not train: the study already had its trials, or its seed was taken."""


# ============================================================================ search space
@dataclass
class SearchSpace:
    """A parsed ``configs/<algo>_search.yml``."""

    algo: str
    path: Path | None
    base: Path  # the base config file
    base_raw: dict  # its mapping (under the env id), as read
    n_timesteps: int  # training budget of one trial
    fixed: dict = field(default_factory=dict)
    search: dict[str, dict] = field(default_factory=dict)  # name -> normalized distribution spec
    #: trials to run first (the file's ``enqueue``): each a mapping of searched keys to values in
    #: the space; keys it leaves out are sampled
    enqueue: list[dict[str, Any]] = field(default_factory=list)

    def mapping(self, params: dict[str, Any], n_timesteps: int | None = None) -> dict:
        """The zoo mapping of a trial: base, then ``fixed``, then ``params``; ``n_timesteps`` if given."""
        m = {**self.base_raw, **self.fixed, **params}
        if n_timesteps is not None:
            m["n_timesteps"] = int(n_timesteps)
        return m

    def identity(self) -> dict:
        """What a study records of its search space (a rerun must match it)."""
        ident = {"base": self.base_raw, "fixed": self.fixed, "search": self.search}
        if self.enqueue:  # absent when empty, so the studies made before ``enqueue`` existed still match
            ident["enqueue"] = self.enqueue
        return ident


def _number(value: Any, where: str) -> float:
    """A YAML number; also ``"1e-5"``, which YAML 1.1 (PyYAML) reads as a string."""
    if isinstance(value, bool):
        raise ValueError(f"{where}: expected a number, got {value!r}")
    if isinstance(value, (int, float)):
        return value
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected a number, got {value!r}") from None


def _distribution_spec(name: str, d: Any, where: str) -> dict:
    if not isinstance(d, dict) or "type" not in d:
        raise ValueError(f"{where}: search: {name}: expected a mapping with a 'type' (float, int or categorical), got {d!r}")
    kind = d["type"]
    if kind not in _DIST_KEYS:
        raise ValueError(f"{where}: search: {name}: type must be float, int or categorical, got {kind!r}")
    extra = set(d) - _DIST_KEYS[kind] - {"type"}
    if extra:
        raise ValueError(f"{where}: search: {name}: unknown key {sorted(extra)[0]!r} for type {kind}")
    if kind == "categorical":
        choices = d.get("choices")
        if not isinstance(choices, list) or not choices:
            raise ValueError(f"{where}: search: {name}: categorical needs a non-empty list 'choices'")
        for c in choices:
            if c is not None and not isinstance(c, (str, int, float, bool)):
                raise ValueError(f"{where}: search: {name}: choices must be scalars (write nested values as zoo strings), got {c!r}")
        return {"type": kind, "choices": list(choices)}
    for k in ("low", "high"):
        if k not in d:
            raise ValueError(f"{where}: search: {name}: {kind} needs '{k}'")
    low, high = _number(d["low"], f"{where}: search: {name}: low"), _number(d["high"], f"{where}: search: {name}: high")
    log = bool(d.get("log", False))
    step = d.get("step")
    if kind == "int":
        if int(low) != low or int(high) != high:
            raise ValueError(f"{where}: search: {name}: int bounds must be integers, got {low!r}, {high!r}")
        low, high = int(low), int(high)
        step = 1 if step is None else int(_number(step, f"{where}: search: {name}: step"))
    else:
        low, high = float(low), float(high)
        step = None if step is None else float(_number(step, f"{where}: search: {name}: step"))
    if not low < high:
        raise ValueError(f"{where}: search: {name}: need low < high, got {low!r}, {high!r}")
    if log and low <= 0:
        raise ValueError(f"{where}: search: {name}: a log scale needs low > 0, got {low!r}")
    if log and step not in (None, 1):
        raise ValueError(f"{where}: search: {name}: step and log cannot be combined")
    return {"type": kind, "low": low, "high": high, "log": log, "step": step}


def _candidates(spec: dict) -> list[Any]:
    return list(spec["choices"]) if spec["type"] == "categorical" else [spec["low"], spec["high"]]


def _resolve_base(base: str | Path, search_path: Path | None) -> Path:
    from piezohyd_gym.package_data import shipped_config

    p = Path(base)
    if p.is_absolute() and p.is_file():
        return p
    if search_path is not None and (search_path.parent / p).is_file():
        return search_path.parent / p
    if p.is_file():
        return p
    return shipped_config(str(base))


def load_search_space(path: str | Path, algo: str, base: str | Path | None = None) -> SearchSpace:
    """Read and check a search-space file (format: ``configs/ppo_search.yml``).

    ``base`` (a path) replaces the file's ``base``.  Every key of ``fixed`` and ``search``
    is checked as the zoo config reads it, with each categorical choice and each range's
    ends, so a bad space fails here with the key named, not in trial 17.
    """
    import yaml

    from piezohyd_gym.agents.rl.zoo_config import ENV_ID, config_from_mapping

    path = Path(path)
    doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    where = str(path)
    if not isinstance(doc, dict):
        raise ValueError(f"{where}: expected a mapping with the keys base, n_timesteps, fixed, search")
    unknown = set(doc) - {"base", "n_timesteps", "fixed", "search", "enqueue"}
    if unknown:
        raise ValueError(f"{where}: unknown key {sorted(unknown)[0]!r}; expected base, n_timesteps, fixed, search, enqueue")
    base_path = Path(base) if base is not None else _resolve_base(doc.get("base", f"{algo}.yml"), path)
    base_doc = yaml.safe_load(Path(base_path).read_text(encoding="utf-8"))
    if not isinstance(base_doc, dict) or not isinstance(base_doc.get(ENV_ID), dict):
        raise ValueError(f"{base_path}: missing the mapping {ENV_ID!r}:")
    base_raw = dict(base_doc[ENV_ID])
    if "n_timesteps" not in doc:
        raise ValueError(f"{where}: missing n_timesteps (the training budget of one trial)")
    n_timesteps = int(_number(doc["n_timesteps"], f"{where}: n_timesteps"))
    fixed = doc.get("fixed") or {}
    search = doc.get("search") or {}
    if not isinstance(fixed, dict) or not isinstance(search, dict):
        raise ValueError(f"{where}: fixed and search must be mappings")
    if not search:
        raise ValueError(f"{where}: search is empty: nothing to tune")
    for k in _NOT_SEARCHABLE:
        if k in fixed or k in search:
            raise ValueError(f"{where}: {k} is the top-level per-trial budget, not a fixed or searched key")
    specs = {name: _distribution_spec(name, d, where) for name, d in search.items()}
    enqueue = _enqueue_list(doc.get("enqueue"), specs, where)
    space = SearchSpace(algo=algo, path=path, base=Path(base_path), base_raw=base_raw, n_timesteps=n_timesteps,
                        fixed=dict(fixed), search=specs, enqueue=enqueue)
    # every value the search can produce must be a valid config value
    first = {name: _candidates(s)[0] for name, s in specs.items()}
    config_from_mapping(space.mapping(first), algo, Path(f"{where} (base {base_path})"))
    for name, s in specs.items():
        for value in _candidates(s)[1:]:
            try:
                config_from_mapping(space.mapping({**first, name: value}), algo)
            except ValueError as exc:
                raise ValueError(f"{where}: search: {name}: the value {value!r} is refused: {exc}") from None
    for i, params in enumerate(enqueue):
        try:
            config_from_mapping(space.mapping({**first, **params}), algo)
        except ValueError as exc:
            raise ValueError(f"{where}: enqueue[{i}] is refused: {exc}") from None
    return space


def _in_space(value: Any, s: dict) -> bool:
    if s["type"] == "categorical":  # True == 1 in Python: a boolean matches only a boolean
        return any(value == c and isinstance(value, bool) == isinstance(c, bool) for c in s["choices"])
    if s["type"] == "int" and int(value) != value:
        return False
    if not s["low"] <= value <= s["high"]:
        return False
    step = s["step"]
    if step is None or (s["type"] == "int" and step == 1):
        return True
    k = (value - s["low"]) / step
    return abs(k - round(k)) <= 1e-9 * max(1.0, abs(k))


def _enqueue_list(raw: Any, specs: dict[str, dict], where: str) -> list[dict[str, Any]]:
    """The search file's ``enqueue``: trials run first (e.g. the shipped config, as the study's baseline)."""
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise ValueError(f"{where}: enqueue must be a list of mappings (searched key -> value), got {raw!r}")
    out = []
    for i, params in enumerate(raw):
        if not isinstance(params, dict) or not params:
            raise ValueError(f"{where}: enqueue[{i}]: expected a non-empty mapping of searched keys to values, got {params!r}")
        entry = {}
        for name, value in params.items():
            if name not in specs:
                raise ValueError(f"{where}: enqueue[{i}]: {name!r} is not a searched key (search: {', '.join(specs)})")
            s = specs[name]
            if s["type"] != "categorical":  # a number, also "1e-4" (a string to YAML 1.1), as for low / high
                value = _number(value, f"{where}: enqueue[{i}]: {name}")
                value = float(value) if s["type"] == "float" else value
            if not _in_space(value, s):
                if s["type"] == "categorical":
                    span = s["choices"]
                else:
                    span = f"[{s['low']}, {s['high']}]" + (f" in steps of {s['step']}" if s["step"] not in (None, 1) else "")
                raise ValueError(f"{where}: enqueue[{i}]: {name}: {value!r} is outside the search space {span}")
            entry[name] = int(value) if s["type"] == "int" else value
        if entry in out:
            raise ValueError(f"{where}: enqueue[{i}] repeats an earlier entry")
        out.append(entry)
    return out


def _same_params(a: dict[str, Any], b: dict[str, Any]) -> bool:
    if set(a) != set(b):
        return False
    for k, v in a.items():
        w = b[k]
        if isinstance(v, float) and isinstance(w, (int, float)) and not isinstance(w, bool):
            if not math.isclose(v, w, rel_tol=1e-9, abs_tol=0.0):
                return False
        elif v != w or isinstance(v, bool) != isinstance(w, bool):
            return False
    return True


def _enqueue_trials(study: Any, space: SearchSpace) -> int:
    """Queue the search file's ``enqueue`` trials that the study does not hold yet; returns how many.

    Called by :func:`tune` on the study it opens before any worker starts, so a rerun (or the
    same command run later on another machine) queues none of them twice.  An entry is held by a
    trial of any state that was given exactly those values (a FAIL whose retry carries them on
    included), except a trial that ended ``skipped`` (it never trained: a worker found the
    study's target already reached), so such an entry is queued again.
    """
    held = [t.system_attrs.get("fixed_params") or t.params for t in study.get_trials(deepcopy=False)
            if "skipped" not in t.user_attrs]
    n = 0
    for params in space.enqueue:
        if not any(_same_params(params, h) for h in held):
            study.enqueue_trial(params, user_attrs={"enqueued": True})
            n += 1
    return n


def _suggest(trial: Any, space: SearchSpace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, s in space.search.items():
        if s["type"] == "categorical":
            out[name] = trial.suggest_categorical(name, s["choices"])
        elif s["type"] == "int":
            out[name] = trial.suggest_int(name, s["low"], s["high"], step=s["step"], log=s["log"])
        else:
            out[name] = trial.suggest_float(name, s["low"], s["high"], step=s["step"], log=s["log"])
    return out


def _config_yaml(mapping: dict, header: str = "") -> str:
    import yaml

    from piezohyd_gym.agents.rl.zoo_config import ENV_ID

    lines = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return lines + yaml.safe_dump({ENV_ID: mapping}, sort_keys=False, default_flow_style=False)


# ================================================================================ storage
def default_storage(results: Path, kind: str, algo: str) -> str:
    """``sqlite:///<results>/<tuning|seeds>/<algo>.db``."""
    return f"sqlite:///{Path(results) / kind / f'{algo}.db'}"


def make_storage(url: str, heartbeat_s: int = 30, grace_s: int | None = None, max_retry: int | None = 3):
    """An Optuna ``RDBStorage`` with heartbeat and ``RetryHeartbeatStaleTrialCallback``.

    SQLite: the folder of the file is created, and connections wait up to 60 s for a lock
    (several worker processes write to one file).
    """
    import optuna
    from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

    engine_kwargs: dict[str, Any] = {}
    if url.startswith("sqlite:"):
        from sqlalchemy.engine import make_url

        db = make_url(url).database
        if db and db != ":memory:":
            Path(db).parent.mkdir(parents=True, exist_ok=True)
        engine_kwargs = {"connect_args": {"timeout": 60}}
    if int(heartbeat_s) < 1:
        raise ValueError(f"--heartbeat must be >= 1 s, got {heartbeat_s!r}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return RDBStorage(
                url,
                engine_kwargs=engine_kwargs,
                heartbeat_interval=int(heartbeat_s),
                grace_period=int(grace_s) if grace_s else 2 * int(heartbeat_s),
                heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=max_retry),
            )
    except ImportError as exc:
        cause = exc.__cause__ or exc
        raise StorageError(
            f"--storage {_redact(url)}: its database driver is not installed ({cause}); for PostgreSQL: "
            "pip install psycopg2-binary and write postgresql+psycopg2://user:pw@host:5432/db (SQLAlchemy 2.1 "
            "reads a bare postgresql:// as psycopg 3: pip install 'psycopg[binary]')"
        ) from None


def _redact(url: str) -> str:
    """``url`` without its password."""
    return re.sub(r"(://[^:/@]+):[^@]*@", r"\1:***@", url)


def _check_study_attrs(study: Any, attrs: dict[str, Any], older: dict[str, Any] | None = None) -> None:
    """Record ``attrs`` on a new study; refuse a study created with other ones.

    ``older``: the values of keys that studies made before the key existed lack (a study
    that records its ``kind`` but not such a key was made with that value).
    """
    have = dict(study.user_attrs)
    if "kind" in have:
        have = {**(older or {}), **have}
    for k, v in attrs.items():
        v = json.loads(json.dumps(v, default=str))
        if k not in have:
            study.set_user_attr(k, v)
        elif have[k] != v:
            raise ValueError(
                f"study {study.study_name!r} was created with another {k} ({json.dumps(have[k], default=str)[:200]}); "
                f"this run has {json.dumps(v, default=str)[:200]}: use another --study-name"
            )


# ============================================================================ the workers
def _states():
    from optuna.trial import TrialState

    return TrialState


def _trial_of(study: Any, number: int):
    for t in study.get_trials(deepcopy=False):
        if t.number == number:
            return t
    raise KeyError(number)


def _is_retry(frozen: Any) -> bool:
    return "failed_trial" in frozen.system_attrs


def _root_number(frozen: Any) -> int:
    """The number of the first trial of a retry series (its run folder)."""
    return int(frozen.system_attrs.get("failed_trial", frozen.number))


def _seed_of(t: Any, seeds: Sequence[int] = ()) -> int | None:
    """The seed of a trial of a seeds study; ``None`` until its objective has drawn it.

    (Not from the ``grid_id`` system attribute: ``GridSampler`` numbers a shuffled grid.)
    """
    return int(t.params["seed"]) if "seed" in t.params else None


def _claim(study: Any, number: int, *, n_target: int | None = None, done_states: tuple = (),
           seeds: Sequence[int] | None = None, seed: int | None = None, wait_s: float = 30.0) -> str | None:
    """``None`` if trial ``number`` may train, else why not (see the module docstring).

    Earlier trials win: a trial does not train when ``n_target`` earlier trials are live
    (RUNNING, WAITING) or done, or when its ``seed`` is held by a COMPLETE trial or an
    earlier live one.  An earlier live trial whose seed is not recorded yet (its worker is
    between creating it and drawing its grid point) is waited for, up to ``wait_s``.
    """
    S = _states()
    live = (S.RUNNING, S.WAITING)
    deadline = time.monotonic() + wait_s
    while True:
        counted = 0
        unknown = False
        for t in study.get_trials(deepcopy=False):
            if t.number == number or "skipped" in t.user_attrs:
                continue
            earlier = t.number < number
            if seed is not None:
                s = _seed_of(t, seeds)
                if s is None:
                    unknown = unknown or (earlier and t.state in live)
                elif s == seed and (t.state == S.COMPLETE or (earlier and t.state in live)):
                    return f"seed {seed} is held by trial {t.number} ({t.state.name})"
            if n_target is not None and earlier and (t.state in live or t.state in done_states):
                counted += 1
        if n_target is not None and counted >= n_target:
            return f"the study already has {counted} trials (target {n_target}) before this one"
        if not unknown or time.monotonic() > deadline:
            return None
        time.sleep(0.2)


def _skip(trial: Any, reason: str) -> None:
    trial.set_user_attr("skipped", reason)
    print(f"[{os.getpid()}] trial {trial.number} not run: {reason}", file=sys.stderr)
    raise Skipped(reason)


class _DropSkipped:
    """Logging filter: Optuna's "Trial k failed ... Skipped(...)" warning (with a traceback) for a skipped trial."""

    def filter(self, record) -> bool:
        return "Skipped(" not in record.getMessage()


def _quiet_skips() -> None:
    import logging

    log = logging.getLogger("optuna.study._optimize")
    if not any(isinstance(f, _DropSkipped) for f in log.filters):
        log.addFilter(_DropSkipped())


def _mark_worker(trial: Any) -> None:
    trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")


def _work(
    study: Any,
    objective: Callable[[Any], float],
    status: Callable[[list], tuple[bool, bool]],
    *,
    poll_s: float,
    retry: Callable[[Any, Any], None],
    before_each: Callable[[], None] | None = None,
    log: Callable[[str], None] = print,
) -> None:
    """Claim and run trials of ``study`` until ``status(trials)`` says it is done.

    ``status(trials) -> (done, may_start)``: ``may_start`` when a new trial is wanted (or
    a WAITING one, a retry, can be popped).  Otherwise the worker waits for the trials
    running elsewhere, and every ``poll_s`` fails those whose heartbeat stopped (their
    retries then come back as WAITING trials).  ``retry(study, frozen_trial)`` (the
    storage's ``RetryHeartbeatStaleTrialCallback``) queues a Ctrl-C'd trial again.
    """
    import optuna

    S = _states()
    _quiet_skips()
    current: dict[str, int] = {}

    def run(trial):
        current["number"] = trial.number
        return objective(trial)

    said_wait = False
    while True:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)
        if before_each is not None:
            before_each()
        done, may_start = status(study.get_trials(deepcopy=False))
        if done:
            return
        if not may_start:
            if not said_wait:
                log(f"[{os.getpid()}] waiting for the trials running elsewhere "
                    "(a dead worker's trial is taken over after the heartbeat grace period)")
                said_wait = True
            time.sleep(poll_s)
            continue
        said_wait = False
        current.clear()
        try:
            study.optimize(run, n_trials=1, catch=(Skipped,), gc_after_trial=True)
        except KeyboardInterrupt:
            # Optuna has marked it FAIL; queue it again like a dead worker's, so a rerun resumes it
            n = current.get("number")
            if n is not None:
                t = _trial_of(study, n)
                if t.state == S.FAIL and "skipped" not in t.user_attrs:
                    retry(study, copy.deepcopy(t))
            raise


#: modules the worker processes import once, in the fork server, before it forks them
#: (torch._dynamo: torch.optim imports it lazily at the first optimizer, ~3 s; scipy.stats: the
#: benchmark's statistics, ~2 s)
_PRELOAD = ["piezohyd_gym.agents.hpo.tune", "piezohyd_gym.agents.rl.train", "piezohyd_gym.agents.rl.callbacks",
            "piezohyd_gym.agents.benchmark.run", "piezohyd_gym.envs.vector_env", "stable_baselines3", "optuna",
            "optuna.storages", "sqlalchemy", "torch", "torch._dynamo"]


def mp_context():
    """The ``multiprocessing`` context of the worker processes.

    ``forkserver`` where there is one (as SB3's ``SubprocVecEnv``): each worker is forked
    from a fresh server process that imported torch, SB3 and Optuna once, so no worker
    inherits a parent's SQLite connections or OpenMP threads, and none pays the imports
    again; ``spawn`` elsewhere.
    """
    import multiprocessing as mp

    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(_PRELOAD)
        return ctx
    return mp.get_context("spawn")


def _spawn(target: Callable, spec: Any, jobs: int) -> None:
    """Run ``target(spec)`` in ``jobs`` worker processes (they share nothing but the storage)."""
    if jobs <= 1:
        target(spec)
        return
    ctx = mp_context()
    procs = [ctx.Process(target=target, args=(spec,), name=f"worker-{i}") for i in range(jobs)]
    for p in procs:
        p.start()
    try:
        for p in procs:
            p.join()
    except KeyboardInterrupt:
        for p in procs:
            p.join()
        raise
    bad = [f"{p.name} exit code {p.exitcode}" for p in procs if p.exitcode != 0]
    if bad:
        raise RuntimeError(f"worker processes failed: {', '.join(bad)}")


def _settle_steps(env_kwargs: dict) -> int:
    from piezohyd_gym.envs.functional import EnvConfig

    from piezohyd_gym.agents.evaluation.metrics import SETTLE_TIME_S

    cfg = EnvConfig.from_kwargs(dict(env_kwargs))
    settle = int(round(SETTLE_TIME_S / cfg.dt))
    if cfg.max_episode_steps <= settle:
        raise ValueError(
            f"episodes of {cfg.max_episode_steps} steps end within the {SETTLE_TIME_S * 1e3:g} ms ({settle} steps) "
            "start-up window: the settled RMSE is undefined (raise max_episode_steps)"
        )
    return settle


def _settled_rmse(ro: Any, settle: int) -> float:
    from piezohyd_gym.agents.evaluation.stats import window_rmse

    return float(window_rmse(ro.error, ro.active, settle)[1])


def _evaluate_model(model_path: Path, n_episodes: int, eval_seed: int, env_kwargs: dict, settle: int) -> float:
    """Settled RMSE of a saved model on the evaluation episodes (a run that had nothing left to train)."""
    from piezohyd_gym.agents.evaluation.rollout import rollout
    from piezohyd_gym.agents.rl.models import load_sb3_controller

    ctrl = load_sb3_controller(model_path)
    return _settled_rmse(rollout(ctrl, max(1, n_episodes), eval_seed, env_kwargs=env_kwargs), settle)


# ================================================================================ search
@dataclass
class TuneSpec:
    """Everything a search worker needs (picklable: the ``--jobs`` processes get a copy)."""

    algo: str = "ppo"
    n_trials: int = 20
    study_name: str | None = None  # default: the algo
    storage: str | None = None  # default: sqlite:///<results>/tuning/<algo>.db
    search: Path | None = None  # default: the shipped configs/<algo>_search.yml
    config: Path | None = None  # replaces the search file's base
    total_timesteps: int | None = None  # per trial; default the search file's n_timesteps
    n_envs: int | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    n_evaluations: int = 5
    n_eval_episodes: int = 16
    eval_seed: int = 1_000_000
    checkpoint_freq: int | None = None  # default: every evaluation
    seed: int = 0
    #: seeds trained per trial, with the same hyperparameters: ``seed``, ``seed + 1``, ...,
    #: ``seed + trial_seeds - 1``, the same in every trial; the trial's reports and value are
    #: their mean settled RMSE (1: one seed, ``seed``)
    trial_seeds: int = 1
    sampler: str = "tpe"
    pruner: str = "median"
    n_startup_trials: int = 5
    jobs: int = 1
    heartbeat: int = 30
    max_retry: int = 3
    results: Path | None = None
    runs: Path | None = None  # default: ./runs/tune/<study>
    verbose: int = 0

    def resolved(self) -> "TuneSpec":
        from piezohyd_gym.package_data import default_results_dir, shipped_config

        algo = self.algo.lower()
        if algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; expected one of {ALGOS}")
        results = Path(self.results) if self.results else default_results_dir()
        name = self.study_name or algo
        return dataclasses.replace(
            self,
            algo=algo,
            study_name=name,
            results=results,
            storage=self.storage or default_storage(results, "tuning", algo),
            search=Path(self.search) if self.search else shipped_config(f"{algo}_search.yml"),
            runs=Path(self.runs) if self.runs else Path("runs") / "tune" / name,
        )


def _make_sampler(name: str, n_startup: int):
    import optuna

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if name == "tpe":
            return optuna.samplers.TPESampler(n_startup_trials=n_startup, multivariate=True, constant_liar=True)
        if name == "random":
            return optuna.samplers.RandomSampler()
    raise ValueError(f"unknown sampler {name!r}; expected one of {SAMPLERS}")


def _make_pruner(name: str, n_startup: int, total: int, eval_freq: int):
    import optuna

    if name == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=n_startup, n_warmup_steps=total // 3)
    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=eval_freq, reduction_factor=4)
    if name == "none":
        return optuna.pruners.NopPruner()
    raise ValueError(f"unknown pruner {name!r}; expected one of {PRUNERS}")


class _Reporter:
    """``on_eval`` hook of a trial: settled RMSE of each evaluation -> ``trial.report`` / prune.

    The values are also kept in ``<run>/reports.csv`` (timesteps, settled RMSE), so a
    retried trial re-reports those up to its checkpoint before it resumes.  Steps are
    reported at the nominal evaluation step ``eval_freq * (timesteps // eval_freq)``, the
    same for trials whose rollouts end at different step counts.

    ``trial=None`` (one seed of a trial of several): the values are only kept; the trial
    gets the seeds' mean (:func:`_report_means`).
    """

    def __init__(self, trial: Any, path: Path, total: int, eval_freq: int, settle: int):
        self.trial, self.path, self.total, self.eval_freq, self.settle = trial, path, total, eval_freq, settle
        self.rows: list[tuple[int, float]] = []
        self.final: float | None = None

    def _write(self) -> None:
        from piezohyd_gym._atomic import atomic_write_text

        atomic_write_text(self.path, "timesteps,rmse_settled\n" + "".join(f"{t},{v!r}\n" for t, v in self.rows))

    def replay(self, upto: int | None) -> None:
        """Keep and re-report the rows of an earlier attempt up to step ``upto`` (its checkpoint)."""
        rows = []
        if upto is not None and self.path.exists():
            with open(self.path, newline="", encoding="utf-8") as f:
                rows = [(int(r["timesteps"]), float(r["rmse_settled"])) for r in csv.DictReader(f)]
            rows = [r for r in rows if r[0] <= upto]
        self.rows = []
        for t, v in rows:
            self._record(t, v, prune=False)
        self._write()

    def _record(self, timesteps: int, value: float, prune: bool) -> None:
        import optuna

        self.rows.append((timesteps, value))
        if timesteps >= self.total:
            self.final = value
            return
        if self.trial is None:
            return
        if not math.isfinite(value):
            raise optuna.TrialPruned(f"non-finite settled RMSE at step {timesteps}")
        if timesteps > 0:
            self.trial.report(value, step=self.eval_freq * (timesteps // self.eval_freq))
            if prune and self.trial.should_prune():
                raise optuna.TrialPruned(f"pruned at step {timesteps}: settled RMSE {value:.4g}")

    def __call__(self, row: dict, ro: Any) -> None:
        value = _settled_rmse(ro, self.settle)
        try:
            self._record(int(row["timesteps"]), value, prune=True)
        finally:
            self._write()


def _report_means(rep: _Reporter, seeds: Sequence[_Reporter], prune: bool) -> None:
    """Record in ``rep`` (the trial's) the mean of the ``seeds``' values at each step that all of
    them have reached and ``rep`` has not recorded yet, in step order: reported to the trial and,
    with ``prune``, pruned on, as one seed's values are (the final one, at the budget, is kept as
    ``rep.final``).  Steps are nominal (see :class:`_Reporter`).
    """
    def step(t: int) -> int:
        return min(rep.total, rep.eval_freq * (t // rep.eval_freq))

    values = [{step(t): v for t, v in s.rows} for s in seeds]
    done = {t for t, _ in rep.rows}
    try:
        for t in sorted(set(values[0]).intersection(*values[1:]) - done):
            rep._record(t, statistics.fmean(v[t] for v in values), prune)
    finally:
        rep._write()


class _Stopped(Exception):
    """Ends a seed's training at its evaluation when its trial ends without it (pruned, another seed failed)."""


def _rng_state() -> tuple:
    import random

    import numpy as np
    import torch

    return random.getstate(), np.random.get_state(), torch.get_rng_state()


def _set_rng_state(state: tuple) -> None:
    import random

    import numpy as np
    import torch

    random.setstate(state[0])
    np.random.set_state(state[1])
    torch.set_rng_state(state[2])


class _Lockstep:
    """The ``train()`` runs of a trial's seeds, in lockstep: each stops at each of its evaluations
    until the others have reached it.

    Each run is a thread, and only one of them works at a time: :meth:`run` resumes the one
    furthest behind (by its last evaluation step; ``start``: the step each begins from), which
    trains to its next evaluation (its ``on_eval`` hook runs) and parks there; ``after_eval``
    runs after each evaluation, in the calling thread, and may raise (``optuna.TrialPruned``)
    to end the trial: the parked runs then end with :class:`_Stopped`.  Across its pauses a run
    keeps its own global random state (``random``, NumPy, torch: SB3 draws from them), so each
    seed trains exactly as it would alone.
    """

    def __init__(self, runs: Sequence[tuple[Any, Callable]], start: Sequence[int]):
        self.steps = list(start)
        self._outbox: queue.Queue = queue.Queue()
        self._inbox = [queue.Queue() for _ in runs]
        self._rng: list[tuple | None] = [None] * len(runs)
        self._threads = [threading.Thread(target=self._body, args=(i, a, hook), name=f"seed-{a.seed}", daemon=True)
                         for i, (a, hook) in enumerate(runs)]

    def _wait(self, i: int) -> None:
        if self._inbox[i].get() == "stop":
            raise _Stopped
        if self._rng[i] is not None:
            _set_rng_state(self._rng[i])

    def _body(self, i: int, args: Any, on_eval: Callable) -> None:
        from piezohyd_gym.agents.rl.train import train

        def hook(row: dict, ro: Any) -> None:
            on_eval(row, ro)
            self._rng[i] = _rng_state()
            self._outbox.put(("eval", i, int(row["timesteps"])))
            self._wait(i)

        try:
            self._wait(i)
            res = train(args, on_eval=hook)
        except BaseException as exc:  # noqa: BLE001 - handed to run(), which raises it
            self._outbox.put(("error", i, exc))
            return
        self._outbox.put(("done", i, res))

    def run(self, after_eval: Callable[[], None]) -> list:
        """Train every run to its end; their ``TrainResult`` in order."""
        results: list = [None] * len(self._threads)
        live = set(range(len(self._threads)))
        for t in self._threads:
            t.start()
        try:
            while live:
                i = min(live, key=lambda j: (self.steps[j], j))
                self._inbox[i].put("go")
                kind, i, payload = self._outbox.get()
                if kind == "eval":
                    self.steps[i] = payload
                    after_eval()
                elif kind == "done":
                    results[i] = payload
                    live.discard(i)
                else:
                    live.discard(i)
                    raise payload
        except BaseException as exc:
            for j in live:  # all parked, but after a Ctrl-C (then one trains on to its next evaluation)
                self._inbox[j].put("stop")
            if not isinstance(exc, KeyboardInterrupt):
                for t in self._threads:
                    t.join()
            raise
        return results


def _drop_checkpoints(run_dir: Path) -> None:
    """A trial's checkpoints (replay buffers): kept only while it may be resumed."""
    for d in [run_dir, *sorted(run_dir.glob("seed_*"))]:
        shutil.rmtree(d / "checkpoints", ignore_errors=True)


class _TuneObjective:
    def __init__(self, spec: TuneSpec, space: SearchSpace, total: int, eval_freq: int, settle: int):
        self.spec, self.space, self.total, self.eval_freq, self.settle = spec, space, total, eval_freq, settle

    def __call__(self, trial: Any) -> float:
        import optuna

        from piezohyd_gym.agents.rl.train import TrainArgs

        S = _states()
        spec, space = self.spec, self.space
        params = _suggest(trial, space)
        frozen = _trial_of(trial.study, trial.number)
        reason = _claim(trial.study, trial.number, n_target=spec.n_trials, done_states=(S.COMPLETE, S.PRUNED))
        if reason:
            _skip(trial, reason)
        _mark_worker(trial)
        retry = _is_retry(frozen)
        run_dir = Path(spec.runs) / f"trial_{_root_number(frozen):04d}"
        run_dir.mkdir(parents=True, exist_ok=True)
        trial.set_user_attr("run_dir", str(run_dir))
        cfg_path = run_dir / "config.yml"
        from piezohyd_gym._atomic import atomic_write_text

        atomic_write_text(cfg_path, _config_yaml(space.mapping(params, self.total),
                                                 f"trial {trial.number} of study {spec.study_name}"))
        args = TrainArgs(
            algo=spec.algo,
            seed=spec.seed,
            config=cfg_path,
            total_timesteps=self.total,
            n_envs=spec.n_envs,
            env_kwargs=dict(spec.env_kwargs),
            eval_freq=self.eval_freq,
            n_eval_episodes=spec.n_eval_episodes,
            eval_seed=spec.eval_seed,
            checkpoint_freq=spec.checkpoint_freq or self.eval_freq,
            results=spec.results,
            log_dir=run_dir,
            model_out=run_dir / f"{spec.algo}_trial_{_root_number(frozen):04d}.zip",
            curve_out=run_dir / "learning_curve.csv",
            progress_bar=False,
            resume=retry,  # a first attempt never picks up a stale folder of an older study
            verbose=spec.verbose,
        )
        env_kwargs = {**space.mapping(params).get("env_kwargs", {}), **spec.env_kwargs}
        train_trial = self._train_one if spec.trial_seeds == 1 else self._train_seeds
        try:
            value = train_trial(trial, args, env_kwargs)
        except optuna.TrialPruned:
            _drop_checkpoints(run_dir)
            raise
        except (AssertionError, ValueError) as exc:  # as rl-baselines3-zoo: a configuration that gives NaNs
            trial.set_user_attr("error", f"{type(exc).__name__}: {exc}"[:500])
            _drop_checkpoints(run_dir)
            raise optuna.TrialPruned(f"training failed: {type(exc).__name__}: {exc}") from exc
        if not math.isfinite(value):
            raise optuna.TrialPruned("non-finite final settled RMSE")
        # the models, their curves and reports stay; the checkpoints (replay buffers) go
        _drop_checkpoints(run_dir)
        return float(value)

    def _reporter(self, trial: Any, run_dir: Path, resumed_from: int | None) -> _Reporter:
        rep = _Reporter(trial, run_dir / "reports.csv", self.total, self.eval_freq, self.settle)
        rep.replay(resumed_from)
        return rep

    def _final(self, rep: _Reporter, model_path: Path, env_kwargs: dict) -> float:
        """The settled RMSE of a run's final evaluation (a run with nothing left to train: of its model)."""
        if rep.final is not None:
            return rep.final
        return _evaluate_model(model_path, self.spec.n_eval_episodes, self.spec.eval_seed, env_kwargs, self.settle)

    def _train_one(self, trial: Any, args: Any, env_kwargs: dict) -> float:
        """One seed (``spec.seed``): ``train()`` reports each evaluation to the trial."""
        from piezohyd_gym.agents.rl.callbacks import latest_checkpoint
        from piezohyd_gym.agents.rl.train import train

        found = latest_checkpoint(args.log_dir) if args.resume else None
        resumed_from = int(found[1]["num_timesteps"]) if found else None
        trial.set_user_attr("resumed_from", resumed_from)
        rep = self._reporter(trial, args.log_dir, resumed_from)
        res = train(args, on_eval=rep)
        trial.set_user_attr("num_timesteps", int(res.num_timesteps))
        trial.set_user_attr("steps_per_s", round(float(res.steps_per_s), 1) if math.isfinite(res.steps_per_s) else None)
        return self._final(rep, res.model_path, env_kwargs)

    def _train_seeds(self, trial: Any, args: Any, env_kwargs: dict) -> float:
        """``spec.trial_seeds`` seeds in lockstep (:class:`_Lockstep`), each in ``<run>/seed_<s>/``; the
        trial gets their mean at each evaluation step and as its value."""
        from piezohyd_gym.agents.rl.callbacks import latest_checkpoint

        spec = self.spec
        runs, reps, resumed = [], [], []
        for s in range(spec.seed, spec.seed + spec.trial_seeds):
            d = args.log_dir / f"seed_{s}"
            d.mkdir(parents=True, exist_ok=True)
            found = latest_checkpoint(d) if args.resume else None
            resumed.append(int(found[1]["num_timesteps"]) if found else None)
            reps.append(self._reporter(None, d, resumed[-1]))
            runs.append(dataclasses.replace(args, seed=s, log_dir=d, model_out=d / f"{args.model_out.stem}_s{s}.zip",
                                            curve_out=d / "learning_curve.csv"))
        trial.set_user_attr("seeds", [a.seed for a in runs])
        trial.set_user_attr("resumed_from", resumed)
        mean = self._reporter(trial, args.log_dir, None)
        _report_means(mean, reps, prune=False)  # a retry's replayed values
        lock = _Lockstep(list(zip(runs, reps)), start=[r.rows[-1][0] if r.rows else -1 for r in reps])
        t0 = time.perf_counter()
        results = lock.run(lambda: _report_means(mean, reps, prune=True))
        wall = time.perf_counter() - t0
        trained = sum(r.num_timesteps - (f or 0) for r, f in zip(results, resumed))
        trial.set_user_attr("num_timesteps", [int(r.num_timesteps) for r in results])
        trial.set_user_attr("steps_per_s", round(trained / wall, 1) if trained > 0 and wall > 0 else None)
        values = [self._final(rep, r.model_path, env_kwargs) for rep, r in zip(reps, results)]
        trial.set_user_attr("seed_values", values)
        return statistics.fmean(values)


def _tune_setup(spec: TuneSpec):
    """Search space, per-trial budget, evaluation interval, settle steps (checked before any trial)."""
    from piezohyd_gym.agents.rl.train import check_env_kwargs

    space = load_search_space(spec.search, spec.algo, spec.config)
    total = int(spec.total_timesteps if spec.total_timesteps is not None else space.n_timesteps)
    if total < 1:
        raise ValueError(f"the per-trial budget must be >= 1 step, got {total}")
    if spec.n_evaluations < 1:
        raise ValueError(f"--n-evaluations must be >= 1, got {spec.n_evaluations}")
    if spec.n_eval_episodes < 1:
        raise ValueError(f"--n-eval-episodes must be >= 1, got {spec.n_eval_episodes}")
    if spec.trial_seeds < 1:
        raise ValueError(f"--trial-seeds must be >= 1, got {spec.trial_seeds}")
    eval_freq = max(1, total // spec.n_evaluations)
    base_env = space.mapping({}).get("env_kwargs") or {}
    check_env_kwargs(base_env, spec.env_kwargs, str(space.base))
    settle = _settle_steps({**base_env, **spec.env_kwargs})
    return space, total, eval_freq, settle


def _open_tune_study(spec: TuneSpec, space: SearchSpace, total: int, eval_freq: int, pruner: Any = None,
                     sampler: Any = None):
    import optuna

    storage = make_storage(spec.storage, spec.heartbeat, max_retry=spec.max_retry)
    study = optuna.create_study(
        study_name=spec.study_name,
        storage=storage,
        sampler=sampler or _make_sampler(spec.sampler, spec.n_startup_trials),
        pruner=pruner or _make_pruner(spec.pruner, spec.n_startup_trials, total, eval_freq),
        direction="minimize",
        load_if_exists=True,
    )
    _check_study_attrs(study, {
        "kind": "tune",
        "algo": spec.algo,
        "metric": "settled RMSE on the training-time evaluation episodes (minimize)",
        "search_space": space.identity(),
        "trial_timesteps": total,
        "n_envs": spec.n_envs,
        "env_kwargs": spec.env_kwargs,
        "n_eval_episodes": spec.n_eval_episodes,
        "eval_seed": spec.eval_seed,
        "n_evaluations": spec.n_evaluations,
        "seed": spec.seed,
        "trial_seeds": spec.trial_seeds,
    }, older={"trial_seeds": 1})
    return study, storage


def _tune_status(n_trials: int) -> Callable[[list], tuple[bool, bool]]:
    S = _states()

    def status(trials: list) -> tuple[bool, bool]:
        done = sum(t.state in (S.COMPLETE, S.PRUNED) for t in trials)
        running = sum(t.state == S.RUNNING and "skipped" not in t.user_attrs for t in trials)
        waiting = sum(t.state == S.WAITING for t in trials)
        return done >= n_trials, waiting > 0 or done + running < n_trials

    return status


def tune_worker(spec: TuneSpec, pruner: Any = None, sampler: Any = None) -> None:
    """One search worker: claim trials of the study until it has ``n_trials`` finished ones."""
    spec = spec.resolved()
    space, total, eval_freq, settle = _tune_setup(spec)
    study, storage = _open_tune_study(spec, space, total, eval_freq, pruner, sampler)
    _work(study, _TuneObjective(spec, space, total, eval_freq, settle), _tune_status(spec.n_trials),
          poll_s=min(5.0, spec.heartbeat), retry=storage.get_heartbeat_stale_trial_callback())


def tune(spec: TuneSpec, pruner: Any = None, sampler: Any = None) -> dict[str, Any]:
    """Run the search (``spec.jobs`` local workers) and write its report; returns :func:`write_report`'s dict.

    ``pruner`` / ``sampler``: Optuna objects replacing ``spec.pruner`` / ``spec.sampler``
    (in-process only: with ``jobs > 1`` each process builds its own from the names).
    """
    spec = spec.resolved()
    space, total, eval_freq, _ = _tune_setup(spec)  # errors here, once, before any process starts
    study, _ = _open_tune_study(spec, space, total, eval_freq)  # created once, before the workers race
    _enqueue_trials(study, space)
    if spec.jobs > 1:
        if pruner is not None or sampler is not None:
            raise ValueError("pruner / sampler objects need jobs=1 (the worker processes build theirs from the names)")
        _spawn(tune_worker, spec, spec.jobs)
    else:
        tune_worker(spec, pruner, sampler)
    return write_report(study, space, Path(spec.results) / "tuning", spec.study_name)


# ================================================================================ report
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
        dur = (t.datetime_complete - t.datetime_start).total_seconds() if t.datetime_complete and t.datetime_start else None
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


def _seeds_note(t: Any) -> str:
    """``" (mean of seeds 0, 1: 0.071, 0.074; sd 0.0021)"`` for a trial of several seeds, else ``""``."""
    vals = t.user_attrs.get("seed_values")
    if not vals:
        return ""
    return (f" (mean of seeds {', '.join(str(s) for s in t.user_attrs['seeds'])}: "
            f"{', '.join(f'{v:.4g}' for v in vals)}; sd {statistics.stdev(vals):.2g})")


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

    S = _states()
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

    from piezohyd_gym._atomic import atomic_savefig

    S = _states()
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
        ax1.plot([t.number for t in pruned], [t.intermediate_values[max(t.intermediate_values)] for t in pruned],
                 "x", color="0.5", label="pruned (last report)")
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


def write_report(study: Any, space: SearchSpace, out_dir: Path, name: str) -> dict[str, Any]:
    """``<name>.csv`` (all trials), ``<name>_best.yml`` (the best trial's config), ``<name>.png``.

    The best config is the base config with the best trial's values, its ``n_timesteps`` the
    base's (a full run; ``piezohyd train --total-timesteps`` sets another).  Returns the
    paths, the best trial (or ``None``) and the note on the importances.
    """
    from piezohyd_gym._atomic import atomic_write_text

    S = _states()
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
            f"{study.user_attrs.get('trial_timesteps', '?')} steps{_seeds_note(best)}.\n"
            f"Base config {_display_path(space.base)} with the trial's values (and the study's --env-kwarg / --n-envs);\n"
            "n_timesteps is the base's (the full run).\n"
            f"Train it: piezohyd train --algo {space.algo} --config {files['best']} --seeds 0-2"
        )
        atomic_write_text(files["best"], _config_yaml(mapping, header))
    imp, note = _importances(study)
    _plot(study, imp, note, files["plot"])
    counts = {s.name: 0 for s in (S.COMPLETE, S.PRUNED, S.FAIL, S.RUNNING, S.WAITING)}
    for t in study.get_trials(deepcopy=False):
        counts[t.state.name] = counts.get(t.state.name, 0) + 1
    return {"files": files, "best": best, "importances": imp, "importances_note": note, "counts": counts}


# ========================================================================== seeds study
def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"0,3,5"``, ``"0-3,8"`` -> sorted distinct seeds."""
    out: set[int] = set()
    for part in str(text).split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)\s*-\s*(\d+)", part)
        if m:
            lo, hi = int(m.group(1)), int(m.group(2))
            if hi < lo:
                raise argparse.ArgumentTypeError(f"--seeds {text}: empty range {part!r}")
            out.update(range(lo, hi + 1))
        elif re.fullmatch(r"\d+", part):
            out.add(int(part))
        else:
            raise argparse.ArgumentTypeError(f"--seeds {text}: expected seeds like 0-9 or 0,3,5, got {part!r}")
    return sorted(out)


@dataclass
class SeedsSpec:
    """A multi-seed training: the :class:`~piezohyd_gym.agents.rl.train.TrainArgs` of every seed, and the study."""

    train: Any  # TrainArgs (its seed, log_dir, model_out, curve_out are per seed)
    seeds: list[int] = field(default_factory=list)
    jobs: int = 1
    study_name: str | None = None
    storage: str | None = None
    heartbeat: int = 30
    max_retry: int = 3

    def resolved(self) -> "SeedsSpec":
        from piezohyd_gym.package_data import default_results_dir

        t = self.train
        for name in ("log_dir", "model_out", "curve_out"):
            if getattr(t, name) is not None:
                raise ValueError(f"--{name.replace('_', '-')} names one run; with --seeds each seed has its own "
                                 "(runs/<algo>_s<seed>, <results>/models/<algo>_s<seed>.zip)")
        if not self.seeds:
            raise ValueError("no seeds")
        results = Path(t.results) if t.results else default_results_dir()
        t = dataclasses.replace(t, results=results)
        a = t.resolved()
        return dataclasses.replace(
            self,
            train=t,
            seeds=sorted(set(int(s) for s in self.seeds)),
            study_name=self.study_name or _seeds_study_name(a, self.seeds),
            storage=self.storage or default_storage(results, "seeds", a.algo),
        )


def _seeds_study_name(a: Any, seeds: Sequence[int]) -> str:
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
    digest = hashlib.sha1(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:10]
    return f"{a.algo}_seeds_{digest}"


class _FinalRMSE:
    def __init__(self, settle: int):
        self.settle = settle
        self.value: float | None = None

    def __call__(self, row: dict, ro: Any) -> None:
        self.value = _settled_rmse(ro, self.settle)


class _SeedObjective:
    def __init__(self, spec: SeedsSpec, settle: int, env_kwargs: dict):
        self.spec, self.settle, self.env_kwargs = spec, settle, env_kwargs

    def __call__(self, trial: Any) -> float:
        from piezohyd_gym.agents.rl.train import train

        spec = self.spec
        seed = int(trial.suggest_categorical("seed", spec.seeds))
        frozen = _trial_of(trial.study, trial.number)
        reason = _claim(trial.study, trial.number, seeds=spec.seeds, seed=seed)
        if reason:
            _skip(trial, reason)
        _mark_worker(trial)
        retry = _is_retry(frozen)
        a = dataclasses.replace(spec.train, seed=seed, resume=spec.train.resume or retry, progress_bar=False)
        r = a.resolved()
        trial.set_user_attr("run_dir", str(r.log_dir))
        trial.set_user_attr("model", str(r.model_out))
        cap = _FinalRMSE(self.settle)
        res = train(a, on_eval=cap)
        trial.set_user_attr("num_timesteps", int(res.num_timesteps))
        trial.set_user_attr("resumed_from", res.resumed_from)
        value = cap.value
        if value is None:  # nothing left to train (or no evaluations): evaluate the saved model once
            value = _evaluate_model(res.model_path, a.n_eval_episodes or 16, a.eval_seed, self.env_kwargs, self.settle)
        return float(value) if math.isfinite(value) else 1.0


def _seeds_status(seeds: Sequence[int]) -> Callable[[list], tuple[bool, bool]]:
    S = _states()

    def status(trials: list) -> tuple[bool, bool]:
        done = {_seed_of(t, seeds) for t in trials if t.state == S.COMPLETE}
        held = done | {_seed_of(t, seeds) for t in trials
                       if t.state in (S.RUNNING, S.WAITING) and "skipped" not in t.user_attrs}
        waiting = any(t.state == S.WAITING for t in trials)
        return set(seeds) <= done, waiting or not set(seeds) <= held

    return status


def _requeue_failed_seeds(study: Any, seeds: Sequence[int], max_retry: int | None, retry: Callable) -> None:
    """Queue again (Optuna's retry callback) each seed whose only trials failed (a crash, Ctrl-C).

    A seed whose retries are used up stops the worker with an error naming its last trial.
    """
    S = _states()
    trials = [t for t in study.get_trials(deepcopy=False) if "skipped" not in t.user_attrs]
    for s in seeds:
        mine = [t for t in trials if _seed_of(t, seeds) == s]
        if not mine or any(t.state in (S.COMPLETE, S.RUNNING, S.WAITING) for t in mine):
            continue
        last = max((t for t in mine if t.state == S.FAIL), key=lambda t: t.number, default=None)
        if last is None:
            continue
        if max_retry is not None and len(last.system_attrs.get("retry_history", [])) >= max_retry:
            raise RuntimeError(f"seed {s} failed {max_retry + 1} times (last: trial {last.number}); "
                               "see its run folder, or use another --study-name to start over")
        retry(study, copy.deepcopy(last))


def _open_seeds_study(spec: SeedsSpec):
    import optuna

    storage = make_storage(spec.storage, spec.heartbeat, max_retry=spec.max_retry)
    study = optuna.create_study(
        study_name=spec.study_name,
        storage=storage,
        sampler=optuna.samplers.GridSampler({"seed": list(spec.seeds)}),
        direction="minimize",
        load_if_exists=True,
    )
    a = spec.train.resolved()
    _check_study_attrs(study, {"kind": "seeds", "algo": a.algo, "seeds": list(spec.seeds),
                               "metric": "settled RMSE of the final evaluation (not optimized)"})
    return study, storage


def _seeds_setup(spec: SeedsSpec) -> tuple[int, dict]:
    from piezohyd_gym.agents.rl.zoo_config import load_algo_config
    from piezohyd_gym.agents.rl.train import check_env_kwargs

    a = spec.train.resolved()
    cfg = load_algo_config(a.config, a.algo)
    check_env_kwargs(cfg.env_kwargs, a.env_kwargs, str(a.config))
    env_kwargs = {**cfg.env_kwargs, **a.env_kwargs}
    return _settle_steps(env_kwargs), env_kwargs


def seeds_worker(spec: SeedsSpec) -> None:
    """One multi-seed worker: claim seeds of the study until every seed is trained."""
    spec = spec.resolved()
    settle, env_kwargs = _seeds_setup(spec)
    study, storage = _open_seeds_study(spec)
    retry = storage.get_heartbeat_stale_trial_callback()
    _work(study, _SeedObjective(spec, settle, env_kwargs), _seeds_status(spec.seeds),
          poll_s=min(5.0, spec.heartbeat), retry=retry,
          before_each=lambda: _requeue_failed_seeds(study, spec.seeds, spec.max_retry, retry))


def train_seeds(spec: SeedsSpec) -> list[dict[str, Any]]:
    """Train every seed once (``spec.jobs`` local workers); one summary row per seed."""
    spec = spec.resolved()
    _seeds_setup(spec)
    study, _ = _open_seeds_study(spec)
    _spawn(seeds_worker, spec, spec.jobs)
    S = _states()
    rows = []
    for s in spec.seeds:
        done = [t for t in study.get_trials(deepcopy=False, states=(S.COMPLETE,)) if _seed_of(t, spec.seeds) == s]
        t = done[-1] if done else None
        rows.append({
            "seed": s,
            "trial": t.number if t else None,
            "rmse_settled": t.value if t else None,
            "num_timesteps": t.user_attrs.get("num_timesteps") if t else None,
            "resumed_from": t.user_attrs.get("resumed_from") if t else None,
            "worker": t.user_attrs.get("worker") if t else None,
            "model": t.user_attrs.get("model") if t else None,
        })
    return rows


# ==================================================================================== CLI
def add_tune_arguments(p: argparse.ArgumentParser) -> None:
    from piezohyd_gym.agents.rl.train import parse_env_kwarg

    d = TuneSpec()
    p.add_argument("--algo", choices=ALGOS, default=d.algo, help="algorithm (default ppo)")
    p.add_argument("--n-trials", type=int, required=True,
                   help="the study's target: run until it holds this many COMPLETE or PRUNED trials (all workers together)")
    p.add_argument("--study-name", default=None, help="study name (default: the algo); the same on every worker")
    p.add_argument("--storage", default=None,
                   help="Optuna storage URL (default sqlite:///<results>/tuning/<algo>.db); e.g. "
                   "postgresql+psycopg2://user:pw@host:5432/optuna (pip install psycopg2-binary) to share the study "
                   "across machines")
    p.add_argument("--search", type=Path, default=None, help="search-space YAML (default: the shipped configs/<algo>_search.yml)")
    p.add_argument("--config", type=Path, default=None, help="base config replacing the search file's base")
    p.add_argument("--total-timesteps", type=lambda s: int(float(s)), default=None,
                   help="training steps per trial (default: n_timesteps of the search file)")
    p.add_argument("--n-envs", type=int, default=None, help="sub-envs (default: the config's)")
    p.add_argument("--env-kwarg", dest="env_kwargs", type=parse_env_kwarg, action="append", default=[],
                   metavar="KEY=VALUE", help="keyword argument of PiezoHydraulic-v0, repeatable (as for train)")
    p.add_argument("--n-evaluations", type=int, default=d.n_evaluations,
                   help=f"evaluations (reports to the pruner) per trial (default {d.n_evaluations})")
    p.add_argument("--n-eval-episodes", type=int, default=d.n_eval_episodes,
                   help=f"evaluation episodes (default {d.n_eval_episodes}; seeds 1000000+, never the benchmark's)")
    p.add_argument("--checkpoint-freq", type=lambda s: int(float(s)), default=None,
                   help="checkpoint every N steps within a trial (default: at every evaluation)")
    p.add_argument("--seed", type=int, default=d.seed, help="training seed of every trial (default 0)")
    p.add_argument("--trial-seeds", type=int, default=d.trial_seeds, metavar="K",
                   help="seeds trained per trial, --seed to --seed + K - 1, the same in every trial, in lockstep: the "
                   "trial's reports (to the pruner) and its value are their mean settled RMSE (default 1; K times "
                   "the training of a trial)")
    p.add_argument("--sampler", choices=SAMPLERS, default=d.sampler, help="Optuna sampler (default tpe)")
    p.add_argument("--pruner", choices=PRUNERS, default=d.pruner, help="Optuna pruner (default median)")
    p.add_argument("--n-startup-trials", type=int, default=d.n_startup_trials,
                   help=f"random trials before TPE, and trials before the median pruner prunes (default {d.n_startup_trials})")
    _add_worker_arguments(p, d.heartbeat, d.max_retry)
    p.add_argument("--results", type=Path, default=None, help="output folder (default ./results): <results>/tuning/")
    p.add_argument("--runs", type=Path, default=None, help="trial run folders (default ./runs/tune/<study>)")
    p.add_argument("--verbose", type=int, default=d.verbose, help="SB3 verbosity (default 0)")


def _add_worker_arguments(p: argparse.ArgumentParser, heartbeat: int, max_retry: int) -> None:
    p.add_argument("--jobs", type=int, default=1, help="local worker processes (default 1)")
    p.add_argument("--heartbeat", type=int, default=heartbeat,
                   help=f"seconds between a running trial's heartbeats (default {heartbeat}); a trial silent for twice "
                   "that is taken to be dead, marked FAIL and queued again")
    p.add_argument("--max-retry", type=int, default=max_retry,
                   help=f"times a dead worker's trial is queued again (default {max_retry})")


def seeds_option_defaults() -> dict[str, Any]:
    """The ``train`` options that only mean something with ``--seeds``, and their defaults."""
    d = SeedsSpec(train=None)
    return {"study_name": d.study_name, "storage": d.storage, "jobs": d.jobs, "heartbeat": d.heartbeat,
            "max_retry": d.max_retry}


def add_seeds_arguments(p: argparse.ArgumentParser) -> None:
    """``--seeds`` and its study options, for ``piezohyd train``."""
    p.add_argument("--seeds", type=parse_seeds, default=None, metavar="SEEDS",
                   help="train several seeds (0-9, 0,3,5) as the trials of an Optuna study (GridSampler over the seed): "
                   "each seed once, on whichever worker claims it; replaces --seed")
    p.add_argument("--study-name", default=None,
                   help="with --seeds: study name (default <algo>_seeds_<hash of the training arguments>)")
    p.add_argument("--storage", default=None,
                   help="with --seeds: Optuna storage URL (default sqlite:///<results>/seeds/<algo>.db)")
    d = SeedsSpec(train=None)
    p.add_argument("--jobs", type=int, default=d.jobs, help="with --seeds: local worker processes (default 1)")
    p.add_argument("--heartbeat", type=int, default=d.heartbeat,
                   help=f"with --seeds: seconds between heartbeats (default {d.heartbeat}); see piezohyd tune --help")
    p.add_argument("--max-retry", type=int, default=d.max_retry,
                   help=f"with --seeds: times a dead worker's seed is queued again (default {d.max_retry})")


def _spec_from_namespace(ns: argparse.Namespace) -> TuneSpec:
    names = {f.name for f in dataclasses.fields(TuneSpec)}
    kw = {k: v for k, v in vars(ns).items() if k in names}
    kw["env_kwargs"] = dict(kw.get("env_kwargs") or [])
    return TuneSpec(**kw)


def run_tune_from_namespace(ns: argparse.Namespace) -> int:
    from piezohyd_gym.agents.rl.train import EnvKwargError

    spec = _spec_from_namespace(ns)
    try:
        out = tune(spec)
    except (EnvKwargError, FileNotFoundError, ValueError) as exc:  # usage: a bad space, flag or study name
        print(f"piezohyd tune: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("piezohyd tune: interrupted; the trial was queued again: rerun the same command to continue",
              file=sys.stderr)
        return 130
    c = out["counts"]
    print(f"study {spec.study_name or spec.algo}: {c['COMPLETE']} complete, {c['PRUNED']} pruned, {c['FAIL']} failed "
          f"or skipped, {c['RUNNING']} running elsewhere")
    if out["best"] is not None:
        b = out["best"]
        print(f"best: trial {b.number}, settled RMSE {b.value:.5g}{_seeds_note(b)}; "
              f"{', '.join(f'{k}={v}' for k, v in b.params.items())}")
    print(f"{out['importances_note']}")
    print("wrote " + ", ".join(str(p) for p in out["files"].values()))
    return 0


def run_seeds_from_namespace(ns: argparse.Namespace) -> int:
    from piezohyd_gym.agents.rl.train import EnvKwargError, args_from_namespace

    spec = SeedsSpec(train=args_from_namespace(ns), seeds=ns.seeds, jobs=ns.jobs, study_name=ns.study_name,
                     storage=ns.storage, heartbeat=ns.heartbeat, max_retry=ns.max_retry)
    try:
        rows = train_seeds(spec)
    except (EnvKwargError, FileNotFoundError, ValueError) as exc:
        print(f"piezohyd train: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("piezohyd train: interrupted; rerun the same command to continue (each seed resumes from its "
              "checkpoint)", file=sys.stderr)
        return 130
    print("seed  trial  steps     settled RMSE  resumed from  worker                model")
    for r in rows:
        rm = f"{r['rmse_settled']:.4f}" if r["rmse_settled"] is not None else "-"
        print(f"{r['seed']:<5} {r['trial'] if r['trial'] is not None else '-':<6} {r['num_timesteps'] or '-':<9} "
              f"{rm:<13} {r['resumed_from'] if r['resumed_from'] is not None else '-':<13} "
              f"{r['worker'] or '-':<21} {r['model'] or '-'}")
    return 0 if all(r["trial"] is not None for r in rows) else 1
