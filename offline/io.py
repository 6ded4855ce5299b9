"""Reading and writing takes: ``.npz``, ``.csv`` (AnimFace layout or OpenFace 2.x) and ``.c3d``.

Every failure is a `TakeError` whose one-line message names the file and what is wrong. Writing is atomic: the
data goes to a temporary file beside the target, which is renamed into place only once it is complete.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import secrets
import struct
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from offline.errors import TakeError
from offline.take import Take

SUFFIXES = (".npz", ".csv", ".c3d")

# Exceptions that mean "this file cannot be read/written" rather than a bug in this module.
_IO_ERRORS = (OSError, ValueError, EOFError, RuntimeError, zipfile.BadZipFile, zlib.error, csv.Error)

_UNIT_WORDS = {
    "px": "px", "pixel": "px", "pixels": "px",
    "mm": "mm", "millimeter": "mm", "millimeters": "mm", "millimetre": "mm", "millimetres": "mm",
    "cm": "cm", "centimeter": "cm", "centimeters": "cm", "centimetre": "cm", "centimetres": "cm",
    "m": "m", "meter": "m", "meters": "m", "metre": "m", "metres": "m",
}  # fmt: skip


def read_take(path: str | os.PathLike[str], fps: float | None = None) -> Take:
    """Read a take from a ``.npz``, ``.csv`` or ``.c3d`` file (chosen by suffix, case-insensitive).

    Parameters
    ----------
    path : str or path-like
        The file. ``.npz``: key ``positions`` (T, N, 3), optional ``fps``, ``names`` (or ``marker_names``),
        ``units``, ``faces`` (F, 3), ``valid`` (T,) bool (invalid frames become missing). ``.csv``: columns
        ``frame, time_s, <name>_X, <name>_Y, <name>_Z, ...`` (frame and time_s optional), or an OpenFace 2.x
        FeatureExtraction file (3D landmarks ``X_i, Y_i, Z_i`` in mm; rows with ``success == 0`` missing).
        ``.c3d``: POINT:LABELS, POINT:RATE, POINT:UNITS; samples with a negative residual are missing.
    fps : float | None
        Frame rate. When given it overrides the file's own rate; it is required when the file has none (a CSV
        without a regular time column).

    Returns
    -------
    Take
        positions : (T, N, 3) float64, missing samples NaN. ``meta["format"]`` names the layout read and
        ``meta["fps_from"]`` where the frame rate came from.

    Raises
    ------
    TakeError
        Missing file, unknown suffix, unreadable or corrupt file, wrong shape, no frames or points,
        non-numeric cells, no frame rate.
    """
    source = str(path)
    suffix = _suffix(source)
    file = Path(path)
    if not file.exists():
        raise TakeError(source, "no such file")
    if not file.is_file():
        raise TakeError(source, "is not a regular file")
    given = None
    if fps is not None:
        try:
            given = float(fps)
        except (TypeError, ValueError):
            given = math.nan
        if not (math.isfinite(given) and given > 0):
            raise TakeError(source, f"fps must be a positive number, got {fps!r}")
    reader = {".npz": _read_npz, ".csv": _read_csv, ".c3d": _read_c3d}[suffix]
    try:
        return reader(file, source, given)
    except TakeError:
        raise
    except _IO_ERRORS as exc:
        raise TakeError(source, f"cannot read the file ({_one_line(exc)})") from exc


def write_take(
    path: str | os.PathLike[str],
    positions: np.ndarray,
    fps: float,
    names: list[str] | None = None,
    units: str = "",
) -> None:
    """Write a take to ``.npz``, ``.csv`` (AnimFace layout) or ``.c3d``, atomically.

    Parameters
    ----------
    path : str or path-like
        Target file; its suffix (case-insensitive) picks the format. An existing file is replaced only once
        the new one is complete.
    positions : (T, N, 3) float
        Point positions; non-finite values are missing samples (empty CSV cells, C3D residual -1).
    fps : float
        Frame rate.
    names : list[str] | None
        Point names; ``p0, p1, ...`` in CSV and C3D when None.
    units : str
        Length unit, kept by ``.npz`` (``units``) and ``.c3d`` (POINT:UNITS); CSV has no place for it.

    Raises
    ------
    TakeError
        Unknown suffix or invalid take (before anything is written), or a failed write (no file is left).
    """
    target = str(path)
    suffix = _suffix(target)
    take = Take(np.asarray(positions), fps, names=names, units=str(units), source=target)
    writer = {".npz": _write_npz, ".csv": _write_csv, ".c3d": _write_c3d}[suffix]
    try:
        with atomic_output(path) as tmp:
            writer(tmp, take)
    except TakeError:
        raise
    except _IO_ERRORS + (TypeError,) as exc:
        raise TakeError(target, f"cannot write the file ({_one_line(exc)})") from exc


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a fresh temporary path beside `path` (same suffix); rename it onto `path` on success.

    On any exception the temporary file is removed and the exception propagates, so no half-written file is
    ever left at `path` (an existing file there stays as it was).
    """
    target = Path(path)
    if not target.parent.is_dir():
        raise TakeError(str(path), f"cannot write: directory {str(target.parent)!r} does not exist")
    tmp = target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp{target.suffix.lower()}")
    # O_EXCL: never clobber a stranger's file; mode 0o666 lets the umask decide, as open() would.
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


