"""Integrator accuracy against a tight scipy Radau reference, and convergence order.

Both the integrator under test and the reference see *the same* forcing: the stack force
evaluated at the voltage samples (HEM relay update per sample) and linear in time between
samples (:mod:`~piezohyd_gym.physics.core`).  The reference integrates every sample
interval separately with ``solve_ivp(method="Radau", rtol=1e-10)`` and the analytic
Jacobian, so no kink of the forcing falls inside one of its steps.

Metric: relative RMS error of the diaphragm displacement,
``rms(x2 - x2_ref) / rms(x2_ref - x2_rest)``, over the whole run.

Cases:

* ``sine_1hz``: one period of ``1000 V (1 - cos 2 pi t)/2``, voltage sampled every 1 ms,
  integrated with ``h = 1 ms / m``;
* ``pulse_500hz``: a 500 Hz pulse train 200 V <-> 800 V, duty 0.5, sampled at the
  environment's control step (20 us), integrated with ``h = 20 us / m``, 10 ms.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from ..physics.core import advance, initial_state, stack_force
from ..physics.integrators import METHODS, STATE_SCALE
from ..physics.model import X2, rhs_jac
from ..physics.model import get_plant

__all__ = ["reference_run", "integrator_run", "case_voltage", "accuracy_study", "ENV_DT"]

ENV_DT = 2e-5  # [s] control step of the environment (see envs.config.DEFAULT_DT)
ORDER_FLOOR = 1e-6  # errors below this are at the reference's floor: left out of the order fit


def case_voltage(case: str, quick: bool = False) -> tuple[np.ndarray, float]:
    """Voltage samples [V] and sample interval [s] of a named accuracy case."""
    if case == "sine_1hz":
        dt = 1e-3
        t = np.arange(int((0.5 if quick else 1.0) / dt) + 1) * dt
        return 1000.0 * 0.5 * (1.0 - np.cos(2.0 * np.pi * t)), dt
    if case == "pulse_500hz":
        dt = ENV_DT
        t = np.arange(int((4e-3 if quick else 10e-3) / dt) + 1) * dt
        high = (np.floor(t * 500.0 * 2.0) % 2) == 0
        v = np.where(high, 800.0, 200.0)
        v[0] = 0.0
        return v, dt
    raise ValueError(f"unknown accuracy case {case!r}")


def _forces(plant, voltage: np.ndarray, dt: float) -> np.ndarray:
    """Stack force at every sample, with the rest state before the first."""
    hyst = plant.hem.poled_state(1) if plant.hem is not None else None
    out = np.empty(len(voltage) + 1)
    out[0] = 0.0
    for k, v in enumerate(voltage):
        f, hyst = stack_force(plant, np.array([v]), hyst, dt)
        out[k + 1] = f[0]
    return out


def reference_run(voltage: np.ndarray, dt: float, params=None, ambient_pa: float = 0.0,
                  rtol: float = 1e-10) -> np.ndarray:
    """Diaphragm displacement from rest [m] at the samples, by piecewise Radau."""
    plant = get_plant(params)
    op = plant.operating_point(ambient_pa, n=1)
    x = plant.rest_state(op)[0]
    F = _forces(plant, voltage, dt)
    out = np.empty(len(voltage))
    atol = rtol * STATE_SCALE
    for k in range(len(voltage)):
        f0, f1 = F[k], F[k + 1]

        def fun(t, y, f0=f0, f1=f1):
            return rhs_jac(plant, op, y[None], np.array([f0 + (f1 - f0) * t / dt]), jacobian=False)[0][0]

        def jac(t, y, f0=f0, f1=f1):
            return rhs_jac(plant, op, y[None], np.array([f0 + (f1 - f0) * t / dt]))[1][0]

        sol = solve_ivp(fun, (0.0, dt), x, method="Radau", rtol=rtol, atol=atol, jac=jac)
        if not sol.success:
            raise RuntimeError(f"reference failed at sample {k}: {sol.message}")
        x = sol.y[:, -1]
        out[k] = x[X2]
    return out - op.x2_rest_m[0]


def integrator_run(voltage: np.ndarray, dt: float, substeps: int, method: str, params=None,
                   ambient_pa: float = 0.0) -> np.ndarray:
    plant = get_plant(params)
    op = plant.operating_point(ambient_pa, n=1)
    st = initial_state(plant, op)
    out = np.empty(len(voltage))
    for k, v in enumerate(voltage):
        st = advance(plant, op, st, np.array([v]), dt, substeps, method)
        out[k] = st.x[0, X2]
    return out - op.x2_rest_m[0]


def rel_rms(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.sqrt(np.mean((x - ref) ** 2)) / np.sqrt(np.mean(ref**2)))


def accuracy_study(results: Path, quick: bool = False, params=None) -> dict:
    """Run both cases for every method and step; write ``accuracy.json/.md/.png``."""
    results.mkdir(parents=True, exist_ok=True)
    substeps = [1, 2, 4] if quick else [1, 2, 4, 8, 16, 32]
    data: dict = {"metric": "relative RMS error of diaphragm displacement", "cases": {}}
    for case in ("sine_1hz", "pulse_500hz"):
        v, dt = case_voltage(case, quick)
        t0 = time.perf_counter()
        ref = reference_run(v, dt, params)
        t_ref = time.perf_counter() - t0
        entry = {"sample_dt_s": dt, "n_samples": len(v), "reference_seconds": t_ref, "methods": {}}
        for m in METHODS:
            rows = []
            for s in substeps:
                t0 = time.perf_counter()
                x = integrator_run(v, dt, s, m, params)
                rows.append({"substeps": s, "h_s": dt / s, "rel_rms_error": rel_rms(x, ref),
                             "seconds": time.perf_counter() - t0})
            h = np.array([r["h_s"] for r in rows])
            e = np.array([r["rel_rms_error"] for r in rows])
            ok = e > ORDER_FLOOR  # below it the reference's own error shows
            order = float(np.polyfit(np.log(h[ok]), np.log(e[ok]), 1)[0]) if ok.sum() >= 2 else float("nan")
            entry["methods"][m] = {"runs": rows, "observed_order": order}
        data["cases"][case] = entry
        print(f"{case}: reference {t_ref:.1f} s; " + "; ".join(
            f"{m} e(h={entry['methods'][m]['runs'][0]['h_s']:.2g})={entry['methods'][m]['runs'][0]['rel_rms_error']:.2e} "
            f"order {entry['methods'][m]['observed_order']:.2f}" for m in METHODS))
    _write(results, data, quick)
    return data


def _write(results: Path, data: dict, quick: bool) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tmp = results / "accuracy.json.tmp"
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(results / "accuracy.json")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, (case, entry) in zip(axes, data["cases"].items()):
        for m, me in entry["methods"].items():
            h = [r["h_s"] for r in me["runs"]]
            e = [r["rel_rms_error"] for r in me["runs"]]
            ax.loglog(h, e, "o-", label=f"{m} (order {me['observed_order']:.2f})")
        ax.axhline(0.01, color="k", ls=":", lw=1, label="1 % goal")
        if case == "pulse_500hz":
            ax.axvline(ENV_DT / 2, color="grey", ls="--", lw=1, label="env default h (20 us / 2)")
        ax.set_xlabel("integrator step h [s]")
        ax.set_ylabel("relative RMS error of displacement")
        ax.set_title(case)
        ax.legend(fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("Integrators vs piecewise Radau (rtol 1e-10) -- piezohyd accuracy")
    fig.tight_layout()
    fig.savefig(results / "accuracy.png", dpi=110)
    plt.close(fig)
    lines = ["# Integrator accuracy", "",
             "Regenerate: `piezohyd accuracy`" + (" (this file: --quick)" if quick else "") + ".", "",
             "Relative RMS error of the diaphragm displacement against a piecewise Radau reference (rtol 1e-10), same forcing.",
             f"Observed order: least-squares slope over the steps whose error exceeds {ORDER_FLOOR:g} "
             "(smaller errors sit at the reference's floor, ~1e-7; 'nan' where fewer than two do).",
             "The environment's default is a 20 us control step with 2 substeps (h = 10 us): see the pulse case.", ""]
    for case, entry in data["cases"].items():
        lines += [f"## {case} (samples every {entry['sample_dt_s']:g} s, {entry['n_samples']} samples; "
                  f"reference took {entry['reference_seconds']:.1f} s)", "",
                  "| method | " + " | ".join(f"h = {r['h_s']:.3g} s" for r in entry['methods']['ros2']['runs']) + " | observed order |",
                  "|---|" + "---|" * (len(entry['methods']['ros2']['runs']) + 1)]
        for m, me in entry["methods"].items():
            lines.append(f"| {m} | " + " | ".join(f"{r['rel_rms_error']:.2e}" for r in me["runs"]) + f" | {me['observed_order']:.2f} |")
        lines.append("")
    lines.append("![accuracy](accuracy.png)")
    tmp = results / "accuracy.md.tmp"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(results / "accuracy.md")
