"""Live Link Face over UDP as a live input of weights: ``--llf-in`` (the output, ``--llf-out``, is
``stream.livelink.sink``).

In (`LlfSource`): every datagram is one packet (``stream.livelink.packet``), one frame; its 52 weights are read by
position (Apple's order, as Unreal reads them) and mapped onto the model's channels by name. The 9 head and eye
rotations, the ARKit channels the model has not, the subject, device and frame time travel with the frame
(``stream.weight_frames.Carried``) and leave with it ``L`` frames later. A take follows one source, its address and
its subject (``stream.senders``): the first whose packets agree (`stream.sequence.AGREE` of them, numbered within
the window of each other), not the first packet; while it is heard, another address's packets are
``other_sender`` (counted unread) and another subject's from it ``other_subject``. The app numbers its frames (the
frame time's frame count and subframe at its rate, read at the model's frame rate), and the packets are handed on
in that order (``stream.sequence.Window``): a duplicate, or a packet overtaken by more than the window, is
``stale``; reordering within the window is re-sequenced; packets lost on the way (at most `MAX_SKIP` in a row) come
in as missing frames, so the output keeps the input's timeline (the processor holds the last weights; the head, the
eyes and the channels the model has not hold theirs); a jump either way (the app restarted, a timecode rolled over
or was jammed again) is followed as the next frame once packets agree on it (a packet that does not agree, past
the window ahead, is ``far_frame``), or after a second of silence.

Drops (`DROP_REASONS`): ``oversized`` (more than `MAX_PACKET_IN` bytes), the packet's own faults
(``stream.livelink.packet.PACKET_REASONS``), ``other_sender``, ``other_subject``, ``stale``, ``far_frame``,
``bad_value`` (a weight beyond `limit` in magnitude or infinite: it is a missing sample, the rest of the frame is
used).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Hashable
from dataclasses import dataclass, field, replace

import numpy as np

from offline.blendshapes import ARKIT_INDEX, ARKIT_NAMES
from stream.livelink.packet import (
    PACKET_REASONS,
    LiveLinkFrame,
    PacketError,
    decode_packet,
)
from stream.receive import Incoming
from stream.senders import FOLLOWED, OTHER, Held, Senders, describe
from stream.sequence import AGREE, SILENCE_S, WINDOW, Released, Run, Window
from stream.weight_frames import Carried, weight_frame

LOG = logging.getLogger("stream")
RATE_TOLERANCE = 0.02  # a sender's rate this far from the model's is another rate (59.94 is 60)
RATE_PACKETS = 30  # the followed packets a sender's rate is measured over

DEFAULT_SUBJECT = "Anticipation"
DEVICE_ID = "facial-anticipation"
MAX_PACKET_IN = 4096  # bytes: the app's packets take about 300 (two strings of at most 1024 and 261 bytes)
DROP_REASONS = ("oversized", *PACKET_REASONS, "other_sender", "other_subject", "stale", "far_frame", "bad_value")
MAX_SKIP = 60  # lost packets put back as missing frames at most (as /face/frame's skipped indices)
WHAT = "Live Link Face packets"


def arkit_columns(channels: list[str], option: str) -> np.ndarray:
    """The packet position (Apple's order) of each of the model's channels; a ValueError naming the first channel
    that is no ARKit channel (a Live Link Face packet has none other)."""
    missing = [n for n in channels if n not in ARKIT_INDEX]
    if missing:
        raise ValueError(
            f"{option}: the model's channel {missing[0]!r} is no ARKit channel "
            f"({len(missing)} of {len(channels)} are not), a Live Link Face packet has only those"
        )
    return np.array([ARKIT_INDEX[n] for n in channels], dtype=np.int64)


class _Packet:
    """A frame of the window (a ``stream.sequence.Slot``): one packet and when it came; another for the same frame
    is ``stale``."""

    __slots__ = ("item",)

    def __init__(self) -> None:
        self.item: tuple[LiveLinkFrame, float] | None = None

    @property
    def complete(self) -> bool:
        return self.item is not None

    def add(self, item: tuple[LiveLinkFrame, float]) -> str | None:
        if self.item is not None:
            return "stale"
        self.item = item
        return None


@dataclass
class _Candidate:
    """A sender not followed yet: its first packet (its packets are numbered from it) and its runs of packets, each
    of one subject (`stream.senders.Held`)."""

    origin: LiveLinkFrame
    held: Held[tuple[LiveLinkFrame, float]] = field(default_factory=Held)

    @property
    def agreed(self) -> int:
        return self.held.agreed


class LlfSource:
    """The Live Link Face input (a ``stream.receive.Source``): one packet, one frame.

    Parameters
    ----------
    channels : the model's channel names (ARKit's).
    limit : a weight beyond this in magnitude is a missing sample (``bad_value``).
    fps : the model's frame rate: frames are counted from the packets' frame times at this rate.
    window, agree, silence_s : `stream.sequence.WINDOW`, `stream.sequence.AGREE`, `stream.sequence.SILENCE_S`.

    State: the senders (``stream.senders.Senders``: the candidates' held packets), the subject followed, the window
    (``stream.sequence.Window``), the last packet used, the frames made, the counts; nothing grows with the stream.
    """

    what = WHAT
    reasons = DROP_REASONS
    buffer_size = MAX_PACKET_IN + 1

    def __init__(
        self,
        channels: list[str],
        limit: float = 1000.0,
        fps: float | None = None,
        window: int = WINDOW,
        agree: int = AGREE,
        silence_s: float = SILENCE_S,
    ):
        self.columns = arkit_columns(channels, "--llf-in")
        self.others = np.setdiff1d(np.arange(len(ARKIT_NAMES)), self.columns)
        self.other_names = [ARKIT_NAMES[i] for i in self.others]
        self.limit = limit
        self.fps = fps  # the model's frame rate: frames are counted from the packets' frame times at this rate
        self.agree = agree
        self.dropped: dict[str, int] = {}
        self.ended = False
        self.heard: float | None = None  # the last frame taken (of the followed sender, or new of a candidate)
        self.subject: str | None = None
        self.frames = 0
        self.last: LiveLinkFrame | None = None  # the last packet used (its frame time, rotations, other channels)
        self.senders: Senders[_Candidate] = Senders(silence_s)
        self.window: Window[_Packet, tuple[LiveLinkFrame, float]] = Window(
            lambda index, item: _Packet(),
            self.drop,
            "stale",
            "far_frame",
            size=window,
            agree=agree,
            behind=MAX_SKIP,
            max_lost=MAX_SKIP,
            silence_s=silence_s,
        )
        self._used = 0  # the window's index of the last packet used
        self._others = np.zeros(self.others.size)
        self._t0: float | None = None
        self._rate_last: float | None = None  # the last frame time measured
        self._rate_steps: list[float] | None = []  # its steps so far (None once measured)
        self.details: dict[str, str] = {}  # a mismatch seen once ("rate": the packets' rate, not the model's)

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def _step(self, last: LiveLinkFrame, packet: LiveLinkFrame) -> int:
        """Frames from `last` to `packet`: by the frame times at the model's rate when both have a rate (an app
        numbering 30 fps frames in 60ths, or 60 fps ones in 30ths), else by the frame numbers."""
        if self.fps and math.isfinite(packet.time_s) and math.isfinite(last.time_s):
            return round((packet.time_s - last.time_s) * self.fps)
        return packet.frame - last.frame

    def feed(self, data: memoryview, sender: Hashable, now: float) -> list[Incoming]:
        """One datagram from `sender` (its address), arrived at `now` (seconds); returns the frames it lets go on,
        the frames lost before it first (or nothing, counted)."""
        role = self.senders.role(sender, now)
        if role == OTHER:
            self.drop("other_sender")
            return []
        if len(data) > MAX_PACKET_IN:
            self.drop("oversized")
            return []
        try:
            packet = decode_packet(data)
        except PacketError as exc:
            self.drop(exc.reason)
            if role != FOLLOWED and (candidate := self.senders.get(sender)) is not None:
                candidate.held.noise()  # a candidate's junk counts against its packets' agreement
            return []
        if role == FOLLOWED:
            if packet.subject != self.subject:
                self.drop("other_subject")
                return []
            return self._followed(packet, now)
        return self._candidate(sender, packet, now)

    def tick(self, now: float) -> list[Incoming]:
        """Between datagrams: what time lets go on (a sender whose packets agree once their span has passed, if no
        other sent since; ``stream.sequence.Window.tick``)."""
        out = []
        for sender, (candidate, _) in self.senders.candidates.items():
            run = candidate.held.agreeing(now, self.agree, contested=self.senders.contested())
            if run is not None and self.senders.uncontested(sender):
                out = self._follow(sender, run, now)
                break
        return out + self._frames(self.window.tick(now), now)

    def finish(self) -> list[Incoming]:
        """The stream is over: a sender whose packets never came to agree is followed if none was; what the window
        holds goes on."""
        out: list[Incoming] = []
        best = self.senders.best() if self.senders.followed is None else None
        if best is not None:
            candidate = self.senders.get(best)
            assert candidate is not None
            run = max(candidate.held.runs, key=lambda r: r.agreed)
            out += self._follow(best, run, run.items[-1][2])
        for candidate, _ in self.senders.candidates.values():
            self._drop_held(candidate, "other_sender")
        self.senders.candidates.clear()
        return out + self._frames(self.window.finish(), self.heard or 0.0)

    def _check_rate(self, packet: LiveLinkFrame) -> None:
        """Say once when the followed sender's packets come at another rate than the model's (every threshold in
        seconds is then off): a warning now, the run's last line and its exit status at the end. The rate is the
        median step of the packets' frame times over the first `RATE_PACKETS` followed (lost packets do not count;
        a timecode's own rate may differ from the capture's: 60 fps frames numbered in 30ths)."""
        if self._rate_steps is None or not self.fps or not math.isfinite(packet.time_s):
            return
        if self._rate_last is not None and packet.time_s > self._rate_last:
            self._rate_steps.append(packet.time_s - self._rate_last)
        self._rate_last = packet.time_s
        if len(self._rate_steps) < RATE_PACKETS:
            return
        rate = 1.0 / float(np.median(self._rate_steps))
        self._rate_steps = None  # measured: never again
        if abs(rate - self.fps) > RATE_TOLERANCE * self.fps:
            self.details["rate"] = f"the packets come at {rate:.4g} fps, the model is for {self.fps:g} fps"
            LOG.warning(
                "%s: calibrate at the sender's rate, or set the app to %g fps (frames are counted at the model's)",
                self.details["rate"],
                self.fps,
            )

    def _followed(self, packet: LiveLinkFrame, now: float) -> list[Incoming]:
        self._check_rate(packet)
        index = 0 if self.last is None else self._used + self._step(self.last, packet)
        frames = self._frames(self.window.add(index, (packet, now), now), now)
        if self.window.heard is not None:
            self.heard = self.senders.heard = self.window.heard
        return frames

    def _candidate(self, sender: Hashable, packet: LiveLinkFrame, now: float) -> list[Incoming]:
        """A packet from a sender not followed (nobody is, or the followed one is silent): held with its sender's
        others of the same subject until they agree."""
        candidate = self.senders.get(sender)
        if candidate is None:
            candidate = _Candidate(packet)
            for pushed_out in self.senders.put(sender, candidate, now):
                self._drop_held(pushed_out, "other_sender")
        else:
            self.senders.touch(sender, now)
        index = self._step(candidate.origin, packet)
        agreed = candidate.agreed
        _, stray, old = candidate.held.hold(index, (packet, now), now, self.window.size, packet.subject)
        if stray is not None:
            self._drop_run(stray, "other_subject" if stray.tag != packet.subject else "other_sender")
        if old is not None:
            self.drop("other_sender")
        if candidate.agreed > agreed:  # a frame it had not sent: a sender, maybe (one frame over and over is not)
            self.heard = now
        ready = candidate.held.agreeing(now, self.agree, contested=self.senders.contested())
        return self._follow(sender, ready, now) if ready is not None else []

    def _follow(self, sender: Hashable, run: Run[tuple[LiveLinkFrame, float]], now: float) -> list[Incoming]:
        """Follow `sender`'s subject of `run` from that run of its packets on: the others' packets, and its packets
        outside `run`, dropped."""
        candidate, others = self.senders.follow(sender, now)
        for other in others:
            self._drop_held(other, "other_sender")
        assert candidate is not None
        for stray in candidate.held.runs:
            if stray is not run:
                self._drop_run(stray, "other_subject" if stray.tag != run.tag else "stale")
        self.subject = str(run.tag)
        LOG.info(
            "following Live Link subject %r (device %s) from %s",
            self.subject,
            run.items[0][1][0].device_id,
            describe(sender),
        )
        out = []
        for _, (packet, t), _ in run.items:
            out += self._followed(packet, t)
        return out

    def _drop_held(self, candidate: _Candidate, reason: str) -> None:
        for run in candidate.held.runs:
            self._drop_run(run, reason)

    def _drop_run(self, run: Run[tuple[LiveLinkFrame, float]], reason: str) -> None:
        for _ in run.items:
            self.drop(reason)

    def _frames(self, released: list[Released[_Packet]], now: float) -> list[Incoming]:
        """The frames handed on, in order (a lost one as a missing frame, timed by `now` without a frame time)."""
        out = []
        for r in released:
            item = None if r.slot is None else r.slot.item
            if item is None:
                out.append(self._missing(r.index - self._used, now))
            else:
                out.append(self._frame(*item))
                self._used = r.index
        return out

    def _frame(self, packet: LiveLinkFrame, now: float) -> Incoming:
        weights = packet.weights
        bad = ~(np.abs(weights) <= self.limit) & ~np.isnan(weights)  # NaN is a missing sample, not a fault
        if bad.any():
            self.drop("bad_value")
            weights = np.where(bad, np.nan, weights)
        if self._t0 is None:
            self._t0 = now
        time_s = packet.time_s if math.isfinite(packet.time_s) else now - self._t0
        # The channels the model has not pass through: a missing one holds its last value, as the head does.
        others = weights[self.others]
        self._others = np.where(np.isfinite(others), others, self._others)
        carried = Carried(self.other_names, self._others.copy(), packet.rotations, packet)
        self.last = packet
        index = self.frames
        self.frames += 1
        return Incoming(index, time_s, weight_frame(weights[self.columns]), extra=carried)

    def _missing(self, k: int, now: float) -> Incoming:
        """Lost frame ``k`` (1, 2, ...) after the last packet used: weights missing (the processor holds them),
        the head, the eyes and the other channels held, its frame time ``k`` frames after the last one."""
        last = self.last
        assert last is not None  # a frame is lost only after one that came
        numerator, denominator = last.rate
        t = math.nan
        if self.fps and numerator and denominator:
            t = (last.frame + last.subframe) + k * numerator / (denominator * self.fps)
        if math.isfinite(t):
            frame, subframe = int(math.floor(t)), float(t - math.floor(t))
        else:  # no rate, or a subframe that is NaN or infinite: count frames
            frame, subframe = last.frame + k, 0.0
        frame = (frame + 2**31) % 2**32 - 2**31  # an int32, as the packet has it (the output sends it on)
        stand_in = replace(last, frame=frame, subframe=subframe, weights=np.full(len(ARKIT_NAMES), np.nan))
        time_s = stand_in.time_s if math.isfinite(stand_in.time_s) else now - (self._t0 or now)
        carried = Carried(self.other_names, self._others.copy(), last.rotations, stand_in)
        index = self.frames
        self.frames += 1
        return Incoming(index, time_s, weight_frame(np.full(self.columns.size, np.nan)), extra=carried)
