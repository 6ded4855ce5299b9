"""The Live Link Face CSV (iPhone): reads and writes ARKit blendshape weights with their head and eye rotations.

``Timecode, BlendShapeCount, <52 weights>, HeadYaw ... RightEyeRoll``, columns found by name (case-insensitive),
any other column kept as text and written back untouched. ``Timecode`` is ``HH:MM:SS:FF.fff``, ``FF.fff``
counting 60ths of a second in every known file whatever the take's rate (hours may pass 24); the rate is measured
from the timecodes, and rows the app did not write are missing frames (NaN), so the gap rule applies.

Two header layouts exist, with the same physical column order: the newer UpperCamelCase one (``EyeBlinkLeft``
first; Epic's order but with ``JawRight, JawLeft`` and ``MouthRight, MouthLeft``) and the older lowerCamelCase
one, whose every Left/Right label is swapped relative to the newer one's, except ``jawLeft/jawRight`` and
``mouthLeft/mouthRight``, which both layouts spell alike at the same positions. Which layout's left is the
performer's left is not knowable from a file: ``performer_left`` says it ("upper_camel", the default, or
"lower_camel"), and the other layout's labels are swapped on reading (and back on writing). The eye rotation
columns are named alike in both layouts and track the eye whose weights the lowerCamelCase layout calls Left
(``LeftEyeYaw`` is a linear function of the older layout's ``eyeLookInLeft / eyeLookOutLeft`` pair, the newer one's
``EyeLookInRight / EyeLookOutRight``: in all three real files, yaw over look is constant within 2%), so with
``performer_left="upper_camel"`` the ``LeftEye*`` columns are read as the right eye's rotation: channel and rotation
names always agree on the eye.

`read_csv` and `write_csv` read and write an `offline.blendshapes.WeightTake`; `read` and `write`, the registry's
(`offline.formats`), the `Take` that `offline.blendshapes.take_of` makes of it. `sniff` claims a file by its header.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from offline.blendshapes import (
    ARKIT_INDEX,
    ARKIT_NAMES,
    CHANNEL_BY_KEY,
    EPIC_NAMES,
    ROTATION_BY_KEY,
    ROTATION_NAMES,
    WeightTake,
    canonical,
    identify,
    name_key,
    swap_sides,
    take_of,
    weight_take_of,
)
from offline.errors import TakeError
from offline.formats.common import pick_fps
from offline.formats.csv_table import header_cells, read_table
from offline.formats.timecode import TIMECODE_RATE, format_timecode, timecode_resolution, timecode_seconds
from offline.take import Take

LOST_COUNT = "0"  # the BlendShapeCount of a row the app wrote while it had lost the face: "TIMECODE,0"
MAX_GAP_S = 60.0  # a longer gap between two rows is two takes in one file, not missing frames
PERFORMER_LEFT = ("upper_camel", "lower_camel")
# Labels both layouts give to the same physical column (every other Left/Right label is swapped between them).
_SAME_IN_BOTH = frozenset({"jawLeft", "jawRight", "mouthLeft", "mouthRight"})


@dataclass(frozen=True, eq=False)
class LiveLinkCsv:
    """What `write_csv` needs to write a Live Link Face CSV back as it came.

    Attributes
    ----------
    header_line : str
        The header row exactly as in the file, without its line end (written back byte for byte).
    header : tuple[str, ...]
        Its cells, stripped.
    roles : tuple[tuple[str, str], ...]
        Per column, ``(role, key)``: ``("timecode", "")``, ``("count", "")``, ``("weight", channel)``,
        ``("rotation", rotation)`` (canonical names, after any swap of sides) or ``("extra", "")``.
    rows : (R,) int
        The frame of each row of the file (frames without a row were missing).
    timecodes, counts : tuple[str, ...]
        Each row's ``Timecode`` and ``BlendShapeCount`` cell as written (counts empty without that column).
    cells : (R, columns) str | None
        Every cell of the file's rows as read (the other columns', and the text of each number, written back
        where the value is unchanged); None for a layout that was not read from a file.
    layout : str
        "upper_camel", "lower_camel" or "other" (any other spelling of the weights: no side is swapped).
    swapped, rotations_swapped : bool
        Whether the weights' / the eye rotations' Left and Right labels were swapped on reading.
    newline : str
        The file's line end. ``bom``: whether it began with a UTF-8 byte-order mark.
    lost : tuple[int, ...]
        The rows the app wrote while it had lost the face (``TIMECODE,0``): missing frames, written back so.
    """

    header_line: str
    header: tuple[str, ...]
    roles: tuple[tuple[str, str], ...]
    rows: np.ndarray
    timecodes: tuple[str, ...]
    counts: tuple[str, ...]
    cells: np.ndarray | None
    layout: str
    swapped: bool
    rotations_swapped: bool
    newline: str = "\n"
    bom: bool = False
    lost: tuple[int, ...] = ()


def sniff(head: bytes) -> bool:
    """Whether a CSV beginning with `head` is a Live Link Face take: its header has a ``Timecode`` column and a
    ``BlendShapeCount`` column or ARKit channel names (of any dialect but VRM presets)."""
    keys = {name_key(c) for c in header_cells(head)}
    return "timecode" in keys and ("blendshapecount" in keys or not keys.isdisjoint(CHANNEL_BY_KEY))


def read(
    file: Path, source: str, fps: float | None, performer_left: str | None = None, max_bytes: int | None = None
) -> Take:
    """The registry's reader: `read_csv` as a `Take` (`offline.blendshapes.take_of`); `performer_left` None is
    "upper_camel"."""
    return take_of(read_csv(file, source, fps, performer_left=performer_left or "upper_camel", max_bytes=max_bytes))


def write(tmp: Path, take: Take) -> None:
    """The registry's writer: `write_csv` of `offline.blendshapes.weight_take_of` (`take`)."""
    write_csv(tmp, weight_take_of(take))


