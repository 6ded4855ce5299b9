"""The refined method's decisions for one trigger (docs/methods.md, R1-R11; SPEC "Refined method").

It keeps steps 1-8, 10 and 11 of the paper and changes 9 and 12. Per trigger, in R11's order (``plan_trigger``):
R1's eligibility, R2's onset and R8's late test (``onset_of``), R3's reservation and participants
(``participants``), R10's moving test (``without_moving``), Eq. 1-3, then the trigger's ``Facts`` (``facts_of``)
and its source, direction, gain and counter-pose (R4, R6, R10, in ``offline.refined_source``). ``Planner`` holds
what they share: the model's settings, R5's falloff and the reservations made so far. Offline and the stream call
these same functions on their own ``GraphView``; an expression's own facts are in ``offline.rise``, the decision
at a finite horizon in ``offline.refined_live``, the blend in ``offline.blend.release``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from offline.blend.release import Release
from offline.blend.sampling import Sampler
from offline.falloff import Falloff, point_spacing
from offline.graph.pieces import TIE
from offline.graph.segments import Expression, Segment
from offline.model import Model
from offline.pool import Pool
from offline.refined_source import Facts, source_of
from offline.regions import WeightBounds
from offline.rise import (
    GraphView,
    Rise,
    Waiting,
    estimated_rise,
    is_swing,
    onset,
    point_counts,
    rise_of,
    whole_rise,
)
from offline.search import Candidate, Choice, Trigger, choose, explicit_trigger, trigger_order


@dataclass
class RefinedPlan:
    """One planned target of the refined method.

    ``source`` is the pool's candidate, or None for the counter-pose (``mirror``); ``displacement`` is
    ``Delta`` (N, 3); ``support`` and ``weight`` are R5's points with ``w > 0`` and their weights.
    """

    trigger: Trigger
    rise: Rise
    choice: Choice
    window: Release
    source: Candidate | None
    displacement: np.ndarray
    support: np.ndarray
    weight: np.ndarray
    bound: str
    decided_at: int
    participants: list[int]
    source_graph: np.ndarray = field(repr=False)  # G(Delta) (C,)
    rise_amplitude: float = math.nan  # G_c(t_p) - G_c(o), signed
    owner: int = -1  # the component whose candidate is the source (the trigger's for the counter-pose)
    reach: float = math.nan  # the wind-up's depth on the trigger's graph (after B2's clipping for weights)
    watch: Waiting | None = None  # a predicted trigger's graph, followed until it reaches the trigger level (S5)
    aborted: int | None = None  # the output frame whose decisions aborted the wind-up (S5)

    @property
    def source_kind(self) -> str:
        return "pool" if self.source is not None else "mirror"

    @property
    def source_frame(self) -> float | None:
        return None if self.source is None else self.source.peak

    @property
    def winner(self) -> int:
        """The component whose candidate gave the source: the vote's winner, or the trigger's own when R4 fell
        back to it; the trigger's for the counter-pose."""
        return self.owner


@dataclass
class Context:
    """What one decision reads: the graphs so far, the known expressions of every component with their
    rises, the pool's candidates, and ``sample(t, out)`` for ``X_f~``."""

    k: int
    view: GraphView
    others: list[list[Rise]]
    candidates: list[Candidate]
    sample: Sampler


def size_order(rises: list[Rise], amplitude: np.ndarray) -> list[Rise]:
    """Largest ``size`` first (ties within 1e-9 relative), then step 9's order (R10)."""
    by_start = {
        id(t.expression): i for i, t in enumerate(trigger_order([Trigger(r.expression) for r in rises], amplitude))
    }
    rest = sorted(rises, key=lambda r: by_start[id(r.expression)])
    out = []
    while rest:
        best = max(r.size for r in rest)
        pick = next(r for r in rest if r.size >= best - TIE * best)
        out.append(pick)
        rest.remove(pick)
    return out


Reservation = tuple[float, float, tuple[int, ...]]  # R3's [o, t_p + hold] and the participants whose points it holds


