"""The ``.npz`` take: reads and writes a NumPy archive of plain arrays (never pickles).

Keys read: ``positions`` (T, N, 3) numeric, and optionally ``fps`` (one number), ``names`` (or
``marker_names``, N strings), ``units`` (one string, shortened by `common.unit_name`), ``faces`` (F, 3)
integer and ``valid`` (T,) bool (invalid frames become missing). Other scalar keys are kept in
``meta["extra"]``. Keys written: ``positions``, ``fps``, ``units`` and ``names`` when the take has them.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from offline.errors import TakeError
from offline.formats.common import IO_ERRORS, one_line, pick_fps, unit_name, written_rate
from offline.take import Take


def read(file: Path, source: str, fps: float | None) -> Take:
    """Read an ``.npz`` take; `fps`, when given, overrides the archive's ``fps``.

    Returns
    -------
    Take
        positions : (T, N, 3) float64, invalid frames NaN; ``meta["format"] == "npz"``, ``meta["units_raw"]``
        the stored unit text when it was shortened, ``meta["extra"]`` the other scalar keys.
    """
    try:
        archive = np.load(file, allow_pickle=False)
    except IO_ERRORS as exc:
        raise TakeError(source, f"not a readable .npz archive ({one_line(exc)})") from exc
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
                raise TakeError(source, f"key {key!r} cannot be read ({one_line(exc)})") from exc
            except IO_ERRORS as exc:
                raise TakeError(source, f"key {key!r} cannot be read ({one_line(exc)})") from exc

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
            own_fps = written_rate(value.reshape(-1)[0], value.dtype)
            if own_fps <= 0:
                raise TakeError(source, f"'fps' must be a positive number, got {own_fps!r}")
        fps_used, meta["fps_from"] = pick_fps(source, own_fps, fps, "no 'fps' key")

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
            units = unit_name(raw)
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
        np.savez(fh, **arrays)  # type: ignore[arg-type]
