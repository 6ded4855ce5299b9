"""An expression seen on its own component: its key pose, its onset at rest, its size (R1, R2, R10, R11).

Every rule reads the graphs through a ``GraphView`` (samples and ``numpy.gradient`` speeds up to what is known),
so offline (whole arrays) and the stream (its ring buffers) compute the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np

from offline.graph.pieces import gradient
from offline.graph.segments import Expression, Segment

if TYPE_CHECKING:
    from offline.horizon import Knowledge
    from offline.refined import Planner


class GraphView(Protocol):
    """The graphs as far as they are known: samples and speeds ``|numpy.gradient(G_c)|`` at integer frames.

    ``known_end`` is the last sample whose tangent is known (``h - 1``; the last frame once the take ended).
    """

    known_end: float

    def samples(self, c: int, lo: int, hi: int) -> np.ndarray:
        """``G_c`` at frames ``lo .. hi`` (inclusive)."""

    def value(self, c: int, f: int) -> float:
        """``G_c`` at frame ``f``."""

    def speeds(self, c: int, lo: int, hi: int) -> np.ndarray:
        """``|numpy.gradient(G_c)|`` at frames ``lo .. hi`` (inclusive, ``hi <= known_end``)."""


class ArrayView:
    """A ``GraphView`` over whole graphs (offline): ``graphs`` (T, C) and their gradient, read up to ``known_end``."""

    def __init__(self, graphs: np.ndarray, known_end: float | None = None, speed: np.ndarray | None = None):
        self.graphs = graphs
        self.speed = np.abs(np.gradient(graphs, axis=0, edge_order=1)) if speed is None else speed
        self.known_end = float(graphs.shape[0] - 1) if known_end is None else float(known_end)

    def at(self, known_end: float) -> ArrayView:
        return ArrayView(self.graphs, known_end, self.speed)

    def samples(self, c: int, lo: int, hi: int) -> np.ndarray:
        return self.graphs[lo : hi + 1, c]

    def value(self, c: int, f: int) -> float:
        return float(self.graphs[f, c])

    def speeds(self, c: int, lo: int, hi: int) -> np.ndarray:
        return self.speed[lo : hi + 1, c]


@dataclass(frozen=True)
class Rise:
    """An expression seen on its own component (R1, R10, R11).

    Attributes
    ----------
    expression : Expression
        Step 7's expression (``peak`` is ``t^``, the capped view's extremum).
    peak, value : float
        ``t_p`` and ``G_c(t_p)``: the first sample at ``peak_fraction`` of ``|G(t^)|`` (else ``t^``).
    onset : int | None
        ``o_0``, R2's onset with no planned window (None when there is none).
    onset_value : float
        ``G_c(o_0)`` (nan without an onset).
    size : float
        ``|G_c(t_p) - G_c(o_0)| * |points(c)|``; for a swing out of the opposite expression (``o_0`` beyond the
        neutral band on the other side), ``(|G_c(t_p)| + delta) * |points(c)|``.
    eligible : bool
        R1: enough points, an onset, and a rise ``t_p - o_0`` of at least ``min_rise_s``, or a fast one.
    known : bool
        ``t^`` is known (its capped view lies in the known frames); else ``t_p`` is estimated (R8).
    mirror_time : float
        Where the counter-pose reads the expression's extreme: ``t_p``, or the known sample with the largest
        ``|G_c|`` when ``t_p`` is estimated.
    fast : bool
        Eligible, with a known key pose, and covering its rise at its fastest speed in less than ``retime_min_s``:
        its wind-up comes before its onset.
        A rise shorter than ``min_rise_s`` is eligible when it lasts ``fast_rise_s`` and holds (`holds`).
    predicted : bool
        Decided live on its first frames, before its graph reached the trigger level (S5): its plan is
        aborted when the rise stops short.
    """

    expression: Expression
    peak: float
    value: float
    onset: int | None
    onset_value: float
    size: float
    eligible: bool
    known: bool = True
    mirror_time: float = math.nan
    fast: bool = False
    predicted: bool = False

    @property
    def component(self) -> int:
        return self.expression.component

    def extreme_from(self, o: float) -> float:
        """Where the counter-pose reads the expression's extreme for a window from ``o``: ``t_p``, or, estimated,
        ``mirror_time`` but never before ``o`` (at or after the decision frame, so the stream still holds it: a
        top seen before it, on a rise decided late, can be older than the frames the stream keeps)."""
        return self.peak if self.known else max(self.mirror_time, float(o))

    @property
    def start(self) -> float:
        return self.expression.start


def key_pose(view: GraphView, x: Expression, rf) -> tuple[float, float]:
    """``(t_p, G(t_p))`` (R10): the first sample ``f`` in ``[ceil(s), floor(t^)]`` with
    ``sign(G(t^)) G(f) >= peak_fraction |G(t^)|``, or, when earlier, the first local maximum there reaching
    ``hump_fraction |G(t^)|`` after which the graph falls back by ``hump_drop`` of its own value before ``t^``
    (an expression that arrives, relaxes and rises again without returning to rest is keyed on its first
    arrival, so that the release does not hold the first back until the second); ``t^`` itself when there is
    none. ``rf`` is the model's `Refinements`."""
    lo, hi = math.ceil(x.start), math.floor(x.peak)
    if hi >= lo:
        g = math.copysign(1.0, x.value) * view.samples(x.component, lo, hi)
        top = abs(x.value)
        hit = (g >= rf.peak_fraction * top).nonzero()[0]
        first = int(hit[0]) if hit.size else None
        if rf.hump_fraction < rf.peak_fraction and g.size >= 3:
            # The least value still to come after each sample, and the samples that are local maxima.
            after = np.minimum.accumulate(g[::-1])[::-1]
            later = np.append(after[1:], np.inf)
            top_here = np.zeros(g.size, dtype=bool)
            top_here[1:-1] = (g[1:-1] >= g[:-2]) & (g[1:-1] >= g[2:])
            hump = (top_here & (g >= rf.hump_fraction * top) & (later <= (1.0 - rf.hump_drop) * g)).nonzero()[0]
            if hump.size and (first is None or hump[0] < first):
                first = int(hump[0])
        knee = _knee(g, top, rf.knee_ratio)
        if knee is not None and (first is None or knee < first):
            first = knee
        if first is not None:
            return float(lo + first), float(math.copysign(1.0, x.value) * g[first])
    return x.peak, x.value


