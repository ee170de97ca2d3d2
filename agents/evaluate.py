"""A minimal batched rollout of a controller on ``PiezoHydraulic-v0`` (for tuning and tests).

The benchmark (:mod:`agents.benchmark`) is the full evaluation; this runs one batch of
episodes on the native vector env and returns the tracking RMSE and the traces.
"""

from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np

import piezohyd_gym  # noqa: F401  (registers the env)


def rollout(make_controller: Callable, n_episodes: int = 8, steps: int = 500, seed: int = 0, **env_kwargs) -> dict:
    """Run ``n_episodes`` of ``steps`` steps in parallel; ``make_controller(config)`` builds it."""
    env = gym.make_vec("PiezoHydraulic-v0", num_envs=n_episodes, max_episode_steps=steps, **env_kwargs)
    ctrl = make_controller(env.unwrapped.config if hasattr(env.unwrapped, "config") else env.config)
    obs, _ = env.reset(seed=seed)
    state, start = None, np.ones(n_episodes, bool)
    err = np.zeros((steps, n_episodes))
    opening = np.zeros((steps, n_episodes))
    target = np.zeros((steps, n_episodes))
    alive = np.ones(n_episodes, bool)
    for k in range(steps):
        act, state = ctrl.predict(obs, state=state, episode_start=start, deterministic=True)
        obs, _, term, trunc, info = env.step(act)
        err[k] = np.where(alive, info["tracking_error"], np.nan)
        opening[k], target[k] = info["opening"], info["target"]
        alive &= ~(term | trunc)
        start = term | trunc
    env.close()
    return {"rmse": float(np.sqrt(np.nanmean(err**2))), "err": err, "opening": opening, "target": target}
