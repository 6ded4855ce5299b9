"""The live processor (SPEC 14-16): frames in, the same frames out ``L`` frames later, with anticipation.

The processor is the loop that passes each frame along its stages, each with its own small state:
``Intake`` (missing samples, stabilisation), ``FilterStage`` (``X_f`` and the graphs, in rings),
``Segmenter`` (segments and expressions as samples arrive), and a decider per method (``PaperDecider``,
``RefinedDecider``: the decisions and the blend). Every decision runs the offline functions on what the rings
hold, so the output for lookahead ``L`` equals ``offline.anticipate(take, model, horizon=L)`` (SPEC 17).
Memory is fixed at construction: ring buffers of frames and graph samples, bounded lists of recent expressions,
and a bank with a fixed capacity. The processor's state is a value (``state()``, ``Processor(..., state=...)``,
``stream.processor.state``): a stream cut at any frame and resumed from its state gives the uncut output.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from offline.horizon import Knowledge
from offline.model import Model
from offline.pool import Pool
from offline.refined import Planner
from stream.processor.decider import PaperDecider, PlanEvent, RefinedDecider
from stream.processor.filtered import FilterStage, RingView, reflect
from stream.processor.intake import Intake
from stream.processor.segmenter import Segmenter
from stream.processor.state import ProcessorState, check_state, model_fingerprint

__all__ = ["PlanEvent", "Processor", "RingView", "reflect"]


class Processor:
    """Pushes frames through the anticipation filter with a fixed lookahead.

    Parameters
    ----------
    model : Model
        Learned offline from a calibration take (``offline.learn`` or ``python -m stream calibrate``).
    lookahead : int
        ``L`` in frames, at least ``r_f + 2``: output frame ``k`` leaves when input ``k + L`` arrives.
    live : int
        Live additions to the bank: up to this many confirmed expressions per component and sign (0: off).
    state : ProcessorState | None
        Resume from a state ``state()`` gave (perhaps in another process, through ``state_file``): the frames
        pushed next continue that stream, and what leaves is what the uncut stream gives. A state made for
        another model, lookahead, live bank or method is refused (ValueError, one line naming what differs).

    Notes
    -----
    ``push(frames)`` returns the frames that leave (a new array); ``close()`` flushes the last ``L``.
    ``events`` lists the plans made since the last call, ``components`` the component values ``G_c`` (C,) of
    each frame it returned (both replaced by each call; a resumed processor starts with both empty).
    """

    def __init__(self, model: Model, lookahead: int, live: int = 0, state: ProcessorState | None = None):
        reach = model.settings.filter.reach
        if lookahead < reach + 2:
            raise ValueError(f"the lookahead must be at least r_f + 2 = {reach + 2} frames, got {lookahead}")
        self.model = model
        self.lookahead = int(lookahead)
        self.reach = reach
        self._frame = (model.points, 3)  # a frame's shape, checked at every push
        cap = model.settings.thresholds.max_expression_s * model.fps
        refined = model.settings.method == "refined"
        rf = model.settings.refined
        # Graph samples read back: a capped view, and for the refined method R2's onset search before a start
        # that may wait a capped view for its decision.
        history = int(math.ceil(cap)) + self.lookahead + 16
        if refined:
            history += int(math.ceil(cap)) + int(math.ceil(rf.onset_max_s * model.fps))
        # Filtered frames read back from the newest: output k leaves when frame k + L - r is the newest, or
        # (at close) the take's last, at most L frames on. A blended frame reads X_f~ at phi(u), which lags u
        # by at most rho I <= rho cap (at u = a; the refined wind-up at most max_anticipation), plus a frame
        # for its tangent; a live face at a peak reads back at most cap (+ a few frames) from the known end.
        wind_up = model.settings.ratio * cap
        if refined:
            wind_up = max(wind_up, rf.max_anticipation_s * model.fps)
        reads_back = self.lookahead + math.ceil(wind_up) + 4
        if live > 0:
            reads_back = max(reads_back, math.ceil(cap) + 6)
        self.pool = Pool(model, live)
        self.intake = Intake(model, self.lookahead, reach)
        # A frame's per-point graph terms are read back when it leaves: at most L + 1 frames after it is filtered.
        self.filt = FilterStage(model, reads_back, history, products=self.lookahead + 2 if refined else 0)
        planner = Planner(model, self.pool, self.lookahead) if refined else None
        # A refined decision may wait a capped view for a segment that started before the next frame to leave.
        keep_back = 2 + (int(math.ceil(cap)) + 2 if refined else 0)
        self.seg = Segmenter(model, self.filt, self.pool, planner, keep_back)
        self.decider = (
            RefinedDecider(model, self.pool, self.filt, self.seg, planner)
            if planner is not None
            else PaperDecider(model, self.pool, self.filt, self.seg)
        )
        self.events: list[PlanEvent] = []
        self.aborts: list[tuple[int, Any]] = []  # (output frame, plan) of the wind-ups aborted by the last push
        self.components: list[np.ndarray] = []
        self.emitted = 0
        self.closed = False
        if state is not None:
            self._restore(state)

    def state(self) -> ProcessorState:
        """Everything the processor holds, as a value (copies: pushing on does not change it); changes nothing.

        ``Processor(model, lookahead, live, state=p.state())`` continues the stream exactly where ``p`` is.
        """
        return ProcessorState(
            model_fingerprint(self.model),
            self.model.settings.method,
            self.lookahead,
            self.pool.capacity,
            self.emitted,
            self.closed,
            self.intake.state(),
            self.filt.state(),
            self.seg.state(),
            self.pool.state(),
            self.decider.state(),
        )

    def _restore(self, state: ProcessorState) -> None:
        """Every stage takes over its part of ``state`` (checked for this model, lookahead and bank first)."""
        check_state(state, self.model, self.lookahead, self.pool.capacity)
        filtered = state.received if state.closed else max(0, state.received - self.reach)
        if state.filter.filtered != filtered:
            raise ValueError(
                f"the state has {state.filter.filtered} frames filtered after {state.received} in, expected {filtered}"
            )
        self.intake.restore(state.intake)
        self.filt.restore(state.filter)
        self.seg.restore(state.segmenter)
        self.pool.restore(state.pool)
        self.decider.restore(state.decider)  # type: ignore[arg-type]  # its kind is checked with the method
        self.emitted = state.emitted
        self.closed = state.closed

    @property
    def received(self) -> int:
        return self.intake.received

    @property
    def expressions_seen(self) -> int:
        return self.seg.expressions_seen

    @property
    def aborted(self) -> int:
        """Wind-ups aborted so far (S5): their predicted rise stopped short (the refined method's)."""
        return self.decider.aborted

    @property
    def plans(self) -> list:
        return self.decider.plans

    def input_graphs(self, k: int) -> np.ndarray:
        """``G`` (C,) of frame ``k`` as it came in, filtered (what the decisions read; without a plan the frame
        leaves with these values): a view into the graph ring, overwritten later; ``k`` one of the frames the
        last call returned."""
        return self.filt.g[k]

    # --- per frame --------------------------------------------------------------------------------------

    def push(self, frames: np.ndarray) -> np.ndarray:
        """Push one frame ``(N, 3)`` or several ``(B, N, 3)``; returns the frames that leave ``(K, N, 3)``."""
        if self.closed:
            raise RuntimeError("the stream is closed")
        frames = np.asarray(frames, dtype=np.float64)
        if frames.shape == self._frame:  # one frame, the usual call
            self._clear()
            out = np.empty((1 if self.intake.received >= self.lookahead else 0,) + self._frame)
            self._step(frames, out, 0)
            return out
        if frames.ndim == 2:
            frames = frames[None]
        if frames.shape[1:] != self._frame:
            raise ValueError(
                f"frames must have shape (N, 3) or (B, N, 3) with N = {self.model.points}, got {frames.shape}"
            )
        self._clear()
        first = self.intake.received
        out = np.empty((max(0, first + len(frames) - max(first, self.lookahead)),) + self._frame)
        row = 0
        for x in frames:
            row = self._step(x, out, row)
        return out

    def _step(self, x: np.ndarray, out: np.ndarray, row: int) -> int:
        """Frame ``x`` (N, 3) in: stored, the frame ``reach`` behind it filtered and segmented, and the frame
        ``lookahead`` behind it decided and written into ``out[row]``; returns the next row."""
        self.intake.take(x)
        j = self.intake.received - 1
        if j >= self.reach:
            self._filter(j - self.reach)
        if j < self.lookahead:
            return row
        self._emit(j - self.lookahead, out[row])
        return row + 1

    def _clear(self) -> None:
        """A call's plans, aborts and per-frame graph values start empty."""
        self.events = []
        self.aborts = []
        self.components = []

    def close(self) -> np.ndarray:
        """End of the stream: the last ``L`` frames (all of them for a take shorter than ``L``)."""
        self._clear()
        if self.closed:
            return np.empty((0, self.model.points, 3))
        self.closed = True
        total = self.received
        self.filt.frames = total
        if total == 0:
            return np.empty((0, self.model.points, 3))
        for t in range(self.filt.filtered, total):
            self._filter(t)
        self.seg.finish(total, self.emitted)
        out = np.empty((total - self.emitted, self.model.points, 3))
        for row, k in enumerate(range(self.emitted, total)):
            self._emit(k, out[row])
        return out

    def _filter(self, t: int) -> None:
        self.seg.add(t, self.filt.run(t, self.intake.raw), self.emitted)

    def _knowledge(self, k: int) -> Knowledge:
        if self.closed and self.filt.frames is not None:  # the take's length is known once it is closed
            frames = self.filt.frames
            return Knowledge(frames - 1, float(frames - 1), True)
        h = k + self.lookahead - self.reach
        return Knowledge(h, float(h - 1), False)

    def _emit(self, k: int, out: np.ndarray) -> None:
        """Output frame ``k`` into ``out``: decided, blended, mapped back to the head's motion."""
        decider = self.decider
        events = decider.decide(k, self._knowledge(k))
        if events:
            self.events += events
        aborts = decider.take_aborts()
        if aborts:
            self.aborts += aborts
        self.components.append(decider.emit(k, out))
        if self.intake.stabilising:
            self.intake.unstabilise(k, out)
        self.emitted = k + 1