def holding_kinds(model: Model) -> frozenset[tuple[int, int]]:
    """S5: the (component, sign) whose fast rises are actions in the calibration take: of its expressions there
    that reach the trigger level and rise in less than R1's shortest rise, at least `HOLDING_SHARE` hold after
    their key pose (`Bank.held`). A live decision sees a rise's first frames only, never whether it holds; the
    calibration tells a mouth that opens fast and stays open from a blink."""
    b, rf = model.bank, model.settings.refined
    level = model.settings.thresholds.trigger_ratio * model.amplitude
    fast = (b.rise_peak - b.start < rf.min_rise_s * model.fps) & (np.abs(b.value) >= level[b.component])
    kinds: dict[tuple[int, int], list[bool]] = {}
    for i in fast.nonzero()[0]:
        kinds.setdefault((int(b.component[i]), int(b.sign[i])), []).append(bool(b.held[i]))
    return frozenset(k for k, held in kinds.items() if sum(held) >= HOLDING_SHARE * len(held))


HOLDING_SHARE = 2 / 3  # S5: a kind of fast rise is an action when at least this share of the calibration's hold


def footprints_touch(falloff: Falloff, components: int) -> np.ndarray:
    """``(C, C)`` bool: whether the R5 supports of two components alone meet (a target of participants ``P`` holds
    the points of ``P``'s supports, their union). For a blendshape model (no falloff, B1) two regions never do;
    for points the falloff's reach decides."""
    masks = np.zeros((components, falloff.label.shape[0]), dtype=bool)
    for c in range(components):
        masks[c, falloff.weights([c])[0]] = True
    return (masks.astype(np.int64) @ masks.T.astype(np.int64)) > 0


