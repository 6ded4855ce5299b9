"""The JSON report of SPEC step 13, and the short human summary the CLI prints."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from offline.blendshapes import region_of

if TYPE_CHECKING:
    from offline.analysis import Analysis
    from offline.model import Model
    from offline.planning import Plan
    from offline.refined import RefinedPlan
    from offline.take import Take


def build_report(
    take: Take, model: Model, analysis: Analysis, plans: Sequence[Plan | RefinedPlan], skipped: list[dict]
) -> dict:
    """SPEC step 13's report, with exactly its key names (and a few more)."""
    components = [
        {
            "id": c,
            "points": [int(n) for n in model.members(c)],
            "strength": float(model.strength[c]),
            "A": float(model.amplitude[c]),
            "names": [model.names[int(n)] for n in model.members(c)] if model.names else None,
            **({"region": region_of_component(model, c)} if _weights(model) else {}),
        }
        for c in range(model.components)
    ]
    exprs = [
        {
            "component": x.component,
            "sign": x.sign,
            "start": x.start,
            "end": x.end,
            "peak": x.peak,
            "value": x.value,
            "complete": x.complete,
            "duration": x.duration,
        }
        for x in analysis.all_expressions()
    ]
    targets = [plan_target(p, model) for p in plans]
    return {
        "frames": take.frames,
        "points": take.points,  # SPEC 13's name; a take of weights says it in channels too
        **({"channels": take.points} if _weights(model) else {}),
        "kind": "weights" if _weights(model) else "points",
        "fps": take.fps,
        "source": take.source,
        "components": components,
        "expressions": exprs,
        "targets": targets,
        "skipped": skipped,
        "static_points": [int(n) for n in range(model.points) if model.label[n] < 0 and model.analysed[n]],
        "left_out_points": [int(n) for n in range(model.points) if not analysis.analysed[n]],
        "filled_gaps": [list(map(int, g)) for g in analysis.filled],
        "filter_reach": model.settings.filter.reach,
        "settings": model.settings.to_json(),
    }


def plan_target(p, model: Model) -> dict:
    """A plan's report entry by the model's method (offline's plans and the stream's alike)."""
    return refined_target(p, model) if model.settings.method == "refined" else paper_target(p)


def paper_target(p: Plan) -> dict:
    """A paper plan's report entry (SPEC 13): the trigger, the window, the winner, the source frame and the gain."""
    x = p.trigger.expression
    return {
        "frame": p.trigger.frame,
        "trigger": {
            "component": x.component,
            "start": x.start,
            "end": x.end if math.isfinite(x.end) else None,
            "peak": x.peak,
        },
        "window": [p.window.start, p.window.end],
        "winner": p.choice.winner,
        "source_frame": p.source.peak,
        "alpha": p.window.alpha,
        "candidates": [
            {
                "component": q,
                "expression_peak": p.choice.own[q].peak,
                "peak": cand.peak,
                "cost": cost,
            }
            for q, (cand, cost) in sorted(p.choice.picked.items())
        ],
        "scores": {str(q): v for q, v in sorted(p.choice.scores.items())},
        "anticipation_end": p.window.anticipation_end,
        "participants": sorted(p.choice.own),
        "method": "paper",
    }


def refined_target(p, model: Model) -> dict:
    """A refined plan's report entry (R9, R11): SPEC 13's fields plus the onset, the key pose, the bound that set
    the gain, the source (``pool`` or ``mirror``) and the points the anticipation moves."""
    x = p.trigger.expression
    w = p.window
    return {
        "method": "refined",
        "frame": p.trigger.frame,
        "trigger": {
            "component": x.component,
            "start": x.start,
            "end": x.end if math.isfinite(x.end) else None,
            "peak": x.peak,
        },
        "onset": w.onset,
        "anticipation_end": w.anticipation_end,
        "peak": p.rise.peak,
        "release_end": w.peak,
        "window": [w.onset, w.last],  # an aborted wind-up writes to its fade's end, before or past t_p
        "decided_at": p.decided_at,
        "winner": p.winner,
        "vote_winner": p.choice.winner,
        "source": p.source_kind,
        "source_frame": p.source_frame,
        "alpha": w.alpha,
        "bound": p.bound,
        "reach": p.reach if math.isfinite(p.reach) else float(w.alpha * abs(p.source_graph[x.component])),
        "rise": p.rise_amplitude,
        "size": p.rise.size,
        "estimated_peak": not p.rise.known,
        "predicted": p.rise.predicted,
        "aborted": p.aborted,
        "candidates": [
            {"component": q, "expression_peak": p.choice.own[q].peak, "peak": cand.peak, "cost": cost}
            for q, (cand, cost) in sorted(p.choice.picked.items())
        ],
        "scores": {str(q): v for q, v in sorted(p.choice.scores.items())},
        "participants": list(p.participants),
        "points_moved": [int(n) for n in p.support],
        **({"channels_moved": [names[int(n)] for n in p.support]} if (names := _channel_names(model)) else {}),
    }


