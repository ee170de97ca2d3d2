"""Pieces of ``piezohyd perf`` (studies/perf.py) that its tables rely on."""

from __future__ import annotations

import pytest

pytest.importorskip("numba")

from piezohyd_gym.envs.compiled import stepper as fused
from piezohyd_gym.envs.vector_env import PiezoHydraulicVectorEnv  # noqa: E402
from piezohyd_gym.physics import core  # noqa: E402
from piezohyd_gym.studies import perf  # noqa: E402


@pytest.mark.parametrize(
    "path, backend, is_fused", [("numpy", "numpy", False), ("numba", "numba", False), ("fused", "numba", True)]
)
def test_paths_label_what_runs(path, backend, is_fused):
    """Each column of the env tables runs the path it names, and the switches are restored."""
    before = (core.BACKEND, fused.FUSED)
    with perf._Path(path):
        env = PiezoHydraulicVectorEnv(num_envs=2)
        env.reset(seed=0)
        assert core.resolve_backend() == backend
        assert env._stepper.fused is is_fused
    assert (core.BACKEND, fused.FUSED) == before


def test_flop_estimate_composition():
    fe = perf.flop_estimate(substeps=2)
    one = perf.flop_estimate(substeps=1)
    # a substep more adds one TR-BDF2 step and its overhead; the env adds its own work
    assert (
        fe["core_actuator_step"] - one["core_actuator_step"]
        == fe["trbdf2_step"] + perf.FLOPS["substep overhead (force hold, seat-band test)"]
    )
    assert fe["trbdf2_step"] == fe["rhs_with_jacobian"] + 2 * fe["rhs"] + 76 + 2 * 44 + 106
    assert 1000 < fe["core_actuator_step"] < fe["env_actuator_step"] < 3000