class Planner:
    """R2-R11 for the triggers decided at one output frame, with the reservations made so far.

    One planner serves a whole take (offline) or stream; ``reserved`` are the closed ``[o, t_p + hold]`` of the
    targets planned with their participants, of which two whose points meet never intersect (``plan_all`` adds to
    them and forgets the ones no decision can meet).
    """

    def __init__(self, model: Model, pool: Pool, lookahead: int | None = None):
        self.model = model
        self.pool = pool
        self.st = model.settings
        self.rf = model.settings.refined
        self.fps = model.fps
        self.delta = model.settings.thresholds.neutral_band * model.amplitude
        self.level = model.settings.thresholds.trigger_ratio * model.amplitude
        self.sizes = point_counts(model)
        self.reserved: list[Reservation] = []
        self.forgotten = -math.inf  # the largest end of the reservations no decision can meet any more
        self.bounds = WeightBounds.of(model)  # a blendshape model (B1-B2), else None
        self.spacing = 0.0 if self.bounds is not None else point_spacing(model.x0, model.analysed)  # B1: no falloff
        self.falloff = Falloff(
            model.x0,
            model.analysed,
            model.label,
            model.components,
            self.spacing,
            self.rf.falloff,
            model.reference_index,
        )
        self.touch = footprints_touch(self.falloff, model.components)
        self.check_model(model)
        self.size_floor = self.rf.min_size_ratio * model.size_scale if math.isfinite(model.size_scale) else 0.0
        self.holding = holding_kinds(model)
        # A rise still under way is decided once it has lasted R1's shortest rise (at most what the lookahead sees
        # past a segment's start by the frame it starts at): one over sooner (a blink, a twitch) is then decided
        # on its own peak, not on the bank's estimate, and is ineligible.
        wait = self.rf.min_rise_s * self.fps
        if lookahead is not None:
            wait = min(wait, lookahead - model.settings.filter.reach - 1.0)
        self.wait_frames = max(self.st.thresholds.min_frames, wait)
        # S5: where the lookahead cannot see R1's shortest rise past a crossing, a rise whose speed predicts the
        # trigger level is decided from this many frames past it (followed, and aborted when it stops short). A
        # longer lookahead waits: its decisions come in time, and early ones only take the time of larger ones.
        self.predicting = self.rf.predict_rises and wait < self.rf.min_rise_s * self.fps
        self.predict_frames = min(PREDICT_FRAMES, self.wait_frames) if self.predicting else self.wait_frames

    @staticmethod
    def check_model(model: Model) -> None:
        """Raise ValueError when a model cannot run the refined method (saved before it existed)."""
        if not math.isfinite(model.a_max):
            raise ValueError(
                "the model has no largest acceleration (it was saved before the refined method): "
                "calibrate it again, or use --method paper"
            )

    def rise(self, view: GraphView, x: Expression) -> Rise:
        c = x.component
        return rise_of(view, x, float(self.delta[c]), int(self.sizes[c]), self.fps, self.rf)

    def estimated(self, view: GraphView, seg: Segment, x: Expression, horizon: int) -> Rise:
        c = x.component
        cap = self.st.thresholds.max_expression_s * self.fps
        return estimated_rise(
            view,
            seg,
            x,
            horizon,
            self.pool.delays(),
            self.pool.peaks(),
            cap,
            float(self.delta[c]),
            int(self.sizes[c]),
            self.fps,
            self.rf,
            float(self.level[c]),
            self.holding,
        )

    def triggers(self, trig: Rise) -> bool:
        """R1 for a trigger: eligible, and at least ``min_size_ratio`` of the calibration's largest size."""
        return trig.eligible and trig.size >= self.size_floor

    def hold_end(self, t_p: float) -> float:
        """The end of R3's reservation of a target keyed at ``t_p``: ``t_p + hold`` (``live_hold_s`` where S5
        predicts)."""
        return t_p + (self.rf.live_hold_s if self.predicting else self.rf.hold_s) * self.fps

    def shares_points(self, parts: tuple[int, ...], components: tuple[int, ...]) -> bool:
        """Whether a target of participants ``parts`` moves a point (a channel) that ``components`` would move:
        their R5 supports meet."""
        return any(self.touch[p, q] for p in parts for q in components)

    def meets_reservation(self, o: float, t_p: float, components: tuple[int, ...] | None = None) -> bool:
        """R3: whether ``[o, t_p + hold]`` meets a planned target's reservation whose points ``components`` would
        move too (None: any reservation)."""
        hold_end = self.hold_end(t_p)
        return any(
            o <= hi and lo <= hold_end and (components is None or self.shares_points(parts, components))
            for lo, hi, parts in self.reserved
        )

    def reserve(self, plan: RefinedPlan) -> None:
        """R3: a planned target reserves ``[o, t_p + hold]`` of the points its participants move (``t_p`` or its
        release's end when later, `hold_of`)."""
        last = max(plan.rise.peak, plan.window.peak)
        self.reserved.append((plan.window.onset, self.hold_end(last), tuple(plan.participants)))

    def fade_room(self, plan: RefinedPlan) -> float:
        """Where an aborted window's fade may end at the latest: past its R3 reservation, up to a frame before the
        next reservation's onset on its points (no point is blended twice at a frame)."""
        parts = tuple(plan.participants)
        later = min(
            (lo for lo, _, q in self.reserved if lo > plan.window.onset and self.shares_points(q, parts)),
            default=math.inf,
        )
        return max(self.hold_end(max(plan.rise.peak, plan.window.peak)), later - 1.0)

    def settle(self, plan: RefinedPlan) -> None:
        """An aborted window reserves to its fade's end and no further (`fade_room` bounds it): its rise stopped
        short, so there is no key pose to hold, and the time after the fade is free for the next action."""
        onset, last, parts = plan.window.onset, plan.window.last, tuple(plan.participants)
        self.reserved = [(lo, last if lo == onset and q == parts else hi, q) for lo, hi, q in self.reserved]

    def forget(self, k: int) -> None:
        """Drop the reservations that end before output frame ``k`` minus a capped view and R2's search: no later
        window can meet them (windows start at ``k`` or later), and their largest end, R2's bound, is kept."""
        th, rf = self.st.thresholds, self.rf
        old = k - (th.max_expression_s + rf.onset_max_s) * self.fps - 2.0
        if self.reserved and min(r[1] for r in self.reserved) < old:
            gone = [r for r in self.reserved if r[1] < old]
            self.forgotten = max(self.forgotten, max(r[1] for r in gone))
            self.reserved = [r for r in self.reserved if r[1] >= old]

    def plan_all(self, rises: list[Rise], ctx: Context, frame: float | None = None) -> list[RefinedPlan | dict]:
        """Plan the triggers decided at ``ctx.k`` in size order; a skipped one gives ``{trigger, reason}``.
        ``frame`` is the explicit frame that chose them, if any."""
        self.forget(ctx.k)
        out: list[RefinedPlan | dict] = []
        for r in size_order(rises, self.model.amplitude):
            got = self.plan(r, ctx)
            if isinstance(got, str):
                out.append({"frame": frame, "trigger": describe(r), "reason": got})
            else:
                if frame is not None:
                    got.trigger = Trigger(r.expression, frame)  # an explicit frame may lie between frames
                out.append(got)
        return out

    def plan(self, trig: Rise, ctx: Context) -> RefinedPlan | str:
        """One trigger (``plan_trigger``): the plan, which reserves its ``[o, t_p + hold]``, or the reason it is
        skipped."""
        got = plan_trigger(self, trig, ctx)
        if not isinstance(got, str):
            self.reserve(got)
        return got


