"""Figures of the animation graphs ``G_c`` over time: every component's (the paper's Figure 3,
:func:`plot_graphs`), one target's trigger before and after the blend (Figure 5c, :func:`plot_target`), and the
whole take with every target's window (:func:`plot_overview`).

The output's graphs are measured as SPEC 6 measures the input's (:func:`output_graphs`); a target's times come
from its report entry (:func:`offline.figures.common.target_marks`).
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from offline.figures.common import (
    MARGIN_S,
    Marks,
    closed_window,
    colour,
    points_text,
    report_fps,
    report_method,
    report_targets,
    save_figure,
    skipped_note,
    target_marks,
    target_method,
)
from offline.graph.projection import animation_graphs
from offline.pipeline import Result
from offline.stabilize import stabilise

MAX_GRAPHS = 12  # rows of graphs.png
MAX_OVERVIEW = 6  # rows of overview.png (trigger components, the most used first)
MAX_PARTICIPANTS = 6  # other components drawn in a target figure's lower panel
# Vertical lines of a target's times: (symbol, line style, width), all in black, which no component's colour is.
_MARK_STYLE = {
    "onset": ("o", "--", 1.3),
    "a": ("a", "-.", 1.3),
    "peak": ("t_i", "-", 1.6),
    "end": ("e", ":", 1.3),
    "start": ("s", (0, (1, 3)), 1.0),
}
_SHADE = ("0.78", "0.92")  # the anticipation [o, a], the rest of the window


def stable_output(result: Result) -> np.ndarray:
    """The output take (T, N, 3) in the analysis' stabilised frame: mapped back to the head motion, it is
    stabilised again with the analysis' motion (the output itself when the take was not stabilised)."""
    y = result.positions
    return y if result.analysis.motion is None else stabilise(y, result.analysis.motion)


def output_graphs(result: Result, stable: np.ndarray | None = None) -> np.ndarray:
    """``G_c`` of the output take, measured as SPEC 6 measures the input, on `stable_output` (``stable`` when
    the caller has it already).

    Returns
    -------
    (T, C) float64
    """
    y = stable_output(result) if stable is None else stable
    m = result.model
    return animation_graphs(y, m.x0, m.axis, m.label, m.components)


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
        ax.set_ylabel(
            f"G_{c}\n{points_text(m.members(c).size, m)}\nA={m.amplitude[c]:.3g}",
            rotation=0,
            ha="right",
            va="center",
            fontsize=8,
        )
        ax.tick_params(labelsize=7)
        ax.margins(x=0)
    axes[-1].set_xlabel("frame")
    handles = [
        Patch(color="0.88", label=f"neutral band ±{band:g} A_c"),
        Line2D([], [], color="0.55", lw=0.5, label="segment boundary"),
        Line2D([], [], ls="", marker="o", mec="k", mfc="0.5", label="peak, complete expression"),
        Line2D([], [], ls="", marker="o", mec="k", mfc="white", label="peak, incomplete"),
    ]
    axes[0].legend(
        handles=handles,
        loc="lower right",
        bbox_to_anchor=(1.0, 1.0),
        ncols=4,
        fontsize=8,
        frameon=False,
        borderaxespad=0.2,
    )
    note = "" if shown.size == m.components else f" (the {shown.size} strongest of {m.components} components)"
    fig.suptitle(f"Animation graphs G_c{note}", fontsize=10, x=0.02, ha="left")
    return save_figure(fig, path)


def _seconds_axis(ax: Axes, fps: float) -> None:
    """Seconds on the top of ``ax``, frames below."""
    sec = ax.secondary_xaxis("top", functions=(lambda f: np.asarray(f) / fps, lambda s: np.asarray(s) * fps))
    sec.set_xlabel("time (s)", fontsize=8)
    sec.tick_params(labelsize=7)


