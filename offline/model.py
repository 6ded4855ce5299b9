"""The learned model (SPEC step 8) and every setting of the method, saved without pickle."""

from __future__ import annotations

import functools
import json
import os
import tempfile
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from offline.errors import TakeError
from offline.filtering import FilterSpec
from offline.graph import PoseProjection, Thresholds

FORMAT = "facial-anticipation-model"
VERSION = 1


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
    ``peak_fraction`` (R10: the key pose arrives when this share of the peak is reached) and ``min_size_ratio``
    (R1: a trigger's size is at least this share of the calibration take's largest, so that a twitch of one
    marker never reserves the time of a large action that a live decision cannot see coming yet).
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

    def checks(self) -> list[tuple[bool, str]]:
        return [
            (self.min_trigger_points >= 1, f"min_trigger_points must be at least 1, got {self.min_trigger_points}"),
            (self.min_rise_s >= 0, f"min_rise must be at least 0 s, got {self.min_rise_s}"),
            (0 <= self.min_size_ratio <= 1, f"min_size_ratio must lie in [0, 1], got {self.min_size_ratio}"),
            (0 <= self.onset_speed <= 1, f"onset_speed must lie in [0, 1], got {self.onset_speed}"),
            (self.onset_max_s >= 0, f"onset_max must be at least 0 s, got {self.onset_max_s}"),
            (self.max_anticipation_s > 0, f"max_anticipation must be positive, got {self.max_anticipation_s}"),
            (self.hold_s >= 0, f"hold must be at least 0 s, got {self.hold_s}"),
            (self.falloff >= 0, f"falloff must be at least 0, got {self.falloff}"),
            (0 < self.late_fraction <= 1, f"late_fraction must lie in (0, 1], got {self.late_fraction}"),
            (self.moving_ratio >= 0, f"moving_ratio must be at least 0, got {self.moving_ratio}"),
            (0 < self.peak_fraction <= 1, f"peak_fraction must lie in (0, 1], got {self.peak_fraction}"),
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
            (self.knn >= 1, f"knn must be at least 1, got {self.knn}"),
            (self.thresholds.neutral_band >= 0, "neutral_band must be at least 0"),
            (self.thresholds.max_expression_s > 0, "max_expression must be positive"),
            (self.thresholds.amp_ratio >= 0, f"amp_ratio must be at least 0, got {self.thresholds.amp_ratio}"),
            (self.thresholds.trigger_ratio >= 0,
             f"trigger_ratio must be at least 0, got {self.thresholds.trigger_ratio}"),
            (self.thresholds.min_frames >= 0, f"min_frames must be at least 0, got {self.thresholds.min_frames}"),
            (self.w1 >= 0 and self.w2 >= 0, f"w1 and w2 must be at least 0, got {self.w1}, {self.w2}"),
            (self.max_gap_s >= 0, f"max_gap must be at least 0 s, got {self.max_gap_s}"),
            (self.method in METHODS, f"method must be one of {', '.join(METHODS)}, got {self.method!r}"),
            *self.refined.checks(),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(message)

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
        d = dict(d)
        d["filter"] = FilterSpec.from_json(d["filter"])
        d["thresholds"] = Thresholds(**d["thresholds"])
        # A model saved before the refined method existed chose by the paper's rules.
        d.setdefault("method", "paper")
        d["refined"] = Refinements(**d.get("refined", {}))
        d["stabilize"] = tuple(d["stabilize"])
        if isinstance(d["neutral"], list):
            d["neutral"] = tuple(d["neutral"])
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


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
        """Write the model as ``.npz`` with its metadata as JSON inside (atomically, no pickle)."""
        path = Path(path)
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
        for key in BANK_KEYS:
            arrays[f"bank_{key}"] = getattr(self.bank, key)
        fd, tmp = tempfile.mkstemp(suffix=".npz", dir=path.parent if str(path.parent) else ".")
        os.close(fd)
        try:
            np.savez(tmp, **arrays)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path: str | os.PathLike) -> Model:
        """Read a model written by :meth:`save`; checks the format and version."""
        source = str(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except FileNotFoundError:
            raise TakeError(source, "no such model file") from None
        except (OSError, ValueError) as exc:
            raise TakeError(source, f"not a model file ({exc})") from None
        if "meta" not in arrays:
            raise TakeError(source, "not a model file (no metadata)")
        try:
            meta = json.loads(str(arrays["meta"]))
        except json.JSONDecodeError as exc:
            raise TakeError(source, f"not a model file (its metadata is not JSON: {exc})") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise TakeError(source, f"not a model file (format {meta.get('format')!r})")
        if meta.get("version") != VERSION:
            raise TakeError(source, f"model format version {meta.get('version')}, this program reads {VERSION}")
        try:
            return cls._from_arrays(arrays, meta)
        except (KeyError, TypeError, ValueError) as exc:
            raise TakeError(source, f"damaged model file ({type(exc).__name__}: {exc})") from None

    @classmethod
    def _from_arrays(cls, arrays: dict, meta: dict) -> Model:
        # A model saved before the refined method has no key poses: its peaks stand in.
        arrays.setdefault("bank_rise_peak", arrays["bank_peak"])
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
            a_max=float(meta.get("a_max", float("nan"))),
            size_scale=float(meta.get("size_scale", float("nan"))),
        )
