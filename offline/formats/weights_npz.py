"""The weights ``.npz``: a blendshape take as a NumPy archive of plain arrays (never pickles).

Keys: ``weights`` (T, C), ``names`` (C,), ``fps``; optional ``rotations`` (T, K) with ``rotation_names`` (K,), and
``scale`` (what full activation reads, 1 when absent); nothing is read before its size is known and checked
(`archive`). `read_npz` and `write_npz` read and write an
`offline.blendshapes.WeightTake`; `read` and `write`, the registry's (`offline.formats`), the `Take` that
`offline.blendshapes.take_of` makes of it. `sniff` claims an archive by its ``weights`` member.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from offline.blendshapes import WeightTake, identify, rotation_name, take_of, to_unit, weight_take_of
from offline.errors import TakeError
from offline.formats.archive import TAKE_HINT, ArchiveError, Member, open_take_archive, over_budget
from offline.formats.common import pick_fps, written_rate
from offline.take import Take

MAX_SNIFFED = 64  # members named at most by a sniff
MAX_TEXT = 1024  # characters in one name
MAX_ROTATIONS = 64  # rotation columns at most (Live Link Face has 9)
KEYS = ("weights", "names", "fps", "scale", "rotations", "rotation_names")  # what is read; other keys are not


def sniff(head: bytes) -> bool:
    """Whether an ``.npz`` beginning with `head` holds a weight take: among the members whose local headers lie in
    `head` (the zip's members come in order, each name before its data), one is ``weights`` and none is
    ``positions`` (a take of points)."""
    names = member_names(head)
    return "weights.npy" in names and "positions.npy" not in names


def member_names(head: bytes) -> list[str]:
    """The names of a zip's members whose local headers lie within `head`, its first bytes, in order.

    Steps from one local header to the next by its stored size (zip64's extra field when the header's sizes are
    0xFFFFFFFF); stops at what it cannot step over (sizes given after the data, a header cut off, no header).
    Never raises.
    """
    names: list[str] = []
    at = 0
    while len(names) < MAX_SNIFFED and head[at : at + 4] == b"PK\x03\x04" and at + 30 <= len(head):
        flags, size, name_len, extra_len = struct.unpack_from("<2xH10xI4xHH", head, at + 4)
        start = at + 30
        if start + name_len > len(head):
            break
        names.append(head[start : start + name_len].decode("utf-8", errors="replace"))
        extra = head[start + name_len : start + name_len + extra_len]
        if flags & 0x08:  # the sizes follow the data
            break
        if size == 0xFFFFFFFF:
            size = _zip64_size(extra)
            if size is None:
                break
        at = start + name_len + extra_len + size
    return names


def _zip64_size(extra: bytes) -> int | None:
    """The compressed size in a local header's zip64 extra field (uncompressed size first, then compressed)."""
    at = 0
    while at + 4 <= len(extra):
        tag, length = struct.unpack_from("<HH", extra, at)
        if tag == 0x0001 and length >= 16 and at + 4 + 16 <= len(extra):
            return int(struct.unpack_from("<Q", extra, at + 12)[0])
        at += 4 + length
    return None


def read_npz(file: Path, source: str, fps: float | None, max_bytes: int | None = None) -> WeightTake:
    """Read an ``.npz`` weight take: ``weights`` (T, C), ``names`` (C,), ``fps``; optional ``rotations`` (T, K) with
    ``rotation_names`` (K,), and ``scale`` (what full activation reads, 1 when absent). Names of any dialect are
    mapped to Apple's; other names are kept as they are. `fps`, when given, overrides the archive's; `max_bytes`,
    when given, replaces `archive.memory_budget`.

    As for a take of points (`offline.formats.npz`), every key's shape, dtype and size is checked from the
    archive's directory and ``.npy`` headers before anything is read (`archive.Archive`): the weights and
    rotations at most `archive.memory_budget` bytes as the take's float64 (T, C, 3) positions, names of at most
    `MAX_TEXT` characters; other keys are not read.
    """
    archive = open_take_archive(file, source)
    with archive:
        members = archive.members
        for key in ("weights", "names"):
            if key not in members:
                raise TakeError(source, f"no {key!r} array (keys: {', '.join(members) or 'none'})")
        if ("rotations" in members) != ("rotation_names" in members):
            raise TakeError(source, "'rotations' and 'rotation_names' come together")
        for key in KEYS:
            if key in members and members[key].dtype.hasobject:
                raise TakeError(source, f"key {key!r} holds Python objects; store plain arrays")
        w = members["weights"]
        if w.ndim != 2 or w.dtype.kind not in "iuf":
            raise TakeError(source, f"'weights' must be a numeric (T, C) array, got {w.describe()}")
        frames, channels = w.shape
        _check_names(members["names"], "names", channels, source)
        rotations_bytes = 0
        if "rotations" in members:
            r = members["rotations"]
            if r.ndim != 2 or r.shape[0] != frames or r.dtype.kind not in "iuf":
                raise TakeError(source, f"'rotations' must be a numeric ({frames}, K) array, got {r.describe()}")
            if r.shape[1] > MAX_ROTATIONS:
                raise TakeError(source, f"'rotations' has {r.shape[1]} columns; at most {MAX_ROTATIONS} are read")
            _check_names(members["rotation_names"], "rotation_names", r.shape[1], source)
            rotations_bytes = r.size * 8
        for key in ("fps", "scale"):
            if key in members and (members[key].size != 1 or members[key].dtype.kind not in "iuf"):
                raise TakeError(source, f"{key!r} must be one positive number, got {members[key].describe()}")
        # what the take will hold: (T, C, 3) float64 positions, the (T, C) weights and the rotations
        refused = over_budget(f"'weights' ({w.describe()}, as a take's float64 positions)",
                              w.size * 8 * 4 + rotations_bytes, max_bytes, TAKE_HINT)  # fmt: skip
        if refused:
            raise TakeError(source, refused)
        try:
            arrays = {k: archive.read(k) for k in KEYS if k in members}
        except ArchiveError as exc:
            raise TakeError(source, str(exc)) from exc
    names = _strings(arrays["names"])
    mapped, dialect = identify(names)
    channels_named = [m if m is not None else n for m, n in zip(mapped, names, strict=True)]
    given_scale = _number(arrays, "scale", source)
    scale = 1.0 if given_scale is None else given_scale
    own = _number(arrays, "fps", source)
    fps_used, fps_from = pick_fps(source, own, fps, "no 'fps' key")
    rotations = rot_names = None
    if "rotations" in arrays:
        rot_names = [rotation_name(n) or n for n in _strings(arrays["rotation_names"])]
        rotations = arrays["rotations"].astype(np.float64, copy=False)
    meta = {"format": "weights_npz", "fps_from": fps_from}
    unit = to_unit(arrays["weights"], scale)
    return WeightTake(unit, fps_used, channels_named, rotations, rot_names, source, dialect, scale, None, meta)


def _check_names(m: Member, key: str, count: int, source: str) -> None:
    """`count` strings of at most `MAX_TEXT` characters, from the member's header."""
    if m.ndim != 1 or m.dtype.kind not in "US" or m.shape[0] != count:
        raise TakeError(source, f"{key!r} must be {count} strings, got {m.describe()}")
    if m.dtype.itemsize > 4 * MAX_TEXT:
        raise TakeError(source, f"{key!r} holds strings of {m.dtype.itemsize} bytes; at most {MAX_TEXT} characters "
                                "each are read")  # fmt: skip


def _strings(value: np.ndarray) -> list[str]:
    return [v.decode("utf-8", errors="replace") if isinstance(v, bytes) else str(v) for v in value.tolist()]


def _number(arrays: dict[str, np.ndarray], key: str, source: str) -> float | None:
    """The positive number stored under `key`, None when there is none."""
    if key not in arrays:
        return None
    value = arrays[key]
    if not np.isfinite(value).all() or value.reshape(-1)[0] <= 0:
        raise TakeError(source, f"{key!r} must be one positive number, got {value.reshape(-1)[0].item()!r}")
    return written_rate(value.reshape(-1)[0], value.dtype)


def write_npz(tmp: Path, take: WeightTake) -> None:
    """Write `take` as ``weights`` (float64, 0..1), ``names``, ``fps`` and, when it has them, ``rotations`` and
    ``rotation_names``."""
    arrays = {
        "weights": take.weights,
        "names": np.asarray(take.names, dtype=str),
        "fps": np.asarray(take.fps, dtype=np.float64),
    }
    if take.rotations is not None and take.rotation_names is not None:
        arrays["rotations"] = take.rotations
        arrays["rotation_names"] = np.asarray(take.rotation_names, dtype=str)
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]  # numpy's stub types **kwds as its bool options; every member here is an array


def read(file: Path, source: str, fps: float | None, max_bytes: int | None = None) -> Take:
    """The registry's reader: `read_npz` as a `Take` (`offline.blendshapes.take_of`)."""
    return take_of(read_npz(file, source, fps, max_bytes))


def write(tmp: Path, take: Take) -> None:
    """The registry's writer: `write_npz` of `offline.blendshapes.weight_take_of` (`take`)."""
    write_npz(tmp, weight_take_of(take))
