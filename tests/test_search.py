"""Independent checks of SPEC steps 9-11: triggers, participants, Eq. 1, Eq. 2 and Eq. 3.

Every expected cost, score and winner is worked by hand in the comments.
"""

from __future__ import annotations

import numpy as np
import pytest

from offline.graph.segments import Expression
from offline.search import (
    Candidate,
    Candidates,
    Trigger,
    automatic_triggers,
    best_candidate,
    by_component,
    choose,
    eq1_cost,
    explicit_trigger,
    participants,
    trigger_order,
)


def expr(
    component: int,
    value: float,
    start: float,
    duration: float,
    peak: float | None = None,
    end: float | None = None,
    complete: bool = True,
) -> Expression:
    sign = 1 if value > 0 else -1
    return Expression(
        component=component,
        sign=sign,
        start=start,
        end=start + duration if end is None else end,
        peak=start + duration / 2 if peak is None else peak,
        value=value,
        duration=duration,
        complete=complete,
    )


def cand(index: int, component: int, value: float, peak: float, duration: float) -> Candidate:
    return Candidate(index, component, 1 if value > 0 else -1, peak, value, duration)


# --- Eq. 1 ------------------------------------------------------------------------------------------------


def test_eq1_cost_by_hand():
    own = expr(0, 2.0, 10.0, 10.0)
    # w1 ||2| - |-1.5|| / 2 + w2 |10 - 12| / 10 = 0.25 w1 + 0.2 w2
    c = cand(0, 0, -1.5, 50.0, 12.0)
    assert eq1_cost(own, c, 1.0, 1.0) == pytest.approx(0.45, abs=1e-15)
    assert eq1_cost(own, c, 2.0, 0.5) == pytest.approx(0.6, abs=1e-15)
    assert eq1_cost(own, c, 0.0, 3.0) == pytest.approx(0.6, abs=1e-15)


def test_eq1_argmin_by_hand():
    own = expr(0, 2.0, 10.0, 10.0, peak=14.0)
    pool = [
        cand(0, 0, -1.5, 60.0, 10.0),  # 0.25 + 0     = 0.25
        cand(1, 0, -2.0, 80.0, 14.0),  # 0    + 0.4   = 0.40 (w2 = 0.5: 0.20)
        cand(2, 0, -2.4, 90.0, 11.0),  # 0.2  + 0.1   = 0.30 (w2 = 0.5: 0.25)
        cand(3, 0, 2.0, 30.0, 10.0),  # same sign: never (cost would be 0)
        cand(4, 1, -2.0, 40.0, 10.0),  # other component: never
        cand(5, 0, 0.0, 45.0, 10.0),  # G(t_i) G(t_k) = 0 is not < 0: never
    ]
    best, cost = best_candidate(own, pool, 1.0, 1.0)
    assert best.index == 0 and cost == pytest.approx(0.25, abs=1e-15)
    best, cost = best_candidate(own, pool, 1.0, 0.5)
    assert best.index == 1 and cost == pytest.approx(0.2, abs=1e-15)
    best, cost = best_candidate(own, pool, 0.0, 1.0)
    assert best.index == 0 and cost == 0.0
    best, cost = best_candidate(own, pool, 1.0, 0.0)
    assert best.index == 1 and cost == 0.0


def test_eq1_ties_go_to_the_earlier_candidate():
    own = expr(0, -2.0, 100.0, 10.0)
    pool = [cand(0, 0, 1.5, 60.0, 10.0), cand(1, 0, 2.5, 30.0, 10.0), cand(2, 0, 2.0, 20.0, 15.0)]
    # costs 0.25, 0.25, 0.5: tie between 60 and 30 -> 30.
    best, cost = best_candidate(own, pool, 1.0, 1.0)
    assert best.index == 1 and cost == pytest.approx(0.25)
    # A tie within 1e-9 relative is still a tie.
    pool = [cand(0, 0, 1.5, 60.0, 10.0), cand(1, 0, 2.5 * (1 + 1e-12), 30.0, 10.0)]
    assert best_candidate(own, pool, 1.0, 1.0)[0].index == 1
    # A clearly smaller cost wins however late it is.
    pool = [cand(0, 0, 1.5, 60.0, 10.0), cand(1, 0, 2.5 + 1e-3, 30.0, 10.0)]
    assert best_candidate(own, pool, 1.0, 1.0)[0].index == 0


def test_no_opposite_candidate_gives_none():
    own = expr(0, 2.0, 10.0, 10.0)
    assert best_candidate(own, [cand(0, 0, 1.0, 50.0, 10.0), cand(1, 1, -1.0, 50.0, 10.0)], 1, 1) is None


# --- participants -------------------------------------------------------------------------------------------


