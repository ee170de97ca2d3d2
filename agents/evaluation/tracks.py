"""Benchmark tracks: the worlds a controller is scored in, shipped as package data.

A track is one TOML file, ``configs/track_<name>.toml`` (:data:`TRACKS`), read by the
benchmark, the trainers, the gain tuning and ``piezohyd evaluate`` through :func:`load_track`:

* ``[track]``: ``name`` (the file's), ``title``, ``env_id`` (a registered id: its
  registration's keywords come first), ``gains`` (the classical controllers' gains file in
  ``configs/``, written by ``piezohyd gains --track <name>``) and ``reference`` (the classical
  controller the ratios and the share of the gap to the oracle are taken against);
* ``[env]``: keyword arguments of ``gymnasium.make`` on top of the registration's;
* ``[seeds]``: the frozen test blocks, ``test = [first, episodes]`` (the track's table) and
  ``test_extended`` (a larger block for confirming a result);
* ``[sources]`` (optional): where each sensor level comes from, carried into scorecards.

The shipped tracks: ``ideal`` (v1, exact sensors, nominal plant), ``deploy`` (v1 with plant
variation, temperature, real sensors and a step of delay: docs/design/tracks.md derives its
numbers) and ``legacy_v0`` (v0 as the first rounds benchmarked it).

**Seeds.**  Every block of episode seeds the project uses is in :data:`SEED_USES`, one table,
and the test blocks of the tracks are disjoint from all of them
(:func:`check_not_test_seeds` refuses a training, tuning or selection block that reaches a test
block; ``tests/test_tracks.py`` reads the seeds the trainers, tuners and gain tuning use and
checks them).  A track is identified by the content hash of its file (:attr:`Track.digest`):
the oracle's cache and the scorecards record it.
"""

from __future__ import annotations

import hashlib
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

from piezohyd_gym.errors import InputError
from piezohyd_gym.package_data import CONFIGS_PACKAGE

__all__ = [
    "TRACKS",
    "DEFAULT_TRACK",
    "SeedBlock",
    "Track",
    "load_track",
    "shipped_tracks",
    "frozen_blocks",
    "check_not_test_seeds",
    "clear_of_test_blocks",
    "SEED_USES",
]

#: the shipped tracks, in table order
TRACKS = ("ideal", "deploy", "legacy_v0")
#: the track of ``piezohyd benchmark`` / ``evaluate`` without ``--track``
DEFAULT_TRACK = "ideal"

#: every other block of episode seeds the project uses: (what, first, last); the tracks' test
#: blocks are disjoint from each (the trainers' sub-env seeds ``s + i`` and the gain tuning's are
#: checked where they are chosen, :func:`check_not_test_seeds`)
SEED_USES: tuple[tuple[str, int, int], ...] = (
    ("piezohyd gains: tuning episodes (seed + episodes <= 10000)", 0, 9_999),
    ("generalization conditions (agents/benchmark/generalization.py SEED_BLOCK)", 20_000, 29_999),
    ("robustness sensitivity study (studies/sensitivity.py SEED)", 500_000, 599_999),
    ("evaluation episodes during training and tuning (eval_seed)", 1_000_000, 1_099_999),
    ("piezohyd distill: DAgger rounds and validation (agents/rl/dagger.py SEED_BLOCK)", 2_000_000, 2_999_999),
)

_KEYS = {
    "track": {"name", "title", "env_id", "gains", "reference"},
    "env": None,  # any env keyword; EnvConfig checks them
    "seeds": {"test", "test_extended"},
    "sources": None,
}


