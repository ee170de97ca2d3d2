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
  linearised at rest and at a 500 V operating point, checked by simulated sine runs;
* ``reproduce.json`` / ``reproduce.md`` -- the numbers quoted in the README.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..physics.statics import stack_loop
from .calibration import load_table2, peak_response, table2_comparison
from ..physics import diaphragm as dia
from ..physics.core import advance, initial_state
from ..physics.model import V1, X2, rhs_jac
from ..physics.params import load_params
from ..physics.model import get_plant
from ..simulate import simulate

__all__ = ["reproduce", "frequency_response", "ogden_landmarks"]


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
    return {"lambda_max": float(lam[i_max]), "p_max_pa": float(P[i_max]),
            "lambda_min": float(lam[i_min]), "p_min_pa": float(P[i_min]), "lambda_partner": float(lam[j])}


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
    ax[0].plot(lam_t, net_t / 1e3, "-", color="tab:red", lw=1, alpha=0.8,
               label="simulated ramp 0-1000 V (paper form)")
    ax[0].plot([lm["lambda_max"]], [lm["p_max_pa"] / 1e3], "o", color="tab:blue",
               label=f"instability: lambda {lm['lambda_max']:.3f}, {lm['p_max_pa'] / 1e3:.1f} kPa")
    ax[0].plot([lm["lambda_min"]], [lm["p_min_pa"] / 1e3], "s", color="tab:green",
               label=f"minimum: lambda {lm['lambda_min']:.3f}, {lm['p_min_pa'] / 1e3:.1f} kPa")
    ax[0].axhline(paper.operating.bias_pressure_pa / 1e3, color="grey", ls=":", lw=1, label="bias 406 kPa")
    ax[0].set_xlabel("stretch lambda [-]")
    ax[0].set_ylabel("inflation pressure [kPa]")
    ax[0].set_ylim(0, 900)
    ax[0].set_title("Fig. 9: Ogden membrane, snap-through")
    ax[0].legend(fontsize=7)
    x = np.linspace(0, 3.5e-3, 700)
    ax[1].plot(x * 1e3, dia.pressure(x, paper.diaphragm) / 1e3, "k-", label="free sphere (paper), paper mu")
    ax[1].plot(x * 1e3, dia.pressure(x, cal.diaphragm) / 1e3, "-", color="tab:orange",
               label="clamped cavity (calibrated), refit mu")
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
    ax.plot(v / cal.stack.layer_thickness_m / 1e6, lin.stack.force_per_volt * v / lin.stack.stiffness_n_per_m * 1e6,
            "k--", label="linear piezoelectric")
    ax.plot(tb.voltage_v / cal.stack.layer_thickness_m / 1e6, tb.pzt_free_m * 1e6, "kD", label="Table 2 free stroke")
    _finish(fig, ax, results / "fig_stack.png", "field E [MV/m]", "free stack displacement [um]", "Fig. 6: stack displacement vs field (minor loops)")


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
            vm, rl.voltage[i, :half], rl.displacement[i, :half])
        out["diaphragm_1hz"][f"{volts[i]:.0f}V"] = {
            "peak_um": float(r.displacement[i].max() * 1e6), "loop_gap_at_half_um": float(gap * 1e6),
            "linear_peak_um": float(rl.displacement[i].max() * 1e6), "linear_loop_gap_at_half_um": float(gap_l * 1e6)}
    ax.plot(volts, tb.diaphragm_m * 1e6, "kD", label="Table 2 (measured peaks)")
    ax.plot([], [], "k:", label="linear stack (same set)")
    _finish(fig, ax, results / "fig_diaphragm_vs_voltage.png", "voltage [V]", "diaphragm displacement [um]", "Figs. 5/10: 1 Hz sinusoids 0 to V, calibrated model")


