"""Figures of one run as PNG files: the paper's Figures 1, 3, 5c and 9-10, and a whole-take overview.

>>> paths = write_plots(result, take, "out/plots")     # components, graphs, overview, targets, filmstrips

A target's times are read from its report entry (SPEC 13, R9), never from the plan, so that the figures
draw both methods alike: :func:`target_marks` gives the onset ``o``, the anticipation end ``a``, the key
pose ``t_i`` and the window, :func:`target_frames` the integer frames the blend wrote.

Everything is drawn with matplotlib's object API (``Figure`` + ``FigureCanvasAgg``): no pyplot, no window,
no global backend switch, and every figure is released after it is saved. Faces are drawn in a front view
(x across, y up; y down for ``px`` takes, as image trackers give it), with z dropped.
"""

from __future__ import annotations

import math
import os
from collections import Counter
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from offline.graph import animation_graphs
from offline.model import Model
from offline.pipeline import Result
from offline.stabilize import RigidMotion, stabilise, unstabilise
from offline.take import Take
from offline.weight_plots import plot_channels, plot_regions

DPI = 100
MAX_FILMSTRIPS = 12  # filmstrips written per run (the largest targets): each is a costly grid of faces
MAX_GRAPHS = 12  # rows of graphs.png
MAX_OVERVIEW = 6  # rows of overview.png (trigger components, the most used first)
MAX_PARTICIPANTS = 6  # other components drawn in a target figure's lower panel
FILM_FRAMES = 6  # panels per filmstrip row
MARGIN_S = 0.5  # a target figure shows its window and this much on each side
# Vertical lines of a target's times: (symbol, line style, width), all in black, which no component's colour is.
_MARK_STYLE = {
    "onset": ("o", "--", 1.3),
    "a": ("a", "-.", 1.3),
    "peak": ("t_i", "-", 1.6),
    "end": ("e", ":", 1.3),
    "start": ("s", (0, (1, 3)), 1.0),
}
_SHADE = ("0.78", "0.92")  # the anticipation [o, a], the rest of the window
STATIC = "0.65"
# Saturated, distinct colours; no greys (grey is for static points).
_PALETTE = (
    [colormaps["tab10"](i) for i in (0, 1, 2, 3, 4, 5, 6, 8, 9)]
    + [colormaps["Dark2"](i) for i in (0, 1, 2, 3, 4, 5, 6)]
    + [colormaps["Set1"](i) for i in (0, 1, 2, 3, 4, 6, 7)]
)


def colour(c: int) -> tuple:
    """The colour of component ``c`` (-1, static or left out, is grey)."""
    return STATIC if c < 0 else _PALETTE[c % len(_PALETTE)]


def _ink(c: int) -> str:
    """Black or white, whichever reads better on component ``c``'s colour."""
    r, g, b = colour(c)[:3]
    return "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.55 else "white"


def output_graphs(result: Result) -> np.ndarray:
    """``G_c`` of the output take, measured as SPEC 6 measures the input.

    The output is mapped back to the head motion, so it is stabilised again with the analysis' motion
    before it is projected on the model's axes.

    Returns
    -------
    (T, C) float64
    """
    y = result.positions
    if result.analysis.motion is not None:
        y = stabilise(y, result.analysis.motion)
    m = result.model
    return animation_graphs(y, m.x0, m.axis, m.label, m.components)


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)
    # An object-API figure belongs to no pyplot registry: dropping the last reference closes it.
    return path


def image_units(units: str) -> bool:
    """Image coordinates (``px``, or an unnormalised "pixels ..."), whose y points down."""
    return units == "px" or units.lower().startswith("pixel")


def _face_axes(ax: Axes, units: str) -> None:
    ax.set_aspect("equal", adjustable="datalim")
    if image_units(units):
        ax.invert_yaxis()


def _points(n: int) -> str:
    return f"{n} pt" if n == 1 else f"{n} pts"