def g_at(view: GraphView, c: int, f: int) -> float:
    """``G_c`` at frame ``f``, as the samples give it."""
    return view.value(c, f)


PREDICT_FRAMES = 0.0  # S5: a rise is predicted from this many frames past its crossing on (its crossing's)
MIN_LEAD = 2  # frames: a fast rise's wind-up before its onset, and a re-timing's hold, is at least this long
LEAD_RELEASE = 1.5  # a fast rise's lead is released over at least this many leads (`hold_of`)
LEAD_ABOVE = 0.1  # a fast rise's lead starts at most this share of its rise above the onset (a counter-motion)


def onset_of(planner: Planner, trig: Rise, ctx: Context) -> tuple[int, float, float] | str:
    """R2's onset ``o`` and ``G_c(o)``, never into a reservation (nor before the largest one forgotten), moved to
    the decision frame ``k`` when that is later (R8), and the lead (0; a fast rise's: `lead_of`, before its fast
    part when it creeps up to a still plateau first, `fast_part`); or why the trigger is skipped:
    ``inside_window`` (no onset), ``moving`` (a rise to be re-timed, its key pose known, already moving at ``o``
    faster than ``moving_ratio`` of its fastest: the hold would stop the face there), ``late`` (``k`` at or past
    ``t_p``, or the rise already covered by more than ``late_fraction`` at ``k``)."""
    rf, view = planner.rf, ctx.view
    c, x, t_p = trig.component, trig.expression, trig.peak
    after = max(
        (hi for _, hi, parts in planner.reserved if hi <= x.start and planner.shares_points(parts, (c,))),
        default=planner.forgotten,
    )
    first = math.floor(after) + 1.0 if math.isfinite(after) else -math.inf
    o = onset(view, c, x.start, t_p, float(planner.delta[c]), planner.fps, rf, first)
    if o is None:
        return "inside_window"
    g_o = g_at(view, c, o)
    if trig.fast:
        # A rise that creeps beyond the band to a still plateau and then snaps: the wind-up comes before the snap,
        # the action the eye sees, not before the creep (which then plays as it is); with no room there, as before.
        o2 = fast_part(planner, trig, view, o, g_o)
        if o2 > o:
            lead = lead_of(planner, trig, ctx, o2, g_at(view, c, o2), first, plateau=True)
            if isinstance(lead, tuple):
                return lead
        lead = lead_of(planner, trig, ctx, o, g_o, first)
        if lead is not None:
            return lead
    top = math.floor(min(t_p, view.known_end))
    if trig.known and top > o and moving_at(planner, view, c, o, top):
        return "moving"  # already moving at its onset: the re-timing's hold would stop the face there
    o_eff = max(o, ctx.k)
    if o_eff >= t_p:
        return "late"
    if o_eff > o:
        # A swing's rise counts from the far edge of the neutral band, as its size does (`rise_of`): leaving the
        # opposite expression is not the action, so a swing decided on its way through the band is not late.
        delta = float(planner.delta[c])
        base = math.copysign(delta, g_o) if is_swing(g_o, trig.value, delta) else g_o
        if (g_at(view, c, o_eff) - base) / (trig.value - base) > rf.late_fraction:
            return "late"
        o, g_o = o_eff, g_at(view, c, o_eff)
    return o, g_o, 0.0


