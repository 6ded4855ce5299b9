"""The public API: learn a model from a take, anticipate a take (SPEC steps 1-13).

>>> model = learn(take)                      # steps 1-8
>>> result = anticipate(take, model)         # steps 9-13 (the take is its own calibration when model is None)
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from offline.blend import Window, blend_frames, blend_window, gain, hermite_into, sample_take, take_sampler
from offline.blendshapes import REGIONS
from offline.components import find_components, neighbours
from offline.errors import TakeError
from offline.filtering import apply_filter
from offline.gaps import fill_gaps, hold_missing
from offline.graph import (
    Expression,
    Segment,
    animation_graphs,
    expressions,
    interpolant,
)
from offline.horizon import expression_at, knowledge, known_by, trigger_frame, typical_durations
from offline.model import Bank, Model, Refinements, Settings
from offline.pca import CovarianceOverflowError, moving_points, neutral_pose, principal_directions
from offline.refined import Context, Planner, RefinedPlan, Waiting, explicit_rises, size_order, watch
from offline.regions import WeightBounds, channel_bounds, in_regions, is_weight_units, region_components
from offline.release import largest_acceleration, release_frame
from offline.rise import ArrayView, key_pose, largest_size
from offline.search import (
    Candidate,
    Choice,
    Trigger,
    choose,
    explicit_trigger,
    trigger_order,
)
from offline.stabilize import RigidMotion, check_references, kabsch, stabilise, unstabilise
from offline.take import Take

log = logging.getLogger("offline")

UNIT_METRES = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}  # the length units `fit_to` converts between
FPS_TOLERANCE = 0.01  # frame rates this close to the model's are taken as they are


@dataclass
class Analysis:
    """A take seen through a model: everything steps 1-7 compute on it.

    Attributes
    ----------
    x_f : (T, N, 3) float64 | None
        Filtered take, stabilised when the model stabilises (points left out of the analysis are 0); None in
        the result of ``anticipate(..., consume=True)``, which blends into it.
    motion : RigidMotion | None
        Per-frame head motion that ``x_f`` was taken out of.
    graphs : (T, C) float64
        ``G_c`` at the frames.
    splines : list of CubicHermiteSpline
        ``G_c~``, one per component.
    segments, expressions : per component, in time order.
    analysed : (N,) bool
        Points that took part (the others pass through as they came).
    filled : list of (point, first, last)
        Gaps filled by interpolation.
    """

    x_f: np.ndarray
    motion: RigidMotion | None
    graphs: np.ndarray
    splines: list[CubicHermiteSpline]
    segments: list[list[Segment]]
    expressions: list[list[Expression]]
    analysed: np.ndarray
    filled: list[tuple[int, int, int]] = field(default_factory=list)
    source: str | None = None

    def all_expressions(self) -> list[Expression]:
        return [x for per in self.expressions for x in per]


@dataclass
class Plan:
    """One planned target: the trigger, what SPEC 10-11 chose, and the blend."""

    trigger: Trigger
    choice: Choice
    window: Window
    source: Candidate
    displacement: np.ndarray

    @property
    def source_frame(self) -> float:
        return self.source.peak

    @property
    def winner(self) -> int:
        return self.choice.winner


@dataclass
class Result:
    """What :func:`anticipate` returns.

    Attributes
    ----------
    positions : (T, N, 3) float64
        The output take (same frame count as the input, mapped back to the take's head motion).
    report : dict
        SPEC step 13's JSON.
    model : Model
    analysis : Analysis
    plans : list[Plan]
    before : sequence of (K, N, 3) float64
        ``before[i]``: plan ``i``'s window frames without anticipation (``X_f`` there, in the take's
        space), computed when asked for.
    """

    positions: np.ndarray
    report: dict
    model: Model
    analysis: Analysis
    plans: list[Plan]
    before: _Before


def _settings(settings: Settings | None, overrides: dict) -> Settings:
    settings = settings or Settings()
    return replace(settings, **overrides) if overrides else settings


def _fill(take: Take, max_gap_s: float = 0.25) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int, int]]]:
    """Positions with gaps filled and left-out points zeroed; the analysed mask; the filled gaps."""
    x = take.positions
    if np.isfinite(x).all():
        return x, np.ones(take.points, dtype=bool), []
    gaps = fill_gaps(x, take.fps, take.names, take.source, max_gap_s)
    work = gaps.positions
    work[:, ~gaps.analysed] = 0.0
    return work, gaps.analysed, list(gaps.filled)


def _reference_indices(take: Take, refs: tuple[str, ...], analysed: np.ndarray) -> np.ndarray:
    idx = take.resolve_points(list(refs))
    bad = [take.point_name(int(n)) for n in idx if not analysed[n]]
    if bad:
        raise TakeError(take.source, f"stabilisation reference {', '.join(bad)} is missing in most frames")
    return idx


def _stabilise(x: np.ndarray, index: np.ndarray, reference: np.ndarray, out: np.ndarray | None = None
               ) -> tuple[np.ndarray, RigidMotion]:
    motion = kabsch(x[:, index], reference)
    return stabilise(x, motion, out), motion


def _graph_parts(
    x_f: np.ndarray, model_like: Model, fps: float, graphs: np.ndarray | None = None
) -> tuple[np.ndarray, list[CubicHermiteSpline], list[list[Segment]], list[list[Expression]]]:
    if graphs is None:
        graphs = animation_graphs(x_f, model_like.x0, model_like.axis, model_like.label, model_like.components)
    if graphs.shape[0] < 2:
        raise ValueError("a take needs at least 2 frames")
    splines = [interpolant(graphs[:, c]) for c in range(model_like.components)]
    segs, exprs = [], []
    for c in range(model_like.components):
        s, x = expressions(c, graphs[:, c], splines[c], float(model_like.amplitude[c]), fps,
                           model_like.settings.thresholds)
        segs.append(s)
        exprs.append(x)
    return graphs, splines, segs, exprs


def _learn(take: Take, settings: Settings, consume: bool = False) -> tuple[Model, Analysis]:
    with _numerics(take, "learning"):
        return _learn_model(take, settings, consume)


def _learn_model(take: Take, settings: Settings, consume: bool = False) -> tuple[Model, Analysis]:
    x, analysed, filled = _fill(take, settings.max_gap_s)
    reference = None
    ref_index = np.empty(0, dtype=np.int64)
    motion = None
    if settings.stabilize and is_weight_units(take.units):
        raise TakeError(take.source, "stabilisation (step 1) does not apply to a take of blendshape weights")
    if settings.stabilize:
        ref_index = _reference_indices(take, settings.stabilize, analysed)
        reference = neutral_pose(x[:, ref_index], settings.neutral)
        try:
            check_references(reference, ", ".join(take.point_name(int(n)) for n in ref_index))
        except ValueError as exc:
            raise TakeError(take.source, str(exc)) from None
        x, motion = _stabilise(x, ref_index, reference, out=x if consume else None)
    x_f = apply_filter(x, settings.filter, out=x if consume else None)
    del x
    x0 = neutral_pose(x_f, settings.neutral)
    weights = is_weight_units(take.units)
    if weights:
        comps, magnitude = region_components(x_f, x0, take.names, analysed, settings.static_ratio)
        if comps.count == 0:
            raise TakeError(take.source, "no region of blendshape channels moves (B1's regions: "
                                         f"{', '.join(REGIONS)}; channels {', '.join((take.names or [])[:4])}, ...)")
    else:
        dirs = principal_directions(x_f, x0)
        magnitude = dirs.magnitude
        moving = moving_points(dirs.magnitude, settings.static_ratio) & analysed
        if moving.sum() < 2:
            raise TakeError(take.source, f"fewer than 2 moving points ({int(moving.sum())} of {take.points} move)")
        adjacency = neighbours(settings.connectivity, x0, take.faces, settings.knn)
        comps = find_components(dirs.axis, dirs.magnitude, moving, settings.theta, settings.linkage, adjacency)
    model = Model(
        x0=x0,
        axis=comps.axis,
        magnitude=magnitude,
        label=comps.label,
        analysed=analysed,
        strength=comps.strength,
        amplitude=np.zeros(comps.count),
        seeds=comps.seeds,
        reference=reference,
        reference_index=ref_index,
        fps=take.fps,
        names=take.names,
        units=take.units,
        frames=take.frames,
        settings=settings,
        bank=Bank.empty(take.points),
    )
    graphs = animation_graphs(x_f, x0, comps.axis, comps.label, comps.count)
    model.amplitude = np.abs(graphs).max(axis=0) if graphs.size else np.zeros(comps.count)
    graphs, splines, segs, exprs = _graph_parts(x_f, model, take.fps, graphs)
    analysis = Analysis(x_f, motion, graphs, splines, segs, exprs, analysed, filled, take.source)
    model.bank = bank_of(analysis, x0, settings.refined)
    model.a_max = largest_acceleration(x_f, analysed & in_regions(take.names, take.points) if weights else analysed)
    if weights:
        model.upper = channel_bounds(take.positions[:, :, 0])
    model.size_scale = largest_size(model, graphs, exprs)
    return model, analysis


def bank_of(analysis: Analysis, x0: np.ndarray, rf: Refinements) -> Bank:
    """Every complete expression of an analysed take, with the whole face at its peak (SPEC 8) and its key
    pose ``t_p`` (R10)."""
    done = [x for x in analysis.all_expressions() if x.complete]
    view = ArrayView(analysis.graphs)
    rise_peak = np.array([key_pose(view, x, rf)[0] for x in done], dtype=np.float64)
    peaks = np.array([x.peak for x in done])
    displacement = sample_take(analysis.x_f, peaks) - x0 if done else np.empty((0,) + x0.shape)
    return Bank(
        component=np.array([x.component for x in done], dtype=np.int64),
        sign=np.array([x.sign for x in done], dtype=np.int64),
        start=np.array([x.start for x in done], dtype=np.float64),
        end=np.array([x.end for x in done], dtype=np.float64),
        peak=peaks.astype(np.float64),
        value=np.array([x.value for x in done], dtype=np.float64),
        duration=np.array([x.duration for x in done], dtype=np.float64),
        displacement=displacement,
        rise_peak=rise_peak.reshape(-1),
    )


def learn(take: Take, settings: Settings | None = None, **overrides) -> Model:
    """Learn a model from a calibration take (SPEC steps 1-8).

    Parameters
    ----------
    take : Take
    settings : Settings | None
        Defaults as SPEC.md; keyword ``overrides`` replace single fields (``theta=15``).

    Raises
    ------
    TakeError
        The take cannot be analysed (a gap too long, fewer than 2 moving points, bad references).
    """
    return _learn(take, _settings(settings, overrides))[0]


def _point(take: Take, n: int) -> str:
    return repr(take.names[n]) if take.names is not None else f"#{n}"


def _largest_sample(take: Take, n: int | None = None) -> str:
    """Where the take's (or point `n`'s) largest finite sample is, for a message."""
    x = take.positions if n is None else take.positions[:, n : n + 1]
    mag = np.where(np.isfinite(x), np.abs(x), 0.0)
    t, m, _ = np.unravel_index(int(np.argmax(mag)), mag.shape)
    point = int(m) if n is None else n
    return f"the largest sample is {float(mag[t, m].max()):.3g} at point {_point(take, point)}, frame {int(t)}"


@contextlib.contextmanager
def _numerics(take: Take, doing: str) -> Iterator[None]:
    """Turn a numerical failure on a take (an overflowing covariance, a LinAlgError) into a TakeError naming the
    file and the point whose samples caused it (or the take's largest sample, when it cannot tell)."""
    try:
        yield
    except CovarianceOverflowError as exc:
        # Stabilised on a reference with a huge sample, every point overflows: name the one holding the sample.
        x = take.positions[:, exc.points]
        n = int(exc.points[int(np.argmax(np.where(np.isfinite(x), np.abs(x), 0.0).max(axis=(0, 2))))])
        more = f" ({exc.points.size - 1} more point(s) too)" if exc.points.size > 1 else ""
        raise TakeError(take.source, f"point {_point(take, n)} has samples too large to analyse: its covariance "
                                     f"overflows ({_largest_sample(take, n)}){more}") from None
    except (np.linalg.LinAlgError, FloatingPointError, OverflowError) as exc:
        what = " ".join(str(exc).split()) or type(exc).__name__
        raise TakeError(take.source, f"{doing} failed numerically ({what}); {_largest_sample(take)}") from None


def _where(fps: float, units: str) -> str:
    return f"at {fps:g} fps" + (f" in {units}" if units else "")


def fit_to(take: Take, model: Model, rescale: bool = False, resample: bool = False) -> Model:
    """The model as it applies to `take`: the model itself when the take fits it as it is, else a converted copy.

    - Points: the take must have as many as the model and, when both have names, the same names; named points in
      another order are matched by name (the model's points are put in the take's order, so everything computed
      with the returned model, the output included, is in the take's order). A take without names against a
      named model is taken in the model's order, with a warning (logger ``"offline"``).
    - Units: when both are known and differ, refused unless `rescale` and both are lengths (mm, cm, m): the
      model's lengths are then converted to the take's (`Model.rescaled`).
    - Frame rate: within `FPS_TOLERANCE` (1%) of the model's it is taken as it is; beyond, refused unless
      `resample`: the model is then brought to the take's rate (`Model.retimed`: its bank's frames and
      durations scaled, the thresholds being in seconds). The take itself is never interpolated; the filter
      keeps its taps in frames.

    Raises
    ------
    TakeError
        Naming the take's file and the first mismatch: "the take has 7 points, the model 15", "point 3 is 'Chin'
        in the take but 'Jaw' in the model", "the take is at 30 fps in mm, the model at 60 fps in cm; ...".
    """
    if is_weight_units(take.units) != is_weight_units(model.units):
        kinds = ("blendshape weights", "points") if is_weight_units(take.units) else ("points", "blendshape weights")
        raise TakeError(take.source, f"the take holds {kinds[0]}, the model was learned from {kinds[1]}")
    if take.points != model.points:
        raise TakeError(take.source, f"the take has {take.points} points, the model {model.points}")
    fitted = model
    if take.names is not None and model.names is not None and list(take.names) != list(model.names):
        if set(take.names) != set(model.names):
            diff = next(i for i, (a, b) in enumerate(zip(take.names, model.names, strict=True)) if a != b)
            raise TakeError(
                take.source,
                f"point {diff} is {take.names[diff]!r} in the take but {model.names[diff]!r} in the model",
            )
        fitted = fitted.reordered(list(take.names))
        log.info("%s: the take's points are in another order than the model's; matched by name", take.source)
    elif take.names is None and model.names is not None:
        shown = ", ".join(model.names[:3]) + (", ..." if model.points > 3 else "")
        log.warning("%s: the take has no point names; its %d points are taken in the model's order (%s)",
                    take.source, take.points, shown)
    mismatch = f"the take is {_where(take.fps, take.units)}, the model {_where(model.fps, model.units)}"
    remedies = []
    if take.units and model.units and take.units != model.units:
        if take.units not in UNIT_METRES or model.units not in UNIT_METRES:
            raise TakeError(take.source, f"{mismatch}: {model.units} cannot be converted to {take.units}")
        if rescale:
            fitted = fitted.rescaled(UNIT_METRES[model.units] / UNIT_METRES[take.units], take.units)
        else:
            remedies.append(f"rescaling (--rescale) converts the model to {take.units}")
    if abs(take.fps / model.fps - 1.0) > FPS_TOLERANCE:
        if resample:
            fitted = fitted.retimed(take.fps)
        else:
            remedies.append(f"resampling (--resample) brings the model to {take.fps:g} fps")
    if remedies:
        raise TakeError(take.source, f"{mismatch}; {' and '.join(remedies)}")
    return fitted


def check_fits(take: Take, model: Model) -> None:
    """Raise TakeError unless the take fits the model as it is.

    It fits when it has the model's points (as many, and the same names in the same order when both have names),
    the model's units (or either has none) and a frame rate within 1% of the model's; a take without names
    against a named model is accepted with a warning. `fit_to` brings the model to a take whose points come in
    another order and, when asked, to its units and its rate.
    """
    if fit_to(take, model) is not model:  # the same names in another order
        assert take.names is not None and model.names is not None
        diff = next(i for i, (a, b) in enumerate(zip(take.names, model.names, strict=True)) if a != b)
        raise TakeError(take.source, f"point {diff} is {take.names[diff]!r} in the take but {model.names[diff]!r} in "
                                     "the model (the same points in another order: fit_to(take, model) matches "
                                     "them by name)")


def analyse(take: Take, model: Model) -> Analysis:
    """Steps 1-7 on a take with a model's neutral, axes, components, filter and thresholds.

    The take must fit the model as it is (`check_fits`); `fit_to` converts a model that does not.
    """
    check_fits(take, model)
    with _numerics(take, "the analysis"):
        return _analyse(take, model)


def _analyse(take: Take, model: Model, consume: bool = False) -> Analysis:
    x, analysed, filled = _fill(take, model.settings.max_gap_s)
    used = np.flatnonzero(~analysed & (model.label >= 0))
    if used.size:
        n = int(used[0])
        raise TakeError(take.source, f"point {take.point_name(n)} is missing in most frames, but the model's "
                                     f"component {int(model.label[n])} needs it")
    motion = None
    if model.reference is not None:
        missing = [take.point_name(int(n)) for n in model.reference_index if not analysed[n]]
        if missing:
            raise TakeError(take.source, f"stabilisation reference {', '.join(missing)} is missing in most frames")
        x, motion = _stabilise(x, model.reference_index, model.reference, out=x if consume else None)
    x_f = apply_filter(x, model.settings.filter, out=x if consume else None)
    del x
    graphs, splines, segs, exprs = _graph_parts(x_f, model, take.fps)
    if not np.isfinite(graphs).all():
        raise TakeError(take.source, f"the take's values are too large to analyse: its component graphs overflow "
                                     f"({_largest_sample(take)})")
    return Analysis(x_f, motion, graphs, splines, segs, exprs, analysed, filled, take.source)


def pool_of(bank: Bank) -> list[Candidate]:
    """The candidates of a bank; ``index`` is the row in the bank."""
    return [
        Candidate(i, int(bank.component[i]), int(bank.sign[i]), float(bank.peak[i]), float(bank.value[i]),
                  float(bank.duration[i]), float(bank.rise_peak[i] - bank.start[i]))
        for i in range(bank.size)
    ]


class Pool:
    """The candidate pool (SPEC 10, 14): the model's bank, plus expressions confirmed along the take when live
    additions are on, at most ``capacity`` per component and sign, oldest out first. Fixed memory.

    The stream adds each expression as it is confirmed; offline adds them in the same order, up to each
    decision's horizon.
    """

    def __init__(self, model: Model, capacity: int = 0):
        self.model = model
        self.fixed = pool_of(model.bank)
        self.capacity = capacity
        self.queues: dict[tuple[int, int], deque[Candidate]] = {}
        self.faces: dict[int, np.ndarray] = {}
        self.face_values: dict[int, np.ndarray] = {}
        self.next_index = model.bank.size
        self._medians: dict[str, dict] = {}

    def add(self, x: Expression | Candidate, displacement: np.ndarray, delay: float = math.nan) -> None:
        """A confirmed expression, the whole face at its peak (``X_f~(t_i) - X0``) and its key pose's delay
        ``t_p - s`` (R8)."""
        if self.capacity <= 0:
            return
        cand = Candidate(self.next_index, x.component, x.sign, x.peak, x.value, x.duration, delay)
        self.next_index += 1
        q = self.queues.setdefault((x.component, x.sign), deque())
        q.append(cand)
        self.faces[cand.index] = displacement
        self.face_values[cand.index] = self.model.graph_values(displacement)
        if len(q) > self.capacity:
            gone = q.popleft().index
            del self.faces[gone], self.face_values[gone]
        self._medians = {}

    def current(self) -> list[Candidate]:
        """The candidates now, bank first, then live ones in the order they were confirmed."""
        return self.fixed + sorted((c for q in self.queues.values() for c in q), key=lambda c: c.index)

    def _median(self, key: str, value) -> dict[tuple[int, int], float]:
        """The median of ``value(candidate)`` per (component, sign) of the current candidates, cached until the
        pool changes."""
        if key not in self._medians:
            cands = [c for c in self.current() if math.isfinite(value(c))]
            self._medians[key] = typical_durations(
                np.array([c.component for c in cands], dtype=np.int64),
                np.array([c.sign for c in cands], dtype=np.int64),
                np.array([value(c) for c in cands]),
            )
        return self._medians[key]

    def typical(self) -> dict[tuple[int, int], float]:
        """Median ``I~`` per (component, sign) of the current candidates (for unknown ends, SPEC 16)."""
        return self._median("duration", lambda c: c.duration)

    def delays(self) -> dict[tuple[int, int], float]:
        """Median key-pose delay ``t_p - s`` per (component, sign) (R8)."""
        return self._median("delay", lambda c: c.delay)

    def peaks(self) -> dict[tuple[int, int], float]:
        """Median ``|G(t^)|`` per (component, sign) (R8's estimated rise)."""
        return self._median("peak", lambda c: abs(c.value))

    def displacement(self, cand: Candidate) -> np.ndarray:
        if cand.index < self.model.bank.size:
            return self.model.bank.displacement[cand.index]
        return self.faces[cand.index]

    def graph_values(self, cand: Candidate) -> np.ndarray:
        """``G_c`` of a candidate's face (C,)."""
        if cand.index < self.model.bank.size:
            return self.model.bank_graph_values[cand.index]
        return self.face_values[cand.index]


class _Confirmations:
    """A take's complete expressions in the order the stream confirms them (capped view known), for offline."""

    def __init__(self, analysis: Analysis, model: Model, capacity: int):
        self.bank = bank_of(analysis, model.x0, model.settings.refined) if capacity > 0 else \
            Bank.empty(model.points)
        cap = model.settings.thresholds.max_expression_s * model.fps
        known = np.minimum(self.bank.end, self.bank.start + cap)
        self.order = np.argsort(known, kind="stable")
        self.known = known[self.order]
        self.next = 0

    def feed(self, pool: Pool, known_end: float) -> None:
        """Add to the pool every expression confirmed by ``known_end``."""
        b = self.bank
        while self.next < self.order.size and self.known[self.next] <= known_end:
            i = self.order[self.next]
            pool.add(Candidate(-1, int(b.component[i]), int(b.sign[i]), float(b.peak[i]), float(b.value[i]),
                               float(b.duration[i])), b.displacement[i], float(b.rise_peak[i] - b.start[i]))
            self.next += 1


def plan_one(
    trig: Trigger, by_component: list[list[Expression]], candidates: list[Candidate], pool: Pool,
    plans: list[Plan],
) -> Plan | str:
    """SPEC steps 10-12 for one trigger: its plan, or the reason it is skipped."""
    model = pool.model
    st = model.settings
    x = trig.expression
    if any(p.window.start <= x.start < p.window.end for p in plans):
        return "inside_window"
    choice = choose(x, by_component, candidates, model.fps, st.select, st.vote_weight, st.w1, st.w2, st.eps_s)
    if choice.winner is None:
        return "no_candidate"
    source = choice.picked[choice.winner][0]
    displacement = pool.displacement(source)
    g_source_all = pool.graph_values(source)
    ids = sorted(choice.own)
    g_own = np.array([choice.own[q].value for q in ids])
    alpha = gain(st.ratio, choice.own[choice.winner].value, float(g_source_all[choice.winner]), g_own,
                 g_source_all[ids], st.max_gain)
    window = Window(start=x.start, duration=x.duration, rho=st.ratio, alpha=alpha)
    return Plan(trig, choice, window, source, displacement)


def _describe(x: Expression) -> dict:
    return {"component": x.component, "start": x.start, "end": x.end if math.isfinite(x.end) else None,
            "peak": x.peak}


def plan_targets(
    analysis: Analysis,
    model: Model,
    frames: list[float] | None = None,
    horizon: int | None = None,
    live: int = 0,
) -> tuple[list[Plan], list[dict]]:
    """SPEC steps 9-12 without the blend: which windows get which anticipation.

    Parameters
    ----------
    frames : explicit targets, or None for every automatic trigger.
    horizon : int | None
        The lookahead ``L`` whose decisions to make (SPEC 17); None is infinite (the whole take known).
    live : int
        Live additions to the bank: at most this many confirmed expressions per component and sign
        (0: off).

    Returns
    -------
    plans : list of Plan, in order of start.
    skipped : list of dicts ``{frame, trigger, reason}``.
    """
    skipped: list[dict] = []
    plans: list[Plan] = []
    total = analysis.graphs.shape[0]
    pool = Pool(model, live)
    confirmed = _Confirmations(analysis, model, live)
    if frames is not None:
        if horizon is not None:
            raise ValueError("explicit frames and a horizon do not go together (the stream plans automatically)")
        triggers = []
        for f in frames:
            if not 0 <= f <= total - 1:
                raise TakeError(analysis.source, f"frame {f} is outside the take's frames 0..{total - 1}")
            at = np.array([float(sp(f)) for sp in analysis.splines])
            hit = explicit_trigger(f, analysis.expressions, at, model.amplitude)
            if hit is None:
                skipped.append({"frame": f, "trigger": None, "reason": "no_expression"})
            else:
                triggers.append(Trigger(hit, f))
        confirmed.feed(pool, math.inf)
        candidates = pool.current()
        for trig in trigger_order(triggers, model.amplitude):
            out = plan_one(trig, analysis.expressions, candidates, pool, plans)
            if isinstance(out, str):
                skipped.append({"frame": trig.frame, "trigger": _describe(trig.expression), "reason": out})
            else:
                plans.append(out)
        return plans, skipped
    st = model.settings
    reach = st.filter.reach
    if horizon is not None and horizon < reach + 2:
        raise ValueError(f"the lookahead must be at least r_f + 2 = {reach + 2} frames, got {horizon}")
    starts = sorted(
        (seg.start, c, seg)
        for c, segs in enumerate(analysis.segments)
        for seg in segs
        if seg.sign != 0 and seg.start_crossing
    )
    i = 0
    while i < len(starts):
        k = trigger_frame(starts[i][0])
        group = []
        while i < len(starts) and trigger_frame(starts[i][0]) == k:
            group.append(starts[i])
            i += 1
        known = knowledge(k, horizon, reach, total)
        confirmed.feed(pool, known.known_end)
        candidates = pool.current()
        typical = pool.typical()
        triggers = []
        for _, c, seg in group:
            if not (known.ended or seg.end <= known.known_end):
                # Its end lies past the horizon: unknown, as the stream sees it.
                seg = Segment(seg.sign, seg.start, math.inf, seg.start_crossing, False)
            x = expression_at(seg, c, analysis.splines[c], float(model.amplitude[c]), model.fps, st.thresholds,
                              known, typical)
            if x is not None and abs(x.value) >= st.thresholds.trigger_ratio * model.amplitude[c]:
                triggers.append(Trigger(x))
        if not triggers:
            continue
        by_component = [
            [x for x in exprs if known.ended or known_by(x, model.fps, st.thresholds) <= known.known_end]
            for exprs in analysis.expressions
        ]
        for trig in trigger_order(triggers, model.amplitude):
            out = plan_one(trig, by_component, candidates, pool, plans)
            if isinstance(out, str):
                skipped.append({"frame": None, "trigger": _describe(trig.expression), "reason": out})
            else:
                plans.append(out)
    return plans, skipped


def plan_refined(
    analysis: Analysis,
    model: Model,
    frames: list[float] | None = None,
    horizon: int | None = None,
    live: int = 0,
) -> tuple[list[RefinedPlan], list[dict]]:
    """The refined method's decisions (R1-R11) on a whole take, or as the stream makes them at lookahead
    ``horizon`` (R8, R11: the loop over output frames ``k``, each trigger decided at the first ``k`` that knows
    it); arguments as :func:`plan_targets`."""
    pool = Pool(model, live)
    confirmed = _Confirmations(analysis, model, live)
    planner = Planner(model, pool, horizon)
    total = analysis.graphs.shape[0]
    full = ArrayView(analysis.graphs)
    sample = take_sampler(analysis.x_f) if total >= 2 else (lambda t, out: np.copyto(out, analysis.x_f[0]))
    st = model.settings
    # An expression's rise reads only frames its capped view covers and 0.5 s before: computed on the whole
    # graphs, it is what every horizon that knows the expression computes.
    rises = [[planner.rise(full, x) for x in per] for per in analysis.expressions]
    plans: list[RefinedPlan] = []
    skipped: list[dict] = []

    def keep(out: list) -> None:
        for item in out:
            (skipped if isinstance(item, dict) else plans).append(item)

    if frames is not None:
        if horizon is not None:
            raise ValueError("explicit frames and a horizon do not go together (the stream plans automatically)")
        for f in frames:
            if not 0 <= f <= total - 1:
                raise TakeError(analysis.source, f"frame {f} is outside the take's frames 0..{total - 1}")
        confirmed.feed(pool, math.inf)
        picks, skipped = explicit_rises(frames, rises, lambda f: np.array([float(sp(f)) for sp in analysis.splines]),
                                        model.amplitude)
        ctx = Context(0, full, rises, pool.current(), sample)
        frame_of = {id(r): f for f, r in reversed(picks)}
        for r in size_order(list({id(r): r for _, r in picks}.values()), model.amplitude):
            keep(planner.plan_all([r], ctx, frame_of[id(r)]))
        return sorted(plans, key=lambda p: p.window.onset), skipped
    if horizon is None:
        confirmed.feed(pool, math.inf)
        ctx = Context(0, full, rises, pool.current(), sample)
        triggers = [r for per in rises for r in per
                    if abs(r.expression.value) >= st.thresholds.trigger_ratio * model.amplitude[r.component]]
        keep(planner.plan_all(triggers, ctx))
        return sorted(plans, key=lambda p: p.window.onset), skipped
    reach = st.filter.reach
    if horizon < reach + 2:
        raise ValueError(f"the lookahead must be at least r_f + 2 = {reach + 2} frames, got {horizon}")
    starts = sorted((seg.start, c, seg) for c, segs in enumerate(analysis.segments) for seg in segs
                    if seg.sign != 0 and seg.start_crossing)
    pending: list[tuple[Waiting, Segment]] = []
    i = 0
    for k in range(total):
        known = knowledge(k, horizon, reach, total)
        while i < len(starts) and starts[i][0] <= known.known_end:
            pending.append((Waiting(starts[i][0], starts[i][1]), starts[i][2]))
            i += 1
        if not pending:
            continue
        confirmed.feed(pool, known.known_end)
        view = full.at(known.known_end)
        decided, waiting = [], []
        for item in pending:
            w, seg = item
            w.update(view)
            seen = seg if known.ended or seg.end <= known.known_end else Segment(seg.sign, seg.start, math.inf,
                                                                                  seg.start_crossing, False)
            if not w.may_decide(planner, seen, known):
                waiting.append(item)
                continue
            got = watch(planner, seg, w.component, known, view, lambda c=w.component: analysis.splines[c])
            if got is None:
                waiting.append(item)
            elif got is not False:
                decided.append(got)
        pending = waiting
        if decided:
            others = [[r for r in per if known.ended or known_by(r.expression, model.fps, st.thresholds)
                       <= known.known_end] for per in rises]
            keep(planner.plan_all(decided, Context(k, view, others, pool.current(), sample)))
    return sorted(plans, key=lambda p: p.window.onset), skipped


def blend_refined(x_f: np.ndarray, plans: list[RefinedPlan], y: np.ndarray, bounds: WeightBounds | None = None
                  ) -> None:
    """Write every refined plan's frames into ``y`` (T, N, 3), a copy of ``x_f`` (R5, R7, R10; with ``bounds``, a
    blendshape model's B2)."""
    if x_f.shape[0] < 2:
        return
    sample = take_sampler(x_f)
    scratch = np.empty(x_f.shape[1:])
    for p in plans:
        for u in p.window.frames(x_f.shape[0]).tolist():
            release_frame(sample, x_f[u], p.window, p.displacement, p.support, p.weight, u, y[u], scratch, bounds)


def anticipate(
    take: Take,
    model: Model | None = None,
    frames: list[float] | None = None,
    settings: Settings | None = None,
    horizon: int | None = None,
    live: int = 0,
    rescale: bool = False,
    resample: bool = False,
    consume: bool = False,
    **overrides,
) -> Result:
    """Insert anticipation before the take's expressions (SPEC steps 1-13).

    Parameters
    ----------
    take : Take
    model : Model | None
        A calibration model; None learns one from the take itself (the paper's algorithm, with the take's
        own complete expressions as the pool).
    frames : list of frames | None
        Explicit targets (the paper's user-selected expressions); None plans every automatic trigger.
    settings, overrides
        Learning and choosing settings when ``model`` is None (see :class:`Settings`).
    horizon : int | None
        Make the decisions a live processor with this lookahead ``L`` makes (SPEC 17): the exact frames
        ``stream`` must emit. None (default) knows the whole take: the paper's algorithm.
    live : int
        Live additions to the bank (at most this many per component and sign; 0: off).
    rescale, resample : bool
        With a model: convert its lengths to the take's units, and bring it to the take's frame rate, when they
        differ (see :func:`fit_to`, which also matches named points in another order). Without, a take in other
        units or at a rate more than 1% away is refused.
    consume : bool
        Work in the take's own memory, one copy of the take instead of three (the command lines do): its
        positions are stabilised, filtered and blended in place, a window's blend reading a copy of the frames
        it reads taken before any is written. The output is the same, bit for bit. The take's positions are
        then the output (`Result.positions`, unless the take had missing samples: they are filled in a copy),
        ``result.analysis.x_f`` is None and ``result.before`` is not available (plots need ``consume=False``).
        A take of blendshape weights, and one with samples of 1e100 or more (whose error messages name its
        samples), are worked on as with ``consume=False``.

    Returns
    -------
    Result
        In the take's point order, units and frames; ``result.model`` is the model as fitted to the take.
    """
    # At a finite horizon a missing sample holds its last valid one, as in the stream (which cannot interpolate
    # across a gap whose end it has not seen); the calibration still fills its gaps.
    held = horizon is not None and not np.isfinite(take.positions).all()
    analysis = None
    consume = consume and _consumable(take)
    if model is None:
        model, analysis = _learn(take, _settings(settings, overrides), consume)
    else:
        model = fit_to(take, model, rescale, resample)
        if settings is not None or overrides:
            model = replace(model, settings=_settings(settings or model.settings, overrides))
    if analysis is None or held:
        seen = replace(take, positions=hold_missing(take.positions, model)) if held else take
        with _numerics(take, "the analysis"):
            analysis = _analyse(seen, model, consume)
    x_f = analysis.x_f
    bounds = WeightBounds(model.upper, model.label) if model.upper is not None else None
    if model.settings.method == "refined":
        plans, skipped = plan_refined(analysis, model, frames, horizon, live)
    else:
        plans, skipped = plan_targets(analysis, model, frames, horizon, live)
    if consume:
        y = x_f
        _blend_in_place(x_f, plans, model.settings.method, bounds)
        analysis = replace(analysis, x_f=None)
    else:
        y = x_f.copy()
        if model.settings.method == "refined":
            blend_refined(x_f, plans, y, bounds)
        for p in plans if model.settings.method == "paper" else ():
            # Windows are disjoint and read only x_f, so each is written as soon as it is blended.
            f, frames_y = blend_window(x_f, p.window, p.displacement)
            if bounds is not None:
                for u, row in zip(f.tolist(), frames_y, strict=True):
                    bounds.finish_whole(row, x_f[u])
            y[f] = frames_y
            del frames_y
    if analysis.motion is not None:
        y = unstabilise(y, analysis.motion, out=y)
    if not analysis.analysed.all():
        y[:, ~analysis.analysed] = take.positions[:, ~analysis.analysed]
    from offline.report import build_report

    report = build_report(take, model, analysis, plans, skipped)
    return Result(y, report, model, analysis, plans, _Before(analysis, plans))


CONSUME_BELOW = 1e100  # anticipate(consume=True) works in the take's memory only when every sample is smaller


def _consumable(take: Take) -> bool:
    """Whether ``anticipate(consume=True)`` may work in the take's own memory: a take of points (learning reads
    a take of weights again once it is filtered) whose samples are all below `CONSUME_BELOW` in magnitude (a
    take too large to analyse fails with a message naming its own samples, which must still be there)."""
    if is_weight_units(take.units):
        return False
    x = take.positions
    step = max(1, (1 << 22) // max(1, x[0].size))
    return not any((np.abs(x[lo : lo + step]) >= CONSUME_BELOW).any() for lo in range(0, x.shape[0], step))


WINDOW_MARGIN = 2  # frames a window's blend reads beyond its own on each side (a cubic Hermite's i-1 .. i+2)


def _blend_in_place(x_f: np.ndarray, plans: list, method: str, bounds: WeightBounds | None) -> None:
    """Blend every plan into ``x_f`` itself: what `blend_refined` (or the paper's windows) write into a copy.

    A window reads ``X_f`` at its own frames and up to `WINDOW_MARGIN` frames either side: each reads a copy
    of those frames made before it writes, with the frames earlier windows wrote taken from their copies
    (kept while a later window may read them), so every window reads exactly what it reads in ``X_f``.
    Windows are blended in the plans' order, as `anticipate` does without ``consume``.
    """
    total = x_f.shape[0]
    if method == "refined" and total < 2:
        return
    reads = [(max(0, math.floor(p.window.start) - WINDOW_MARGIN),
              min(total - 1, math.ceil(p.window.end) + WINDOW_MARGIN)) for p in plans]
    needed = [min((lo for lo, _ in reads[i:]), default=total) for i in range(len(reads))]  # lowest read from i
    before: dict[int, np.ndarray] = {}  # frame -> X_f there, for the frames already written
    scratch = np.empty(x_f.shape[1:])
    for p, (lo, hi), keep_from in zip(plans, reads, needed, strict=True):
        for u in [u for u in before if u < keep_from]:
            del before[u]
        local = x_f[lo : hi + 1].copy()
        for u, frame in before.items():
            if lo <= u <= hi:
                local[u - lo] = frame
        sample = _window_sampler(local, lo, total - 1)
        frames = p.window.frames(total)
        if method == "refined":
            for u in frames.tolist():
                release_frame(sample, local[u - lo], p.window, p.displacement, p.support, p.weight, u, x_f[u],
                              scratch, bounds)
        elif frames.size:
            frames_y = blend_frames(sample, p.window, p.displacement, frames)
            if bounds is not None:
                for u, row in zip(frames.tolist(), frames_y, strict=True):
                    bounds.finish_whole(row, local[u - lo])
            x_f[frames] = frames_y
        before.update((u, local[u - lo]) for u in frames.tolist())


def _window_sampler(local: np.ndarray, first: int, last: int):
    """`offline.blend.take_sampler` of a take of ``last + 1`` frames, reading only frames ``first ..`` held in
    ``local``; a read outside them raises."""
    end = first + local.shape[0]

    def frames(lo: int, hi: int) -> np.ndarray:
        if lo < first or hi > end:
            raise IndexError(f"a window read frames {lo}..{hi - 1}, outside its copy of {first}..{end - 1}")
        return local[lo - first : hi - first]

    def sample(t: float, out: np.ndarray) -> None:
        hermite_into(frames, t, 0, last, out)

    return sample


class _Before:
    """``result.before[i]``: plan ``i``'s window frames without anticipation, computed on demand from ``X_f``."""

    def __init__(self, analysis: Analysis, plans: list[Plan]):
        self._analysis = analysis
        self._plans = plans

    def __len__(self) -> int:
        return len(self._plans)

    def __getitem__(self, i: int) -> np.ndarray:
        if self._analysis.x_f is None:
            raise ValueError("anticipate(..., consume=True) blends into X_f: the frames before are not kept")
        f = self._plans[i].window.frames(self._analysis.x_f.shape[0])
        frames = self._analysis.x_f[f]
        if self._analysis.motion is not None:
            frames = unstabilise_frames(frames, self._analysis.motion, f)
        return frames


def unstabilise_frames(frames_y: np.ndarray, motion: RigidMotion, frames: np.ndarray) -> np.ndarray:
    """Map stabilised frames (K, N, 3) at frame indices ``frames`` back to the take's head motion."""
    sub = RigidMotion(motion.rotation[frames], motion.centroid[frames], motion.target_centroid)
    return unstabilise(frames_y, sub)
