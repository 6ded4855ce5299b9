"""The ``/face/frame`` input of the live processor (a ``stream.receive.Source``; the wire format is
``stream.osc.wire``'s).

A take follows one sender (``stream.senders``): the first whose frames agree, not the first datagram; while it is
heard, every other sender's datagram is ``other_sender``, counted unread. The followed sender's datagrams are
checked by ``stream.osc.datagram`` before python-osc reads them, and its chunks are put together into frames and
handed on in order by a ``stream.osc.wire.FrameAssembler`` (``stream.sequence``: duplicates dropped, reordering
within the window re-sequenced, a jump or a restart followed only after agreeing frames or silence, a restart as a
new take).

``/face/end`` counts only from the followed sender (a take shorter than the agreement, `stream.sequence.AGREE`
frames, ends with ``--idle`` or a stop), and only at or after its last frame: it ends the take `END_GRACE_S` after
it came, unless the sender goes on past the frames it could have overtaken (a frame a window past the newest one
taken when the end came); then that end was not the sender's last word (a spoofed or stray one) and is dropped
(``early_end``). Frames the end overtook on the way still come before it. So no single datagram ends the take.
Every drop is counted by reason (``stream.osc.wire.DROP_REASONS``).
"""

from __future__ import annotations

import logging
from collections.abc import Hashable

from stream.osc import datagram as osc_in
from stream.osc.wire import DROP_REASONS, END, FRAME_IN, Frame, FrameAssembler
from stream.receive import Incoming
from stream.senders import CANDIDATE, FOLLOWED, OTHER, Held, Senders, describe
from stream.sequence import AGREE, SILENCE_S, WINDOW, Run

LOG = logging.getLogger("stream")

END_GRACE_S = 0.5  # a /face/end ends the take this long after it came (8 frames at 16 fps: it went on)


