"""What an output's fields carry (stream.limits): the rules, value by value, and that a frame's check is one NumPy
pass."""

from __future__ import annotations

import math
import timeit

import numpy as np

from stream import limits

F32 = float(np.finfo(np.float32).max)


def test_float32_values_are_clamped_or_made_missing_and_counted() -> None:
    x = np.array([0.5, 1e39, -np.inf, np.inf, np.nan, -1e300, F32, -F32, 3.4e38])
    assert limits.FLOAT32_MAX == F32
    assert limits.past_float32(x) == 4 and limits.past_float32(np.array([np.nan, 1.0])) == 0
    np.testing.assert_array_equal(limits.clamp_float32(x), [0.5, F32, -F32, F32, np.nan, -F32, F32, -F32, 3.4e38])
    np.testing.assert_array_equal(
        limits.missing_past_float32(x), [0.5, np.nan, np.nan, np.nan, np.nan, np.nan, F32, -F32, 3.4e38]
    )
    clean = np.array([0.25, np.nan])
    assert limits.missing_past_float32(clean) is clean  # nothing past: no copy
    assert (
        limits.clamp_float(-1e39) == -F32 and math.isnan(limits.clamp_float(math.nan)) and limits.clamp_float(2.0) == 2
    )
    # clamped values cast to float32 exactly, without an overflow warning
    np.testing.assert_array_equal(limits.clamp_float32(x).astype(np.float32)[:4], np.float32([0.5, F32, -F32, F32]))


def test_times_indices_counts_and_names() -> None:
    assert limits.float32_time(1.5) == 1.5 and limits.float32_time(3.4e38) == 3.4e38
    for t in (1e308, -np.inf, np.inf, 1e39, np.nan):
        assert math.isnan(limits.float32_time(t))
    assert [limits.is_bad_time(t) for t in (np.nan, 1e308, -np.inf, 3.4e38, 0.0)] == [False, True, True, False, False]
    assert [limits.wrap_int32(i) for i in (0, -5, 2**31 - 1, 2**31, 2**31 + 7, 2**40 + 3, -(2**31), -(2**31) - 1)] == [
        0,
        -5,
        2**31 - 1,
        0,
        7,
        3,
        -(2**31),
        2**31 - 1,
    ]
    assert [limits.wrap_uint32(i) for i in (0, 2**32 - 1, 2**32, 2**32 + 5, -1)] == [0, 2**32 - 1, 0, 5, 2**32 - 1]
    assert [limits.saturate_int32(n) for n in (5, 2**31, 2**40, -(2**40))] == [5, 2**31 - 1, 2**31 - 1, -(2**31)]
    assert limits.utf8_within("abc", 8) == b"abc"
    assert limits.utf8_within("\u00e9" * 3, 5) == "\u00e9\u00e9".encode()  # cut at a character, not inside one
    assert limits.utf8_within("a\ud800b", 8) == b"a?b"
    assert (
        limits.fits_utf8("\u00e9" * 2, 4)
        and not limits.fits_utf8("\u00e9" * 3, 5)
        and not limits.fits_utf8("\ud800", 9)
    )
    counts = {"clamped_value": 1}
    limits.add_counts(counts, {"clamped_value": 2, "bad_time": 1})
    assert counts == {"clamped_value": 3, "bad_time": 1}
    assert set(limits.REASONS) == {
        "clamped_value",
        "dropped_value",
        "wrapped_index",
        "bad_time",
        "truncated_name",
        "dropped_message",
    }


def test_a_clean_frame_costs_one_pass() -> None:
    """The check of a frame of 5023 points is a few NumPy passes, microseconds, not a loop over values."""
    x = np.random.default_rng(0).normal(size=(5023, 3))
    seconds = min(timeit.repeat(lambda: limits.past_float32(x), number=100, repeat=3)) / 100
    assert seconds < 1e-3, seconds
