"""Independent checks of SPEC steps 6-7: animation graphs, segments, peaks and expressions.

Boundaries are checked against analytic crossings: graphs sampled from polynomials of degree <= 2 (whose
central differences are exact, so the cubic Hermite interpolant is the polynomial itself on every interval
away from the two ends), or key-frames whose Hermite pieces are written out here and solved with numpy.roots.
"""

from __future__ import annotations

import numpy as np
import pytest

from offline.filtering import FilterSpec
from offline.graph.pieces import Pieces, _derivative_roots, interpolant, local_pieces, peak, piece_roots
from offline.graph.projection import animation_graphs
from offline.graph.segments import Thresholds, expressions, segments
from offline.pipeline import anticipate
from offline.take import Take

TOL = 1e-6  # frames


# --- a second path to the interpolant ---------------------------------------------------------------------


def tangents_by_hand(g: np.ndarray) -> np.ndarray:
    """Central differences inside, one-sided first-order differences at both ends."""
    g = np.asarray(g, dtype=float)
    m = np.empty_like(g)
    m[1:-1] = (g[2:] - g[:-2]) / 2.0
    m[0] = g[1] - g[0]
    m[-1] = g[-1] - g[-2]
    return m


def hermite_poly(g: np.ndarray, i: int) -> np.ndarray:
    """Coefficients (x^3, x^2, x, 1) of the Hermite piece on [i, i + 1], x = t - i.

    p(x) = (2x^3 - 3x^2 + 1) p0 + (x^3 - 2x^2 + x) m0 + (-2x^3 + 3x^2) p1 + (x^3 - x^2) m1
    """
    m = tangents_by_hand(g)
    p0, p1, m0, m1 = g[i], g[i + 1], m[i], m[i + 1]
    return np.array([2 * p0 + m0 - 2 * p1 + m1, -3 * p0 - 2 * m0 + 3 * p1 - m1, m0, p0], dtype=float)


def hermite_eval(g: np.ndarray, t: float) -> float:
    i = min(int(np.floor(t)), len(g) - 2)
    return float(np.polyval(hermite_poly(g, i), t - i))


def crossing(g: np.ndarray, i: int, level: float, after: float = 0.0) -> float:
    """Earliest time in [i + after, i + 1] where the Hermite piece on [i, i + 1] equals ``level``."""
    c = hermite_poly(g, i)
    c[3] -= level
    roots = np.roots(np.trim_zeros(c, "f")) if np.any(c[:3]) else np.array([])
    real = sorted(r.real for r in roots if abs(r.imag) < 1e-9 and after - 1e-12 <= r.real <= 1 + 1e-12)
    if c[3] == 0.0 and after == 0.0:
        real = [0.0] + real
    assert real, f"no crossing of {level} on [{i}, {i + 1}]"
    return i + min(real)


def seg_tuples(segs) -> list[tuple]:
    return [(s.sign, s.start, s.end, s.start_crossing, s.end_crossing) for s in segs]


def assert_segments(segs, expected) -> None:
    got = seg_tuples(segs)
    assert len(got) == len(expected), f"{got} != {expected}"
    for g, e in zip(got, expected, strict=True):
        assert g[0] == e[0] and g[3:] == tuple(e[3:]), f"{got} != {expected}"
        assert abs(g[1] - e[1]) <= TOL and abs(g[2] - e[2]) <= TOL, f"{got} != {expected}"


def segs_of(g, delta: float):
    g = np.asarray(g, dtype=float)
    return segments(g, interpolant(g), delta)


# --- graphs and the interpolant -----------------------------------------------------------------------------


def test_animation_graphs_by_hand():
    frames = 4
    x0 = np.array([[0.0, 0, 0], [1.0, 1, 1], [5.0, 0, 0], [0.0, 0, 9]])
    axis = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0], [1.0, 0, 0]])
    label = np.array([0, 0, 1, -1])
    x = np.repeat(x0[None], frames, axis=0)
    x[:, 0, 0] += [0, 1, 2, 3]  # u . D = t
    x[:, 1, 1] += [0, 3, 0, -1]  # u . D
    x[:, 1, 0] += [7, 7, 7, 7]  # off-axis, does not count
    x[:, 2, 2] += [0, 2, 4, 2]  # axis -z: -D_z
    x[:, 3, 0] += [100, 0, 0, 0]  # label -1: ignored
    g = animation_graphs(x, x0, axis, label, 2)
    np.testing.assert_allclose(g[:, 0], [0.0, 2.0, 1.0, 1.0], atol=1e-15)  # mean of (t, [0,3,0,-1])
    np.testing.assert_allclose(g[:, 1], [0.0, -2.0, -4.0, -2.0], atol=1e-15)


