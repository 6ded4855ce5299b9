"""The settings and options both command lines share (``python -m offline``, ``python -m stream``, ``batch``).

Every option maps onto :class:`offline.settings.Settings`: the option groups of SPEC steps 1-12 and R1-R11
(`add_settings_arguments`, `add_choosing_arguments`), the Settings they give (`settings_from`,
`choosing_overrides`), a saved model with the options given in place of its own (`load_model`), the bundled sample,
and JSON written atomically (`write_json`).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
from dataclasses import replace
from importlib import resources
from pathlib import Path

from offline.errors import TakeError
from offline.filtering import KINDS, FilterSpec
from offline.graph.segments import Thresholds
from offline.pca import parse_neutral
from offline.regions import parse_region_gains, read_antagonists
from offline.settings import METHODS, Refinements, Settings

SAMPLE = "animface_cheeks_sample.npz"
SAMPLE_REFS = "ForeHead_M,ForeHead_L,ForeHead_R,NoseTop"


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


def add_take_budget(p: argparse.ArgumentParser) -> None:
    """``--max-take-mb``: the memory reading a take may take (`take_budget`)."""
    p.add_argument(
        "--max-take-mb",
        type=float,
        default=None,
        metavar="MB",
        help="the memory reading a take may take, in MB (a .npz's arrays as float64, a CSV's cells as text); a "
        "take that needs more is refused before it is read (default: 4 GiB, or half the free memory if less)",
    )


def take_budget(args: argparse.Namespace) -> int | None:
    """``--max-take-mb`` in bytes for `offline.formats.read_take`'s ``max_bytes``; None when not given."""
    mb = getattr(args, "max_take_mb", None)
    if mb is None:
        return None
    if not (math.isfinite(mb) and mb > 0):
        raise ValueError(f"--max-take-mb must be a positive number of MB, got {mb:g}")
    return int(mb * 1e6)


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
        "--gain",
        dest="region_gains",
        action="append",
        metavar="REGION=K",
        default=None,
        help="blendshape takes: a region's weights times K before anything else, at most 1 unless they were "
        "(more expressive: mouth=1.3; all=K for every region; repeat for more regions); kept in the model, so a "
        "live run applies it too",
    )
    g.add_argument(
        "--antagonists",
        metavar="FILE.json",
        default=None,
        help='blendshape takes: the antagonists of a region, {"mouth": [["mouthSmile", ...], ["mouthFrown", ...]]} '
        "by channel name prefix (null takes a region out), in place of the default table's (docs/methods.md, B1)",
    )
    g.add_argument(
        "--filter",
        choices=list(KINDS),
        default=fl.kind,
        help="multiresolution (Bruderlin-Williams, reach 2 frames), gaussian, binomial ([1 2 1]/4, reach 1: "
        "the live lookahead can be 3 frames, 100 ms at 30 fps), oneeuro (the One Euro filter, causal, reach 0: "
        "a live stream sees 2 frames further at the same lookahead) or none (default: %(default)s)",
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
        "--min-cutoff",
        type=float,
        default=fl.min_cutoff,
        metavar="HZ",
        help="oneeuro: the cutoff at rest, in Hz (lower: less jitter, more lag; default: %(default)s)",
    )
    g.add_argument(
        "--beta",
        type=float,
        default=fl.beta,
        help="oneeuro: how far the cutoff opens with speed, in Hz per motion range per second (higher: less lag "
        "in fast motion; default: %(default)s)",
    )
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
    "live_hold_s": ("--live-hold", "R3: the same where a live decision predicts (a lookahead under R1's rise)"),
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
    "knee_ratio": (
        "--knee-ratio",
        "S1: or the first frame after the half rise slower than this share of the rise's fastest (0: never)",
    ),
    "fast_rise_s": (
        "--fast-rise",
        "R1: a faster rise, down to this many seconds, is eligible when it holds (--min-rise or more: never)",
    ),
    "fast_hold_s": ("--fast-hold", "R1: seconds a fast rise stays above half of itself after its key pose"),
    "lead_s": ("--lead", "a fast rise's wind-up: seconds before its onset, at rest, at most"),
    "retime_min_s": (
        "--retime-min",
        "rises at least this many seconds long are re-timed; shorter ones wind up before their onset (0: always)",
    ),
    "predict_margin": (
        "--predict-margin",
        "live: a rise is decided on its first frames when its speed predicts this many times the trigger level",
    ),
    "confirm_share": (
        "--confirm-share",
        "live: a rise decided on its first frames is confirmed once it reaches this share of the trigger level",
    ),
    "abort_fade_s": ("--abort-fade", "live: seconds a wind-up whose rise stopped short fades into the input at least"),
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
        antagonists=read_antagonists(args.antagonists) if args.antagonists else None,
        region_gains=parse_region_gains(getattr(args, "region_gains", None)),
        max_gap_s=args.max_gap,
        filter=FilterSpec(
            kind=args.filter, gains=tuple(args.gains), sigma=args.sigma, min_cutoff=args.min_cutoff, beta=args.beta
        ),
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


def load_model(path: str, args: argparse.Namespace):
    """A saved model with the choosing and refined options given on the command line in place of its own; one
    that cannot run the method asked for is a TakeError naming the file."""
    from offline.model import Model
    from offline.refined import Planner

    model = Model.load(path)
    if model.settings.method == "refined" and model.bank.size and not _keeps_held(path):
        logging.getLogger("offline").warning(
            f"note: {path} was saved before models kept which calibration expressions hold: live, a fast rise is "
            "decided as it was then (calibrate again to decide one of a kind that holds on its first frames)"
        )
    chosen = choosing_overrides(args, model.settings)
    if chosen:
        model = replace(model, settings=replace(model.settings, **chosen))
    if model.settings.method == "refined":
        try:
            Planner.check_model(model)
        except ValueError as exc:
            raise TakeError(path, str(exc)) from None
    return model


def _keeps_held(path: str) -> bool:
    """Whether a model file (already read by `Model.load`) has its bank's ``held`` member."""
    import zipfile

    with zipfile.ZipFile(path) as z:
        return "bank_held.npy" in z.namelist()


def write_json(path: str | os.PathLike, data: dict) -> None:
    """Write JSON atomically (temporary file, then rename), with the permissions ``open()`` would give it."""
    from offline.formats.common import atomic_output

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp, open(tmp, "w") as fh:
        json.dump(data, fh, indent=1)
