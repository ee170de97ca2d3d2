"""The native batched ``PiezoHydraulic-v0``: all sub-envs advance in one core call."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from piezohyd_gym.envs import functional as F
from piezohyd_gym.envs.compiled.stepper import make_stepper
from piezohyd_gym.envs.config import EnvConfig, observation_names
from piezohyd_gym.envs.render import RENDER_FPS, RENDER_HISTORY, RENDER_MODES, Renderer, TraceHistory

__all__ = ["PiezoHydraulicVectorEnv"]


def _masked(info: dict[str, np.ndarray], mask: np.ndarray, copy: bool = False) -> dict[str, Any]:
    """Info arrays restricted to ``mask`` (zeros / None elsewhere) with ``_key`` masks."""
    out: dict[str, Any] = {}
    full = bool(mask.all())
    for k, v in info.items():
        if isinstance(v, dict):  # "params": nested, with its own masks (as SyncVectorEnv nests dicts)
            out[k] = _masked(v, mask, copy)
            out["_" + k] = mask.copy()
            continue
        if full:
            a = v.copy() if copy else v
        elif v.dtype == object:
            a = np.full(v.shape, None, dtype=object)
            a[mask] = v[mask]
        else:
            a = np.zeros_like(v)
            a[mask] = v[mask]
        out[k] = a
        out["_" + k] = mask.copy()
    return out


class PiezoHydraulicVectorEnv(VectorEnv):
    """``num_envs`` independent ``PiezoHydraulic-v0`` actuators, simulated as one batch.

    ## Description

    Everything (spaces, dynamics, valve, targets, reward, limits, keyword arguments) is
    that of :class:`~piezohyd_gym.envs.piezo_env.PiezoHydraulicEnv` -- see its
    docstring for the tables.  Both shells hold an
    :class:`~piezohyd_gym.envs.functional.EnvState` and call the same functions of
    :mod:`piezohyd_gym.envs.functional`, here with ``N = num_envs``, so one
    :func:`~piezohyd_gym.physics.core.advance` call steps every actuator (on the numba
    backend without rendering: one compiled call for the whole step,
    :mod:`piezohyd_gym.envs.compiled.stepper`, the same results bit for bit).
    ``gymnasium.make_vec("PiezoHydraulic-v0", num_envs=N, **kwargs)`` returns this class.

    ## Action Space

    ``Box(-1, 1, (num_envs, 1), float32)`` (``single_action_space`` is the scalar env's);
    actions of shape ``(num_envs,)`` are accepted too.  ``info["action_clipped"]``,
    ``info["voltage_clipped"]`` and ``info["slew_limited"]`` are bool arrays.

    ## Observation Space

    ``Box(low, high, (num_envs, d), float32)``, rows as in the scalar env.

    ## Rewards

    As in the scalar env, an array ``(num_envs,)``.

    ## Starting State

    As in the scalar env, per sub-env.  Seeding: each sub-env has its own generator and
    draws from it in the same order as the scalar env.  ``reset(seed=s)`` seeds sub-env
    ``i`` with ``s + i`` (a list gives one seed per sub-env), exactly as
    ``SyncVectorEnv`` does, so the trajectories equal those of a ``SyncVectorEnv`` of
    scalar envs in ``SAME_STEP`` autoreset mode (to the last bits of the batched linear
    algebra).  ``reset(options=...)``: ``"ambient_pressure"`` (a number, or an array
    ``(num_envs,)``), ``"target"`` (1-D for all, or ``(num_envs, T)`` per sub-env),
    ``"params"`` (name -> a number or an array ``(num_envs,)``), ``"reset_mask"`` (bool
    ``(num_envs,)``: reset only those sub-envs; the info entries are then masked to
    them).  ``info["params"]`` (at reset, and at an autoreset for the new episodes) is a
    dict name -> array ``(num_envs,)`` with its own ``_name`` masks, as
    ``SyncVectorEnv`` nests a dict info.

    ## Episode End

    Termination and truncation as in the scalar env; the time limit
    (``max_episode_steps``) is handled here (``make_vec`` passes it as a keyword).
    ``info["violations"]`` is an object array of per-env tuples of violation names
    (``()`` when none), as the scalar env reports them.

    Autoreset: ``AutoresetMode.SAME_STEP`` (``metadata["autoreset_mode"]``).  A sub-env
    whose episode ends in a step is reset in that same step (without a seed: its
    generator continues).  As in Gymnasium's ``SyncVectorEnv``: the returned
    observation is the first of the new episode; ``info["final_obs"]`` is an object
    array holding the last observation where ``info["_final_obs"]`` (else None);
    ``info["final_info"]`` holds the step info of the ended sub-envs (with its own
    ``_key`` masks); the other info entries of that sub-env are those of its reset.
    Every info entry ``key`` comes with a bool mask ``_key``.

    ## Invalid input

    As in the scalar env (see its docstring): a non-numeric, non-finite or wrongly shaped
    action raises ``ValueError`` and changes nothing; ``reset(seed=...)`` takes ``None``,
    an int >= 0 or a list of ``num_envs`` of them (``None`` entries allowed), anything else
    raises ``TypeError``/``ValueError`` naming ``seed``; a reset that raises (a bad seed,
    option, ``reset_mask`` or drawn ambient pressure) leaves the episodes and the
    generators as they were; a step whose autoreset raises (an ``ambient_pressure``
    callable giving a bad value) is undone the same way.

    ## Arguments

    ``num_envs`` (int >= 1), ``render_mode`` (``None``, ``"rgb_array"``: ``render()``
    returns a tuple of frames, one per sub-env; ``"human"``: shows sub-env 0), and every
    keyword of the scalar env.

    ## Version History

    * v0: initial version.
    * v0 (unchanged id), seat contact and plant randomization: as the scalar env.
    """

    metadata = {
        "render_modes": list(RENDER_MODES),
        "render_fps": RENDER_FPS,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, **kwargs: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.config = EnvConfig.from_kwargs(kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self._params = F.make_params(self.config, self.num_envs)
        # the episode state and how it is stepped: the fused kernel (numba backend, no
        # rendering) or the functional reference path (envs/compiled/stepper.py)
        self._stepper = make_stepper(self._params, fused=render_mode is None)
        self._started = np.zeros(self.num_envs, bool)  # sub-envs reset at least once
        self.single_observation_space = spaces.Box(self._params.low, self._params.high, dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_names = observation_names(self.config)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._seeds: list[int | None] = [None] * self.num_envs
        self._renderers: list[Renderer] | None = None
        self._history = TraceHistory(self.num_envs, RENDER_HISTORY) if render_mode else None

    # ----------------------------------------------------------------- generators
    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """The sub-envs' generators (created unseeded on first use)."""
        for i, r in enumerate(self._rngs):
            if r is None:
                self._rngs[i], self._seeds[i] = seeding.np_random()
        return tuple(self._rngs)

    @np_random.setter
    def np_random(self, value) -> None:
        value = list(value)
        if len(value) != self.num_envs:
            raise ValueError(f"np_random needs {self.num_envs} generators, got {len(value)}")
        self._rngs = value
        self._seeds = [-1] * self.num_envs

    @property
    def np_random_seed(self) -> tuple[int | None, ...]:
        self.np_random  # noqa: B018  (creates missing generators)
        return tuple(self._seeds)

    @property
    def plant(self):
        return self._params.plant

    @property
    def params(self) -> F.EnvParams:
        """The constants of the functional core (:class:`~piezohyd_gym.envs.functional.EnvParams`)."""
        return self._params

    @property
    def state(self) -> F.EnvState | None:
        """The batched episode state (:class:`~piezohyd_gym.envs.functional.EnvState`; read-only), or ``None`` before the first reset."""
        return self._stepper.state

    # ---------------------------------------------------------------------- reset
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset all sub-envs, or those of ``options["reset_mask"]``.

        A reset that raises (a bad seed list, option or drawn ambient pressure) changes
        nothing: not the episodes, not the generators.
        """
        n = self.num_envs
        seeds = F.vector_seeds(seed, n)  # TypeError / ValueError naming seed and what it may be
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is not None:
            if not isinstance(mask, np.ndarray):
                raise TypeError(f"`options['reset_mask']` must be a numpy array, got {type(mask)}")
            if mask.shape != (n,):
                raise ValueError(f"`options['reset_mask']` must have shape `({n},)`, got {mask.shape}")
            if mask.dtype != np.bool_:
                raise TypeError(f"`options['reset_mask']` must have `dtype=np.bool_`, got {mask.dtype}")
            if not mask.any():
                raise ValueError(
                    f"`options['reset_mask']` must contain a boolean array with at least one True value, got reset_mask={mask}"
                )
        else:
            mask = np.ones(n, bool)
        p = self._params
        opts = F.reset_options(options, p, mask)  # validated before anything is touched
        rngs = list(self._rngs)
        seeds_now = list(self._seeds)
        saved = {}
        for i in np.flatnonzero(mask):
            if seeds[i] is not None or rngs[i] is None:
                rngs[i], seeds_now[i] = seeding.np_random(seeds[i])
            else:
                saved[i] = rngs[i].bit_generator.state
        state = self._stepper.state if self._stepper.ready else F.blank_state(p)
        try:
            state = F.reset_rows(state, mask, rngs, p, opts)
        except BaseException:
            for i, st in saved.items():  # undo the draws of the kept generators
                rngs[i].bit_generator.state = st
            raise
        self._rngs, self._seeds = rngs, seeds_now
        self._stepper = make_stepper(p, fused=self.render_mode is None, current=self._stepper)
        self._stepper.load(state)
        self._started |= mask
        obs, clipped = F.observe(state, p)
        info = F.state_info(state, p, clipped)
        if self._history is not None:
            self._history.clear(mask)
        if self.render_mode == "human":
            self.render()
        return obs, _masked(info, mask)

    # ----------------------------------------------------------------------- step
    def step(self, actions):
        if not self._stepper.ready or not self._started.all():
            raise RuntimeError("reset() must be called before step()")
        p = self._params
        obs, reward, terminated, truncated, info = self._stepper.step(actions)
        if self._history is not None:
            readouts = self._stepper.readouts()
        done = terminated | truncated
        if done.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = obs[i].copy()
            final_info = _masked(info, done, copy=True)
            saved = {i: self._rngs[i].bit_generator.state for i in np.flatnonzero(done)}
            try:
                nxt = F.reset_rows(self._stepper.state, done, self._rngs, p)
            except BaseException:  # e.g. a bad value of the ambient callable: the step did not happen
                for i, st in saved.items():
                    self._rngs[i].bit_generator.state = st
                self._stepper.undo()
                raise
            self._stepper.load(nxt)
            obs, clipped = F.observe(nxt, p)
            rinfo = F.state_info(nxt, p, clipped)
            reset_params = rinfo.pop("params")
            for k, v in rinfo.items():
                info[k][done] = v[done]
            out_info = _masked(info, np.ones(self.num_envs, bool))
            out_info.update(_masked({"params": reset_params}, done))  # the new episodes' plant parameters
            out_info["final_obs"] = final_obs
            out_info["_final_obs"] = done.copy()
            out_info["final_info"] = final_info
            out_info["_final_info"] = done.copy()
        else:
            out_info = _masked(info, np.ones(self.num_envs, bool))
        if self._history is not None:
            self._history.push(*readouts)
            if done.any():
                self._history.clear(done)
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated.copy(), truncated, out_info

    # --------------------------------------------------------------------- render
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("You are calling render method without specifying any render mode.")
            return None
        if self._renderers is None:
            k = 1 if self.render_mode == "human" else self.num_envs
            self._renderers = [Renderer(self.render_mode) for _ in range(k)]
        state = self._stepper.state if self._stepper.ready else F.blank_state(self._params)

        def snap(i: int) -> dict[str, Any]:
            return {**F.snapshot(state, self._params, i), **self._history.row(i)}

        if self.render_mode == "human":
            return self._renderers[0].render(snap(0))
        return tuple(r.render(snap(i)) for i, r in enumerate(self._renderers))

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderers is not None:
            for r in self._renderers:
                r.close()
            self._renderers = None
