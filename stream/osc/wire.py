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

import math
from dataclasses import dataclass, field

import numpy as np
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder

from stream.limits import clamp_float, clamp_float32, saturate_int32, wrap_int32

FRAME_IN = "/face/frame"
FRAME_OUT = "/anticipation/frame"
END = "/face/end"
COMPONENTS = "/anticipation/components"
PLAN = "/anticipation/plan"
STATS = "/anticipation/stats"
MAX_DATAGRAM = 8192
# Bundle header, element size, address, type tags and the five scalars: well under this.
_OVERHEAD = 96
DROP_REASONS = (
    "unparsable",
    "too_deep",
    "too_many_messages",
    "empty_bundle",
    "bad_address",
    "unknown_address",
    "bad_arguments",
    "bad_blob",
    "wrong_point_count",
    "bad_index",
    "old_frame",
    "far_index",
    "repeated_chunk",
    "bad_value",
    "incomplete_frame",
    "lost_frame",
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
    """`stats_message` in a bundle."""
    return _bundle(stats_message(received, emitted, dropped, reasons))


@dataclass
class Frame:
    """A frame put together from its chunks; missing points are NaN."""

    index: int
    time_s: float
    positions: np.ndarray
    complete: bool
    take: int = 0  # the sender's take: a new one each time it starts again


@dataclass
class FrameAssembler:
    """Collects ``/face/frame`` chunks into frames, in index order, and counts what it drops.

    A frame is ready once all its chunks are in, or when the next frame's first chunk arrives (it then goes on
    with the points it has, the rest missing). Indices skipped by the sender come out as missing frames (all
    NaN, at most ``max_lost`` in a row), so output index ``k`` stays input index ``k``.

    What a hostile or broken sender cannot do: a frame far ahead (more than ``max_lost`` past the last) is dropped
    (``far_index``), so one datagram cannot freeze the output; a frame has at most as many chunks as points; a
    coordinate beyond ``limit`` in magnitude is a missing sample (``bad_value``). A sender that really jumps or
    restarts is followed once ``resync`` consecutive frames agree on the new indices (``new_takes`` counts the
    restarts, which the caller turns into a new take).
    """

    points: int
    max_lost: int = 60
    limit: float = 1e9
    resync: int = 3
    dropped: dict[str, int] = field(default_factory=dict)
    new_takes: int = 0
    _index: int | None = None  # the frame being put together
    _last: int | None = None  # the last frame handed on
    _time: float = 0.0
    _have: set = field(default_factory=set)
    _chunks: int = 0
    _filled: int = 0
    # The frame being put together and which of its points arrived (new arrays at each frame's start).
    _buf: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    _got: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    _run: tuple[int, int] | None = None  # (last index, count) of consecutive frames out of the sequence

    @property
    def last(self) -> int | None:
        """The index of the last frame handed on, or None before the first."""
        return self._last

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def new_take(self) -> list[Frame]:
        """The sender starts again (after ``/face/end`` or an idle gap): forget the indices seen."""
        ready = self.finish()
        self._index = self._last = None
        self._run = None
        self.new_takes += 1
        return ready

    def _out_of_sequence(self, index: int) -> bool:
        """Whether a frame's index leaves the sequence (old, or far ahead), until ``resync`` consecutive frames
        agree on a new sequence (then a jump back is a new take)."""
        if self._last is None:
            return False
        newest = self._last if self._index is None else max(self._last, self._index)
        if self._last < index <= newest + self.max_lost:
            self._run = None
            return False
        if self._run is not None and index == self._run[0]:
            count = self._run[1]  # another chunk of the same frame
        elif self._run is not None and index == self._run[0] + 1:
            count = self._run[1] + 1
        else:
            count = 1
        self._run = (index, count)
        if count < self.resync:
            self.drop("old_frame" if index <= self._last else "far_index")
            return True
        self._run = None
        self._flush_pending()
        if index <= self._last:
            self.new_takes += 1
        self._last = index - 1
        return False

    def _flush_pending(self) -> None:
        if self._index is not None:
            self._pending += self._flush(incomplete=True)

    def add(self, params: list) -> list[Frame]:
        """One ``/face/frame`` message's arguments; returns the frames that became ready."""
        if (
            len(params) != 6
            or not all(
                isinstance(p, int) and not isinstance(p, bool) for p in (params[0], params[2], params[3], params[4])
            )
            or not isinstance(params[1], float)
            or not isinstance(params[5], bytes | bytearray)
        ):
            self.drop("bad_arguments")
            return []
        index, time_s, chunk, chunks, first, blob = params
        if len(blob) % 12 != 0:
            self.drop("bad_blob")
            return []
        count = len(blob) // 12
        if (
            not 1 <= chunks <= self.points
            or not 0 <= chunk < chunks
            or first < 0
            or count < 1
            or first + count > self.points
            or (chunks == 1 and count != self.points)
        ):
            self.drop("wrong_point_count")
            return []
        if index < 0:
            self.drop("bad_index")
            return []
        self._pending: list[Frame] = []
        if self._out_of_sequence(index):
            return self._pending
        ready: list[Frame] = self._pending
        if self._index is not None and index != self._index:
            if index < self._index:
                self.drop("old_frame")
                return ready
            ready += self._flush(incomplete=True)
        if self._index is None:
            ready += self._lost_before(index)
            self._start(index, time_s, chunks)
        if chunk in self._have:
            self.drop("repeated_chunk")
            return ready
        # A chunk of the frame being put together must agree with it: the same chunk count, points not yet had.
        if chunks != self._chunks or self._got[first : first + count].any():
            self.drop("wrong_point_count")
            return ready
        self._have.add(chunk)
        self._got[first : first + count] = True
        with np.errstate(invalid="ignore"):  # a signalling NaN is a NaN, quietly
            values: np.ndarray = np.frombuffer(blob, dtype="<f4").reshape(count, 3).astype(np.float64)
        if not (np.abs(values) <= self.limit).all():  # NaN stays a missing sample; Inf and 1e38 become one
            bad = (np.abs(values) > self.limit).any(axis=1)
            if bad.any():
                self.drop("bad_value")
            values = np.where(bad[:, None], np.nan, values)
        self._buf[first : first + count] = values
        self._filled += count
        if len(self._have) == self._chunks:
            if self._filled != self.points:
                self.drop("wrong_point_count")
            ready += self._flush(incomplete=self._filled != self.points)
        return ready

    def finish(self) -> list[Frame]:
        """The stream is over: the frame being put together goes on as it is."""
        return self._flush(incomplete=True) if self._index is not None else []

    def _lost_before(self, index: int) -> list[Frame]:
        if self._last is None:
            return []
        gap = index - self._last - 1
        out = []
        for k in range(self._last + 1, self._last + 1 + min(gap, self.max_lost)):
            self.drop("lost_frame")
            out.append(Frame(k, math.nan, np.full((self.points, 3), np.nan), False, self.new_takes))
        self._last = out[-1].index if out else self._last
        return out

    def _start(self, index: int, time_s: float, chunks: int) -> None:
        self._index, self._time, self._chunks = index, time_s, chunks
        self._have = set()
        self._filled = 0
        self._buf = np.full((self.points, 3), np.nan)
        self._got = np.zeros(self.points, dtype=bool)

    def _flush(self, incomplete: bool) -> list[Frame]:
        index = self._index
        assert index is not None  # called only while a frame is being put together
        if incomplete and self._filled != self.points:
            self.drop("incomplete_frame")
        frame = Frame(index, self._time, self._buf.astype(np.float64), not incomplete, self.new_takes)
        self._last = self._index
        self._index = None
        return [frame]
