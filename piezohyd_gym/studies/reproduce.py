"""Reproduction of the paper's results: ``piezohyd reproduce`` writes into ``results/``.

* ``table2_comparison.(csv|md)`` -- Table 2, paper vs model (dynamic 1 Hz runs);
* ``fig_ogden.png`` -- Ogden pressure-stretch curve of the free sphere (instability near
  1.4) with a simulated voltage ramp of the paper-form actuator snapping through, and the
  pressure-displacement laws of both kinematics;
* ``fig_stack.png`` -- stack free displacement against field, linear and ferroelectric,
  with the minor loops of 0 -> V -> 0 cycles;
* ``fig_diaphragm_vs_voltage.png`` -- diaphragm displacement against voltage, 400-1000 V, 1 Hz;
* ``fig_ambient.png`` -- 0 vs 207 vs 690 kPa ambient pressure;
* ``fig_frequency_response.png`` -- small-signal frequency response and bandwidth,
  linearised at rest and at a 500 V operating point, checked by simulated sine runs; and the
  plant with the nozzle oil's inertia (``[fluid] nozzle_inertance = "slug"``, orifice lengths
  2 / 4 / 7 mm), linearised, checked by simulated sines and against the lumped estimate;
* ``reproduce.json`` / ``reproduce.md`` -- the numbers quoted in the docs.

(Over 500 lines on purpose: one figure function per paper figure, all of one command, sharing
the runs they plot; none of them is used by the library.)
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from piezohyd_gym.physics import diaphragm as dia
from piezohyd_gym.physics import fluid as fl
from piezohyd_gym.physics.core import advance, initial_state, stack_force
from piezohyd_gym.physics.model import P1, P2, V1, X1, X2, get_plant, load_params, rhs_jac
from piezohyd_gym.physics.statics import quasi_static_peaks, stack_loop
from piezohyd_gym.simulate import simulate
from piezohyd_gym.studies.calibration import load_table2, peak_response, table2_comparison

__all__ = [
    "reproduce",
    "frequency_response",
    "ogden_landmarks",
    "bandwidth_study",
    "nozzle_inertance_estimate",
    "nozzle_inertance_study",
    "lumped_response",
    "response_metrics",
    "with_nozzle_inertance",
    "ORIFICE_LENGTHS_M",
    "PROBE_PIN_KG",
]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(fig, ax, path: Path, xlabel: str, ylabel: str, title: str) -> None:
    """Label one axis, add its legend, save the figure, close it."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)


def ogden_landmarks(p) -> dict:
    """Maximum, minimum and equal-pressure partner of the free-sphere Ogden curve."""
    lam = np.linspace(1.0001, 3.0, 200001)
    P = dia.ogden_sphere_pressure(lam, p)
    dP = np.diff(P)
    i_max = int(np.argmax(dP < 0))
    i_min = i_max + int(np.argmax(dP[i_max:] > 0))
    j = i_min + int(np.argmax(P[i_min:] >= P[i_max]))
    return {
        "lambda_max": float(lam[i_max]),
        "p_max_pa": float(P[i_max]),
        "lambda_min": float(lam[i_min]),
        "p_min_pa": float(P[i_min]),
        "lambda_partner": float(lam[j]),
    }


def _fig_ogden(results: Path, out: dict) -> None:
    plt = _plt()
    paper = load_params("paper")
    cal = load_params("calibrated")
    lm = ogden_landmarks(paper.diaphragm)
    out["ogden"] = lm
    # simulated sweep: paper-form actuator, slow voltage ramp 0 -> 1000 V over 40 ms
    dt = 2e-5
    t = np.arange(int(0.06 / dt)) * dt
    v = np.clip(t / 0.04, 0, 1) * 1000.0
    r = simulate(v, dt, params=paper, ambient_pressure=0.0)
    lam_t = 1.0 + r.diaphragm_position / paper.diaphragm.radius_m
    net_t = r.pressure2 - 0.0
    jump = np.argmax(np.diff(lam_t) > 0.002) if np.any(np.diff(lam_t) > 0.002) else None
    out["ogden"]["sweep_lambda_before_snap"] = float(lam_t[jump]) if jump is not None else None
    out["ogden"]["sweep_lambda_final"] = float(lam_t[-1])
    lam = np.linspace(1.0, 2.6, 800)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ax[0].plot(lam, dia.ogden_sphere_pressure(lam, paper.diaphragm) / 1e3, "k-", label="Ogden sphere, eq. 17 (static)")
    ax[0].plot(lam_t, net_t / 1e3, "-", color="tab:red", lw=1, alpha=0.8, label="simulated ramp 0-1000 V (paper form)")
    ax[0].plot(
        [lm["lambda_max"]],
        [lm["p_max_pa"] / 1e3],
        "o",
        color="tab:blue",
        label=f"instability: lambda {lm['lambda_max']:.3f}, {lm['p_max_pa'] / 1e3:.1f} kPa",
    )
    ax[0].plot(
        [lm["lambda_min"]],
        [lm["p_min_pa"] / 1e3],
        "s",
        color="tab:green",
        label=f"minimum: lambda {lm['lambda_min']:.3f}, {lm['p_min_pa'] / 1e3:.1f} kPa",
    )
    ax[0].axhline(paper.operating.bias_pressure_pa / 1e3, color="grey", ls=":", lw=1, label="bias 406 kPa")
    ax[0].set_xlabel("stretch lambda [-]")
    ax[0].set_ylabel("inflation pressure [kPa]")
    ax[0].set_ylim(0, 900)
    ax[0].set_title("Fig. 9: Ogden membrane, snap-through")
    ax[0].legend(fontsize=7)
    x = np.linspace(0, 3.5e-3, 700)
    ax[1].plot(x * 1e3, dia.pressure(x, paper.diaphragm) / 1e3, "k-", label="free sphere (paper), paper mu")
    ax[1].plot(
        x * 1e3,
        dia.pressure(x, cal.diaphragm) / 1e3,
        "-",
        color="tab:orange",
        label="clamped cavity (calibrated), refit mu",
    )
    ax[1].axvline(cal.diaphragm.radius_m * 1e3, color="grey", ls=":", lw=1, label="hemisphere: enters the cavity")
    ax[1].set_xlabel("diaphragm apex displacement from flat [mm]")
    ax[1].set_ylabel("pressure holding the membrane [kPa]")
    ax[1].set_ylim(0, 2000)
    ax[1].set_title("Elastic law of both kinematics")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(results / "fig_ogden.png", dpi=110)
    plt.close(fig)


