"""Atomic file writes: write a temporary file next to the target, then ``os.replace``.

An interrupted run (Ctrl-C, a killed job) therefore never leaves a half-written result:
the target is either the old file or the complete new one.  Temporary files are named
``.<name>.<pid>.tmp`` in the target's folder (same file system, so the rename is atomic;
``*.tmp`` is git-ignored).

:func:`atomic_dir` does the same for a set of files: they are written into a temporary
sibling folder, which then replaces the target folder (old folder renamed aside, new
one renamed in, old one deleted).  A failure while writing removes the temporary folder
and leaves the old set; a process killed between the two renames leaves the old set
aside under ``.<name>.old.tmp``, and the next :func:`atomic_dir` on that folder puts it
back before it starts (:func:`recover_dir`).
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


def _dir_siblings(path: Path) -> tuple[Path, Path]:
    return path.with_name(f".{path.name}.new.tmp"), path.with_name(f".{path.name}.old.tmp")


def recover_dir(path: str | Path) -> None:
    """Undo what a killed :func:`atomic_dir` on ``path`` left: restore the old set, drop the new."""
    path = Path(path)
    new, old = _dir_siblings(path)
    if old.exists():
        if path.exists():  # the swap completed; only the deletion of the old set was lost
            shutil.rmtree(old)
        else:
            os.replace(old, path)
    if new.exists():
        shutil.rmtree(new)


@contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Yield an empty temporary folder; on success it replaces the folder ``path`` as one set."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    recover_dir(path)
    new, old = _dir_siblings(path)
    new.mkdir()
    try:
        yield new
    except BaseException:
        shutil.rmtree(new, ignore_errors=True)
        raise
    if path.exists():
        os.replace(path, old)
    os.replace(new, path)
    shutil.rmtree(old, ignore_errors=True)
