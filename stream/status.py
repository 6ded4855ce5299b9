"""What the operator sees: one logging setup for both command lines, and a status line that redraws itself.

On a terminal the line is redrawn in place ten times a second; in a log file (not a terminal) it is written as a
line every ten seconds, so a night's log stays readable.
"""

from __future__ import annotations

import time
from typing import TextIO

__all__ = ["StatusLine", "live_status"]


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
    return f"in {received}  out {emitted}  anticipations {plans}  dropped: {drops}" + (
        f"  | {outputs}" if outputs else ""
    )
