"""The env refuses what the simulator refuses, and other inputs that were taken silently.

* One source of the input ranges (:mod:`piezohyd_gym.physics.bounds`): the env config's
  voltage limits and every ambient pressure the env can be given (keyword, range, callable,
  reset options) against the stack's rated field and [0, 2 MPa], with ``simulate``'s
  ``allow_out_of_range`` escape (then an ``OutOfRangeWarning``).
* Values that were converted silently or refused with unclear messages: a complex, string
  or ``None``-holding voltage or ambient pressure in ``simulate``, a non-bool
  ``allow_out_of_range``, a std that makes the noisy observations infinite, masked arrays,
  seeds that are not ints.
"""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import piezohyd_gym as pg
from piezohyd_gym.envs import EnvConfig, PiezoHydraulicEnv, PiezoHydraulicVectorEnv
from piezohyd_gym.envs import functional as F
from piezohyd_gym.physics.bounds import OutOfRangeWarning, voltage_range_v
from piezohyd_gym.wrappers import AbsoluteVoltage, AbsoluteVoltageVector, ObservationNoise, ObservationNoiseVector

SHORT = dict(max_episode_steps=20)
A = np.array([0.3], np.float32)
HINT = r"; pass allow_out_of_range=True to simulate it anyway$"
RATED = r" V is outside the stack's rated range \[-200, 1200\] V \(layer field -0\.4 to 2\.4 MV/m, piezohyd_gym\.physics\.bounds\)"
AMBIENT = (
    r" Pa is outside the model's range \[0, 2e\+06\] Pa \(model datum: 0 = the laboratory condition of Table 2; "
    r"piezohyd_gym\.physics\.bounds\)"
)
MODELS = Path(__file__).resolve().parents[1] / "results" / "models"


# ------------------------------------------------------------- the config's ranges
OUT_OF_RANGE_KWARGS = [
    ({"max_voltage_v": 5000.0}, r"^max_voltage_v 5000" + RATED + HINT),
    ({"max_voltage_v": 1200.5}, r"^max_voltage_v 1200\.5" + RATED + HINT),
    ({"min_voltage_v": -1000.0}, r"^min_voltage_v -1000" + RATED + HINT),
    ({"ambient_pressure": -100e3}, r"^ambient_pressure -100000" + AMBIENT + HINT),
    ({"ambient_pressure": 2.5e6}, r"^ambient_pressure 2\.5e\+06" + AMBIENT + HINT),
    ({"ambient_pressure": 1e9}, r"^ambient_pressure 1e\+09" + AMBIENT + HINT),
    ({"ambient_range": (0.0, 3e6)}, r"^ambient_range 3e\+06" + AMBIENT + HINT),
    ({"ambient_range": (-50e3, 1e5)}, r"^ambient_range -50000" + AMBIENT + HINT),
]


@pytest.mark.parametrize("maker", ["config", "make", "make_vec", "functional"])
@pytest.mark.parametrize("kwargs, match", OUT_OF_RANGE_KWARGS)
def test_config_outside_the_model_range_is_refused_by_name(maker, kwargs, match):
    with pytest.raises(ValueError, match=match):
        if maker == "config":
            EnvConfig(**kwargs)
        elif maker == "make":
            gym.make("PiezoHydraulic-v0", **kwargs)
        elif maker == "make_vec":
            gym.make_vec("PiezoHydraulic-v0", num_envs=2, **kwargs)
        else:
            F.PiezoHydraulicFunctional(num_envs=2, **kwargs)


@pytest.mark.parametrize("kwargs, match", OUT_OF_RANGE_KWARGS)
def test_config_outside_the_range_is_simulated_when_allowed_with_a_warning(kwargs, match):
    message = match.removeprefix("^").removesuffix(HINT) + r"; simulated anyway \(allow_out_of_range=True\)$"
    with pytest.warns(OutOfRangeWarning, match=message):
        cfg = EnvConfig(allow_out_of_range=True, **kwargs)
    assert cfg.allow_out_of_range is True