def whole_rise(view: GraphView, x: Expression, rf) -> tuple[float, float]:
    """``(t, G(t))`` of R10's key pose without S1's knee: where the whole rise the eye sees ends (R6 sizes the
    wind-up by it; `key_pose` itself when there is no knee)."""
    return key_pose(view, x, replace(rf, knee_ratio=0.0)) if rf.knee_ratio > 0 else key_pose(view, x, rf)


def whole_rise_peak(view: GraphView, x: Expression, rf) -> float:
    """R10's key pose without S1's knee (`whole_rise`): the bank keeps it (``rise_peak``) for the key-pose delays a
    live decision predicts a rise's top and end from (S5, R8): those estimate the whole rise, not where it arrives."""
    return whole_rise(view, x, rf)[0]


def _knee(g: np.ndarray, top: float, ratio: float) -> int | None:
    """S1's knee on ``g``, the expression's samples from ``ceil(s)`` to ``floor(t^)`` times its sign: the first
    sample after the half rise (half-way from ``g[0]`` to ``top``) whose speed towards the expression
    (``numpy.gradient`` over these samples) is under ``ratio`` of its fastest there, or None (also for ``ratio``
    0). A fall inside the segment (an earlier action relaxing) is no speed of this rise."""
    if ratio <= 0.0 or g.size < 3:
        return None
    half = (g >= g[0] + 0.5 * (top - g[0])).nonzero()[0]
    if not half.size:
        return None
    speed = gradient(g)  # numpy.gradient's, written out
    fastest = float(speed.max())
    if not fastest > 0.0:  # no motion towards the expression: no rise to arrive
        return None
    slow = (speed[half[0] + 1 :] < ratio * fastest).nonzero()[0]
    return int(half[0] + 1 + slow[0]) if slow.size else None


