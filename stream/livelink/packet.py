"""The Live Link Face UDP packet and the ``.gesichter`` capture of such packets, as pure functions.

The packet (version 6, what Unreal's Apple ARKit Live Link source receives from the Live Link Face app on port
11111), every field big-endian (network order), as the 180 packets of the real capture
``../shared/data/arkit/dao.gesichter`` and think-biq/LLV's decoder have it:

| field | type |
|---|---|
| version | uint8, 6 |
| device id | int32 byte length, then UTF-8 bytes (no terminator) |
| subject name | int32 byte length, then UTF-8 bytes |
| frame time | int32 frame, float32 subframe, int32 rate numerator, int32 rate denominator |
| count | uint8, 61 |
| values | 61 float32: 52 weights in ``EARFaceBlendShape`` order (Apple's documented order,
  `offline.blendshapes.ARKIT_NAMES`), then head yaw, pitch, roll, left eye yaw, pitch, roll, right eye yaw, pitch,
  roll (`offline.blendshapes.ROTATION_NAMES`) |

Values are labelled by position, as Unreal reads them; the sides are the packet's (see `offline.blendshapes` on
which side the app calls left). The capture file (LLV's recorder) is gzip of: uint8 version (6), uint32 packet
count, then per packet a uint32 size and the packet, big-endian too.

Decoding never trusts a length field: every length is checked against the bytes that are there before anything is
read or allocated, and every malformed packet is a `PacketError` (a `ValueError`) saying why, with the reason a live
input counts it under (`DROP_REASONS`).

Encoding never raises for a value (``stream.limits``): a weight or rotation past float32's largest, an infinity
included, is sent clamped to ``±FLOAT32_MAX`` (NaN stays NaN); a frame number outside int32 wraps modulo
``2**31`` (what a frame counter that runs long does), a rate outside int32 saturates; a subframe that is not finite
at float32 is 0; a device id or subject name longer than `MAX_STRING` bytes is cut at a character, a character
UTF-8 cannot write becomes ``?``.
"""

from __future__ import annotations

import gzip
import io
import os
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import BinaryIO

import numpy as np

from offline.blendshapes import ARKIT_NAMES, ROTATION_NAMES
from stream.limits import FLOAT32_MAX, clamp_float32, saturate_int32, utf8_within, wrap_int32

VERSION = 6
COUNT = len(ARKIT_NAMES) + len(ROTATION_NAMES)  # 61
MAX_STRING = 1024  # bytes a device id or subject name may take (the app's are a UUID and a short name)
MAX_PACKET = 65507  # the largest UDP payload: a bound for the capture's size fields
PORT = 11111  # where Unreal listens for the app by default
_TIME = struct.Struct(">ifii")
_VALUES = np.dtype(">f4")
_VALUES_SIZE = COUNT * _VALUES.itemsize
# Why a received packet is not used (the packet's own faults; a live input adds its own, see stream.livelink.link).
PACKET_REASONS = ("bad_version", "truncated", "bad_string", "bad_count", "trailing_bytes")


class PacketError(ValueError):
    """A malformed packet: the message says why, `reason` (one of `PACKET_REASONS`) is what it is counted under."""

    def __init__(self, message: str, reason: str):
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True, eq=False)
class LiveLinkFrame:
    """One Live Link Face packet, decoded.

    Attributes
    ----------
    subject : str
        The subject name (the app's setting; Unreal's Live Link subject).
    device_id : str
        The sending device's id.
    frame : int
        The frame number of the frame time, at ``rate`` frames per second.
    subframe : float
        Its fraction of a frame (float32).
    rate : tuple[int, int]
        The frame time's rate as numerator and denominator (60, 1 for 60 fps).
    weights : (52,) float64
        The weights in Apple's order (`ARKIT_NAMES`), exactly the packet's float32 values.
    rotations : (9,) float64
        Head yaw, pitch, roll, then left and right eye yaw, pitch, roll (`ROTATION_NAMES`), as the packet labels them.
    version : int
        The packet version (6).
    """

    subject: str
    device_id: str
    frame: int
    subframe: float
    rate: tuple[int, int]
    weights: np.ndarray
    rotations: np.ndarray
    version: int = VERSION

    @property
    def time_s(self) -> float:
        """The frame time in seconds, ``(frame + subframe) * denominator / numerator``; NaN without a rate (a
        numerator or denominator that is not positive: a denominator of 0 would put every frame at 0 s)."""
        numerator, denominator = self.rate
        if numerator > 0 and denominator > 0:
            return (self.frame + self.subframe) * denominator / numerator
        return float("nan")


def _take(data: memoryview, pos: int, size: int, what: str) -> memoryview:
    """`size` bytes of `data` at `pos`, or a ValueError naming `what` when the packet is shorter."""
    if size > len(data) - pos:
        raise PacketError(
            f"truncated: {what} needs {size} bytes at offset {pos}, the packet has {len(data)}", "truncated"
        )
    return data[pos : pos + size]


def _string(data: memoryview, pos: int, what: str) -> tuple[str, int]:
    (size,) = struct.unpack(">i", _take(data, pos, 4, f"the {what}'s length"))
    if size < 0 or size > MAX_STRING:
        raise PacketError(f"the {what}'s length is {size}, expected 0 to {MAX_STRING}", "bad_string")
    raw = _take(data, pos + 4, size, f"the {what} ({size} bytes)")
    try:
        return bytes(raw).decode("utf-8"), pos + 4 + size
    except UnicodeDecodeError:
        raise PacketError(f"the {what} is not UTF-8", "bad_string") from None