def _fig_stack(results: Path, out: dict) -> None:
    plt = _plt()
    cal = load_params("calibrated")
    lin = cal.replace(stack={"model": "linear"})
    tb = load_table2()
    fig, ax = plt.subplots(figsize=(6, 4.4))
    out["stack"] = {}
    for vmax, col in zip((400, 600, 800, 1000), ("tab:blue", "tab:orange", "tab:green", "tab:red")):
        v, up, down = stack_loop(cal, vmax, 81)
        e = v / cal.stack.layer_thickness_m / 1e6
        ax.plot(np.r_[e, e[::-1]], np.r_[up, down[::-1]] * 1e6, "-", color=col, label=f"ferroelectric 0-{vmax} V")
        out["stack"][f"{vmax}V"] = {"peak_um": float(up[-1] * 1e6), "max_gap_um": float(np.max(down - up) * 1e6)}
    v = np.linspace(0, 1000, 11)
    ax.plot(
        v / cal.stack.layer_thickness_m / 1e6,
        lin.stack.force_per_volt * v / lin.stack.stiffness_n_per_m * 1e6,
        "k--",
        label="linear piezoelectric",
    )
    ax.plot(tb.voltage_v / cal.stack.layer_thickness_m / 1e6, tb.pzt_free_m * 1e6, "kD", label="Table 2 free stroke")
    _finish(
        fig,
        ax,
        results / "fig_stack.png",
        "field E [MV/m]",
        "free stack displacement [um]",
        "Fig. 6: stack displacement vs field (minor loops)",
    )


def _one_hz(params, volts, dt, ambient=0.0):
    """One period of ``V (1 - cos 2 pi t)/2`` at 1 Hz (the calibration's run)."""
    return peak_response(params, np.asarray(volts, float), dt=dt, ambient_pa=ambient)["result"]


def _fig_diaphragm(results: Path, out: dict, dt: float) -> None:
    plt = _plt()
    cal = load_params("calibrated")
    tb = load_table2()
    volts = tb.voltage_v
    r = _one_hz(cal, volts, dt)
    rl = _one_hz(cal.replace(stack={"model": "linear"}), volts, dt)
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    cols = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    out["diaphragm_1hz"] = {}
    for i, c in enumerate(cols):
        ax.plot(r.voltage[i], r.displacement[i] * 1e6, "-", color=c, label=f"ferroelectric, {volts[i]:.0f} V")
        ax.plot(rl.voltage[i], rl.displacement[i] * 1e6, ":", color=c, lw=1)
        half = r.voltage.shape[1] // 2
        # loop width: descending minus ascending branch at half amplitude
        vu, xu = r.voltage[i, :half], r.displacement[i, :half]
        vd, xd = r.voltage[i, half:][::-1], r.displacement[i, half:][::-1]
        vm = 0.5 * volts[i]
        gap = np.interp(vm, vd, xd) - np.interp(vm, vu, xu)
        gap_l = np.interp(vm, rl.voltage[i, half:][::-1], rl.displacement[i, half:][::-1]) - np.interp(
            vm, rl.voltage[i, :half], rl.displacement[i, :half]
        )
        out["diaphragm_1hz"][f"{volts[i]:.0f}V"] = {
            "peak_um": float(r.displacement[i].max() * 1e6),
            "loop_gap_at_half_um": float(gap * 1e6),
            "linear_peak_um": float(rl.displacement[i].max() * 1e6),
            "linear_loop_gap_at_half_um": float(gap_l * 1e6),
        }
    ax.plot(volts, tb.diaphragm_m * 1e6, "kD", label="Table 2 (measured peaks)")
    ax.plot([], [], "k:", label="linear stack (same set)")
    _finish(
        fig,
        ax,
        results / "fig_diaphragm_vs_voltage.png",
        "voltage [V]",
        "diaphragm displacement [um]",
        "Figs. 5/10: 1 Hz sinusoids 0 to V, calibrated model",
    )


#: free-air shares of the excess compliance scanned by the ambient study (the shipped sets use 0.5)
AIR_FRACTIONS = (0.0, 0.1, 0.25, 0.5)
#: ambient pressures of the paper's Fig. 11 and the typical microjet supply [Pa]
AMBIENTS_PA = (0.0, 207e3, 690e3)


def free_air_fraction(fluid, p_abs_pa: float | None = None) -> float:
    """Free-air volume fraction of the oil [-] that ``fluid.air_compliance_fraction`` stands for.

    The entrained-air law gives the air a compliance ``f (1/beta_ref - 1/beta_oil) (P_ref/P)^2``;
    isothermal air of volume fraction ``phi(P) = phi_ref P_ref / P`` has compliance ``phi / P``,
    so ``phi(P) = f (1/beta_ref - 1/beta_oil) P_ref^2 / P`` (``P`` absolute; default ``P_ref``).
    """
    excess = 1.0 / fluid.bulk_modulus_pa - 1.0 / fluid.oil_bulk_modulus_pa
    p_ref = fluid.reference_abs_pressure_pa
    p = p_ref if p_abs_pa is None else float(p_abs_pa)
    if fluid.bulk_modulus_model == "constant":
        return 0.0
    return float(fluid.air_compliance_fraction * excess * p_ref * p_ref / p)


def ambient_study(params, volts, dt: float, fractions=AIR_FRACTIONS, ambients=AMBIENTS_PA) -> dict:
    """Peaks and amplification of 1 Hz sinusoids at each ambient pressure, for each free-air share.

    One batched dynamic run per share (every voltage at every ambient); the bias tracks the
    ambient (``operating.bias_mode``), so with a constant bulk modulus the ambient has no effect.
    """
    volts = np.asarray(volts, float)
    tb = load_table2()
    out = {}
    for f in fractions:
        p = params.replace(fluid={"air_compliance_fraction": float(f)})
        vv = np.tile(volts, len(ambients))
        amb = np.repeat(np.asarray(ambients, float), len(volts))
        pr = peak_response(p, vv, dt=dt, ambient_pa=amb)
        peak = pr["diaphragm"].reshape(len(ambients), len(volts))
        ampl = (pr["diaphragm"] / pr["free"]).reshape(len(ambients), len(volts))
        rows = {}
        for j, a in enumerate(ambients):
            rows[f"{a / 1e3:.0f}kPa"] = {
                "peak_um": list(peak[j] * 1e6),
                "amplification": list(ampl[j]),
                "peak_change_pct": list(100.0 * (peak[j] / peak[0] - 1.0)),
                "free_air_at_rest_pct": 100.0
                * free_air_fraction(p.fluid, a + p.operating.bias_pressure_pa + p.fluid.atmospheric_pressure_pa),
            }
        err = None
        if len(volts) == len(tb.voltage_v) and np.allclose(volts, tb.voltage_v) and ambients[0] == 0.0:
            err = list(100.0 * (peak[0] / tb.diaphragm_m - 1.0))
        out[f"{f:g}"] = {
            "air_compliance_fraction": float(f),
            "free_air_at_reference_pct": 100.0 * free_air_fraction(p.fluid),
            "free_air_at_1atm_pct": 100.0 * free_air_fraction(p.fluid, p.fluid.atmospheric_pressure_pa),
            "table2_error_pct": err,
            "ambient": rows,
        }
    return {"voltage_V": list(volts), "ambient_kPa": [a / 1e3 for a in ambients], "fractions": out}


