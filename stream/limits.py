"""What an output's fields carry (float32, int32, uint32, strings of a bounded size) and the rules that fit a frame's
numbers and names to them, for the live outputs (``stream.osc``, ``stream.vmc``, ``stream.livelink``,
``stream.serial``).

An encoder applies its format's rule itself, so no value makes it raise; a sink also counts what the rule changed,
by reason (`REASONS`), in its ``out_of_range`` counts, which show where its send errors show (the status line, the
summary, the report). The checks are whole-array NumPy, one comparison over a frame's values; only a frame with
something out of range pays for more.

| reason | what was changed |
|---|---|
| ``clamped_value`` | a number past its field's range (a value past float32, infinities included; a count past int32) |
|  | sent as the field's largest of its sign |
| ``dropped_value`` | a value past float32 (infinities included) sent as a missing sample (NaN, or not sent) |
| ``wrapped_index`` | a frame number outside its field (int32, uint32) sent wrapped |
| ``bad_time`` | a time the field cannot carry as a finite number, sent as NaN or as none |
| ``truncated_name`` | a name longer than its field, cut at a character |
| ``dropped_message`` | a message the format cannot carry (a name it cannot send, larger than a datagram), not sent |
"""

from __future__ import annotations

import math

import numpy as np

FLOAT32_MAX = float(np.finfo(np.float32).max)
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
UINT32_MAX = 2**32 - 1
REASONS = ("clamped_value", "dropped_value", "wrapped_index", "bad_time", "truncated_name", "dropped_message")


def past_float32(values: np.ndarray) -> int:
    """How many of `values` have a magnitude past float32's largest (infinities included; NaN is not).

    Parameters
    ----------
    values : (...) float
    """
    past = np.abs(values) > FLOAT32_MAX
    return int(np.count_nonzero(past)) if past.any() else 0


def clamp_float32(values: np.ndarray) -> np.ndarray:
    """`values` (float64) clamped to ``±FLOAT32_MAX``, infinities included; NaN stays NaN. A new array."""
    return np.clip(np.asarray(values, dtype=np.float64), -FLOAT32_MAX, FLOAT32_MAX)


def missing_past_float32(values: np.ndarray) -> np.ndarray:
    """`values` (float64) with every value past float32's largest (infinities included) NaN, a missing sample;
    `values` itself when none is."""
    x = np.asarray(values, dtype=np.float64)
    past = np.abs(x) > FLOAT32_MAX
    return np.where(past, np.nan, x) if past.any() else x


def clamp_float(value: float) -> float:
    """One number clamped to ``±FLOAT32_MAX``, infinities included; NaN stays NaN."""
    value = float(value)
    return value if not abs(value) > FLOAT32_MAX else math.copysign(FLOAT32_MAX, value)


def float32_time(time_s: float) -> float:
    """A time for a float32 field: itself when float32 holds it as a finite number, else NaN (no time)."""
    time_s = float(time_s)
    return time_s if abs(time_s) <= FLOAT32_MAX else math.nan


def is_bad_time(time_s: float) -> bool:
    """Whether a time is infinite or past float32's largest in magnitude (NaN is no time, not a bad one)."""
    return abs(float(time_s)) > FLOAT32_MAX


def wrap_int32(index: int) -> int:
    """A frame number for an int32 field: itself when it fits, else wrapped modulo ``2**31`` into
    ``0 ... 2**31 - 1``, as a frame counter that runs long wraps."""
    index = int(index)
    return index if INT32_MIN <= index <= INT32_MAX else index % 2**31


def wrap_uint32(index: int) -> int:
    """A frame number for a uint32 field: modulo ``2**32``."""
    return int(index) % 2**32


def saturate_int32(count: int) -> int:
    """A count for an int32 field: at most ``2**31 - 1`` (and at least ``-2**31``)."""
    return min(max(int(count), INT32_MIN), INT32_MAX)


def utf8_within(text: str, size: int) -> bytes:
    """`text` as UTF-8 in at most `size` bytes: cut at a character, a character UTF-8 cannot write (a lone
    surrogate) as ``?``."""
    raw = text.encode("utf-8", "replace")
    if len(raw) <= size:
        return raw
    return raw[:size].decode("utf-8", "ignore").encode("utf-8")


def fits_utf8(text: str, size: int) -> bool:
    """Whether `text` is UTF-8 that takes at most `size` bytes as it is (what `utf8_within` leaves unchanged)."""
    try:
        return len(text.encode("utf-8")) <= size
    except UnicodeEncodeError:
        return False


def add_counts(counts: dict[str, int], more: dict[str, int]) -> None:
    """Add `more` into `counts` (a sink's ``out_of_range``)."""
    for reason, n in more.items():
        counts[reason] = counts.get(reason, 0) + n
