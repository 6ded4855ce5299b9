"""Animation graphs, their segments and the expressions in them (paper 4.3, SPEC steps 6-7).

A component's animation graph ``G_c(t)`` is the mean projection of its points' displacements on their
axes. Its interpolant is the cubic Hermite spline through the samples with ``numpy.gradient`` tangents.
The graph is cut into signed segments where it leaves or re-enters the neutral band ``|G| <= delta_c``;
a signed segment that is large and long enough, and that starts at a crossing, is an expression.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.interpolate import CubicHermiteSpline

# Points per batch when projecting a take onto its axes.
_CHUNK_VALUES = 1 << 22
ROOT_TOL = 1e-9  # roots within this many frames are one root (SPEC 7)
TIE = 1e-9  # relative tolerance of ties (SPEC preamble)


def animation_graphs(x_f: np.ndarray, x0: np.ndarray, axis: np.ndarray, label: np.ndarray, count: int) -> np.ndarray:
    """``G_c(t) = mean_{n in c} u_n . D_n(t)`` for every component (SPEC step 6).

    Parameters
    ----------
    x_f : (T, N, 3) float
        The filtered (stabilised) take.
    x0 : (N, 3) float
        Neutral pose.
    axis : (N, 3) float
        Signed axes ``u_n``.
    label : (N,) int
        Component of each point, -1 for none.
    count : int
        Number of components ``C``.

    Returns
    -------
    (T, C) float64
    """
    project, offset = graph_projection(x0, axis, label, count)
    frames, points, _ = x_f.shape
    out = np.empty((frames, count))
    step = max(1, _CHUNK_VALUES // (3 * points))
    for lo in range(0, frames, step):
        chunk = x_f[lo : lo + step].reshape(-1, 3 * points)
        out[lo : lo + step] = (project @ chunk.T).T - offset
    return out


def graph_projection(x0: np.ndarray, axis: np.ndarray, label: np.ndarray, count: int):
    """``G = P x - b`` for a pose ``x`` flattened to (3N,): ``P`` (C, 3N) sparse holds each member's axis
    divided by its component's size, ``b = P x0``. Offline projects whole takes with it (``PoseProjection``
    one pose at a time).

    Returns
    -------
    (scipy.sparse.csr_matrix (C, 3N), (C,) float64)
    """
    points = axis.shape[0]
    members = np.flatnonzero(label >= 0)
    sizes = np.bincount(label[members], minlength=count).astype(np.float64)
    rows = np.repeat(label[members], 3)
    cols = (3 * members[:, None] + np.arange(3)).reshape(-1)
    vals = (axis[members] / sizes[label[members]][:, None]).reshape(-1)
    project = sparse.csr_matrix((vals, (rows, cols)), shape=(count, 3 * points))
    return project, project @ np.asarray(x0, dtype=np.float64).reshape(-1)


class PoseProjection:
    """``G = P x - b`` for one pose at a time (the stream's every frame, a face's graph values).

    scipy's sparse product costs fixed Python work per call and leaves a new method-name string in CPython's
    type cache each time (memory that grows over thousands of calls): a pose is projected here with numpy
    only, by one dense product for small models, else by each point's weighted axis summed per component.
    """

    DENSE_ENTRIES = 1 << 15  # a dense (C, 3N) product up to this many entries is the faster one

    def __init__(self, x0: np.ndarray, axis: np.ndarray, label: np.ndarray, count: int):
        project, self.offset = graph_projection(x0, axis, label, count)
        self.count = count
        self.dense = project.toarray() if project.shape[0] * project.shape[1] <= self.DENSE_ENTRIES else None
        # P's entries laid out per point: each member's axis over its component's size, 0 elsewhere.
        weights = np.zeros(project.shape[1])
        weights[project.indices] = project.data
        self.weights = weights.reshape(-1, 3)
        self.bins = np.where(label >= 0, label, count)  # points in no component go to an extra bin, dropped

    def __call__(self, x: np.ndarray, out: np.ndarray | None = None, offset: bool = True) -> np.ndarray:
        """``G`` (C,) of a pose ``x`` (N, 3); without ``offset``, ``P x`` (for a displacement from neutral)."""
        if self.dense is not None:
            out = np.dot(self.dense, x.reshape(-1), out=out)
        else:
            per_point = np.einsum("nk,nk->n", x, self.weights)
            sums = np.bincount(self.bins, weights=per_point, minlength=self.count + 1)[: self.count]
            if out is None:
                out = sums
            else:
                out[...] = sums
        if offset:
            out -= self.offset
        return out


def tangents(g: np.ndarray) -> np.ndarray:
    """``numpy.gradient`` along time with first-order edges (the interpolant's tangents)."""
    return np.gradient(g, axis=0, edge_order=1)


def hermite_coefficients(y0, y1, m0, m1) -> np.ndarray:
    """The local cubic ``c0 x^3 + c1 x^2 + c2 x + c3`` of one unit interval, as ``CubicHermiteSpline`` computes it.

    Returns (4, ...) for values and tangents at the interval's two ends (the stream's per-frame path).
    """
    slope = (y1 - y0) / 1.0
    t = (m0 + m1 - 2 * slope) / 1.0
    return np.stack([t / 1.0, (slope - m0) / 1.0 - t, m0, y0])


class Pieces:
    """A stretch of a graph's interpolant as its cubic pieces, laid out as ``CubicHermiteSpline``'s ``c`` and ``x``.

    ``c`` (4, n) holds the local cubics of the unit intervals starting at frames ``first .. first + n - 1``.
    The stream builds the few pieces a decision reads from its ring buffer; ``peak`` reads either.
    """

    def __init__(self, c: np.ndarray, first: int):
        self.c = c
        self.x = np.arange(first, first + c.shape[1] + 1, dtype=np.float64)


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


@dataclass(frozen=True)
class Segment:
    """A piece of a graph between two boundaries, wholly positive, negative or neutral.

    ``start_crossing`` / ``end_crossing`` tell whether a boundary is a band crossing (else frame 0 or the
    last known frame).
    """

    sign: int
    start: float
    end: float
    start_crossing: bool
    end_crossing: bool


@dataclass(frozen=True)
class Expression:
    """A signed segment of one component that counts as an expression (SPEC step 7).

    Attributes
    ----------
    component : int
    sign : int
        +1 or -1.
    start, end : float
        ``s_i`` and ``e_i`` (uncapped), in frames.
    peak : float
        ``t_i``, the extremum of ``|G|`` on the capped view ``[s_i, s_i + I~_i]``.
    value : float
        ``G(t_i)``, signed.
    duration : float
        ``I~_i = min(e_i - s_i, cap)``.
    complete : bool
        The capped view lies wholly in the known frames.
    """

    component: int
    sign: int
    start: float
    end: float
    peak: float
    value: float
    duration: float
    complete: bool

    def to_json(self) -> dict:
        return {
            "component": self.component,
            "sign": self.sign,
            "start": self.start,
            "end": self.end,
            "peak": self.peak,
            "value": self.value,
            "duration": self.duration,
            "complete": self.complete,
        }


def raw_classes(g: np.ndarray, delta) -> np.ndarray:
    """Per-sample class before the at-level rule: +1 above ``delta``, -1 below ``-delta``, 0 inside."""
    return np.where(g > delta, 1, np.where(g < -delta, -1, 0)).astype(np.int64)


def lifted_classes(prev: np.ndarray, cls: np.ndarray, nxt: np.ndarray, g: np.ndarray, delta) -> np.ndarray:
    """The at-level rule on samples with raw classes ``cls`` between neighbours ``prev`` and ``nxt``.

    A single sample exactly at the level between two samples of one signed class takes their class
    (``delta`` and the arrays broadcast: per sample offline, per component in the stream).
    """
    at_level = (cls == 0) & (np.abs(g) == delta)
    same = (prev == nxt) & (prev != 0)
    side = (np.sign(g) == prev) | (np.asarray(delta) == 0.0)
    return np.where(at_level & same & side, prev, cls)


def _classes(g: np.ndarray, delta: float) -> np.ndarray:
    """Per-sample class, the at-level rule applied (SPEC step 7)."""
    cls = raw_classes(g, delta)
    if g.size >= 3:
        cls[1:-1] = lifted_classes(cls[:-2], cls[1:-1], cls[2:], g[1:-1], delta)
    return cls


def _quadratic_roots(a: float, b: float, c: float) -> list[float]:
    """Real roots of ``a x^2 + b x + c`` (the numerically stable form; none for a zero polynomial)."""
    if a == 0.0:
        return [] if b == 0.0 else [-c / b]
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return []
    q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
    return [q / a] if q == 0.0 else [q / a, c / q]


def _first_root(coef: np.ndarray, level: float, lo: float) -> float | None:
    """Earliest root in ``[lo, 1]`` of the local cubic ``c0 x^3 + c1 x^2 + c2 x + c3`` minus ``level``.

    The cubic is monotone between its critical points: the first piece of ``[lo, 1]`` that reaches zero holds
    the root, found by Newton's method kept inside the piece (bisection when a step would leave it). A touch
    without a sign change counts when the cubic is exactly zero there. None when there is no root.
    """
    c0, c1, c2 = float(coef[0]), float(coef[1]), float(coef[2])
    c3 = float(coef[3]) - level
    if c3 == 0.0 and lo <= 0.0:
        return 0.0
    if c0 == 0.0 and c1 == 0.0 and c2 == 0.0:
        return lo if c3 == 0.0 else None
    cuts = sorted(x for x in _quadratic_roots(3.0 * c0, 2.0 * c1, c2) if lo < x < 1.0)
    a = lo
    fa = ((c0 * a + c1) * a + c2) * a + c3
    for b in [*cuts, 1.0]:
        if fa == 0.0:
            return a
        fb = ((c0 * b + c1) * b + c2) * b + c3
        if fb == 0.0:
            return b
        if (fa < 0.0) != (fb < 0.0):
            return _monotone_root(c0, c1, c2, c3, a, b, fa)
        a, fa = b, fb
    return None


def _monotone_root(c0: float, c1: float, c2: float, c3: float, a: float, b: float, fa: float) -> float:
    """The root of the cubic in ``(a, b)``, where it is monotone and changes sign (``fa`` is its value at ``a``)."""
    x = 0.5 * (a + b)
    for _ in range(200):
        f = ((c0 * x + c1) * x + c2) * x + c3
        if f == 0.0:
            return x
        if (f < 0.0) == (fa < 0.0):
            a, fa = x, f
        else:
            b = x
        d = (3.0 * c0 * x + 2.0 * c1) * x + c2
        step = x - f / d if d != 0.0 else a - 1.0
        nxt = step if a < step < b else 0.5 * (a + b)
        if nxt == x or not a < nxt < b:
            break
        x = nxt
    return x


def _bisect_root(coef: np.ndarray, level: float, lo: float) -> float:
    """Fallback: a root in ``[lo, 1]`` by bisection on a sign change (rounding cases only)."""

    def f(x: float) -> float:
        return float(((coef[0] * x + coef[1]) * x + coef[2]) * x + coef[3] - level)

    a, b = lo, 1.0
    fa = f(a)
    for _ in range(200):
        m = 0.5 * (a + b)
        fm = f(m)
        if (fm <= 0) == (fa <= 0):
            a, fa = m, fm
        else:
            b = m
    return 0.5 * (a + b)


def _crossing(coef: np.ndarray, level: float, lo: float) -> float:
    root = _first_root(coef, level, lo)
    return _bisect_root(coef, level, lo) if root is None else root


class SegmentTracker:
    """Cuts one graph into segments as its class changes arrive (SPEC step 7), in time order.

    Offline feeds it every class change of a whole graph; the stream feeds it each change as the interval
    becomes known. Both get the same boundaries from the same code.

    Attributes
    ----------
    closed : list of Segment
        Segments ended by a crossing, oldest first (the stream may drop old ones; keep the last).
    sign, start, crossing
        The open segment: its class, start, and whether it started at a crossing.
    """

    def __init__(self, delta: float, first_class: int):
        self.delta = delta
        self.closed: list[Segment] = []
        self.sign = int(first_class)
        self.start = 0.0
        self.crossing = False

    def _close(self, at: float, next_sign: int) -> None:
        if at - self.start <= ROOT_TOL and self.closed and self.closed[-1].sign == next_sign and self.crossing:
            # The segment in between vanished: the one before goes on.
            prev = self.closed.pop()
            self.sign, self.start, self.crossing = prev.sign, prev.start, prev.start_crossing
            return
        if at - self.start <= ROOT_TOL:
            self.sign = next_sign
            return
        self.closed.append(Segment(self.sign, self.start, at, self.crossing, True))
        self.sign, self.start, self.crossing = next_sign, at, True

    def change(self, i: int, a: int, b: int, coef: np.ndarray) -> None:
        """The class changes from ``a`` at sample ``i`` to ``b`` at ``i + 1``; ``coef`` is that piece's cubic."""
        delta = self.delta
        if a == 0 or b == 0:
            level = delta * (b if a == 0 else a)
            self._close(float(i + _crossing(coef, level, 0.0)), b)
        else:
            x1 = _crossing(coef, delta * a, 0.0)
            x2 = _crossing(coef, delta * b, x1)
            if x2 - x1 <= ROOT_TOL:
                self._close(float(i + x1), b)
            else:
                self._close(float(i + x1), 0)
                self._close(float(i + x2), b)

    def finish(self, last: float) -> list[Segment]:
        """All segments up to ``last`` (the last one open: its end is not a crossing)."""
        out = list(self.closed)
        if float(last) - self.start > ROOT_TOL or not out:
            out.append(Segment(self.sign, self.start, float(last), self.crossing, False))
        else:
            prev = out.pop()
            out.append(Segment(prev.sign, prev.start, float(last), prev.start_crossing, False))
        return out


def segments(g: np.ndarray, spline: CubicHermiteSpline, delta: float, last: int | None = None) -> list[Segment]:
    """Cut a graph into signed and neutral segments at the crossings of ``+-delta`` (SPEC step 7).

    Parameters
    ----------
    g : (T,) float
        Samples of one component's graph.
    spline : CubicHermiteSpline
        Its interpolant (1-D).
    delta : float
        Neutral band half-width ``delta_c``.
    last : int | None
        Last sample to segment (the horizon); default the last frame.

    Returns
    -------
    list of Segment, in time order, covering ``[0, last]``.
    """
    last = g.size - 1 if last is None else int(last)
    cls = _classes(g[: last + 1], delta)
    coefs = spline.c
    tracker = SegmentTracker(delta, int(cls[0]))
    for i in np.flatnonzero(cls[1:] != cls[:-1]):
        tracker.change(int(i), int(cls[i]), int(cls[i + 1]), coefs[:, i])
    return tracker.finish(float(last))


def _derivative_roots(coefs: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Times where the local cubics (4, K) on intervals starting at ``starts`` (K,) have a horizontal tangent.

    A flat piece gives its start (the earliest of its extrema). Roots outside the unit interval are dropped.
    """
    a, b, c = 3.0 * coefs[0], 2.0 * coefs[1], coefs[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        flat = (a == 0.0) & (b == 0.0) & (c == 0.0)
        linear = (a == 0.0) & (b != 0.0)
        disc = b * b - 4 * a * c
        quad = (a != 0.0) & (disc >= 0)
        r = np.sqrt(np.where(quad, disc, 0.0))
        q = -0.5 * (b + np.copysign(r, b))
        x1 = np.where(flat, 0.0, np.where(linear, -c / b, np.where(quad, q / a, np.nan)))
        x2 = np.where(quad & (q != 0), c / q, np.nan)
    xs = np.concatenate([x1, x2])
    ts = np.concatenate([starts, starts]) + xs
    keep = (xs >= 0.0) & (xs <= 1.0)
    return ts[keep]


def peak(spline: CubicHermiteSpline | Pieces, lo: float, hi: float) -> tuple[float, float]:
    """The extremum of ``|G|`` on ``[lo, hi]`` (derivative roots and the ends; ties: earliest).

    Returns
    -------
    (t, G(t)) with G signed.
    """
    coefs = spline.c
    n_int = coefs.shape[1]
    first = int(spline.x[0])  # a local interpolant (the stream's) starts at its first known frame
    i0, i1 = max(0, int(np.floor(lo)) - first), min(n_int, int(np.floor(hi)) - first + 1)
    roots = _derivative_roots(coefs[:, i0:i1], np.arange(first + i0, first + i1, dtype=np.float64))
    roots = roots[(roots >= lo) & (roots <= hi)]
    times_a = np.unique(np.concatenate([[lo, hi], roots]))
    values = evaluate(spline, times_a)
    mag = np.abs(values)
    best = mag.max()
    k = int(np.flatnonzero(mag >= best - TIE * best)[0])
    return float(times_a[k]), float(values[k])


@dataclass(frozen=True)
class Thresholds:
    """The thresholds of SPEC steps 7 and 9 (defaults as SPEC.md)."""

    neutral_band: float = 0.05
    max_expression_s: float = 2.0
    amp_ratio: float = 0.1
    min_frames: float = 3.0
    trigger_ratio: float = 0.3

    def to_json(self) -> dict:
        return dict(self.__dict__)


def expressions(
    component: int,
    g: np.ndarray,
    spline: CubicHermiteSpline,
    amplitude: float,
    fps: float,
    th: Thresholds,
    last: int | None = None,
) -> tuple[list[Segment], list[Expression]]:
    """Segments and expressions of one component's graph (SPEC step 7).

    Parameters
    ----------
    amplitude : float
        ``A_c = max |G_c|`` (from the model when streaming).
    last : int | None
        Last known sample (a horizon); default the last frame.
    """
    last = g.size - 1 if last is None else int(last)
    delta = th.neutral_band * amplitude
    segs = segments(g, spline, delta, last)
    out = [x for seg in segs if (x := expression_of(seg, component, spline, amplitude, fps, th, last)) is not None]
    return segs, out


def expression_of(
    seg: Segment,
    component: int,
    spline: CubicHermiteSpline | Pieces,
    amplitude: float,
    fps: float,
    th: Thresholds,
    last: float,
) -> Expression | None:
    """The expression a segment makes, or None (SPEC step 7), given the graph up to frame ``last``."""
    if seg.sign == 0 or not seg.start_crossing:
        return None
    cap = th.max_expression_s * fps
    length = seg.end - seg.start
    duration = min(length, cap)
    if duration < th.min_frames:
        return None
    t_i, value = peak(spline, seg.start, seg.start + duration)
    if abs(value) < th.amp_ratio * amplitude:
        return None
    complete = seg.end_crossing or (length >= cap and seg.start + cap <= last)
    return Expression(component, seg.sign, seg.start, seg.end, t_i, value, duration, complete)
