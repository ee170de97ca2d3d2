"""The strong classical baselines: references, inverse-hysteresis feedforward + PI, disturbance
observer, their model pieces, the tuned-gains file and the tuning command."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import piezohyd_gym  # noqa: F401
import piezohyd_gym.agents.controllers as ctl
from piezohyd_gym.agents.controllers import NOMINAL_AMBIENT_PA
from piezohyd_gym.agents.evaluation.protocol import Controller
from piezohyd_gym.envs.config import EnvConfig
from piezohyd_gym.envs.targets import PulseTrain, pulse_train_samples


def _track(make, target, steps: int = 600, ambient: float = NOMINAL_AMBIENT_PA, n: int = 1):
    """Run ``make(config)`` on the native vector env with a fixed target; (errors (T, n), voltages (T, n))."""
    # one step more than we run: the last step would autoreset and report the new episode's info
    env = gym.make_vec("PiezoHydraulic-v0", num_envs=n, ambient_pressure=ambient, max_episode_steps=steps + 1)
    cfg = env.unwrapped.config
    ctrl = make(cfg)
    obs, _ = env.reset(seed=0, options={"target": target})
    state, errs, volts = None, [], []
    for k in range(steps):
        a, state = ctrl.predict(obs, state, np.full(n, k == 0))
        assert a.shape == (n, 1) and a.dtype == np.float32
        obs, _, term, _, info = env.step(a)
        assert not term.any()
        errs.append(info["tracking_error"].copy())
        volts.append(info["voltage"].copy())
    return np.array(errs), np.array(volts)


def _pulse_100hz(cfg: EnvConfig) -> np.ndarray:
    """100 Hz, duty 0.5, openings 0.3 <-> 0.7, raised-cosine edges of a tenth of the period."""
    return pulse_train_samples(PulseTrain(100.0, 0.5, 0.3, 0.7, 0.1, 0.0), cfg.n_target_samples, cfg.dt)


def _settled(e: np.ndarray, start: int = 100) -> float:
    return float(np.sqrt(np.mean(e[start:] ** 2)))


# ------------------------------------------------------------------- tracking bounds
# settled RMSE (after the first 2 ms) on a 100 Hz pulse train 0.3 <-> 0.7 at 207 kPa, tuned gains
# (configs/classical.toml); measured values in the comments, the bounds leave 2.5x room
TRACKING_BOUNDS = {
    "feedforward_pi": 0.02,  # measured 0.0080
    "inverse_ff_pi": 0.01,  # measured 0.0039
    "inverse_ff_dob": 0.01,  # measured 0.0043
}


@pytest.mark.parametrize("name", sorted(TRACKING_BOUNDS))
def test_tuned_controller_tracks_a_100hz_pulse_train_on_the_nominal_plant(name):
    cls = {
        "feedforward_pi": ctl.FeedforwardPI,
        "inverse_ff_pi": ctl.InverseFeedforwardPI,
        "inverse_ff_dob": ctl.InverseFeedforwardDOB,
    }[name]
    cfg = EnvConfig(ambient_pressure=NOMINAL_AMBIENT_PA)
    e, _ = _track(cls.from_env_config, _pulse_100hz(cfg))
    assert _settled(e) < TRACKING_BOUNDS[name]


def test_observer_removes_the_offset_of_an_off_nominal_ambient():
    """Constant 0.5 at 650 kPa: the linear feedforward (designed at 207 kPa) is off (measured 0.078
    of opening with the free-air share 0.1; 0.2+ with 0.5); the disturbance observer settles on it
    (settled RMSE < 0.01, measured 0.0005)."""
    target = np.full(1200, 0.5)
    e_ff, _ = _track(ctl.LinearFeedforward, target, steps=400, ambient=650e3)
    e_dob, _ = _track(ctl.InverseFeedforwardDOB.from_env_config, target, steps=400, ambient=650e3)
    assert _settled(e_ff) > 0.05
    assert _settled(e_dob, 200) < 0.01


def test_zero_action_holds_zero_volts_and_its_error_is_the_distance_from_fully_open():
    cfg = EnvConfig()
    target = _pulse_100hz(cfg)
    e, v = _track(ctl.ZeroAction, target, steps=100)
    assert np.all(v == 0.0)
    np.testing.assert_allclose(e[:, 0], 1.0 - target[1:101])


def test_constant_voltage_ramps_at_the_full_increment_then_holds():
    e, v = _track(lambda c: ctl.ConstantVoltage(c, 455.0), np.full(400, 0.5), steps=50)
    np.testing.assert_allclose(v[:5, 0], [100, 200, 300, 400, 455])
    # the observation carries the voltage as float32: the hold is exact to its rounding (~3e-5 V)
    np.testing.assert_allclose(v[5:, 0], 455.0, atol=1e-3)


# ----------------------------------------------------------------------- model pieces
def test_hysteresis_copy_follows_the_plant_and_inverts_its_minor_loop():
    """Driven by the applied voltages, the internal hysteron copy equals the core's own state;
    the inverse gives the voltage of a wanted force from that state (ascending and descending)."""
    from piezohyd_gym.physics.core import advance, initial_state
    from piezohyd_gym.physics.model import get_plant

    cfg = EnvConfig()
    plant = get_plant(cfg.params)
    op = plant.operating_point(207e3, n=2)
    st = initial_state(plant, op)
    hm = ctl.HysteresisModel(cfg.params)
    s = hm.initial(2)
    rng = np.random.default_rng(3)
    v = np.zeros(2)
    for _ in range(60):
        v = np.clip(v + rng.uniform(-100, 100, 2), 0, 1000)
        st = advance(plant, op, st, v, cfg.dt, cfg.substeps, cfg.method)
        f, s = hm.force(v, s)
    np.testing.assert_allclose(s, st.hysterons, rtol=0, atol=1e-6)
    np.testing.assert_allclose(f, st.force_n, rtol=1e-9)
    want = st.force_n + np.array([900.0, -700.0])  # one above (switching), one below (reversible)
    v_inv = hm.inverse(want, s, np.zeros(2), np.full(2, 1000.0))
    np.testing.assert_allclose(hm.force(v_inv, s)[0], want, atol=0.1)


def test_static_map_round_trips_and_reads_the_ambient():
    cfg = EnvConfig()
    sm = ctl.StaticMap.from_params(cfg.params, ctl.InverseFeedforwardDOB.AMBIENT_GRID_PA)
    amb = np.array([0.0, 207e3, 500e3, 690e3])
    x = np.array([0.90e-3, 0.95e-3, 0.98e-3, 1.0e-3])
    f = sm.force_for(x, amb)
    np.testing.assert_allclose(sm.displacement(f, amb), x, atol=2e-8)
    np.testing.assert_allclose(sm.ambient_for(x, f), amb, atol=3e3)
    # more ambient pressure, stiffer oil: more displacement for the same force
    assert np.all(np.diff(sm.displacement(np.full(4, 11e3), amb)) > 0)


def test_preview_inverse_keeps_the_static_gain_and_the_shapers_sum_to_one():
    cfg = EnvConfig()
    fir = ctl.PreviewInverse.design(cfg)
    assert sum(fir.coef) == pytest.approx(1.0, abs=1e-6)
    assert min(fir.taps) == -16 and max(fir.taps) == cfg.preview_horizon
    f, zeta = ctl.dominant_mode(cfg.params, cfg.seat_gap_m - cfg.jet_diameter_m / 8)
    assert 3e3 < f < 5e3 and 0.05 < zeta < 0.2
    for kind in ("zv", "zvd"):
        sh = ctl.InputShaper.design(kind, f, zeta, cfg.dt)
        assert sum(sh.amplitudes) == pytest.approx(1.0)
        assert sh.delays_steps[1] == pytest.approx(0.5 / (f * np.sqrt(1 - zeta**2)) / cfg.dt)


def test_new_controllers_are_batched_and_reset_rows_at_episode_start():
    cfg = EnvConfig()
    env = gym.make_vec("PiezoHydraulic-v0", num_envs=3, max_episode_steps=50)
    for cls in (ctl.InverseFeedforwardPI, ctl.InverseFeedforwardDOB):
        ctrl = cls(cfg)
        assert isinstance(ctrl, Controller)
        obs, _ = env.reset(seed=1)
        state = None
        for k in range(30):
            a, state = ctrl.predict(obs, state, np.full(3, k == 0))
            obs, *_ = env.step(a)
        # restarting row 0 from a fresh observation gives the same action as a fresh controller
        obs0, _ = env.reset(seed=1)
        a_mixed, _ = ctrl.predict(obs0, state, np.array([True, False, False]))
        a_fresh, _ = ctrl.predict(obs0, None, np.ones(3, bool))
        assert a_mixed[0, 0] == pytest.approx(a_fresh[0, 0], abs=1e-6)
        with pytest.raises(ValueError, match=r"observation must have shape \(17,\)"):
            ctrl.predict(np.zeros((2, 5)))


# ----------------------------------------------------------------- gains + benchmark
def test_shipped_gains_file_has_every_tuned_controller_and_from_env_config_uses_it():
    gains = ctl.load_gains()
    assert {"constant_voltage", "feedforward_pi", "inverse_ff_pi", "inverse_ff_dob"} <= set(gains)
    cfg = EnvConfig()
    assert ctl.ConstantVoltage.from_env_config(cfg).voltage_v == gains["constant_voltage"]["voltage_v"]
    assert ctl.FeedforwardPI.from_env_config(cfg).kp_loop == gains["feedforward_pi"]["kp_loop"]
    dob = ctl.InverseFeedforwardDOB.from_env_config(cfg, f_observer_hz=123.0)  # keywords win over the file
    assert dob.f_observer_hz == 123.0


def test_benchmark_runs_every_classical_row(monkeypatch, tmp_path):
    from piezohyd_gym.agents.benchmark.run import classical_controllers

    monkeypatch.chdir(tmp_path)  # no ./results/oracle here: no oracle row
    names = list(classical_controllers(EnvConfig()))
    assert names == [
        "zero_action",
        "constant_voltage",
        "feedforward",
        "feedforward_pi",
        "inverse_ff_pi",
        "inverse_ff_dob",
    ]


def test_tuning_command_runs_a_tiny_study_and_writes_its_file(tmp_path):
    from piezohyd_gym.agents.controllers import gains as tuning
    from piezohyd_gym.cli.main import main as piezohyd

    out = tmp_path / "gains.toml"
    assert (
        piezohyd(
            [
                "gains",
                "--controllers",
                "feedforward_pi",
                "inverse_ff_dob",
                "--trials",
                "2",
                "--episodes",
                "2",
                "--steps",
                "150",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    g = ctl.load_gains(out)
    assert set(g) == {"feedforward_pi", "inverse_ff_dob"}
    assert g["inverse_ff_dob"]["tuning_rmse_settled"] < 0.5
    ctl.InverseFeedforwardDOB.from_env_config(EnvConfig(), gains=g["inverse_ff_dob"])  # the file builds controllers
    text = out.read_text()
    assert "--trials 2" in text and "seeds 0-1" in text
    with pytest.raises(ValueError, match="below 10000 "):
        tuning.run_tuning(["feedforward_pi"], trials=1, n_episodes=2, seed=9999, out=tmp_path / "x.toml")
