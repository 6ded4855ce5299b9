"""Reading and writing takes: one module per format, registered here by suffix and sniffed header.

Takes of points:

- `npz` (``.npz``, read and write): ``positions`` (T, N, 3) and optional fps, names, units, faces, valid.
- `openface_csv` (``.csv``, read only): OpenFace 2.x FeatureExtraction, its 3D landmarks ``X_i, Y_i, Z_i``.
- `animface_csv` (``.csv``, read and write): ``frame, time_s, <name>_X, <name>_Y, <name>_Z, ...``.
- `c3d` (``.c3d``, read and write, through ezc3d): POINT data, LABELS, RATE and UNITS.

Takes of blendshape weights (SPEC "Blendshape takes"), read as `offline.blendshapes.take_of` makes them (channel
``n`` the point ``(w_n, 0, 0)``, units ``"weight"``, ``meta["kind"] == "weights"``):

- `livelink_csv` (``.csv``, read and write): the Live Link Face CSV, ``Timecode, BlendShapeCount, <52 weights>,
  HeadYaw ... RightEyeRoll`` in either header layout (``performer_left`` says which layout's Left is the
  performer's); written back with the input's header, timecodes, rotations and other columns.
- `weights_npz` (``.npz``, read and write): ``weights`` (T, C), ``names``, ``fps``, optional rotations.
- `weights_csv` (``.csv``, read only): a table of a time or frame column and ARKit or MediaPipe channel names.

`read_take` and `write_take` pick the format from the path's suffix (case-insensitive); of the formats that
share a suffix, the first whose ``sniff`` accepts the file's first bytes reads it, else the one without a
``sniff`` (so ``.csv`` is Live Link Face when its header has ``Timecode`` and ``BlendShapeCount`` or ARKit
channel names, a weights table when at least half its columns but a time one are channel names, OpenFace when
it names ``X_0, Y_0, Z_0``, AnimFace otherwise; ``.npz`` holds weights when it has a
``weights`` member and no ``positions``). A take is written by the first writer of its suffix for its kind
(`take_kind`: points, or weights): a take of weights to ``.csv`` is a Live Link Face CSV, to ``.npz`` a weights
archive. Every failure is a `TakeError` whose one-line message names the file and what is wrong. Writing is
atomic (`common.atomic_output`). Shared pieces: `common` (atomic output, errors, units, rates), `csv_table` (the
text table under every CSV layout) and `archive` (an ``.npz`` whose members' sizes are checked before they are
read, also under `offline.model.Model.load`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from offline.blendshapes import WEIGHT_UNITS, is_weights
from offline.errors import TakeError
from offline.files import check_input
from offline.formats import animface_csv, c3d, livelink_csv, npz, openface_csv, weights_csv, weights_npz
from offline.formats.common import IO_ERRORS, atomic_output, check_values, one_line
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
    read : callable ``(file: Path, source: str, fps: float | None, **options) -> Take``
        `fps` is the caller's rate (already checked), None to use the file's own; `options` are those of
        `read_take`'s that the format names in `options`, when given.
    write : callable ``(tmp: Path, take: Take) -> None`` or None
        Writes `take` to the temporary path `tmp` (same suffix as the target); None for a read-only format.
    sniff : callable ``(head: bytes) -> bool`` or None
        For formats that share a suffix: whether the file beginning with `head` (its first `HEAD_BYTES` bytes)
        is this format. None: the format reads the files of its suffix that no sniff claims.
    kind : str
        What it holds: "points" or "weights" (blendshape weights, `offline.blendshapes.take_of`).
    title : str
        What it is called in messages and help texts ("Live Link Face"); empty when the suffix says it.
    options : tuple[str, ...]
        The keyword options of `read_take` its reader takes (``"performer_left"``).
    """

    name: str
    suffixes: tuple[str, ...]
    read: Callable[..., Take]
    write: Callable[[Path, Take], None] | None = None
    sniff: Callable[[bytes], bool] | None = None
    kind: str = "points"
    title: str = ""
    options: tuple[str, ...] = ()


