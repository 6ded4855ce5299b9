"""What the live processor knows when it decides, and the same decisions offline (SPEC steps 16-17).

Frame ``k`` leaves when input ``k + L`` arrives. Its decisions then know the filtered take up to the horizon
``h = k + L - r_f`` and the graphs' interpolants up to ``h - 1`` (a tangent needs the next sample); once the
take has ended (the last ``L`` frames, flushed at close) they know everything. What lies past the horizon is
estimated, never peeked at: an expression whose end is unknown lasts the bank's median ``I~`` of its
component and sign (at least ``h - s``, capped as usual), and peaks at the largest ``|G|`` seen so far.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from offline.graph.pieces import Pieces, peak
from offline.graph.segments import Expression, Segment, Thresholds, expression_of


@dataclass(frozen=True)
class Knowledge:
    """What is known when frame ``k`` is about to leave.

    Attributes
    ----------
    horizon : int
        ``h``, the last frame of ``X_f`` known (the take's last frame once ended).
    known_end : float
        The graphs' interpolants are known on ``[0, known_end]``: ``h - 1``, or the last frame once ended.
    ended : bool
        The take is over (the frame is flushed at close): nothing is estimated.
    """

    horizon: int
    known_end: float
    ended: bool


def knowledge(k: int, lookahead: int | None, reach: int, frames: int) -> Knowledge:
    """What the decisions for frame ``k`` know, with lookahead ``L`` (None: infinite) and filter reach ``r_f``."""
    if lookahead is None or k + lookahead > frames - 1:
        return Knowledge(frames - 1, float(frames - 1), True)
    h = k + lookahead - reach
    return Knowledge(h, float(h - 1), False)


def trigger_frame(start: float) -> int:
    """The frame ``k`` whose decisions see a segment starting at ``s`` (``s`` in ``(k - 1, k]``)."""
    return int(math.ceil(start))


def known_by(x: Expression, fps: float, th: Thresholds) -> float:
    """The time from which an expression's capped view is wholly known (inf while incomplete)."""
    if not x.complete:
        return math.inf
    return min(x.end, x.start + th.max_expression_s * fps)


def typical_durations(component: np.ndarray, sign: np.ndarray, duration: np.ndarray) -> dict[tuple[int, int], float]:
    """The median ``I~`` of a bank's expressions per (component, sign)."""
    out: dict[tuple[int, int], float] = {}
    for key in set(zip(component.tolist(), sign.tolist(), strict=True)):
        sel = (component == key[0]) & (sign == key[1])
        out[key] = float(np.median(duration[sel]))
    return out


def expression_at(
    seg: Segment,
    component: int,
    spline: CubicHermiteSpline | Pieces,
    amplitude: float,
    fps: float,
    th: Thresholds,
    known: Knowledge,
    typical: dict[tuple[int, int], float],
) -> Expression | None:
    """The expression a segment makes as far as it is known (SPEC 16), or None.

    Parameters
    ----------
    seg : Segment
        The segment as the whole graph (or the stream so far) cuts it; only its start must be known.
    spline : CubicHermiteSpline or Pieces
        The graph's interpolant; it is read on ``[s, known_end]`` only.
    typical : dict
        Median ``I~`` per (component, sign) of the pool, for an unknown end.
    """
    if seg.sign == 0 or not seg.start_crossing or seg.start > known.known_end:
        return None
    cap = th.max_expression_s * fps
    if known.ended or seg.end <= known.known_end or seg.start + cap <= known.known_end:
        # Its capped view is known: as on the whole take.
        return expression_of(seg, component, spline, amplitude, fps, th, known.horizon)
    duration = min(cap, max(typical.get((component, seg.sign), cap), known.horizon - seg.start))
    if duration < th.min_frames:
        return None
    t_i, value = peak(spline, seg.start, min(seg.start + duration, known.known_end))
    if abs(value) < th.amp_ratio * amplitude:
        return None
    return Expression(component, seg.sign, seg.start, seg.start + duration, t_i, value, duration, False)
