"""Segments of a graph and the expressions in them (paper 4.3, SPEC step 7).

A graph is cut into signed segments where its interpolant leaves or re-enters the neutral band ``|G| <= delta_c``
(sub-frame roots of its cubic pieces); a signed segment that is large and long enough, and that starts at a
crossing, is an expression. Offline cuts a whole graph (``segments``, ``expressions``), the stream each class
change as it becomes known, through the same ``SegmentTracker`` and ``expression_of``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from offline.graph.pieces import Pieces, peak

ROOT_TOL = 1e-9  # roots within this many frames are one root (SPEC 7)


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
