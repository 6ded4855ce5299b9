"""The refined method's live decision (docs/methods.md R8, R11): when a waiting segment is decided at a finite horizon.

A signed segment that started at a crossing waits (``Waiting``) until ``watch`` decides it: at the first output frame
whose horizon shows it passing the trigger level, lasting R1's shortest rise (or what the lookahead sees past its
start) and eligible, with its key pose estimated from the pool while unknown (``Planner.estimated``); once its
capped view is known, as offline decides it. Before its graph reaches the trigger level, a rise whose speed predicts
it (``offline.rise.predicted_top``, S5) is decided on its first frames, one that has lasted the wait at
``confirm_share`` of the level is decided then (a visible action), and ``follow`` aborts a wind-up whose rise stops
short. Offline's ``refined_planning`` and the stream's decider run these same functions; the plans are then made by
``offline.refined.Planner.plan_all``.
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
from offline.refined import Planner, RefinedPlan
from offline.rise import GraphView, Rise, predicted_top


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
    if known.known_end - seg.start < planner.predict_frames:
        return None
    lo, hi = math.ceil(seg.start), math.floor(known.known_end)
    if hi < lo:
        return None
    level = th.trigger_ratio * amplitude
    seen = float(np.abs(view.samples(c, lo, hi)).max())
    waited = known.known_end - seg.start >= planner.wait_frames
    predicted = not waited or seen < level
    # A rise that has lasted the wait and reached confirm_share of the level is a visible action: decided now (and
    # followed as a predicted one, already confirmed), not when its graph at last creeps up to the level.
    visible = planner.predicting and waited and seen >= planner.rf.confirm_share * level
    if predicted and not visible:
        if predicted_top(planner, seg, c, known.known_end, view) < planner.rf.predict_margin * level:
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
    return replace(r, expression=x, predicted=predicted)


def follow(planner: Planner, plans: list[RefinedPlan], view: GraphView, known: Knowledge, k: int) -> list[RefinedPlan]:
    """S5: the predicted plans' rises as output frame ``k`` knows them; returns the plans aborted now. A predicted rise
    whose graph reaches ``confirm_share`` of the trigger level is confirmed (followed no more: a visible action,
    if not quite a trigger). One that falls back by ``hump_drop`` of its largest ``|G|`` first, or has stopped
    rising at its estimated key pose (or at its window's release end, when sooner), or is still short when the take
    ends, was a twitch: its window releases into
    the input from ``k`` from where it is, over ``abort_fade_s`` or twice the wind-up's length
    (`Release.aborted`), past its reservation up to the next one (`Planner.fade_room`). Plans whose windows are
    past (``end <= k - 1``) are followed no more."""
    rf, th, amplitude = planner.rf, planner.st.thresholds, planner.model.amplitude
    out = []
    for p in plans:
        w = p.watch
        if w is None:
            continue
        if p.window.end <= k - 1:
            p.watch = None
            continue
        w.update(view)
        if w.seen >= rf.confirm_share * th.trigger_ratio * float(amplitude[w.component]):
            p.watch = None  # a visible action, if not quite a trigger: its wind-up stays
            continue
        sign = p.rise.expression.sign
        fell = sign * w.last <= (1.0 - rf.hump_drop) * w.seen
        stopped = known.known_end >= min(p.rise.peak, p.window.peak) and sign * (w.last - w.before) <= 0.0
        if not (fell or stopped or known.ended):
            continue
        p.watch = None
        if k < p.window.peak:  # else it is over already
            # Over at least twice the wind-up's length (e falls no faster than the wind-up raised it), past
            # R3's reservation when the next window begins later; the reservation then ends with the fade.
            win = p.window
            fade = max(rf.abort_fade_s * planner.fps, 2.0 * (win.anticipation_end - win.onset))
            p.window = win.aborted(k, fade, planner.fade_room(p))
            planner.settle(p)
            p.aborted = k
            out.append(p)
    return out
