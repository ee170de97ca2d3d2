"""Injected faults: a process killed while it publishes a result set, a corrupted kernel cache."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import piezohyd_gym._atomic as atomic_module
from piezohyd_gym._atomic import atomic_dir, recover_dir, recover_dir_for_reading
from piezohyd_gym.physics.compiled import cache as cache_module

FILES = ("a.csv", "b.md", "c.png")

# Writes set "new" over the set at argv[1] with atomic_dir, and dies (os._exit: no cleanup, no
# finally, as under SIGKILL) at the argv[2]-th file system step, printing it: before an os.replace
# (of a file inside the set or of a folder), or half-way through a folder deletion (one file deleted).
KILLED_WRITER = textwrap.dedent(
    """
    import importlib.util, os, shutil, sys
    from pathlib import Path

    # the module alone, from its file (the package's import, gymnasium and all, takes a second)
    spec = importlib.util.spec_from_file_location("_atomic", sys.argv[3])
    atomic = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(atomic)
    target, kill_at = Path(sys.argv[1]), int(sys.argv[2])
    steps = []
    real_replace, real_rmtree = os.replace, shutil.rmtree

    def step(what):
        steps.append(what)
        if len(steps) == kill_at:
            print(what, flush=True)
            return True
        return False

    def replace(src, dst, *a, **k):
        if step(f"replace {Path(src).name} -> {Path(dst).name}"):
            os._exit(9)
        return real_replace(src, dst, *a, **k)

    def rmtree(path, *a, **k):
        if step(f"rmtree {Path(path).name}"):
            files = sorted(p for p in Path(path).rglob("*") if p.is_file())
            if files:
                files[0].unlink()
            os._exit(9)
        return real_rmtree(path, *a, **k)

    os.replace, shutil.rmtree = replace, rmtree
    with atomic.atomic_dir(target) as d:
        for name in FILES:
            atomic.atomic_write_text(d / name, "new")
    print("done", flush=True)
    """
).replace("FILES", repr(FILES))


def _write_set(path: Path, content: str) -> None:
    with atomic_dir(path) as d:
        for name in FILES:
            (d / name).write_text(content)


def _set_of(folder: Path) -> str | None:
    """The content of the complete set in ``folder`` ("old"/"new"), ``None`` if there is none."""
    if not folder.is_dir():
        return None
    files = {p.name: p.read_text() for p in folder.iterdir()}
    if sorted(files) != sorted(FILES) or len(set(files.values())) != 1:
        return None
    return next(iter(files.values()))


def _killed_writes(tmp_path: Path):
    """Kill a writer publishing "new" over "old" at each of its steps in turn: yields
    (folder, the step it died at); ends when the writer gets through (asserted)."""
    for kill_at in range(1, 30):
        root = tmp_path / f"k{kill_at}"
        target = root / "benchmark"
        _write_set(target, "old")
        proc = subprocess.run(
            [sys.executable, "-c", KILLED_WRITER, str(target), str(kill_at), atomic_module.__file__],
            capture_output=True,
            text=True,
        )
        if proc.stdout.strip() == "done":
            assert proc.returncode == 0 and _set_of(target) == "new"
            assert sorted(p.name for p in root.iterdir()) == ["benchmark"]
            return
        assert proc.returncode == 9, proc.stderr
        yield target, proc.stdout.strip()
    raise AssertionError("the writer never got through")


def test_a_kill_at_any_step_of_publishing_leaves_a_complete_set(tmp_path):
    """After a kill at each step: the published folder holds a complete set, or (only between the
    two renames of the publication) the complete new set waits beside it; the reader's recovery
    then publishes the newest complete set ("new" once it was complete), and the next writer
    replaces it and leaves no temporary folder."""
    seen = []
    for target, step in _killed_writes(tmp_path):
        seen.append(step)
        new_complete = _set_of(target) == "new" or _set_of(target.with_name(".benchmark.ready.tmp")) == "new"
        if _set_of(target) is None:
            assert step == "replace .benchmark.ready.tmp -> benchmark"
            assert _set_of(target.with_name(".benchmark.ready.tmp")) == "new"
        assert recover_dir_for_reading(target) == target
        assert _set_of(target) == ("new" if new_complete else "old"), step
        _write_set(target, "next")
        assert _set_of(target) == "next" and sorted(p.name for p in target.parent.iterdir()) == ["benchmark"]
    # a kill at every step: before each of the set's three files, before its completion, before
    # each of the publication's two renames, and in the deletion of the old set
    assert seen[3:] == [
        "replace .benchmark.new.tmp -> .benchmark.ready.tmp",
        "replace benchmark -> .benchmark.old.tmp",
        "replace .benchmark.ready.tmp -> benchmark",
        "rmtree .benchmark.old.tmp",
    ]
    assert [s.split(" -> ")[1] for s in seen[:3]] == list(FILES)


def test_a_kill_between_the_renames_keeps_the_killed_runs_set(tmp_path):
    """The issue's case: killed when the published folder is gone (between the two renames).  The
    next writer's recovery publishes the set the killed run completed, not the older one."""
    gone = []
    for target, step in _killed_writes(tmp_path):
        if not target.exists():
            gone.append(step)
            recover_dir(target)
            assert _set_of(target) == "new" and sorted(p.name for p in target.parent.iterdir()) == ["benchmark"]
    assert len(gone) == 1


