"""A model file's layout and its reading (SPEC step 8: ``.npz`` with JSON metadata, never unpickled): the format and
version, and every array's shape and dtype checked from the archive's headers before any is read."""

from __future__ import annotations

import numpy as np

from offline import bounded_json
from offline.errors import TakeError
from offline.formats.archive import Archive, ArchiveError, over_budget
from offline.settings import is_int, is_number

FORMAT = "facial-anticipation-model"
VERSION = 1
MAX_META_CHARS = 1 << 22  # the model's JSON metadata
MAX_DEPTH = 32  # its nesting (a model's is 4)


# Each array of a model file: its shape in the model's sizes (N points, C components, B bank entries, K references)
# and the dtype kinds it may have. "bank_rise_peak" is absent from models saved before the refined method, "bank_held"
# from those saved before it was kept.
ARRAYS: dict[str, tuple[tuple[str | int, ...], str]] = {
    "x0": (("N", 3), "f"), "axis": (("N", 3), "f"), "magnitude": (("N",), "f"), "label": (("N",), "iu"),
    "analysed": (("N",), "b"), "strength": (("C",), "f"), "amplitude": (("C",), "f"), "seeds": (("C",), "iu"),
    "reference": (("K", 3), "f"), "reference_index": (("K",), "iu"),
    "bank_component": (("B",), "iu"), "bank_sign": (("B",), "iu"), "bank_displacement": (("B", "N", 3), "f"),
    **{f"bank_{k}": (("B",), "f") for k in ("start", "end", "peak", "value", "duration", "rise_peak")},
    "bank_held": (("B",), "b"), "upper": (("N",), "f"),
}  # fmt: skip
# absent from models saved before the refined method / before the bank kept which expressions hold / of points
OPTIONAL_ARRAYS = ("bank_rise_peak", "bank_held", "upper")
SIZE_OF = {"N": "x0", "C": "amplitude", "B": "bank_component", "K": "reference_index"}  # the array giving each size


def _shown(value: object) -> str:
    text = " ".join(repr(value).split())
    return text if len(text) <= 60 else text[:57] + "..."


def read_meta(archive: Archive, source: str) -> dict:
    """The model's metadata (a JSON object), its format and version checked; TakeError for another file."""
    if "meta" not in archive.members:
        raise TakeError(source, "not a model file (no metadata)")
    m = archive.members["meta"]
    if m.ndim != 0 or m.dtype.kind not in "US" or m.dtype.itemsize > 4 * MAX_META_CHARS:
        raise TakeError(source, f"not a model file (its metadata is {m.describe()}, not one JSON text)")
    try:
        text = str(archive.read("meta"))
    except ArchiveError as exc:
        raise TakeError(source, f"damaged model file ({exc})") from None
    try:
        meta = bounded_json.loads(text, MAX_DEPTH)
    except bounded_json.TooDeepError as exc:
        raise TakeError(source, f"not a model file (its metadata is {exc})") from None
    except ValueError as exc:  # json.JSONDecodeError
        raise TakeError(source, f"not a model file (its metadata is not JSON: {exc})") from None
    if not isinstance(meta, dict):
        raise TakeError(source, f"not a model file (its metadata is a JSON {type(meta).__name__}, not an object)")
    if meta.get("format") != FORMAT:
        raise TakeError(source, f"not a model file (format {meta.get('format')!r})")
    if meta.get("version") != VERSION:
        raise TakeError(source, f"model format version {meta.get('version')}, this program reads {VERSION}")
    checks = {
        "fps": is_number,
        "frames": is_int,
        "units": lambda v: isinstance(v, str),
        "names": lambda v: v is None or isinstance(v, list) and all(isinstance(x, str) for x in v),
        "settings": lambda v: isinstance(v, dict),
    }
    for key, ok in checks.items():
        if key not in meta:
            raise TakeError(source, f"damaged model file (its metadata has no {key!r})")
        if not ok(meta[key]):
            raise TakeError(source, f"damaged model file ({key!r} is {_shown(meta[key])})")
    for key in ("a_max", "size_scale"):
        if key in meta and not is_number(meta[key]):
            raise TakeError(source, f"damaged model file ({key!r} is {_shown(meta[key])})")
    meta["frames"] = int(meta["frames"])
    return meta


def read_arrays(archive: Archive, meta: dict) -> dict[str, np.ndarray]:
    """The model's arrays, each checked from its header (shape in the model's sizes, dtype, the budget) first."""
    members = archive.members
    for key in ARRAYS:
        if key not in members and key not in OPTIONAL_ARRAYS:
            raise ValueError(f"no {key!r} array")
    sizes: dict[str, int] = {}
    for size, key in SIZE_OF.items():
        if not members[key].shape:
            raise ValueError(f"{key} is a single value, expected an array")
        sizes[size] = members[key].shape[0]
    total = 0
    for key, (dims, kinds) in ARRAYS.items():
        if key not in members:
            continue
        m = members[key]
        expected = tuple(sizes[d] if isinstance(d, str) else d for d in dims)
        if m.shape != expected:
            named = ", ".join(f"{d} = {sizes[d]} from {SIZE_OF[d]}" for d in dict.fromkeys(dims) if isinstance(d, str))
            raise ValueError(f"{key} has shape {m.shape}, expected {expected} ({named})")
        if m.dtype.kind not in kinds or m.dtype.hasobject:
            raise ValueError(f"{key} has dtype {m.dtype}, expected {_KINDS[kinds]}")
        total += m.nbytes
    n, c, b = sizes["N"], sizes["C"], sizes["B"]
    if c > n or sizes["K"] > n:
        raise ValueError(f"{c} components and {sizes['K']} references for {n} points")
    if b > c * meta["frames"]:  # each component's expressions are disjoint spans of the calibration's frames
        raise ValueError(f"a bank of {b} expressions from {c} components over {meta['frames']} frames")
    refused = over_budget(f"its arrays ({n} points, {b} bank entries)", total)
    if refused:
        raise ValueError(refused)
    return {key: archive.read(key) for key in ARRAYS if key in members}


_KINDS = {"f": "floating point", "iu": "integers", "b": "bool"}
