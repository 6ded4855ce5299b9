"""The serial link's packets (SPEC "Wire formats"): one per emitted frame, COBS-framed, with a CRC.

The per-component values ``G_c`` of a frame are quantised to int16 by the model's ``A_c``::

    q_c = clip(round(32767 * G_c / A_c), -32767, 32767)

rounding half to even (``numpy.rint``). Values beyond ``±A_c`` saturate at ``±32767`` (infinities and values past
float32 too); ``A_c = 0`` and a NaN ``G_c`` give 0; ``-32768`` is never sent. ``dequantise`` inverts it:
``G_c ≈ q_c * A_c / 32767``. A frame index past uint32 wraps modulo ``2**32``.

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

``quantise``, ``encode_packet`` and ``decode_packet`` are pure, and ``frame_bytes(C)`` is the longest frame on
the wire; the sink that sends the packets is ``stream.serial.sink``, the reader ``stream.serial.dump``.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass

import numpy as np
from cobs import cobs

from stream.limits import wrap_uint32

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
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # 1e308 / A_c is infinite: saturated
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
        Frame index, sent modulo 2**32 (uint32).
    q : (C,) int16
        Quantised values (``quantise``), C ≤ 65535.
    """
    if q.dtype != np.int16 or q.ndim != 1 or q.size > MAX_COUNT:
        raise ValueError(f"q must be (C,) int16 with C <= {MAX_COUNT}, got {q.shape} {q.dtype}")
    body = HEADER.pack(MAGIC, VERSION, wrap_uint32(index), q.size) + q.astype("<i2", copy=False).tobytes()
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


def frame_bytes(components: int) -> int:
    """The longest frame on the wire for ``C`` values: COBS(9 + 2 C + 2 bytes) + the 0x00 delimiter.

    COBS adds one code byte, and one more per further 254 bytes of data without a zero; below 254 bytes (C ≤ 121)
    every packet of ``C`` values has exactly this length.
    """
    if int(components) != components or not 0 <= components <= MAX_COUNT:
        raise ValueError(f"components must be an integer in 0 … {MAX_COUNT}, got {components}")
    n = HEADER.size + 2 * int(components) + CRC.size
    return n + 1 + (n - 1) // 254 + len(DELIMITER)
