"""Several seeds per trial (``piezohyd tune --trial-seeds K``), and what a trial reports to the pruner.

Each periodic evaluation of a trial's training is scored by the settled RMSE
(:mod:`piezohyd_gym.agents.hpo.metric`) and reported to the trial (:class:`Reporter`), so the
pruner (median or successive halving) stops bad trials early.

With ``--trial-seeds K`` (:attr:`~piezohyd_gym.agents.hpo.tune.TuneSpec.trial_seeds`; default
1, one seed, ``--seed``) each trial trains its hyperparameters with the seeds ``--seed`` to
``--seed + K - 1`` (the same in every trial, so trials compare), each a ``train()`` run of
its own in ``<trial>/seed_<s>/`` (model, curve, ``reports.csv``, checkpoints), and is
scored by their mean: the value is the mean of the seeds' final settled RMSEs (each kept in
the user attribute ``seed_values``; the report's CSV adds a column per seed and their
standard deviation), and each intermediate report is the mean of the seeds' evaluations at
that step (:func:`report_means`), so the pruner acts on the mean.  The seeds train in
lockstep, one at a time (:class:`Lockstep`): each stops at each evaluation until the others
have reached it, and keeps its own random state, so each trains exactly as a one-seed trial
of its seed would.  A retried trial resumes each seed from its own checkpoint.  K seeds cost
K times the training of a trial; the study records K, and a rerun with another K is refused.
"""

from __future__ import annotations

import csv
import math
import queue
import random
import statistics
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from piezohyd_gym._atomic import atomic_write_text
from piezohyd_gym.agents.hpo.metric import settled_rmse
from piezohyd_gym.agents.rl import train as rl_train

__all__ = ["Reporter", "report_means", "Lockstep"]


class Reporter:
    """``on_eval`` hook of a trial: settled RMSE of each evaluation -> ``trial.report`` / prune.

    The values are also kept in ``<run>/reports.csv`` (timesteps, settled RMSE), so a
    retried trial re-reports those up to its checkpoint before it resumes.  Steps are
    reported at the nominal evaluation step ``eval_freq * (timesteps // eval_freq)``, the
    same for trials whose rollouts end at different step counts.

    ``trial=None`` (one seed of a trial of several): the values are only kept; the trial
    gets the seeds' mean (:func:`report_means`).
    """

    def __init__(self, trial: Any, path: Path, total: int, eval_freq: int, settle: int):
        self.trial, self.path, self.total, self.eval_freq, self.settle = trial, path, total, eval_freq, settle
        self.rows: list[tuple[int, float]] = []
        self.final: float | None = None

    def _write(self) -> None:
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
        value = settled_rmse(ro, self.settle)
        try:
            self._record(int(row["timesteps"]), value, prune=True)
        finally:
            self._write()


def report_means(rep: Reporter, seeds: Sequence[Reporter], prune: bool) -> None:
    """Record in ``rep`` (the trial's) the mean of the ``seeds``' values at each step that all of
    them have reached and ``rep`` has not recorded yet, in step order: reported to the trial and,
    with ``prune``, pruned on, as one seed's values are (the final one, at the budget, is kept as
    ``rep.final``).  Steps are nominal (see :class:`Reporter`).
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
    import torch

    return random.getstate(), np.random.get_state(), torch.get_rng_state()


def _set_rng_state(state: tuple) -> None:
    import torch

    random.setstate(state[0])
    np.random.set_state(state[1])
    torch.set_rng_state(state[2])


class Lockstep:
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
        self._threads = [
            threading.Thread(target=self._body, args=(i, a, hook), name=f"seed-{a.seed}", daemon=True)
            for i, (a, hook) in enumerate(runs)
        ]

    def _wait(self, i: int) -> None:
        if self._inbox[i].get() == "stop":
            raise _Stopped
        if self._rng[i] is not None:
            _set_rng_state(self._rng[i])

    def _body(self, i: int, args: Any, on_eval: Callable) -> None:
        def hook(row: dict, ro: Any) -> None:
            on_eval(row, ro)
            self._rng[i] = _rng_state()
            self._outbox.put(("eval", i, int(row["timesteps"])))
            self._wait(i)

        try:
            self._wait(i)
            res = rl_train.train(args, on_eval=hook)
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
