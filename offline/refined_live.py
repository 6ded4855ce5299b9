"""The refined method's live decision (docs/methods.md R8, R11): when a waiting segment is decided at a finite horizon.

A signed segment that started at a crossing waits (``Waiting``) until ``watch`` decides it: at the first output frame
whose horizon shows it passing the trigger level, lasting R1's shortest rise (or what the lookahead sees past its
start) and eligible, with its key pose estimated from the pool while unknown (``Planner.estimated``); once its
capped view is known, as offline decides it. Offline's ``refined_planning`` and the stream's decider run these same
functions; the plans are then made by ``offline.refined.Planner.plan_all``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Literal

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from offline.graph.pieces import Pieces
from offline.graph.segments import Expression, Segment, expression_of
from offline.horizon import Knowledge, expression_at
from offline.refined import Planner
from offline.rise import GraphView, Rise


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

    def may_decide(self, planner: Planner, seg: Segment, known: Knowledge) -> bool:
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


def watch(
    planner: Planner,
    seg: Segment,
    c: int,
    known: Knowledge,
    view: GraphView,
    spline: Callable[[], CubicHermiteSpline | Pieces],
) -> Rise | Literal[False] | None:
    """R11's finite-horizon rule for one signed segment that started at a crossing: the ``Rise`` when it is
    decided at this frame, None while it must wait, False when it will never be a trigger.

    ``spline()`` gives the graph's interpolant (whole-take spline or the stream's pieces) on ``[s, known_end]``;
    it is called only when a peak must be found.
    """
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
