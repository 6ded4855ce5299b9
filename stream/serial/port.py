"""The serial line under the sink and the reader (SPEC "Wire formats"): what it carries, its ports and faults.

The line is 8N1 (10 bits a byte) at 115200 baud unless told: ``line_load(baud, C, fps)`` is the share of it a
frame rate needs (``frame_bytes(C)`` bytes a frame at most) and ``line_warning`` says so in one line when that is
above 1, since the frames the line cannot take are dropped.

A port that cannot be opened is a ``PortError`` (one line: the URL and ``failure_reason``), and ``write_failure``
names the drop reason (``DROP_REASONS``) of a write that failed. Stateless: the sink (``stream.serial.sink``)
keeps the counts.
"""

from __future__ import annotations

import errno
import os
import queue
from typing import Any

import serial

from stream.serial.packet import frame_bytes

DEFAULT_BAUD = 115200
BITS_PER_BYTE = 10  # an 8N1 line: a start bit, 8 data bits, a stop bit
DROP_REASONS = ("line_full", "port_gone", "write_error")  # why a frame is dropped (write_failure)
_FULL_ERRNOS = frozenset({errno.EAGAIN, errno.EWOULDBLOCK})
_GONE_ERRNOS = frozenset({errno.EIO, errno.ENXIO, errno.ENODEV, errno.ENOENT, errno.EBADF, errno.EPIPE})


def line_load(baud: int, components: int, fps: float) -> float:
    """The share of an 8N1 line that ``fps`` frames a second of ``C`` values need: above 1, frames are dropped.

    ``load = 10 bits * frame_bytes(C) * fps / baud`` (a start bit, 8 data bits and a stop bit per byte).
    """
    check_baud(baud)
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


def check_baud(baud: int) -> None:
    """Raise a ValueError unless ``baud`` is a positive integer."""
    if isinstance(baud, bool) or int(baud) != baud or baud <= 0:
        raise ValueError(f"baud must be a positive integer, got {baud}")


class PortError(ValueError):
    """A serial port that cannot be opened; the message is one line, ``<url>: cannot open the serial port: why``."""

    def __init__(self, url: str, reason: str):
        self.url = url
        self.reason = reason
        super().__init__(f"{url}: cannot open the serial port: {reason}")


def failure_reason(e: BaseException) -> str:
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


def fileno_of(port: Any) -> int | None:
    """The port's file descriptor, or None when it has none."""
    try:
        return int(port.fileno())
    except (AttributeError, OSError, ValueError, serial.SerialException):  # loop://, BytesIO, closed ports
        return None
