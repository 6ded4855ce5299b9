"""How well a rise's first frames predict that it reaches the trigger level (S5), rule against rule.

For every signed segment that starts at a neutral-band crossing in each take (the take its own calibration, the
whole take known), the rise is *real* when its ``|G|`` reaches the trigger level (``trigger_ratio * A_c``) within
the cap before falling back by a quarter from its largest value so far (the abort rule's twitch), and the rules are
tried on the first frames a live decision sees: the crossing's frame and the next two, while the pool's median
key-pose delay of that component and sign has not passed. A rule *fires* on a segment when it holds on one of
those frames. Per rule: precision (the share of firings on real rises: ``1 -`` the share that would be aborted)
and recall (the share of real rises caught), overall and on the whole-take targets.

The rules: the project's (``offline.rise.predicted_top`` at ``predict_margin`` times the level, ``PREDICT_SHARE``,
from ``PREDICT_FLOOR`` of the level on), the same with other shares, margins and no floor, the speed alone and the
value alone at several thresholds.

Run from the repository root (as a module: it imports ``tools.common``)::

    python -m tools.predict_rule                       # the real takes in ../shared/data (tools.quality's)
    python -m tools.predict_rule TAKE [TAKE ...] --json rules.json
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from offline.formats import read_take
from offline.pipeline import anticipate
from offline.pool import Pool
from offline.rise import PREDICT_FLOOR, PREDICT_SHARE
from offline.settings import Refinements, Settings
from tools.common import SHARED_DATA, add_common_arguments, tool_parser, write_json
from tools.quality import DEFAULT_TAKES

FELL = 0.75  # a rise that falls to this share of its largest value before reaching the level is a twitch
DAYS = (0, 1, 2)  # frames past the crossing a live decision looks at (the first three)


@dataclass
class Crossing:
    """One crossing's first samples (``|G| / level`` at the frames ``DAYS`` past it and the two before each),
    the frames since the crossing at each, the pool's median delay (frames) and whether the rise was real."""

    real: bool
    target: bool
    delay: float | None
    early: list[tuple[float, float, float]]  # (frames since the crossing, G / level now, one frame before)


def crossings(path: Path, refs: tuple[str, ...], fps: float | None) -> list[Crossing]:
    take = read_take(path, fps=fps)
    st = Settings(stabilize=refs) if refs else Settings()
    res = anticipate(take, settings=replace(st, refined=Refinements()))
    model, analysis = res.model, res.analysis
    g = analysis.graphs
    delays = Pool(model).delays()
    th = model.settings.thresholds
    cap = th.max_expression_s * model.fps
    starts = {(p.rise.component, p.rise.expression.start) for p in res.plans}
    out = []
    for c, segs in enumerate(analysis.segments):
        level = th.trigger_ratio * float(model.amplitude[c])
        for seg in segs:
            if seg.sign == 0 or not seg.start_crossing:
                continue
            lo, hi = math.ceil(seg.start), min(g.shape[0] - 1, math.ceil(seg.start + cap))
            if hi - lo < max(DAYS) + 1:
                continue
            x = seg.sign * g[lo : hi + 1, c] / level
            top = np.maximum.accumulate(x)
            reached, fell = np.flatnonzero(x >= 1.0), np.flatnonzero(x <= FELL * top)
            real = reached.size > 0 and (fell.size == 0 or reached[0] <= fell[0])
            early = []
            for d in DAYS:
                e = math.ceil(seg.start + d)
                early.append((e - seg.start, seg.sign * g[e, c] / level, seg.sign * g[e - 1, c] / level))
            target = any(q == c and abs(s - seg.start) < 1e-6 for q, s in starts)
            out.append(Crossing(real, target, delays.get((c, seg.sign)), early))
    return out


def project_rule(share: float, margin: float, floor: float = 0.0):
    def rule(x: Crossing, since: float, now: float, before: float) -> bool:
        if x.delay is None or since >= x.delay or now <= before or now < floor:
            return False
        return now + share * (now - before) * (x.delay - since) >= margin

    return rule