# Registration order matters: it orders the suffixes in messages, and sniffing formats of a suffix are asked
# before its default (the one without a sniff).
FORMATS: dict[str, Format] = {
    f.name: f
    for f in (
        Format("npz", (".npz",), npz.read, npz.write, title="points", options=("max_bytes",)),
        Format("weights_npz", (".npz",), weights_npz.read, weights_npz.write, weights_npz.sniff, "weights",
               "blendshape weights", ("max_bytes",)),
        Format("livelink_csv", (".csv",), livelink_csv.read, livelink_csv.write, livelink_csv.sniff, "weights",
               "Live Link Face", ("performer_left", "max_bytes")),
        Format("weights_csv", (".csv",), weights_csv.read, sniff=weights_csv.sniff, kind="weights",
               title="a table of time and blendshape weights", options=("max_bytes",)),
        Format("openface_csv", (".csv",), openface_csv.read, sniff=openface_csv.sniff, title="OpenFace 2.x",
               options=("max_bytes",)),
        Format("animface_csv", (".csv",), animface_csv.read, animface_csv.write, title="AnimFace",
               options=("max_bytes",)),
        Format("c3d", (".c3d",), c3d.read, c3d.write),
    )
}  # fmt: skip
KINDS = {"points": "points", "weights": "blendshape weights"}  # a take's kind, and what messages call it
PERFORMER_LEFT = livelink_csv.PERFORMER_LEFT


def suffixes(writing: bool = False, kind: str | None = None) -> list[str]:
    """The suffixes of the registered formats (those with a writer when `writing`, of `kind` when given), in
    registration order."""
    found = [
        s
        for f in FORMATS.values()
        if (f.write is not None or not writing) and kind in (None, f.kind)
        for s in f.suffixes
    ]
    return list(dict.fromkeys(found))


def described(writing: bool = False, kind: str | None = None) -> str:
    """The suffixes with the formats behind them, for messages and help texts: ``".npz (points or blendshape
    weights), .csv (Live Link Face, OpenFace 2.x or AnimFace) or .c3d"``."""
    parts = []
    for suffix in suffixes(writing, kind):
        titles = [
            f.title
            for f in FORMATS.values()
            if suffix in f.suffixes and f.title and (f.write is not None or not writing) and kind in (None, f.kind)
        ]
        parts.append(f"{suffix} ({_listed(titles)})" if titles else suffix)
    return _listed(parts)


def _listed(items: list[str]) -> str:
    return ", ".join(items[:-1]) + " or " + items[-1] if len(items) > 1 else "".join(items)


def take_kind(take: Take) -> str:
    """ "weights" for a take of blendshape weights (`offline.blendshapes.is_weights`, or units ``"weight"``),
    else "points": which writers can write it."""
    return "weights" if is_weights(take) or take.units == WEIGHT_UNITS else "points"


def format_for(
    path: str | os.PathLike[str], head: bytes | None = None, writing: bool = False, kind: str = "points"
) -> Format:
    """The format that reads (or, when `writing`, writes) `path`, chosen by its suffix and, if need be, `head`.

    Parameters
    ----------
    path : str or path-like
        The file; only its suffix (case-insensitive) is looked at.
    head : bytes | None
        The file's first bytes (up to `HEAD_BYTES`), for the sniffs of formats that share the suffix; None
        gives the suffix's default format (the first without a sniff).
    writing : bool
        Only formats with a writer; the first of the suffix for `kind` is chosen, without sniffing.
    kind : str
        When `writing`, what the take holds (`take_kind`): "points" or "weights".

    Raises
    ------
    TakeError
        A suffix that no (writing) format claims: "unknown file type ('.txt'; expected .npz, .csv or .c3d)"; when
        `writing`, a suffix whose writers are all of another kind ("a take of blendshape weights cannot be written
        as .c3d (write .npz or .csv (Live Link Face))").
    """
    fitting = _fitting(str(path), writing)
    if not writing:
        return _pick(fitting, head)
    of_kind = [f for f in fitting if f.kind == kind]
    if not of_kind:
        shown = Path(str(path)).suffix
        raise TakeError(
            str(path),
            f"a take of {KINDS[kind]} cannot be written as {shown} (write {described(writing=True, kind=kind)})",
        )
    return of_kind[0]


