"""Blendshape takes (SPEC "Blendshape takes", B1): ARKit's 52 names, their dialects, B1's regions, `WeightTake`.

- Names. `ARKIT_NAMES` are Apple's 52 ``ARFaceAnchor.BlendShapeLocation`` names in Apple's documented order (which
  is also Epic's ``EARFaceBlendShape`` order, the order of the Live Link Face UDP packet). `canonical` maps every
  dialect onto them: Epic's and Perfect Sync's UpperCamelCase (``EyeBlinkLeft``), ``_L`` / ``_R`` suffixes
  (iFacialMocap's ``eyeBlink_L``), any letter case, and the VRM presets that correspond to one channel
  (``Blink_L``, ``blinkLeft``). `SCALES` gives the senders whose weights run 0-100 (`to_unit` brings them to 0-1).
- Regions (B1): `REGIONS` groups the analysed channels (brows, left eye, right eye, cheeks and nose, jaw, mouth,
  tongue); `GAZE` (``eyeLook*``) is passed through, like the head and eye rotations.
- `WeightTake`: weights (T, C) with canonical channel names, a frame rate, optional rotations, the dialect seen, and
  (for a Live Link Face CSV) the `offline.formats.livelink_csv.LiveLinkCsv` a writer needs to write the file back
  as it came.
- The bridge to the method (B1: regions of channels are the points): `take_of` makes a `Take` of a `WeightTake`,
  channel ``n`` a point ``(w_n, 0, 0)`` in units ``"weight"``, the `WeightTake` kept in its ``meta``; `weight_take_of`
  is its inverse for an output take, with the input's rotations, dialect, scale and CSV layout; `is_weights` tells
  such a take from a take of points.

The formats are modules of `offline.formats`: the Live Link Face CSV (`offline.formats.livelink_csv`) and the
weights ``.npz`` (`offline.formats.weights_npz`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from offline.errors import TakeError
from offline.take import Take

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


CHANNEL_BY_KEY: dict[str, str] = {name_key(n): n for n in ARKIT_NAMES}
ROTATION_BY_KEY: dict[str, str] = {name_key(n): n for n in ROTATION_NAMES}


def canonical(name: str) -> str | None:
    """Apple's name for a channel name of any dialect (``EyeBlinkLeft``, ``eyeBlink_L``, ``Blink_L``), else None."""
    key = name_key(name)
    return CHANNEL_BY_KEY.get(key) or _VRM_PRESETS.get(key)


def rotation_name(name: str) -> str | None:
    """The canonical rotation name (`ROTATION_NAMES`) of a column such as ``HeadYaw`` or ``LeftEyePitch``, else None."""
    return ROTATION_BY_KEY.get(name_key(name))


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


class FileLayout(Protocol):
    """What a format's reader keeps of a file it read, for its writer to write the file back as it came.

    Attributes
    ----------
    rows : (R,) int
        The frame each of the file's rows holds (frames without a row were missing).
    """

    @property
    def rows(self) -> np.ndarray: ...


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
    original : FileLayout | None
        What the reader kept of the file's layout, so that the format's writer writes the file back as it came
        (for a Live Link Face CSV, `offline.formats.livelink_csv.LiveLinkCsv`); None: written in a fresh layout.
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
    original: FileLayout | None = None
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


# ------------------------------------------------------------------------------------------------ the bridge

WEIGHT_UNITS = "weight"  # the units of a Take of weights (`take_of`)


def take_of(wt: WeightTake) -> Take:
    """The `Take` the method runs on (B1): channel ``n`` is a point at ``(w_n, 0, 0)``.

    Parameters
    ----------
    wt : WeightTake
        Weights (T, C).

    Returns
    -------
    Take
        positions : (T, C, 3) float64, ``[:, :, 0]`` the weights and ``[:, :, 1:]`` zero; a missing weight (NaN)
        makes all three coordinates NaN, so the missing-sample rules apply per channel. ``names`` the channels',
        ``units == "weight"``, the take's ``fps`` and ``source``; ``meta`` is ``wt.meta`` with ``kind ==
        "weights"`` and ``weight_take``, `wt` itself (for its rotations, dialect, scale and CSV layout).
    """
    positions = np.zeros((wt.frames, wt.channels, 3))
    positions[:, :, 0] = wt.weights
    positions[np.isnan(wt.weights)] = np.nan
    meta = {**wt.meta, "kind": "weights", "weight_take": wt}
    return Take(positions, wt.fps, names=list(wt.names), units=WEIGHT_UNITS, source=wt.source, meta=meta)


def weight_take_of(take: Take) -> WeightTake:
    """The `WeightTake` of a take of weights (the inverse of `take_of`, for an output take).

    Weights are ``take.positions[:, :, 0]`` (the other coordinates are not read), with the take's names (``c0,
    c1, ...`` when it has none) and rate. When ``take.meta["weight_take"]`` is there (the input's, `take_of`), its
    rotations (passed through unchanged), rotation names, dialect, scale and ``original`` (the Live Link Face CSV
    layout) come with it, so writing the output of a CSV input gives the input's header, timecodes, rotations and
    other columns, only the weight cells changed.

    Raises
    ------
    TakeError
        The take's frame count or rate is not its weight take's (the rotations and the CSV's rows would not fit).
    """
    names = take.names if take.names is not None else [f"c{n}" for n in range(take.points)]
    meta = {k: v for k, v in take.meta.items() if k not in ("kind", "weight_take")}
    weights = take.positions[:, :, 0]
    source = take.meta.get("weight_take")
    if not isinstance(source, WeightTake):
        return WeightTake(weights, take.fps, names, source=take.source, meta=meta)
    if source.frames != take.frames or source.fps != take.fps:
        raise TakeError(
            take.source,
            f"the take has {take.frames} frames at {take.fps:g} fps, the blendshape take it came from "
            f"{source.frames} at {source.fps:g}: its rotations and rows do not fit",
        )
    return WeightTake(
        weights,
        take.fps,
        names,
        source.rotations,
        source.rotation_names,
        take.source,
        source.dialect,
        source.scale,
        source.original,
        meta,
    )


def is_weights(take: Take) -> bool:
    """Whether `take` holds blendshape weights (made by `take_of`) rather than points."""
    return take.meta.get("kind") == "weights"
