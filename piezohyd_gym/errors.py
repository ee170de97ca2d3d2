"""The package's own exception for bad input, which the CLI reports as one line.

:class:`InputError` is a ``ValueError`` (code that catches ``ValueError`` keeps working)
raised where the *user's* input is wrong: a flag, an argument, a file they named or were
handed (a parameter file, a model folder, a config).  Its message names what is wrong and,
where there is one, what would be accepted.  ``piezohyd`` prints it as
``piezohyd <command>: error: <message>`` and exits 2; any other exception is a bug and
keeps its traceback.  :class:`UntrustedModelError` is the refusal to load a model format
that could execute code (see ``docs/safety.md``).
"""

from __future__ import annotations

__all__ = ["InputError", "UntrustedModelError"]


class InputError(ValueError):
    """Bad input from the user, named in the message (the CLI: one line, exit 2)."""


class UntrustedModelError(InputError):
    """A model file in a format whose loading can execute code, refused without ``trust=True``."""
