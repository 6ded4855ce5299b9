"""What every figure of a run shares: component colours, saving, and a report target's marks.

A target's times are read from its report entry (SPEC 13, R9), never from the plan, so that the figures
draw both methods alike: :func:`target_marks` gives the onset ``o``, the anticipation end ``a``, the key
pose ``t_i`` and the window, :func:`target_frames` the integer frames the blend wrote.

Figures are saved with matplotlib's object API (``Figure`` + ``FigureCanvasAgg``): no pyplot, no window, no
global backend switch. Used by :mod:`offline.figures.faces`, :mod:`offline.figures.graphs`,
:mod:`offline.figures.weights` and :mod:`offline.figures.run`.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from offline.pipeline import Result

DPI = 100
MARGIN_S = 0.5  # a target figure shows its window and this much on each side
STATIC = "0.65"
# Saturated, distinct colours; no greys (grey is for static points).
_PALETTE = (
    [colormaps["tab10"](i) for i in (0, 1, 2, 3, 4, 5, 6, 8, 9)]
    + [colormaps["Dark2"](i) for i in (0, 1, 2, 3, 4, 5, 6)]
    + [colormaps["Set1"](i) for i in (0, 1, 2, 3, 4, 6, 7)]
)


def colour(c: int) -> str | tuple[float, float, float, float]:
    """The colour of component ``c`` (-1, static or left out, is grey)."""
    return STATIC if c < 0 else _PALETTE[c % len(_PALETTE)]


def save_figure(fig: Figure, path: Path) -> Path:
    """Render ``fig`` with Agg into the PNG ``path``; returns ``path``."""
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)
    # An object-API figure belongs to no pyplot registry: dropping the last reference closes it.
    return path


def points_text(n: int, model=None) -> str:
    """A component's size in a label: ``"1 pt"`` or ``"n pts"``; for a blendshape model (``model.upper`` set), its
    channels, ``"1 ch"`` or ``"n ch"``."""
    if model is not None and getattr(model, "upper", None) is not None:
        return f"{n} ch"
    return f"{n} pt" if n == 1 else f"{n} pts"


class Marks(NamedTuple):
    """A target's times in frames (floats), as the report gives them (SPEC 13, R9).

    ``onset`` is ``o`` (the paper's ``s``), ``anticipation_end`` is ``a``, ``peak`` is the key pose ``t_i``
    (the refined method's ``t_p``). The blend wrote the window ``[start, end)`` (paper: ``[s, e)``) or
    ``[start, end]`` (refined: ``[o, t_p]``): see :func:`closed_window`.
    """

    onset: float
    anticipation_end: float
    peak: float
    start: float
    end: float


def target_method(t: dict) -> str:
    """``"paper"`` or ``"refined"``: a report target without a ``method`` key is the paper's."""
    method = t.get("method", "paper")
    if method not in ("paper", "refined"):
        raise ValueError(f"a report target's method must be 'paper' or 'refined', got {method!r}")
    return method


def target_marks(t: dict) -> Marks:
    """``(onset, a, t_i, window start, window end)`` of a report target ``t``.

    Refined (R9): ``onset``, ``anticipation_end``, ``peak`` and ``window = [onset, peak]`` (closed).
    Paper (SPEC 13): ``o = s = window[0]``, ``anticipation_end``, ``t_i = trigger.peak`` and the half-open
    ``window = [s, e)``.
    """
    start, end = (float(v) for v in t["window"])
    if target_method(t) == "refined":
        return Marks(float(t["onset"]), float(t["anticipation_end"]), float(t["peak"]), start, end)
    return Marks(start, float(t["anticipation_end"]), float(t["trigger"]["peak"]), start, end)


def closed_window(t: dict) -> bool:
    """Whether a report target's window includes its end: ``[o, t_p]`` (refined), not ``[s, e)`` (paper)."""
    return target_method(t) == "refined"


def target_frames(t: dict, total: int) -> np.ndarray:
    """The integer frames a target's blend wrote, in a take of ``total`` frames.

    ``ceil(start) .. floor(end)`` for a closed window, ``ceil(start) .. ceil(end) - 1`` for a half-open one.
    """
    m = target_marks(t)
    last = math.floor(m.end) if closed_window(t) else math.ceil(m.end) - 1
    return np.arange(max(0, math.ceil(m.start)), min(total - 1, last) + 1)


def report_targets(result: Result) -> list[dict]:
    """The report's targets (none when it has no ``targets``)."""
    return list(result.report.get("targets", []))


def report_fps(result: Result) -> float:
    """The report's frame rate, else the model's."""
    return float(result.report.get("fps", result.model.fps))


def report_method(result: Result) -> str:
    """The run's method: its first target's, else the report's (``"paper"`` when it says none)."""
    targets = report_targets(result)
    if targets:
        return target_method(targets[0])
    return str(result.report.get("method", result.report.get("settings", {}).get("method", "paper")))


def skipped_note(report: dict) -> str:
    """``"n skipped (k reason, ...)"``, the most frequent reason first, or ``"none skipped"``."""
    reasons = Counter(str(k.get("reason")) for k in report.get("skipped", []))
    total = sum(reasons.values())
    detail = ", ".join(f"{n} {r}" for r, n in sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0])))
    return f"{total} skipped ({detail})" if total else "none skipped"
