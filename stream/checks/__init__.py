"""One check suite over every live input and output (STYLE 16), as river's ``utils.estimator_checks`` over every
estimator: `yield_checks(entry)` gives the checks of a source or sink registered in ``stream.transports``, each
called as ``check(entry, data)`` with a `CheckData` of the entry's kind (``stream.checks.common.check_data``); the
checks are in ``sources`` and ``sinks``.

Sources: what they declare (``reasons``, ``what``, ``buffer_size``, ``other_sender`` among the reasons); valid
traffic, by the format's own encoder, gives the frames it encodes (to the format's rounding) and counts no drop, and
the same beside a copy of each datagram from another sender (a take follows one sender: each of the other's is
counted once, ``other_sender``), through one reused receive buffer as
``stream.receive.receive`` has it (a source that keeps a view of a datagram sees the next overwrite it); random
bytes, every truncation of a valid datagram and garbled ones never raise, and each is accounted for: it yields a
frame, counts a drop under a declared reason, or is held towards a later frame (what `SourceEntry.complete` and
``finish()`` then give differs from what they give a fresh source); ``finish()`` hands on what is pending; the
datagram given is never changed. The counts are the source's own, per message (``stream.receive.counts_of``): one
datagram may count several drops.

Sinks: the frames a processor emitted on a take (plans included) decode back from the wire to what the format
carries of them (`stream.transports.Expected`); NaN, infinities and values past float32, times of 1e308 or
infinite, indices past int32 and uint32, and, where a sink carries them, names and messages past what its format
holds go out without an exception or a warning, come back as the format's rules say and are counted under the
rules' reasons (``stream.limits``); ``close()`` leaves nothing behind; the frame's arrays are not changed; the
counts are reported under the declared names, every frame sent and nothing lost; the frames every registered
source of the sink's kind gives (with what they carry: packets, rotations, clips, bones) go out, from valid and
garbled traffic alike. Every wait is on a socket or descriptor with a timeout.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, overload

from stream.checks.common import CheckData
from stream.checks.sinks import SINK_CHECKS
from stream.checks.sources import SOURCE_CHECKS
from stream.transports import SinkEntry, SourceEntry

__all__ = ["yield_checks"]


@overload
def yield_checks(entry: SourceEntry) -> Iterator[Callable[[SourceEntry, CheckData], None]]: ...
@overload
def yield_checks(entry: SinkEntry) -> Iterator[Callable[[SinkEntry, CheckData], None]]: ...
def yield_checks(entry: SourceEntry | SinkEntry) -> Iterator[Callable[[Any, CheckData], None]]:
    """The checks of a registered source or sink (``stream.transports.SOURCES``, ``SINKS``), each to be called as
    ``check(entry, data)`` with a `CheckData` of ``entry.kind``."""
    if isinstance(entry, SourceEntry):
        yield from SOURCE_CHECKS
    elif isinstance(entry, SinkEntry):
        yield from SINK_CHECKS
    else:
        raise TypeError(f"a SourceEntry or SinkEntry of stream.transports, got {type(entry).__name__}")
