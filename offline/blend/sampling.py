"""``X_f~``, the filtered take's interpolant at sub-frame times (SPEC steps 2 and 12), one kernel for both drivers.

``X_f~`` is the per-coordinate cubic Hermite curve through the frames with ``numpy.gradient`` tangents. Offline
reads a take (``take_sampler``, ``sample_take``), the stream its ring buffer, through the same ``hermite_into``:
this one arithmetic is why a blended frame of the stream equals offline's to the last bit. ``gradient_at`` is
``numpy.gradient`` at a few samples of a sequence read the same way (the stream's graph tangents and speeds).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

Sampler = Callable[[float, np.ndarray], None]
"""``sample(t, out)``: writes ``X_f~(t)`` (N, 3) into ``out``."""

FrameBlock = Callable[[int, int], np.ndarray]
"""``frames(lo, hi) -> (hi - lo, N, 3)``: frames ``lo .. hi - 1`` of a sequence (a take, a ring buffer)."""

FrameReader = Callable[[np.ndarray], np.ndarray]
"""``frame(indices) -> (K, ...)``: the samples at ``indices`` (K,) of a sequence."""


def sample_take(x_f: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``X_f~(t)``: the per-coordinate cubic Hermite interpolant of a take at sub-frame times.

    The tangents are those ``numpy.gradient`` gives over the whole take (central differences inside,
    first-order at frames 0 and T-1), and each time reads only the four frames around it, so a window of a
    5023-point take costs what its frames cost (the same values as ``scipy.interpolate.CubicHermiteSpline``
    over the whole take, to rounding). Integer times return the samples exactly.

    Parameters
    ----------
    x_f : (T, N, 3) float
    times : (K,) float, each in ``[0, T - 1]``

    Returns
    -------
    (K, N, 3) float64
    """
    times = np.atleast_1d(np.asarray(times, dtype=np.float64))
    frames = x_f.shape[0]
    if times.size == 0:
        return np.empty((0,) + x_f.shape[1:])
    if times.min() < 0 or times.max() > frames - 1:
        raise ValueError(f"times must lie in [0, {frames - 1}], got [{times.min()}, {times.max()}]")
    if frames == 1:
        return np.repeat(np.asarray(x_f[:1], dtype=np.float64), times.size, axis=0)
    out = np.empty((times.size,) + x_f.shape[1:])
    sample = take_sampler(x_f)
    for row, t in zip(out, times.tolist(), strict=True):
        sample(t, row)
    return out


def take_sampler(x_f: np.ndarray) -> Sampler:
    """``sample(t, out)``: writes ``X_f~(t)`` of a whole take (T, N, 3) into ``out`` (``hermite_into``); a take
    of one frame is that frame at every ``t``."""
    if x_f.shape[0] < 2:
        return lambda t, out: np.copyto(out, x_f[0])
    last = x_f.shape[0] - 1

    def frames(lo: int, hi: int) -> np.ndarray:
        return x_f[lo:hi]

    def sample(t: float, out: np.ndarray) -> None:
        hermite_into(frames, t, 0, last, out)

    return sample


def hermite_weights(t: float, first: int, last: int) -> tuple[int, list[float]]:
    """Frame ``i`` and the weights of frames ``i-1, i, i+1, i+2`` whose sum is the interpolant at ``t``.

    The cubic Hermite basis on ``[i, i + 1]`` with ``numpy.gradient`` tangents ``(X[i+1] - X[i-1]) / 2``
    (first-order at the sequence's ends ``first`` and ``last``), regrouped per frame. Frames outside
    ``[first, last]`` get weight 0.
    """
    i = min(int(math.floor(t)), last - 1)
    x = t - i
    h00 = (2 * x - 3) * x * x + 1
    h10 = ((x - 2) * x + 1) * x
    h01 = (3 - 2 * x) * x * x
    h11 = (x - 1) * x * x
    if first < i and i + 2 <= last:  # inside (the usual case): central tangents, each weight the one sum below
        p, q = h10 / 2, h11 / 2
        return i, [0.0 - p, h00 - q, h01 + p, 0.0 + q]
    after0, before0, after1 = min(i + 1, last), max(i - 1, first), min(i + 2, last)
    p, q = h10 / (after0 - before0), h11 / (after1 - i)
    w = [0.0, h00, h01, 0.0]
    w[after0 - i + 1] += p
    w[before0 - i + 1] -= p
    w[after1 - i + 1] += q
    w[1] -= q
    return i, w


def hermite_into(frames: FrameBlock, t: float, first: int, last: int, out: np.ndarray) -> None:
    """The interpolant at ``t`` into ``out`` (N, 3), reading frames through ``frames(lo, hi) -> (hi - lo, N, 3)``.

    ``first`` and ``last`` are the sequence's ends (tangents are first-order there). Offline reads the take,
    the stream its ring buffer, with this one arithmetic: an integer ``t`` copies its frame, any other is one
    weighted sum of (at most) four frames.
    """
    if t == math.floor(t):
        np.copyto(out, frames(int(t), int(t) + 1)[0])
        return
    i, w = hermite_weights(t, first, last)
    lo, hi = max(i - 1, first), min(i + 2, last) + 1
    block = frames(lo, hi)
    np.dot(np.array(w[lo - i + 1 : hi - i + 1]), block.reshape(hi - lo, -1), out=out.reshape(-1))


def gradient_at(frame: FrameReader, j: np.ndarray, first: int, last: int) -> np.ndarray:
    """``numpy.gradient`` at samples ``j`` (K,) of a sequence read through ``frame(indices) -> (K, ...)``:
    central inside, first-order at its ends ``first`` and ``last`` (the stream's graphs)."""
    after, before = np.minimum(j + 1, last), np.maximum(j - 1, first)
    diff = frame(after) - frame(before)
    return diff / (after - before).astype(np.float64).reshape((-1,) + (1,) * (diff.ndim - 1))
