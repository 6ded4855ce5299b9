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

``encode_packet`` and ``decode_packet`` are pure; ``SerialSink`` only sends, and never blocks the processor;
``PacketReader`` splits a byte stream into packets; ``dump`` / ``main_dump`` are ``python -m stream serial-dump``.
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
    amplitude : (C,) float
        ``A_c`` (``model.amplitude``), non-negative.
    write_timeout : float
        pyserial's write timeout; 0 is non-blocking. pyserial's ``loop://`` refuses any write whose transmit time at
        its baud rate (10 bits a byte, 9600 baud by default) exceeds the timeout, so on ``loop://`` use a positive
        one that covers a packet (e.g. 0.01 s at 115200 baud).
    reopen_interval : float
        Seconds between reopen attempts once the port is gone.
    clock : callable
        Monotonic seconds; injectable for tests.

    Attributes
    ----------
    counters : dict[str, int]
        ``sent``, ``dropped_full`` (port busy, write timed out or went out in part), ``dropped_gone`` (port
        closed, unplugged, hung up), ``reopen_attempts``, ``reopened``.
    """

    def __init__(
        self,
        url_or_port: Any,
        amplitude: np.ndarray,
        write_timeout: float = 0.0,
        reopen_interval: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ):
        a = np.asarray(amplitude, dtype=np.float64)
        if a.ndim != 1 or not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"amplitude must be (C,) finite and non-negative, got shape {a.shape}: {a}")
        if write_timeout < 0:
            raise ValueError(f"write_timeout must be >= 0 seconds, got {write_timeout}")
        self.amplitude = a
        self.write_timeout = write_timeout
        self.reopen_interval = reopen_interval
        self.clock = clock
        self.counters = {"sent": 0, "dropped_full": 0, "dropped_gone": 0, "reopen_attempts": 0, "reopened": 0}
        self.url: str | None = url_or_port if isinstance(url_or_port, str) else None
        self.port: Any = None if self.url is not None else url_or_port
        self._fd: int | None = None
        self._gone_since: float | None = None  # None while the port is up
        self._torn = False  # the last write went out in part: resynchronise with a 0x00
        self._open()

    def send(self, index: int, values: np.ndarray) -> bool:
        """Quantise and send frame ``index`` (``values`` : (C,) float ``G_c``); True if it went out whole.

        Updates ``counters``; when the port is gone, tries to reopen it if ``reopen_interval`` has passed.
        """
        return self.send_bytes(encode_packet(index, quantise(values, self.amplitude)))

    def send_bytes(self, data: bytes) -> bool:
        """Write one encoded packet with one write, or drop it and count why; waits at most ``write_timeout``."""
        if self._gone_since is not None and not self._try_reopen(self._gone_since):
            self.counters["dropped_gone"] += 1
            return False
        if self._torn:
            data = DELIMITER + data
        if self._fd is not None and not select.select([], [self._fd], [], 0)[1]:
            # pyserial spins on EAGAIN with write_timeout=0 (pyserial issue #280): only write when there is room
            self.counters["dropped_full"] += 1
            return False
        try:
            n = self.port.write(data)
        except (serial.SerialTimeoutException, queue.Full):
            n = -1  # loop:// raises queue.Full when its queue fills; some bytes may have gone out
        except (serial.SerialException, OSError, ValueError):  # hung up, unplugged, closed (ValueError: closed file)
            self._lost()
            self.counters["dropped_gone"] += 1
            return False
        n = 0 if n is None else n  # a non-blocking file with no room
        self._torn = n != len(data) and (n != 0 or self._torn)
        if n != len(data):
            self.counters["dropped_full"] += 1
            return False
        self.counters["sent"] += 1
        return True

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

    def _open(self) -> None:
        if self.url is not None:
            self.port = serial.serial_for_url(self.url, write_timeout=self.write_timeout, do_not_open=False)
        elif not _is_open(self.port):
            if not hasattr(self.port, "open"):
                raise serial.SerialException(f"{self.port!r} is closed and has no open()")
            self.port.open()
        self._fd = _fileno(self.port)
        if self._fd is not None and os.get_blocking(self._fd):
            raise ValueError(f"the port's file descriptor {self._fd} must be non-blocking (os.set_blocking)")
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
        except (serial.SerialException, OSError, ValueError):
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
    out: TextIO = sys.stdout,
    count: int | None = None,
    timeout: float | None = None,
    amplitude: np.ndarray | None = None,
) -> int:
    """Print one line per decoded packet (``format_packet``) read from ``url``; return how many were printed.

    ``url`` is anything ``serial.serial_for_url`` opens, or an open serial object or binary file (left open).
    Stops after ``count`` packets, after ``timeout`` seconds without data, or at the end of a file. Bad frames are
    counted by the reader, not printed (``dump_packets`` gives access to the reader).
    """
    poll = _poll(timeout)
    port = serial.serial_for_url(url, timeout=poll) if isinstance(url, str) else url
    try:
        return dump_packets(PacketReader(port, poll=poll), out, count, timeout, amplitude)
    finally:
        if isinstance(url, str):
            port.close()


def dump_packets(
    reader: PacketReader,
    out: TextIO = sys.stdout,
    count: int | None = None,
    timeout: float | None = None,
    amplitude: np.ndarray | None = None,
) -> int:
    """``dump``'s loop on a reader with a source; return how many packets were printed."""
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
    """``python -m stream serial-dump URL [--count N] [--timeout S] [--model MODEL]``; returns the exit code."""
    p = argparse.ArgumentParser(
        prog="python -m stream serial-dump", description="Print the packets the serial sink sends, one line per frame."
    )
    p.add_argument("url", metavar="URL", help="a device path, a pseudo-terminal, or any pyserial URL")
    p.add_argument("--count", type=int, default=None, metavar="N", help="stop after N packets")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="stop after S seconds without data")
    p.add_argument("--model", default=None, metavar="MODEL", help="a model, to print the values in its units too")
    args = p.parse_args(argv)
    amplitude = None
    if args.model is not None:
        from offline.model import Model

        amplitude = Model.load(args.model).amplitude
    try:
        port = serial.serial_for_url(args.url, timeout=_poll(args.timeout))
    except serial.SerialException as e:
        print(f"serial-dump: cannot open {args.url}: {e}", file=sys.stderr)
        return 2
    # the port is open (pyserial flushed its input on opening): a writer waiting for this line loses nothing
    print(f"serial-dump: reading {args.url}", file=sys.stderr, flush=True)
    reader = PacketReader(port, poll=_poll(args.timeout))
    try:
        n = dump_packets(reader, count=args.count, timeout=args.timeout, amplitude=amplitude)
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
