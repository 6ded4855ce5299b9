"""The OSC output: each emitted frame over UDP in the blob layout (``stream.osc.wire``) or the floats layout game
engines read (``stream.osc.floats``), with ``/anticipation/info`` at start and once a second and
``/anticipation/stats`` with the drops by reason."""

from __future__ import annotations

import math
import time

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
    stats_message,
)
from stream.receive import Emitted


def _plan_messages(frame: Emitted) -> list:
    out = []
    for event in frame.plans:
        w = event.plan.window
        source = event.plan.source_frame
        out.append(
            plan_message(
                math.ceil(w.start), math.ceil(w.end), math.nan if source is None else source, event.plan.winner, w.alpha
            )
        )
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
        self._next_info = -math.inf
        self._info_if_due()

    def send(self, frame: Emitted) -> None:
        self._info_if_due()
        if self.layout == "floats":
            values = channel_values(self.kind, frame.positions)
            for dgram in encode_floats(frame.index, frame.time_s, values, min(self.max_datagram, ENGINE_DATAGRAM)):
                self._sendto(dgram)
            for message in _plan_messages(frame):
                self._sendto(message.dgram)
        else:
            extra = (components_message(frame.index, frame.components), *_plan_messages(frame))
            for dgram in encode_frame(FRAME_OUT, frame.index, frame.time_s, frame.positions, self.max_datagram, extra):
                self._sendto(dgram)
        self.sent += 1

    def stats(self, received: int, emitted: int, dropped: dict[str, int]) -> None:
        """``/anticipation/stats`` with every reason of `dropped` in its order (a bundle, or a plain message in
        the floats layout)."""
        reasons = tuple(dropped) or DROP_REASONS
        if self.layout == "floats":
            self._sendto(stats_message(received, emitted, dropped, reasons).dgram)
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
