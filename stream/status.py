"""What the operator sees: one logging setup for both command lines, and a status line that redraws itself.

On a terminal the line is redrawn in place ten times a second; in a log file (not a terminal) it is written as a
line every ten seconds, so a night's log stays readable.
"""

from __future__ import annotations

import logging
import sys
import time
from typing import TextIO


def setup_logging(verbosity: int) -> None:
    """``-q`` (-1): warnings and errors only; default (0): what the run does; ``-v`` (1+): details too."""
    level = logging.WARNING if verbosity < 0 else logging.INFO if verbosity == 0 else logging.DEBUG
    logging.basicConfig(level=level, format="%(message)s", stream=sys.stderr, force=True)


def add_verbosity(p) -> None:
    """``-v`` / ``-q`` on an argparse parser."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("-v", "--verbose", dest="verbosity", action="store_const", const=1, default=0,
                   help="say more (default: what the run does)")
    g.add_argument("-q", "--quiet", dest="verbosity", action="store_const", const=-1,
                   help="warnings and errors only, no status line")


class StatusLine:
    """A one-line status: ``show(text)`` redraws it (rate-limited), ``done()`` ends it."""

    def __init__(self, out: TextIO | None):
        self.out = out
        self.tty = bool(out is not None and hasattr(out, "isatty") and out.isatty())
        self.every = 0.1 if self.tty else 10.0
        self.last = -float("inf")
        self.width = 0

    def show(self, text: str, force: bool = False) -> None:
        now = time.monotonic()
        if self.out is None or (not force and now - self.last < self.every):
            return
        self.last = now
        if self.tty:
            self.out.write("\r" + text.ljust(self.width))
            self.width = len(text)
        else:
            self.out.write(text + "\n")
        self.out.flush()

    def done(self) -> None:
        if self.out is not None and self.tty and self.width:
            self.out.write("\n")
            self.out.flush()
        self.width = 0


def live_status(received: int, emitted: int, plans: int, dropped: dict[str, int], outputs: str = "") -> str:
    """The live run's status text: frames in and out, plans, drops by reason, the outputs' health."""
    drops = " ".join(f"{k} {v}" for k, v in sorted(dropped.items()) if v) or "none"
    return f"in {received}  out {emitted}  anticipations {plans}  dropped: {drops}" + (f"  | {outputs}" if outputs
                                                                                          else "")