def fast_part(planner: Planner, trig: Rise, view: GraphView, o: int, g_o: float) -> int:
    """Where a fast rise's fast part starts after a creep: the last sample before its half rise (from ``G(o)``)
    whose speed towards the expression (``numpy.gradient`` over ``[o, t_p]``) is at most ``onset_speed`` of its
    fastest there, when the creep up to it has covered at least `LEAD_ABOVE` of the rise and left the neutral band on
    the rise's side; else ``o`` (a rise that starts from rest and goes on, or one whose creep stays in the band)."""
    c = trig.component
    top = math.floor(min(trig.peak, view.known_end))
    if top < o + 2:
        return o
    sign = math.copysign(1.0, trig.value - g_o)
    g = sign * view.samples(c, o, top)
    rise = sign * trig.value - g[0]
    half = (g - g[0] >= 0.5 * rise).nonzero()[0]
    if not half.size or half[0] < 2:
        return o
    speed = np.gradient(g)
    slow = (speed[: half[0]] <= planner.rf.onset_speed * float(speed.max())).nonzero()[0]
    if not slow.size or slow[-1] == 0:
        return o
    f = int(slow[-1])
    if g[f] - g[0] < LEAD_ABOVE * rise or g[f] <= float(planner.delta[c]):
        return o
    return o + f


def lead_of(
    planner: Planner, trig: Rise, ctx: Context, o: int, g_o: float, first: float, plateau: bool = False
) -> tuple[int, float, float] | str | None:
    """A fast rise's wind-up before its onset ``o``: the longest run ``[o - lead, o]``, at most ``lead_s``, of
    samples not beyond the neutral band on the rise's side (at rest, or on the other side for a swing), or beyond it
    but moving against the expression and at most `LEAD_ABOVE` of the rise above ``G(o)`` (the performer's own
    counter-motion), whose steps towards the expression are at most ``onset_speed`` of the rise's fastest, from
    the decision frame ``k`` on and after the reservations (``first``).
    Shorter than `MIN_LEAD` frames: None for a rise of at least ``min_rise_s`` (it is re-timed instead), else
    skipped, ``late`` when ``k`` cut it, ``inside_window`` otherwise. ``plateau``: ``o`` is a creeping rise's
    `fast_part`, and the band is read around ``G(o)`` (the plateau is its rest)."""
    view, c = ctx.view, trig.component
    earliest = max(0, math.ceil(max(first, o - planner.rf.lead_s * planner.fps)))
    lo = max(earliest, ctx.k)
    if lo < o:
        # Not already moving towards the expression: at rest, on the other side for a swing (whose wind-up goes on
        # the way the face is going there), or beyond the band on the rise's side only where the face moves
        # against the expression, at most `LEAD_ABOVE` of the rise above the onset: the performer's own
        # counter-motion, which the wind-up joins.
        sign = math.copysign(1.0, trig.value - g_o)
        g = sign * view.samples(c, lo, o)
        top = math.floor(min(trig.peak, view.known_end))
        v_max = float(view.speeds(c, o, top).max()) if top >= o else 0.0
        steps = np.diff(g)
        high = g[:-1] - g[-1] > LEAD_ABOVE * abs(trig.value - g_o)
        rest = g[-1] if plateau else 0.0
        beyond = (g[:-1] - rest > float(planner.delta[c])) & ((steps >= 0.0) | high)
        bad = beyond | (steps > planner.rf.onset_speed * v_max)
        outside = bad.nonzero()[0]
        if outside.size:
            lo += int(outside[-1]) + 1
    if o - lo < MIN_LEAD:
        if trig.peak - o >= planner.rf.min_rise_s * planner.fps or knee_retimed(planner, trig, view, o):
            return None  # no room before it: a rise long enough for R1 is re-timed instead
        return "late" if ctx.k > o - MIN_LEAD and earliest <= o - MIN_LEAD else "inside_window"
    return o, g_o, float(o - lo)


def knee_retimed(planner: Planner, trig: Rise, view: GraphView, o: int) -> bool:
    """Whether a fast rise with no room for a lead before it is re-timed all the same: keyed at its knee (S1)
    sooner than R1's shortest rise, its whole rise (the key pose without the knee) lasts it, and it does not move
    towards the expression at ``o`` (by more than ``onset_speed`` of its fastest: a take that opens on a smile, or a
    counter-motion that turns at ``o``). One already moving towards it at ``o`` would be stopped there by the hold
    and started again: skipped, as before."""
    rf, c = planner.rf, trig.component
    if not trig.known or rf.knee_ratio <= 0:
        return False
    t_w = whole_rise(view, trig.expression, rf)[0]
    if t_w - o < rf.min_rise_s * planner.fps:
        return False
    top = math.floor(min(trig.peak, view.known_end))
    if top <= o:
        return False
    speeds = view.speeds(c, o, top)
    # Moving towards the expression at ``o`` (numpy.gradient's step, signed); one moving against it there (the
    # end of the performer's own counter-motion) turns at ``o`` and is not stopped by the hold.
    g = view.samples(c, max(o - 1, 0), o + 1)
    towards = math.copysign(1.0, trig.value - trig.onset_value) * float(g[-1] - g[0]) / (g.size - 1)
    return bool(towards <= rf.onset_speed * speeds.max())