@dataclass(frozen=True)
class SeedBlock:
    """Episodes seeded ``first .. first + count - 1`` (episode ``i`` gets ``first + i``)."""

    first: int
    count: int

    def __post_init__(self):
        for k in ("first", "count"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int):
                raise InputError(f"seed block {k} must be an integer, got {v!r}")
        if self.first < 0 or self.count < 1:
            raise InputError(f"seed block must have first >= 0 and count >= 1, got [{self.first}, {self.count}]")

    @property
    def last(self) -> int:
        return self.first + self.count - 1

    def overlaps(self, first: int, count: int) -> bool:
        """Whether seeds ``first .. first + count - 1`` meet this block."""
        return first <= self.last and first + count - 1 >= self.first

    def __str__(self) -> str:
        return f"{self.first}-{self.last}"


@dataclass(frozen=True)
class Track:
    """One track file, read and checked (:func:`load_track`)."""

    name: str
    title: str
    env_id: str
    env_kwargs: Mapping[str, Any]
    gains_file: str
    reference: str
    test: SeedBlock
    test_extended: SeedBlock
    sources: Mapping[str, str] = field(default_factory=dict)
    path: Path | None = None
    digest: str = ""  # sha256 of the file's bytes

    def block(self, which: str = "test") -> SeedBlock:
        """``"test"`` or ``"test-extended"`` (``"test_extended"``)."""
        key = which.replace("-", "_")
        if key not in ("test", "test_extended"):
            raise InputError(f"test set must be 'test' or 'test-extended', got {which!r}")
        return getattr(self, key)

    @cached_property
    def make_kwargs(self) -> dict[str, Any]:
        """The keywords of the env: the registration's of ``env_id``, then the track's."""
        import gymnasium as gym

        import piezohyd_gym  # noqa: F401 -- registers the ids
        from piezohyd_gym.envs import v0_on_purpose

        with v0_on_purpose():
            spec = gym.spec(self.env_id)
        return {**dict(spec.kwargs), **dict(self.env_kwargs)}

    def config(self, **overrides):
        """The :class:`~piezohyd_gym.envs.config.EnvConfig` of the track's env (``overrides`` on top)."""
        from piezohyd_gym.envs.config import EnvConfig

        return EnvConfig.from_kwargs({**self.make_kwargs, **overrides})

    def make_vec(self, num_envs: int, **overrides):
        """The native vector env of the track (``overrides``: e.g. ``max_episode_steps``)."""
        import gymnasium as gym

        from piezohyd_gym.envs import v0_on_purpose

        with v0_on_purpose():
            return gym.make_vec(self.env_id, num_envs=int(num_envs), **{**dict(self.env_kwargs), **overrides})

    def make(self, **overrides):
        """One env of the track (``gymnasium.make``)."""
        import gymnasium as gym

        from piezohyd_gym.envs import v0_on_purpose

        with v0_on_purpose():
            return gym.make(self.env_id, **{**dict(self.env_kwargs), **overrides})

    def gains(self) -> dict[str, dict[str, Any]]:
        """The track's tuned gains (``{controller: {parameter: value}}``; ``{}`` when not tuned yet)."""
        from piezohyd_gym.agents.controllers.base import shipped_gains

        return shipped_gains(self.gains_file)

    def describe(self) -> dict[str, Any]:
        """What a scorecard records of the track."""
        return {
            "name": self.name,
            "title": self.title,
            "env_id": self.env_id,
            "env_kwargs": dict(self.env_kwargs),
            "test": str(self.test),
            "test_extended": str(self.test_extended),
            "reference": self.reference,
            "digest": self.digest,
            "sources": dict(self.sources),
        }


def _shipped(name: str) -> Path:
    return Path(str(resources.files(CONFIGS_PACKAGE) / f"track_{name}.toml"))


def _pair(section: str, key: str, v: Any) -> SeedBlock:
    if not (isinstance(v, list) and len(v) == 2):
        raise InputError(f"[{section}] {key} must be [first, episodes], got {v!r}")
    return SeedBlock(*v)