def _marker_size(points: int) -> float:
    return float(np.clip(1500.0 / points, 3.0, 22.0))


def _point_colours(label: np.ndarray) -> list:
    return [colour(int(c)) for c in label]


def plot_components(model: Model, path: Path) -> Path:
    """Figure 1: components on the neutral face, an arrow ``u_n m_n`` per moving point, ids at the seeds."""
    x, y = model.x0[:, 0], model.x0[:, 1]
    moving = model.label >= 0
    fig = Figure(figsize=(9, 7.5), layout="constrained")
    ax = fig.add_subplot()
    size = _marker_size(model.points)
    static = ~moving & model.analysed
    ax.scatter(x[static], y[static], s=size, c=STATIC, zorder=1)
    out = ~model.analysed
    ax.scatter(x[out], y[out], s=size, c=STATIC, marker="x", zorder=1)
    ax.scatter(x[moving], y[moving], s=size, c=_point_colours(model.label[moving]), zorder=2)
    span = max(float(np.ptp(x)), float(np.ptp(y)), 1e-12)
    m_max = float(model.magnitude[moving].max()) if moving.any() else 0.0
    scale = 0.08 * span / m_max if m_max > 0 else 1.0  # the longest arrow is 8% of the face
    u = model.axis[moving, :2] * (model.magnitude[moving] * scale)[:, None]
    ax.quiver(x[moving], y[moving], u[:, 0], u[:, 1], color=_point_colours(model.label[moving]),
              angles="xy", scale_units="xy", scale=1.0, width=0.003, headwidth=4, zorder=3)
    flat = np.linalg.norm(model.axis[moving, :2], axis=1) < 0.5  # moves mostly in depth: the arrow hides
    ax.scatter(x[moving][flat], y[moving][flat], s=4 * size, facecolors="none", lw=0.8,
               edgecolors=[colour(int(c)) for c in model.label[moving][flat]], zorder=2)
    # quiver does not autoscale to its arrow tips
    ax.update_datalim(np.column_stack([x[moving] + u[:, 0], y[moving] + u[:, 1]]))
    ax.autoscale_view()
    for c in range(model.components):
        n = int(model.seeds[c])
        ax.annotate(str(c), (x[n], y[n]), xytext=(4, 4), textcoords="offset points", fontsize=9,
                    fontweight="bold", color=_ink(c), zorder=4,
                    bbox={"boxstyle": "round,pad=0.15", "fc": colour(c), "ec": "none"})
    handles: list = [
        Patch(color=colour(c), label=f"{c}: {_points(model.members(c).size)}")
        for c in range(model.components)
    ]
    handles.append(Line2D([], [], ls="", marker="o", color=STATIC, label=f"static ({int(static.sum())})"))
    if flat.any():
        ring = Line2D([], [], ls="", marker="o", ms=8, mfc="none", mec="k", label="moves mostly in z")
        handles.append(ring)
    if out.any():
        handles.append(Line2D([], [], ls="", marker="x", color=STATIC, label=f"left out ({int(out.sum())})"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8, title="component")
    _face_axes(ax, model.units)
    unit = f" ({model.units})" if model.units else ""
    ax.set_xlabel(f"x{unit}")
    ax.set_ylabel(f"y{unit}")
    ax.set_title(
        f"{model.components} components on the neutral face (front view, z dropped)\n"
        f"arrow: m_n along the axis u_n, drawn x{scale:.3g}; each id sits at its seed point",
        fontsize=10,
    )
    return _save(fig, path)


def plot_graphs(result: Result, path: Path) -> Path:
    """Figure 3: each component's graph with its neutral band, segment boundaries and expression peaks."""
    m, an = result.model, result.analysis
    shown = np.sort(np.argsort(-m.strength, kind="stable")[:MAX_GRAPHS])
    t = np.arange(an.graphs.shape[0])
    band = m.settings.thresholds.neutral_band
    fig = Figure(figsize=(11, 1.0 + 1.25 * max(1, shown.size)), layout="constrained")
    axes = fig.subplots(max(1, shown.size), 1, sharex=True, squeeze=False)[:, 0]
    for ax, c in zip(axes, shown, strict=True):
        c = int(c)
        delta = band * float(m.amplitude[c])
        ax.axhspan(-delta, delta, color="0.88", lw=0)
        for seg in an.segments[c][1:]:
            ax.axvline(seg.start, color="0.55", lw=0.5)
        ax.plot(t, an.graphs[:, c], color=colour(c), lw=1.0)
        for x in an.expressions[c]:
            ax.plot(x.peak, x.value, "o", ms=5, mec="k", mew=0.8, mfc=colour(c) if x.complete else "white")
        ax.set_ylabel(f"G_{c}\n{_points(m.members(c).size)}\nA={m.amplitude[c]:.3g}", rotation=0, ha="right",
                      va="center", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.margins(x=0)
    axes[-1].set_xlabel("frame")
    handles = [
        Patch(color="0.88", label=f"neutral band ±{band:g} A_c"),
        Line2D([], [], color="0.55", lw=0.5, label="segment boundary"),
        Line2D([], [], ls="", marker="o", mec="k", mfc="0.5", label="peak, complete expression"),
        Line2D([], [], ls="", marker="o", mec="k", mfc="white", label="peak, incomplete"),
    ]
    axes[0].legend(handles=handles, loc="lower right", bbox_to_anchor=(1.0, 1.0), ncols=4, fontsize=8,
                   frameon=False, borderaxespad=0.2)
    note = "" if shown.size == m.components else f" (the {shown.size} strongest of {m.components} components)"
    fig.suptitle(f"Animation graphs G_c{note}", fontsize=10, x=0.02, ha="left")
    return _save(fig, path)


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


def _targets(result: Result) -> list[dict]:
    return list(result.report.get("targets", []))


def _fps(result: Result) -> float:
    return float(result.report.get("fps", result.model.fps))


def _method(result: Result) -> str:
    targets = _targets(result)
    if targets:
        return target_method(targets[0])
    return str(result.report.get("method", result.report.get("settings", {}).get("method", "paper")))


def _take_name(result: Result, take: Take) -> str:
    source = take.source or result.report.get("source")
    return Path(str(source)).name if source else "a take"


def _seconds_axis(ax: Axes, fps: float) -> None:
    """Seconds on the top of ``ax``, frames below."""
    sec = ax.secondary_xaxis("top", functions=(lambda f: f / fps, lambda s: s * fps))
    sec.set_xlabel("time (s)", fontsize=8)
    sec.tick_params(labelsize=7)


def _mark_lines(ax: Axes, m: Marks, t: dict, fps: float, span: float, legend: bool) -> list:
    """The vertical lines of a target's times; their legend handles and symbols when ``legend``.

    Symbols closer than 4% of the ``span`` shown (frames) are stacked, so that ``a`` and ``t_i`` stay apart
    when the key pose falls at the anticipation's end.
    """
    marks = [("onset", m.onset, "onset o"), ("a", m.anticipation_end, "anticipation end a"),
             ("peak", m.peak, "key pose t_i")]
    if not closed_window(t):
        marks.append(("end", m.end, "window end e"))
    s = float(t["trigger"]["start"])
    if abs(s - m.onset) > 1e-9:  # refined: the onset lies before the segment leaves the neutral band
        marks.append(("start", s, "s (leaves the neutral band)"))
    level, previous = 0, -math.inf
    for key, when, _ in sorted(marks, key=lambda mark: mark[1]):
        symbol, ls, lw = _MARK_STYLE[key]
        ax.axvline(when, color="k", ls=ls, lw=lw)
        level = level + 1 if when - previous < 0.04 * span else 0
        previous = when
        if legend:  # the symbol on top of the line, so that it reads without the legend
            ax.annotate(symbol, (when, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -2 - 12 * level),
                        textcoords="offset points", ha="left", va="top", fontsize=9, fontweight="bold",
                        bbox={"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.7})
    handles = [
        Line2D([], [], color="k", ls=_MARK_STYLE[key][1], lw=_MARK_STYLE[key][2],
               label=f"{name} = {when:.1f} ({when / fps:.2f} s)")
        for key, when, name in marks
    ]
    return handles if legend else []


def _other_windows(ax: Axes, targets: list[dict], i: int, lo: float, hi: float) -> list:
    handles = []
    for j, other in enumerate(targets):
        if j == i:
            continue
        m = target_marks(other)
        if m.start < hi and m.end > lo:  # the output differs there too, for another target's sake
            ax.axvspan(max(m.start, lo), min(m.end, hi), facecolor="none", edgecolor="0.75", hatch="//", lw=0)
            if not handles:
                handles.append(Patch(facecolor="none", edgecolor="0.75", hatch="//", label="another target's window"))
    return handles


def _participants(t: dict) -> list[int]:
    """Component ids of a target's participants (ids, or dicts with a ``component``)."""
    out = []
    for p in t.get("participants", []):
        out.append(int(p["component"]) if isinstance(p, dict) else int(p))
    return out


def plot_target(result: Result, i: int, after: np.ndarray, path: Path, t: dict | None = None) -> Path:
    """Figure 5c: target ``i``'s trigger graph before and after the blend, with ``o``, ``a`` and ``t_i``.

    The upper panel is the trigger component's ``G`` (``X_f`` dashed, the output solid) over the window and
    :data:`MARGIN_S` each side, the anticipation ``[o, a]`` shaded darker than the rest of the window; the
    lower panel, when other components take part, their graphs relative to their ``A_c``.

    Parameters
    ----------
    after : (T, C) float
        :func:`output_graphs` of the result.
    t : dict | None
        The report target to draw (default ``result.report["targets"][i]``).
    """
    targets = _targets(result)
    skip = i if t is None else -1  # a target given by hand is none of the report's
    t = targets[i] if t is None else t
    m = target_marks(t)
    fps, frames = _fps(result), after.shape[0]
    margin = max(10.0, MARGIN_S * fps)
    lo, hi = max(0, math.floor(m.start - margin)), min(frames - 1, math.ceil(m.end + margin))
    x = np.arange(lo, hi + 1)
    before = result.analysis.graphs
    trigger, winner = int(t["trigger"]["component"]), t.get("winner")
    others = [q for q in _participants(t) if q != trigger]
    if winner is not None and winner != trigger and winner not in others:
        others.insert(0, int(winner))
    change = {q: float(np.abs(after[lo : hi + 1, q] - before[lo : hi + 1, q]).max()) for q in others}
    shown = sorted(others, key=lambda q: (q != winner, -change[q], q))[:MAX_PARTICIPANTS]
    rows = 2 if shown else 1
    fig = Figure(figsize=(11, 1.5 + 2.6 * rows), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False, height_ratios=[1.2, 1.0][:rows])[:, 0]
    for ax in axes:
        ax.axvspan(m.onset, m.anticipation_end, color=_SHADE[0], lw=0)
        ax.axvspan(m.anticipation_end, m.end, color=_SHADE[1], lw=0)
        ax.axhline(0.0, color="0.85", lw=0.6)
    hatch = _other_windows(axes[0], targets, skip, lo, hi)
    for ax in axes[1:]:
        _other_windows(ax, targets, skip, lo, hi)
    top = axes[0]
    c = trigger
    top.plot(x, before[lo : hi + 1, c], color="0.35", ls="--", lw=1.2)
    top.plot(x, after[lo : hi + 1, c], color=colour(c), lw=2.0)
    role = "trigger and winner" if c == winner else "trigger"
    top.set_ylabel(f"G_{c} ({role})\n{_points(result.model.members(c).size)}", fontsize=9)
    handles = [
        Line2D([], [], color="0.35", ls="--", lw=1.2, label="before (X_f)"),
        Line2D([], [], color=colour(c), lw=2.0, label="after (output)"),
        Patch(color=_SHADE[0], label="anticipation [o, a]"),
        Patch(color=_SHADE[1], label="rest of the window"),
    ]
    handles += _mark_lines(top, m, t, fps, hi - lo, legend=True) + hatch
    top.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    for ax in axes[1:]:
        _mark_lines(ax, m, t, fps, hi - lo, legend=False)
        lines = []
        for q in shown:
            a_q = float(result.model.amplitude[q]) or 1.0
            ax.plot(x, before[lo : hi + 1, q] / a_q, color=colour(q), ls="--", lw=0.9, alpha=0.8)
            name = f"G_{q}" + (" (winner)" if q == winner else "")
            lines.append(Line2D([], [], color=colour(q), lw=1.6, label=name))
            ax.plot(x, after[lo : hi + 1, q] / a_q, color=colour(q), lw=1.6)
        note = "" if len(shown) == len(others) else f"\n{len(shown)} of {len(others)}, most changed"
        ax.set_ylabel(f"other participants\nG_q / A_q{note}", fontsize=9)
        lines.append(Line2D([], [], color="0.35", ls="--", lw=0.9, label="dashed: before"))
        ax.legend(handles=lines, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    for ax in axes:
        ax.tick_params(labelsize=8)
        ax.set_xlim(lo, hi)
    _seconds_axis(top, fps)
    axes[-1].set_xlabel("frame")
    source = t.get("source_frame")
    where = f"source frame t_a = {source:.1f}" if source is not None else f"source: {t.get('source', 'mirror')}"
    bound = f", bound: {t['bound']}" if t.get("bound") is not None else ""
    fig.suptitle(f"Target {i} ({target_method(t)} method): trigger component {c}, winner {winner}, {where}, "
                 f"alpha = {float(t['alpha']):.3g}{bound}", fontsize=10)
    return _save(fig, path)


def _trigger_rows(targets: list[dict]) -> list[int]:
    """Trigger components of the targets, the most used first (ties: lower id)."""
    count = Counter(int(t["trigger"]["component"]) for t in targets)
    return sorted(count, key=lambda c: (-count[c], c))


def _skipped_note(report: dict) -> str:
    reasons = Counter(str(k.get("reason")) for k in report.get("skipped", []))
    total = sum(reasons.values())
    detail = ", ".join(f"{n} {r}" for r, n in sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0])))
    return f"{total} skipped ({detail})" if total else "none skipped"


def plot_overview(result: Result, after: np.ndarray, name: str, path: Path) -> Path:
    """The whole take: the targets' trigger components before (grey) and after (coloured), every target's
    window shaded, its anticipation ``[o, a]`` darker, a marker at its key pose ``t_i``.

    One row per trigger component, the most used first, at most :data:`MAX_OVERVIEW`; the strongest
    components when there is no target.
    """
    targets = _targets(result)
    fps, frames = _fps(result), after.shape[0]
    rows = _trigger_rows(targets)
    used = len(rows)
    if not rows:
        rows = [int(c) for c in np.argsort(-result.model.strength, kind="stable")[:3]]
    rows = rows[:MAX_OVERVIEW]
    marks = [target_marks(t) for t in targets]
    x = np.arange(frames)
    fig = Figure(figsize=(14, 1.6 + 1.7 * len(rows)), layout="constrained")
    axes = fig.subplots(len(rows), 1, sharex=True, squeeze=False)[:, 0]
    for ax, c in zip(axes, rows, strict=True):
        for t, m in zip(targets, marks, strict=True):
            own = int(t["trigger"]["component"]) == c
            shade = colour(c) if own else "0.6"
            ax.axvspan(m.start, m.end, color=shade, alpha=0.14 if own else 0.07, lw=0)
            ax.axvspan(m.onset, m.anticipation_end, color=shade, alpha=0.4 if own else 0.16, lw=0)
        ax.axhline(0.0, color="0.85", lw=0.6)
        ax.plot(x, result.analysis.graphs[:, c], color="0.45", lw=0.7)
        ax.plot(x, after[:, c], color=colour(c), lw=1.2)
        for j, (t, m) in enumerate(zip(targets, marks, strict=True)):
            if int(t["trigger"]["component"]) != c:
                continue
            y = float(np.interp(m.peak, x, after[:, c]))
            ax.plot(m.peak, y, "v" if y >= 0 else "^", ms=6, mfc=colour(c), mec="k", mew=0.8, zorder=4)
            ax.annotate(str(j), (m.peak, y), xytext=(0, 6 if y >= 0 else -6), textcoords="offset points",
                        ha="center", va="bottom" if y >= 0 else "top", fontsize=7)
        ax.set_ylabel(f"G_{c}\n{_points(result.model.members(c).size)}", rotation=0, ha="right", va="center",
                      fontsize=8)
        ax.tick_params(labelsize=7)
        ax.margins(y=0.15)  # room for the target ids by the markers
        ax.set_xlim(0, frames - 1)
    _seconds_axis(axes[0], fps)
    axes[-1].set_xlabel("frame")
    handles = [
        Line2D([], [], color="0.45", lw=0.7, label="before (X_f)"),
        Line2D([], [], color=colour(rows[0]), lw=1.2, label="after (output)"),
        Patch(color=colour(rows[0]), alpha=0.45, label="anticipation [o, a]"),
        Patch(color=colour(rows[0]), alpha=0.15,
              label="window [o, t_i]" if _method(result) == "refined" else "window [s, e)"),
        Line2D([], [], ls="", marker="v", mfc=colour(rows[0]), mec="k", label="output at the key pose t_i (target id)"),
    ]
    if len({int(t["trigger"]["component"]) for t in targets}) > 1:
        handles.append(Patch(color="0.6", alpha=0.25, label="another component's target"))
    fig.legend(handles=handles, loc="outside lower center", ncols=6, fontsize=8, frameon=False)
    shown = "" if len(rows) == used or not used else f"; rows: {len(rows)} of {used} trigger components"
    fig.suptitle(f"{_method(result)} method, {name}: {len(targets)} targets, {_skipped_note(result.report)}"
                 f"{shown}", fontsize=10, x=0.01, ha="left")
    return _save(fig, path)


def _exaggeration(original: np.ndarray, anticipated: np.ndarray, span: float) -> float:
    """How much to magnify the output's difference from the original so that it shows (never below 1)."""
    d = np.linalg.norm(anticipated[..., :2] - original[..., :2], axis=-1)
    d_max = float(np.nanmax(d)) if np.isfinite(d).any() else 0.0
    return max(1.0, 0.06 * span / d_max) if d_max > 0 else 1.0


def original_frames(result: Result, take: Take, frames: np.ndarray) -> np.ndarray:
    """``X_f`` at ``frames`` in the take's space (head motion put back; left-out points as they came).

    Returns
    -------
    (K, N, 3) float64
    """
    an = result.analysis
    x = an.x_f[frames]
    if an.motion is not None:
        x = unstabilise(x, RigidMotion(an.motion.rotation[frames], an.motion.centroid[frames],
                                       an.motion.target_centroid))
    if not an.analysed.all():
        x[:, ~an.analysed] = take.positions[frames][:, ~an.analysed]
    return x


def plot_filmstrip(result: Result, i: int, take: Take, path: Path, t: dict | None = None) -> Path:
    """Figures 9-10: the face at evenly spaced frames of target ``i``'s window, original over anticipated.

    Markers are too small a part of a face for the difference to show at true size, so the bottom row
    draws ``original + k (anticipated - original)`` over the original (light grey), ``k`` in its label.
    ``t`` is the report target to draw (default ``result.report["targets"][i]``).
    """
    t = _targets(result)[i] if t is None else t
    m = target_marks(t)
    frames = target_frames(t, result.positions.shape[0])
    if frames.size == 0:
        frames = np.array([min(result.positions.shape[0] - 1, max(0, round(m.onset)))])
    pick = np.unique(np.round(np.linspace(0, frames.size - 1, min(FILM_FRAMES, frames.size))).astype(int))
    original = original_frames(result, take, frames[pick])[..., :2]
    anticipated = result.positions[frames[pick]][..., :2]
    finite = original[np.isfinite(original).all(axis=-1)]
    span = float(np.ptp(finite, axis=0).max()) if finite.size else 1.0
    k = _exaggeration(original, anticipated, span)
    shown = original + k * (anticipated - original)
    both = np.concatenate([original, shown], axis=1).reshape(-1, 2)
    both = both[np.isfinite(both).all(axis=1)]
    lo, hi = (both.min(axis=0), both.max(axis=0)) if both.size else (np.zeros(2), np.ones(2))
    pad = 0.05 * float(max(hi - lo)) + 1e-12
    cols = max(1, pick.size)
    fig = Figure(figsize=(0.8 + 2.2 * cols, 5.2))
    fig.subplots_adjust(left=0.8 / (0.8 + 2.2 * cols), right=0.99, bottom=0.02, top=0.86, wspace=0.05,
                        hspace=0.08)
    axes = fig.subplots(2, cols, sharex=True, sharey=True, squeeze=False)
    size = _marker_size(result.model.points)
    colours = _point_colours(result.model.label)
    for j in range(pick.size):
        u = int(frames[pick[j]])
        top, bottom = axes[0, j], axes[1, j]
        top.scatter(original[j, :, 0], original[j, :, 1], s=size, c=colours, lw=0)
        bottom.scatter(original[j, :, 0], original[j, :, 1], s=size, c="0.82", lw=0)
        segs = np.stack([original[j], shown[j]], axis=1)
        bottom.add_collection(LineCollection(segs, colors="0.3", linewidths=0.6))
        bottom.scatter(shown[j, :, 0], shown[j, :, 1], s=size, c=colours, lw=0)
        phase = "anticipation" if u < m.anticipation_end else "action"
        top.set_title(f"frame {u}\n({phase})", fontsize=9)
    for ax in axes.flat:
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xticks([])
        ax.set_yticks([])
    if image_units(take.units):
        axes[0, 0].invert_yaxis()  # shared, so every panel follows
    axes[0, 0].set_ylabel("original (X_f)")
    axes[1, 0].set_ylabel("anticipated" if k == 1.0 else f"anticipated\n(difference x{k:.3g})")
    close = "]" if closed_window(t) else ")"
    fig.suptitle(f"Target {i} ({target_method(t)} method): window [{m.start:.1f}, {m.end:.1f}{close}, "
                 f"anticipation until a = {m.anticipation_end:.1f}, key pose t_i = {m.peak:.1f}, trigger "
                 f"component {t['trigger']['component']}, winner {t.get('winner')}, alpha = {float(t['alpha']):.3g}",
                 fontsize=10)
    return _save(fig, path)


def filmstrip_targets(result: Result) -> list[int]:
    """The targets that get a filmstrip: the :data:`MAX_FILMSTRIPS` largest, in target order.

    A target's size is its trigger's rise ``|G_c(t_i) - G_c(o)|`` times the points of ``c`` (R10's ``m``),
    so the main actions are drawn first; ties go to the earlier target.
    """
    targets = _targets(result)
    sizes = []
    for t in targets:
        m, c = target_marks(t), int(t["trigger"]["component"])
        spline = result.analysis.splines[c]
        sizes.append(abs(float(spline(m.peak)) - float(spline(m.onset))) * result.model.members(c).size)
    order = sorted(range(len(targets)), key=lambda j: (-sizes[j], j))
    return sorted(order[:MAX_FILMSTRIPS])


def write_plots(result: Result, take: Take, directory: str | os.PathLike[str]) -> list[Path]:
    """Write every figure of a run as PNG into ``directory`` (created when missing).

    Parameters
    ----------
    result : Result
        What :func:`offline.pipeline.anticipate` returned for ``take`` (either method).
    take : Take
        The input take (for its units, name and frame count).
    directory : path

    Returns
    -------
    list of Path
        ``components.png``, ``graphs.png``, ``overview.png``, then ``target_{i:02d}.png`` for every target,
        in order, each followed by ``filmstrip_{i:02d}.png`` when it is one of :func:`filmstrip_targets`,
        and ``README.txt`` saying what each shows and what was left out.

    Raises
    ------
    ValueError
        The result is not of this take (frame or point count).
    """
    if result.positions.shape != take.positions.shape:
        raise ValueError(
            f"result positions must have the take's shape {take.positions.shape}, "
            f"got {result.positions.shape}"
        )
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    after = output_graphs(result)
    targets = _targets(result)
    name = _take_name(result, take)
    weights = result.model.upper is not None  # a blendshape run: channels, not a face (offline.weight_plots)
    written = [
        plot_regions(result.model, out / "regions.png") if weights
        else plot_components(result.model, out / "components.png"),
        plot_graphs(result, out / "graphs.png"),
        plot_overview(result, after, name, out / "overview.png"),
    ]
    films = set(filmstrip_targets(result))
    for i in range(len(targets)):
        written.append(plot_target(result, i, after, out / f"target_{i:02d}.png"))
        if weights:
            written.append(plot_channels(result, i, out / f"channels_{i:02d}.png"))
        elif i in films:
            written.append(plot_filmstrip(result, i, take, out / f"filmstrip_{i:02d}.png"))
    window = "[o, t_i]" if _method(result) == "refined" else "[s, e)"
    lines = [
        f"Figures of {name} ({_method(result)} method): {take.frames} frames at {_fps(result):g} fps, "
        f"{result.model.components} components, {len(targets)} targets, {_skipped_note(result.report)}.",
        "components.png: components on the neutral face, an arrow per moving point (paper Fig. 1).",
        "graphs.png: animation graphs with neutral band, segment boundaries and expression peaks (Fig. 3).",
        f"overview.png: the whole take, one row per trigger component (the most used first, at most {MAX_OVERVIEW}):",
        f"  G before (grey) and after (coloured), every target's window {window} shaded, its anticipation",
        "  [o, a] darker, a marker on the output at the key pose t_i labelled with the target's id.",
        "target_NN.png: one per target: the trigger's graph before/after over the window and 0.5 s each side,",
        "  with the onset o, the anticipation end a and the key pose t_i (Fig. 5c); below, the other",
        "  participating components relative to their amplitude A_c.",
        "filmstrip_NN.png: the face across the window, original above, anticipated below (Figs. 9-10).",
    ]
    if weights:
        lines[1] = "regions.png: each component's region axis u over its channels (B1); signs show the antagonists."
        lines[-1] = ("channels_NN.png: the channels a target moves, before (dashed) and after (solid), in weight "
                     "units, over its window and 0.5 s each side.")
        films = set(range(len(targets)))
    if result.model.components > MAX_GRAPHS:
        lines.append(f"graphs.png shows the {MAX_GRAPHS} strongest of {result.model.components} components.")
    if len(films) < len(targets):
        listed = ", ".join(f"{i:02d}" for i in sorted(films)) or "none"
        lines.append(f"Filmstrips for the {len(films)} largest of {len(targets)} targets only (each is costly to "
                     f"draw; size = the trigger's rise times its points): {listed}.")
    readme = out / "README.txt"
    readme.write_text("\n".join(lines) + "\n")
    written.append(readme)
    return written
