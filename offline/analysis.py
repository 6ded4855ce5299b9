"""A take through steps 1-8: learning a model from it, or analysing it with one (SPEC "Data", steps 1-8).

Gaps are filled (SPEC "Data"), head motion taken out (1) and the take filtered (2); learning finds the neutral pose,
the directions and the components (3-5; B1 for weights); both compute the graphs, segments and expressions (6-7); the
bank keeps a take's complete expressions (8). A numerical failure becomes a TakeError naming the file and the sample.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from offline.bank import Bank
from offline.blend.sampling import sample_take
from offline.blendshapes import REGIONS
from offline.components import find_components, neighbours
from offline.errors import TakeError
from offline.filtering import apply_filter, motion_range
from offline.gaps import fill_gaps
from offline.graph.pieces import interpolant
from offline.graph.projection import animation_graphs
from offline.graph.segments import Expression, Segment, expressions
from offline.model import Model
from offline.model_fit import check_fits
from offline.pca import CovarianceOverflowError, moving_points, neutral_pose, principal_directions
from offline.regions import apply_gains, channel_bounds, gain_factors, in_regions, is_weight_units, region_components
from offline.rise import ArrayView, holds, key_pose, largest_size, onset, whole_rise_peak
from offline.settings import Refinements, Settings
from offline.stabilize import HEAD_MOTION, RigidMotion, check_references, head_motion, kabsch, rigid_points, stabilise
from offline.take import Take

LOG = logging.getLogger("offline")
SUGGEST_LIMIT = 1e100  # beyond this a take's squared distances overflow: no suggestion is made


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

    x_f: np.ndarray | None
    motion: RigidMotion | None
    graphs: np.ndarray
    splines: list[CubicHermiteSpline]
    segments: list[list[Segment]]
    expressions: list[list[Expression]]
    analysed: np.ndarray
    filled: list[tuple[int, int, int]] = field(default_factory=list)
    source: str | None = None

    def filtered(self) -> np.ndarray:
        """``X_f`` (T, N, 3); a ValueError once ``anticipate(..., consume=True)`` has blended into it."""
        if self.x_f is None:
            raise ValueError("anticipate(..., consume=True) blends into X_f: the filtered take is not kept")
        return self.x_f

    def all_expressions(self) -> list[Expression]:
        return [x for per in self.expressions for x in per]


def learn_and_analyse(take: Take, settings: Settings, consume: bool = False) -> tuple[Model, Analysis]:
    """Steps 1-8 on a calibration take: the model learned from it and the take's analysis with it. ``consume``
    stabilises and filters in the take's own memory (`offline.pipeline.anticipate`)."""
    with numerical_errors(take, "learning"):
        return _learn_model(take, settings, consume)


def _learn_model(take: Take, settings: Settings, consume: bool = False) -> tuple[Model, Analysis]:
    x, analysed, filled = _fill(take, settings.max_gap_s)
    reference = None
    ref_index = np.empty(0, dtype=np.int64)
    motion = None
    if settings.antagonists is not None and not is_weight_units(take.units):
        raise TakeError(take.source, "an antagonist table (--antagonists) applies to a take of blendshape weights")
    if settings.stabilize and is_weight_units(take.units):
        raise TakeError(take.source, "stabilisation (step 1) does not apply to a take of blendshape weights")
    if settings.region_gains:
        if not is_weight_units(take.units):
            raise TakeError(take.source, "a gain per region (--gain) applies to a take of blendshape weights")
        x = _gain(x, take, take.names, settings.region_gains, consume)
    if not settings.stabilize and not is_weight_units(take.units):
        _suggest_references(take, x, analysed)
    if settings.stabilize:
        ref_index = _reference_indices(take, settings.stabilize, analysed)
        reference = neutral_pose(x[:, ref_index], settings.neutral)
        try:
            check_references(reference, ", ".join(take.point_name(int(n)) for n in ref_index))
        except ValueError as exc:
            raise TakeError(take.source, str(exc)) from None
        x, motion = _stabilise(x, ref_index, reference, out=x if consume else None)
    if settings.filter.causal:  # the One Euro filter's beta is per motion range: this take's
        settings = replace(settings, filter=replace(settings.filter, scale=motion_range(x)))
    x_f = apply_filter(x, settings.filter, out=x if consume else None, fps=take.fps)
    del x
    x0 = neutral_pose(x_f, settings.neutral)
    weights = is_weight_units(take.units)
    if weights:
        comps, magnitude = region_components(x_f, x0, take.names, analysed, settings.static_ratio, settings.antagonists)
        if comps.count == 0:
            raise TakeError(
                take.source,
                "no region of blendshape channels moves (B1's regions: "
                f"{', '.join(REGIONS)}; channels {', '.join((take.names or [])[:4])}, ...)",
            )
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
    model.bank = bank_of(analysis, model)
    model.a_max = largest_acceleration(x_f, analysed & in_regions(take.names, take.points) if weights else analysed)
    if weights:
        model.upper = channel_bounds(take.positions[:, :, 0])
    model.size_scale = largest_size(model, graphs, exprs)
    return model, analysis


