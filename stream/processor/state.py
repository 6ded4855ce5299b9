"""The processor's state as a value (SPEC 14-16), like scipy's ``sosfilt(sos, x, zi) -> (y, zf)``.

`ProcessorState` holds what every stage holds after some frames (`IntakeState`, `FilterState`, `SegmenterState`,
`PoolState` and the decider's), with the settings it was made for: a stream cut at any frame and resumed from its
state (``Processor(model, L, live, state=...)``) gives the uncut stream's output, bit for bit. `model_fingerprint`
names the model a state belongs to; `check_state` refuses a state made for another model, lookahead, bank or
method, in one line. Saving and loading is ``stream.processor.state_file``.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from offline.bank import BANK_KEYS
from offline.model import Model
from offline.pool import PoolState
from stream.processor.decider import PaperDeciderState, RefinedDeciderState
from stream.processor.filtered import FilterState
from stream.processor.intake import IntakeState
from stream.processor.segmenter import SegmenterState

# The model's arrays a fingerprint reads, in this order (with the bank's, ``bank_<key>``).
MODEL_ARRAYS = (
    "x0", "axis", "magnitude", "label", "analysed", "strength", "amplitude", "seeds", "reference", "reference_index",
    "upper",
)  # fmt: skip


def model_fingerprint(model: Model) -> str:
    """The SHA-256 (hex) of everything the model decides with: its arrays (dtype, shape and bytes, the bank's too)
    and its settings and scalars as JSON. Two models give the same one only when they are the same model."""
    h = hashlib.sha256()
    meta = {
        "fps": model.fps,
        "names": model.names,
        "units": model.units,
        "frames": model.frames,
        "settings": model.settings.to_json(),
        "a_max": model.a_max,
        "size_scale": model.size_scale,
    }
    h.update(json.dumps(meta, sort_keys=True).encode())
    arrays = [(name, getattr(model, name)) for name in MODEL_ARRAYS]
    # ``held`` is read from the calibration the other arrays come from; a model file saved before it was kept (none
    # held) keeps the fingerprint of the states its streams saved.
    arrays += [(f"bank_{key}", getattr(model.bank, key)) for key in BANK_KEYS if key != "held"]
    for name, a in arrays:
        if a is None:
            h.update(f"{name}:none;".encode())
            continue
        a = np.ascontiguousarray(a)
        h.update(f"{name}:{a.dtype.str}{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class ProcessorState:
    """Everything a ``Processor`` holds after ``received`` frames, as a value: later pushes do not change it, and
    any number of processors may be resumed from it.

    Attributes
    ----------
    model : str
        The fingerprint of the model it was made with (`model_fingerprint`).
    method : str
        ``"paper"`` or ``"refined"`` (the model's).
    lookahead : int
        ``L`` in frames.
    live : int
        Live additions kept per component and sign (0: off).
    emitted : int
        Frames that have left (``received - L`` while the stream runs).
    closed : bool
        The stream was closed (nothing more can be pushed).
    intake, filter, segmenter, pool, decider
        Each stage's state: the raw, filtered and graph rings with their absolute frame counts, held samples and
        head motions; the segment trackers, recent expressions and rises, the starts waiting for a decision; the
        live bank; the plans whose windows are not past, the held pose, the waiting segments and reservations.
    driver : dict
        What the driver feeding the processor keeps with it (``stream.driver.Driver``: the input index and time
        of each frame still in flight), JSON values and arrays; empty for a bare processor, which never reads it.
    """

    model: str
    method: str
    lookahead: int
    live: int
    emitted: int
    closed: bool
    intake: IntakeState
    filter: FilterState
    segmenter: SegmenterState
    pool: PoolState
    decider: PaperDeciderState | RefinedDeciderState
    driver: dict = field(default_factory=dict)

    @property
    def received(self) -> int:
        """Frames pushed so far: a resumed stream's next frame is input frame ``received``."""
        return self.intake.received


def check_state(state: ProcessorState, model: Model, lookahead: int, live: int) -> None:
    """Raise ValueError (one line, naming what differs) unless ``state`` was made for this model, lookahead and
    live bank."""
    if not isinstance(state, ProcessorState):
        raise ValueError(f"a processor's state is a ProcessorState, got {type(state).__name__}")
    method = model.settings.method
    if state.method != method:
        raise ValueError(f"the state is for the {state.method} method, the model runs the {method} method")
    fingerprint = model_fingerprint(model)
    if state.model != fingerprint:
        raise ValueError(
            f"the state was made for another model (fingerprint {state.model[:12]}, this model's {fingerprint[:12]})"
        )
    if state.lookahead != lookahead:
        raise ValueError(f"the state is for a lookahead of {state.lookahead} frames, not {lookahead}")
    if state.live != live:
        raise ValueError(f"the state keeps {state.live} live expressions per component and sign, not {live}")
    expected = state.received if state.closed else max(0, state.received - lookahead)
    if state.emitted != expected:
        raise ValueError(f"the state has {state.emitted} frames out after {state.received} in, expected {expected}")
    kind = RefinedDeciderState if method == "refined" else PaperDeciderState
    if not isinstance(state.decider, kind):
        raise ValueError(
            f"the state's decider is a {type(state.decider).__name__}, the {method} method's a {kind.__name__}"
        )
