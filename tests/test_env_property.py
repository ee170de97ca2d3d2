"""Property-based tests (Hypothesis) of the env boundary: random keywords and actions.

The property, for ``gymnasium.make`` and ``gymnasium.make_vec``: with random keyword
values (valid ones and junk: wrong types, non-finite, out of range) and random action
sequences (valid, non-finite, wrong types and shapes), every call either raises
``ValueError``/``TypeError`` whose message names the offending keyword (or, for an
action, says what is wrong with it), or returns a finite observation inside
``observation_space`` and a finite reward.  A refused action must change nothing: a twin
env that only gets the valid actions sees the same observations.
"""

from __future__ import annotations

import math
import os
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import piezohyd_gym  # noqa: E402,F401  (registers the env)
from piezohyd_gym.physics.integrators import METHODS  # noqa: E402

#: examples per test; PIEZOHYD_HYPOTHESIS_EXAMPLES=2000 for a deeper search (the default keeps it ~10 s)
SETTINGS = settings(
    max_examples=int(os.environ.get("PIEZOHYD_HYPOTHESIS_EXAMPLES", "60")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


# ------------------------------------------------------------------------ strategies
def _f(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _pair(lo, hi):
    return st.tuples(_f(lo, hi), _f(lo, hi)).map(lambda t: tuple(sorted(t)))


class _Callable:
    """An ambient-pressure callable (a class, so that Hypothesis can print it)."""

    def __init__(self, value):
        self.value = value

    def __call__(self, rng):
        return self.value

    def __repr__(self):
        return f"lambda rng: {self.value!r}"


#: per keyword, a strategy of valid values (chosen so that any combination is valid)
VALID = {
    "params": st.sampled_from([None, "calibrated", "paper"]),
    "dt": _f(5e-6, 5e-5),
    "substeps": st.integers(1, 3),
    "method": st.sampled_from(METHODS),
    "max_voltage_step_v": _f(1.0, 500.0),
    "min_voltage_v": _f(-200.0, 0.0),  # the stack's rated range (physics/bounds.py)
    "max_voltage_v": _f(1.0, 1200.0),
    "supply_current_a": _f(0.1, 20.0),
    "stack_capacitance_f": _f(1e-7, 1e-5),
    "effort_weight": _f(0.0, 1.0),
    "ambient_pressure": st.one_of(st.none(), _f(0.0, 1e6), _f(0.0, 690e3).map(_Callable)),
    "ambient_range": _pair(0.0, 1e6),
    "observe_ambient": st.booleans(),
    "n_past_voltages": st.integers(1, 6),
    "n_preview": st.integers(0, 10),
    "preview_stride": st.integers(1, 4),
    "jet_diameter_m": _f(1e-4, 1e-3),
    "seat_gap_m": _f(2e-4, 2e-3),
    "target_frequency_range": _pair(1.0, 2000.0),
    "target_duty_range": _pair(0.0, 1.0),
    "target_low_range": _pair(0.0, 1.0),
    "target_high_range": _pair(0.0, 1.0),
    "target_edge_range": _pair(0.0, 0.5),
    "max_stretch": _f(1.05, 5.0),
    "min_abs_pressure_pa": _f(0.0, 1e5),
    "max_pressure_pa": _f(1e5, 1e7),
}

#: junk: values of the wrong type, non-finite or out of range for (most) keywords
JUNK = st.one_of(
    st.sampled_from(
        [
            None,
            True,
            False,
            np.bool_(True),
            "abc",
            "1.0",
            b"1",
            1 + 2j,
            float("nan"),
            float("inf"),
            -float("inf"),
            0,
            -1,
            0.0,
            -1e6,
            2.5,
            10**4,
            1e300,
            (),
            (1.0,),
            (1.0, 2.0, 3.0),
            ("0.1", "0.2"),
            (float("nan"), 1.0),
            (2.0, 1.0),
            [0.1, 0.2],
            {},
            np.array([1.0, 2.0]),
            np.array(3.0),
            "no_such_set",
            "x.toml",
            "trbdf3",
            _Callable(-2e5),
            _Callable("x"),
            _Callable(float("nan")),
            _Callable(None),
        ]
    ),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10, 10**4),
    st.text(max_size=5),
)


@st.composite
def keywords(draw, allow_episode_steps: bool):
    """``(kwargs, junk_keys)``: a few keywords, some of them junk."""
    names = sorted(VALID) + (["max_episode_steps"] if allow_episode_steps else [])
    chosen = draw(st.lists(st.sampled_from(names), unique=True, max_size=6))
    kwargs, junk = {}, set()
    for k in chosen:
        if draw(st.integers(0, 3)) == 0:
            kwargs[k] = draw(JUNK)
            junk.add(k)
        elif k == "max_episode_steps":
            kwargs[k] = draw(st.integers(1, 6))
        else:
            kwargs[k] = draw(VALID[k])
    return kwargs, junk


GOOD_ACTION = _f(-2.0, 2.0)
BAD_ACTIONS = [
    None,
    "0.5",
    b"0.5",
    True,
    np.bool_(False),
    1 + 0j,
    np.array([np.nan]),
    np.array([np.inf]),
    np.array([-np.inf]),
    float("nan"),
    np.zeros(3),
    np.zeros((2, 1)),
    [],
    [[0.1, 0.2]],
    [None],
    {},
    object(),
    np.array([True]),
    np.array([0.5 + 1j]),
    np.array(["0.5"]),
    np.array([0.5], dtype=object),
]


@st.composite
def scalar_actions(draw):
    """``(action, valid)``: a valid action in one of several forms, or a bad one."""
    if draw(st.integers(0, 3)) == 0:
        return draw(st.sampled_from(BAD_ACTIONS)), False
    a = draw(GOOD_ACTION)
    form = draw(st.sampled_from(["f32", "f64", "float", "list", "int"]))
    if form == "f32":
        return np.array([a], np.float32), True
    if form == "f64":
        return np.array([a]), True
    if form == "float":
        return a, True
    if form == "int":
        return int(np.clip(round(a), -1, 1)), True
    return [a], True


# -------------------------------------------------------------------------- checks
def _names_a_keyword(exc: BaseException, keys) -> bool:
    msg = str(exc)
    return any(re.search(rf"\b{re.escape(k)}\b", msg) for k in keys)


def _build(make, kwargs, junk):
    """The env, or None when it was refused as it should be."""
    try:
        return make(**kwargs)
    except (ValueError, TypeError) as exc:
        assert junk, f"valid keywords {kwargs!r} refused: {exc!r}"
        assert _names_a_keyword(exc, junk), f"message {str(exc)!r} names none of the junk keywords {sorted(junk)}"
        return None


def _check_step_result(space, obs, reward):
    assert np.all(np.isfinite(obs)), obs
    assert space.contains(np.asarray(obs, dtype=space.dtype)), obs
    assert np.all(np.isfinite(reward)), reward


def _check_refused_action(exc):
    assert isinstance(exc, ValueError), repr(exc)
    assert str(exc).startswith("action "), str(exc)
    assert re.search(r"numeric|NaN|infinite|shape", str(exc)), str(exc)


# --------------------------------------------------------------------------- tests
@SETTINGS
@given(
    kw=keywords(allow_episode_steps=False),
    horizon=st.integers(1, 5),
    actions=st.lists(scalar_actions(), max_size=10),
    seed=st.integers(0, 2**16),
)
def test_make_random_keywords_and_actions(kw, horizon, actions, seed):
    kwargs, junk = kw
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the passive checker's and NumPy's warnings are not the property
        env = _build(lambda **k: gym.make("PiezoHydraulic-v0", max_episode_steps=horizon, **k), kwargs, junk)
        if env is None:
            return
        try:
            obs, info = env.reset(seed=seed)
        except (ValueError, TypeError) as exc:  # e.g. an ambient callable that returns junk
            assert junk and _names_a_keyword(exc, junk), repr(exc)
            return
        twin = gym.make("PiezoHydraulic-v0", max_episode_steps=horizon, **kwargs)
        twin.reset(seed=seed)
        space = env.observation_space
        _check_step_result(space, obs, 0.0)
        for action, valid in actions:
            try:
                obs, r, term, trunc, info = env.step(action)
            except (ValueError, TypeError) as exc:
                assert not valid, f"valid action {action!r} refused: {exc!r}"
                _check_refused_action(exc)
                continue
            assert valid, f"bad action {action!r} accepted"
            _check_step_result(space, obs, r)
            o2, r2, t2, u2, _ = twin.step(action)
            np.testing.assert_array_equal(obs, o2)
            assert (r, term, trunc) == (r2, t2, u2)
            if term or trunc:
                try:
                    env.reset()
                except (ValueError, TypeError) as exc:
                    assert junk and _names_a_keyword(exc, junk), repr(exc)
                    return
                twin.reset()


@st.composite
def vector_actions(draw, n):
    if draw(st.integers(0, 3)) == 0:
        bad = [
            None,
            "0.5",
            True,
            1 + 0j,
            {},
            np.full((n, 1), np.nan),
            np.full((n, 1), -np.inf),
            np.zeros((n + 1, 1)),
            np.zeros((n, 2)),
            np.zeros((n, 1), bool),
            np.zeros((n, 1), complex),
            np.full((n, 1), "0.5"),
            [[None]] * n,
            np.zeros((n, 1), dtype=object),
        ]
        return draw(st.sampled_from(bad)), False
    a = np.array(draw(st.lists(GOOD_ACTION, min_size=n, max_size=n)))
    return (a.reshape(n, 1).astype(np.float32) if draw(st.booleans()) else a), True


@SETTINGS
@given(
    kw=keywords(allow_episode_steps=True),
    n=st.one_of(st.integers(1, 4), st.sampled_from([0, -1, "2", 2.0, True])),
    data=st.data(),
    seed=st.integers(0, 2**16),
)
def test_make_vec_random_keywords_and_actions(kw, n, data, seed):
    kwargs, junk = kw
    junk = set(junk)
    if not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
        junk.add("num_envs")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        venv = _build(lambda **k: gym.make_vec("PiezoHydraulic-v0", num_envs=n, **k), kwargs, junk)
        if venv is None:
            return
        try:
            obs, info = venv.reset(seed=seed)
        except (ValueError, TypeError) as exc:
            assert junk and _names_a_keyword(exc, junk), repr(exc)
            return
        twin = gym.make_vec("PiezoHydraulic-v0", num_envs=n, **kwargs)
        twin.reset(seed=seed)
        space = venv.observation_space
        _check_step_result(space, obs, 0.0)
        for _ in range(data.draw(st.integers(0, 8), label="steps")):
            actions, valid = data.draw(vector_actions(n), label="actions")
            try:
                obs, r, term, trunc, info = venv.step(actions)
            except (ValueError, TypeError) as exc:
                if valid:  # an autoreset whose ambient callable returns junk
                    assert junk and _names_a_keyword(exc, junk), repr(exc)
                    return
                _check_refused_action(exc)
                continue
            assert valid, f"bad actions {actions!r} accepted"
            _check_step_result(space, obs, r)
            o2, r2, *_ = twin.step(actions)
            np.testing.assert_array_equal(obs, o2)
            np.testing.assert_array_equal(r, r2)
            assert math.isfinite(float(np.sum(r)))