def read_csv(
    file: Path,
    source: str,
    fps: float | None,
    performer_left: str = "upper_camel",
    timecode_rate: float = TIMECODE_RATE,
    max_bytes: int | None = None,
) -> WeightTake:
    """Read a Live Link Face CSV.

    Parameters
    ----------
    file, source : the file and its name for messages.
    fps : float | None
        The frame rate; frames are then placed at ``round((t - t0) * fps)``. None: measured from the timecodes
        (frames per step from the typical step, the rate from the frames and the span).
    performer_left : "upper_camel" or "lower_camel"
        Which header layout's Left is the performer's left; the other layout's sides are swapped on reading.
    timecode_rate : float
        What ``FF.fff`` counts per second (60 in every known file, whatever the take's rate).
    max_bytes : int | None
        The memory reading it may take (`csv_table.read_table`).

    A row of a timecode and a BlendShapeCount of 0 and nothing else (``TIMECODE,0``: the app lost the face) is a
    missing frame at its timecode, like a frame without a row; it is written back as it was.

    Returns
    -------
    WeightTake
        weights : (T, 52) in Apple's order, NaN rows at frames the file has no row for and at lost rows;
        rotations (T, K) for the K rotation columns present; ``original`` the file's layout;
        ``meta["format"] == "livelink_csv"``.

    Raises
    ------
    TakeError
        No Timecode column, no channel, a channel twice, a bad or non-increasing timecode, two rows less than
        half a frame apart, a gap longer than `MAX_GAP_S`, a cell that is not a number.
    """
    if performer_left not in PERFORMER_LEFT:
        raise ValueError(f"performer_left must be 'upper_camel' or 'lower_camel', got {performer_left!r}")
    cells, _ = read_table(file, source, max_bytes, short_row=_lost_row)
    header_line, newline, bom = _header_line(file)
    roles, layout, swapped, rot_swapped = _roles(cells.header, source, performer_left)
    if cells.short and [role for role, _ in roles[:2]] != ["timecode", "count"]:
        r = cells.short[0][0]
        raise TakeError(
            source,
            f"line {cells.lines[r]} has 2 cells (a lost face's row), but the header does not begin with "
            "Timecode, BlendShapeCount",
        )
    if not any(role == "weight" for role, _ in roles):
        raise TakeError(source, "no blendshape column (expected ARKit names such as EyeBlinkLeft)")
    tc_col = next((c for c, (role, _) in enumerate(roles) if role == "timecode"), None)
    if tc_col is None:
        raise TakeError(source, "no Timecode column (expected a Live Link Face CSV)")
    timecodes = cells.table[:, tc_col].tolist()  # written back as they are
    times = np.empty(len(timecodes))
    for r, code in enumerate(timecodes):
        try:
            times[r] = timecode_seconds(code.strip(), timecode_rate)
        except ValueError as exc:
            raise TakeError(source, f"line {cells.lines[r]}: {exc}") from None
    rows, fps_used, fps_from = _place_rows(
        times, fps, timecode_resolution(timecodes, timecode_rate), cells.lines, source
    )
    frames = int(rows[-1]) + 1

    weight_cols = sorted(
        (c for c, (role, _) in enumerate(roles) if role == "weight"), key=lambda c: ARKIT_INDEX[roles[c][1]]
    )
    weights = np.full((frames, len(weight_cols)), np.nan)
    weights[rows] = cells.numbers(weight_cols)
    rot_cols = sorted(
        (c for c, (role, _) in enumerate(roles) if role == "rotation"), key=lambda c: ROTATION_NAMES.index(roles[c][1])
    )
    rotations = rot_names = None
    if rot_cols:
        rotations = np.full((frames, len(rot_cols)), np.nan)
        rotations[rows] = cells.numbers(rot_cols)
        rot_names = [roles[c][1] for c in rot_cols]
    count_col = next((c for c, (role, _) in enumerate(roles) if role == "count"), None)
    original = LiveLinkCsv(
        header_line=header_line,
        header=tuple(cells.header),
        roles=tuple(roles),
        rows=rows,
        timecodes=tuple(timecodes),
        counts=tuple(cells.table[:, count_col].tolist()) if count_col is not None else (),
        cells=cells.table,
        layout=layout,
        swapped=swapped,
        rotations_swapped=rot_swapped,
        newline=newline,
        bom=bom,
        lost=tuple(r for r, _ in cells.short),
    )
    if len(original.lost) == len(rows):
        raise TakeError(source, "every row is a lost face's (TIMECODE,0): the take has no frame")
    _, dialect = identify([cells.header[c] for c in weight_cols])
    meta = {"format": "livelink_csv", "fps_from": fps_from, "start_s": float(times[0]), "layout": layout}
    names = [roles[c][1] for c in weight_cols]
    return WeightTake(weights, fps_used, names, rotations, rot_names, source, dialect, original=original, meta=meta)