def participants(trig: Rise, o: int, others: list[list[Rise]], level: np.ndarray | None = None) -> dict[int, Rise]:
    """R3's participants: the trigger's component first, then every other component with an eligible rise whose
    ``t_p`` lies in ``[o, t_p]`` of the trigger's (the one nearest the trigger's ``t_p``; ties: the earlier). With
    ``level`` (C,), the trigger levels, for a re-timed window: a component with an ineligible expression reaching
    its level (a blink, a twitch) that starts and is keyed inside ``(o, t_p]`` does not take part (the window's
    warp would compress the blink into fewer frames: an eye snapping shut)."""
    c, t_p = trig.component, trig.peak
    rises = {c: trig}
    for q, per in enumerate(others):
        if q == c:
            continue
        if level is not None and any(
            not r.eligible and o < r.expression.start and r.peak <= t_p and abs(r.value) >= level[q] for r in per
        ):
            continue
        inside = [r for r in per if r.eligible and o <= r.peak <= t_p]
        if inside:
            dist = np.array([abs(r.peak - t_p) for r in inside])
            best = dist.min()
            near = [r for r, d in zip(inside, dist, strict=True) if d - best <= max(TIE * best, TIE)]
            rises[q] = min(near, key=lambda r: r.peak)
    return rises


def moving_at(planner: Planner, view: GraphView, c: int, o: int, top: int) -> bool:
    """R10's moving test: component ``c`` moves at ``o`` faster than ``moving_ratio`` of its fastest on ``[o, top]``
    (``[o, o]`` when ``top`` is sooner)."""
    sp = view.speeds(c, o, max(top, o))
    return bool(sp[0] > planner.rf.moving_ratio * sp.max())


def without_moving(
    planner: Planner, trig: Rise, o: int, view: GraphView, rises: dict[int, Rise]
) -> dict[int, Rise] | None:
    """R10's moving test: the participants less those already moving at ``o`` (faster than ``moving_ratio`` of
    their fastest on ``[o, t_p]``, as far as known), or None when one of them is at least as large as the trigger
    (the hold would stop it: the trigger is skipped, ``moving``)."""
    c = trig.component
    top = math.floor(min(trig.peak, view.known_end))
    kept = dict(rises)
    for q in sorted(rises):
        if q == c:
            continue
        if moving_at(planner, view, q, o, top):
            if rises[q].size >= trig.size - TIE * trig.size:
                return None
            del kept[q]
    return kept


MAX_EXTREME_SCALE = 10.0  # an estimated extreme is read at most this much beyond the rise seen so far


def extreme_scale(trig: Rise, view: GraphView, o: int, g_o: float) -> float:
    """How far an estimated rise's extreme lies beyond what is seen of it (S5): its estimated rise from ``o`` over
    the rise to ``extreme_from(o)``, at least 1 and at most `MAX_EXTREME_SCALE`; 1 for a known key pose. A rise
    decided on its first frames has hardly moved at ``mirror_time``: read there, its counter-pose and its size
    would be a sliver of the rise the bank predicts."""
    if trig.known:
        return 1.0
    seen = g_at(view, trig.component, math.floor(trig.extreme_from(o)))  # a known sample: mirror_time or o
    moved, rise = seen - g_o, trig.value - g_o
    if moved == 0.0 or math.copysign(1.0, moved) != math.copysign(1.0, rise):
        return 1.0
    return min(max(rise / moved, 1.0), MAX_EXTREME_SCALE)