def test_the_range_is_the_parameter_sets_rated_field():
    """The limits follow the set's layer thickness (one source: ``voltage_range_v``); the ends are in."""
    EnvConfig(min_voltage_v=-200.0, max_voltage_v=1200.0, ambient_range=(0.0, 2e6))
    EnvConfig(ambient_pressure=2e6, randomize="robust")
    thick = pg.load_params().replace(stack={"n_layers": 22})  # 1 mm layers: -400 ... 2400 V
    assert voltage_range_v(thick) == pytest.approx((-400.0, 2400.0))
    assert EnvConfig(params=thick, max_voltage_v=2000.0, min_voltage_v=-400.0).max_voltage_v == 2000.0
    with pytest.raises(ValueError, match=r"^max_voltage_v 2500 V is outside the stack's rated range \[-400, 2400\] V"):
        EnvConfig(params=thick, max_voltage_v=2500.0)


def test_an_allowed_voltage_limit_is_reached():
    """5000 V was run silently before; allowed, it is run (and said) as asked."""
    with pytest.warns(OutOfRangeWarning):
        env = PiezoHydraulicEnv(max_voltage_v=1500.0, allow_out_of_range=True, **SHORT)
    env.reset(seed=0)
    volts = [env.step(np.ones(1, np.float32))[4]["voltage"] for _ in range(16)]
    assert max(volts) == 1500.0


@pytest.mark.parametrize("value", ["no", "False", 1, 0, None, np.array(True)])
def test_allow_out_of_range_must_be_a_bool_in_the_config(value):
    with pytest.raises(ValueError, match=rf"^allow_out_of_range must be a bool, got {re.escape(repr(value))}$"):
        EnvConfig(allow_out_of_range=value)


def test_env_kwarg_outside_the_range_is_refused_by_name():
    from piezohyd_gym.agents.rl.train import EnvKwargError, check_env_kwargs

    with pytest.raises(EnvKwargError, match=r"^--env-kwarg max_voltage_v=5000: max_voltage_v 5000" + RATED + HINT):
        check_env_kwargs({}, {"max_voltage_v": 5000})


def test_a_new_field_keeps_the_recorded_fingerprints():
    """``allow_out_of_range`` at its default leaves the fingerprint of every shipped model's config."""
    metas = [json.loads(p.read_text()) for p in sorted(MODELS.glob("*.json"))]
    assert metas
    for meta in metas:
        cfg = EnvConfig(**meta["env_kwargs"])
        assert cfg.fingerprint() == meta["env_config_fingerprint"]
    assert EnvConfig(allow_out_of_range=True).fingerprint() != EnvConfig().fingerprint()


# ------------------------------------------------------------------ ambient per episode
@pytest.mark.parametrize(
    "make_env, options, match",
    [
        (lambda: PiezoHydraulicEnv(**SHORT), {"ambient_pressure": 3e6}, r"^options\['ambient_pressure'\] 3e\+06"),
        (lambda: PiezoHydraulicEnv(**SHORT), {"ambient_pressure": -1e3}, r"^options\['ambient_pressure'\] -1000"),
        (
            lambda: PiezoHydraulicVectorEnv(num_envs=3, **SHORT),
            {"ambient_pressure": np.array([0.0, 1e5, 3e6])},
            r"^options\['ambient_pressure'\]\[2\] 3e\+06",
        ),
        (
            lambda: PiezoHydraulicVectorEnv(num_envs=3, **SHORT),
            {"ambient_pressure": 3e6},
            r"^options\['ambient_pressure'\] 3e\+06",
        ),
        (
            lambda: PiezoHydraulicEnv(ambient_pressure=lambda rng: 2.5e6, **SHORT),
            None,
            r"^ambient_pressure \(drawn by the callable\) 2\.5e\+06",
        ),
    ],
)
def test_ambient_of_an_episode_outside_the_range_is_refused(make_env, options, match):
    env = make_env()
    with pytest.raises(ValueError, match=match + AMBIENT + HINT):
        env.reset(seed=0, options=options)


def test_ambient_option_outside_the_range_is_simulated_when_allowed():
    env = PiezoHydraulicEnv(allow_out_of_range=True, **SHORT)
    with pytest.warns(OutOfRangeWarning, match=r"^options\['ambient_pressure'\] 3e\+06 Pa is outside"):
        _, info = env.reset(seed=0, options={"ambient_pressure": 3e6})
    assert info["ambient_pressure"] == 3e6


def test_in_range_values_give_no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = PiezoHydraulicEnv(allow_out_of_range=True, **SHORT)
        env.reset(seed=0, options={"ambient_pressure": 1e5})
        env.step(A)