def _lost_row(row: list[str]) -> bool:
    """Whether a row shorter than the header is the app's ``TIMECODE,0`` (it had lost the face)."""
    return len(row) == 2 and row[1].strip() == LOST_COUNT


def _header_line(file: Path) -> tuple[str, str, bool]:
    """The first non-blank line of the file without its line end, the line end, and whether a BOM came first."""
    with open(file, "rb") as fh:
        bom = fh.read(3) == b"\xef\xbb\xbf"
    with open(file, encoding="utf-8-sig", newline="") as fh:
        for line in fh:
            if line.replace(",", "").strip():  # as read_table, which skips blank rows (and rows of empty cells)
                body = line.rstrip("\r\n")
                return body, line[len(body) :] or "\n", bom
    raise TakeError(str(file), "the file is empty")  # read_table has already said so


def _roles(header: list[str], source: str, performer_left: str) -> tuple[list[tuple[str, str]], str, bool, bool]:
    """Each column's role and key, the layout, and whether weights' and eye rotations' sides were swapped."""
    weights = [c for c, name in enumerate(header) if name_key(name) in CHANNEL_BY_KEY]
    firsts = {header[c][0].isupper() for c in weights}
    plain = all("_" not in header[c] and "." not in header[c] for c in weights)
    layout = (
        ("upper_camel" if firsts == {True} else "lower_camel" if firsts == {False} else "other") if plain else "other"
    )
    swapped = layout != "other" and layout != performer_left
    # The eye rotations track the eyes of the lowerCamelCase labels (see the module's docstring).
    rot_swapped = layout != "other" and performer_left == "upper_camel"
    roles: list[tuple[str, str]] = []
    seen: dict[str, str] = {}
    for name in header:
        key = name_key(name)
        channel = CHANNEL_BY_KEY.get(key)
        rotation = ROTATION_BY_KEY.get(key)
        if key == "timecode":
            role = ("timecode", "")
        elif key == "blendshapecount":
            role = ("count", "")
        elif channel is not None:
            if swapped and channel not in _SAME_IN_BOTH:
                channel = swap_sides(channel)
            role = ("weight", channel)
        elif rotation is not None:
            role = ("rotation", swap_sides(rotation) if rot_swapped else rotation)
        else:
            role = ("extra", "")
        if role[0] != "extra":
            tag = role[1] or role[0]
            if tag in seen:
                raise TakeError(source, f"columns {seen[tag]!r} and {name!r} are both {tag}")
            seen[tag] = name
        roles.append(role)
    return roles, layout, swapped, rot_swapped