def decode_packet(data: bytes | bytearray | memoryview) -> LiveLinkFrame:
    """Decode one Live Link Face UDP packet.

    Raises
    ------
    PacketError
        A packet that is not version 6, is truncated, has a string length outside 0..`MAX_STRING` or the packet,
        a string that is not UTF-8, a count other than 61, or bytes after the values. The message says which.
    """
    view = memoryview(data).cast("B")
    version = _take(view, 0, 1, "the version")[0]
    if version != VERSION:
        raise PacketError(f"version {version}, expected {VERSION}", "bad_version")
    device_id, pos = _string(view, 1, "device id")
    subject, pos = _string(view, pos, "subject name")
    frame, subframe, numerator, denominator = _TIME.unpack(_take(view, pos, _TIME.size, "the frame time"))
    pos += _TIME.size
    count = _take(view, pos, 1, "the value count")[0]
    if count != COUNT:
        raise PacketError(f"{count} values, expected {COUNT}", "bad_count")
    values = np.frombuffer(_take(view, pos + 1, _VALUES_SIZE, f"{COUNT} float32 values"), dtype=_VALUES)
    end = pos + 1 + _VALUES_SIZE
    if end != len(view):
        raise PacketError(
            f"{len(view) - end} bytes after the values (a packet of {end} bytes expected)", "trailing_bytes"
        )
    with np.errstate(invalid="ignore"):  # a signalling NaN is a NaN, quietly
        values = values.astype(np.float64)
    return LiveLinkFrame(
        subject,
        device_id,
        frame,
        subframe,
        (numerator, denominator),
        values[: len(ARKIT_NAMES)],
        values[len(ARKIT_NAMES) :],
        version,
    )


def _encoded_string(text: str) -> bytes:
    raw = utf8_within(text, MAX_STRING)
    return struct.pack(">i", len(raw)) + raw


def subframe_of(subframe: float) -> float:
    """The subframe a packet carries: itself when float32 holds it as a finite number, else 0."""
    subframe = float(subframe)
    return subframe if abs(subframe) <= FLOAT32_MAX else 0.0


def encode_packet(frame: LiveLinkFrame) -> bytes:
    """The packet of `frame` (pure: the inverse of `decode_packet`, byte for byte on the app's packets; what the
    fields cannot carry is fitted to them as the module says).

    Raises
    ------
    ValueError
        Weights not (52,) or rotations not (9,), a version outside uint8.
    """
    weights = np.asarray(frame.weights, dtype=np.float64)
    rotations = np.asarray(frame.rotations, dtype=np.float64)
    if weights.shape != (len(ARKIT_NAMES),) or rotations.shape != (len(ROTATION_NAMES),):
        raise ValueError(
            f"weights must have shape ({len(ARKIT_NAMES)},) and rotations ({len(ROTATION_NAMES)},), "
            f"got {weights.shape} and {rotations.shape}"
        )
    if not 0 <= frame.version <= 255:
        raise ValueError(f"version must fit a uint8, got {frame.version}")
    numerator, denominator = (saturate_int32(r) for r in frame.rate)
    time = _TIME.pack(wrap_int32(frame.frame), subframe_of(frame.subframe), numerator, denominator)
    values = clamp_float32(np.concatenate([weights, rotations])).astype(_VALUES).tobytes()
    return b"".join(
        [
            bytes([frame.version]),
            _encoded_string(frame.device_id),
            _encoded_string(frame.subject),
            time,
            bytes([COUNT]),
            values,
        ]
    )


def read_capture(file: str | os.PathLike[str] | BinaryIO) -> list[bytes]:
    """The packets of a ``.gesichter`` capture (gzip: uint8 version 6, uint32 count, per packet uint32 size and the
    packet), from a path or a binary file handle of the gzip'd bytes.

    Raises
    ------
    ValueError
        Not gzip, another version, a size beyond `MAX_PACKET`, fewer packets than the count says, bytes after them.
    """
    try:
        with gzip.open(file, "rb") as fh:
            head = fh.read(5)
            if len(head) < 5:
                raise ValueError(f"the capture has {len(head)} bytes, its header takes 5")
            version, count = struct.unpack(">BI", head)
            if version != VERSION:
                raise ValueError(f"capture version {version}, expected {VERSION}")
            packets = []
            for k in range(count):  # no list is sized from the count: a short file ends the loop
                raw = fh.read(4)
                if len(raw) < 4:
                    raise ValueError(f"the capture ends before packet {k} of {count}")
                (size,) = struct.unpack(">I", raw)
                if size > MAX_PACKET:
                    raise ValueError(f"packet {k} claims {size} bytes, at most {MAX_PACKET} are allowed")
                packet = fh.read(size)
                if len(packet) < size:
                    raise ValueError(f"the capture ends inside packet {k} of {count} ({len(packet)} of {size} bytes)")
                packets.append(packet)
            if fh.read(1):
                raise ValueError(f"bytes after the {count} packets the capture's header announces")
    except (OSError, EOFError, zlib.error) as exc:  # gzip.BadGzipFile is an OSError
        raise ValueError(f"not a readable gzip capture ({exc})") from exc
    return packets


def encode_capture(packets: Sequence[bytes]) -> bytes:
    """The ``.gesichter`` bytes of `packets` (pure: gzip without a time stamp), which `read_capture` reads back."""
    body = io.BytesIO()
    body.write(struct.pack(">BI", VERSION, len(packets)))
    for packet in packets:
        if len(packet) > MAX_PACKET:
            raise ValueError(f"a packet of {len(packet)} bytes, at most {MAX_PACKET} are allowed")
        body.write(struct.pack(">I", len(packet)))
        body.write(packet)
    return gzip.compress(body.getvalue(), mtime=0)