def test_eq1_reads_a_grouped_pool_as_the_whole_list():
    # The pool hands decisions its candidates grouped by component (Candidates): Eq. 1 then reads only the
    # trigger's component, and picks what a scan of the whole list picks, ties and order included.
    rng = np.random.default_rng(8)
    for _trial in range(200):
        pool = [
            cand(
                i,
                int(rng.integers(4)),
                float(rng.choice([-1, 1]) * rng.choice([0.5, 1.0, rng.uniform(0.1, 2)])),
                float(rng.choice([10.0, rng.uniform(0, 50)])),
                float(rng.choice([20.0, rng.uniform(3, 60)])),
            )
            for i in range(int(rng.integers(0, 30)))
        ]
        grouped = Candidates(pool, by_component(pool))
        assert list(grouped) == pool
        for c in range(5):
            own = expr(c, float(rng.choice([-1.0, 1.0])), 3.0, float(rng.choice([20.0, rng.uniform(3, 60)])))
            assert best_candidate(own, grouped, 1.0, 1.0) == best_candidate(own, pool, 1.0, 1.0)


def test_participants_rule():
    trig = expr(0, 1.0, 10.0, 20.0, peak=18.0)  # window [10, 30], t* = 18
    by_component = [
        [trig, expr(0, -1.0, 12.0, 4.0, peak=17.5)],  # a nearer own-component peak: the trigger still is i_0
        [
            expr(1, 1.0, 0.0, 8.0, peak=5.0),
            expr(1, 1.0, 10.0, 6.0, peak=14.0),
            expr(1, -1.0, 20.0, 6.0, peak=22.0),
        ],
        [expr(2, 1.0, 25.0, 10.0, peak=30.0)],  # peak exactly at s + I~: inside
        [expr(3, 1.0, 25.0, 10.0, peak=30.0 + 1e-9)],  # just after: out
        [expr(4, 1.0, 0.0, 12.0, peak=10.0)],  # peak exactly at s: inside, though it starts before
        [expr(5, 1.0, 0.0, 11.0, peak=9.999)],  # out
        [],
    ]
    own = participants(trig, by_component)
    assert sorted(own) == [0, 1, 2, 4]
    assert own[0] is trig
    # Component 1: peaks 14 and 22 are both 4 from 18: the earlier.
    assert own[1].peak == 14.0
    assert own[2].peak == 30.0 and own[4].peak == 10.0


def test_participants_nearest_peak():
    trig = expr(0, 1.0, 10.0, 20.0, peak=18.0)
    by_component = [[trig], [expr(1, 1.0, 10.0, 4.0, peak=13.0), expr(1, -1.0, 15.0, 6.0, peak=21.0)]]
    assert participants(trig, by_component)[1].peak == 21.0  # 3 < 5


def test_trigger_takes_part_alone():
    trig = expr(2, -1.0, 10.0, 20.0, peak=18.0)
    own = participants(trig, [[], [], [trig]])
    assert list(own) == [2] and own[2] is trig


# --- Eq. 2 and Eq. 3 -----------------------------------------------------------------------------------

FPS = 20.0
EPS_S = 0.25  # eps = 5 frames exactly


def three_components(g1: float = -1.2, g2: float = -1.1, t2: float = 51.0):
    """Trigger on component 0; components 1 and 2 take part. One opposite candidate each.

    dG_0 = |1 - (-3)| = 4 at t_j 100; dG_1 = |1 - g1| at 50; dG_2 = |1 - g2| at t2.
    """
    trig = expr(0, 1.0, 10.0, 20.0, peak=18.0)
    by_component = [[trig], [expr(1, 1.0, 12.0, 12.0, peak=18.0)], [expr(2, 1.0, 13.0, 12.0, peak=19.0)]]
    pool = [
        cand(0, 0, -3.0, 100.0, 20.0),
        cand(1, 1, g1, 50.0, 12.0),
        cand(2, 2, g2, t2, 12.0),
    ]
    return trig, by_component, pool


def test_eq2_and_eq3_choose_differently():
    trig, by_component, pool = three_components()
    # Eq. 2: max(4, 2.2, 2.1) -> component 0.
    ch = choose(trig, by_component, pool, FPS, select="max", eps_s=EPS_S)
    assert ch.winner == 0
    assert ch.scores == pytest.approx({0: 4.0, 1: 2.2, 2: 2.1})
    # Eq. 3: t_j = 100, 50, 51; |50 - 51| < 5: components 1 and 2 share 2.2 + 2.1 = 4.3 > 4.
    # Tied cluster: the larger own dG (2.2) -> component 1.
    ch = choose(trig, by_component, pool, FPS, select="vote", eps_s=EPS_S)
    assert ch.winner == 1
    assert ch.scores == pytest.approx({0: 4.0, 1: 4.3, 2: 4.3})
    assert {q: c.index for q, (c, _) in ch.picked.items()} == {0: 0, 1: 1, 2: 2}