def test_recovery_deletes_an_unfinished_set_only_for_a_writer(tmp_path):
    """A kill while the files are written: the old set stays published; a reader leaves the
    unfinished folder (a writer may be filling it), a writer's recovery deletes it."""
    target = tmp_path / "benchmark"
    _write_set(target, "old")
    unfinished = tmp_path / ".benchmark.new.tmp"
    unfinished.mkdir()
    (unfinished / "a.csv").write_text("new")
    recover_dir(target, drop_unfinished=False)
    assert unfinished.exists() and _set_of(target) == "old"
    recover_dir(target)
    assert not unfinished.exists() and _set_of(target) == "old"


def test_a_reader_of_a_read_only_folder_finds_the_unpublished_set(tmp_path, monkeypatch):
    """Where recovery cannot rename (a read-only clone), the reader is pointed at the complete set."""
    import piezohyd_gym._atomic as atomic

    target = tmp_path / "benchmark"
    ready = tmp_path / ".benchmark.ready.tmp"
    _write_set(ready, "new")

    def read_only(src, dst):
        raise PermissionError(13, "Permission denied", str(src))

    monkeypatch.setattr(atomic.os, "replace", read_only)
    assert recover_dir_for_reading(target) == ready and not target.exists()


def test_a_benchmark_run_publishes_a_killed_runs_set_before_it_runs(tmp_path, monkeypatch):
    """Recovery at the start of ``run_benchmark``, not when its files are written a minute later."""
    import piezohyd_gym.agents.benchmark.run as bm

    class Hold:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            raise AssertionError("no episode runs here")

    _write_set(tmp_path / ".benchmark.ready.tmp", "new")

    def no_env(*a, **k):
        raise RuntimeError("stopped before the episodes")

    monkeypatch.setattr(bm, "make_eval_env", no_env)
    with pytest.raises(RuntimeError, match="stopped before the episodes"):
        bm.run_benchmark({"hold": Hold()}, out_dir=tmp_path, quick=True, n_episodes=2)
    assert _set_of(tmp_path / "benchmark") == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["benchmark"]


def test_the_published_tables_are_recovered_when_read(tmp_path, monkeypatch):
    """``published_benchmark_dir`` (what ``piezohyd benchmark`` compares with) publishes the set
    a killed ``--update-reference`` left beside ``results/benchmark/``."""
    import piezohyd_gym.package_data as package_data

    repo = tmp_path / "repo"
    (repo / "piezohyd_gym").mkdir(parents=True)
    (repo / "pyproject.toml").write_text("")
    ready = repo / "results" / ".benchmark.ready.tmp"
    ready.mkdir(parents=True)
    (ready / "benchmark.csv").write_text("controller\n")
    monkeypatch.setattr(package_data, "__file__", str(repo / "piezohyd_gym" / "package_data.py"))
    assert package_data.published_benchmark_dir() == repo / "results" / "benchmark"
    assert (repo / "results" / "benchmark" / "benchmark.csv").read_text() == "controller\n"
    assert sorted(p.name for p in (repo / "results").iterdir()) == ["benchmark"]


