"""The processor's segment stage (SPEC 7, 14): each graph cut into segments as its samples arrive.

``Segmenter`` classifies each new sample against the neutral band (in Python scalars: the per-frame path stays
out of numpy), feeds every class change to the component's ``SegmentTracker`` (the one offline uses), records an
expression once its capped view is known (for Eq. 1, the refined method's rises and the pool's live additions)
and queues the starts of new signed segments for the decisions. ``state`` and ``restore`` take and give back all of
it as a `SegmenterState`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from offline.graph.pieces import hermite_cubic
from offline.graph.segments import Expression, Segment, SegmentTracker, expression_of
from offline.horizon import Knowledge
from offline.model import Model
from offline.pool import Pool
from offline.rise import Rise, whole_rise_peak
from stream.processor.filtered import FilterStage, RingView


@dataclass(frozen=True)
class TrackerState:
    """One component's ``SegmentTracker``: its band ``delta``, the open segment (class, start, whether it began at
    a crossing) and the closed segments it still keeps."""

    delta: float
    sign: int
    start: float
    crossing: bool
    closed: tuple[Segment, ...]

    @classmethod
    def of(cls, tracker: SegmentTracker) -> TrackerState:
        return cls(tracker.delta, tracker.sign, tracker.start, tracker.crossing, tuple(tracker.closed))

    def tracker(self) -> SegmentTracker:
        """A new tracker in this state."""
        out = SegmentTracker(self.delta, self.sign)
        out.start, out.crossing, out.closed = self.start, self.crossing, list(self.closed)
        return out


@dataclass(frozen=True, eq=False)
class SegmenterState:
    """What the segment stage holds (copies; the expressions, segments and rises are frozen values).

    Attributes
    ----------
    values, raw, at_level, classes : tuple of 4
        The last four samples' graph values (C floats each), raw classes (C ints), "a value sits exactly at
        +-delta" (bool) and classes after the at-level rule (C ints), at ``t % 4``; ``()`` for a slot not yet
        written.
    trackers : tuple of TrackerState | None
        Each component's tracker (None before the first sample).
    expressed, open_start : (C,) float64
        Start of each component's last segment decided, and of its open signed segment that began at a crossing.
    due : float
        The earliest ``open_start + cap`` of a segment not yet an expression.
    recent : tuple of tuple of Expression
        Per component, the expressions decisions may still read; ``recent_rises`` their rises (refined).
    undecided : tuple of (start, component)
        Starts of new signed segments waiting for the decisions, in time order.
    expressions_seen, segmented : int
        Expressions recorded, and intervals ``[i, i + 1]`` cut so far.
    """

    values: tuple[tuple[float, ...], ...]
    raw: tuple[tuple[int, ...], ...]
    at_level: tuple[bool, ...]
    classes: tuple[tuple[int, ...], ...]
    trackers: tuple[TrackerState, ...] | None
    expressed: np.ndarray
    open_start: np.ndarray
    due: float
    recent: tuple[tuple[Expression, ...], ...]
    recent_rises: tuple[tuple[Rise, ...], ...]
    undecided: tuple[tuple[float, int], ...]
    expressions_seen: int
    segmented: int


class Segmenter:
    """Segments and expressions of every component, from the graph ring.

    Parameters
    ----------
    keep_back : int
        Closed segments that started more than this many frames before the next frame to leave are dropped
        (a decision never looks them up again).
    planner : offline.refined.Planner | None
        The refined method's, for each recorded expression's rise; None for the paper's method.

    Attributes
    ----------
    trackers : list of SegmentTracker | None
        One per component, from the first sample on.
    recent : list of list of Expression
        Per component, the expressions decisions may still read.
    recent_rises : list of list of Rise
        Their rises (refined method), in the same order.
    undecided : deque of (start, component)
        Starts of new signed segments that began at a crossing, in time order.
    """

    def __init__(self, model: Model, filt: FilterStage, pool: Pool, planner=None, keep_back: int = 2):
        c = model.components
        self.model = model
        self.filt = filt
        self.pool = pool
        self.planner = planner
        self.keep_back = keep_back
        self.th = model.settings.thresholds
        self.cap = self.th.max_expression_s * model.fps
        self.delta = self.th.neutral_band * model.amplitude
        self._deltas = self.delta.tolist()
        self._levels = {*self._deltas, *(-d for d in self._deltas)}
        # The last four samples' graph values, raw classes, "a value sits exactly at +-delta", and classes
        # after the at-level rule, as Python lists (indexed t % 4).
        self._values: list[list[float]] = [[]] * 4
        self._raw: list[list[int]] = [[]] * 4
        self._at_level = [False] * 4
        self._cls: list[list[int]] = [[]] * 4
        self.trackers: list[SegmentTracker] | None = None
        self.expressed = np.full(c, -np.inf)  # start of each component's last segment decided (expression or not)
        self.open_start = np.full(c, np.inf)  # start of each open signed segment that began at a crossing
        self._due = math.inf  # the earliest open_start + cap of a segment not yet an expression
        self.recent: list[list[Expression]] = [[] for _ in range(c)]
        self.recent_rises: list[list[Rise]] = [[] for _ in range(c)]
        self.undecided: deque[tuple[float, int]] = deque()
        self.expressions_seen = 0
        self.segmented = 0  # intervals [i, i+1] cut so far
        self._open: dict[int, Segment] = {}  # the open segment last handed out per component (a frozen value)

    def state(self) -> SegmenterState:
        """The stage's state as a value (copies)."""
        return SegmenterState(
            tuple(tuple(v) for v in self._values),
            tuple(tuple(v) for v in self._raw),
            tuple(self._at_level),
            tuple(tuple(v) for v in self._cls),
            None if self.trackers is None else tuple(TrackerState.of(t) for t in self.trackers),
            self.expressed.copy(),
            self.open_start.copy(),
            self._due,
            tuple(tuple(per) for per in self.recent),
            tuple(tuple(per) for per in self.recent_rises),
            tuple(self.undecided),
            self.expressions_seen,
            self.segmented,
        )

    def restore(self, state: SegmenterState) -> None:
        """Take over ``state`` (copied); ValueError when it was made for another number of components."""
        c = self.expressed.size
        per_component = {
            "expressed": len(state.expressed),
            "open_start": len(state.open_start),
            "recent": len(state.recent),
            "recent_rises": len(state.recent_rises),
            **({} if state.trackers is None else {"trackers": len(state.trackers)}),
        }
        for name, n in per_component.items():
            if n != c:
                raise ValueError(f"the segmenter's {name} has {n} components, the model {c}")
        rows = (*state.values, *state.raw, *state.classes)
        if len(state.values) != 4 or len(state.raw) != 4 or len(state.classes) != 4 or len(state.at_level) != 4:
            raise ValueError("the segmenter keeps its last 4 samples")
        if any(len(row) not in (0, c) for row in rows):
            raise ValueError(f"the segmenter's last samples are not of {c} components")
        self._values = [list(v) for v in state.values]
        self._raw = [list(v) for v in state.raw]
        self._at_level = list(state.at_level)
        self._cls = [list(v) for v in state.classes]
        self.trackers = None if state.trackers is None else [t.tracker() for t in state.trackers]
        self.expressed = np.array(state.expressed, dtype=np.float64)
        self.open_start = np.array(state.open_start, dtype=np.float64)
        self._due = float(state.due)
        self.recent = [list(per) for per in state.recent]
        self.recent_rises = [list(per) for per in state.recent_rises]
        self.undecided = deque(state.undecided)
        self.expressions_seen = state.expressions_seen
        self.segmented = state.segmented

    def add(self, t: int, g: np.ndarray, emitted: int) -> None:
        """Sample ``t``'s graph values ``g`` (C,): its classes, then the interval it makes known."""
        values = g.tolist()
        cls = [(v > d) - (v < -d) for v, d in zip(values, self._deltas, strict=True)]  # segments.raw_classes
        # Some value sits exactly at a band's edge (rare: then the at-level rule is checked component by component).
        at_level = not self._levels.isdisjoint(values)
        self._values[t % 4], self._raw[t % 4], self._at_level[t % 4] = values, cls, at_level
        if t == 0:
            self._cls[0] = cls
            self.trackers = [SegmentTracker(d, k) for d, k in zip(self._deltas, cls, strict=True)]
        if t >= 2:
            self.cut(t - 2, False, emitted)

    def finish(self, total: int, emitted: int) -> None:
        """The take has ended after ``total`` frames: the last interval and the last segments."""
        if total >= 2 and self.segmented < total - 1:
            self.cut(total - 2, True, emitted)
        if self.trackers is not None:
            for c, tracker in enumerate(self.trackers):
                last = tracker.finish(float(total - 1))[-1]
                self.expression_from(c, last, float(total - 1), emitted)

    def lifted(self, i: int) -> list[int]:
        """Classes of sample ``i`` after the at-level rule (``segments.lifted_classes``): a value exactly at the level
        between two samples of one signed class, on their side of zero, takes their class."""
        prev, cls, nxt = self._raw[(i - 1) % 4], self._raw[i % 4], self._raw[(i + 1) % 4]
        out = list(cls)
        for c, (v, d) in enumerate(zip(self._values[i % 4], self._deltas, strict=True)):
            p = prev[c]
            if cls[c] == 0 and abs(v) == d and p == nxt[c] and p != 0 and ((v > 0) - (v < 0) == p or d == 0.0):
                out[c] = p
        return out

    def cut(self, i: int, final: bool, emitted: int) -> None:
        """Cut the interval ``[i, i + 1]`` of every graph (known once sample ``i + 2`` is, or at close)."""
        last = i + 1 if final else i + 2
        b = self.lifted(i + 1) if not final and self._at_level[(i + 1) % 4] else self._raw[(i + 1) % 4]
        self._cls[(i + 1) % 4] = b
        a = self._cls[i % 4]
        known_end = float(i + 1)
        if a != b:
            changed = [c for c, (x, y) in enumerate(zip(a, b, strict=True)) if x != y]
            coefs = self._cubics(i, last, changed)
            starts = []
            trackers = self.trackers
            assert trackers is not None  # made at the first sample
            for c, coef in zip(changed, coefs, strict=True):
                tracker = trackers[c]
                before = (len(tracker.closed), tracker.start)
                tracker.change(i, a[c], b[c], coef)
                for seg in tracker.closed[max(0, before[0] - 1) :]:
                    if seg.start >= before[1]:
                        self.expression_from(c, seg, known_end, emitted)
                if tracker.start != before[1] and tracker.crossing and tracker.sign != 0:
                    starts.append((tracker.start, c))
                # Segments that started before the next frame to leave are never looked up again.
                while len(tracker.closed) > 1 and tracker.closed[0].start < emitted - self.keep_back:
                    del tracker.closed[0]
                # Open segments that may become long expressions: signed, started at a crossing.
                self.open_start[c] = tracker.start if (tracker.sign != 0 and tracker.crossing) else math.inf
            # Decisions read the starts in time order (starts of one interval come in component order).
            self.undecided.extend(sorted(starts))
            self._update_due()
        if self._due <= known_end:
            # A long segment is decided once its capped view is known: an expression or, below the amplitude
            # threshold, none (either way it is final, and never looked at again).
            trackers = self.trackers
            assert trackers is not None  # made at the first sample
            long = (self.open_start + self.cap <= known_end) & (self.expressed != self.open_start)
            for q in long.nonzero()[0]:
                tracker = trackers[q]
                self.expression_from(
                    int(q), Segment(tracker.sign, tracker.start, math.inf, True, False), known_end, emitted
                )
                self.expressed[q] = tracker.start
            self._update_due()
        self.segmented = i + 1

    def _cubics(self, i: int, last: int, changed: list[int]) -> list[np.ndarray]:
        """The cubic (4,) of ``[i, i + 1]`` of each component in ``changed`` when samples ``0 .. last`` exist:
        `offline.graph.pieces.hermite_cubic` of ``G[i]``, ``G[i + 1]`` and `FilterStage.tangent` at both ends, in
        Python floats (a change comes one or two components at a time)."""
        g = self.filt.g
        data, cap = g.data, g.capacity
        y0, y1 = g[i].tolist(), g[i + 1].tolist()
        if 0 < i and i + 1 < last:  # central at both ends, as FilterStage.tangent: (G[t + 1] - G[t - 1]) / 2
            before, after = data[(i - 1) % cap].tolist(), data[(i + 2) % cap].tolist()
            m0 = [(y1[c] - before[c]) / 2.0 for c in changed]
            m1 = [(after[c] - y0[c]) / 2.0 for c in changed]
        else:
            t0, t1 = self.filt.tangent(i, last).tolist(), self.filt.tangent(i + 1, last).tolist()
            m0, m1 = [t0[c] for c in changed], [t1[c] for c in changed]
        return [
            np.array(hermite_cubic(y0[c], y1[c], m0_c, m1_c)) for c, m0_c, m1_c in zip(changed, m0, m1, strict=True)
        ]

    def _update_due(self) -> None:
        # In Python floats (a dozen components): the same sums and minimum as on the arrays.
        cap = self.cap
        self._due = min(
            (o + cap for o, e in zip(self.open_start.tolist(), self.expressed.tolist(), strict=True) if e != o),
            default=math.inf,
        )

    def expression_from(self, c: int, seg: Segment, known_end: float, emitted: int) -> None:
        """Record the expression a segment makes once its capped view is known (for Eq. 1 and the bank)."""
        if seg.sign == 0 or not seg.start_crossing or self.expressed[c] == seg.start:
            return
        pieces = self.filt.pieces(c, seg.start, min(seg.end, seg.start + self.cap), known_end)
        x = expression_of(seg, c, pieces, float(self.model.amplitude[c]), self.model.fps, self.th, known_end)
        if x is None:
            return
        self.expressed[c] = seg.start
        self.expressions_seen += 1
        self.recent_for(c, emitted).append(x)
        rise = None
        if self.planner is not None:
            rise = self.planner.rise(RingView(self.filt, known_end), x)
            self.recent_rises[c].append(rise)
        if x.complete and self.pool.capacity > 0:
            face = np.empty((self.model.points, 3))
            self.filt.sample(x.peak, face)
            face -= self.model.x0
            rise_peak = whole_rise_peak(RingView(self.filt, known_end), x, self.model.settings.refined)
            self.pool.add(x, face, rise_peak - x.start)

    def recent_for(self, c: int, k: int) -> list[Expression]:
        """Component ``c``'s recent expressions that decisions from frame ``k`` on may read (Eq. 1 participants
        peak inside a window that starts after ``k - 1``); older ones are dropped."""
        per = self.recent[c]
        while per and per[0].peak < k - 2:
            per.pop(0)
            if self.planner is not None:
                self.recent_rises[c].pop(0)
        return per

    def segment(self, c: int, start: float, known: Knowledge, frames: int | None) -> Segment | None:
        """Component ``c``'s segment starting at ``start`` as far as it is known (its end unknown while open)."""
        assert self.trackers is not None  # made at the first sample
        tracker = self.trackers[c]
        if tracker.start == start:
            end = float(frames - 1) if known.ended and frames is not None else math.inf
            seg = self._open.get(c)  # the open segment asked for every frame: made again only when it changes
            if seg is None or (seg.sign, seg.start, seg.end, seg.start_crossing) != (
                tracker.sign,
                start,
                end,
                tracker.crossing,
            ):
                seg = self._open[c] = Segment(tracker.sign, start, end, tracker.crossing, False)
            return seg
        for seg in reversed(tracker.closed):
            if seg.start == start:
                return seg
        return None