def _fitting(source: str, writing: bool) -> list[Format]:
    """The formats claiming the suffix of `source`, in registration order; a `TakeError` when there are none."""
    suffix = Path(source).suffix.lower()
    fitting = [f for f in FORMATS.values() if suffix in f.suffixes and (f.write is not None or not writing)]
    if not fitting:
        shown = f"'{Path(source).suffix}'" if Path(source).suffix else "no suffix"
        raise TakeError(source, f"unknown file type ({shown}; expected {_listed(suffixes(writing))})")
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


def read_take(
    path: str | os.PathLike[str],
    fps: float | None = None,
    performer_left: str | None = None,
    max_bytes: int | None = None,
) -> Take:
    """Read a take from a ``.npz``, ``.csv`` or ``.c3d`` file (chosen by suffix, case-insensitive).

    Parameters
    ----------
    path : str or path-like
        The file. ``.npz``: key ``positions`` (T, N, 3), optional ``fps``, ``names`` (or ``marker_names``),
        ``units``, ``faces`` (F, 3), ``valid`` (T,) bool (invalid frames become missing); or blendshape
        ``weights`` (T, C) with ``names``, ``fps`` and optional ``rotations``, ``rotation_names``, ``scale``.
        ``.csv``: a Live Link Face CSV (``Timecode, BlendShapeCount, <ARKit weights>, HeadYaw ...``; rows the app
        did not write are missing frames), columns ``frame, time_s, <name>_X, <name>_Y, <name>_Z, ...`` (frame and
        time_s optional), or an OpenFace 2.x FeatureExtraction file (3D landmarks ``X_i, Y_i, Z_i`` in mm; rows
        with ``success == 0`` missing). ``.c3d``: POINT:LABELS, POINT:RATE, POINT:UNITS; samples with a negative
        residual are missing.
    fps : float | None
        Frame rate. When given it overrides the file's own rate; it is required when the file has none (a CSV
        without a regular time column).
    performer_left : "upper_camel", "lower_camel" or None
        For a Live Link Face CSV: which header layout's Left is the performer's left (the newer UpperCamelCase
        ``EyeBlinkLeft`` one, the default, or the older lowerCamelCase one); the other layout's sides are
        swapped. Other formats ignore it.
    max_bytes : int | None
        The memory reading the take may take: the ``.npz`` formats' arrays as float64, a CSV's cells as they are
        read (`csv_table.read_table`); None is `archive.memory_budget` (4 GiB, or half the memory available if
        less). ``--max-take-mb`` on the command lines.

    Returns
    -------
    Take
        positions : (T, N, 3) float64, missing samples NaN. ``meta["format"]`` names the layout read and
        ``meta["fps_from"]`` where the frame rate came from. A take of blendshape weights is
        `offline.blendshapes.take_of` of the `WeightTake` read (channel ``n`` the point ``(w_n, 0, 0)``, units
        ``"weight"``, ``meta["kind"] == "weights"``, ``meta["weight_take"]``).

    Raises
    ------
    TakeError
        Missing file, a path that is not a regular file (a FIFO, a device, a folder: refused before it is opened),
        unknown suffix, unreadable or corrupt file, wrong shape, no frames or points, non-numeric cells, no frame
        rate, a `performer_left` that is neither layout, a file larger than `max_bytes` allows, a sample larger
        than `common.MAX_SAMPLE` in magnitude (`common.check_values`).
    """
    source = str(path)
    fitting = _fitting(source, writing=False)  # the suffix is checked before the file
    file = Path(path)
    check_input(file)  # a FIFO would block open() for ever, a device never end
    given = None
    if fps is not None:
        try:
            given = float(fps)
        except (TypeError, ValueError):
            given = math.nan
        if not (math.isfinite(given) and given > 0):
            raise TakeError(source, f"fps must be a positive number, got {fps!r}")
    if performer_left is not None and performer_left not in PERFORMER_LEFT:
        raise TakeError(source, f"performer_left must be 'upper_camel' or 'lower_camel', got {performer_left!r}")
    if max_bytes is not None and not max_bytes > 0:
        raise TakeError(source, f"the memory budget must be positive, got {max_bytes} bytes")
    options: dict = {"performer_left": performer_left} if performer_left is not None else {}
    if max_bytes is not None:
        options["max_bytes"] = int(max_bytes)
    try:
        head = _head(file) if len(fitting) > 1 else None  # only a shared suffix needs a look inside
        fmt = _pick(fitting, head)
        take = fmt.read(file, source, given, **{k: v for k, v in options.items() if k in fmt.options})
        check_values(take)
        return take
    except TakeError:
        raise
    except IO_ERRORS as exc:
        raise TakeError(source, f"cannot read the file ({one_line(exc)})") from exc