def bank_of(analysis: Analysis, model: Model) -> Bank:
    """Every complete expression of an analysed take, with the whole face at its peak (SPEC 8), its key pose ``t_p``
    (R10, to the whole rise: `offline.rise.whole_rise_peak`) and whether it holds after its key pose (`held_of`)."""
    rf = model.settings.refined
    done = [x for x in analysis.all_expressions() if x.complete]
    view = ArrayView(analysis.graphs)
    rise_peak = np.array([whole_rise_peak(view, x, rf) for x in done], dtype=np.float64)
    peaks = np.array([x.peak for x in done])
    x0 = model.x0
    displacement = sample_take(analysis.filtered(), peaks) - x0 if done else np.empty((0,) + x0.shape)
    delta = model.settings.thresholds.neutral_band * model.amplitude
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
        held=np.array([held_of(view, x, float(delta[x.component]), model.fps, rf) for x in done], dtype=bool),
    )


def held_of(view: ArrayView, x: Expression, delta: float, fps: float, rf: Refinements) -> bool:
    """Whether an expression holds after its key pose as R1 tests a fast rise (`offline.rise.holds`, from its
    onset ``G(o)``): False without an onset."""
    t_p, value = key_pose(view, x, rf)
    o = onset(view, x.component, x.start, t_p, delta, fps, rf)
    return o is not None and holds(view, x, t_p, value, view.value(x.component, o), fps, rf)


def largest_acceleration(x_f: np.ndarray, analysed: np.ndarray) -> float:
    """``a_max``: the largest ``||X_f[t+1] - 2 X_f[t] + X_f[t-1]||`` over frames and analysed points (step 8, for
    R6's acceleration bound)."""
    if x_f.shape[0] < 3:
        return 0.0
    best = 0.0
    idx = np.flatnonzero(analysed)
    step = max(1, (1 << 22) // max(1, 3 * idx.size))
    for lo in range(1, x_f.shape[0] - 1, step):
        hi = min(lo + step, x_f.shape[0] - 1)
        acc = x_f[lo + 1 : hi + 1, idx] - 2.0 * x_f[lo:hi, idx] + x_f[lo - 1 : hi - 1, idx]
        best = max(best, float(np.sqrt(np.einsum("tnk,tnk->tn", acc, acc).max())))
    return best


def analyse(take: Take, model: Model) -> Analysis:
    """Steps 1-7 on a take with a model's neutral, axes, components, filter and thresholds.

    The take must fit the model as it is (`check_fits`); `fit_to` converts a model that does not.
    """
    check_fits(take, model)
    with numerical_errors(take, "the analysis"):
        return analyse_fitted(take, model)


def analyse_fitted(take: Take, model: Model, consume: bool = False) -> Analysis:
    """`analyse` of a take the model already fits, numerical failures left as they are (`numerical_errors`);
    ``consume`` as in `learn_and_analyse`."""
    x, analysed, filled = _fill(take, model.settings.max_gap_s)
    used = np.flatnonzero(~analysed & (model.label >= 0))
    if used.size:
        n = int(used[0])
        what = "channel" if is_weight_units(take.units) else "point"
        raise TakeError(
            take.source,
            f"{what} {take.point_name(n)!r} is missing in most frames, but the model's "
            f"component {int(model.label[n])} needs it",
        )
    motion = None
    if model.settings.region_gains:
        x = _gain(x, take, model.names, model.settings.region_gains, consume)
    if model.reference is not None:
        missing = [take.point_name(int(n)) for n in model.reference_index if not analysed[n]]
        if missing:
            raise TakeError(take.source, f"stabilisation reference {', '.join(missing)} is missing in most frames")
        x, motion = _stabilise(x, model.reference_index, model.reference, out=x if consume else None)
    x_f = apply_filter(x, model.settings.filter, out=x if consume else None, fps=model.fps)
    del x
    graphs, splines, segs, exprs = _graph_parts(x_f, model, take.fps)
    if not np.isfinite(graphs).all():
        raise TakeError(
            take.source,
            f"the take's values are too large to analyse: its component graphs overflow ({_largest_sample(take)})",
        )
    return Analysis(x_f, motion, graphs, splines, segs, exprs, analysed, filled, take.source)


def _fill(take: Take, max_gap_s: float = 0.25) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int, int]]]:
    """Positions with gaps filled and left-out points zeroed; the analysed mask; the filled gaps."""
    x = take.positions
    if np.isfinite(x).all():
        return x, np.ones(take.points, dtype=bool), []
    gaps = fill_gaps(x, take.fps, take.names, take.source, max_gap_s)
    work = gaps.positions
    work[:, ~gaps.analysed] = 0.0
    return work, gaps.analysed, list(gaps.filled)