def test_interpolant_passes_samples_and_matches_hand_hermite():
    rng = np.random.default_rng(40)
    g = rng.normal(size=12)
    sp = interpolant(g)
    np.testing.assert_array_equal(sp(np.arange(11.0)), g[:11])
    assert float(sp(11.0)) == pytest.approx(g[11], abs=1e-15)
    for t in [0.25, 0.5, 3.7, 10.01, 10.99]:
        assert float(sp(t)) == pytest.approx(hermite_eval(g, t), abs=1e-12)
    # Never extrapolated.
    assert np.isnan(sp(-0.5)) and np.isnan(sp(11.5))


def test_quadratic_interpolant_is_exact_inside():
    t = np.arange(10.0)
    g = 0.3 * t**2 - 2 * t + 1
    sp = interpolant(g)
    tt = np.linspace(1, 8, 57)
    np.testing.assert_allclose(sp(tt), 0.3 * tt**2 - 2 * tt + 1, atol=1e-12)


# --- segments: polynomial graphs with analytic crossings --------------------------------------------------


def test_neutral_to_positive():
    # g = (t/4)^2 on 0..8; crossing of 0.8 at t = 4 sqrt(0.8), inside [3, 4].
    t = np.arange(9.0)
    c = 4 * np.sqrt(0.8)
    assert_segments(segs_of((t / 4) ** 2, 0.8), [(0, 0, c, False, True), (1, c, 8, True, False)])


def test_positive_to_neutral():
    t = np.arange(9.0)
    c = 8 - 4 * np.sqrt(0.8)
    assert_segments(segs_of(((8 - t) / 4) ** 2, 0.8), [(1, 0, c, False, True), (0, c, 8, True, False)])


def test_negative_to_neutral_to_negative_mirror():
    t = np.arange(9.0)
    c = 4 * np.sqrt(0.8)
    assert_segments(segs_of(-((t / 4) ** 2), 0.8), [(0, 0, c, False, True), (-1, c, 8, True, False)])


def test_inverted_parabola_crosses_both_levels_twice():
    # g = 1 - (t - 6)^2 / 16 on 0..12, delta 0.2:
    # g = 0.2 at t = 6 -+ sqrt(12.8); g = -0.2 at t = 6 -+ sqrt(19.2).
    t = np.arange(13.0)
    g = 1 - (t - 6) ** 2 / 16
    a, b = np.sqrt(19.2), np.sqrt(12.8)
    expected = [
        (-1, 0, 6 - a, False, True),
        (0, 6 - a, 6 - b, True, True),
        (1, 6 - b, 6 + b, True, True),
        (0, 6 + b, 6 + a, True, True),
        (-1, 6 + a, 12, True, False),
    ]
    assert_segments(segs_of(g, 0.2), expected)


def test_positive_to_negative_within_one_interval_quadratic():
    # g = 3 - t^2 / 4: g(3) = 0.75 > 0.5, g(4) = -1 < -0.5: crossings sqrt(10) and sqrt(14), both in [3, 4].
    t = np.arange(7.0)
    g = 3 - t**2 / 4
    r1, r2 = np.sqrt(10.0), np.sqrt(14.0)
    expected = [(1, 0, r1, False, True), (0, r1, r2, True, True), (-1, r2, 6, True, False)]
    assert_segments(segs_of(g, 0.5), expected)


def test_positive_to_negative_within_one_interval_linear():
    t = np.arange(10.0)
    expected = [(1, 0, 4.3, False, True), (0, 4.3, 4.7, True, True), (-1, 4.7, 9, True, False)]
    assert_segments(segs_of(4.5 - t, 0.2), expected)
    # And back up: negative to positive.
    expected = [(-1, 0, 4.3, False, True), (0, 4.3, 4.7, True, True), (1, 4.7, 9, True, False)]
    assert_segments(segs_of(t - 4.5, 0.2), expected)


def test_band_zero_has_one_crossing():
    t = np.arange(7.0)
    r = 2 * np.sqrt(2.0)  # t^2 / 4 - 2 = 0
    assert_segments(segs_of(t**2 / 4 - 2, 0.0), [(-1, 0, r, False, True), (1, r, 6, True, False)])
    t = np.arange(10.0)
    assert_segments(segs_of(4.5 - t, 0.0), [(1, 0, 4.5, False, True), (-1, 4.5, 9, True, False)])


