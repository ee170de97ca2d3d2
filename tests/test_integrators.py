"""Integrators against a tight scipy Radau reference (gymnax-style), order and stability."""

from __future__ import annotations

import numpy as np
import pytest

from piezohyd_gym.physics.integrators import step
from piezohyd_gym.physics.model import V1, get_plant
from piezohyd_gym.studies.accuracy import case_voltage, integrator_run, reference_run, rel_rms


@pytest.fixture(scope="module")
def pulse_case():
    v, dt = case_voltage("pulse_500hz", quick=True)
    v = v[:60]  # 1.2 ms: one 200 -> 800 V edge and its ringing
    return v, dt, reference_run(v, dt)


@pytest.mark.slow
@pytest.mark.parametrize(
    "method, expected_order, err_at_env_step",
    [("trbdf2", 2.0, 0.01), ("ros2", 2.0, None), ("crank_nicolson", 2.0, None), ("backward_euler", 1.0, None)],
)
def test_convergence_against_radau(pulse_case, method, expected_order, err_at_env_step):
    v, dt, ref = pulse_case
    subs = (4, 8) if method != "backward_euler" else (8, 16)
    errs = [rel_rms(integrator_run(v, dt, s, method), ref) for s in subs]
    order = np.log(errs[0] / errs[1]) / np.log(2)
    assert order == pytest.approx(expected_order, abs=0.35), errs
    if err_at_env_step is not None:  # the environment's default: 20 us control step, 2 substeps
        assert rel_rms(integrator_run(v, dt, 2, method), ref) < err_at_env_step


@pytest.mark.parametrize(
    "method, damped", [("trbdf2", True), ("ros2", True), ("backward_euler", True), ("crank_nicolson", False)]
)
def test_l_stability_damps_the_fast_fluid_mode(method, damped):
    """The piston's velocity relaxes in c_p/m_p ~ 1.8e6 1/s (the fastest mode, ~0.6 us);
    at a 20 us step an L-stable method removes a velocity kick, Crank-Nicolson (A- but not
    L-stable) rings it back with the sign flipped."""
    plant = get_plant(None)
    op = plant.operating_point(0.0, n=1)
    x = plant.rest_state(op)
    x[:, V1] += 1e-3  # [m/s]
    y = step(plant, op, x, np.zeros(1), np.zeros(1), 2e-5, method)
    ratio = y[0, V1] / 1e-3
    if damped:
        assert abs(ratio) < 0.15  # TR-BDF2: R(-35) = -0.106 exactly, R -> 0 like 1/z
    else:
        assert ratio < -0.5  # sign flip, barely damped
