"""A graph's interpolant as cubic pieces (paper 4.3, SPEC steps 6-7): building, evaluating, its extremum.

The interpolant of a graph is the cubic Hermite spline through its samples with ``numpy.gradient`` tangents.
Offline builds it over the whole take (``interpolant``, a ``CubicHermiteSpline``), the stream a few local pieces
from its ring (``local_pieces``, ``Pieces``, laid out as the spline's ``c`` and ``x``); both are read by the same
``evaluate`` and ``peak``, so they agree to the last bit.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import CubicHermiteSpline

TIE = 1e-9  # relative tolerance of ties (SPEC preamble)


def tangents(g: np.ndarray) -> np.ndarray:
    """``numpy.gradient`` along time with first-order edges (the interpolant's tangents)."""
    return np.gradient(g, axis=0, edge_order=1)


def gradient(g: np.ndarray) -> np.ndarray:
    """``numpy.gradient(g)`` of samples ``g`` (K,), K >= 2, written out with its arithmetic (``(g[i + 1] -
    g[i - 1]) / 2`` inside, one-sided differences at both ends), for the short stretches the per-frame path
    reads, where numpy.gradient's general setup costs more than the differences."""
    out = np.empty(g.shape[0])
    np.subtract(g[2:], g[:-2], out=out[1:-1])
    out[1:-1] /= 2.0
    out[0] = g[1] - g[0]
    out[-1] = g[-1] - g[-2]
    return out


def hermite_coefficients(y0, y1, m0, m1) -> np.ndarray:
    """The local cubic ``c0 x^3 + c1 x^2 + c2 x + c3`` of one unit interval, as ``CubicHermiteSpline`` computes it.

    Returns (4, ...) for values and tangents of one shape at the interval's two ends (the stream's per-frame
    path). scipy divides by the interval's length, here 1, which changes no bit, so the divisions are left out.
    """
    slope = y1 - y0
    out = np.empty((4, *np.shape(slope)))
    # In place, to the same bits: out[0] = m0 + m1 - 2 slope, out[1] = (slope - m0) - out[0].
    np.add(m0, m1, out=out[0])
    out[0] -= 2 * slope
    np.subtract(slope, m0, out=out[1])
    out[1] -= out[0]
    out[2] = m0
    out[3] = y0
    return out


def hermite_cubic(y0: float, y1: float, m0: float, m1: float) -> tuple[float, float, float, float]:
    """`hermite_coefficients` of one interval of one graph, in Python floats, by the same operations on the same
    numbers (the stream's segmenter needs the cubic of one or two components at a class change, for which numpy's
    calls over arrays cost more than the arithmetic)."""
    slope = y1 - y0
    c0 = (m0 + m1) - 2 * slope
    return c0, (slope - m0) - c0, m0, y0


class Pieces:
    """A stretch of a graph's interpolant as its cubic pieces, laid out as ``CubicHermiteSpline``'s ``c`` and ``x``.

    ``c`` (4, n) holds the local cubics of the unit intervals starting at frames ``first .. first + n - 1``.
    The stream builds the few pieces a decision reads from its ring buffer; ``peak`` reads either. ``critical``
    (2, n), when given, holds each piece's horizontal-tangent times as `piece_roots` finds them (the stream keeps
    them with the pieces, which never change once their samples are known), so ``peak`` need not solve again.
    """

    def __init__(self, c: np.ndarray, first: int, critical: np.ndarray | None = None):
        self.c = c
        self.x = np.arange(first, first + c.shape[1] + 1, dtype=np.float64)
        self.critical = critical


def local_pieces(g: np.ndarray, m: np.ndarray, first: int) -> Pieces:
    """The pieces between samples ``g`` (K,) at frames ``first ..`` with tangents ``m`` (K,)."""
    return Pieces(hermite_coefficients(g[:-1], g[1:], m[:-1], m[1:]), first)


def evaluate(spline, times: np.ndarray) -> np.ndarray:
    """The interpolant (a ``CubicHermiteSpline`` or ``Pieces``, 1-D) at ``times`` inside its knots, by Horner.

    Offline and the stream both read values this way, so they agree to the last bit.
    """
    coefs = spline.c
    first = int(spline.x[0])
    i = np.clip(np.floor(times).astype(np.int64) - first, 0, coefs.shape[1] - 1)
    s = times - (first + i)
    c = coefs[:, i]
    return ((c[0] * s + c[1]) * s + c[2]) * s + c[3]


def interpolant(g: np.ndarray) -> CubicHermiteSpline:
    """The cubic Hermite interpolant of samples ``g`` (T, ...) at frames 0..T-1, never extrapolated."""
    return CubicHermiteSpline(np.arange(g.shape[0], dtype=np.float64), g, tangents(g), axis=0, extrapolate=False)


def _derivative_roots(coefs: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Times where the local cubics (4, K) on intervals starting at ``starts`` (K,) have a horizontal tangent.

    A flat piece gives its start (the earliest of its extrema). Roots outside the unit interval are dropped.
    """
    a, b, c = 3.0 * coefs[0], 2.0 * coefs[1], coefs[2]
    if not a.all():  # a piece of degree 2 or less: `piece_roots`' cases, its roots in its order
        ts = piece_roots(coefs, starts).reshape(-1)
        return ts[~np.isnan(ts)]
    # Every piece a true cubic (the usual case): only those with real roots are solved, by `piece_roots`'
    # arithmetic, and the roots come in its order (the first of each piece, then the second).
    disc = b * b - 4 * a * c
    j = (disc >= 0).nonzero()[0]
    a, b, c, s = a[j], b[j], c[j], starts[j]
    q = -0.5 * (b + np.copysign(np.sqrt(disc[j]), b))
    nz = q != 0
    xs = np.concatenate([q / a, c[nz] / q[nz]])
    ts = np.concatenate([s, s[nz]]) + xs
    return ts[(xs >= 0.0) & (xs <= 1.0)]


def piece_roots(coefs: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """The times where each local cubic (4, K, ...) on an interval starting at ``starts`` (K, ...) has a
    horizontal tangent, two per piece (2, K, ...), nan where it has none: the times `_derivative_roots` gives,
    by the same arithmetic, one array element for one piece's root."""
    a, b, c = 3.0 * coefs[0], 2.0 * coefs[1], coefs[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = b * b - 4 * a * c
        if np.count_nonzero(a) == a.size:  # a.all(), for less
            # Every piece a true cubic (the usual case): a negative discriminant gives nan through the square root,
            # and q = 0 a c / q outside [0, 1] (infinite, or nan), so neither needs a mask.
            # In place, to the same bits as ``q = -0.5 * (b + copysign(sqrt(disc), b))``; ``xs = [q / a, c / q]``.
            q = np.sqrt(disc)
            np.copysign(q, b, out=q)
            q += b
            q *= -0.5
            xs = np.empty((2, *q.shape))
            np.divide(q, a, out=xs[0])
            np.divide(c, q, out=xs[1])
        else:
            flat = (a == 0.0) & (b == 0.0) & (c == 0.0)
            linear = (a == 0.0) & (b != 0.0)
            quad = (a != 0.0) & (disc >= 0)
            r = np.sqrt(np.where(quad, disc, 0.0))
            q = -0.5 * (b + np.copysign(r, b))
            xs = np.stack(
                [
                    np.where(flat, 0.0, np.where(linear, -c / b, np.where(quad, q / a, np.nan))),
                    np.where(quad & (q != 0), c / q, np.nan),
                ]
            )
    ts = starts + xs
    ts[~((xs >= 0.0) & (xs <= 1.0))] = np.nan
    return ts


def peak(spline: CubicHermiteSpline | Pieces, lo: float, hi: float) -> tuple[float, float]:
    """The extremum of ``|G|`` on ``[lo, hi]`` (derivative roots and the ends; ties: earliest).

    Returns
    -------
    (t, G(t)) with G signed.
    """
    coefs = spline.c
    n_int = coefs.shape[1]
    first = int(spline.x[0])  # a local interpolant (the stream's) starts at its first known frame
    i0, i1 = max(0, math.floor(lo) - first), min(n_int, math.floor(hi) - first + 1)
    if isinstance(spline, Pieces) and spline.critical is not None:
        roots = spline.critical[:, i0:i1]
        roots = roots[(roots >= lo) & (roots <= hi)]  # nan (no root) is neither
    else:
        roots = _derivative_roots(coefs[:, i0:i1], np.arange(first + i0, first + i1, dtype=np.float64))
    # The candidates are few (the ends and the roots inside): each is evaluated as `evaluate` does, in Python
    # floats (the same arithmetic, without an array call per step), in time order.
    times = sorted({lo, hi, *(t for t in roots.tolist() if lo <= t <= hi)})
    last = n_int - 1
    index = []
    for t in times:  # min(max(floor(t) - first, 0), last), without the calls
        i = math.floor(t) - first
        i = 0 if i < 0 else i
        index.append(last if i > last else i)
    c0, c1, c2, c3 = coefs[:, index].tolist()
    offsets = [t - (first + i) for t, i in zip(times, index, strict=True)]
    values = [((a * s + b) * s + c) * s + d for a, b, c, d, s in zip(c0, c1, c2, c3, offsets, strict=True)]
    mag = [abs(v) for v in values]
    best = max(mag)
    k = next(j for j, m in enumerate(mag) if m >= best - TIE * best)
    return float(times[k]), float(values[k])
