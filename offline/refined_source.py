"""The source of one refined target: its direction, its gain and the counter-pose (docs/methods.md R4, R6, R10; B2).

Once a trigger's onset and participants are known (``Facts``, made by ``offline.refined``), the vote's source is
kept when it moves the trigger's component against its rise (R4) and is sized by R6's gain; for a blendshape model
whose weights leave that source no room, the region's own expressions of the other sign are tried; the
counter-pose (R10) is used when no source reaches ``rho / 2`` of the rise, or when it reaches further. Each
candidate source becomes an ``Option``; ``source_of`` returns the one used, or why there is none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from offline.blend.release import Release
from offline.blend.sampling import Sampler
from offline.graph.pieces import TIE
from offline.model import Model
from offline.regions import SIZE_SHARE, WeightBounds, project_on_axis
from offline.rise import Rise
from offline.search import Candidate, Choice
from offline.settings import Settings


class SourcePool(Protocol):
    """The pool as a source reads it (``offline.pool.Pool``)."""

    def displacement(self, cand: Candidate) -> np.ndarray:
        """``Delta`` (N, 3) of a candidate's face."""
        ...

    def graph_values(self, cand: Candidate) -> np.ndarray:
        """``G(Delta)`` (C,) of a candidate's face."""
        ...


class PlannerParts(Protocol):
    """What these rules read of the planner (``offline.refined.Planner``)."""

    @property
    def model(self) -> Model: ...

    @property
    def pool(self) -> SourcePool: ...

    @property
    def st(self) -> Settings: ...

    @property
    def bounds(self) -> WeightBounds | None: ...


@dataclass(frozen=True)
class Facts:
    """One trigger's facts once its onset and participants are known (R2, R3, R5): what its source is found from.

    Attributes
    ----------
    rise : Rise
        The trigger's.
    onset : int
        ``o``, R2's onset (moved to the decision frame when that is later, R8).
    anticipation_end : float
        R3's ``a`` (``offline.refined.hold_of``; ``o`` for a fast rise's lead).
    rise_c : float
        ``G_c(t_p) - G_c(o)``, signed.
    whole_c : float
        The whole rise, ``G_c(t_w) - G_c(o)`` with ``t_w`` the key pose without S1's knee
        (``offline.rise.whole_rise``; an estimated key pose is one already): what R6's ``rho`` sizes the
        wind-up by, so that a rise keyed at its knee winds up by a share of the action the eye sees, as one keyed
        at its top does.
    participants : dict[int, Rise]
        The trigger's component first, then its companions (R3, after R10's moving test).
    g_rise : dict[int, float]
        Each participant's rise from the onset, ``G_q(t_p,q) - G_q(o)``.
    support : (K,) int64
        R5's points with ``w > 0``, ascending.
    weight : (K,) float64
        Their weights ``w``.
    held : (N, 3) float64 | None
        ``X_f~(o)`` for a blendshape model (B2); None for a model of points.
    rise_size : float
        For a blendshape model, the largest rise of a channel of the trigger's region (B2's size bound); else 0.
    lead : float
        A fast rise's wind-up before its onset, in frames (then ``anticipation_end`` is ``o``); 0 otherwise.
    extreme_scale : float
        An estimated rise's extreme read this much beyond what is seen of it (``offline.refined.extreme_scale``);
        1 for a known key pose.
    natural : float
        How far the input itself already moves the trigger's component against the rise over a fast rise's lead,
        ``max_u -sign (G_c(u) - G_c(ceil(o - lead)))`` over the lead's samples, at least 0 (0 without a lead):
        there the input plays under the wind-up (it is not held), so the wind-up the eye sees is this and the
        blend's together.
    release_end : float
        Where the window's release ends (``offline.refined.hold_of``): ``t_p``, or ``o + (a - o) / rho`` for a
        re-timing whose hold is not rho of the rise; NaN reads as ``t_p``.
    """

    rise: Rise
    onset: int
    anticipation_end: float
    rise_c: float
    participants: dict[int, Rise]
    g_rise: dict[int, float]
    support: np.ndarray
    weight: np.ndarray
    held: np.ndarray | None
    rise_size: float
    lead: float = 0.0
    extreme_scale: float = 1.0
    whole_c: float = math.nan
    natural: float = 0.0
    release_end: float = math.nan

    @property
    def sized_by(self) -> float:
        """``|whole_c|`` (``|rise_c|`` when it is not known): the rise R6's ``rho`` is a share of."""
        return abs(self.rise_c) if math.isnan(self.whole_c) else abs(self.whole_c)

    def depth(self, ratio: float) -> float:
        """R6's depth for the blend's wind-up: ``ratio`` (rho) of the whole rise, less the input's own (`natural`),
        at least 0 (where the performer's own wind-up reaches it, the window holds the lead and adds nothing)."""
        return max(ratio * self.sized_by - self.natural, 0.0)

    @property
    def component(self) -> int:
        return self.rise.component

    @property
    def sign(self) -> float:
        """The sign of the trigger's rise."""
        return math.copysign(1.0, self.rise_c)

    def window(self, alpha: float) -> Release:
        """The wind-up and release these facts plan, with gain ``alpha``: over ``[o, release_end]``, re-timed; a
        fast rise's over ``[o - lead, t_p]``, its wind-up ending at the onset ``o``, not re-timed."""
        o = float(self.onset)
        t_p = float(self.rise.peak) if math.isnan(self.release_end) else float(self.release_end)
        if self.lead > 0:
            return Release(o - self.lead, o, t_p, alpha, retimed=False)
        return Release(o, float(self.anticipation_end), t_p, alpha)


