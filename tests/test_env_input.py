"""Bad input at the env boundary: actions of the wrong type, ambient callables, failed resets."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import piezohyd_gym  # noqa: F401  (registers the env)
from piezohyd_gym.envs import PiezoHydraulicEnv, PiezoHydraulicVectorEnv

SHORT = dict(max_episode_steps=30)
A = np.array([0.3], np.float32)
NUMERIC = r"action must be numeric \(real numbers\), got "


def _same_step(s1, s2):
    np.testing.assert_array_equal(s1[0], s2[0])
    assert s1[1:4] == s2[1:4] and s1[4] == s2[4]


# ---------------------------------------------------------------------------- actions
@pytest.mark.parametrize(
    "action, match",
    [
        (None, NUMERIC + "None"),
        ("0.5", NUMERIC + "str '0.5'"),
        (b"0.5", NUMERIC + "bytes b'0.5'"),
        (True, NUMERIC + "bool True"),
        (np.bool_(False), NUMERIC + r"numpy\.bool_? "),
        (np.array([True]), NUMERIC + "an array of dtype bool"),
        ([True], NUMERIC + "a list of dtype bool: \\[True\\]"),
        (1 + 2j, NUMERIC + r"complex \(1\+2j\)"),
        (np.complex64(0.5), NUMERIC + r"numpy\.complex64 "),
        (np.array([0.5 + 0j]), NUMERIC + "an array of dtype complex128"),
        (["0.5"], NUMERIC + "a list of dtype <U3"),
        ([None], NUMERIC + "a list of dtype object"),
        (np.array([0.5], dtype=object), NUMERIC + "an array of dtype object"),
    ],
)
def test_non_numeric_action_refused_naming_its_type(action, match):
    env = gym.make("PiezoHydraulic-v0", **SHORT)
    twin = gym.make("PiezoHydraulic-v0", **SHORT)
    env.reset(seed=0)
    twin.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    # a refused action changes nothing: the episode goes on as if it had not been sent
    _same_step(env.step(A), twin.step(A))


@pytest.mark.parametrize(
    "actions, match",
    [
        (None, NUMERIC + "None"),
        (np.array([[True], [False]]), NUMERIC + "an array of dtype bool"),
        ([["0.1"], ["0.2"]], NUMERIC + "a list of dtype <U3"),
        (np.zeros((2, 1), complex), NUMERIC + "an array of dtype complex128"),
    ],
)
def test_vector_non_numeric_actions_refused(actions, match):
    venv = gym.make_vec("PiezoHydraulic-v0", num_envs=2, **SHORT)
    venv.reset(seed=0)
    steps = venv.state.steps.copy()
    with pytest.raises(ValueError, match=match):
        venv.step(actions)
    np.testing.assert_array_equal(venv.state.steps, steps)


@pytest.mark.parametrize("action", [0.5, np.float32(0.5), np.int64(0), [0.5], ((0.5,),), np.array(0.5)])
def test_real_scalars_and_lists_still_accepted(action):
    env = PiezoHydraulicEnv(**SHORT)
    env.reset(seed=0)
    obs, r, *_ = env.step(action)
    assert np.isfinite(r) and env.observation_space.contains(obs)


# ----------------------------------------------------------------- ambient callables
VACUUM = r"must be >= -101325\.0 Pa \(vacuum\), got -200000\.0"


def test_ambient_callable_value_checked_against_vacuum():
    env = gym.make("PiezoHydraulic-v0", ambient_pressure=lambda rng: -2e5, **SHORT)
    with pytest.raises(ValueError, match=r"ambient_pressure \(drawn by the callable\) " + VACUUM):
        env.reset(seed=0)
    # the same check as for a fixed value and a reset option
    with pytest.raises(ValueError, match=r"^ambient_pressure " + VACUUM):
        gym.make("PiezoHydraulic-v0", ambient_pressure=-2e5)
    with pytest.raises(ValueError, match=r"options\['ambient_pressure'\] " + VACUUM):
        gym.make("PiezoHydraulic-v0").reset(options={"ambient_pressure": -2e5})


def test_ambient_callable_vacuum_in_vector_autoreset_keeps_the_step_undone():
    """The callable gives a bad value at the autoreset: the step raises and did not happen."""
    calls = []

    def p0(rng):
        calls.append(1)
        return 1e5 if len(calls) <= 2 else -2e5

    venv = PiezoHydraulicVectorEnv(num_envs=2, max_episode_steps=2, ambient_pressure=p0)
    venv.reset(seed=0)
    venv.step(np.zeros((2, 1)))
    state = venv.state
    rng_states = [g.bit_generator.state for g in venv.np_random]
    with pytest.raises(ValueError, match=r"ambient_pressure \(drawn by the callable\) " + VACUUM):
        venv.step(np.zeros((2, 1)))  # truncates both, autoreset draws P0
    assert venv.state is state
    assert [g.bit_generator.state for g in venv.np_random] == rng_states


# -------------------------------------------------------------------- failed resets
BAD_OPTIONS = [
    ({"target": [2.0]}, r"options\['target'\]: target values must lie in \[0, 1\]"),
    ({"ambient_pressure": "x"}, r"options\['ambient_pressure'\] must be a number, got 'x'"),
    ({"ambient_pressure": -5e5}, r"options\['ambient_pressure'\] must be >= -101325\.0 Pa \(vacuum\)"),
    ({"foo": 1}, "unknown reset option 'foo'"),
]


@pytest.mark.parametrize("options, match", BAD_OPTIONS)
def test_failed_reset_keeps_the_episode_and_the_generator(options, match):
    """Under plain gymnasium.make: after a reset that raised, step continues the previous
    episode, and np_random was neither reseeded nor advanced."""
    env = gym.make("PiezoHydraulic-v0", **SHORT)
    twin = gym.make("PiezoHydraulic-v0", **SHORT)
    for e in (env, twin):
        e.reset(seed=5)
        e.step(A)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=1, options=options)
    _same_step(env.step(A), twin.step(A))
    assert env.unwrapped.np_random_seed == 5
    (o1, i1), (o2, i2) = env.reset(), twin.reset()
    np.testing.assert_array_equal(o1, o2)
    assert i1 == i2


@pytest.mark.parametrize("options, match", BAD_OPTIONS)
def test_failed_first_reset_then_step_raises_the_envs_error(options, match):
    env = gym.make("PiezoHydraulic-v0", **SHORT)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)
    with pytest.raises(RuntimeError, match=r"reset\(\) must be called before step\(\)"):
        env.step(A)


def test_failed_reset_by_the_ambient_callable_restores_the_generator():
    calls = []

    def p0(rng):
        rng.uniform()  # the callable draws, then gives a bad value on its second call
        calls.append(1)
        return 1e5 if len(calls) == 1 else float("nan")

    env = gym.make("PiezoHydraulic-v0", ambient_pressure=p0, **SHORT)
    env.reset(seed=2)
    env.step(A)
    rng_state = env.unwrapped.np_random.bit_generator.state
    state = env.unwrapped.state
    with pytest.raises(ValueError, match=r"ambient_pressure \(drawn by the callable\) must be finite, got nan"):
        env.reset()
    assert env.unwrapped.np_random.bit_generator.state == rng_state
    assert env.unwrapped.state is state
    env.step(A)


def test_vector_failed_reset_keeps_generators_and_episodes():
    venv = PiezoHydraulicVectorEnv(num_envs=3, **SHORT)
    twin = PiezoHydraulicVectorEnv(num_envs=3, **SHORT)
    for v in (venv, twin):
        v.reset(seed=3)
        v.step(np.full((3, 1), 0.2))
    with pytest.raises(ValueError, match=r"options\['ambient_pressure'\] must be a number or an array of shape \(3,\)"):
        venv.reset(seed=10, options={"ambient_pressure": np.zeros(2)})
    with pytest.raises(ValueError, match=r"options\['target'\]\[1\]: target values must lie in \[0, 1\]"):
        venv.reset(options={"target": np.stack([np.zeros(5), np.full(5, 2.0), np.zeros(5)])})
    assert venv.np_random_seed == (3, 4, 5)
    s1, s2 = venv.step(np.full((3, 1), 0.2)), twin.step(np.full((3, 1), 0.2))
    np.testing.assert_array_equal(s1[0], s2[0])
    o1, i1 = venv.reset()
    o2, i2 = twin.reset()
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(i1["ambient_pressure"], i2["ambient_pressure"])


def test_failed_first_reset_with_the_checker_disabled():
    """Without the passive checker, a failed first reset followed by a good one just works."""
    env = gym.make("PiezoHydraulic-v0", disable_env_checker=True, **SHORT)
    with pytest.raises(ValueError):
        env.reset(seed=0, options={"target": [2.0]})
    env.reset(seed=0)
    assert np.isfinite(env.step(A)[1])


@pytest.mark.parametrize(
    "bad_reset",
    [
        {"seed": 0, "options": {"target": [2.0]}},  # a refused option
        {"seed": 1.5},  # a refused seed
        {"seed": 0, "options": {"ambient_pressure": 3e6}},  # outside the model's range
    ],
)
def test_failed_first_reset_then_good_reset_under_gym_make(bad_reset):
    """Gymnasium's PassiveEnvChecker marked its reset check done before a first reset that
    raised, and its first step check then unpacked None ("cannot unpack non-iterable
    NoneType object"); the id is registered without it, so the next good reset works."""
    env = gym.make("PiezoHydraulic-v0", **SHORT)
    with pytest.raises((ValueError, TypeError)):
        env.reset(**bad_reset)
    obs, _ = env.reset(seed=0)
    twin = gym.make("PiezoHydraulic-v0", **SHORT)
    obs2, _ = twin.reset(seed=0)
    np.testing.assert_array_equal(obs, obs2)
    _same_step(env.step(A), twin.step(A))


# --------------------------------------------------------------------------- keywords
@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"params": ""}, r"^params: unknown parameter set ''"),
        ({"params": "x.toml"}, r"^params: parameter file 'x.toml' does not exist"),
        ({"method": np.array([1.0, 2.0])}, r"^method must be one of"),
        ({"ambient_range": ("0", "1e5")}, r"^ambient_range must be a pair \(low, high\) of finite numbers"),
        ({"ambient_range": (0.0, True)}, r"^ambient_range must be a pair \(low, high\) of finite numbers"),
        ({"ambient_range": 5.0}, r"^ambient_range must be a pair \(low, high\) of numbers, got 5.0"),
        ({"target_duty_range": ("0.2", "0.8")}, r"^target_duty_range must be a pair \(low, high\) of finite numbers"),
        ({"target_edge_range": (0.1, 0.2, 0.3)}, r"^target_edge_range must be a pair \(low, high\) of numbers"),
    ],
)
def test_keyword_junk_refused_naming_the_keyword(kwargs, match):
    """Found by tests/test_env_property.py: messages that did not name the keyword, and
    strings/bools that were silently converted to numbers."""
    with pytest.raises(ValueError, match=match):
        gym.make("PiezoHydraulic-v0", **kwargs)
