"""The workers of a study: its storage, the claim on a trial, the loop that runs trials, the processes.

Every worker (a ``--jobs`` process, or the same command on another machine with the same
``--storage`` and ``--study-name``) runs :func:`work`: it claims trials until the study is
done (``piezohyd tune``: ``--n-trials`` COMPLETE or PRUNED trials; ``train --seeds``: every
seed COMPLETE), then returns; when all remaining trials are running elsewhere it waits for
them, so it can take over one whose worker dies.  Storage (:func:`make_storage`): an Optuna
``RDBStorage`` (SQLite by default, any SQLAlchemy URL) with a heartbeat: a killed worker's
trial stops beating, the next worker to look (after the grace period, ``2 x --heartbeat``)
marks it FAIL and Optuna's ``RetryHeartbeatStaleTrialCallback`` queues a copy (same
parameters, same grid point) that the next free worker pops; the copy trains in the dead
trial's run folder and resumes from its last checkpoint.  A Ctrl-C'd trial is queued again
the same way.  FAIL trials are never counted.

Two workers can ask for a trial at the same moment, and Optuna then creates one trial too
many (and a ``GridSampler`` may hand out a seed twice).  So before it trains, a trial
checks the storage (:func:`claim`): a trial with as many earlier live or finished trials as
the target, or whose seed an earlier live or finished trial holds, does not train and ends
as FAIL with the user attribute ``skipped`` (the reason, :func:`skip`) -- so no trial is
counted twice and no seed is trained twice.

The local worker processes (:func:`spawn`) come from :func:`mp_context`.
"""

from __future__ import annotations

import copy
import json
import logging
import multiprocessing as mp
import os
import socket
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from piezohyd_gym.errors import InputError

__all__ = [
    "StorageError",
    "Skipped",
    "default_storage",
    "check_storage",
    "make_storage",
    "redact_url",
    "check_study_attrs",
    "states",
    "trial_of",
    "is_retry",
    "root_number",
    "seed_of",
    "claim",
    "skip",
    "mark_worker",
    "work",
    "mp_context",
    "spawn",
]


class StorageError(InputError):
    """A ``--storage`` URL that cannot be opened: not a URL, a SQLite folder that does not exist, a
    missing database driver, a database that refuses the connection (the URL in it redacted)."""


class Skipped(Exception):
    """A trial that did not train: the study already had its trials, or its seed was taken."""


def default_storage(results: Path, kind: str, algo: str) -> str:
    """``sqlite:///<results>/<tuning|seeds>/<algo>.db``."""
    return f"sqlite:///{Path(results) / kind / f'{algo}.db'}"


#: query parameters of a database URL that carry a secret (psycopg2, PyMySQL, ... read a password from them)
SECRET_QUERY_KEYS = frozenset({"password", "passwd", "pwd", "sslpassword", "secret", "token", "access_token"})
_EXAMPLE = "sqlite:///results/tuning/ppo.db or postgresql+psycopg2://user:pw@host:5432/optuna"


def _parse_url(url: str):
    """SQLAlchemy's ``URL`` of ``url``; ``None`` for text that is not a database URL."""
    from sqlalchemy.engine import make_url

    try:
        return make_url(url)
    except Exception:  # noqa: BLE001 - ArgumentError, ValueError, ...: not a URL
        return None


def _unencoded_at(url: str) -> bool:
    """Whether the text of ``url`` between ``://`` and its last ``@`` (the user name and password)
    holds another ``@``: SQLAlchemy ends the password at the first one and reads the rest (a ``/`` or
    ``?`` of the password included) as the host, database or query.  SQLite URLs have no password."""
    scheme, sep, rest = url.partition("://")
    if not sep or scheme.split("+")[0].strip().lower() == "sqlite":
        return False
    return "@" in rest.rpartition("@")[0]


