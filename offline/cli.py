"""``python -m offline``: anticipation for a whole take, from the command line.

Every option maps onto :class:`offline.settings.Settings`; the CLI holds no logic of its own beyond reading,
writing and printing.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

from offline.errors import TakeError, missing_extra
from offline.logs import add_verbosity, program, setup_logging
from offline.options import (
    SAMPLE_REFS,
    add_performer_left,
    add_settings_arguments,
    add_take_budget,
    load_model,
    sample_path,
    settings_from,
    take_budget,
    write_json,
)
from offline.regions import is_weight_units

DEFAULT_OUT = Path("anticipation-out")


def parser() -> argparse.ArgumentParser:
    from offline.formats import described

    p = argparse.ArgumentParser(
        prog=program("offline", "anticipate-offline"),
        description="Insert anticipation before the expressions of a facial take "
        "(Choi, Kim, Lee: Anticipation for Facial Animation, CASA 2004).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="With no INPUT, runs on the bundled sample take and writes the output take, the report and "
        f"the plots into ./{DEFAULT_OUT}/.\nFormats: {described()}; the output format follows the output "
        "file's suffix (a take of blendshape weights: .csv in the Live Link Face layout of its input, or "
        ".npz).\nA shoot of takes at once, in parallel (Dask): python -m offline batch TAKES... -o OUTDIR "
        "(python -m offline batch --help).",
    )
    p.add_argument("input", nargs="?", metavar="INPUT", help="take to read (default: the bundled sample)")
    p.add_argument(
        "-o",
        "--output",
        metavar="OUTPUT",
        help="output take (.npz, .csv or .c3d; blendshape weights: .csv, Live Link Face, or .npz) "
        f"(default: none; for the sample {DEFAULT_OUT}/sample_anticipated.npz)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="let an output replace an input file (refused otherwise: -o take.csv over take.csv loses the capture)",
    )
    p.add_argument(
        "--report",
        metavar="REPORT.json",
        help=f"write the JSON report of the decisions (default: none; for the sample {DEFAULT_OUT}/report.json)",
    )
    p.add_argument(
        "--plots", metavar="DIR", help=f"write PNG plots into DIR (default: none; for the sample {DEFAULT_OUT}/plots)"
    )
    p.add_argument(
        "--frame",
        type=float,
        action="append",
        metavar="F",
        help="anticipate the expression at frame F (repeatable; default: every automatic trigger)",
    )
    p.add_argument(
        "--fps",
        type=float,
        default=None,
        help="frame rate; overrides the file's own (e.g. OpenFace's fake 1 ms timestamps) (default: from the file)",
    )
    add_performer_left(p)
    add_take_budget(p)
    p.add_argument(
        "--model",
        metavar="MODEL",
        help="a model saved by 'python -m stream calibrate' or "
        "--save-model: its bank is the candidate pool and the learning options are ignored "
        "(default: learn from INPUT itself)",
    )
    p.add_argument("--save-model", metavar="MODEL.npz", help="save the model learned from INPUT (default: none)")
    p.add_argument(
        "--rescale",
        action="store_true",
        help="with --model: convert the model's lengths to INPUT's units (mm, cm, m) when they differ "
        "(default: a take in other units is refused)",
    )
    p.add_argument(
        "--resample",
        action="store_true",
        help="with --model: bring the model to INPUT's frame rate when they differ by more than 1%% (default: refused)",
    )
    p.add_argument(
        "--horizon",
        type=int,
        default=None,
        metavar="L",
        help="decide as the live processor with lookahead L frames does (SPEC 17): the exact frames "
        "'python -m stream run --lookahead L' emits (default: infinite, the whole take known)",
    )
    p.add_argument(
        "--live",
        type=int,
        default=0,
        metavar="N",
        help="live additions to the bank: keep up to N confirmed expressions of the take per "
        "component and sign (default: %(default)s, off)",
    )
    add_verbosity(p)
    add_settings_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser().parse_args(argv)
    setup_logging(args.verbosity)
    from offline.files import Saved, check_not_inputs, check_output, check_output_folder, failure_line, save
    from offline.formats import described, format_for, read_take, take_kind, write_take
    from offline.pipeline import anticipate
    from offline.report import summary

    def say(text: str) -> None:
        if args.verbosity >= 0:
            print(text, file=sys.stderr, flush=True)

    demo = args.input is None
    path = str(sample_path()) if demo else args.input
    output, report_path, plots = args.output, args.report, args.plots
    if demo:
        output = output or str(DEFAULT_OUT / "sample_anticipated.npz")
        report_path = report_path or str(DEFAULT_OUT / "report.json")
        plots = plots or str(DEFAULT_OUT / "plots")
    written: list[Path] = []
    saved: list[Saved] = []
    try:
        settings = settings_from(args, SAMPLE_REFS if demo else None)
        for target, suffixes in ((output, (".npz", ".csv", ".c3d")), (args.save_model, (".npz",))):
            if target is not None and Path(target).suffix.lower() not in suffixes:
                suffix = Path(target).suffix.lower() or "(no suffix)"
                known = described(writing=True) if target == output else ", ".join(suffixes)
                raise TakeError(target, f"unknown output format {suffix!r}: use {known}")
        check_not_inputs(
            [("the output take", output), ("the model", args.save_model), ("the report", report_path)],
            [("the input take", path), ("the model read (--model)", args.model)],
            args.overwrite,
        )
        for target in (output, args.save_model, report_path):
            if target is not None:
                check_output(target)  # a folder, a FIFO, a read-only folder: refused before the take is read
        if plots is not None:
            check_output_folder(plots)
        if args.region_gains and args.model is not None:
            raise ValueError(
                "--gain is learned into a model: give it where the model is learned (calibrate, --save-model); "
                f"{args.model} applies its own"
            )
        if (args.rescale or args.resample) and args.model is None:
            raise ValueError("--rescale and --resample convert a model (--model) to the take")
        t0 = time.perf_counter()
        say(f"reading {path}")
        take = read_take(path, fps=args.fps, performer_left=args.performer_left, max_bytes=take_budget(args))
        if output is not None:
            format_for(output, writing=True, kind=take_kind(take))  # a take of weights to .c3d: refused now
        if take.fps > 240 and args.fps is None:
            say(
                f"warning: {path}: {take.fps:g} fps from the file's timestamps; pass --fps if that is wrong "
                "(every threshold in seconds depends on it)"
            )
        unit = "channels" if is_weight_units(take.units) else "points"
        say(f"analysing {take.frames} frames x {take.points} {unit} at {take.fps:g} fps")
        model = None
        if args.model is not None:
            model = load_model(args.model, args)
        # Without plots (they read the filtered take) the take's own memory is worked in: one copy of it, not three.
        result = anticipate(
            take,
            model,
            frames=args.frame,
            settings=None if model else settings,
            horizon=args.horizon,
            live=args.live,
            rescale=args.rescale,
            resample=args.resample,
            consume=plots is None,
        )
        say(f"analysed in {time.perf_counter() - t0:.2f} s")
        # Every output is written to a temporary file and renamed; one that cannot be written where asked goes to a
        # fallback (offline.files.save), named in one line at the end (exit status 1): nothing computed is lost.
        outputs = (
            ("the take", output, _in_folder(lambda p: write_take(p, replace(take, positions=result.positions)))),
            ("the model", args.save_model, _in_folder(result.model.save)),
            ("the report", report_path, lambda p: write_json(p, result.report)),
        )
        for what, target, write in outputs:
            if target is not None:
                saved.append(save(what, target, write))
                if saved[-1].wrote is not None:
                    written.append(Path(saved[-1].wrote))
                if not saved[-1].failed:
                    say(f"wrote {target}")
        if plots is not None:
            from offline.figures.run import write_plots

            files = write_plots(result, take, plots)
            written += files
            say(f"wrote {len(files)} files (PNG plots and a README.txt) into {plots}")
    except ModuleNotFoundError as exc:
        for f in written:
            f.unlink(missing_ok=True)
        line = missing_extra(exc)
        if line is None:
            raise
        print(f"python -m offline: error: {line}", file=sys.stderr)
        return 2
    except (TakeError, ValueError, OSError) as exc:
        if isinstance(exc, OSError) and not isinstance(exc, TakeError):
            where = exc.filename if exc.filename else "output"
            exc = TakeError(str(where), exc.strerror or str(exc))
        if saved:  # the plots failed after the outputs were written: they stay, as the line says
            line = failure_line(saved)
            print(f"python -m offline: error: {exc}" + (f"; {line}" if line else ""), file=sys.stderr)
            return 1
        for f in written:
            f.unlink(missing_ok=True)
        print(f"python -m offline: error: {exc}", file=sys.stderr)
        return 2
    if args.verbosity >= 0:
        print(summary(result.report))
        if output is None and report_path is None and plots is None:
            print("(nothing written: pass -o OUTPUT, --report or --plots)")
    line = failure_line(saved)
    if line is not None:
        print(f"python -m offline: error: {line}", file=sys.stderr)
        return 1
    return 0


def _in_folder(write):
    """`write` of a path whose folder is made first."""

    def made(path: str) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        write(path)

    return made
