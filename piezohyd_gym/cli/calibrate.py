"""``piezohyd calibrate``: fit the open parameters to the paper's Table 2 (or ``--check`` the fit)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from piezohyd_gym._number_readers import open_fraction
from piezohyd_gym.cli._common import check_output_dir, check_output_file, results_dir
from piezohyd_gym.studies.calibration import calibrate, calibration_check

__all__ = ["register", "run"]


def run(a: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    results = check_output_dir(results_dir(a), "--results")
    if a.check:
        calibration_check(results, loop_target=a.loop_target, chamber2_fraction=a.chamber2_fraction)
        print(f"wrote {results}/calibration_check.(json|md) in {time.perf_counter() - t0:.1f} s")
        return 0
    out_config = check_output_file(a.out or results / "calibration" / "actuator_calibrated.toml", "--out")
    out = calibrate(
        out_config=out_config, results_dir=results, loop_target=a.loop_target, chamber2_fraction=a.chamber2_fraction
    )
    print(
        f"wrote {out_config} (and actuator_paper_refit.toml beside it) and {results}/table2_comparison.(csv|md) "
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
        help="parameter file to write (default <results>/calibration/actuator_calibrated.toml; "
        "in the project, --out configs/actuator_calibrated.toml updates the shipped set)",
    )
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
