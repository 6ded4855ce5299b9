"""Live I/O around the processor: frames from OSC (or a recorded take), out to OSC, serial and a file.

Bad traffic never stops the processor: every datagram that cannot be used is dropped and counted by reason
(``stream.osc_link.DROP_REASONS``), with one log line the first time a reason occurs and a
``/anticipation/stats`` message once a second on every OSC output (the loop is ``stream.receive``'s, shared with
the Live Link Face and VMC inputs). An OSC output sends the blob layout (``stream.osc_link``) or the floats layout
game engines read (``stream.osc_floats``), with ``/anticipation/info`` at start and once a second.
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
from stream.face_in import FaceSource
from stream.osc_floats import ENGINE_DATAGRAM, channel_values, encode_floats
from stream.osc_link import (
    DROP_REASONS,
    FRAME_IN,
    FRAME_OUT,
    MAX_DATAGRAM,
    components_message,
    encode_end,
    encode_frame,
    encode_stats,
    plan_message,
    stats_message,
)
from stream.processor import PlanEvent, Processor
from stream.receive import ServeResult, receive

__all__ = [
    "Driver",
    "Emitted",
    "FaceSource",
    "OscSink",
    "Recorder",
    "SerialFrames",
    "ServeResult",
    "Sink",
    "listen_socket",
    "parse_address",
    "resolve",
    "send_take",
    "serve",
]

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
    extra: object = None  # what came with the input frame and leaves with it (stream.weight_frames.Carried)


class Sink(Protocol):
    def send(self, frame: Emitted) -> None: ...
    def stats(self, received: int, emitted: int, dropped: dict[str, int]) -> None: ...
    def close(self) -> None: ...


def resolve(address: tuple[str, int]) -> tuple[str, int]:
    """A destination resolved once, at start (a name lookup per datagram would stall the show on a mistyped host);
    a host that does not resolve is a ValueError naming it."""
    host, port = address
    try:
        return socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)[0][4]
    except socket.gaierror as exc:
        raise ValueError(f"cannot send to {host}:{port}: {exc.strerror}") from None


def _plan_messages(frame: Emitted) -> list:
    out = []
    for event in frame.plans:
        w = event.plan.window
        source = event.plan.source_frame
        out.append(
            plan_message(
                math.ceil(w.start), math.ceil(w.end), math.nan if source is None else source, event.plan.winner, w.alpha
            )
        )
    return out


class OscSink:
    """Sends each emitted frame over UDP: ``/anticipation/frame`` bundles with components and plans (``layout``
    "blob"), or plain ``/anticipation/floats`` messages and the plans ("floats", ``stream.osc_floats``).

    Parameters
    ----------
    info : list[bytes]
        The ``/anticipation/info`` datagrams (``stream.osc_floats.encode_info``), sent at once and then every
        `info_every_s` seconds; empty sends none.
    kind : "points" or "weights"
        How the floats layout reads a frame (``stream.osc_floats.channel_values``).
    """

    label = "osc"

    def __init__(
        self,
        address: tuple[str, int],
        max_datagram: int = MAX_DATAGRAM,
        layout: str = "blob",
        info: list[bytes] | None = None,
        kind: str = "points",
        info_every_s: float = 1.0,
    ):
        if layout not in ("blob", "floats"):
            raise ValueError(f"the OSC layout is 'blob' or 'floats', got {layout!r}")
        self.address = resolve(address)
        self.max_datagram = max_datagram
        self.layout = layout
        self.kind = kind
        self.info = list(info or [])
        self.info_every_s = info_every_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sent = 0
        self.errors = 0
        self._next_info = -math.inf
        self._info_if_due()

    def send(self, frame: Emitted) -> None:
        self._info_if_due()
        if self.layout == "floats":
            values = channel_values(self.kind, frame.positions)
            for dgram in encode_floats(frame.index, frame.time_s, values, min(self.max_datagram, ENGINE_DATAGRAM)):
                self._sendto(dgram)
            for message in _plan_messages(frame):
                self._sendto(message.dgram)
        else:
            extra = (components_message(frame.index, frame.components), *_plan_messages(frame))
            for dgram in encode_frame(FRAME_OUT, frame.index, frame.time_s, frame.positions, self.max_datagram, extra):
                self._sendto(dgram)
        self.sent += 1

    def stats(self, received: int, emitted: int, dropped: dict[str, int]) -> None:
        """``/anticipation/stats`` with every reason of `dropped` in its order (a bundle, or a plain message in
        the floats layout)."""
        reasons = tuple(dropped) or DROP_REASONS
        if self.layout == "floats":
            self._sendto(stats_message(received, emitted, dropped, reasons).dgram)
        else:
            self._sendto(encode_stats(received, emitted, dropped, reasons))
        self._info_if_due()

    def _info_if_due(self) -> None:
        now = time.monotonic()
        if self.info and now >= self._next_info:
            for dgram in self.info:
                self._sendto(dgram)
            self._next_info = now + self.info_every_s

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

    def __init__(
        self, model: Model, lookahead: int, sinks: list, live: int = 0, keep_plans: bool = True, summarise=None
    ):
        self.proc = Processor(model, lookahead, live=live)
        self.sinks = sinks
        self.pending: deque[tuple[int, float, object]] = deque()
        self.received = 0
        self.emitted = 0
        # A replay keeps its plans; a live show keeps a count, and each plan's summary (``summarise(event)``,
        # a small dict) only when a report is asked for: no plan's arrays outlive its window.
        self.keep_plans = keep_plans
        self.summarise = summarise
        self.plans: list = []
        self.plan_count = 0
        self.last_input = -1

    def push(self, index: int, time_s: float, positions: np.ndarray, extra: object = None) -> None:
        """One input frame; ``extra`` leaves with it (``Emitted.extra``), ``L`` frames later."""
        self.pending.append((index, time_s, extra))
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
                LOG.info(
                    "plan at frame %d: window %.2f-%.2f, winner %d, %s, alpha %.3f",
                    e.frame,
                    w.start,
                    w.end,
                    e.plan.winner,
                    source,
                    w.alpha,
                )
        first = self.proc.emitted - len(frames)
        for i, y in enumerate(frames):
            index, time_s, extra = self.pending.popleft()
            out = Emitted(index, time_s, y, self.proc.components[i], events.get(first + i, []), self.last_input, extra)
            if pace_s and i:
                time.sleep(pace_s)
            for s in self.sinks:
                s.send(out)
            self.emitted += 1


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
    source=None,
) -> ServeResult:
    """Receive frames on ``listen`` until the sender ends the take (``/face/end``), ``idle_s`` without traffic
    (counted from the start too) or ``should_stop()`` (a signal), then flush the last ``L`` frames to every sink.

    Every datagram is checked before it is parsed: ``/face/frame`` by ``stream.osc_in`` (at most a few dozen
    messages, each matched by exact address). A sender that starts again from an earlier index after
    ``restart_gap_s`` without frames starts a new take: the processor is flushed and a fresh one takes over, the
    sinks go on.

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
    source : stream.receive.Source | None
        The input (``stream.llf_link.LlfSource``, ``stream.vmc_link.VmcSource``); None: ``/face/frame``
        (:class:`FaceSource`).
    """
    sock = listen_socket(listen)
    try:
        sock.settimeout(0.05)
        host, port = sock.getsockname()
        if source is None:
            limit = 1e3 * max(1.0, float(np.abs(model.x0).max())) if model.x0.size else 1e9
            source = FaceSource(model.points, limit, restart_gap_s)
        LOG.info("listening for %s on %s:%d", source.what, host, port)
        if on_listening is not None:
            on_listening(host, port)

        def new_driver() -> Driver:
            return Driver(model, lookahead, sinks, live=live, keep_plans=keep_plans, summarise=summarise)

        return receive(source, sock, new_driver, sinks, model.fps, idle_s, stats_every_s, should_stop, on_status)
    finally:
        sock.close()


def send_take(
    positions: np.ndarray,
    fps: float,
    to: tuple[str, int],
    realtime: bool = True,
    max_datagram: int = MAX_DATAGRAM,
    end: bool = True,
    first_index: int = 0,
) -> int:
    """Stream a recorded take as ``/face/frame`` bundles at its frame rate; returns datagrams sent.

    The destination is resolved once (a ValueError naming it when it does not resolve). Interrupted (Ctrl-C),
    it still sends ``/face/end`` before the KeyboardInterrupt goes on, so the processor flushes and stops.
    """
    address = resolve(to)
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
