"""The receive loop every live input shares: datagrams from one socket, frames through the processor, out to the sinks.

An input is a `Source`: it turns each datagram into the frames it completes (`Incoming`) and counts what it drops
by reason; ``stream.osc.source.FaceSource`` (``/face/frame``), ``stream.livelink.link.LlfSource`` (Live Link Face) and
``stream.vmc.link.VmcSource`` (VMC) are the three. `receive` runs one until the sender ends the take, the input is
idle too long or a signal asks it to stop, and always flushes the last ``L`` frames to every sink, at the frame rate.
Each datagram is fed with who sent it: a take follows one sender (``stream.senders``), so a flood from elsewhere
costs a read and a lookup a datagram, and the socket is drained before the loop looks at anything else. Once a
second every sink gets the counts (``stats``, the ``/anticipation/stats`` message on OSC outputs), and the first
drop of each reason is one log line. Nothing here grows with the stream: one receive buffer for every datagram,
counts by reason, and the driver's fixed buffers.
"""

from __future__ import annotations

import logging
import select
import socket
import time
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from stream.processor import PlanEvent

LOG = logging.getLogger("stream")
DRAIN = 256  # datagrams read in a row at most before the loop looks at the clock, the stats and a stop


@dataclass
class Emitted:
    """One frame leaving the processor, with what the sinks send of it."""

    index: int
    time_s: float
    positions: np.ndarray
    components: np.ndarray
    plans: list[PlanEvent]
    released_by: int = -1  # the input index whose arrival released it
    extra: object = None  # what came with the input frame and leaves with it (stream.weight_frames.Carried)


class Sink(Protocol):
    """An output: each emitted frame sent, the counts once a second (``stats``), closed at the end."""

    def send(self, frame: Emitted) -> None: ...
    def stats(self, received: int, emitted: int, dropped: dict[str, int]) -> None: ...
    def close(self) -> None: ...


class Drives(Protocol):
    """What the receive loop asks of a driver (``stream.driver.Driver``): frames in, the counts, a flush."""

    received: int
    emitted: int
    plan_count: int
    plans: list

    @property
    def aborted(self) -> int: ...

    def push(self, index: int, time_s: float, positions: np.ndarray, extra: object = None) -> None: ...
    def tick(self) -> None: ...
    def close(self, pace_s: float = 0.0) -> None: ...


@dataclass
class Incoming:
    """A frame an input completed.

    Attributes
    ----------
    index : int
        The input index (output index ``k`` is input index ``k``).
    time_s : float
        Its time in seconds (the sender's, or its arrival since the first frame).
    positions : (N, 3) float64
        The processor's frame (for weights, `stream.weight_frames.weight_frame`); NaN is a missing sample.
    take : int
        The sender's take: a new one each time it starts again (the processor is then flushed and replaced).
    extra : object
        What travels with the frame and leaves with it (`stream.weight_frames.Carried`), or None.
    """

    index: int
    time_s: float
    positions: np.ndarray
    take: int = 0
    extra: object = None


class Source(Protocol):
    """A live input: datagrams in, with who sent each (``stream.senders``: a take follows one sender), frames out."""

    what: str  # what it listens for, in the "listening for ... on HOST:PORT" line
    buffer_size: int  # bytes of the receive buffer (one more than the largest datagram it accepts)
    ended: bool  # the sender said the take is over
    heard: float | None  # when the last valid frame came (time.monotonic): what keeps a run from being idle

    @property
    def reasons(self) -> tuple[str, ...]:  # every reason it may drop for, in the order the stats list them
        ...

    @property
    def dropped(self) -> dict[str, int]: ...

    def feed(self, data: memoryview, sender: Hashable, now: float) -> list[Incoming]:
        """One datagram (a view of the receive buffer, valid during the call), from `sender` (the address
        ``recvfrom`` gave), arrived at `now`; the frames it lets go on."""
        ...

    def tick(self, now: float) -> list[Incoming]:
        """Between datagrams: the frames time lets go on (a window that waited long enough), ``ended`` set once an
        end is due."""
        ...

    def finish(self) -> list[Incoming]: ...


@dataclass
class ServeResult:
    received: int
    emitted: int
    dropped: dict[str, int]
    plans: list  # plan summaries (when asked for)
    plan_count: int = 0
    takes: int = 1
    stopped: bool = False  # by a signal, not by the sender's end or the idle time
    passed: dict[str, int] = field(default_factory=dict)  # what went through unanalysed, counted (VMC's names)
    aborted: int = 0  # wind-ups whose predicted rise stopped short (S5)
    details: dict[str, str] = field(default_factory=dict)  # what the first drop of a reason saw


