"""Serial out for servo rigs: one packet per emitted frame, COBS-framed, with a CRC (SPEC "Wire formats").

The per-component values ``G_c`` of a frame are quantised to int16 by the model's ``A_c``::

    q_c = clip(round(32767 * G_c / A_c), -32767, 32767)

rounding half to even (``numpy.rint``). Values beyond ``±A_c`` saturate at ``±32767``; ``A_c = 0`` and a NaN
``G_c`` give 0; ``-32768`` is never sent. ``dequantise`` inverts it: ``G_c ≈ q_c * A_c / 32767``.

Packet (all fields little-endian), before framing:

=======  =====  ===========  ==========================================================
offset   size   type         field
=======  =====  ===========  ==========================================================
0        2      bytes        magic ``b"AF"``
2        1      uint8        version, 1
3        4      uint32       frame index
7        2      uint16       count ``C``
9        2 C    int16 [C]    ``q_0 … q_{C-1}``
9 + 2 C  2      uint16       CRC-16/CCITT-FALSE of bytes ``0 … 9 + 2 C - 1``
=======  =====  ===========  ==========================================================

CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, no reflection, no final xor (``binascii.crc_hqx(data,
0xFFFF)``; check value 0x29B1 for ``b"123456789"``). The whole packet is COBS-encoded (so it holds no 0x00) and
followed by one 0x00 delimiter. After a write that went out only in part, the sink starts its next write with an
extra 0x00 so the receiver drops the torn packet (one bad packet) and decodes the next; readers skip empty frames.

The line is 8N1 (10 bits a byte) at 115200 baud unless told: ``line_load(baud, C, fps)`` is the share of it a
frame rate needs (``frame_bytes(C)`` bytes a frame at most) and ``line_warning`` says so in one line when that is
above 1, since the frames the line cannot take are dropped.

``encode_packet`` and ``decode_packet`` are pure; ``SerialSink`` only sends, never blocks the processor, and counts
what it sent and what it dropped by reason (``counts()``); ``PacketReader`` splits a byte stream into packets;
``dump`` / ``main_dump`` are ``python -m stream serial-dump``.
"""

from __future__ import annotations

import argparse
import binascii
import errno
import os
import queue
import select
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np
import serial
from cobs import cobs

MAGIC = b"AF"
VERSION = 1
Q_MAX = 32767
HEADER = struct.Struct("<2sBIH")  # magic, version, frame index, count
CRC = struct.Struct("<H")
MAX_COUNT = 0xFFFF
MAX_INDEX = 0xFFFFFFFF
_MAX_PACKET = HEADER.size + 2 * MAX_COUNT + CRC.size
MAX_FRAME = _MAX_PACKET + _MAX_PACKET // 254 + 2  # the longest COBS encoding of a packet
DELIMITER = b"\x00"
DEFAULT_BAUD = 115200
BITS_PER_BYTE = 10  # an 8N1 line: a start bit, 8 data bits, a stop bit
DROP_REASONS = ("line_full", "port_gone", "write_error")
COUNTS = ("sent", *DROP_REASONS, "reopened")  # what SerialSink.counts() reports
_FULL_ERRNOS = frozenset({errno.EAGAIN, errno.EWOULDBLOCK})
_GONE_ERRNOS = frozenset({errno.EIO, errno.ENXIO, errno.ENODEV, errno.ENOENT, errno.EBADF, errno.EPIPE})


