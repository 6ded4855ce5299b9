"""OSC in and out over UDP (python-osc), with a frame format that survives large faces.

Wire format (every datagram is one OSC bundle, timetag "immediately"):

| address | arguments |
|---|---|
| ``/face/frame`` (in), ``/anticipation/frame`` (out) | ``int32 index, float64 time_s, int32 chunk, int32 chunks,``
  ``int32 first_point, blob`` |
| ``/anticipation/components`` | ``int32 index, float32 G_c ...`` (one value per component) |
| ``/anticipation/plan`` | ``int32 trigger_start_frame, int32 window_end_frame, float32 source_frame,``
  ``int32 winner, float32 alpha`` (the window's first frame and one past its last) |
| ``/anticipation/stats`` | ``int32 received, int32 emitted, then (string reason, int32 count) pairs`` |
| ``/face/end`` (in) | none: the take is over, flush and stop |

The floats layout for game engines (``--osc-layout floats``) and ``/anticipation/info`` are ``stream.osc.floats``'s.

The blob holds float32 little-endian positions ``x y z`` of points ``first_point ...``. A frame larger than one
datagram (``max_datagram`` bytes, default 8192) is split into ``chunks`` bundles; a small frame is chunk 0 of 1.
The first datagram of an output frame also carries its components and, when one was made, the plan.

What the fields carry (``stream.limits``): a float32 value past float32's largest, an infinity included, is sent
clamped to ``±FLOAT32_MAX`` (NaN stays NaN, a missing sample); the time is float64 and goes as it is; an index or
frame number outside int32 wraps modulo ``2**31``; a count past int32 is sent as ``2**31 - 1``. So no value makes
an encoder raise.

Encoding is pure (``encode_*`` return bytes); sockets only send them.
"""

from __future__ import annotations

import functools
import math
import struct
from dataclasses import dataclass

import numpy as np
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder

from stream.limits import clamp_float, clamp_float32, saturate_int32, wrap_int32
from stream.sequence import AGREE, MAX_LOST, QUIET_S, SILENCE_S, WINDOW, Released, Window

FRAME_IN = "/face/frame"
FRAME_OUT = "/anticipation/frame"
END = "/face/end"
COMPONENTS = "/anticipation/components"
PLAN = "/anticipation/plan"
STATS = "/anticipation/stats"
MAX_DATAGRAM = 8192
# Bundle header, element size, address, type tags and the five scalars: well under this.
_OVERHEAD = 96
# Why a datagram is dropped before its messages are read: every OSC input's first reasons (also VMC's).
PARSE_REASONS = (
    "unparsable",
    "too_deep",
    "too_many_messages",
    "empty_bundle",
    "bad_address",
    "unknown_address",
    "bad_arguments",
)
DROP_REASONS = (
    *PARSE_REASONS,
    "bad_blob",
    "wrong_point_count",
    "bad_index",
    "old_frame",
    "far_index",
    "repeated_chunk",
    "bad_value",
    "incomplete_frame",
    "lost_frame",
    "other_sender",
    "early_end",
)


def points_per_chunk(max_datagram: int = MAX_DATAGRAM) -> int:
    """How many points (12 bytes each) fit one datagram with its headers."""
    if max_datagram < _OVERHEAD + 12:
        raise ValueError(f"max_datagram must be at least {_OVERHEAD + 12} bytes, got {max_datagram}")
    return (max_datagram - _OVERHEAD) // 12


def frame_message(
    address: str, index: int, time_s: float, chunk: int, chunks: int, first: int, positions: np.ndarray
) -> OscMessage:
    """One chunk's message; ``positions`` (n, 3) are sent as float32 little-endian (clamped to ``±FLOAT32_MAX``),
    the index wrapped into int32."""
    b = OscMessageBuilder(address)
    b.add_arg(wrap_int32(index), OscMessageBuilder.ARG_TYPE_INT)
    b.add_arg(float(time_s), OscMessageBuilder.ARG_TYPE_DOUBLE)
    b.add_arg(int(chunk), OscMessageBuilder.ARG_TYPE_INT)
    b.add_arg(int(chunks), OscMessageBuilder.ARG_TYPE_INT)
    b.add_arg(int(first), OscMessageBuilder.ARG_TYPE_INT)
    b.add_arg(clamp_float32(positions).astype("<f4").tobytes(), OscMessageBuilder.ARG_TYPE_BLOB)
    return b.build()


