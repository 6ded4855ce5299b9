"""Figures of one run as PNG files: the paper's Figures 1, 3, 5c and 9-10, and a whole-take overview.

>>> paths = write_plots(result, take, "out/plots")     # components, graphs, overview, targets, filmstrips

:func:`write_plots` picks the figures of a run and says in a ``README.txt`` what each shows; the figures are
drawn by :mod:`offline.figures.faces` (the face: components, filmstrips), :mod:`offline.figures.graphs` (the graphs
``G_c``: graphs, targets, overview) and, for a blendshape run, :mod:`offline.figures.weights`, with the colours
and a target's marks of :mod:`offline.figures.common`.

Everything is drawn with matplotlib's object API (``Figure`` + ``FigureCanvasAgg``): no pyplot, no window,
no global backend switch, and every figure is released after it is saved. matplotlib is an extra: without it,
importing this module raises ``ModuleNotFoundError`` for ``matplotlib``.
"""

from __future__ import annotations

import os
from pathlib import Path

from offline.figures.animation import SLOW, plan_windows, write_before_after_gif
from offline.figures.common import (
    report_fps,
    report_method,
    report_targets,
    skipped_note,
    target_marks,
)
from offline.figures.faces import plot_components, plot_filmstrip
from offline.figures.graphs import (
    MAX_GRAPHS,
    MAX_OVERVIEW,
    output_graphs,
    plot_graphs,
    plot_overview,
    plot_target,
    stable_output,
)
from offline.figures.weights import plot_channels, plot_regions
from offline.pipeline import Result
from offline.take import Take

MAX_FILMSTRIPS = 12  # filmstrips written per run (the largest targets): each is a costly grid of faces


def _take_name(result: Result, take: Take) -> str:
    source = take.source or result.report.get("source")
    return Path(str(source)).name if source else "a take"


def filmstrip_targets(result: Result) -> list[int]:
    """The targets that get a filmstrip: the :data:`MAX_FILMSTRIPS` largest, in target order.

    A target's size is its trigger's rise ``|G_c(t_i) - G_c(o)|`` times the points of ``c`` (R10's ``m``),
    so the main actions are drawn first; ties go to the earlier target.
    """
    targets = report_targets(result)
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
            f"result positions must have the take's shape {take.positions.shape}, got {result.positions.shape}"
        )
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    stable = stable_output(result)
    after = output_graphs(result, stable)
    targets = report_targets(result)
    name = _take_name(result, take)
    weights = result.model.upper is not None  # a blendshape run: channels, not a face (offline.figures.weights)
    written = [
        plot_regions(result.model, out / "regions.png")
        if weights
        else plot_components(result.model, out / "components.png"),
        plot_graphs(result, out / "graphs.png"),
        plot_overview(result, after, name, out / "overview.png"),
    ]
    written.append(
        write_before_after_gif(
            out / "before_after.gif", result.model, result.analysis.filtered(), stable, plan_windows(result.plans)
        )
    )
    films = set(filmstrip_targets(result))
    for i in range(len(targets)):
        written.append(plot_target(result, i, after, out / f"target_{i:02d}.png"))
        if weights:
            written.append(plot_channels(result, i, out / f"channels_{i:02d}.png"))
        elif i in films:
            written.append(plot_filmstrip(result, i, take, out / f"filmstrip_{i:02d}.png"))
    window = "[o, t_i]" if report_method(result) == "refined" else "[s, e)"
    lines = [
        f"Figures of {name} ({report_method(result)} method): {take.frames} frames at {report_fps(result):g} fps, "
        f"{result.model.components} components, {len(targets)} targets, {skipped_note(result.report)}.",
        "components.png: components on the neutral face, an arrow per moving point (paper Fig. 1).",
        "graphs.png: animation graphs with neutral band, segment boundaries and expression peaks (Fig. 3).",
        f"overview.png: the whole take, one row per trigger component (the most used first, at most {MAX_OVERVIEW}):",
        f"  G before (grey) and after (coloured), every target's window {window} shaded, its anticipation",
        "  [o, a] darker, a marker on the output at the key pose t_i labelled with the target's id.",
        "target_NN.png: one per target: the trigger's graph before/after over the window and 0.5 s each side,",
        "  with the onset o, the anticipation end a and the key pose t_i (Fig. 5c); below, the other",
        "  participating components relative to their amplitude A_c.",
        "filmstrip_NN.png: the face across the window, original above, anticipated below (Figs. 9-10).",
        "before_after.gif: the face before and after side by side, played at the take's pace and slowed "
        f"{SLOW:g} times around each anticipation (points: the stabilised front view; weights: a drawn face).",
    ]
    if weights:
        lines[1] = "regions.png: each component's region axis u over its channels (B1); signs show the antagonists."
        lines[-1] = (
            "channels_NN.png: the channels a target moves, before (dashed) and after (solid), in weight "
            "units, over its window and 0.5 s each side."
        )
        films = set(range(len(targets)))
    if result.model.components > MAX_GRAPHS:
        lines.append(f"graphs.png shows the {MAX_GRAPHS} strongest of {result.model.components} components.")
    if len(films) < len(targets):
        listed = ", ".join(f"{i:02d}" for i in sorted(films)) or "none"
        lines.append(
            f"Filmstrips for the {len(films)} largest of {len(targets)} targets only (each is costly to "
            f"draw; size = the trigger's rise times its points): {listed}."
        )
    readme = out / "README.txt"
    readme.write_text("\n".join(lines) + "\n")
    written.append(readme)
    return written
