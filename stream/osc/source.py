"""The ``/face/frame`` input of the live processor (a ``stream.receive.Source``; the wire format is
``stream.osc.wire``'s).

Each datagram is checked by ``stream.osc.datagram`` before python-osc reads it, the chunks are put together into frames
by a ``stream.osc.wire.FrameAssembler``, and ``/face/end`` ends the take. Every drop is counted by reason
(``stream.osc.wire.DROP_REASONS``).
"""

from __future__ import annotations

from stream.osc import datagram as osc_in
from stream.osc.wire import DROP_REASONS, END, FRAME_IN, FrameAssembler
from stream.receive import Incoming


class FaceSource:
    """The ``/face/frame`` input (a ``stream.receive.Source``): each datagram checked by ``stream.osc.datagram``, the
    frames put together by a ``FrameAssembler``; ``/face/end`` ends the take.

    A sender that starts again from an earlier index after ``restart_gap_s`` without frames (or after agreeing
    frames, see ``FrameAssembler``) starts a new take.
    """

    what = FRAME_IN
    reasons = DROP_REASONS
    buffer_size = 1 << 16

    def __init__(self, points: int, limit: float = 1e9, restart_gap_s: float = 1.0):
        self.assembler = FrameAssembler(points, limit=limit)
        self.restart_gap_s = restart_gap_s
        self.ended = False
        self._last_frame: float | None = None  # when the last frame message came (time.monotonic)

    @property
    def dropped(self) -> dict[str, int]:
        return self.assembler.dropped

    def feed(self, data: memoryview, now: float) -> list[Incoming]:
        a = self.assembler
        try:
            elements = osc_in.elements(data)
        except osc_in.Dropped as d:
            a.drop(d.reason)
            return []
        frames = []
        for element in elements:
            try:
                address, args = osc_in.message(element)
            except osc_in.Dropped as d:
                a.drop(d.reason)
                continue
            if address == END:
                self.ended = True
                break
            if (
                a.last is not None
                and self._last_frame is not None
                and now - self._last_frame > self.restart_gap_s
                and isinstance(args[0], int)
                and args[0] <= a.last
            ):
                frames += a.new_take()
            self._last_frame = now
            frames += a.add(args)
        return [Incoming(f.index, f.time_s, f.positions, f.take) for f in frames]

    def finish(self) -> list[Incoming]:
        return [Incoming(f.index, f.time_s, f.positions, f.take) for f in self.assembler.finish()]
