"""The paper's planning (SPEC steps 9-11, with step 12's gain and window): a take's targets, on the whole take or as
the stream decides them at a horizon (16-17), and one trigger's plan (``plan_one``, which the stream calls too)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offline.analysis import Analysis
from offline.blend.paper import Window, gain
from offline.errors import TakeError
from offline.graph.segments import Expression, Segment
from offline.horizon import expression_at, knowledge, known_by, trigger_frame
from offline.model import Model
from offline.pool import Confirmations, Pool
from offline.search import Candidate, Choice, Trigger, choose, explicit_trigger, trigger_order


@dataclass
class Plan:
    """One planned target: the trigger, what SPEC 10-11 chose, and the blend."""

    trigger: Trigger
    choice: Choice
    window: Window
    source: Candidate
    displacement: np.ndarray

    @property
    def source_frame(self) -> float:
        return self.source.peak

    @property
    def winner(self) -> int:
        winner = self.choice.winner
        assert winner is not None  # a plan is made only for a choice with a winner
        return winner


def plan_one(
    trig: Trigger,
    by_component: list[list[Expression]],
    candidates: list[Candidate],
    pool: Pool,
    plans: list[Plan],
) -> Plan | str:
    """SPEC steps 10-12 for one trigger: its plan, or the reason it is skipped."""
    model = pool.model
    st = model.settings
    x = trig.expression
    if any(p.window.start <= x.start < p.window.end for p in plans):
        return "inside_window"
    choice = choose(x, by_component, candidates, model.fps, st.select, st.vote_weight, st.w1, st.w2, st.eps_s)
    if choice.winner is None:
        return "no_candidate"
    source = choice.picked[choice.winner][0]
    displacement = pool.displacement(source)
    g_source_all = pool.graph_values(source)
    ids = sorted(choice.own)
    g_own = np.array([choice.own[q].value for q in ids])
    alpha = gain(
        st.ratio,
        choice.own[choice.winner].value,
        float(g_source_all[choice.winner]),
        g_own,
        g_source_all[ids],
        st.max_gain,
    )
    window = Window(start=x.start, duration=x.duration, rho=st.ratio, alpha=alpha)
    return Plan(trig, choice, window, source, displacement)


def _describe(x: Expression) -> dict:
    return {"component": x.component, "start": x.start, "end": x.end if math.isfinite(x.end) else None, "peak": x.peak}


def plan_targets(
    analysis: Analysis,
    model: Model,
    frames: list[float] | None = None,
    horizon: int | None = None,
    live: int = 0,
) -> tuple[list[Plan], list[dict]]:
    """SPEC steps 9-12 without the blend: which windows get which anticipation.

    Parameters
    ----------
    frames : explicit targets, or None for every automatic trigger.
    horizon : int | None
        The lookahead ``L`` whose decisions to make (SPEC 17); None is infinite (the whole take known).
    live : int
        Live additions to the bank: at most this many confirmed expressions per component and sign
        (0: off).

    Returns
    -------
    plans : list of Plan, in order of start.
    skipped : list of dicts ``{frame, trigger, reason}``.
    """
    skipped: list[dict] = []
    plans: list[Plan] = []
    total = analysis.graphs.shape[0]
    pool = Pool(model, live)
    confirmed = Confirmations(analysis, model, live)
    if frames is not None:
        if horizon is not None:
            raise ValueError("explicit frames and a horizon do not go together (the stream plans automatically)")
        triggers = []
        for f in frames:
            if not 0 <= f <= total - 1:
                raise TakeError(analysis.source, f"frame {f} is outside the take's frames 0..{total - 1}")
            at = np.array([float(sp(f)) for sp in analysis.splines])
            hit = explicit_trigger(f, analysis.expressions, at, model.amplitude)
            if hit is None:
                skipped.append({"frame": f, "trigger": None, "reason": "no_expression"})
            else:
                triggers.append(Trigger(hit, f))
        confirmed.feed(pool, math.inf)
        candidates = pool.current()
        for trig in trigger_order(triggers, model.amplitude):
            out = plan_one(trig, analysis.expressions, candidates, pool, plans)
            if isinstance(out, str):
                skipped.append({"frame": trig.frame, "trigger": _describe(trig.expression), "reason": out})
            else:
                plans.append(out)
        return plans, skipped
    st = model.settings
    reach = st.filter.reach
    if horizon is not None and horizon < reach + 2:
        raise ValueError(f"the lookahead must be at least r_f + 2 = {reach + 2} frames, got {horizon}")
    starts = sorted(
        (seg.start, c, seg)
        for c, segs in enumerate(analysis.segments)
        for seg in segs
        if seg.sign != 0 and seg.start_crossing
    )
    i = 0
    while i < len(starts):
        k = trigger_frame(starts[i][0])
        group = []
        while i < len(starts) and trigger_frame(starts[i][0]) == k:
            group.append(starts[i])
            i += 1
        known = knowledge(k, horizon, reach, total)
        confirmed.feed(pool, known.known_end)
        candidates = pool.current()
        typical = pool.typical()
        triggers = []
        for _, c, seg in group:
            if not (known.ended or seg.end <= known.known_end):
                # Its end lies past the horizon: unknown, as the stream sees it.
                seg = Segment(seg.sign, seg.start, math.inf, seg.start_crossing, False)
            x = expression_at(
                seg, c, analysis.splines[c], float(model.amplitude[c]), model.fps, st.thresholds, known, typical
            )
            if x is not None and abs(x.value) >= st.thresholds.trigger_ratio * model.amplitude[c]:
                triggers.append(Trigger(x))
        if not triggers:
            continue
        by_component = [
            [x for x in exprs if known.ended or known_by(x, model.fps, st.thresholds) <= known.known_end]
            for exprs in analysis.expressions
        ]
        for trig in trigger_order(triggers, model.amplitude):
            out = plan_one(trig, by_component, candidates, pool, plans)
            if isinstance(out, str):
                skipped.append({"frame": None, "trigger": _describe(trig.expression), "reason": out})
            else:
                plans.append(out)
    return plans, skipped
