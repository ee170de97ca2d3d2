"""The shipped models were trained on the env the current code builds.

Each shipped model's ``.json`` (package data ``piezohyd_gym.models``) records the resolved
env config it was trained on (``piezohyd train``: every ``EnvConfig`` field, the parameter
set's fingerprint, the config fingerprint).  That record must equal what the current
``EnvConfig`` builds from the model's ``env_kwargs``: the current defaults, except the
keyword arguments its config set on purpose.  A model whose json predates the record is
an expected failure (strict: once retrained, the record is there and the test is a plain
pass or fail).
"""

from __future__ import annotations

import copy
import json
from importlib import resources

import pytest

from piezohyd_gym.agents.rl.provenance import ENV_RECORD_KEYS, env_config_mismatch, training_record

MODELS = "piezohyd_gym.models"


def _metadata() -> dict[str, dict]:
    root = resources.files(MODELS)
    return {
        p.name[: -len(".json")]: json.loads(p.read_text())
        for p in sorted(root.iterdir(), key=lambda q: q.name)
        if p.name.endswith(".json") and root.joinpath(p.name[: -len(".json")] + ".zip").is_file()
    }


def _cases():
    out = []
    for name, meta in _metadata().items():
        marks = []
        if not all(k in meta for k in ENV_RECORD_KEYS):
            marks.append(pytest.mark.xfail(strict=True, reason="model predates the env-config record: retrain"))
        out.append(pytest.param(name, meta, id=name, marks=marks))
    return out


def test_every_shipped_model_has_its_json():
    root = resources.files(MODELS)
    zips = sorted(p.name[: -len(".zip")] for p in root.iterdir() if p.name.endswith(".zip"))
    assert zips, "no shipped model"
    assert sorted(_metadata()) == zips


@pytest.mark.parametrize(("name", "meta"), _cases())
def test_shipped_model_matches_the_current_env(name, meta):
    diff = env_config_mismatch(meta)
    assert diff is not None, f"{name}.json has no env-config record ({', '.join(ENV_RECORD_KEYS)}): retrain {name}"
    assert not diff, (
        f"{name} was trained on another env config than the current env builds from its env_kwargs "
        f"{meta.get('env_kwargs')!r}; differing fields:\n  " + "\n  ".join(diff) + f"\nretrain {name}"
    )


# ------------------------------------------------------------ the tracks' learned models
def _track_models() -> list:
    """``(track folder, stem, meta)`` of every model in ``piezohyd_gym.models/<track>/``."""
    root = resources.files(MODELS)
    out = []
    for folder in sorted(
        (p for p in root.iterdir() if p.is_dir() and not p.name.startswith("_")), key=lambda q: q.name
    ):
        for p in sorted(folder.iterdir(), key=lambda q: q.name):
            if p.name.endswith(".safetensors"):
                stem = p.name[: -len(".safetensors")]
                meta = json.loads(folder.joinpath(stem + ".json").read_text())
                out.append(pytest.param(folder.name, stem, meta, id=f"{folder.name}/{stem}"))
    return out


@pytest.mark.parametrize(("track", "stem", "meta"), _track_models())
def test_a_track_model_was_trained_on_its_track_as_it_is_now(track, stem, meta):
    from piezohyd_gym.agents.evaluation.tracks import load_track

    assert meta["track"] == {"name": track, "digest": load_track(track).digest}, (
        f"{track}/{stem} was trained on another version of the {track} track: retrain it"
    )
    assert env_config_mismatch(meta) == [], f"{track}/{stem}: {env_config_mismatch(meta)}"
    for key in ("wall_time_s", "machine", "package_version"):
        assert key in meta, f"{track}/{stem}.json lacks its training budget's {key}"


# ---------------------------------------------------------------- the check itself
def _meta(env_kwargs: dict) -> dict:
    return json.loads(json.dumps({"env_kwargs": env_kwargs, **training_record(env_kwargs)}))


def test_a_record_of_the_current_env_matches():
    assert env_config_mismatch(_meta({})) == []
    assert env_config_mismatch(_meta({"max_episode_steps": 500, "ambient_range": (0.0, 300e3)})) == []
    assert env_config_mismatch({"env_kwargs": {}}) is None  # no record: cannot tell


def test_the_differences_are_named_field_by_field():
    meta = _meta({"max_episode_steps": 500})
    old = copy.deepcopy(meta)
    old["env_config"]["dt"] = 1e-5  # an older default
    old["env_config"]["params"]["fingerprint"] = "0123456789abcdef"  # other parameter values
    del old["env_config"]["seat_gap_m"]  # a field the env gained since
    old["env_config"]["retired"] = 1  # one it lost
    old["env_config_fingerprint"] = "ffffffffffffffff"
    diff = env_config_mismatch(old)
    fields = [d.split(":", 1)[0] for d in diff]
    assert fields == ["params", "dt", "seat_gap_m", "retired", "env_config_fingerprint"], diff
    assert "model 1e-05, current env 2e-05" in diff[1]
    # a deliberate setting that the record does not carry
    bad = copy.deepcopy(meta)
    bad["env_config"]["max_episode_steps"] = 1000
    assert any("the model's config sets 500" in d for d in env_config_mismatch(bad))
