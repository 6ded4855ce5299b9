"""Serial out for servo rigs (SPEC "Wire formats"): the sink, one packet per emitted frame, never blocking.

``SerialSink`` quantises and encodes each frame (``stream.serial.packet``), sends it with one write when the
line takes it and drops it otherwise, and counts what it sent and what it dropped by reason (``counts()``,
``DROP_REASONS``); a port that is gone is reopened. ``SerialFrames`` adapts it to the frames the driver emits.
The line, its ports and their faults are ``stream.serial.port``; the reader and ``python -m stream serial-dump``
are ``stream.serial.dump``.
"""

from __future__ import annotations

import os
import queue
import select
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import serial

from stream.limits import wrap_uint32
from stream.receive import Emitted
from stream.serial.packet import (
    DELIMITER,
    encode_packet,
    frame_bytes,
    quantise,
)
from stream.serial.port import (
    BITS_PER_BYTE,
    DEFAULT_BAUD,
    DROP_REASONS,
    PortError,
    check_baud,
    failure_reason,
    fileno_of,
    write_failure,
)

__all__ = ["COUNTS", "SerialFrames", "SerialSink"]

OUT_OF_RANGE = ("wrapped_index",)  # what the packet changes and counts (``stream.limits``): an index past uint32
COUNTS = ("sent", *DROP_REASONS, *OUT_OF_RANGE, "reopened")  # what SerialSink.counts() reports


def _is_open(port: Any) -> bool:
    if hasattr(port, "is_open"):  # pyserial
        return bool(port.is_open)
    return not getattr(port, "closed", False)  # io files


