"""The refined method's decisions (docs/methods.md, R1-R11; SPEC "Refined method").

It keeps steps 1-8, 10 and 11 of the paper and changes 9 and 12. Per trigger, in R11's order: the onset, the
late test, the reservation, the participants, the moving test, Eq. 1-3, the direction, the gain and the
counter-pose (``Planner.plan``); at a finite horizon, when a waiting segment is decided (``Waiting``,
``watch``). Offline and the stream call these same functions on their own ``GraphView``; an expression's own
facts are in ``offline.rise``, the blend in ``offline.blend.release``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from offline.blend.release import Release
from offline.falloff import Falloff, point_spacing
from offline.graph import TIE, Expression, Segment
from offline.regions import SIZE_SHARE, WeightBounds, project_on_axis
from offline.rise import GraphView, Rise, estimated_rise, onset, point_counts, rise_of
from offline.search import Candidate, Choice, Trigger, choose, explicit_trigger, trigger_order

TIME_TIE = 1e-9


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
    source_graph: np.ndarray = field(repr=False, default=None)
    rise_amplitude: float = math.nan  # G_c(t_p) - G_c(o), signed
    owner: int = -1  # the component whose candidate is the source (the trigger's for the counter-pose)
    reach: float = math.nan  # the wind-up's depth on the trigger's graph (after B2's clipping for weights)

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
    sample: object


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


class Planner:
    """R2-R11 for the triggers decided at one output frame, with the reservations made so far.

    One planner serves a whole take (offline) or stream; ``reserved`` are the closed ``[o, t_p + hold]`` of the
    targets planned, which never intersect.
    """

    def __init__(self, model, pool, lookahead: int | None = None):
        self.model = model
        self.pool = pool
        self.st = model.settings
        self.rf = model.settings.refined
        self.fps = model.fps
        self.delta = model.settings.thresholds.neutral_band * model.amplitude
        self.sizes = point_counts(model)
        self.reserved: list[tuple[float, float]] = []
        self.forgotten = -math.inf  # the largest end of the reservations no decision can meet any more
        self.bounds = WeightBounds.of(model)  # a blendshape model (B1-B2), else None
        self.spacing = 0.0 if self.bounds is not None else point_spacing(model.x0, model.analysed)  # B1: no falloff
        self.falloff = Falloff(model.x0, model.analysed, model.label, model.components, self.spacing, self.rf.falloff)
        self.check_model(model)
        self.size_floor = self.rf.min_size_ratio * model.size_scale if math.isfinite(model.size_scale) else 0.0
        # A rise still under way is decided once it has lasted R1's shortest rise (at most what the lookahead sees
        # past a segment's start by the frame it starts at): one over sooner (a blink, a twitch) is then decided
        # on its own peak, not on the bank's estimate, and is ineligible.
        wait = self.rf.min_rise_s * self.fps
        if lookahead is not None:
            wait = min(wait, lookahead - model.settings.filter.reach - 1.0)
        self.wait_frames = max(self.st.thresholds.min_frames, wait)

    @staticmethod
    def check_model(model) -> None:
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
        )

    def forget(self, k: int) -> None:
        """Drop the reservations that end before output frame ``k`` minus a capped view and R2's search: no later
        window can meet them (windows start at ``k`` or later), and their largest end, R2's bound, is kept."""
        th, rf = self.st.thresholds, self.rf
        old = k - (th.max_expression_s + rf.onset_max_s) * self.fps - 2.0
        if self.reserved and self.reserved[0][1] < old:
            gone = [r for r in self.reserved if r[1] < old]
            self.forgotten = max(self.forgotten, max(hi for _, hi in gone))
            self.reserved = [r for r in self.reserved if r[1] >= old]

    def plan_all(self, rises: list[Rise], ctx: Context, frame: int | None = None) -> list[RefinedPlan | dict]:
        """Plan the triggers decided at ``ctx.k`` in size order; a skipped one gives ``{trigger, reason}``."""
        self.forget(ctx.k)
        out: list[RefinedPlan | dict] = []
        for r in size_order(rises, self.model.amplitude):
            got = self.plan(r, ctx)
            if isinstance(got, str):
                out.append({"frame": frame, "trigger": describe(r), "reason": got})
            else:
                if frame is not None:
                    got.trigger = Trigger(r.expression, frame)
                out.append(got)
        return out

    def triggers(self, trig: Rise) -> bool:
        """R1 for a trigger: eligible, and at least ``min_size_ratio`` of the calibration's largest size."""
        return trig.eligible and trig.size >= self.size_floor

    def plan(self, trig: Rise, ctx: Context) -> RefinedPlan | str:
        """One trigger, in R11's order; the plan or the reason it is skipped."""
        if not self.triggers(trig):
            return "ineligible"
        model, rf, fps, view = self.model, self.rf, self.fps, ctx.view
        c, x, t_p = trig.component, trig.expression, trig.peak
        after = max((hi for lo, hi in self.reserved if hi <= x.start), default=self.forgotten)
        o = onset(
            view,
            c,
            x.start,
            t_p,
            float(self.delta[c]),
            fps,
            rf,
            math.floor(after) + 1.0 if math.isfinite(after) else -math.inf,
        )
        if o is None:
            return "inside_window"
        g = lambda q, f: float(view.samples(q, f, f)[0])  # noqa: E731
        g_o = g(c, o)
        o_eff = max(o, ctx.k)
        if o_eff >= t_p:
            return "late"
        if o_eff > o:
            if (g(c, o_eff) - g_o) / (trig.value - g_o) > rf.late_fraction:
                return "late"
            o, g_o = o_eff, g(c, o_eff)
        hold_end = t_p + rf.hold_s * fps
        if any(o <= hi and lo <= hold_end for lo, hi in self.reserved):
            return "inside_window"
        own = {c: x}
        rises = {c: trig}
        for q, per in enumerate(ctx.others):
            if q == c:
                continue
            inside = [r for r in per if r.eligible and o <= r.peak <= t_p]
            if inside:
                dist = np.array([abs(r.peak - t_p) for r in inside])
                best = dist.min()
                near = [r for r, d in zip(inside, dist, strict=True) if d - best <= max(TIE * best, TIE)]
                pick = min(near, key=lambda r: r.peak)
                own[q], rises[q] = pick.expression, pick
        top = math.floor(min(t_p, view.known_end))
        for q in sorted(own):
            if q == c:
                continue
            sp = view.speeds(q, o, top) if top >= o else view.speeds(q, o, o)
            if sp[0] > rf.moving_ratio * sp.max():
                if rises[q].size >= trig.size - TIE * trig.size:
                    return "moving"
                del own[q], rises[q]
        choice = choose(
            x,
            [],
            ctx.candidates,
            fps,
            self.st.select,
            self.st.vote_weight,
            self.st.w1,
            self.st.w2,
            self.st.eps_s,
            own=own,
        )
        rise_c = trig.value - g_o
        sign = math.copysign(1.0, rise_c)
        support, weight = self.falloff.weights(sorted(own))
        a = o + min(self.st.ratio * (t_p - o), rf.max_anticipation_s * fps)
        g_rise = {q: rises[q].value - g(q, o) for q in own}

        def gain_of(delta: np.ndarray, g_delta: np.ndarray) -> tuple[float, str]:
            bounds = [(self.st.max_gain, "max_gain")]
            if g_delta[c] != 0:
                bounds.append((self.st.ratio * abs(rise_c) / abs(g_delta[c]), "rho"))
            norms = np.sqrt(np.einsum("nk,nk->n", delta[support], delta[support]))
            peak_w = float((norms * weight).max()) if support.size else 0.0
            if peak_w > 0:
                bounds.append((2.0 * model.a_max / ((math.pi**2 / (2.0 * (a - o) ** 2)) * peak_w), "accel"))
            for q in sorted(own):
                if g_delta[q] != 0:
                    bounds.append((abs(g_rise[q]) / abs(g_delta[q]), str(q)))
            if held is not None and self.bounds is not None:
                bounds.append((self.bounds.size_gain(held, delta, support, SIZE_SHARE * rise_size), "size"))
            best = min(v for v, _ in bounds)
            name = next(n for v, n in bounds if v <= best + TIE * best)
            if name == "rho" and held is not None:
                return clipped_gain(delta, g_delta, best, [b for b in bounds if b[1] != "rho"])
            return best, name

        def clipped_gain(
            delta: np.ndarray, g_delta: np.ndarray, alpha: float, others: list[tuple[float, str]]
        ) -> tuple[float, str]:
            """R6's rho for weights, on what B2's clipping leaves: the least gain whose clipped wind-up reaches
            ``rho`` of the rise, within the other bounds (weights resting at 0 have no room below it, so the
            channels that have room go further)."""
            want = self.st.ratio * abs(rise_c) * (1.0 - TIE)
            top = min(v for v, _ in others)
            if top <= alpha or reach_of(delta, g_delta, alpha) >= want:
                return alpha, "rho"
            if reach_of(delta, g_delta, top) < want:
                return top, next(n for v, n in others if v <= top + TIE * top)
            lo, hi = alpha, top
            for _ in range(48):  # the clipped reach is piecewise linear in the gain: bisection to ~1e-14
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if reach_of(delta, g_delta, mid) >= want else (mid, hi)
            return hi, "rho"

        def opposite(g_delta: np.ndarray) -> bool:
            return g_delta[c] != 0 and math.copysign(1.0, g_delta[c]) == -sign

        source, owner = None, c
        if choice.winner is not None:
            for q in (choice.winner, c):
                cand = choice.picked.get(q, (None,))[0]
                if cand is not None and opposite(self.pool.graph_values(cand)):
                    source, owner = cand, q
                    break
        held, rise_size = None, 0.0
        if self.bounds is not None:
            held = np.empty_like(model.x0)
            ctx.sample(float(o), held)
            at_p = np.empty_like(model.x0)
            ctx.sample(trig.mirror_time if not trig.known else t_p, at_p)
            mine = model.members(c)
            rise_size = float(np.abs(at_p[mine, 0] - held[mine, 0]).max())  # the region's largest channel rise

        def reach_of(delta: np.ndarray, g_delta: np.ndarray, alpha: float) -> float:
            """The wind-up's depth against the rise on the trigger's graph: ``alpha |G_c(Delta)|``; for a
            blendshape model, what B2's clipping leaves of it at the extreme ``X_f~(o) + alpha Delta``."""
            if held is None or self.bounds is None:
                return alpha * abs(g_delta[c])
            return -sign * float(model.graph_values(self.bounds.wind_up(held, delta, alpha, support))[c])

        best = None
        if source is not None:
            delta = self.pool.displacement(source)
            g_delta = self.pool.graph_values(source)
            alpha, bound = gain_of(delta, g_delta)
            best = (reach_of(delta, g_delta, alpha), source, delta, g_delta, alpha, bound)
        floor = 0.5 * self.st.ratio * abs(rise_c)
        if self.bounds is not None and (best is None or best[0] < floor):
            # Weights near their bounds leave the vote's source no room: the region's own expressions of the
            # other sign (its antagonists: a pucker before a smile) are tried, the deepest clipped wind-up first.
            for cand in ctx.candidates:
                if cand.component != c or not opposite(self.pool.graph_values(cand)):
                    continue
                d_cand, g_cand = self.pool.displacement(cand), self.pool.graph_values(cand)
                alpha_c, bound_c = gain_of(d_cand, g_cand)
                r_cand = reach_of(d_cand, g_cand, alpha_c)
                if best is None or r_cand > best[0]:
                    best = (r_cand, cand, d_cand, g_cand, alpha_c, bound_c)
                    owner = c
        if best is None or best[0] < floor:
            at = np.empty_like(model.x0)
            ctx.sample(trig.mirror_time if not trig.known else t_p, at)
            if held is None:
                held = np.empty_like(model.x0)
                ctx.sample(float(o), held)
            mine = model.members(c)
            delta = np.zeros_like(model.x0)
            delta[mine] = held[mine] - at[mine]
            if self.bounds is not None:
                project_on_axis(delta, model.axis, mine)  # B1: -(u u^T)(W(t_p) - W(o)) on the region
            g_delta = model.graph_values(delta)
            if opposite(g_delta):
                alpha, bound = gain_of(delta, g_delta)
                reach = reach_of(delta, g_delta, alpha)
                if best is None or reach > best[0]:
                    best = (reach, None, delta, g_delta, alpha, bound)
        if best is None:
            return "no_candidate" if choice.winner is None else "no_opposite"
        if self.bounds is not None and best[0] < floor:
            return "no_room"  # weights at their bounds: the wind-up would be clipped away, leaving only a delay
        reach, source, delta, g_delta, alpha, bound = best
        window = Release(float(o), float(a), float(t_p), float(alpha))
        self.reserved.append((float(o), float(hold_end)))
        return RefinedPlan(
            Trigger(x),
            trig,
            choice,
            window,
            source,
            delta,
            support,
            weight,
            bound,
            ctx.k,
            sorted(own),
            g_delta,
            float(rise_c),
            owner if source is not None else c,
            float(reach),
        )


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


