"""The stream's before/after picture for a blendshape take (SPEC B1-B2): a few ARKit channels in and out.

The whole take first as a strip, one row per region that triggered plans (most plans first, at most `ROWS`), each
with the channels the anticipations moved most there (at most `CHANNELS`); then every plan up close (at most
`stream.figures.points.MAX_CLOSEUPS`, in time order, half a second either side), each with the channels its
expression raises and those its wind-up moves, an aborted one titled so. The filtered input is dashed,
the stream's output solid, every planned window shaded (its wind-up darker). The point take's picture (component
graphs) is `stream.figures.points`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from offline.analysis import analyse
from offline.blendshapes import region_of
from offline.model import Model
from offline.take import Take
from stream.figures.points import COLUMNS, MAX_CLOSEUPS, closeup_span, grid_rows
from stream.figures.points import shade as shade_window

ROWS = 2
CHANNELS = 3
COLOURS = ["tab:blue", "tab:red", "tab:green", "tab:purple"]


def channel_scores(x_f: np.ndarray, y: np.ndarray, windows: list[tuple[int, int]]) -> np.ndarray:
    """(C,) how much each channel shows of the plans: over every window ``[first, last]`` (integer frames), the
    largest ``|y - x_f|`` (what the anticipation changed) plus the input's range (the expression itself).

    Parameters
    ----------
    x_f, y : (T, C) float
        Filtered input and output weights.
    windows : list of (first, last) frames, inclusive.
    """
    score = np.zeros(x_f.shape[1])
    for first, last in windows:
        if last < first:
            continue
        span = slice(first, last + 1)
        score += np.abs(y[span] - x_f[span]).max(axis=0) + np.ptp(x_f[span], axis=0)
    return score


def pick_rows(model: Model, triggers: list[int], score: np.ndarray) -> list[tuple[str, list[int]]]:
    """Up to `ROWS` ``(region, channels)``: the regions of the components that triggered plans, most plans first
    (ties: the larger ``A_c``; the largest region alone when nothing was planned), each with its `CHANNELS`
    best-scoring channels (`channel_scores`)."""
    counts = np.bincount(np.asarray(triggers, dtype=np.int64), minlength=model.components)
    order = sorted(range(model.components), key=lambda c: (-counts[c], -model.amplitude[c]))
    chosen = [c for c in order if counts[c] > 0][:ROWS] or order[:1]
    rows = []
    for c in chosen:
        members = model.members(c)
        best = members[np.argsort(-score[members], kind="stable")[:CHANNELS]]
        rows.append((_region(model, c), [int(n) for n in best]))
    return rows


def _region(model: Model, c: int) -> str:
    members = model.members(c)
    name = region_of(model.names[int(members[0])]) if model.names and members.size else None
    return name or f"component {c}"


def zoom_channels(
    x_f: np.ndarray, y: np.ndarray, support: np.ndarray, first: int, wind_end: int, last: int
) -> tuple[list[int], list[int]]:
    """A plan's channels to show up close: the two of ``support`` that rise most over ``[first, last]`` in the
    input (the expression) and the two others the output moves most from the input over ``[first, wind_end]``
    (the wind-up)."""
    support = np.asarray(support, dtype=np.int64)
    rise = x_f[last, support] - x_f[first, support]
    expression = [int(n) for n in support[np.argsort(-rise, kind="stable")[:2]] if x_f[last, n] > x_f[first, n]]
    moved = np.abs(y[first : wind_end + 1, support] - x_f[first : wind_end + 1, support]).max(axis=0)
    others = [int(n) for n in support[np.argsort(-moved, kind="stable")] if int(n) not in expression]
    windup = [n for n in others[:2] if moved[np.flatnonzero(support == n)[0]] > 0]
    return expression, windup


def plot_weights_before_after(model: Model, take: Take, replay, path: str | Path) -> Path:
    """Write a PNG of a blendshape take's channels in (filtered, dashed) and out of the stream (solid): the whole
    take for the regions that triggered plans (`pick_rows`), then up to `ZOOMS` of the largest plans up close,
    each with its expression's channels and its wind-up's (`zoom_channels`).

    Parameters
    ----------
    model : Model
        A weight model (units "weight").
    take : Take
        The take replayed (`offline.blendshapes.take_of`'s points).
    replay : stream.replay.Replay
        What left the processor: ``positions`` (T, C, 3) and ``plans``.
    path : str or Path
        The PNG to write.
    """
    path = Path(path)
    x_f = analyse(take, model).filtered()[:, :, 0]
    y = np.asarray(replay.positions)[:, :, 0]
    frames, fps = x_f.shape[0], take.fps
    plans = [p for _, p in replay.plans]
    # The refined method's plans name the channels they blend; the paper's blend every channel of a component.
    whole = np.flatnonzero(model.label >= 0)
    supports = [np.asarray(getattr(p, "support", whole), dtype=np.int64) for p in plans]
    spans = [(int(np.ceil(p.window.start)), min(frames - 1, int(np.ceil(p.window.end)) - 1)) for p in plans]
    rows = pick_rows(model, [p.trigger.expression.component for p in plans], channel_scores(x_f, y, spans))
    zooms = sorted(range(len(plans)), key=lambda k: plans[k].window.start)[:MAX_CLOSEUPS]
    below = grid_rows(len(plans))
    fig = Figure(figsize=(12, 1.9 * len(rows) + 2.4 * below + 0.9), dpi=100)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(len(rows) + below, COLUMNS, height_ratios=[1.0] * len(rows) + [1.25] * below)
    t = np.arange(frames) / fps

    def shade(ax) -> None:
        for p in plans:
            w = p.window
            ax.axvspan(w.start / fps, w.anticipation_end / fps, color="tab:orange", alpha=0.3, lw=0)
            ax.axvspan(w.anticipation_end / fps, w.end / fps, color="tab:orange", alpha=0.1, lw=0)

    def line(ax, n: int, colour: str, span: slice = slice(None)) -> None:
        name = model.names[n] if model.names else f"c{n}"
        ax.plot(t[span], x_f[span, n], color=colour, ls="--", lw=0.9, alpha=0.8)
        ax.plot(t[span], y[span, n], color=colour, lw=1.3, label=name)

    top = None
    for i, (region, channels) in enumerate(rows):
        ax = fig.add_subplot(grid[i, :], sharex=top)
        top = top or ax
        shade(ax)
        for n, colour in zip(channels, COLOURS, strict=False):
            line(ax, n, colour)
        ax.set_ylabel(f"{region}\nweight")
        ax.legend(loc="upper right", fontsize=7, ncol=len(channels))
    if top is not None:
        top.set_xlim(0, t[-1])
        fig.axes[-1].set_xlabel("time (s)")
    for j, k in enumerate(zooms):
        p, (first, last) = plans[k], spans[k]
        ax = fig.add_subplot(grid[len(rows) + j // COLUMNS, j % COLUMNS])
        lo, hi = closeup_span(p.window, fps, frames)
        span = slice(lo, hi + 1)
        shade_window(ax, p.window, 1.0 / fps)
        expression, windup = zoom_channels(x_f, y, supports[k], first, int(np.ceil(p.window.anticipation_end)), last)
        for n, colour in zip(expression + windup, COLOURS + COLOURS[::-1], strict=False):
            line(ax, n, colour, span)
        ax.set_xlim(t[span.start], t[span.stop - 1])
        aborted = " (aborted)" if getattr(p, "aborted", None) is not None else ""
        ax.set_title(f"{_region(model, p.trigger.expression.component)} at {first / fps:.1f} s{aborted}", fontsize=8)
        ax.legend(loc="upper left", fontsize=6)
        ax.tick_params(labelsize=6)
    if model.settings.method == "refined":
        shading = "orange: the wind-up [o, a], then its release up to the key pose [a, t_p]"
    else:
        shading = "orange: anticipation [s, a), then the faster replay [a, e)"
    more = f" (the first {MAX_CLOSEUPS} up close)" if len(plans) > MAX_CLOSEUPS else ", each up close below"
    fig.suptitle(
        f"{len(plans)} anticipations ({model.settings.method} method) on ARKit weights: input (filtered, "
        f"dashed) vs stream output (solid){more}\n{shading}",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.6 / fig.get_figheight()))  # the two-line title above the axes
    fig.savefig(path)
    return path