# ------------------------------------------------------------------ a corrupted kernel cache
def _corrupt(cache_dir: Path, how: str) -> list[Path]:
    """Spoil numba's cache files under ``cache_dir``: ``"index"``: every index (.nbi) overwritten
    with garbage; ``"data"``: every data file (.nbc) truncated to a third, the index left sound;
    ``"both"``: the data files truncated, the indexes garbage.  Returns their folders."""
    files = sorted(p for p in cache_dir.rglob("*") if p.suffix in (".nbi", ".nbc"))
    assert files, f"no cache files under {cache_dir}"
    for p in files:
        if p.suffix == ".nbi" and how in ("index", "both"):
            p.write_bytes(b"garbage\n" * 8)
        elif p.suffix == ".nbc" and how in ("data", "both"):
            p.write_bytes(p.read_bytes()[: p.stat().st_size // 3])
    return sorted({p.parent for p in files})


def _run_python(code: str, cache_dir: Path, *args: str, timeout: float = 300) -> list[str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=timeout)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout.splitlines()


def _tiny_kernel(folder: Path, name: str):
    """A fresh dispatcher of the one-line kernel in ``folder/tiny_kernel.py`` (module ``name``),
    keyed and guarded as the package's kernels are (:func:`cache.key_cache_on_sources`): the
    dispatchers of two names share their on-disk cache entry."""
    source = folder / "tiny_kernel.py"
    if not source.exists():
        source.write_text("from numba import njit\n\n@njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n")
    spec = importlib.util.spec_from_file_location(name, source)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    cache_module.key_cache_on_sources([module.twice], "tag")
    return module.twice


def _hits_misses(d) -> tuple[int, int]:
    return sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values())


@pytest.mark.parametrize("how", ["data", "index"])
def test_a_corrupted_kernel_cache_is_deleted_warned_once_and_recompiled(tmp_path, monkeypatch, how):
    """A small kernel's cache files spoilt: the call recompiles with the same result and one
    warning naming the folder (also for a second kernel there); the next dispatcher loads the
    fresh entry without a warning."""
    monkeypatch.setattr(cache_module, "_warned_folders", set(), raising=False)
    d = _tiny_kernel(tmp_path, "tiny_a")
    assert d(1.5) == 3.0 and _hits_misses(d) == (0, 1)  # cold: compiled, saved
    d = _tiny_kernel(tmp_path, "tiny_b")
    assert d(1.5) == 3.0 and _hits_misses(d) == (1, 0)  # warm: loaded
    folder = Path(d._cache._cache_path)
    assert _corrupt(folder, how) == [folder]
    d = _tiny_kernel(tmp_path, "tiny_c")
    with pytest.warns(RuntimeWarning) as caught:
        assert d(1.5) == 3.0 and d(2.5) == 5.0
        assert _tiny_kernel(tmp_path, "tiny_d")(1.5) == 3.0  # a second bad load in the folder: no second warning
    assert _hits_misses(d) == (0, 1)  # a miss: compiled anew, not a crash
    (w,) = [str(w.message) for w in caught]
    error = "UnpicklingError: pickle data was truncated" if how == "data" else "ValueError: invalid literal"
    assert w.startswith(
        f"piezohyd_gym: numba's cache of the compiled kernels in {folder} holds unreadable files ({error}"
    )
    assert w.endswith("); deleted them, compiling anew (~1 min; cached again afterwards)")
    d = _tiny_kernel(tmp_path, "tiny_e")
    assert d(1.5) == 3.0 and _hits_misses(d) == (1, 0)  # the fresh entry loads


def test_a_bad_index_that_cannot_be_deleted_turns_the_cache_off(tmp_path, monkeypatch):
    """numba's save reads the index again: left in place, it would crash the call after the
    compile; the function runs uncached instead."""
    monkeypatch.setattr(cache_module, "_warned_folders", set(), raising=False)
    assert _tiny_kernel(tmp_path, "tiny_a")(1.5) == 3.0
    d = _tiny_kernel(tmp_path, "tiny_b")
    folder = Path(d._cache._cache_path)
    _corrupt(folder, "index")

    def read_only(path, *a, **k):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(os, "unlink", read_only)
    with pytest.warns(RuntimeWarning, match="holds unreadable files"):
        assert d(1.5) == 3.0
    assert not d._cache._enabled and _hits_misses(d) == (0, 1)
    assert all(p.read_bytes() == b"garbage\n" * 8 for p in folder.glob("*.nbi"))


# a simulate and an env step through the public API: their results (exact), then each warning
KERNELS_RUN = textwrap.dedent(
    """
    import warnings
    import gymnasium as gym
    import numpy as np
    import piezohyd_gym
    from piezohyd_gym import simulate
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        r = simulate(np.linspace(0.0, 300.0, 40), dt=1e-5)
        env = gym.make("PiezoHydraulic-v0")
        obs, _ = env.reset(seed=3)
        obs2, reward, *_ = env.step(np.full(env.action_space.shape, 0.3, dtype=np.float32))
    print(r.displacement.tobytes().hex(), obs.tobytes().hex(), obs2.tobytes().hex(), float(reward).hex())
    for w in caught:
        if "numba's cache" in str(w.message):
            print(str(w.message))
    """
)


@pytest.mark.slow
def test_simulate_and_an_env_step_survive_a_corrupted_kernel_cache(tmp_path):
    """The package's kernels in their own NUMBA_CACHE_DIR (two compiles of ~1 min): warmed, every
    cache file spoilt, then a simulate and an env step give the results of the sound cache, with
    exactly one warning per cache folder, naming it."""
    cache_dir = tmp_path / "numba_cache"
    (sound,) = _run_python(KERNELS_RUN, cache_dir, timeout=600)
    folders = _corrupt(cache_dir, "both")
    result, *warned = _run_python(KERNELS_RUN, cache_dir, timeout=600)
    assert result == sound
    assert len(warned) == len(folders) == 2  # the physics kernels' folder and the env kernels'
    assert sorted(w.split(" in ", 1)[1].split(" holds ")[0] for w in warned) == sorted(str(f) for f in folders)