def test_eq3_cluster_tie_goes_to_the_larger_own_weight_not_the_lower_id():
    trig, by_component, pool = three_components(g1=-1.1, g2=-1.2)
    ch = choose(trig, by_component, pool, FPS, eps_s=EPS_S)
    assert ch.winner == 2  # dG_2 = 2.2 > dG_1 = 2.1


def test_eq3_equal_scores_and_weights_go_to_the_lower_id():
    trig, by_component, pool = three_components(g1=-1.15, g2=-1.15)
    ch = choose(trig, by_component, pool, FPS, eps_s=EPS_S)
    assert ch.winner == 1


def test_eq3_scores_within_1e9_tie():
    # Component 0 alone: 4.3 (own weight 4.3); cluster {1, 2}: 2.15 + 2.15 = 4.3 (own weights 2.15 each).
    # Scores tie (within 1e-9): the larger own dG wins -> component 0.
    trig, by_component, pool = three_components(g1=-1.15, g2=-1.15)
    pool[0] = cand(0, 0, -3.3, 100.0, 20.0)
    ch = choose(trig, by_component, pool, FPS, eps_s=EPS_S)
    assert ch.scores[0] == pytest.approx(ch.scores[1], rel=1e-9)
    assert ch.winner == 0
    # A clearly larger cluster score beats the larger own weight.
    pool[0] = cand(0, 0, -3.29, 100.0, 20.0)
    assert choose(trig, by_component, pool, FPS, eps_s=EPS_S).winner == 1


def test_eps_is_strict():
    # eps = 0.25 s * 20 fps = 5 frames exactly; |50 - 55| = 5 is not < 5.
    trig, by_component, pool = three_components(t2=55.0)
    ch = choose(trig, by_component, pool, FPS, eps_s=EPS_S)
    assert ch.scores == pytest.approx({0: 4.0, 1: 2.2, 2: 2.1})
    assert ch.winner == 0
    trig, by_component, pool = three_components(t2=54.999)
    ch = choose(trig, by_component, pool, FPS, eps_s=EPS_S)
    assert ch.scores == pytest.approx({0: 4.0, 1: 4.3, 2: 4.3})
    assert ch.winner == 1


def test_vote_weight_literal():
    trig, by_component, pool = three_components()
    # literal: ||G_i| - |G_j||: component 0: |1 - 3| = 2; 1: |1 - 1.2| = 0.2; 2: |1 - 1.1| = 0.1.
    # Scores 2, 0.3, 0.3 -> component 0 (while "difference" gives component 1).
    ch = choose(trig, by_component, pool, FPS, vote_weight="literal", eps_s=EPS_S)
    assert ch.scores == pytest.approx({0: 2.0, 1: 0.3, 2: 0.3})
    assert ch.winner == 0
    assert choose(trig, by_component, pool, FPS, vote_weight="difference", eps_s=EPS_S).winner == 1


def test_eq2_ties_lower_id():
    trig, by_component, pool = three_components(g1=-3.0, g2=-3.0)
    ch = choose(trig, by_component, pool, FPS, select="max", eps_s=EPS_S)
    assert ch.scores == pytest.approx({0: 4.0, 1: 4.0, 2: 4.0})
    assert ch.winner == 0
    pool[0] = cand(0, 0, -2.0, 100.0, 20.0)
    assert choose(trig, by_component, pool, FPS, select="max", eps_s=EPS_S).winner == 1


def test_component_without_candidate_has_no_vote():
    trig, by_component, pool = three_components()
    pool = [pool[0], pool[2]]  # component 1 has none
    ch = choose(trig, by_component, pool, FPS, eps_s=EPS_S)
    assert sorted(ch.own) == [0, 1, 2]
    assert sorted(ch.picked) == [0, 2]
    assert ch.scores == pytest.approx({0: 4.0, 2: 2.1})
    assert ch.winner == 0


def test_no_candidate_at_all():
    trig, by_component, _ = three_components()
    ch = choose(trig, by_component, [], FPS)
    assert ch.winner is None and ch.picked == {}