def onset(
    view: GraphView, c: int, start: float, peak: float, delta: float, fps: float, rf, after: float = -math.inf
) -> int | None:
    """R2's onset ``o`` of a rise starting at ``start`` (``s``) towards ``peak`` (``t_p``), or None.

    The latest sample ``f <= floor(s)`` moving at most ``onset_speed`` times the rise's fastest, searched back
    to ``lo``: the largest of 0, ``s - onset_max_s * fps``, ``after`` (the first sample after a reservation) and
    one after the last sample before ``s`` outside the neutral band ``delta``. None qualifying: the slowest
    sample there (ties: latest); no sample there: None.

    A swing comes from the other side of the band (that last sample outside it has the opposite sign) without
    resting in between (no sample of the run inside the band is slow enough, or there is none): its onset is the
    turning point on the other side, the latest slow sample back to the first three terms of ``lo``, or, with none
    slow enough there, the slowest (ties: latest) when it moves at most ``moving_ratio`` of the fastest; else the
    rule above (None when the run inside the band is empty).
    """
    known = view.known_end
    hi = math.floor(start)
    lo = max(0.0, start - rf.onset_max_s * fps, after)
    base = first = math.ceil(lo)
    other_side = False
    if first <= hi:
        before = view.samples(c, first, math.ceil(start) - 1) if math.ceil(start) - 1 >= first else np.empty(0)
        outside = (np.abs(before) > delta).nonzero()[0]
        if outside.size:
            last = first + int(outside[-1])
            rising = view.value(c, min(math.ceil(start), math.floor(known)))
            other_side = math.copysign(1.0, float(before[outside[-1]])) != math.copysign(1.0, rising)
            first = last + 1
    if first > hi and not other_side:
        return None
    top = math.floor(min(peak, known))
    lo_v = math.ceil(start)
    if top >= lo_v:
        v_max = float(view.speeds(c, lo_v, top).max())
    else:
        near = min(math.floor(peak + 0.5), math.floor(known))
        v_max = float(view.speeds(c, near, near)[0])
    if first <= hi:
        slow = (view.speeds(c, first, hi) <= rf.onset_speed * v_max).nonzero()[0]
        if slow.size:
            return first + int(slow[-1])
    if other_side and base <= hi:
        v = view.speeds(c, base, hi)
        slow = (v <= rf.onset_speed * v_max).nonzero()[0]
        if slow.size:
            return base + int(slow[-1])
        # None slow enough since the search began: the swing's turning point is the slowest sample there, when
        # it does not move by R10's test (a swing that leaves the other side slowly and is fastest late would
        # otherwise have no onset, or one at its crossing, already moving).
        if v.min() <= rf.moving_ratio * v_max:
            least = (v == v.min()).nonzero()[0]
            return base + int(least[-1])
    if first > hi:
        return None
    v = view.speeds(c, first, hi)
    least = (v == v.min()).nonzero()[0]
    return first + int(least[-1])


def is_swing(g_o: float, value: float, delta: float) -> bool:
    """Whether a rise from ``G(o) = g_o`` to `value` is a swing: it leaves the opposite expression, beyond the
    neutral band ``delta`` on the other side."""
    return abs(g_o) > delta and math.copysign(1.0, g_o) != math.copysign(1.0, value)


