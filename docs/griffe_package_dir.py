"""A Griffe extension for the API pages: subpackages that setuptools maps from other folders.

``pyproject.toml`` installs the repository's top-level ``agents/`` folder as
``piezohyd_gym.agents`` (``[tool.setuptools.package-dir]``).  Griffe, which reads the
sources statically for mkdocstrings, finds ``piezohyd_gym`` in ``piezohyd_gym/`` and
knows nothing of that mapping, so ``::: piezohyd_gym.agents.controllers`` would not be
found.  When the top-level package has been loaded, this extension loads every mapped
Python subpackage (a folder with an ``__init__.py``) from its folder as a submodule of
its parent, with the same loader, so names, relative imports and cross-references come
out as they do at run time.  Named in ``mkdocs.yml`` (``extensions:`` of the handler).
"""

from __future__ import annotations

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from pathlib import Path
from typing import Any

import griffe

ROOT = Path(__file__).resolve().parents[1]


def _mapped_packages(top: str) -> list[tuple[str, Path]]:
    """``(dotted name, folder)`` of the subpackages of ``top`` mapped from another folder."""
    pyproject = ROOT / "pyproject.toml"
    if not pyproject.is_file():
        return []
    data = tomllib.loads(pyproject.read_text(encoding="utf-8"))
    mapping = data.get("tool", {}).get("setuptools", {}).get("package-dir", {})
    out = []
    for name, folder in mapping.items():
        path = (ROOT / folder).resolve()
        if not name.startswith(top + ".") or not (path / "__init__.py").is_file():
            continue
        if path == (ROOT / Path(*name.split("."))).resolve():
            continue  # where griffe looks anyway
        out.append((name, path))
    return sorted(out, key=lambda item: item[0].count("."))


class PackageDirMapping(griffe.Extension):
    """Attach the ``package-dir`` subpackages to the loaded top-level package."""

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        for dotted, path in _mapped_packages(pkg.name):
            parent_path, _, name = dotted.rpartition(".")
            parent = pkg if parent_path == pkg.name else pkg.get_member(parent_path.split(".", 1)[1])
            if name in parent.members:
                continue
            # private loader method: the public load() would make it a top-level module
            sub = loader._load_module(name, path / "__init__.py", parent=parent)
            parent.set_member(name, sub)
