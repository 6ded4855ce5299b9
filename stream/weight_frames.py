"""Weight frames through the point processor (SPEC "Blendshape takes", B1-B2), for the live transports of weights.

A blendshape take runs through the processor as a take of points: channel ``n`` is point ``n`` at ``(w_n, 0, 0)``
(`offline.blendshapes.take_of`), and a model learned from one has ``units == "weight"`` and the channels' names. A
live input of weights (Live Link Face, VMC) maps what it receives onto the model's channels by name and hands the
processor the ``(C, 3)`` frame of `weight_frame`; an output reads the weights back with `weights_of`. What the model
does not analyse travels with its frame, delayed by the same ``L`` frames, and goes out unchanged (`Carried`): the
channels the model has not, the head and eye rotations, the input packet's subject and frame time, VMC's root and
bone messages.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from offline.regions import is_weight_units


def is_weight_model(model) -> bool:
    """Whether `model` was learned from a blendshape take (its points are channels at ``(w, 0, 0)``)."""
    return is_weight_units(model.units)


def require_weight_model(model, option: str) -> list[str]:
    """The model's channel names, or a ValueError (one line) saying that `option` needs a weight model.

    Raises
    ------
    ValueError
        A model of points (its units are not ``"weight"``), or a weight model without channel names.
    """
    if not is_weight_model(model):
        units = f"units {model.units!r}" if model.units else "no units"
        raise ValueError(
            f"{option} carries blendshape weights: it needs a model calibrated on a blendshape take "
            f"(units 'weight'); this one is a model of {model.points} points ({units})"
        )
    if model.names is None:
        raise ValueError(f"{option}: the weight model has no channel names to match the input's by")
    return list(model.names)


def weight_frame(values: np.ndarray) -> np.ndarray:
    """The processor's frame of a weight vector.

    Parameters
    ----------
    values : (C,) float
        The weights of the model's channels; NaN is a missing sample.

    Returns
    -------
    (C, 3) float64
        ``[:, 0]`` the weights, ``[:, 1:]`` zero; a missing weight makes its row NaN, as `take_of` does (the
        missing-sample rules then apply per channel).
    """
    values = np.asarray(values, dtype=np.float64)
    out = np.zeros((values.shape[0], 3))
    out[:, 0] = values
    out[np.isnan(values)] = np.nan
    return out


def weights_of(positions: np.ndarray) -> np.ndarray:
    """The weights of a processor frame ``(C, 3)``: ``positions[:, 0]`` (a view)."""
    return positions[:, 0]


@dataclass
class Carried:
    """What travels with a frame of weights without being analysed, and goes out with it ``L`` frames later.

    Attributes
    ----------
    names : list[str]
        Channels the input sent that the model has not (Apple's names for ARKit channels, others as sent).
    values : (K,) float64
        Their values.
    rotations : (9,) float64 | None
        Head yaw, pitch, roll, left and right eye yaw, pitch, roll (`offline.blendshapes.ROTATION_NAMES`), from a
        Live Link Face packet.
    packet : stream.livelink.packet.LiveLinkFrame | None
        The Live Link Face packet the frame came in (its subject, device and frame time go out with it).
    messages : list[tuple[str, list]]
        VMC root and bone messages (address, arguments) that came with the frame.
    presets : dict[str, str]
        VMC channels whose value came under a VRM preset (``eyeBlinkLeft``: ``Blink_L``), sent back under it.
    """

    names: list[str] = field(default_factory=list)
    values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rotations: np.ndarray | None = None
    packet: object | None = None
    messages: list[tuple[str, list]] = field(default_factory=list)
    presets: dict[str, str] = field(default_factory=dict)


def take_rotations(take) -> np.ndarray | None:
    """(T, 9) a replayed weight take's head and eye rotations in `ROTATION_NAMES` order (NaN where the take has
    none of a rotation, 0 where a frame is missing), so that they leave with their frames; None without any."""
    from offline.blendshapes import ROTATION_NAMES

    wt = take.meta.get("weight_take") if isinstance(take.meta, dict) else None
    if wt is None or wt.rotations is None or wt.rotations.shape[0] != take.frames:
        return None
    out = np.zeros((take.frames, len(ROTATION_NAMES)))
    where = {n: i for i, n in enumerate(wt.rotation_names or [])}
    for k, name in enumerate(ROTATION_NAMES):
        if name in where:
            out[:, k] = wt.rotations[:, where[name]]
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)


def carried_of(frame) -> Carried | None:
    """The `Carried` of an emitted frame (``stream.receive.Emitted``), or None when its input carried nothing."""
    extra = getattr(frame, "extra", None)
    return extra if isinstance(extra, Carried) else None


def channel_slots(names: Sequence[str], channels: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Where an input's channels go: per input channel its model channel (or -1), and the inputs the model lacks.

    Returns
    -------
    slots : (len(names),) int64
        The model channel of each input channel, -1 where the model has none.
    others : (K,) int64
        The input channels with slot -1, in order.
    """
    where = {n: i for i, n in enumerate(channels)}
    slots = np.array([where.get(n, -1) for n in names], dtype=np.int64)
    return slots, np.flatnonzero(slots < 0)
