"""Missing samples (SPEC "Data"): fill short gaps, leave out points missing most of the time, refuse the rest.

A sample (frame t, point n) is missing when any of its three coordinates is non-finite. With
``max_gap = round(0.25 s * fps)`` (Python's ``round``, so 7.5 -> 8 and 2.5 -> 2):

- a point missing in more than half of the frames is left out of the analysis and passed through untouched;
- in every other point, a gap of at most ``max_gap`` frames is filled by linear interpolation in time between
  the valid samples on either side; a gap touching the first or last frame holds the nearest valid sample;
- any longer gap fails with a `TakeError` naming the point and the frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from offline.errors import TakeError

MAX_GAP_S = 0.25  # the longest gap filled, in seconds (SPEC "Data")


@dataclass
class GapResult:
    """What `fill_gaps` did.

    Attributes
    ----------
    positions : (T, N, 3) float64
        A filled copy of the input; points left out of the analysis are exactly as they came (NaNs included).
    analysed : (N,) bool
        False for points missing in more than half of the frames.
    filled : list[tuple[int, int, int]]
        One ``(point, first_frame, last_frame)`` per filled gap (frames inclusive), by point then frame.
    max_gap : int
        The longest gap that may be filled, in frames.
    """

    positions: np.ndarray
    analysed: np.ndarray
    filled: list[tuple[int, int, int]]
    max_gap: int


def max_gap_frames(fps: float, max_gap_s: float = MAX_GAP_S) -> int:
    """``round(0.25 s * fps)`` with Python's round-half-to-even (30 fps -> 8, 10 fps -> 2, 60 fps -> 15)."""
    return round(max_gap_s * fps)


def missing_samples(positions: np.ndarray) -> np.ndarray:
    """(T, N) bool: True where any coordinate of a sample is non-finite.

    Parameters
    ----------
    positions : (T, N, 3) float
    """
    return ~np.isfinite(positions).all(axis=2)


def gap_runs(missing: np.ndarray) -> np.ndarray:
    """The runs of True in a (T,) bool array, as (K, 2) int rows ``[first, last]`` (inclusive)."""
    edges = np.diff(np.concatenate(([0], missing.astype(np.int8), [0])))
    return np.stack((np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1), axis=1)


def fill_gaps(
    positions: np.ndarray,
    fps: float,
    names: list[str] | None = None,
    source: str | None = None,
    max_gap_s: float = MAX_GAP_S,
) -> GapResult:
    """Apply the missing-sample rule of SPEC "Data" to a take's positions.

    Parameters
    ----------
    positions : (T, N, 3) float
        Point positions; non-finite values are missing samples. Not modified.
    fps : float
        Frame rate, which sets ``max_gap = round(0.25 * fps)`` frames.
    names : list[str] | None
        Point names for the error message (points are ``#n`` without them).
    source : str | None
        The file the take came from, for the error message.

    Returns
    -------
    GapResult
        The filled copy, the analysed mask, the gaps filled and ``max_gap``.

    Raises
    ------
    TakeError
        On bad arguments, or when an analysed point has a gap longer than ``max_gap`` frames; the message
        names the point and the frames of its first such gap.
    """
    positions = np.asarray(positions)
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise TakeError(source, f"positions must have shape (T, N, 3), got {positions.shape}")
    frames, points = positions.shape[:2]
    if not (np.isfinite(fps) and fps > 0):
        raise TakeError(source, f"fps must be a positive number, got {fps!r}")
    if names is not None and len(names) != points:
        raise TakeError(source, f"{len(names)} point names for {points} points")

    out = np.array(positions, dtype=np.float64)  # always a copy
    max_gap = max_gap_frames(fps, max_gap_s)
    missing = missing_samples(out)
    count = missing.sum(axis=0)
    analysed = 2 * count <= frames  # "missing in more than half of the frames" is left out
    time = np.arange(frames, dtype=np.float64)

    filled: list[tuple[int, int, int]] = []
    too_long: list[tuple[int, int, int]] = []
    for n in np.flatnonzero(analysed & (count > 0)):  # only the points that have gaps
        runs = gap_runs(missing[:, n])
        long = runs[:, 1] - runs[:, 0] + 1 > max_gap
        if long.any():
            too_long.extend((int(n), int(a), int(b)) for a, b in runs[long])
            continue
        filled.extend((int(n), int(a), int(b)) for a, b in runs)
        gap, valid = missing[:, n], ~missing[:, n]
        # np.interp is linear between the valid neighbours and holds the end values past them (edge gaps)
        for c in range(3):
            out[gap, n, c] = np.interp(time[gap], time[valid], out[valid, n, c])

    if too_long:
        point, first, last = too_long[0]
        label = repr(names[point]) if names is not None else f"#{point}"
        where = f"frame {first}" if first == last else f"frames {first}-{last}"
        others = len(too_long) - 1
        more = f"; {others} more {'gap is' if others == 1 else 'gaps are'} too long" if others else ""
        size = f"{last - first + 1} frames; at most {max_gap} can be filled at {fps:g} fps"
        raise TakeError(source, f"point {label} is missing in {where} ({size}){more}")
    return GapResult(positions=out, analysed=analysed, filled=filled, max_gap=max_gap)


def neutral_where(model, x: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """The model's neutral pose where frame ``x`` (N, 3) has the head, for points not seen yet in a stream (rather
    than the origin): moved by the fit of the references present (``ok`` (N,) bool, at least 3 of them), else as
    it is. The stream's intake and `hold_missing` both use it."""
    from offline.stabilize import kabsch, unstabilise

    neutral = np.array(model.x0, dtype=np.float64)
    if model.reference is None:
        return neutral
    ref_index = model.reference_index
    neutral[ref_index] = model.reference
    good = ok[ref_index]
    if good.sum() < 3:
        return neutral
    motion = kabsch(x[None, ref_index[good]], model.reference[good])
    return unstabilise(neutral[None], motion)[0]


def hold_frame(x: np.ndarray, previous: np.ndarray, seen: np.ndarray, model) -> np.ndarray:
    """The live rule for one frame with a missing sample (SPEC 14): it holds the point's last valid sample
    (``previous`` (N, 3)); a point not seen yet is at `neutral_where`. ``seen`` (N,) bool is updated in place.
    The stream's intake and `hold_missing` both hold through this. Returns a new (N, 3) array."""
    ok = np.isfinite(x).all(axis=1)
    held = np.where(ok[:, None], x, previous)
    never = ~ok & ~seen
    if never.any():
        held[never] = neutral_where(model, held, ok)[never]
    seen |= ok
    return held


def hold_missing(positions: np.ndarray, model) -> np.ndarray:
    """The live rule for missing samples over a take (`hold_frame`, frame by frame as the stream's intake does,
    so that ``offline`` at a finite horizon emits the stream's frames). Returns a copy (T, N, 3)."""
    out = np.array(positions, dtype=np.float64)
    complete = np.asarray(np.isfinite(out).all(axis=(1, 2)))
    seen = np.zeros(out.shape[1], dtype=bool)
    previous = np.zeros(out.shape[1:])
    for j in range(out.shape[0]):
        if complete[j]:
            seen[:] = True
        else:
            out[j] = hold_frame(out[j], out[j - 1] if j else previous, seen, model)
    return out
