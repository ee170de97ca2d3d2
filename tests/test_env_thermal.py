"""The temperature model in the env: the episode's initial offset, its drift, its info."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import piezohyd_gym  # noqa: F401
from piezohyd_gym.envs.compiled.stepper import FusedStepper
from piezohyd_gym.physics.model import load_params
from piezohyd_gym.studies.thermal import rest_shift

WARM = load_params().replace(thermal={"model": "lumped"}, name="calibrated_thermal")
THERMAL_KEYS = ("stack_temperature_k", "body_temperature_k", "initial_temperature_k")


def _pulses(n_steps: int, period: int = 50) -> np.ndarray:
    k = np.arange(n_steps)
    return np.where((k // (period // 2)) % 2 == 0, 1.0, -1.0).astype(np.float32)[:, None]


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"temperature_range_k": (0.0, 1.0)}, "temperature_range_k = \\(0.0, 1.0\\) needs a parameter set with"),
        ({"params": WARM, "temperature_range_k": (1.0, 0.0)}, "temperature_range_k must have -50 <= low <= high"),
        ({"params": WARM, "temperature_range_k": (0.0, 99.0)}, "temperature_range_k must have -50 <= low <= high"),
        ({"params": WARM, "temperature_range_k": 1.0}, "temperature_range_k must be a pair"),
    ],
)
def test_bad_temperature_ranges_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make("PiezoHydraulic-v0", **kw)


def test_off_has_no_thermal_info():
    env = gym.make("PiezoHydraulic-v0")
    _, info = env.reset(seed=0)
    assert not set(THERMAL_KEYS) & set(info)


@pytest.mark.parametrize("theta", [-1.0, 0.5, 1.0])
def test_a_warm_episode_starts_at_the_warm_rest_and_stays(theta):
    env = gym.make("PiezoHydraulic-v0", params=WARM, temperature_range_k=(theta, theta), ambient_pressure=0.0)
    _, info = env.reset(seed=3)
    assert info["initial_temperature_k"] == theta == info["body_temperature_k"]
    assert info["displacement"] == pytest.approx(rest_shift(WARM, theta), rel=5e-3, abs=1e-8)
    start = info["displacement"]
    for _ in range(100):
        _, _, term, _, info = env.step(np.zeros(1, np.float32))
        assert not term
    assert info["displacement"] == pytest.approx(start, abs=1e-10)


def test_the_stack_heats_under_a_pulse_train_and_the_body_follows():
    env = gym.make("PiezoHydraulic-v0", params=WARM, ambient_pressure=0.0, max_episode_steps=2000)
    _, info = env.reset(seed=1)
    assert info["stack_temperature_k"] == 0.0
    stack, body = [], []
    for a in _pulses(600):
        _, _, _, _, info = env.step(a)
        stack.append(info["stack_temperature_k"])
        body.append(info["body_temperature_k"])
    # heated on every swing, cooled (slightly, by the body) on the plateaus
    assert np.min(np.diff(stack)) > -1e-7 and stack[-1] > stack[300] > 0.0
    assert 0.0 < body[-1] < 1e-3 * stack[-1]
    # the loss per cycle of the voltage path is the datasheet rule (bounded above by the
    # rule at the largest swing the slew limit allows)
    tp = WARM.thermal
    assert stack[-1] < 12 * 1.0 * (0.25 * np.pi * tp.loss_tangent * tp.stack_capacitance_f * 1000.0**2) / 18.0


def test_draws_are_seeded_and_rows_differ():
    def draws(seed):
        venv = gym.make_vec("PiezoHydraulic-v0", num_envs=4, params=WARM, temperature_range_k=(-0.5, 0.5))
        _, info = venv.reset(seed=seed)
        return info["initial_temperature_k"], info["displacement"]

    a, da = draws(7)
    b, db = draws(7)
    c, _ = draws(8)
    assert np.array_equal(a, b) and np.array_equal(da, db)
    assert not np.array_equal(a, c)
    assert len(set(a.tolist())) == 4
    assert np.all((-0.5 <= a) & (a <= 0.5))
    # the warm rows start displaced, the cold ones (nearly) at rest
    assert np.all(da[a > 0.1] > 10e-6) and np.all(np.abs(da[a < 0]) < 5e-6)


def test_a_partial_reset_keeps_the_other_rows_temperature():
    venv = gym.make_vec("PiezoHydraulic-v0", num_envs=3, params=WARM, temperature_range_k=(0.0, 0.6))
    _, info0 = venv.reset(seed=5)
    for a in _pulses(40):
        _, _, _, _, info = venv.step(np.repeat(a[None], 3, axis=0))
    before = venv.unwrapped.state.thermal
    venv.reset(options={"reset_mask": np.array([False, True, False])})
    after = venv.unwrapped.state.thermal
    keep = np.array([0, 2])
    assert np.array_equal(after.theta_k[keep], before.theta_k[keep])
    assert np.array_equal(after.memory.points[keep], before.memory.points[keep])
    assert after.theta_k[1, 0] == after.theta_k[1, 1] == after.initial_k[1] != before.initial_k[1]
    assert after.initial_k[0] == info0["initial_temperature_k"][0]


def _rollout(render_mode, vector):
    kw = dict(params=WARM, temperature_range_k=(-0.3, 0.6), max_episode_steps=120)
    rng = np.random.default_rng(4)
    if vector:
        env = gym.make_vec("PiezoHydraulic-v0", num_envs=3, render_mode=render_mode, **kw)
        acts = rng.uniform(-1.0, 1.0, (300, 3, 1)).astype(np.float32)
    else:
        env = gym.make("PiezoHydraulic-v0", render_mode=render_mode, **kw)
        acts = rng.uniform(-1.0, 1.0, (300, 1)).astype(np.float32)
    obs, info = env.reset(seed=9)
    out = [obs]
    for a in acts:
        obs, r, term, trunc, info = env.step(a)
        out += [obs, np.atleast_1d(r)] + [np.atleast_1d(info[k]) for k in THERMAL_KEYS + ("displacement",)]
        if not vector and (term or trunc):
            obs, info = env.reset()
            out.append(obs)
    stepper = (env.unwrapped if not vector else env)._stepper
    return out, stepper


@pytest.mark.parametrize("vector", [False, True])
def test_the_fused_step_carries_the_temperature_bit_for_bit(vector):
    fused, s_fused = _rollout(None, vector)
    ref, s_ref = _rollout("rgb_array", vector)  # rendering: the functional reference path
    assert isinstance(s_fused, FusedStepper) and not isinstance(s_ref, FusedStepper)
    assert len(fused) == len(ref)
    for a, b in zip(fused, ref):
        assert np.array_equal(a, b)
    # the materialised state of the fused stepper holds the same temperature
    assert np.array_equal(s_fused.state.thermal.theta_k, s_ref.state.thermal.theta_k)
    assert np.array_equal(s_fused.state.thermal.pending_pa, s_ref.state.thermal.pending_pa)
