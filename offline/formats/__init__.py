"""Reading and writing takes: one module per format, registered here by suffix and sniffed header.

- `npz` (``.npz``, read and write): ``positions`` (T, N, 3) and optional fps, names, units, faces, valid.
- `openface_csv` (``.csv``, read only): OpenFace 2.x FeatureExtraction, its 3D landmarks ``X_i, Y_i, Z_i``.
- `animface_csv` (``.csv``, read and write): ``frame, time_s, <name>_X, <name>_Y, <name>_Z, ...``.
- `c3d` (``.c3d``, read and write, through ezc3d): POINT data, LABELS, RATE and UNITS.

`read_take` and `write_take` pick the format from the path's suffix (case-insensitive); of the formats that
share a suffix, the first whose ``sniff`` accepts the file's first bytes reads it, else the one without a
``sniff`` (so ``.csv`` is OpenFace when its header names ``X_0, Y_0, Z_0``, AnimFace otherwise). Every
failure is a `TakeError` whose one-line message names the file and what is wrong. Writing is atomic
(`common.atomic_output`). Shared pieces: `common` (atomic output, errors, units, rates), `csv_table` (the
text table under both CSV layouts) and `archive` (an ``.npz`` whose members' sizes are checked before they are
read, also under `offline.model.Model.load`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from offline.errors import TakeError
from offline.formats import animface_csv, c3d, npz, openface_csv
from offline.formats.common import IO_ERRORS, atomic_output, one_line
from offline.take import Take

# How much of a file a sniff sees: far more than the header of any CSV layout read here.
HEAD_BYTES = 1 << 20


@dataclass(frozen=True)
class Format:
    """One take format: what it is called, the suffixes it claims and how it reads and writes.

    Attributes
    ----------
    name : str
        The format's name (its module's name).
    suffixes : tuple[str, ...]
        Lower-case suffixes with the dot (``".csv"``).
    read : callable ``(file: Path, source: str, fps: float | None) -> Take``
        `fps` is the caller's rate (already checked), None to use the file's own.
    write : callable ``(tmp: Path, take: Take) -> None`` or None
        Writes `take` to the temporary path `tmp` (same suffix as the target); None for a read-only format.
    sniff : callable ``(head: bytes) -> bool`` or None
        For formats that share a suffix: whether the file beginning with `head` (its first `HEAD_BYTES` bytes)
        is this format. None: the format reads the files of its suffix that no sniff claims.
    """

    name: str
    suffixes: tuple[str, ...]
    read: Callable[[Path, str, float | None], Take]
    write: Callable[[Path, Take], None] | None = None
    sniff: Callable[[bytes], bool] | None = None


# Registration order matters: it orders the suffixes in messages, and sniffing formats of a suffix are asked
# before its default (the one without a sniff).
FORMATS: dict[str, Format] = {
    f.name: f
    for f in (
        Format("npz", (".npz",), npz.read, npz.write),
        Format("openface_csv", (".csv",), openface_csv.read, sniff=openface_csv.sniff),
        Format("animface_csv", (".csv",), animface_csv.read, animface_csv.write),
        Format("c3d", (".c3d",), c3d.read, c3d.write),
    )
}


def suffixes(writing: bool = False) -> list[str]:
    """The suffixes of the registered formats (those with a writer when `writing`), in registration order."""
    found = [s for f in FORMATS.values() if f.write is not None or not writing for s in f.suffixes]
    return list(dict.fromkeys(found))


def format_for(path: str | os.PathLike[str], head: bytes | None = None, writing: bool = False) -> Format:
    """The format that reads (or, when `writing`, writes) `path`, chosen by its suffix and, if need be, `head`.

    Parameters
    ----------
    path : str or path-like
        The file; only its suffix (case-insensitive) is looked at.
    head : bytes | None
        The file's first bytes (up to `HEAD_BYTES`), for the sniffs of formats that share the suffix; None
        gives the suffix's default format (the first without a sniff).
    writing : bool
        Only formats with a writer; the first of the suffix is chosen, without sniffing.

    Raises
    ------
    TakeError
        A suffix that no (writing) format claims: "unknown file type ('.txt'; expected .npz, .csv or .c3d)".
    """
    return _pick(_fitting(str(path), writing), None if writing else head)


def _fitting(source: str, writing: bool) -> list[Format]:
    """The formats claiming the suffix of `source`, in registration order; a `TakeError` when there are none."""
    suffix = Path(source).suffix.lower()
    fitting = [f for f in FORMATS.values() if suffix in f.suffixes and (f.write is not None or not writing)]
    if not fitting:
        known = suffixes(writing)
        shown = f"'{Path(source).suffix}'" if Path(source).suffix else "no suffix"
        expected = ", ".join(known[:-1]) + " or " + known[-1] if len(known) > 1 else known[0]
        raise TakeError(source, f"unknown file type ({shown}; expected {expected})")
    return fitting


def _pick(fitting: list[Format], head: bytes | None) -> Format:
    """Of formats sharing a suffix, the first whose sniff claims `head`, else the first without a sniff."""
    if len(fitting) > 1 and head is not None:
        for f in fitting:
            if f.sniff is not None and f.sniff(head):
                return f
    return next((f for f in fitting if f.sniff is None), fitting[0])


def _head(file: Path) -> bytes:
    with open(file, "rb") as fh:
        return fh.read(HEAD_BYTES)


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
    fitting = _fitting(source, writing=False)  # the suffix is checked before the file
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
    try:
        head = _head(file) if len(fitting) > 1 else None  # only a shared suffix needs a look inside
        return _pick(fitting, head).read(file, source, given)
    except TakeError:
        raise
    except IO_ERRORS as exc:
        raise TakeError(source, f"cannot read the file ({one_line(exc)})") from exc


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
    fmt = format_for(target, writing=True)
    take = Take(np.asarray(positions), fps, names=names, units=str(units), source=target)
    assert fmt.write is not None  # format_for(writing=True) gives a format with a writer
    try:
        with atomic_output(path) as tmp:
            fmt.write(tmp, take)
    except TakeError:
        raise
    except IO_ERRORS + (TypeError,) as exc:
        raise TakeError(target, f"cannot write the file ({one_line(exc)})") from exc


__all__ = ["FORMATS", "HEAD_BYTES", "Format", "atomic_output", "format_for", "read_take", "suffixes", "write_take"]
