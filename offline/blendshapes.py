"""Blendshape takes (SPEC "Blendshape takes", B1): ARKit's 52 names, their dialects, B1's regions and two formats.

- Names. `ARKIT_NAMES` are Apple's 52 ``ARFaceAnchor.BlendShapeLocation`` names in Apple's documented order (which
  is also Epic's ``EARFaceBlendShape`` order, the order of the Live Link Face UDP packet). `canonical` maps every
  dialect onto them: Epic's and Perfect Sync's UpperCamelCase (``EyeBlinkLeft``), ``_L`` / ``_R`` suffixes
  (iFacialMocap's ``eyeBlink_L``), any letter case, and the VRM presets that correspond to one channel
  (``Blink_L``, ``blinkLeft``). `SCALES` gives the senders whose weights run 0-100 (`to_unit` brings them to 0-1).
- Regions (B1): `REGIONS` groups the analysed channels (brows, left eye, right eye, cheeks and nose, jaw, mouth,
  tongue); `GAZE` (``eyeLook*``) is passed through, like the head and eye rotations.
- `WeightTake`: weights (T, C) with canonical channel names, a frame rate, optional rotations, the dialect seen, and
  (for a Live Link Face CSV) the `LiveLinkCsv` a writer needs to write the file back as it came.
- Formats, shaped like the modules of `offline.formats` (``read(file, source, fps)``, ``write(tmp, take)``,
  ``sniff(head)``): the Live Link Face CSV (`read_csv`, `write_csv`) and ``.npz`` (`read_npz`, `write_npz`).

Live Link Face CSV: ``Timecode, BlendShapeCount, <52 weights>, HeadYaw ... RightEyeRoll``, columns found by name
(case-insensitive), any other column kept as text and written back untouched. ``Timecode`` is ``HH:MM:SS:FF.fff``,
``FF.fff`` counting 60ths of a second in every known file whatever the take's rate (hours may pass 24); the rate
is measured from the timecodes, and rows the app did not write are missing frames (NaN), so the gap rule applies.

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
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from offline.errors import TakeError
from offline.formats.common import IO_ERRORS, one_line, pick_fps, written_rate
from offline.formats.csv_table import header_cells, read_table

ARKIT_NAMES: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft", "eyeSquintLeft",
    "eyeWideLeft",
    "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight", "eyeSquintRight",
    "eyeWideRight",
    "jawForward", "jawLeft", "jawRight", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight", "mouthSmileLeft", "mouthSmileRight",
    "mouthFrownLeft", "mouthFrownRight", "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft",
    "mouthStretchRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthPressLeft",
    "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft", "mouthUpperUpRight",
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight",
    "tongueOut",
)  # fmt: skip
EPIC_NAMES: tuple[str, ...] = tuple(n[0].upper() + n[1:] for n in ARKIT_NAMES)  # also Perfect Sync's spelling
ARKIT_INDEX: dict[str, int] = {n: i for i, n in enumerate(ARKIT_NAMES)}

REGIONS: dict[str, tuple[str, ...]] = {
    "brows": ("browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight"),
    "left_eye": ("eyeBlinkLeft", "eyeSquintLeft", "eyeWideLeft"),
    "right_eye": ("eyeBlinkRight", "eyeSquintRight", "eyeWideRight"),
    "cheeks_nose": ("cheekPuff", "cheekSquintLeft", "cheekSquintRight", "noseSneerLeft", "noseSneerRight"),
    "jaw": ("jawForward", "jawLeft", "jawRight", "jawOpen"),
    "mouth": tuple(n for n in ARKIT_NAMES if n.startswith("mouth")),
    "tongue": ("tongueOut",),
}
GAZE: tuple[str, ...] = tuple(n for n in ARKIT_NAMES if n.startswith("eyeLook"))  # passed through (B1)

# Head and eye rotations, in the order of the Live Link Face CSV and UDP packet (radians as the app sends them).
ROTATION_NAMES: tuple[str, ...] = (
    "headYaw", "headPitch", "headRoll", "leftEyeYaw", "leftEyePitch", "leftEyeRoll",
    "rightEyeYaw", "rightEyePitch", "rightEyeRoll",
)  # fmt: skip

# Senders whose weights run 0..100 rather than 0..1 (SPEC: iFacialMocap, Rokoko).
SCALES: dict[str, float] = {"arkit": 1.0, "live_link_face": 1.0, "vmc": 1.0, "ifacialmocap": 100.0, "rokoko": 100.0}

# VRM presets that are one ARKit channel (VRM 0.x and 1.0 spellings; the other presets are passed through).
_VRM_PRESETS = {"blinkleft": "eyeBlinkLeft", "blinkright": "eyeBlinkRight"}
_SIDE_SUFFIXES = (("_l", "left"), ("_r", "right"), (".l", "left"), (".r", "right"))


def name_key(name: str) -> str:
    """The spelling-free key of a channel name: lower case, ``_L``/``_R`` as left/right, only letters and digits."""
    low = name.strip().lower()
    for suffix, side in _SIDE_SUFFIXES:
        if low.endswith(suffix):
            low = low[: -len(suffix)] + side
            break
    return "".join(ch for ch in low if ch.isalnum())


_BY_KEY = {name_key(n): n for n in ARKIT_NAMES}
_ROTATION_BY_KEY = {name_key(n): n for n in ROTATION_NAMES}


def canonical(name: str) -> str | None:
    """Apple's name for a channel name of any dialect (``EyeBlinkLeft``, ``eyeBlink_L``, ``Blink_L``), else None."""
    key = name_key(name)
    return _BY_KEY.get(key) or _VRM_PRESETS.get(key)