def counts_of(source: Source) -> dict[str, int]:
    """Every reason of `source` with its count, in the source's order (what ``/anticipation/stats`` lists)."""
    dropped = source.dropped
    return {**{r: dropped.get(r, 0) for r in source.reasons}, **dropped}


def receive(
    source: Source,
    sock: socket.socket,
    new_driver: Callable[[], Drives],
    sinks: list,
    fps: float,
    idle_s: float | None = None,
    stats_every_s: float = 1.0,
    should_stop: Callable[[], bool] | None = None,
    on_status: Callable | None = None,
    wait_s: float = 0.05,
) -> ServeResult:
    """Receive on `sock` (a bound UDP socket; made non-blocking here) until `source` ends, `idle_s` passes without a
    valid frame (``source.heard``; counted from the start too, so junk does not keep a run alive) or
    `should_stop()`; then flush the last ``L`` frames at `fps`.

    The socket is drained: every datagram waiting is read and fed at once (the source classifies it, another
    sender's unread, see ``stream.senders``), and only then does the loop look at the clock, the stats, the status,
    the source's `tick` and `should_stop` (at least every `DRAIN` datagrams under a flood), and wait for more (at
    most `wait_s`).

    Parameters
    ----------
    new_driver : callable() -> stream.driver.Driver
        A fresh driver (processor and sinks), for the first take and each new one.
    should_stop : callable() -> bool | None
        Checked between datagrams and at least every `wait_s`.
    on_status : callable(received, emitted, plans, dropped) | None
        Called with the running counts between datagrams (for a status line; it decides how often to draw).
    """
    driver = new_driver()
    totals = {"received": 0, "emitted": 0, "plans": 0, "aborted": 0}
    plans: list = []
    take = 0
    buffer = bytearray(source.buffer_size)  # one buffer for every datagram: hostile traffic does not fragment the heap
    view = memoryview(buffer)
    reported: set[str] = set()
    start = time.monotonic()
    next_stats = start + stats_every_s
    stopped = False
    sock.setblocking(False)
    poller = select.poll()
    poller.register(sock, select.POLLIN)
    wait_ms = max(1, round(wait_s * 1000))

    def received() -> int:
        return totals["received"] + driver.received

    def emitted() -> int:
        return totals["emitted"] + driver.emitted

    def retire(pace: bool) -> None:
        driver.close(pace_s=1.0 / fps if pace else 0.0)
        totals["received"] += driver.received
        totals["emitted"] += driver.emitted
        totals["plans"] += driver.plan_count
        totals["aborted"] += driver.aborted
        plans.extend(driver.plans)

    def hand_on(frames: list[Incoming]) -> None:
        nonlocal driver, take
        for frame in frames:
            if frame.take != take:
                retire(pace=False)
                driver = new_driver()
                take = frame.take
                LOG.info("the sender started again at frame %d: a new take", frame.index)
            driver.push(frame.index, frame.time_s, frame.positions, frame.extra)

    while not source.ended:
        drained = False
        for _ in range(DRAIN):
            try:
                size, sender = sock.recvfrom_into(buffer)
            except BlockingIOError:
                drained = True
                break
            hand_on(source.feed(view[:size], sender, time.monotonic()))
            if source.ended:
                break
        now = time.monotonic()
        hand_on(source.tick(now))
        for reason, count in source.dropped.items():
            if count and reason not in reported:
                reported.add(reason)
                detail = getattr(source, "details", {}).get(reason)
                LOG.warning(
                    "dropping %s traffic%s (first seen after %d frames); counted in /anticipation/stats",
                    reason.replace("_", " "),
                    f": {detail}" if detail else "",
                    received(),
                )
        if source.ended:
            break
        if should_stop is not None and should_stop():
            stopped = True
            break
        if now >= next_stats:
            for s in sinks:
                s.stats(received(), emitted(), counts_of(source))
            next_stats = now + stats_every_s
        if on_status is not None:
            on_status(received(), emitted(), totals["plans"] + driver.plan_count, source.dropped)
        heard = source.heard
        if idle_s is not None and now - (start if heard is None else max(start, heard)) > idle_s:
            break
        driver.tick()  # a state due is written while the input is idle too
        if drained:
            poller.poll(wait_ms)
    hand_on(source.finish())
    # The last L frames leave at the frame rate, as they would have had the take gone on.
    retire(pace=True)
    for s in sinks:
        s.stats(totals["received"], totals["emitted"], counts_of(source))
    return ServeResult(
        totals["received"],
        totals["emitted"],
        dict(source.dropped),
        plans,
        totals["plans"],
        take + 1,
        stopped,
        dict(getattr(source, "passed", {})),
        totals["aborted"],
        dict(getattr(source, "details", {})),
    )