class PacketError(ValueError):
    """A frame that is not a valid packet (bad COBS, magic, version, length or CRC)."""


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout) of ``data``."""
    return binascii.crc_hqx(data, 0xFFFF)


def quantise(values: np.ndarray, amplitude: np.ndarray) -> np.ndarray:
    """``q_c = clip(round(32767 G_c / A_c), -32767, 32767)``; 0 where ``A_c = 0`` or ``G_c`` is NaN.

    Parameters
    ----------
    values : (C,) float
        ``G_c``.
    amplitude : (C,) float
        ``A_c``, non-negative.

    Returns
    -------
    (C,) int16
    """
    g = np.asarray(values, dtype=np.float64)
    a = np.asarray(amplitude, dtype=np.float64)
    if g.shape != a.shape or g.ndim != 1:
        raise ValueError(f"values and amplitude must both have shape (C,), got {g.shape} and {a.shape}")
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = np.rint(Q_MAX * g / a)
    scaled[(a == 0) | np.isnan(scaled)] = 0.0
    return np.clip(scaled, -Q_MAX, Q_MAX).astype(np.int16)


def dequantise(q: np.ndarray, amplitude: np.ndarray) -> np.ndarray:
    """``G_c ≈ q_c A_c / 32767``: (C,) int16 and (C,) float to (C,) float64."""
    q = np.asarray(q)
    a = np.asarray(amplitude, dtype=np.float64)
    if q.shape != a.shape:
        raise ValueError(f"q and amplitude must have the same shape (C,), got {q.shape} and {a.shape}")
    return q.astype(np.float64) * a / Q_MAX


def encode_packet(index: int, q: np.ndarray) -> bytes:
    """The bytes on the wire for frame ``index``: COBS(packet) + 0x00 (table in the module docstring).

    Parameters
    ----------
    index : int
        Frame index, 0 … 2**32 - 1.
    q : (C,) int16
        Quantised values (``quantise``), C ≤ 65535.
    """
    if q.dtype != np.int16 or q.ndim != 1 or q.size > MAX_COUNT:
        raise ValueError(f"q must be (C,) int16 with C <= {MAX_COUNT}, got {q.shape} {q.dtype}")
    if not 0 <= index <= MAX_INDEX:
        raise ValueError(f"frame index must be in 0 … {MAX_INDEX} (uint32), got {index}")
    body = HEADER.pack(MAGIC, VERSION, index, q.size) + q.astype("<i2", copy=False).tobytes()
    return cobs.encode(body + CRC.pack(crc16(body))) + DELIMITER


@dataclass(frozen=True, eq=False)
class Packet:
    """A decoded packet. ``values`` : (C,) int16, the quantised ``q_c``."""

    index: int
    values: np.ndarray


def decode_packet(frame: bytes) -> Packet:
    """Decode one COBS frame (with or without its trailing 0x00); raises ``PacketError`` (a ValueError)."""
    if frame.endswith(DELIMITER):
        frame = frame[:-1]
    try:
        raw = cobs.decode(frame)
    except cobs.DecodeError as e:
        raise PacketError(f"not a COBS frame ({e})") from None
    if len(raw) < HEADER.size + CRC.size:
        raise PacketError(f"packet too short: expected at least {HEADER.size + CRC.size} bytes, got {len(raw)}")
    magic, version, index, count = HEADER.unpack_from(raw)
    if magic != MAGIC:
        raise PacketError(f"bad magic: expected {MAGIC!r}, got {magic!r}")
    if version != VERSION:
        raise PacketError(f"unsupported version: expected {VERSION}, got {version}")
    expected = HEADER.size + 2 * count + CRC.size
    if len(raw) != expected:
        raise PacketError(f"bad length: count {count} needs {expected} bytes, got {len(raw)}")
    (crc,) = CRC.unpack_from(raw, expected - CRC.size)
    actual = crc16(raw[: expected - CRC.size])
    if crc != actual:
        raise PacketError(f"bad CRC: packet says 0x{crc:04X}, bytes give 0x{actual:04X}")
    values = np.frombuffer(raw, dtype="<i2", count=count, offset=HEADER.size).astype(np.int16)
    return Packet(index, values)


class PacketReader:
    """Splits a byte stream on 0x00 and decodes the frames; bad frames are counted, not raised.

    Either feed it bytes (``feed``) or give it a source and call ``read``: a serial object (reads what is waiting,
    at least one byte, within the port's own timeout) or a binary file (with a file descriptor, waits at most
    ``poll`` seconds for data). Memory is bounded: a run of more than ``max_frame`` bytes without a delimiter is
    dropped and counted as one bad frame.

    Attributes
    ----------
    packets, bad : int
        Frames decoded and frames rejected so far.
    received : int
        Bytes fed so far.
    last_error : str | None
        Why the latest bad frame was rejected.
    """

    def __init__(self, source: Any = None, poll: float = 0.1, max_frame: int = MAX_FRAME):
        self.source = source
        self.poll = poll
        self.max_frame = max_frame
        self.packets = 0
        self.bad = 0
        self.received = 0
        self.last_error: str | None = None
        self._buffer = bytearray()
        self._skipping = False  # inside an over-long run, until the next delimiter

    def feed(self, data: bytes) -> list[Packet]:
        """Add bytes; return the packets they complete. Updates ``packets``, ``bad`` and the partial frame."""
        out: list[Packet] = []
        self.received += len(data)
        *complete, rest = bytes(data).split(DELIMITER)
        for part in complete:
            frame = bytes(self._buffer) + part
            self._buffer.clear()
            if self._skipping:
                self._skipping = False
                continue
            if frame:
                self._decode(frame, out)
        if not self._skipping:
            self._buffer += rest
            if len(self._buffer) > self.max_frame:
                self._reject(f"no delimiter within {self.max_frame} bytes")
                self._buffer.clear()
                self._skipping = True
        return out

    def read(self) -> list[Packet] | None:
        """One read from ``source``; the packets it completes ([] when nothing came), None at the end of a file.

        Updates the counters and the partial frame.
        """
        src = self.source
        if src is None:
            raise ValueError("PacketReader.read needs a source; use feed() for bytes")
        if hasattr(src, "in_waiting"):  # a serial port: its timeout bounds the wait, b"" is not an end
            return self.feed(src.read(max(1, src.in_waiting)))
        fd = _fileno(src)
        if fd is not None and not select.select([fd], [], [], self.poll)[0]:
            return []
        try:
            data = src.read(65536)
        except OSError as e:
            if e.errno == errno.EIO:  # a pseudo-terminal master whose slave side has closed
                return None
            raise
        if data is None:  # a non-blocking file with nothing to read
            return []
        if not data:
            return None
        return self.feed(data)

    def _decode(self, frame: bytes, out: list[Packet]) -> None:
        try:
            out.append(decode_packet(frame))
        except PacketError as e:
            self._reject(str(e))
        else:
            self.packets += 1

    def _reject(self, why: str) -> None:
        self.bad += 1
        self.last_error = why


# --- the line ------------------------------------------------------------------------------------------------


def frame_bytes(components: int) -> int:
    """The longest frame on the wire for ``C`` values: COBS(9 + 2 C + 2 bytes) + the 0x00 delimiter.

    COBS adds one code byte, and one more per further 254 bytes of data without a zero; below 254 bytes (C ≤ 121)
    every packet of ``C`` values has exactly this length.
    """
    if int(components) != components or not 0 <= components <= MAX_COUNT:
        raise ValueError(f"components must be an integer in 0 … {MAX_COUNT}, got {components}")
    n = HEADER.size + 2 * int(components) + CRC.size
    return n + 1 + (n - 1) // 254 + len(DELIMITER)


def line_load(baud: int, components: int, fps: float) -> float:
    """The share of an 8N1 line that ``fps`` frames a second of ``C`` values need: above 1, frames are dropped.

    ``load = 10 bits * frame_bytes(C) * fps / baud`` (a start bit, 8 data bits and a stop bit per byte).
    """
    _check_baud(baud)
    if not fps > 0:
        raise ValueError(f"fps must be a positive number of frames a second, got {fps}")
    return BITS_PER_BYTE * frame_bytes(components) * fps / baud


def line_warning(baud: int, components: int, fps: float, url: str | None = None) -> str | None:
    """One line saying that the line cannot carry the frame rate (``line_load > 1``), or None when it can."""
    load = line_load(baud, components, fps)
    if load <= 1:
        return None
    need = BITS_PER_BYTE * frame_bytes(components) * fps
    where = f"serial {url}" if url else "serial"
    return (
        f"{where}: {components} components at {fps:g} fps need {need:.0f} bit/s, {load:.2f} times what {baud} baud "
        f"carries: about {1 - 1 / load:.0%} of the frames will be dropped (raise the baud rate or lower the frame rate)"
    )


def _check_baud(baud: int) -> None:
    if isinstance(baud, bool) or int(baud) != baud or baud <= 0:
        raise ValueError(f"baud must be a positive integer, got {baud}")


class PortError(ValueError):
    """A serial port that cannot be opened; the message is one line, ``<url>: cannot open the serial port: why``."""

    def __init__(self, url: str, reason: str):
        self.url = url
        self.reason = reason
        super().__init__(f"{url}: cannot open the serial port: {reason}")


def _reason(e: BaseException) -> str:
    """Why an open failed, in one line: the OS's words for its errno when there is one."""
    code = getattr(e, "errno", None)
    text = os.strerror(code) if isinstance(code, int) and code > 0 else str(e)
    return " ".join(text.split()) or type(e).__name__