def rotation_name(name: str) -> str | None:
    """The canonical rotation name (`ROTATION_NAMES`) of a column such as ``HeadYaw`` or ``LeftEyePitch``, else None."""
    return _ROTATION_BY_KEY.get(name_key(name))


def dialect_of(name: str) -> str | None:
    """How `name` spells its channel: "arkit", "epic" (UpperCamelCase), "suffix" (``_L``/``_R``), "vrm" (a VRM
    preset), "other" (another letter case), or None when it is no channel."""
    found = canonical(name)
    if found is None:
        return None
    text = name.strip()
    if text in ARKIT_INDEX:
        return "arkit"
    if text in EPIC_NAMES:
        return "epic"
    if name_key(text) in _VRM_PRESETS:
        return "vrm"
    if any(text.lower().endswith(s) for s, _ in _SIDE_SUFFIXES):
        return "suffix"
    return "other"


def identify(names: Sequence[str]) -> tuple[list[str | None], str]:
    """Each name's canonical name (None when unknown) and the dialect the names share ("mixed" when several,
    "none" when no name is a channel)."""
    mapped = [canonical(n) for n in names]
    seen = {d for d in map(dialect_of, names) if d is not None}
    dialect = seen.pop() if len(seen) == 1 else ("mixed" if seen else "none")
    return mapped, dialect


def swap_sides(name: str) -> str:
    """The same channel or rotation on the other side: ``eyeBlinkLeft`` <-> ``eyeBlinkRight``, ``leftEyeYaw`` <->
    ``rightEyeYaw``; names without a side are returned as they are."""
    for a, b in (("Left", "Right"), ("Right", "Left")):
        if name.endswith(a):
            return name[: -len(a)] + b
    for a, b in (("leftEye", "rightEye"), ("rightEye", "leftEye")):
        if name.startswith(a):
            return b + name[len(a) :]
    return name


def region_of(name: str) -> str | None:
    """The B1 region of a canonical channel (a `REGIONS` key), "gaze" for ``eyeLook*``, None for other names."""
    for region, members in REGIONS.items():
        if name in members:
            return region
    return "gaze" if name in GAZE else None


def region_indices(names: Sequence[str]) -> dict[str, np.ndarray]:
    """For a take's channel names, the channel indices of each B1 region present, in `REGIONS` order (and each
    region's channels in Apple's order); gaze and unknown channels are in no region."""
    where = {n: i for i, n in enumerate(names)}
    out = {}
    for region, members in REGIONS.items():
        found = [where[m] for m in members if m in where]
        if found:
            out[region] = np.asarray(found, dtype=np.int64)
    return out


