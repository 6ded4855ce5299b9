"""Blending the anticipation into the take (paper 4.5, SPEC step 12).

Over the window ``[s, e)``, ``e = s + I``, the face first holds the pose where the expression begins and
plays the anticipation on it, ``alpha sin^2(pi x) Delta`` over ``[s, a)``, ``a = s + rho I``; then the
window's original motion is replayed, faster, over ``[a, e)`` through the time warp ``phi``.
"""

from __future__ import annotations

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
    return hermite_frames(lambda f: x_f[f], times, 0, frames - 1)


def hermite_frames(frame, times: np.ndarray, first: int, last: int) -> np.ndarray:
    """The cubic Hermite interpolant at ``times``, reading frames through ``frame(indices) -> (K, N, 3)``.

    ``first`` and ``last`` are the take's first and last frames (tangents are first-order there); offline
    reads the take, the stream its ring buffer, with the same arithmetic.
    """
    i = np.minimum(np.floor(times).astype(np.int64), last - 1)
    x = (times - i)[:, None, None]
    y0, y1 = frame(i), frame(i + 1)
    m0, m1 = gradient_at(frame, i, first, last), gradient_at(frame, i + 1, first, last)
    # Cubic Hermite basis on the unit interval.
    h00 = (2 * x - 3) * x * x + 1
    h10 = ((x - 2) * x + 1) * x
    h01 = (3 - 2 * x) * x * x
    h11 = (x - 1) * x * x
    out = h00 * y0 + h10 * m0 + h01 * y1 + h11 * m1
    exact = np.flatnonzero(times == np.round(times))
    if exact.size:
        out[exact] = frame(times[exact].astype(np.int64))
    return out


def gradient_at(frame, j: np.ndarray, first: int, last: int) -> np.ndarray:
    """``numpy.gradient`` at samples ``j`` (K,) of a sequence read through ``frame(indices) -> (K, ...)``:
    central inside, first-order at its ends ``first`` and ``last`` (takes, and the stream's graphs)."""
    after, before = np.minimum(j + 1, last), np.maximum(j - 1, first)
    diff = frame(after) - frame(before)
    return diff / (after - before).astype(np.float64).reshape((-1,) + (1,) * (diff.ndim - 1))


def warp(u: np.ndarray, s: float, a: float, e: float) -> np.ndarray:
    """The time warp ``phi`` (SPEC 12): ``s`` on ``[s, a]``, then ``[s, e]`` replayed over ``[a, e]``.

    It starts at the compressed speed ``(e - s)/(e - a)`` and ends at slope 1, so it is C1 at ``e``.
    """
    u = np.asarray(u, dtype=np.float64)
    y = np.clip((u - a) / (e - a), 0.0, 1.0)
    q = (e - a) / (e - s)
    h = (y**3 - 2 * y**2 + y) + (-2 * y**3 + 3 * y**2) + q * (y**3 - y**2)
    return np.where(u <= a, s, s + (e - s) * h)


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
    return frames, blend_frames(lambda t: sample_take(x_f, t), window, delta, frames)


def blend_frames(sample, window: Window, delta: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Output frames ``u`` of a window, reading the filtered take through ``sample(times) -> (K, N, 3)``.

    The offline blend reads the whole take; the stream reads its ring buffer. Same arithmetic.
    """
    s, a, e = window.start, window.anticipation_end, window.end
    phi = warp(frames, s, a, e)
    y = sample(phi)
    lead = frames < a
    if lead.any():
        x = (frames[lead] - s) / (a - s)
        y[lead] += (window.alpha * np.sin(np.pi * x) ** 2)[:, None, None] * delta
    return y
