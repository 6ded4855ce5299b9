"""Independent checks of SPEC step 2 (multiresolution, gaussian, binomial, One Euro and no filtering).

Expected values are worked by hand or by a plain-loop second implementation written here, never copied from
the library's output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from offline.filtering import FilterSpec, apply_filter

W = [1.0, 4.0, 6.0, 4.0, 1.0]  # times 1/16


def reflect_index(n: int, size: int) -> int:
    """Half-sample symmetric index (d c b a | a b c d | d c b a), for any n."""
    period = 2 * size
    n %= period
    return n if n < size else period - 1 - n


def blur_loop(x: list[float], k: int) -> list[float]:
    """One pass of the level-k dilated kernel, written with plain loops."""
    size = len(x)
    step = 2**k
    out = []
    for n in range(size):
        acc = 0.0
        for j, w in zip(range(-2, 3), W, strict=True):
            acc += w / 16.0 * x[reflect_index(n + step * j, size)]
        out.append(acc)
    return out


def mrf_loop(x: list[float], gains: tuple[float, ...]) -> list[float]:
    """``G_0 + sum_k (g_k - 1) L_k`` by the definition, level by level."""
    levels = [list(x)]
    for k in range(len(gains)):
        levels.append(blur_loop(levels[-1], k))
    out = list(x)
    for k, g in enumerate(gains):
        for n in range(len(x)):
            out[n] += (g - 1.0) * (levels[k][n] - levels[k + 1][n])
    return out


def test_default_is_one_binomial_pass_by_hand():
    # x = [16, 0, 0, 0, 0, 0, 0, 0]; with the mirrored edge x[-1] = 16, x[-2] = 0:
    # y0 = (0 + 4*16 + 6*16 + 0 + 0)/16 = 10, y1 = (16 + 4*16)/16 = 5, y2 = 16/16 = 1, rest 0.
    x = np.array([16.0, 0, 0, 0, 0, 0, 0, 0])
    y = apply_filter(x, FilterSpec())
    np.testing.assert_allclose(y, [10, 5, 1, 0, 0, 0, 0, 0], atol=1e-14)
    # The right edge mirrors the same way.
    np.testing.assert_allclose(apply_filter(x[::-1], FilterSpec()), [0, 0, 0, 0, 0, 1, 5, 10], atol=1e-14)


def test_default_short_signal_by_hand():
    # x = [1, 2, 4, 8, 3], padded 2 1 | 1 2 4 8 3 | 3 8
    # y0 = (2 + 4*1 + 6*1 + 4*2 + 4)/16 = 24/16
    # y1 = (1 + 4*1 + 6*2 + 4*4 + 8)/16 = 41/16
    # y2 = (1 + 4*2 + 6*4 + 4*8 + 3)/16 = 68/16
    # y3 = (2 + 4*4 + 6*8 + 4*3 + 3)/16 = 81/16
    # y4 = (4 + 4*8 + 6*3 + 4*3 + 8)/16 = 74/16
    x = np.array([1.0, 2.0, 4.0, 8.0, 3.0])
    expected = np.array([24, 41, 68, 81, 74]) / 16.0
    np.testing.assert_allclose(apply_filter(x, FilterSpec()), expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(apply_filter(x, FilterSpec(gains=(0.0, 1.0))), expected, rtol=0, atol=1e-14)


def test_default_on_a_take_filters_each_coordinate_along_time():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(9, 4, 3))
    y = apply_filter(x, FilterSpec())
    assert y.shape == x.shape
    for n in range(4):
        for d in range(3):
            np.testing.assert_allclose(y[:, n, d], blur_loop(list(x[:, n, d]), 0), rtol=0, atol=1e-13)


@pytest.mark.parametrize("gains", [(1.0,), (1.0, 1.0), (1.0, 1.0, 1.0, 1.0)])
def test_all_gains_one_is_bit_exact_identity(gains):
    rng = np.random.default_rng(2)
    x = rng.normal(size=(37, 5, 3)) * 1e3 + 1e-3
    y = apply_filter(x, FilterSpec(gains=gains))
    assert np.array_equal(y, x)
    assert y is not x


def test_none_is_bit_exact_identity():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(11, 2, 3))
    assert np.array_equal(apply_filter(x, FilterSpec(kind="none")), x)


@pytest.mark.parametrize(
    "gains, reach",
    [
        ((0.0, 1.0), 2),  # 2 (2^1 - 1)
        ((0.0,), 2),
        ((2.0, 1.0, 1.0), 2),
        ((1.0, 0.0), 6),  # 2 (2^2 - 1)
        ((0.5, 1.0, 2.0, 1.0), 14),  # 2 (2^3 - 1)
        ((1.0, 1.0, 1.0, 0.0), 30),  # 2 (2^4 - 1)
        ((1.0, 1.0), 0),
    ],
)
def test_mrf_reach(gains, reach):
    assert FilterSpec(gains=gains).reach == reach


@pytest.mark.parametrize("sigma, reach", [(1.0, 4), (1.3, 6), (0.25, 1), (2.0, 8), (0.6, 3)])
def test_gaussian_reach_is_ceil_four_sigma(sigma, reach):
    assert reach == math.ceil(4 * sigma)
    assert FilterSpec(kind="gaussian", sigma=sigma).reach == reach


def test_none_reach_is_zero():
    assert FilterSpec(kind="none").reach == 0


def support(y: np.ndarray, centre: int) -> tuple[int, int]:
    nz = np.flatnonzero(y != 0.0)
    return int(nz.min() - centre), int(nz.max() - centre)


@pytest.mark.parametrize(
    "spec",
    [
        FilterSpec(),
        FilterSpec(gains=(1.0, 0.0)),
        FilterSpec(gains=(0.5, 1.0, 2.0)),
        FilterSpec(gains=(2.0, 0.3, 1.0, 0.0)),
        FilterSpec(kind="gaussian", sigma=1.0),
        FilterSpec(kind="gaussian", sigma=1.3),
        FilterSpec(kind="gaussian", sigma=0.25),
        FilterSpec(kind="binomial"),
    ],
)
def test_impulse_response_support_equals_reach(spec):
    size = 129
    centre = 64
    x = np.zeros(size)
    x[centre] = 1.0
    y = apply_filter(x, spec)
    assert support(y, centre) == (-spec.reach, spec.reach)
    # A filter that keeps DC (every mrf here keeps the lowest band with gain 1, gaussian normalises).
    np.testing.assert_allclose(y.sum(), 1.0, atol=1e-12)


def test_gaussian_impulse_is_normalised_truncated_gaussian():
    sigma = 1.3
    r = math.ceil(4 * sigma)
    j = np.arange(-r, r + 1)
    w = np.exp(-0.5 * (j / sigma) ** 2)
    w /= w.sum()
    x = np.zeros(41)
    x[20] = 1.0
    y = apply_filter(x, FilterSpec(kind="gaussian", sigma=sigma))
    np.testing.assert_allclose(y[20 - r : 20 + r + 1], w, rtol=0, atol=1e-14)


def test_gain_two_on_band_zero_by_hand():
    # Output x + (2 - 1) L_0 = x + (x - G_1) = 2x - G_1.
    # For x = [16, 0, 0, 0, 0, 0, 0, 0], G_1 = [10, 5, 1, 0, ...]  ->  [22, -5, -1, 0, ...].
    x = np.array([16.0, 0, 0, 0, 0, 0, 0, 0])
    expected = [22, -5, -1, 0, 0, 0, 0, 0]
    np.testing.assert_allclose(apply_filter(x, FilterSpec(gains=(2.0,))), expected, atol=1e-14)
    np.testing.assert_allclose(apply_filter(x, FilterSpec(gains=(2.0, 1.0))), expected, atol=1e-14)
    # The short signal: 2x - G_1 with G_1 = [24, 41, 68, 81, 74]/16.
    s = np.array([1.0, 2.0, 4.0, 8.0, 3.0])
    np.testing.assert_allclose(
        apply_filter(s, FilterSpec(gains=(2.0,))), 2 * s - np.array([24, 41, 68, 81, 74]) / 16.0, atol=1e-14
    )


def test_gain_two_exaggerates_a_bump():
    t = np.arange(40, dtype=float)
    x = np.exp(-0.5 * ((t - 20) / 2.0) ** 2)
    y = apply_filter(x, FilterSpec(gains=(2.0,)))
    # Sharpening: the peak grows and the flanks dip below the original.
    assert y[20] > x[20]
    assert y[20] == pytest.approx(2 * x[20] - blur_loop(list(x), 0)[20], abs=1e-14)


@pytest.mark.parametrize("gains", [(0.0, 1.0), (1.0, 0.0), (0.5, 2.0, 0.0), (2.0, 1.0, 0.25), (0.0, 0.0, 0.0, 1.5)])
def test_multilevel_matches_loop_definition(gains):
    rng = np.random.default_rng(4)
    x = rng.normal(size=23)
    np.testing.assert_allclose(apply_filter(x, FilterSpec(gains=gains)), mrf_loop(list(x), gains), atol=1e-12)


def test_reflect_edges_on_signal_shorter_than_kernel():
    # Level 1 reaches 4 samples out; on a 3-sample signal the reflection wraps more than once.
    x = [3.0, -1.0, 2.0]
    gains = (1.0, 0.0)
    got = apply_filter(np.array(x), FilterSpec(gains=gains))
    np.testing.assert_allclose(got, mrf_loop(x, gains), atol=1e-13)


def test_filter_defaults_are_the_spec_defaults():
    spec = FilterSpec()
    assert spec.kind == "mrf" and spec.gains == (0.0, 1.0) and spec.sigma == 1.0 and spec.reach == 2


@pytest.mark.parametrize(
    "spec",
    [FilterSpec(), FilterSpec(gains=(0.5, 2.0, 0.0)), FilterSpec(kind="gaussian", sigma=3.0), FilterSpec(kind="none")],
    ids=["mrf", "mrf3", "gaussian", "none"],
)
@pytest.mark.parametrize("shape", [(50,), (50, 7), (50, 13, 3), (3, 5, 3)], ids=["1d", "graph", "take", "short"])
def test_filtering_in_place_gives_the_same_bits(spec, shape, monkeypatch):
    import offline.filtering as filtering

    monkeypatch.setattr(filtering, "SLAB_VALUES", 40)  # several slabs, one of them short
    x = np.random.default_rng(7).normal(size=shape)
    expected = apply_filter(x, spec)
    into = np.full(shape, np.nan)
    assert apply_filter(x, spec, out=into) is into
    assert into.tobytes() == expected.tobytes()
    own = x.copy()
    assert apply_filter(own, spec, out=own) is own
    assert own.tobytes() == expected.tobytes()


def test_filtering_into_a_wrong_array_is_refused():
    x = np.zeros((10, 2, 3))
    with pytest.raises(ValueError, match="float64 array of shape"):
        apply_filter(x, FilterSpec(), out=np.zeros((10, 2, 3), dtype=np.float32))
    with pytest.raises(ValueError, match="float64 array of shape"):
        apply_filter(x, FilterSpec(), out=np.zeros((10, 3, 3)))


def test_binomial_is_one_two_one_over_four_with_reflected_edges():
    spec = FilterSpec(kind="binomial")
    assert spec.reach == 1
    x = np.array([0.0, 1.0, 4.0, 9.0, 16.0, 25.0])
    # By hand: (x[t-1] + 2 x[t] + x[t+1]) / 4, the edges half-sample symmetric (x[-1] = x[0], x[6] = x[5]).
    want = np.array([0.25, 1.5, 4.5, 9.5, 16.5, 22.75])
    np.testing.assert_allclose(apply_filter(x, spec), want, rtol=0, atol=1e-15)


# --- the One Euro filter (causal) --------------------------------------------------------------------------------


def test_one_euro_equals_its_authors_implementation_coordinate_by_coordinate():
    # Casiez and Roussel's own Python implementation (PyPI OneEuroFilter), a scalar at a time, against ours over
    # a whole array at once; our beta is per motion range (``beta / scale`` is theirs).
    from OneEuroFilter import OneEuroFilter

    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(size=(400, 3, 3)), axis=0)
    x[150:170] += 25.0  # a fast jump: the cutoff opens
    for fps, spec in [
        (60.0, FilterSpec(kind="oneeuro", scale=4.0)),
        (30.0, FilterSpec(kind="oneeuro", min_cutoff=1.0, beta=0.5, d_cutoff=2.0, scale=1.0)),
        (120.0, FilterSpec(kind="oneeuro", min_cutoff=3.0, beta=0.0)),
    ]:
        got = apply_filter(x, spec, fps=fps)
        for n in range(3):
            for d in range(3):
                ref = OneEuroFilter(fps, spec.min_cutoff, spec.beta / spec.scale, spec.d_cutoff)
                want = [ref(float(v)) for v in x[:, n, d]]
                np.testing.assert_allclose(got[:, n, d], want, rtol=0, atol=1e-12 * np.ptp(x))


def test_one_euro_first_frames_by_hand():
    # Frame 0 passes; frame 1: the speed (1 - 0) * fps low-passed from 0 at d_cutoff gives a_d * fps, the cutoff
    # min_cutoff + beta * a_d * fps, and the value a * 1 + (1 - a) * 0 with a = 1 / (1 + fps / (2 pi cutoff)).
    fps, mc, beta, dc = 60.0, 2.0, 0.01, 1.0
    spec = FilterSpec(kind="oneeuro", min_cutoff=mc, beta=beta, d_cutoff=dc)
    y = apply_filter(np.array([0.0, 1.0]), spec, fps=fps)
    a_d = 1.0 / (1.0 + fps / (2 * math.pi * dc))
    cutoff = mc + beta * a_d * fps
    a = 1.0 / (1.0 + fps / (2 * math.pi * cutoff))
    np.testing.assert_allclose(y, [0.0, a], rtol=1e-14, atol=0)


def test_one_euro_is_causal_with_reach_zero_and_does_not_overshoot_a_step():
    spec = FilterSpec(kind="oneeuro")
    assert spec.reach == 0 and spec.causal and not FilterSpec().causal
    x = np.concatenate([np.zeros(20), np.ones(40)])
    y = apply_filter(x, spec, fps=60.0)
    later = x.copy()
    later[35:] = -3.0  # what comes after frame 34 changes nothing before it
    np.testing.assert_array_equal(apply_filter(later, spec, fps=60.0)[:35], y[:35])
    assert np.all(np.diff(y) >= 0) and y.max() <= 1.0 and y[:20].max() == 0.0
    assert y[-1] > 0.999  # it settles on the step


def test_one_euro_in_place_gives_the_same_values_and_needs_the_rate():
    spec = FilterSpec(kind="oneeuro")
    x = np.random.default_rng(5).normal(size=(50, 13, 3))
    expected = apply_filter(x, spec, fps=30.0)
    own = x.copy()
    assert apply_filter(own, spec, out=own, fps=30.0) is own
    np.testing.assert_allclose(own, expected, rtol=0, atol=1e-12 * np.ptp(x))
    with pytest.raises(ValueError, match="frame rate"):
        apply_filter(x, spec)
    with pytest.raises(ValueError, match="float64 array of shape"):
        apply_filter(x, spec, out=np.zeros((50, 13, 2)), fps=30.0)


@pytest.mark.parametrize("field, value", [("min_cutoff", 0.0), ("d_cutoff", -1.0), ("scale", math.inf), ("beta", -0.1)])
def test_one_euro_parameters_out_of_range_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        FilterSpec(kind="oneeuro", **{field: value})


def test_one_euro_reads_and_writes_any_layout_as_the_c_ordered_take():
    spec = FilterSpec(kind="oneeuro")
    x = np.cumsum(np.random.default_rng(9).normal(size=(60, 6, 3)), axis=0)
    want = apply_filter(x, spec, fps=30.0)
    tol = 1e-12 * np.ptp(x)
    np.testing.assert_allclose(apply_filter(np.asfortranarray(x), spec, fps=30.0), want, rtol=0, atol=tol)
    np.testing.assert_allclose(apply_filter(x[:, ::2], spec, fps=30.0), want[:, ::2], rtol=0, atol=tol)
    own = np.asfortranarray(x.copy())
    assert apply_filter(own, spec, out=own, fps=30.0) is own
    np.testing.assert_allclose(own, want, rtol=0, atol=tol)


@pytest.mark.parametrize(
    "field, value", [("min_cutoff", 1e308), ("scale", 1e-310), ("beta", True), ("beta", 1e308), ("d_cutoff", 2e6)]
)
def test_one_euro_parameters_that_would_overflow_its_cutoff_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        FilterSpec(kind="oneeuro", **{field: value})