def write_failure(e: BaseException) -> str:
    """The drop reason for an exception a port's ``write`` raised: ``line_full``, ``port_gone`` or ``write_error``.

    pyserial's posix ports wrap the OSError in ``SerialException("write failed: ...")``: its errno is then the
    context's. Gone: closed (``PortNotOpenError``, ValueError of a closed file) or an errno of a vanished device.
    """
    if isinstance(e, (serial.SerialTimeoutException, queue.Full)):  # queue.Full: loop://'s queue filled
        return "line_full"
    if isinstance(e, (serial.PortNotOpenError, ValueError)):
        return "port_gone"
    code = e.errno if isinstance(e, OSError) and e.errno else getattr(e.__context__, "errno", None)
    if code in _FULL_ERRNOS:
        return "line_full"
    if code in _GONE_ERRNOS:
        return "port_gone"
    return "write_error"


def _fileno(port: Any) -> int | None:
    try:
        return int(port.fileno())
    except (AttributeError, OSError, ValueError, serial.SerialException):  # loop://, BytesIO, closed ports
        return None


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
        write; the port is kept); ``reopen_attempts``, ``reopened``. ``counts()`` gives a copy for reports.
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
        _check_baud(baud)
        if write_timeout is not None and not write_timeout >= 0:
            raise ValueError(f"write_timeout must be None or >= 0 seconds, got {write_timeout}")
        if not reopen_interval >= 0:
            raise ValueError(f"reopen_interval must be >= 0 seconds, got {reopen_interval}")
        self.amplitude = a
        self.baud = int(baud)
        self.write_timeout = write_timeout
        self.reopen_interval = reopen_interval
        self.clock = clock
        self.counters = {"sent": 0, **dict.fromkeys(DROP_REASONS, 0), "reopen_attempts": 0, "reopened": 0}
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
        """A snapshot: ``sent``, ``line_full``, ``port_gone``, ``write_error``, ``reopened`` (frames and reopens)."""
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
                raise PortError(self.url, _reason(e)) from None
        elif not _is_open(self.port):
            if not hasattr(self.port, "open"):
                raise PortError(repr(self.port), "it is closed and has no open()")
            try:
                self.port.open()
            except (serial.SerialException, OSError, ValueError) as e:
                raise PortError(str(getattr(self.port, "port", None) or self.port), _reason(e)) from None
        self._fd = _fileno(self.port)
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


