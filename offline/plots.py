"""Figures of one run as PNG files: the paper's Figures 1, 3, 5c and 9-10.

>>> paths = write_plots(result, take, "out/plots")     # components, graphs, per-target graphs and filmstrips

Everything is drawn with matplotlib's object API (``Figure`` + ``FigureCanvasAgg``): no pyplot, no window,
no global backend switch, and every figure is released after it is saved. Faces are drawn in a front view
(x across, y up; y down for ``px`` takes, as image trackers give it), with z dropped.
"""

from __future__ import annotations

import os
from pathlib import Path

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
from offline.pipeline import Plan, Result
from offline.stabilize import stabilise
from offline.take import Take

DPI = 100
MAX_TARGETS = 12  # per-target figures written per run
MAX_GRAPHS = 12  # rows of graphs.png
FILM_FRAMES = 6  # panels per filmstrip row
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


def _span(plan: Plan, frames: int) -> tuple[int, int]:
    w = plan.window
    margin = max(10.0, 0.5 * w.duration)
    return max(0, int(np.floor(w.start - margin))), min(frames - 1, int(np.ceil(w.end + margin)))


def plot_target(result: Result, i: int, after: np.ndarray, path: Path) -> Path:
    """Figure 5c: the winner's (and trigger's) graph before and after the blend of plan ``i``."""
    plan = result.plans[i]
    w = plan.window
    lo, hi = _span(plan, after.shape[0])
    t = np.arange(lo, hi + 1)
    winner, trigger = plan.choice.winner, plan.trigger.expression.component
    shown = [winner] if trigger == winner else [winner, trigger]
    others = [p.window for p in result.plans if p is not plan and p.window.start < hi and p.window.end > lo]
    fig = Figure(figsize=(9, 1.2 + 2.6 * len(shown)), layout="constrained")
    axes = fig.subplots(len(shown), 1, sharex=True, squeeze=False)[:, 0]
    for ax, c in zip(axes, shown, strict=True):
        ax.axvspan(w.start, w.anticipation_end, color=colour(c), alpha=0.12, lw=0)
        for other in others:  # the output differs there too, for another target's sake
            label = "another target's window" if other is others[0] else None
            ax.axvspan(max(other.start, lo), min(other.end, hi), facecolor="none", edgecolor="0.8",
                       hatch="//", lw=0, label=label)
        ax.plot(t, result.analysis.graphs[lo : hi + 1, c], color="0.4", ls="--", lw=1.2, label="before (X_f)")
        ax.plot(t, after[lo : hi + 1, c], color=colour(c), lw=1.8, label="after (output)")
        for when, name in ((w.start, "s"), (w.anticipation_end, "a"), (w.end, "e")):
            ax.axvline(when, color="k", lw=0.8, ls=":")
            ax.annotate(name, (when, 1.0), xycoords=("data", "axes fraction"), xytext=(2, -2),
                        textcoords="offset points", va="top", fontsize=10, fontweight="bold")
        role = "winner" if c == winner else "trigger"
        if c == winner and c == trigger:
            role = "winner and trigger"
        ax.set_ylabel(f"G_{c} ({role})")
        ax.axhline(0.0, color="0.8", lw=0.6)
        ax.legend(loc="best", fontsize=8)
        ax.margins(x=0)
    axes[-1].set_xlabel("frame")
    fig.suptitle(f"Target {i}: window [{w.start:.1f}, {w.end:.1f}), a = {w.anticipation_end:.1f}, "
                 f"alpha = {w.alpha:.3g}, source frame t_a = {plan.source.peak:.1f}", fontsize=10)
    return _save(fig, path)


def _exaggeration(original: np.ndarray, anticipated: np.ndarray, span: float) -> float:
    """How much to magnify the output's difference from the original so that it shows (never below 1)."""
    d = np.linalg.norm(anticipated[..., :2] - original[..., :2], axis=-1)
    d_max = float(np.nanmax(d)) if np.isfinite(d).any() else 0.0
    return max(1.0, 0.06 * span / d_max) if d_max > 0 else 1.0


def plot_filmstrip(result: Result, i: int, units: str, path: Path) -> Path:
    """Figures 9-10: the face at evenly spaced frames of plan ``i``'s window, original over anticipated.

    Markers are too small a part of a face for the difference to show at true size, so the bottom row
    draws ``original + k (anticipated - original)`` over the original (light grey), ``k`` in its label.
    """
    plan, before = result.plans[i], result.before[i]
    frames = plan.window.frames(result.positions.shape[0])
    pick = np.unique(np.round(np.linspace(0, frames.size - 1, min(FILM_FRAMES, frames.size))).astype(int))
    original = before[pick][..., :2]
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
        phase = "anticipation" if u < plan.window.anticipation_end else "replay"
        top.set_title(f"frame {u}\n({phase})", fontsize=9)
    for ax in axes.flat:
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xticks([])
        ax.set_yticks([])
    if image_units(units):
        axes[0, 0].invert_yaxis()  # shared, so every panel follows
    axes[0, 0].set_ylabel("original (X_f)")
    axes[1, 0].set_ylabel("anticipated" if k == 1.0 else f"anticipated\n(difference x{k:.3g})")
    w = plan.window
    fig.suptitle(f"Target {i}: window [{w.start:.1f}, {w.end:.1f}), anticipation until a = "
                 f"{w.anticipation_end:.1f}, winner component {plan.choice.winner}, alpha = {w.alpha:.3g}",
                 fontsize=10)
    return _save(fig, path)


def write_plots(result: Result, take: Take, directory: str | os.PathLike[str]) -> list[Path]:
    """Write every figure of a run as PNG into ``directory`` (created when missing).

    Parameters
    ----------
    result : Result
        What :func:`offline.pipeline.anticipate` returned for ``take``.
    take : Take
        The input take (for its units and frame count).
    directory : path

    Returns
    -------
    list of Path
        ``components.png``, ``graphs.png``, then ``target_{i:02d}.png`` and ``filmstrip_{i:02d}.png`` for the
        first :data:`MAX_TARGETS` plans, in order, and ``README.txt`` saying what each shows and what was
        left out.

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
    written = [plot_components(result.model, out / "components.png"), plot_graphs(result, out / "graphs.png")]
    count = min(len(result.plans), MAX_TARGETS)
    after = output_graphs(result)
    for i in range(count):
        written.append(plot_target(result, i, after, out / f"target_{i:02d}.png"))
        written.append(plot_filmstrip(result, i, take.units, out / f"filmstrip_{i:02d}.png"))
    lines = [
        f"Figures of {take.source or 'a take'}: {take.frames} frames, {result.model.components} components, "
        f"{len(result.plans)} targets.",
        "components.png: components on the neutral face, an arrow per moving point (paper Fig. 1).",
        "graphs.png: animation graphs with neutral band, segment boundaries and expression peaks (Fig. 3).",
        "target_NN.png: the winner's graph before/after the blend, with s, a, e (Fig. 5c).",
        "filmstrip_NN.png: the face across the window, original above, anticipated below (Figs. 9-10).",
    ]
    if result.model.components > MAX_GRAPHS:
        lines.append(f"graphs.png shows the {MAX_GRAPHS} strongest of {result.model.components} components.")
    if len(result.plans) > count:
        lines.append(f"Per-target figures for the first {count} of {len(result.plans)} targets only.")
    readme = out / "README.txt"
    readme.write_text("\n".join(lines) + "\n")
    written.append(readme)
    return written
