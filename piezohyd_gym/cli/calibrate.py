"""``piezohyd calibrate``: fit the open parameters to the paper's Table 2 (or ``--check`` the fit)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from piezohyd_gym._number_readers import open_fraction
from piezohyd_gym.cli._common import check_output_dir, check_output_file, results_dir
from piezohyd_gym.errors import InputError
from piezohyd_gym.physics.model import load_params
from piezohyd_gym.studies.calibration import DEFAULT_BASE, DEFAULT_NAME, calibrate, calibration_check

__all__ = ["register", "run"]


def run(a: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    results = check_output_dir(results_dir(a), "--results")
    base = str(a.base)
    try:  # an unknown set or a bad file: one line naming the flag, before anything runs
        load_params(base)
    except ValueError as exc:
        raise InputError(f"--base {base}: {exc}") from None
    if a.check:
        command = "piezohyd calibrate --check" + ("" if base == DEFAULT_BASE else f" --base {base}")
        calibration_check(
            results, loop_target=a.loop_target, chamber2_fraction=a.chamber2_fraction, base=base, command=command
        )
        print(f"wrote {results}/calibration_check.(json|md) in {time.perf_counter() - t0:.1f} s")
        return 0
    out_config = check_output_file(a.out or results / "calibration" / f"actuator_{a.name}.toml", "--out")
    out = calibrate(
        out_config=out_config,
        results_dir=results,
        loop_target=a.loop_target,
        chamber2_fraction=a.chamber2_fraction,
        base=base,
        name=a.name,
    )
    refit = "beside it" if base == DEFAULT_BASE else f"in {results}"
    print(
        f"wrote {out_config} (and actuator_paper_refit.toml {refit}) and {results}/table2_comparison.(csv|md) "
        f"in {time.perf_counter() - t0:.1f} s; worst error {out['worst_error_pct']:.2f} %"
    )
    return 0


def register(sub) -> None:
    """Add the ``calibrate`` subparser to ``sub`` (the subparsers of ``piezohyd``)."""
    c = sub.add_parser("calibrate", help="fit the model to the paper's Table 2")
    c.add_argument(
        "--out",
        type=Path,
        default=None,
        help="parameter file to write (default <results>/calibration/actuator_<name>.toml; "
        "in the project, --out configs/actuator_calibrated.toml updates the shipped set)",
    )
    c.add_argument(
        "--base",
        default=DEFAULT_BASE,
        help="parameter set the fit starts from, a shipped set name or a .toml path; its model form "
        f"(kinematics, bulk modulus law, bias) is kept (default {DEFAULT_BASE}; e.g. uncalibrated_energy "
        "for the energy-consistent membrane law). With another base the paper-form refit goes to <results>",
    )
    c.add_argument("--name", default=DEFAULT_NAME, help=f"name of the calibrated set written (default {DEFAULT_NAME})")
    c.add_argument("--results", type=Path, default=None, help="folder for table2_comparison.* (default ./results)")
    c.add_argument(
        "--loop-target",
        type=open_fraction,
        default=0.12,
        help="assumed stack minor-loop width, fraction of the 1000 V stroke, in (0, 1) (default 0.12)",
    )
    c.add_argument(
        "--chamber2-fraction",
        type=open_fraction,
        default=0.25,
        help="V20 / (V1 + V20), the share of the oil volume in chamber 2, in (0, 1) (default 0.25)",
    )
    c.add_argument(
        "--check",
        action="store_true",
        help="instead of fitting, check the fit is falsifiable: leave-one-out, fake tables, "
        "identifiability; writes <results>/calibration_check.(json|md) (a few minutes)",
    )
    c.set_defaults(func=run)
