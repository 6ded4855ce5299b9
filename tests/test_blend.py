"""Independent checks of SPEC step 12: the time warp, the gain, sampling the take, and the blended output.

The end-to-end tests build synthetic takes, run ``pipeline.anticipate`` and check every MUST of step 12
against closed forms written here (warp, sin^2 lead, gain bounds) and a second interpolation path
(scipy's CubicHermiteSpline over the whole take with numpy.gradient tangents).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicHermiteSpline

from offline.blend.paper import Window, blend_window, gain, warp_at
from offline.blend.sampling import sample_take
from offline.filtering import FilterSpec
from offline.graph.segments import Thresholds
from offline.pipeline import anticipate
from offline.take import Take


def warp(u, s: float, a: float, e: float) -> np.ndarray:
    """``warp_at`` over an array of frames."""
    return np.array([warp_at(float(v), s, a, e) for v in np.atleast_1d(u)])


# --- closed forms -------------------------------------------------------------------------------------------


def phi_closed_form(u: float, s: float, a: float, e: float) -> float:
    """SPEC 12: s on [s, a]; then y = (u - a)/(e - a), q = (e - a)/(e - s),
    phi = s + (e - s) [(y^3 - 2y^2 + y) + (-2y^3 + 3y^2) + q (y^3 - y^2)]."""
    if u <= a:
        return s
    y = (u - a) / (e - a)
    q = (e - a) / (e - s)
    return s + (e - s) * ((y**3 - 2 * y**2 + y) + (-2 * y**3 + 3 * y**2) + q * (y**3 - y**2))


def whole_take_spline(x: np.ndarray) -> CubicHermiteSpline:
    frames = x.shape[0]
    return CubicHermiteSpline(np.arange(frames, dtype=float), x, np.gradient(x, axis=0, edge_order=1), axis=0)


WARPS = [(10.0, 1 / 3, 21.0), (3.25, 1 / 3, 17.6), (0.0, 0.2, 12.0), (40.5, 0.5, 9.0), (7.0, 0.9, 30.0)]


@pytest.mark.parametrize("s, rho, duration", WARPS)
def test_warp_matches_closed_form(s, rho, duration):
    a, e = s + rho * duration, s + duration
    u = np.concatenate([np.linspace(s, e, 401), [s, a, e], np.arange(np.ceil(s), np.ceil(e))])
    got = warp(u, s, a, e)
    expected = np.array([phi_closed_form(v, s, a, e) for v in u])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * (1 + e))


@pytest.mark.parametrize("s, rho, duration", WARPS)
def test_warp_properties(s, rho, duration):
    a, e = s + rho * duration, s + duration
    # Holds s on [s, a].
    np.testing.assert_array_equal(warp(np.linspace(s, a, 50), s, a, e), s)
    # phi(a) = s, phi(e) = e.
    assert float(warp(np.array([a]), s, a, e)[0]) == s
    assert float(warp(np.array([e]), s, a, e)[0]) == pytest.approx(e, abs=1e-12 * (1 + e))
    # Slopes: (e - s)/(e - a) just after a, 1 at e (second-order one-sided differences).
    h = 1e-5 * duration

    def at(v: float) -> float:
        return float(warp(np.array([v]), s, a, e)[0])

    start_slope = (-3 * at(a) + 4 * at(a + h) - at(a + 2 * h)) / (2 * h)
    end_slope = (3 * at(e) - 4 * at(e - h) + at(e - 2 * h)) / (2 * h)
    assert start_slope == pytest.approx((e - s) / (e - a), rel=1e-6)
    assert end_slope == pytest.approx(1.0, rel=1e-6)
    # Monotone, never later than u.
    u = np.linspace(s, e, 5001)
    p = warp(u, s, a, e)
    assert (np.diff(p) >= -1e-12).all()
    assert (p <= u + 1e-12).all()
    assert p.min() == s and p.max() == pytest.approx(e, abs=1e-12 * (1 + e))


def test_warp_with_paper_ratio_by_hand():
    # s = 0, I = 9, rho = 1/3: a = 3, e = 9, q = 6/9. At u = 6: y = 1/2,
    # phi = 9 (1/8 - 1/2 + 1/2 - 1/4 + 3/4 + (2/3)(1/8 - 1/4)) = 9 (5/8 - 1/12) = 9 * 13/24 = 4.875.
    assert float(warp(np.array([6.0]), 0.0, 3.0, 9.0)[0]) == pytest.approx(4.875, abs=1e-12)


# --- gain ---------------------------------------------------------------------------------------------------

RHO = 1 / 3


def test_gain_max_gain_binds():
    # rho 3/0.1 = 10; others 3/0.1 = 30, 2/0.1 = 20; max_gain 2.
    assert gain(RHO, 3.0, -0.1, np.array([3.0, 2.0]), np.array([-0.1, -0.1]), 2.0) == 2.0


def test_gain_rho_binds():
    # rho 3/3 = 1/3; others 3/3 = 1, 2/1 = 2.
    alpha = gain(RHO, 3.0, -3.0, np.array([3.0, 2.0]), np.array([-3.0, -1.0]), 2.0)
    assert alpha == pytest.approx(1 / 3, rel=1e-15)
    assert alpha * 3.0 == pytest.approx(RHO * 3.0, rel=1e-15)


def test_gain_participant_binds():
    # rho 1/3; component 1: 0.2 / 2 = 0.1.
    alpha = gain(RHO, 3.0, -3.0, np.array([3.0, 0.2]), np.array([-3.0, 2.0]), 2.0)
    assert alpha == pytest.approx(0.1, rel=1e-15)
    # Its reach alpha |G_1(t_a)| equals its own |G_1(t_i)|.
    assert alpha * 2.0 == pytest.approx(0.2, rel=1e-15)


def test_gain_zero_source_value_does_not_bound():
    alpha = gain(RHO, 3.0, -3.0, np.array([3.0, 0.2]), np.array([-3.0, 0.0]), 2.0)
    assert alpha == pytest.approx(1 / 3, rel=1e-15)


def test_gain_uses_magnitudes():
    a = gain(RHO, -3.0, 1.5, np.array([-3.0, 0.5]), np.array([1.5, -1.0]), 2.0)
    assert a == pytest.approx(min(2.0, RHO * 3 / 1.5, 3 / 1.5, 0.5 / 1.0), rel=1e-15)


# --- sample_take ------------------------------------------------------------------------------------------


def test_sample_take_integer_frames_are_exact():
    rng = np.random.default_rng(50)
    x = rng.normal(size=(20, 4, 3))
    t = np.arange(20.0)
    got = sample_take(x, t)
    assert got.shape == (20, 4, 3)
    assert np.array_equal(got[:-1], x[:-1])
    np.testing.assert_allclose(got[-1], x[-1], rtol=0, atol=1e-15)
    for k in (0, 7, 18):
        assert np.array_equal(sample_take(x, np.array([float(k)]))[0], x[k])


def test_sample_take_last_frame_is_exact():
    # X_f~(T - 1) is the last frame itself, bit for bit, like every other integer frame.
    rng = np.random.default_rng(50)
    x = rng.normal(size=(20, 4, 3))
    assert np.array_equal(sample_take(x, np.array([19.0]))[0], x[19])
    assert np.array_equal(sample_take(x, np.array([18.0, 19.0])), x[18:20])


def test_sample_take_equals_whole_take_spline():
    rng = np.random.default_rng(51)
    x = rng.normal(size=(20, 4, 3))
    sp = whole_take_spline(x)
    for times in (
        np.array([0.0, 0.3, 0.999, 1.5]),
        np.array([12.25]),
        np.array([18.2, 18.9, 19.0]),
        np.linspace(0, 19, 77),
        np.array([5.5, 2.25, 17.75]),  # unsorted
    ):
        np.testing.assert_allclose(sample_take(x, times), sp(times), rtol=0, atol=1e-12)


def test_sample_take_rejects_times_outside():
    x = np.zeros((5, 1, 3))
    with pytest.raises(ValueError):
        sample_take(x, np.array([4.5]))
    with pytest.raises(ValueError):
        sample_take(x, np.array([-0.1]))


# --- blend_window -----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "start, duration, total, expected",
    [
        (10.0, 10.0, 100, list(range(10, 20))),
        (10.5, 9.5, 100, list(range(11, 20))),
        (10.5, 9.75, 100, list(range(11, 21))),
        (90.2, 20.0, 100, list(range(91, 100))),
    ],
)
def test_window_frames_are_the_half_open_window(start, duration, total, expected):
    assert Window(start, duration, RHO, 1.0).frames(total).tolist() == expected


def test_blend_window_closed_form():
    rng = np.random.default_rng(52)
    x = np.cumsum(rng.normal(size=(60, 3, 3)), axis=0)
    delta = rng.normal(size=(3, 3))
    w = Window(start=12.4, duration=20.3, rho=RHO, alpha=0.7)
    s, a, e = 12.4, 12.4 + RHO * 20.3, 12.4 + 20.3
    frames, y = blend_window(x, w, delta)
    assert frames.tolist() == list(range(13, 33))
    sp = whole_take_spline(x)
    for k, u in enumerate(frames):
        if u < a:
            lead = 0.7 * np.sin(np.pi * (u - s) / (a - s)) ** 2
            expected = sp(s) + lead * delta
        else:
            expected = sp(phi_closed_form(float(u), s, a, e))
        np.testing.assert_allclose(y[k], expected, rtol=0, atol=1e-11)


# --- end to end ---------------------------------------------------------------------------------------------


def bump(t: np.ndarray, centre: float, width: float) -> np.ndarray:
    x = (t - centre) / width + 0.5
    return np.where((x > 0) & (x < 1), np.sin(np.pi * x) ** 2, 0.0)


def make_take(groups, frames: int, seed: int, statics: int = 2) -> np.ndarray:
    """``groups``: list of (axis index, point amplitudes, signal (T,)). Rest poses random."""
    rng = np.random.default_rng(seed)
    rest, moves = [], []
    for axis, amps, sig in groups:
        for amp in amps:
            rest.append(rng.normal(size=3) * 3.0)
            d = np.zeros((frames, 3))
            d[:, axis] = amp * sig
            moves.append(d)
    for _ in range(statics):
        rest.append(rng.normal(size=3) * 3.0)
        moves.append(np.zeros((frames, 3)))
    return np.array(rest)[None] + np.stack(moves, axis=1)


def face(frames: int = 200) -> np.ndarray:
    t = np.arange(frames, dtype=float)
    return make_take(
        [
            (0, [1.0, 0.9, 0.8], bump(t, 40, 24) - bump(t, 100, 30) + bump(t, 160, 20)),
            (1, [0.7, 0.66, 0.62], -bump(t, 44, 24) + bump(t, 98, 28) - bump(t, 165, 22)),
            (2, [0.5, 0.45], bump(t, 47, 18) - 0.9 * bump(t, 150, 24)),
        ],
        frames,
        seed=53,
    )


def participant_bound_face(frames: int = 170) -> np.ndarray:
    # Group b's own expression in the first window is small (0.25) while the source pose (b's large
    # negative bump, at the same time as a's) moves it by 1: alpha = 0.25 / 1, below rho = 1/3.
    t = np.arange(frames, dtype=float)
    return make_take(
        [
            (0, [1.2, 1.0, 0.8], bump(t, 40, 24) - bump(t, 120, 24)),
            (1, [1.0, 1.0, 1.0], 0.25 * bump(t, 42, 24) - bump(t, 120, 24)),
        ],
        frames,
        seed=54,
    )


def max_gain_face(frames: int = 170) -> np.ndarray:
    # The only candidate is small: rho |G_i| / |G_a| = (1/3) / 0.15 > 2, so max_gain holds it.
    t = np.arange(frames, dtype=float)
    return make_take([(0, [1.2, 1.0, 0.8], bump(t, 40, 24) - 0.15 * bump(t, 120, 24))], frames, seed=55)


def binomial_filter(x: np.ndarray) -> np.ndarray:
    """One pass of [1, 4, 6, 4, 1]/16 with half-sample symmetric edges, written with np.pad."""
    p = np.pad(x, [(2, 2)] + [(0, 0)] * (x.ndim - 1), mode="symmetric")
    n = x.shape[0]
    return (p[0:n] + 4 * p[1 : n + 1] + 6 * p[2 : n + 2] + 4 * p[3 : n + 3] + p[4 : n + 4]) / 16.0


def check_invariants(x_f: np.ndarray, res, rho: float = 1 / 3, max_gain: float = 2.0) -> list[str]:
    """Check SPEC 12's MUSTs on every plan; returns which gain bound held each plan."""
    frames = x_f.shape[0]
    y = res.positions
    model = res.model
    sp = whole_take_spline(x_f)
    x0 = x_f[0]
    assert y.shape == x_f.shape
    inside = np.zeros(frames, dtype=bool)
    bounds_used = []
    for plan in res.plans:
        w = plan.window
        trig = plan.trigger.expression
        s, dur = w.start, w.duration
        assert s == trig.start and dur == trig.duration and w.rho == pytest.approx(rho, rel=1e-15)
        a, e = s + rho * dur, s + dur
        u_all = np.arange(int(np.ceil(s)), min(frames - 1, int(np.ceil(e)) - 1) + 1)
        assert w.frames(frames).tolist() == u_all.tolist()
        assert not inside[u_all].any(), "windows overlap"
        inside[u_all] = True

        # Source pose and graph values read from it.
        t_a = plan.source.peak
        delta = sp(t_a) - x0
        np.testing.assert_allclose(plan.displacement, delta, rtol=0, atol=1e-12)
        ids = sorted(plan.choice.own)
        g_src = {}
        for q in ids:
            members = np.flatnonzero(model.label == q)
            g_src[q] = float(np.mean(np.sum(model.axis[members] * delta[members], axis=1)))
        l_win = plan.choice.winner
        g_own = {q: plan.choice.own[q].value for q in ids}
        assert plan.source.value * g_own[l_win] < 0
        assert g_src[l_win] == pytest.approx(plan.source.value, rel=1e-9)

        # The gain: min(max_gain, rho |G_l(t_i)| / |G_l(t_a)|, min_q |G_q(t_i)| / |G_q(t_a)|).
        terms = {"max_gain": max_gain, "rho": rho * abs(g_own[l_win]) / abs(g_src[l_win])}
        part = [abs(g_own[q]) / abs(g_src[q]) for q in ids if g_src[q] != 0]
        if part:
            terms["participant"] = min(part)
        alpha = min(terms.values())
        assert w.alpha == pytest.approx(alpha, rel=1e-12)
        bounds_used.append(min(terms, key=terms.get))
        for q in ids:
            assert w.alpha * abs(g_src[q]) <= abs(g_own[q]) + 1e-12
        reach = w.alpha * abs(g_src[l_win])
        if terms["rho"] < min(v for k, v in terms.items() if k != "rho") * (1 - 1e-9):
            assert reach == pytest.approx(rho * abs(g_own[l_win]), rel=1e-12)
        else:
            assert reach <= rho * abs(g_own[l_win]) * (1 + 1e-12)

        # The held pose plus the anticipation on [s, a); the warped original on [a, e).
        scale = max(1.0, float(np.abs(x_f).max()))
        held = sp(s)
        for u in u_all:
            if u < a:
                lead = w.alpha * np.sin(np.pi * (u - s) / (a - s)) ** 2
                np.testing.assert_allclose(y[u] - lead * delta, held, rtol=0, atol=1e-12 * scale)
            else:
                np.testing.assert_allclose(y[u], sp(phi_closed_form(float(u), s, a, e)), rtol=0, atol=1e-12 * scale)

        # Continuity at s, a and e: no jump above twice the original's largest step around the window.
        lo, hi = max(0, int(np.floor(s)) - 1), min(frames - 1, int(np.ceil(e)) + 1)
        step = np.linalg.norm(np.diff(x_f[lo : hi + 1], axis=0), axis=-1).max()
        edges = [u_all[0] - 1, int(u_all[u_all < a].max()) if (u_all < a).any() else None, u_all[-1]]
        for k in edges:
            if k is None or k < 0 or k + 1 >= frames:
                continue
            jump = np.linalg.norm(y[k + 1] - y[k], axis=-1).max()
            assert jump <= 2 * step, f"jump {jump} at {k}->{k + 1} exceeds 2 x {step}"
    # Outside every window: X_f, bit for bit.
    assert np.array_equal(y[~inside], x_f[~inside])
    # The pool offline on one take: its own complete expressions, the whole face at each peak.
    exprs = res.analysis.all_expressions()
    done = [x for x in exprs if x.complete]
    bank = model.bank
    assert bank.size == len(done)
    assert sorted(bank.peak.tolist()) == sorted(x.peak for x in done)
    for b in range(bank.size):
        np.testing.assert_allclose(bank.displacement[b], sp(bank.peak[b]) - x0, rtol=0, atol=1e-12)
    # Skipped triggers that fell in a planned window do lie in one, half-open.
    for skip in res.report["skipped"]:
        if skip["reason"] == "inside_window":
            start = skip["trigger"]["start"]
            assert any(p.window.start <= start < p.window.end for p in res.plans)
    for plan in res.plans:
        others = [p for p in res.plans if p is not plan]
        assert not any(p.window.start <= plan.window.start < p.window.end for p in others)
    return bounds_used


