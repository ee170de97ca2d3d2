"""The jet's flow as the tracked output (issue 24, item 2): the output maps of
physics/valve.py, their inverses, the env keyword ``valve_output`` on every path (functional,
fused, scalar, vector, NumPy backend) and the controllers' inverse valve law."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from piezohyd_gym.agents.controllers.base import ObservationReader, working_point_m
from piezohyd_gym.envs import functional as F
from piezohyd_gym.envs.compiled import stepper as fused
from piezohyd_gym.envs.config import EnvConfig
from piezohyd_gym.envs.piezo_env import PiezoHydraulicEnv
from piezohyd_gym.envs.vector_env import PiezoHydraulicVectorEnv
from piezohyd_gym.physics import core
from piezohyd_gym.physics import valve as V
from piezohyd_gym.physics.choices import VALVE_OUTPUT

D = V.DEFAULT_JET_DIAMETER_M
ATM = 101325.0
OUTPUTS = VALVE_OUTPUT.values
SUPPLIES = (0.0, 1.0, 50e3, 200e3, 207e3, 690e3, 1.2e6, 2e6)


def _output(kind, gap, ambient=0.0):
    return V.ValveOutput(kind=kind, jet_diameter_m=D).opening(-np.asarray(gap, float), 0.0, ambient)


# ------------------------------------------------------------------------ the maps
@pytest.mark.parametrize("ambient", SUPPLIES)
@pytest.mark.parametrize("kind", OUTPUTS)
def test_endpoints_and_clipping(kind, ambient):
    g = np.array([-1e-4, -1e-9, 0.0, 0.25 * D, 0.25 * D * (1 + 1e-12), 0.3 * D, 1e-2])
    y = _output(kind, g, np.full(g.shape, ambient))
    assert y.tolist() == [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]
    assert math.isnan(_output(kind, np.array([np.nan]), np.array([ambient]))[0])


@pytest.mark.parametrize("ambient", SUPPLIES + (-50e3,))
@pytest.mark.parametrize("kind", OUTPUTS)
def test_monotone_and_continuous_in_the_gap(kind, ambient):
    g = np.linspace(-0.02 * D, 0.3 * D, 20001)
    y = _output(kind, g, np.full(g.shape, ambient))
    dy = np.diff(y)
    assert (dy >= 0.0).all(), f"{kind} at {ambient} Pa falls by {dy.min()}"
    # continuous (Lipschitz in o = 4 g / d: no jump, at the choke points either)
    do = 4.0 * (g[1] - g[0]) / D
    assert dy.max() / do < 2.0, dy.max() / do
    band = (g > 0) & (g < 0.24 * D)
    assert 0.0 < y[band].min() and y[band].max() < 1.0


def test_geometric_is_the_v0_opening_to_the_bit():
    rng = np.random.default_rng(0)
    disp = rng.uniform(0.8e-3, 1.1e-3, 1000)
    gap = rng.uniform(0.9e-3, 1.1e-3, 1000)
    a = V.ValveOutput("geometric", D).opening(disp, gap, rng.uniform(0, 1e6, 1000))
    assert np.array_equal(a, V.valve_opening(disp, D, gap))


def test_flow_area_is_the_series_effective_area():
    g = np.linspace(0.0, 0.25 * D, 101)
    o = 4 * g / D
    a_c, a_o = np.pi * D * g, np.pi * D**2 / 4  # curtain, orifice
    with np.errstate(divide="ignore"):
        a_eff = np.where(g > 0, 1.0 / np.sqrt(1.0 / a_c**2 + 1.0 / a_o**2), 0.0)
    np.testing.assert_allclose(V.effective_area_m2(g, D), a_eff, rtol=1e-14, atol=0.0)
    np.testing.assert_allclose(V.flow_area_output(g, D), a_eff / (a_o / math.sqrt(2)), rtol=1e-14, atol=1e-300)
    np.testing.assert_allclose(V.flow_area_output(g, D), math.sqrt(2) * o / np.sqrt(1 + o * o), rtol=1e-15)


def _psi(pi):
    """ISO 6358 / textbook flow function of an isentropic nozzle (gamma = 1.4), choked below b."""
    gam = 1.4
    b = (2 / (gam + 1)) ** (gam / (gam - 1))
    pi = max(pi, b)
    return math.sqrt(2 * gam / (gam - 1) * (pi ** (2 / gam) - pi ** ((gam + 1) / gam)))


def _direct_mass_flow(gap, ambient, temp=293.15, exit_pa=0.0):
    """The series pair solved directly: the intermediate pressure by brentq on the textbook law."""
    p0, pe = ambient + ATM, exit_pa + ATM
    a1, a2 = np.pi * D * gap, np.pi * D**2 / 4
    k = 1.0 / math.sqrt(V.R_AIR_J_PER_KG_K * temp)
    f = lambda pm: a1 * p0 * _psi(pm / p0) * k - a2 * pm * _psi(pe / pm) * k  # noqa: E731
    pm = brentq(f, pe, p0, xtol=1e-14, rtol=1e-15)
    return a2 * pm * _psi(pe / pm) * k


@pytest.mark.parametrize("ambient", (1e3, 50e3, 100e3, 207e3, 690e3, 1.2e6))
def test_mass_flow_against_a_direct_series_solution(ambient):
    for o in (0.01, 0.1, 0.3, 0.5, 0.8, 1.0, 1.7, 5.0):
        g = o * D / 4
        want = _direct_mass_flow(g, ambient)
        got = float(V.mass_flow_kg_s(g, D, ambient))
        assert got == pytest.approx(want, rel=1e-9), (o, ambient)
    # the temperature scales it by 1 / sqrt(T)
    assert float(V.mass_flow_kg_s(D / 8, D, 3e5, supply_temperature_k=4 * 293.15)) == pytest.approx(
        0.5 * float(V.mass_flow_kg_s(D / 8, D, 3e5)), rel=1e-14
    )


def test_mass_flow_limits():
    # a wide-open curtain leaves the orifice alone: choked at 600 kPa (p_e / p_0 = 0.14)
    p0 = 600e3 + ATM
    alone = np.pi * D**2 / 4 * p0 * _psi(ATM / p0) / math.sqrt(287.0 * 293.15)
    assert float(V.mass_flow_kg_s(1e3 * D, D, 600e3)) == pytest.approx(alone, rel=1e-6)
    # the incompressible limit: A_eff sqrt(2 rho dp) as dp -> 0
    for dp, tol in ((10.0, 1e-4), (1e-3, 1e-8)):
        rho = (ATM + dp) / (287.0 * 293.15)
        want = float(V.effective_area_m2(D / 8, D)) * math.sqrt(2 * rho * dp)
        assert float(V.mass_flow_kg_s(D / 8, D, dp)) == pytest.approx(want, rel=tol)
    assert float(V.mass_flow_kg_s(D / 8, D, 0.0)) == 0.0
    assert float(V.mass_flow_kg_s(D / 8, D, -20e3)) < 0.0  # reversed
    with pytest.raises(ValueError, match="supply_temperature_k"):
        V.mass_flow_kg_s(D / 8, D, 1e5, supply_temperature_k=0.0)


def test_mass_flow_output_tends_to_the_flow_area_at_zero_pressure_difference():
    g = np.linspace(0.0, 0.25 * D, 401)
    fa = V.flow_area_output(g, D)
    np.testing.assert_allclose(V.mass_flow_output(g, D, 0.0), fa, rtol=0, atol=1e-15)
    prev = 0.0
    for dp in (1e-9, 1e-6, 1e-3, 1.0, 100.0):  # continuous onto the limit (error O(dp / p))
        err = np.abs(V.mass_flow_output(g, D, dp) - fa).max()
        assert err <= 10 * dp / ATM + 1e-15 and err >= prev
        prev = err
    assert np.abs(V.mass_flow_output(g, D, 200e3) - fa).max() > 1e-2  # and compressibility shows


def test_choke_point_is_continuous():
    """psi^2 joins its choked value with zero slope; the series terms across a choke."""
    k = V.flow_constants(np.array([690e3]))
    q, b7, pcq = k.q[0], k.b7[0], k.pcq[0]
    w_star = (1.0 - b7 / V.T_CRIT) / q  # t1 = T_CRIT: the curtain chokes below this w
    w = w_star + np.array([-1e-9, -1e-12, 1e-12, 1e-9])
    a, _ = V.series_terms(w, q, b7, pcq)
    assert np.abs(np.diff(a)).max() <= 1e-8 * a.max()
    t = V.T_CRIT * (1 + np.array([-1e-6, 1e-6]))
    psi2 = 7 * t**10 * (1 - t**2)
    # a maximum: the unchoked branch meets the choked value to second order (rel ~ 60 dt^2)
    assert (psi2 <= V.PSI2_CRIT).all() and np.allclose(psi2, V.PSI2_CRIT, rtol=1e-9, atol=0)
    assert V.CRITICAL_PRESSURE_RATIO == pytest.approx(0.528282, rel=1e-5)
    # the orifice alone chokes at P0 = p_e / b - p_e: the dimensional flow is continuous there
    p_choke = ATM / V.CRITICAL_PRESSURE_RATIO - ATM
    m = V.mass_flow_kg_s(1e3 * D, D, p_choke * (1 + np.array([-1e-9, 1e-9])))
    assert abs(m[1] - m[0]) <= 1e-8 * m[0]


@pytest.mark.parametrize("ambient", SUPPLIES + (-50e3,))
@pytest.mark.parametrize("kind", OUTPUTS)
def test_inverse_maps(kind, ambient):
    out = V.ValveOutput(kind, D)
    y = np.linspace(0.0, 1.0, 201)
    g = out.gap(y, ambient)
    assert g[0] == 0.0 and g[-1] == pytest.approx(D / 4, rel=1e-15)
    assert (np.diff(g) > 0).all()
    np.testing.assert_allclose(out.opening(-g, 0.0, np.full(g.shape, ambient)), y, rtol=0, atol=1e-12)
    assert out.gap(np.array([-0.5, 1.5]), ambient).tolist() == [0.0, pytest.approx(D / 4, rel=1e-15)]


def test_where_the_maps_reach_half_and_nine_tenths():
    """The documented table's flow-area row (docs/design/jet-flow.md)."""
    o = 4.0 * V.flow_area_gap(np.array([0.5, 0.9]), D) / D
    np.testing.assert_allclose(o, [1 / math.sqrt(7), 0.9 / math.sqrt(2 - 0.81)], rtol=1e-15)