def _fig_ambient(results: Path, out: dict, dt: float) -> None:
    plt = _plt()
    cal = load_params("calibrated")
    fig, ax = plt.subplots(1, 2, figsize=(11.5, 4.4))
    out["ambient"] = {}
    for amb, ls in ((0.0, "-"), (207e3, "--"), (690e3, ":")):
        r = _one_hz(cal, [600.0, 1000.0], dt, ambient=amb)
        for i, c in enumerate(("tab:blue", "tab:red")):
            ax[0].plot(
                r.voltage[i],
                r.displacement[i] * 1e6,
                ls,
                color=c,
                label=f"{r.voltage[i].max():.0f} V, P0 = {amb / 1e3:.0f} kPa",
            )
        out["ambient"][f"{amb / 1e3:.0f}kPa"] = {
            "peak_600V_um": float(r.displacement[0].max() * 1e6),
            "peak_1000V_um": float(r.displacement[1].max() * 1e6),
            "amplification_1000V": float(
                r.displacement[1].max() / (r.stack_force[1].max() / cal.stack.stiffness_n_per_m)
            ),
        }
    ax[0].set_xlabel("voltage [V]")
    ax[0].set_ylabel("diaphragm displacement [um]")
    ax[0].set_title(f"Fig. 11: ambient pressure (calibrated set, air share {cal.fluid.air_compliance_fraction:g})")
    ax[0].legend(fontsize=7)
    study = ambient_study(cal, load_table2().voltage_v, dt)
    out["ambient_table"] = study
    v = np.array(study["voltage_V"])
    for (k, d), col in zip(study["fractions"].items(), ("k", "tab:green", "tab:orange", "tab:red")):
        for amb, ls in (("207kPa", "--"), ("690kPa", "-")):
            ax[1].plot(
                v,
                d["ambient"][amb]["peak_change_pct"],
                ls,
                marker="o",
                color=col,
                ms=4,
                label=f"air share {k} ({d['free_air_at_reference_pct']:.2f} % free air at 507 kPa abs), P0 = {amb[:-3]} kPa",
            )
    ax[1].axhline(0.0, color="grey", lw=0.8)
    _finish(
        fig,
        ax[1],
        results / "fig_ambient.png",
        "voltage [V]",
        "peak change against P0 = 0 [%]",
        "Ambient effect: all of it is the oil's free air",
    )


def _operating_state(
    params, volts: float, ambient: float = 0.0, dt: float = 2e-5, t_ramp: float = 0.02, t_hold: float = 0.03
):
    plant = get_plant(params)
    op = plant.operating_point(ambient, n=1)
    st = initial_state(plant, op)
    n_r, n_h = int(t_ramp / dt), int(t_hold / dt)
    for k in range(n_r + n_h):
        st = advance(plant, op, st, np.array([volts * min(1.0, (k + 1) / n_r)]), dt, 2)
    return plant, op, st


def _dforce_dvolt(params, st, plant, dv: float = 1.0) -> float:
    f1, _ = stack_force(plant, st.voltage_v + dv, st.hysterons, 0.0)
    return float((f1[0] - st.force_n[0]) / dv)


def _equilibrium(params, volts: float, ambient: float = 0.0):
    """Exact equilibrium of the linear-stack actuator at a held voltage: plant, operating point, state, force."""
    plant = get_plant(params)
    op = plant.operating_point(ambient, n=1)
    F = params.stack.force_per_volt * float(volts)
    x2 = float(op.x2_rest_m[0]) + float(quasi_static_peaks(params, np.array([F]), ambient)[0])
    p = ambient + float(dia.pressure(np.array(x2), params.diaphragm))
    x = plant.rest_state(op)  # no velocities, no nozzle flow (the 7th state, if the plant has it)
    x[:, X1] = (F - (p - float(op.rest_pa[0])) * plant.a_pi) / plant.k_p
    x[:, P1] = x[:, P2] = p
    x[:, X2] = x2
    return plant, op, x, np.array([F])


def frequency_response(params, volts: float, freqs_hz: np.ndarray, ambient: float = 0.0):
    """Linearised transfer function voltage -> diaphragm displacement at a DC operating point.

    Linear stack: at the exact static equilibrium (quasi-static volume balance).  HEM stack:
    at the state reached by a 20 ms ramp and a 30 ms hold, with the local force slope.
    The plant's own states: 6, or 7 with the nozzle inertance (``[fluid] nozzle_inertance``).
    """
    if params.stack.model == "linear":
        plant, op, x, F = _equilibrium(params, volts, ambient)
        _, J = rhs_jac(plant, op, x, F)
        b = np.zeros(plant.nx)
        b[V1] = params.stack.force_per_volt / plant.m_p
    else:
        plant, op, st = _operating_state(params, volts, ambient)
        _, J = rhs_jac(plant, op, st.x, st.force_n)
        b = np.zeros(plant.nx)
        b[V1] = _dforce_dvolt(params, st, plant) / plant.m_p
    eye = np.eye(plant.nx)
    H = np.array([np.linalg.solve(2j * np.pi * f * eye - J[0], b)[X2] for f in freqs_hz])
    return H


def _crossing(freqs, mag, level, i0: int, i1: int) -> float | None:
    """First frequency in ``freqs[i0:i1]`` where ``mag`` falls below ``level`` (log interpolation)."""
    below = np.nonzero(mag[i0:i1] < level)[0]
    if below.size == 0:
        return None
    i = i0 + int(below[0])
    if i == 0:
        return float(freqs[0])
    f0, f1, m0, m1 = freqs[i - 1], freqs[i], mag[i - 1], mag[i]
    a = (np.log(level) - np.log(m0)) / (np.log(m1) - np.log(m0))
    return float(np.exp(np.log(f0) + a * (np.log(f1) - np.log(f0))))


