"""The followed sender's frames in index order (SPEC 14: input frame ``k`` is the processor's frame ``k``), whatever the
network did to them: a window re-sequences what was reordered, duplicates are dropped, and a jump or a restart of
the sender's numbering is followed only once frames agree on it or after silence, so that one datagram can neither
restart, freeze nor shift the take.

The rules (`Window`, for ``/face/frame``'s indices and Live Link Face's frame numbers alike), with ``next`` the index
of the next frame to hand on:

- ``next <= i < next + W`` (the window, `WINDOW` frames): the frame is taken (a frame of several datagrams is put
  together in its slot) and handed on as soon as every frame before it is; a frame already taken is a duplicate.
  A gap (a frame lost, or overtaken) holds the frames after it until it fills, or until the window passes: a frame
  at ``next + W`` right after one the window holds pushes the window on, the frames missing at its back are lost
  (handed on as missing frames) and what is whole goes on.
- ``next - BEHIND <= i < next``: stale (a duplicate, or a frame overtaken by more than the window), dropped.
- elsewhere: a jump (the sender skipped ahead, a timecode jammed) or a restart (it counts from 0 again): held in a
  `Run` until `AGREE` frames agree on it (each within ``W`` of the one before) while the current sequence is quiet
  (`QUIET_S` without a frame of it), then followed: the held frames go on, the lost ones before a jump (at most
  `MAX_LOST`) come as missing frames, and a restart is a new take. A frame of the current sequence ends the run
  (its frames are dropped, counted).
- after `SILENCE_S` without a frame, the next one is followed wherever it goes (a restart at once as a new take),
  and what the window held goes on.

What the window costs: nothing while frames come in order. A missing frame is given up when the frame ``W`` after
it comes, so a lost or late frame holds the frames behind it until it comes or that one does: the frames after a
loss go on at most ``W - 1`` frame periods late (at 60 fps and ``W = 8``, 117 ms), and then all at once, so the
output catches up; the processor's own latency (output ``k`` when input ``k + L`` is handed on) is unchanged, and
every frame still comes out in order. A gap of ``W`` frames or more is a jump, followed after ``AGREE`` frames (two
frame periods late).

State: the slots of the window (at most ``W``), the run (at most `MAX_HELD` frames) and a few numbers; nothing grows
with the stream.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, Protocol, TypeVar

WINDOW = 8  # frames a gap may hold behind it (reordering within it is re-sequenced)
AGREE = 3  # agreeing frames that make a sender followed, or a jump or restart of its numbering
BEHIND = 60  # frames at or before the last handed on that are stale, never a restart
MAX_LOST = 60  # frames put back as missing at most in a row
QUIET_S = 0.25  # the followed sequence quiet this long before an agreed jump or restart is followed (a Wi-Fi gap of
# a few frames must not let three spoofed frames take the stream over)
SPAN_S = 0.01  # a sender's agreeing frames span this long at least before it is followed (a burst does not)
SILENCE_S = 1.0  # silent this long: the next frame is followed wherever it goes
MAX_HELD = 256  # datagrams a run holds at most (the oldest are dropped past it)

T = TypeVar("T")  # what a frame is made of (a chunk's arguments, a packet)
T_in = TypeVar("T_in", contravariant=True)


class Slot(Protocol[T_in]):
    """A frame of the window: its parts taken as they come."""

    @property
    def complete(self) -> bool: ...

    def add(self, item: T_in) -> str | None:
        """Take one part; the reason it is dropped, or None."""
        ...


S = TypeVar("S", bound=Slot)


@dataclass
class Released(Generic[S]):
    """A frame handed on, in order: its slot, or None for a frame that never came (lost)."""

    index: int
    slot: S | None
    take: int


@dataclass
class Run(Generic[T]):
    """Frames that agree with each other (each within the window of the newest), held until they are followed.

    Attributes
    ----------
    items : list of (index, item, arrival)
        In arrival order, at most `MAX_HELD`.
    indices : set[int]
        The distinct frames among them (how many frames agree).
    tag : what else its frames share (a Live Link subject), or None.
    base : what its holder had counted when it began (``stream.senders.Held``: the sender's frame messages).
    """

    newest: int
    items: list[tuple[int, T, float]] = field(default_factory=list)
    indices: set[int] = field(default_factory=set)
    tag: object = None
    base: int = 0

    @property
    def since(self) -> float:
        """When the first frame it holds came."""
        return self.items[0][2] if self.items else math.inf

    @property
    def agreed(self) -> int:
        return len(self.indices)

    @property
    def first(self) -> int:
        return min(self.indices)

    def extends(self, index: int, window: int) -> bool:
        """Whether frame `index` agrees with the run (within `window` of its newest, either way)."""
        return self.newest - window < index <= self.newest + window

    def add(self, index: int, item: T, now: float) -> tuple[int, T, float] | None:
        """Hold one more part; the oldest one it no longer holds (past `MAX_HELD`), or None."""
        self.items.append((index, item, now))
        self.indices.add(index)
        self.newest = max(self.newest, index)
        if len(self.items) > MAX_HELD:
            old = self.items.pop(0)
            if all(i != old[0] for i, _, _ in self.items):
                self.indices.discard(old[0])
            return old
        return None


class Window(Generic[S, T]):
    """The followed sender's frames, handed on in index order (the rules are the module's).

    Parameters
    ----------
    make : callable(index, item) -> slot
        A new frame of the window, from its first part (then `Slot.add` takes that part).
    drop : callable(reason)
        Counts a drop.
    stale, far : str
        The reasons a frame behind the window, and one ahead of it, is counted under.
    size, agree, behind, max_lost, quiet_s, silence_s : as `WINDOW`, `AGREE`, ...

    State: ``next``, the slots held (at most ``size``), the run being agreed, the arrival of the last frame taken
    (``heard``), the take (a restart is a new one).
    """

    def __init__(
        self,
        make: Callable[[int, T], S],
        drop: Callable[[str], None],
        stale: str,
        far: str,
        size: int = WINDOW,
        agree: int = AGREE,
        behind: int = BEHIND,
        max_lost: int = MAX_LOST,
        quiet_s: float = QUIET_S,
        silence_s: float = SILENCE_S,
    ):
        if size < 1 or agree < 1:
            raise ValueError(f"the window and the agreement must be at least 1 frame, got {size} and {agree}")
        self.make, self.drop, self.stale, self.far = make, drop, stale, far
        self.size, self.agree, self.behind, self.max_lost = size, agree, behind, max_lost
        self.quiet_s, self.silence_s = quiet_s, silence_s
        self.next: int | None = None
        self.slots: dict[int, S] = {}
        self.run: Run[T] | None = None
        self.heard: float | None = None
        self.take = 0

    @property
    def newest(self) -> int | None:
        """The highest index taken (held or handed on), or None before the first."""
        if self.next is None:
            return None
        return max(self.slots) if self.slots else self.next - 1

    def add(self, index: int, item: T, now: float) -> list[Released[S]]:
        """One part of frame `index`, arrived at `now`; returns the frames it lets go on, in order."""
        out: list[Released[S]] = []
        self._add(index, item, now, out, replay=False)
        return out

    def tick(self, now: float) -> list[Released[S]]:
        """Between datagrams: an agreed run whose quiet has come is followed; after silence what is held goes on."""
        out: list[Released[S]] = []
        if self.heard is None:
            return out
        if self.run is not None and self.run.agreed >= self.agree and now - self.heard >= self.quiet_s:
            self._follow_run(out)
        elif self.slots and now - self.heard >= self.silence_s:
            self._release(out, None)
        return out

    def finish(self) -> list[Released[S]]:
        """The stream is over: what the window holds goes on (the missing frames among it as lost); a run not
        agreed on is dropped."""
        out: list[Released[S]] = []
        self._drop_run()
        self._release(out, None)
        return out

    def restart(self) -> list[Released[S]]:
        """A new take from the next frame on, wherever it goes (another sender is followed): what is held goes on."""
        out = self.finish()
        if self.next is not None:
            self.next = None
            self.take += 1
        return out

    # --- the rules ---

    def _add(self, index: int, item: T, now: float, out: list[Released[S]], replay: bool) -> None:
        nxt = self.next
        if nxt is None:
            self.next = nxt = index  # the first frame: the sequence starts here
        elif self.heard is not None and now - self.heard >= self.silence_s:
            self._follow(index, out)  # after silence, wherever it goes
            nxt = self.next
            assert nxt is not None
            if index < nxt:  # it had come already
                self.drop(self.stale)
                return
        if not nxt <= index < nxt + self.size:
            if index >= nxt + self.size and (replay or index - 1 in self.slots):
                self._release(out, index - self.size + 1)  # the window passes
            elif nxt - self.behind <= index < nxt:
                self.drop(self.stale)
                return
            else:
                self._hold(index, item, now, out)
                return
        if not replay:
            self._drop_run()  # the current sequence goes on: a jump or restart it was not
        slot = self.slots.get(index)
        fresh = slot is None
        if slot is None:
            slot = self.make(index, item)
        reason = slot.add(item)
        if reason is not None:
            self.drop(reason)
            if fresh:
                if self.heard is None and not self.slots:
                    self.next = None  # nothing taken yet: the sequence has not started
                return
        self.slots[index] = slot
        self.heard = now
        self._ready(out)

    def _hold(self, index: int, item: T, now: float, out: list[Released[S]]) -> None:
        run = self.run
        if run is None or not run.extends(index, self.size):
            self._drop_run()
            run = self.run = Run(index)
        old = run.add(index, item, now)
        if old is not None:
            self.drop(self._reason(old[0]))
        if run.agreed >= self.agree and (self.heard is None or now - self.heard >= self.quiet_s):
            self._follow_run(out)

    def _follow_run(self, out: list[Released[S]]) -> None:
        run = self.run
        assert run is not None
        self.run = None
        self._follow(run.first, out)
        for index, item, t in run.items:
            self._add(index, item, t, out, replay=True)

    def _follow(self, index: int, out: list[Released[S]]) -> None:
        """The sequence goes on at `index`: a restart (before the next frame) hands on what is held and is a new
        take; a frame among those held lets the ones before it go on; a jump hands on what is held and the frames
        lost before it (at most ``max_lost``) as missing frames."""
        nxt, newest = self.next, self.newest
        assert nxt is not None and newest is not None
        if index < nxt:
            self._release(out, None)
            self.take += 1
            self.next = index
        elif index <= newest:
            self._release(out, index)
        else:
            self._release(out, None)
            nxt = self.next
            assert nxt is not None
            if index - nxt <= self.max_lost:
                out += [Released(k, None, self.take) for k in range(nxt, index)]
            self.next = index

    def _release(self, out: list[Released[S]], until: int | None) -> None:
        """Hand on every frame before `until` (None: all held), the missing ones as lost, then what is whole."""
        nxt = self.next
        if nxt is None:
            return
        end = (max(self.slots) + 1 if self.slots else nxt) if until is None else until
        for k in range(nxt, end):
            out.append(Released(k, self.slots.pop(k, None), self.take))
        self.next = max(nxt, end)
        self._ready(out)

    def _ready(self, out: list[Released[S]]) -> None:
        nxt = self.next
        assert nxt is not None
        slots = self.slots
        while nxt in slots and slots[nxt].complete:
            out.append(Released(nxt, slots.pop(nxt), self.take))
            nxt += 1
        self.next = nxt

    def _drop_run(self) -> None:
        if self.run is not None:
            for index, _, _ in self.run.items:
                self.drop(self._reason(index))
            self.run = None

    def _reason(self, index: int) -> str:
        return self.stale if self.next is not None and index < self.next else self.far