class Waiting:
    """A signed segment that started at a crossing and waits for its decision (R11), with the largest ``|G|``
    seen on it so far (kept up to date one sample at a time, so a segment far below the trigger level costs a
    comparison a frame)."""

    __slots__ = ("start", "component", "seen", "upto")

    def __init__(self, start: float, component: int):
        self.start = start
        self.component = component
        self.seen = 0.0
        self.upto = math.ceil(start) - 1

    def update(self, view: GraphView) -> None:
        hi = math.floor(view.known_end)
        if hi == self.upto + 1:  # the usual case: one new sample
            self.seen = max(self.seen, abs(view.value(self.component, hi)))
            self.upto = hi
        elif hi > self.upto:
            g = view.samples(self.component, self.upto + 1, hi)
            self.seen = max(self.seen, float(np.abs(g).max()))
            self.upto = hi

    def may_decide(self, planner: Planner, seg: Segment, known) -> bool:
        """False when :func:`watch` would return None for certain: the segment's capped view is not known yet,
        and it has not lasted ``min_frames`` or not reached the trigger level by the horizon."""
        th = planner.st.thresholds
        c = self.component
        if (
            known.ended
            or seg.end <= known.known_end
            or seg.start + th.max_expression_s * planner.fps <= known.known_end
        ):
            return True
        # The onset lies in the neutral band, so the estimated size is at most (seen + delta) * points.
        return (
            known.known_end - seg.start >= planner.wait_frames
            and self.seen >= th.trigger_ratio * float(planner.model.amplitude[c])
            and (self.seen + float(planner.delta[c])) * int(planner.sizes[c]) >= planner.size_floor
        )