def half_time(view: GraphView, trig: Rise, o: int) -> float:
    """When the trigger's graph passes half-way from ``G(o)`` to its key pose's value: the first sample there (up
    to ``t_p`` as far as known), else, on a rise not known that far yet, estimated from its last known speed; inf
    when it is not rising there, or nothing past ``o`` is known."""
    c, value = trig.component, trig.value
    g_o = g_at(view, c, o)
    sign = math.copysign(1.0, value - g_o)
    hi = math.floor(min(view.known_end, trig.peak))
    if hi <= o:
        return math.inf
    g = sign * (view.samples(c, o, hi) - g_o)
    half = 0.5 * abs(value - g_o)
    hit = (g >= half).nonzero()[0]
    if hit.size:
        return float(o + hit[0])
    speed = float(g[-1] - g[-2])  # hi > o: two samples at least
    return hi + (half - float(g[-1])) / speed if speed > 0.0 else math.inf


def hold_of(planner: Planner, trig: Rise, view: GraphView, o: int, lead: float) -> tuple[float, float]:
    """R3's ``(a, end)``: where the wind-up reaches its extreme and where the window's release ends.

    A fast rise's lead: ``(o, end)``, the release ending by the input's half rise (`half_time`) or `LEAD_RELEASE`
    leads past ``o``, whichever is later (a release over less than about 1.1 leads would be a sharper curve than
    the wind-up R6 bounds), and by ``t_p``: a key pose far past a fast start (a rise that goes on more slowly to a
    late top) is not waited for, which held the wind-up's remainder over the whole rise and the arrival back.

    A re-timing: ``a = o + min(rho (t_p - o), max_anticipation)``, but at least `MIN_LEAD` frames past ``o`` and no
    later than the input's half rise (`half_time`, and at least ``o + 1``):
    holding on past it delays the output's arrival by at least as much, and a rise decided on its first frames
    has an estimated key pose, often close. A hold that is not rho of the rise (so cut or lengthened, or capped by
    ``max_anticipation``) is released over what R3 gives such a hold, ``(a - o) / rho`` (three times the hold at
    least, so that the release is never a sharper curve than the wind-up R6 bounds): the lag is caught up where
    the eye sees the rise, the slow rest of a far key pose is left as it is, and a close key pose's release is not
    a snap. Else ``end = t_p``."""
    t_p = trig.peak
    if lead > 0:
        return float(o), float(min(t_p, max(half_time(view, trig, o), o + LEAD_RELEASE * lead)))
    rho, rf = planner.st.ratio, planner.rf
    r3 = o + min(rho * (t_p - o), rf.max_anticipation_s * planner.fps)
    a = min(max(r3, o + MIN_LEAD), max(o + 1.0, half_time(view, trig, o)))
    if a == o + rho * (t_p - o):
        return a, float(t_p)
    return a, o + (a - o) * max(1.0 / rho, 3.0)


def facts_of(
    planner: Planner,
    trig: Rise,
    ctx: Context,
    o: int,
    g_o: float,
    rises: dict[int, Rise],
    lead: float,
    hold: tuple[float, float],
) -> Facts:
    """The trigger's ``Facts`` once its onset, participants and `hold_of` are known: the rises from ``o``, R5's
    weights and, for a blendshape model, ``X_f~(o)`` and the region's largest channel rise (B2)."""
    model, rf, c = planner.model, planner.rf, trig.component
    support, weight = planner.falloff.weights(sorted(rises))
    g_rise = {q: rises[q].value - g_at(ctx.view, q, o) for q in rises}
    scale = extreme_scale(trig, ctx.view, o, g_o)
    held, rise_size = None, 0.0
    if planner.bounds is not None:
        held = np.empty_like(model.x0)
        ctx.sample(float(o), held)
        at_p = np.empty_like(model.x0)
        ctx.sample(trig.extreme_from(o), at_p)
        mine = model.members(c)
        # the region's largest channel rise
        rise_size = scale * float(np.abs(at_p[mine, 0] - held[mine, 0]).max())
    whole = whole_rise(ctx.view, trig.expression, rf)[1] if trig.known and rf.knee_ratio > 0 else trig.value
    natural = 0.0
    if lead > 0:
        lo = math.ceil(o - lead)
        g = math.copysign(1.0, trig.value - g_o) * ctx.view.samples(c, lo, o)
        natural = max(0.0, float(g[0] - g.min()))
    return Facts(
        rise=trig,
        onset=o,
        anticipation_end=hold[0],
        rise_c=trig.value - g_o,
        participants=rises,
        g_rise=g_rise,
        support=support,
        weight=weight,
        held=held,
        rise_size=rise_size,
        lead=lead,
        extreme_scale=scale,
        whole_c=whole - g_o,
        natural=natural,
        release_end=hold[1],
    )


