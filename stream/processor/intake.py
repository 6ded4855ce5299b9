"""The processor's first stage (SPEC 1, 14): each raw frame in, missing samples held, the head's motion taken out.

``Intake`` keeps the raw frames the filter reads (mirrored, so the filter's window is always one view) and each
frame's rigid motion until the frame leaves, when ``unstabilise`` puts the motion back. ``state`` and ``restore``
take and give back all of it as an `IntakeState`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from offline.gaps import hold_frame
from offline.model import Model
from offline.regions import apply_gains, gain_factors
from offline.stabilize import RigidMotion, kabsch, stabilise, unstabilise
from stream.processor.ring import Ring, RingState

_sum = np.add.reduce


@dataclass(frozen=True, eq=False)
class IntakeState:
    """What the intake holds after ``received`` frames (copies).

    Attributes
    ----------
    raw : RingState
        The stabilised frames (N, 3).
    rotation, centroid : RingState
        Each frame's head motion, (3, 3) and (3,), until the frame leaves.
    last_valid : (N, 3) float64
        Every point's last valid sample (read when a stabilised frame has a missing one).
    seen : (N,) bool
        Points with a valid sample so far.
    all_seen : bool
    received : int
        Frames taken in so far.
    """

    raw: RingState
    rotation: RingState
    centroid: RingState
    last_valid: np.ndarray
    seen: np.ndarray
    all_seen: bool
    received: int


class Intake:
    """Raw frames in: a missing sample (non-finite coordinate) holds the point's last valid one; with the model's
    references, each frame is stabilised by a Kabsch fit onto them.

    Attributes
    ----------
    raw : Ring of (N, 3)
        The stabilised frames, ``2 r_f + 12`` of them, mirrored by ``2 r_f``.
    received : int
        Frames taken in so far.
    """

    def __init__(self, model: Model, lookahead: int, reach: int):
        n = model.points
        self.model = model
        self.raw = Ring(2 * reach + 12, (n, 3), mirror=2 * reach)
        self.rotation = Ring(lookahead + reach + 4, (3, 3))
        self.centroid = Ring(lookahead + reach + 4, (3,))
        self.last_valid = np.zeros((n, 3))
        self.seen = np.zeros(n, dtype=bool)  # points with a valid sample so far
        self.all_seen = False
        self.received = 0
        reference = model.reference
        self.stabilising = reference is not None
        # The references' neutral positions (K, 3) the head's motion is fitted to; none without stabilising.
        self.reference = reference if reference is not None else np.empty((0, 3))
        if self.stabilising:
            self.ref_index = model.reference_index
            self.ref_centroid = self.reference.mean(axis=0)
        # --gain (a blendshape model's): each channel's factor, applied as offline applies it to a take
        self.gains = gain_factors(model.names, model.settings.region_gains) if model.settings.region_gains else None
        self._keep = self.stabilising or self.gains is not None  # the frames stored are not the frames received

    def take(self, x: np.ndarray) -> None:
        """Store frame ``received`` (N, 3), stabilised; a missing sample holds the point's last valid one."""
        j = self.received
        keep = self._keep
        # A NaN or an infinity anywhere makes the sum non-finite (``x.sum()``'s reduction, called without its wrapper).
        if math.isfinite(_sum(x, None)):
            if keep:
                np.copyto(self.last_valid, x)
            if not self.all_seen:  # every point has a valid sample from now on (a point missing at first too)
                self.seen[:] = True
                self.all_seen = True
        else:
            # Stored as received (unstabilised, no gain), the last frame stored holds every point's last valid sample.
            previous = self.last_valid if keep or j == 0 else self.raw[j - 1]
            x = hold_frame(x, previous, self.seen, self.model)
            if keep:
                np.copyto(self.last_valid, x)
        if self.stabilising:
            motion = kabsch(x[None, self.ref_index], self.reference)
            x = stabilise(x[None], motion)[0]
            self.rotation.put(j, motion.rotation[0])
            self.centroid.put(j, motion.centroid[0])
        if self.gains is not None:
            x = x.copy()  # the caller's frame stays as sent
            apply_gains(x, self.gains)
        self.raw.put(j, x)
        self.received = j + 1

    def state(self) -> IntakeState:
        """The intake's state as a value (copies)."""
        return IntakeState(
            self.raw.state(),
            self.rotation.state(),
            self.centroid.state(),
            self.last_valid.copy(),
            self.seen.copy(),
            self.all_seen,
            self.received,
        )

    def restore(self, state: IntakeState) -> None:
        """Take over ``state`` (copied): the rings, the held samples and the count; ValueError when it was made for
        another number of points or another lookahead."""
        self.raw.restore(state.raw, "the raw ring")
        self.rotation.restore(state.rotation, "the rotation ring")
        self.centroid.restore(state.centroid, "the centroid ring")
        for name, have, want in (("last_valid", state.last_valid, self.last_valid), ("seen", state.seen, self.seen)):
            if np.shape(have) != want.shape or np.asarray(have).dtype != want.dtype:
                raise ValueError(
                    f"{name} is {np.asarray(have).dtype} {np.shape(have)}, expected {want.dtype} {want.shape}"
                )
        if state.raw.count != state.received:
            raise ValueError(f"the raw ring holds {state.raw.count} frames, but {state.received} were received")
        np.copyto(self.last_valid, state.last_valid)
        np.copyto(self.seen, state.seen)
        self.all_seen = bool(state.all_seen)
        self.received = state.received

    def unstabilise(self, k: int, out: np.ndarray) -> None:
        """Map output frame ``k`` (N, 3) back to its frame's head motion, in place."""
        if self.stabilising:
            motion = RigidMotion(self.rotation[k][None], self.centroid[k][None], self.ref_centroid)
            out[...] = unstabilise(out[None], motion)[0]
