"""The ``.npz`` take: reads and writes a NumPy archive of plain arrays (never pickles).

Keys read: ``positions`` (T, N, 3) numeric, and optionally ``fps`` (one number), ``names`` (or
``marker_names``, N strings), ``units`` (one string, shortened by `common.unit_name`), ``faces`` (F, 3)
integer and ``valid`` (T,) bool (invalid frames become missing). Other small scalar keys are kept in
``meta["extra"]``. Nothing is read before its size is known and checked (`archive`). Keys written:
``positions``, ``fps``, ``units`` and ``names`` when the take has them.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from offline.errors import TakeError
from offline.formats.archive import TAKE_HINT, ArchiveError, open_take_archive, over_budget
from offline.formats.common import pick_fps, unit_name, written_rate
from offline.take import Take

MAX_TEXT = 1024  # characters in one name or in the units
FACES_PER_POINT = 16  # triangles per point at most (a closed triangle mesh has about 2)
EXTRA_BYTES = 1 << 12  # other scalar keys kept in meta["extra"] when at most this large


def read(file: Path, source: str, fps: float | None, max_bytes: int | None = None) -> Take:
    """Read an ``.npz`` take; `fps`, when given, overrides the archive's ``fps``; `max_bytes`, when given, replaces
    `archive.memory_budget`.

    Every key's shape, dtype and size is checked from the archive's directory and ``.npy`` headers before it
    is read (`archive.Archive`): ``positions`` at most `archive.memory_budget` bytes as float64, the other
    keys the sizes the positions imply (``valid`` (T,), ``names`` (N,) of at most `MAX_TEXT` characters,
    ``faces`` at most `FACES_PER_POINT` per point); other keys are read only when they are small scalars.

    Returns
    -------
    Take
        positions : (T, N, 3) float64, invalid frames NaN; ``meta["format"] == "npz"``, ``meta["units_raw"]``
        the stored unit text when it was shortened, ``meta["extra"]`` the other scalar keys.
    """
    archive = open_take_archive(file, source)
    with archive:
        members = archive.members
        keys = list(members)
        if "positions" not in members:
            raise TakeError(source, f"no 'positions' array (keys: {', '.join(keys) or 'none'})")

        def item(key: str) -> np.ndarray:
            try:
                return archive.read(key)
            except ArchiveError as exc:
                raise TakeError(source, str(exc)) from exc

        def objects(key: str) -> None:
            if members[key].dtype.hasobject:
                raise TakeError(source, f"key {key!r} holds Python objects; store plain arrays")

        pos = members["positions"]
        objects("positions")
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise TakeError(source, f"'positions' must have shape (T, N, 3), got {pos.shape}")
        if pos.dtype.kind not in "iuf":
            raise TakeError(source, f"'positions' must be numeric, got dtype {pos.dtype}")
        frames, points = pos.shape[:2]
        refused = over_budget(f"'positions' ({pos.describe()}, as float64)", pos.size * 8, max_bytes, TAKE_HINT)
        if refused:
            raise TakeError(source, refused)

        # Every other key is checked from its header against what the positions imply, before any is read.
        if "valid" in keys:
            m = members["valid"]
            if m.shape != (frames,) or m.dtype != np.bool_:
                raise TakeError(source, f"'valid' must be a ({frames},) bool array, got {m.dtype} {m.shape}")
        if "fps" in keys:
            objects("fps")
            m = members["fps"]
            if m.size != 1 or m.dtype.kind not in "iuf":
                raise TakeError(source, f"'fps' must be one positive number, got {m.describe()}")
        name_key = "names" if "names" in keys else "marker_names" if "marker_names" in keys else None
        for key, shape in ((name_key, (points,)), ("units", None)):
            if key is None or key not in keys:
                continue
            objects(key)
            m = members[key]
            if shape is None and (m.size != 1 or m.dtype.kind not in "US"):
                raise TakeError(source, f"'units' must be one string, got {m.describe()}")
            if shape is not None and (m.ndim != 1 or m.dtype.kind not in "US"):
                raise TakeError(source, f"{key!r} must be a 1-D string array, got {m.describe()}")
            if shape is not None and m.shape != shape:
                raise TakeError(source, f"{key!r} has {m.shape[0]} names for {points} points")
            if m.dtype.itemsize > 4 * MAX_TEXT:
                raise TakeError(
                    source,
                    f"{key!r} holds strings of {m.dtype.itemsize} bytes; at most {MAX_TEXT} characters each are read",
                )
        if "faces" in keys:
            objects("faces")
            m = members["faces"]
            if m.size and m.dtype.kind not in "iu":
                raise TakeError(source, f"'faces' must hold integer point indices, got dtype {m.dtype}")
            if m.size > 3 * FACES_PER_POINT * points:
                raise TakeError(
                    source,
                    f"'faces' {m.describe()} holds more than {FACES_PER_POINT} triangles per point ({points} points)",
                )

        positions = item("positions").astype(np.float64, copy=False)  # read_array gives a new array: no second copy
        meta: dict = {"format": "npz"}

        if "valid" in keys:
            positions[~item("valid")] = np.nan

        own_fps = None
        if "fps" in keys:
            value = item("fps")
            if not np.isfinite(value).all():
                raise TakeError(source, f"'fps' must be one positive number, got {value!r}")
            own_fps = written_rate(value.reshape(-1)[0], value.dtype)
            if own_fps <= 0:
                raise TakeError(source, f"'fps' must be a positive number, got {own_fps!r}")
        fps_used, meta["fps_from"] = pick_fps(source, own_fps, fps, "no 'fps' key")

        names = None
        if name_key is not None:
            names = [v.decode() if isinstance(v, bytes) else str(v) for v in item(name_key).tolist()]

        units = ""
        if "units" in keys:
            raw = item("units").reshape(-1)[0]
            raw = raw.decode() if isinstance(raw, bytes) else str(raw)
            units = unit_name(raw)
            if units != raw:
                meta["units_raw"] = raw

        faces = item("faces") if "faces" in keys else None

        used = {"positions", "valid", "fps", "names", "marker_names", "units", "faces"}
        meta["extra"] = {}  # other small scalar keys (a tracker's name, a video's name) for the record
        for k in keys:
            m = members[k]
            if k not in used and m.ndim == 0 and not m.dtype.hasobject and m.nbytes <= EXTRA_BYTES:
                with contextlib.suppress(TakeError):
                    meta["extra"][k] = item(k).item()
    return Take(positions, fps_used, names=names, units=units, faces=faces, source=source, meta=meta)


def write(tmp: Path, take: Take) -> None:
    """Write `take` to `tmp` as ``positions`` (float64), ``fps``, ``units`` and ``names`` when it has them."""
    arrays: dict[str, np.ndarray] = {
        "positions": take.positions,
        "fps": np.asarray(take.fps, dtype=np.float64),
        "units": np.asarray(take.units, dtype=str),
    }
    if take.names is not None:
        arrays["names"] = np.asarray(take.names, dtype=str)
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds as its bool options; every member here is an array