def plan_trigger(planner: Planner, trig: Rise, ctx: Context) -> RefinedPlan | str:
    """One trigger, in R11's order: R1, R2 and R8, R3, R10's moving test, Eq. 1-3, R4-R6 and R10's counter-pose;
    the plan, or the reason it is skipped."""
    if not planner.triggers(trig):
        return "ineligible"
    got = onset_of(planner, trig, ctx)
    if isinstance(got, str):
        return got
    o, g_o, lead = got
    c = trig.component
    hold = hold_of(planner, trig, ctx.view, o, lead)
    last = max(trig.peak, hold[1])  # the key pose, or the release's end when later (what the reservation holds)
    if planner.meets_reservation(o - lead, last, (c,)):
        return "inside_window"
    # A component whose points a reservation holds over the window does not take part (R3: no point is blended
    # by two windows at once); the window's other points are free, so its expressions are its own targets.
    free = {
        q: r
        for q, r in participants(trig, o, ctx.others, None if lead else planner.level).items()
        if q == c or not planner.meets_reservation(o - lead, last, (q,))
    }
    rises = without_moving(planner, trig, o, ctx.view, free)
    if rises is None:
        return "moving"
    st = planner.st
    own = {q: r.expression for q, r in rises.items()}
    choice = choose(
        trig.expression, [], ctx.candidates, planner.fps, st.select, st.vote_weight, st.w1, st.w2, st.eps_s, own=own
    )
    facts = facts_of(planner, trig, ctx, o, g_o, rises, lead, hold)
    best = source_of(planner, facts, choice, ctx.candidates, ctx.sample)
    if isinstance(best, str):
        return best
    window = facts.window(float(best.alpha))
    return RefinedPlan(
        Trigger(trig.expression),
        trig,
        choice,
        window,
        best.source,
        within_bounds(planner, facts, best.delta, float(best.alpha)),
        facts.support,
        facts.weight,
        best.bound,
        ctx.k,
        sorted(rises),
        best.g_delta,
        float(facts.rise_c),
        best.owner,
        float(best.reach),
        Waiting(trig.expression.start, trig.component) if trig.predicted else None,
    )


def within_bounds(planner: Planner, facts: Facts, delta: np.ndarray, alpha: float) -> np.ndarray:
    """For a blendshape model (B2), ``Delta`` with each support channel's part cut to what its bounds leave at the
    wind-up's extreme ``X_f~(o) + alpha Delta``: the extreme is the same pose, and a channel resting at 0 reaches
    0 smoothly instead of being clipped there and kinked back up as the release lifts it (the clipped corner is an
    acceleration no gain bound sees). ``delta`` itself for a model of points."""
    if planner.bounds is None or facts.held is None or alpha <= 0:
        return delta
    out = delta.copy()
    wound = planner.bounds.wind_up(facts.held, delta, alpha, facts.support)
    out[facts.support] = wound[facts.support] / alpha
    return out


def describe(r: Rise) -> dict:
    x = r.expression
    return {
        "component": x.component,
        "start": x.start,
        "end": x.end if math.isfinite(x.end) else None,
        "peak": x.peak,
        "key_pose": r.peak,
    }


def explicit_rises(
    frames: list[float], rises: list[list[Rise]], graph_at, amplitude: np.ndarray, source=None
) -> tuple[list[tuple[float, Rise]], list[dict]]:
    """Step 9's explicit rule among eligible expressions (R11): the rise each frame points at."""
    eligible = [[r for r in per if r.eligible] for per in rises]
    out, skipped = [], []
    for f in frames:
        by = [[r.expression for r in per] for per in eligible]
        hit = explicit_trigger(f, by, graph_at(f), amplitude)
        if hit is None:
            skipped.append({"frame": f, "trigger": None, "reason": "no_expression"})
            continue
        r = next(r for r in eligible[hit.component] if r.expression is hit)
        out.append((f, r))
    return out, skipped
