"""Live I/O around the processor: frames from OSC (or a recorded take), out to OSC, serial and a file.

Bad traffic never stops the processor: every datagram that cannot be used is dropped and counted by reason
(``stream.osc_link.DROP_REASONS``), with one log line the first time a reason occurs and a
``/anticipation/stats`` message once a second on every OSC output.
"""

from __future__ import annotations

import logging
import math
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from offline.model import Model
from stream import osc_in
from stream.osc_link import (
    END,
    FRAME_IN,
    FRAME_OUT,
    MAX_DATAGRAM,
    FrameAssembler,
    components_message,
    encode_end,
    encode_frame,
    encode_stats,
    plan_message,
)
from stream.processor import PlanEvent, Processor

LOG = logging.getLogger("stream")


def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT`` or ``PORT`` (on 127.0.0.1) -> (host, port)."""
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"expected HOST:PORT or PORT, got {text!r}") from None
    if not 0 <= number <= 65535:
        raise ValueError(f"port must be 0..65535, got {number}")
    return (host or default_host), number


@dataclass
class Emitted:
    """One frame leaving the processor, with what the sinks send of it."""

    index: int
    time_s: float
    positions: np.ndarray
    components: np.ndarray
    plans: list[PlanEvent]
    released_by: int = -1  # the input index whose arrival released it


class Sink(Protocol):
    def send(self, frame: Emitted) -> None: ...
    def stats(self, received: int, emitted: int, dropped: dict[str, int]) -> None: ...
    def close(self) -> None: ...


class OscSink:
    """Sends each emitted frame as ``/anticipation/frame`` bundles (with components and plans) over UDP."""

    def __init__(self, address: tuple[str, int], max_datagram: int = MAX_DATAGRAM):
        host, port = address
        # Resolved once, here: a name lookup per datagram would stall the show on a mistyped host.
        try:
            self.address = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)[0][4]
        except socket.gaierror as exc:
            raise ValueError(f"cannot send to {host}:{port}: {exc.strerror}") from None
        self.max_datagram = max_datagram
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sent = 0
        self.errors = 0

    def send(self, frame: Emitted) -> None:
        extra = [components_message(frame.index, frame.components)]
        for event in frame.plans:
            w = event.plan.window
            source = event.plan.source_frame
            extra.append(plan_message(math.ceil(w.start), math.ceil(w.end), math.nan if source is None else source,
                                      event.plan.winner, w.alpha))
        for dgram in encode_frame(FRAME_OUT, frame.index, frame.time_s, frame.positions, self.max_datagram,
                                  tuple(extra)):
            self._sendto(dgram)
        self.sent += 1

    def stats(self, received: int, emitted: int, dropped: dict[str, int]) -> None:
        self._sendto(encode_stats(received, emitted, dropped))

    def _sendto(self, dgram: bytes) -> None:
        try:
            self.sock.sendto(dgram, self.address)
        except OSError:
            # A full socket buffer or no listener: the frame is lost, the processor goes on.
            self.errors += 1

    def close(self) -> None:
        self.sock.close()


class SerialFrames:
    """Adapts a serial sink (``stream.serial_link.SerialSink``) to emitted frames: component values only."""

    def __init__(self, sink, name: str = "serial"):
        self.sink = sink
        self.name = name

    def send(self, frame: Emitted) -> None:
        self.sink.send(frame.index, frame.components)

    def counts(self) -> dict[str, int]:
        """Packets sent and dropped by reason (the serial sink's counters)."""
        counts = getattr(self.sink, "counts", None)
        return dict(counts()) if callable(counts) else {}

    def stats(self, received: int, emitted: int, dropped: dict[str, int]) -> None:
        pass

    def close(self) -> None:
        self.sink.close()


@dataclass
class Recorder:
    """Keeps what left, for ``--out`` (this one grows with the stream: it is the recording asked for)."""

    positions: list[np.ndarray] = field(default_factory=list)
    index: list[int] = field(default_factory=list)
    released_by: list[int] = field(default_factory=list)
    components: list[np.ndarray] = field(default_factory=list)

    def send(self, frame: Emitted) -> None:
        self.positions.append(frame.positions)
        self.index.append(frame.index)
        self.released_by.append(frame.released_by)
        self.components.append(frame.components)

    def stats(self, received: int, emitted: int, dropped: dict[str, int]) -> None:
        pass

    def close(self) -> None:
        pass


class Driver:
    """Feeds frames to the processor and hands what leaves to the sinks, keeping input indices and times."""

    def __init__(self, model: Model, lookahead: int, sinks: list, live: int = 0, keep_plans: bool = True,
                 summarise=None):
        self.proc = Processor(model, lookahead, live=live)
        self.sinks = sinks
        self.pending: deque[tuple[int, float]] = deque()
        self.received = 0
        self.emitted = 0
        # A replay keeps its plans; a live show keeps a count, and each plan's summary (``summarise(event)``,
        # a small dict) only when a report is asked for: no plan's arrays outlive its window.
        self.keep_plans = keep_plans
        self.summarise = summarise
        self.plans: list = []
        self.plan_count = 0
        self.last_input = -1

    def push(self, index: int, time_s: float, positions: np.ndarray) -> None:
        self.pending.append((index, time_s))
        self.received += 1
        self.last_input = index
        self._hand_on(self.proc.push(positions))

    def close(self, pace_s: float = 0.0) -> None:
        """Flush the last frames; ``pace_s`` between them keeps a live receiver's socket from overflowing."""
        self._hand_on(self.proc.close(), pace_s)

    def _hand_on(self, frames: np.ndarray, pace_s: float = 0.0) -> None:
        events = {}
        for e in self.proc.events:
            events.setdefault(e.frame, []).append(e)
            self.plan_count += 1
            if self.keep_plans:
                self.plans.append(e if self.summarise is None else self.summarise(e))
            if LOG.isEnabledFor(logging.INFO):
                w = e.plan.window
                source = e.plan.source_frame
                source = "the counter-pose" if source is None else f"source frame {source:.2f}"
                LOG.info("plan at frame %d: window %.2f-%.2f, winner %d, %s, alpha %.3f", e.frame, w.start, w.end,
                         e.plan.winner, source, w.alpha)
        first = self.proc.emitted - len(frames)
        for i, y in enumerate(frames):
            index, time_s = self.pending.popleft()
            out = Emitted(index, time_s, y, self.proc.components[i], events.get(first + i, []), self.last_input)
            if pace_s and i:
                time.sleep(pace_s)
            for s in self.sinks:
                s.send(out)
            self.emitted += 1


@dataclass
class ServeResult:
    received: int
    emitted: int
    dropped: dict[str, int]
    plans: list  # plan summaries (when asked for)
    plan_count: int = 0
    takes: int = 1
    stopped: bool = False  # by a signal, not by /face/end or the idle time


def listen_socket(listen: tuple[str, int]) -> socket.socket:
    """A UDP socket bound to ``listen``; a port in use, an address that is not this machine's or a host that does
    not resolve is a ValueError naming it (one line for the operator)."""
    host, port = listen
    try:
        addresses = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise ValueError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        sock.bind(addresses[0][4])
    except OSError as exc:
        sock.close()
        raise ValueError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    return sock


def serve(
    model: Model,
    lookahead: int,
    listen: tuple[str, int],
    sinks: list,
    live: int = 0,
    idle_s: float | None = None,
    stats_every_s: float = 1.0,
    on_listening=None,
    should_stop=None,
    keep_plans: bool = False,
    summarise=None,
    restart_gap_s: float = 1.0,
    on_status=None,
) -> ServeResult:
    """Receive ``/face/frame`` bundles on ``listen`` until ``/face/end``, ``idle_s`` without traffic (counted
    from the start too) or ``should_stop()`` (a signal), then flush the last ``L`` frames to every sink.

    Every datagram is checked before python-osc reads it (``stream.osc_in``): at most a few dozen messages, each
    matched by exact address. A sender that starts again from an earlier index after ``restart_gap_s`` without
    frames (or after agreeing frames, see ``FrameAssembler``) starts a new take: the processor is flushed and a
    fresh one takes over, the sinks go on.

    Parameters
    ----------
    on_listening : callable(host, port) | None
        Called once the socket is bound (with the port the system chose when 0 was asked for).
    should_stop : callable() -> bool | None
        Checked between datagrams and at least every 50 ms.
    keep_plans, summarise
        As :class:`Driver`: keep each plan's summary ``summarise(event)`` (for a report).
    on_status : callable(received, emitted, plans, dropped) | None
        Called with the running counts between datagrams (for a status line; it decides how often to draw).
    """
    sock = listen_socket(listen)
    sock.settimeout(0.05)
    host, port = sock.getsockname()
    LOG.info("listening for %s on %s:%d", FRAME_IN, host, port)
    if on_listening is not None:
        on_listening(host, port)
    limit = 1e3 * max(1.0, float(np.abs(model.x0).max())) if model.x0.size else 1e9
    assembler = FrameAssembler(model.points, limit=limit)

    def new_driver() -> Driver:
        return Driver(model, lookahead, sinks, live=live, keep_plans=keep_plans, summarise=summarise)

    driver = new_driver()
    totals = {"received": 0, "emitted": 0, "plans": 0}
    plans: list = []
    take = 0
    buffer = bytearray(1 << 16)  # one buffer for every datagram: hostile traffic does not fragment the heap
    view = memoryview(buffer)
    reported: set[str] = set()
    last_traffic = last_frame = time.monotonic()
    next_stats = time.monotonic() + stats_every_s
    ended = stopped = False

    def received() -> int:
        return totals["received"] + driver.received

    def emitted() -> int:
        return totals["emitted"] + driver.emitted

    def retire(pace: bool) -> None:
        nonlocal driver
        driver.close(pace_s=1.0 / model.fps if pace else 0.0)
        totals["received"] += driver.received
        totals["emitted"] += driver.emitted
        totals["plans"] += driver.plan_count
        plans.extend(driver.plans)

    def hand_on(frames) -> None:
        nonlocal driver, take
        for frame in frames:
            if frame.take != take:
                retire(pace=False)
                driver = new_driver()
                take = frame.take
                LOG.info("the sender started again at frame %d: a new take", frame.index)
            driver.push(frame.index, frame.time_s, frame.positions)

    try:
        while not ended:
            if should_stop is not None and should_stop():
                stopped = True
                break
            now = time.monotonic()
            if now >= next_stats:
                for s in sinks:
                    s.stats(received(), emitted(), assembler.dropped)
                next_stats = now + stats_every_s
            if on_status is not None:
                on_status(received(), emitted(), totals["plans"] + driver.plan_count, assembler.dropped)
            try:
                size, _ = sock.recvfrom_into(buffer)
            except TimeoutError:
                if idle_s is not None and time.monotonic() - last_traffic > idle_s:
                    break
                continue
            last_traffic = time.monotonic()
            try:
                elements = osc_in.elements(view[:size])
            except osc_in.Dropped as d:
                assembler.drop(d.reason)
                elements = []
            for element in elements:
                try:
                    address, args = osc_in.message(element)
                except osc_in.Dropped as d:
                    assembler.drop(d.reason)
                    continue
                if address == END:
                    ended = True
                    break
                if assembler._last is not None and last_traffic - last_frame > restart_gap_s and \
                        isinstance(args[0], int) and args[0] <= assembler._last:
                    hand_on(assembler.new_take())
                last_frame = last_traffic
                hand_on(assembler.add(args))
            for reason, count in assembler.dropped.items():
                if count and reason not in reported:
                    reported.add(reason)
                    LOG.warning("dropping %s traffic (first seen after %d frames); counted in /anticipation/stats",
                                reason.replace("_", " "), received())
        hand_on(assembler.finish())
        # The last L frames leave at the frame rate, as they would have had the take gone on.
        retire(pace=True)
        for s in sinks:
            s.stats(totals["received"], totals["emitted"], assembler.dropped)
    finally:
        sock.close()
    return ServeResult(totals["received"], totals["emitted"], dict(assembler.dropped), plans, totals["plans"],
                       take + 1, stopped)


def send_take(positions: np.ndarray, fps: float, to: tuple[str, int], realtime: bool = True,
              max_datagram: int = MAX_DATAGRAM, end: bool = True, first_index: int = 0) -> int:
    """Stream a recorded take as ``/face/frame`` bundles at its frame rate; returns datagrams sent.

    The destination is resolved once (a ValueError naming it when it does not resolve). Interrupted (Ctrl-C),
    it still sends ``/face/end`` before the KeyboardInterrupt goes on, so the processor flushes and stops.
    """
    host, port = to
    try:
        address = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)[0][4]
    except socket.gaierror as exc:
        raise ValueError(f"cannot send to {host}:{port}: {exc.strerror}") from None
    sent = 0
    start = time.perf_counter()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            for k, frame in enumerate(positions):
                if realtime:
                    delay = start + k / fps - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                for dgram in encode_frame(FRAME_IN, first_index + k, k / fps, frame, max_datagram):
                    sock.sendto(dgram, address)
                    sent += 1
        finally:
            if end:  # also when interrupted: the processor flushes and stops
                sock.sendto(encode_end(), address)
                sent += 1
    return sent
