"""Live at a show's lookahead, over many takes: the share of the whole-take targets the stream plans.

Each take is its own calibration (a performer's take as the model it is streamed through) or goes through one
saved model (``--model``). The take is pushed through the real ``stream.Processor`` one frame at a time at the
default live lookahead, ``round(0.1 fps)`` frames and at least the filter's floor (`stream.commands.
default_lookahead`), and its plans are matched with the whole take's (``offline.anticipate`` at an infinite
horizon) as ``tools.latency_quality`` matches them: a whole-take target counts as planned when a live window
overlaps its rise, whichever component triggered it. Per take and pooled over all of them: the targets, the
share planned, the live plans and the share of them aborted (S5: a wind-up whose rise stopped short).

Run from the repository root (as a module: it imports ``tools.common``)::

    python -m tools.show_coverage TAKE [TAKE ...] [--filter oneeuro] [--json OUT.json] [--check]
    python -m tools.show_coverage ../shared/data/arkit/*.csv

``--check`` exits 1 when the pooled share is under 60% or the pooled aborted share over 10% (the live goals).
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from offline.errors import TakeError
from offline.filtering import KINDS, FilterSpec
from offline.model import Model
from offline.model_fit import check_fits
from offline.pipeline import anticipate, learn
from stream.commands import LIVE_FILTER, default_lookahead
from stream.replay import replay
from tools.common import add_common_arguments, log, parse_refs, run_meta, tool_parser, write_json
from tools.latency_quality import match

PLANNED_GOAL = 0.6  # pooled share of the whole-take targets planned live, at least
ABORTED_GOAL = 0.1  # pooled share of the live plans aborted, at most


@dataclass
class Coverage:
    """One take's figures at its show lookahead."""

    take: str
    fps: float
    lookahead: int
    targets: int
    planned: int
    plans: int
    aborted: int

    @property
    def share(self) -> float | None:
        return self.planned / self.targets if self.targets else None

    @property
    def aborted_share(self) -> float | None:
        return self.aborted / self.plans if self.plans else None


def cover(path: Path, model: Model | None, refs: tuple[str, ...], filt: str, fps: float | None) -> Coverage:
    """One take through the stream at its show lookahead, against the whole take."""
    from offline import read_take

    take = read_take(path, fps=fps)
    if model is None:
        model = learn(take, stabilize=refs, filter=FilterSpec(kind=filt))
    else:
        check_fits(take, model)
    whole = anticipate(take, model)
    lookahead = default_lookahead(model.fps, model.settings.filter.reach)
    live = [p for _, p in replay(model, take, lookahead).plans]
    missed, _, _ = match(whole.plans, live, model.settings.eps_s * take.fps)
    return Coverage(
        take=str(path),
        fps=take.fps,
        lookahead=lookahead,
        targets=len(whole.plans),
        planned=len(whole.plans) - len(missed),
        plans=len(live),
        aborted=sum(getattr(p, "aborted", None) is not None for p in live),
    )


def pooled(rows: list[Coverage]) -> Coverage:
    """The takes together: the sums of their counts."""
    return Coverage(
        take=f"{len(rows)} takes",
        fps=float("nan"),
        lookahead=0,
        targets=sum(r.targets for r in rows),
        planned=sum(r.planned for r in rows),
        plans=sum(r.plans for r in rows),
        aborted=sum(r.aborted for r in rows),
    )


def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.0f}%"


def format_table(rows: list[Coverage], total: Coverage) -> str:
    head = ["take", "lookahead", "whole-take targets", "planned live", "live plans", "aborted"]
    body = [
        [
            Path(r.take).name,
            f"{r.lookahead} ({1000 * r.lookahead / r.fps:.0f} ms)",
            str(r.targets),
            f"{r.planned} ({_pct(r.share)})",
            str(r.plans),
            f"{r.aborted} ({_pct(r.aborted_share)})",
        ]
        for r in rows
    ]
    body.append(
        [
            f"pooled, {total.take}",
            "",
            str(total.targets),
            f"{total.planned} ({_pct(total.share)})",
            str(total.plans),
            f"{total.aborted} ({_pct(total.aborted_share)})",
        ]
    )
    widths = [max(len(line[i]) for line in [head, *body]) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)) for line in [head, *body]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = tool_parser(__doc__)
    p.add_argument("takes", nargs="+", metavar="TAKE", help="takes (.npz, .csv including Live Link Face, .c3d)")
    p.add_argument(
        "--filter",
        choices=list(KINDS),
        default=LIVE_FILTER,
        help="the filter of the model each take learns (default: %(default)s, what `stream calibrate` uses)",
    )
    add_common_arguments(
        p,
        model={"help": "one saved model every take goes through (default: each take learns its own)"},
        stabilize={"help": "reference points when learning from each take (default: none)"},
        fps=True,
        json={"metavar": "OUT.json"},
        check={"help": f"exit 1 when under {PLANNED_GOAL:.0%}% planned or over {ABORTED_GOAL:.0%}% aborted, pooled"},
    )
    args = p.parse_args(argv)
    if args.json is not None and not Path(args.json).parent.is_dir():
        p.error(f"--json {args.json}: no folder {Path(args.json).parent}")
    if args.model is not None and args.stabilize is not None:
        p.error("--stabilize applies when learning from the takes; a saved model has its own references")
    try:
        model = Model.load(args.model) if args.model is not None else None
    except (TakeError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    refs = parse_refs(args.stabilize)
    rows: list[Coverage] = []
    errors = 0
    for i, name in enumerate(args.takes, 1):
        try:
            rows.append(cover(Path(name), model, refs, args.filter, args.fps))
        except (TakeError, ValueError, OSError) as exc:
            text = str(exc)
            print(f"error: {text}" if name in text else f"error: {name}: {text}", file=sys.stderr)
            errors += 1
            continue
        r = rows[-1]
        log(
            f"[{i}/{len(args.takes)}] {Path(name).name}: {r.planned}/{r.targets} planned, {r.aborted}/{r.plans} aborted"
        )
    if not rows:
        print("error: no take could be measured", file=sys.stderr)
        return 2
    total = pooled(rows)
    print(format_table(rows, total))
    if args.json:
        meta = run_meta("show_coverage.py", argv, filter=args.filter, model=args.model)
        write_json(
            args.json,
            {
                "meta": meta,
                "rows": [{**asdict(r), "share": r.share, "aborted_share": r.aborted_share} for r in rows],
                "pooled": {**asdict(total), "share": total.share, "aborted_share": total.aborted_share},
            },
        )
    if errors:
        return 2
    failed = (total.share or 0.0) < PLANNED_GOAL or (total.aborted_share or 0.0) > ABORTED_GOAL
    return 1 if args.check and failed else 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print("show_coverage: interrupted, nothing written", file=sys.stderr)
        sys.exit(130)
