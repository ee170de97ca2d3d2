"""Valve seat (physics/valve.py): contact, supply pressure on the seat area, both backends."""

from __future__ import annotations

import numpy as np
import pytest

import piezohyd_gym as pg
from piezohyd_gym.physics import valve as st
from piezohyd_gym.physics.core import advance, initial_state
from piezohyd_gym.physics.integrators import STATE_SCALE
from piezohyd_gym.physics.model import V2, X2, Plant, load_params, rhs_jac

DT = 2e-5  # [s] env step
SUB = 2  # env substeps
T = 600
RAMP = np.clip(np.arange(T) * DT / 5e-3, 0.0, 1.0) * 1000.0  # [V] to 1000 V in 5 ms, hold


@pytest.mark.parametrize("stack", ["ferroelectric", "linear"])
@pytest.mark.parametrize("ambient", [0.0, 690e3])
def test_ramp_to_1000v_seats_with_small_penetration_and_settles(stack, ambient):
    p = load_params().replace(stack={"model": stack})
    r = pg.simulate(RAMP, DT, params=p, ambient_pressure=ambient, substeps=SUB, seat=True)
    assert r.contact_force_n.max() > 0.5  # it did seat, carrying load
    assert -r.seat_gap_m.min() < 2.0e-6  # the stated penetration budget
    hold = slice(400, None)  # 3 ms after reaching 1000 V
    on = r.contact_force_n[hold] > 0
    assert on.all()  # no chatter: the contact flag does not toggle in the hold
    v2 = np.gradient(r.diaphragm_position[hold], DT)
    assert np.abs(v2[-50:]).max() < 1e-4  # the apex is at rest on the seat
    assert np.ptp(r.contact_force_n[-50:]) < 1e-3 * r.contact_force_n[-1]


def test_closed_seat_force_balance():
    """Held closed: contact force = A_eff (P2 - P0 - P_el) + (P0 - p_exit) A_seat."""
    p = load_params()
    seat = st.SeatParams(exit_pressure_pa=20e3)
    amb = 690e3
    r = pg.simulate(RAMP, DT, params=p, ambient_pressure=amb, substeps=SUB, seat=seat)
    plant = Plant(p)
    x2 = r.diaphragm_position[-1]
    d = p.diaphragm
    from piezohyd_gym.physics import diaphragm as dia

    elastic = float(dia.area(x2, d) * (r.pressure2[-1] - amb - dia.pressure(x2, d)))
    supply = (amb - 20e3) * np.pi * seat.jet_diameter_m**2 / 4
    assert r.seat_gap_m[-1] < 0
    assert r.contact_force_n[-1] == pytest.approx(elastic + supply, rel=1e-6)
    assert supply == pytest.approx(st.supply_force(seat, amb, -1e-7)[0], rel=1e-15)
    assert plant.m_r > 0


def test_supply_force_law_is_continuous_and_c1_at_closing():
    seat = st.SeatParams()
    g = np.array([-1e-9, 0.0, 1e-12, 1e-9])
    f, df = st.supply_force(seat, 500e3, g)
    full = 500e3 * seat.area_m2
    np.testing.assert_allclose(f, full, rtol=1e-10)
    assert np.all(np.abs(df) < 1e-3 * full / 1e-6)
    # open wide: 1/(1 + o^2) with o = 4 g / d
    assert st.supply_force(seat, 500e3, 1e-3)[0] == pytest.approx(full / (1 + 100.0))


def test_contact_force_is_continuous_and_never_adhesive():
    seat = st.SeatParams()
    f0, _, _ = st.contact_force(seat, np.array([1e-12, 0.0, -1e-15]), np.array([5.0, 5.0, 5.0]))
    assert f0[0] == 0.0 and f0[1] == 0.0 and f0[2] < 1e-6
    f, _, _ = st.contact_force(seat, -1e-6, -100.0)  # fast separation: let go, not pulled
    assert f == 0.0