class SerialSink:
    """Sends one packet per frame to a serial port, never blocking: what cannot go out at once is dropped.

    Parameters
    ----------
    url_or_port : str or serial object
        Anything ``serial.serial_for_url`` opens (a device path, ``loop://``, a pseudo-terminal's slave), or an
        open port or binary file with ``write`` (the sink then owns it: it closes it and, when it is gone, reopens
        it with its ``open()`` if it has one). A port with a file descriptor must be non-blocking (pyserial's are).
        A URL that cannot be opened raises ``PortError`` (a ValueError, one line: the URL and why) here.
    amplitude : (C,) float
        ``A_c`` (``model.amplitude``), non-negative.
    baud : int
        The line's rate, for a port opened from a URL (a port passed in keeps its own). ``line_load`` says whether
        it carries the frame rate.
    write_timeout : float or None
        pyserial's write timeout for a port opened from a URL. None: 0 (never waits; the sink writes only when
        ``select`` says the descriptor takes bytes) on a port with a file descriptor, and on one without
        (``loop://``, which refuses any write that takes longer than its timeout at its baud rate, 10 bits a byte)
        the time the longest frame takes at ``baud`` (1 ms for 6 values, 10 ms for 52 at 115200): a send waits
        that long at most, when the line fills.
    reopen_interval : float
        Seconds between reopen attempts once the port is gone.
    clock : callable
        Monotonic seconds; injectable for tests.

    Attributes
    ----------
    counters : dict[str, int]
        ``sent``; the drops by reason (``DROP_REASONS``): ``line_full`` (no room, write timed out or went out in
        part), ``port_gone`` (closed, unplugged, hung up, or not reopened yet), ``write_error`` (any other failed
        write; the port is kept); ``wrapped_index`` (a frame index past uint32, sent modulo ``2**32``);
        ``reopen_attempts``, ``reopened``. ``counts()`` gives a copy for reports.
    """

    def __init__(
        self,
        url_or_port: Any,
        amplitude: np.ndarray,
        *,
        baud: int = DEFAULT_BAUD,
        write_timeout: float | None = None,
        reopen_interval: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ):
        a = np.asarray(amplitude, dtype=np.float64)
        if a.ndim != 1 or not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"amplitude must be (C,) finite and non-negative, got shape {a.shape}: {a}")
        check_baud(baud)
        if write_timeout is not None and not write_timeout >= 0:
            raise ValueError(f"write_timeout must be None or >= 0 seconds, got {write_timeout}")
        if not reopen_interval >= 0:
            raise ValueError(f"reopen_interval must be >= 0 seconds, got {reopen_interval}")
        self.amplitude = a
        self.baud = int(baud)
        self.write_timeout = write_timeout
        self.reopen_interval = reopen_interval
        self.clock = clock
        self.counters = {
            "sent": 0,
            **dict.fromkeys(DROP_REASONS, 0),
            **dict.fromkeys(OUT_OF_RANGE, 0),
            "reopen_attempts": 0,
            "reopened": 0,
        }
        self.url: str | None = url_or_port if isinstance(url_or_port, str) else None
        self.port: Any = None if self.url is not None else url_or_port
        self._fd: int | None = None
        self._gone_since: float | None = None  # None while the port is up
        self._torn = False  # the last write may have gone out in part: resynchronise with a 0x00
        self._open()

    def send(self, index: int, values: np.ndarray) -> bool:
        """Quantise and send frame ``index`` (``values`` : (C,) float ``G_c``); True if it went out whole.

        Updates ``counters``; when the port is gone, tries to reopen it if ``reopen_interval`` has passed.
        """
        if wrap_uint32(index) != index:
            self.counters["wrapped_index"] += 1
        return self.send_bytes(encode_packet(index, quantise(values, self.amplitude)))

    def send_bytes(self, data: bytes) -> bool:
        """Write one encoded packet with one write, or drop it and count why; never raises for the port's faults."""
        if self._gone_since is not None and not self._try_reopen(self._gone_since):
            return self._drop("port_gone")
        if self._torn:
            data = DELIMITER + data
        try:
            room = self._has_room()
        except (OSError, ValueError):  # the descriptor was closed under the sink
            self._lost()
            return self._drop("port_gone")
        if not room:
            return self._drop("line_full")
        try:
            n = self.port.write(data)
        except (serial.SerialException, OSError, ValueError, queue.Full) as e:
            reason = write_failure(e)
            if reason == "port_gone":
                self._lost()
            else:
                self._torn = True  # some bytes may have gone out
            return self._drop(reason)
        n = 0 if n is None else n  # a non-blocking file with no room
        self._torn = n != len(data) and (n != 0 or self._torn)
        if n != len(data):
            return self._drop("line_full")
        self.counters["sent"] += 1
        return True

    def counts(self) -> dict[str, int]:
        """A snapshot: ``sent``, ``line_full``, ``port_gone``, ``write_error``, ``wrapped_index``, ``reopened``
        (frames and reopens)."""
        return {k: self.counters[k] for k in COUNTS}

    def close(self) -> None:
        """Close the port (also one passed in)."""
        if self.port is not None:
            try:
                self.port.close()
            except (serial.SerialException, OSError):
                pass
        self._fd = None

    def __enter__(self) -> SerialSink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _drop(self, reason: str) -> bool:
        self.counters[reason] += 1
        return False

    def _has_room(self) -> bool:
        """Whether the line takes a byte now; True when the port cannot tell (its write then decides)."""
        if self._fd is not None:
            # pyserial spins on EAGAIN with write_timeout=0 (pyserial issue #280): only write when there is room
            return bool(select.select([], [self._fd], [], 0)[1])
        size = getattr(self.port, "buffer_size", None)  # pyserial's loop:// holds its bytes in a queue this long
        if isinstance(size, int):
            try:
                return bool(self.port.out_waiting < size)
            except serial.SerialException:  # closed: the write says so
                return True
        return True

    def _open(self) -> None:
        if self.url is not None:
            wt = 0.0 if self.write_timeout is None else self.write_timeout
            try:
                self.port = serial.serial_for_url(self.url, baudrate=self.baud, write_timeout=wt)
            except (serial.SerialException, OSError, ValueError) as e:
                raise PortError(self.url, failure_reason(e)) from None
        elif not _is_open(self.port):
            if not hasattr(self.port, "open"):
                raise PortError(repr(self.port), "it is closed and has no open()")
            try:
                self.port.open()
            except (serial.SerialException, OSError, ValueError) as e:
                raise PortError(str(getattr(self.port, "port", None) or self.port), failure_reason(e)) from None
        self._fd = fileno_of(self.port)
        if self._fd is not None and os.get_blocking(self._fd):
            raise ValueError(f"the port's file descriptor {self._fd} must be non-blocking (os.set_blocking)")
        if self.url is not None and self.write_timeout is None and self._fd is None:
            # long enough for loop:// to take the longest frame (and its resync 0x00) at this baud rate
            self.port.write_timeout = BITS_PER_BYTE * (frame_bytes(self.amplitude.size) + 1) / self.baud
        self._gone_since = None
        self._torn = False  # a fresh connection starts between packets

    def _lost(self) -> None:
        self.close()
        self._gone_since = self.clock()

    def _try_reopen(self, gone_since: float) -> bool:
        now = self.clock()
        if now - gone_since < self.reopen_interval:
            return False
        self.counters["reopen_attempts"] += 1
        self._gone_since = now
        try:
            self._open()
        except (serial.SerialException, OSError, ValueError):  # PortError is a ValueError
            return False
        self.counters["reopened"] += 1
        return True


class SerialFrames:
    """Adapts a serial sink (``stream.serial.sink.SerialSink``) to emitted frames: component values only."""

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
