"""Live I/O around the processor: frames from OSC (or a recorded take), out to OSC, serial and a file.

Bad traffic never stops the processor: every datagram that cannot be used is dropped and counted by reason
(``stream.osc_link.DROP_REASONS``), with one log line the first time a reason occurs and a
``/anticipation/stats`` message once a second on every OSC output.
"""

from __future__ import annotations

import math
import socket
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Protocol, TextIO

import numpy as np
from pythonosc import osc_packet
from pythonosc.dispatcher import Dispatcher

from offline.model import Model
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
        self.address = address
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

    def __init__(self, sink):
        self.sink = sink

    def send(self, frame: Emitted) -> None:
        self.sink.send(frame.index, frame.components)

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

    def __init__(self, model: Model, lookahead: int, sinks: list, live: int = 0, log: TextIO | None = None):
        self.proc = Processor(model, lookahead, live=live)
        self.sinks = sinks
        self.pending: deque[tuple[int, float]] = deque()
        self.received = 0
        self.emitted = 0
        self.plans: list[PlanEvent] = []
        self.log = log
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
            self.plans.append(e)
            if self.log is not None:
                w = e.plan.window
                source = e.plan.source_frame
                source = "the counter-pose" if source is None else f"source frame {source:.2f}"
                self.log.write(f"plan at frame {e.frame}: window {w.start:.2f}-{w.end:.2f}, winner "
                               f"{e.plan.winner}, {source}, alpha {w.alpha:.3f}\n")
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
    plans: list[PlanEvent]


def serve(
    model: Model,
    lookahead: int,
    listen: tuple[str, int],
    sinks: list,
    live: int = 0,
    idle_s: float | None = None,
    log: TextIO | None = sys.stderr,
    stats_every_s: float = 1.0,
    on_listening=None,
) -> ServeResult:
    """Receive ``/face/frame`` bundles on ``listen`` until ``/face/end`` (or ``idle_s`` without traffic).

    Parameters
    ----------
    on_listening : callable(host, port) | None
        Called once the socket is bound (with the port the system chose when 0 was asked for).
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(listen)
    sock.settimeout(0.05)
    host, port = sock.getsockname()
    if log is not None:
        log.write(f"listening for {FRAME_IN} on {host}:{port}\n")
        log.flush()
    if on_listening is not None:
        on_listening(host, port)
    assembler = FrameAssembler(model.points)
    driver = Driver(model, lookahead, sinks, live=live, log=log)
    state = {"end": False}
    ready: list = []
    dispatcher = Dispatcher(strict_timing=False)  # a future timetag must not stall the server
    dispatcher.map(FRAME_IN, lambda address, *args: ready.extend(assembler.add(list(args))))
    dispatcher.map(END, lambda address, *args: state.update(end=True))
    dispatcher.set_default_handler(lambda address, *args: assembler.drop("unknown_address"))
    reported: set[str] = set()
    last_traffic = time.monotonic()
    next_stats = time.monotonic() + stats_every_s
    try:
        while not state["end"]:
            now = time.monotonic()
            if now >= next_stats:
                for s in sinks:
                    s.stats(driver.received, driver.emitted, assembler.dropped)
                next_stats = now + stats_every_s
            try:
                data, client = sock.recvfrom(1 << 16)
            except TimeoutError:
                if idle_s is not None and driver.received and time.monotonic() - last_traffic > idle_s:
                    break
                continue
            last_traffic = time.monotonic()
            try:
                packet = osc_packet.OscPacket(data)
            except osc_packet.ParseError:
                assembler.drop("unparsable")
                packet = None
            if packet is not None:
                for timed in packet.messages:
                    for handler in dispatcher.handlers_for_address(timed.message.address):
                        handler.invoke(client, timed.message)
            for frame in ready:
                driver.push(frame.index, frame.time_s, frame.positions)
            ready.clear()
            for reason, count in assembler.dropped.items():
                if count and reason not in reported:
                    reported.add(reason)
                    if log is not None:
                        log.write(f"dropping {reason.replace('_', ' ')} traffic (first seen after "
                                  f"{driver.received} frames); counted in {'/anticipation/stats'}\n")
        for frame in assembler.finish():
            driver.push(frame.index, frame.time_s, frame.positions)
        # The last L frames leave at the frame rate, as they would have had the take gone on.
        driver.close(pace_s=1.0 / model.fps)
        for s in sinks:
            s.stats(driver.received, driver.emitted, assembler.dropped)
    finally:
        sock.close()
    return ServeResult(driver.received, driver.emitted, dict(assembler.dropped), driver.plans)


def send_take(positions: np.ndarray, fps: float, to: tuple[str, int], realtime: bool = True,
              max_datagram: int = MAX_DATAGRAM, end: bool = True, first_index: int = 0) -> int:
    """Stream a recorded take as ``/face/frame`` bundles at its frame rate; returns datagrams sent."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = 0
    start = time.perf_counter()
    try:
        for k, frame in enumerate(positions):
            if realtime:
                delay = start + k / fps - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            for dgram in encode_frame(FRAME_IN, first_index + k, k / fps, frame, max_datagram):
                sock.sendto(dgram, to)
                sent += 1
        if end:
            sock.sendto(encode_end(), to)
            sent += 1
    finally:
        sock.close()
    return sent