def redact_url(url: str) -> str:
    """``url`` as it may be printed: its password, and any secret query parameter, as ``***``.

    Through SQLAlchemy's URL parser (``make_url``, ``render_as_string(hide_password=True)``),
    for every dialect (``sqlite``, ``postgresql+psycopg2``, ``mysql+pymysql``, ...), query
    strings (``?password=...``) included; a URL with nothing to hide is returned as it was
    written.  A URL whose user name or password holds an unencoded ``@`` (:func:`_unencoded_at`),
    and text the parser does not read, are redacted conservatively: everything between ``://``
    (or the start) and the last ``@``.
    """
    if _unencoded_at(url):
        return redact_url(f"{url.partition('://')[0]}://***@{url.rpartition('@')[2]}")
    u = _parse_url(url)
    if u is None:
        if "@" not in url:
            return url
        head, sep, rest = url.rpartition("://")[0], "://" in url, url.rpartition("@")[2]
        return f"{head}://***@{rest}" if sep else f"***@{rest}"
    secret = {k: "***" for k in u.query if k.lower() in SECRET_QUERY_KEYS}
    if u.password is None and not secret:
        return url
    return u.update_query_dict(secret).render_as_string(hide_password=True).replace("%2A%2A%2A", "***")


def _hide(text: str, url: str) -> str:
    """``text`` with the password of ``url`` (and its secret query values) replaced by ``***``."""
    u = _parse_url(url)
    secrets = [] if u is None else [u.password, *(v for k, v in u.query.items() if k.lower() in SECRET_QUERY_KEYS)]
    for value in secrets:
        for v in value if isinstance(value, tuple) else (value,):
            if v:
                text = text.replace(str(v), "***")
    return text


def check_storage(url: str, make_folder: bool = False, flag: str = "--storage") -> None:
    """Refuse, before anything is created, a storage URL that cannot work (:class:`StorageError`,
    naming ``flag`` and the redacted URL): text that is not a database URL; for SQLite, a file
    whose folder does not exist (``make_folder``: create it, for the default storage) or is a file.
    """
    u = _parse_url(url)
    if u is None:
        raise StorageError(f"{flag} {redact_url(url)}: not a database URL; expected e.g. {_EXAMPLE}")
    if _unencoded_at(url):
        raise StorageError(
            f"{flag} {redact_url(url)}: the user name or password holds an unencoded '@', which the database "
            "library reads as the end of the password; write it as %40 (urllib.parse.quote_plus encodes a password)"
        )
    if u.get_backend_name() != "sqlite":
        return
    db = u.database
    if not db or db == ":memory:" or db.startswith("file:"):
        return
    folder = Path(db).parent
    if make_folder and not folder.exists():
        folder.mkdir(parents=True, exist_ok=True)
    if not folder.exists():
        raise StorageError(
            f"{flag} {redact_url(url)}: the folder {folder} does not exist; create it first "
            "(only the default storage's folder is created)"
        )
    if not folder.is_dir():
        raise StorageError(f"{flag} {redact_url(url)}: {folder} is a file, not a folder")
    if Path(db).is_dir():
        raise StorageError(f"{flag} {redact_url(url)}: {db} is a folder, not a database file")


def make_storage(
    url: str,
    heartbeat_s: int = 30,
    grace_s: int | None = None,
    max_retry: int | None = 3,
    make_folder: bool = False,
):
    """An Optuna ``RDBStorage`` with heartbeat and ``RetryHeartbeatStaleTrialCallback``.

    The URL is checked first (:func:`check_storage`; ``make_folder``: create the folder of a
    SQLite file, which the default storage asks for; a folder the user named must exist).
    SQLite connections wait up to 60 s for a lock (several worker processes write to one
    file).  A URL that cannot be opened raises :class:`StorageError`, the URL redacted
    (:func:`redact_url`).
    """
    import optuna
    import sqlalchemy.exc
    from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

    check_storage(url, make_folder)
    engine_kwargs: dict[str, Any] = {}
    if url.startswith("sqlite:"):
        engine_kwargs = {"connect_args": {"timeout": 60}}
    if int(heartbeat_s) < 1:
        raise InputError(f"--heartbeat must be >= 1 s, got {heartbeat_s!r}")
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
            f"--storage {redact_url(url)}: its database driver is not installed ({cause}); for PostgreSQL: "
            "pip install psycopg2-binary and write postgresql+psycopg2://user:pw@host:5432/db (SQLAlchemy 2.1 "
            "reads a bare postgresql:// as psycopg 3: pip install 'psycopg[binary]')"
        ) from None
    except sqlalchemy.exc.SQLAlchemyError as exc:  # an unknown dialect, a refused connection, a bad file
        reason = _hide(str(getattr(exc, "orig", None) or exc).strip().splitlines()[0], url)
        raise StorageError(f"--storage {redact_url(url)}: cannot open the database: {reason}") from None