def _fig_ambient(results: Path, out: dict, dt: float) -> None:
    plt = _plt()
    cal = load_params("calibrated")
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    out["ambient"] = {}
    for amb, ls in ((0.0, "-"), (207e3, "--"), (690e3, ":")):
        r = _one_hz(cal, [600.0, 1000.0], dt, ambient=amb)
        for i, c in enumerate(("tab:blue", "tab:red")):
            ax.plot(r.voltage[i], r.displacement[i] * 1e6, ls, color=c,
                    label=f"{r.voltage[i].max():.0f} V, P0 = {amb / 1e3:.0f} kPa")
        out["ambient"][f"{amb / 1e3:.0f}kPa"] = {
            "peak_600V_um": float(r.displacement[0].max() * 1e6), "peak_1000V_um": float(r.displacement[1].max() * 1e6),
            "amplification_1000V": float(r.displacement[1].max() / (r.stack_force[1].max() / cal.stack.stiffness_n_per_m))}
    _finish(fig, ax, results / "fig_ambient.png", "voltage [V]", "diaphragm displacement [um]", "Fig. 11: ambient pressure on the diaphragm (bias tracks ambient)")


def _operating_state(params, volts: float, ambient: float = 0.0, dt: float = 2e-5, t_ramp: float = 0.02, t_hold: float = 0.03):
    plant = get_plant(params)
    op = plant.operating_point(ambient, n=1)
    st = initial_state(plant, op)
    n_r, n_h = int(t_ramp / dt), int(t_hold / dt)
    for k in range(n_r + n_h):
        st = advance(plant, op, st, np.array([volts * min(1.0, (k + 1) / n_r)]), dt, 2)
    return plant, op, st


def _dforce_dvolt(params, st, plant, dv: float = 1.0) -> float:
    from ..physics.core import stack_force

    f1, _ = stack_force(plant, st.voltage_v + dv, st.hysterons, 0.0)
    return float((f1[0] - st.force_n[0]) / dv)


def frequency_response(params, volts: float, freqs_hz: np.ndarray, ambient: float = 0.0):
    """Linearised transfer function voltage -> diaphragm displacement at a DC operating point."""
    plant, op, st = _operating_state(params, volts, ambient)
    _, J = rhs_jac(plant, op, st.x, st.force_n)
    b = np.zeros(6)
    b[V1] = _dforce_dvolt(params, st, plant) / plant.m_p
    H = np.array([np.linalg.solve(2j * np.pi * f * np.eye(6) - J[0], b)[X2] for f in freqs_hz])
    return H


def _bandwidth(freqs, H) -> float:
    mag = np.abs(H) / np.abs(H[0])
    below = np.nonzero(mag < 1 / np.sqrt(2))[0]
    if below.size == 0:
        return float("nan")
    i = below[0]
    # log interpolation between i-1 and i
    f0, f1, m0, m1 = freqs[i - 1], freqs[i], mag[i - 1], mag[i]
    a = (np.log(1 / np.sqrt(2)) - np.log(m0)) / (np.log(m1) - np.log(m0))
    return float(np.exp(np.log(f0) + a * (np.log(f1) - np.log(f0))))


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
    last = xs[-n_per * 2:]
    return float((last.max() - last.min()) / (2 * amp))


def _fig_frequency(results: Path, out: dict, quick: bool) -> None:
    plt = _plt()
    cal = load_params("calibrated")
    lin = cal.replace(stack={"model": "linear"})
    freqs = np.geomspace(1.0, 2e4, 400)
    fig, ax = plt.subplots(2, 1, figsize=(6.6, 6), sharex=True)
    out["frequency_response"] = {}
    for v0, col in ((0.0, "tab:blue"), (500.0, "tab:red")):
        H = frequency_response(lin, v0, freqs)
        bw = _bandwidth(freqs, H)
        pk = freqs[np.argmax(np.abs(H))]
        out["frequency_response"][f"{v0:.0f}V"] = {"bandwidth_hz": bw, "dc_gain_um_per_v": float(np.abs(H[0]) * 1e6),
                                                   "peak_frequency_hz": float(pk)}
        ax[0].loglog(freqs, np.abs(H) * 1e6, "-", color=col, label=f"linearised at {v0:.0f} V: -3 dB at {bw:.0f} Hz")
        ax[1].semilogx(freqs, np.degrees(np.unwrap(np.angle(H))), "-", color=col)
        ax[0].axvline(bw, color=col, ls=":", lw=1)
    check = [50.0, 500.0, 2000.0] if quick else [20.0, 100.0, 300.0, 1000.0, 2000.0, 4000.0]
    sims = [_sim_gain(lin, 500.0, 10.0, f) for f in check]
    out["frequency_response"]["simulated_check_500V"] = {f"{f:.0f}Hz_um_per_v": g * 1e6 for f, g in zip(check, sims)}
    ax[0].plot(check, np.array(sims) * 1e6, "ko", label="simulated 10 V sine at 500 V (nonlinear model)")
    ax[0].set_ylabel("|x2 / V| [um/V]")
    ax[0].legend(fontsize=7)
    ax[0].set_title("Small-signal response, linear stack, calibrated set, P0 = 0")
    ax[1].set_ylabel("phase [deg]")
    ax[1].set_xlabel("frequency [Hz]")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(results / "fig_frequency_response.png", dpi=110)
    plt.close(fig)