def _mark_lines(ax: Axes, m: Marks, t: dict, fps: float, span: float, legend: bool) -> list:
    """The vertical lines of a target's times; their legend handles and symbols when ``legend``.

    Symbols closer than 4% of the ``span`` shown (frames) are stacked, so that ``a`` and ``t_i`` stay apart
    when the key pose falls at the anticipation's end.
    """
    marks = [
        ("onset", m.onset, "onset o"),
        ("a", m.anticipation_end, "anticipation end a"),
        ("peak", m.peak, "key pose t_i"),
    ]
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
            ax.annotate(
                symbol,
                (when, 1.0),
                xycoords=("data", "axes fraction"),
                xytext=(2, -2 - 12 * level),
                textcoords="offset points",
                ha="left",
                va="top",
                fontsize=9,
                fontweight="bold",
                bbox={"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.7},
            )
    handles = [
        Line2D(
            [],
            [],
            color="k",
            ls=_MARK_STYLE[key][1],
            lw=_MARK_STYLE[key][2],
            label=f"{name} = {when:.1f} ({when / fps:.2f} s)",
        )
        for key, when, name in marks
    ]
    return handles if legend else []


def _other_windows(ax: Axes, targets: list[dict], i: int, lo: float, hi: float) -> list:
    handles: list = []
    for j, other in enumerate(targets):
        if j == i:
            continue
        m = target_marks(other)
        if m.start < hi and m.end > lo:  # the output differs there too, for another target's sake
            ax.axvspan(max(m.start, lo), min(m.end, hi), facecolor="none", edgecolor="0.75", hatch="//", lw=0)
            if not handles:
                handles.append(Patch(facecolor="none", edgecolor="0.75", hatch="//", label="another target's window"))
    return handles


def half_rise(g: np.ndarray, onset: float, peak: float, level: float) -> float | None:
    """The first frame from ``onset`` on at which ``g`` has covered half of ``level - g(onset)`` (S1's arrival),
    or None when it never does by the take's end."""
    o = max(0, math.floor(onset))
    rise = level - float(g[o])
    if rise == 0.0:
        return None
    covered = (g[o:] - g[o]) / rise
    hits = np.flatnonzero(covered >= 0.5)
    return float(o + hits[0]) if hits.size else None


def _half_rises(ax: Axes, before: np.ndarray, after: np.ndarray, m: Marks) -> list:
    """S1's arrivals on the trigger's graph: the input's half rise and the output's, each a dot on its curve."""
    level = float(np.interp(m.peak, np.arange(before.size), before))
    handles = []
    for g, style, label in ((before, "o", "half rise, in"), (after, "D", "half rise, out")):
        f = half_rise(g, m.onset, m.peak, level)
        if f is None:
            continue
        ax.plot(f, g[int(f)], style, ms=6, mfc="white", mec="k", mew=1.2, zorder=5)
        handles.append(Line2D([], [], ls="", marker=style, mfc="white", mec="k", label=f"{label} = {f:.0f}"))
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
    targets = report_targets(result)
    skip = i if t is None else -1  # a target given by hand is none of the report's
    t = targets[i] if t is None else t
    m = target_marks(t)
    fps, frames = report_fps(result), after.shape[0]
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
    top.set_ylabel(f"G_{c} ({role})\n{points_text(result.model.members(c).size, result.model)}", fontsize=9)
    handles = [
        Line2D([], [], color="0.35", ls="--", lw=1.2, label="before (X_f)"),
        Line2D([], [], color=colour(c), lw=2.0, label="after (output)"),
        Patch(color=_SHADE[0], label="anticipation [o, a]"),
        Patch(color=_SHADE[1], label="rest of the window"),
    ]
    handles += _half_rises(top, before[:, c], after[:, c], m)
    if t.get("aborted") is not None:  # S5: its rise stopped short; from here the wind-up fades into the input
        f = float(t["aborted"])
        top.axvline(f, color="red", ls=":", lw=1.5)
        handles.append(Line2D([], [], color="red", ls=":", lw=1.5, label=f"aborted at {f:.0f}: the rise stopped short"))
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
    fig.suptitle(
        f"Target {i} ({target_method(t)} method): trigger component {c}, winner {winner}, {where}, "
        f"alpha = {float(t['alpha']):.3g}{bound}",
        fontsize=10,
    )
    return save_figure(fig, path)


def _trigger_rows(targets: list[dict]) -> list[int]:
    """Trigger components of the targets, the most used first (ties: lower id)."""
    count = Counter(int(t["trigger"]["component"]) for t in targets)
    return sorted(count, key=lambda c: (-count[c], c))


def plot_overview(result: Result, after: np.ndarray, name: str, path: Path) -> Path:
    """The whole take: the targets' trigger components before (grey) and after (coloured), every target's
    window shaded, its anticipation ``[o, a]`` darker, a marker at its key pose ``t_i``.

    One row per trigger component, the most used first, at most :data:`MAX_OVERVIEW`; the strongest
    components when there is no target.
    """
    targets = report_targets(result)
    fps, frames = report_fps(result), after.shape[0]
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
            if t.get("aborted") is not None:  # S5: its rise stopped short; a cross where it was let go
                f = float(t["aborted"])
                ax.plot(f, float(np.interp(f, x, after[:, c])), "X", ms=8, mfc="red", mec="k", mew=0.8, zorder=5)
            y = float(np.interp(m.peak, x, after[:, c]))
            ax.plot(m.peak, y, "v" if y >= 0 else "^", ms=6, mfc=colour(c), mec="k", mew=0.8, zorder=4)
            ax.annotate(
                str(j),
                (m.peak, y),
                xytext=(0, 6 if y >= 0 else -6),
                textcoords="offset points",
                ha="center",
                va="bottom" if y >= 0 else "top",
                fontsize=7,
            )
        ax.set_ylabel(
            f"G_{c}\n{points_text(result.model.members(c).size, result.model)}",
            rotation=0,
            ha="right",
            va="center",
            fontsize=8,
        )
        ax.tick_params(labelsize=7)
        ax.margins(y=0.15)  # room for the target ids by the markers
        ax.set_xlim(0, frames - 1)
    _seconds_axis(axes[0], fps)
    axes[-1].set_xlabel("frame")
    handles = [
        Line2D([], [], color="0.45", lw=0.7, label="before (X_f)"),
        Line2D([], [], color=colour(rows[0]), lw=1.2, label="after (output)"),
        Patch(color=colour(rows[0]), alpha=0.45, label="anticipation [o, a]"),
        Patch(
            color=colour(rows[0]),
            alpha=0.15,
            label="window [o, t_i]" if report_method(result) == "refined" else "window [s, e)",
        ),
        Line2D([], [], ls="", marker="v", mfc=colour(rows[0]), mec="k", label="output at the key pose t_i (target id)"),
    ]
    if len({int(t["trigger"]["component"]) for t in targets}) > 1:
        handles.append(Patch(color="0.6", alpha=0.25, label="another component's target"))
    if any(t.get("aborted") is not None for t in targets):
        handles.append(
            Line2D([], [], ls="", marker="X", mfc="red", mec="k", label="aborted: the rise stopped short (live)")
        )
    fig.legend(handles=handles, loc="outside lower center", ncols=6, fontsize=8, frameon=False)
    shown = "" if len(rows) == used or not used else f"; rows: {len(rows)} of {used} trigger components"
    fig.suptitle(
        f"{report_method(result)} method, {name}: {len(targets)} targets, {skipped_note(result.report)}{shown}",
        fontsize=10,
        x=0.01,
        ha="left",
    )
    return save_figure(fig, path)