@dataclass(frozen=True)
class Option:
    """A source with its gain: ``source`` the pool's candidate, or None for the counter-pose; ``delta`` (N, 3) its
    ``Delta`` and ``g_delta`` (C,) ``G(Delta)``; ``alpha`` and the ``bound`` that set it (R6); ``reach`` the wind-up's
    depth on the trigger's graph; ``owner`` the component whose candidate it is (the trigger's for the
    counter-pose)."""

    reach: float
    source: Candidate | None
    delta: np.ndarray
    g_delta: np.ndarray
    alpha: float
    bound: str
    owner: int


def opposite(facts: Facts, g_delta: np.ndarray) -> bool:
    """R4: ``G_c(Delta)`` moves the trigger's component against its rise."""
    c = facts.component
    return bool(g_delta[c] != 0 and math.copysign(1.0, g_delta[c]) == -facts.sign)


def reach(parts: PlannerParts, facts: Facts, delta: np.ndarray, g_delta: np.ndarray, alpha: float) -> float:
    """The wind-up's depth against the rise on the trigger's graph: ``alpha |G_c(Delta)|``; for a blendshape model,
    what B2's clipping leaves of it at the extreme ``X_f~(o) + alpha Delta``."""
    c = facts.component
    if facts.held is None or parts.bounds is None:
        return alpha * abs(g_delta[c])
    wound = parts.bounds.wind_up(facts.held, delta, alpha, facts.support)
    return -facts.sign * float(parts.model.graph_values(wound)[c])


def gain(
    parts: PlannerParts, facts: Facts, delta: np.ndarray, g_delta: np.ndarray, clip_rho: bool
) -> tuple[float, str]:
    """R6: ``alpha = min(max_gain, rho |rise| / |G_c(Delta)|, accel, min_{q != c} |rise_q| / |G_q(Delta)|)``
    (and B2's size bound for a blendshape model), with the name of the bound that set it (the first within ``TIE``).

    ``accel = 2 a_max / (max|e''| max_n |w_n Delta_n|)`` (``Release.curvature``). With ``clip_rho``,
    a gain set by ``rho`` is found on what B2's clipping leaves (`clipped_gain`).
    """
    st, c, support = parts.st, facts.component, facts.support
    bounds = [(st.max_gain, "max_gain")]
    if g_delta[c] != 0:
        bounds.append((facts.depth(st.ratio) / abs(g_delta[c]), "rho"))
    d = np.take(delta, support, axis=0)  # one gather (indexing rows by an array twice cost more than the sum)
    norms = np.sqrt(np.einsum("nk,nk->n", d, d))
    peak_w = float((norms * facts.weight).max()) if support.size else 0.0
    if peak_w > 0:
        bounds.append((2.0 * parts.model.a_max / (facts.window(1.0).curvature() * peak_w), "accel"))
    # The trigger's own rise bounds it through rho (on what B2's clipping leaves, for weights), so its own term here
    # would only cap clipped_gain below rho's depth: the other participants' rises bound it.
    for q in sorted(facts.participants):
        if q != c and g_delta[q] != 0:
            bounds.append((abs(facts.g_rise[q]) / abs(g_delta[q]), str(q)))
    if facts.held is not None and parts.bounds is not None:
        limit = SIZE_SHARE * facts.rise_size
        bounds.append((parts.bounds.size_gain(facts.held, delta, support, limit), "size"))
    best = float(min(v for v, _ in bounds))
    name = next(n for v, n in bounds if v <= best + TIE * best)
    if best == 0.0 and facts.natural > 0.0 and facts.depth(st.ratio) == 0.0:
        return 0.0, "performed"  # the input's own wind-up over the lead reaches rho's depth: the blend adds none
    if name == "rho" and clip_rho:
        return clipped_gain(parts, facts, delta, g_delta, best, [b for b in bounds if b[1] != "rho"])
    return best, name


def clipped_gain(
    parts: PlannerParts,
    facts: Facts,
    delta: np.ndarray,
    g_delta: np.ndarray,
    alpha: float,
    others: list[tuple[float, str]],
) -> tuple[float, str]:
    """R6's rho for weights, on what B2's clipping leaves: the least gain whose clipped wind-up reaches ``rho`` of
    the rise, within the other bounds (weights resting at 0 have no room below it, so the channels that have room
    go further)."""
    want = facts.depth(parts.st.ratio) * (1.0 - TIE)
    top = min(v for v, _ in others)
    if top <= alpha or reach(parts, facts, delta, g_delta, alpha) >= want:
        return alpha, "rho"
    if reach(parts, facts, delta, g_delta, top) < want:
        return top, next(n for v, n in others if v <= top + TIE * top)
    lo, hi = alpha, top
    for _ in range(48):  # the clipped reach is piecewise linear in the gain: bisection to ~1e-14
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if reach(parts, facts, delta, g_delta, mid) >= want else (mid, hi)
    return hi, "rho"