def _bandwidth(freqs, H) -> float:
    """First -3 dB crossing of ``|H|`` against its lowest-frequency value, anywhere (nan if none)."""
    mag = np.abs(H) / np.abs(H[0])
    f = _crossing(freqs, mag, 1 / np.sqrt(2), 0, len(freqs))
    return float("nan") if f is None else f


def response_metrics(freqs, H, h_dc) -> dict:
    """Resonances (local gain maxima above DC), the first one's peak over DC [dB], and the
    -3 dB points below the first resonance and above the last one."""
    mag = np.abs(H) / abs(h_dc)
    interior = np.nonzero((mag[1:-1] > mag[:-2]) & (mag[1:-1] >= mag[2:]) & (mag[1:-1] > 1.0))[0] + 1
    if interior.size == 0:
        interior = np.array([int(np.argmax(mag))])
    peaks = []
    for i in interior:
        f_res = float(freqs[i])
        if 0 < i < len(freqs) - 1:  # parabola through the three points around the maximum, in log-log
            x, y = np.log(freqs[i - 1 : i + 2]), np.log(mag[i - 1 : i + 2])
            c = np.polyfit(x - x[1], y, 2)
            if c[0] < 0:
                f_res = float(np.exp(x[1] - c[1] / (2 * c[0])))
        peaks.append({"hz": f_res, "db": float(20 * np.log10(mag[i]))})
    i0, i1 = int(interior[0]), int(interior[-1])
    level = 1 / np.sqrt(2)
    return {
        "resonance_hz": peaks[0]["hz"],
        "peak_db": peaks[0]["db"],
        "resonances": peaks,
        "minus3db_below_resonance_hz": _crossing(freqs, mag, level, 0, i0),
        "min_gain_below_resonance_db": float(20 * np.log10(mag[: i0 + 1].min())),
        "minus3db_above_resonance_hz": _crossing(freqs, mag, level, i1, len(freqs)),
        "gain_100hz_db": float(20 * np.log10(np.interp(np.log(100.0), np.log(freqs), mag))),
        "gain_1khz_db": float(20 * np.log10(np.interp(np.log(1000.0), np.log(freqs), mag))),
        "dc_gain_um_per_v": float(abs(h_dc) * 1e6),
    }


#: "DC" of the small-signal responses [Hz]: the linearisation has a zero eigenvalue (the oil's
#: mass is conserved), so the static gain is the limit of a slow sine, not a solve at 0 Hz
DC_HZ = 1e-2

#: the probe pin of the paper's experiments ("a light-weight pin (1 g)" on the diaphragm)
PROBE_PIN_KG = 1e-3


def bandwidth_study(
    freqs=None, sets=("calibrated", "paper"), masses=(0.0, PROBE_PIN_KG), operating_v=(0.0, 500.0)
) -> list[dict]:
    """Small-signal response voltage -> diaphragm of each set, probe mass and operating point.

    The stack is taken linear for the linearisation (the HEM only changes the DC gain).
    """
    freqs = np.geomspace(1.0, 2e4, 2000) if freqs is None else np.asarray(freqs, float)
    rows = []
    for name in sets:
        for m in masses:
            p = load_params(name).replace(stack={"model": "linear"}, diaphragm={"added_mass_kg": float(m)})
            for v0 in operating_v:
                H = frequency_response(p, v0, np.r_[DC_HZ, freqs])
                rows.append(
                    {
                        "set": name,
                        "added_mass_g": m * 1e3,
                        "operating_V": v0,
                        "stack_pole_hz": p.stack.stiffness_n_per_m / (2 * np.pi * p.stack.damping_n_s_per_m),
                        **response_metrics(freqs, H[1:], H[0]),
                    }
                )
    return rows


#: effective orifice lengths [m] of the nozzle-inertance study: the paper gives none (the bore
#: plus end corrections plus the converging nozzle; see FluidParams.orifice_length_m)
ORIFICE_LENGTHS_M = (2e-3, 4e-3, 7e-3)


def with_nozzle_inertance(params, orifice_length_m: float):
    """``params`` with the nozzle oil's inertia (``[fluid] nozzle_inertance = "slug"``) at this effective length [m]."""
    return params.replace(fluid={"nozzle_inertance": "slug", "orifice_length_m": float(orifice_length_m)})


def _lumped_parts(params) -> dict:
    """Compliances, resistance and areas of the lumped nozzle estimate, at the rest state (P0 = 0)."""
    f, d = params.fluid, params.diaphragm
    plant = get_plant(params)
    op = plant.operating_point(0.0, n=1)
    x2r, p_rest = float(op.x2_rest_m[0]), float(op.rest_pa[0])
    beta = float(fl.bulk_modulus(np.array(p_rest), f))
    A = float(dia.area(x2r, d))
    return {
        "C1_m3_per_pa": f.chamber1_volume_m3 / beta,
        "C2_m3_per_pa": (f.chamber2_volume_m3 + float(dia.volume(x2r, d))) / beta,
        "diaphragm_compliance_m3_per_pa": A / float(dia.dpressure(x2r, d)),
        "R_v_pa_s_per_m3": f.density_kg_per_m3 * plant.r_f,
        "effective_area_m2": A,
        "orifice_area_m2": fl.orifice_area(f),
    }


def lumped_response(params, freqs, orifice_length_m: float = 0.0, probe_mass_kg: float = 0.0):
    """(H [m/V], its static value, nozzle inertance, diaphragm inertance) of the lumped estimate.

    ``orifice_length_m`` 0: no inertance; else the plant's ``rho L / A_o`` at that effective
    length (:func:`~piezohyd_gym.physics.fluid.nozzle_inertance` of ``nozzle_inertance = "slug"``).
    ``probe_mass_kg`` replaces the set's ``added_mass_kg`` on the diaphragm.
    """
    s, d = params.stack, params.diaphragm
    k = _lumped_parts(params)
    A, C1, C2 = k["effective_area_m2"], k["C1_m3_per_pa"], k["C2_m3_per_pa"]
    K_d = 1.0 / k["diaphragm_compliance_m3_per_pa"]
    I_n = 0.0 if orifice_length_m == 0.0 else fl.nozzle_inertance(with_nozzle_inertance(params, orifice_length_m).fluid)
    M_d = (d.mass_kg - d.added_mass_kg + probe_mass_kg) / A**2
    B_d = d.damping_n_s_per_m / A**2
    jw = 2j * np.pi * np.asarray(freqs, float)
    # the stack moves the piston volume X_p (the oil barely loads the stiff stack)
    X_p = s.piston_area_m2 * s.force_per_volt / (s.stiffness_n_per_m + jw * s.damping_n_s_per_m + jw**2 * s.mass_kg)
    Z_n = k["R_v_pa_s_per_m3"] + jw * I_n  # nozzle: pressure / volume flow
    Z_d = jw * M_d + B_d + K_d / jw  # diaphragm branch
    Y2 = jw * C2 + 1.0 / Z_d  # node at the diaphragm
    Z_2 = Z_n + 1.0 / Y2  # seen from the cylinder head through the nozzle
    Q_n = (jw * X_p) * (1.0 / Z_2) / (jw * C1 + 1.0 / Z_2)  # piston flow split between C1 and the nozzle
    H = (Q_n / Y2) / Z_d / jw / A
    h_dc = s.piston_area_m2 * s.force_per_volt / s.stiffness_n_per_m / A * (1.0 / K_d) / (1.0 / K_d + C1 + C2)
    return H, h_dc, I_n, M_d


