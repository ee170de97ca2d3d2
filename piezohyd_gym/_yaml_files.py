"""The one reader of the YAML files a user names (``train --config``, ``tune --search`` / ``--config``).

:func:`read_yaml` gives each condition one message, whatever the command: ``<what> <path>:
no such file``, ``... is a folder, not a file``, ``... the file is not readable``, ``... not
a text file (UTF-8)``, ``... not valid YAML: <problem> (line L, column C)``.  It lives
outside ``cli/`` because the engines in ``agents/`` read these files: the core does not
import the shell.  PyYAML is part of the ``[rl]`` extra, imported when a file is read.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from piezohyd_gym.errors import InputError

__all__ = ["read_yaml", "yaml_error_line"]


def yaml_error_line(exc: Exception) -> str:
    """A YAML parser's error in one line: ``not valid YAML: <problem> (line L, column C)``."""
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    mark = getattr(exc, "problem_mark", None)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    return f"not valid YAML: {problem}{where}"


def read_yaml(path: str | Path, what: str) -> Any:
    """The YAML document of ``path`` (``yaml.safe_load``).

    ``what`` names where the path came from, the flag (``"--config"``, ``"--search"``) or a
    key of a file (``"--search s.yml: base"``); a file that cannot be read, or is not YAML,
    raises ``InputError("<what> <path>: <reason>")`` in one line.
    """
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{what} {path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{what} {path}: is a folder, not a file") from None
    except PermissionError:
        raise InputError(f"{what} {path}: the file is not readable") from None
    except UnicodeDecodeError:
        raise InputError(f"{what} {path}: not a text file (UTF-8)") from None
    except OSError as exc:
        raise InputError(f"{what} {path}: {exc.strerror or exc}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(f"{what} {path}: {yaml_error_line(exc)}") from None