def _place_rows(
    times: np.ndarray, fps: float | None, resolution: float, lines: list[int], source: str
) -> tuple[np.ndarray, float, str]:
    """Each row's frame, the frame rate and where it came from ("argument" or "timecodes")."""
    steps = np.diff(times)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        r = int(bad[0]) + 1
        raise TakeError(source, f"line {lines[r]}: the timecode does not come after the previous row's")
    if fps is None and steps.size == 0:
        pick_fps(source, None, None, "a single row has no time step")  # raises, asking for --fps
    bad = np.flatnonzero(steps > MAX_GAP_S)
    if bad.size:
        r = int(bad[0]) + 1
        raise TakeError(
            source,
            f"line {lines[r]}: {steps[bad[0]]:.1f} s after the previous row (more than "
            f"{MAX_GAP_S:g} s: two takes in one file?)",
        )
    # The frame step: the typical step (the lower median: of steps of 1 and 2 frames, 1), or the given rate's.
    per_frame = 1.0 / fps if fps is not None else float(np.percentile(steps, 50, method="lower"))
    counts = np.rint(steps / per_frame).astype(np.int64)
    bad = np.flatnonzero(counts < 1)
    if bad.size:
        r = int(bad[0]) + 1
        raise TakeError(source, f"line {lines[r]}: less than half a frame after the previous row")
    rows = np.concatenate([[0], np.cumsum(counts)])
    if fps is not None:
        return rows, fps, "argument"
    measured = float(rows[-1] / (times[-1] - times[0]))
    tolerance = 2.0 * resolution / float(times[-1] - times[0]) * measured
    for decimals in range(7):  # the fewest decimals the timecodes' precision allows
        if abs(round(measured, decimals) - measured) <= tolerance:
            return rows, round(measured, decimals), "timecodes"
    return rows, measured, "timecodes"


def _cell(value: float) -> str:
    """The shortest text that reads back to the same float64; a missing sample is an empty cell."""
    return repr(float(value)) if math.isfinite(value) else ""