def speed_rule(v: float):
    return lambda x, since, now, before: now - before >= v


def value_rule(a: float):
    return lambda x, since, now, before: now >= a


def score(rows: list[Crossing], rule) -> dict:
    fired = [any(rule(x, *e) for e in x.early) for x in rows]
    hit = sum(f and x.real for f, x in zip(fired, rows, strict=True))
    n_fired, real = sum(fired), sum(x.real for x in rows)
    targets = [x for x in rows if x.target and x.real]
    caught = sum(f for f, x in zip(fired, rows, strict=True) if x.target and x.real)
    return {
        "fired": n_fired,
        "precision": hit / n_fired if n_fired else None,
        "recall": hit / real if real else None,
        "targets_caught": caught,
        "targets": len(targets),
    }


def rules() -> list[tuple[str, object]]:
    margin = Refinements().predict_margin
    out: list[tuple[str, object]] = [
        (f"project: share {PREDICT_SHARE:g}, margin {margin:g}, from {PREDICT_FLOOR:g} of the level", None)
    ]
    for floor in (0.0, PREDICT_FLOOR):
        for share in (0.3, 0.5, 1.0):
            for m in (1.0, 1.25, 1.5, 2.0):
                name = f"speed to the key pose: share {share:g}, margin {m:g}" + (f", from {floor:g}" if floor else "")
                out.append((name, project_rule(share, m, floor)))
    out += [(f"speed alone >= {v:g} of the level a frame", speed_rule(v)) for v in (0.1, 0.2, 0.3)]
    out += [(f"value alone >= {a:g} of the level", value_rule(a)) for a in (0.5, 0.7)]
    return out


def main(argv: list[str] | None = None) -> int:
    p = tool_parser(__doc__)
    p.add_argument("takes", nargs="*", type=Path, help="takes (default: the real takes in ../shared/data)")
    add_common_arguments(p, json={"type": Path, "help": "also write the figures as JSON"})
    args = p.parse_args(argv)
    if args.json is not None and not args.json.parent.is_dir():
        p.error(f"--json {args.json}: no folder {args.json.parent}")
    jobs = [(t, (), None) for t in args.takes] or [(SHARED_DATA / r, refs, fps) for r, refs, fps in DEFAULT_TAKES]
    rows: list[Crossing] = []
    used = 0
    for path, refs, fps in jobs:
        try:
            got = crossings(path, tuple(refs), fps)
        except (OSError, ValueError) as exc:
            print(f"predict_rule: {path}: left out: {exc}", file=sys.stderr)
            continue
        used += 1
        rows += got
        print(f"{path.name}: {len(got)} crossings, {sum(x.real for x in got)} real", file=sys.stderr)
    if not rows:
        print("predict_rule: no crossings", file=sys.stderr)
        return 1
    table = []
    for name, rule in rules():
        r = score(rows, rule or project_rule(PREDICT_SHARE, Refinements().predict_margin, PREDICT_FLOOR))
        table.append({"rule": name, **r})
    real = sum(x.real for x in rows)
    print(f"{len(rows)} crossings of {used} takes, {real} real rises (reach the trigger level before falling back)")
    width = max(len(t["rule"]) for t in table)
    print(f"{'rule':{width}}  fired  precision  recall  whole-take targets caught")
    for t in table:
        prec = "n/a" if t["precision"] is None else f"{t['precision']:.2f}"
        rec = "n/a" if t["recall"] is None else f"{t['recall']:.2f}"
        print(f"{t['rule']:{width}}  {t['fired']:5d}  {prec:>9}  {rec:>6}  {t['targets_caught']}/{t['targets']}")
    if args.json:
        write_json(args.json, {"crossings": len(rows), "takes": used, "real": real, "rules": table})
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print("predict_rule: interrupted, nothing written", file=sys.stderr)
        sys.exit(130)
