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
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from offline.blendshapes import ARKIT_NAMES, EPIC_NAMES, canonical, dialect_of
from stream.osc.datagram import Dropped
from stream.vmc.messages import (
    BLEND_APPLY,
    BLEND_VAL,
    BONE_POS,
    MAX_DATAGRAM_IN,
    MAX_KNOWN,
    MAX_NAME,
    MAX_NEW,
    OK,
    PASSTHROUGH,
    TIME,
    elements,
    is_float,
    vmc_message,
)


def _spelled(name: str) -> tuple[str, bool, bool]:
    """`VmcAssembler._channel`'s entry of a name: the channel, whether a VRM preset, whether no ARKit channel."""
    found = canonical(name)
    return (name, False, True) if found is None else (found, dialect_of(name) == "vrm", False)


# ARKit's channels as senders spell them (Apple's, Perfect Sync's, in lower case, VRM's blinks): always known, outside
# the bounded table of the other names a sender uses.
_SPELLINGS = {
    n: _spelled(n)
    for n in (*ARKIT_NAMES, *EPIC_NAMES, *(n.lower() for n in ARKIT_NAMES), "Blink_L", "Blink_R", "blink_l", "blink_r")
}


_VAL_HEAD = b"/VMC/Ext/Blend/Val\x00\x00,sf\x00"  # a Blend/Val message up to its name
_VAL_NAME = len(_VAL_HEAD)
_FLOAT32 = struct.Struct(">f")
_BONE_HEAD = b"/VMC/Ext/Bone/Pos\x00\x00\x00,sfffffff\x00\x00\x00"  # a bone of the spec's arguments, up to its name
_BONE_NAME = len(_BONE_HEAD)
_POSE = struct.Struct(">7f")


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

    State: the frame being collected (at most `max_names` channels and `max_passthrough` root and bone messages),
    the names seen (at most `max_known`): nothing grows with the stream; the last sender time and ``OK`` value, and
    the counts (`dropped`: one dict may be shared by several assemblers).

    Drops (`dropped`, by reason): ``bad_arguments`` (a message whose arguments are not the spec's types), ``bad_value``
    (a value that is not finite or beyond `limit` in magnitude), ``too_many_names`` and ``too_many_passthrough``
    (a frame beyond its bounds), ``name_table_full`` (a clip name never seen before, once `max_known` distinct
    names have been, or past `max_new` new ones in a datagram, to be read in a later one: senders use a fixed set,
    so a flood of new names costs a lookup each and is not analysed),
    ``empty_apply`` (an Apply with no value since the last: no frame, the root and bone messages wait for the next),
    ``unknown_address``, ``oversized`` (a datagram beyond `max_datagram`; give the
    receive buffer one byte more to see it) and the reasons of `elements` and `vmc_message`. A clip name that is no
    ARKit channel is no drop: it is passed through as sent, and counted in `unknown_names`.
    """

    limit: float = 1000.0
    max_names: int = 256
    max_known: int = MAX_KNOWN
    max_new: int = MAX_NEW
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
    _known: dict[str, tuple[str, bool, bool]] = field(default_factory=dict)  # name -> _channel(name), bounded
    _new: int | None = None  # new names this datagram may still bring (None: no datagram, no bound)

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def _channel(self, name: str) -> tuple[str, bool, bool] | None:
        """The channel a clip name is, whether it is a VRM preset, and whether it is no ARKit channel; None for a
        name not seen before once `max_known` names have been (a sender uses a fixed set of names; ARKit's in the
        usual spellings are always known)."""
        known = self._known.get(name) or _SPELLINGS.get(name)
        if known is None:
            if len(self._known) >= self.max_known or self._new == 0:
                return None
            if self._new is not None:
                self._new -= 1
            known = self._known[name] = _spelled(name)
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
        self._set(args[0], args[1])

    def _set(self, sent: str, value: float) -> None:
        """A clip's value (its name as `sent`, 1 to `MAX_NAME` characters) into the frame being collected."""
        if not (abs(value) <= self.limit and math.isfinite(value)):
            self.drop("bad_value")
            return
        channel = self._channel(sent)
        if channel is None:
            self.drop("name_table_full")
            return
        name, preset, unknown = channel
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
                self._from_preset[len(self._names) - 1] = sent
            return
        if preset and slot not in self._from_preset:
            return  # the channel's ARKit-named value wins over a VRM preset's
        self._values[slot] = value
        if preset:
            self._from_preset[slot] = sent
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

    def _fast_value(self, part: bytes) -> None:
        """A ``Blend/Val`` message of exactly ``s f``, as `vmc_message` and `add` would take it."""
        nul = part.find(b"\x00", _VAL_NAME)
        at = _VAL_NAME + (nul - _VAL_NAME + 4) // 4 * 4
        if len(part) % 4 or nul < 0 or at + 4 > len(part):
            self.drop("unparsable")
            return
        try:
            name = part[_VAL_NAME:nul].decode("utf-8")
        except UnicodeDecodeError:
            self.drop("unparsable")
            return
        if not 0 < len(name) <= MAX_NAME:
            self.drop("bad_arguments")
            return
        self._set(name, _FLOAT32.unpack_from(part, at)[0])

    def _fast_bone(self, part: bytes) -> None:
        """A ``Bone/Pos`` message of exactly ``s f f f f f f f``, as `vmc_message` and `add` would take it."""
        nul = part.find(b"\x00", _BONE_NAME)
        at = _BONE_NAME + (nul - _BONE_NAME + 4) // 4 * 4
        if len(part) % 4 or nul < 0 or at + 28 > len(part):
            self.drop("unparsable")
            return
        try:
            name = part[_BONE_NAME:nul].decode("utf-8")
        except UnicodeDecodeError:
            self.drop("unparsable")
            return
        if len(self._passthrough) >= self.max_passthrough:
            self.drop("too_many_passthrough")
            return
        self._passthrough.append((BONE_POS, [name, *_POSE.unpack_from(part, at)]))

    def add_datagram(self, data: bytes | bytearray | memoryview) -> list[VmcFrame]:
        """One received datagram, checked (`elements`, `vmc_message`) and added; returns the frames it completes."""
        if len(data) > self.max_datagram:
            self.drop("oversized")
            return []
        try:
            parts = elements(data)
        except Dropped as d:
            self.drop(d.reason)
            return []
        out = []
        self._new = self.max_new
        for part in parts:
            if part.startswith(_VAL_HEAD):  # most of the traffic, read here at a third of vmc_message's cost
                self._fast_value(part)
                continue
            if part.startswith(_BONE_HEAD):  # a bone of the spec's arguments, the same
                self._fast_bone(part)
                continue
            try:
                address, args = vmc_message(part)
            except Dropped as d:
                self.drop(d.reason)
                continue
            frame = self.add(address, args)
            if frame is not None:
                out.append(frame)
        self._new = None
        return out