def format_packet(p: Packet, amplitude: np.ndarray | None = None) -> str:
    """``frame 123: 5 values: 1021 -3344 ...`` and, with ``amplitude``, ``| 0.0312 -0.1021 ...``."""
    line = f"frame {p.index}: {p.values.size} values: " + " ".join(str(int(v)) for v in p.values)
    if amplitude is not None and amplitude.size == p.values.size:
        line += " | " + " ".join(f"{g:.6g}" for g in dequantise(p.values, amplitude))
    elif amplitude is not None:
        line += f" | (the model has {amplitude.size} components)"
    return line


def dump(
    url: Any,
    out: TextIO | None = None,
    count: int | None = None,
    timeout: float | None = None,
    amplitude: np.ndarray | None = None,
    baud: int = DEFAULT_BAUD,
) -> int:
    """Print one line per decoded packet (``format_packet``) read from ``url``; return how many were printed.

    ``url`` is anything ``serial.serial_for_url`` opens (at ``baud``), or an open serial object or binary file (left
    open). Prints to ``out`` (``sys.stdout`` by default). Stops after ``count`` packets, after ``timeout`` seconds
    without data, or at the end of a file. Bad frames are counted by the reader, not printed (``dump_packets`` gives
    access to the reader).
    """
    poll = _poll(timeout)
    port = serial.serial_for_url(url, baudrate=baud, timeout=poll) if isinstance(url, str) else url
    try:
        return dump_packets(PacketReader(port, poll=poll), out, count, timeout, amplitude)
    finally:
        if isinstance(url, str):
            port.close()