# ------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("bad", ["mass", "Geometric", 1, None])
def test_unknown_output_names_the_keyword_and_the_values(bad):
    msg = r"valve_output must be one of \('geometric', 'flow_area', 'mass_flow'\)"
    with pytest.raises(ValueError, match=msg):
        EnvConfig(valve_output=bad)
    with pytest.raises(ValueError, match=msg):
        V.ValveOutput(kind=bad)
    with pytest.raises(ValueError, match=msg):
        PiezoHydraulicEnv(valve_output=bad)


def test_fingerprint_is_neutral_at_geometric():
    assert EnvConfig(valve_output="geometric").fingerprint() == EnvConfig().fingerprint()
    assert EnvConfig(valve_output="flow_area").fingerprint() != EnvConfig().fingerprint()


# ---------------------------------------------------------------------------- the env
def _rollout(stepper_a, stepper_b, params, steps, seed):
    """Step two steppers with the same actions, resetting ended rows alike; compare everything."""
    n = params.n
    rngs = [np.random.default_rng(seed + i) for i in range(n)]
    s = F.initial(rngs, params)
    stepper_a.load(s)
    stepper_b.load(s)
    act = np.random.default_rng(seed)
    inside = 0
    for _ in range(steps):
        a = act.uniform(-1.6, 1.6, n)
        oa, ra, ta, tra, ia = stepper_a.step(a)
        ob, rb, tb, trb, ib = stepper_b.step(a)
        yield oa, ob, ra, rb, ta, tb, tra, trb, ia, ib
        inside += int(((ia["opening"] > 0) & (ia["opening"] < 1)).sum())
        ended = ta | tra
        if ended.any():
            s = F.reset_rows(stepper_a.state, ended, rngs, params)
            stepper_a.load(s)
            stepper_b.load(s)
    assert inside > 20, "the rollout must cross the valve's band"