def test_seat_jacobian_matches_finite_differences():
    p = load_params()
    plant = Plant(p)
    seat = st.SeatParams()
    op = plant.operating_point(np.array([0.0, 690e3, 300e3]), n=3, seat=seat)
    x = plant.rest_state(op)
    # rows: in contact (deep), in contact within the damping ramp, open near closing
    x[:, X2] = op.x2_rest_m + op.variation.seat_gap_m + np.array([1e-6, 0.2e-6, -60e-6])
    x[:, V2] = np.array([0.3, 0.2, 0.1])
    f, J = rhs_jac(plant, op, x, np.zeros(3))
    for j in (X2, V2):
        e = 1e-11 if j == X2 else 1e-6  # [m], [m/s]: f is linear in v2 at a fixed x2
        xp, xm = x.copy(), x.copy()
        xp[:, j] += e
        xm[:, j] -= e
        fd = (rhs_jac(plant, op, xp, np.zeros(3), False)[0] - rhs_jac(plant, op, xm, np.zeros(3), False)[0]) / (2 * e)
        np.testing.assert_allclose(J[:, V2, j], fd[:, V2], rtol=1e-5)


def test_no_seat_is_the_old_dynamics_exactly():
    r0 = pg.simulate(RAMP[:200], DT, substeps=SUB)
    r1 = pg.simulate(RAMP[:200], DT, substeps=SUB, seat=None)
    np.testing.assert_array_equal(r0.diaphragm_position, r1.diaphragm_position)
    assert r1.seat_gap_m is None and r1.contact_force_n is None


def test_rest_state_with_a_seat_is_an_equilibrium():
    plant = Plant(load_params())
    op = plant.operating_point(np.array([0.0, 690e3]), n=2, seat=st.SeatParams(), variation={"seat_gap_m": 0.2e-3})
    f, _ = rhs_jac(plant, op, plant.rest_state(op), np.zeros(2))
    assert np.abs(f[:, V2]).max() < 1e-6
    assert op.x2_rest_m[1] != plant.operating_point(690e3, n=1).x2_rest_m[0]  # the supply force moved it


