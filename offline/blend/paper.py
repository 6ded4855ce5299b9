"""The paper's blend of a window (paper 4.5, SPEC step 12): hold, anticipate, replay.

Over the window ``[s, e)``, ``e = s + I``, the face first holds the pose where the expression begins and
plays the anticipation on it, ``alpha sin^2(pi x) Delta`` over ``[s, a)``, ``a = s + rho I``; then the
window's original motion is replayed, faster, over ``[a, e)`` through the time warp ``phi``. Offline and the
stream blend every frame through ``blend_frame``; for a blendshape model it ends with B2 (``WeightBounds``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from offline.blend.sampling import Sampler, take_sampler

if TYPE_CHECKING:
    from offline.regions import WeightBounds


def _ease(y: float, q: float) -> float:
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


class WindowPlan(Protocol):
    """What the blend reads of a paper's plan (``offline.planning.Plan``)."""

    @property
    def window(self) -> Window: ...

    @property
    def displacement(self) -> np.ndarray: ...


def blend_window(
    x_f: np.ndarray, window: Window, delta: np.ndarray, bounds: WeightBounds | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The output frames of one window (SPEC 12).

    Parameters
    ----------
    x_f : (T, N, 3) float
        The filtered take (read only).
    window : Window
    delta : (N, 3) float
        ``Delta = P(t_a) - X0``.
    bounds : WeightBounds | None
        A blendshape model's B2 (see `blend_frame`).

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
    return frames, blend_frames(take_sampler(x_f), window, delta, frames, x_f, 0, bounds)


def blend_paper(
    x_f: np.ndarray, plans: Sequence[WindowPlan], y: np.ndarray, bounds: WeightBounds | None = None
) -> None:
    """Write every paper plan's window frames into ``y`` (T, N, 3), a copy of ``x_f`` (SPEC 12; with ``bounds``,
    a blendshape model's B2)."""
    for p in plans:
        # Windows are disjoint and read only x_f, so each is written as soon as it is blended.
        f, frames_y = blend_window(x_f, p.window, p.displacement, bounds)
        y[f] = frames_y
        del frames_y


def blend_frames(
    sample: Sampler,
    window: Window,
    delta: np.ndarray,
    frames: np.ndarray,
    x_f: np.ndarray,
    first: int = 0,
    bounds: WeightBounds | None = None,
) -> np.ndarray:
    """Output frames ``u`` (K,) of a window (K, N, 3), reading the filtered take through ``sample(t, out)`` (writes
    ``X_f~(t)``) and its frame ``u`` at ``x_f[u - first]`` (for B2)."""
    out = np.empty((len(frames),) + delta.shape)
    held = np.empty(delta.shape)
    sample(window.start, held)
    for row, u in zip(out, np.asarray(frames).tolist(), strict=True):
        blend_frame(sample, held, x_f[u - first], window, delta, u, row, bounds)
    return out


def blend_point(window: Window, u: float) -> tuple[float, float]:
    """``(phi(u), f)``: output frame ``u`` is ``X_f~(phi(u)) + f Delta``, with ``f = alpha sin^2(pi x)`` before
    ``a`` and 0 from it."""
    s, a, e = window.start, window.anticipation_end, window.end
    if u < a:
        return s, window.alpha * math.sin(math.pi * ((u - s) / (a - s))) ** 2
    return warp_at(u, s, a, e), 0.0


def blend_frame(
    sample: Sampler,
    held: np.ndarray,
    x_f_u: np.ndarray,
    window: Window,
    delta: np.ndarray,
    u: float,
    out: np.ndarray,
    bounds: WeightBounds | None = None,
) -> tuple[float, float]:
    """Output frame ``u`` of a window into ``out`` (N, 3); ``held`` is ``X_f~(s)``, ``x_f_u`` is ``X_f(u)``.
    With ``bounds`` (a blendshape model), B2: the channels of no component back to ``x_f_u``, the others
    clipped. Returns ``blend_point``.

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
    if bounds is not None:
        bounds.finish_whole(out, x_f_u)
    return phi, f