def test_band_zero_through_an_exact_zero_sample():
    # 4 - t is exactly 0 at t = 4; the two crossings coincide (one root), no empty segment.
    t = np.arange(10.0)
    assert_segments(segs_of(4 - t, 0.0), [(1, 0, 4, False, True), (-1, 4, 9, True, False)])


# --- segments: key-frames, Hermite pieces solved here -------------------------------------------------------


def test_single_sample_at_level_takes_its_neighbours_class():
    g = np.array([0.0, 0.0, 1.0, 0.5, 1.0, 0.0, 0.0])
    c1 = crossing(g, 1, 0.5)
    c2 = crossing(g, 4, 0.5)
    assert c2 == pytest.approx(6 - c1, abs=1e-12)  # symmetric key-frames
    # The interpolant touches 0.5 at t = 3 (double root) and never goes below it on [2, 4].
    assert min(hermite_eval(g, t) for t in np.linspace(2, 4, 201)) >= 0.5 - 1e-12
    expected = [(0, 0, c1, False, True), (1, c1, c2, True, True), (0, c2, 6, True, False)]
    assert_segments(segs_of(g, 0.5), expected)
    assert_segments(segs_of(-g, 0.5), [(0, 0, c1, False, True), (-1, c1, c2, True, True), (0, c2, 6, True, False)])


def test_two_samples_at_level_make_a_neutral_segment():
    g = np.array([0.0, 0.0, 1.0, 0.5, 0.5, 1.0, 0.0, 0.0])
    c1 = crossing(g, 1, 0.5)
    c2 = crossing(g, 5, 0.5)
    # On [2, 3] the only root in [0, 1] is x = 1 (t = 3); on [4, 5] it is x = 0 (t = 4).
    assert crossing(g, 2, 0.5) == pytest.approx(3.0, abs=1e-12)
    assert crossing(g, 4, 0.5) == pytest.approx(4.0, abs=1e-12)
    expected = [
        (0, 0, c1, False, True),
        (1, c1, 3, True, True),
        (0, 3, 4, True, True),
        (1, 4, c2, True, True),
        (0, c2, 7, True, False),
    ]
    assert_segments(segs_of(g, 0.5), expected)


def test_single_sample_at_level_band_zero_and_negative():
    # Band 0: an exact zero between two positives is positive (the interpolant touches 0 there:
    # on [1, 2] it is (x - 1)^2 (1.5 x + 1) >= 0).
    assert_segments(segs_of([1.0, 1.0, 0.0, 1.0, 1.0], 0.0), [(1, 0, 4, False, False)])
    assert_segments(segs_of([-1.0, -1.0, -0.5, -1.0, -1.0], 0.5), [(-1, 0, 4, False, False)])


def test_earliest_root_when_the_piece_crosses_the_level_three_times():
    # g = -19 -19 0.04 1 20.04 20.04: on [2, 3] the tangents are 10 and 10, the piece is
    # 18.08 x^3 - 27.12 x^2 + 10 x + 0.04, which crosses 0.05 near x = 0.001, then twice more
    # (it dips to about -0.09 near x = 0.76). The boundary is the earliest root; the dip makes no segment.
    g = np.array([-19.0, -19.0, 0.04, 1.0, 20.04, 20.04])
    np.testing.assert_allclose(hermite_poly(g, 2), [18.08, -27.12, 10.0, 0.04], atol=1e-12)
    c = hermite_poly(g, 2)
    c[3] -= 0.05
    roots = np.sort(np.roots(c).real)
    assert len(roots) == 3 and (0 < roots).all() and (roots < 1).all()
    a = crossing(g, 1, -0.05)
    b = 2 + roots[0]
    expected = [(-1, 0, a, False, True), (0, a, b, True, True), (1, b, 5, True, False)]
    assert_segments(segs_of(g, 0.05), expected)


def test_frame_zero_is_never_a_crossing():
    # Sample 0 sits on the level (neutral); the interpolant leaves the band right at t = 0.
    g = np.array([0.5, 1.0, 1.0, 0.0, 0.0])
    c = crossing(g, 2, 0.5)
    segs = segs_of(g, 0.5)
    assert_segments(segs, [(1, 0, c, False, True), (0, c, 4, True, False)])
    # A graph that starts outside the band: its first segment does not start at a crossing.
    segs = segs_of([2.0, 2.0, 1.0, 0.0, 0.0, 0.0], 0.5)
    assert segs[0].sign == 1 and segs[0].start == 0.0 and not segs[0].start_crossing


