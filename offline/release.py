"""The refined method's blend: the wind-up and release over a rise, where the expression is (R5, R7, R10).

``Y = X_f + w (B - X_f)`` with ``B(u) = X_f~(phi(u)) + alpha e(u) Delta`` over ``[o, t_p]``; ``w`` is R5's falloff
around the participating components. Offline and the stream blend every frame through ``release_frame``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

if TYPE_CHECKING:
    from offline.regions import WeightBounds


@dataclass(frozen=True)
class Release:
    """A planned wind-up and release over the rise ``[o, t_p]``: ``a = o + min(rho (t_p - o), max_anticipation)``.

    ``phi`` holds ``o`` on ``[o, a]`` and is the cubic Hermite from ``(a, o)`` to ``(t_p, t_p)`` with slopes 0
    and 1; ``e = sin^2(pi x / 2)`` on ``[o, a]``, ``1 - (3p^2 - 2p^3)`` after it, ``p`` the warp's progress.
    """

    onset: float
    anticipation_end: float
    peak: float
    alpha: float

    @property
    def start(self) -> float:
        return self.onset

    @property
    def end(self) -> float:
        """One past the last frame the window writes (for code that treats windows as ``[start, end)``)."""
        return math.floor(self.peak) + 1.0

    def frames(self, total: int) -> np.ndarray:
        """The integer frames ``u`` in ``[o, t_p]`` of a take of ``total`` frames."""
        return np.arange(math.ceil(self.onset), min(total - 1, math.floor(self.peak)) + 1)

    def at(self, u: float) -> tuple[float, float]:
        """``(phi(u), e(u))``."""
        o, a, t_p = self.onset, self.anticipation_end, self.peak
        if u <= o or u >= t_p:
            return float(u), 0.0
        if u <= a:
            return o, math.sin(0.5 * math.pi * (u - o) / (a - o)) ** 2
        y = (u - a) / (t_p - a)
        phi = o + (t_p - o) * (3.0 - 2.0 * y) * y * y + (t_p - a) * (y - 1.0) * y * y
        p = (phi - o) / (t_p - o)
        return phi, 1.0 - (3.0 - 2.0 * p) * p * p


def release_frame(
    sample,
    x_f_u: np.ndarray,
    window: Release,
    delta: np.ndarray,
    support: np.ndarray,
    weight: np.ndarray,
    u: float,
    out: np.ndarray,
    scratch: np.ndarray,
    bounds: WeightBounds | None = None,
) -> tuple[float, float]:
    """Output frame ``u`` into ``out`` (N, 3): ``X_f(u) + w (B(u) - X_f(u))`` on the points ``support`` (with
    ``weight`` > 0), ``X_f(u)`` elsewhere; ``sample(t, out)`` writes ``X_f~(t)``. Offline and the stream both
    blend through this. With ``bounds`` (a blendshape model), the support's weights are clipped (B2).
    Returns ``(phi(u), e(u))``."""
    phi, e = window.at(u)
    np.copyto(out, x_f_u)
    if phi == u and e == 0.0:
        return phi, e
    sample(phi, scratch)
    if support.size == out.shape[0]:  # every point takes part: whole arrays, no gathering
        b = scratch
        if e:
            b += (window.alpha * e) * delta
        b -= x_f_u
    else:
        b = scratch[support]
        if e:
            b += (window.alpha * e) * delta[support]
        b -= x_f_u[support]
    b *= weight[:, None]
    if b is scratch:
        out += b
    else:
        out[support] += b
    if bounds is not None:
        bounds.clip(out, support)
    return phi, e


class Falloff:
    """R5's weights for any set of participating components, from each component's distance table.

    ``distance[c, n]`` is the distance in ``X0`` from point ``n`` to the nearest point of component ``c``
    (infinite beyond ``3 r``), computed once per model: a plan's weights are then a minimum over a few rows.
    """

    def __init__(
        self, x0: np.ndarray, analysed: np.ndarray, label: np.ndarray, count: int, spacing: float, falloff: float
    ):
        self.label = label
        self.analysed = analysed
        self.r = falloff * spacing
        self.distance = np.full((count, x0.shape[0]), np.inf)
        if self.r > 0:
            for c in range(count):
                members = np.flatnonzero(label == c)
                if members.size:
                    d, _ = cKDTree(x0[members]).query(x0, distance_upper_bound=3.0 * self.r)
                    self.distance[c] = d

    def weights(self, components: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """1 on the components' points, ``exp(-(d / r)^2)`` up to ``d = 3 r`` on other analysed points, ``d``
        the distance to the nearest participating point and ``r = falloff * spacing``; 0 elsewhere.

        Returns
        -------
        support : (K,) int64, the points with ``w > 0``, ascending; weight : (K,) float64.
        """
        w = np.zeros(self.label.shape[0])
        mine = np.isin(self.label, components)
        w[mine] = 1.0
        if self.r > 0 and components:
            d = self.distance[components].min(axis=0)
            near = self.analysed & ~mine & (d <= 3.0 * self.r)
            w[near] = np.exp(-((d[near] / self.r) ** 2))
        support = np.flatnonzero(w > 0.0)
        return support, w[support]


def point_spacing(x0: np.ndarray, analysed: np.ndarray) -> float:
    """The median distance in ``X0`` from an analysed point to its nearest other one (R5's unit)."""
    pts = x0[analysed]
    if pts.shape[0] < 2:
        return 0.0
    d, _ = cKDTree(pts).query(pts, k=2)
    return float(np.median(d[:, 1]))


def largest_acceleration(x_f: np.ndarray, analysed: np.ndarray) -> float:
    """``a_max``: the largest ``||X_f[t+1] - 2 X_f[t] + X_f[t-1]||`` over frames and analysed points (R11)."""
    if x_f.shape[0] < 3:
        return 0.0
    best = 0.0
    idx = np.flatnonzero(analysed)
    step = max(1, (1 << 22) // max(1, 3 * idx.size))
    for lo in range(1, x_f.shape[0] - 1, step):
        hi = min(lo + step, x_f.shape[0] - 1)
        acc = x_f[lo + 1 : hi + 1, idx] - 2.0 * x_f[lo:hi, idx] + x_f[lo - 1 : hi - 1, idx]
        best = max(best, float(np.sqrt(np.einsum("tnk,tnk->tn", acc, acc).max())))
    return best