def load_track(track: str | Path | Track) -> Track:
    """A shipped track by name (:data:`TRACKS`) or a track file by path; ``InputError`` naming
    what is wrong (an unknown name lists the shipped ones; an unknown key, a missing one, an
    env keyword the env refuses, a test block that meets a training or tuning block)."""
    if isinstance(track, Track):
        return track
    text = str(track)
    if text in TRACKS:
        path = _shipped(text)
    elif text.endswith(".toml") or Path(text).is_file():
        path = Path(text)
        if not path.is_file():
            raise InputError(f"track file {text!r} does not exist")
    else:
        raise InputError(f"unknown track {text!r}; shipped: {', '.join(TRACKS)} (or a track file, *.toml)")
    raw = path.read_bytes()
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"track file {path}: not TOML: {exc}") from None
    for sec in data:
        if sec not in _KEYS:
            raise InputError(f"track file {path}: unknown section [{sec}]; expected {sorted(_KEYS)}")
    for sec, keys in _KEYS.items():
        got = data.get(sec, {})
        if not isinstance(got, dict):
            raise InputError(f"track file {path}: [{sec}] must be a table")
        if keys is not None:
            if set(got) - keys:
                raise InputError(f"track file {path}: unknown keys in [{sec}]: {sorted(set(got) - keys)}")
            if keys - set(got):
                raise InputError(f"track file {path}: missing keys in [{sec}]: {sorted(keys - set(got))}")
    t, s = data["track"], data["seeds"]
    env_kwargs = {k: (tuple(v) if isinstance(v, list) else v) for k, v in data.get("env", {}).items()}
    try:
        out = Track(
            name=str(t["name"]),
            title=str(t["title"]),
            env_id=str(t["env_id"]),
            env_kwargs=MappingProxyType(env_kwargs),
            gains_file=str(t["gains"]),
            reference=str(t["reference"]),
            test=_pair("seeds", "test", s["test"]),
            test_extended=_pair("seeds", "test_extended", s["test_extended"]),
            sources=MappingProxyType({str(k): str(v) for k, v in data.get("sources", {}).items()}),
            path=path,
            digest=hashlib.sha256(raw).hexdigest(),
        )
    except InputError as exc:
        raise InputError(f"track file {path}: {exc}") from None
    if out.test.overlaps(out.test_extended.first, out.test_extended.count):
        raise InputError(f"track file {path}: test {out.test} and test_extended {out.test_extended} overlap")
    for block in (out.test, out.test_extended):
        for what, lo, hi in SEED_USES:
            if block.overlaps(lo, hi - lo + 1):
                raise InputError(f"track file {path}: test block {block} meets the seeds of {what} ({lo}-{hi})")
    try:
        out.config()
    except Exception as exc:  # the env's own message names the keyword
        raise InputError(f"track file {path}: [env] {exc}") from None
    return out


def shipped_tracks() -> dict[str, Track]:
    """Every shipped track, by name."""
    return {name: load_track(name) for name in TRACKS}


def frozen_blocks() -> list[tuple[str, SeedBlock]]:
    """``(track/test set, block)`` of every shipped track's test and test-extended blocks."""
    out = []
    for name, tr in shipped_tracks().items():
        out += [(f"{name}/test", tr.test), (f"{name}/test-extended", tr.test_extended)]
    return out


def check_not_test_seeds(first: int, count: int, what: str) -> None:
    """``InputError`` when episode seeds ``first .. first + count - 1`` -- a block used to train,
    tune or select -- meet a shipped track's test block (named)."""
    for name, block in frozen_blocks():
        if block.overlaps(int(first), int(count)):
            raise InputError(
                f"{what}: seeds {first}-{int(first) + int(count) - 1} meet the frozen test block {name} "
                f"({block}); train, tune and select on other seeds"
            )


def clear_of_test_blocks(first: int, count: int, stride: int = 7919) -> int:
    """``first``, moved on by ``stride`` until seeds ``first .. first + count - 1`` meet no test
    block (a resumed training run's reseeding: deterministic, and never a test episode)."""
    first = int(first)
    blocks = [b for _, b in frozen_blocks()]
    while any(b.overlaps(first, count) for b in blocks):
        first += stride
    return first
