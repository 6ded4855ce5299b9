"""The missing-sample rule of SPEC "Data" (offline.gaps)."""

from __future__ import annotations

import numpy as np
import pytest

from offline.errors import TakeError
from offline.gaps import fill_gaps, gap_runs, max_gap_frames, missing_samples


def line_take(frames: int = 40, points: int = 3) -> np.ndarray:
    """Point n moves on the line (n + 2t, 10n - t, 5): linear interpolation must rebuild it exactly."""
    t = np.arange(frames, dtype=np.float64)[:, None]
    n = np.arange(points, dtype=np.float64)[None, :]
    return np.stack([n + 2.0 * t, 10.0 * n - t, 5.0 + 0.0 * t * n], axis=2)


@pytest.mark.parametrize(("fps", "expected"), [(60, 15), (30, 8), (10, 2), (50, 12), (23.976, 6), (120, 30)])
def test_max_gap_is_python_round_of_a_quarter_second(fps: float, expected: int) -> None:
    # 30 fps: 7.5 -> 8 and 10 fps: 2.5 -> 2, 50 fps: 12.5 -> 12 (round half to even)
    assert max_gap_frames(fps) == expected
    assert fill_gaps(line_take(), fps).max_gap == expected


def test_missing_means_any_coordinate_non_finite() -> None:
    x = np.zeros((3, 2, 3))
    x[0, 1, 2] = np.nan
    x[2, 0, 0] = np.inf
    assert missing_samples(x).tolist() == [[False, True], [False, False], [True, False]]


def test_gap_runs() -> None:
    m = np.array([True, True, False, False, True, False, True, True, True])
    assert gap_runs(m).tolist() == [[0, 1], [4, 4], [6, 8]]
    assert gap_runs(np.zeros(5, dtype=bool)).shape == (0, 2)


def test_no_gaps_gives_an_equal_copy() -> None:
    x = line_take()
    result = fill_gaps(x, 60.0)
    assert result.positions is not x
    assert np.array_equal(result.positions, x)
    assert result.analysed.tolist() == [True, True, True]
    assert result.filled == []


def test_interior_gap_is_filled_on_the_line() -> None:
    x = line_take()
    gappy = x.copy()
    gappy[5:9, 1] = np.nan  # 4 frames
    gappy[20, 2, 1] = np.inf  # one bad coordinate makes the whole sample missing
    kept = gappy.copy()
    result = fill_gaps(gappy, 60.0)
    np.testing.assert_allclose(result.positions, x, rtol=0, atol=1e-12)
    # by hand: point 1 at t=6 lies at (1 + 12, 10 - 6, 5)
    np.testing.assert_allclose(result.positions[6, 1], [13.0, 4.0, 5.0], rtol=0, atol=1e-12)
    assert result.filled == [(1, 5, 8), (2, 20, 20)]
    assert np.array_equal(gappy, kept, equal_nan=True)  # the input is not modified


def test_gap_between_unequal_neighbours_is_the_straight_segment() -> None:
    x = np.zeros((6, 1, 3))
    x[:, 0, 0] = [0.0, 1.0, np.nan, np.nan, np.nan, 9.0]  # from 1 at t=1 to 9 at t=5: 3, 5, 7
    x[2:5, 0, :] = np.nan
    result = fill_gaps(x, 60.0)
    assert result.positions[:, 0, 0].tolist() == [0.0, 1.0, 3.0, 5.0, 7.0, 9.0]
    assert result.positions[:, 0, 1].tolist() == [0.0] * 6


def test_edge_gaps_hold_the_nearest_valid_sample() -> None:
    x = line_take(frames=30)
    gappy = x.copy()
    gappy[:3, 0] = np.nan
    gappy[-4:, 0] = np.nan
    result = fill_gaps(gappy, 60.0)
    for t in range(3):
        assert result.positions[t, 0].tolist() == x[3, 0].tolist()
    for t in range(26, 30):
        assert result.positions[t, 0].tolist() == x[25, 0].tolist()
    assert result.filled == [(0, 0, 2), (0, 26, 29)]
    assert np.array_equal(result.positions[:, 1:], x[:, 1:])