def test_end_to_end_no_filter():
    x = face()
    res = anticipate(Take(x, 30.0), method="paper", filter=FilterSpec(kind="none"))
    assert res.positions.shape == x.shape
    assert np.array_equal(res.analysis.x_f, x)
    assert len(res.plans) >= 2
    used = check_invariants(x, res)
    assert "rho" in used
    # Automatic triggers: every expression with |G(t_i)| >= 0.3 A_c is planned or skipped.
    amp = res.model.amplitude
    triggers = [x for x in res.analysis.all_expressions() if abs(x.value) >= 0.3 * amp[x.component]]
    assert len(res.plans) + len(res.report["skipped"]) == len(triggers)
    # The output differs from the input inside the windows (the anticipation is there).
    assert not np.array_equal(res.positions, x)


def test_end_to_end_default_filter():
    x = face()
    res = anticipate(Take(x, 30.0), method="paper")
    np.testing.assert_allclose(res.analysis.x_f, binomial_filter(x), rtol=0, atol=1e-12)
    assert res.plans
    check_invariants(res.analysis.x_f, res)


def test_end_to_end_participant_bound():
    x = participant_bound_face()
    res = anticipate(Take(x, 30.0), method="paper", filter=FilterSpec(kind="none"))
    used = check_invariants(x, res)
    assert used[0] == "participant"
    plan = res.plans[0]
    # alpha = |G_b(t_i)| / |G_b(t_a)| = 0.25 / 1 (means over the groups' points).
    g_b = 0.25 * np.mean([1.0, 1.0, 1.0])
    assert plan.window.alpha == pytest.approx(g_b / 1.0, rel=1e-6)