def rise_of(
    view: GraphView,
    x: Expression,
    delta: float,
    points: int,
    fps: float,
    rf,
    estimate: tuple[float, float, float] | None = None,
    holding: bool = False,
) -> Rise:
    """An expression's ``Rise``: its key pose, its onset ``o_0`` (no reservation), size and eligibility.

    ``estimate`` is ``(t_p, G(t_p), mirror_time)`` for a trigger whose ``t^`` is not known yet (R8, R11). Its hold
    (R1, for a rise shorter than ``min_rise_s``) cannot be seen yet: ``holding`` stands in for it (the calibration's
    rises of its kind hold, `offline.refined.holding_kinds`).
    """
    if estimate is None:
        t_p, value = key_pose(view, x, rf)
        mirror = t_p
    else:
        t_p, value, mirror = estimate
    o = onset(view, x.component, x.start, t_p, delta, fps, rf)
    if o is None:
        return Rise(x, t_p, value, None, math.nan, 0.0, False, estimate is None, mirror)
    g_o = view.value(x.component, o)
    # A swing's size counts from the far edge of the neutral band: the opposite expression it leaves is not part
    # of the action (it already moves against it), so a swing ranks by what it adds beyond rest.
    swing = is_swing(g_o, value, delta)
    size = (abs(value) + delta if swing else abs(value - g_o)) * points
    eligible = False
    if points >= rf.min_trigger_points:
        eligible = t_p - o >= rf.min_rise_s * fps
        if not eligible and t_p - o >= rf.fast_rise_s * fps:
            eligible = holds(view, x, t_p, value, g_o, fps, rf) if estimate is None else holding
    fast = False
    if eligible and estimate is None:
        # How long the rise would take at its fastest: its slow start and slow arrival do not make it slow.
        top = math.floor(min(t_p, view.known_end))
        v_max = float(view.speeds(x.component, o, top).max()) if top >= o else 0.0
        fast = v_max * rf.retime_min_s * fps > abs(value - g_o)
    return Rise(x, t_p, value, o, g_o, size, bool(eligible), estimate is None, mirror, bool(fast))


def holds(view: GraphView, x: Expression, t_p: float, value: float, g_o: float, fps: float, rf) -> bool:
    """Whether a fast rise's expression holds: from its key pose ``t_p`` for ``fast_hold_s``, every sample of the
    graph stays beyond half the rise from ``G(o)`` (a blink closes and opens again sooner). Only the expression's
    capped view is read, so every horizon that knows the expression gives the same answer."""
    lo, hi = math.ceil(t_p), math.floor(t_p + rf.fast_hold_s * fps)
    if hi > math.floor(x.start + x.duration) or hi > view.known_end:
        return False
    rise = value - g_o
    g = math.copysign(1.0, rise) * (view.samples(x.component, lo, hi) - g_o)
    return bool((g >= 0.5 * abs(rise)).all())


