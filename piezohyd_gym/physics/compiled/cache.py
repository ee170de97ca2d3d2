"""numba's on-disk cache of the compiled kernels, keyed on every source compiled into them,
and the one-line notice before a cold compile.

numba keys a cached function on its own file only (numba issue 6845), but these kernels bake
in constants read from other modules (the choice codes, the TR-BDF2 gamma, the state scales,
the seat's regime codes, the layout's slots): an edit there would leave stale machine code in
the cache.  :func:`key_cache_on_sources` adds the hash of those sources (:func:`source_tag`
of :data:`CACHE_SOURCES` and the caller's own modules) to each dispatcher's index key.

A cold cache means minutes of compiling on the first call: :func:`notice_if_cold` prints one
line to stderr before it (once per process), where a dispatcher's cache index holds no entry
for the present sources.

Unreadable cache files (garbage, a truncated write, a disk error) make numba's load raise
(``UnpicklingError``, ``EOFError``, ``ValueError``, ... from its index or data file) on every
call that would use them.  :func:`recompile_on_bad_cache` (applied by
:func:`key_cache_on_sources`) makes such a load a cache miss instead: the function's own
files are deleted, :data:`BAD_CACHE_WARNING` is warned once per folder and process, and numba
compiles and writes a fresh entry.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import os
import re
import sys
import warnings
from collections.abc import Iterable
from types import ModuleType

from numba.core.registry import CPUDispatcher

__all__ = [
    "CACHE_SOURCES",
    "source_tag",
    "key_cache_on_sources",
    "cached_dispatchers",
    "core_tag",
    "is_cold",
    "notice_if_cold",
    "COMPILE_NOTICE",
    "recompile_on_bad_cache",
    "BAD_CACHE_WARNING",
]

#: the modules whose constants and inlined definitions compile into the physics kernels (the
#: per-actuator and the batch kernels' own modules among them: the drivers call them)
CACHE_SOURCES = (
    "piezohyd_gym.physics.choices",
    "piezohyd_gym.physics.diaphragm",
    "piezohyd_gym.physics.compiled.actuator",
    "piezohyd_gym.physics.compiled.batch",
    "piezohyd_gym.physics.compiled.layout",
    "piezohyd_gym.physics.fluid",
    "piezohyd_gym.physics.integrators",
    "piezohyd_gym.physics.model",
    "piezohyd_gym.physics.valve",
    "piezohyd_gym.physics.compiled.vmath",
)

#: printed (stderr) before the first compile of a process that finds the cache cold
COMPILE_NOTICE = "piezohyd_gym: compiling the {what} (first run on this machine, ~{minutes} min; cached afterwards)"

_noticed: set[str] = set()  # the kernel sets whose notice this process printed

#: warned (RuntimeWarning) when a file of numba's cache cannot be loaded
BAD_CACHE_WARNING = (
    "piezohyd_gym: numba's cache of the compiled kernels in {folder} holds unreadable files "
    "({error}); deleted them, compiling anew (~1 min; cached again afterwards)"
)

_warned_folders: set[str] = set()  # the cache folders whose bad files this process warned about


def source_tag(modules: Iterable[ModuleType]) -> str:
    """sha256 of the source files of ``modules`` (module objects)."""
    h = hashlib.sha256()
    for m in modules:
        with open(m.__file__, "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()


def core_tag(*own: ModuleType) -> str:
    """The tag of kernels compiled from the modules ``own`` and :data:`CACHE_SOURCES`."""
    return source_tag([*own, *(importlib.import_module(m) for m in CACHE_SOURCES)])


def key_cache_on_sources(dispatchers, tag: str) -> int:
    """Add ``tag`` to the on-disk cache index key of each numba dispatcher in ``dispatchers``, and
    make an unreadable cache file of theirs a cache miss (:func:`recompile_on_bad_cache`: every
    cached kernel of the package passes here).

    Returns how many dispatchers were keyed (a numba without ``_index_key``: 0)."""
    dispatchers = list(dispatchers)
    recompile_on_bad_cache(dispatchers)
    n = 0
    for d in dispatchers:
        cache = getattr(d, "_cache", None)
        key = getattr(cache, "_index_key", None)
        if key is not None and getattr(cache, "_source_tag", None) != tag:
            base = getattr(cache, "_base_index_key", key)
            cache._base_index_key = base
            cache._index_key = lambda sig, codegen, _key=base, _tag=tag: (_key(sig, codegen), _tag)
            cache._source_tag = tag
            n += 1
    return n


def cached_dispatchers(*modules: ModuleType) -> list:
    """The numba dispatchers with an on-disk cache defined in ``modules``."""
    return [
        v
        for m in modules
        for v in vars(m).values()
        if isinstance(v, CPUDispatcher) and getattr(v, "_cache", None) is not None
    ]


def is_cold(dispatcher) -> bool:
    """Whether the first call of ``dispatcher`` will compile: nothing compiled in this process
    and its cache index holds no entry for its sources' tag (read from the index file: no
    compile, no load).  A dispatcher without an index it can read counts as cold."""
    if dispatcher.overloads:
        return False
    cache = getattr(dispatcher, "_cache", None)
    cache_file = getattr(cache, "_cache_file", None)
    load = getattr(cache_file, "_load_index", None)
    if load is None:  # pragma: no cover - a numba without this internal: say nothing
        return False
    try:
        index = load()
    except Exception:  # pragma: no cover - an unreadable index: numba recompiles
        return True
    tag = getattr(cache, "_source_tag", None)
    return not any(tag is None or (isinstance(k, tuple) and k[-1] == tag) for k in index)


def notice_if_cold(dispatchers, what: str = "physics kernels", minutes: int = 1) -> bool:
    """Print :data:`COMPILE_NOTICE` to stderr if any of ``dispatchers`` is cold (:func:`is_cold`),
    once per process and kernel set (``what``: the simulator's and the env's compile apart).
    Pass the entry points about to be called (an inlined helper is never compiled on its own:
    its index stays empty).  Returns whether it printed."""
    if what in _noticed or not any(is_cold(d) for d in dispatchers):
        return False
    _noticed.add(what)
    print(COMPILE_NOTICE.format(what=what, minutes=minutes), file=sys.stderr, flush=True)
    return True


def recompile_on_bad_cache(dispatchers) -> int:
    """Make a failed load from the on-disk cache of each of ``dispatchers`` a cache miss.

    Where numba cannot load a function's cache entry (an index or data file it cannot unpickle
    or rebuild), the function's cache files (its ``.nbi`` index and ``.<n>.nbc`` data files,
    nothing else in the folder) are deleted, :data:`BAD_CACHE_WARNING` is warned once per
    folder and process, and the call compiles as on a cold cache; numba then saves a fresh
    entry.  An index that cannot be deleted turns the function's cache off for the process
    (numba's save would read it again).  Returns how many dispatchers were guarded (already
    guarded ones, and those of a numba without these internals, are not counted)."""
    n = 0
    for d in dispatchers:
        cache = getattr(d, "_cache", None)
        load = getattr(cache, "load_overload", None)
        if load is None or getattr(cache, "_cache_file", None) is None or getattr(cache, "_bad_cache_guard", False):
            continue
        cache.load_overload = functools.partial(_load_or_miss, cache, load)
        cache._bad_cache_guard = True
        n += 1
    return n


def _load_or_miss(cache, load, sig, target_context):
    try:
        return load(sig, target_context)
    except Exception as exc:  # whatever a bad file raises: a miss, warned, recompiled
        folder, index_left = _delete_cache_files(cache)
        if index_left:
            cache.disable()
        if folder not in _warned_folders:
            _warned_folders.add(folder)
            error = f"{type(exc).__name__}: {exc}"
            warnings.warn(BAD_CACHE_WARNING.format(folder=folder, error=error), RuntimeWarning, stacklevel=2)
        return None


def _delete_cache_files(cache) -> tuple[str, bool]:
    """Delete the index and data files of ``cache``'s function: (their folder, whether the index is left)."""
    cache_file = cache._cache_file
    folder = cache_file._cache_path
    base = cache_file._index_name[: -len(".nbi")]
    own = re.compile(re.escape(base) + r"(\.nbi|\.\d+\.nbc)")
    try:
        names = os.listdir(folder)
    except OSError:
        names = []
    for name in names:
        if own.fullmatch(name):
            try:
                os.unlink(os.path.join(folder, name))
            except OSError:  # gone (another process), or not deletable: a data file left is overwritten
                pass  # on save, an index left turns the cache off (the caller)
    return folder, os.path.exists(cache_file._index_path)
