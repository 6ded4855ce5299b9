"""The public API: learn a model from a take, anticipate a take (SPEC steps 1-13).

>>> model = learn(take)                      # steps 1-8
>>> result = anticipate(take, model)         # steps 9-13 (the take is its own calibration when model is None)

The steps are in ``offline.analysis`` (1-8, the model fitted to a take by ``offline.model_fit``),
``offline.planning`` and ``offline.refined_planning`` (9-12, the pool in ``offline.pool``) and ``offline.blend`` (the
blend of 12, into a copy or into the take's memory); this module chains them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from offline.analysis import Analysis, analyse_fitted, learn_and_analyse, numerical_errors
from offline.blend.consume import blend_paper_in_place, blend_refined_in_place, consumable
from offline.blend.paper import blend_paper
from offline.blend.release import blend_refined
from offline.gaps import hold_missing
from offline.model import Model
from offline.model_fit import fit_to
from offline.planning import Plan, plan_targets
from offline.refined import RefinedPlan
from offline.refined_planning import plan_refined
from offline.regions import WeightBounds
from offline.settings import Settings
from offline.stabilize import RigidMotion, unstabilise
from offline.take import Take

__all__ = ["Result", "anticipate", "learn", "unstabilise_frames"]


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
    plans : list of Plan (the paper's method) or of RefinedPlan (the refined method)
    before : sequence of (K, N, 3) float64
        ``before[i]``: plan ``i``'s window frames without anticipation (``X_f`` there, in the take's
        space), computed when asked for.
    """

    positions: np.ndarray
    report: dict
    model: Model
    analysis: Analysis
    plans: Sequence[Plan | RefinedPlan]
    before: _Before


def _settings(settings: Settings | None, overrides: dict) -> Settings:
    settings = settings or Settings()
    return replace(settings, **overrides) if overrides else settings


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
    return learn_and_analyse(take, _settings(settings, overrides))[0]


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
    consume = consume and consumable(take)
    if model is None:
        model, analysis = learn_and_analyse(take, _settings(settings, overrides), consume)
    else:
        model = fit_to(take, model, rescale, resample)
        if settings is not None or overrides:
            model = replace(model, settings=_settings(settings or model.settings, overrides))
    if analysis is None or held:
        seen = replace(take, positions=hold_missing(take.positions, model)) if held else take
        with numerical_errors(take, "the analysis"):
            analysis = analyse_fitted(seen, model, consume)
    x_f = analysis.filtered()
    bounds = WeightBounds.of(model)
    plans: list[Plan] | list[RefinedPlan]
    # Each method plans on X_f, then blends into a copy of it, or into X_f itself when consuming.
    if model.settings.method == "refined":
        refined, skipped = plan_refined(analysis, model, frames, horizon, live)
        y = x_f if consume else x_f.copy()
        if consume:
            blend_refined_in_place(x_f, refined, bounds)
        else:
            blend_refined(x_f, refined, y, bounds)
        plans = refined
    else:
        paper, skipped = plan_targets(analysis, model, frames, horizon, live)
        y = x_f if consume else x_f.copy()
        if consume:
            blend_paper_in_place(x_f, paper, bounds)
        else:
            blend_paper(x_f, paper, y, bounds)
        plans = paper
    if consume:
        analysis = replace(analysis, x_f=None)
    if analysis.motion is not None:
        y = unstabilise(y, analysis.motion, out=y)
    if not analysis.analysed.all():
        y[:, ~analysis.analysed] = take.positions[:, ~analysis.analysed]
    from offline.report import build_report

    report = build_report(take, model, analysis, plans, skipped)
    return Result(y, report, model, analysis, plans, _Before(analysis, plans))


class _Before:
    """``result.before[i]``: plan ``i``'s window frames without anticipation, computed on demand from ``X_f``."""

    def __init__(self, analysis: Analysis, plans: Sequence[Plan | RefinedPlan]):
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