def nozzle_inertance_estimate(params, lengths_m=ORIFICE_LENGTHS_M, masses=(0.0, PROBE_PIN_KG), freqs=None) -> dict:
    """The lumped estimate of where the nozzle oil's inertance puts the resonances.

    Lumped, linear about the rest state, in volume coordinates: the stack drives the piston
    volume ``X_p = A_pi c V / (k_p + j w c_p - w^2 m_p)`` (the oil barely loads the stiff
    stack); ``C1 P1' = X_p' - Q_n``; nozzle ``I_n Q_n' = P1 - P2 - R_v Q_n`` (``I_n = 0``: the
    paper's algebraic nozzle); ``C2 P2' = Q_n - Q_d``; diaphragm ``M_d Q_d' = P2 - K_d X_d - B_d Q_d``,
    with ``C_i = V_i / beta``, ``R_v = rho R_f``, ``M_d = m_r / A^2``, ``K_d = P_el'(x2) / A``,
    ``B_d = c_r / A^2`` and ``A`` the effective area at rest.  ``I_n = rho L / A_o`` for an
    effective length ``L`` of the 2.1 mm orifice, the plant's own inertance of
    ``nozzle_inertance = "slug"``.  Both rows are checked against the plant's linearisation:
    ``I_n = 0`` by :func:`bandwidth_study`, ``I_n > 0`` by :func:`nozzle_inertance_study`.
    """
    freqs = np.geomspace(10.0, 2e4, 3000) if freqs is None else np.asarray(freqs, float)
    out = {k: float(v) for k, v in _lumped_parts(params).items()}
    out["rows"] = []
    for m in masses:
        for L in (0.0, *lengths_m):
            H, h_dc, I_n, M_d = lumped_response(params, freqs, L, m)
            out["rows"].append(
                {
                    "added_mass_g": m * 1e3,
                    "orifice_length_mm": L * 1e3,
                    "inertance_kg_per_m4": float(I_n),
                    "diaphragm_inertance_kg_per_m4": float(M_d),
                    **response_metrics(freqs, H, h_dc),
                }
            )
    return out


#: amplitude [V] of the simulated sines of the nozzle-inertance study (around 0 V, at rest)
SINE_CHECK_V = 10.0


def nozzle_inertance_study(
    params,
    lengths_m=ORIFICE_LENGTHS_M,
    masses=(0.0, PROBE_PIN_KG),
    freqs=None,
    check_lengths_m=None,
    check_ratios=(0.9, 1.0, 1.1),
) -> dict:
    """Small-signal response at rest of the plant with the nozzle oil's inertia, against the lumped estimate.

    For each probe mass and effective orifice length ``L`` (0: the paper's algebraic nozzle):
    the plant itself -- with ``[fluid] nozzle_inertance = "slug"`` the 7-state model --
    linearised at rest through its analytic Jacobian (:func:`frequency_response`, linear stack,
    P0 = 0): its resonances, the first one's peak over DC, the -3 dB point below it and the
    gain at 1 kHz (:func:`response_metrics`); next to it the lumped estimate
    (:func:`lumped_response`, the same ``rho L / A_o``) and the ratio of the first resonances.

    Without the probe pin, at the lengths ``check_lengths_m`` (``None``: all), simulated sines
    check the linearisation: the nonlinear 7-state plant driven from rest by
    ``SINE_CHECK_V sin(2 pi f t)`` at ``check_ratios`` times its first resonance
    (:func:`_sim_gains_at_rest`: one batch, on the NumPy path, >= 200 samples per period).
    """
    freqs = np.geomspace(10.0, 2e4, 3000) if freqs is None else np.asarray(freqs, float)
    lin = params.replace(stack={"model": "linear"})
    out = {k: float(v) for k, v in _lumped_parts(lin).items()}
    out["rows"] = []
    for m in masses:
        pm = lin.replace(diaphragm={"added_mass_kg": float(m)})
        for L in (0.0, *lengths_m):
            p = pm if L == 0.0 else with_nozzle_inertance(pm, L)
            H = frequency_response(p, 0.0, np.r_[DC_HZ, freqs])
            plant_m = _refine_peaks(
                response_metrics(freqs, H[1:], H[0]), lambda f, p=p: frequency_response(p, 0.0, f), H[0]
            )
            He, h_dc, I_n, M_d = lumped_response(pm, freqs, L, m)
            est = _refine_peaks(
                response_metrics(freqs, He, h_dc), lambda f, pm=pm, L=L, m=m: lumped_response(pm, f, L, m)[0], h_dc
            )
            row = {
                "added_mass_g": m * 1e3,
                "orifice_length_mm": L * 1e3,
                "inertance_kg_per_m4": float(I_n),
                "diaphragm_inertance_kg_per_m4": float(M_d),
                "plant": plant_m,
                "modes": _modes(p),
                "estimate": est,
                "first_resonance_plant_over_estimate": plant_m["resonance_hz"] / est["resonance_hz"],
            }
            if m == 0.0 and L > 0.0 and (check_lengths_m is None or L in check_lengths_m):
                fc = np.array([r * plant_m["resonance_hz"] for r in check_ratios])
                lin_gain = np.abs(frequency_response(p, 0.0, fc))
                sim_gain = _sim_gains_at_rest(p, SINE_CHECK_V, fc)
                row["sine_check"] = [
                    {"hz": float(f), "simulated_um_per_v": float(g) * 1e6, "linearised_um_per_v": float(h) * 1e6}
                    for f, g, h in zip(fc, sim_gain, lin_gain)
                ]
            out["rows"].append(row)
    return out


