"""Figures of a blendshape run (SPEC B1-B2): what a face's filmstrip and component map are for points.

- `plot_regions`: each component's region axis ``u`` over its channel names, one bar per channel, so the
  antagonists it contrasts (brows down against brows up) are read off the signs.
- `plot_channels`: one target's window and half a second each side: the channels of the trigger's region that
  rise most and the ones its wind-up moves most, before (dashed) and after (solid), in weight units, with the
  onset ``o``, the anticipation end ``a`` and the key pose ``t_i``, and the bounds ``[0, max(1, calibration
  max)]`` (B2) as a band.

`offline.figures.run.write_plots` draws these in place of ``components.png`` and the filmstrips for a weight model.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from offline.blendshapes import region_of
from offline.figures.common import MARGIN_S, save_figure, target_marks
from offline.model import Model
from offline.pipeline import Result

CHANNELS = 6  # curves per target figure


def plot_regions(model: Model, path: Path) -> Path:
    """One panel per component: the signed coordinates of its region axis ``u`` (B1) over the channel names."""
    names = model.names or [str(n) for n in range(model.points)]
    count = max(1, model.components)
    fig = Figure(figsize=(10.0, 1.2 + 1.7 * count))
    axes = fig.subplots(count, 1, squeeze=False)[:, 0]
    for c, ax in enumerate(axes):
        members = model.members(c) if c < model.components else np.empty(0, dtype=np.int64)
        if members.size == 0:
            ax.set_axis_off()
            continue
        u = model.axis[members, 0] / members.size
        ax.bar(np.arange(members.size), u, color=["tab:blue" if v >= 0 else "tab:red" for v in u])
        ax.axhline(0.0, color="0.4", lw=0.8)
        ax.set_xticks(np.arange(members.size), [names[int(n)] for n in members], rotation=35, ha="right", fontsize=7)
        ax.set_ylabel(f"component {c}\n{region_of(names[int(members[0])]) or ''}", fontsize=8)
        ax.set_ylim(-1.05, 1.05)
    fig.suptitle(
        "Region axes (B1): blue channels rise with the component's positive side, red ones with its "
        "negative side (its antagonists)",
        fontsize=9,
    )
    fig.tight_layout()
    return save_figure(fig, path)


def _window_channels(model: Model, x_f: np.ndarray, y: np.ndarray, t: dict) -> list[int]:
    """The channels worth drawing for a target: its region's largest rises, then the wind-up's largest moves."""
    c = int(t["trigger"]["component"])
    o, a, p = (float(t[k]) for k in ("onset", "anticipation_end", "peak"))
    fo, fa, fp = math.ceil(o), min(len(y) - 1, round(a)), min(len(y) - 1, round(p))
    region = model.members(c)
    rise = np.abs(x_f[fp, region] - x_f[fo, region])
    picked = [int(n) for n in region[np.argsort(-rise, kind="stable")][: CHANNELS // 2]]
    moved = np.abs(y[fo : fa + 1] - x_f[fo : fa + 1]).max(axis=0) if fa >= fo else np.zeros(y.shape[1])
    for n in np.argsort(-moved, kind="stable"):
        if len(picked) >= CHANNELS or moved[n] <= 0:
            break
        if int(n) not in picked:
            picked.append(int(n))
    return picked


def plot_channels(result: Result, i: int, path: Path) -> Path:
    """Target ``i`` of a weight run: the channels it moves, before and after, over its window (refined or
    paper report entries)."""
    t = result.report["targets"][i]
    model = result.model
    names = model.names or [str(n) for n in range(model.points)]
    x_f, y = result.analysis.filtered()[:, :, 0], result.positions[:, :, 0]
    m = target_marks(t)
    t = {**t, "onset": m.onset, "anticipation_end": m.anticipation_end, "peak": m.peak}
    fps = float(result.report.get("fps", model.fps))
    lo = max(0, math.floor(m.start - MARGIN_S * fps))
    hi = min(len(y) - 1, math.ceil(m.end + MARGIN_S * fps))
    frames = np.arange(lo, hi + 1)
    fig = Figure(figsize=(10.0, 4.2))
    ax = fig.subplots()
    colours = [f"C{j}" for j in range(10)]
    for j, n in enumerate(_window_channels(model, x_f, y, t)):
        ax.plot(frames, x_f[frames, n], "--", color=colours[j % 10], lw=1.0)
        ax.plot(frames, y[frames, n], "-", color=colours[j % 10], lw=1.7, label=names[n])
    ax.axvspan(m.onset, m.anticipation_end, color="0.78", lw=0, label="anticipation [o, a]")
    ax.axvspan(m.anticipation_end, m.peak, color="0.92", lw=0, label="release [a, t_i]")
    for when, style, label in ((m.onset, "--", "o"), (m.anticipation_end, "-.", "a"), (m.peak, "-", "t_i")):
        ax.axvline(when, color="k", ls=style, lw=1.1)
        ax.annotate(
            label,
            (when, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(2, -12),
            textcoords="offset points",
            fontsize=9,
            weight="bold",
        )
    upper = float(np.max(model.upper)) if model.upper is not None else 1.0
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_ylim(-0.05, max(1.0, upper) + 0.05)
    ax.set_xlabel("frame")
    ax.set_ylabel("weight (dashed: before, solid: after)")
    region = t.get("region") or next(
        (r.get("region") for r in result.report.get("components", []) if r.get("id") == t["trigger"]["component"]), None
    )
    ax.set_title(
        f"Target {i}: component {t['trigger']['component']}"
        + (f" ({region})" if region else "")
        + f", source {t.get('source', 'pool')}, alpha {float(t['alpha']):.3g}",
        fontsize=10,
    )
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    return save_figure(fig, path)
