"""The live processor (SPEC 14-16): frames in, the same frames out ``L`` frames later, with anticipation.

Every decision runs the offline functions (segments, expressions at a horizon, Eq. 1-3, the gain, the blend)
on what the ring buffers hold, so the output for lookahead ``L`` equals ``offline.anticipate(take, model,
horizon=L)`` (SPEC 17). Memory is fixed at construction: ring buffers of frames and graph samples, a bounded
list of recent expressions, and a bank with a fixed capacity.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from offline.blend import blend_frames, gradient_at, hermite_frames
from offline.filtering import impulse_response
from offline.graph import (
    Expression,
    Segment,
    SegmentTracker,
    expression_of,
    graph_projection,
    hermite_coefficients,
    lifted_classes,
    raw_classes,
)
from offline.horizon import Knowledge, expression_at, trigger_frame
from offline.model import Model
from offline.pipeline import Plan, Pool, plan_one
from offline.search import Trigger, trigger_order
from offline.stabilize import RigidMotion, kabsch, stabilise, unstabilise
from stream.ring import Ring


def reflect(n: np.ndarray, frames: int | None) -> np.ndarray:
    """Half-sample symmetric indices (``d c b a | a b c d``); the right edge only once ``frames`` is known."""
    n = np.asarray(n)
    if frames is None:
        return np.where(n < 0, -n - 1, n)
    period = 2 * frames
    m = np.mod(n, period)
    return np.where(m >= frames, period - 1 - m, m)


@dataclass
class PlanEvent:
    """A plan made by the processor: for OSC ``/anticipation/plan`` and reports."""

    frame: int  # the output frame whose decisions made it
    plan: Plan


class Processor:
    """Pushes frames through the anticipation filter with a fixed lookahead.

    Parameters
    ----------
    model : Model
        Learned offline from a calibration take (``offline.learn`` or ``python -m stream calibrate``).
    lookahead : int
        ``L`` in frames, at least ``r_f + 2``: output frame ``k`` leaves when input ``k + L`` arrives.
    live : int
        Live additions to the bank: up to this many confirmed expressions per component and sign (0: off).

    Notes
    -----
    ``push(frames)`` returns the frames that leave (a new array); ``close()`` flushes the last ``L``.
    ``events`` lists the plans made since the last call, ``components`` the component values ``G_c`` (C,) of
    each frame it returned (both replaced by each call).
    """

    def __init__(self, model: Model, lookahead: int, live: int = 0):
        reach = model.settings.filter.reach
        if lookahead < reach + 2:
            raise ValueError(f"the lookahead must be at least r_f + 2 = {reach + 2} frames, got {lookahead}")
        self.model = model
        self.lookahead = int(lookahead)
        self.reach = reach
        self.taps = impulse_response(model.settings.filter)
        th = model.settings.thresholds
        self.th = th
        self.cap = th.max_expression_s * model.fps
        n, c = model.points, model.components
        history = int(math.ceil(self.cap)) + self.lookahead + 16
        self.raw = Ring(2 * reach + self.lookahead + 4, (n, 3))
        self.rotation = Ring(self.lookahead + reach + 4, (3, 3))
        self.centroid = Ring(self.lookahead + reach + 4, (3,))
        self.xf = Ring(history, (n, 3))
        self.g = Ring(history, (c,))
        self.raw_cls = Ring(4, (c,), dtype=np.int64)
        self.cls = Ring(4, (c,), dtype=np.int64)
        self.delta = th.neutral_band * model.amplitude
        self.trackers: list[SegmentTracker] | None = None
        self.expressed = np.full(c, -np.inf)  # start of each component's last segment turned expression
        self.open_start = np.full(c, np.inf)  # start of each open signed segment that began at a crossing
        self.recent: list[list[Expression]] = [[] for _ in range(c)]
        self.undecided: deque[tuple[float, int]] = deque()
        self.plans: list[Plan] = []
        self._held_for: Plan | None = None
        self._held = np.empty(0)
        self.pool = Pool(model, live)
        self.events: list[PlanEvent] = []
        self.components: list[np.ndarray] = []
        self.last_valid = np.zeros((n, 3))
        self.expressions_seen = 0
        self.received = 0
        self.filtered = 0
        self.segmented = 0  # intervals [i, i+1] cut so far
        self.emitted = 0
        self.closed = False
        self.frames: int | None = None
        self.project, self.project_offset = graph_projection(model.x0, model.axis, model.label, c)
        if c * 3 * n <= 1 << 15:
            self.project = self.project.toarray()  # small enough: one dense product is faster
        if model.reference is not None:
            self.ref_index = model.reference_index
            self.ref_centroid = model.reference.mean(axis=0)

    # --- per frame --------------------------------------------------------------------------------------

    def push(self, frames: np.ndarray) -> np.ndarray:
        """Push one frame ``(N, 3)`` or several ``(B, N, 3)``; returns the frames that leave ``(K, N, 3)``."""
        if self.closed:
            raise RuntimeError("the stream is closed")
        frames = np.asarray(frames, dtype=np.float64)
        if frames.ndim == 2:
            frames = frames[None]
        if frames.shape[1:] != (self.model.points, 3):
            raise ValueError(f"frames must have shape (N, 3) or (B, N, 3) with N = {self.model.points}, "
                             f"got {frames.shape}")
        self.events = []
        self.components = []
        out = []
        for x in frames:
            self._take_in(x)
            j = self.received - 1
            if j >= self.reach:
                self._filter(j - self.reach)
            k = j - self.lookahead
            if k >= 0:
                h = k + self.lookahead - self.reach
                out.append(self._emit(k, Knowledge(h, float(h - 1), False)))
        return np.array(out) if out else np.empty((0, self.model.points, 3))

    def close(self) -> np.ndarray:
        """End of the stream: the last ``L`` frames (all of them for a take shorter than ``L``)."""
        self.events = []
        self.components = []
        if self.closed:
            return np.empty((0, self.model.points, 3))
        self.closed = True
        total = self.received
        self.frames = total
        if total == 0:
            return np.empty((0, self.model.points, 3))
        for t in range(self.filtered, total):
            self._filter(t)
        if total >= 2 and self.segmented < total - 1:
            self._cut(total - 2, final=True)
        if self.trackers is not None:
            for c, tracker in enumerate(self.trackers):
                last = tracker.finish(float(total - 1))[-1]
                self._expression_from(c, last, float(total - 1))
        known = Knowledge(total - 1, float(total - 1), True)
        out = [self._emit(k, known) for k in range(self.emitted, total)]
        return np.array(out) if out else np.empty((0, self.model.points, 3))

    def _take_in(self, x: np.ndarray) -> None:
        """Store a frame, stabilised; a missing sample holds the point's last valid one."""
        j = self.received
        if np.isfinite(x.sum()):  # a NaN or an infinity anywhere makes the sum non-finite
            np.copyto(self.last_valid, x)
        else:
            ok = np.isfinite(x).all(axis=1)
            x = np.where(ok[:, None], x, self.last_valid)
            self.last_valid[ok] = x[ok]
        if self.model.reference is not None:
            motion = kabsch(x[None, self.ref_index], self.model.reference)
            x = stabilise(x[None], motion)[0]
            self.rotation.put(j, motion.rotation[0])
            self.centroid.put(j, motion.centroid[0])
        self.raw.put(j, x)
        self.received = j + 1

    def _filter(self, t: int) -> None:
        """``X_f(t)`` from the raw frames around it, then its graph values and the newly known interval."""
        r = self.reach
        lo, cap = (t - r) % self.raw.capacity, self.raw.capacity
        slot = self.xf.data[t % self.xf.capacity]
        if t - r >= 0 and (self.frames is None or t + r <= self.frames - 1) and lo + 2 * r < cap:
            window = self.raw.data[lo : lo + 2 * r + 1]  # a view: no copy
        else:
            window = self._raw_frames(reflect(np.arange(t - r, t + r + 1), self.frames))
        np.dot(self.taps, window.reshape(2 * r + 1, -1), out=slot.reshape(-1))
        self.xf.count = t + 1
        x_f = slot
        g = self._graph_values(x_f)
        self.g.put(t, g)
        self.raw_cls.put(t, raw_classes(g, self.delta))
        self.filtered = t + 1
        if t == 0:
            self.cls.put(0, self.raw_cls[0])
            self.trackers = [SegmentTracker(float(d), int(k)) for d, k in zip(self.delta, self.cls[0], strict=True)]
        if t >= 2:
            self._cut(t - 2, final=False)

    def _graph_values(self, x: np.ndarray) -> np.ndarray:
        """``G_c`` of one stabilised pose (N, 3) -> (C,): one sparse product with the members' weighted axes."""
        return self.project @ x.reshape(-1) - self.project_offset

    def _raw_frames(self, idx: np.ndarray) -> np.ndarray:
        return self.raw.data[idx % self.raw.capacity]

    def _tangent(self, t: int, last: int) -> np.ndarray:
        """``numpy.gradient`` of the graphs at sample ``t`` when samples ``0 .. last`` exist."""
        data, cap = self.g.data, self.g.capacity
        return gradient_at(lambda f: data[f % cap], np.array([t]), 0, last)[0]

    def _cut(self, i: int, final: bool) -> None:
        """Cut the interval ``[i, i + 1]`` of every graph (known once sample ``i + 2`` is, or at close)."""
        last = i + 1 if final else i + 2
        cls_next = self.raw_cls[i + 1]
        if not final:
            cls_next = lifted_classes(self.raw_cls[i], self.raw_cls[i + 1], self.raw_cls[i + 2], self.g[i + 1],
                                      self.delta)
        self.cls.put(i + 1, cls_next)
        a, b = self.cls[i], cls_next
        changed = np.flatnonzero(a != b)
        known_end = float(i + 1)
        if changed.size:
            coef = hermite_coefficients(self.g[i], self.g[i + 1], self._tangent(i, last), self._tangent(i + 1, last))
            for c in changed:
                tracker = self.trackers[c]
                before = (len(tracker.closed), tracker.start)
                tracker.change(i, int(a[c]), int(b[c]), coef[:, c])
                for seg in tracker.closed[max(0, before[0] - 1):]:
                    if seg.start >= before[1]:
                        self._expression_from(c, seg, known_end)
                if tracker.start != before[1] and tracker.crossing and tracker.sign != 0:
                    self.undecided.append((tracker.start, int(c)))
                # Segments that started before the next frame to leave are never looked up again.
                while len(tracker.closed) > 1 and tracker.closed[0].start < self.emitted - 2:
                    del tracker.closed[0]
        for c in changed:
            tracker = self.trackers[c]
            # Open segments that may become long expressions: signed, started at a crossing.
            self.open_start[c] = tracker.start if (tracker.sign != 0 and tracker.crossing) else math.inf
        # A long expression becomes known once its capped view is.
        for c in np.flatnonzero((self.open_start + self.cap <= known_end) & (self.expressed != self.open_start)):
            tracker = self.trackers[c]
            self._expression_from(int(c), Segment(tracker.sign, tracker.start, math.inf, True, False), known_end)
        self.segmented = i + 1

    def _expression_from(self, c: int, seg: Segment, known_end: float) -> None:
        """Record the expression a segment makes once its capped view is known (for Eq. 1 and the bank)."""
        if seg.sign == 0 or not seg.start_crossing or self.expressed[c] == seg.start:
            return
        spline = self._spline(c, seg.start, min(seg.end, seg.start + self.cap), known_end)
        x = expression_of(seg, c, spline, float(self.model.amplitude[c]), self.model.fps, self.th, known_end)
        if x is None:
            return
        self.expressed[c] = seg.start
        self.expressions_seen += 1
        self.recent[c].append(x)
        if x.complete and self.pool.capacity > 0:
            face = self._sample(np.array([x.peak]))[0] - self.model.x0
            self.pool.add(x, face)

    def _spline(self, c: int | None, lo: float, hi: float, known_end: float) -> CubicHermiteSpline:
        """The graph's interpolant on ``[lo, hi]`` from the ring buffer (one component, or all)."""
        last_sample = self.filtered - 1
        first = max(0, int(math.floor(lo)) - 1, self.g.oldest + 1 if self.g.oldest > 0 else 0)
        end = min(int(known_end), int(math.ceil(hi)) + 1)
        end = max(end, first + 1)
        knots = np.arange(first, end + 1)
        ext_lo, ext_hi = max(first - 1, 0), min(end + 1, last_sample)
        g_ext = self.g.span(ext_lo, ext_hi + 1)
        if c is not None:
            g_ext = g_ext[:, c]
        # numpy.gradient over the known samples around the knots: central inside, first-order only at the
        # take's own ends (frame 0, and the last frame once closed); a horizon's newest sample is no knot.
        m = np.gradient(g_ext, axis=0, edge_order=1)[first - ext_lo : end - ext_lo + 1]
        g = g_ext[first - ext_lo : end - ext_lo + 1]
        return CubicHermiteSpline(knots.astype(np.float64), g, m, axis=0, extrapolate=False)

    def _sample_held(self, plan: Plan, times: np.ndarray) -> np.ndarray:
        """``_sample``, with the pose held over ``[s, a]`` (``phi = s`` there) read once per plan."""
        if times.size == 1 and times[0] == plan.window.start:
            if self._held_for is not plan:
                self._held_for, self._held = plan, self._sample(times)
            return self._held.copy()
        return self._sample(times)

    def _sample(self, times: np.ndarray) -> np.ndarray:
        """``X_f~`` at sub-frame times from the ring buffer, as ``offline.blend.sample_take`` reads the take.

        Tangents read one frame either side; first-order only at the take's own ends. The newest frame's
        one-sided tangent is never needed: phi(u) <= u and u + 2 <= h (SPEC 15), and peaks lie before the
        known end.
        """
        last = self.frames - 1 if self.closed else self.filtered
        data, cap = self.xf.data, self.xf.capacity
        if times.size == 1:
            # One frame at a time (the live path): views into the ring, no gathers.
            return hermite_frames(lambda f: data[int(f[0]) % cap][None], times, 0, last)
        return hermite_frames(lambda f: data[f % cap], times, 0, last)

    # --- decisions and output ----------------------------------------------------------------------------

    def _decide(self, k: int, known: Knowledge) -> None:
        """SPEC 16: triggers starting in ``(k - 1, k]``, then Eq. 1-3 and the gain, by the offline functions."""
        group = []
        while self.undecided and trigger_frame(self.undecided[0][0]) <= k:
            start, c = self.undecided.popleft()
            if trigger_frame(start) == k:
                group.append((start, c))
        self.plans = [p for p in self.plans if p.window.end > k - 1]
        for per in self.recent:
            # Participants peak inside a window that starts after k - 1.
            while per and per[0].peak < k - 2:
                per.pop(0)
        if not group:
            return
        typical = self.pool.typical()
        triggers = []
        for start, c in sorted(group):
            seg = self._segment(c, start, known)
            if seg is None:
                continue
            spline = self._spline(c, start, min(start + self.cap, known.known_end), known.known_end)
            x = expression_at(seg, c, spline, float(self.model.amplitude[c]), self.model.fps, self.th, known,
                              typical)
            if x is not None and abs(x.value) >= self.th.trigger_ratio * self.model.amplitude[c]:
                triggers.append(Trigger(x))
        if not triggers:
            return
        candidates = self.pool.current()
        for trig in trigger_order(triggers, self.model.amplitude):
            out = plan_one(trig, self.recent, candidates, self.pool, self.plans)
            if not isinstance(out, str):
                self.plans.append(out)
                self.events.append(PlanEvent(k, out))

    def _segment(self, c: int, start: float, known: Knowledge) -> Segment | None:
        tracker = self.trackers[c]
        if tracker.start == start:
            end = float(self.frames - 1) if known.ended else math.inf
            return Segment(tracker.sign, start, end, tracker.crossing, False)
        for seg in reversed(tracker.closed):
            if seg.start == start:
                return seg
        return None

    def _emit(self, k: int, known: Knowledge) -> np.ndarray:
        """Output frame ``k``: decided, blended, mapped back to the head's motion."""
        self._decide(k, known)
        y = None
        for p in self.plans:
            if p.window.start <= k < p.window.end:
                y = blend_frames(lambda t, p=p: self._sample_held(p, t), p.window, p.displacement,
                                 np.array([k]))[0]
                break
        if y is None:
            y = self.xf[k].copy()
            self.components.append(self.g[k].copy())
        else:
            self.components.append(self._graph_values(y))
        if self.model.reference is not None:
            motion = RigidMotion(self.rotation[k][None], self.centroid[k][None], self.ref_centroid)
            y = unstabilise(y[None], motion)[0]
        self.emitted = k + 1
        return y
