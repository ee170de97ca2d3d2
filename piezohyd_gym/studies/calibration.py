"""Calibration against the paper's Table 2 (1 Hz sinusoid, 0 to V, peak displacements).

What the paper leaves open is fitted in two decoupled stages, both quasi-static (1 Hz is
three decades below the ~2 kHz bandwidth; the relay hysteresis is rate independent):

1. **Stack.**  The free stroke at the peak of the ``0 -> V`` sinusoid is
   ``a1 (P~(E_max) - P~_0) / k_p`` on the ascending branch from the poled state, which is
   linear in ``(a1/eta, a1 P_R)``: a non-negative least-squares fit to Table 2's
   ``pzt_free_um`` gives ``a1`` and ``1/eta`` (``P_R``, ``E_c``, ``b``, ``c`` stay at
   the paper's Table 4 values).
2. **Hydraulics.**  With the stack force at the peak, a quasi-static volume balance
   ``A_pi x1 = V_d(x2) - V_d(x2_rest) + V_oil * int dP/beta(P)`` with
   ``k_p x1 = F - (P - P_rest) A_pi`` and ``P - P0 = P_el(x2)`` gives the peak diaphragm
   displacement.  Fitted: total oil volume ``V1 + V20`` (split by ``chamber2_fraction``),
   a common scale of the Ogden moduli ``mu1, mu2`` and a separate scale of ``mu3``
   (the paper says its constants were fitted to the device), at the paper's bias
   pressure 406 kPa.  The objective is the worst relative error over the four voltages.

The paper's own form (free sphere, constant bulk modulus) is fitted the same way, with
the volume and the bias free, for comparison.  Finally every fitted set is checked by the
*dynamic* simulation of the 1 Hz sinusoid (:func:`~piezohyd_gym.simulate`), and those
numbers -- not the quasi-static ones -- go into the table.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
from importlib import resources
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares, minimize

from ..physics.params import ActuatorParams, load_params, save_params
from ..physics.statics import loop_width, peak_force, quasi_static_peaks
from ..simulate import simulate

__all__ = ["Table2", "load_table2", "fit_stack", "quasi_static_peaks", "calibrate", "peak_response"]

#: the package's copy of the paper's Table 2 (``shared/data/paper_table2.csv`` in the project)
TABLE2_RESOURCE = "data/paper_table2.csv"


@dataclass(frozen=True)
class Table2:
    voltage_v: np.ndarray
    pzt_free_m: np.ndarray
    diaphragm_m: np.ndarray

    @property
    def amplification(self) -> np.ndarray:
        return self.diaphragm_m / self.pzt_free_m

    def subset(self, idx) -> "Table2":
        """The rows ``idx`` (e.g. three of the four voltages, for leave-one-out)."""
        idx = np.asarray(idx, int)
        return Table2(self.voltage_v[idx], self.pzt_free_m[idx], self.diaphragm_m[idx])


def load_table2(path: str | Path | None = None) -> Table2:
    """Read Table 2 (``voltage_V, pzt_free_um, diaphragm_um`` columns; ``#`` comments)."""
    if path is None:
        path = "<package>/" + TABLE2_RESOURCE
        text = resources.files("piezohyd_gym").joinpath(TABLE2_RESOURCE).read_text()
    else:
        text = Path(path).read_text()
    rows = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    rd = list(csv.DictReader(rows))
    for col in ("voltage_V", "pzt_free_um", "diaphragm_um"):
        if col not in rd[0]:
            raise ValueError(f"{path}: missing column {col!r}")
    get = lambda c: np.array([float(r[c]) for r in rd])  # noqa: E731
    return Table2(get("voltage_V"), get("pzt_free_um") * 1e-6, get("diaphragm_um") * 1e-6)


# ---------------------------------------------------------------------------- stack
def fit_stack(params: ActuatorParams, table: Table2, loop_target: float = 0.12) -> ActuatorParams:
    """Fit the HEM (``a1``, ``1/eta``, median ``E_c``, spread ``b``) of the stack.

    Targets: Table 2's free strokes (peaks of the ascending branch from the poled state)
    and a minor-loop width ``loop_target`` of the 0-1000 V cycle.  Table 2 has no loop
    data; its free strokes are linear in V within their 1 um rounding, which alone drives
    the hysteresis to nothing.  We impose the open-loop hysteresis that stack makers quote
    for soft PZT under unipolar drive (10-15 %; default 12 %) -- an assumption, exposed as
    ``piezohyd calibrate --loop-target``.  ``P_R`` and the log-normal spread ``c`` stay at
    the paper's Table 4 values.
    """

    def with_q(q):
        a1, ie, ec, b = np.exp(q)
        return params.replace(hysteresis={"force_coeff_n_m2_per_c": float(a1), "inv_eta_f_per_m": float(ie),
                                          "coercive_field_v_per_m": float(ec), "interaction_spread_v_per_m": float(b)})

    def resid(q):
        p = with_q(q)
        pk = peak_force(p, table.voltage_v) / p.stack.stiffness_n_per_m
        return np.r_[pk / table.pzt_free_m - 1.0, loop_width(p) - loop_target]

    best = None
    for q0 in ((3e5, 1.6e-8, 1e6, 0.8e6), (3e5, 3e-8, 1.5e6, 0.5e6), (6e4, 1.6e-7, 0.5e6, 0.4e6)):
        sol = least_squares(resid, np.log(q0))
        if best is None or sol.cost < best.cost:
            best = sol
    return with_q(best.x)


#: the hydraulic parameters of the fit, in its log coordinates ``q = ln(value)``; the Ogden
#: scales multiply the base set's moduli (the paper's Table 5 in ``piezohyd calibrate``)
HYDRAULIC_PARAMETERS = ("oil_volume_m3", "ogden_scale_mu12", "ogden_scale_mu3")
_Q_LO = np.log([2e-7, 0.05, 1e-3])
_Q_HI = np.log([1e-4, 20.0, 1e3])
_Q_STARTS = (np.log([1e-6, 3e-6, 1e-5]), np.log([0.5, 1.0, 2.0]), np.log([0.3, 1.0, 3.0]))


def _with_hydraulics(base: ActuatorParams, q: np.ndarray, chamber2_fraction: float, free: str) -> ActuatorParams:
    vol = float(np.exp(q[0]))
    mu = np.array(base.diaphragm.ogden_mu_pa)
    upd = {"fluid": {"chamber1_volume_m3": vol * (1 - chamber2_fraction), "chamber2_volume_m3": vol * chamber2_fraction}}
    if free == "ogden":
        s12, s3 = float(np.exp(q[1])), float(np.exp(q[2]))
        upd["diaphragm"] = {"ogden_mu_pa": (mu[0] * s12, mu[1] * s12, *(mu[2:] * s3))}
    else:  # "bias"
        upd["operating"] = {"bias_pressure_pa": float(q[1])}
    return base.replace(**upd)


@dataclass(frozen=True)
class HydraulicFit:
    """Result of :func:`fit_hydraulics`: the set, its full ``q`` and the quasi-static residuals."""

    params: ActuatorParams
    q: np.ndarray  # [ln m^3, ln -, ln -] all three coordinates, the fixed ones included
    free: tuple[int, ...]
    residuals: np.ndarray  # [-] quasi-static relative errors on the fitted rows

    @property
    def worst(self) -> float:
        return float(np.max(np.abs(self.residuals)))

    @property
    def values(self) -> dict[str, float]:
        return dict(zip(HYDRAULIC_PARAMETERS, (float(v) for v in np.exp(self.q))))


def hydraulic_residuals(base: ActuatorParams, q: np.ndarray, table: Table2, chamber2_fraction: float = 0.25,
                        forces: np.ndarray | None = None) -> np.ndarray:
    """Quasi-static relative errors of the diaphragm peaks of ``table`` at hydraulics ``q`` (3,).

    A set without a stable rest state, or a peak past the model's range, scores 10 (1000 %).
    """
    forces = peak_force(base, table.voltage_v) if forces is None else forces
    try:
        p = _with_hydraulics(base, np.asarray(q, float), chamber2_fraction, "ogden")
        pk = quasi_static_peaks(p, forces)
    except ValueError:
        return np.full(len(forces), 10.0)
    r = pk / table.diaphragm_m - 1.0
    return np.where(np.isfinite(r), r, 10.0)


def fit_hydraulics(base: ActuatorParams, table: Table2, free: tuple[int, ...] = (0, 1, 2),
                   fixed_q: np.ndarray | None = None, chamber2_fraction: float = 0.25,
                   starts: list[np.ndarray] | None = None) -> HydraulicFit:
    """Minimax fit of the free hydraulic coordinates (indices into :data:`HYDRAULIC_PARAMETERS`).

    Multi-start bounded least squares (the starts: a grid over each free coordinate, or
    ``starts``), then a bounded Nelder-Mead polish of the worst error.  The coordinates not
    in ``free`` stay at ``fixed_q`` (default ``ln(4 mL), 0, 0``: the paper's Ogden moduli).
    """
    free = tuple(int(i) for i in free)
    q_full = np.array(np.log([4e-6, 1.0, 1.0]) if fixed_q is None else fixed_q, float)
    forces = peak_force(base, table.voltage_v)

    def full(qf):
        q = q_full.copy()
        q[list(free)] = qf
        return q

    def resid(qf):
        return hydraulic_residuals(base, full(qf), table, chamber2_fraction, forces)

    lo, hi = _Q_LO[list(free)], _Q_HI[list(free)]
    if starts is None:
        starts = [np.array(q0, float) for q0 in itertools.product(*(_Q_STARTS[i] for i in free))]
    best = None
    for q0 in starts:
        sol = least_squares(resid, np.clip(np.array(q0, float), lo + 1e-9, hi - 1e-9), bounds=(lo, hi),
                            x_scale="jac", max_nfev=300)
        worst = float(np.max(np.abs(sol.fun)))
        if best is None or worst < best[0]:
            best = (worst, sol.x)
    # minimax polish on the worst error, inside the same bounds
    polish = minimize(lambda qf: float(np.max(np.abs(resid(qf)))), best[1], method="Nelder-Mead",
                      bounds=list(zip(lo, hi)), options={"xatol": 1e-6, "fatol": 1e-7, "maxiter": 2000})
    qf = polish.x if polish.fun < best[0] else best[1]
    q = full(qf)
    return HydraulicFit(_with_hydraulics(base, q, chamber2_fraction, "ogden"), q, free, resid(qf))


def _fit_hydraulics(base: ActuatorParams, table: Table2, free: str, chamber2_fraction: float):
    """Fit the hydraulics; ``free="ogden"``: volume + Ogden scales, ``"bias"``: volume + bias."""
    if free == "ogden":
        return fit_hydraulics(base, table, (0, 1, 2), chamber2_fraction=chamber2_fraction).params
    forces = peak_force(base, table.voltage_v)

    def resid(q):
        try:
            p = _with_hydraulics(base, q, chamber2_fraction, free)
            pk = quasi_static_peaks(p, forces)
        except ValueError:
            return np.full(len(forces), 10.0)
        r = pk / table.diaphragm_m - 1.0
        return np.where(np.isfinite(r), r, 10.0)

    # the paper's free sphere snaps: the objective is piecewise flat, so search a grid
    from ..physics.model import Plant

    p_max = 0.98 * Plant(base).instability_pa
    best = None
    for lv in np.log(np.geomspace(0.5e-6, 50e-6, 41)):
        for pb in np.linspace(50e3, p_max, 41):
            worst = float(np.max(np.abs(resid(np.array([lv, pb])))))
            if best is None or worst < best[0]:
                best = (worst, np.array([lv, pb]))
    return _with_hydraulics(base, best[1], chamber2_fraction, free)


# ---------------------------------------------------------------------------- dynamic
def peak_response(params: ActuatorParams, voltages: np.ndarray, dt: float = 5e-5, freq_hz: float = 1.0,
                  ambient_pa: float = 0.0) -> dict[str, np.ndarray]:
    """Dynamic peaks of one period of ``V (1 - cos 2 pi f t)/2``: diaphragm and free stroke [m]."""
    t = np.arange(int(round(1.0 / (freq_hz * dt))) + 1) * dt
    V = np.asarray(voltages, float)[:, None] * 0.5 * (1.0 - np.cos(2.0 * np.pi * freq_hz * t))[None]
    r = simulate(V, dt, params=params, ambient_pressure=ambient_pa)
    free = r.stack_force.max(axis=1) / params.stack.stiffness_n_per_m
    return {"diaphragm": r.displacement.max(axis=1), "free": free, "result": r}


def calibrate(out_config: Path | None = None, results_dir: Path | None = None, table_path=None,
              chamber2_fraction: float = 0.25, loop_target: float = 0.12, dt: float = 5e-5,
              verbose: bool = True) -> dict:
    """Run the whole calibration; write the calibrated set and the comparison table."""
    table = load_table2(table_path)
    say = print if verbose else (lambda *a, **k: None)
    base = load_params("uncalibrated")
    say(f"stage 1: stack HEM (a1, 1/eta, E_c, b) to the free strokes and a {100 * loop_target:.0f} % loop")
    stacked = fit_stack(base, table, loop_target)
    hy = stacked.hysteresis
    say(f"  a1 = {hy.force_coeff_n_m2_per_c:.4g} N m^2/C, 1/eta = {hy.inv_eta_f_per_m:.4g} F/m, "
        f"E_c = {hy.coercive_field_v_per_m:.4g} V/m, b = {hy.interaction_spread_v_per_m:.4g} V/m, "
        f"loop width {100 * loop_width(stacked):.1f} %")
    say("stage 2: hydraulics (oil volume, Ogden scales) at bias 406 kPa, clamped-cavity diaphragm")
    cal = _fit_hydraulics(stacked, table, "ogden", chamber2_fraction)
    cal = dataclasses.replace(cal, name="calibrated")
    say("stage 2': the paper's form (free sphere, constant beta), volume and bias free")
    paper0 = load_params("paper")
    paper_st = paper0.replace(hysteresis=dataclasses.asdict(stacked.hysteresis))
    paper = dataclasses.replace(_fit_hydraulics(paper_st, table, "bias", chamber2_fraction), name="paper_refit")

    results_dir = Path(results_dir) if results_dir else Path("results")
    out_config = Path(out_config) if out_config else results_dir / "calibration" / "actuator_calibrated.toml"
    out_config.parent.mkdir(parents=True, exist_ok=True)
    header = ("Calibrated parameter set: written by `piezohyd calibrate` (piezohyd_gym/studies/calibration.py).\n"
              "Do not edit by hand; change configs/actuator_uncalibrated.toml or the calibration and rerun\n"
              "`piezohyd calibrate --out configs/actuator_calibrated.toml` from the project root.")
    save_params(cal, out_config, header=header)
    save_params(paper, out_config.with_name("actuator_paper_refit.toml"),
                header="The paper's model form (free sphere, constant beta) refit by `piezohyd calibrate`.")
    rows = table2_comparison(cal, paper, results_dir, table, dt=dt, say=say)
    worst = max(abs(r["calibrated_error_pct"]) for r in rows)
    say(f"worst |error| of the calibrated model: {worst:.2f} %")
    return {"rows": rows, "params": cal, "paper": paper, "worst_error_pct": worst}


def table2_comparison(cal: ActuatorParams, paper: ActuatorParams, results_dir: Path, table: Table2 | None = None,
                      dt: float = 5e-5, say=print) -> list[dict]:
    """Dynamic 1 Hz runs of the calibrated set (both stacks) and the refit paper form vs Table 2.

    Writes ``results_dir/table2_comparison.csv`` and ``.md``; returns the rows.
    """
    table = table or load_table2()
    rows = []
    variants = {
        "calibrated (ferroelectric)": cal,
        "calibrated, linear stack": cal.replace(stack={"model": "linear"}),
        "paper form, refit": paper,
    }
    dyn = {}
    for label, p in variants.items():
        say(f"dynamic check: {label}")
        dyn[label] = peak_response(p, table.voltage_v, dt=dt)
    for i, v in enumerate(table.voltage_v):
        row = {"voltage_V": int(v), "paper_pzt_free_um": table.pzt_free_m[i] * 1e6,
               "paper_diaphragm_um": table.diaphragm_m[i] * 1e6, "paper_amplification": table.amplification[i]}
        for label, d in dyn.items():
            key = label.split(" ")[0] if label.startswith("calibrated (") else label.replace(", ", "_").replace(" ", "_")
            dm, fr = d["diaphragm"][i], d["free"][i]
            row[f"{key}_diaphragm_um"] = dm * 1e6
            row[f"{key}_error_pct"] = 100.0 * (dm / table.diaphragm_m[i] - 1.0)
            row[f"{key}_amplification"] = dm / fr
            if label.startswith("calibrated ("):
                row["model_pzt_free_um"] = fr * 1e6
        rows.append(row)

    results_dir.mkdir(parents=True, exist_ok=True)
    _write_table(rows, results_dir, cal, paper)
    return rows


def _write_table(rows, results_dir: Path, cal: ActuatorParams, paper: ActuatorParams) -> None:
    keys = list(rows[0].keys())
    tmp = results_dir / "table2_comparison.csv.tmp"
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in r.items()})
    tmp.replace(results_dir / "table2_comparison.csv")
    f, d = cal.fluid, cal.diaphragm
    lines = [
        "# Table 2: paper vs model (1 Hz sinusoid, 0 to V, ambient 0 Pa)",
        "",
        "Regenerate: `piezohyd calibrate` (fits and rewrites `configs/actuator_calibrated.toml`).",
        "Model numbers are peaks of the *dynamic* simulation (TR-BDF2, dt = 50 us) of one period.",
        "",
        "| V | paper free [um] | model free [um] | paper diaphragm [um] | calibrated [um] | error | amplification paper / model | linear stack [um] | error | paper form refit [um] | error |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['voltage_V']} | {r['paper_pzt_free_um']:.0f} | {r['model_pzt_free_um']:.1f} | "
            f"{r['paper_diaphragm_um']:.0f} | {r['calibrated_diaphragm_um']:.0f} | {r['calibrated_error_pct']:+.2f} % | "
            f"{r['paper_amplification']:.1f} / {r['calibrated_amplification']:.1f} | "
            f"{r['calibrated_linear_stack_diaphragm_um']:.0f} | {r['calibrated_linear_stack_error_pct']:+.1f} % | "
            f"{r['paper_form_refit_diaphragm_um']:.0f} | {r['paper_form_refit_error_pct']:+.1f} % |"
        )
    lines += [
        "",
        "Calibrated set (one parameter set, one bias pressure for all four voltages):",
        f"- oil volume V1 + V20 = {1e6 * (f.chamber1_volume_m3 + f.chamber2_volume_m3):.3f} mL "
        f"(V1 = {1e6 * f.chamber1_volume_m3:.3f} mL, V20 = {1e6 * f.chamber2_volume_m3:.3f} mL)",
        f"- bias {cal.operating.bias_pressure_pa / 1e3:.0f} kPa (the paper's value, not fitted)",
        f"- Ogden mu = {', '.join(f'{m / 1e3:.4g}' for m in d.ogden_mu_pa)} kPa (paper: 1680, 239, -0.239)",
        f"- HEM a1 = {cal.hysteresis.force_coeff_n_m2_per_c:.4g} N m^2/C, 1/eta = {cal.hysteresis.inv_eta_f_per_m:.4g} F/m, "
        f"E_c = {cal.hysteresis.coercive_field_v_per_m / 1e6:.3g} MV/m, b = {cal.hysteresis.interaction_spread_v_per_m / 1e6:.3g} MV/m "
        f"(paper Table 4: a1 6.2e4, E_c 1, b 0.8); stack loop width {100 * loop_width(cal):.1f} % of the 1000 V stroke",
        f"- diaphragm kinematics: {d.kinematics}; bulk modulus law: {f.bulk_modulus_model}",
        "",
        "Paper form refit (free sphere, constant beta = 70 MPa, same stack): "
        f"V1 + V20 = {1e6 * (paper.fluid.chamber1_volume_m3 + paper.fluid.chamber2_volume_m3):.2f} mL, "
        f"bias {paper.operating.bias_pressure_pa / 1e3:.0f} kPa. Its snap-through makes the stroke jump: "
        "the smooth rise of Table 2 is out of its reach (model notes, section 8).",
    ]
    tmp = results_dir / "table2_comparison.md.tmp"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(results_dir / "table2_comparison.md")
