"""The refined method: anticipation that reads as anticipation (README, "The refined method"; SPEC R1-R11).

It keeps steps 1-8, 10 and 11 of the paper and changes 9 and 12. Every rule here reads the graphs through a
``GraphView`` (samples and ``numpy.gradient`` speeds up to what is known), so offline (whole arrays) and the
stream (its ring buffers) run the same decisions on the same numbers:

- R1, R10, R11: an expression's key pose ``t_p`` (the first sample at 95% of its peak), its onset ``o_0`` (the
  latest frame at rest before it leaves the neutral band), its size and whether it is eligible (``Rise``);
- R2-R8, R10: per trigger, the onset, the late test, the reservation, the participants, the moving test, the
  direction, the gain and the counter-pose (``Planner.plan``);
- R5, R7, R10: the blend, ``Y = X_f + w (B - X_f)`` with ``B(u) = X_f~(phi(u)) + alpha e(u) Delta`` over the
  rise ``[o, t_p]`` (``Release``, ``release_frame``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from scipy.spatial import cKDTree

from offline.graph import TIE, Expression, Segment
from offline.search import Candidate, Choice, Trigger, choose, explicit_trigger, trigger_order

TIME_TIE = 1e-9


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
        ``|G_c(t_p) - G_c(o_0)| * |points(c)|``.
    eligible : bool
        R1: enough points, an onset, and a rise ``t_p - o_0`` of at least ``min_rise_s``.
    known : bool
        ``t^`` is known (its capped view lies in the known frames); else ``t_p`` is estimated (R8).
    mirror_time : float
        Where the counter-pose reads the expression's extreme: ``t_p``, or the known sample with the largest
        ``|G_c|`` when ``t_p`` is estimated.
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

    @property
    def component(self) -> int:
        return self.expression.component

    @property
    def start(self) -> float:
        return self.expression.start


def key_pose(view: GraphView, x: Expression, fraction: float) -> tuple[float, float]:
    """``(t_p, G(t_p))`` (R10): the first sample ``f`` in ``[ceil(s), floor(t^)]`` with
    ``sign(G(t^)) G(f) >= fraction |G(t^)|``; ``t^`` itself when there is none."""
    lo, hi = math.ceil(x.start), math.floor(x.peak)
    if hi >= lo:
        g = view.samples(x.component, lo, hi)
        hit = np.flatnonzero(math.copysign(1.0, x.value) * g >= fraction * abs(x.value))
        if hit.size:
            return float(lo + hit[0]), float(g[hit[0]])
    return x.peak, x.value


def onset(view: GraphView, c: int, start: float, peak: float, delta: float, fps: float, rf, after: float = -math.inf
          ) -> int | None:
    """R2's onset ``o`` of a rise starting at ``start`` (``s``) towards ``peak`` (``t_p``), or None.

    The latest sample ``f <= floor(s)`` moving at most ``onset_speed`` times the rise's fastest, searched back
    to ``lo``: the largest of 0, ``s - onset_max_s * fps``, ``after`` (the first sample after a reservation) and
    one after the last sample before ``s`` outside the neutral band ``delta``. None qualifying: the slowest
    sample there (ties: latest); no sample there: None.
    """
    known = view.known_end
    hi = math.floor(start)
    lo = max(0.0, start - rf.onset_max_s * fps, after)
    first = math.ceil(lo)
    if first <= hi:
        before = view.samples(c, first, math.ceil(start) - 1) if math.ceil(start) - 1 >= first else np.empty(0)
        outside = np.flatnonzero(np.abs(before) > delta)
        if outside.size:
            first = max(first, first + int(outside[-1]) + 1)
    if first > hi:
        return None
    top = math.floor(min(peak, known))
    lo_v = math.ceil(start)
    if top >= lo_v:
        v_max = float(view.speeds(c, lo_v, top).max())
    else:
        near = min(math.floor(peak + 0.5), math.floor(known))
        v_max = float(view.speeds(c, near, near)[0])
    v = view.speeds(c, first, hi)
    slow = np.flatnonzero(v <= rf.onset_speed * v_max)
    if slow.size:
        return first + int(slow[-1])
    least = np.flatnonzero(v == v.min())
    return first + int(least[-1])


def rise_of(view: GraphView, x: Expression, delta: float, points: int, fps: float, rf,
            estimate: tuple[float, float, float] | None = None) -> Rise:
    """An expression's ``Rise``: its key pose, its onset ``o_0`` (no reservation), size and eligibility.

    ``estimate`` is ``(t_p, G(t_p), mirror_time)`` for a trigger whose ``t^`` is not known yet (R8, R11).
    """
    if estimate is None:
        t_p, value = key_pose(view, x, rf.peak_fraction)
        mirror = t_p
    else:
        t_p, value, mirror = estimate
    o = onset(view, x.component, x.start, t_p, delta, fps, rf)
    if o is None:
        return Rise(x, t_p, value, None, math.nan, 0.0, False, estimate is None, mirror)
    g_o = float(view.samples(x.component, o, o)[0])
    size = abs(value - g_o) * points
    eligible = points >= rf.min_trigger_points and t_p - o >= rf.min_rise_s * fps
    return Rise(x, t_p, value, o, g_o, size, bool(eligible), estimate is None, mirror)


def estimated_rise(view: GraphView, seg: Segment, x: Expression, horizon: int, delays: dict, peaks: dict,
                   cap: float, delta: float, points: int, fps: float, rf) -> Rise:
    """R8 / R11 for a trigger whose capped view is not known yet: ``t_p = s + max(the pool's median peak
    delay, h - s)`` (at most the cap; the cap when the pool has none) and ``|G(t_p)|`` the larger of the
    largest ``|G|`` seen so far and ``peak_fraction`` of the pool's median ``|G(t^)|`` of that component and
    sign (a rise just begun is sized like the ones before it). ``x`` may be a stand-in carrying only the
    component and start (eligibility reads nothing else)."""
    c = x.component
    s = seg.start
    t_p = s + min(cap, max(delays.get((c, seg.sign), cap), horizon - s))
    lo, hi = math.ceil(s), math.floor(view.known_end)
    g = view.samples(c, lo, hi)
    i = int(np.argmax(np.abs(g)))
    value = seg.sign * max(abs(float(g[i])), rf.peak_fraction * peaks.get((c, seg.sign), 0.0))
    return rise_of(view, x, delta, points, fps, rf, (t_p, value, float(lo + i)))


# --- the blend (R5, R7, R10) --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Release:
    """A planned wind-up and release over the rise ``[o, t_p]``: ``a = o + min(rho (t_p - o), max_anticipation)``.

    ``phi`` holds ``o`` on ``[o, a]`` and is the cubic Hermite from ``(a, o)`` to ``(t_p, t_p)`` with slopes 0
    and 1; ``e = sin^2(pi x / 2)`` on ``[o, a]``, ``1 - (3p^2 - 2p^3)`` after it, ``p`` the warp's progress.
    """

    onset: float
    anticipation_end: float
    peak: float
    alpha: float

    @property
    def start(self) -> float:
        return self.onset

    @property
    def end(self) -> float:
        """One past the last frame the window writes (for code that treats windows as ``[start, end)``)."""
        return math.floor(self.peak) + 1.0

    def frames(self, total: int) -> np.ndarray:
        """The integer frames ``u`` in ``[o, t_p]`` of a take of ``total`` frames."""
        return np.arange(math.ceil(self.onset), min(total - 1, math.floor(self.peak)) + 1)

    def at(self, u: float) -> tuple[float, float]:
        """``(phi(u), e(u))``."""
        o, a, t_p = self.onset, self.anticipation_end, self.peak
        if u <= o or u >= t_p:
            return float(u), 0.0
        if u <= a:
            return o, math.sin(0.5 * math.pi * (u - o) / (a - o)) ** 2
        y = (u - a) / (t_p - a)
        phi = o + (t_p - o) * (3.0 - 2.0 * y) * y * y + (t_p - a) * (y - 1.0) * y * y
        p = (phi - o) / (t_p - o)
        return phi, 1.0 - (3.0 - 2.0 * p) * p * p


def release_frame(sample, x_f_u: np.ndarray, window: Release, delta: np.ndarray, support: np.ndarray,
                  weight: np.ndarray, u: float, out: np.ndarray, scratch: np.ndarray) -> tuple[float, float]:
    """Output frame ``u`` into ``out`` (N, 3): ``X_f(u) + w (B(u) - X_f(u))`` on the points ``support`` (with
    ``weight`` > 0), ``X_f(u)`` elsewhere; ``sample(t, out)`` writes ``X_f~(t)``. Offline and the stream both
    blend through this. Returns ``(phi(u), e(u))``."""
    phi, e = window.at(u)
    np.copyto(out, x_f_u)
    if phi == u and e == 0.0:
        return phi, e
    sample(phi, scratch)
    if support.size == out.shape[0]:  # every point takes part: whole arrays, no gathering
        b = scratch
        if e:
            b += (window.alpha * e) * delta
        b -= x_f_u
    else:
        b = scratch[support]
        if e:
            b += (window.alpha * e) * delta[support]
        b -= x_f_u[support]
    b *= weight[:, None]
    if b is scratch:
        out += b
    else:
        out[support] += b
    return phi, e


class Falloff:
    """R5's weights for any set of participating components, from each component's distance table.

    ``distance[c, n]`` is the distance in ``X0`` from point ``n`` to the nearest point of component ``c``
    (infinite beyond ``3 r``), computed once per model: a plan's weights are then a minimum over a few rows.
    """

    def __init__(self, x0: np.ndarray, analysed: np.ndarray, label: np.ndarray, count: int, spacing: float,
                 falloff: float):
        self.label = label
        self.analysed = analysed
        self.r = falloff * spacing
        self.distance = np.full((count, x0.shape[0]), np.inf)
        if self.r > 0:
            for c in range(count):
                members = np.flatnonzero(label == c)
                if members.size:
                    d, _ = cKDTree(x0[members]).query(x0, distance_upper_bound=3.0 * self.r)
                    self.distance[c] = d

    def weights(self, components: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """1 on the components' points, ``exp(-(d / r)^2)`` up to ``d = 3 r`` on other analysed points, ``d``
        the distance to the nearest participating point and ``r = falloff * spacing``; 0 elsewhere.

        Returns
        -------
        support : (K,) int64, the points with ``w > 0``, ascending; weight : (K,) float64.
        """
        w = np.zeros(self.label.shape[0])
        mine = np.isin(self.label, components)
        w[mine] = 1.0
        if self.r > 0 and components:
            d = self.distance[components].min(axis=0)
            near = self.analysed & ~mine & (d <= 3.0 * self.r)
            w[near] = np.exp(-((d[near] / self.r) ** 2))
        support = np.flatnonzero(w > 0.0)
        return support, w[support]


def point_spacing(x0: np.ndarray, analysed: np.ndarray) -> float:
    """The median distance in ``X0`` from an analysed point to its nearest other one (R5's unit)."""
    pts = x0[analysed]
    if pts.shape[0] < 2:
        return 0.0
    d, _ = cKDTree(pts).query(pts, k=2)
    return float(np.median(d[:, 1]))


def largest_acceleration(x_f: np.ndarray, analysed: np.ndarray) -> float:
    """``a_max``: the largest ``||X_f[t+1] - 2 X_f[t] + X_f[t-1]||`` over frames and analysed points (R11)."""
    if x_f.shape[0] < 3:
        return 0.0
    best = 0.0
    idx = np.flatnonzero(analysed)
    step = max(1, (1 << 22) // max(1, 3 * idx.size))
    for lo in range(1, x_f.shape[0] - 1, step):
        hi = min(lo + step, x_f.shape[0] - 1)
        acc = x_f[lo + 1 : hi + 1, idx] - 2.0 * x_f[lo:hi, idx] + x_f[lo - 1 : hi - 1, idx]
        best = max(best, float(np.sqrt(np.einsum("tnk,tnk->tn", acc, acc).max())))
    return best


# --- decisions (R2-R11) --------------------------------------------------------------------------------------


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
    by_start = {id(t.expression): i for i, t in enumerate(trigger_order([Trigger(r.expression) for r in rises],
                                                                        amplitude))}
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

    def __init__(self, model, pool):
        self.model = model
        self.pool = pool
        self.st = model.settings
        self.rf = model.settings.refined
        self.fps = model.fps
        self.delta = model.settings.thresholds.neutral_band * model.amplitude
        self.sizes = np.bincount(model.label[model.label >= 0], minlength=model.components)
        self.reserved: list[tuple[float, float]] = []
        self.forgotten = -math.inf  # the largest end of the reservations no decision can meet any more
        self.spacing = point_spacing(model.x0, model.analysed)
        self.falloff = Falloff(model.x0, model.analysed, model.label, model.components, self.spacing, self.rf.falloff)
        self.check_model(model)
        self.size_floor = self.rf.min_size_ratio * model.size_scale if math.isfinite(model.size_scale) else 0.0

    @staticmethod
    def check_model(model) -> None:
        """Raise ValueError when a model cannot run the refined method (saved before it existed)."""
        if not math.isfinite(model.a_max):
            raise ValueError("the model has no largest acceleration (it was saved before the refined method): "
                             "calibrate it again, or use --method paper")

    def rise(self, view: GraphView, x: Expression) -> Rise:
        c = x.component
        return rise_of(view, x, float(self.delta[c]), int(self.sizes[c]), self.fps, self.rf)

    def estimated(self, view: GraphView, seg: Segment, x: Expression, horizon: int) -> Rise:
        c = x.component
        cap = self.st.thresholds.max_expression_s * self.fps
        return estimated_rise(view, seg, x, horizon, self.pool.delays(), self.pool.peaks(), cap,
                              float(self.delta[c]), int(self.sizes[c]), self.fps, self.rf)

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
        o = onset(view, c, x.start, t_p, float(self.delta[c]), fps, rf,
                  math.floor(after) + 1.0 if math.isfinite(after) else -math.inf)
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
        choice = choose(x, [], ctx.candidates, fps, self.st.select, self.st.vote_weight, self.st.w1, self.st.w2,
                        self.st.eps_s, own=own)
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
                bounds.append((2.0 * model.a_max / ((math.pi ** 2 / (2.0 * (a - o) ** 2)) * peak_w), "accel"))
            for q in sorted(own):
                if g_delta[q] != 0:
                    bounds.append((abs(g_rise[q]) / abs(g_delta[q]), str(q)))
            best = min(v for v, _ in bounds)
            name = next(n for v, n in bounds if v <= best + TIE * best)
            return best, name

        def opposite(g_delta: np.ndarray) -> bool:
            return g_delta[c] != 0 and math.copysign(1.0, g_delta[c]) == -sign

        source, owner = None, c
        if choice.winner is not None:
            for q in (choice.winner, c):
                cand = choice.picked.get(q, (None,))[0]
                if cand is not None and opposite(self.pool.graph_values(cand)):
                    source, owner = cand, q
                    break
        best = None
        if source is not None:
            delta = self.pool.displacement(source)
            g_delta = self.pool.graph_values(source)
            alpha, bound = gain_of(delta, g_delta)
            best = (alpha * abs(g_delta[c]), source, delta, g_delta, alpha, bound)
        if best is None or best[0] < 0.5 * self.st.ratio * abs(rise_c):
            at = np.empty_like(model.x0)
            ctx.sample(trig.mirror_time if not trig.known else t_p, at)
            held = np.empty_like(model.x0)
            ctx.sample(float(o), held)
            mine = model.members(c)
            delta = np.zeros_like(model.x0)
            delta[mine] = held[mine] - at[mine]
            g_delta = model.graph_values(delta)
            if opposite(g_delta):
                alpha, bound = gain_of(delta, g_delta)
                reach = alpha * abs(g_delta[c])
                if best is None or reach > best[0]:
                    best = (reach, None, delta, g_delta, alpha, bound)
        if best is None:
            return "no_candidate" if choice.winner is None else "no_opposite"
        _, source, delta, g_delta, alpha, bound = best
        window = Release(float(o), float(a), float(t_p), float(alpha))
        self.reserved.append((float(o), float(hold_end)))
        return RefinedPlan(Trigger(x), trig, choice, window, source, delta, support, weight, bound, ctx.k,
                           sorted(own), g_delta, float(rise_c), owner if source is not None else c)


def largest_size(model, graphs: np.ndarray, expressions: list[list[Expression]]) -> float:
    """The largest size of an eligible trigger of an analysed take (the model's ``size_scale``, R1)."""
    view = ArrayView(graphs)
    rf, th = model.settings.refined, model.settings.thresholds
    sizes = np.bincount(model.label[model.label >= 0], minlength=model.components)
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


def describe(r: Rise) -> dict:
    x = r.expression
    return {"component": x.component, "start": x.start, "end": x.end if math.isfinite(x.end) else None,
            "peak": x.peak, "key_pose": r.peak}


def explicit_rises(frames: list[float], rises: list[list[Rise]], graph_at, amplitude: np.ndarray, source=None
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
        if known.ended or seg.end <= known.known_end or seg.start + th.max_expression_s * planner.fps <= \
                known.known_end:
            return True
        # The onset lies in the neutral band, so the estimated size is at most (seen + delta) * points.
        return (known.known_end - seg.start >= th.min_frames
                and self.seen >= th.trigger_ratio * float(planner.model.amplitude[c])
                and (self.seen + float(planner.delta[c])) * int(planner.sizes[c]) >= planner.size_floor)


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
    if known.known_end - seg.start < th.min_frames:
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
