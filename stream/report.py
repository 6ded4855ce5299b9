"""What a live run writes: its plans as JSON, its report, and its recording (``--out``, any take format), kept by
`Recorder` as the frames leave.

Each plan is summarised as it is made (a small dict), so a show of hours keeps no plan's arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stream.receive import Emitted


def plan_json(frame: int, plan, model=None) -> dict:
    """One plan's entry in the report, as offline reports it (``offline.report.refined_target`` or
    ``paper_target``, without what only a whole take knows of a paper plan), with the frame it was decided at."""
    from offline.report import paper_target, refined_target

    if model is not None and model.settings.method == "refined":
        return {"decided_at_frame": frame, **refined_target(plan, model)}
    entry = paper_target(plan)
    return {"decided_at_frame": frame, **{k: v for k, v in entry.items() if k not in _OFFLINE_ONLY}}


_OFFLINE_ONLY = ("frame", "anticipation_end", "participants", "method")  # a paper entry's keys the stream omits


def report_json(
    frames: int,
    points: int,
    fps: float,
    lookahead: int,
    targets: list[dict],
    model=None,
    latency_s: np.ndarray | None = None,
    **extra,
) -> dict:
    """A run's report: the take's size, the lookahead, the measured latency, the plans and ``extra`` fields."""
    out = {
        "frames": frames,
        "points": points,
        "fps": fps,
        "lookahead": lookahead,
        "latency_ms": 1000.0 * lookahead / fps,
        "method": model.settings.method if model is not None else None,
    }
    if latency_s is not None and len(latency_s):
        out["measured_latency_ms"] = {
            "p50": float(1000 * np.percentile(latency_s, 50)),
            "p99": float(1000 * np.percentile(latency_s, 99)),
        }
    out.update(extra)
    out["targets"] = targets
    return out


def check_recording_path(path: str, kind: str | None = None) -> None:
    """Refuse, before anything runs, a recording path whose format is unknown, cannot hold a take of ``kind``
    ("points" or "weights", when known), that is a folder or not a regular file, or where no file can be written
    (`offline.files.check_output`: a temporary file is created and removed beside it)."""
    from offline.files import check_output
    from offline.formats import format_for, suffixes

    p = Path(path)
    known = suffixes(writing=True)
    if p.suffix.lower() not in known:
        suffix = p.suffix.lower() or "(no suffix)"
        raise ValueError(f"{path}: unknown output format {suffix!r}: use {', '.join(known)}")
    if kind is not None:
        format_for(path, writing=True, kind=kind)  # a TakeError naming the file: ".c3d cannot hold weights"
    check_output(path)


def check_output_path(path: str) -> None:
    """Refuse, before anything runs, an output path that is a folder or not a regular file, below a file, or where
    no file can be written (`offline.files.check_output`)."""
    from offline.files import check_output

    check_output(path)


def write_recording(path: str, positions: np.ndarray, fps: float, names, units: str, template=None, **arrays) -> None:
    """The frames that left, atomically: ``.npz`` with ``positions``, ``fps``, ``names``, ``units`` and the
    per-frame ``arrays`` (``index``, ``emitted_after_input``, ...); ``.csv`` and ``.c3d`` through the take
    writers (positions, rate, names, units), so ``python -m offline`` reads any of them back.

    Blendshape weights (``units == "weight"``) are written as weights: ``.npz`` with ``weights`` (T, C),
    ``names``, ``fps`` and the ``arrays``; ``.csv`` as a Live Link Face CSV, in the layout of ``template`` (the
    take replayed: its header, timecodes and rotations) when every one of its frames left, else a fresh one."""
    from offline.formats import atomic_output, write_take
    from offline.regions import is_weight_units
    from offline.take import Take

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    weights = is_weight_units(units)
    if Path(path).suffix.lower() != ".npz":
        meta = template.meta if template is not None and len(positions) == template.frames else {}
        write_take(path, Take(positions, fps, list(names) if names else None, units, source=str(path), meta=meta))
        return
    with atomic_output(path) as tmp:
        members: dict[str, Any] = (
            {"weights": positions[:, :, 0], "fps": fps}
            if weights
            else {"positions": positions, "fps": fps, "units": units}
        )
        if names:
            members["names"] = np.array(names)
        np.savez(tmp, **members, **arrays)


@dataclass
class Recorder:
    """Keeps what left, for ``--out`` (this one grows with the stream: it is the recording asked for)."""

    positions: list[np.ndarray] = field(default_factory=list)
    index: list[int] = field(default_factory=list)
    released_by: list[int] = field(default_factory=list)
    components: list[np.ndarray] = field(default_factory=list)

    def send(self, frame: Emitted) -> None:
        self.positions.append(frame.positions)
        self.index.append(frame.index)
        self.released_by.append(frame.released_by)
        self.components.append(frame.components)

    def stats(self, received: int, emitted: int, dropped: dict[str, int]) -> None:
        pass

    def close(self) -> None:
        pass
