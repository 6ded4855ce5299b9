"""OSC that game engines read (issue 10): ``--osc-layout floats`` and the ``/anticipation/info`` message.

Unity's OscJack and Godot's OSC add-ons read int32, float32 and string arguments but no float64 (the blob layout's
time), OscJack reads each datagram into a buffer of 4096 bytes, and Godot's godOSC finds a bundle's messages by
guessing. So this layout sends plain messages (never a bundle), each at most `ENGINE_DATAGRAM` bytes:

| address | arguments |
|---|---|
| ``/anticipation/floats`` | ``int32 index, float32 time_s, int32 part, int32 parts, int32 first, float32 v ...`` |
| ``/anticipation/info`` | ``string kind, string units, float32 fps, int32 lookahead, int32 count, int32 part,``
  ``int32 parts, int32 first, string name ...`` |

A frame is ``count`` float32 channels: a weight model's channels (the weights), or a point model's coordinates,
``x y z`` of each point in turn (channel ``3 n + a`` is point ``n``'s axis ``a``). A frame whose channels do not fit
one message goes in ``parts`` messages, part ``p`` holding the channels from ``first`` on; a frame of 52 weights is
one message of 312 bytes, 808 channels fit a part. ``/anticipation/info`` names the channels (``eyeBlinkLeft``,
or ``<point>_X``, ``_Y``, ``_Z``), split the same way, each part repeating the header; it is sent at start and once
a second, so a receiver started late still learns the layout. A missing sample is NaN.

What the fields carry (``stream.limits``): a channel past float32's largest, an infinity included, is sent as NaN,
a missing sample (an engine's receiver holds the channel's last value; clamped, ``100 * value`` would overflow
there); a time that float32 cannot hold as a finite number is NaN; an index outside int32 wraps modulo ``2**31``.
So no value makes an encoder raise.

Encoding is pure: `encode_floats` and `encode_info` return the datagrams' bytes.
"""

from __future__ import annotations

import functools
import struct

import numpy as np
from pythonosc.osc_message_builder import OscMessageBuilder

from stream.limits import float32_time, missing_past_float32, wrap_int32
from stream.osc.wire import pack_string

FLOATS = "/anticipation/floats"
INFO = "/anticipation/info"
ENGINE_DATAGRAM = 4096  # bytes: OscJack's receive buffer
AXES = ("X", "Y", "Z")
_HEADER = struct.Struct(">ifiii")  # index, time_s, part, parts, first
_INFO_TAGS = ",ssfiiiii"  # kind, units, fps, lookahead, count, part, parts, first


def _padded(size: int) -> int:
    return size + (-size % 4)


def floats_per_part(max_datagram: int = ENGINE_DATAGRAM) -> int:
    """How many float32 channels one ``/anticipation/floats`` message of at most `max_datagram` bytes holds."""
    # address 24 bytes, type tags ",ifiii" + n "f" + NUL padded (at most 10 + n), 5 header arguments 20, n values 4n
    per = (max_datagram - 24 - 10 - 20) // 5
    if per < 1:
        raise ValueError(f"a datagram of {max_datagram} bytes cannot hold a channel; at least 59 are needed")
    return per


@functools.lru_cache(maxsize=64)
def _floats_head(count: int) -> bytes:
    """The address and type tags of a part of `count` channels."""
    return pack_string(FLOATS) + pack_string(",ifiii" + "f" * count)


def encode_floats(index: int, time_s: float, values: np.ndarray, max_datagram: int = ENGINE_DATAGRAM) -> list[bytes]:
    """One frame as ``/anticipation/floats`` messages (plain OSC messages, no bundle).

    Parameters
    ----------
    index : int
        The frame index (int32: wrapped modulo ``2**31`` outside it).
    time_s : float
        The frame's time (float32: NaN when float32 cannot hold it as a finite number).
    values : (K,) float
        The channels, sent as big-endian float32 (NaN past float32's largest, infinities included; NaN stays NaN).
    max_datagram : int
        Bytes per message, at most.

    Returns
    -------
    list[bytes]
        The parts in order (one for a frame that fits).
    """
    wire = missing_past_float32(values).astype(">f4")
    per = floats_per_part(max_datagram)
    count = wire.shape[0]
    parts = max(1, -(-count // per))
    index, time_s = wrap_int32(index), float32_time(time_s)
    out = []
    for p in range(parts):
        first = p * per
        n = min(per, count - first)
        out.append(_floats_head(n) + _HEADER.pack(index, time_s, p, parts, first) + wire[first : first + n].tobytes())
    return out


def channel_names(kind: str, names: list[str] | None, points: int) -> list[str]:
    """The channels' names: a weight model's names, or ``<point>_X, _Y, _Z`` per point (``p<n>`` unnamed)."""
    if kind == "weights":
        return list(names) if names is not None else [f"c{n}" for n in range(points)]
    names = list(names) if names is not None else [f"p{n}" for n in range(points)]
    return [f"{name}_{axis}" for name in names for axis in AXES]


def channel_values(kind: str, positions: np.ndarray) -> np.ndarray:
    """A processor frame ``(N, 3)`` as the layout's channels: ``[:, 0]`` for weights, ``x y z`` of each point else."""
    return positions[:, 0] if kind == "weights" else positions.reshape(-1)


def _info_size(kind: str, units: str, names: list[str]) -> int:
    tags = _padded(len(_INFO_TAGS) + len(names) + 1)
    strings = sum(_padded(len(s.encode("utf-8")) + 1) for s in (kind, units, *names))
    return len(pack_string(INFO)) + tags + strings + 4 * 6


def _info_message(kind, units, fps, lookahead, count, part, parts, first, names) -> bytes:
    b = OscMessageBuilder(INFO)
    for value, tag in (
        (kind, "s"),
        (units, "s"),
        (float(fps), "f"),
        (lookahead, "i"),
        (count, "i"),
        (part, "i"),
        (parts, "i"),
        (first, "i"),
    ):
        b.add_arg(value, tag)
    for name in names:
        b.add_arg(name, "s")
    return b.build().dgram


def encode_info(
    kind: str, units: str, fps: float, lookahead: int, names: list[str], max_datagram: int = ENGINE_DATAGRAM
) -> list[bytes]:
    """The ``/anticipation/info`` messages: the layout's header and its channel names, in parts of at most
    `max_datagram` bytes, each repeating the header.

    Raises
    ------
    ValueError
        A channel name that does not fit a message on its own.
    """
    groups: list[list[str]] = [[]]
    for name in names:
        if _info_size(kind, units, [name]) > max_datagram:
            raise ValueError(f"the channel name {name[:40]!r}... does not fit a message of {max_datagram} bytes")
        if _info_size(kind, units, [*groups[-1], name]) > max_datagram:
            groups.append([])
        groups[-1].append(name)
    out, first = [], 0
    for part, group in enumerate(groups):
        out.append(_info_message(kind, units, fps, lookahead, len(names), part, len(groups), first, group))
        first += len(group)
    return out