def write_csv(tmp: Path, take: WeightTake) -> None:
    """Write `take` as a Live Link Face CSV.

    A take read from such a file (``take.original`` set) is written in its layout: the same header line byte for
    byte, the same rows with the same Timecode, BlendShapeCount and other cells, each weight and rotation column
    from the channel or rotation it was read into (its sides swapped back). A cell whose value is unchanged keeps
    the file's text; a changed one is the shortest text that reads back to the same float64. Frames the file had
    no row for are not written, and a row the app wrote while it had lost the face (``TIMECODE,0``) is written
    so again, whatever values that frame has now. So a take written back unchanged is the file it was read from,
    byte for byte, unless the file had what reading drops: blank rows, quotes around cells that need none, no line
    end after the last row (then every cell is still the same). Any other take is written in the newer layout
    (``Timecode, BlendShapeCount, <52 weights>, HeadYaw ... RightEyeRoll``) from ``00:00:00:00.000``, one row per
    frame that has a value, zeros for absent rotations (as the app writes with head tracking off) and empty cells
    for absent channels. Channels that are no ARKit channel have no column.
    """
    layout = take.original if isinstance(take.original, LiveLinkCsv) else _fresh_layout(take)
    rows = layout.rows
    if rows.size and int(rows.max()) >= take.frames:
        raise TakeError(take.source, f"the take has {take.frames} frames, its layout names frame {int(rows.max())}")
    weights = take.weights[rows]
    rotations = take.rotations[rows] if take.rotations is not None else None
    where = {n: i for i, n in enumerate(take.names)}
    rot_where = {n: i for i, n in enumerate(take.rotation_names or [])}
    absent_rotation = "" if isinstance(take.original, LiveLinkCsv) else "0.0"
    columns: list[list[str]] = []
    for c, (role, key) in enumerate(layout.roles):
        original = layout.cells[:, c] if layout.cells is not None else None
        if role == "weight":
            columns.append(_texts(weights[:, where[key]], original) if key in where else [""] * rows.size)
        elif role == "rotation":
            if rotations is not None and key in rot_where:
                columns.append(_texts(rotations[:, rot_where[key]], original))
            else:
                columns.append([absent_rotation] * rows.size)
        elif role == "timecode":
            columns.append(list(layout.timecodes))
        elif role == "count":
            columns.append(list(layout.counts) if layout.counts else [str(len(ARKIT_NAMES) + 9)] * rows.size)
        else:
            columns.append(original.tolist() if original is not None else [""] * rows.size)
    lines: list = list(zip(*columns, strict=True))
    for r in layout.lost:
        lines[r] = (layout.timecodes[r], layout.counts[r] if layout.counts else LOST_COUNT)
    with open(tmp, "w", newline="", encoding="utf-8-sig" if layout.bom else "utf-8") as fh:
        fh.write(layout.header_line + layout.newline)
        csv.writer(fh, lineterminator=layout.newline).writerows(lines)


def _texts(values: np.ndarray, original: np.ndarray | None) -> list[str]:
    """The cells of a column of numbers (R,): the file's text `original` (R,) where it reads back to the same
    value, else the shortest text that does (`_cell`)."""
    if original is None:
        return [_cell(v) for v in values.tolist()]
    stripped = np.char.strip(original)
    read = np.where(stripped == "", "nan", stripped).astype(np.float64)  # as csv_table.Cells.numbers reads them
    same = (read == values) | (np.isnan(read) & np.isnan(values))
    out = original.tolist()
    for r in np.flatnonzero(~same).tolist():
        out[r] = _cell(float(values[r]))
    return out


def _fresh_layout(take: WeightTake) -> LiveLinkCsv:
    """The newer Live Link Face layout for a take that was not read from such a file (a row per frame with a value)."""
    names = list(EPIC_NAMES)
    for a, b in (("JawLeft", "JawRight"), ("MouthLeft", "MouthRight")):  # the app lists these Right first
        i, j = names.index(a), names.index(b)
        names[i], names[j] = names[j], names[i]
    rotations = [n[0].upper() + n[1:] for n in ROTATION_NAMES]
    header = ["Timecode", "BlendShapeCount", *names, *rotations]
    roles = [("timecode", ""), ("count", "")] + [("weight", canonical(n) or n) for n in names]
    roles += [("rotation", n) for n in ROTATION_NAMES]
    frames = np.flatnonzero(np.isfinite(take.weights).any(axis=1))  # a frame without a value has no row
    if frames.size == 0:
        frames = np.arange(take.frames)
    codes = tuple(format_timecode(n / take.fps) for n in frames.tolist())
    return LiveLinkCsv(
        header_line=",".join(header),
        header=tuple(header),
        roles=tuple(roles),
        rows=frames,
        timecodes=codes,
        counts=(),
        cells=None,
        layout="upper_camel",
        swapped=False,
        rotations_swapped=False,
    )