def test_last_frame_is_never_a_crossing():
    g = np.array([0.0, 0.0, 1.0, 1.0, 0.5])
    c = crossing(g, 1, 0.5)
    # On [3, 4] the interpolant reaches 0.5 only at x = 1, the last frame.
    assert crossing(g, 3, 0.5) == pytest.approx(4.0, abs=1e-12)
    assert_segments(segs_of(g, 0.5), [(0, 0, c, False, True), (1, c, 4, True, False)])


def test_segments_cover_the_take_in_order():
    rng = np.random.default_rng(41)
    g = np.cumsum(rng.normal(size=200))
    g -= g.mean()
    segs = segs_of(g, 0.1 * np.abs(g).max())
    assert segs[0].start == 0.0 and segs[-1].end == 199.0
    for a, b in zip(segs, segs[1:], strict=False):
        assert a.end == b.start and a.end > a.start and a.sign != b.sign
        assert a.end_crossing and b.start_crossing
    # Every crossing is at the level of the band, on the sign's side.
    delta = 0.1 * np.abs(g).max()
    sp = interpolant(g)
    for a, b in zip(segs, segs[1:], strict=False):
        level = delta * (a.sign if b.sign == 0 else b.sign)
        assert float(sp(a.end)) == pytest.approx(level, abs=1e-9 * np.abs(g).max())


def test_exact_zero_holds_band_zero():
    # Key-framed hold: g = 0 0 0 1 1 1 0 0 0. On [2, 3] the Hermite piece is x (0.5 + 1.5x - x^2): root only
    # at x = 0; on [5, 6] it is (x - 1)(x^2 - 0.5x - 1): root only at x = 1. The dips of the interpolant
    # below 0 on [1, 2] and [6, 7] lie between two neutral samples and make no segment.
    g = np.array([0.0, 0, 0, 1, 1, 1, 0, 0, 0])
    assert crossing(g, 2, 0.0) == 2.0
    assert crossing(g, 5, 0.0) == pytest.approx(6.0, abs=1e-12)
    assert hermite_eval(g, 1.5) < 0
    assert_segments(segs_of(g, 0.0), [(0, 0, 2, False, True), (1, 2, 6, True, True), (0, 6, 8, True, False)])
    # With the default band the dips (down to -2/27) make no negative segment (classes are the samples').
    c1, c2 = crossing(g, 2, 0.05), crossing(g, 5, 0.05)
    assert_segments(segs_of(g, 0.05), [(0, 0, c1, False, True), (1, c1, c2, True, True), (0, c2, 8, True, False)])


# --- peaks -------------------------------------------------------------------------------------------------


def test_peak_of_a_parabola():
    t = np.arange(13.0)
    g = 1 - (t - 6) ** 2 / 16
    sp = interpolant(g)
    tp, v = peak(sp, 3.0, 9.5)
    assert tp == pytest.approx(6.0, abs=1e-9) and v == pytest.approx(1.0, abs=1e-12)
    # An interval on the rising side: the extremum is its right end.
    tp, v = peak(sp, 2.5, 4.2)
    assert tp == pytest.approx(4.2, abs=1e-12) and v == pytest.approx(1 - 1.8**2 / 16, abs=1e-12)
    tp, v = peak(interpolant(-g), 3.0, 9.5)
    assert tp == pytest.approx(6.0, abs=1e-9) and v == pytest.approx(-1.0, abs=1e-12)


def test_peak_ties_earliest():
    # Two exact maxima of the interpolant, at samples 2 and 4 (zero tangents there, monotone pieces between).
    g = np.array([0.0, 0.5, 1.0, 0.5, 1.0, 0.5, 0.0])
    tp, v = peak(interpolant(g), 0.5, 5.5)
    assert tp == pytest.approx(2.0, abs=1e-6) and v == pytest.approx(1.0, abs=1e-12)
    # Mirrored, so the earliest is not simply the first found.
    tp, v = peak(interpolant(-g), 0.5, 5.5)
    assert tp == pytest.approx(2.0, abs=1e-6) and v == pytest.approx(-1.0, abs=1e-12)