def _gain(x: np.ndarray, take: Take, names: list[str] | None, gains, consume: bool) -> np.ndarray:
    """``--gain`` on the weights ``x`` (T, N, 3) (`offline.regions.apply_gains`): in place when ``x`` is a copy
    or ``consume`` lets the take's own memory be worked in, else on a copy."""
    factors = gain_factors(names, gains)
    if factors is None:
        return x
    if x is take.positions and not consume:
        x = x.copy()
    apply_gains(x, factors)
    return x


def _suggest_references(take: Take, x: np.ndarray, analysed: np.ndarray) -> None:
    """A marker take learned without stabilisation whose head moves: a warning naming the points that kept their
    distances best in it, as references to check and pass (`offline.stabilize.rigid_points`)."""
    if not np.isfinite(x).all() or np.abs(x).max() > SUGGEST_LIMIT:
        return  # the analysis names such samples (too large to analyse) itself
    with np.errstate(all="ignore"):
        index = rigid_points(x, analysed)
        if index.size < 3:
            return
        moved = head_motion(x, index)
    if not moved > HEAD_MOTION:
        return
    names = ",".join(take.point_name(int(n)) for n in index)
    LOG.warning(
        "%s: no --stabilize: the head moves %.1f%% of the face's size on average and its motion stays in the "
        "components; the points that kept their distances best here are %s (if they are on the skull, not the jaw "
        "or brows: --stabilize %s)",
        take.source or "the take",
        100.0 * moved,
        names,
        names,
    )


def _reference_indices(take: Take, refs: tuple[str, ...], analysed: np.ndarray) -> np.ndarray:
    idx = take.resolve_points(list(refs))
    bad = [take.point_name(int(n)) for n in idx if not analysed[n]]
    if bad:
        raise TakeError(take.source, f"stabilisation reference {', '.join(bad)} is missing in most frames")
    return idx


def _stabilise(
    x: np.ndarray, index: np.ndarray, reference: np.ndarray, out: np.ndarray | None = None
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
        s, x = expressions(
            c, graphs[:, c], splines[c], float(model_like.amplitude[c]), fps, model_like.settings.thresholds
        )
        segs.append(s)
        exprs.append(x)
    return graphs, splines, segs, exprs


@contextlib.contextmanager
def numerical_errors(take: Take, doing: str) -> Iterator[None]:
    """Turn a numerical failure on a take (an overflowing covariance, a LinAlgError) into a TakeError naming the
    file and the point whose samples caused it (or the take's largest sample, when it cannot tell)."""
    try:
        yield
    except CovarianceOverflowError as exc:
        # Stabilised on a reference with a huge sample, every point overflows: name the one holding the sample.
        x = take.positions[:, exc.points]
        n = int(exc.points[int(np.argmax(np.where(np.isfinite(x), np.abs(x), 0.0).max(axis=(0, 2))))])
        more = f" ({exc.points.size - 1} more point(s) too)" if exc.points.size > 1 else ""
        raise TakeError(
            take.source,
            f"point {_point(take, n)} has samples too large to analyse: its covariance "
            f"overflows ({_largest_sample(take, n)}){more}",
        ) from None
    except (np.linalg.LinAlgError, FloatingPointError, OverflowError) as exc:
        what = " ".join(str(exc).split()) or type(exc).__name__
        raise TakeError(take.source, f"{doing} failed numerically ({what}); {_largest_sample(take)}") from None


def _point(take: Take, n: int) -> str:
    return repr(take.names[n]) if take.names is not None else f"#{n}"


def _largest_sample(take: Take, n: int | None = None) -> str:
    """Where the take's (or point `n`'s) largest finite sample is, for a message."""
    x = take.positions if n is None else take.positions[:, n : n + 1]
    mag = np.where(np.isfinite(x), np.abs(x), 0.0)
    t, m, _ = np.unravel_index(int(np.argmax(mag)), mag.shape)
    point = int(m) if n is None else n
    return f"the largest sample is {float(mag[t, m].max()):.3g} at point {_point(take, point)}, frame {int(t)}"
