"""``python -m offline``: anticipation for a whole take, from the command line.

Every option maps onto :class:`offline.settings.Settings`; the CLI holds no logic of its own beyond reading,
writing and printing.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from importlib import resources
from pathlib import Path

from offline.errors import TakeError, missing_extra
from offline.filtering import FilterSpec
from offline.graph import Thresholds
from offline.logs import add_verbosity, setup_logging
from offline.pca import parse_neutral
from offline.regions import is_weight_units
from offline.settings import METHODS, Refinements, Settings

SAMPLE = "animface_cheeks_sample.npz"
SAMPLE_REFS = "ForeHead_M,ForeHead_L,ForeHead_R,NoseTop"
DEFAULT_OUT = Path("anticipation-out")


def sample_path() -> Path:
    """The bundled sample take (a trimmed real AnimFace capture, CC BY-SA 4.0)."""
    return Path(str(resources.files("offline") / "data" / SAMPLE))


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def add_performer_left(p: argparse.ArgumentParser) -> None:
    """``--performer-left``: which Live Link Face CSV header layout's Left is the performer's left."""
    from offline.formats import PERFORMER_LEFT

    p.add_argument(
        "--performer-left",
        choices=PERFORMER_LEFT,
        default=None,
        help="for a Live Link Face CSV: which header layout's Left is the performer's left, the newer "
        "UpperCamelCase one (EyeBlinkLeft, ...) or the older lowerCamelCase one (eyeBlinkLeft, "
        "...); the other layout's Left and Right are swapped (default: upper_camel)",
    )


def add_settings_arguments(p: argparse.ArgumentParser) -> None:
    """The options of SPEC steps 1-12 (shared with ``python -m stream calibrate``)."""
    d, th, fl = Settings(), Thresholds(), FilterSpec()
    g = p.add_argument_group("learning (SPEC steps 1-8)")
    g.add_argument(
        "--stabilize",
        metavar="REFS",
        default=None,
        help="reference points for rigid stabilisation, names or indices, comma-separated "
        f"(default: none; for the bundled sample {SAMPLE_REFS})",
    )
    g.add_argument(
        "--neutral",
        type=_neutral,
        default=0,
        help="neutral pose: a frame, a range A:B (mean), or 'median' (default: %(default)s)",
    )
    g.add_argument(
        "--filter",
        choices=["mrf", "gaussian", "none"],
        default=fl.kind,
        help="multiresolution (Bruderlin-Williams), gaussian or none (default: %(default)s)",
    )
    g.add_argument(
        "--gains",
        type=_floats,
        default=fl.gains,
        metavar="G0,G1,...",
        help="mrf band gains (default: %(default)s = one pass of [1 4 6 4 1]/16)",
    )
    g.add_argument("--sigma", type=float, default=fl.sigma, help="gaussian sigma in frames (default: %(default)s)")
    g.add_argument(
        "--static-ratio",
        type=float,
        default=d.static_ratio,
        help="a point is static when m_n <= this * max m (default: %(default)s)",
    )
    g.add_argument(
        "--theta",
        type=float,
        default=d.theta,
        metavar="DEG",
        help="largest angle between axes of one component, degrees (default: %(default)s)",
    )
    g.add_argument(
        "--linkage",
        choices=["seed", "chain"],
        default=d.linkage,
        help="compare with the seed's axis or the neighbour's (default: %(default)s)",
    )
    g.add_argument(
        "--connectivity",
        choices=["any", "mesh", "knn"],
        default=d.connectivity,
        help="which points may join a component (default: %(default)s)",
    )
    g.add_argument("--knn", type=int, default=d.knn, help="k for --connectivity knn (default: %(default)s)")
    g.add_argument(
        "--neutral-band",
        type=float,
        default=th.neutral_band,
        help="neutral band as a share of A_c; 0 is the paper's zero axis (default: %(default)s)",
    )
    g.add_argument(
        "--max-expression",
        type=float,
        default=th.max_expression_s,
        metavar="SECONDS",
        help="cap on an expression's duration in decisions (default: %(default)s)",
    )
    g.add_argument(
        "--amp-ratio",
        type=float,
        default=th.amp_ratio,
        help="an expression peaks at least this * A_c (default: %(default)s)",
    )
    g.add_argument(
        "--min-frames",
        type=float,
        default=th.min_frames,
        help="an expression lasts at least this many frames (default: %(default)s)",
    )
    g.add_argument(
        "--trigger-ratio",
        type=float,
        default=th.trigger_ratio,
        help="automatic targets peak at least this * A_c (default: %(default)s)",
    )
    g.add_argument(
        "--max-gap",
        type=float,
        default=d.max_gap_s,
        metavar="SECONDS",
        help="longest gap of missing samples filled by interpolation (default: %(default)s)",
    )
    add_choosing_arguments(p)


def add_choosing_arguments(p: argparse.ArgumentParser) -> None:
    """The options of SPEC steps 9-12 and of the refined method (with a model, they replace the model's)."""
    d = Settings()
    c = p.add_argument_group("choosing and blending (SPEC steps 9-12; with --model they replace the model's)")
    c.add_argument(
        "--select",
        choices=["vote", "max"],
        default=None,
        help=f"Eq. 3 (vote) or Eq. 2 (max) across components (default: {d.select})",
    )
    c.add_argument(
        "--vote-weight",
        choices=["difference", "literal"],
        default=None,
        help=f"Eq. 3 weight |G(t_i) - G(t_j)| or the paper's printed ||G(t_i)| - |G(t_j)|| (default: {d.vote_weight})",
    )
    c.add_argument("--w1", type=float, default=None, help=f"Eq. 1 amplitude weight (default: {d.w1:g})")
    c.add_argument("--w2", type=float, default=None, help=f"Eq. 1 duration weight (default: {d.w2:g})")
    c.add_argument(
        "--eps",
        type=float,
        default=None,
        metavar="SECONDS",
        help=f"Eq. 3 window: candidates closer than this vote together (default: {d.eps_s:g})",
    )
    c.add_argument(
        "--ratio",
        type=float,
        default=None,
        help="anticipation's share of the expression's time and amplitude (default: 1/3)",
    )
    c.add_argument(
        "--max-gain", type=float, default=None, help=f"upper bound on the blend gain alpha (default: {d.max_gain:g})"
    )
    c.add_argument(
        "--method",
        choices=list(METHODS),
        default=None,
        help="refined: anticipation that moves against the expression, where the expression is, and "
        "lands the peak on time; paper: SPEC 9-12 as the paper writes them "
        f"(default: {d.method})",
    )
    r = p.add_argument_group("refined method (README, 'The refined method'; with --model they replace the model's)")
    rd = Refinements()
    for name, (flag, help_text) in REFINED_OPTIONS.items():
        r.add_argument(
            flag,
            type=type(getattr(rd, name)),
            default=None,
            dest=name,
            help=f"{help_text} (default: {getattr(rd, name):g})",
        )


REFINED_OPTIONS = {
    "min_trigger_points": ("--min-trigger-points", "R1: an expression's component has at least this many points"),
    "min_rise_s": ("--min-rise", "R1: seconds an expression's rise lasts at least (blinks and twitches are shorter)"),
    "min_size_ratio": (
        "--min-size",
        "R1: a trigger's size (rise times points) is at least this share of the calibration take's largest",
    ),
    "onset_speed": (
        "--onset-speed",
        "R2: the onset is the latest frame before the start moving slower than this share of the rise's fastest",
    ),
    "onset_max_s": ("--onset-max", "R2: seconds the onset lies before the start at most"),
    "max_anticipation_s": ("--max-anticipation", "R3: seconds the wind-up lasts at most"),
    "hold_s": ("--hold", "R3: seconds after a peak before the next wind-up may start"),
    "falloff": (
        "--falloff",
        "R5: radius of the anticipation's falloff around the expression, in median point "
        "spacings (0: only the expression's components)",
    ),
    "late_fraction": (
        "--late-fraction",
        "R8: a live decision is too late when the rise has covered more than this share",
    ),
    "moving_ratio": (
        "--moving-ratio",
        "R10: a participant moves at the onset when faster than this share of its fastest",
    ),
    "peak_fraction": ("--peak-fraction", "R10: the key pose is the first frame reaching this share of the peak"),
    "hump_fraction": (
        "--hump-fraction",
        "R10: or an earlier arrival at this share of the peak that then falls back (1: never)",
    ),
    "hump_drop": ("--hump-drop", "R10: by at least this share of its own value"),
}

CHOOSING = {
    "select": "select",
    "vote_weight": "vote_weight",
    "w1": "w1",
    "w2": "w2",
    "eps": "eps_s",
    "ratio": "ratio",
    "max_gain": "max_gain",
    "method": "method",
}


def choosing_overrides(args: argparse.Namespace, base: Settings | None = None) -> dict:
    """The choosing and blending options given on the command line, as Settings fields (``refined`` replaces
    the given thresholds of ``base``'s)."""
    out = {field: getattr(args, name) for name, field in CHOOSING.items() if getattr(args, name) is not None}
    refined = {name: getattr(args, name) for name in REFINED_OPTIONS if getattr(args, name, None) is not None}
    if refined:
        out["refined"] = replace((base or Settings()).refined, **refined)
    return out


def _neutral(text: str):
    try:
        return parse_neutral(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a frame, a range A:B or 'median', got {text!r}") from None


def settings_from(args: argparse.Namespace, default_refs: str | None = None) -> Settings:
    refs = args.stabilize if args.stabilize is not None else default_refs
    stabilize = tuple(r.strip() for r in refs.split(",") if r.strip()) if refs else ()
    d = Settings()
    chosen = choosing_overrides(args)
    return Settings(
        stabilize=stabilize,
        neutral=args.neutral,
        max_gap_s=args.max_gap,
        filter=FilterSpec(kind=args.filter, gains=tuple(args.gains), sigma=args.sigma),
        static_ratio=args.static_ratio,
        theta=args.theta,
        linkage=args.linkage,
        connectivity=args.connectivity,
        knn=args.knn,
        thresholds=Thresholds(
            neutral_band=args.neutral_band,
            max_expression_s=args.max_expression,
            amp_ratio=args.amp_ratio,
            min_frames=args.min_frames,
            trigger_ratio=args.trigger_ratio,
        ),
        select=chosen.get("select", d.select),
        vote_weight=chosen.get("vote_weight", d.vote_weight),
        w1=chosen.get("w1", d.w1),
        w2=chosen.get("w2", d.w2),
        eps_s=chosen.get("eps_s", d.eps_s),
        ratio=chosen.get("ratio", d.ratio),
        max_gain=chosen.get("max_gain", d.max_gain),
        method=chosen.get("method", d.method),
        refined=chosen.get("refined", d.refined),
    )


def parser() -> argparse.ArgumentParser:
    from offline.formats import described

    p = argparse.ArgumentParser(
        prog="python -m offline",
        description="Insert anticipation before the expressions of a facial take "
        "(Choi, Kim, Lee: Anticipation for Facial Animation, CASA 2004).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="With no INPUT, runs on the bundled sample take and writes the output take, the report and "
        f"the plots into ./{DEFAULT_OUT}/.\nFormats: {described()}; the output format follows the output "
        "file's suffix (a take of blendshape weights: .csv in the Live Link Face layout of its input, or "
        ".npz).",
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
        "--report",
        metavar="REPORT.json",
        help=f"write the JSON report (SPEC step 13) (default: none; for the sample {DEFAULT_OUT}/report.json)",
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


def load_model(path: str, args: argparse.Namespace):
    """A saved model with the choosing and refined options given on the command line in place of its own; one
    that cannot run the method asked for is a TakeError naming the file."""
    from offline.model import Model
    from offline.refined import Planner

    model = Model.load(path)
    chosen = choosing_overrides(args, model.settings)
    if chosen:
        model = replace(model, settings=replace(model.settings, **chosen))
    if model.settings.method == "refined":
        try:
            Planner.check_model(model)
        except ValueError as exc:
            raise TakeError(path, str(exc)) from None
    return model


def write_json(path: str | os.PathLike, data: dict) -> None:
    """Write JSON atomically (temporary file, then rename), with the permissions ``open()`` would give it."""
    from offline.formats.common import atomic_output

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp, open(tmp, "w") as fh:
        json.dump(data, fh, indent=1)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["batch"]:  # many takes on a Dask cluster (offline.batch), also as anticipate-offline batch
        from offline.batch import main as batch

        return batch(argv[1:])
    args = parser().parse_args(argv)
    setup_logging(args.verbosity)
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
    try:
        settings = settings_from(args, SAMPLE_REFS if demo else None)
        for target in (output, args.save_model, report_path):
            if target is not None and Path(target).is_dir():
                raise TakeError(target, "is a folder, not a file")
        for target, suffixes in ((output, (".npz", ".csv", ".c3d")), (args.save_model, (".npz",))):
            if target is not None and Path(target).suffix.lower() not in suffixes:
                suffix = Path(target).suffix.lower() or "(no suffix)"
                known = described(writing=True) if target == output else ", ".join(suffixes)
                raise TakeError(target, f"unknown output format {suffix!r}: use {known}")
        if (args.rescale or args.resample) and args.model is None:
            raise ValueError("--rescale and --resample convert a model (--model) to the take")
        t0 = time.perf_counter()
        say(f"reading {path}")
        take = read_take(path, fps=args.fps, performer_left=args.performer_left)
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
        # Every output is written to a temporary file and renamed; if one fails, the others of this run go too.
        if output is not None:
            Path(output).parent.mkdir(parents=True, exist_ok=True)
            write_take(output, replace(take, positions=result.positions))  # a take of weights: its CSV layout
            written.append(Path(output))
            say(f"wrote {output}")
        if args.save_model is not None:
            result.model.save(args.save_model)
            written.append(Path(args.save_model))
            say(f"wrote {args.save_model}")
        if report_path is not None:
            write_json(report_path, result.report)
            written.append(Path(report_path))
            say(f"wrote {report_path}")
        if plots is not None:
            from offline.plots import write_plots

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
        for f in written:
            f.unlink(missing_ok=True)
        if isinstance(exc, OSError) and not isinstance(exc, TakeError):
            where = exc.filename if exc.filename else "output"
            exc = TakeError(str(where), exc.strerror or str(exc))
        print(f"python -m offline: error: {exc}", file=sys.stderr)
        return 2
    if args.verbosity >= 0:
        print(summary(result.report))
        if output is None and report_path is None and plots is None:
            print("(nothing written: pass -o OUTPUT, --report or --plots)")
    return 0
