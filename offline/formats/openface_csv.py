"""The OpenFace 2.x FeatureExtraction CSV: reads its 3D landmarks ``X_i, Y_i, Z_i`` (mm); no writer.

It shares the ``.csv`` suffix with `animface_csv` and claims a file by its header (`sniff`: the columns
``X_0``, ``Y_0`` and ``Z_0``). Rows with ``success == 0`` (or an empty ``success``) are missing frames; the
rate comes from a regular ``timestamp`` column, else from the caller; a file holding several faces
(``face_id``) is refused. Points are named ``lm0, lm1, ...``; every other column is ignored.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from offline.errors import TakeError
from offline.formats.common import pick_fps
from offline.formats.csv_table import header_cells, read_table
from offline.take import Take


def sniff(head: bytes) -> bool:
    """True when the header row at the start of the file (`head`, its first bytes) names X_0, Y_0 and Z_0."""
    return {"X_0", "Y_0", "Z_0"} <= set(header_cells(head))


def read(file: Path, source: str, fps: float | None, max_bytes: int | None = None) -> Take:
    """Read an OpenFace 2.x CSV; `fps`, when given, overrides the ``timestamp`` column's rate; `max_bytes` is the
    memory reading it may take (`csv_table.read_table`).

    Returns
    -------
    Take
        positions : (T, L, 3) float64 for landmarks ``0 .. L-1`` (as many as there are ``X_i`` columns from
        ``X_0`` on), units ``"mm"``; ``meta["format"] == "openface"``.
    """
    cells, index = read_table(file, source, max_bytes)
    count = 0
    while f"X_{count}" in index:
        count += 1
    for k in range(count):
        for axis in "YZ":
            if f"{axis}_{k}" not in index:
                raise TakeError(source, f"OpenFace landmark column {axis}_{k} is missing")
    cols = [index[f"{axis}_{k}"] for k in range(count) for axis in "XYZ"]
    positions = cells.numbers(cols).reshape(-1, count, 3)
    if "face_id" in index:
        ids = cells.numbers([index["face_id"]])[:, 0]
        faces = np.unique(ids[np.isfinite(ids)])
        if faces.size > 1:
            shown = ", ".join(f"{f:g}" for f in faces[:5])
            raise TakeError(source, f"holds {faces.size} faces (face_id {shown}); keep the rows of one face")
    if "success" in index:
        success = cells.numbers([index["success"]])[:, 0]
        positions[(success == 0) | np.isnan(success)] = np.nan
    own, why = cells.fps(index["timestamp"]) if "timestamp" in index else (None, "no timestamp column")
    fps_used, fps_from = pick_fps(source, own, fps, why)
    names = [f"lm{k}" for k in range(count)]
    meta = {"format": "openface", "fps_from": fps_from}
    return Take(positions, fps_used, names=names, units="mm", source=source, meta=meta)