def option(
    parts: PlannerParts,
    facts: Facts,
    source: Candidate | None,
    delta: np.ndarray,
    g_delta: np.ndarray,
    owner: int,
    clip_rho: bool,
) -> Option:
    """A source sized by `gain`, with its `reach`."""
    alpha, bound = gain(parts, facts, delta, g_delta, clip_rho)
    return Option(reach(parts, facts, delta, g_delta, alpha), source, delta, g_delta, alpha, bound, owner)


def still_references(parts: PlannerParts, delta: np.ndarray, g_delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Delta`` without its part on the stabilisation's references, and its ``G``: R5 never moves them, so R4 and
    R6 read what the blend applies."""
    fixed = parts.model.reference_index
    if fixed.size == 0 or not delta[fixed].any():
        return delta, g_delta
    delta = delta.copy()
    delta[fixed] = 0.0
    return delta, parts.model.graph_values(delta)


def pool_option(parts: PlannerParts, facts: Facts, choice: Choice) -> Option | None:
    """R4: the vote's winner's candidate when it moves the trigger against its rise, else the trigger component's
    own; None when neither does (or no component has a candidate)."""
    if choice.winner is None:
        return None
    for q in (choice.winner, facts.component):
        cand = choice.picked.get(q, (None,))[0]
        if cand is None:
            continue
        delta, g_delta = still_references(parts, parts.pool.displacement(cand), parts.pool.graph_values(cand))
        if opposite(facts, g_delta):
            return option(parts, facts, cand, delta, g_delta, q, facts.held is not None)
    return None


def antagonist_option(
    parts: PlannerParts, facts: Facts, candidates: list[Candidate], best: Option | None
) -> Option | None:
    """For a blendshape model whose weights near their bounds leave the vote's source no room: the region's own
    expressions of the other sign (its antagonists: a pucker before a smile), the deepest clipped wind-up kept
    (``best`` unless one reaches further)."""
    c = facts.component
    for cand in candidates:
        if cand.component != c:
            continue
        delta, g_delta = still_references(parts, parts.pool.displacement(cand), parts.pool.graph_values(cand))
        if not opposite(facts, g_delta):
            continue
        got = option(parts, facts, cand, delta, g_delta, c, facts.held is not None)
        if best is None or got.reach > best.reach:
            best = got
    return best


def counter_pose(parts: PlannerParts, facts: Facts, sample: Sampler) -> Option | None:
    """R10's counter-pose: ``Delta = -(X_f~(t_p) - X_f~(o))`` on the trigger's points and 0 elsewhere (for a
    blendshape model, B1: its projection on the region's axis); None when it does not move the trigger against
    its rise. An estimated ``t_p`` reads the expression's extreme at the rise's ``mirror_time``, never before the
    onset."""
    model, trig, c = parts.model, facts.rise, facts.component
    at = np.empty_like(model.x0)
    sample(trig.extreme_from(facts.onset), at)
    held = facts.held
    if held is None:
        held = np.empty_like(model.x0)
        sample(float(facts.onset), held)
    mine = model.members(c)
    delta = np.zeros_like(model.x0)
    delta[mine] = facts.extreme_scale * (held[mine] - at[mine])
    delta[model.reference_index] = 0.0  # R5 never moves them
    if parts.bounds is not None:
        project_on_axis(delta, model.axis, mine)  # B1: -(u u^T)(W(t_p) - W(o)) on the region
    g_delta = model.graph_values(delta)
    if not opposite(facts, g_delta):
        return None
    # The counter-pose knows X_f~(o) for a model of points too, so a gain set by rho goes through clipped_gain
    # there as well (where the clipped reach is the plain one, so it changes alpha at most at a rounding tie).
    return option(parts, facts, None, delta, g_delta, c, True)


def source_of(
    parts: PlannerParts, facts: Facts, choice: Choice, candidates: list[Candidate], sample: Sampler
) -> Option | str:
    """The option a target uses (R4, then B2's antagonists, then R10's counter-pose, whichever reaches furthest
    once one falls short of half its depth, `Facts.depth`), or why there is none: ``no_candidate``,
    ``no_opposite``, or ``no_room`` (weights at their bounds: the wind-up would be clipped away, leaving only a
    delay)."""
    floor = 0.5 * facts.depth(parts.st.ratio)
    best = pool_option(parts, facts, choice)
    if parts.bounds is not None and (best is None or best.reach < floor):
        best = antagonist_option(parts, facts, candidates, best)
    if best is None or best.reach < floor:
        counter = counter_pose(parts, facts, sample)
        if counter is not None and (best is None or counter.reach > best.reach):
            best = counter
    if best is None:
        return "no_candidate" if choice.winner is None else "no_opposite"
    if parts.bounds is not None and best.reach < floor:
        return "no_room"
    return best