def test_peak_of_overshooting_hold_ties_earliest():
    # Hold 0 0 0 1 1 1 0 0 0: on [3, 4] the piece is 1 + 0.5 x (1 - x)^2, max 1 + 2/27 at x = 1/3;
    # on [4, 5] it is 1 + 0.5 x^2 (1 - x), max 1 + 2/27 at x = 2/3. A tie: the earlier, t = 10/3.
    g = np.array([0.0, 0, 0, 1, 1, 1, 0, 0, 0])
    tp, v = peak(interpolant(g), 2.0, 6.0)
    assert tp == pytest.approx(10 / 3, abs=1e-9) and v == pytest.approx(1 + 2 / 27, abs=1e-12)


def test_peak_reads_given_critical_times_as_it_would_solve_them():
    # The stream keeps each piece's horizontal-tangent times (piece_roots) and peak reads them instead of solving:
    # the same roots in the same order, the same peak to the bit, with flat stretches and exact ties too.
    rng = np.random.default_rng(5)
    for trial in range(300):
        n = int(rng.integers(3, 130))
        g = np.cumsum(rng.normal(size=n)) * 0.1
        if trial % 3 == 0:
            g[: n // 2] = 0.0  # flat pieces (degree 0)
        if trial % 4 == 0:
            g = np.round(g, 1)  # holds and exact ties
        first = int(rng.integers(0, 400))
        pieces = local_pieces(g, np.gradient(g), first)
        starts = np.arange(first, first + n - 1, dtype=np.float64)
        critical = piece_roots(pieces.c, starts)
        solved = critical.reshape(-1)
        assert _derivative_roots(pieces.c, starts).tobytes() == solved[~np.isnan(solved)].tobytes()
        lo = first + rng.uniform(0, n - 2)
        hi = min(first + n - 1.0, lo + rng.uniform(0, n))
        assert peak(Pieces(pieces.c, first, critical), lo, hi) == peak(pieces, lo, hi)


# --- expressions -------------------------------------------------------------------------------------------


def bumps(*parts: tuple[int, list[float]], frames: int) -> np.ndarray:
    g = np.zeros(frames)
    for at, values in parts:
        values = list(values)[: frames - at]
        g[at : at + len(values)] = values
    return g


def test_expression_amplitude_threshold():
    # A = 1. Bumps h/2 h h/2 peak exactly at h (zero tangent there, monotone flanks).
    g = bumps((3, [0.5, 1.0, 0.5]), (12, [0.06, 0.12, 0.06]), (21, [0.04, 0.08, 0.04]), frames=30)
    th = Thresholds(min_frames=0.0)
    segs, exprs = expressions(0, g, interpolant(g), 1.0, 30.0, th)
    # 0.08 is outside the band (0.05) but below amp_ratio 0.1: a segment, not an expression.
    assert [s.sign for s in segs] == [0, 1, 0, 1, 0, 1, 0]
    assert [round(x.peak, 6) for x in exprs] == [4.0, 13.0]
    assert [x.value for x in exprs] == pytest.approx([1.0, 0.12], abs=1e-12)
    # The threshold on either side of 0.12.
    _, e_lo = expressions(0, g, interpolant(g), 1.0, 30.0, Thresholds(min_frames=0.0, amp_ratio=0.12 - 1e-6))
    _, e_hi = expressions(0, g, interpolant(g), 1.0, 30.0, Thresholds(min_frames=0.0, amp_ratio=0.12 + 1e-6))
    assert len(e_lo) == 2 and len(e_hi) == 1


def test_expression_start_end_and_min_frames():
    g = bumps((5, [0.3, 0.8, 1.0, 0.8, 0.3]), frames=16)
    s, e = crossing(g, 4, 0.05), crossing(g, 9, 0.05)
    length = e - s
    _, exprs = expressions(3, g, interpolant(g), 1.0, 30.0, Thresholds())
    assert len(exprs) == 1
    x = exprs[0]
    assert x.component == 3 and x.sign == 1 and x.complete
    assert abs(x.start - s) <= TOL and abs(x.end - e) <= TOL
    assert x.duration == pytest.approx(length, abs=TOL)
    assert x.peak == pytest.approx(7.0, abs=1e-9) and x.value == pytest.approx(1.0, abs=1e-12)
    _, kept = expressions(0, g, interpolant(g), 1.0, 30.0, Thresholds(min_frames=length - 1e-6))
    _, dropped = expressions(0, g, interpolant(g), 1.0, 30.0, Thresholds(min_frames=length + 1e-6))
    assert len(kept) == 1 and dropped == []


def test_expression_starting_at_frame_zero_is_not_an_expression():
    g = bumps((0, [1.0, 1.0, 0.9, 0.5, 0.1]), (10, [0.3, 0.8, 1.0, 0.8, 0.3]), frames=20)
    segs, exprs = expressions(0, g, interpolant(g), 1.0, 30.0, Thresholds())
    assert segs[0].sign == 1 and not segs[0].start_crossing
    assert len(exprs) == 1 and exprs[0].peak == pytest.approx(12.0, abs=1e-9)


def test_negative_expression():
    g = -bumps((5, [0.3, 0.8, 1.0, 0.8, 0.3]), frames=16)
    _, exprs = expressions(0, g, interpolant(g), 1.0, 30.0, Thresholds())
    assert len(exprs) == 1
    assert exprs[0].sign == -1 and exprs[0].value == pytest.approx(-1.0, abs=1e-12)
    assert exprs[0].start == pytest.approx(crossing(g, 4, -0.05), abs=TOL)


HOLD = [0.3] + [0.6] * 11 + [0.8, 1.0, 1.0, 1.0, 0.6, 0.3]  # frames 5..22


def test_capped_view_decides_the_peak():
    # fps 10, cap = max_expression_s * fps.
    g = bumps((5, HOLD), frames=26)
    s = crossing(g, 4, 0.05)
    e = crossing(g, 22, 0.05)
    # cap 10 frames: view [s, s + 10] (s ~ 4.2) sees only the 0.6 hold (flat from 7 to 16); its piece on
    # [6, 7] is 0.6 + 0.15 x (1 - x)^2, max 0.6 + 0.6/27 at x = 1/3.
    assert 14 < s + 10 < 15
    _, exprs = expressions(0, g, interpolant(g), 1.0, 10.0, Thresholds(max_expression_s=1.0))
    (x,) = exprs
    assert x.duration == pytest.approx(10.0, abs=1e-12)
    assert abs(x.start - s) <= TOL and abs(x.end - e) <= TOL
    assert x.peak == pytest.approx(6 + 1 / 3, abs=1e-9)
    assert x.value == pytest.approx(0.6 + 0.6 / 27, abs=1e-12)
    assert x.complete
    # cap 50 frames: the whole segment (1.0 held at 18..20); the largest overshoot is on [19, 20]:
    # 1 + 0.2 x^2 (1 - x), max at x = 2/3 (on [18, 19] only 1 + 0.1 x (1 - x)^2).
    _, exprs = expressions(0, g, interpolant(g), 1.0, 10.0, Thresholds(max_expression_s=5.0))
    (x,) = exprs
    assert x.duration == pytest.approx(e - s, abs=TOL)
    assert x.peak == pytest.approx(19 + 2 / 3, abs=1e-9)
    assert x.value == pytest.approx(1 + 0.8 / 27, abs=1e-12)


def test_capped_view_makes_a_short_expression_long_enough_only_up_to_the_cap():
    # min_frames is checked on the capped length.
    g = bumps((5, HOLD), frames=26)
    _, exprs = expressions(0, g, interpolant(g), 1.0, 10.0, Thresholds(max_expression_s=0.25))
    assert exprs == []  # I~ = 2.5 < 3
    _, exprs = expressions(0, g, interpolant(g), 1.0, 10.0, Thresholds(max_expression_s=0.35))
    assert len(exprs) == 1 and exprs[0].duration == pytest.approx(3.5, abs=1e-12)


def test_completeness_cut_by_the_end_and_long_holds():
    ramp = [0.3] + [0.6] * 60
    # A = 0.6 (the hold), so the band is 0.05 * 0.6.
    s = crossing(bumps((5, ramp), frames=40), 4, 0.05 * 0.6)
    th = Thresholds(max_expression_s=1.0)  # cap 10 frames at 10 fps
    # Cut by the take's end before the cap: incomplete (but still an expression).
    g = bumps((5, ramp), frames=10)
    _, exprs = expressions(0, g, interpolant(g), 0.6, 10.0, th)
    (x,) = exprs
    assert not x.complete and x.end == 9.0 and x.duration == pytest.approx(9 - s, abs=TOL)
    # A hold reaching the cap inside the known frames: complete.
    g = bumps((5, ramp), frames=40)
    (x,) = expressions(0, g, interpolant(g), 0.6, 10.0, th)[1]
    assert x.complete and x.end == 39.0 and x.duration == pytest.approx(10.0, abs=1e-12)
    # The boundary: s + 10 ~ 14.4 must lie within the last frame.
    assert 14 < s + 10 < 15
    g = bumps((5, ramp), frames=15)  # last frame 14
    assert not expressions(0, g, interpolant(g), 0.6, 10.0, th)[1][0].complete
    g = bumps((5, ramp), frames=16)  # last frame 15
    assert expressions(0, g, interpolant(g), 0.6, 10.0, th)[1][0].complete


def test_key_framed_take_with_exact_zero_holds_through_the_pipeline():
    # Two groups of points, key-framed displacements with exact zero holds, no filter, band 0.
    frames = 40
    key_a = np.zeros(frames)
    key_a[3:6] = 1.0  # G_a: 0 0 0 1 1 1 0 ...  ->  positive segment [2, 6]
    key_a[20:23] = -1.0  # negative segment [19, 23]
    key_b = np.zeros(frames)
    key_b[10:13] = 2.0
    key_b[28:31] = -2.0
    rest = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 5.0, 0], [0, 6.0, 0], [3.0, 3, 3]])
    x = np.repeat(rest[None], frames, axis=0)
    x[:, 0, 0] += 1.0 * key_a
    x[:, 1, 0] += 0.5 * key_a
    x[:, 2, 1] += 1.0 * key_b
    x[:, 3, 1] += 0.75 * key_b
    res = anticipate(
        Take(x, 30.0),
        filter=FilterSpec(kind="none"),
        thresholds=Thresholds(neutral_band=0.0, min_frames=2.0),
    )
    ana = res.analysis
    assert res.model.label.tolist() == [1, 1, 0, 0, -1]  # b moves more: seeded first
    exprs_b, exprs_a = ana.expressions
    assert [(x.sign, x.start, x.end) for x in exprs_a] == [
        (1, pytest.approx(2.0, abs=1e-9), pytest.approx(6.0, abs=1e-9)),
        (-1, pytest.approx(19.0, abs=1e-9), pytest.approx(23.0, abs=1e-9)),
    ]
    assert [(x.sign, x.start, x.end) for x in exprs_b] == [
        (1, pytest.approx(9.0, abs=1e-9), pytest.approx(13.0, abs=1e-9)),
        (-1, pytest.approx(27.0, abs=1e-9), pytest.approx(31.0, abs=1e-9)),
    ]
    # G_a = mean(1, 0.5) key_a = 0.75 key_a; the hold's overshoot ties at 1/3 and 2/3 of the hold: earliest.
    assert exprs_a[0].peak == pytest.approx(3 + 1 / 3, abs=1e-9)
    assert exprs_a[0].value == pytest.approx(0.75 * (1 + 2 / 27), abs=1e-12)
    assert exprs_b[1].peak == pytest.approx(28 + 1 / 3, abs=1e-9)
    assert exprs_b[1].value == pytest.approx(-1.75 * (1 + 2 / 27), abs=1e-12)
    assert all(x.complete for x in exprs_a + exprs_b)
    np.testing.assert_allclose(res.model.amplitude, [1.75, 0.75], rtol=1e-12)


