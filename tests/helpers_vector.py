"""Test helper: a native vector wrapper against a ``SyncVectorEnv`` of scalar wrapped envs."""

from __future__ import annotations

import numpy as np


def compare_vector_to_sync(native, sync, n, steps=15, atol=1e-6):
    """Step both with the same random actions from the same seeded reset: equal observations,
    ends and ``final_obs`` at every step, and at least ``n`` autoresets exercised."""
    np.testing.assert_allclose(sync.reset(seed=7)[0], native.reset(seed=7)[0], rtol=1e-6, atol=atol)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        s1, s2 = sync.step(a), native.step(a)
        np.testing.assert_allclose(s1[0], s2[0], rtol=1e-6, atol=atol)
        done = s1[2] | s1[3]
        np.testing.assert_array_equal(done, s2[2] | s2[3])
        for i in np.flatnonzero(done):
            assert s2[4]["final_obs"][i].shape == native.single_observation_space.shape
            np.testing.assert_allclose(s1[4]["final_obs"][i], s2[4]["final_obs"][i], rtol=1e-6, atol=atol)
        ends += int(done.sum())
    assert ends >= n  # autoresets were exercised


def random_episode(env, seed, steps):
    """The observations (steps + 1, d) of ``env`` from ``reset(seed=seed)`` under fixed random actions."""
    obs = [env.reset(seed=seed)[0]]
    rng = np.random.default_rng(3)
    for _ in range(steps):
        o, *_ = env.step(rng.uniform(-1, 1, (1,)).astype(np.float32))
        obs.append(o)
    return np.array(obs)
