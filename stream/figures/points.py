"""The stream's before/after picture: the strongest components' graphs in and out, windows shaded."""

from __future__ import annotations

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

ROWS = 3


def plot_before_after(model: Model, take: Take, replay, path: str | Path) -> Path:
    """Write a PNG: for the ``ROWS`` components that triggered most plans (then those of largest ``A_c``),
    ``G_c`` of the input (dashed) and of the stream's output (solid) over the whole take, each planned window
    shaded (its anticipation darker)."""
    path = Path(path)
    analysis = analyse(take, model)
    out = replay.positions
    if analysis.motion is not None:
        out = stabilise(out, analysis.motion)
    after = animation_graphs(out, model.x0, model.axis, model.label, model.components)
    triggers = np.bincount([plan.trigger.expression.component for _, plan in replay.plans], minlength=model.components)
    order = sorted(range(model.components), key=lambda c: (-triggers[c], -model.amplitude[c]))
    rows = order[:ROWS]
    fig = Figure(figsize=(11, 2.4 * len(rows) + 0.8), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(rows), 1, sharex=True, squeeze=False)[:, 0]
    t = np.arange(take.frames)
    for ax, c in zip(axes, rows, strict=True):
        for _, plan in replay.plans:
            w = plan.window
            ax.axvspan(w.start, w.anticipation_end, color="tab:orange", alpha=0.25, lw=0)
            ax.axvspan(w.anticipation_end, w.end, color="tab:orange", alpha=0.08, lw=0)
        ax.plot(t, analysis.graphs[:, c], color="0.35", ls="--", lw=1.0, label="input (filtered)")
        ax.plot(t, after[:, c], color=colour(c), lw=1.4, label="stream output")
        ax.axhline(0.0, color="0.8", lw=0.6)
        ax.set_ylabel(f"G_{c}")
    axes[0].legend(loc="upper right", fontsize=8, ncol=2)
    axes[-1].set_xlabel("frame")
    if model.settings.method == "refined":
        shading = "orange: the wind-up [o, a], then its release into the action up to the key pose [a, t_p]"
    else:
        shading = "orange: anticipation [s, a), then the faster replay [a, e)"
    fig.suptitle(
        f"{len(replay.plans)} anticipations ({model.settings.method} method): input vs stream output ({shading})",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path)
    return path