def _modes(params) -> list[dict]:
    """The oscillatory modes of the plant linearised at rest (linear stack, P0 = 0): natural
    frequency [Hz] and damping ratio of each, by frequency."""
    plant, op, x, F = _equilibrium(params, 0.0)
    ev = np.linalg.eigvals(rhs_jac(plant, op, x, F)[1][0])
    osc = sorted((e for e in ev if e.imag > 1e-6 * abs(e)), key=abs)
    return [{"hz": float(abs(e) / (2 * np.pi)), "damping_ratio": float(-e.real / abs(e))} for e in osc]


def _refine_peaks(metrics: dict, response, h_dc, width: float = 0.02, n: int = 801) -> dict:
    """``metrics`` with each resonance located on a fine grid (+-``width`` around it, ``n``
    points) of ``response(freqs)``: the slug leaves the membrane mode so lightly damped
    (damping ratio ~0.003, a half-power width of ~25 Hz at 4 kHz) that the study's grid
    would cut its peak."""
    peaks = []
    for pk in metrics["resonances"]:
        f = pk["hz"] * (1.0 + np.linspace(-width, width, n))
        mag = np.abs(response(f)) / abs(h_dc)
        i = int(np.argmax(mag))
        peaks.append({"hz": float(f[i]), "db": float(20 * np.log10(mag[i]))})
    return {**metrics, "resonances": peaks, "resonance_hz": peaks[0]["hz"], "peak_db": peaks[0]["db"]}


def _sim_gains_at_rest(params, amp: float, freqs, periods: int = 12, fit_periods: int = 4) -> np.ndarray:
    """Amplitude ratios [m/V] of the diaphragm's response to ``amp sin(2 pi f t)`` from rest,
    one batch row per frequency of ``freqs``.

    At least 200 samples per period of the highest frequency (2 substeps), ``periods`` periods
    of the lowest, on the NumPy path (any plant: the nozzle inertance's 7 states too); each
    row's amplitude is the least-squares sine (with offset) over its last ``fit_periods``
    periods, after the start's transient has rung down."""
    f = np.asarray(freqs, float)
    plant = get_plant(params)
    op = plant.operating_point(0.0, n=f.size)
    st = initial_state(plant, op)
    dt = 1.0 / (200.0 * f.max())
    n = int(np.ceil(periods / (f.min() * dt)))
    t = (np.arange(n) + 1) * dt
    xs = np.empty((n, f.size))
    for k in range(n):
        st = advance(plant, op, st, amp * np.sin(2 * np.pi * f * t[k]), dt, 2, backend="numpy")
        xs[k] = st.x[:, X2]
    gains = np.empty(f.size)
    for i, fi in enumerate(f):
        tail = t > t[-1] - fit_periods / fi
        w = 2 * np.pi * fi * t[tail]
        basis = np.stack([np.sin(w), np.cos(w), np.ones_like(w)], axis=1)
        c = np.linalg.lstsq(basis, xs[tail, i], rcond=None)[0]
        gains[i] = np.hypot(c[0], c[1]) / amp
    return gains


def _sim_gain(params, v0: float, amp: float, f: float) -> float:
    """Amplitude ratio [m/V] of a simulated small sine around a settled operating point."""
    plant, op, st = _operating_state(params, v0)
    dt = min(2e-5, 1.0 / (f * 200))
    n_per = int(round(1.0 / (f * dt)))
    n_tot = n_per * (6 if f >= 100 else 3)
    xs = np.empty(n_tot)
    for k in range(n_tot):
        v = v0 + amp * np.sin(2 * np.pi * f * (k + 1) * dt)
        st = advance(plant, op, st, np.array([v]), dt, 2)
        xs[k] = st.x[0, X2]
    last = xs[-n_per * 2 :]
    return float((last.max() - last.min()) / (2 * amp))


