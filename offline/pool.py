"""The candidate pool (SPEC steps 10 and 14): the model's bank, plus the expressions confirmed along the take when
live additions are on, which offline feeds in the order the stream confirms them. A pool's live part is a value too
(`PoolState`), so a stream resumed from its state keeps its live bank."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from offline.analysis import Analysis, bank_of
from offline.bank import Bank
from offline.graph.segments import Expression
from offline.horizon import typical_durations
from offline.model import Model
from offline.search import Candidate, Candidates, by_component


def pool_of(bank: Bank) -> list[Candidate]:
    """The candidates of a bank; ``index`` is the row in the bank."""
    return [
        Candidate(
            i,
            int(bank.component[i]),
            int(bank.sign[i]),
            float(bank.peak[i]),
            float(bank.value[i]),
            float(bank.duration[i]),
            float(bank.rise_peak[i] - bank.start[i]),
        )
        for i in range(bank.size)
    ]


@dataclass(frozen=True, eq=False)
class PoolState:
    """A pool's live additions (copies; the model's bank is the model's).

    Attributes
    ----------
    capacity : int
        Live additions kept per component and sign.
    queues : tuple of ((component, sign), tuple of Candidate)
        Each queue, oldest first, in the order the queues were opened.
    faces : (Q, N, 3) float64
        The face of each live candidate (``X_f~(t_i) - X0``), in the queues' order.
    face_values : (Q, C) float64
        Their graph values.
    next_index : int
        The index the next live candidate gets.
    """

    capacity: int
    queues: tuple[tuple[tuple[int, int], tuple[Candidate, ...]], ...]
    faces: np.ndarray
    face_values: np.ndarray
    next_index: int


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
        self._current: tuple[list[Candidate], dict[int, list[Candidate]]] | None = None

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
        self._current = None

    def state(self) -> PoolState:
        """The live additions as a value (copies)."""
        live = [c for q in self.queues.values() for c in q]
        n, k = self.model.points, self.model.components
        faces = np.array([self.faces[c.index] for c in live]).reshape(len(live), n, 3)
        values = np.array([self.face_values[c.index] for c in live]).reshape(len(live), k)
        queues = tuple((key, tuple(q)) for key, q in self.queues.items())
        return PoolState(self.capacity, queues, faces, values, self.next_index)

    def restore(self, state: PoolState) -> None:
        """Take over ``state``'s live additions (copied); ValueError when it was made for another capacity or
        model."""
        if state.capacity != self.capacity:
            raise ValueError(
                f"the state keeps {state.capacity} live expressions per component and sign, not {self.capacity}"
            )
        live = [c for _, q in state.queues for c in q]
        n, k = self.model.points, self.model.components
        if np.shape(state.faces) != (len(live), n, 3) or np.shape(state.face_values) != (len(live), k):
            raise ValueError(
                f"the live bank's faces are {np.shape(state.faces)} and {np.shape(state.face_values)}, "
                f"expected {(len(live), n, 3)} and {(len(live), k)}"
            )
        self.queues = {tuple(key): deque(q) for key, q in state.queues}  # type: ignore[misc]  # keys are (component, sign) pairs
        faces = np.array(state.faces, dtype=np.float64)
        values = np.array(state.face_values, dtype=np.float64)
        self.faces = {c.index: faces[i] for i, c in enumerate(live)}
        self.face_values = {c.index: values[i] for i, c in enumerate(live)}
        self.next_index = state.next_index
        self._medians = {}
        self._current = None

    def current(self) -> Candidates:
        """The candidates now, bank first, then live ones in the order they were confirmed (with each component's
        grouped, `Candidates`)."""
        if self._current is None:  # grouped once until the pool changes
            cands = self.fixed + sorted((c for q in self.queues.values() for c in q), key=lambda c: c.index)
            self._current = (cands, by_component(cands))
        return Candidates(*self._current)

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


class Confirmations:
    """A take's complete expressions in the order the stream confirms them (capped view known), for offline."""

    def __init__(self, analysis: Analysis, model: Model, capacity: int):
        self.bank = bank_of(analysis, model) if capacity > 0 else Bank.empty(model.points)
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
            pool.add(
                Candidate(
                    -1, int(b.component[i]), int(b.sign[i]), float(b.peak[i]), float(b.value[i]), float(b.duration[i])
                ),
                b.displacement[i],
                float(b.rise_peak[i] - b.start[i]),
            )
            self.next += 1