def to_unit(values: np.ndarray, scale: float) -> np.ndarray:
    """Weights of a sender whose full activation reads `scale` (`SCALES`), brought to 0..1 (float64)."""
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number, got {scale!r}")
    return np.asarray(values, dtype=np.float64) / float(scale)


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
    extras : (R, E) str
        The cells of the other columns, in column order.
    layout : str
        "upper_camel", "lower_camel" or "other" (any other spelling of the weights: no side is swapped).
    swapped, rotations_swapped : bool
        Whether the weights' / the eye rotations' Left and Right labels were swapped on reading.
    newline : str
        The file's line end. ``bom``: whether it began with a UTF-8 byte-order mark.
    """

    header_line: str
    header: tuple[str, ...]
    roles: tuple[tuple[str, str], ...]
    rows: np.ndarray
    timecodes: tuple[str, ...]
    counts: tuple[str, ...]
    extras: np.ndarray
    layout: str
    swapped: bool
    rotations_swapped: bool
    newline: str = "\n"
    bom: bool = False


@dataclass
class WeightTake:
    """A blendshape take (SPEC "Blendshape takes").

    Attributes
    ----------
    weights : (T, C) float64
        Weights, 0 neutral .. 1 full (readings slightly above 1 occur); NaN is a missing sample.
    fps : float
        Frame rate.
    names : list[str]
        One name per channel: Apple's (`ARKIT_NAMES`) where the channel is one, else as the source spelled it.
    rotations : (T, K) float64 | None
        Head and eye rotations (passed through, never analysed), NaN where missing.
    rotation_names : list[str] | None
        Their names (`ROTATION_NAMES`), K of them.
    source : str | None
        Where the take came from, for messages.
    dialect : str
        How the source spelled the channels (`identify`), e.g. "epic" or "arkit".
    scale : float
        What full activation read in the source (1 or 100); `weights` are always 0..1.
    original : LiveLinkCsv | None
        The layout of the Live Link Face CSV read, so that `write_csv` writes the file back as it came.
    meta : dict
        ``format``, ``fps_from`` and, for a CSV, ``start_s`` (the first timecode in seconds: frame ``n`` is at
        ``start_s + n / fps``).
    """

    weights: np.ndarray
    fps: float
    names: list[str]
    rotations: np.ndarray | None = None
    rotation_names: list[str] | None = None
    source: str | None = None
    dialect: str = "arkit"
    scale: float = 1.0
    original: LiveLinkCsv | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        weights = np.asarray(self.weights)
        if weights.ndim != 2 or 0 in weights.shape:
            raise TakeError(self.source, f"weights must have shape (T, C) with T, C >= 1, got {weights.shape}")
        if not np.issubdtype(weights.dtype, np.number):
            raise TakeError(self.source, f"weights must be numeric, got dtype {weights.dtype}")
        self.weights = np.ascontiguousarray(weights, dtype=np.float64)
        fps = float(self.fps)
        if not (math.isfinite(fps) and fps > 0):
            raise TakeError(self.source, f"fps must be a positive number, got {self.fps!r}")
        self.fps = fps
        self.names = [str(n) for n in self.names]
        if len(self.names) != weights.shape[1]:
            raise TakeError(self.source, f"{len(self.names)} channel names for {weights.shape[1]} channels")
        _check_unique(self.names, "channel", self.source)
        if (self.rotations is None) != (self.rotation_names is None):
            raise TakeError(self.source, "rotations and rotation_names come together")
        if self.rotations is not None and self.rotation_names is not None:
            rotations = np.asarray(self.rotations, dtype=np.float64)
            self.rotation_names = [str(n) for n in self.rotation_names]
            if rotations.shape != (weights.shape[0], len(self.rotation_names)):
                raise TakeError(
                    self.source,
                    f"rotations must have shape ({weights.shape[0]}, "
                    f"{len(self.rotation_names)}), got {rotations.shape}",
                )
            _check_unique(self.rotation_names, "rotation", self.source)
            self.rotations = np.ascontiguousarray(rotations)

    @property
    def frames(self) -> int:
        return int(self.weights.shape[0])

    @property
    def channels(self) -> int:
        return int(self.weights.shape[1])


def _check_unique(names: list[str], what: str, source: str | None) -> None:
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise TakeError(source, f"{what} names are not unique: {', '.join(dup)}")


# ---------------------------------------------------------------------------------------------- Live Link CSV

TIMECODE_RATE = 60.0  # what FF.fff counts per second in every known Live Link Face CSV
MAX_GAP_S = 60.0  # a longer gap between two rows is two takes in one file, not missing frames
PERFORMER_LEFT = ("upper_camel", "lower_camel")
_TIMECODE = re.compile(r"\s*(\d+):(\d{1,2}):(\d{1,2}):(\d{1,2}(?:\.\d*)?)\s*")
# Labels both layouts give to the same physical column (every other Left/Right label is swapped between them).
_SAME_IN_BOTH = frozenset({"jawLeft", "jawRight", "mouthLeft", "mouthRight"})


def timecode_seconds(code: str, rate: float = TIMECODE_RATE) -> float:
    """Seconds of a Live Link Face timecode ``HH:MM:SS:FF.fff`` (``FF.fff`` in 1/`rate` s; any number of hours).

    Raises
    ------
    ValueError
        Not of that form, or minutes, seconds or frames out of range.
    """
    match = _TIMECODE.fullmatch(code)
    if match is None:
        raise ValueError(f"{code!r} is not a timecode HH:MM:SS:FF.fff")
    hours, minutes, seconds = (int(g) for g in match.groups()[:3])
    frames = float(match.group(4))
    if minutes >= 60 or seconds >= 60 or frames >= rate:
        raise ValueError(f"{code!r} is not a timecode (minutes and seconds below 60, frames below {rate:g})")
    return hours * 3600.0 + minutes * 60.0 + seconds + frames / rate


def format_timecode(seconds: float, rate: float = TIMECODE_RATE) -> str:
    """The Live Link Face timecode of a time in seconds (``HH:MM:SS:FF.fff``, at least two digits of hours)."""
    thousandths = int(round(seconds * rate * 1000.0))
    per_second = int(round(rate * 1000.0))
    whole, frac = divmod(thousandths, per_second)
    minutes, secs = divmod(whole, 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours:02d}:{minutes:02d}:{secs:02d}:{frac // 1000:02d}.{frac % 1000:03d}"


def sniff_csv(head: bytes) -> bool:
    """Whether a CSV beginning with `head` is a Live Link Face take: a Timecode column and 26 or more channels."""
    cells = header_cells(head)
    keys = {name_key(c) for c in cells}
    return "timecode" in keys and sum(canonical(c) is not None for c in cells) >= len(ARKIT_NAMES) // 2


def read_csv(
    file: Path,
    source: str,
    fps: float | None,
    performer_left: str = "upper_camel",
    timecode_rate: float = TIMECODE_RATE,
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

    Returns
    -------
    WeightTake
        weights : (T, 52) in Apple's order, NaN rows at frames the file has no row for; rotations (T, K) for the
        K rotation columns present; ``original`` the file's layout; ``meta["format"] == "livelink_csv"``.

    Raises
    ------
    TakeError
        No Timecode column, no channel, a channel twice, a bad or non-increasing timecode, two rows less than
        half a frame apart, a gap longer than `MAX_GAP_S`, a cell that is not a number.
    """
    if performer_left not in PERFORMER_LEFT:
        raise ValueError(f"performer_left must be 'upper_camel' or 'lower_camel', got {performer_left!r}")
    cells, _ = read_table(file, source)
    header_line, newline, bom = _header_line(file)
    roles, layout, swapped, rot_swapped = _roles(cells.header, source, performer_left)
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
    rows, fps_used, fps_from = _place_rows(times, fps, _resolution(timecodes, timecode_rate), cells.lines, source)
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
    extra_cols = [c for c, (role, _) in enumerate(roles) if role == "extra"]
    original = LiveLinkCsv(
        header_line=header_line,
        header=tuple(cells.header),
        roles=tuple(roles),
        rows=rows,
        timecodes=tuple(timecodes),
        counts=tuple(cells.table[:, count_col].tolist()) if count_col is not None else (),
        extras=cells.table[:, extra_cols].copy(),
        layout=layout,
        swapped=swapped,
        rotations_swapped=rot_swapped,
        newline=newline,
        bom=bom,
    )
    _, dialect = identify([cells.header[c] for c in weight_cols])
    meta = {"format": "livelink_csv", "fps_from": fps_from, "start_s": float(times[0]), "layout": layout}
    names = [roles[c][1] for c in weight_cols]
    return WeightTake(weights, fps_used, names, rotations, rot_names, source, dialect, original=original, meta=meta)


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
    weights = [c for c, name in enumerate(header) if name_key(name) in _BY_KEY]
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
        channel = _BY_KEY.get(key)
        rotation = _ROTATION_BY_KEY.get(key)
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


