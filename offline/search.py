"""Choosing the anticipation: triggers, Eq. 1 per component, Eq. 2 / Eq. 3 across them (paper 4.4).

SPEC steps 9-11. Everything here works on expressions and graph values, never on the take itself, so the
stream can run the same functions on what it knows at its horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from offline.graph.pieces import TIE
from offline.graph.segments import Expression

TIME_TIE = 1e-9  # starts within this many frames are equal (SPEC 9)


def ties_best(values: np.ndarray, best: float) -> np.ndarray:
    """(K,) bool: values that tie with ``best``, ``|v - b| <= 1e-9 |b|`` (SPEC preamble)."""
    return np.abs(values - best) <= TIE * abs(best)


@dataclass(frozen=True)
class Candidate:
    """An expression of the pool that may serve as anticipation.

    ``index`` points into the pool (the model's bank), where its whole-face displacement is kept.
    """

    index: int
    component: int
    sign: int
    peak: float
    value: float
    duration: float
    delay: float = float("nan")  # t_p - s, the key pose's delay after the start (R8's median)


class Candidates(list):
    """The candidates of a pool in its order, with each component's own (in the same order) looked up once: Eq. 1
    reads one component's at a time, and a scan of the whole bank per participant was most of a decision's
    search. ``by_component`` is the pool's grouping when the list was made (`offline.pool.Pool.current`)."""

    def __init__(self, candidates: list[Candidate], by_component: dict[int, list[Candidate]]):
        super().__init__(candidates)
        self.by_component = by_component

    def of_component(self, c: int) -> list[Candidate]:
        return self.by_component.get(c, [])


def by_component(candidates: list[Candidate]) -> dict[int, list[Candidate]]:
    """Each component's candidates, in their order."""
    out: dict[int, list[Candidate]] = {}
    for k in candidates:
        out.setdefault(k.component, []).append(k)
    return out


@dataclass(frozen=True)
class Trigger:
    """An expression to anticipate, and the explicit frame that chose it (None when automatic)."""

    expression: Expression
    frame: float | None = None


@dataclass
class Choice:
    """The outcome of SPEC steps 10-11 for one trigger.

    Attributes
    ----------
    own : dict[int, Expression]
        ``i_q`` of every component taking part.
    picked : dict[int, tuple[Candidate, float]]
        ``j_q`` and its Eq. 1 cost, for the components that have a candidate.
    scores : dict[int, float]
        Eq. 3 score (or Eq. 2 difference with ``select="max"``) of each component with a candidate.
    winner : int | None
        ``l``; None when no component has a candidate.
    """

    own: dict[int, Expression]
    picked: dict[int, tuple[Candidate, float]] = field(default_factory=dict)
    scores: dict[int, float] = field(default_factory=dict)
    winner: int | None = None


def explicit_trigger(
    frame: float, by_component: list[list[Expression]], graph_at: np.ndarray, amplitude: np.ndarray
) -> Expression | None:
    """The expression a user-selected frame ``f`` points at (SPEC 9).

    Parameters
    ----------
    frame : float
    by_component : per component, its expressions in time order.
    graph_at : (C,) float
        ``G_c(f)`` of every component.
    amplitude : (C,) float
        ``A_c``.

    Returns
    -------
    Among the components with an expression whose capped view ``[s, s + I~]`` contains ``f`` (the earlier
    if two), the one with the largest ``|G_c(f)| / A_c``; ties: lower component. None when there is none.
    """
    best: Expression | None = None
    best_ratio = -np.inf
    for c, exprs in enumerate(by_component):
        hit = next((x for x in exprs if x.start <= frame <= x.start + x.duration), None)
        if hit is None or amplitude[c] <= 0:
            continue
        ratio = abs(graph_at[c]) / amplitude[c]
        if best is None or (ratio > best_ratio and not abs(ratio - best_ratio) <= TIE * abs(best_ratio)):
            best, best_ratio = hit, ratio
    return best


def trigger_order(triggers: list[Trigger], amplitude: np.ndarray) -> list[Trigger]:
    """Triggers in order of start (within 1e-9 equal; ties: larger ``|G(t_i)| / A_c``, then lower component)."""

    def ratio(t: Trigger) -> float:
        return abs(t.expression.value) / amplitude[t.expression.component]

    by_start = sorted(triggers, key=lambda x: x.expression.start)
    ordered: list[Trigger] = []
    i = 0
    while i < len(by_start):
        first = by_start[i].expression.start
        j = i
        while j < len(by_start) and by_start[j].expression.start - first <= TIME_TIE:
            j += 1
        group = by_start[i:j]
        while group:
            best_r = max(ratio(x) for x in group)
            tied = [x for x in group if abs(ratio(x) - best_r) <= TIE * best_r]
            pick = min(tied, key=lambda x: (x.expression.component, x.expression.start))
            ordered.append(pick)
            group.remove(pick)
        i = j
    return ordered


def automatic_triggers(expressions: list[Expression], amplitude: np.ndarray, trigger_ratio: float) -> list[Trigger]:
    """Every expression with ``|G(t_i)| >= trigger_ratio * A_c`` (SPEC 9)."""
    return [Trigger(x) for x in expressions if abs(x.value) >= trigger_ratio * amplitude[x.component]]


def eq1_cost(own: Expression, cand: Candidate, w1: float, w2: float) -> float:
    """Eq. 1, normalised: ``w1 ||G(t_i)| - |G(t_k)|| / |G(t_i)| + w2 |I~_i - I~_k| / I~_i``."""
    delta_g = abs(abs(own.value) - abs(cand.value)) / abs(own.value)
    delta_i = abs(own.duration - cand.duration) / own.duration
    return w1 * delta_g + w2 * delta_i


def participants(trigger: Expression, by_component: list[list[Expression]]) -> dict[int, Expression]:
    """``i_q`` for every component taking part in a trigger's window (SPEC 10).

    A component takes part when one of its expressions peaks in ``[s, s + I~]``; ``i_q`` is the one whose
    peak is nearest the trigger's (ties: earlier). The trigger's own expression always takes part.
    """
    lo, hi, t_star = trigger.start, trigger.start + trigger.duration, trigger.peak
    own: dict[int, Expression] = {}
    for c, exprs in enumerate(by_component):
        inside = [x for x in exprs if lo <= x.peak <= hi]
        if c == trigger.component:
            own[c] = trigger
        elif inside:
            dist = np.array([abs(x.peak - t_star) for x in inside])
            tied = ties_best(dist, dist.min()) | (np.abs(dist - dist.min()) <= TIE)
            own[c] = min((x for x, t in zip(inside, tied, strict=True) if t), key=lambda x: x.peak)
    return own


def best_candidate(own: Expression, pool: list[Candidate], w1: float, w2: float) -> tuple[Candidate, float] | None:
    """Eq. 1: the pool expression of the same component, of opposite sign, with the least cost (ties: earlier)."""
    same = pool.of_component(own.component) if isinstance(pool, Candidates) else pool
    opposite = [k for k in same if k.component == own.component and own.value * k.value < 0]
    if not opposite:
        return None
    costs = [float(eq1_cost(own, k, w1, w2)) for k in opposite]
    if any(math.isnan(v) for v in costs):  # as on an array: a nan minimum ties with nothing
        raise ValueError(f"Eq. 1 costs of component {own.component} are nan")
    # In Python floats (a few candidates): the same minimum and ties as on an array.
    best = min(costs)
    tie = max(TIE * abs(best), TIE)
    k = min((i for i, v in enumerate(costs) if abs(v - best) <= tie), key=lambda i: opposite[i].peak)
    return opposite[k], costs[k]


def choose(
    trigger: Expression,
    by_component: list[list[Expression]],
    pool: list[Candidate],
    fps: float,
    select: str = "vote",
    vote_weight: str = "difference",
    w1: float = 1.0,
    w2: float = 1.0,
    eps_s: float = 0.1,
    own: dict[int, Expression] | None = None,
) -> Choice:
    """SPEC steps 10-11 for one trigger: ``j_q`` per component, then the winner ``l``.

    ``select="vote"`` is Eq. 3 (score ``sum_q [|t_{j,q} - t_{j,k}| < eps] dG_q``, ties on the larger own
    ``dG_k``, then the lower id); ``select="max"`` is Eq. 2 (``argmax |G_k(t_{i,k}) - G_k(t_{j,k})|``,
    ties: lower id). ``own`` gives the participants (the refined method's, R3); by default step 10's.
    """
    if select not in ("vote", "max"):
        raise ValueError(f"select must be 'vote' or 'max', got {select!r}")
    if vote_weight not in ("difference", "literal"):
        raise ValueError(f"vote_weight must be 'difference' or 'literal', got {vote_weight!r}")
    choice = Choice(own=participants(trigger, by_component) if own is None else own)
    for q, expression in choice.own.items():
        found = best_candidate(expression, pool, w1, w2)
        if found is not None:
            choice.picked[q] = found
    if not choice.picked:
        return choice
    ids = sorted(choice.picked)
    t_j = np.array([choice.picked[q][0].peak for q in ids])
    g_i = np.array([choice.own[q].value for q in ids])
    g_j = np.array([choice.picked[q][0].value for q in ids])
    difference = np.abs(g_i - g_j)
    if select == "max":
        # Eq. 2
        scores = difference
        best = scores.max()
        winner = ids[int(ties_best(scores, best).nonzero()[0][0])]
    else:
        # Eq. 3
        d_g = difference if vote_weight == "difference" else np.abs(np.abs(g_i) - np.abs(g_j))
        eps = eps_s * fps
        near = np.abs(t_j[:, None] - t_j[None, :]) < eps
        scores = near.astype(np.float64) @ d_g
        tied = (scores >= (1.0 - TIE) * scores.max()).nonzero()[0]
        own_best = d_g[tied].max()
        tied = tied[ties_best(d_g[tied], own_best)]
        winner = ids[int(tied[0])]
    choice.scores = {q: float(v) for q, v in zip(ids, scores, strict=True)}
    choice.winner = winner
    return choice
