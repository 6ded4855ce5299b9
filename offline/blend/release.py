"""The refined method's blend: the wind-up and release over a rise, where the expression is (R5, R7, R10).

``Y = X_f + w (B - X_f)`` with ``B(u) = X_f~(phi(u)) + alpha e(u) Delta`` over ``[o, t_p]``; ``w`` is R5's falloff
around the participating components (``offline.falloff``). Offline and the stream blend every frame through
``release_frame``; ``blend_refined`` is offline's loop over a take's plans.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np

from offline.blend.sampling import Sampler, take_sampler

if TYPE_CHECKING:
    from offline.regions import WeightBounds


@dataclass(frozen=True)
class Release:
    """A planned wind-up and release over the rise ``[o, t_p]``: ``a = o + min(rho (t_p - o), max_anticipation)``.

    ``phi`` holds ``o`` on ``[o, a]`` and is the cubic Hermite from ``(a, o)`` to ``(t_p, t_p)`` with slopes 0
    and 1; ``e = sin^2(pi x / 2)`` on ``[o, a]``, ``1 - (3p^2 - 2p^3)`` after it, ``p`` the warp's progress.

    Not ``retimed`` (a fast rise's wind-up before its onset): ``[o, a]`` is the lead at rest before the action's
    onset ``a``, ``phi(u) = u`` everywhere (the action keeps its speed and key pose), and ``p = (u - a) / (t_p -
    a)``. Either way ``e`` and ``e'`` are 0 at ``o`` and ``t_p``, ``e(a) = 1`` and ``e'(a) = 0``.

    ``abort``: a wind-up whose prediction failed (S5) is released from that frame on over ``fade`` frames, from
    where it is, whatever the window would have done: its lag ``l = phi - u`` and its ``e`` go on at their speed
    there (``lag_slope``, ``e_slope``, held within what keeps ``l`` between 0 and twice its value and ``e`` in
    ``[0, 1]``) times ``1 - (3q^2 - 2q^3)``, ``q = (u - abort) / fade``: the output goes on continuously (and
    smoothly, but where a speed had to be held back) into the input, and the re-timing's catch-up on the input,
    ``1 + l'``, stays within ``1 +- 4 |l| / fade``.
    """

    onset: float
    anticipation_end: float
    peak: float
    alpha: float
    retimed: bool = True
    abort: float = math.inf
    fade: float = 0.0
    lag: float = 0.0
    lag_slope: float = 0.0
    level: float = 0.0
    e_slope: float = 0.0

    @property
    def start(self) -> float:
        return self.onset

    def curvature(self) -> float:
        """``max |e''|`` over the window (R6's ``accel``): ``pi^2 / (2 (a - o)^2)`` at ``o`` (the release part is
        smaller whenever ``a - o <= (t_p - o) / 3``); not re-timed, also ``6 / (t_p - a)^2`` at ``a``."""
        o, a, t_p = self.onset, self.anticipation_end, self.peak
        wind = math.pi**2 / (2.0 * (a - o) ** 2)
        return wind if self.retimed else max(wind, 6.0 / (t_p - a) ** 2)

    @property
    def last(self) -> float:
        """The window's last time: ``t_p``, or the end of an abort's fade (the input from there on)."""
        return self.abort + self.fade if math.isfinite(self.abort) else self.peak

    @property
    def end(self) -> float:
        """One past the last frame the window writes (for code that treats windows as ``[start, end)``)."""
        return math.floor(self.last) + 1.0

    def frames(self, total: int) -> np.ndarray:
        """The integer frames ``u`` in ``[o, last]`` of a take of ``total`` frames."""
        return np.arange(math.ceil(self.onset), min(total - 1, math.floor(self.last)) + 1)

    def aborted(self, at: float, fade: float, until: float = math.inf) -> Release:
        """This window released into the input from frame ``at`` on, over at least ``fade`` frames (and four
        times its lag there), ending by ``until`` (where the next window may begin)."""
        phi, e = self._at(at)
        h = 1e-6
        phi_h, e_h = self._at(at + h)
        lag = phi - at
        fade = max(min(max(fade, 4.0 * abs(lag)), until - at), 1.0)
        lag_slope = min(max((phi_h - phi) / h - 1.0, -abs(lag) / fade), abs(lag) / fade)
        e_slope = min(max((e_h - e) / h, -e / fade), (1.0 - e) / fade)
        return replace(self, abort=float(at), fade=float(fade), lag=lag, lag_slope=lag_slope, level=e, e_slope=e_slope)

    def at(self, u: float) -> tuple[float, float]:
        """``(phi(u), e(u))``."""
        if u > self.abort:
            t = u - self.abort
            q = t / self.fade
            if q >= 1.0:
                return float(u), 0.0
            keep = 1.0 - (3.0 - 2.0 * q) * q * q
            return u + (self.lag + self.lag_slope * t) * keep, (self.level + self.e_slope * t) * keep
        return self._at(u)

    def _at(self, u: float) -> tuple[float, float]:
        o, a, t_p = self.onset, self.anticipation_end, self.peak
        if u <= o or u >= t_p:
            return float(u), 0.0
        if u <= a:
            return (o if self.retimed else float(u)), math.sin(0.5 * math.pi * (u - o) / (a - o)) ** 2
        y = (u - a) / (t_p - a)
        if not self.retimed:
            return float(u), 1.0 - (3.0 - 2.0 * y) * y * y
        phi = o + (t_p - o) * (3.0 - 2.0 * y) * y * y + (t_p - a) * (y - 1.0) * y * y
        p = (phi - o) / (t_p - o)
        return phi, 1.0 - (3.0 - 2.0 * p) * p * p


@dataclass(frozen=True, eq=False)
class SupportRows:
    """A plan's support laid out once for every frame `release_frame` blends: its points' coordinates as flat
    indices into an (N, 3) frame and, per coordinate, the plan's weight and ``Delta``.

    Gathering a frame's coordinates by ``flat`` and multiplying by ``weight`` gives the numbers the (K, 3) rows
    and ``weight[:, None]`` give, element for element (the same operands of the same operations), at a fraction
    of the cost of gathering and writing rows by an array of points.

    Attributes
    ----------
    points : (K,) int
        The support (each point once).
    flat : (3K,) int64
        ``3 n + j`` for every point ``n`` of the support and coordinate ``j``, in the rows' order.
    weight : (3K,) float64
        ``w_n`` repeated for the three coordinates.
    delta : (3K,) float64
        ``Delta`` at ``flat``.
    """

    points: np.ndarray
    flat: np.ndarray
    weight: np.ndarray
    delta: np.ndarray


def support_rows(support: np.ndarray, weight: np.ndarray, delta: np.ndarray) -> SupportRows:
    """`SupportRows` of a plan: its ``support`` (K,), ``weight`` (K,) and ``Delta`` (N, 3)."""
    # Column by column (a broadcast over rows of three runs numpy's inner loop once per row: several times slower).
    rows = np.empty((np.size(support), 3), dtype=np.int64)
    np.multiply(support, 3, out=rows[:, 0])
    np.add(rows[:, 0], 1, out=rows[:, 1])
    np.add(rows[:, 0], 2, out=rows[:, 2])
    flat = rows.reshape(-1)
    weights = np.empty((np.size(weight), 3))
    weights[:, 0] = weights[:, 1] = weights[:, 2] = weight
    return SupportRows(support, flat, weights.reshape(-1), np.asarray(delta, dtype=np.float64).reshape(-1)[flat])


def release_frame(
    sample: Sampler,
    x_f_u: np.ndarray,
    window: Release,
    delta: np.ndarray,
    support: np.ndarray,
    weight: np.ndarray,
    u: float,
    out: np.ndarray,
    scratch: np.ndarray,
    bounds: WeightBounds | None = None,
    rows: SupportRows | None = None,
    frame: Callable[[int], np.ndarray] | None = None,
) -> tuple[float, float]:
    """Output frame ``u`` into ``out`` (N, 3) on the points ``support`` (with ``weight`` > 0):
    ``X_f(u) + w (B(u) - X_f(u))``; ``sample(t, out)`` writes ``X_f~(t)``. The other points of ``out`` are left as
    they are: the caller's ``X_f(u)``, or the output of another window at ``u`` whose points do not meet these (R3).
    Offline and the stream both blend through this. With ``bounds`` (a blendshape model), the support's weights are
    clipped (B2). ``rows``: the plan's `support_rows`, made once by a caller that blends many frames of a plan
    (made here when None). ``frame(t)``, if given, is ``X_f`` at an integer ``t`` (N, 3) as ``sample`` copies it
    (e.g. a view into a ring): a partial support then reads its coordinates there instead of sampling the whole
    frame (the same numbers). Returns ``(phi(u), e(u))``."""
    phi, e = window.at(u)
    whole = support.size == out.shape[0]
    if whole:
        np.copyto(out, x_f_u)
        if phi == u and e == 0.0:
            return phi, e
        sample(phi, scratch)
        b = scratch  # every point takes part: whole arrays, no gathering
        if e:
            b += (window.alpha * e) * delta
        b -= x_f_u
        b *= weight[:, None]
        out += b
    else:
        # The support's coordinates gathered by flat index and written back once (each much cheaper than indexing
        # rows by an array of points).
        if rows is None:
            rows = support_rows(support, weight, delta)
        x_s = x_f_u.reshape(-1)[rows.flat]
        if phi == u and e == 0.0:
            _put(out, rows, x_s)
            return phi, e
        if frame is not None and phi == math.floor(phi):  # X_f~ at a frame is that frame (`hermite_into`)
            b = frame(int(phi)).reshape(-1)[rows.flat]
        else:
            sample(phi, scratch)
            b = scratch.reshape(-1)[rows.flat]
        if e:
            b += (window.alpha * e) * rows.delta
        b -= x_s
        b *= rows.weight
        b += x_s
        _put(out, rows, b)
    if bounds is not None:
        bounds.clip(out, support)
    return phi, e


def _put(out: np.ndarray, rows: SupportRows, values: np.ndarray) -> None:
    """``values`` (3K,) into the support's coordinates of ``out`` (N, 3), in place."""
    if out.flags.c_contiguous:
        out.reshape(-1)[rows.flat] = values  # a view of out's own memory
    else:
        out[rows.points] = values.reshape(-1, 3)


class ReleasePlan(Protocol):
    """What the blend reads of a refined plan (``offline.refined.RefinedPlan``)."""

    @property
    def window(self) -> Release: ...

    @property
    def displacement(self) -> np.ndarray: ...

    @property
    def support(self) -> np.ndarray: ...

    @property
    def weight(self) -> np.ndarray: ...


def blend_refined(
    x_f: np.ndarray, plans: Sequence[ReleasePlan], y: np.ndarray, bounds: WeightBounds | None = None
) -> None:
    """Write every refined plan's frames into ``y`` (T, N, 3), a copy of ``x_f`` (R5, R7, R10; with ``bounds``, a
    blendshape model's B2): each plan writes its own points, so windows over other points at the same frames keep
    theirs."""
    if x_f.shape[0] < 2:
        return
    sample = take_sampler(x_f)
    scratch = np.empty(x_f.shape[1:])
    for p in plans:
        rows = support_rows(p.support, p.weight, p.displacement)
        for u in p.window.frames(x_f.shape[0]).tolist():
            release_frame(sample, x_f[u], p.window, p.displacement, p.support, p.weight, u, y[u], scratch, bounds, rows)