def components_message(index: int, values: np.ndarray) -> OscMessage:
    """``/anticipation/components``: the index wrapped into int32, each value a float32 clamped to ``±FLOAT32_MAX``."""
    b = OscMessageBuilder(COMPONENTS)
    b.add_arg(wrap_int32(index), OscMessageBuilder.ARG_TYPE_INT)
    for v in clamp_float32(values).tolist():
        b.add_arg(v, OscMessageBuilder.ARG_TYPE_FLOAT)
    return b.build()


def plan_message(trigger_start: int, window_end: int, source_frame: float, winner: int, alpha: float) -> OscMessage:
    """``/anticipation/plan``: frame numbers wrapped into int32, the floats clamped to ``±FLOAT32_MAX``."""
    b = OscMessageBuilder(PLAN)
    b.add_arg(wrap_int32(trigger_start), OscMessageBuilder.ARG_TYPE_INT)
    b.add_arg(wrap_int32(window_end), OscMessageBuilder.ARG_TYPE_INT)
    b.add_arg(clamp_float(source_frame), OscMessageBuilder.ARG_TYPE_FLOAT)
    b.add_arg(wrap_int32(winner), OscMessageBuilder.ARG_TYPE_INT)
    b.add_arg(clamp_float(alpha), OscMessageBuilder.ARG_TYPE_FLOAT)
    return b.build()


def _bundle(*messages: OscMessage) -> bytes:
    bb = OscBundleBuilder(IMMEDIATELY)
    for m in messages:
        bb.add_content(m)
    return bb.build().dgram


