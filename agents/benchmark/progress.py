"""Progress of the long benchmark loops: a tqdm bar on a terminal, plain lines otherwise.

tqdm comes with the ``[rl]`` extra; the benchmark of the classical controllers runs
without it, and in a log (stderr not a terminal) a bar's carriage returns are noise: there,
and without tqdm, :class:`Progress` prints only the lines it is given, as the benchmark
always did.  The lines go to stdout (through ``tqdm.write`` while a bar is shown, so they
do not break it); the bar goes to stderr.
"""

from __future__ import annotations

import importlib.util
import sys
from typing import Any

__all__ = ["Progress"]


class Progress:
    """``total`` steps of a loop named ``desc``; ``enabled=False``: silent (the library default).

    ``bar=None``: a bar where tqdm is installed and stderr is a terminal.
    """

    def __init__(self, total: int, desc: str, enabled: bool = True, bar: bool | None = None, unit: str = "run"):
        self.enabled = bool(enabled)
        if bar is None:
            bar = importlib.util.find_spec("tqdm") is not None and sys.stderr.isatty()
        self._bar: Any = None
        if self.enabled and bar:
            from tqdm import tqdm  # optional ([rl] extra): plain lines without it

            self._bar = tqdm(total=int(total), desc=desc, unit=unit, file=sys.stderr, leave=False, dynamic_ncols=True)

    def write(self, line: str) -> None:
        """Print ``line`` (stdout), above the bar when there is one."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.write(line, file=sys.stdout)
            sys.stdout.flush()
        else:
            print(line, flush=True)

    def step(self, postfix: str | None = None, n: int = 1) -> None:
        """Advance by ``n``; ``postfix``: what runs next (shown on the bar only)."""
        if self._bar is not None:
            if postfix is not None:
                self._bar.set_postfix_str(postfix, refresh=False)
            self._bar.update(n)

    def describe(self, postfix: str) -> None:
        """Show what runs now (on the bar only)."""
        if self._bar is not None:
            self._bar.set_postfix_str(postfix)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
