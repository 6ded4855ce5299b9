"""``python -m stream demo``, also what no command does: the main job on a bundled take.

Calibrates on the bundled sample (SPEC steps 1-8), replays it through the processor in real time and writes the
results into ``./stream-out/`` (`DEFAULT_OUT`); with ``--weights``, on the bundled blendshape take
(``stream.weight_demo``).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from offline.files import check_output_folder
from offline.options import SAMPLE_REFS, add_settings_arguments, choosing_overrides, sample_path, settings_from
from stream.commands import DEFAULT_LOOKAHEAD_S, Stop, default_lookahead, finish, replay_lookahead
from stream.outputs import write_run

DEFAULT_OUT = Path("stream-out")


def cmd_demo(args) -> int:
    from offline.formats import read_take, write_take
    from offline.pipeline import anticipate, learn

    plot_before_after: Callable[..., Path] | None
    try:
        from stream.figures.points import plot_before_after
    except ModuleNotFoundError:  # matplotlib is an extra: no picture without it
        plot_before_after = None
    from stream.replay import replay

    weights = args.weights
    refs = None if weights else SAMPLE_REFS  # weights are never stabilised (SPEC B1)
    settings = replace(settings_from(parser_defaults(), refs), **choosing_overrides(args))
    if args.lookahead is not None and args.lookahead < settings.filter.reach + 2:
        raise ValueError(
            f"the lookahead must be at least r_f + 2 = {settings.filter.reach + 2} frames, got {args.lookahead}"
        )
    out = Path(args.out_dir or (f"{DEFAULT_OUT}-weights" if weights else DEFAULT_OUT))
    check_output_folder(out)  # not a folder, or one where nothing can be written: refused before the run
    out.mkdir(parents=True, exist_ok=True)
    if weights:
        from stream import weight_demo

        take = read_take(weight_demo.weight_sample_path(), performer_left=args.performer_left)
        print(
            f"calibrating on the bundled blendshape take ({take.frames} frames x {take.points} ARKit channels at "
            f"{take.fps:g} fps, a Live Link Face CSV)"
        )
    else:
        take = read_take(sample_path(), performer_left=args.performer_left)
        print(
            f"calibrating on the bundled sample ({take.frames} frames x {take.points} markers at {take.fps:g} "
            f"fps, stabilised on {SAMPLE_REFS})"
        )
    model = learn(take, settings)
    model.save(out / "model.npz")
    why = ""
    if args.lookahead is None:
        args.lookahead = replay_lookahead(model.fps, model.settings.filter.reach)
        show = default_lookahead(model.fps, model.settings.filter.reach)
        why = (
            f": a replay's, which can wait; a show runs at the {DEFAULT_LOOKAHEAD_S:g} s default "
            f"(--lookahead {show}), which plans fewer"
        )
    print(f"  {model.components} components, {model.bank.size} expressions in the bank")
    print(
        f"replaying it {'as fast as possible' if args.fast else 'in real time'} with a lookahead of "
        f"{args.lookahead} frames ({1000 * args.lookahead / take.fps:.0f} ms{why})"
    )
    t0 = time.perf_counter()
    with Stop() as stop:  # Ctrl-C: the frames through so far are flushed, and written like a whole run's
        result = replay(model, take, args.lookahead, realtime=not args.fast, status=sys.stderr, should_stop=stop)
    print(f"  {len(result.plans)} anticipations planned in {time.perf_counter() - t0:.1f} s")
    through = len(result.positions)
    if through == take.frames:
        whole = len(anticipate(take, model).plans)
        if whole != len(result.plans):
            print(
                f"  (knowing the whole take, python -m offline plans {whole}: live, each rise is decided on the "
                f"{args.lookahead} frames ahead it sees and the rises before it, not on its end, so the two differ)"
            )
    if through < take.frames:
        print(f"  stopped: {through} of the take's {take.frames} frames went through; writing what they gave")
        # The input cut where the output ends, its layout (a whole CSV's rows) left for a fresh one.
        take = replace(take, positions=take.positions[:through], meta={})
    if weights:
        weight_demo.write_weight_recording(out, result, take)
        saved = write_run(
            argparse.Namespace(out=None, report=str(out / "report.json"), lookahead=args.lookahead), result, take, model
        )
        if weight_demo.plot(model, take, result, out / "before_after.png") is None:
            print("  (before_after.png skipped: matplotlib is not installed; pip install 'facial-anticipation[plots]')")
        else:
            animate(model, take, result, out / "before_after.gif")
        print(f"wrote {out}/: {', '.join(weight_demo.OUTPUTS)}")
        return finish(saved)
    write_take(out / "sample_anticipated.npz", result.positions, take.fps, take.names, take.units)
    demo = argparse.Namespace(out=str(out / "recording.npz"), report=str(out / "report.json"), lookahead=args.lookahead)
    saved = write_run(demo, result, take, model)
    if plot_before_after is not None:
        plot_before_after(model, take, result, out / "before_after.png")
        animate(model, take, result, out / "before_after.gif")
    else:
        print("  (before_after.png skipped: matplotlib is not installed; pip install 'facial-anticipation[plots]')")
    print(
        f"wrote {out}/: sample_anticipated.npz, recording.npz, report.json, model.npz, before_after.png, "
        "before_after.gif"
    )
    return finish(saved)


def animate(model, take, result, path: Path) -> Path:
    """``before_after.gif`` of a replay (`offline.figures.animation`): the filtered input and what left the
    stream, both stabilised, side by side."""
    import numpy as np

    from offline.analysis import analyse
    from offline.figures.animation import plan_windows, write_before_after_gif
    from offline.stabilize import stabilise

    analysis = analyse(take, model)
    out = np.asarray(result.positions)
    if analysis.motion is not None:
        out = stabilise(out, analysis.motion)
    return write_before_after_gif(path, model, analysis.filtered(), out, plan_windows([p for _, p in result.plans]))


def parser_defaults() -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_settings_arguments(p)
    return p.parse_args([])