# -------------------------------------------------------------------------- simulate
@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (
            {"voltage": np.linspace(0.0, 500.0, 5) + 1j},
            TypeError,
            r"^voltage must be real \[V\], got complex values \(dtype complex128\); pass voltage\.real if the "
            r"imaginary part is to be dropped$",
        ),
        ({"voltage": "abc"}, TypeError, r"^voltage must be real numbers \[V\], got the string 'abc'$"),
        ({"voltage": ["1", "2"]}, TypeError, r"^voltage must be real numbers \[V\], got list \['1', '2'\]$"),
        ({"voltage": [0.0, None]}, TypeError, r"^voltage must be real numbers \[V\], got list \[0\.0, None\]$"),
        ({"voltage": None}, TypeError, r"^voltage must be real numbers \[V\], got NoneType None$"),
        ({"voltage": [True, False]}, TypeError, r"^voltage must be real numbers \[V\], got list \[True, False\]$"),
        (
            {"voltage": np.ma.masked_array(np.zeros(3), [0, 1, 0])},
            TypeError,
            r"^voltage must be a plain array of real numbers \[V\], not a masked array \(numpy\.ma\): its mask "
            r"would be ignored",
        ),
        (
            {"voltage": [[0.0, 1.0], [2.0]]},
            ValueError,
            r"^voltage must be a scalar or a regular \(rectangular\) array \[V\], got a ragged sequence$",
        ),
        (
            {"ambient_pressure": "abc"},
            TypeError,
            r"^ambient_pressure must be real numbers \[Pa\], got the string 'abc'$",
        ),
        (
            {"ambient_pressure": 1e5 + 1j},
            TypeError,
            r"^ambient_pressure must be real \[Pa\], got complex values",
        ),
        (
            {"allow_out_of_range": "no"},
            TypeError,
            r"^allow_out_of_range must be a bool \(True or False\), got 'no'$",
        ),
        ({"allow_out_of_range": 1}, TypeError, r"^allow_out_of_range must be a bool \(True or False\), got 1$"),
    ],
)
def test_simulate_refuses_values_it_took_silently(kwargs, error, match):
    kw = {"voltage": np.zeros(3), **kwargs}
    if "allow_out_of_range" in kwargs:
        kw["voltage"] = np.linspace(0.0, 5000.0, 5)  # "no" was truthy: 5000 V was simulated
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # NumPy's ComplexWarning was the only sign
        with pytest.raises(error, match=match):
            pg.simulate(kw.pop("voltage"), 2e-5, **kw)


def test_simulate_says_when_it_runs_an_allowed_input():
    with pytest.warns(
        OutOfRangeWarning, match=r"^voltage 1300" + RATED + r"; simulated anyway \(allow_out_of_range=True\)$"
    ):
        pg.simulate(np.linspace(0.0, 1300.0, 5), 2e-5, allow_out_of_range=np.True_)


# --------------------------------------------------------------------- sensor noise
@pytest.mark.parametrize(
    "std, match",
    [
        (1e300, r"^ObservationNoise: std\['displacement'\] = 1e\+300 is too large"),
        ({"pressure1": 1e300}, r"^ObservationNoise: std\['pressure1'\] = 1e\+300 is too large"),
        ({"opening": 1e38}, r"^ObservationNoise: std\['opening'\] = 1e\+38 is too large"),
    ],
)
def test_noise_that_makes_observations_infinite_is_refused(std, match):
    match += (
        r": the observation space widened by 10 std must stay finite in float32 \(std <= 3\.4e\+37 for this entry\)"
    )
    with pytest.raises(ValueError, match=match):
        ObservationNoise(PiezoHydraulicEnv(**SHORT), std=std)
    with pytest.raises(ValueError, match=match):
        ObservationNoiseVector(PiezoHydraulicVectorEnv(num_envs=2, **SHORT), std=std)
    env = ObservationNoise(PiezoHydraulicEnv(**SHORT), std=3e37)  # just below the bound: finite
    assert np.isfinite(env.observation_space.low).all() and np.isfinite(env.observation_space.high).all()


# --------------------------------------------------------------------- masked arrays
MASKED = r"^action must be numeric \(real numbers\), got a masked array \(numpy\.ma\): its mask would be ignored"