def test_end_to_end_max_gain_bound():
    x = max_gain_face()
    res = anticipate(Take(x, 30.0), method="paper", filter=FilterSpec(kind="none"))
    used = check_invariants(x, res)
    assert used[0] == "max_gain" and res.plans[0].window.alpha == 2.0
    res = anticipate(Take(x, 30.0), method="paper", filter=FilterSpec(kind="none"), max_gain=5.0)
    used = check_invariants(x, res, max_gain=5.0)
    # (1/3) / 0.15 = 2.22 < 5: the paper's rule.
    assert used[0] == "rho" and res.plans[0].window.alpha == pytest.approx((1 / 3) / 0.15, rel=1e-6)


def test_end_to_end_other_ratio_and_select():
    x = face()
    res = anticipate(Take(x, 30.0), method="paper", filter=FilterSpec(kind="none"), ratio=0.25, select="max")
    assert res.plans
    check_invariants(x, res, rho=0.25)


def test_end_to_end_explicit_frames():
    x = face()
    res = anticipate(Take(x, 30.0), method="paper", frames=[45.0, 100.0, 5.0], filter=FilterSpec(kind="none"))
    check_invariants(x, res)
    assert [p.trigger.frame for p in res.plans] == [45.0, 100.0]
    assert [d["reason"] for d in res.report["skipped"]] == ["no_expression"]


