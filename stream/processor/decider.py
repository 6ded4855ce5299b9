"""The processor's decide and blend stages (SPEC 9-12, 16; docs/methods.md R1-R11), one class per method.

Each decider runs the offline functions on what the rings hold when output frame ``k`` is about to leave
(``decide``), keeps its plans until their windows are past, and writes frame ``k`` with the same per-frame kernel
offline blends with (``emit``: ``offline.blend.paper.blend_frame``, ``offline.blend.release.release_frame``).
``state`` and ``restore`` take and give back the plans and what waits for a decision.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from offline.blend.paper import Window, blend_frame
from offline.blend.release import Release, SupportRows, release_frame, support_rows
from offline.horizon import Knowledge, expression_at, trigger_frame
from offline.model import Model
from offline.planning import Plan, plan_one
from offline.pool import Pool
from offline.refined import Context, Planner, RefinedPlan
from offline.refined_live import follow, watch
from offline.regions import WeightBounds
from offline.rise import Waiting
from offline.search import Trigger, trigger_order
from stream.processor.filtered import FilterStage, RingView
from stream.processor.segmenter import Segmenter


@dataclass
class PlanEvent:
    """A plan made by the processor: for OSC ``/anticipation/plan`` and reports. ``window`` is the plan's window as
    it was decided: an abort (S5) later changes the plan's own, and a sink that encodes the event later must still
    send what was decided."""

    frame: int  # the output frame whose decisions made it
    plan: Plan | RefinedPlan
    window: Window | Release = field(init=False)

    def __post_init__(self) -> None:
        self.window = self.plan.window


@dataclass(frozen=True, eq=False)
class PaperDeciderState:
    """What the paper's decider holds (copies): the plans whose windows are not past, and the held pose of the
    plan being blended (``held_for``, its place in ``plans``, or None): ``X_f~(s)`` (N, 3), its graph values
    and ``G(Delta)`` (C,)."""

    plans: tuple[Plan, ...]
    held_for: int | None
    held: np.ndarray
    held_g: np.ndarray
    delta_g: np.ndarray


@dataclass(frozen=True, eq=False)
class RefinedDeciderState:
    """What the refined decider holds (copies): the plans whose windows are not past, the segments waiting for
    their decision (R11), and the planner's reservations ``[o, t_p + hold]`` with their participants, and the largest
    end forgotten."""

    plans: tuple[RefinedPlan, ...]
    pending: tuple[Waiting, ...]
    reserved: tuple[tuple[float, float, tuple[int, ...]], ...]
    forgotten: float


def _check_plans(plans, points: int) -> None:
    """ValueError unless every plan's ``Delta`` is (N, 3)."""
    for i, p in enumerate(plans):
        if np.shape(p.displacement) != (points, 3):
            raise ValueError(f"plan {i}'s displacement has shape {np.shape(p.displacement)}, expected {(points, 3)}")


