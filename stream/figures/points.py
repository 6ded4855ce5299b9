"""The stream's before/after picture of a take of points: the whole take as a strip, then every plan up close.

The strip: for the components that triggered most plans (at most `ROWS`), ``G_c`` of the input (filtered,
dashed) and of the stream's output (solid) over the whole take, every planned window shaded (its wind-up darker).
Below it, one close-up a plan (at most `MAX_CLOSEUPS`, in time order): its trigger's graph in and out from
`MARGIN_S` before the window to `MARGIN_S` after it, the wind-up shaded; a wind-up aborted live is titled so.
The blendshape take's picture (ARKit channels) is `stream.figures.weights`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from offline.analysis import analyse
from offline.figures.common import colour
from offline.graph.projection import animation_graphs
from offline.model import Model
from offline.stabilize import stabilise
from offline.take import Take

ROWS = 2
MAX_CLOSEUPS = 24  # plans shown up close; a take with more shows its first ones and says so
COLUMNS = 4
MARGIN_S = 0.5


def closeup_span(window, fps: float, frames: int) -> tuple[int, int]:
    """The frames ``[lo, hi]`` a plan's close-up shows: `MARGIN_S` either side of its window, within the take."""
    margin = MARGIN_S * fps
    return max(0, math.floor(window.start - margin)), min(frames - 1, math.ceil(window.end + margin))


def shade(ax, window, x_scale: float = 1.0) -> None:
    """A window on an axis whose x is frames times ``x_scale``: its wind-up darker, its release lighter."""
    ax.axvspan(window.start * x_scale, window.anticipation_end * x_scale, color="tab:orange", alpha=0.3, lw=0)
    ax.axvspan(window.anticipation_end * x_scale, window.end * x_scale, color="tab:orange", alpha=0.1, lw=0)


def grid_rows(count: int) -> int:
    """The rows of close-ups `count` plans take (`COLUMNS` a row)."""
    return math.ceil(min(count, MAX_CLOSEUPS) / COLUMNS)


def plot_before_after(model: Model, take: Take, replay, path: str | Path) -> Path:
    """Write the PNG `path`: the whole take as a strip (`ROWS` components), then every plan up close."""
    path = Path(path)
    analysis = analyse(take, model)
    out = np.asarray(replay.positions)
    if analysis.motion is not None:
        out = stabilise(out, analysis.motion)
    after = animation_graphs(out, model.x0, model.axis, model.label, model.components)
    before = analysis.graphs
    plans = sorted((p for _, p in replay.plans), key=lambda p: p.window.start)
    triggers = np.bincount([p.trigger.expression.component for p in plans], minlength=model.components)
    order = sorted(range(model.components), key=lambda c: (-triggers[c], -model.amplitude[c]))
    rows = order[:ROWS]
    shown = plans[:MAX_CLOSEUPS]
    below = grid_rows(len(plans))
    fig = Figure(figsize=(12, 1.9 * len(rows) + 2.3 * below + 0.9), dpi=100)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(len(rows) + below, COLUMNS, height_ratios=[1.0] * len(rows) + [1.25] * below)
    t = np.arange(take.frames) / take.fps
    top = None
    for i, c in enumerate(rows):
        ax = fig.add_subplot(grid[i, :], sharex=top)
        top = top or ax
        for p in plans:
            shade(ax, p.window, 1.0 / take.fps)
        ax.plot(t, before[:, c], color="0.35", ls="--", lw=0.9, label="input (filtered)")
        ax.plot(t, after[:, c], color=colour(c), lw=1.3, label="stream output")
        ax.set_ylabel(f"G_{c}", fontsize=9)
        ax.tick_params(labelsize=7)
    if top is not None:
        top.legend(loc="upper right", fontsize=7, ncol=2)
        top.set_xlim(0, t[-1])
        fig.axes[len(rows) - 1].set_xlabel("time (s)", fontsize=8)
    for k, p in enumerate(shown):
        ax = fig.add_subplot(grid[len(rows) + k // COLUMNS, k % COLUMNS])
        c = p.trigger.expression.component
        lo, hi = closeup_span(p.window, take.fps, take.frames)
        span = slice(lo, hi + 1)
        shade(ax, p.window, 1.0 / take.fps)
        ax.plot(t[span], before[span, c], color="0.35", ls="--", lw=1.0)
        ax.plot(t[span], after[span, c], color=colour(c), lw=1.6)
        ax.set_xlim(t[lo], t[hi])
        aborted = " (aborted)" if getattr(p, "aborted", None) is not None else ""
        ax.set_title(f"G_{c} at {p.window.start / take.fps:.1f} s{aborted}", fontsize=8)
        ax.tick_params(labelsize=6)
    if model.settings.method == "refined":
        shading = "orange: the wind-up [o, a], then its release up to the key pose [a, t_p]"
    else:
        shading = "orange: anticipation [s, a), then the faster replay [a, e)"
    more = f" (the first {MAX_CLOSEUPS} up close)" if len(plans) > MAX_CLOSEUPS else ", each up close below"
    fig.suptitle(
        f"{len(plans)} anticipations ({model.settings.method} method): input (filtered, dashed) vs stream output "
        f"(solid){more}\n{shading}",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.6 / fig.get_figheight()))  # the two-line title above the axes
    fig.savefig(path)
    return path
