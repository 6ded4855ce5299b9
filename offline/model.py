"""The learned model (SPEC step 8) and every setting of the method, saved without pickle."""

from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import TypeGuard

import numpy as np

from offline.errors import TakeError
from offline.filtering import FilterSpec
from offline.formats.archive import Archive, ArchiveError, human, over_budget
from offline.formats.common import atomic_output
from offline.graph import PoseProjection, Thresholds
from offline.take import MAX_FPS

FORMAT = "facial-anticipation-model"
VERSION = 1

# Bounds on what settings may imply (a tampered or mistyped model must not make the stream allocate terabytes).
MAX_SECONDS = 600.0  # every duration setting: 10 minutes at most
MAX_GAINS = 12  # mrf bands (the filter then reaches 8190 frames)
MAX_SIGMA = 2048.0  # gaussian sigma in frames (it reaches 8192)
MAX_LIVE_BYTES = 1 << 30  # the live processor's buffers that a model implies (`Model.live_bytes`)
MAX_META_CHARS = 1 << 22  # the model's JSON metadata


METHODS = ("refined", "paper")
BANK_KEYS = ("component", "sign", "start", "end", "peak", "value", "duration", "displacement", "rise_peak")


@dataclass(frozen=True)
class Refinements:
    """The thresholds of the refined method (README, "The refined method"), with their defaults.

    ``min_trigger_points`` and ``min_rise_s`` (R1: blinks and twitches neither trigger nor take part),
    ``onset_speed`` and ``onset_max_s`` (R2: the onset at rest), ``max_anticipation_s`` (R3: the wind-up's
    longest duration), ``hold_s`` (R3: the key pose reads before the next wind-up), ``falloff`` (R5: the
    locality radius, in median point spacings), ``late_fraction`` (R8: the share of a rise already covered
    that makes a decision too late), ``moving_ratio`` (R10: a participant moving at the onset) and
    ``peak_fraction`` (R10: the key pose arrives when this share of the peak is reached, or at an earlier arrival
    at ``hump_fraction`` of it that falls back by ``hump_drop`` of itself; ``hump_fraction`` 1 turns that off)
    and ``min_size_ratio`` (R1: a trigger's size is at least this share of the calibration take's largest, so
    that a twitch of one marker never reserves the time of a large action that a live decision cannot see coming
    yet).
    """

    min_trigger_points: int = 1
    min_rise_s: float = 0.25
    min_size_ratio: float = 0.15
    onset_speed: float = 0.1
    onset_max_s: float = 0.5
    max_anticipation_s: float = 0.4
    hold_s: float = 0.75
    falloff: float = 1.0
    late_fraction: float = 0.25
    moving_ratio: float = 0.25
    peak_fraction: float = 0.95
    hump_fraction: float = 0.4
    hump_drop: float = 0.25

    def checks(self) -> list[tuple[bool, str]]:
        return [
            (self.min_trigger_points >= 1, f"min_trigger_points must be at least 1, got {self.min_trigger_points}"),
            (0 <= self.min_rise_s <= MAX_SECONDS,
             f"min_rise must lie in [0, {MAX_SECONDS:g}] s, got {self.min_rise_s}"),
            (0 <= self.min_size_ratio <= 1, f"min_size_ratio must lie in [0, 1], got {self.min_size_ratio}"),
            (0 <= self.onset_speed <= 1, f"onset_speed must lie in [0, 1], got {self.onset_speed}"),
            (0 <= self.onset_max_s <= MAX_SECONDS,
             f"onset_max must lie in [0, {MAX_SECONDS:g}] s, got {self.onset_max_s}"),
            (self.max_anticipation_s > 0, f"max_anticipation must be positive, got {self.max_anticipation_s}"),
            (self.max_anticipation_s <= MAX_SECONDS,
             f"max_anticipation must be at most {MAX_SECONDS:g} s, got {self.max_anticipation_s}"),
            (0 <= self.hold_s <= MAX_SECONDS, f"hold must lie in [0, {MAX_SECONDS:g}] s, got {self.hold_s}"),
            (self.falloff >= 0, f"falloff must be at least 0, got {self.falloff}"),
            (0 < self.late_fraction <= 1, f"late_fraction must lie in (0, 1], got {self.late_fraction}"),
            (self.moving_ratio >= 0, f"moving_ratio must be at least 0, got {self.moving_ratio}"),
            (0 < self.peak_fraction <= 1, f"peak_fraction must lie in (0, 1], got {self.peak_fraction}"),
            (0 < self.hump_fraction <= 1, f"hump_fraction must lie in (0, 1], got {self.hump_fraction}"),
            (0 < self.hump_drop <= 1, f"hump_drop must lie in (0, 1], got {self.hump_drop}"),
        ]

    def to_json(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Settings:
    """Every choice of SPEC steps 1-12, with SPEC.md's defaults.

    Learning: ``stabilize`` (reference points, names or indices), ``neutral`` (frame, ``(a, b)`` range or
    ``"median"``), ``filter``, ``static_ratio``, ``theta`` (degrees), ``linkage``, ``connectivity``, ``knn``
    and the segment ``thresholds``. Choosing and blending: ``select``, ``vote_weight``, ``w1``, ``w2``,
    ``eps_s``, ``ratio`` (rho) and ``max_gain``; ``method`` (``"refined"``, the default, or ``"paper"``,
    SPEC 9-12 as written) and the refined method's thresholds ``refined``.
    """

    stabilize: tuple[str, ...] = ()
    neutral: int | tuple[int, int] | str = 0
    filter: FilterSpec = field(default_factory=FilterSpec)
    static_ratio: float = 0.05
    theta: float = 20.0
    linkage: str = "seed"
    connectivity: str = "any"
    knn: int = 8
    thresholds: Thresholds = field(default_factory=Thresholds)
    select: str = "vote"
    vote_weight: str = "difference"
    w1: float = 1.0
    w2: float = 1.0
    eps_s: float = 0.1
    ratio: float = 1.0 / 3.0
    max_gain: float = 2.0
    max_gap_s: float = 0.25
    method: str = "refined"
    refined: Refinements = field(default_factory=lambda: Refinements())

    def __post_init__(self) -> None:
        self._check_filter()
        th = self.thresholds
        checks = [
            (self.linkage in ("seed", "chain"), f"linkage must be 'seed' or 'chain', got {self.linkage!r}"),
            (
                self.connectivity in ("any", "mesh", "knn"),
                f"connectivity must be 'any', 'mesh' or 'knn', got {self.connectivity!r}",
            ),
            (self.select in ("vote", "max"), f"select must be 'vote' or 'max', got {self.select!r}"),
            (
                self.vote_weight in ("difference", "literal"),
                f"vote_weight must be 'difference' or 'literal', got {self.vote_weight!r}",
            ),
            (0 < self.ratio < 1, f"ratio must lie in (0, 1), got {self.ratio}"),
            (0 <= self.theta <= 90, f"theta must lie in [0, 90] degrees, got {self.theta}"),
            (0 <= self.static_ratio < 1, f"static_ratio must lie in [0, 1), got {self.static_ratio}"),
            (self.max_gain > 0, f"max_gain must be positive, got {self.max_gain}"),
            (self.eps_s > 0, f"eps must be positive, got {self.eps_s}"),
            (self.eps_s <= MAX_SECONDS, f"eps must be at most {MAX_SECONDS:g} s, got {self.eps_s}"),
            (self.knn >= 1, f"knn must be at least 1, got {self.knn}"),
            (self.thresholds.neutral_band >= 0, "neutral_band must be at least 0"),
            (th.max_expression_s > 0, "max_expression must be positive"),
            (th.max_expression_s <= MAX_SECONDS,
             f"max_expression must be at most {MAX_SECONDS:g} s (10 minutes), got {th.max_expression_s:g}"),
            (self.thresholds.amp_ratio >= 0, f"amp_ratio must be at least 0, got {self.thresholds.amp_ratio}"),
            (self.thresholds.trigger_ratio >= 0,
             f"trigger_ratio must be at least 0, got {self.thresholds.trigger_ratio}"),
            (self.thresholds.min_frames >= 0, f"min_frames must be at least 0, got {self.thresholds.min_frames}"),
            (self.w1 >= 0 and self.w2 >= 0, f"w1 and w2 must be at least 0, got {self.w1}, {self.w2}"),
            (0 <= self.max_gap_s <= MAX_SECONDS, f"max_gap must lie in [0, {MAX_SECONDS:g}] s, got {self.max_gap_s}"),
            (self.method in METHODS, f"method must be one of {', '.join(METHODS)}, got {self.method!r}"),
            *self.refined.checks(),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)

    def _check_filter(self) -> None:
        """The filter's reach bounds the stream's raw ring and its least lookahead: at most 8192 frames."""
        f = self.filter
        gains = tuple(f.gains)
        if len(gains) > MAX_GAINS:
            raise ValueError(f"the filter has {len(gains)} gains; at most {MAX_GAINS}")
        if not all(isinstance(g, int | float) and math.isfinite(g) for g in gains):
            raise ValueError(f"the filter's gains must be finite numbers, got {list(gains)}")
        if not (isinstance(f.sigma, int | float) and 0 < f.sigma <= MAX_SIGMA):
            raise ValueError(f"sigma must lie in (0, {MAX_SIGMA:g}] frames, got {f.sigma}")

    def to_json(self) -> dict:
        d = asdict(self)
        d["filter"] = self.filter.to_json()
        d["thresholds"] = self.thresholds.to_json()
        d["refined"] = self.refined.to_json()
        d["stabilize"] = list(self.stabilize)
        d["neutral"] = list(self.neutral) if isinstance(self.neutral, tuple) else self.neutral
        return d

    @classmethod
    def from_json(cls, d: dict) -> Settings:
        """Settings from :meth:`to_json`'s dict; every value must have its field's type.

        Raises
        ------
        ValueError
            A value of the wrong type (``"theta": "abc"``), a missing ``filter``, ``thresholds``, ``stabilize``
            or ``neutral``, or a value out of range (as the constructor checks).
        """
        d = _json_object(d, "settings")
        for key in ("filter", "thresholds", "stabilize", "neutral"):
            if key not in d:
                raise ValueError(f"the settings have no {key!r}")
        out = _json_fields(cls, d, "", skip=("neutral",))
        filt = _json_object(d["filter"], "filter")
        gains = filt.get("gains")
        if not isinstance(gains, list) or not all(_is_number(g) for g in gains):
            raise ValueError(f"filter gains must be a list of numbers, got {gains!r}")
        kind, sigma = filt.get("kind"), filt.get("sigma")
        if not isinstance(kind, str) or not _is_number(sigma):
            raise ValueError(f"the filter must have a kind (text) and a sigma (a number), got {filt!r}")
        out["filter"] = FilterSpec(kind=kind, gains=tuple(float(g) for g in gains), sigma=float(sigma))
        out["thresholds"] = Thresholds(**_json_fields(Thresholds, _json_object(d["thresholds"], "thresholds"),
                                                      "thresholds."))
        # A model saved before the refined method existed chose by the paper's rules.
        out.setdefault("method", "paper")
        out["refined"] = Refinements(**_json_fields(Refinements, _json_object(d.get("refined", {}), "refined"),
                                                    "refined."))
        refs = d["stabilize"]
        if not isinstance(refs, list) or not all(isinstance(r, str) for r in refs):
            raise ValueError(f"stabilize must be a list of point names, got {refs!r}")
        out["stabilize"] = tuple(refs)
        neutral = d["neutral"]
        if isinstance(neutral, list) and len(neutral) == 2 and all(_is_int(v) for v in neutral):
            neutral = (int(neutral[0]), int(neutral[1]))
        elif not (_is_int(neutral) or neutral == "median"):
            raise ValueError(f"neutral must be a frame, a pair of frames or 'median', got {neutral!r}")
        out["neutral"] = neutral
        return cls(**out)


def _is_number(v: object) -> TypeGuard[int | float]:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _is_int(v: object) -> bool:
    return _is_number(v) and float(v).is_integer()  # type: ignore[arg-type]


def _json_object(d: object, where: str) -> dict:
    if not isinstance(d, dict):
        raise ValueError(f"{where} must be a JSON object, got {type(d).__name__}")
    return d


def _json_fields(cls: type, d: dict, where: str, skip: tuple[str, ...] = ()) -> dict:
    """The scalar fields of dataclass `cls` present in `d`, each of its default's type (int, float or str)."""
    out: dict = {}
    defaults = cls()
    for f in fields(cls):
        if f.name not in d or f.name in skip:
            continue
        value, default = d[f.name], getattr(defaults, f.name)
        if isinstance(default, str) and isinstance(value, str):
            out[f.name] = value
        elif isinstance(default, int) and not isinstance(default, bool) and _is_int(value):
            out[f.name] = int(value)
        elif isinstance(default, float) and _is_number(value):
            out[f.name] = float(value)
        elif isinstance(default, int | float | str):
            kind = "text" if isinstance(default, str) else "a whole number" if isinstance(default, int) else "a number"
            raise ValueError(f"{where}{f.name} must be {kind}, got {value!r}")
    return out


@dataclass
class Bank:
    """Anticipation candidates: complete expressions and the whole face at their peaks.

    Attributes
    ----------
    component, sign : (B,) int64
    start, end, peak, value, duration : (B,) float64
        ``s, e, t_i, G(t_i), I~_i``.
    rise_peak : (B,) float64
        ``t_p``, the refined method's key pose (R10).
    displacement : (B, N, 3) float64
        ``X_f~(t_i) - X0``.
    """

    component: np.ndarray
    sign: np.ndarray
    start: np.ndarray
    end: np.ndarray
    peak: np.ndarray
    value: np.ndarray
    duration: np.ndarray
    displacement: np.ndarray
    rise_peak: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.rise_peak is None:  # a bank without key poses: its peaks stand in
            self.rise_peak = np.array(self.peak, dtype=np.float64)

    @property
    def size(self) -> int:
        return int(self.component.size)

    @classmethod
    def empty(cls, points: int) -> Bank:
        z = np.empty(0)
        return cls(z.astype(np.int64), z.astype(np.int64), z, z, z, z, z, np.empty((0, points, 3)), z)


@dataclass
class Model:
    """What SPEC step 8 keeps of a calibration take.

    Attributes
    ----------
    x0 : (N, 3) float64
        Neutral pose (stabilised, filtered).
    axis : (N, 3) float64
        Signed principal directions.
    magnitude : (N,) float64
        ``m_n``.
    label : (N,) int64
        Component of each point; -1 for static points and points left out of the analysis.
    analysed : (N,) bool
        False for points left out (missing in more than half of the calibration's frames).
    strength, amplitude : (C,) float64
        Seed ``m_n`` and ``A_c = max |G_c|``.
    seeds : (C,) int64
    reference : (K, 3) float64 | None
        Stabilisation reference points in the neutral pose (raw, before filtering); None without.
    reference_index : (K,) int64
    fps : float
    names : list[str] | None
    units : str
    frames : int
        Length of the calibration take.
    settings : Settings
    bank : Bank
    a_max, size_scale : float
        The refined method's largest acceleration (R6) and largest trigger size (R1) of the calibration take.
    upper : (N,) float64 | None
        A blendshape model's (``units == "weight"``) B2 bounds, ``max(1, the channel's calibration maximum)``.
    """

    x0: np.ndarray
    axis: np.ndarray
    magnitude: np.ndarray
    label: np.ndarray
    analysed: np.ndarray
    strength: np.ndarray
    amplitude: np.ndarray
    seeds: np.ndarray
    reference: np.ndarray | None
    reference_index: np.ndarray
    fps: float
    names: list[str] | None
    units: str
    frames: int
    settings: Settings
    bank: Bank
    a_max: float = float("nan")  # the largest per-point acceleration of the calibration take (R6's accel bound)
    size_scale: float = float("nan")  # the largest trigger size of the calibration take (R1's size floor)
    upper: np.ndarray | None = None  # (N,) a weight model's B2 bounds, max(1, calibration maximum); None for points

    @property
    def components(self) -> int:
        return int(self.amplitude.size)

    @property
    def points(self) -> int:
        return int(self.x0.shape[0])

    @functools.cached_property
    def projection(self) -> PoseProjection:
        """``G = P x - b`` for one pose (``graph.PoseProjection``), built once."""
        return PoseProjection(self.x0, self.axis, self.label, self.components)

    def graph_values(self, displacement: np.ndarray) -> np.ndarray:
        """``G_c`` of a pose given as its displacement from neutral (N, 3) -> (C,)."""
        return self.projection(displacement, offset=False)

    @functools.cached_property
    def bank_graph_values(self) -> np.ndarray:
        """``G_c`` of every bank face (B, C), computed once (the gain reads them, SPEC 11)."""
        out = np.empty((self.bank.size, self.components))
        for face, row in zip(self.bank.displacement, out, strict=True):
            self.projection(face, out=row, offset=False)
        return out

    def members(self, c: int) -> np.ndarray:
        return np.flatnonzero(self.label == c)

    def save(self, path: str | os.PathLike) -> None:
        """Write the model as ``.npz`` with its metadata as JSON inside (atomically, no pickle).

        The file gets the permissions ``open()`` would give it (0o666 less the umask), via `atomic_output`.
        """
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "fps": self.fps,
            "names": self.names,
            "units": self.units,
            "frames": self.frames,
            "settings": self.settings.to_json(),
            "a_max": self.a_max,
            "size_scale": self.size_scale,
        }
        arrays = {
            "x0": self.x0,
            "axis": self.axis,
            "magnitude": self.magnitude,
            "label": self.label,
            "analysed": self.analysed,
            "strength": self.strength,
            "amplitude": self.amplitude,
            "seeds": self.seeds,
            "reference": self.reference if self.reference is not None else np.empty((0, 3)),
            "reference_index": self.reference_index,
            "meta": np.array(json.dumps(meta)),
        }
        if self.upper is not None:
            arrays["upper"] = self.upper
        for key in BANK_KEYS:
            arrays[f"bank_{key}"] = getattr(self.bank, key)
        with atomic_output(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)  # type: ignore[arg-type]

    @classmethod
    def load(cls, path: str | os.PathLike) -> Model:
        """Read a model written by :meth:`save`, trusting nothing in it.

        The format and version are checked; every array's shape and dtype is checked from the archive's
        ``.npy`` headers against the sizes the model's points, components, bank and references imply (and the
        whole against `archive.memory_budget`) before any is read; then :meth:`check` checks the values.

        Raises
        ------
        TakeError
            One line naming the file: no such file, not a model file (not a zip archive, no metadata, another
            format), another version, or a damaged model (what is wrong: "label holds 99 at [5]; the model has
            components 0..14 (or -1)").
        """
        source = str(path)
        if not Path(path).exists():
            raise TakeError(source, "no such model file")
        try:
            archive = Archive(path)
        except ArchiveError as exc:
            raise TakeError(source, f"not a model file ({exc})") from None
        except OSError as exc:
            raise TakeError(source, f"cannot read the model file ({exc.strerror or exc})") from None
        with archive:
            try:
                meta = _read_meta(archive, source)
                arrays = _read_arrays(archive, meta)
            except TakeError:
                raise
            except (ArchiveError, ValueError) as exc:
                raise TakeError(source, f"damaged model file ({exc})") from None
        try:
            model = cls._from_arrays(arrays, meta)
            model.check()
        except TakeError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            what = str(exc) if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
            raise TakeError(source, f"damaged model file ({' '.join(what.split())})") from None
        return model

    @classmethod
    def _from_arrays(cls, arrays: dict, meta: dict) -> Model:
        # A model saved before the refined method has no key poses: its peaks stand in.
        arrays.setdefault("bank_rise_peak", arrays["bank_peak"])
        dtypes = {"iu": np.int64, "b": np.bool_, "f": np.float64}
        arrays = {k: v.astype(dtypes[ARRAYS[k][1]]) if k in ARRAYS else v for k, v in arrays.items()}
        bank = Bank(**{k: arrays[f"bank_{k}"] for k in BANK_KEYS})
        reference = arrays["reference"] if arrays["reference"].size else None
        return cls(
            x0=arrays["x0"],
            axis=arrays["axis"],
            magnitude=arrays["magnitude"],
            label=arrays["label"],
            analysed=arrays["analysed"],
            strength=arrays["strength"],
            amplitude=arrays["amplitude"],
            seeds=arrays["seeds"],
            reference=reference,
            reference_index=arrays["reference_index"],
            fps=float(meta["fps"]),
            names=meta["names"],
            units=meta["units"],
            frames=int(meta["frames"]),
            settings=Settings.from_json(meta["settings"]),
            bank=bank,
            a_max=float(meta.get("a_max", math.nan)),
            size_scale=float(meta.get("size_scale", math.nan)),
            upper=arrays.get("upper"),
        )

    def check(self) -> None:
        """Raise ValueError unless every array agrees with the others and holds values this program can use.

        Shapes (``N`` points, ``C`` components, ``B`` bank entries, ``K`` references), indices inside the model
        (labels, seeds, references, bank components), finite values (amplitudes and magnitudes at least 0),
        signs of +-1, the frame rate in (0, `MAX_FPS`], the names, and the buffers the settings imply
        (:meth:`live_bytes` at most `MAX_LIVE_BYTES`). :meth:`load` calls it; a model built by `learn` passes.
        """
        n, c, b = self.points, self.components, self.bank.size
        k = 0 if self.reference is None else int(np.shape(self.reference)[0])
        bank = self.bank
        shapes = {"x0": (self.x0, (n, 3)), "axis": (self.axis, (n, 3)), "magnitude": (self.magnitude, (n,)),
                  "label": (self.label, (n,)), "analysed": (self.analysed, (n,)), "strength": (self.strength, (c,)),
                  "seeds": (self.seeds, (c,)), "reference_index": (self.reference_index, (k,)),
                  "reference": (self.reference if self.reference is not None else np.empty((0, 3)), (k, 3)),
                  "bank_displacement": (bank.displacement, (b, n, 3)),
                  **{f"bank_{key}": (getattr(bank, key), (b,)) for key in BANK_KEYS if key != "displacement"}}
        for name, (a, shape) in shapes.items():
            if np.shape(a) != shape:
                raise ValueError(f"{name} has shape {np.shape(a)}, expected {shape} (for {n} points, {c} components, "
                                 f"{b} bank entries, {k} references)")
        if not (_is_number(self.fps) and 0 < self.fps <= MAX_FPS):
            raise ValueError(f"fps must lie in (0, {MAX_FPS:g}], got {self.fps!r}")
        if not (_is_int(self.frames) and self.frames >= 1):
            raise ValueError(f"frames must be a whole number of at least 1, got {self.frames!r}")
        if not isinstance(self.units, str):
            raise ValueError(f"units must be text, got {self.units!r}")
        if self.names is not None:
            if not (isinstance(self.names, list) and all(isinstance(v, str) for v in self.names)):
                raise ValueError("names must be a list of texts")
            if len(self.names) != n or len(set(self.names)) != n:
                raise ValueError(f"names must be {n} different texts, got {len(self.names)} ({len(set(self.names))} "
                                 "different)")
        for name in ("x0", "axis", "strength", "reference", "bank_start", "bank_end", "bank_peak", "bank_value",
                     "bank_rise_peak", "bank_displacement"):
            a = shapes[name][0]
            if not np.isfinite(a).all():
                raise ValueError(f"{name} holds a non-finite value ({_first(~np.isfinite(a), a)})")
        for name, a in (("magnitude", self.magnitude), ("amplitude", self.amplitude), ("bank_duration", bank.duration)):
            bad = ~(np.isfinite(a) & (a >= 0))
            if bad.any():
                raise ValueError(f"{name} must hold finite values of at least 0, got {_first(bad, a)}")
        for name, a, lo, hi, what in (
            ("label", self.label, -1, c - 1, f"components 0..{c - 1} (or -1)"),
            ("seeds", self.seeds, 0, n - 1, f"points 0..{n - 1}"),
            ("reference_index", self.reference_index, 0, n - 1, f"points 0..{n - 1}"),
            ("bank_component", bank.component, 0, c - 1, f"components 0..{c - 1}"),
        ):
            bad = (a < lo) | (a > hi)
            if bad.any():
                raise ValueError(f"{name} holds {_first(bad, a)}; the model has {what}")
        if (np.abs(bank.sign) != 1).any():
            raise ValueError(f"bank_sign holds {_first(np.abs(bank.sign) != 1, bank.sign)}; signs are -1 and 1")
        if (bank.end < bank.start).any():
            raise ValueError(f"a bank entry ends before it starts ({_first(bank.end < bank.start, bank.start)})")
        if b > c * self.frames:
            raise ValueError(f"a bank of {b} expressions from {c} components over {self.frames} frames")
        for name, v in (("a_max", self.a_max), ("size_scale", self.size_scale)):
            if not (_is_number(v) and (math.isnan(v) or 0 <= v < math.inf)):
                raise ValueError(f"{name} must be a number of at least 0 (or absent), got {v!r}")
        if (self.units == "weight") != (self.upper is not None):
            raise ValueError("a model of blendshape weights (units 'weight') has B2's bounds 'upper', and only it")
        if self.upper is not None:
            if np.shape(self.upper) != (n,):
                raise ValueError(f"upper has shape {np.shape(self.upper)}, expected {(n,)}")
            bad = ~(np.isfinite(self.upper) & (self.upper >= 1.0))
            if bad.any():
                raise ValueError(f"upper must hold finite values of at least 1, got {_first(bad, self.upper)}")
        if self.live_bytes() > MAX_LIVE_BYTES:
            th = self.settings.thresholds
            raise ValueError(f"its settings imply live buffers of {human(self.live_bytes())} (max_expression "
                             f"{th.max_expression_s:g} s at {self.fps:g} fps, {n} points); at most "
                             f"{human(MAX_LIVE_BYTES)}")

    def live_bytes(self) -> int:
        """An upper bound on the bytes of the live processor's buffers for this model, without the lookahead's own
        frames: the filter's window (``4 r_f + 12`` poses), the filtered poses a blend or a live face reads back
        (the wind-up, ``max(rho, max_anticipation / max_expression)``, plus a capped view), and the graph samples
        (two capped views and R2's onset search)."""
        st = self.settings
        cap = st.thresholds.max_expression_s * self.fps
        onset = st.refined.onset_max_s * self.fps
        wind_up = max(st.ratio * cap, st.refined.max_anticipation_s * self.fps)
        poses = 4 * st.filter.reach + 12 + wind_up + cap + 10
        samples = 2 * cap + onset + 16
        return int(math.ceil(8 * (3 * self.points * poses + self.components * samples)))

    # ------------------------------------------------------------------------ the model brought to another take

    def reordered(self, names: list[str]) -> Model:
        """The model with its points in the order of `names`, a permutation of its own names (a new model)."""
        own = {name: j for j, name in enumerate(self.names or [])}
        perm = np.array([own[name] for name in names], dtype=np.int64)  # new point i is old point perm[i]
        inverse = np.empty_like(perm)
        inverse[perm] = np.arange(perm.size)
        bank = replace(self.bank, displacement=self.bank.displacement[:, perm])
        return replace(self, x0=self.x0[perm], axis=self.axis[perm], magnitude=self.magnitude[perm],
                       label=self.label[perm], analysed=self.analysed[perm], seeds=inverse[self.seeds],
                       reference_index=inverse[self.reference_index], names=list(names), bank=bank,
                       upper=None if self.upper is None else self.upper[perm])

    def rescaled(self, factor: float, units: str) -> Model:
        """The model in other length units: every length (poses, ``m_n``, ``A_c``, the bank's values and faces,
        ``a_max``, the size scale) times `factor` (10 from cm to mm); the settings are shares and seconds."""
        bank = replace(self.bank, value=self.bank.value * factor, displacement=self.bank.displacement * factor)
        return replace(self, x0=self.x0 * factor, magnitude=self.magnitude * factor, strength=self.strength * factor,
                       amplitude=self.amplitude * factor,
                       reference=None if self.reference is None else self.reference * factor, units=units, bank=bank,
                       a_max=self.a_max * factor, size_scale=self.size_scale * factor)

    def retimed(self, fps: float) -> Model:
        """The model at another frame rate: the bank's frames and durations scaled by ``fps / self.fps``, ``a_max``
        (per frame squared) by its inverse square, and the calibration's length; thresholds are in seconds. The
        filter keeps its taps (it is defined in frames)."""
        r = fps / self.fps
        b = self.bank
        bank = replace(b, start=b.start * r, end=b.end * r, peak=b.peak * r, duration=b.duration * r,
                       rise_peak=None if b.rise_peak is None else b.rise_peak * r)
        return replace(self, fps=float(fps), frames=max(1, round(self.frames * r)), bank=bank,
                       a_max=self.a_max / (r * r))


