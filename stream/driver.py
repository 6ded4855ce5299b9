"""The driver: frames into the processor, what leaves handed to the sinks with its input index and time."""

from __future__ import annotations

import logging
import time
from collections import deque

import numpy as np

from offline.model import Model
from stream.processor import Processor
from stream.receive import Emitted

LOG = logging.getLogger("stream")


class Driver:
    """Feeds frames to the processor and hands what leaves to the sinks, keeping input indices and times."""

    def __init__(
        self, model: Model, lookahead: int, sinks: list, live: int = 0, keep_plans: bool = True, summarise=None
    ):
        self.proc = Processor(model, lookahead, live=live)
        self.sinks = sinks
        self.pending: deque[tuple[int, float, object]] = deque()
        self.received = 0
        self.emitted = 0
        # A replay keeps its plans; a live show keeps a count, and each plan's summary (``summarise(event)``,
        # a small dict) only when a report is asked for: no plan's arrays outlive its window.
        self.keep_plans = keep_plans
        self.summarise = summarise
        self.plans: list = []
        self.plan_count = 0
        self.last_input = -1

    def push(self, index: int, time_s: float, positions: np.ndarray, extra: object = None) -> None:
        """One input frame; ``extra`` leaves with it (``Emitted.extra``), ``L`` frames later."""
        self.pending.append((index, time_s, extra))
        self.received += 1
        self.last_input = index
        self._hand_on(self.proc.push(positions))

    def close(self, pace_s: float = 0.0) -> None:
        """Flush the last frames; ``pace_s`` between them keeps a live receiver's socket from overflowing."""
        self._hand_on(self.proc.close(), pace_s)

    def _hand_on(self, frames: np.ndarray, pace_s: float = 0.0) -> None:
        events = {}
        for e in self.proc.events:
            events.setdefault(e.frame, []).append(e)
            self.plan_count += 1
            if self.keep_plans:
                self.plans.append(e if self.summarise is None else self.summarise(e))
            if LOG.isEnabledFor(logging.INFO):
                w = e.plan.window
                source = e.plan.source_frame
                source = "the counter-pose" if source is None else f"source frame {source:.2f}"
                LOG.info(
                    "plan at frame %d: window %.2f-%.2f, winner %d, %s, alpha %.3f",
                    e.frame,
                    w.start,
                    w.end,
                    e.plan.winner,
                    source,
                    w.alpha,
                )
        first = self.proc.emitted - len(frames)
        for i, y in enumerate(frames):
            index, time_s, extra = self.pending.popleft()
            out = Emitted(index, time_s, y, self.proc.components[i], events.get(first + i, []), self.last_input, extra)
            if pace_s and i:
                time.sleep(pace_s)
            for s in self.sinks:
                s.send(out)
            self.emitted += 1