def dump_packets(
    reader: PacketReader,
    out: TextIO | None = None,
    count: int | None = None,
    timeout: float | None = None,
    amplitude: np.ndarray | None = None,
) -> int:
    """``dump``'s loop on a reader with a source (printing to ``out``, ``sys.stdout`` by default); return how many
    packets were printed."""
    out = sys.stdout if out is None else out
    printed = 0
    last_data = time.monotonic()
    while count is None or printed < count:
        seen = reader.received
        packets = reader.read()
        if packets is None:
            break
        for p in packets[: None if count is None else count - printed]:
            print(format_packet(p, amplitude), file=out, flush=True)
            printed += 1
        now = time.monotonic()
        if reader.received != seen:
            last_data = now
        elif timeout is not None and now - last_data >= timeout:
            break
    return printed


def _poll(timeout: float | None) -> float:
    return 0.1 if timeout is None else max(0.0, min(0.1, timeout))


def main_dump(argv: list[str]) -> int:
    """``python -m stream serial-dump URL [--count N] [--timeout S] [--baud B] [--model MODEL]``, options in any
    order; returns the exit code (0 after ``--help``, 2 for bad arguments or a port that does not open)."""
    p = argparse.ArgumentParser(
        prog="python -m stream serial-dump", description="Print the packets the serial sink sends, one line per frame."
    )
    p.add_argument("url", metavar="URL", help="a device path, a pseudo-terminal, or any pyserial URL (loop://)")
    p.add_argument("--count", type=int, default=None, metavar="N", help="stop after N packets")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="stop after S seconds without data")
    p.add_argument("--baud", type=int, default=DEFAULT_BAUD, metavar="B", help="line rate (default: %(default)s)")
    p.add_argument("--model", default=None, metavar="MODEL", help="a model, to print the values in its units too")
    try:
        args = p.parse_args(argv)
    except SystemExit as e:  # --help (0) or argparse's own error message (2)
        return e.code if isinstance(e.code, int) else 2
    if args.baud <= 0:
        p.print_usage(sys.stderr)
        print(f"serial-dump: --baud must be a positive integer, got {args.baud}", file=sys.stderr)
        return 2
    amplitude = None
    if args.model is not None:
        from offline.model import Model

        amplitude = Model.load(args.model).amplitude
    try:
        port = serial.serial_for_url(args.url, baudrate=args.baud, timeout=_poll(args.timeout))
    except (serial.SerialException, ValueError) as e:
        print(f"serial-dump: {PortError(args.url, _reason(e))}", file=sys.stderr)
        return 2
    # the port is open (pyserial flushed its input on opening): a writer waiting for this line loses nothing
    print(f"serial-dump: reading {args.url}", file=sys.stderr, flush=True)
    reader = PacketReader(port, poll=_poll(args.timeout))
    try:
        n = dump_packets(reader, out=sys.stdout, count=args.count, timeout=args.timeout, amplitude=amplitude)
    except KeyboardInterrupt:
        n = reader.packets
    except serial.SerialException as e:
        print(f"serial-dump: {args.url}: {e}", file=sys.stderr)
        return 1
    finally:
        port.close()
    print(f"serial-dump: {n} packets printed, {reader.bad} bad", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main_dump(sys.argv[1:]))