def _fig_frequency(results: Path, out: dict, quick: bool) -> None:
    plt = _plt()
    cal = load_params("calibrated")
    lin = cal.replace(stack={"model": "linear"})
    freqs = np.geomspace(1.0, 2e4, 400 if quick else 2000)
    fig, ax = plt.subplots(2, 1, figsize=(7.2, 7), sharex=True)
    out["frequency_response"] = {}
    for v0 in (0.0, 500.0):
        H = frequency_response(lin, v0, freqs)
        pk = freqs[np.argmax(np.abs(H))]
        out["frequency_response"][f"{v0:.0f}V"] = {
            "bandwidth_hz": _bandwidth(freqs, H),
            "dc_gain_um_per_v": float(np.abs(H[0]) * 1e6),
            "peak_frequency_hz": float(pk),
        }
    rows = bandwidth_study(freqs)
    out["bandwidth"] = rows
    styles = {
        ("calibrated", 0.0): ("tab:red", "-"),
        ("calibrated", 1.0): ("tab:red", ":"),
        ("paper", 0.0): ("tab:blue", "-"),
        ("paper", 1.0): ("tab:blue", ":"),
    }
    for name in ("calibrated", "paper"):
        for m in (0.0, PROBE_PIN_KG):
            p = load_params(name).replace(stack={"model": "linear"}, diaphragm={"added_mass_kg": m})
            H = frequency_response(p, 0.0, np.r_[DC_HZ, freqs])
            col, ls = styles[(name, m * 1e3)]
            r = next(r for r in rows if r["set"] == name and r["added_mass_g"] == m * 1e3 and r["operating_V"] == 0.0)
            ax[0].loglog(
                freqs,
                np.abs(H[1:]) / abs(H[0]),
                ls,
                color=col,
                label=f"{name}, probe {m * 1e3:.0f} g: resonance {r['resonance_hz']:.0f} Hz, {r['peak_db']:+.1f} dB",
            )
            ax[1].semilogx(freqs, np.degrees(np.unwrap(np.angle(H[1:]))), ls, color=col)
    # the plant with the nozzle oil's inertia (nozzle_inertance = "slug"), calibrated set, no pin
    study = {
        name: nozzle_inertance_study(
            load_params(name),
            freqs=freqs,
            check_lengths_m=(() if name == "paper" else ((4e-3,) if quick else None)),
            check_ratios=(1.0,) if quick else (0.9, 1.0, 1.1),
        )
        for name in ("calibrated", "paper")
    }
    out["nozzle_inertance"] = study
    for L, col in zip(ORIFICE_LENGTHS_M, ("tab:olive", "tab:purple", "tab:brown")):
        p = with_nozzle_inertance(lin, L)
        H = frequency_response(p, 0.0, np.r_[DC_HZ, freqs])
        r = next(
            r for r in study["calibrated"]["rows"] if r["added_mass_g"] == 0.0 and r["orifice_length_mm"] == L * 1e3
        )
        ax[0].loglog(
            freqs,
            np.abs(H[1:]) / abs(H[0]),
            "-",
            color=col,
            lw=1,
            label=f"calibrated + nozzle oil (slug), {L * 1e3:.0f} mm: "
            f"{r['plant']['resonance_hz']:.0f} Hz, {r['plant']['peak_db']:+.1f} dB",
        )
        ax[1].semilogx(freqs, np.degrees(np.unwrap(np.angle(H[1:]))), "-", color=col, lw=1)
        for c in r.get("sine_check", []):
            ax[0].plot([c["hz"]], [c["simulated_um_per_v"] * 1e-6 / abs(H[0])], "s", color=col, ms=3.5)
    H, h_dc, _, _ = lumped_response(lin, freqs, 4e-3)
    ax[0].loglog(freqs, np.abs(H) / h_dc, "--", color="tab:purple", lw=0.8, label="4 mm, lumped estimate")
    ax[0].plot([], [], "ks", ms=3.5, label="simulated 10 V sines at rest, 7-state plant")
    ax[0].axhline(1 / np.sqrt(2), color="grey", ls="--", lw=0.8, label="-3 dB")
    ax[0].axvline(2000.0, color="k", ls="-.", lw=0.8, label="paper: bandwidth about 2 kHz")
    ax[0].axvline(
        cal.stack.stiffness_n_per_m / (2 * np.pi * cal.stack.damping_n_s_per_m),
        color="grey",
        ls=":",
        lw=0.8,
        label="stack pole k_p / c_p",
    )
    ax[0].axvspan(100.0, 1000.0, color="tab:green", alpha=0.08, label="pulse band 100-1000 Hz")
    check = [50.0, 500.0, 2000.0] if quick else [20.0, 100.0, 300.0, 1000.0, 2000.0, 4000.0]
    sims = [_sim_gain(lin, 500.0, 10.0, f) for f in check]
    out["frequency_response"]["simulated_check_500V"] = {f"{f:.0f}Hz_um_per_v": g * 1e6 for f, g in zip(check, sims)}
    H5 = frequency_response(lin, 500.0, np.r_[DC_HZ, freqs])
    ax[0].loglog(freqs, np.abs(H5[1:]) / abs(H5[0]), "-", color="grey", lw=0.8, label="calibrated, linearised at 500 V")
    ax[0].plot(
        check, np.array(sims) / abs(H5[0]), "ko", ms=4, label="simulated 10 V sine around 500 V (nonlinear model)"
    )
    ax[0].set_ylabel("|x2 / V| over DC [-]")
    ax[0].set_ylim(1e-9, 300)  # room for the legend under the curves
    ax[0].legend(fontsize=6.5, loc="lower left")
    ax[0].set_title("Small-signal response at rest (linear stack, P0 = 0)")
    ax[1].set_ylabel("phase [deg]")
    ax[1].set_xlabel("frequency [Hz]")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(results / "fig_frequency_response.png", dpi=110)
    plt.close(fig)


def reproduce(results: Path, quick: bool = False) -> dict:
    """Regenerate every reproduction figure and table into ``results``."""
    t0 = time.perf_counter()
    results.mkdir(parents=True, exist_ok=True)
    dt = 2e-4 if quick else 5e-5
    out: dict = {"command": "piezohyd reproduce" + (" --quick" if quick else "")}
    rows = table2_comparison(load_params("calibrated"), load_params("paper_refit"), results, dt=dt)
    out["table2"] = rows
    _fig_ogden(results, out)
    _fig_stack(results, out)
    _fig_diaphragm(results, out, dt)
    _fig_ambient(results, out, dt)
    _fig_frequency(results, out, quick)
    out["seconds"] = time.perf_counter() - t0
    tmp = results / "reproduce.json.tmp"
    tmp.write_text(json.dumps(out, indent=2, default=float))
    tmp.replace(results / "reproduce.json")
    _write_md(results, out)
    print(f"wrote figures and tables into {results} in {out['seconds']:.0f} s")
    return out


def _write_md(results: Path, out: dict) -> None:
    og, fr, am = out["ogden"], out["frequency_response"], out["ambient"]
    lines = [
        "# Reproduction of the paper",
        "",
        f"Regenerate: `{out['command']}` (this run: {out['seconds']:.0f} s).",
        "",
        "## Table 2",
        "",
        "See [table2_comparison.md](table2_comparison.md).",
        "",
        "## Ogden membrane (Fig. 9)",
        "",
        f"- instability (pressure maximum) at lambda = {og['lambda_max']:.3f}, {og['p_max_pa'] / 1e3:.1f} kPa; "
        f"minimum at lambda = {og['lambda_min']:.3f}, {og['p_min_pa'] / 1e3:.1f} kPa; equal-pressure partner at "
        f"lambda = {og['lambda_partner']:.3f}",
        f"- simulated 0-1000 V ramp of the paper form: snaps from lambda = {og['sweep_lambda_before_snap']:.3f}; "
        f"ends at lambda = {og['sweep_lambda_final']:.3f}",
        "",
        "![ogden](fig_ogden.png)",
        "",
        "## Stack (Fig. 6)",
        "",
        "| cycle | peak [um] | largest loop gap [um] |",
        "|---|---|---|",
        *[f"| 0-{k} | {v['peak_um']:.1f} | {v['max_gap_um']:.2f} |" for k, v in out["stack"].items()],
        "",
        "![stack](fig_stack.png)",
        "",
        "## Diaphragm vs voltage, 1 Hz (Figs. 5, 10)",
        "",
        "| cycle | ferroelectric peak [um] | loop gap at V/2 [um] | linear-stack peak [um] | linear loop gap [um] |",
        "|---|---|---|---|---|",
        *[
            f"| 0-{k} | {v['peak_um']:.0f} | {v['loop_gap_at_half_um']:.0f} | {v['linear_peak_um']:.0f} | "
            f"{v['linear_loop_gap_at_half_um']:.0f} |"
            for k, v in out["diaphragm_1hz"].items()
        ],
        "",
        "![diaphragm](fig_diaphragm_vs_voltage.png)",
        "",
        "## Ambient pressure (Fig. 11)",
        "",
        "| P0 | peak at 600 V [um] | peak at 1000 V [um] | amplification at 1000 V |",
        "|---|---|---|---|",
        *[
            f"| {k} | {v['peak_600V_um']:.0f} | {v['peak_1000V_um']:.0f} | {v['amplification_1000V']:.1f} |"
            for k, v in am.items()
        ],
        "",
        *_ambient_md(out["ambient_table"]),
        "",
        "![ambient](fig_ambient.png)",
        "",
        *_bandwidth_md(out),
        "",
        "- simulated check at 500 V (um/V): "
        + ", ".join(f"{k}: {v:.2f}" for k, v in fr["simulated_check_500V"].items()),
        "",
        "![frequency response](fig_frequency_response.png)",
    ]
    tmp = results / "reproduce.md.tmp"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(results / "reproduce.md")


