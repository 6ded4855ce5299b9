"""A table of blendshape weights as other tools export it (read only): a time or frame column, then one column per
channel named as ARKit names them (any dialect ``offline.blendshapes.canonical`` knows), or as MediaPipe's face
landmarker names its 52 categories (ARKit's names, ``_neutral`` first, no ``tongueOut``).

The time column is the first of ``time_s``, ``time``, ``seconds``, ``timestamp`` (seconds), ``timestamp_ms``,
``time_ms`` (milliseconds), ``frame`` (a frame number: the rate comes from ``--fps``); rows are placed at
``round((t - t0) fps)``, so a missing row is a missing frame. Weights on a 0-100 scale (the largest above 1.5)
are brought to 0-1. MediaPipe's ``_neutral`` (the absence of every other category) is no channel and is left
out. Left and Right are the subject's own, as ARKit's are. Any other column is refused naming it, with the
layouts that are read.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from offline.blendshapes import ARKIT_INDEX, WeightTake, canonical, dialect_of, take_of
from offline.errors import TakeError
from offline.formats.common import pick_fps
from offline.formats.csv_table import header_cells, read_table, resolution, snap_rate
from offline.take import Take

SECONDS = ("time_s", "time", "seconds", "timestamp")
MILLISECONDS = ("timestamp_ms", "time_ms")
FRAME = ("frame",)
NEUTRAL = "_neutral"  # MediaPipe's category for a face at rest: no channel
LAYOUTS = (
    "the weights layouts read: a Live Link Face CSV (Timecode, BlendShapeCount, ARKit names), or a table of a "
    "time_s, time, timestamp_ms or frame column and ARKit or MediaPipe blendshape names"
)


def _time_column(keys: list[str]) -> int | None:
    for names in (SECONDS, MILLISECONDS, FRAME):
        for name in names:
            if name in keys:
                return keys.index(name)
    return None


def sniff(head: bytes) -> bool:
    """Whether a CSV beginning with `head` is such a table: no Timecode column, and at least half its columns but a
    time one blendshape names (``_neutral`` aside): `read` then names any other."""
    cells = header_cells(head)
    keys = [c.strip().lower() for c in cells]
    if "timecode" in keys:
        return False
    t = _time_column(keys)
    rest = [c for i, c in enumerate(cells) if i != t and c.strip() != NEUTRAL]
    known = [c for c in rest if canonical(c.strip()) is not None]
    return bool(known) and 2 * len(known) >= len(rest)


def read(file: Path, source: str, fps: float | None, max_bytes: int | None = None) -> Take:
    """Read a table of weights; `fps`, when given, overrides the time column's rate (a ``frame`` column needs it).

    Returns
    -------
    Take
        As `offline.blendshapes.take_of` makes it: channel ``n`` the point ``(w_n, 0, 0)`` in ARKit's order,
        ``meta["format"] == "weights_csv"``.
    """
    cells, _ = read_table(file, source, max_bytes)
    keys = [c.strip().lower() for c in cells.header]
    t_col = _time_column(keys)
    channels: list[tuple[int, str]] = []
    for c, name in enumerate(cells.header):
        if c == t_col or name.strip() == NEUTRAL:
            continue
        known = canonical(name.strip())
        if known is None:
            raise TakeError(source, f"column {name!r} is no blendshape name ({LAYOUTS})")
        if any(k == known for _, k in channels):
            raise TakeError(source, f"channel {known} is in two columns")
        channels.append((c, known))
    channels.sort(key=lambda item: ARKIT_INDEX[item[1]])
    values = cells.numbers([c for c, _ in channels])
    if t_col is None or keys[t_col] in FRAME:
        fps_used, fps_from = pick_fps(
            source, None, fps, "a frame column gives no rate" if t_col is not None else "no time column"
        )
        rows = np.arange(len(values)) if t_col is None else cells.numbers([t_col])[:, 0]
        if t_col is not None:
            rows = rows - rows[0]
    else:
        times = cells.numbers([t_col])[:, 0]
        step = resolution(cells.table[:, t_col])  # what the file's digits can tell apart
        if keys[t_col] in MILLISECONDS:
            times, step = times / 1000.0, step / 1000.0
        back = np.flatnonzero(~(np.diff(times) > 0))
        if back.size:
            raise TakeError(source, f"line {cells.lines[int(back[0]) + 1]}: its time is not after the row before's")
        own, why = _rate(times, step, cells.header[t_col])
        fps_used, fps_from = pick_fps(source, own, fps, why)
        rows = (times - times[0]) * fps_used
    if not np.isfinite(rows).all():
        r = int(np.flatnonzero(~np.isfinite(rows))[0])
        column = cells.header[t_col] if t_col is not None else "time"
        raise TakeError(source, f"line {cells.lines[r]}: the time column {column!r} has no number")
    rows = np.round(rows).astype(np.int64)
    if (np.diff(rows) <= 0).any():
        r = int(np.flatnonzero(np.diff(rows) <= 0)[0]) + 1
        raise TakeError(source, f"line {cells.lines[r]}: its time is not after the row before's (at {fps_used:g} fps)")
    weights = np.full((int(rows[-1]) + 1, len(channels)), np.nan)
    weights[rows] = values
    top = float(np.nanmax(weights)) if np.isfinite(weights).any() else 0.0
    scale = 100.0 if top > 1.5 else 1.0
    names = [k for _, k in channels]
    seen = {d for d in (dialect_of(cells.header[c]) for c, _ in channels) if d is not None}
    meta = {"format": "weights_csv", "fps_from": fps_from, "layout": "table"}
    wt = WeightTake(
        weights / scale, fps_used, names, None, None, source, seen.pop() if len(seen) == 1 else "mixed", scale,
        meta=meta,
    )  # fmt: skip
    return take_of(wt)


def _rate(times: np.ndarray, step: float, column: str) -> tuple[float | None, str]:
    """The rate of an increasing time column in seconds, rows missing or not: the typical step's, refined over the
    whole span and snapped to the fewest decimals the column's printed precision (``step``) allows; (None, why)
    when it has no number or a single row."""
    if times.size < 2 or not np.isfinite(times).all():
        return None, f"column {column!r} has {'a single row' if times.size < 2 else 'empty cells'}"
    typical = float(np.median(np.diff(times)))
    span = float(times[-1] - times[0])
    frames = round(span / typical)  # the frames the span holds, at the typical step
    return snap_rate(frames / span, step, span), ""