def check_study_attrs(study: Any, attrs: dict[str, Any], older: dict[str, Any] | None = None) -> None:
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
            raise InputError(
                f"study {study.study_name!r} was created with another {k} ({json.dumps(have[k], default=str)[:200]}); "
                f"this run has {json.dumps(v, default=str)[:200]}: use another --study-name"
            )


def states():
    from optuna.trial import TrialState

    return TrialState


def trial_of(study: Any, number: int):
    for t in study.get_trials(deepcopy=False):
        if t.number == number:
            return t
    raise KeyError(number)


def is_retry(frozen: Any) -> bool:
    return "failed_trial" in frozen.system_attrs


def root_number(frozen: Any) -> int:
    """The number of the first trial of a retry series (its run folder)."""
    return int(frozen.system_attrs.get("failed_trial", frozen.number))


def seed_of(t: Any, seeds: Sequence[int] = ()) -> int | None:
    """The seed of a trial of a seeds study; ``None`` until its objective has drawn it.

    (Not from the ``grid_id`` system attribute: ``GridSampler`` numbers a shuffled grid.)
    """
    return int(t.params["seed"]) if "seed" in t.params else None


def claim(
    study: Any,
    number: int,
    *,
    n_target: int | None = None,
    done_states: tuple = (),
    seeds: Sequence[int] | None = None,
    seed: int | None = None,
    wait_s: float = 30.0,
) -> str | None:
    """``None`` if trial ``number`` may train, else why not (see the module docstring).

    Earlier trials win: a trial does not train when ``n_target`` earlier trials are live
    (RUNNING, WAITING) or done, or when its ``seed`` is held by a COMPLETE trial or an
    earlier live one.  An earlier live trial whose seed is not recorded yet (its worker is
    between creating it and drawing its grid point) is waited for, up to ``wait_s``.
    """
    S = states()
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
                s = seed_of(t, seeds)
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


def skip(trial: Any, reason: str) -> None:
    trial.set_user_attr("skipped", reason)
    print(f"[{os.getpid()}] trial {trial.number} not run: {reason}", file=sys.stderr)
    raise Skipped(reason)


class _DropSkipped:
    """Logging filter: Optuna's "Trial k failed ... Skipped(...)" warning (with a traceback) for a skipped trial."""

    def filter(self, record) -> bool:
        return "Skipped(" not in record.getMessage()


def _quiet_skips() -> None:
    log = logging.getLogger("optuna.study._optimize")
    if not any(isinstance(f, _DropSkipped) for f in log.filters):
        log.addFilter(_DropSkipped())


def mark_worker(trial: Any) -> None:
    trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")