def estimated_rise(
    view: GraphView,
    seg: Segment,
    x: Expression,
    horizon: int,
    delays: dict,
    peaks: dict,
    cap: float,
    delta: float,
    points: int,
    fps: float,
    rf,
    level: float = 0.0,
    holding: frozenset[tuple[int, int]] = frozenset(),
) -> Rise:
    """R8 / R11 for a trigger whose capped view is not known yet: ``t_p = s + max(the pool's median peak
    delay, h - s)`` (at most the cap; the cap when the pool has none) and ``|G(t_p)|`` the largest of the
    largest ``|G|`` seen so far, ``peak_fraction`` of the pool's median ``|G(t^)|`` of that component and sign (a
    rise just begun is sized like the ones before it) and the trigger ``level`` (a trigger reaches it, whatever
    the smaller expressions of its kind in the bank); ``t_p`` then comes sooner where the rise, going on at
    its last speed, covers what is left of that size sooner (R1 still judges it by the bank's delay; a fast one of a
    kind in ``holding``, whose rises hold in the calibration, is eligible as one that holds). A rise already
    past its top, the known samples fallen back by ``hump_drop`` of it (a blink, a twitch), has its key pose there
    instead (R10's hump), so R1's shortest rise judges it. ``x`` may be a stand-in carrying only the component and
    start (eligibility reads nothing else)."""
    c = x.component
    s = seg.start
    t_p = s + min(cap, max(delays.get((c, seg.sign), cap), horizon - s))
    lo, hi = math.ceil(s), math.floor(view.known_end)
    g = view.samples(c, lo, hi)
    i = int(np.argmax(np.abs(g)))
    if i < g.size - 1 and abs(float(g[-1])) <= (1.0 - rf.hump_drop) * abs(float(g[i])):
        # Already past its top and falling back (a blink, a twitch): its key pose is R10's, the first known
        # sample at peak_fraction of that top.
        f = int((np.abs(g[: i + 1]) >= rf.peak_fraction * abs(float(g[i]))).nonzero()[0][0])
        return rise_of(view, x, delta, points, fps, rf, (float(lo + f), float(g[f]), float(lo + i)))
    value = seg.sign * max(abs(float(g[i])), rf.peak_fraction * peaks.get((c, seg.sign), 0.0), level)
    # A fast rise of a kind that holds in the calibration: R1's hold cannot be seen on its first frames.
    r = rise_of(view, x, delta, points, fps, rf, (t_p, value, float(lo + i)), (c, seg.sign) in holding)
    if g.size >= 2:
        # Where the rise arrives, going on at its last speed over what is left of its estimated size, when that
        # is sooner (S1: the bank's median delay is that of whole rises, and a fast one arrives long before it).
        # R1 has judged the rise on the bank's delay: the arrival keys its window and reservation only.
        # One rising past its estimated size arrives a frame on at least (not at the bank's delay).
        speed = seg.sign * float(g[-1] - g[-2])
        if speed > 0.0:
            left = max(abs(value) - seg.sign * float(g[-1]), speed)
            if hi + left / speed < r.peak:
                r = replace(r, peak=hi + left / speed)
    return r


def point_counts(model) -> np.ndarray:
    """``|points(c)|`` of R1's size, per component (C,): its points but the stabilisation's references (R5 never
    moves them, so a component of references alone never triggers); for a blendshape model 1, a region being one
    point (B1 says its channel count, which let the mouth's 23 channels rank every jaw opening, blink and brow
    raise under R1's size floor, while ``G = u . D_r`` already grows with the channels that move)."""
    if model.upper is not None:
        return np.ones(model.components, dtype=np.int64)
    counts = np.bincount(model.label[model.label >= 0], minlength=model.components)
    refs = model.label[model.reference_index]
    return counts - np.bincount(refs[refs >= 0], minlength=model.components)


def largest_size(model, graphs: np.ndarray, expressions: list[list[Expression]]) -> float:
    """The largest size of an eligible trigger of an analysed take (the model's ``size_scale``, R1)."""
    view = ArrayView(graphs)
    rf, th = model.settings.refined, model.settings.thresholds
    sizes = point_counts(model)
    best = 0.0
    for per in expressions:
        for x in per:
            c = x.component
            if abs(x.value) < th.trigger_ratio * model.amplitude[c]:
                continue
            r = rise_of(view, x, th.neutral_band * float(model.amplitude[c]), int(sizes[c]), model.fps, rf)
            if r.eligible:
                best = max(best, r.size)
    return best


