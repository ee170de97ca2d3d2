"""The score of a trial: the settled RMSE of its evaluation episodes (the benchmark's headline metric).

The RMSE after the first :data:`~piezohyd_gym.agents.evaluation.metrics.SETTLE_TIME_S` of each
episode, on the training-time evaluation episodes (base seed 1 000 000, never the
benchmark's 10 000+); minimized by ``piezohyd tune``, recorded by ``piezohyd train --seeds``.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

from piezohyd_gym.agents.evaluation.metrics import SETTLE_TIME_S
from piezohyd_gym.agents.evaluation.rollout import rollout
from piezohyd_gym.agents.evaluation.stats import window_rmse
from piezohyd_gym.agents.rl.models import TrustedModelWarning, load_sb3_controller
from piezohyd_gym.envs.config import EnvConfig
from piezohyd_gym.errors import InputError

__all__ = ["settle_steps", "settled_rmse", "evaluate_model"]


def settle_steps(env_kwargs: dict) -> int:
    """Steps of the start-up window (:data:`SETTLE_TIME_S`) of the env ``env_kwargs`` makes; refuses
    episodes that end within it."""
    cfg = EnvConfig.from_kwargs(dict(env_kwargs))
    settle = int(round(SETTLE_TIME_S / cfg.dt))
    if cfg.max_episode_steps <= settle:
        raise InputError(
            f"episodes of {cfg.max_episode_steps} steps end within the {SETTLE_TIME_S * 1e3:g} ms ({settle} steps) "
            "start-up window: the settled RMSE is undefined (raise max_episode_steps)"
        )
    return settle


def settled_rmse(ro: Any, settle: int) -> float:
    """The settled RMSE of a :class:`~piezohyd_gym.agents.evaluation.rollout.Rollout`: after its first ``settle`` steps."""
    return float(window_rmse(ro.error, ro.active, settle)[1])


def evaluate_model(model_path: Path, n_episodes: int, eval_seed: int, env_kwargs: dict, settle: int) -> float:
    """Settled RMSE of a saved model on the evaluation episodes (a run that had nothing left to train).

    ``model_path`` is the zip that this run's training (of the trial, of the seed) wrote, and
    its files are the run's own output, trusted as its resume trusts its own checkpoints: the
    safe ``<model>.safetensors`` written next to it is loaded, with whatever ``env_wrapper``
    the run's config named (a custom one too, as training supports); where the safe format
    could not hold the model (a custom policy class: training warned so), the run's own zip is
    loaded instead (:func:`~piezohyd_gym.agents.rl.models.load_sb3_controller`, ``trust=True``,
    without repeating the warning).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TrustedModelWarning)
        ctrl = load_sb3_controller(model_path, trust=True)
    return settled_rmse(rollout(ctrl, max(1, n_episodes), eval_seed, env_kwargs=env_kwargs), settle)
