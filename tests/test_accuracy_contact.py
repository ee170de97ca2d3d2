"""The accuracy study's contact case: TR-BDF2 with the valve seat at the env's step against
the event-restarted Radau reference (quick drive, 690 kPa: the case with the larger error
in results/accuracy.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from piezohyd_gym.physics.valve import SeatParams
from piezohyd_gym.studies import accuracy

P0 = 690e3
REPO_RESULTS = Path(__file__).resolve().parents[1] / "results" / "accuracy.json"


@pytest.fixture(scope="module")
def quick_entry():
    return accuracy.contact_case(
        quick=True,
        ambients=(P0,),
        refinements=(1, SeatParams().contact_refinement),
        bands=(SeatParams().jacobian_band_m,),
        timing_rows=1,
        halved_step=False,
        check_reference=False,
    )


def _runs(entry):
    return {r["contact_refinement"]: r for r in entry["ambients"][f"{P0:g}"]["runs"] if r["coarse_try"]}


@pytest.mark.slow
def test_contact_drive_seats_and_unseats():
    v = accuracy.contact_voltage(quick=True)
    assert np.max(np.abs(np.diff(v, prepend=0.0))) <= accuracy.SLEW_V + 1e-9  # slew-limited like the env
    assert set(np.unique(v)) >= {accuracy.CONTACT_OPEN_V, accuracy.CONTACT_SEATED_V}


@pytest.mark.slow
def test_env_step_error_with_contact_within_bound(quick_entry):
    """Measured (quick drive, 690 kPa, h = 10 us, refinement 16, band 5 um, one-step try):
    opening RMS 0.00074 (0.00096 refining every substep at the seat), opening max 0.0049,
    displacement rel. RMS 2.9e-4; bounds ~3x that."""
    amb = quick_entry["ambients"][f"{P0:g}"]
    assert 0.3 < amb["reference_seated_fraction"] < 0.7  # the drive really seats and unseats
    assert amb["reference_restarts"] >= 4  # touches and releases were located by events
    d = _runs(quick_entry)[SeatParams().contact_refinement]
    assert not d["diverged"]
    assert d["opening_rms_error"] < 3e-3
    assert d["opening_max_error"] < 0.015
    assert d["rel_rms_error"] < 1e-3
    assert d["max_penetration_m"] == pytest.approx(amb["reference_max_penetration_m"], abs=0.1e-6)


@pytest.mark.slow
def test_no_refinement_is_reported_worse_not_raised(quick_entry):
    runs = _runs(quick_entry)
    r1, d = runs[1], runs[SeatParams().contact_refinement]
    if r1["diverged"]:  # what it does at 10 us: the contact stiffness met explicitly
        assert r1["opening_rms_error"] is None and r1["max_penetration_m"] is None
    else:
        assert r1["opening_rms_error"] > 3 * d["opening_rms_error"]
    json.dumps(quick_entry, allow_nan=False)  # None, not NaN: the report stays valid JSON


@pytest.mark.slow
def test_cases_subset_merges_into_existing_report(tmp_path, monkeypatch, quick_entry):
    prev = json.loads(REPO_RESULTS.read_text())
    kept = {"pulse_500hz": prev["cases"]["pulse_500hz"]}
    (tmp_path / "accuracy.json").write_text(json.dumps({"metric": prev["metric"], "cases": kept}))
    monkeypatch.setattr(accuracy, "contact_case", lambda quick, params: json.loads(json.dumps(quick_entry)))
    data = accuracy.accuracy_study(tmp_path, quick=False, cases=["contact"])
    assert list(data["cases"]) == ["pulse_500hz", "contact"]
    assert data["cases"]["pulse_500hz"] == kept["pulse_500hz"]  # untouched
    assert data["cases"]["contact"]["command"] == "piezohyd accuracy --cases contact"
    md = (tmp_path / "accuracy.md").read_text()
    assert "## pulse_500hz" in md and "## contact" in md and "`piezohyd accuracy --cases contact` (contact)" in md
    assert (tmp_path / "accuracy.png").stat().st_size > 0


def test_unknown_case_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown accuracy case"):
        accuracy.accuracy_study(tmp_path, cases=["nope"])