class Waiting:
    """A signed segment that started at a crossing and waits for its decision (R11), with the largest ``|G|``
    seen on it so far (kept up to date one sample at a time, so a segment far below the trigger level costs a
    comparison a frame)."""

    __slots__ = ("start", "component", "seen", "upto", "last", "before")
    DEFAULTS = {"last": 0.0, "before": 0.0}  # what a state saved before they existed lacks

    def __init__(self, start: float, component: int):
        self.start = start
        self.component = component
        self.seen = 0.0
        self.upto = math.ceil(start) - 1
        self.last = self.before = 0.0  # G at ``upto`` and the sample before it

    def update(self, view: GraphView) -> None:
        hi = math.floor(view.known_end)
        if hi == self.upto + 1:  # the usual case: one new sample
            self.before, self.last = view.value(self.component, hi - 1), view.value(self.component, hi)
            self.seen = max(self.seen, abs(self.last))
            self.upto = hi
        elif hi > self.upto:
            g = view.samples(self.component, self.upto + 1, hi)
            self.seen = max(self.seen, float(np.abs(g).max()))
            self.before, self.last = view.value(self.component, hi - 1), float(g[-1])
            self.upto = hi

    def may_decide(self, planner: Planner, seg: Segment, known: Knowledge) -> bool:
        """False when `offline.refined_live.watch` would return None for certain: the segment's capped view is
        not known yet, and it has not lasted ``min_frames``, or has neither reached the trigger level by the
        horizon (``confirm_share`` of it, where S5 predicts, once it has lasted the wait) nor is predicted to
        (`predicted_top`)."""
        th = planner.st.thresholds
        c = self.component
        if (
            known.ended
            or seg.end <= known.known_end
            or seg.start + th.max_expression_s * planner.fps <= known.known_end
        ):
            return True
        d = known.known_end - seg.start
        if d < planner.predict_frames:
            return False
        level = th.trigger_ratio * float(planner.model.amplitude[c])
        share = planner.rf.confirm_share if planner.predicting else 1.0
        if d >= planner.wait_frames and self.seen >= share * level:
            top = self.seen  # a visible action (S5's confirmation), decided as a predicted one is kept
        else:
            top = predicted_top(planner, seg, c, known.known_end, self) / planner.rf.predict_margin
            if top < level:
                return False
        # The onset lies in the neutral band, so the estimated size is at most (value + delta) * points, the value
        # being `estimated_rise`'s: the largest seen, the bank's typical peak or the level, whichever is largest.
        typical = planner.rf.peak_fraction * planner.pool.peaks().get((c, seg.sign), 0.0)
        value = max(top, self.seen, typical, level)
        return (value + float(planner.delta[c])) * int(planner.sizes[c]) >= planner.size_floor


PREDICT_SHARE = 1.0  # S5: the share of its speed now times the time to its key pose that a rise still covers
PREDICT_FLOOR = 0.5  # S5: a rise is predicted once its |G| is at least this share of the trigger level


def predicted_top(planner: Planner, seg: Segment, c: int, known_end: float, view: GraphView | Waiting) -> float:
    """S5: how far a rise on its first frames will go, ``|G|`` now plus `PREDICT_SHARE` of what its speed now would
    cover until the bank's median key-pose delay of its component and sign, or 0 when it is not rising, is not yet
    at `PREDICT_FLOOR` of the trigger level, has no rises of its kind in the bank, is past that delay or prediction
    is off (``Planner.predicting``). A rise is predicted when this reaches ``predict_margin`` times the trigger
    level. The floor is what tells a twitch from an action on its first frames: over the live plans of 50 real
    Live Link Face and marker takes, 38 of the 55 wind-ups aborted were decided under half the level, 49 of the 446
    kept. ``view`` is the graph, or a `Waiting` that read the last two samples."""
    if not planner.predicting:
        return 0.0
    delay = planner.pool.delays().get((c, seg.sign))
    hi = math.floor(known_end)
    if delay is None or hi < math.ceil(seg.start) or known_end - seg.start >= delay:
        return 0.0
    if isinstance(view, Waiting):
        g1, g0 = view.last, view.before
    else:
        g1, g0 = view.value(c, hi), view.value(c, hi - 1)
    g1, speed = seg.sign * g1, seg.sign * (g1 - g0)
    level = planner.st.thresholds.trigger_ratio * float(planner.model.amplitude[c])
    if speed <= 0.0 or g1 < PREDICT_FLOOR * level:
        return 0.0
    return g1 + PREDICT_SHARE * speed * (delay - (known_end - seg.start))