def test_gap_of_exactly_max_gap_is_filled() -> None:
    x = line_take()
    x[10:25, 0] = np.nan  # 15 frames, the limit at 60 fps
    result = fill_gaps(x, 60.0)
    assert result.filled == [(0, 10, 24)]
    np.testing.assert_allclose(result.positions, line_take(), rtol=0, atol=1e-12)


def test_too_long_gap_names_the_point_and_frames() -> None:
    x = line_take()
    x[10:26, 1] = np.nan  # 16 frames > 15
    with pytest.raises(TakeError) as err:
        fill_gaps(x, 60.0, names=["Nose", "Chin", "Brow"], source="take.c3d")
    assert str(err.value) == (
        "take.c3d: point 'Chin' is missing in frames 10-25 (16 frames; at most 15 can be filled at 60 fps)"
    )


def test_too_long_gap_without_names_uses_the_index_and_counts_the_others() -> None:
    x = line_take(frames=60)
    x[3:12, 2] = np.nan  # 9 frames > 8 at 30 fps
    x[30:40, 2] = np.nan
    x[40:50, 0] = np.nan
    with pytest.raises(TakeError) as err:
        fill_gaps(x, 30.0)
    message = str(err.value)
    assert message.startswith("point #0 is missing in frames 40-49 (10 frames; at most 8 can be filled at 30 fps)")
    assert message.endswith("; 2 more gaps are too long")


def test_too_long_edge_gap_fails_too() -> None:
    x = line_take()
    x[:16, 0] = np.nan
    with pytest.raises(TakeError, match=r"point #0 is missing in frames 0-15 \(16 frames"):
        fill_gaps(x, 60.0)


def test_point_missing_in_more_than_half_the_frames_is_left_out_untouched() -> None:
    x = line_take(frames=20)
    x[0:11, 2] = np.nan  # 11 of 20 frames, one long gap: not an error, the point is left out
    x[5, 1] = np.nan
    result = fill_gaps(x, 60.0)
    assert result.analysed.tolist() == [True, True, False]
    assert np.array_equal(result.positions[:, 2], x[:, 2], equal_nan=True)
    assert np.isnan(result.positions[:11, 2]).all()
    assert result.filled == [(1, 5, 5)]


def test_point_missing_in_exactly_half_the_frames_is_analysed() -> None:
    x = line_take(frames=20)
    x[5:15, 0] = np.nan  # 10 of 20 frames: not more than half, 10 <= 15 frames so it is filled
    result = fill_gaps(x, 60.0)
    assert result.analysed.tolist() == [True, True, True]
    assert result.filled == [(0, 5, 14)]
    np.testing.assert_allclose(result.positions, line_take(frames=20), rtol=0, atol=1e-12)


def test_point_missing_everywhere_is_left_out() -> None:
    x = line_take(frames=5, points=2)
    x[:, 0] = np.nan
    result = fill_gaps(x, 60.0)
    assert result.analysed.tolist() == [False, True]
    assert np.isnan(result.positions[:, 0]).all()


@pytest.mark.parametrize(
    ("positions", "fps", "names", "problem"),
    [
        (np.zeros((4, 3)), 60.0, None, "shape (T, N, 3)"),
        (np.zeros((4, 2, 2)), 60.0, None, "shape (T, N, 3)"),
        (np.zeros((4, 2, 3)), 0.0, None, "fps must be a positive number"),
        (np.zeros((4, 2, 3)), float("nan"), None, "fps must be a positive number"),
        (np.zeros((4, 2, 3)), 60.0, ["a"], "1 point names for 2 points"),
    ],
)
def test_bad_arguments(positions: np.ndarray, fps: float, names: list[str] | None, problem: str) -> None:
    with pytest.raises(TakeError, match="x.npz: ") as err:
        fill_gaps(positions, fps, names, source="x.npz")
    assert problem in str(err.value)
