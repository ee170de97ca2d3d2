"""Shared test setup: the test tiers and one warm-up of the compiled kernels.

Tiers: ``python -m pytest -q`` runs the fast tier (``-m "not slow"`` in pyproject's addopts);
``python -m pytest -q -m slow`` the slow tier; ``python -m pytest -q -m "slow or not slow"`` both.
"""

from __future__ import annotations

import os
import sys
import time

import pytest


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels(pytestconfig):
    """Compile (or load from numba's cache) the env's kernels once per session, before the first test.

    A cold compile takes about a minute on 2 cores (59 s measured for the env's kernels); it lands here, where it is named, instead of in
    whichever test happens to step an env first. ``PIEZOHYD_BACKEND=numpy`` runs skip it.
    """
    if os.environ.get("PIEZOHYD_BACKEND", "").strip().lower() == "numpy":
        yield
        return
    import gymnasium as gym
    import numpy as np

    import piezohyd_gym  # noqa: F401  (registers the env)

    t0 = time.perf_counter()
    for kwargs in ({}, {"seat_contact": False}):  # the default has the seat
        env = gym.make("PiezoHydraulic-v0", **kwargs)
        env.reset(seed=0)
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        env.close()
        venv = gym.make_vec("PiezoHydraulic-v0", num_envs=8, vectorization_mode="vector_entry_point", **kwargs)
        venv.reset(seed=0)
        venv.step(np.zeros(venv.action_space.shape, dtype=np.float32))
        venv.close()
    took = time.perf_counter() - t0
    if took > 5.0:  # a fixture's output is captured: say it with capturing suspended
        capture = pytestconfig.pluginmanager.get_plugin("capturemanager")
        line = f"\n[conftest] compiled the physics kernels in {took:.0f} s (numba caches them for later runs)"
        if capture is not None:
            with capture.global_and_fixture_disabled():
                print(line, file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)
    yield