def test_threshold_defaults_are_the_spec_defaults():
    th = Thresholds()
    assert (th.neutral_band, th.max_expression_s, th.amp_ratio, th.min_frames, th.trigger_ratio) == (
        0.05,
        2.0,
        0.1,
        3.0,
        0.3,
    )


@pytest.mark.parametrize("seed", range(6))
def test_random_graphs_boundaries_are_earliest_level_crossings(seed):
    # A brute-force second path: each boundary lies on an interval whose sample classes change, the
    # hand-written Hermite piece equals the level there, and a dense scan of that piece finds no earlier
    # crossing of the level between the interval's start (or the boundary before it) and the boundary.
    rng = np.random.default_rng(60 + seed)
    g = np.cumsum(rng.normal(size=120)) * rng.uniform(0.2, 3.0)
    g -= np.median(g)
    scale = np.abs(g).max()
    delta = rng.uniform(0.02, 0.3) * scale
    cls = np.where(g > delta, 1, np.where(g < -delta, -1, 0))
    changes = np.flatnonzero(cls[1:] != cls[:-1])
    segs = segs_of(g, delta)
    assert len(segs) >= 3
    prev = 0.0
    for a, b in zip(segs, segs[1:], strict=False):
        t = a.end
        level = delta * (a.sign if b.sign == 0 else b.sign)
        on = [k for k in changes if k <= t <= k + 1]
        assert on, f"boundary {t} is not on an interval whose classes change"
        k = on[0] if len(on) == 1 or prev <= on[0] + 1 else on[1]
        piece = hermite_poly(g, k)
        assert np.polyval(piece, t - k) == pytest.approx(level, abs=1e-9 * scale)
        lo = max(float(k), prev)
        if t - lo > 1e-6:
            f = np.polyval(piece, np.linspace(lo, t, 4001)[1:-20] - k) - level
            assert (np.sign(f[1:]) * np.sign(f[:-1]) >= 0).all(), f"an earlier root before {t} (interval {k})"
        prev = t


