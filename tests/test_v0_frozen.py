"""PiezoHydraulic-v0 stays bit-identical while the plant grows (issue 24: a change of
dynamics is a new env version).

``tests/data/record_v0_rollouts.py`` was run once per backend before the model options of
round three were added; this test runs it again, in a fresh process for each backend (the
backend is chosen at import), and compares every recorded array bit for bit.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_v0_rollouts_are_bit_identical_to_the_recording(backend, tmp_path):
    out = tmp_path / f"{backend}.npz"
    env = dict(os.environ, PIEZOHYD_BACKEND=backend)
    subprocess.run([sys.executable, str(DATA / "record_v0_rollouts.py"), str(out)], env=env, check=True)
    want = np.load(DATA / f"v0_rollouts_{backend}.npz")
    got = np.load(out)
    assert sorted(got.files) == sorted(want.files)
    for key in want.files:
        a, b = got[key], want[key]
        assert a.shape == b.shape, key
        differ = np.flatnonzero(np.ascontiguousarray(a).view(np.uint8) != np.ascontiguousarray(b).view(np.uint8))
        assert differ.size == 0, f"{key}: {differ.size} bytes differ from the v0 recording (first at {differ[0]})"
