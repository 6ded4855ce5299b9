"""Quality against latency (SPEC 18): what the live stream loses, at each lookahead, against offline.

For each lookahead ``L`` the take is pushed through the real ``stream.Processor`` one frame at a time and
compared with the reference, ``offline.anticipate(take, model)`` with an infinite horizon (the paper's
algorithm on the whole take):

- triggered: the share of the reference's targets whose trigger start the stream also plans (starts within
  1e-6 frames);
- same source: the share of the reference's targets that the stream plans with a source frame ``t_a`` within
  ``eps = eps_s * fps`` frames of the reference's;
- relative RMS: the RMS difference of the output frames from the reference output (over all frames, points
  and coordinates), divided by the take's RMS motion: the RMS of ``X_f - mean_t X_f``, the filtered input
  take as the model sees it (stabilised), so that head motion does not dilute the figure.

``inf`` runs the stream with ``L = T`` (every decision at close, knowing the whole take): it must match the
reference exactly, which checks the measurement itself.

Run from the repository root (as a module: it imports ``tools.common``)::

    python -m tools.latency_quality                                 # the bundled sample
    python -m tools.latency_quality TAKE --stabilize A,B,C --plot q.png --json q.json
    python -m tools.latency_quality TAKE --model MODEL.npz --lookaheads 6,12,30,60,inf
    python -m tools.latency_quality --filter binomial --lookaheads 3,4,6,inf     # reach 1: 3 frames run
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from offline.errors import TakeError
from offline.filtering import KINDS, FilterSpec
from offline.model import Model
from offline.model_fit import check_fits
from offline.options import SAMPLE_REFS, sample_path
from offline.pipeline import Result, anticipate, learn
from offline.planning import Plan
from offline.refined import RefinedPlan
from offline.take import Take
from stream.replay import replay
from tools.common import add_common_arguments, parse_refs, tool_parser, write_json

START_TOL = 1e-6  # frames: a stream plan triggers a reference target when their starts are this close
DEFAULT_LOOKAHEADS = "6,12,30,60,inf"
INF_WORDS = ("inf", "infinite", "none")


def parse_lookaheads(text: str) -> list[int | None]:
    """``"6,12,inf"`` -> ``[6, 12, None]`` (None: infinite)."""
    out: list[int | None] = []
    for item in text.split(","):
        item = item.strip().lower()
        if not item:
            continue
        if item in INF_WORDS:
            out.append(None)
        elif item.isdigit() and int(item) > 0:
            out.append(int(item))
        else:
            raise argparse.ArgumentTypeError(f"a lookahead is a positive number of frames or 'inf', got {item!r}")
    if not out:
        raise argparse.ArgumentTypeError(f"no lookaheads in {text!r}")
    return out


@dataclass
class Row:
    """The figures of one lookahead (``lookahead`` None: infinite, run as ``stream_lookahead = T``)."""

    lookahead: int | None
    lookahead_ms: float | None
    stream_lookahead: int
    plans: int
    targets: int
    triggered: int
    same_source: int
    extra: int  # stream plans whose start is no reference target's
    share_triggered: float | None
    share_same_source: float | None
    rms: float
    rms_relative: float
    missed: list[float] = field(default_factory=list)  # reference starts the stream does not plan
    moved: list[float] = field(default_factory=list)  # reference starts planned with another source


@dataclass
class Quality:
    """Every lookahead's row, with what they were measured against."""

    rows: list[Row]
    reference_targets: int
    eps_frames: float
    motion_rms: float
    none_relative: float  # relative RMS of no anticipation at all (X_f itself) against the reference
    fps: float
    frames: int
    points: int


def motion_rms(x: np.ndarray) -> float:
    """RMS over frames, points and coordinates of ``x - mean_t x`` for ``x`` (T, N, 3)."""
    return float(np.sqrt(np.mean((x - x.mean(axis=0)) ** 2)))