def _ambient_md(study: dict) -> list[str]:
    """The ambient table: peak and amplification at every voltage, P0 and free-air share."""
    volts = study["voltage_V"]
    L = [
        "Dynamic 1 Hz runs, bias tracking the ambient. Peak [um] / amplification, and the change of the peak "
        "against P0 = 0, at each free-air share `fluid.air_compliance_fraction` (the calibrated set ships "
        f"{load_params('calibrated').fluid.air_compliance_fraction:g}); "
        "free air in % of the oil volume at the reference 507 kPa absolute (406 kPa bias at P0 = 0):",
        "",
        "| air share (free air) | P0 [kPa] | " + " | ".join(f"{v:.0f} V" for v in volts) + " |",
        "|---|---|" + "---|" * len(volts),
    ]
    for k, d in study["fractions"].items():
        for amb, r in d["ambient"].items():
            cells = [
                f"{pk:.0f} / {a:.1f}" + ("" if amb == "0kPa" else f" ({c:+.1f} %)")
                for pk, a, c in zip(r["peak_um"], r["amplification"], r["peak_change_pct"])
            ]
            L.append(f"| {k} ({d['free_air_at_reference_pct']:.2f} %) | {amb[:-3]} | " + " | ".join(cells) + " |")
    L += ["", "Table 2 error at P0 = 0 of the calibrated set with only the air share changed (no refit):", ""]
    for k, d in study["fractions"].items():
        if d["table2_error_pct"] is not None:
            L.append(f"- air share {k}: " + " / ".join(f"{e:+.1f}" for e in d["table2_error_pct"]) + " %")
    return L


def _bandwidth_md(out: dict) -> list[str]:
    def hz(v):
        return "-" if v is None else f"{v:.0f}"

    L = [
        "## Small-signal frequency response and bandwidth",
        "",
        "Linearised voltage -> diaphragm response (linear stack; the HEM only scales the DC gain), at rest and "
        'at 500 V held, P0 = 0. The paper: "a bandwidth of approximately 2 kHz". -3 dB below: the first '
        "frequency under the resonance where the gain is 3 dB below DC ('-' : it never is). The stack's own pole "
        "k_p / (2 pi c_p) is at 1.59 kHz in every set.",
        "",
        "| set | probe mass | at | resonance [Hz] | peak over DC [dB] | -3 dB below [Hz] | lowest gain below [dB] | "
        "-3 dB above [Hz] | gain at 1 kHz [dB] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in out["bandwidth"]:
        L.append(
            f"| {r['set']} | {r['added_mass_g']:.0f} g | {r['operating_V']:.0f} V | {r['resonance_hz']:.0f} | "
            f"{r['peak_db']:+.1f} | {hz(r['minus3db_below_resonance_hz'])} | {r['min_gain_below_resonance_db']:+.1f} | "
            f"{hz(r['minus3db_above_resonance_hz'])} | {r['gain_1khz_db']:+.1f} |"
        )
    L += [
        "",
        'Nozzle-oil inertance, `[fluid] nozzle_inertance = "slug"` (the oil slug in the 2.1 mm orifice as a 7th '
        "state, the nozzle mass flow; `nozzle_inertance_study`): the plant linearised at rest (linear stack, P0 = 0) "
        "at effective orifice lengths L of 2, 4 and 7 mm (the bore plus end corrections plus the converging nozzle; "
        "the paper gives none; length 0: the paper's algebraic nozzle), inertance rho L / A_o, against the lumped "
        "estimate (`nozzle_inertance_estimate`, the same inertance).",
        "",
        "| set | probe mass | orifice length [mm] | inertance [kg/m^4] | resonances [Hz (dB over DC)] | "
        "modes [Hz (damping ratio)] | -3 dB below the first [Hz] | lowest gain below it [dB] | "
        "-3 dB above the last [Hz] | gain at 1 kHz [dB] | lumped estimate: first resonance [Hz] | plant / estimate |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, st in out["nozzle_inertance"].items():
        for r in st["rows"]:
            pm = r["plant"]
            res = ", ".join(f"{p['hz']:.0f} ({p['db']:+.1f})" for p in pm["resonances"])
            modes = ", ".join(f"{q['hz']:.0f} ({q['damping_ratio']:.3g})" for q in r["modes"])
            L.append(
                f"| {name} | {r['added_mass_g']:.0f} g | {r['orifice_length_mm']:.0f} | {r['inertance_kg_per_m4']:.3g} | "
                f"{res} | {modes} | {hz(pm['minus3db_below_resonance_hz'])} | {pm['min_gain_below_resonance_db']:+.1f} | "
                f"{hz(pm['minus3db_above_resonance_hz'])} | "
                f"{pm['gain_1khz_db']:+.1f} | {r['estimate']['resonance_hz']:.0f} | "
                f"{r['first_resonance_plant_over_estimate']:.3f} |"
            )
    checks = [(name, r) for name, st in out["nozzle_inertance"].items() for r in st["rows"] if r.get("sine_check")]
    if checks:
        L += [
            "",
            "Simulated check of the linearisation (the nonlinear 7-state plant, 10 V sines from rest, "
            "200+ samples per period; simulated / linearised gain [um/V]):",
            "",
        ]
        for name, r in checks:
            L.append(
                f"- {name}, {r['orifice_length_mm']:.0f} mm: "
                + ", ".join(
                    f"{c['hz']:.0f} Hz {c['simulated_um_per_v']:.3f} / {c['linearised_um_per_v']:.3f}"
                    for c in r["sine_check"]
                )
            )
    L += [
        "",
        "Diaphragm inertance m_r / A_eff^2 at rest, for comparison: "
        + ", ".join(
            f"{name} {st['rows'][0]['diaphragm_inertance_kg_per_m4']:.3g} kg/m^4 (with the 1 g pin "
            f"{next(r for r in st['rows'] if r['added_mass_g'] > 0)['diaphragm_inertance_kg_per_m4']:.3g})"
            for name, st in out["nozzle_inertance"].items()
        ),
    ]
    return L