def _weights(model: Model) -> bool:
    return model.upper is not None and model.names is not None


def _channel_names(model: Model) -> list[str] | None:
    """A blendshape model's channel names; None for a point model."""
    return model.names if model.upper is not None else None


def region_of_component(model: Model, c: int) -> str | None:
    """A blendshape model's component ``c``: the B1 region its channels form (None for a point model)."""
    names = _channel_names(model)
    if names is None:
        return None
    members = model.members(c)
    return region_of(names[int(members[0])]) if members.size else None


def region_words(region: str) -> str:
    """A blendshape region's name in words: ``cheeks_nose`` is "cheeks and nose", ``left_eye`` "left eye"."""
    return "cheeks and nose" if region == "cheeks_nose" else region.replace("_", " ")


def who(report: dict, c: int) -> str:
    """A component in words: ``the mouth (component 0)`` for a blendshape region, else ``component 3``."""
    region = report["components"][c].get("region")
    return f"the {region_words(str(region))} (component {c})" if region else f"component {c}"


def regions_moved(report: dict, t: dict) -> str:
    """``" (the mouth and the jaw)"``: the regions of a weight target's participants, "" for points."""
    names = [report["components"][q].get("region") for q in t.get("participants", [])]
    names = [region_words(str(n)) for n in names if n]
    if not names:
        return ""
    return (
        " (the "
        + (" and the ".join(names) if len(names) < 3 else ", the ".join(names[:-1]) + " and the " + names[-1])
        + ")"
    )


def summary(report: dict) -> str:
    """A few lines for a person: components, expressions, each target with its window, winner and source."""
    unit = "channels" if report.get("kind") == "weights" else "points"
    lines = [
        f"{report['frames']} frames x {report['points']} {unit} at {report['fps']:g} fps: "
        f"{len(report['components'])} components, {len(report['expressions'])} expressions "
        f"({sum(x['complete'] for x in report['expressions'])} complete), "
        f"{len(report['targets'])} anticipations"
        + (f" ({aborted} aborted)" if (aborted := sum(t.get("aborted") is not None for t in report["targets"])) else "")
        + f", {len(report['skipped'])} skipped"
    ]
    for t in report["targets"]:
        s, e = t["window"]
        if t.get("method") == "refined":
            moved = t.get("channels_moved", t["points_moved"])
            source = (
                f"a pose of component {t['winner']}'s from the bank (its expression at frame {t['source_frame']:.0f})"
                if t["source_frame"] is not None
                else "its own rise mirrored (the counter-pose)"
            )
            what = (
                f", then released: the rise stopped short (aborted at frame {t['aborted']})"
                if t.get("aborted") is not None
                else ""
            )
            lines.append(
                f"  frames {s:.0f}-{e:.0f}: {who(report, t['trigger']['component'])} moves into an expression, its "
                f"key pose at frame {t['peak']:.0f}; wound up the other way until frame {t['anticipation_end']:.0f} "
                f"by {source}{what}; "
                f"{len(moved)} {unit} moved{regions_moved(report, t)} "
                f"(winner {t['winner']}, alpha {t['alpha']:.3f}, bound {t['bound']})"
            )
            continue
        lines.append(
            f"  frames {s:.0f}-{e:.0f}: {who(report, t['trigger']['component'])} peaks at frame "
            f"{t['trigger']['peak']:.0f}; anticipated until frame {t['anticipation_end']:.0f} by a pose of component "
            f"{t['winner']}'s from the bank (its expression at frame {t['source_frame']:.0f}), then replayed faster "
            f"(winner {t['winner']}, source frame {t['source_frame']:.2f}, alpha {t['alpha']:.3f})"
        )
    reasons: dict[str, int] = {}
    for k in report["skipped"]:
        reasons[k["reason"]] = reasons.get(k["reason"], 0) + 1
        if k["frame"] is not None:
            lines.append(f"  skipped frame {k['frame']}: {k['reason']}")
    if reasons:
        lines.append("  skipped triggers: " + ", ".join(f"{n} {r}" for r, n in sorted(reasons.items())))
    return "\n".join(lines)