# Each array of a model file: its shape in the model's sizes (N points, C components, B bank entries, K references)
# and the dtype kinds it may have. "bank_rise_peak" is absent from models saved before the refined method.
ARRAYS: dict[str, tuple[tuple[str | int, ...], str]] = {
    "x0": (("N", 3), "f"), "axis": (("N", 3), "f"), "magnitude": (("N",), "f"), "label": (("N",), "iu"),
    "analysed": (("N",), "b"), "strength": (("C",), "f"), "amplitude": (("C",), "f"), "seeds": (("C",), "iu"),
    "reference": (("K", 3), "f"), "reference_index": (("K",), "iu"),
    "bank_component": (("B",), "iu"), "bank_sign": (("B",), "iu"), "bank_displacement": (("B", "N", 3), "f"),
    **{f"bank_{k}": (("B",), "f") for k in ("start", "end", "peak", "value", "duration", "rise_peak")},
    "upper": (("N",), "f"),
}  # fmt: skip
OPTIONAL_ARRAYS = ("bank_rise_peak", "upper")  # absent from models saved before the refined method / of points
SIZE_OF = {"N": "x0", "C": "amplitude", "B": "bank_component", "K": "reference_index"}  # the array giving each size


def _first(bad: np.ndarray, a: np.ndarray) -> str:
    """The first offending value of `a` where `bad`, with its index, for a message: "99 at [5]"."""
    at = tuple(int(i) for i in np.argwhere(bad)[0])
    return f"{a[at].item()!r} at {list(at)}"