pytestmark_numba = pytest.mark.skipif(fused.fused_supported(F.make_params(EnvConfig())) is not None, reason="numba")


@pytestmark_numba
@pytest.mark.parametrize("n", [1, 5])
@pytest.mark.parametrize("kind", OUTPUTS)
def test_fused_step_equals_functional_for_each_output(kind, n):
    cfg = EnvConfig(valve_output=kind, max_episode_steps=90, max_pressure_pa=1.2e6, ambient_range=(0.0, 1.2e6))
    p = F.make_params(cfg, n)
    for oa, ob, ra, rb, ta, tb, tra, trb, ia, ib in _rollout(
        fused.FunctionalStepper(p), fused.FusedStepper(p), p, 400, 3
    ):
        assert np.array_equal(oa, ob) and np.array_equal(ra, rb)
        assert np.array_equal(ta, tb) and np.array_equal(tra, trb)
        for k in ("opening", "tracking_error", "target", "displacement"):
            assert np.array_equal(ia[k], ib[k], equal_nan=True), k
        # the tracked output is what the observation shows and the reward tracks
        assert np.array_equal(oa[:, 1], ia["opening"].astype(np.float32))
        want = V.ValveOutput(kind, cfg.jet_diameter_m).opening(
            ia["displacement"], cfg.seat_gap_m, ia["ambient_pressure"]
        )
        assert np.array_equal(ia["opening"], want)


