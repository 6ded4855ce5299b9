"""The refined method on a take (R1-R11): its decisions, on the whole take or as the stream makes them at a horizon
(R8, R11). The rules of one trigger are in ``offline.refined``, their blend (R5, R7, R10) in
``offline.blend.release``."""

from __future__ import annotations

import math
from functools import partial
from operator import getitem

import numpy as np

from offline.analysis import Analysis
from offline.blend.sampling import take_sampler
from offline.errors import TakeError
from offline.graph.segments import Segment
from offline.horizon import knowledge, known_by
from offline.model import Model
from offline.pool import Confirmations, Pool
from offline.refined import Context, Planner, RefinedPlan, explicit_rises, size_order
from offline.refined_live import follow, watch
from offline.rise import ArrayView, Waiting


def plan_refined(
    analysis: Analysis,
    model: Model,
    frames: list[float] | None = None,
    horizon: int | None = None,
    live: int = 0,
) -> tuple[list[RefinedPlan], list[dict]]:
    """The refined method's decisions (R1-R11) on a whole take, or as the stream makes them at lookahead
    ``horizon`` (R8, R11: the loop over output frames ``k``, each trigger decided at the first ``k`` that knows
    it); arguments as :func:`plan_targets`."""
    pool = Pool(model, live)
    confirmed = Confirmations(analysis, model, live)
    planner = Planner(model, pool, horizon)
    total = analysis.graphs.shape[0]
    full = ArrayView(analysis.graphs)
    sample = take_sampler(analysis.filtered())
    st = model.settings
    # An expression's rise reads only frames its capped view covers and 0.5 s before: computed on the whole
    # graphs, it is what every horizon that knows the expression computes.
    rises = [[planner.rise(full, x) for x in per] for per in analysis.expressions]
    plans: list[RefinedPlan] = []
    skipped: list[dict] = []

    def keep(out: list) -> None:
        for item in out:
            (skipped if isinstance(item, dict) else plans).append(item)

    if frames is not None:
        if horizon is not None:
            raise ValueError("explicit frames and a horizon do not go together (the stream plans automatically)")
        for f in frames:
            if not 0 <= f <= total - 1:
                raise TakeError(analysis.source, f"frame {f} is outside the take's frames 0..{total - 1}")
        confirmed.feed(pool, math.inf)
        picks, skipped = explicit_rises(
            frames, rises, lambda f: np.array([float(sp(f)) for sp in analysis.splines]), model.amplitude
        )
        ctx = Context(0, full, rises, pool.current(), sample)
        frame_of = {id(r): f for f, r in reversed(picks)}
        for r in size_order(list({id(r): r for _, r in picks}.values()), model.amplitude):
            keep(planner.plan_all([r], ctx, frame_of[id(r)]))
        return sorted(plans, key=lambda p: p.window.onset), skipped
    if horizon is None:
        confirmed.feed(pool, math.inf)
        ctx = Context(0, full, rises, pool.current(), sample)
        triggers = [
            r
            for per in rises
            for r in per
            if abs(r.expression.value) >= st.thresholds.trigger_ratio * model.amplitude[r.component]
        ]
        keep(planner.plan_all(triggers, ctx))
        return sorted(plans, key=lambda p: p.window.onset), skipped
    reach = st.filter.reach
    if horizon < reach + 2:
        raise ValueError(f"the lookahead must be at least r_f + 2 = {reach + 2} frames, got {horizon}")
    starts = sorted(
        (seg.start, c, seg)
        for c, segs in enumerate(analysis.segments)
        for seg in segs
        if seg.sign != 0 and seg.start_crossing
    )
    pending: list[tuple[Waiting, Segment]] = []
    followed: list[RefinedPlan] = []  # the predicted plans not yet confirmed or aborted (S5)
    i = 0
    for k in range(total):
        known = knowledge(k, horizon, reach, total)
        while i < len(starts) and starts[i][0] <= known.known_end:
            pending.append((Waiting(starts[i][0], starts[i][1]), starts[i][2]))
            i += 1
        if followed:
            follow(planner, followed, full.at(known.known_end), known, k)
            followed = [p for p in followed if p.watch is not None]
        if not pending:
            continue
        confirmed.feed(pool, known.known_end)
        view = full.at(known.known_end)
        decided, waiting = [], []
        for item in pending:
            w, seg = item
            w.update(view)
            seen = (
                seg
                if known.ended or seg.end <= known.known_end
                else Segment(seg.sign, seg.start, math.inf, seg.start_crossing, False)
            )
            if not w.may_decide(planner, seen, known):
                waiting.append(item)
                continue
            got = watch(planner, seg, w.component, known, view, partial(getitem, analysis.splines, w.component))
            if got is None:
                waiting.append(item)
            elif got is not False:
                decided.append(got)
        pending = waiting
        if decided:
            others = [
                [r for r in per if known.ended or known_by(r.expression, model.fps, st.thresholds) <= known.known_end]
                for per in rises
            ]
            made = len(plans)
            keep(planner.plan_all(decided, Context(k, view, others, pool.current(), sample)))
            followed += [p for p in plans[made:] if p.watch is not None]
    return sorted(plans, key=lambda p: p.window.onset), skipped