class PaperDecider:
    """SPEC 9-12 and 16: triggers starting in ``(k - 1, k]``, Eq. 1-3, the gain, the hold-and-replay blend."""

    def __init__(self, model: Model, pool: Pool, filt: FilterStage, seg: Segmenter):
        self.model, self.pool, self.filt, self.seg = model, pool, filt, seg
        self.th = model.settings.thresholds
        self.cap = self.th.max_expression_s * model.fps
        self.plans: list[Plan] = []
        n, c = model.points, model.components
        self._held_for: Plan | None = None
        self._held = np.empty((n, 3))
        self._held_g = np.empty(c)
        self._delta_g = np.empty(c)
        self.bounds = WeightBounds.of(model)

    def decide(self, k: int, known: Knowledge) -> list[PlanEvent]:
        """The plans made for output frame ``k``."""
        if self.plans:
            self.plans = [p for p in self.plans if p.window.end > k - 1]
        undecided = self.seg.undecided
        if not undecided or trigger_frame(undecided[0][0]) > k:
            return []
        group = []
        while undecided and trigger_frame(undecided[0][0]) <= k:
            start, c = undecided.popleft()
            if trigger_frame(start) == k:
                group.append((start, c))
        if not group:
            return []
        for c in range(len(self.seg.recent)):
            self.seg.recent_for(c, k)
        typical = self.pool.typical()
        triggers = []
        amplitude = self.model.amplitude
        for start, c in sorted(group):
            segment = self.seg.segment(c, start, known, self.filt.frames)
            if segment is None:
                continue
            pieces = self.filt.pieces(c, start, min(start + self.cap, known.known_end), known.known_end)
            x = expression_at(segment, c, pieces, float(amplitude[c]), self.model.fps, self.th, known, typical)
            if x is not None and abs(x.value) >= self.th.trigger_ratio * amplitude[c]:
                triggers.append(Trigger(x))
        if not triggers:
            return []
        candidates = self.pool.current()
        events = []
        for trig in trigger_order(triggers, amplitude):
            out = plan_one(trig, self.seg.recent, candidates, self.pool, self.plans)
            if not isinstance(out, str):
                self.plans.append(out)
                events.append(PlanEvent(k, out))
        return events

    aborted = 0  # the paper's method decides nothing on a rise's first frames: nothing to abort (S5)

    def take_aborts(self) -> tuple:
        """The wind-ups aborted since the last call: none."""
        return ()

    def state(self) -> PaperDeciderState:
        """The decider's state as a value (copies)."""
        plans = copy.deepcopy(self.plans)
        held_for = next((i for i, p in enumerate(self.plans) if p is self._held_for), None)
        return PaperDeciderState(tuple(plans), held_for, self._held.copy(), self._held_g.copy(), self._delta_g.copy())

    def restore(self, state: PaperDeciderState) -> None:
        """Take over ``state`` (copied); ValueError when it was made for another model's sizes."""
        n, c = self.model.points, self.model.components
        _check_plans(state.plans, n)
        shapes = {"held": (state.held, (n, 3)), "held_g": (state.held_g, (c,)), "delta_g": (state.delta_g, (c,))}
        for name, (a, shape) in shapes.items():
            if np.shape(a) != shape:
                raise ValueError(f"the decider's {name} has shape {np.shape(a)}, expected {shape}")
        if state.held_for is not None and not 0 <= state.held_for < len(state.plans):
            raise ValueError(f"the held pose is for plan {state.held_for} of {len(state.plans)}")
        self.plans = copy.deepcopy(list(state.plans))
        self._held_for = None if state.held_for is None else self.plans[state.held_for]
        self._held = np.array(state.held, dtype=np.float64)
        self._held_g = np.array(state.held_g, dtype=np.float64)
        self._delta_g = np.array(state.delta_g, dtype=np.float64)

    def emit(self, k: int, out: np.ndarray) -> np.ndarray:
        """Output frame ``k`` (stabilised) into ``out`` (N, 3); returns its graph values (C,)."""
        for p in self.plans:
            if p.window.start <= k < p.window.end:
                held, g_held, g_delta = self._held_pose(p)
                phi, f = blend_frame(
                    self.filt.sample, held, self.filt.xf[k], p.window, p.displacement, k, out, self.bounds
                )
                if self.bounds is not None:  # a blendshape model: G by projection of the clipped frame
                    return self.filt.project(out)
                # G is linear in the pose: the output's graph values from the graphs', not another projection.
                if phi == p.window.start:
                    return g_delta * f + g_held
                g = np.empty_like(g_held)
                self.filt.graphs_at(phi, g)
                return g
        np.copyto(out, self.filt.xf[k])
        return self.filt.g[k].copy()

    def _held_pose(self, plan: Plan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``X_f~(s)`` of a plan's window (``phi = s`` over ``[s, a]``), its graph values and ``G(Delta)``,
        read once per plan."""
        if self._held_for is not plan:
            self.filt.sample(plan.window.start, self._held)
            self.filt.graphs_at(plan.window.start, self._held_g)
            self._delta_g = self.pool.graph_values(plan.source)
            self._held_for = plan
        return self._held, self._held_g, self._delta_g


class RefinedDecider:
    """R8, R11: every waiting segment decided at the first frame whose horizon knows it (``refined_live.watch``, then
    ``Planner.plan_all`` in size order); the wind-up and release blend (``offline.blend.release.release_frame``)."""

    def __init__(self, model: Model, pool: Pool, filt: FilterStage, seg: Segmenter, planner: Planner):
        self.model, self.pool, self.filt, self.seg, self.planner = model, pool, filt, seg, planner
        self.cap = model.settings.thresholds.max_expression_s * model.fps
        self.plans: list[RefinedPlan] = []
        self.pending: list[Waiting] = []
        self.aborted = 0  # wind-ups aborted (S5)
        self._aborts: list[tuple[int, RefinedPlan]] = []
        self._scratch = np.empty((model.points, 3))
        # Each plan's support laid out for the blend (`support_rows`), made at its first blended frame: id -> (plan,
        # rows), the plan kept so that an id is never taken for another plan's.
        self._rows: dict[int, tuple[RefinedPlan, SupportRows]] = {}

    def decide(self, k: int, known: Knowledge) -> list[PlanEvent]:
        """The plans made for output frame ``k``."""
        view = None  # the graphs as this frame knows them, made when read
        if self.plans:
            self.plans = [p for p in self.plans if p.window.end > k - 1]
            if len(self._rows) > len(self.plans):
                self._rows = {id(p): self._rows[id(p)] for p in self.plans if id(p) in self._rows}
            if any(p.watch is not None for p in self.plans):
                view = RingView(self.filt, known.known_end)
                gone = follow(self.planner, self.plans, view, known, k)
                self.aborted += len(gone)
                self._aborts += [(k, p) for p in gone]
        undecided = self.seg.undecided
        while undecided:
            self.pending.append(Waiting(*undecided.popleft()))
        if not self.pending:
            return []
        if view is None:
            view = RingView(self.filt, known.known_end)
        decided, waiting = [], []
        for w in self.pending:
            start, c = w.start, w.component
            segment = self.seg.segment(c, start, known, self.filt.frames)
            if segment is None:
                continue
            w.update(view)
            if not w.may_decide(self.planner, segment, known):
                waiting.append(w)
                continue
            # The pieces on the segment's capped view as far as known, built only when watch needs them.
            pieces = partial(self.filt.pieces, c, start, min(start + self.cap, known.known_end), known.known_end)
            got = watch(self.planner, segment, c, known, view, pieces)
            if got is None:
                waiting.append(w)
            elif got is not False:
                decided.append(got)
        self.pending = waiting
        if not decided:
            return []
        for c in range(len(self.seg.recent)):
            self.seg.recent_for(c, k)
        ctx = Context(k, view, self.seg.recent_rises, self.pool.current(), self.filt.sample)
        events = []
        for out in self.planner.plan_all(decided, ctx):
            if not isinstance(out, dict):
                self.plans.append(out)
                events.append(PlanEvent(k, out))
        return events

    def take_aborts(self) -> Sequence[tuple[int, RefinedPlan]]:
        """The (output frame, plan) of the wind-ups aborted since the last call (called every frame: nothing new
        allocated when there are none)."""
        if not self._aborts:
            return ()
        out, self._aborts = self._aborts, []
        return out

    def state(self) -> RefinedDeciderState:
        """The decider's state as a value (copies), with its planner's reservations."""
        return RefinedDeciderState(
            tuple(copy.deepcopy(self.plans)),
            tuple(copy.deepcopy(self.pending)),
            tuple(self.planner.reserved),
            self.planner.forgotten,
        )

    def restore(self, state: RefinedDeciderState) -> None:
        """Take over ``state`` (copied), the planner's reservations too; ValueError when it was made for another
        model's sizes."""
        _check_plans(state.plans, self.model.points)
        self.plans = copy.deepcopy(list(state.plans))
        self.pending = copy.deepcopy(list(state.pending))
        everyone = tuple(range(self.model.components))
        # A state saved before reservations named their participants: each held every point.
        self.planner.reserved = [
            (float(r[0]), float(r[1]), tuple(int(q) for q in r[2]) if len(r) > 2 else everyone) for r in state.reserved
        ]
        self.planner.forgotten = float(state.forgotten)

    def emit(self, k: int, out: np.ndarray) -> np.ndarray:
        """Output frame ``k`` (stabilised) into ``out`` (N, 3); returns its graph values (C,). Every window at ``k``
        writes its own points (R3: those of two windows at one frame never meet)."""
        supports: list[SupportRows] = []
        x_f = self.filt.xf[k]
        for p in self.plans:
            window = p.window
            if window.onset <= k <= window.last:
                if not supports and p.support.size != out.shape[0]:
                    np.copyto(out, x_f)  # the points no window at k blends (a whole support copies)
                rows = self._rows_of(p)
                supports.append(rows)
                release_frame(
                    self.filt.sample,
                    x_f,
                    window,
                    p.displacement,
                    p.support,
                    p.weight,
                    k,
                    out,
                    self._scratch,
                    self.planner.bounds,
                    rows,
                    self.filt.xf.__getitem__,
                )
        if not supports:
            np.copyto(out, x_f)
            return self.filt.g[k].copy()
        return self.filt.project_blend(out, k, supports)

    def _rows_of(self, plan: RefinedPlan) -> SupportRows:
        """The plan's support laid out for the blend (`support_rows`), made at its first blended frame."""
        got = self._rows.get(id(plan))
        if got is None or got[0] is not plan:
            got = self._rows[id(plan)] = (plan, support_rows(plan.support, plan.weight, plan.displacement))
        return got[1]
