"""Atomic file writes: write a temporary file next to the target, then ``os.replace``.

An interrupted run (Ctrl-C, a killed job) therefore never leaves a half-written result:
the target is either the old file or the complete new one.  Temporary files are named
``.<name>.<pid>.tmp`` in the target's folder (same file system, so the rename is atomic;
``*.tmp`` is git-ignored).

:func:`atomic_dir` does the same for a set of files, in three steps that each leave a
complete set to find: the files are written into ``.<name>.new.tmp`` (unfinished: a failure
or a kill there leaves the old set in place, and the next writer removes the rest); the
finished folder is renamed ``.<name>.ready.tmp`` (complete, and newer than ``<name>``: the
rename is the set's completeness mark); then it is published, ``<name>`` renamed aside to
``.<name>.old.tmp``, the ready folder renamed to ``<name>``, the old set deleted.  A process
killed between those two renames leaves no ``<name>``, but its complete set in
``.<name>.ready.tmp``: :func:`recover_dir` (run by every writer before it starts, and by the
readers of a published folder: :func:`recover_dir_for_reading`) finishes the publication with
two renames and no other work, so the newest complete set is the one kept, and an older one
is deleted only once a newer one is in place.

Why not a symbolic link swapped with one ``os.replace``: the published tables
(``results/benchmark/``) are committed to git, where a link to a hidden folder would be
committed as a link.  Only one writer at a time per folder; a reader may recover at any time.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

__all__ = [
    "tmp_path_for",
    "atomic_path",
    "atomic_open",
    "atomic_write_text",
    "atomic_savefig",
    "atomic_dir",
    "recover_dir",
    "recover_dir_for_reading",
]


def tmp_path_for(path: Path) -> Path:
    """The temporary sibling of ``path`` used while writing it."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path; on success it replaces ``path``, on error it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_path_for(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_open(path: str | Path, mode: str = "wb", **kwargs: Any) -> Iterator[IO]:
    """``open`` for writing whose result appears at ``path`` only once complete."""
    if "w" not in mode:
        raise ValueError(f"atomic_open is for writing, got mode {mode!r}")
    with atomic_path(path) as tmp:
        with open(tmp, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(text)


def atomic_savefig(fig: Any, path: str | Path, **kwargs: Any) -> None:
    """``fig.savefig`` to ``path`` atomically (the format is taken from ``path``'s suffix)."""
    path = Path(path)
    fmt = kwargs.pop("format", path.suffix.lstrip(".") or "png")
    with atomic_open(path, "wb") as f:
        fig.savefig(f, format=fmt, **kwargs)


def _dir_siblings(path: Path) -> tuple[Path, Path, Path]:
    """The unfinished, the complete-but-unpublished and the retired sibling of the folder ``path``."""
    return tuple(path.with_name(f".{path.name}.{stage}.tmp") for stage in ("new", "ready", "old"))


def _publish(path: Path, ready: Path, old: Path) -> None:
    """Put the complete set ``ready`` at ``path`` (the set there, older, goes aside and is deleted).

    Each step tolerates another process having done it first (a reader recovering while the
    writer publishes): a rename whose source is gone is skipped."""
    if path.exists():
        if old.exists():  # older than the set at ``path``: a deletion a kill interrupted
            shutil.rmtree(old)
        try:
            os.replace(path, old)
        except FileNotFoundError:  # another process moved it aside
            pass
    try:
        os.replace(ready, path)
    except FileNotFoundError:  # another process published it
        if not path.exists():
            raise
    shutil.rmtree(old, ignore_errors=True)


def recover_dir(path: str | Path, *, drop_unfinished: bool = True) -> None:
    """Finish what a killed :func:`atomic_dir` on ``path`` left, keeping the newest complete set.

    A complete set not yet published (``.<name>.ready.tmp``) is published, the set it replaces
    deleted; a retired set (``.<name>.old.tmp``) is deleted when ``path`` holds a set, and put
    back when it does not (what an earlier version of this module left when killed between its
    renames).  ``drop_unfinished`` (writers) also deletes an unfinished ``.<name>.new.tmp``;
    readers pass ``False``, since a writer may be filling it."""
    path = Path(path)
    new, ready, old = _dir_siblings(path)
    if ready.is_dir():
        _publish(path, ready, old)
    elif old.exists():
        if path.exists():  # the publication completed; only the deletion of the old set was lost
            shutil.rmtree(old, ignore_errors=True)
        else:
            try:
                os.replace(old, path)
            except FileNotFoundError:  # another process put it back
                pass
    if drop_unfinished and new.exists():
        shutil.rmtree(new)


def recover_dir_for_reading(path: str | Path) -> Path:
    """:func:`recover_dir` for a reader of the folder ``path`` (unfinished sets left alone); where
    the folder cannot be changed (read-only), its state is left as it is.  Returns ``path``, or
    the complete unpublished set beside it when recovery could not publish it."""
    path = Path(path)
    try:
        recover_dir(path, drop_unfinished=False)
    except OSError:
        ready = _dir_siblings(path)[1]
        if not path.exists() and ready.is_dir():
            return ready
    return path


@contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Yield an empty temporary folder; on success it replaces the folder ``path`` as one set.

    Whatever an earlier, killed writer left is recovered first (:func:`recover_dir`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    recover_dir(path)
    new, ready, old = _dir_siblings(path)
    new.mkdir()
    try:
        yield new
    except BaseException:
        shutil.rmtree(new, ignore_errors=True)
        raise
    os.replace(new, ready)  # complete from here on: a kill after it keeps this set
    _publish(path, ready, old)
