"""Blending the anticipation into the take (paper 4.5, SPEC step 12).

Over the window ``[s, e)``, ``e = s + I``, the face first holds the pose where the expression begins and
plays the anticipation on it, ``alpha sin^2(pi x) Delta`` over ``[s, a)``, ``a = s + rho I``; then the
window's original motion is replayed, faster, over ``[a, e)`` through the time warp ``phi``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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


def take_sampler(x_f: np.ndarray):
    """``sample(t, out)``: writes ``X_f~(t)`` of a whole take (T >= 2 frames) into ``out`` (``hermite_into``)."""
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
    after0, before0, after1 = min(i + 1, last), max(i - 1, first), min(i + 2, last)
    p, q = h10 / (after0 - before0), h11 / (after1 - i)
    w = [0.0, h00, h01, 0.0]
    w[after0 - i + 1] += p
    w[before0 - i + 1] -= p
    w[after1 - i + 1] += q
    w[1] -= q
    return i, w


def hermite_into(frames, t: float, first: int, last: int, out: np.ndarray) -> None:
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


def gradient_at(frame, j: np.ndarray, first: int, last: int) -> np.ndarray:
    """``numpy.gradient`` at samples ``j`` (K,) of a sequence read through ``frame(indices) -> (K, ...)``:
    central inside, first-order at its ends ``first`` and ``last`` (the stream's graphs)."""
    after, before = np.minimum(j + 1, last), np.maximum(j - 1, first)
    diff = frame(after) - frame(before)
    return diff / (after - before).astype(np.float64).reshape((-1,) + (1,) * (diff.ndim - 1))


def _ease(y, q):
    """The warp's Hermite ease from 0 to 1 (start slope 1, end slope ``q``)."""
    y2 = y * y
    y3 = y2 * y
    return (y3 - 2 * y2 + y) + (-2 * y3 + 3 * y2) + q * (y3 - y2)


def warp_at(u: float, s: float, a: float, e: float) -> float:
    """The time warp ``phi(u)`` (SPEC 12): ``s`` on ``[s, a]``, then ``[s, e]`` replayed over ``[a, e]``.

    It starts at the compressed speed ``(e - s)/(e - a)`` and ends at slope 1, so it is C1 at ``e``.
    """
    if u <= a:
        return s
    y = min(max((u - a) / (e - a), 0.0), 1.0)
    return s + (e - s) * _ease(y, (e - a) / (e - s))


def gain(
    rho: float,
    g_winner_expr: float,
    g_winner_source: float,
    g_own: np.ndarray,
    g_source: np.ndarray,
    max_gain: float,
) -> float:
    """``alpha = min(max_gain, rho |G_l(t_{i,l})| / |G_l(t_a)|, min_q |G_q(t_{i,q})| / |G_q(t_a)|)``.

    Parameters
    ----------
    g_own : (Q,) float
        ``G_q(t_{i,q})`` of every component taking part.
    g_source : (Q,) float
        ``G_q(t_a)`` read from the source pose, same order; components where it is 0 do not bound.
    """
    bounds = [max_gain]
    if g_winner_source != 0:
        bounds.append(rho * abs(g_winner_expr) / abs(g_winner_source))
    nz = g_source != 0
    if nz.any():
        bounds.append(float(np.min(np.abs(g_own[nz]) / np.abs(g_source[nz]))))
    return float(min(bounds))


@dataclass(frozen=True)
class Window:
    """A planned blend: ``[s, e)`` with ``a = s + rho I``, gain ``alpha`` and displacement ``Delta``."""

    start: float
    duration: float
    rho: float
    alpha: float

    @property
    def anticipation_end(self) -> float:
        return self.start + self.rho * self.duration

    @property
    def end(self) -> float:
        return self.start + self.duration

    def frames(self, total: int) -> np.ndarray:
        """The integer frames ``u`` in ``[s, e)`` that exist in a take of ``total`` frames."""
        first = int(np.ceil(self.start))
        last = min(total - 1, int(np.ceil(self.end)) - 1)
        return np.arange(first, last + 1)


def blend_window(x_f: np.ndarray, window: Window, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The output frames of one window (SPEC 12).

    Parameters
    ----------
    x_f : (T, N, 3) float
        The filtered take (read only).
    window : Window
    delta : (N, 3) float
        ``Delta = P(t_a) - X0``.

    Returns
    -------
    frames : (K,) int
        The integer frames of the window.
    y : (K, N, 3) float64
        ``X_f~(s) + alpha sin^2(pi x) Delta`` on ``[s, a)``, ``X_f~(phi(u))`` on ``[a, e)``.
    """
    frames = window.frames(x_f.shape[0])
    if frames.size == 0:
        return frames, np.empty((0,) + x_f.shape[1:])
    return frames, blend_frames(take_sampler(x_f), window, delta, frames)


def blend_frames(sample, window: Window, delta: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Output frames ``u`` of a window, reading the filtered take through ``sample(t, out)`` (writes X_f~(t))."""
    out = np.empty((len(frames),) + delta.shape)
    held = np.empty(delta.shape)
    sample(window.start, held)
    for row, u in zip(out, np.asarray(frames).tolist(), strict=True):
        blend_frame(sample, held, window, delta, u, row)
    return out


def blend_point(window: Window, u: float) -> tuple[float, float]:
    """``(phi(u), f)``: output frame ``u`` is ``X_f~(phi(u)) + f Delta``, with ``f = alpha sin^2(pi x)`` before
    ``a`` and 0 from it."""
    s, a, e = window.start, window.anticipation_end, window.end
    if u < a:
        return s, window.alpha * math.sin(math.pi * ((u - s) / (a - s))) ** 2
    return warp_at(u, s, a, e), 0.0


def blend_frame(
    sample, held: np.ndarray, window: Window, delta: np.ndarray, u: float, out: np.ndarray
) -> tuple[float, float]:
    """Output frame ``u`` of a window into ``out`` (N, 3); ``held`` is ``X_f~(s)``. Returns ``blend_point``.

    Offline and the stream both blend through this, frame by frame.
    """
    phi, f = blend_point(window, u)
    if phi == window.start:  # the held pose, with the anticipation on it
        if f:
            np.multiply(delta, f, out=out)
            out += held
        else:
            np.copyto(out, held)
    else:
        sample(phi, out)
    return phi, f