def rms_difference(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of ``a - b`` over the samples finite in both (points passed through may carry missing samples)."""
    d = a - b
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d**2))) if d.size else float("nan")


def match(reference: list[Plan], stream: list[Plan], eps: float) -> tuple[list[float], list[float], int]:
    """Reference targets the stream misses, those it plans with another source (``|t_a - t_a'| > eps``), and
    the count of stream plans that start at no reference target."""
    # The paper's targets are their triggers' segments (whose start every horizon sees the same). The refined
    # method's target is the action's rise: a live decision may see the same action first on another of the
    # components that move in it (the jaw before the lips), so a rise [o, t_p] the stream also anticipates
    # (a stream window that overlaps it) counts, whichever component triggered it. The rise, not the reference's
    # window: a window released before its key pose (a lead released by the half rise) is not the whole rise.
    starts = np.array([p.trigger.expression.start for p in stream])
    spans = np.array([(p.window.start, p.window.end) for p in stream]).reshape(-1, 2)
    missed, moved = [], []
    used = np.zeros(len(stream), dtype=bool)

    def same(a: float | None, b: float | None) -> bool:  # None: the counter-pose
        return (a is None and b is None) or (a is not None and b is not None and abs(a - b) <= eps)

    for ref in reference:
        start = ref.trigger.expression.start
        if isinstance(ref, RefinedPlan):
            lo, hi = ref.window.start, max(ref.window.end, math.floor(ref.rise.peak) + 1.0)
            hit = np.flatnonzero((spans[:, 0] < hi) & (spans[:, 1] > lo))
        else:
            hit = np.flatnonzero(np.abs(starts - start) <= START_TOL) if starts.size else np.empty(0, int)
        if hit.size == 0:
            missed.append(float(start))
            continue
        used[hit] = True
        if not any(same(stream[i].source_frame, ref.source_frame) for i in hit):
            moved.append(float(start))
    return missed, moved, int((~used).sum())


def measure(take: Take, model: Model, lookaheads: list[int | None], live: int = 0) -> tuple[Quality, Result]:
    """Run the stream at every lookahead and compare it with offline at an infinite horizon.

    Parameters
    ----------
    take : Take, fitting ``model``
    lookaheads : frames, None for infinite; each at least ``r_f + 2``
    live : live additions to the bank, for the stream and the reference alike

    Returns
    -------
    Quality, and the reference Result.
    """
    check_fits(take, model)
    least = model.settings.filter.reach + 2
    short = [lk for lk in lookaheads if lk is not None and lk < least]
    if short:
        raise ValueError(f"lookaheads must be at least r_f + 2 = {least} frames, got {short}")
    reference = anticipate(take, model, live=live)
    eps = model.settings.eps_s * take.fps
    scale = motion_rms(reference.analysis.x_f)
    # No explicit targets: the filtered take mapped back, what a stream that never anticipates would emit.
    plain = anticipate(take, model, frames=[]).positions
    none_rms = rms_difference(plain, reference.positions)
    del plain
    n_ref = len(reference.plans)
    rows = []
    for lk in lookaheads:
        run_l = max(take.frames, least) if lk is None else lk
        out = replay(model, take, run_l, live=live)
        plans = [p for _, p in out.plans]
        missed, moved, extra = match(reference.plans, plans, eps)
        triggered = n_ref - len(missed)
        same = triggered - len(moved)
        rms = rms_difference(out.positions, reference.positions)
        rows.append(
            Row(
                lookahead=lk,
                lookahead_ms=None if lk is None else 1000.0 * lk / take.fps,
                stream_lookahead=run_l,
                plans=len(plans),
                targets=n_ref,
                triggered=triggered,
                same_source=same,
                extra=extra,
                share_triggered=triggered / n_ref if n_ref else None,
                share_same_source=same / n_ref if n_ref else None,
                rms=rms,
                rms_relative=rms / scale if scale > 0 else float("nan"),
                missed=missed,
                moved=moved,
            )
        )
    none_relative = none_rms / scale if scale > 0 else float("nan")
    return Quality(rows, n_ref, eps, scale, none_relative, take.fps, take.frames, take.points), reference


# --- output ----------------------------------------------------------------------------------------


def _share(count: int, total: int) -> str:
    return f"{count}/{total} ({100.0 * count / total:.0f}%)" if total else "n/a"


def format_table(q: Quality, title: str = "") -> str:
    """A markdown table, one row per lookahead, ready to paste into a README."""
    head = (
        "lookahead (frames)",
        "lookahead (ms)",
        "stream plans",
        "targets triggered",
        f"same source (<= {q.eps_frames:g} frames)",
        "RMS diff / RMS motion of X_f",
    )
    body = []
    for r in q.rows:
        body.append(
            (
                "inf" if r.lookahead is None else str(r.lookahead),
                "inf" if r.lookahead_ms is None else f"{r.lookahead_ms:.0f}",
                f"{r.plans}" + (f" ({r.extra} extra)" if r.extra else ""),
                _share(r.triggered, r.targets),
                _share(r.same_source, r.targets),
                f"{r.rms_relative:.4f}",
            )
        )
    widths = [max(len(line[i]) for line in [head, *body]) for i in range(len(head))]
    lines = [
        "| "
        + " | ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(line, widths, strict=True)))
        + " |"
        for line in [head, *body]
    ]
    lines.insert(
        1,
        "|" + "|".join(("-" * (w + 2)) if i == 0 else ("-" * (w + 1) + ":") for i, w in enumerate(widths)) + "|",
    )
    notes = (
        f"Reference: offline, infinite horizon, {q.reference_targets} targets; inf runs the stream with "
        f"L = T. Triggered: the stream plans the reference trigger's start (within {START_TOL:g} frames); "
        f"same source: and its source frame t_a lies within eps = {q.eps_frames:g} frames; RMS motion: the "
        f"filtered input X_f (stabilised) about its time mean, {q.motion_rms:.4g} over {q.frames} frames x "
        f"{q.points} points at {q.fps:g} fps. No anticipation at all would score {q.none_relative:.4f}."
    )
    return (f"{title}\n\n" if title else "") + "\n".join(lines) + "\n\n" + notes


def plot_quality(q: Quality, path: str | Path, title: str = "") -> Path:
    """Write a PNG: shares triggered and same-source (left axis) and relative RMS (right) against the
    lookahead in ms; the infinite lookahead sits at the right edge."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    finite = [r.lookahead_ms for r in q.rows if r.lookahead_ms is not None]
    right = max(finite) if finite else 1000.0
    x_inf = 1.25 * right if finite else right
    xs = np.array([x_inf if r.lookahead_ms is None else r.lookahead_ms for r in q.rows])
    order = np.argsort(xs, kind="stable")
    xs = xs[order]
    rows = [q.rows[i] for i in order]

    def values(name: str) -> np.ndarray:
        return np.array([np.nan if getattr(r, name) is None else getattr(r, name) for r in rows], dtype=float)

    fig = Figure(figsize=(7.5, 4.2), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    fin = xs != x_inf  # finite lookaheads are joined; the infinite one stands apart
    ax.plot(xs[fin], values("share_triggered")[fin], "o-", color="tab:blue", label="targets triggered")
    ax.plot(xs[fin], values("share_same_source")[fin], "s--", color="tab:green", label="same source (within eps)")
    ax.plot(xs[~fin], values("share_triggered")[~fin], "o", color="tab:blue")
    ax.plot(xs[~fin], values("share_same_source")[~fin], "s", color="tab:green")
    ax.set_ylim(-0.02, 1.05)
    ax.set_ylabel("share of the reference's targets")
    ax.set_xlabel("lookahead (ms)")
    rms_ax = ax.twinx()
    rms_ax.plot(xs[fin], values("rms_relative")[fin], "^-", color="tab:red", label="RMS diff / RMS motion")
    rms_ax.plot(xs[~fin], values("rms_relative")[~fin], "^", color="tab:red")
    rms_ax.axhline(q.none_relative, color="tab:red", ls=":", lw=1.0, label="RMS diff of no anticipation")
    rms_ax.set_ylabel("RMS difference / RMS motion", color="tab:red")
    top = np.nanmax(np.append(values("rms_relative"), q.none_relative))
    top = top if np.isfinite(top) and top > 0 else 1.0
    rms_ax.set_ylim(-0.02 * top, 1.05 * top)  # a zero (the infinite lookahead) stays visible
    ticks = [x for x in xs if x != x_inf] + ([x_inf] if any(r.lookahead is None for r in rows) else [])
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{t:.0f}" if t != x_inf else "inf" for t in ticks])
    lines = [line for line in ax.get_lines() + rms_ax.get_lines() if not line.get_label().startswith("_")]
    ax.legend(lines, [line.get_label() for line in lines], loc="center right", fontsize=8)
    ax.grid(True, color="0.9")
    fig.suptitle(title or "quality against latency", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    return path


def save_json(path: str | Path, q: Quality, meta: dict) -> None:
    data = {
        **meta,
        "fps": q.fps,
        "frames": q.frames,
        "points": q.points,
        "reference_targets": q.reference_targets,
        "eps_frames": q.eps_frames,
        "motion_rms": q.motion_rms,
        "none_relative": q.none_relative,
        "motion": "RMS of X_f - mean_t X_f, the filtered input take (stabilised)",
        "rows": [asdict(r) for r in q.rows],
    }
    write_json(path, data)


def main(argv: list[str] | None = None) -> int:
    p = tool_parser(__doc__)
    p.add_argument(
        "take",
        nargs="?",
        default=None,
        metavar="TAKE",
        help="the take to push through (.npz, .csv including Live Link Face, .c3d; default: the bundled sample)",
    )
    p.add_argument(
        "--lookaheads",
        type=parse_lookaheads,
        default=parse_lookaheads(DEFAULT_LOOKAHEADS),
        metavar="L,...",
        help=f"lookaheads in frames, 'inf' for infinite (default: {DEFAULT_LOOKAHEADS})",
    )
    p.add_argument(
        "--live",
        type=int,
        default=0,
        metavar="N",
        help="live additions to the bank, per component and sign (default: %(default)s, off)",
    )
    p.add_argument(
        "--method",
        choices=["refined", "paper"],
        default=None,
        help="the method (default: the model's; refined when learning from TAKE)",
    )
    p.add_argument(
        "--filter",
        choices=list(KINDS),
        default=None,
        help="the filter when learning from TAKE (default: mrf, reach 2; binomial, reach 1, runs at 3 frames)",
    )
    p.add_argument("--plot", default=None, metavar="OUT.png", help="also plot the figures")
    add_common_arguments(
        p,
        model={"help": "a saved model (default: learn one from TAKE)"},
        stabilize={
            "help": "reference points when learning from TAKE, comma-separated "
            f"(default: none; for the bundled sample {SAMPLE_REFS})"
        },
        fps=True,
        json={"metavar": "OUT.json"},
    )
    args = p.parse_args(argv)
    if args.model is not None and args.stabilize is not None:
        p.error("--stabilize applies when learning from the take; a saved model has its own references")
    if args.live < 0:
        p.error(f"--live must be at least 0, got {args.live}")
    if args.model is not None and args.filter is not None:
        p.error("--filter applies when learning from the take; a saved model has its own filter")
    from offline import read_take

    path = Path(args.take) if args.take is not None else sample_path()
    refs = args.stabilize if args.stabilize is not None else (SAMPLE_REFS if args.take is None else None)
    try:
        take = read_take(path, fps=args.fps)
        if args.model is not None:
            model = Model.load(args.model)
        else:
            extra = {"filter": FilterSpec(kind=args.filter)} if args.filter else {}
            model = learn(take, stabilize=parse_refs(refs), **extra)
        if args.method is not None:
            model = replace(model, settings=replace(model.settings, method=args.method))
        least = model.settings.filter.reach + 2
        short = [lk for lk in args.lookaheads if lk is not None and lk < least]
        if short:
            why = (
                f"the filter's floor r_f + 2 = {least} frames ({model.settings.filter.kind}); a filter of smaller "
                "reach runs there (--filter)"
            )
            if len(short) == len(args.lookaheads):
                raise ValueError(f"every lookahead is under {why}")
            print(f"lookaheads {', '.join(map(str, short))} are under {why}: left out", file=sys.stderr)
        q, _ = measure(take, model, [lk for lk in args.lookaheads if lk not in short], args.live)
    except (TakeError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    source = f"model {args.model}" if args.model else f"model learned from the take (stabilise: {refs or 'none'})"
    live = f", live {args.live}" if args.live else ""
    live += f", {model.settings.method} method, filter {model.settings.filter.kind}"
    print(format_table(q, f"Quality against latency: {path.name}, {source}{live}"))
    if args.plot:
        plot_quality(q, args.plot, f"quality against latency: {path.name}{live}")
    if args.json:
        save_json(args.json, q, {"take": str(path), "model": args.model, "stabilize": refs, "live": args.live})
    return 0


if __name__ == "__main__":
    sys.exit(main())