def encode_frame(
    address: str,
    index: int,
    time_s: float,
    positions: np.ndarray,
    max_datagram: int = MAX_DATAGRAM,
    extra: tuple[OscMessage, ...] = (),
) -> list[bytes]:
    """A frame as its datagrams: one bundle per chunk, ``extra`` messages in the first.

    Parameters
    ----------
    positions : (N, 3) float
    """
    per = points_per_chunk(max_datagram)
    # The first datagram also carries the extra messages (each with its 4-byte size in the bundle).
    room = max_datagram - _OVERHEAD - sum(m.size + 4 for m in extra)
    head = max(1, room // 12)
    n = positions.shape[0]
    starts = [0] + list(range(head, n, per)) if n > head else [0]
    bounds = starts[1:] + [n]
    out = []
    for c, (first, end) in enumerate(zip(starts, bounds, strict=True)):
        msg = frame_message(address, index, time_s, c, len(starts), first, positions[first:end])
        out.append(_bundle(msg, *(extra if c == 0 else ())))
    return out


def encode_end() -> bytes:
    return _bundle(OscMessageBuilder(END).build())


def pack_string(text: str) -> bytes:
    """An OSC string: UTF-8, NUL-terminated, padded to a multiple of 4 bytes."""
    data = text.encode()
    return data + b"\0" * (4 - len(data) % 4)


_STATS_ADDRESS = pack_string(STATS)
_BUNDLE_HEAD = b"#bundle\0" + struct.pack(">Q", 1)  # OSC's time tag "immediately"


@functools.lru_cache(maxsize=16)
def _stats_layout(reasons: tuple[str, ...]) -> tuple[bytes, tuple[bytes, ...]]:
    """The type tags and each reason's OSC string of a stats message listing `reasons`."""
    return pack_string(",ii" + "si" * len(reasons)), tuple(pack_string(r) for r in reasons)


def stats_datagram(
    received: int, emitted: int, dropped: dict[str, int], reasons: tuple[str, ...] = DROP_REASONS
) -> bytes:
    """`stats_message`'s bytes, packed here: python-osc's builder took 0.1 ms, once a second on the receive loop's
    thread, on whatever datagram was being handled (the same bytes, tested against it)."""
    tags, names = _stats_layout(reasons)
    parts = [_STATS_ADDRESS, tags, struct.pack(">ii", saturate_int32(received), saturate_int32(emitted))]
    for reason, name in zip(reasons, names, strict=True):
        parts += (name, struct.pack(">i", saturate_int32(dropped.get(reason, 0))))
    return b"".join(parts)


def stats_message(
    received: int, emitted: int, dropped: dict[str, int], reasons: tuple[str, ...] = DROP_REASONS
) -> OscMessage:
    """``/anticipation/stats``: frames received and emitted, then each of `reasons` with its count in `dropped`
    (the input's reasons: ``DROP_REASONS`` for ``/face/frame``, ``stream.vmc.messages.DROP_REASONS``, ...); a count
    past int32 is sent as ``2**31 - 1``."""
    b = OscMessageBuilder(STATS)
    b.add_arg(saturate_int32(received), OscMessageBuilder.ARG_TYPE_INT)
    b.add_arg(saturate_int32(emitted), OscMessageBuilder.ARG_TYPE_INT)
    for reason in reasons:
        b.add_arg(reason, OscMessageBuilder.ARG_TYPE_STRING)
        b.add_arg(saturate_int32(dropped.get(reason, 0)), OscMessageBuilder.ARG_TYPE_INT)
    return b.build()


def encode_stats(
    received: int, emitted: int, dropped: dict[str, int], reasons: tuple[str, ...] = DROP_REASONS
) -> bytes:
    """`stats_message` in a bundle (`stats_datagram`'s bytes)."""
    message = stats_datagram(received, emitted, dropped, reasons)
    return _BUNDLE_HEAD + struct.pack(">i", len(message)) + message


@dataclass
class Frame:
    """A frame put together from its chunks; missing points are NaN."""

    index: int
    time_s: float
    positions: np.ndarray
    complete: bool
    take: int = 0  # the sender's take: a new one each time it starts again


class _Chunks:
    """A frame of the window (a ``stream.sequence.Slot``), put together from its chunks: the points that came,
    the rest NaN."""

    __slots__ = ("assembler", "time_s", "chunks", "have", "filled", "buf", "got")

    def __init__(self, assembler: FrameAssembler, time_s: float, chunks: int):
        points = assembler.points
        self.assembler = assembler
        self.time_s, self.chunks = time_s, chunks
        self.have: set[int] = set()
        self.filled = 0
        self.buf = np.full((points, 3), np.nan)
        self.got = np.zeros(points, dtype=bool)

    @property
    def complete(self) -> bool:
        return len(self.have) == self.chunks

    def add(self, item: tuple) -> str | None:
        _, chunk, chunks, first, blob = item
        if chunk in self.have:
            return "repeated_chunk"
        count = len(blob) // 12
        # A chunk must agree with its frame: the same chunk count, points not yet had.
        if chunks != self.chunks or self.got[first : first + count].any():
            return "wrong_point_count"
        self.have.add(chunk)
        self.got[first : first + count] = True
        limit = self.assembler.limit
        with np.errstate(invalid="ignore"):  # a signalling NaN is a NaN, quietly
            values: np.ndarray = np.frombuffer(blob, dtype="<f4").reshape(count, 3).astype(np.float64)
        if not (np.abs(values) <= limit).all():  # NaN stays a missing sample; Inf and 1e38 become one
            bad = (np.abs(values) > limit).any(axis=1)
            if bad.any():
                self.assembler.drop("bad_value")
            values = np.where(bad[:, None], np.nan, values)
        self.buf[first : first + count] = values
        self.filled += count
        if self.complete and self.filled != self.buf.shape[0]:
            self.assembler.drop(
                "wrong_point_count", f"expected {self.buf.shape[0]} points, got {self.filled} in its chunks"
            )
        return None


class FrameAssembler:
    """Collects ``/face/frame`` chunks into frames and hands them on in index order, counting what it drops.

    The order is a ``stream.sequence.Window``'s: a frame goes on once all its chunks are in and every frame before
    it has gone on; a gap (a frame lost or overtaken, a chunk lost) holds the frames behind it until it fills or the
    window (`stream.sequence.WINDOW` frames) passes, and then goes on as it is (the points it lacks missing, a frame
    that never came all NaN: ``lost_frame``, at most ``max_lost`` in a row), so output index ``k`` stays input index
    ``k``. A frame at or before the last handed on is ``old_frame``; a jump ahead (``far_index`` until followed) or
    a restart is followed once ``resync`` frames agree on it while the sequence is quiet, or after ``silence_s``
    without frames (`new_takes` counts the restarts, which the caller turns into a new take): so one datagram cannot
    freeze, restart or shift the output.

    What else a hostile or broken sender cannot do: a frame has at most as many chunks as points, a chunk that
    disagrees with its frame is dropped, a coordinate beyond ``limit`` in magnitude is a missing sample
    (``bad_value``).
    """

    def __init__(
        self,
        points: int,
        max_lost: int = MAX_LOST,
        limit: float = 1e9,
        resync: int = AGREE,
        window: int = WINDOW,
        silence_s: float = SILENCE_S,
        quiet_s: float = QUIET_S,
    ):
        self.points = points
        self.max_lost = max_lost
        self.limit = limit
        self.dropped: dict[str, int] = {}
        self.details: dict[str, str] = {}  # what the first drop of a reason saw, for its log line and the summary
        self.window: Window[_Chunks, tuple] = Window(
            lambda index, item: _Chunks(self, item[0], item[2]),
            self.drop,
            "old_frame",
            "far_index",
            size=window,
            agree=resync,
            behind=max_lost,
            max_lost=max_lost,
            quiet_s=quiet_s,
            silence_s=silence_s,
        )

    @property
    def last(self) -> int | None:
        """The index of the last frame handed on, or None before the first."""
        nxt = self.window.next
        return None if nxt is None else nxt - 1

    @property
    def newest(self) -> int | None:
        """The highest index taken (held or handed on), or None before the first."""
        return self.window.newest

    @property
    def new_takes(self) -> int:
        """The restarts followed (each a new take)."""
        return self.window.take

    @property
    def heard(self) -> float | None:
        """When the last frame was taken (held or handed on)."""
        return self.window.heard

    def drop(self, reason: str, detail: str | None = None) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1
        if detail is not None:
            self.details.setdefault(reason, detail)

    def check(self, params: list) -> str | None:
        """Why a ``/face/frame`` message's arguments cannot be a chunk (types, blob, chunk header, index), or None."""
        if (
            len(params) != 6
            or not all(
                isinstance(p, int) and not isinstance(p, bool) for p in (params[0], params[2], params[3], params[4])
            )
            or not isinstance(params[1], float)
            or not isinstance(params[5], bytes | bytearray)
        ):
            return "bad_arguments"
        index, _, chunk, chunks, first, blob = params
        if len(blob) % 12 != 0:
            return "bad_blob"
        count = len(blob) // 12
        if (
            not 1 <= chunks <= self.points
            or not 0 <= chunk < chunks
            or first < 0
            or count < 1
            or first + count > self.points
            or (chunks == 1 and count != self.points)
        ):
            if chunks == 1 or first + count > self.points:
                got = count if chunks == 1 else f"points up to {first + count}"
                self.details.setdefault("wrong_point_count", f"expected {self.points} points, got {got}")
            return "wrong_point_count"
        if index < 0:
            return "bad_index"
        return None

    def add(self, params: list, now: float) -> list[Frame]:
        """One ``/face/frame`` message's arguments, arrived at `now` (seconds); returns the frames that go on."""
        reason = self.check(params)
        if reason is not None:
            self.drop(reason)
            return []
        index, time_s, chunk, chunks, first, blob = params
        return self._frames(self.window.add(index, (time_s, chunk, chunks, first, blob), now))

    def tick(self, now: float) -> list[Frame]:
        """Between datagrams (`stream.sequence.Window.tick`): what time lets go on."""
        return self._frames(self.window.tick(now))

    def new_take(self) -> list[Frame]:
        """Another sender is followed: what is held goes on, and its frames are a new take."""
        return self._frames(self.window.restart())

    def finish(self) -> list[Frame]:
        """The stream is over: what is held goes on as it is."""
        return self._frames(self.window.finish())

    def _frames(self, released: list[Released[_Chunks]]) -> list[Frame]:
        out = []
        for r in released:
            slot = r.slot
            if slot is None:
                self.drop("lost_frame")
                out.append(Frame(r.index, math.nan, np.full((self.points, 3), np.nan), False, r.take))
                continue
            whole = slot.filled == self.points
            if not whole:
                self.drop("incomplete_frame")
            out.append(Frame(r.index, slot.time_s, slot.buf, whole, r.take))
        return out
