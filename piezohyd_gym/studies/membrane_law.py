"""The membrane laws against their strain energy: the table and figure of ``docs/design/membrane-law.md``.

For each clamped kinematics (``"clamped_cavity"``: the meridional arc stretch in the Laplace
law; ``"clamped_cavity_energy"``: the area stretch and ``P_el = dU/dV``) at a few apex
heights: the stretch squared against the shape's area ratio, the ratio of the energy's
gradient to the law's force ``dU/dx / (A_eff P_el)``, and the elastic work
``int_0^x A_eff P_el dx`` over the strain energy ``U = pi R^2 H W(lambda)`` of the law's
stretch.  Both are 1 for a law that conserves energy.

Regenerate: ``python -m piezohyd_gym.studies.membrane_law`` (writes
``results/membrane_law.(md|json)`` and ``docs/img/membrane_law.png``; a few seconds).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.integrate import quad

from piezohyd_gym.physics import diaphragm as dia
from piezohyd_gym.physics.model import load_params

__all__ = ["POINTS", "ratio_rows", "report"]

#: (label, u = h / R): small deflection, mid cap, the hemisphere, and the skirt
POINTS = (
    ("small (u = 0.01)", 0.01),
    ("cap (u = 0.5)", 0.5),
    ("hemisphere (u = 1)", 1.0),
    ("skirt (u = 1.43)", 1.0 + (2.0 - 0.5 * np.pi)),
    ("skirt (u = 2)", 2.0),
    ("skirt (u = 2.33)", 1.0 + (2.9 - 0.5 * np.pi)),
)
LAWS = ("clamped_cavity", "clamped_cavity_energy")


def _grad_energy(d, x: float, e: float) -> float:
    """dU/dx by a central difference of the strain energy (step e [m])."""
    return float((dia.strain_energy(x + e, d) - dia.strain_energy(x - e, d)) / (2.0 * e))


def _work(d, x: float) -> float:
    pts = [d.radius_m] if x > d.radius_m else None
    return quad(lambda s: float(dia.area(s, d) * dia.pressure(s, d)), 0.0, x, points=pts, limit=200)[0]


def ratio_rows(params="calibrated") -> list[dict]:
    """One row per (law, point): stretch^2, area ratio, dU/dx / (A_eff P_el), work / U.

    The moduli are those of ``params`` (the two laws with the same moduli: the ratios are a
    property of the law; with the small-deflection point the gradient is the series of the
    stretch's strain, 4/3 for the arc stretch)."""
    p = load_params(params)
    rows = []
    for law in LAWS:
        d = p.replace(diaphragm={"kinematics": law}).diaphragm
        R = d.radius_m
        for label, u in POINTS:
            x = u * R
            h = abs(x)
            area_ratio = (2.0 * h / R) if h > R else 1.0 + (h / R) ** 2
            force = float(dia.area(x, d) * dia.pressure(x, d))
            rows.append(
                {
                    "law": law,
                    "point": label,
                    "u": float(u),
                    "stretch_sq": float(dia.stretch(x, d)) ** 2,
                    "area_ratio": float(area_ratio),
                    # the energy is ~u^4 at small u: a step relative to x keeps its difference accurate
                    "grad_over_force": _grad_energy(d, x, 1e-4 * x) / force,
                    "work_over_energy": _work(d, x) / float(dia.strain_energy(x, d)),
                }
            )
    return rows


def _figure(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    for name, style in (("calibrated", "-"), ("calibrated_energy", "--")):
        p = load_params(name)
        d = p.diaphragm
        x = np.linspace(0.0, 3.0 * d.radius_m, 601)
        lab = f"{name} ({d.kinematics})"
        ax[0].plot(x * 1e3, dia.pressure(x, d) / 1e3, style, label=lab)
        ax[1].plot(x * 1e3, dia.stretch(x, d), style, label=lab)
        for a in ax:
            a.axvline(d.radius_m * 1e3, color="0.7", lw=0.8)
        ax[0].axhline(p.operating.bias_pressure_pa / 1e3, color="0.7", lw=0.8, ls=":")
    ax[0].set(
        xlabel="apex height h [mm]", ylabel="P_el [kPa]", title="pressure law (calibrated moduli)", ylim=(0, 2500)
    )
    ax[1].set(xlabel="apex height h [mm]", ylabel="stretch lambda [-]", title="stretch of the same shape")
    ax[0].legend(fontsize=8)
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(results_dir: Path | str = "results", figure: Path | str | None = "docs/img/membrane_law.png") -> list[dict]:
    """Write ``membrane_law.(md|json)`` into ``results_dir`` (and the figure); return the rows."""
    rows = ratio_rows()
    results_dir = Path(results_dir)
    results_dir.mkdir(parents=True, exist_ok=True)
    (results_dir / "membrane_law.json").write_text(json.dumps(rows, indent=2))
    L = [
        "# Membrane laws against their strain energy",
        "",
        "Regenerate: `python -m piezohyd_gym.studies.membrane_law`. Moduli of the `calibrated` set for both laws; "
        "u = h / R; 1 = energy-consistent.",
        "",
        "| law | point | lambda^2 | area ratio | dU/dx / (A_eff P_el) | work / U |",
        "|---|---|---|---|---|---|",
    ]
    L += [
        f"| {r['law']} | {r['point']} | {r['stretch_sq']:.3f} | {r['area_ratio']:.3f} | "
        f"{r['grad_over_force']:.3f} | {r['work_over_energy']:.3f} |"
        for r in rows
    ]
    (results_dir / "membrane_law.md").write_text("\n".join(L) + "\n")
    if figure is not None:
        _figure(Path(figure))
    return rows


if __name__ == "__main__":  # pragma: no cover
    for r in report():
        print(r)
