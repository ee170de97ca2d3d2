"""Smoke test of the installed wheel, run by .ci/run from an empty folder outside the repository.

    python wheel_smoke.py core   # the core dependencies only
    python wheel_smoke.py rl     # with the [rl] extra: the benchmark's quick mode on the shipped models

Checks that the package imports from site-packages (not from a checkout), that its data
(parameter sets, configs, models) comes with it, that commands write under ./results of
the working directory and nothing into site-packages.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def snapshot(root: Path) -> dict[str, int]:
    return {str(p): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts}


def main(mode: str) -> None:
    import gymnasium as gym
    import numpy as np

    import piezohyd_gym as pg

    pkg = Path(pg.__file__).resolve().parent
    assert "site-packages" in pkg.parts, f"imported from {pkg}, not from the installed wheel"
    cwd = Path.cwd()
    assert not (cwd / "piezohyd_gym").exists() and not (cwd / "pyproject.toml").exists(), "run me outside the repo"
    site = pkg.parent
    assert not (site / "agents").exists(), "the wheel installed a top-level 'agents' package"
    before = snapshot(pkg)

    env = gym.make("PiezoHydraulic-v0")
    obs, info = env.reset(seed=0)
    for _ in range(10):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and np.isfinite(r)
    venv = gym.make_vec("PiezoHydraulic-v0", num_envs=4)
    obs, _ = venv.reset(seed=0)
    obs, r, *_ = venv.step(venv.action_space.sample())
    assert obs.shape == (4, 17) and np.isfinite(r).all()
    names = pg.available_params()
    assert set(names) >= {"calibrated", "uncalibrated", "paper", "paper_refit"}, names
    for n in names:
        pg.load_params(n)
    dt = 2e-5
    t = np.arange(2000) * dt
    res = pg.simulate(500 * (1 - np.cos(2 * np.pi * 50 * t)), dt)
    assert np.isfinite(res.displacement).all() and res.displacement.max() > 1e-4
    from piezohyd_gym.physics import core

    assert core.resolve_backend() == "numba", "numba (a core dependency) is not in use"
    from piezohyd_gym.package_data import published_benchmark_dir

    pub = published_benchmark_dir()
    assert pub is not None and pkg in pub.resolve().parents, f"published tables not in the wheel: {pub}"
    assert (pub / "benchmark.csv").is_file() and (pub / "generalization.csv").is_file(), pub

    out = subprocess.run(["piezohyd", "--help"], capture_output=True, text=True, check=True).stdout
    assert "benchmark" in out and "train" in out
    if mode == "core":
        r = subprocess.run(["piezohyd", "train", "--algo", "ppo"], capture_output=True, text=True)
        assert r.returncode == 2 and 'pip install "piezohyd-gym[rl]"' in r.stderr and "Traceback" not in r.stderr, r
        print("  [rl] missing:", r.stderr.strip())
    else:
        subprocess.run(["piezohyd", "benchmark", "--track", "legacy_v0", "--quick"], check=True)
        bench = cwd / "results" / "quick" / "benchmark" / "benchmark.csv"
        rows = bench.read_text().splitlines()
        assert any(line.startswith("ppo_s0,") for line in rows), rows
        print(f"  benchmark --track legacy_v0 --quick on the shipped models: {len(rows) - 1} controllers in {bench}")
        # the v1 tracks from the installed package data (track files, gains), the oracle live
        subprocess.run(["piezohyd", "benchmark", "--quick", "--episodes", "2"], check=True)
        for track in ("ideal", "deploy"):
            rows = (cwd / "results" / "quick" / "tracks" / track / "track.csv").read_text().splitlines()
            assert any(line.startswith("oracle_mpc,oracle,") for line in rows), rows
            assert any(line.startswith("inverse_ff_dob,classical,") for line in rows), rows
            # the learned controllers shipped for the track (package data models/<track>/)
            assert any(line.startswith("td3_dagger_s0,sb3,") for line in rows), rows
        print("  benchmark --quick: both tracks, with the oracle and the shipped learned controllers")
    assert snapshot(pkg) == before, "a command wrote into the installed package"
    print(f"wheel smoke test ({mode}) passed: {pkg}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "core")