def test_end_to_end_with_gaps_passes_left_out_points_through():
    x = face()
    x[:, -1] = np.nan
    x[0:150, -1] = np.nan  # a point missing in most frames: left out, passed through as it came
    x[150:, -1] = 1.0
    res = anticipate(Take(x, 30.0), method="paper", filter=FilterSpec(kind="none"))
    assert np.array_equal(res.positions[:, -1], x[:, -1], equal_nan=True)
    clean = face()
    ref = anticipate(Take(clean, 30.0), method="paper", filter=FilterSpec(kind="none"))
    np.testing.assert_array_equal(res.positions[:, :-1], ref.positions[:, :-1])


def test_end_to_end_thresholds_pass_through():
    # A trigger_ratio above every expression plans nothing: the output is the input.
    x = face()
    res = anticipate(
        Take(x, 30.0), method="paper", filter=FilterSpec(kind="none"), thresholds=Thresholds(trigger_ratio=2.0)
    )
    assert res.plans == []
    assert np.array_equal(res.positions, x)


def test_end_to_end_incomplete_trigger_cut_by_the_end():
    # Group a's last bump is cut by the take's end: an incomplete expression, still a target (SPEC 7, 9);
    # its window ends at the last frame and the last frame itself is outside it.
    frames = 160
    t = np.arange(frames, dtype=float)
    x = make_take(
        [
            (0, [1.0, 0.9, 0.8], bump(t, 40, 24) - bump(t, 100, 30) + bump(t, 150, 30)),
            (1, [0.7, 0.66], -bump(t, 44, 24) + bump(t, 98, 28)),
        ],
        frames,
        seed=56,
    )
    res = anticipate(Take(x, 30.0), method="paper", filter=FilterSpec(kind="none"))
    last = res.analysis.expressions[0][-1]
    assert not last.complete and last.end == frames - 1
    assert last.peak not in res.model.bank.peak.tolist()
    plan = [p for p in res.plans if p.trigger.expression == last]
    assert len(plan) == 1
    assert plan[0].window.end == pytest.approx(frames - 1, abs=1e-9)
    assert plan[0].window.frames(frames)[-1] == frames - 2
    check_invariants(x, res)
