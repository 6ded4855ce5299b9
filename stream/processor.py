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

from offline.blend import blend_frame, gradient_at, hermite_into
from offline.filtering import impulse_response
from offline.graph import Expression, Pieces, Segment, SegmentTracker, expression_of, hermite_coefficients, local_pieces
from offline.horizon import Knowledge, expression_at, trigger_frame
from offline.model import Model
from offline.pipeline import Plan, Pool, plan_one
from offline.refined import Context, Planner, Waiting, watch
from offline.release import release_frame
from offline.rise import Rise, key_pose
from offline.search import Trigger, trigger_order
from offline.stabilize import RigidMotion, kabsch, stabilise, unstabilise
from stream.ring import Ring


class RingView:
    """The graphs as the ring holds them, as a ``rise.GraphView``: samples up to the newest, speeds
    (``numpy.gradient``, first-order only at the take's own ends) up to ``known_end``."""

    def __init__(self, proc: Processor, known_end: float):
        self.proc = proc
        self.known_end = float(known_end)

    def samples(self, c: int, lo: int, hi: int) -> np.ndarray:
        return self.proc.g.block(lo, hi + 1)[:, c]

    def value(self, c: int, f: int) -> float:
        return float(self.proc.g[f][c])

    def speeds(self, c: int, lo: int, hi: int) -> np.ndarray:
        p = self.proc
        last = p.frames - 1 if p.closed else p.filtered - 1
        data, cap = p.g.data, p.g.capacity
        return np.abs(gradient_at(lambda f: data[f % cap, c], np.arange(lo, hi + 1), 0, last))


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
        self.refined = model.settings.method == "refined"
        rf = model.settings.refined
        # Graph samples read back: a capped view, and for the refined method R2's onset search before a start
        # that may wait a capped view for its decision.
        history = int(math.ceil(self.cap)) + self.lookahead + 16
        if self.refined:
            history += int(math.ceil(self.cap)) + int(math.ceil(rf.onset_max_s * model.fps))
        # Filtered frames read back from the newest: output k leaves when frame k + L - r is the newest, or
        # (at close) the take's last, at most L frames on. A blended frame reads X_f~ at phi(u), which lags u
        # by at most rho I <= rho cap (at u = a), plus a frame for its tangent; a live face at a peak reads
        # back at most cap (+ a few frames) from the known end.
        wind_up = model.settings.ratio * self.cap
        if self.refined:
            wind_up = max(wind_up, rf.max_anticipation_s * model.fps)
        reads_back = self.lookahead + math.ceil(wind_up) + 4
        if live > 0:
            reads_back = max(reads_back, math.ceil(self.cap) + 6)
        # Raw frames: the filter's window (mirrored, so it is always one view) and the last valid sample.
        self.raw = Ring(2 * reach + 12, (n, 3), mirror=2 * reach)
        self.rotation = Ring(self.lookahead + reach + 4, (3, 3))
        self.centroid = Ring(self.lookahead + reach + 4, (3,))
        self.xf = Ring(reads_back + 4, (n, 3))
        self.g = Ring(history, (c,))
        self.delta = th.neutral_band * model.amplitude
        self._deltas = self.delta.tolist()
        self._levels = {*self._deltas, *(-d for d in self._deltas)}
        # The last four samples' graph values, raw classes, "a value sits exactly at +-delta", and classes
        # after the at-level rule, as Python lists (indexed t % 4): the per-frame path stays out of numpy.
        self._values: list[list[float]] = [[]] * 4
        self._raw: list[list[int]] = [[]] * 4
        self._at_level = [False] * 4
        self._cls: list[list[int]] = [[]] * 4
        self.trackers: list[SegmentTracker] | None = None
        self.expressed = np.full(c, -np.inf)  # start of each component's last segment decided (expression or not)
        self.open_start = np.full(c, np.inf)  # start of each open signed segment that began at a crossing
        self._due = math.inf  # the earliest open_start + cap of a segment not yet an expression
        self.recent: list[list[Expression]] = [[] for _ in range(c)]
        self.undecided: deque[tuple[float, int]] = deque()
        self.plans: list[Plan] = []
        self._held_for: Plan | None = None
        self._held = np.empty((n, 3))
        self._held_g = np.empty(c)
        self._delta_g = np.empty(c)
        self.pool = Pool(model, live)
        # The refined method: segments waiting for their decision (R11), each recent expression's rise, and
        # the planner with its reservations.
        self.pending: list[Waiting] = []
        self.recent_rises: list[list[Rise]] = [[] for _ in range(c)]
        self.planner = Planner(model, self.pool) if self.refined else None
        self._keep_back = 2 + (int(math.ceil(self.cap)) + 2 if self.refined else 0)
        self._scratch = np.empty((n, 3))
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
        self.project = model.projection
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
        first = self.received
        out = np.empty((max(0, first + len(frames) - max(first, self.lookahead)), self.model.points, 3))
        row = 0
        for x in frames:
            self._take_in(x)
            j = self.received - 1
            if j >= self.reach:
                self._filter(j - self.reach)
            if j >= self.lookahead:
                self._emit(j - self.lookahead, out[row])
                row += 1
        return out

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
        out = np.empty((total - self.emitted, self.model.points, 3))
        for row, k in enumerate(range(self.emitted, total)):
            self._emit(k, out[row])
        return out

    def _take_in(self, x: np.ndarray) -> None:
        """Store a frame, stabilised; a missing sample holds the point's last valid one."""
        j = self.received
        stabilising = self.model.reference is not None
        if math.isfinite(x.sum()):  # a NaN or an infinity anywhere makes the sum non-finite
            if stabilising:
                np.copyto(self.last_valid, x)
        else:
            ok = np.isfinite(x).all(axis=1)
            # Unstabilised, the last frame stored holds every point's last valid sample.
            held = self.last_valid if stabilising or j == 0 else self.raw[j - 1]
            x = np.where(ok[:, None], x, held)
            self.last_valid[ok] = x[ok]
        if stabilising:
            motion = kabsch(x[None, self.ref_index], self.model.reference)
            x = stabilise(x[None], motion)[0]
            self.rotation.put(j, motion.rotation[0])
            self.centroid.put(j, motion.centroid[0])
        self.raw.put(j, x)
        self.received = j + 1

    def _filter(self, t: int) -> None:
        """``X_f(t)`` from the raw frames around it, then its graph values, classes and the newly known interval."""
        r = self.reach
        slot = self.xf.slot(t)
        if t - r >= 0 and (self.frames is None or t + r <= self.frames - 1):
            window = self.raw.block(t - r, t + r + 1)  # a view: no copy
        else:
            window = self.raw.data[reflect(np.arange(t - r, t + r + 1), self.frames) % self.raw.capacity]
        np.dot(self.taps, window.reshape(2 * r + 1, -1), out=slot.reshape(-1))
        g = self.g.slot(t)
        self.project(slot, out=g)
        values = g.tolist()
        cls = [(v > d) - (v < -d) for v, d in zip(values, self._deltas, strict=True)]  # graph.raw_classes
        # Some value sits exactly at a band's edge (rare: then the at-level rule is checked component by component).
        at_level = not self._levels.isdisjoint(values)
        self._values[t % 4], self._raw[t % 4], self._at_level[t % 4] = values, cls, at_level
        self.filtered = t + 1
        if t == 0:
            self._cls[0] = cls
            self.trackers = [SegmentTracker(d, k) for d, k in zip(self._deltas, cls, strict=True)]
        if t >= 2:
            self._cut(t - 2, final=False)

    def _tangent(self, t: int, last: int) -> np.ndarray:
        """``numpy.gradient`` of the graphs at sample ``t`` when samples ``0 .. last`` exist."""
        data, cap = self.g.data, self.g.capacity
        return gradient_at(lambda f: data[f % cap], np.array([t]), 0, last)[0]

    def _lifted(self, i: int) -> list[int]:
        """Classes of sample ``i`` after the at-level rule (``graph.lifted_classes``): a value exactly at the level
        between two samples of one signed class, on their side of zero, takes their class."""
        prev, cls, nxt = self._raw[(i - 1) % 4], self._raw[i % 4], self._raw[(i + 1) % 4]
        out = list(cls)
        for c, (v, d) in enumerate(zip(self._values[i % 4], self._deltas, strict=True)):
            p = prev[c]
            if cls[c] == 0 and abs(v) == d and p == nxt[c] and p != 0 and ((v > 0) - (v < 0) == p or d == 0.0):
                out[c] = p
        return out

    def _cut(self, i: int, final: bool) -> None:
        """Cut the interval ``[i, i + 1]`` of every graph (known once sample ``i + 2`` is, or at close)."""
        last = i + 1 if final else i + 2
        b = self._lifted(i + 1) if not final and self._at_level[(i + 1) % 4] else self._raw[(i + 1) % 4]
        self._cls[(i + 1) % 4] = b
        a = self._cls[i % 4]
        known_end = float(i + 1)
        if a != b:
            changed = [c for c, (x, y) in enumerate(zip(a, b, strict=True)) if x != y]
            g0, g1 = self.g[i], self.g[i + 1]
            coef = hermite_coefficients(g0, g1, self._tangent(i, last), self._tangent(i + 1, last))
            starts = []
            for c in changed:
                tracker = self.trackers[c]
                before = (len(tracker.closed), tracker.start)
                tracker.change(i, a[c], b[c], coef[:, c])
                for seg in tracker.closed[max(0, before[0] - 1):]:
                    if seg.start >= before[1]:
                        self._expression_from(c, seg, known_end)
                if tracker.start != before[1] and tracker.crossing and tracker.sign != 0:
                    starts.append((tracker.start, c))
                # Segments that started before the next frame to leave are never looked up again.
                while len(tracker.closed) > 1 and tracker.closed[0].start < self.emitted - self._keep_back:
                    del tracker.closed[0]
                # Open segments that may become long expressions: signed, started at a crossing.
                self.open_start[c] = tracker.start if (tracker.sign != 0 and tracker.crossing) else math.inf
            # Decisions read the starts in time order (starts of one interval come in component order).
            self.undecided.extend(sorted(starts))
            self._update_due()
        if self._due <= known_end:
            # A long segment is decided once its capped view is known: an expression or, below the amplitude
            # threshold, none (either way it is final, and never looked at again).
            for c in np.flatnonzero((self.open_start + self.cap <= known_end) & (self.expressed != self.open_start)):
                tracker = self.trackers[c]
                self._expression_from(int(c), Segment(tracker.sign, tracker.start, math.inf, True, False), known_end)
                self.expressed[c] = tracker.start
            self._update_due()
        self.segmented = i + 1

    def _update_due(self) -> None:
        waiting = self.expressed != self.open_start
        self._due = float((self.open_start[waiting] + self.cap).min()) if waiting.any() else math.inf

    def _expression_from(self, c: int, seg: Segment, known_end: float) -> None:
        """Record the expression a segment makes once its capped view is known (for Eq. 1 and the bank)."""
        if seg.sign == 0 or not seg.start_crossing or self.expressed[c] == seg.start:
            return
        pieces = self._pieces(c, seg.start, min(seg.end, seg.start + self.cap), known_end)
        x = expression_of(seg, c, pieces, float(self.model.amplitude[c]), self.model.fps, self.th, known_end)
        if x is None:
            return
        self.expressed[c] = seg.start
        self.expressions_seen += 1
        self._recent(c, self.emitted).append(x)
        rise = None
        if self.refined:
            rise = self.planner.rise(RingView(self, known_end), x)
            self.recent_rises[c].append(rise)
        if x.complete and self.pool.capacity > 0:
            face = np.empty((self.model.points, 3))
            self._sample(x.peak, face)
            face -= self.model.x0
            delay = rise.peak - x.start if rise is not None else key_pose(RingView(self, known_end), x,
                                                                           self.model.settings.refined.peak_fraction
                                                                           )[0] - x.start
            self.pool.add(x, face, delay)

    def _recent(self, c: int, k: int) -> list[Expression]:
        """Component ``c``'s recent expressions that decisions from frame ``k`` on may read (Eq. 1 participants
        peak inside a window that starts after ``k - 1``); older ones are dropped."""
        per = self.recent[c]
        while per and per[0].peak < k - 2:
            per.pop(0)
            if self.refined:
                self.recent_rises[c].pop(0)
        return per

    def _pieces(self, c: int, lo: float, hi: float, known_end: float) -> Pieces:
        """The graph's interpolant on ``[lo, hi]`` from the ring buffer, as its cubic pieces."""
        last_sample = self.filtered - 1
        first = max(0, int(math.floor(lo)) - 1, self.g.oldest + 1 if self.g.oldest > 0 else 0)
        end = min(int(known_end), int(math.ceil(hi)) + 1)
        end = max(end, first + 1)
        ext_lo, ext_hi = max(first - 1, 0), min(end + 1, last_sample)
        g_ext = self.g.block(ext_lo, ext_hi + 1)[:, c]
        # numpy.gradient over the known samples around the knots: central inside, first-order only at the
        # take's own ends (frame 0, and the last frame once closed); a horizon's newest sample is no knot.
        m = np.gradient(g_ext, edge_order=1)[first - ext_lo : end - ext_lo + 1]
        return local_pieces(g_ext[first - ext_lo : end - ext_lo + 1], m, first)

    def _last_known(self) -> int:
        """The last frame for tangents: the take's once closed; else ``filtered`` (not an end: the newest
        frame's one-sided tangent is never needed, as phi(u) <= u and u + 2 <= h (SPEC 15), and peaks lie
        before the known end)."""
        return self.frames - 1 if self.closed else self.filtered

    def _sample(self, t: float, out: np.ndarray) -> None:
        """``X_f~(t)`` into ``out`` (N, 3) from the ring buffer, as ``offline.blend.sample_take`` reads the take."""
        hermite_into(self._frames, t, 0, self._last_known(), out)

    def _frames(self, lo: int, hi: int) -> np.ndarray:
        """Filtered frames ``lo .. hi - 1`` from the ring: a view unless they wrap around its end."""
        return self.xf.block(lo, hi)

    def _graphs(self, lo: int, hi: int) -> np.ndarray:
        """Graph values of frames ``lo .. hi - 1`` (C,) each, from their ring."""
        return self.g.block(lo, hi)

    # --- decisions and output ----------------------------------------------------------------------------

    def _knowledge(self, k: int) -> Knowledge:
        if self.closed:
            return Knowledge(self.frames - 1, float(self.frames - 1), True)
        h = k + self.lookahead - self.reach
        return Knowledge(h, float(h - 1), False)

    def _decide_refined(self, k: int) -> None:
        """R8, R11: every waiting segment decided at the first frame whose horizon knows it, by the offline
        functions (``refined.watch``, then ``Planner.plan_all`` in size order)."""
        if self.plans:
            self.plans = [p for p in self.plans if p.window.end > k - 1]
        while self.undecided:
            self.pending.append(Waiting(*self.undecided.popleft()))
        if not self.pending:
            return
        known = self._knowledge(k)
        view = RingView(self, known.known_end)
        decided, waiting = [], []
        for w in self.pending:
            start, c = w.start, w.component
            seg = self._segment(c, start, known)
            if seg is None:
                continue
            w.update(view)
            if not w.may_decide(self.planner, seg, known):
                waiting.append(w)
                continue
            got = watch(self.planner, seg, c, known, view,
                        lambda c=c, start=start: self._pieces(c, start, min(start + self.cap, known.known_end),
                                                              known.known_end))
            if got is None:
                waiting.append(w)
            elif got is not False:
                decided.append(got)
        self.pending = waiting
        if not decided:
            return
        for c in range(len(self.recent)):
            self._recent(c, k)
        ctx = Context(k, view, self.recent_rises, self.pool.current(), self._sample)
        for out in self.planner.plan_all(decided, ctx):
            if not isinstance(out, dict):
                self.plans.append(out)
                self.events.append(PlanEvent(k, out))

    def _decide(self, k: int) -> None:
        """SPEC 16: triggers starting in ``(k - 1, k]``, then Eq. 1-3 and the gain, by the offline functions."""
        if self.refined:
            self._decide_refined(k)
            return
        if self.plans:
            self.plans = [p for p in self.plans if p.window.end > k - 1]
        if not self.undecided or trigger_frame(self.undecided[0][0]) > k:
            return
        group = []
        while self.undecided and trigger_frame(self.undecided[0][0]) <= k:
            start, c = self.undecided.popleft()
            if trigger_frame(start) == k:
                group.append((start, c))
        if not group:
            return
        for c in range(len(self.recent)):
            self._recent(c, k)
        known = self._knowledge(k)
        typical = self.pool.typical()
        triggers = []
        for start, c in sorted(group):
            seg = self._segment(c, start, known)
            if seg is None:
                continue
            pieces = self._pieces(c, start, min(start + self.cap, known.known_end), known.known_end)
            x = expression_at(seg, c, pieces, float(self.model.amplitude[c]), self.model.fps, self.th, known,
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

    def _emit(self, k: int, out: np.ndarray) -> None:
        """Output frame ``k`` into ``out``: decided, blended, mapped back to the head's motion."""
        self._decide(k)
        if self.refined:
            self._emit_refined(k, out)
        else:
            self._emit_paper(k, out)
        if self.model.reference is not None:
            motion = RigidMotion(self.rotation[k][None], self.centroid[k][None], self.ref_centroid)
            out[...] = unstabilise(out[None], motion)[0]
        self.emitted = k + 1

    def _emit_refined(self, k: int, out: np.ndarray) -> None:
        for p in self.plans:
            if p.window.onset <= k <= p.window.peak:
                release_frame(self._sample, self.xf[k], p.window, p.displacement, p.support, p.weight, k, out,
                              self._scratch)
                self.components.append(self.project(out))
                return
        np.copyto(out, self.xf[k])
        self.components.append(self.g[k].copy())

    def _emit_paper(self, k: int, out: np.ndarray) -> None:
        for p in self.plans:
            if p.window.start <= k < p.window.end:
                held, g_held, g_delta = self._held_pose(p)
                phi, f = blend_frame(self._sample, held, p.window, p.displacement, k, out)
                # G is linear in the pose: the output's graph values from the graphs', not another projection.
                if phi == p.window.start:
                    g = g_delta * f + g_held
                else:
                    g = np.empty_like(g_held)
                    hermite_into(self._graphs, phi, 0, self._last_known(), g)
                self.components.append(g)
                break
        else:
            np.copyto(out, self.xf[k])
            self.components.append(self.g[k].copy())

    def _held_pose(self, plan: Plan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``X_f~(s)`` of a plan's window (``phi = s`` over ``[s, a]``), its graph values and ``G(Delta)``,
        read once per plan."""
        if self._held_for is not plan:
            self._sample(plan.window.start, self._held)
            hermite_into(self._graphs, plan.window.start, 0, self._last_known(), self._held_g)
            self._delta_g = self.pool.graph_values(plan.source)
            self._held_for = plan
        return self._held, self._held_g, self._delta_g