def reproduce(results: Path, quick: bool = False) -> dict:
    """Regenerate every reproduction figure and table into ``results``."""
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
    tmp = results / "reproduce.json.tmp"
    tmp.write_text(json.dumps(out, indent=2, default=float))
    tmp.replace(results / "reproduce.json")
    _write_md(results, out)
    print(f"wrote figures and tables into {results}")
    return out


def _write_md(results: Path, out: dict) -> None:
    og, fr, am = out["ogden"], out["frequency_response"], out["ambient"]
    lines = [
        "# Reproduction of the paper", "", f"Regenerate: `{out['command']}`.", "",
        "## Table 2", "", "See [table2_comparison.md](table2_comparison.md).", "",
        "## Ogden membrane (Fig. 9)", "",
        f"- instability (pressure maximum) at lambda = {og['lambda_max']:.3f}, {og['p_max_pa'] / 1e3:.1f} kPa; "
        f"minimum at lambda = {og['lambda_min']:.3f}, {og['p_min_pa'] / 1e3:.1f} kPa; equal-pressure partner at "
        f"lambda = {og['lambda_partner']:.3f}",
        f"- simulated 0-1000 V ramp of the paper form: snaps from lambda = {og['sweep_lambda_before_snap']:.3f}; "
        f"ends at lambda = {og['sweep_lambda_final']:.3f}", "",
        "![ogden](fig_ogden.png)", "",
        "## Stack (Fig. 6)", "",
        "| cycle | peak [um] | largest loop gap [um] |", "|---|---|---|",
        *[f"| 0-{k} | {v['peak_um']:.1f} | {v['max_gap_um']:.2f} |" for k, v in out["stack"].items()], "",
        "![stack](fig_stack.png)", "",
        "## Diaphragm vs voltage, 1 Hz (Figs. 5, 10)", "",
        "| cycle | ferroelectric peak [um] | loop gap at V/2 [um] | linear-stack peak [um] | linear loop gap [um] |",
        "|---|---|---|---|---|",
        *[f"| 0-{k} | {v['peak_um']:.0f} | {v['loop_gap_at_half_um']:.0f} | {v['linear_peak_um']:.0f} | "
          f"{v['linear_loop_gap_at_half_um']:.0f} |" for k, v in out["diaphragm_1hz"].items()], "",
        "![diaphragm](fig_diaphragm_vs_voltage.png)", "",
        "## Ambient pressure (Fig. 11)", "",
        "| P0 | peak at 600 V [um] | peak at 1000 V [um] | amplification at 1000 V |", "|---|---|---|---|",
        *[f"| {k} | {v['peak_600V_um']:.0f} | {v['peak_1000V_um']:.0f} | {v['amplification_1000V']:.1f} |" for k, v in am.items()], "",
        "![ambient](fig_ambient.png)", "",
        "## Small-signal frequency response", "",
        *[f"- linearised at {k}: -3 dB bandwidth {v['bandwidth_hz']:.0f} Hz, DC gain {v['dc_gain_um_per_v']:.2f} um/V, "
          f"peak at {v['peak_frequency_hz']:.0f} Hz" for k, v in fr.items() if "bandwidth_hz" in v],
        "- simulated check at 500 V (um/V): " + ", ".join(f"{k}: {v:.2f}" for k, v in fr["simulated_check_500V"].items()),
        "", "![frequency response](fig_frequency_response.png)",
    ]
    tmp = results / "reproduce.md.tmp"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(results / "reproduce.md")