def write_take(
    path: str | os.PathLike[str],
    positions: np.ndarray | Take,
    fps: float | None = None,
    names: list[str] | None = None,
    units: str = "",
) -> None:
    """Write a take atomically: ``write_take(path, take)`` or ``write_take(path, positions, fps, names, units)``.

    Parameters
    ----------
    path : str or path-like
        Target file; its suffix (case-insensitive) and the take's kind (`take_kind`) pick the format: a take of
        points to ``.npz``, ``.csv`` (AnimFace layout) or ``.c3d``; a take of blendshape weights to ``.csv`` (Live
        Link Face; the input's layout, timecodes and rotations when it was read from one, see
        `offline.blendshapes.weight_take_of`) or ``.npz`` (``weights``). An existing file is replaced only once
        the new one is complete.
    positions : Take, or (T, N, 3) float
        The take; or its point positions (non-finite values are missing samples: empty CSV cells, C3D residual
        -1), with `fps`, `names` and `units` beside them (units ``"weight"``: a take of weights).
    fps : float
        Frame rate (with `positions`; a take has its own).
    names : list[str] | None
        Point names; ``p0, p1, ...`` in CSV and C3D when None.
    units : str
        Length unit, kept by ``.npz`` (``units``) and ``.c3d`` (POINT:UNITS); CSV has no place for it.

    Raises
    ------
    TakeError
        Unknown suffix, a suffix with no writer for the take's kind (blendshape weights to ``.c3d``) or invalid
        take (before anything is written), or a failed write (no file is left).
    """
    target = str(path)
    if isinstance(positions, Take):
        if fps is not None or names is not None or units:
            raise TypeError("write_take(path, take) takes no fps, names or units: the take has its own")
        fmt = format_for(target, writing=True, kind=take_kind(positions))  # the suffix before the take
        take = replace(positions, source=target)
    else:
        if fps is None:
            raise TypeError("write_take(path, positions, fps, ...) needs the frame rate")
        kind = "weights" if units == WEIGHT_UNITS else "points"
        fmt = format_for(target, writing=True, kind=kind)
        meta = {"kind": "weights"} if kind == "weights" else {}
        take = Take(np.asarray(positions), fps, names=names, units=str(units), source=target, meta=meta)
    assert fmt.write is not None  # format_for(writing=True) gives a format with a writer
    try:
        with atomic_output(path) as tmp:
            fmt.write(tmp, take)
    except TakeError:
        raise
    except IO_ERRORS + (TypeError,) as exc:
        raise TakeError(target, f"cannot write the file ({one_line(exc)})") from exc


__all__ = [
    "FORMATS",
    "HEAD_BYTES",
    "KINDS",
    "PERFORMER_LEFT",
    "Format",
    "atomic_output",
    "described",
    "format_for",
    "read_take",
    "suffixes",
    "take_kind",
    "write_take",
]