@pytest.mark.parametrize("kind", OUTPUTS)
def test_envs_on_the_numpy_backend(kind, monkeypatch):
    """Scalar and vector env on the NumPy physics: info, observation and reward carry the output."""
    monkeypatch.setattr(core, "BACKEND", "numpy")
    kw = dict(valve_output=kind, max_episode_steps=60, ambient_pressure=400e3)
    env = PiezoHydraulicEnv(**kw)
    env.reset(seed=1)
    assert not env._stepper.fused
    venv = PiezoHydraulicVectorEnv(num_envs=3, **kw)
    venv.reset(seed=1)
    out = V.ValveOutput(kind, D)
    rng = np.random.default_rng(0)
    seen = []
    obs = np.ones(2)
    for _ in range(60):  # a noisy proportional loop on the observed output: it stays in the band
        obs, r, *_, info = env.step(np.array([2.0 * (obs[1] - 0.5) + rng.uniform(-0.3, 0.3)], np.float32))
        assert info["opening"] == float(out.opening(np.array([info["displacement"]]), 1e-3, np.array([400e3]))[0])
        assert obs[1] == np.float32(info["opening"])
        assert r == pytest.approx(-((info["opening"] - info["target"]) ** 2), abs=0.011)
        seen.append(info["opening"])
        vobs, vr, *_, vinfo = venv.step(rng.uniform(-1, 1, (3, 1)).astype(np.float32))
        np.testing.assert_array_equal(vinfo["opening"], out.opening(vinfo["displacement"], 1e-3, np.full(3, 400e3)))
        np.testing.assert_array_equal(vobs[:, 1], vinfo["opening"].astype(np.float32))
    assert len(set(seen)) > 10


@pytestmark_numba
def test_scalar_and_vector_env_fused_run_each_output():
    for kind in OUTPUTS:
        env = PiezoHydraulicEnv(valve_output=kind, ambient_pressure=690e3, max_episode_steps=40)
        env.reset(seed=0)
        assert env._stepper.fused
        for _ in range(40):
            _, _, _, _, info = env.step(np.array([0.8], np.float32))
        assert 0.0 <= info["opening"] <= 1.0


