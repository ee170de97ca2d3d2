"""The native vector env, its equality with SyncVectorEnv, autoreset, SB3 adapter, soak."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import piezohyd_gym  # noqa: F401
from piezohyd_gym.envs import PiezoHydraulicEnv, PiezoHydraulicVectorEnv

# Batched and single-row linear algebra may differ in the last bits (BLAS kernels):
# trajectories are compared to these tolerances, rewards and flags exactly.
RTOL, ATOL = 1e-9, 1e-12
OBS_RTOL, OBS_ATOL = 1e-6, 1e-7


def _assert_info_equal(a, b, path="info"):
    assert sorted(a) == sorted(b), f"{path}: keys {sorted(a)} != {sorted(b)}"
    for k in a:
        x, y = a[k], b[k]
        p = f"{path}[{k!r}]"
        if isinstance(x, dict):
            _assert_info_equal(x, y, p)
            continue
        assert isinstance(y, np.ndarray) and x.shape == y.shape and x.dtype == y.dtype, p
        if x.dtype == object:
            for i, (u, v) in enumerate(zip(x, y)):
                if u is None or v is None:
                    assert u is None and v is None, f"{p}[{i}]"
                elif isinstance(u, np.ndarray):
                    np.testing.assert_allclose(u, v, rtol=OBS_RTOL, atol=OBS_ATOL, err_msg=f"{p}[{i}]")
                else:
                    assert u == v, f"{p}[{i}]: {u!r} != {v!r}"
        elif x.dtype == bool:
            np.testing.assert_array_equal(x, y, err_msg=p)
        else:
            np.testing.assert_allclose(x, y, rtol=RTOL, atol=ATOL, err_msg=p)


def _sync(n, **kw):
    return SyncVectorEnv([lambda: PiezoHydraulicEnv(**kw) for _ in range(n)], autoreset_mode=AutoresetMode.SAME_STEP)


@pytest.mark.parametrize(
    "kw",
    [
        {"max_episode_steps": 7},  # several truncations with autoreset
        {"max_episode_steps": 40, "max_pressure_pa": 1.0e6},  # terminations (high P0) too
        {"max_episode_steps": 9, "observe_ambient": True, "ambient_range": (0.0, 100e3)},
    ],
)
def test_native_vector_equals_sync_vector(kw):
    n = 4
    sync = _sync(n, **kw)
    native = gym.make_vec("PiezoHydraulic-v0", num_envs=n, **kw)
    assert native.single_observation_space == sync.single_observation_space
    assert native.observation_space == sync.observation_space
    assert native.action_space == sync.action_space
    o1, i1 = sync.reset(seed=11)
    o2, i2 = native.reset(seed=11)
    np.testing.assert_allclose(o1, o2, rtol=OBS_RTOL, atol=OBS_ATOL)
    _assert_info_equal(i1, i2)
    rng = np.random.default_rng(0)
    n_done = n_term = 0
    for _ in range(25):
        a = rng.uniform(-1.3, 1.3, (n, 1)).astype(np.float32)
        s1, s2 = sync.step(a), native.step(a)
        np.testing.assert_allclose(s1[0], s2[0], rtol=OBS_RTOL, atol=OBS_ATOL)
        np.testing.assert_allclose(s1[1], s2[1], rtol=RTOL, atol=ATOL)
        np.testing.assert_array_equal(s1[2], s2[2])
        np.testing.assert_array_equal(s1[3], s2[3])
        _assert_info_equal(s1[4], s2[4])
        n_done += int(np.sum(s1[2] | s1[3]))
        n_term += int(np.sum(s1[2]))
    assert n_done >= 3
    if "max_pressure_pa" in kw:
        assert n_term >= 1
    sync.close()
    native.close()


def test_autoreset_same_step():
    venv = PiezoHydraulicVectorEnv(num_envs=3, max_episode_steps=5)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs0, info0 = venv.reset(seed=0)
    amb0 = info0["ambient_pressure"].copy()
    for k in range(5):
        obs, rew, term, trunc, info = venv.step(np.full((3, 1), 0.5, np.float32))
        assert not term.any()
    assert trunc.all()
    np.testing.assert_array_equal(info["_final_obs"], [True] * 3)
    np.testing.assert_array_equal(info["_final_info"], [True] * 3)
    # returned obs are the first of the new episode: at rest, 0 V
    np.testing.assert_array_equal(obs[:, 4:8], 0.0)
    np.testing.assert_array_equal(info["voltage"], 0.0)
    assert not np.array_equal(info["ambient_pressure"], amb0)  # re-drawn
    # final obs/info are the last of the old one: 5 x 50 V
    for i in range(3):
        assert info["final_obs"][i][7] == pytest.approx(0.25)
    np.testing.assert_allclose(info["final_info"]["voltage"], 250.0)
    np.testing.assert_array_equal(info["final_info"]["ambient_pressure"], amb0)
    # and the next step continues the new episode
    _, _, term, trunc, info = venv.step(np.zeros((3, 1), np.float32))
    assert not (term.any() or trunc.any()) and "final_obs" not in info


def test_partial_reset_mask_and_per_env_options():
    venv = PiezoHydraulicVectorEnv(num_envs=3, max_episode_steps=50)
    _, info = venv.reset(seed=0, options={"ambient_pressure": np.array([0.0, 300e3, 690e3])})
    np.testing.assert_array_equal(info["ambient_pressure"], [0.0, 300e3, 690e3])
    for _ in range(3):
        venv.step(np.ones((3, 1), np.float32))
    tgt = np.stack([np.full(80, 0.1), np.full(80, 0.2), np.full(80, 0.3)])
    mask = np.array([False, True, False])
    obs, info = venv.reset(options={"reset_mask": mask, "target": tgt, "ambient_pressure": 50e3})
    np.testing.assert_array_equal(info["_target"], mask)
    assert info["target"][1] == 0.2 and info["ambient_pressure"][1] == 50e3
    assert obs[1, 7] == 0.0 and obs[0, 7] > 0.0 and obs[2, 7] > 0.0  # only env 1 at rest
    with pytest.raises(ValueError, match="must contain a boolean array with at least one True value"):
        venv.reset(options={"reset_mask": np.zeros(3, bool)})
    with pytest.raises(ValueError, match=r"options\['ambient_pressure'\] must be a number or an array of shape \(3,\)"):
        venv.reset(options={"ambient_pressure": np.zeros(2)})


@pytest.mark.parametrize(
    "action, match",
    [
        (np.full((2, 1), np.nan, np.float32), "action contains NaN values"),
        (np.array([[0.0], [np.inf]], np.float32), "action contains infinite values"),
        (np.zeros((3, 1), np.float32), r"action must have shape \(2, 1\), got shape \(3, 1\)"),
    ],
)
def test_vector_invalid_actions(action, match):
    venv = PiezoHydraulicVectorEnv(num_envs=2, max_episode_steps=10)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        venv.step(action)


def test_vector_clipping_flags_are_arrays():
    venv = PiezoHydraulicVectorEnv(num_envs=3, max_episode_steps=10)
    venv.reset(seed=0)
    _, _, _, _, info = venv.step(np.array([[2.0], [-1.0], [0.5]], np.float32))
    np.testing.assert_array_equal(info["action_clipped"], [True, False, False])
    np.testing.assert_array_equal(info["voltage_clipped"], [False, True, False])
    np.testing.assert_array_equal(info["slew_limited"], [False, False, False])
    np.testing.assert_allclose(info["voltage"], [100.0, 0.0, 50.0])
    assert info["violations"].dtype == object and list(info["violations"]) == [(), (), ()]


def test_vector_render_rgb_array():
    venv = PiezoHydraulicVectorEnv(num_envs=2, max_episode_steps=10, render_mode="rgb_array")
    venv.reset(seed=0)
    venv.step(np.ones((2, 1), np.float32))
    frames = venv.render()
    assert len(frames) == 2 and all(f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3 for f in frames)
    venv.close()


def test_random_policy_soak_whole_ambient_range():
    """Random actions (beyond the bounds too) over P0 in [0, 690] kPa: never NaN or inf."""
    n = 16
    venv = PiezoHydraulicVectorEnv(num_envs=n, max_episode_steps=120)
    obs, _ = venv.reset(seed=123, options={"ambient_pressure": np.linspace(0.0, 690e3, n)})
    space = venv.single_observation_space
    rng = np.random.default_rng(5)
    seen_amb = [np.linspace(0.0, 690e3, n)]
    lo = hi = None
    for k in range(600):
        a = rng.uniform(-1.5, 1.5, (n, 1)).astype(np.float32)
        if k % 60 < 10:  # bang-bang bursts to the voltage limits
            a = np.sign(a)
        obs, rew, term, trunc, info = venv.step(a)
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))
        assert all(space.contains(o) for o in obs)
        assert np.all(rew <= 0.0) and np.all(rew >= -(1.0 + 0.01))
        assert np.all(np.isfinite(info["displacement"])) and np.all(np.isfinite(info["voltage"]))
        assert not term.any(), info.get("final_info", {}).get("violations")
        seen_amb.append(info["ambient_pressure"])
        lo = obs.min(axis=0) if lo is None else np.minimum(lo, obs.min(axis=0))
        hi = obs.max(axis=0) if hi is None else np.maximum(hi, obs.max(axis=0))
    amb = np.concatenate(seen_amb)
    assert amb.min() == 0.0 and amb.max() == 690e3
    print(
        f"\nsoak: {n} envs x 600 steps; observation range displacement [{lo[0]:.3f}, {hi[0]:.3f}] mm, "
        f"P1 [{lo[2]:.3f}, {hi[2]:.3f}] MPa, P2 [{lo[3]:.3f}, {hi[3]:.3f}] MPa"
    )


# ------------------------------------------------------------------------------ SB3
def test_sb3_adapter_infos_monitor_normalize():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from piezohyd_gym.envs.sb3_adapter import SB3VecEnvAdapter

    n = 3
    venv = PiezoHydraulicVectorEnv(num_envs=n, max_episode_steps=6)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb = VecNormalize(VecMonitor(SB3VecEnvAdapter(venv)), norm_reward=True)
    assert [str(w.message) for w in caught] == []
    sb.seed(3)
    obs = sb.reset()
    assert obs.shape == (n, 17) and obs.dtype == np.float32
    raw_first = sb.get_original_obs()
    assert np.all(raw_first[:, 4:8] == 0.0)
    ended = 0
    for k in range(13):
        obs, rew, done, infos = sb.step(np.full((n, 1), 0.3, np.float32))
        assert obs.shape == (n, 17) and rew.shape == (n,) and done.shape == (n,)
        assert isinstance(infos, list) and len(infos) == n
        for i in range(n):
            if done[i]:
                ended += 1
                term_obs = infos[i]["terminal_observation"]
                assert term_obs.shape == (17,)
                assert infos[i]["TimeLimit.truncated"] is True
                assert infos[i]["episode"]["l"] == 6  # VecMonitor
                # VecNormalize normalises terminal_observation too; undo it: last voltage 180 V
                assert sb.unnormalize_obs(term_obs)[7] == pytest.approx(6 * 30.0 / 1000.0, rel=1e-4)
                assert infos[i]["voltage"] == pytest.approx(180.0)  # the final step's info
            else:
                assert "terminal_observation" not in infos[i]
    assert ended == 2 * n
    assert sb.get_attr("render_mode") == [None] * n
    assert sb.env_is_wrapped(gym.Wrapper) == [False] * n
    assert len(sb.get_attr("np_random")) == n
    sb.close()


def test_sb3_adapter_seed_reproducible():
    pytest.importorskip("stable_baselines3")
    from piezohyd_gym.envs.sb3_adapter import SB3VecEnvAdapter

    def run():
        sb = SB3VecEnvAdapter(PiezoHydraulicVectorEnv(num_envs=2, max_episode_steps=20))
        sb.seed(9)
        obs = [sb.reset()]
        for _ in range(5):
            obs.append(sb.step(np.full((2, 1), 0.7, np.float32))[0])
        return np.array(obs), [d["ambient_pressure"] for d in sb.reset_infos]

    (a, amb_a), (b, amb_b) = run(), run()
    np.testing.assert_array_equal(a, b)
    assert amb_a == amb_b
    # the SB3 seeds s + i are those of the scalar env
    ref = PiezoHydraulicEnv(max_episode_steps=20).reset(seed=10)[1]["ambient_pressure"]
    assert amb_a[1] == ref


def test_sb3_adapter_refuses_next_step_autoreset():
    pytest.importorskip("stable_baselines3")
    from piezohyd_gym.envs.sb3_adapter import SB3VecEnvAdapter

    sync = SyncVectorEnv([lambda: PiezoHydraulicEnv(max_episode_steps=5)])
    with pytest.raises(ValueError, match="needs a vector env with autoreset_mode SAME_STEP"):
        SB3VecEnvAdapter(sync)
