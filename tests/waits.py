"""What a test can say about blocking without timing it: whether this thread waited of its own accord.

A send that blocks (a full line, a write timeout, a sleep, a lock) gives up the CPU voluntarily: the kernel counts
it in ``ru_nvcsw``. A thread that is only preempted because the machine is busy is counted in ``ru_nivcsw``
instead, so "no voluntary switch" holds on a loaded machine exactly as on a quiet one, where a wall-clock bound
would not.
"""

from __future__ import annotations

import resource

import pytest


def voluntary_switches() -> int:
    """This thread's voluntary context switches so far (Linux's ``RUSAGE_THREAD``)."""
    if not hasattr(resource, "RUSAGE_THREAD"):
        pytest.skip("counting a thread's voluntary context switches needs Linux's RUSAGE_THREAD")
    return resource.getrusage(resource.RUSAGE_THREAD).ru_nvcsw


class Waits:
    """``with Waits() as w: ...`` then ``w.count``: the times the block gave up the CPU of its own accord."""

    count = 0

    def __enter__(self) -> Waits:
        self._start = voluntary_switches()
        return self

    def __exit__(self, *exc: object) -> None:
        self.count = voluntary_switches() - self._start
