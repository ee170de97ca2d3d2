"""The valve seat in the env: with seat_contact=True the diaphragm stops at the seat."""

from __future__ import annotations

import numpy as np

from piezohyd_gym.envs import PiezoHydraulicEnv

#: the penetration budget of the seat contact (physics/valve.py: ~1.1 um at the largest load, under 2 um)
PENETRATION_BUDGET_M = 2e-6


def _hold_full_voltage(**kw):
    env = PiezoHydraulicEnv(ambient_pressure=0.0, max_episode_steps=400, **kw)
    env.reset(seed=0)
    disp, opening, volt = [], [], []
    for _ in range(400):
        *_, term, trunc, info = env.step(np.ones(1, np.float32))
        assert not term, info["violations"]
        disp.append(info["displacement"])
        opening.append(info["opening"])
        volt.append(info["voltage"])
    return env, np.array(disp), np.array(opening), np.array(volt)


def test_held_1000_v_stops_at_the_seat_without_chatter():
    env, disp, opening, volt = _hold_full_voltage(seat_contact=True)
    gap = env.config.seat_gap_m
    assert volt[-1] == 1000.0 and np.all(volt[10:] == 1000.0)
    assert np.max(disp - gap) <= PENETRATION_BUDGET_M  # never past the seat beyond the contact's penetration
    assert np.max(disp - gap) > 0.0  # in contact
    hold = slice(200, None)  # settled
    np.testing.assert_array_equal(opening[hold], 0.0)  # shut, no reopening (chatter)
    assert np.ptp(disp[hold]) < 0.01 * PENETRATION_BUDGET_M  # steady contact


def test_without_seat_contact_the_diaphragm_passes_the_seat():
    env, disp, opening, _ = _hold_full_voltage(seat_contact=False)
    assert np.max(disp - env.config.seat_gap_m) > 100 * PENETRATION_BUDGET_M  # the old pass-through valve
    np.testing.assert_array_equal(opening[200:], 0.0)
