"""The AnimFace CSV layout: reads and writes ``frame, time_s, <name>_X, <name>_Y, <name>_Z, ...``.

``frame`` and ``time_s`` are optional when reading (the frames are counted by rows; the rate comes from a
regular ``time_s``, else from the caller). Empty cells and ``nan`` are missing samples. The layout has no
place for units. It is the ``.csv`` writer and the ``.csv`` reader for every file that `openface_csv` does
not claim.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from offline.errors import TakeError
from offline.formats.common import pick_fps, point_names
from offline.formats.csv_table import read_table
from offline.take import Take


def read(file: Path, source: str, fps: float | None, max_bytes: int | None = None) -> Take:
    """Read an AnimFace-layout CSV; `fps`, when given, overrides the ``time_s`` column's rate; `max_bytes` is the
    memory reading it may take (`csv_table.read_table`).

    Returns
    -------
    Take
        positions : (T, N, 3) float64, one point per ``<name>_X, _Y, _Z`` triple, in the order in which each
        name's first column appears; ``meta["format"] == "csv"``.
    """
    cells, index = read_table(file, source, max_bytes)
    points: dict[str, dict[str, int]] = {}
    for name, col in index.items():
        if name in ("frame", "time_s"):
            continue
        base, sep, axis = name.rpartition("_")
        if not sep or not base or axis not in ("X", "Y", "Z"):
            raise TakeError(source, f"column {name!r} is neither frame, time_s nor <name>_X, _Y or _Z")
        points.setdefault(base, {})[axis] = col
    if not points:
        raise TakeError(source, "the take has no points (no <name>_X, <name>_Y, <name>_Z columns)")
    for base, axes in points.items():
        lacking = [axis for axis in "XYZ" if axis not in axes]
        if lacking:
            raise TakeError(source, f"point {base!r} has no {base}_{lacking[0]} column")
    cols = [axes[axis] for axes in points.values() for axis in "XYZ"]
    positions = cells.numbers(cols).reshape(-1, len(points), 3)
    if "frame" in index:
        cells.numbers([index["frame"]])  # only checked: frames are counted by rows
    own, why = cells.fps(index["time_s"]) if "time_s" in index else (None, "no time_s column")
    fps_used, fps_from = pick_fps(source, own, fps, why)
    meta = {"format": "csv", "fps_from": fps_from}
    return Take(positions, fps_used, names=list(points), units="", source=source, meta=meta)


def write(tmp: Path, take: Take) -> None:
    """Write `take` to `tmp` in the AnimFace layout; names ``p0, p1, ...`` when it has none.

    Every value is written as the shortest text that reads back to the same float64; missing samples are
    empty cells.
    """
    names = point_names(take)
    header = ["frame", "time_s"] + [f"{name}_{axis}" for name in names for axis in "XYZ"]
    flat = take.positions.reshape(take.frames, -1)
    finite = np.isfinite(flat)
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        csv.writer(fh, lineterminator="\n").writerow(header)  # quotes names that need it
        for t, (row, ok) in enumerate(zip(flat.tolist(), finite.tolist(), strict=True)):
            # repr is the shortest text that reads back to the same float; missing samples are empty cells
            if all(ok):
                cells = ",".join(map(repr, row))
            else:
                cells = ",".join(repr(v) if k else "" for v, k in zip(row, ok, strict=True))
            fh.write(f"{t},{t / take.fps!r},{cells}\n")
