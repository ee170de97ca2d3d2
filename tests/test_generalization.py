"""Generalization conditions: the table, the user targets, n/a cells, skipped conditions, the files."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from test_benchmark import ConstantVoltage

from piezohyd_gym.agents.benchmark.generalization import (
    CONDITIONS,
    EPISODES,
    SEED_BLOCK,
    Condition,
    run_generalization,
    sine_targets,
    step_targets,
)
from piezohyd_gym.agents.benchmark.run import run_benchmark
from piezohyd_gym.agents.evaluation.metrics import DEFAULT_EPISODES, DEFAULT_SEED
from piezohyd_gym.agents.evaluation.rollout import rollout
from piezohyd_gym.envs.config import EnvConfig, observation_bounds


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_conditions_have_their_own_disjoint_seeds():
    names = [c.name for c in CONDITIONS]
    assert len(set(names)) == len(names)
    spans = sorted((c.seed, c.seed + EPISODES - 1) for c in CONDITIONS)
    for (lo, hi), (lo2, _) in zip(spans, spans[1:]):
        assert hi < lo2, "two conditions share episode seeds"
    for lo, hi in spans:
        assert SEED_BLOCK[0] <= lo and hi <= SEED_BLOCK[1]
        assert hi < DEFAULT_SEED or lo > DEFAULT_SEED + DEFAULT_EPISODES - 1  # never the benchmark's episodes


@pytest.mark.parametrize("cond", [c for c in CONDITIONS if not c.missing_keywords()], ids=lambda c: c.name)
def test_every_runnable_condition_keeps_the_observation_the_models_were_trained_on(cond):
    """Longer episodes, other ranges, user targets: the same observation layout and bounds."""
    cfg = EnvConfig.from_kwargs({**cond.env_kwargs, "max_episode_steps": 1000 * cond.steps_factor})
    for a, b in zip(observation_bounds(cfg), observation_bounds(EnvConfig())):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("fn", [sine_targets, step_targets])
def test_user_targets_are_openings_and_reach_the_env(fn):
    cfg = EnvConfig(max_episode_steps=300)
    tgt = fn(np.random.default_rng(0), 3, cfg.n_target_samples, cfg.dt)
    assert tgt.shape == (3, cfg.n_target_samples) and tgt.min() >= 0.0 and tgt.max() <= 1.0
    assert np.ptp(tgt, axis=1).min() > 0.1  # they move
    ro = rollout(ConstantVoltage(0.0), 3, 20_000, env_kwargs={"max_episode_steps": 300}, reset_options={"target": tgt})
    np.testing.assert_allclose(ro.target, tgt[:, 1:301].T)  # the target of step k is sample k + 1


def test_unknown_keyword_skips_the_condition_and_the_oracle_is_na():
    from piezohyd_gym.agents.controllers.oracle import CachedOracle, find_cache

    caches = find_cache(EnvConfig(), Path(__file__).resolve().parents[1] / "results" / "oracle")
    assert caches
    conds = [
        Condition("later", "needs a keyword the env lacks", 29_000, {"no_such_keyword": 1}),
        Condition("long", "twice as long", 29_100, steps_factor=2),
    ]
    res = run_generalization(
        {"oracle_mpc": CachedOracle(caches), "hold": ConstantVoltage(450.0)},
        conds,
        episodes=2,
        base_env_kwargs={"max_episode_steps": 100},
    )
    assert list(res.skipped) == ["later"] and "'no_such_keyword'" in res.skipped["later"]
    by = {r["controller"]: r for r in res.rows}
    assert [c.name for c in res.conditions] == ["long"] and by["hold"]["steps"] == 200
    assert by["oracle_mpc"]["status"] == "n/a" and "stored" in by["oracle_mpc"]["note"]
    assert by["hold"]["status"] == "ok" and 0.0 < by["hold"]["rmse_settled"] < 1.0


def test_a_model_observing_another_size_is_na():
    class Space:
        shape = (99,)

    class Model:
        observation_space = Space()

    class Wrong(ConstantVoltage):
        model = Model()

    res = run_generalization(
        {"wrong": Wrong(0.0)},
        [Condition("c", "defaults", 29_200)],
        episodes=1,
        base_env_kwargs={"max_episode_steps": 20},
    )
    assert res.rows[0]["status"] == "n/a" and "(99,)" in res.rows[0]["note"]


def test_benchmark_writes_the_generalization_table(tmp_path):
    conds = [
        Condition("sines", "sines", 29_300, target=sine_targets),
        Condition("hot", "high ambient", 29_400, {"ambient_pressure": 1.2e6}),
        Condition("later", "not yet", 29_500, {"no_such_keyword": 1}),
    ]
    ctrls = {"hold_0V": ConstantVoltage(0.0), "hold_450V": ConstantVoltage(450.0)}
    res = run_benchmark(ctrls, out_dir=tmp_path, quick=True, n_episodes=2, generalization=conds)
    out = tmp_path / "benchmark"
    rows = _read_csv(out / "generalization.csv")
    assert {(r["controller"], r["condition"]) for r in rows} == {
        (c, k) for c in ctrls for k in ("in_distribution", "sines", "hot")
    }
    ref = {r["controller"]: float(r["rmse_settled"]) for r in rows if r["condition"] == "in_distribution"}
    assert ref == pytest.approx({r["controller"]: r["rmse_settled"] for r in res.rows}, rel=1e-5)  # csv: 6 digits
    md = (out / "benchmark.md").read_text()
    assert "## Generalization" in md and "| `sines` |" in md and "skipped: PiezoHydraulic-v0 has no keyword" in md
    assert res.generalization.episodes == 2 and "generalization" in res.files


def test_a_non_default_generalization_flag_is_in_the_regenerating_command():
    import argparse

    from piezohyd_gym.cli.benchmark import _command, add_benchmark_arguments

    p = argparse.ArgumentParser()
    add_benchmark_arguments(p)
    assert p.parse_args([]).generalization is None  # resolved: on, quick off
    assert _command(p.parse_args(["--quick", "--generalization"])) == "piezohyd benchmark --quick --generalization"
    assert _command(p.parse_args(["--no-generalization"])) == "piezohyd benchmark --no-generalization"
    assert _command(p.parse_args(["--generalization"])) == "piezohyd benchmark"
