"""The OSC output: each emitted frame over UDP in the blob layout (``stream.osc.wire``) or the floats layout game
engines read (``stream.osc.floats``), with ``/anticipation/info`` at start and once a second and
``/anticipation/stats`` with the drops by reason. What the layouts' fields could not carry of a frame is counted by
reason (``stream.limits``) in the sink's ``out_of_range``."""

from __future__ import annotations

import math
import time

import numpy as np

from stream.limits import INT32_MAX, add_counts, is_bad_time, past_float32, wrap_int32
from stream.net import is_refused, resolve, udp_sender
from stream.osc.floats import ENGINE_DATAGRAM, channel_values, encode_floats
from stream.osc.wire import (
    DROP_REASONS,
    FRAME_OUT,
    MAX_DATAGRAM,
    components_message,
    encode_frame,
    encode_stats,
    plan_message,
    stats_datagram,
)
from stream.receive import Emitted

# What each layout may count in `OscSink.out_of_range` (``stream.limits.REASONS``).
OUT_OF_RANGE = {
    "blob": ("clamped_value", "wrapped_index", "dropped_message"),
    "floats": ("clamped_value", "dropped_value", "wrapped_index", "bad_time", "dropped_message"),
}


def _count(counts: dict[str, int], reason: str, n: int) -> None:
    if n:
        counts[reason] = counts.get(reason, 0) + n


def _plan_messages(frame: Emitted, counts: dict[str, int]) -> list:
    """The frame's ``/anticipation/plan`` messages; what their fields cannot carry is added to `counts` (a plan
    whose window is not finite is not sent)."""
    out = []
    for event in frame.plans:
        w = event.window  # as decided: an abort changes the plan's own later
        source = math.nan if event.plan.source_frame is None else float(event.plan.source_frame)
        if not (math.isfinite(w.start) and math.isfinite(w.end)):
            _count(counts, "dropped_message", 1)
            continue
        start, end = math.ceil(w.start), math.ceil(w.end)
        _count(counts, "wrapped_index", sum(wrap_int32(i) != i for i in (start, end, event.plan.winner)))
        _count(counts, "clamped_value", past_float32(np.array([source, w.alpha], dtype=np.float64)))
        out.append(plan_message(start, end, source, event.plan.winner, w.alpha))
    return out


class OscSink:
    """Sends each emitted frame over UDP: ``/anticipation/frame`` bundles with components and plans (``layout``
    "blob"), or plain ``/anticipation/floats`` messages and the plans ("floats", ``stream.osc.floats``).

    Parameters
    ----------
    info : list[bytes]
        The ``/anticipation/info`` datagrams (``stream.osc.floats.encode_info``), sent at once and then every
        `info_every_s` seconds; empty sends none.
    kind : "points" or "weights"
        How the floats layout reads a frame (``stream.osc.floats.channel_values``).
    """

    label = "osc"

    def __init__(
        self,
        address: tuple[str, int],
        max_datagram: int = MAX_DATAGRAM,
        layout: str = "blob",
        info: list[bytes] | None = None,
        kind: str = "points",
        info_every_s: float = 1.0,
    ):
        if layout not in ("blob", "floats"):
            raise ValueError(f"the OSC layout is 'blob' or 'floats', got {layout!r}")
        self.address = resolve(address)
        self.max_datagram = max_datagram
        self.layout = layout
        self.kind = kind
        self.info = list(info or [])
        self.info_every_s = info_every_s
        self.sock = udp_sender(self.address)
        self.sent = 0
        self.errors = 0
        self.refused = 0  # datagrams a port where nothing listens refused
        self.out_of_range = dict.fromkeys(OUT_OF_RANGE[layout], 0)
        self._next_info = -math.inf
        self._info_if_due()

    def encoded(self, frame: Emitted) -> tuple[list[bytes], dict[str, int]]:
        """The datagrams of an emitted frame (``stream.receive.Emitted``) and what their fields could not carry of
        it, by reason (only those that occurred): pure, for tests and the sink.

        Blob: positions and components past float32 clamped (``clamped_value``, per value), an index outside int32
        wrapped (``wrapped_index``). Floats: channels past float32 sent as NaN (``dropped_value``, per value), a
        time float32 cannot hold as a finite number sent as NaN (``bad_time``), the index as in the blob layout.
        Both: a plan's floats clamped, its frame numbers wrapped, a plan with no finite window not sent
        (``dropped_message``).
        """
        counts: dict[str, int] = {}
        _count(counts, "wrapped_index", int(wrap_int32(frame.index) != frame.index))
        plans = _plan_messages(frame, counts)
        if self.layout == "floats":
            values = channel_values(self.kind, frame.positions)
            _count(counts, "dropped_value", past_float32(values))
            _count(counts, "bad_time", int(is_bad_time(frame.time_s)))
            out = encode_floats(frame.index, frame.time_s, values, min(self.max_datagram, ENGINE_DATAGRAM))
            return out + [message.dgram for message in plans], counts
        _count(counts, "clamped_value", past_float32(frame.positions) + past_float32(frame.components))
        extra = (components_message(frame.index, frame.components), *plans)
        return encode_frame(FRAME_OUT, frame.index, frame.time_s, frame.positions, self.max_datagram, extra), counts

    def send(self, frame: Emitted) -> None:
        self._info_if_due()
        datagrams, counts = self.encoded(frame)
        for dgram in datagrams:
            self._sendto(dgram)
        add_counts(self.out_of_range, counts)
        self.sent += 1

    def stats(self, received: int, emitted: int, dropped: dict[str, int]) -> None:
        """``/anticipation/stats`` with every reason of `dropped` in its order (a bundle, or a plain message in
        the floats layout); a count past int32 goes as ``2**31 - 1`` (``clamped_value``)."""
        _count(self.out_of_range, "clamped_value", sum(n > INT32_MAX for n in (received, emitted, *dropped.values())))
        reasons = tuple(dropped) or DROP_REASONS
        if self.layout == "floats":
            self._sendto(stats_datagram(received, emitted, dropped, reasons))
        else:
            self._sendto(encode_stats(received, emitted, dropped, reasons))
        self._info_if_due()

    def _info_if_due(self) -> None:
        now = time.monotonic()
        if self.info and now >= self._next_info:
            for dgram in self.info:
                self._sendto(dgram)
            self._next_info = now + self.info_every_s

    def _sendto(self, dgram: bytes) -> None:
        try:
            self.sock.sendto(dgram, self.address)
        except OSError as exc:
            # A full socket buffer or no listener: the frame is lost, the processor goes on.
            if is_refused(exc):
                self.refused += 1
            else:
                self.errors += 1

    def close(self) -> None:
        self.sock.close()