@pytest.mark.parametrize("dense_entries", [0, 1 << 30])
def test_pose_projection_is_the_mean_projection_of_each_component(monkeypatch, dense_entries):
    # G_c = mean over the members of u_n . (x_n - X0_n), by a plain loop, for the gather and the dense branch.
    from offline.graph.projection import PoseProjection

    monkeypatch.setattr(PoseProjection, "DENSE_ENTRIES", dense_entries)
    rng = np.random.default_rng(4)
    points, count = 40, 5
    label = rng.integers(-1, count, size=points)
    label[:count] = np.arange(count)  # every component has a member
    x0, axis, x = rng.normal(size=(3, points, 3))
    proj = PoseProjection(x0, axis, label, count)
    assert (proj.dense is None) == (dense_entries == 0)
    want = [np.mean([axis[n] @ (x[n] - x0[n]) for n in np.flatnonzero(label == c)]) for c in range(count)]
    np.testing.assert_allclose(proj(x), want, rtol=0, atol=1e-12)
    out = np.empty(count)
    assert proj(x - x0, out=out, offset=False) is out
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(proj(x), animation_graphs(x[None], x0, axis, label, count)[0], rtol=0, atol=1e-12)


def test_pose_projection_terms_of_a_few_points_are_those_of_the_whole_pose():
    # The stream re-projects a blended frame from the leaving frame's per-point terms, recomputing only the points
    # a window wrote: those rows' terms, and the sums from them, must be the whole pose's to the bit.
    from offline.graph.projection import PoseProjection

    rng = np.random.default_rng(6)
    for points in (50, 700, 5023):
        count = 7
        label = rng.integers(-1, count, size=points)
        x0, axis, x = rng.normal(size=(3, points, 3)) * rng.uniform(0.1, 100.0)
        proj = PoseProjection(x0, axis, label, count)
        terms = proj.products(x)
        rows = np.sort(rng.choice(points, size=points // 9, replace=False))
        assert proj.products(x, rows=rows).tobytes() == terms[rows].tobytes()
        if proj.dense is None:
            assert proj.summed(terms).tobytes() == proj(x).tobytes()


def test_pose_projection_terms_are_the_dot_products_of_the_points():
    # PoseProjection's per-point terms: each point's three products summed, (x0 w0 + x2 w2) + x1 w1 (the order of
    # numpy's einsum kernel on x86-64, so the stream kept its results), against einsum within the rounding of three
    # products and two sums (the order einsum sums in depends on the build; the bits are not compared).
    from offline.graph.projection import einsum_terms

    rng = np.random.default_rng(7)
    for points in (1, 2, 3, 7, 50, 701, 5023):
        x, w = rng.normal(size=(2, points, 3)) * rng.uniform(1e-6, 1e6, size=(2, points, 3))
        zero = rng.random((2, points, 3)) < 0.25  # products of +-0, and sums that cancel to zero
        x[zero[0]] = rng.choice([0.0, -0.0], size=int(zero[0].sum()))
        w[zero[1]] = rng.choice([0.0, -0.0], size=int(zero[1].sum()))
        x[::5, 1] = -x[::5, 0] * w[::5, 0] / np.where(w[::5, 1] == 0, 1.0, w[::5, 1])
        got = einsum_terms(x, w)
        bound = 4.0 * np.finfo(float).eps * np.abs(x * w).sum(axis=1)
        assert (np.abs(got - np.einsum("nk,nk->n", x, w)) <= bound).all()
        by_hand = (x[:, 0] * w[:, 0] + x[:, 2] * w[:, 2]) + x[:, 1] * w[:, 1]
        assert (np.abs(got - by_hand) <= bound).all()
        assert not np.signbit(got[got == 0.0]).any()  # a sum of zeros is +0, as einsum's
