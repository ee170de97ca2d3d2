"""The scalar ``PiezoHydraulic-v0`` environment."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import piezohyd_gym  # noqa: F401  (registers the env)
from piezohyd_gym.envs import PiezoHydraulicEnv, PiezoHydraulicVectorEnv
from piezohyd_gym.envs.config import VIOLATIONS

SHORT = dict(max_episode_steps=30)


def _run(env, actions, seed=0, options=None):
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, False, False, info)]
    for a in actions:
        out.append(env.step(a))
        if out[-1][2] or out[-1][3]:
            break
    return out


# ----------------------------------------------------------------------- registration
def test_make_after_import():
    env = gym.make("PiezoHydraulic-v0", dt=1e-5)
    assert isinstance(env.unwrapped, PiezoHydraulicEnv)
    assert "PassiveEnvChecker" not in str(env)  # registered without it (envs/__init__.py)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env.reset(seed=0)
        env.step(env.action_space.sample())
    assert [str(w.message) for w in caught] == []
    assert env.unwrapped.config.dt == 1e-5
    assert env.spec.max_episode_steps == 1000 == env.unwrapped.config.max_episode_steps
    env.close()
    # Gymnasium's checker, asked for, finds nothing either
    env = gym.make("PiezoHydraulic-v0", disable_env_checker=False, dt=1e-5)
    assert "PassiveEnvChecker" in str(env)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env.reset(seed=0)
        env.step(env.action_space.sample())
        env.step(env.action_space.sample())
    assert [str(w.message) for w in caught] == []


def test_register_idempotent():
    from piezohyd_gym.envs import register_envs

    register_envs()
    register_envs()
    assert gym.spec("PiezoHydraulic-v0").vector_entry_point.endswith(":PiezoHydraulicVectorEnv")


def test_make_with_module_prefix_without_import():
    code = (
        "import sys, gymnasium as gym\n"
        "assert 'piezohyd_gym' not in sys.modules\n"
        "env = gym.make('piezohyd_gym:PiezoHydraulic-v0', dt=1e-5)\n"
        "obs, _ = env.reset(seed=0); env.step(env.action_space.sample())\n"
        "assert type(env.unwrapped).__name__ == 'PiezoHydraulicEnv'\n"
        "assert 'stable_baselines3' not in sys.modules and 'torch' not in sys.modules\n"
        "print('ok')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().endswith("ok")


def test_make_vec_is_native():
    venv = gym.make_vec("PiezoHydraulic-v0", num_envs=3, **SHORT)
    assert isinstance(venv, PiezoHydraulicVectorEnv) and isinstance(venv, gym.vector.VectorEnv)
    assert venv.num_envs == 3 and venv.config.max_episode_steps == 30
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    venv.close()


@pytest.mark.parametrize("maker", ["make", "make_vec", "class"])
def test_unknown_keyword_refused_by_name(maker):
    with pytest.raises(TypeError, match="unknown keyword argument 'voltage_limit'"):
        if maker == "make":
            gym.make("PiezoHydraulic-v0", voltage_limit=10)
        elif maker == "make_vec":
            gym.make_vec("PiezoHydraulic-v0", num_envs=2, voltage_limit=10)
        else:
            PiezoHydraulicEnv(voltage_limit=10)


def test_bad_render_mode():
    with pytest.raises(ValueError, match="render_mode must be None or one of"):
        PiezoHydraulicEnv(render_mode="ascii")


# -------------------------------------------------------------------------- checkers
@pytest.mark.parametrize("kwargs", [{}, {"observe_ambient": True}, {"render_mode": "rgb_array"}])
def test_gymnasium_check_env_no_warnings(kwargs):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("PiezoHydraulic-v0", **SHORT, **kwargs).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=False)
    assert [str(w.message) for w in caught] == []
    env.close()


def test_sb3_check_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    env = PiezoHydraulicEnv(**SHORT)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []


# ------------------------------------------------------------------------ determinism
def test_same_seed_same_episode():
    rng = np.random.default_rng(1)
    acts = [rng.uniform(-1.2, 1.2, 1).astype(np.float32) for _ in range(30)]
    a = _run(PiezoHydraulicEnv(**SHORT), acts, seed=42)
    b = _run(PiezoHydraulicEnv(**SHORT), acts, seed=42)
    assert len(a) == len(b) == 31
    for (oa, ra, ta, ua, ia), (ob, rb, tb, ub, ib) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        assert (ra, ta, ua) == (rb, tb, ub) and ia == ib
    c = _run(PiezoHydraulicEnv(**SHORT), acts, seed=43)
    assert c[0][4]["ambient_pressure"] != a[0][4]["ambient_pressure"]


def test_reset_without_seed_continues_generator():
    env = PiezoHydraulicEnv(**SHORT)
    _, i1 = env.reset(seed=7)
    _, i2 = env.reset()
    env2 = PiezoHydraulicEnv(**SHORT)
    _, j1 = env2.reset(seed=7)
    _, j2 = env2.reset()
    assert i1 == j1 and i2 == j2 and i1["ambient_pressure"] != i2["ambient_pressure"]


# ----------------------------------------------------------------------------- spaces
def test_spaces_and_observation_layout():
    env = PiezoHydraulicEnv(**SHORT)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    assert env.observation_space.dtype == np.float32 and env.observation_space.shape == (17,)
    assert np.all(np.isfinite(env.observation_space.low)) and np.all(np.isfinite(env.observation_space.high))
    assert env.observation_names[:4] == ["displacement", "opening", "pressure1", "pressure2"]
    assert env.observation_names[7] == "voltage[t]" and env.observation_names[8] == "target"
    target = np.linspace(0.0, 1.0, 100)
    obs, info = env.reset(seed=0, options={"target": target})
    assert obs[0] == 0.0 and obs[1] == 1.0 and np.all(obs[4:8] == 0.0)  # at rest, jet open
    assert obs[8] == pytest.approx(target[0])
    np.testing.assert_allclose(obs[9:17], target[1:17:2], rtol=1e-6)  # preview t+1, t+3, ...
    obs, *_ = env.step(np.array([0.5], np.float32))
    assert obs[7] == pytest.approx(0.05) and obs[8] == pytest.approx(target[1])
    np.testing.assert_allclose(obs[9:17], target[2:18:2], rtol=1e-6)


def test_user_target_held_at_last_value():
    env = PiezoHydraulicEnv(max_episode_steps=20)
    obs, info = env.reset(seed=0, options={"target": [0.3, 0.6]})
    assert info["target"] == 0.3
    np.testing.assert_allclose(obs[9:], 0.6, rtol=1e-6)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"target": [0.2, 1.2]}, r"options\['target'\]: target values must lie in \[0, 1\]"),
        ({"target": [[0.2]]}, r"options\['target'\]: target must be a 1-D sequence"),
        ({"ambient_pressure": float("nan")}, r"options\['ambient_pressure'\] must be finite"),
        ({"ambient": 1e5}, "unknown reset option 'ambient'"),
    ],
)
def test_reset_options_invalid(options, match):
    with pytest.raises(ValueError, match=match):
        PiezoHydraulicEnv(**SHORT).reset(seed=0, options=options)


# ---------------------------------------------------------------------------- actions
@pytest.mark.parametrize(
    "action, match",
    [
        (np.array([np.nan], np.float32), "action contains NaN values"),
        (np.array([np.inf], np.float32), "action contains infinite values"),
        (np.array([-np.inf], np.float32), "action contains infinite values"),
        (np.zeros(3, np.float32), r"action must have shape \(1,\), got shape \(3,\)"),
        (np.zeros((2, 1), np.float32), r"action must have shape \(1,\), got shape \(2, 1\)"),
    ],
)
def test_invalid_actions_raise(action, match):
    env = PiezoHydraulicEnv(**SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


@pytest.mark.parametrize("a, expected_v", [(1.5, 100.0), (-7.0, 0.0), (1.0, 100.0), (0.25, 25.0)])
def test_out_of_range_actions_clipped_and_reported(a, expected_v):
    env = PiezoHydraulicEnv(**SHORT)
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.array([a], np.float32))
    assert info["voltage"] == pytest.approx(expected_v)
    assert info["action_clipped"] is (abs(a) > 1)
    assert info["voltage_clipped"] is (a < 0)  # below 0 V
    assert info["slew_limited"] is False


def test_voltage_range_and_slew_reported():
    env = PiezoHydraulicEnv(max_voltage_step_v=300.0, max_voltage_v=200.0, **SHORT)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0], np.float32))
    assert info["voltage"] == pytest.approx(140.0) and info["slew_limited"] and not info["voltage_clipped"]
    _, _, _, _, info = env.step(np.array([1.0], np.float32))
    assert info["voltage"] == pytest.approx(200.0) and info["slew_limited"] and info["voltage_clipped"]


def test_reward_formula_and_info():
    env = PiezoHydraulicEnv(effort_weight=0.1, **SHORT)
    env.reset(seed=3)
    _, r, _, _, info = env.step(np.array([0.6], np.float32))
    expected = -((info["opening"] - info["target"]) ** 2) - 0.1 * (60.0 / 100.0) ** 2
    assert r == pytest.approx(expected, rel=1e-6)
    assert info["tracking_error"] == pytest.approx(info["opening"] - info["target"])
    assert -1.1 <= r <= 0.0
    assert set(info) == {
        "tracking_error",
        "voltage",
        "opening",
        "target",
        "displacement",
        "ambient_pressure",
        "action_clipped",
        "voltage_clipped",
        "slew_limited",
        "obs_clipped",
        "violations",
    }


# ---------------------------------------------------------------------------- ambient
def test_ambient_fixed_random_and_option():
    env = PiezoHydraulicEnv(ambient_pressure=250e3, **SHORT)
    assert env.reset(seed=0)[1]["ambient_pressure"] == 250e3
    assert env.reset(seed=0, options={"ambient_pressure": 10e3})[1]["ambient_pressure"] == 10e3
    env = PiezoHydraulicEnv(**SHORT)
    draws = [env.reset(seed=s)[1]["ambient_pressure"] for s in range(40)]
    assert min(draws) >= 0.0 and max(draws) <= 690e3 and np.std(draws) > 100e3
    env = PiezoHydraulicEnv(ambient_range=(100e3, 120e3), observe_ambient=True, **SHORT)
    obs, info = env.reset(seed=0)
    assert 100e3 <= info["ambient_pressure"] <= 120e3
    assert obs[-1] == pytest.approx(info["ambient_pressure"] / 690e3, rel=1e-6)
    env = PiezoHydraulicEnv(ambient_pressure=lambda rng: rng.choice([0.0, 690e3]), **SHORT)
    assert {env.reset(seed=s)[1]["ambient_pressure"] for s in range(10)} == {0.0, 690e3}


def test_ambient_changes_open_loop_response():
    """Same voltage (a 0 -> 400 V staircase, held) at P0 = 0 and 690 kPa: the plant differs."""
    venv = PiezoHydraulicVectorEnv(num_envs=2, max_episode_steps=400)
    venv.reset(seed=0, options={"ambient_pressure": np.array([0.0, 690e3])})
    disp, opening = [], []
    for k in range(250):
        a = np.full((2, 1), 1.0 if k < 4 else 0.0, np.float32)
        _, _, term, trunc, info = venv.step(a)
        assert not (term.any() or trunc.any())
        np.testing.assert_allclose(info["voltage"], 400.0 if k >= 3 else 100.0 * (k + 1))
        disp.append(info["displacement"])
        opening.append(info["opening"])
    disp, opening = np.array(disp), np.array(opening)
    d0, d690 = disp[-1]
    rel = (d690 - d0) / d0
    max_trace = np.abs(disp[:, 1] - disp[:, 0]).max()
    print(
        f"\nopen loop, 400 V held 5 ms: displacement {d0 * 1e6:.1f} um at 0 kPa, "
        f"{d690 * 1e6:.1f} um at 690 kPa (difference {(d690 - d0) * 1e6:.1f} um, {100 * rel:.1f} %); "
        f"largest trace difference {max_trace * 1e6:.1f} um; final opening "
        f"{opening[-1, 0]:.3f} vs {opening[-1, 1]:.3f}"
    )
    assert abs(d690 - d0) >= 30e-6  # at least 30 um of the ~0.7 mm stroke
    assert abs(rel) >= 0.05  # at least 5 %
    assert max_trace >= 30e-6


# ------------------------------------------------------------------------ episode end
def test_truncation_at_max_episode_steps():
    env = PiezoHydraulicEnv(max_episode_steps=12)
    env.reset(seed=0)
    for k in range(12):
        _, _, term, trunc, _ = env.step(np.zeros(1, np.float32))
        assert not term and trunc == (k == 11)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(1, np.float32))


def test_make_max_episode_steps_becomes_time_limit():
    """``gymnasium.make`` consumes ``max_episode_steps`` itself: a TimeLimit (documented)."""
    env = gym.make("PiezoHydraulic-v0", max_episode_steps=5)
    assert isinstance(env, gym.wrappers.TimeLimit)
    env.reset(seed=0)
    truncs = [env.step(np.zeros(1, np.float32))[3] for _ in range(5)]
    assert truncs == [False] * 4 + [True]


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match=r"reset\(\) must be called before step\(\)"):
        PiezoHydraulicEnv(**SHORT).step(np.zeros(1, np.float32))


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"max_pressure_pa": 1.2e6, "ambient_pressure": 690e3}, "over_pressure"),
        ({"max_stretch": 1.3}, "over_stretch"),
        ({"min_abs_pressure_pa": 1.2e6, "ambient_pressure": 0.0}, "cavitation"),
    ],
)
def test_termination_on_limit_violation(kwargs, name):
    env = PiezoHydraulicEnv(max_episode_steps=100, **kwargs)
    env.reset(seed=0)
    for _ in range(100):
        _, r, term, trunc, info = env.step(np.ones(1, np.float32))
        if term:
            break
    assert term and not trunc
    assert name in info["violations"] and set(info["violations"]) <= set(VIOLATIONS)
    assert np.isfinite(r)


def test_no_violation_reported_normally():
    env = PiezoHydraulicEnv(**SHORT)
    _, info = env.reset(seed=0)
    assert info["violations"] == ()
    assert env.step(np.zeros(1, np.float32))[4]["violations"] == ()


# -------------------------------------------------------------------------- rendering
def test_render_rgb_array():
    env = gym.make("PiezoHydraulic-v0", render_mode="rgb_array", **SHORT)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.ones(1, np.float32))
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.shape[0] >= 200 and frame.shape[1] >= 300
    assert frame.std() > 0  # not blank
    env.close()


def test_render_human_construction_only():
    env = PiezoHydraulicEnv(render_mode="human", **SHORT)
    assert env.render_mode == "human"
    env.close()


def test_render_without_mode_warns():
    env = PiezoHydraulicEnv(**SHORT)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without specifying any render mode"):
        assert env.render() is None