def _shown(value: object) -> str:
    text = " ".join(repr(value).split())
    return text if len(text) <= 60 else text[:57] + "..."


def _read_meta(archive: Archive, source: str) -> dict:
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
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TakeError(source, f"not a model file (its metadata is not JSON: {exc})") from None
    if not isinstance(meta, dict):
        raise TakeError(source, f"not a model file (its metadata is a JSON {type(meta).__name__}, not an object)")
    if meta.get("format") != FORMAT:
        raise TakeError(source, f"not a model file (format {meta.get('format')!r})")
    if meta.get("version") != VERSION:
        raise TakeError(source, f"model format version {meta.get('version')}, this program reads {VERSION}")
    checks = {"fps": _is_number, "frames": _is_int, "units": lambda v: isinstance(v, str),
              "names": lambda v: v is None or isinstance(v, list) and all(isinstance(x, str) for x in v),
              "settings": lambda v: isinstance(v, dict)}
    for key, ok in checks.items():
        if key not in meta:
            raise TakeError(source, f"damaged model file (its metadata has no {key!r})")
        if not ok(meta[key]):
            raise TakeError(source, f"damaged model file ({key!r} is {_shown(meta[key])})")
    for key in ("a_max", "size_scale"):
        if key in meta and not _is_number(meta[key]):
            raise TakeError(source, f"damaged model file ({key!r} is {_shown(meta[key])})")
    meta["frames"] = int(meta["frames"])
    return meta


def _read_arrays(archive: Archive, meta: dict) -> dict[str, np.ndarray]:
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
