"""The receiving end of the serial link: its packets read back, and ``python -m stream serial-dump``.

``PacketReader`` splits a byte stream (a port, a file, or bytes fed to it) on 0x00 and decodes the frames
(``stream.serial.packet``), counting the bad ones; ``dump`` / ``main_dump`` print one line per packet
(``format_packet``), with the values in a model's units when given one.
"""

from __future__ import annotations

import argparse
import errno
import select
import sys
import time
from typing import Any, TextIO

import numpy as np
import serial

from stream.serial.packet import DELIMITER, MAX_FRAME, Packet, PacketError, decode_packet, dequantise
from stream.serial.port import DEFAULT_BAUD, PortError, failure_reason, fileno_of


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
        fd = fileno_of(src)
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
        print(f"serial-dump: {PortError(args.url, failure_reason(e))}", file=sys.stderr)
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