def watch(planner: Planner, seg: Segment, c: int, known, view: GraphView, spline) -> Rise | bool | None:
    """R11's finite-horizon rule for one signed segment that started at a crossing: the ``Rise`` when it is
    decided at this frame, None while it must wait, False when it will never be a trigger.

    ``spline()`` gives the graph's interpolant (whole-take spline or the stream's pieces) on ``[s, known_end]``;
    it is called only when a peak must be found.
    """
    from offline.graph import expression_of
    from offline.horizon import expression_at

    model = planner.model
    th = model.settings.thresholds
    amplitude = float(model.amplitude[c])
    cap = th.max_expression_s * model.fps
    if not (known.ended or seg.end <= known.known_end):
        seg = Segment(seg.sign, seg.start, math.inf, seg.start_crossing, False)
    if known.ended or seg.end <= known.known_end or seg.start + cap <= known.known_end:
        x = expression_of(seg, c, spline(), amplitude, model.fps, th, known.horizon)
        if x is None or abs(x.value) < th.trigger_ratio * amplitude:
            return False
        return planner.rise(view, x)
    if known.known_end - seg.start < planner.wait_frames:
        return None
    lo, hi = math.ceil(seg.start), math.floor(known.known_end)
    if hi < lo or np.abs(view.samples(c, lo, hi)).max() < th.trigger_ratio * amplitude:
        return None
    # Eligibility reads the samples only: the expression (a peak search on the interpolant) is built for
    # the triggers that pass.
    stand_in = Expression(c, seg.sign, seg.start, math.inf, math.nan, math.nan, math.nan, False)
    r = planner.estimated(view, seg, stand_in, known.horizon)
    if not planner.triggers(r):
        return None
    x = expression_at(seg, c, spline(), amplitude, model.fps, th, known, planner.pool.typical())
    if x is None:
        return None
    return replace(r, expression=x)
