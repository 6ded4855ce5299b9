"""Figures of the face itself, in a front view (x across, y up; y down for ``px`` takes, as image trackers give
it), with z dropped: the paper's Figure 1 (:func:`plot_components`) and Figures 9-10 (:func:`plot_filmstrip`).

A blendshape run has no face to draw: :mod:`offline.figures.weights` draws its regions and channels instead.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from offline.figures.common import (
    STATIC,
    closed_window,
    colour,
    points_text,
    report_targets,
    save_figure,
    target_frames,
    target_marks,
    target_method,
)
from offline.model import Model
from offline.pipeline import Result
from offline.stabilize import RigidMotion, unstabilise
from offline.take import Take

FILM_FRAMES = 6  # panels per filmstrip row


def image_units(units: str) -> bool:
    """Image coordinates (``px``, or an unnormalised "pixels ..."), whose y points down."""
    return units == "px" or units.lower().startswith("pixel")


def _face_axes(ax: Axes, units: str) -> None:
    ax.set_aspect("equal", adjustable="datalim")
    if image_units(units):
        ax.invert_yaxis()


def _ink(c: int) -> str:
    """Black or white, whichever reads better on component ``c``'s colour."""
    r, g, b = to_rgb(colour(c))
    return "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.55 else "white"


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
    ax.quiver(
        x[moving],
        y[moving],
        u[:, 0],
        u[:, 1],
        color=_point_colours(model.label[moving]),
        angles="xy",
        scale_units="xy",
        scale=1.0,
        width=0.003,
        headwidth=4,
        zorder=3,
    )
    flat = np.linalg.norm(model.axis[moving, :2], axis=1) < 0.5  # moves mostly in depth: the arrow hides
    ax.scatter(
        x[moving][flat],
        y[moving][flat],
        s=4 * size,
        facecolors="none",
        lw=0.8,
        edgecolors=[colour(int(c)) for c in model.label[moving][flat]],
        zorder=2,
    )
    # quiver does not autoscale to its arrow tips
    ax.update_datalim(np.column_stack([x[moving] + u[:, 0], y[moving] + u[:, 1]]))
    ax.autoscale_view()
    for c in range(model.components):
        n = int(model.seeds[c])
        ax.annotate(
            str(c),
            (x[n], y[n]),
            xytext=(4, 4),
            textcoords="offset points",
            fontsize=9,
            fontweight="bold",
            color=_ink(c),
            zorder=4,
            bbox={"boxstyle": "round,pad=0.15", "fc": colour(c), "ec": "none"},
        )
    handles: list = [
        Patch(color=colour(c), label=f"{c}: {points_text(model.members(c).size, model)}")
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
    return save_figure(fig, path)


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
    x = an.filtered()[frames]
    if an.motion is not None:
        x = unstabilise(
            x, RigidMotion(an.motion.rotation[frames], an.motion.centroid[frames], an.motion.target_centroid)
        )
    if not an.analysed.all():
        x[:, ~an.analysed] = take.positions[frames][:, ~an.analysed]
    return x


def plot_filmstrip(result: Result, i: int, take: Take, path: Path, t: dict | None = None) -> Path:
    """Figures 9-10: the face at evenly spaced frames of target ``i``'s window, original over anticipated.

    Markers are too small a part of a face for the difference to show at true size, so the bottom row
    draws ``original + k (anticipated - original)`` over the original (light grey), ``k`` in its label.
    ``t`` is the report target to draw (default ``result.report["targets"][i]``).
    """
    t = report_targets(result)[i] if t is None else t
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
    fig.subplots_adjust(left=0.8 / (0.8 + 2.2 * cols), right=0.99, bottom=0.02, top=0.86, wspace=0.05, hspace=0.08)
    axes = fig.subplots(2, cols, sharex=True, sharey=True, squeeze=False)
    size = _marker_size(result.model.points)
    colours = _point_colours(result.model.label)
    for j in range(pick.size):
        u = int(frames[pick[j]])
        top, bottom = axes[0, j], axes[1, j]
        top.scatter(original[j, :, 0], original[j, :, 1], s=size, c=colours, lw=0)
        bottom.scatter(original[j, :, 0], original[j, :, 1], s=size, c="0.82", lw=0)
        segs = np.stack([original[j], shown[j]], axis=1)
        bottom.add_collection(LineCollection(segs, colors="0.3", linewidths=0.6))  # type: ignore[arg-type]  # an (N, 2, 2) array is a sequence of segments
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
    fig.suptitle(
        f"Target {i} ({target_method(t)} method): window [{m.start:.1f}, {m.end:.1f}{close}, "
        f"anticipation until a = {m.anticipation_end:.1f}, key pose t_i = {m.peak:.1f}, trigger "
        f"component {t['trigger']['component']}, winner {t.get('winner')}, alpha = {float(t['alpha']):.3g}",
        fontsize=10,
    )
    return save_figure(fig, path)