def test_eq1_then_eq3_with_several_candidates_per_component():
    # Component 0 (own 1.0, I~ 20): candidates -1.0 (I 20) at 100 cost 0, -2.0 (I 20) at 60 cost 1.
    # Component 1 (own 1.0, I~ 12): candidates -0.5 (I 12) at 58 cost 0.5, -1.4 (I 9) at 99 cost 0.4 + 0.25.
    # j_0 = 100 (dG 2), j_1 = 58 (dG 1.5): apart, scores 2 and 1.5 -> component 0, t_a = 100.
    trig = expr(0, 1.0, 10.0, 20.0, peak=18.0)
    by_component = [[trig], [expr(1, 1.0, 12.0, 12.0, peak=18.0)]]
    pool = [
        cand(0, 0, -2.0, 60.0, 20.0),
        cand(1, 0, -1.0, 100.0, 20.0),
        cand(2, 1, -0.5, 58.0, 12.0),
        cand(3, 1, -1.4, 99.0, 9.0),
    ]
    ch = choose(trig, by_component, pool, FPS, eps_s=EPS_S)
    assert ch.picked[0][0].index == 1 and ch.picked[0][1] == pytest.approx(0.0, abs=1e-15)
    assert ch.picked[1][0].index == 2 and ch.picked[1][1] == pytest.approx(0.5)
    assert ch.scores == pytest.approx({0: 2.0, 1: 1.5})
    assert ch.winner == 0


# --- triggers ---------------------------------------------------------------------------------------------


def test_automatic_triggers_threshold_inclusive():
    amplitude = np.array([1.0, 2.0])
    exprs = [
        expr(0, 0.3, 10.0, 5.0),  # 0.3 >= 0.3 * 1
        expr(0, -0.29, 20.0, 5.0),  # below
        expr(1, -0.7, 5.0, 5.0),  # 0.7 >= 0.6
        expr(1, 0.5, 30.0, 5.0),  # 0.5 < 0.6
    ]
    got = automatic_triggers(exprs, amplitude, 0.3)
    assert [t.expression for t in got] == [exprs[0], exprs[2]]
    assert all(t.frame is None for t in got)


def test_trigger_order_ties():
    amplitude = np.array([1.0, 1.0, 2.0])
    a = Trigger(expr(2, 1.0, 5.0, 5.0))  # ratio 0.5 at 5
    b = Trigger(expr(1, 0.8, 5.0 + 1e-10, 5.0))  # ratio 0.8 at "the same" start
    c = Trigger(expr(0, 0.9, 3.0, 5.0))  # earliest
    d = Trigger(expr(0, 1.0, 5.0, 5.0))  # ratio 1.0 ... equal to e's
    e = Trigger(expr(2, 2.0, 5.0, 5.0))  # ratio 1.0: tie with d -> lower component (d) first
    f = Trigger(expr(1, 0.9, 5.0 + 1e-3, 5.0))  # later start: after all at 5
    got = trigger_order([a, b, c, d, e, f], amplitude)
    assert got == [c, d, e, b, a, f]


def test_explicit_trigger_rule():
    amplitude = np.array([1.0, 4.0, 1.0, 1.0])
    first = expr(0, 1.0, 10.0, 10.0)  # [10, 20]
    second = expr(0, -1.0, 20.0, 10.0)  # [20, 30]: f = 20 is in both -> the earlier
    by_component = [
        [first, second],
        [expr(1, 1.0, 15.0, 10.0)],
        [expr(2, 1.0, 18.0, 2.0, end=40.0)],  # capped view [18, 20] contains 20
        [expr(3, 1.0, 20.5, 5.0)],  # does not contain 20
    ]
    # |G_c(20)| / A_c: 0.5, 1.0 / 4 = 0.25, 0.6, (3: ignored though 0.99)
    graph_at = np.array([0.5, 1.0, 0.6, 0.99])
    assert explicit_trigger(20.0, by_component, graph_at, amplitude) is by_component[2][0]
    graph_at = np.array([0.7, 1.0, 0.6, 0.99])
    assert explicit_trigger(20.0, by_component, graph_at, amplitude) is first
    graph_at = np.array([0.5, 3.0, 0.6, 0.99])  # 0.75
    assert explicit_trigger(20.0, by_component, graph_at, amplitude) is by_component[1][0]
    # f outside the capped view [18, 20] of component 2 (though inside its segment) and of every other one.
    assert explicit_trigger(41.0, by_component, np.ones(4), amplitude) is None
    assert explicit_trigger(20.1, by_component, np.array([0.5, 0.1, 0.9, 0.99]), amplitude) is second


def test_choose_defaults_are_the_spec_defaults():
    import inspect

    sig = inspect.signature(choose)
    assert sig.parameters["select"].default == "vote"
    assert sig.parameters["vote_weight"].default == "difference"
    assert sig.parameters["w1"].default == 1.0 and sig.parameters["w2"].default == 1.0
    assert sig.parameters["eps_s"].default == 0.1
    from offline.settings import Settings

    st = Settings()
    assert (st.select, st.vote_weight, st.w1, st.w2, st.eps_s) == ("vote", "difference", 1.0, 1.0, 0.1)
    assert st.ratio == 1 / 3 and st.max_gain == 2.0
    assert (st.theta, st.static_ratio, st.linkage, st.connectivity, st.knn) == (20.0, 0.05, "seed", "any", 8)
    assert st.neutral == 0 and st.stabilize == ()
