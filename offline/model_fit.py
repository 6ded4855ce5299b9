"""A model on a take recorded otherwise than its calibration (SPEC "Data", steps 8 and 14): the points matched by
name, the lengths converted, the frame rate brought to the take's, or a TakeError naming the first mismatch."""

from __future__ import annotations

import logging

from offline.errors import TakeError
from offline.model import Model
from offline.regions import is_weight_units
from offline.take import Take

log = logging.getLogger("offline")

UNIT_METRES = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}  # the length units `fit_to` converts between
FPS_TOLERANCE = 0.01  # frame rates this close to the model's are taken as they are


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
        unit = "channels" if is_weight_units(take.units) else "points"
        raise TakeError(take.source, f"the take has {take.points} {unit}, the model {model.points}")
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
        log.warning(
            "%s: the take has no point names; its %d points are taken in the model's order (%s)",
            take.source,
            take.points,
            shown,
        )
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
        raise TakeError(
            take.source,
            f"point {diff} is {take.names[diff]!r} in the take but {model.names[diff]!r} in "
            "the model (the same points in another order: fit_to(take, model) matches "
            "them by name)",
        )


def _where(fps: float, units: str) -> str:
    return f"at {fps:g} fps" + (f" in {units}" if units and not is_weight_units(units) else "")
