"""VMC frames (protocol v2.x): the ``/VMC/Ext/Blend/Val`` messages up to each ``/VMC/Ext/Blend/Apply``, put together.

A `VmcAssembler` collects the values up to ``Blend/Apply`` into a `VmcFrame`, with names mapped to Apple's where they
are an ARKit channel (Perfect Sync, any letter case, the VRM presets ``Blink_L``/``Blink_R``, which yield to an
ARKit-named value of the same channel in the same frame) and passed through as sent otherwise; root and bone
messages travel with the frame that follows them, for the caller to delay and send on. Every datagram is checked
by `stream.vmc.messages` (`elements`, `vmc_message`) before it is read, and every drop is counted by reason
(`stream.vmc.messages.DROP_REASONS`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from offline.blendshapes import canonical, dialect_of
from stream.osc.datagram import Dropped
from stream.vmc.messages import (
    BLEND_APPLY,
    BLEND_VAL,
    MAX_DATAGRAM_IN,
    MAX_NAME,
    OK,
    PASSTHROUGH,
    TIME,
    elements,
    is_float,
    vmc_message,
)


@dataclass
class VmcFrame:
    """The values applied by one ``/VMC/Ext/Blend/Apply``.

    Attributes
    ----------
    index : int
        Frames assembled before this one.
    names : list[str]
        Channel names in the order they came: Apple's for ARKit channels, others as sent.
    values : (C,) float64
        Their values (the float32 values sent).
    passthrough : list[tuple[str, list]]
        The root and bone messages (address, arguments) that came since the previous frame, in order.
    sender_time : float | None
        The last ``/VMC/Ext/T`` seen (senders send it after ``Apply``: it is the previous frame's time).
    presets : dict[str, str]
        The channels whose value came under a VRM preset (``eyeBlinkLeft``: ``Blink_L``), with the preset's name as
        sent, so an output can send them back as they came.
    """

    index: int
    names: list[str]
    values: np.ndarray
    passthrough: list[tuple[str, list]]
    sender_time: float | None
    presets: dict[str, str] = field(default_factory=dict)

    def vector(self, channels: Sequence[str]) -> np.ndarray:
        """The values of `channels` (canonical names) as (len(channels),) float64, NaN where this frame has none."""
        where = {n: i for i, n in enumerate(self.names)}
        out = np.full(len(channels), np.nan)
        for k, name in enumerate(channels):
            if name in where:
                out[k] = self.values[where[name]]
        return out


@dataclass
class VmcAssembler:
    """Collects ``Blend/Val`` messages into frames at each ``Blend/Apply``, and counts what it drops.

    State: the frame being collected (at most `max_names` channels and `max_passthrough` root and bone messages:
    nothing grows with the stream), the last sender time and ``OK`` value, and the counts.

    Drops (`dropped`, by reason): ``bad_arguments`` (a message whose arguments are not the spec's types), ``bad_value``
    (a value that is not finite or beyond `limit` in magnitude), ``too_many_names`` and ``too_many_passthrough``
    (a frame beyond its bounds), ``empty_apply`` (an Apply with no value since the last: no frame, the root and bone
    messages wait for the next), ``unknown_address``, ``oversized`` (a datagram beyond `max_datagram`; give the
    receive buffer one byte more to see it) and the reasons of `elements` and `vmc_message`. A clip name that is no
    ARKit channel is no drop: it is passed through as sent, and counted in `unknown_names`.
    """

    limit: float = 1000.0
    max_names: int = 256
    max_passthrough: int = 512
    max_datagram: int = MAX_DATAGRAM_IN
    dropped: dict[str, int] = field(default_factory=dict)
    unknown_names: int = 0
    frames: int = 0
    sender_time: float | None = None
    loaded: int | None = None  # the last /VMC/Ext/OK's first argument
    _names: list[str] = field(default_factory=list)
    _values: list[float] = field(default_factory=list)
    _slot: dict[str, int] = field(default_factory=dict)
    _from_preset: dict[int, str] = field(default_factory=dict)  # slot -> the preset name its value came under
    _passthrough: list[tuple[str, list]] = field(default_factory=list)
    _known: dict[str, tuple[str, bool, bool]] = field(default_factory=dict)  # name -> _channel(name)

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def _channel(self, name: str) -> tuple[str, bool, bool]:
        """The channel a clip name is, whether it is a VRM preset, and whether it is no ARKit channel."""
        known = self._known.get(name)
        if known is None:
            found = canonical(name)
            known = (name, False, True) if found is None else (found, dialect_of(name) == "vrm", False)
            if len(self._known) >= 4 * self.max_names:  # a bounded cache: senders use a fixed set of names
                self._known.clear()
            self._known[name] = known
        return known

    def add(self, address: str, args: Sequence) -> VmcFrame | None:
        """One message (address and parsed arguments); returns the frame an ``Apply`` completes, else None."""
        if address == BLEND_VAL:
            self._value(args)
        elif address == BLEND_APPLY:
            return self._apply()
        elif address in PASSTHROUGH:
            if len(args) < 8 or not isinstance(args[0], str) or not all(map(is_float, args[1:8])):
                self.drop("bad_arguments")
            elif len(self._passthrough) >= self.max_passthrough:
                self.drop("too_many_passthrough")
            else:
                self._passthrough.append((address, list(args)))
        elif address == TIME:
            if not args or not is_float(args[0]):
                self.drop("bad_arguments")
            else:
                self.sender_time = args[0]
        elif address == OK:
            if not args or not isinstance(args[0], int) or isinstance(args[0], bool):
                self.drop("bad_arguments")
            else:
                self.loaded = args[0]
        else:
            self.drop("unknown_address")
        return None

    def _value(self, args: Sequence) -> None:
        if len(args) < 2 or not isinstance(args[0], str) or not is_float(args[1]) or not 0 < len(args[0]) <= MAX_NAME:
            self.drop("bad_arguments")
            return
        value = args[1]
        if not (math.isfinite(value) and abs(value) <= self.limit):
            self.drop("bad_value")
            return
        name, preset, unknown = self._channel(args[0])
        self.unknown_names += unknown
        slot = self._slot.get(name)
        if slot is None:
            if len(self._names) >= self.max_names:
                self.drop("too_many_names")
                return
            self._slot[name] = len(self._names)
            self._names.append(name)
            self._values.append(value)
            if preset:
                self._from_preset[len(self._names) - 1] = args[0]
            return
        if preset and slot not in self._from_preset:
            return  # the channel's ARKit-named value wins over a VRM preset's
        self._values[slot] = value
        if preset:
            self._from_preset[slot] = args[0]
        else:
            self._from_preset.pop(slot, None)

    def _apply(self) -> VmcFrame | None:
        if not self._names:
            self.drop("empty_apply")
            return None
        frame = VmcFrame(
            self.frames,
            self._names,
            np.asarray(self._values, dtype=np.float64),
            self._passthrough,
            self.sender_time,
            {self._names[slot]: name for slot, name in self._from_preset.items()},
        )
        self.frames += 1
        self._names, self._values, self._passthrough = [], [], []
        self._slot.clear()
        self._from_preset.clear()
        return frame

    def add_datagram(self, data: bytes | bytearray | memoryview) -> list[VmcFrame]:
        """One received datagram, checked (`elements`, `vmc_message`) and added; returns the frames it completes."""
        if len(data) > self.max_datagram:
            self.drop("oversized")
            return []
        try:
            parts = elements(memoryview(data))
        except Dropped as d:
            self.drop(d.reason)
            return []
        out = []
        for part in parts:
            try:
                address, args = vmc_message(part)
            except Dropped as d:
                self.drop(d.reason)
                continue
            frame = self.add(address, args)
            if frame is not None:
                out.append(frame)
        return out