def work(
    study: Any,
    objective: Callable[[Any], float],
    status: Callable[[list], tuple[bool, bool]],
    *,
    poll_s: float,
    retry: Callable[[Any, Any], None],
    before_each: Callable[[], None] | None = None,
    after_each: Callable[[list], None] | None = None,
    log: Callable[[str], None] = print,
) -> None:
    """Claim and run trials of ``study`` until ``status(trials)`` says it is done.

    ``status(trials) -> (done, may_start)``: ``may_start`` when a new trial is wanted (or
    a WAITING one, a retry, can be popped).  Otherwise the worker waits for the trials
    running elsewhere, and every ``poll_s`` fails those whose heartbeat stopped (their
    retries then come back as WAITING trials).  ``retry(study, frozen_trial)`` (the
    storage's ``RetryHeartbeatStaleTrialCallback``) queues a Ctrl-C'd trial again.
    ``after_each(trials)`` (e.g. a progress bar) sees the study's trials at each turn.
    """
    import optuna

    S = states()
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
        trials = study.get_trials(deepcopy=False)
        if after_each is not None:
            after_each(trials)
        done, may_start = status(trials)
        if done:
            return
        if not may_start:
            if not said_wait:
                log(
                    f"[{os.getpid()}] waiting for the trials running elsewhere "
                    "(a dead worker's trial is taken over after the heartbeat grace period)"
                )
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
                t = trial_of(study, n)
                if t.state == S.FAIL and "skipped" not in t.user_attrs:
                    retry(study, copy.deepcopy(t))
            raise


#: modules the worker processes import once, in the fork server, before it forks them
#: (torch._dynamo: torch.optim imports it lazily at the first optimizer, ~3 s; scipy.stats: the
#: benchmark's statistics, ~2 s)
#: (hpo.tune imports the other hpo modules but seeds; rl.train imports rl.models, rl.zoo_config)
_PRELOAD = [
    "piezohyd_gym.agents.hpo.tune",
    "piezohyd_gym.agents.hpo.seeds",
    "piezohyd_gym.agents.rl.train",
    "piezohyd_gym.agents.rl.callbacks",
    "piezohyd_gym.agents.benchmark.run",
    "piezohyd_gym.envs.vector_env",
    "stable_baselines3",
    "optuna",
    "optuna.storages",
    "sqlalchemy",
    "torch",
    "torch._dynamo",
]


def mp_context():
    """The ``multiprocessing`` context of the worker processes.

    ``forkserver`` where there is one (as SB3's ``SubprocVecEnv``): each worker is forked
    from a fresh server process that imported torch, SB3 and Optuna once, so no worker
    inherits a parent's SQLite connections or OpenMP threads, and none pays the imports
    again; ``spawn`` elsewhere.
    """
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(_PRELOAD)
        return ctx
    return mp.get_context("spawn")


def _quiet_worker(target: Callable, spec: Any) -> None:
    """A worker process's body: ``target(spec)``; a Ctrl-C ends it with exit code 130 and no traceback
    (the trial it ran was queued again by :func:`work`; the parent reports the interrupt, once)."""
    try:
        target(spec)
    except KeyboardInterrupt:
        sys.exit(130)


def spawn(
    target: Callable, spec: Any, jobs: int, on_poll: Callable[[], None] | None = None, poll_s: float = 2.0
) -> None:
    """Run ``target(spec)`` in ``jobs`` worker processes (they share nothing but the storage).

    ``on_poll()`` (e.g. a progress bar reading the study) is called every ``poll_s`` while
    they run, and once after; with ``jobs <= 1``, ``target`` runs here and ``on_poll`` is not
    called (the caller's ``target`` reports its own progress).
    """
    if jobs <= 1:
        target(spec)
        return
    ctx = mp_context()
    procs = [ctx.Process(target=_quiet_worker, args=(target, spec), name=f"worker-{i}") for i in range(jobs)]
    for p in procs:
        p.start()
    try:
        if on_poll is not None:
            while any(p.is_alive() for p in procs):
                next(p for p in procs if p.is_alive()).join(poll_s)
                on_poll()
        for p in procs:
            p.join()
    except KeyboardInterrupt:
        for p in procs:
            p.join()
        raise
    bad = [f"{p.name} exit code {p.exitcode}" for p in procs if p.exitcode != 0]
    if bad:
        raise RuntimeError(f"worker processes failed: {', '.join(bad)}")