# ---------------------------------------------------------------------------------------------------- helpers


def _suffix(source: str) -> str:
    suffix = Path(source).suffix.lower()
    if suffix not in SUFFIXES:
        shown = f"'{Path(source).suffix}'" if Path(source).suffix else "no suffix"
        raise TakeError(source, f"unknown file type ({shown}; expected .npz, .csv or .c3d)")
    return suffix


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _units(raw: str) -> str:
    """Short unit name for a unit string ("pixels (x,y ...)" -> "px"); unknown strings are kept."""
    text = raw.strip()
    word = text.split("(")[0].split()[0].lower() if text and text.split("(")[0].split() else ""
    return _UNIT_WORDS.get(word, text)


def _rate(value: float, dtype: np.dtype) -> float:
    """A float32 rate (npz, C3D) read as the decimal it was written from: 59.94, not 59.9399986."""
    if dtype == np.float32:
        return float(str(np.float32(value)))
    return float(value)


def _pick_fps(source: str, own: float | None, given: float | None, why_none: str) -> tuple[float, str]:
    if given is not None:
        return given, "argument"
    if own is not None:
        return own, "file"
    raise TakeError(source, f"{why_none}; give the frame rate with --fps")


# ------------------------------------------------------------------------------------------------------- npz


def _read_npz(file: Path, source: str, fps: float | None) -> Take:
    try:
        archive = np.load(file, allow_pickle=False)
    except _IO_ERRORS as exc:
        raise TakeError(source, f"not a readable .npz archive ({_one_line(exc)})") from exc
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise TakeError(source, "holds a single .npy array, not an .npz archive with a 'positions' key")
    with archive:
        keys = list(archive.files)
        if "positions" not in keys:
            raise TakeError(source, f"no 'positions' array (keys: {', '.join(keys) or 'none'})")

        def item(key: str) -> np.ndarray:
            try:
                return np.asarray(archive[key])
            except ValueError as exc:
                if "allow_pickle" in str(exc):
                    raise TakeError(source, f"key {key!r} holds Python objects; store plain arrays") from exc
                raise TakeError(source, f"key {key!r} cannot be read ({_one_line(exc)})") from exc
            except _IO_ERRORS as exc:
                raise TakeError(source, f"key {key!r} cannot be read ({_one_line(exc)})") from exc

        positions = item("positions")
        if positions.ndim != 3 or positions.shape[2] != 3:
            raise TakeError(source, f"'positions' must have shape (T, N, 3), got {positions.shape}")
        if not (np.issubdtype(positions.dtype, np.integer) or np.issubdtype(positions.dtype, np.floating)):
            raise TakeError(source, f"'positions' must be numeric, got dtype {positions.dtype}")
        positions = positions.astype(np.float64)
        frames, points = positions.shape[:2]
        meta: dict = {"format": "npz"}

        if "valid" in keys:
            valid = item("valid")
            if valid.shape != (frames,) or valid.dtype != np.bool_:
                got = f"{valid.dtype} {valid.shape}"
                raise TakeError(source, f"'valid' must be a ({frames},) bool array, got {got}")
            positions[~valid] = np.nan

        own_fps = None
        if "fps" in keys:
            value = item("fps")
            if value.size != 1 or not np.issubdtype(value.dtype, np.number) or not np.isfinite(value).all():
                raise TakeError(source, f"'fps' must be one positive number, got {value!r}")
            own_fps = _rate(value.reshape(-1)[0], value.dtype)
            if own_fps <= 0:
                raise TakeError(source, f"'fps' must be a positive number, got {own_fps!r}")
        fps_used, meta["fps_from"] = _pick_fps(source, own_fps, fps, "no 'fps' key")

        names = None
        key = "names" if "names" in keys else "marker_names" if "marker_names" in keys else None
        if key is not None:
            value = item(key)
            if value.ndim != 1 or value.dtype.kind not in "US":
                got = f"{value.dtype} {value.shape}"
                raise TakeError(source, f"{key!r} must be a 1-D string array, got {got}")
            if value.shape[0] != points:
                raise TakeError(source, f"{key!r} has {value.shape[0]} names for {points} points")
            names = [v.decode() if isinstance(v, bytes) else str(v) for v in value.tolist()]

        units = ""
        if "units" in keys:
            value = item("units")
            if value.size != 1 or value.dtype.kind not in "US":
                raise TakeError(source, f"'units' must be one string, got {value.dtype} {value.shape}")
            raw = value.reshape(-1)[0]
            raw = raw.decode() if isinstance(raw, bytes) else str(raw)
            units = _units(raw)
            if units != raw:
                meta["units_raw"] = raw

        faces = None
        if "faces" in keys:
            faces = item("faces")
            if faces.size and not np.issubdtype(faces.dtype, np.integer):
                raise TakeError(source, f"'faces' must hold integer point indices, got dtype {faces.dtype}")

        used = {"positions", "valid", "fps", "names", "marker_names", "units", "faces"}
        meta["extra"] = {}  # other scalar keys (a tracker's name, a video's name) for the record
        for k in keys:
            with contextlib.suppress(TakeError):
                if k not in used and (value := item(k)).ndim == 0:
                    meta["extra"][k] = value.item()
    return Take(positions, fps_used, names=names, units=units, faces=faces, source=source, meta=meta)