class FaceSource:
    """The ``/face/frame`` input (a ``stream.receive.Source``; the rules are the module's).

    Parameters
    ----------
    points : the model's point count.
    limit : a coordinate beyond this in magnitude is a missing sample (``bad_value``).
    restart_gap_s : how long a silent sender may be silent before it is followed wherever it goes (a restart as a
        new take) and another sender may be followed (`stream.sequence.SILENCE_S`).
    window, agree : `stream.sequence.WINDOW`, `stream.sequence.AGREE`.
    end_grace_s : `END_GRACE_S`.

    State: the senders (``stream.senders.Senders``: the candidates' held chunks), the assembler, the end waiting.
    """

    what = FRAME_IN
    reasons = DROP_REASONS
    buffer_size = 1 << 16

    def __init__(
        self,
        points: int,
        limit: float = 1e9,
        restart_gap_s: float = SILENCE_S,
        window: int = WINDOW,
        agree: int = AGREE,
        end_grace_s: float = END_GRACE_S,
    ):
        self.assembler = FrameAssembler(points, limit=limit, resync=agree, window=window, silence_s=restart_gap_s)
        self.senders: Senders[Held[list]] = Senders(restart_gap_s)
        self.window = window
        self.agree = agree
        self.end_grace_s = end_grace_s
        self.ended = False
        self.heard: float | None = None  # the last frame taken (of the followed sender, or new of a candidate)
        self._end: tuple[float, int] | None = None  # a /face/end waiting: when it came, the newest frame then
        self._started = False  # a sender was followed: another's frames are a new take

    @property
    def dropped(self) -> dict[str, int]:
        return self.assembler.dropped

    @property
    def details(self) -> dict[str, str]:
        """What the first drop of some reasons saw ("expected 41 points, got 30")."""
        return self.assembler.details

    def feed(self, data: memoryview, sender: Hashable, now: float) -> list[Incoming]:
        """One datagram from `sender` (its address), arrived at `now` (seconds); returns the frames it lets go on."""
        a = self.assembler
        role = self.senders.role(sender, now)
        if role == OTHER:
            a.drop("other_sender")
            return []
        try:
            elements = osc_in.elements(data)
        except osc_in.Dropped as d:
            a.drop(d.reason)
            self._noise(sender, role)
            return []
        frames: list[Frame] = []
        noisy = False
        for element in elements:
            try:
                address, args = osc_in.message(element)
            except osc_in.Dropped as d:
                a.drop(d.reason)
                noisy = True
                continue
            if address == END:
                frames += self._end_of_take(sender, role, now)
            else:
                reason = a.check(args)
                if reason is not None:
                    a.drop(reason)
                    noisy = True
                    continue
                if role == FOLLOWED:
                    frames += self._followed(args, now)
                else:
                    frames += self._candidate(sender, args, now)
            role = self.senders.role(sender, now)
        if noisy:
            self._noise(sender, role)
        return _incoming(frames)

    def _noise(self, sender: Hashable, role: str) -> None:
        """A candidate's datagram held something dropped unread (`stream.senders.Held.noise`)."""
        if role == CANDIDATE and (held := self.senders.get(sender)) is not None:
            held.noise()

    def tick(self, now: float) -> list[Incoming]:
        """Between datagrams: what time lets go on (a sender whose frames agree once their span has passed, if no
        other sent since); the end once its grace has passed."""
        frames = []
        for sender, (held, _) in self.senders.candidates.items():
            run = held.agreeing(now, self.agree, contested=self.senders.contested())
            if run is not None and self.senders.uncontested(sender):
                frames += self._follow(sender, run, now)
                break
        frames += self.assembler.tick(now)
        if self.assembler.heard is not None:
            self.senders.heard = self.assembler.heard
        if self._end is not None and now - self._end[0] >= self.end_grace_s:
            self.ended = True
        return _incoming(frames)

    def finish(self) -> list[Incoming]:
        """The stream is over: a sender whose frames never came to agree is followed if none was; what is held
        goes on as it is."""
        frames: list[Frame] = []
        best = self.senders.best() if self.senders.followed is None else None
        if best is not None:
            held = self.senders.get(best)
            assert held is not None
            run = max(held.runs, key=lambda r: r.agreed)
            frames += self._follow(best, run, run.items[-1][2])
        for held, _ in self.senders.candidates.values():
            self._drop_held(held, "other_sender")
        self.senders.candidates.clear()
        return _incoming(frames + self.assembler.finish())

    def _followed(self, args: list, now: float) -> list[Frame]:
        if self._end is not None and args[0] >= self._end[1] + self.window:  # it goes on: not its last word
            self._end = None
            self.assembler.drop("early_end")
        frames = self.assembler.add(args, now)
        if self.assembler.heard is not None:
            self.heard = self.senders.heard = self.assembler.heard
        return frames

    def _candidate(self, sender: Hashable, args: list, now: float) -> list[Frame]:
        """A frame message from a sender not followed (nobody is, or the followed one is silent): held with its
        sender's others until they agree (`stream.senders.Held`)."""
        index = args[0]
        held = self.senders.get(sender)
        if held is None:
            held = Held()
            for pushed_out in self.senders.put(sender, held, now):
                self._drop_held(pushed_out, "other_sender")
        else:
            self.senders.touch(sender, now)
        agreed = held.agreed
        _, stray, old = held.hold(index, args, now, self.window)
        if stray is not None:
            self._drop_run(stray, "other_sender")
        if old is not None:
            self.assembler.drop("other_sender")
        if held.agreed > agreed:  # a frame it had not sent: a sender, maybe (one frame over and over is not)
            self.heard = now
        ready = held.agreeing(now, self.agree, contested=self.senders.contested())
        return self._follow(sender, ready, now) if ready is not None else []

    def _follow(self, sender: Hashable, run: Run[list], now: float) -> list[Frame]:
        """Follow `sender` from `run` of its frames on: the others' frames, and its frames outside `run`, dropped."""
        held, others = self.senders.follow(sender, now)
        for other in others:
            self._drop_held(other, "other_sender")
        if held is not None:
            for stray in held.runs:
                if stray is not run:
                    self._drop_run(stray, "far_index" if stray.newest > run.newest else "old_frame")
        frames = self.assembler.new_take() if self._started else []
        self._started = True
        self._end = None
        LOG.info("following %s from %s", FRAME_IN, describe(sender))
        for _, args, t in run.items:
            frames += self.assembler.add(args, t)
        self.senders.heard = self.assembler.heard if self.assembler.heard is not None else now
        return frames

    def _end_of_take(self, sender: Hashable, role: str, now: float) -> list[Frame]:
        if role == CANDIDATE:  # not the sender followed: nobody's end (a take shorter than the agreement
            self.assembler.drop("other_sender")  # ends with --idle or a stop)
        elif self._end is None:
            newest = self.assembler.newest
            self._end = (now, -1 if newest is None else newest)
        return []

    def _drop_held(self, held: Held[list], reason: str) -> None:
        for run in held.runs:
            self._drop_run(run, reason)

    def _drop_run(self, run: Run[list], reason: str) -> None:
        for _ in run.items:
            self.assembler.drop(reason)


def _incoming(frames: list[Frame]) -> list[Incoming]:
    return [Incoming(f.index, f.time_s, f.positions, f.take) for f in frames]
