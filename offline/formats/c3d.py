"""The ``.c3d`` take: reads and writes C3D files through ezc3d (imported only when a C3D file is read or written).

Read: POINT:LABELS (and LABELS2, ... past 255 points), POINT:RATE (else the header's rate), POINT:UNITS;
samples with a negative residual are missing. The header, the size and the chain of parameter entries are
checked first (`check`), because ezc3d can crash on a file whose numbers do not add up. Written: float
samples, POINT:RATE, LABELS (``p0, p1, ...`` when the take has no names) and UNITS; a missing sample is
written as 0 with residual -1.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np

from offline.errors import TakeError
from offline.formats.common import IO_ERRORS, one_line, pick_fps, point_names, unit_name, written_rate
from offline.take import Take


def check(file: Path, source: str) -> None:
    """Reject a file whose header, size or parameter chain do not add up: ezc3d can crash on such files."""
    size = file.stat().st_size
    with open(file, "rb") as fh:
        head = fh.read(512)
        if len(head) < 512 or head[1] != 0x50 or head[0] < 1:
            raise TakeError(source, "not a C3D file (bad header)")
        fh.seek((head[0] - 1) * 512)
        param = fh.read(4)
    if len(param) < 4 or param[3] not in (84, 85, 86):  # processor: Intel, DEC, MIPS
        raise TakeError(source, "not a C3D file (bad parameter section)")
    order = ">" if param[3] == 86 else "<"
    n_points, n_analog, first, last = struct.unpack(order + "4H", head[2:10])
    (data_start,) = struct.unpack(order + "H", head[16:18])
    if data_start <= head[0]:
        raise TakeError(source, "not a C3D file (its data would start inside its parameters)")
    sign_byte = {84: 15, 85: 13, 86: 12}[param[3]]  # the scale's sign bit: negative scale = float samples
    value_bytes = 4 if head[sign_byte] & 0x80 else 2
    frames = last - first + 1 if last >= first else 0
    needed = (data_start - 1) * 512 + frames * (4 * n_points + n_analog) * value_bytes
    if size < needed:
        raise TakeError(source, f"the C3D file is truncated ({size} bytes, its header needs {needed})")
    with open(file, "rb") as fh:
        fh.seek((head[0] - 1) * 512)
        groups = parameter_groups(fh.read((data_start - head[0]) * 512), order)  # parameters end at the data
    if groups is None or "USED" not in groups.get("POINT", ()) or "ANALOG" not in groups:
        raise TakeError(source, "not a C3D file (its parameter section is damaged)")


def parameter_groups(section: bytes, order: str) -> dict[str, set[str]] | None:
    """Group name -> parameter names of a C3D parameter section, or None when its chain of entries breaks."""
    names: dict[int, str] = {}
    params: dict[int, set[str]] = {}
    pos = 4
    while pos + 2 <= len(section) and section[pos] != 0:
        length, group = struct.unpack_from("bb", section, pos)
        end = pos + 2 + abs(length)
        if end + 2 > len(section):
            return None
        name = section[pos + 2 : end].decode("latin-1").upper()
        (offset,) = struct.unpack_from(order + "H", section, end)
        stop = end + offset if offset else len(section)
        if offset and (offset < 2 or stop > len(section)):
            return None
        if group < 0:  # a group: its description must fit before the next entry
            if end + 3 > stop or end + 3 + section[end + 2] > stop:
                return None
            names[-group] = name
        else:  # type, dimensions, values and description must fit before the next entry
            if end + 4 > stop:
                return None
            kind, ndim = struct.unpack_from("bB", section, end + 2)
            values = end + 4 + ndim
            if kind not in (-1, 1, 2, 4) or values >= stop:
                return None
            desc = values + abs(kind) * math.prod(section[end + 4 : values])
            if desc >= stop or desc + 1 + section[desc] > stop:
                return None
            params.setdefault(group, set()).add(name)
        if offset == 0:
            break
        pos = stop
    if not params.keys() <= names.keys():
        return None  # a parameter of a group that does not exist
    return {name: params.get(gid, set()) for gid, name in names.items()}


def read(file: Path, source: str, fps: float | None) -> Take:
    """Read a C3D take; `fps`, when given, overrides POINT:RATE.

    Returns
    -------
    Take
        positions : (T, N, 3) float64, negative-residual samples NaN; names from POINT:LABELS when there is
        one distinct non-empty label per point (else None, the labels kept in ``meta["c3d_labels"]``);
        ``meta["format"] == "c3d"``.
    """
    ezc3d = _ezc3d(source)
    check(file, source)
    try:
        c3d = ezc3d.c3d(str(file))
    except IO_ERRORS as exc:
        raise TakeError(source, f"not a readable C3D file ({one_line(exc)})") from exc
    points = np.asarray(c3d["data"]["points"], dtype=np.float64)  # (4, N, T)
    if points.ndim != 3 or points.shape[0] < 3:
        raise TakeError(source, f"unexpected C3D point data of shape {points.shape}")
    positions = np.ascontiguousarray(points[:3].transpose(2, 1, 0))
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"])
    if residuals.shape == (1,) + points.shape[1:]:
        positions[residuals[0].T < 0] = np.nan
    params = c3d["parameters"]["POINT"]
    meta: dict = {"format": "c3d"}

    labels: list[str] = []
    part = 1
    while (key := "LABELS" if part == 1 else f"LABELS{part}") in params:  # 255 labels per parameter
        labels.extend(str(label).strip() for label in params[key]["value"])
        part += 1
    count = positions.shape[1]
    labels = labels[:count]
    names = labels if len(labels) == count and all(labels) and len(set(labels)) == count else None
    if names is None and labels:
        meta["c3d_labels"] = labels  # incomplete or repeated labels: points go by index

    rate = np.asarray(params["RATE"]["value"]).reshape(-1) if "RATE" in params else np.zeros(0)
    own = written_rate(rate[0], np.dtype(np.float32)) if rate.size and rate[0] > 0 else None
    if own is None and c3d["header"]["points"]["frame_rate"] > 0:
        own = written_rate(c3d["header"]["points"]["frame_rate"], np.dtype(np.float32))
    fps_used, meta["fps_from"] = pick_fps(source, own, fps, "no frame rate (POINT:RATE is 0)")

    units_value = params["UNITS"]["value"] if "UNITS" in params else []
    units = unit_name(str(units_value[0])) if len(units_value) else ""
    return Take(positions, fps_used, names=names, units=units, source=source, meta=meta)


def write(tmp: Path, take: Take) -> None:
    """Write `take` to `tmp` (which must end in ``.c3d``: ezc3d appends the suffix otherwise)."""
    ezc3d = _ezc3d(str(tmp))

    names = point_names(take)
    c3d = ezc3d.c3d()
    point = c3d["parameters"]["POINT"]
    point["RATE"]["value"] = [take.fps]
    point["LABELS"]["value"] = list(names)
    point["UNITS"]["value"] = [take.units] if take.units else []
    missing = ~np.isfinite(take.positions).all(axis=2)  # (T, N)
    data = np.where(missing[..., np.newaxis], 0.0, take.positions)
    c3d["data"]["points"] = np.ascontiguousarray(data.transpose(2, 1, 0))  # (3, N, T)
    c3d["data"]["meta_points"] = {"residuals": np.where(missing.T, -1.0, 0.0)[np.newaxis]}
    c3d.write(str(tmp))  # tmp ends in ".c3d": ezc3d appends the suffix otherwise


def _ezc3d(source: str):
    """ezc3d, an extra: its absence is one line naming the file and the install command."""
    try:
        import ezc3d
    except ModuleNotFoundError:
        raise TakeError(source, "C3D files need ezc3d: pip install 'facial-anticipation[c3d]'") from None
    return ezc3d
