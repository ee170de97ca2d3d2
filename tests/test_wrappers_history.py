"""ObservationHistory: past sensor samples appended to the observation, scalar and vector
forms, checked against the bare env's observations, a SyncVectorEnv of scalar wrappers,
bad arguments, and its place before TrackingErrorFilter."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from helpers_vector import compare_vector_to_sync
from helpers_vector import random_episode as _episode

import piezohyd_gym  # noqa: F401
from piezohyd_gym.envs import PiezoHydraulicEnv
from piezohyd_gym.wrappers import (
    HISTORY_ENTRIES,
    ObservationHistory,
    ObservationHistoryVector,
    TrackingErrorFilter,
    TrackingErrorFilterVector,
)

KW = {"max_episode_steps": 7}


@pytest.mark.parametrize("length, entries", [(4, HISTORY_ENTRIES), (2, ("opening",)), (3, "pressure2")])
def test_the_history_is_the_past_samples_of_the_entries_newest_first(length, entries):
    bare = _episode(PiezoHydraulicEnv(**KW), 4, 6)
    wrapped = ObservationHistory(PiezoHydraulicEnv(**KW), length=length, entries=entries)
    obs = _episode(wrapped, 4, 6)
    entries = (entries,) if isinstance(entries, str) else tuple(entries)
    names = wrapped.env.unwrapped.observation_names
    idx = [names.index(e) for e in entries]
    assert obs.shape == (7, 17 + (length - 1) * len(entries))
    np.testing.assert_array_equal(obs[:, :17], bare)  # the env's own entries are untouched
    for t in range(7):
        for k in range(1, length):
            past = bare[max(t - k, 0), idx]  # before the first sample: the first stands in
            got = obs[t, 17 + (k - 1) * len(entries) : 17 + k * len(entries)]
            np.testing.assert_array_equal(got, past)
    assert wrapped.observation_names[17:] == [f"{e}[-{k}]" for k in range(1, length) for e in entries]
    assert wrapped.observation_space.contains(obs[-1])


def test_the_history_restarts_at_reset():
    env = ObservationHistory(PiezoHydraulicEnv(**KW))
    first = _episode(env, 9, 6)
    again = _episode(env, 9, 6)
    np.testing.assert_array_equal(first, again)


def test_vector_form_equals_a_sync_vector_env_of_scalar_wrappers():
    n = 3
    native = TrackingErrorFilterVector(ObservationHistoryVector(gym.make_vec("PiezoHydraulic-v0", num_envs=n, **KW)))
    sync = SyncVectorEnv(
        [lambda: TrackingErrorFilter(ObservationHistory(PiezoHydraulicEnv(**KW))) for _ in range(n)],
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    assert native.single_observation_space == sync.single_observation_space
    assert native.observation_space.shape == (n, 17 + 12 + 2)
    compare_vector_to_sync(native, sync, n, steps=20, atol=1e-7)


def test_the_error_filter_after_it_names_every_entry():
    env = TrackingErrorFilter(ObservationHistory(PiezoHydraulicEnv(**KW), length=2))
    assert env.observation_names[17:] == [f"{e}[-1]" for e in HISTORY_ENTRIES] + [
        "error_filter[10]",
        "error_filter[200]",
    ]
    assert len(env.observation_names) == env.observation_space.shape[0]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"length": 1}, "ObservationHistory: length must be an integer >= 2 [samples], got 1"),
        ({"length": 2.0}, "ObservationHistory: length must be an integer >= 2 [samples], got 2.0"),
        ({"length": True}, "ObservationHistory: length must be an integer >= 2 [samples], got True"),
        ({"entries": ("opening", "speed")}, "entries must name observation entries"),
        ({"entries": ()}, "got none"),
    ],
)
def test_bad_arguments_are_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        ObservationHistory(PiezoHydraulicEnv(**KW), **kwargs)
    with pytest.raises(ValueError, match=re.escape(message)):
        ObservationHistoryVector(gym.make_vec("PiezoHydraulic-v0", num_envs=2, **KW), **kwargs)


def test_it_is_a_wrapper_a_model_file_may_name():
    from piezohyd_gym.agents.rl.zoo_config import ENV_WRAPPERS, vector_env_wrapper

    assert "piezohyd_gym.wrappers.ObservationHistory" in ENV_WRAPPERS
    wrap = vector_env_wrapper([{"piezohyd_gym.wrappers.ObservationHistory": {"length": 3}}])
    env = wrap(gym.make_vec("PiezoHydraulic-v0", num_envs=2, **KW))
    assert env.single_observation_space.shape == (17 + 8,)
