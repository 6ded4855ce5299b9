"""Fixed-capacity ring buffers of frames, indexed by absolute frame number, and their state as a value."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class RingState:
    """A ring's contents: its whole buffer (a copy, mirror included) and how many items were written.

    Attributes
    ----------
    data : (capacity + mirror, *item) array
        Item ``t`` (``count - capacity <= t < count``) at row ``t % capacity``; the other rows as they were.
    count : int
        Items written so far (absolute: the newest is item ``count - 1``).
    """

    data: np.ndarray
    count: int


class Ring:
    """The last ``capacity`` items of a sequence, each of shape ``item``, in one preallocated array.

    Item ``t`` (an absolute index) lives at ``t % capacity``; only the last ``capacity`` written are kept.
    With ``mirror = m`` the first ``m`` slots are also written after the last, so any ``m + 1`` consecutive
    items are one contiguous view (``block``), at the cost of a second write for ``m`` items in ``capacity``.
    """

    def __init__(self, capacity: int, item: tuple[int, ...], dtype=np.float64, mirror: int = 0):
        if not 0 <= mirror <= capacity:
            raise ValueError(f"a ring of {capacity} items mirrors 0 to {capacity} of them, not {mirror}")
        self.capacity = int(capacity)
        self.mirror = int(mirror)
        self.data = np.zeros((self.capacity + self.mirror,) + tuple(item), dtype=dtype)
        # The buffer's rows flattened (a view of ``data``, which is never replaced: ``restore`` copies into it).
        self.flat = self.data.reshape(self.data.shape[0], -1)
        self.count = 0  # items written so far; the newest is count - 1

    def put(self, t: int, value: np.ndarray) -> None:
        """Write item ``t``, which must be the next one (``t == count``)."""
        slot = t % self.capacity
        self.data[slot] = value
        if slot < self.mirror:
            self.data[slot + self.capacity] = self.data[slot]
        self.count = t + 1

    def slot(self, t: int) -> np.ndarray:
        """The row item ``t`` (the next one) is to be written into, in place; it counts as written from now."""
        if t != self.count or self.mirror:
            raise ValueError(f"slot({t}) needs the next item ({self.count}) of a ring without a mirror")
        self.count = t + 1
        return self.data[t % self.capacity]

    def __getitem__(self, t: int) -> np.ndarray:
        """Item ``t`` (a view into the buffer, overwritten ``capacity`` items later); it must still be held."""
        if not self.count - self.capacity <= t < self.count:
            raise IndexError(f"item {t} is not held (have {self.count - self.capacity}..{self.count - 1})")
        return self.data[t % self.capacity]

    def block(self, lo: int, hi: int) -> np.ndarray:
        """Items ``lo .. hi - 1`` (they must still be held): a view when they do not wrap around the buffer's end
        (or its mirror), else a copy."""
        if lo < self.count - self.capacity or hi > self.count or lo > hi:
            held = f"{self.count - self.capacity}..{self.count - 1}"
            raise IndexError(f"items {lo}..{hi - 1} are not held (have {held})")
        a = lo % self.capacity
        if a + hi - lo <= self.capacity + self.mirror:
            return self.data[a : a + hi - lo]
        return self.data[np.arange(lo, hi) % self.capacity]

    @property
    def oldest(self) -> int:
        return max(0, self.count - self.capacity)

    def state(self) -> RingState:
        """The ring's contents as a value (a copy: later writes do not change it)."""
        return RingState(self.data.copy(), self.count)

    def restore(self, state: RingState, what: str = "ring") -> None:
        """Take over ``state`` (copied into this ring's buffer); ``what`` names the ring in the ValueError when it
        was made for a ring of another size or item."""
        data = np.asarray(state.data)
        if data.shape != self.data.shape or data.dtype != self.data.dtype:
            raise ValueError(f"{what} holds {data.dtype} {data.shape}, expected {self.data.dtype} {self.data.shape}")
        if not isinstance(state.count, int) or state.count < 0:
            raise ValueError(f"{what} has written {state.count!r} items, expected a count >= 0")
        np.copyto(self.data, data)
        self.count = state.count
