"""Independent checks of SPEC steps 3-4: neutral pose, covariances, principal directions, static points."""

from __future__ import annotations

import numpy as np
import pytest

from offline.pca import covariances, moving_points, neutral_pose, principal_directions


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def line_take(rng: np.random.Generator, frames: int, directions: list[np.ndarray], scales: list[float]):
    """Each point n moves along its line: X(t, n) = p_n + s_n(t) v_n. Returns take, rest, directions, s."""
    points = len(directions)
    rest = rng.normal(size=(points, 3)) * 10.0
    s = np.stack([scale * rng.normal(size=frames) for scale in scales], axis=1)  # (T, N)
    v = np.stack(directions)
    x = rest[None] + s[:, :, None] * v[None]
    return x, rest, v, s


def test_neutral_pose_choices():
    rng = np.random.default_rng(20)
    x = rng.normal(size=(10, 4, 3))
    assert np.array_equal(neutral_pose(x), x[0])
    assert np.array_equal(neutral_pose(x, 3), x[3])
    np.testing.assert_allclose(neutral_pose(x, (2, 5)), (x[2] + x[3] + x[4]) / 3.0, atol=1e-15)
    # Per-point median over 10 frames: mean of the 5th and 6th order statistics of each coordinate.
    srt = np.sort(x, axis=0)
    np.testing.assert_allclose(neutral_pose(x, "median"), 0.5 * (srt[4] + srt[5]), atol=1e-15)


def test_neutral_pose_rejects_outside_frames():
    x = np.zeros((5, 2, 3))
    with pytest.raises(ValueError):
        neutral_pose(x, 5)
    with pytest.raises(ValueError):
        neutral_pose(x, (3, 3))
    with pytest.raises(ValueError):
        neutral_pose(x, (0, 6))


def test_covariance_of_a_point_on_a_line_is_rank_one():
    rng = np.random.default_rng(21)
    dirs = [unit([1, 0, 0]), unit([0, 2, 1]), unit([1, -1, 1]), unit([0.3, 0.2, -0.9])]
    x, rest, v, s = line_take(rng, 50, dirs, [1.0, 0.5, 2.0, 0.1])
    x0 = x[0]
    cov = covariances(x, x0)
    # cov_n = var(s_n) v_n v_n^T, var with divisor T (numpy's default ddof=0)
    for n in range(4):
        expected = s[:, n].var() * np.outer(v[n], v[n])
        np.testing.assert_allclose(cov[n], expected, atol=1e-12)


def test_covariance_divisor_is_frame_count_by_hand():
    # One point, x coordinate 0, 2, 4, 6 (mean 3): sum of squares 9+1+1+9 = 20, divided by T = 4 -> 5.
    x = np.zeros((4, 1, 3))
    x[:, 0, 0] = [0.0, 2.0, 4.0, 6.0]
    x[:, 0, 1] = [1.0, 1.0, 1.0, 1.0]
    cov = covariances(x, x[0])
    expected = np.zeros((3, 3))
    expected[0, 0] = 5.0
    np.testing.assert_allclose(cov[0], expected, atol=1e-15)
    d = principal_directions(x, x[0])
    assert d.magnitude[0] == pytest.approx(np.sqrt(5.0), rel=1e-14)
    np.testing.assert_allclose(np.abs(d.axis[0]), [1.0, 0.0, 0.0], atol=1e-14)


def test_principal_direction_and_magnitude_of_lines():
    rng = np.random.default_rng(22)
    dirs = [unit([1, 0, 0]), unit([0, 1, 0]), unit([0, 0, 1]), unit([1, 1, 0]), unit([-1, 2, 3])]
    scales = [1.0, 0.3, 3.0, 0.7, 1.5]
    x, rest, v, s = line_take(rng, 80, dirs, scales)
    d = principal_directions(x, x[0])
    assert d.axis.shape == (5, 3) and d.magnitude.shape == (5,)
    for n in range(5):
        assert abs(abs(d.axis[n] @ v[n]) - 1.0) < 1e-12
        assert d.magnitude[n] == pytest.approx(s[:, n].std(), rel=1e-10)
    np.testing.assert_allclose(np.linalg.norm(d.axis, axis=1), 1.0, atol=1e-12)


def test_neutral_does_not_change_directions():
    # The mean is removed, so the neutral pose only shifts D_n and leaves the covariance alone.
    rng = np.random.default_rng(23)
    x, rest, v, s = line_take(rng, 40, [unit([2, 1, 0]), unit([0, 1, -1])], [1.0, 2.0])
    a = principal_directions(x, x[0])
    b = principal_directions(x, np.zeros((2, 3)))
    np.testing.assert_allclose(a.magnitude, b.magnitude, rtol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(a.axis * b.axis, axis=1)), 1.0, atol=1e-12)


def test_largest_eigenvalue_wins_for_an_ellipse():
    # x = 3 cos, y = sin over a whole number of periods: var_x = 9/2, var_y = 1/2.
    frames = 64
    t = np.arange(frames) * 2 * np.pi / frames
    x = np.zeros((frames, 1, 3))
    x[:, 0, 0] = 3 * np.cos(t)
    x[:, 0, 1] = np.sin(t)
    d = principal_directions(x, x[0])
    np.testing.assert_allclose(np.abs(d.axis[0]), [1, 0, 0], atol=1e-12)
    assert d.magnitude[0] == pytest.approx(np.sqrt(4.5), rel=1e-12)


def test_static_ratio_rule():
    m = np.array([1.0, 0.05, 0.0501, 0.0, 0.5, 0.0499])
    # static when m_n <= 0.05 * max m = 0.05 (equality is static)
    assert moving_points(m, 0.05).tolist() == [True, False, True, False, True, False]
    assert moving_points(m, 0.0).tolist() == [True, True, True, False, True, True]
    assert moving_points(m, 0.5).tolist() == [True, False, False, False, False, False]
    assert moving_points(2 * m, 0.05).tolist() == [True, False, True, False, True, False]


def test_all_static_when_nothing_moves():
    assert moving_points(np.zeros(4), 0.05).tolist() == [False] * 4
    x = np.ones((6, 3, 3))
    d = principal_directions(x, x[0])
    np.testing.assert_allclose(d.magnitude, 0.0, atol=0)
    assert not moving_points(d.magnitude, 0.05).any()


def test_static_point_through_principal_directions():
    rng = np.random.default_rng(24)
    # Point 1 moves 1/25 as much as point 0 along the same kind of line: below 5% -> static.
    s = rng.normal(size=60)
    x = np.zeros((60, 3, 3))
    x[:, 0, 0] = s
    x[:, 1, 1] = s / 25.0
    x[:, 2, 2] = s / 10.0
    d = principal_directions(x, x[0])
    np.testing.assert_allclose(d.magnitude, s.std() * np.array([1.0, 0.04, 0.1]), rtol=1e-10)
    assert moving_points(d.magnitude, 0.05).tolist() == [True, False, True]