@pytest.mark.parametrize("wrap", [lambda e: e, AbsoluteVoltage, lambda e: gym.wrappers.TimeLimit(e, 5)])
def test_a_masked_action_is_refused_and_changes_nothing(wrap):
    env, twin = wrap(PiezoHydraulicEnv(**SHORT)), wrap(PiezoHydraulicEnv(**SHORT))
    env.reset(seed=0)
    twin.reset(seed=0)
    with pytest.raises(ValueError, match=MASKED):
        env.step(np.ma.masked_array([0.5], [True]))
    np.testing.assert_array_equal(env.step(A)[0], twin.step(A)[0])


@pytest.mark.parametrize("wrap", [lambda e: e, AbsoluteVoltageVector])
def test_a_masked_vector_action_is_refused(wrap):
    venv = wrap(PiezoHydraulicVectorEnv(num_envs=2, **SHORT))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=MASKED):
        venv.step(np.ma.masked_array([[0.5], [0.1]], [[True], [False]]))


def test_a_masked_action_is_refused_by_the_functional_api():
    params = F.make_params(EnvConfig(**SHORT), 1)
    state = F.initial(np.random.default_rng(0), params)
    with pytest.raises(ValueError, match=MASKED):
        F.transition(state, np.ma.masked_array([0.5], [True]), None, params)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"target": np.ma.masked_array([0.5, 0.2], [True, False])}, r"^options\['target'\] must not be a masked array"),
        ({"ambient_pressure": np.ma.masked_array(1e5, True)}, r"^options\['ambient_pressure'\] must not be a masked"),
        (
            {"params": {"damping_scale": np.ma.masked_array(1.0, True)}},
            r"^damping_scale in options\['params'\] must not be a masked array",
        ),
        ({"target": np.array([0.5 + 1j])}, r"^options\['target'\] must be an array of openings"),
        ({"params": {"damping_scale": True}}, r"^damping_scale in options\['params'\] must be a number, got True"),
    ],
)
def test_reset_options_refuse_masked_and_complex_values(options, match):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning: refused, not converted
        with pytest.raises(ValueError, match=match):
            PiezoHydraulicEnv(**SHORT).reset(seed=0, options=options)


# -------------------------------------------------------------------------- seeds
VECTOR_SEED = r"seed must be an int >= 0, a list of num_envs=3 ints >= 0 \(or None entries\), or None"


@pytest.mark.parametrize(
    "seed, error, match",
    [
        (1.5, TypeError, rf"^{VECTOR_SEED}; got 1\.5$"),
        ("abc", TypeError, rf"^{VECTOR_SEED}; got 'abc'$"),  # was a list length complaint (or seeds 'a', 'b', 'c')
        (True, TypeError, rf"^{VECTOR_SEED}; got True$"),
        ({1: 2}, TypeError, rf"^{VECTOR_SEED}; got \{{1: 2\}}$"),
        (-1, ValueError, rf"^{VECTOR_SEED}; got -1$"),
        ([1, 2], ValueError, r"^seed: a list of seeds must have one entry per sub-env \(num_envs=3\), got length 2$"),
        ([1, 2.0, 3], TypeError, r"^seed\[1\] must be an int >= 0 or None \(seed: "),
        ([1, -2, 3], ValueError, r"^seed\[1\] must be an int >= 0 or None"),
    ],
)
def test_vector_seed_refused_naming_seed(seed, error, match):
    venv = PiezoHydraulicVectorEnv(num_envs=3, **SHORT)
    with pytest.raises(error, match=match):
        venv.reset(seed=seed)
    venv.reset(seed=0)  # nothing was touched


@pytest.mark.parametrize(
    "seed, error",
    [(1.5, TypeError), ("abc", TypeError), (True, TypeError), (-1, ValueError)],
)
def test_scalar_seed_refused_naming_seed(seed, error):
    with pytest.raises(error, match=rf"^seed must be an int >= 0 or None, got {seed!r}$"):
        PiezoHydraulicEnv(**SHORT).reset(seed=seed)


def test_numpy_integer_seeds_are_the_int_seeds():
    a, b = PiezoHydraulicEnv(**SHORT), PiezoHydraulicEnv(**SHORT)
    np.testing.assert_array_equal(a.reset(seed=np.int64(7))[0], b.reset(seed=7)[0])
    v1, v2 = PiezoHydraulicVectorEnv(num_envs=2, **SHORT), PiezoHydraulicVectorEnv(num_envs=2, **SHORT)
    np.testing.assert_array_equal(v1.reset(seed=np.array([7, 9]))[0], v2.reset(seed=[7, 9])[0])
    assert v1.np_random_seed == v2.np_random_seed == (7, 9)