def _write_npz(tmp: Path, take: Take) -> None:
    arrays: dict[str, np.ndarray] = {
        "positions": take.positions,
        "fps": np.asarray(take.fps, dtype=np.float64),
        "units": np.asarray(take.units, dtype=str),
    }
    if take.names is not None:
        arrays["names"] = np.asarray(take.names, dtype=str)
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------------------- csv


def _read_csv(file: Path, source: str, fps: float | None) -> Take:
    rows: list[list[str]] = []
    lines: list[int] = []
    try:
        with open(file, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            try:
                for row in reader:
                    if len(row) > 1 or (row and row[0].strip()):
                        rows.append(row)
                        lines.append(reader.line_num)
            except csv.Error as exc:
                raise TakeError(source, f"line {reader.line_num}: malformed CSV ({_one_line(exc)})") from exc
    except UnicodeDecodeError as exc:
        raise TakeError(source, "is not a UTF-8 text file") from exc
    if not rows:
        raise TakeError(source, "the file is empty")
    header = [cell.strip() for cell in rows[0]]
    body, lines = rows[1:], lines[1:]
    if not body:
        raise TakeError(source, "the take has no frames (the file has only a header)")
    for row, line in zip(body, lines, strict=True):
        if len(row) != len(header):
            raise TakeError(source, f"line {line} has {len(row)} cells, the header has {len(header)}")
    cells = _Cells(np.array(body, dtype=str), header, lines, source)
    index = _columns(header, source)
    if {"X_0", "Y_0", "Z_0"} <= index.keys():
        return _read_openface(cells, index, fps)
    return _read_animface(cells, index, fps)


@dataclass(frozen=True)
class _Cells:
    """The body of a CSV file as text, with what error messages need."""

    table: np.ndarray  # (T, columns) str
    header: list[str]
    lines: list[int]  # the file line of each row
    source: str

    def numbers(self, cols: list[int]) -> np.ndarray:
        """Columns `cols` as (T, len(cols)) float64; empty cells and ``nan`` are NaN."""
        cells = np.char.strip(self.table[:, cols])
        cells = np.where(cells == "", "nan", cells)
        try:
            return cells.astype(np.float64)
        except ValueError:
            pass
        for t, row in enumerate(cells):  # error path only: find the first offending cell for the message
            for j, cell in enumerate(row):
                try:
                    float(cell)
                except ValueError:
                    where = f"line {self.lines[t]} (frame {t}), column {self.header[cols[j]]!r}"
                    raise TakeError(self.source, f"{where}: {str(cell)!r} is not a number") from None
        raise TakeError(self.source, "a cell is not a number")

    def fps(self, col: int) -> tuple[float | None, str]:
        """The rate of time column `col` when regular, else (None, why not)."""
        times = self.numbers([col])[:, 0]
        return _fps_from_times(times, _resolution(self.table[:, col]), self.header[col])


def _read_animface(cells: _Cells, index: dict[str, int], fps: float | None) -> Take:
    source = cells.source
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
    fps_used, fps_from = _pick_fps(source, own, fps, why)
    meta = {"format": "csv", "fps_from": fps_from}
    return Take(positions, fps_used, names=list(points), units="", source=source, meta=meta)


def _read_openface(cells: _Cells, index: dict[str, int], fps: float | None) -> Take:
    source = cells.source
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
    fps_used, fps_from = _pick_fps(source, own, fps, why)
    names = [f"lm{k}" for k in range(count)]
    meta = {"format": "openface", "fps_from": fps_from}
    return Take(positions, fps_used, names=names, units="mm", source=source, meta=meta)


def _columns(header: list[str], source: str) -> dict[str, int]:
    """Column index by name; unnamed columns (a trailing comma) are ignored."""
    index: dict[str, int] = {}
    for col, name in enumerate(header):
        if not name:
            continue
        if name in index:
            raise TakeError(source, f"column {name!r} appears twice")
        index[name] = col
    return index


def _resolution(cells: np.ndarray) -> float:
    """The step of the printed decimals of a column (1e-5 for "0.01667"); 0 for exponent notation."""
    cells = np.char.lower(np.char.strip(cells))
    if (np.char.find(cells, "e") >= 0).any():
        return 0.0
    dot = np.char.find(cells, ".")
    decimals = np.where(dot >= 0, np.char.str_len(cells) - dot - 1, 0)
    return 10.0 ** -int(decimals.max())


def _fps_from_times(times: np.ndarray, resolution: float, column: str) -> tuple[float | None, str]:
    """The frame rate of a regular time column, else (None, why not).

    The rate is (T - 1) / span, snapped to the fewest decimals that the column's printed precision allows
    (AnimFace's 5-decimal times give 60, not 59.99999).
    """
    if times.size < 2:
        return None, f"a single frame has no time step in column {column!r}"
    if not np.isfinite(times).all():
        return None, f"column {column!r} has empty cells"
    steps = np.diff(times)
    if (steps <= 0).any():
        return None, f"the times in column {column!r} do not increase"
    span = float(times[-1] - times[0])
    fps_est = (times.size - 1) / span
    if np.abs(steps * fps_est - 1.0).max() > 0.01 + resolution * fps_est:
        return None, f"column {column!r} is not regular (steps {steps.min():.6g} to {steps.max():.6g} s)"
    rel_tol = max(resolution / span, 1e-12)
    for decimals in range(7):
        snapped = round(fps_est, decimals)
        if snapped > 0 and abs(snapped - fps_est) <= rel_tol * fps_est:
            return snapped, ""
    return fps_est, ""


def _write_csv(tmp: Path, take: Take) -> None:
    names = take.names if take.names is not None else [f"p{n}" for n in range(take.points)]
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


# ------------------------------------------------------------------------------------------------------- c3d


def _check_c3d(file: Path, source: str) -> None:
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
        groups = _c3d_groups(fh.read((data_start - head[0]) * 512), order)  # parameters end at the data
    if groups is None or "USED" not in groups.get("POINT", ()) or "ANALOG" not in groups:
        raise TakeError(source, "not a C3D file (its parameter section is damaged)")


def _c3d_groups(section: bytes, order: str) -> dict[str, set[str]] | None:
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


def _read_c3d(file: Path, source: str, fps: float | None) -> Take:
    import ezc3d

    _check_c3d(file, source)
    try:
        c3d = ezc3d.c3d(str(file))
    except _IO_ERRORS as exc:
        raise TakeError(source, f"not a readable C3D file ({_one_line(exc)})") from exc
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
    own = _rate(rate[0], np.dtype(np.float32)) if rate.size and rate[0] > 0 else None
    if own is None and c3d["header"]["points"]["frame_rate"] > 0:
        own = _rate(c3d["header"]["points"]["frame_rate"], np.dtype(np.float32))
    fps_used, meta["fps_from"] = _pick_fps(source, own, fps, "no frame rate (POINT:RATE is 0)")

    units_value = params["UNITS"]["value"] if "UNITS" in params else []
    units = _units(str(units_value[0])) if len(units_value) else ""
    return Take(positions, fps_used, names=names, units=units, source=source, meta=meta)


def _write_c3d(tmp: Path, take: Take) -> None:
    import ezc3d

    names = take.names if take.names is not None else [f"p{n}" for n in range(take.points)]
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
