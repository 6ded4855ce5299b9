"""Every setting of the method (SPEC steps 1-12, R1-R11) with SPEC's defaults, the bounds a model may imply, and
the JSON form a model file keeps (read trusting nothing)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import TypeGuard

from offline.filtering import FilterSpec
from offline.graph.segments import Thresholds
from offline.regions import AntagonistTable, RegionGains, parse_antagonists, parse_region_gains

# Bounds on what settings may imply (a tampered or mistyped model must not make the stream allocate terabytes).
MAX_SECONDS = 600.0  # every duration setting: 10 minutes at most
MAX_GAINS = 12  # mrf bands (the filter then reaches 8190 frames)
MAX_SIGMA = 2048.0  # gaussian sigma in frames (it reaches 8192)

METHODS = ("refined", "paper")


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
    yet). ``fast_rise_s`` and ``fast_hold_s``: a rise shorter than ``min_rise_s`` but at least ``fast_rise_s`` is
    eligible when its expression holds (the graph stays above half the rise for ``fast_hold_s`` after the key
    pose; a blink opens again sooner). A rise that its fastest speed would cover in less than ``retime_min_s``
    winds up before its onset, at rest,
    for at most ``lead_s``, and keeps its speed and its key pose (re-timing a fast rise a third shorter doubles
    its peak speed and about quadruples its acceleration); a longer one is re-timed (R7, R10).
    ``predict_rises`` (S5): at a lookahead too short to see ``min_rise_s`` past a crossing, a rise is decided on
    its first frames when its speed predicts ``predict_margin`` times the trigger level
    (`offline.rise.predicted_top`); when it stops short its wind-up is aborted, faded into the input over
    ``abort_fade_s`` at least. ``knee_ratio`` (S1): the key pose is also, when earlier, the first frame after the
    half rise at which the graph's speed falls under this share of the rise's fastest (where the rise arrives,
    not the end of a slow creep after it; 0 turns it off). ``live_hold_s``: R3's hold where S5 predicts (a
    lookahead too short to see ``min_rise_s`` past a crossing): a live decision comes on a rise's first frames,
    so a long hold after one keeps the next action of fast speech from its wind-up. ``confirm_share``: a rise
    decided on its first frames is confirmed (never aborted) once it reaches this share of the trigger level.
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
    fast_rise_s: float = 0.06
    fast_hold_s: float = 0.15
    lead_s: float = 0.15
    retime_min_s: float = 0.4
    predict_rises: bool = True
    predict_margin: float = 1.25
    abort_fade_s: float = 0.1
    live_hold_s: float = 0.4
    confirm_share: float = 0.75
    knee_ratio: float = 0.25

    def checks(self) -> list[tuple[bool, str]]:
        return [
            (self.min_trigger_points >= 1, f"min_trigger_points must be at least 1, got {self.min_trigger_points}"),
            (
                0 <= self.min_rise_s <= MAX_SECONDS,
                f"min_rise must lie in [0, {MAX_SECONDS:g}] s, got {self.min_rise_s}",
            ),
            (0 <= self.min_size_ratio <= 1, f"min_size_ratio must lie in [0, 1], got {self.min_size_ratio}"),
            (0 <= self.onset_speed <= 1, f"onset_speed must lie in [0, 1], got {self.onset_speed}"),
            (
                0 <= self.onset_max_s <= MAX_SECONDS,
                f"onset_max must lie in [0, {MAX_SECONDS:g}] s, got {self.onset_max_s}",
            ),
            (self.max_anticipation_s > 0, f"max_anticipation must be positive, got {self.max_anticipation_s}"),
            (
                self.max_anticipation_s <= MAX_SECONDS,
                f"max_anticipation must be at most {MAX_SECONDS:g} s, got {self.max_anticipation_s}",
            ),
            (0 <= self.hold_s <= MAX_SECONDS, f"hold must lie in [0, {MAX_SECONDS:g}] s, got {self.hold_s}"),
            (
                0 <= self.live_hold_s <= MAX_SECONDS,
                f"live_hold must lie in [0, {MAX_SECONDS:g}] s, got {self.live_hold_s}",
            ),
            (self.falloff >= 0, f"falloff must be at least 0, got {self.falloff}"),
            (0 < self.late_fraction <= 1, f"late_fraction must lie in (0, 1], got {self.late_fraction}"),
            (self.moving_ratio >= 0, f"moving_ratio must be at least 0, got {self.moving_ratio}"),
            (0 < self.peak_fraction <= 1, f"peak_fraction must lie in (0, 1], got {self.peak_fraction}"),
            (0 < self.hump_fraction <= 1, f"hump_fraction must lie in (0, 1], got {self.hump_fraction}"),
            (0 <= self.knee_ratio < 1, f"knee_ratio must lie in [0, 1), got {self.knee_ratio}"),
            (0 < self.confirm_share <= 1, f"confirm_share must lie in (0, 1], got {self.confirm_share}"),
            (0 < self.hump_drop <= 1, f"hump_drop must lie in (0, 1], got {self.hump_drop}"),
            (
                0 <= self.fast_rise_s <= MAX_SECONDS,
                f"fast_rise must lie in [0, {MAX_SECONDS:g}] s, got {self.fast_rise_s}",
            ),
            (
                0 <= self.fast_hold_s <= MAX_SECONDS,
                f"fast_hold must lie in [0, {MAX_SECONDS:g}] s, got {self.fast_hold_s}",
            ),
            (0 < self.lead_s <= MAX_SECONDS, f"lead must lie in (0, {MAX_SECONDS:g}] s, got {self.lead_s}"),
            (
                0 <= self.retime_min_s <= MAX_SECONDS,
                f"retime_min must lie in [0, {MAX_SECONDS:g}] s, got {self.retime_min_s}",
            ),
            (self.predict_margin > 0, f"predict_margin must be positive, got {self.predict_margin}"),
            (
                0 < self.abort_fade_s <= MAX_SECONDS,
                f"abort_fade must lie in (0, {MAX_SECONDS:g}] s, got {self.abort_fade_s}",
            ),
        ]

    def to_json(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Settings:
    """Every choice of SPEC steps 1-12, with SPEC.md's defaults.

    Learning: ``stabilize`` (reference points, names or indices), ``neutral`` (frame, ``(a, b)`` range or
    ``"median"``), ``region_gains`` (``--gain``: a blendshape region's weights times K, before everything else),
    ``antagonists`` (a blendshape take's overrides of the default antagonist table, S3; None:
    the default), ``filter``, ``static_ratio``, ``theta`` (degrees), ``linkage``, ``connectivity``, ``knn``
    and the segment ``thresholds``. Choosing and blending: ``select``, ``vote_weight``, ``w1``, ``w2``,
    ``eps_s``, ``ratio`` (rho) and ``max_gain``; ``method`` (``"refined"``, the default, or ``"paper"``,
    SPEC 9-12 as written) and the refined method's thresholds ``refined``.
    """

    stabilize: tuple[str, ...] = ()
    neutral: int | tuple[int, int] | str = 0
    antagonists: AntagonistTable | None = None
    region_gains: RegionGains = ()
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
        if self.antagonists is not None:  # checked and made tuples as a saved model will read it back
            as_json = {r: [list(a), list(b)] for r, a, b in self.antagonists}
            object.__setattr__(self, "antagonists", parse_antagonists(as_json, "antagonists"))
        if self.region_gains:  # checked as --gain texts, as a saved model will read them back
            texts = [f"{r}={k!r}" for r, k in self.region_gains]
            object.__setattr__(self, "region_gains", parse_region_gains(texts))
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
            (
                th.max_expression_s <= MAX_SECONDS,
                f"max_expression must be at most {MAX_SECONDS:g} s (10 minutes), got {th.max_expression_s:g}",
            ),
            (self.thresholds.amp_ratio >= 0, f"amp_ratio must be at least 0, got {self.thresholds.amp_ratio}"),
            (
                self.thresholds.trigger_ratio >= 0,
                f"trigger_ratio must be at least 0, got {self.thresholds.trigger_ratio}",
            ),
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
        d["antagonists"] = None if self.antagonists is None else {r: [list(a), list(b)] for r, a, b in self.antagonists}
        d["region_gains"] = {r: k for r, k in self.region_gains}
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
        out["filter"] = FilterSpec.from_json(_json_object(d["filter"], "filter"))
        out["thresholds"] = Thresholds(
            **_json_fields(Thresholds, _json_object(d["thresholds"], "thresholds"), "thresholds.")
        )
        # A model saved before the refined method existed chose by the paper's rules.
        out.setdefault("method", "paper")
        refined = _json_fields(Refinements, _json_object(d.get("refined", {}), "refined"), "refined.")
        # A model saved before S1's knee and the live hold decided without them.
        refined.setdefault("knee_ratio", 0.0)
        refined.setdefault("confirm_share", 1.0)
        refined.setdefault("live_hold_s", refined.get("hold_s", Refinements.hold_s))
        out["refined"] = Refinements(**refined)
        refs = d["stabilize"]
        if not isinstance(refs, list) or not all(isinstance(r, str) for r in refs):
            raise ValueError(f"stabilize must be a list of point names, got {refs!r}")
        out["stabilize"] = tuple(refs)
        neutral = d["neutral"]
        if isinstance(neutral, list) and len(neutral) == 2 and all(is_int(v) for v in neutral):
            neutral = (int(neutral[0]), int(neutral[1]))
        elif not (is_int(neutral) or neutral == "median"):
            raise ValueError(f"neutral must be a frame, a pair of frames or 'median', got {neutral!r}")
        out["neutral"] = neutral
        if d.get("antagonists") is not None:
            out["antagonists"] = parse_antagonists(d["antagonists"], "the settings")
        gains = d.get("region_gains") or {}  # a model saved before --gain had none
        if not isinstance(gains, dict) or not all(isinstance(k, str) and is_number(v) for k, v in gains.items()):
            raise ValueError(f"region_gains must map regions to numbers, got {gains!r}")
        out["region_gains"] = parse_region_gains([f"{r}={float(k)!r}" for r, k in gains.items()])
        return cls(**out)


def is_number(v: object) -> TypeGuard[int | float]:
    return isinstance(v, int | float) and not isinstance(v, bool)


def is_int(v: object) -> bool:
    return is_number(v) and float(v).is_integer()  # type: ignore[arg-type]  # is_number has checked v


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
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError(f"{where}{f.name} must be true or false, got {value!r}")
            out[f.name] = value
        elif isinstance(default, str) and isinstance(value, str):
            out[f.name] = value
        elif isinstance(default, int) and not isinstance(default, bool) and is_int(value):
            out[f.name] = int(value)
        elif isinstance(default, float) and is_number(value):
            out[f.name] = float(value)
        elif isinstance(default, int | float | str):
            kind = "text" if isinstance(default, str) else "a whole number" if isinstance(default, int) else "a number"
            raise ValueError(f"{where}{f.name} must be {kind}, got {value!r}")
    return out