# ---------------------------------------------------------------------- controllers
def test_controllers_read_the_configured_inverse():
    geo = EnvConfig()
    assert working_point_m(geo) == geo.seat_gap_m - geo.jet_diameter_m / 8  # the v0 bits
    r = ObservationReader(geo)
    o = np.linspace(-0.2, 1.2, 57)
    x_old = geo.seat_gap_m - np.clip(o, 0, 1) * geo.jet_diameter_m / 4.0
    x_old = np.where(np.clip(o, 0, 1) >= 1.0, x_old - 20e-6, x_old)
    x_old = np.where(np.clip(o, 0, 1) <= 0.0, x_old + 20e-6, x_old)
    assert np.array_equal(r.desired_displacement(o), x_old)
    for kind in ("flow_area", "mass_flow"):
        cfg = EnvConfig(valve_output=kind)
        rd = ObservationReader(cfg)
        y = np.linspace(0.05, 0.95, 19)
        x = rd.desired_displacement(y)  # at the nominal ambient (207 kPa)
        back = F.make_output(cfg).opening(x, cfg.seat_gap_m, np.full(y.shape, 207e3))
        np.testing.assert_allclose(back, y, atol=1e-12)
        # the working point: the half-open valve of this map (nearer the seat than d / 8: the map rises faster)
        x0 = working_point_m(cfg)
        assert F.make_output(cfg).opening(np.array([x0]), cfg.seat_gap_m, np.array([207e3]))[0] == pytest.approx(0.5)
        assert x0 > working_point_m(geo)


def test_oracle_plans_on_the_configured_output():
    """The oracle's planning cost reads the flow-area map: it still beats the tuned FF+PI clearly."""
    from piezohyd_gym.agents.controllers import FeedforwardPI
    from piezohyd_gym.agents.controllers.oracle import OracleMPC
    from piezohyd_gym.agents.evaluation.rollout import make_eval_env, rollout

    env = make_eval_env(2, {"max_episode_steps": 150, "valve_output": "flow_area"})
    oracle = OracleMPC(env, horizon=15, iterations=2)
    # inside the band its continuation is the map itself; outside, continued with slope 1 in o
    disp = np.array([0.85e-3, 0.93e-3, 0.97e-3, 1.01e-3])
    lin = oracle._output.unclipped(disp, 1e-3)
    o = 4 * (1e-3 - disp) / D
    np.testing.assert_allclose(lin[1:3], V.flow_area_output(1e-3 - disp[1:3]))
    assert lin[0] == pytest.approx(1 + o[0] - 1) and lin[3] == pytest.approx(o[3])
    ro_pi = rollout(FeedforwardPI.from_env_config(env.unwrapped.config), 2, 5000, env=env)
    ro_or = rollout(oracle, 2, 5000, env=env)
    assert ro_or.rmse() < 0.8 * ro_pi.rmse()


@pytestmark_numba
@pytest.mark.parametrize("kind", ["flow_area", "mass_flow"])
def test_fused_threaded_step_gives_the_serial_bits(kind, monkeypatch):
    from piezohyd_gym.physics.compiled import driver

    cfg = EnvConfig(valve_output=kind, ambient_range=(0.0, 1.2e6))
    p = F.make_params(cfg, 9)
    serial, threaded = fused.FusedStepper(p), fused.FusedStepper(p)
    s = F.initial([np.random.default_rng(i) for i in range(9)], p)
    serial.load(s)
    threaded.load(s)
    rng = np.random.default_rng(5)
    inside = 0
    for _ in range(120):
        a = rng.uniform(-1.2, 1.2, 9)
        monkeypatch.setattr(driver, "PARALLEL_MIN_N", 1 << 40)
        oa, ra, *_, ia = serial.step(a)
        monkeypatch.setattr(driver, "PARALLEL_MIN_N", 1)
        ob, rb, *_, ib = threaded.step(a)
        assert np.array_equal(oa, ob) and np.array_equal(ra, rb)
        assert np.array_equal(ia["opening"], ib["opening"], equal_nan=True)
        inside += int(((ia["opening"] > 0) & (ia["opening"] < 1)).sum())
    assert inside > 20