@pytest.mark.slow
@pytest.mark.parametrize("coarse", [True, False])
@pytest.mark.parametrize("stack", ["ferroelectric", "linear"])
def test_numba_matches_numpy_through_contact_episodes(stack, coarse):
    pytest.importorskip("numba")
    p = load_params().replace(stack={"model": stack})
    plant = Plant(p)
    op = plant.operating_point(
        np.array([0.0, 690e3, 300e3]),
        n=3,
        seat=st.SeatParams(coarse_try=coarse),
        variation={"seat_gap_m": np.array([1e-3, 0.6e-3, 0.3e-3]), "damping_scale": np.array([1.0, 2.0, 0.5])},
    )
    a = b = initial_state(plant, op)
    seated = np.zeros(3, bool)
    v = np.where((np.arange(350) // 70) % 2 == 0, 1000.0, 100.0)
    v[:100] = np.linspace(0, 1000, 100)
    for vk in v:
        a = advance(plant, op, a, np.full(3, vk), DT, SUB, backend="numpy")
        b = advance(plant, op, b, np.full(3, vk), DT, SUB, backend="numba")
        assert np.all(np.abs(b.x - a.x) <= 1e-9 * (np.abs(a.x) + STATE_SCALE))
        seated |= (op.variation.seat_gap_m - (a.x[:, X2] - op.x2_rest_m)) < 0
    assert seated.all()


def test_contact_regime_pieces():
    s = st.SeatParams()
    db = s.damping_ramp_m
    gap = np.array([1e-6, 0.0, -0.5 * db, -2 * db, -0.5 * db, -2 * db, np.nan])
    v2 = np.array([0.0, 1.0, 0.0, 0.0, -1.0, -1.0, 0.0])
    assert st.contact_regime(s, gap, v2).tolist() == [
        st.FREE,
        st.FREE,
        st.RAMP,
        st.FULL,
        st.CLIPPED,
        st.CLIPPED,
        st.FREE,
    ]
    # the regime is where contact_force is on, and where its Jacobian is smooth
    fc, _, _ = st.contact_force(s, gap, v2)
    reg = st.contact_regime(s, gap, v2)
    assert np.array_equal(fc > 0, (reg == st.RAMP) | (reg == st.FULL))


@pytest.mark.slow
def test_coarse_step_in_contact_is_both_kept_and_refused_and_close_to_refined():
    """Through seat/unseat episodes the one-step try of a seated row is kept (held closed)
    and refused (release, ramp crossings); the result (receding rows' tries included)
    stays close to refining every substep at the seat."""
    from piezohyd_gym.physics.core import seat_regime
    from piezohyd_gym.physics.integrators import step

    plant = Plant(load_params())
    seats = {c: st.SeatParams(coarse_try=c) for c in (True, False)}
    ops = {c: plant.operating_point(np.array([0.0, 690e3]), n=2, seat=s) for c, s in seats.items()}
    states = {c: initial_state(plant, o) for c, o in ops.items()}
    v = np.where((np.arange(400) // 80) % 2 == 0, 1000.0, 100.0)
    v[:100] = np.linspace(0, 1000, 100)
    kept = refused = 0
    dx = 0.0
    op = ops[True]
    for vk in v:
        x = states[True].x
        reg = seat_regime(op, x)
        on = (reg == st.RAMP) | (reg == st.FULL)
        if on.any():  # the first substep's try, as core.advance makes it (force held: the test's proxy)
            f = states[True].force_n[on]
            xs = step(plant, op.take(on), x[on], f, f, DT / SUB)
            same = seat_regime(op.take(on), xs) == reg[on]
            kept += int(same.sum())
            refused += int((~same).sum())
        for c in states:
            states[c] = advance(plant, ops[c], states[c], np.full(2, vk), DT, SUB, backend="numpy")
        dx = max(dx, np.max(np.abs(states[True].x[:, X2] - states[False].x[:, X2])))
    print(f"kept {kept}, refused {refused}, largest displacement difference {dx:.2e} m")
    assert kept > 100 and refused > 0
    assert dx < 2e-6  # [m]: 0.2 % of the 1 mm gap (measured 0.7 um, in the release transients,
    #                   where the refined steps with the look-ahead Jacobian are the less accurate)


def test_seat_params_are_checked_by_name():
    with pytest.raises(ValueError, match="SeatParams.stiffness_n_per_m must be > 0"):
        st.SeatParams(stiffness_n_per_m=0.0)
    with pytest.raises(ValueError, match="SeatParams.exit_pressure_pa must be finite"):
        st.SeatParams(exit_pressure_pa=float("nan"))
    with pytest.raises(ValueError, match="SeatParams.contact_refinement"):
        st.SeatParams(contact_refinement=0)
    with pytest.raises(ValueError, match="SeatParams.coarse_try must be a bool"):
        st.SeatParams(coarse_try=1)
    with pytest.raises(ValueError, match="seat must be a SeatParams"):
        Plant(load_params()).operating_point(0.0, n=1, seat="yes")
    assert pg.SeatParams is st.SeatParams


def test_row_just_off_the_seat_and_pushed_onto_it_is_not_taken_as_receding():
    """A row that the refined steps leave a fraction of a um off the seat, momentarily
    receding but pushed back onto it, must not take the one-step try with the exact
    Jacobian (it met the contact stiffness explicitly and was thrown 70 um off: the
    contact drive at 690 kPa with contact_refinement = 8 before core.receding looked at
    the acceleration)."""
    from piezohyd_gym.studies.accuracy import ENV_DT, contact_integrator_run, contact_voltage, opening

    v = contact_voltage(quick=True)
    runs = {
        r: contact_integrator_run(v, ENV_DT, 690e3, st.SeatParams(contact_refinement=r), backend="numba")
        for r in (8, 32)
    }
    err = np.abs(opening(runs[8]["gap_m"]) - opening(runs[32]["gap_m"]))
    assert err.max() < 0.02


def _count_row_steps(monkeypatch):
    """Patch core.step to count (integrator calls x rows) by step size; returns the counter."""
    import piezohyd_gym.physics.core as core

    counts = {"full": 0, "fine": 0}
    real = core.step

    def counting(plant, op, x, fa, fb, h, method="trbdf2"):
        counts["full" if h > 0.75 * DT / SUB else "fine"] += x.shape[0]
        return real(plant, op, x, fa, fb, h, method)

    monkeypatch.setattr(core, "step", counting)
    return counts


@pytest.mark.slow
def test_the_one_step_try_is_taken_and_saves_the_refined_steps(monkeypatch):
    """core.advance's own decisions, counted: with coarse_try a row held on the seat takes one
    integrator step per substep, without it contact_refinement (16) finer ones."""
    plant = Plant(load_params())
    v = np.concatenate([np.linspace(0.0, 1000.0, 100), np.full(150, 1000.0)])  # seat, then hold
    fine = {}
    for c in (True, False):
        counts = _count_row_steps(monkeypatch)
        op = plant.operating_point(np.array([0.0, 690e3]), n=2, seat=st.SeatParams(coarse_try=c))
        s = initial_state(plant, op)
        for vk in v:
            s = advance(plant, op, s, np.full(2, vk), DT, SUB, backend="numpy")
        assert np.isfinite(s.x).all() and (seat_gap(op, s.x) < 0).all()  # seated at the end
        fine[c] = counts["fine"]
        monkeypatch.undo()
    # the 150-step hold alone is 2 rows x 150 x 2 substeps x 16 = 9600 fine row-steps without the try
    assert fine[False] > 9600
    assert fine[True] < 0.25 * fine[False]


def seat_gap(op, x):
    return op.variation.seat_gap_m - (x[:, X2] - op.x2_rest_m)


@pytest.mark.slow
def test_a_non_finite_try_is_refused_and_the_refined_steps_taken(monkeypatch):
    """contact_regime reads NaN as FREE, so a receding free row's try that ends NaN would
    pass the regime check: it must fall back to the finer steps (here: the try is forced to
    NaN, the result must equal refining every substep)."""
    import piezohyd_gym.physics.core as core

    plant = Plant(load_params())
    v = np.concatenate([np.linspace(0.0, 1000.0, 100), np.linspace(1000.0, 300.0, 60)])  # seat, release
    real = core.step

    def nan_full_steps(plant_, op_, x, fa, fb, h, method="trbdf2"):
        out = real(plant_, op_, x, fa, fb, h, method)
        band = st.SeatParams().jacobian_band_m  # the try of a receding row runs with the band shrunk
        near = seat_gap(op_, x) - 2.0 * h * np.maximum(x[:, V2], 0.0) < band
        if h > 0.75 * DT / SUB:
            out = np.where(near[:, None], np.nan, out)  # every try of a row at the seat fails
        return out

    runs = {}
    for c in (True, False):
        op = plant.operating_point(np.array([0.0, 690e3]), n=2, seat=st.SeatParams(coarse_try=c))
        s = initial_state(plant, op)
        if c:
            monkeypatch.setattr(core, "step", nan_full_steps)
        for vk in v:
            s = advance(plant, op, s, np.full(2, vk), DT, SUB, backend="numpy")
        monkeypatch.undo()
        runs[c] = s.x
    assert np.isfinite(runs[True]).all()
    np.testing.assert_array_equal(runs[True], runs[False])


def test_the_seat_gap_is_per_row_not_a_seat_constant():
    """The gap at rest is stored once, per row (Variation.seat_gap_m): SeatParams has no gap,
    and the nominal gap is the valve's default."""
    from dataclasses import fields

    from piezohyd_gym.physics.variation import DEFAULT_SEAT_GAP_M

    assert "gap_m" not in {f.name for f in fields(st.SeatParams)}
    with pytest.raises(TypeError, match="gap_m"):
        st.SeatParams(gap_m=0.2e-3)
    plant = Plant(load_params())
    op = plant.operating_point(
        np.array([0.0, 0.0]), n=2, seat=st.SeatParams(), variation={"seat_gap_m": [0.2e-3, 0.4e-3]}
    )
    assert op.variation.seat_gap_m.tolist() == [0.2e-3, 0.4e-3]
    assert plant.operating_point(0.0, n=1, seat=st.SeatParams()).variation.seat_gap_m[0] == DEFAULT_SEAT_GAP_M