def _resolution(timecodes: list[str], rate: float) -> float:
    """The step of the printed timecodes in seconds (their FF fraction's last digit)."""
    last = [c.strip().rpartition(":")[2] for c in timecodes]
    digits = max(len(f.rpartition(".")[2]) if "." in f else 0 for f in last)
    return 10.0**-digits / rate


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
    byte, the same rows with the same Timecode, BlendShapeCount and extra cells, each weight and rotation column
    from the channel or rotation it was read into (its sides swapped back), values as the shortest text that
    reads back to the same float64. Frames the file had no row for are not written. Any other take is written
    in the newer layout (``Timecode, BlendShapeCount, <52 weights>, HeadYaw ... RightEyeRoll``) from
    ``00:00:00:00.000``, one row per frame that has a value, zeros for absent rotations (as the app writes with
    head tracking off) and empty cells for absent channels. Channels that are no ARKit channel have no column.
    """
    layout = take.original if take.original is not None else _fresh_layout(take)
    where = {n: i for i, n in enumerate(take.names)}
    rot_where = {n: i for i, n in enumerate(take.rotation_names or [])}
    columns: list[tuple[str, int]] = []  # (source, index): "w" weights, "r" rotations, "t", "c", "x", "-"
    extra = 0
    for role, key in layout.roles:
        if role == "weight":
            columns.append(("w", where[key]) if key in where else ("-", 0))
        elif role == "rotation":
            if key in rot_where:
                columns.append(("r", rot_where[key]))
            else:
                columns.append(("0" if take.original is None else "-", 0))
        elif role == "extra":
            columns.append(("x", extra))
            extra += 1
        else:
            columns.append((role[0], 0))
    rows = layout.rows
    if rows.size and int(rows.max()) >= take.frames:
        raise TakeError(take.source, f"the take has {take.frames} frames, its layout names frame {int(rows.max())}")
    weights = take.weights[rows].tolist()
    rotations = take.rotations[rows].tolist() if take.rotations is not None else None
    with open(tmp, "w", newline="", encoding="utf-8-sig" if layout.bom else "utf-8") as fh:
        fh.write(layout.header_line + layout.newline)
        writer = csv.writer(fh, lineterminator=layout.newline)
        for r in range(rows.size):
            line = []
            for kind, j in columns:
                if kind == "w":
                    line.append(_cell(weights[r][j]))
                elif kind == "r":
                    line.append(_cell(rotations[r][j]) if rotations is not None else "")
                elif kind == "t":
                    line.append(layout.timecodes[r])
                elif kind == "c":
                    line.append(layout.counts[r] if layout.counts else str(len(ARKIT_NAMES) + 9))
                elif kind == "x":
                    line.append(str(layout.extras[r, j]))
                elif kind == "0":
                    line.append("0.0")
                else:
                    line.append("")
            writer.writerow(line)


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
        extras=np.empty((frames.size, 0), dtype=str),
        layout="upper_camel",
        swapped=False,
        rotations_swapped=False,
    )


# ------------------------------------------------------------------------------------------------------ .npz


def sniff_npz(head: bytes) -> bool:
    """Whether an ``.npz`` beginning with `head` holds a weight take (`write_npz` stores ``weights`` first)."""
    return head[:4] == b"PK\x03\x04" and b"weights.npy" in head[:4096] and b"positions.npy" not in head[:4096]


def read_npz(file: Path, source: str, fps: float | None) -> WeightTake:
    """Read an ``.npz`` weight take: ``weights`` (T, C), ``names`` (C,), ``fps``; optional ``rotations`` (T, K) with
    ``rotation_names`` (K,), and ``scale`` (what full activation reads, 1 when absent). Names of any dialect are
    mapped to Apple's; other names are kept as they are. `fps`, when given, overrides the archive's."""
    try:
        archive = np.load(file, allow_pickle=False)
    except IO_ERRORS as exc:
        raise TakeError(source, f"not a readable .npz archive ({one_line(exc)})") from exc
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise TakeError(source, "holds a single .npy array, not an .npz archive with a 'weights' key")
    with archive:
        keys = set(archive.files)
        for key in ("weights", "names"):
            if key not in keys:
                raise TakeError(source, f"no {key!r} array (keys: {', '.join(sorted(keys)) or 'none'})")
        try:
            arrays = {k: np.asarray(archive[k]) for k in keys}
        except ValueError as exc:
            raise TakeError(source, f"an array cannot be read ({one_line(exc)}); store plain arrays") from exc
    weights = arrays["weights"]
    if weights.ndim != 2 or not (np.issubdtype(weights.dtype, np.integer) or np.issubdtype(weights.dtype, np.floating)):
        raise TakeError(source, f"'weights' must be a numeric (T, C) array, got {weights.dtype} {weights.shape}")
    names = _strings(arrays["names"], "names", weights.shape[1], source)
    mapped, dialect = identify(names)
    channels = [m if m is not None else n for m, n in zip(mapped, names, strict=True)]
    _check_unique(channels, "channel", source)
    given_scale = _number(arrays, "scale", source)
    scale = 1.0 if given_scale is None else given_scale
    own = _number(arrays, "fps", source)
    fps_used, fps_from = pick_fps(source, own, fps, "no 'fps' key")
    rotations = rot_names = None
    if "rotations" in arrays or "rotation_names" in arrays:
        if "rotations" not in arrays or "rotation_names" not in arrays:
            raise TakeError(source, "'rotations' and 'rotation_names' come together")
        rotations = arrays["rotations"]
        if rotations.ndim != 2 or rotations.shape[0] != weights.shape[0] or rotations.dtype.kind not in "iuf":
            raise TakeError(
                source,
                f"'rotations' must be a numeric ({weights.shape[0]}, K) array, got {rotations.dtype} {rotations.shape}",
            )
        raw = _strings(arrays["rotation_names"], "rotation_names", rotations.shape[1], source)
        rot_names = [rotation_name(n) or n for n in raw]
        rotations = rotations.astype(np.float64)
    meta = {"format": "weights_npz", "fps_from": fps_from}
    try:
        unit = to_unit(weights, scale)
    except ValueError as exc:
        raise TakeError(source, f"'scale': {exc}") from None
    return WeightTake(unit, fps_used, channels, rotations, rot_names, source, dialect, scale, None, meta)


def _strings(value: np.ndarray, key: str, count: int, source: str) -> list[str]:
    if value.ndim != 1 or value.dtype.kind not in "US" or value.shape[0] != count:
        raise TakeError(source, f"{key!r} must be {count} strings, got {value.dtype} {value.shape}")
    return [v.decode() if isinstance(v, bytes) else str(v) for v in value.tolist()]


def _number(arrays: dict[str, np.ndarray], key: str, source: str) -> float | None:
    """The positive number stored under `key`, None when there is none."""
    if key not in arrays:
        return None
    value = arrays[key]
    if (
        value.size != 1
        or not np.issubdtype(value.dtype, np.number)
        or not np.isfinite(value).all()
        or value.reshape(-1)[0] <= 0
    ):
        raise TakeError(source, f"{key!r} must be one positive number, got {value!r}")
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
        np.savez(fh, **arrays)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------- the registry's shape


def read(file: Path, source: str, fps: float | None) -> WeightTake:
    """Read a weight take by suffix: ``.csv`` (Live Link Face, `read_csv`) or ``.npz`` (`read_npz`)."""
    return read_npz(file, source, fps) if file.suffix.lower() == ".npz" else read_csv(file, source, fps)


def write(tmp: Path, take: WeightTake) -> None:
    """Write a weight take by the suffix of `tmp`: ``.csv`` (`write_csv`) or ``.npz`` (`write_npz`)."""
    (write_npz if tmp.suffix.lower() == ".npz" else write_csv)(tmp, take)


def sniff(head: bytes) -> bool:
    """Whether a file beginning with `head` is a weight take (`sniff_csv` or `sniff_npz`)."""
    return sniff_npz(head) if head[:4] == b"PK\x03\x04" else sniff_csv(head)
