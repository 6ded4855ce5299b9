"""The checks of a live output (a registered ``stream.transports.SinkEntry``)."""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from offline.model import Model
from stream.checks.common import (
    EDGE_VALUES,
    NON_FINITE,
    PAST_FLOAT32,
    PAST_INDICES,
    PAST_TIMES,
    TIMEOUT_S,
    CheckData,
    Wire,
    assert_close,
    garbled_copies,
    valid_traffic,
)
from stream.expected import Expected
from stream.limits import REASONS
from stream.livelink.packet import LiveLinkFrame
from stream.readback import Out
from stream.receive import Emitted, Incoming
from stream.transports import SOURCES, SinkEntry
from stream.vmc.messages import BONE_POS, ROOT_POS
from stream.weight_frames import Carried, is_weight_model


def _send(sink: Any, frame: Emitted) -> None:
    """`sink.send(frame)` with warnings as errors (an overflowing cast would be one a frame)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sink.send(frame)


def _hostile(data: CheckData, values: tuple[float, ...], seed: int) -> list[Emitted]:
    """Copies of the first emitted frames with a quarter of their positions and components set to `values`
    (seeded), every other frame's time NaN, no plans; each frame keeps finite values."""
    rng = np.random.default_rng(seed)
    out = []
    for k, f in enumerate(data.emitted[:8]):
        x, g = f.positions.copy(), f.components.copy()
        for a in (x.reshape(-1), g):
            where = rng.random(a.size) < 0.25
            where[0] = False
            a[where] = rng.choice(values, int(where.sum()))
        out.append(dataclasses.replace(f, positions=x, components=g, plans=[], time_s=np.nan if k % 2 else f.time_s))
    return out


def _past_the_format(data: CheckData, seed: int) -> list[Emitted]:
    """Copies of the first emitted frames with times (`PAST_TIMES`) and indices (`PAST_INDICES`) past what the
    formats' fields hold and, for a weight sink, what a frame carries (``Emitted.extra``) past its format too: clip
    and bone names too long, empty, with NUL or a lone surrogate, a bone with a nil, an array or a float past float32
    where the spec has floats, a bone too large for a bundle, a VRM preset's name too long, a Live Link packet with a
    subject and device id past 1024 bytes, its frame number past int32 and a subframe NaN, infinite or past float32;
    a quarter of the positions and components past float32 (seeded), no plans."""
    frames = _hostile(data, PAST_FLOAT32, seed)
    channels = data.model.names or []
    pose = [0.0, 1.5, -0.25, 0.0, 0.0, 0.0, 1.0]
    out = []
    for k, (f, time_s, index) in enumerate(zip(frames, PAST_TIMES, PAST_INDICES, strict=False)):
        extra = None
        if is_weight_model(data.model) and channels:
            extra = Carried(
                names=["clip" * 40, "", "nul\x00clip", "\ud800clip", "JoyChecks"],
                values=np.array([0.5, 0.5, 0.5, 0.5, 1e39 if k % 2 else 0.25]),
                rotations=np.array([1e39, -np.inf, np.nan, 0.125, 0.0, 0.0, 0.0, 0.0, 3e38]),
                packet=LiveLinkFrame(
                    "s" * 2000,
                    "d\u00e9" * 700,
                    index,
                    (np.nan, np.inf, 1e39, 0.5)[k % 4],
                    (60, 1),
                    np.zeros(52),
                    np.zeros(9),
                ),
                messages=[
                    (BONE_POS, ["b" * 1300, *pose]),
                    (BONE_POS, [None, *pose]),
                    (BONE_POS, [["x"], *pose]),
                    (BONE_POS, ["Neck", *pose, None, [1, 2]]),
                    (BONE_POS, ["Head", 1e39, *pose[1:]]),
                    (BONE_POS, ["Big", *pose, b"\x00" * 1200]),
                    (ROOT_POS, ["root", *pose[:3], np.inf, *pose[4:]]),
                ],
                presets={channels[1 % len(channels)]: "p" * 200},
            )
        out.append(dataclasses.replace(f, index=index, time_s=time_s, extra=extra))
    return out


def _assert_outs(entry: SinkEntry, model: Model, frames: list[Emitted], outs: list[Out], what: str) -> None:
    assert len(outs) == len(frames), f"{what}: {len(outs)} of {len(frames)} frames came back"
    for frame, out in zip(frames, outs, strict=True):
        where = f"{what}, frame {frame.index}"
        expected: Expected = entry.expect(model, frame)
        index = frame.index if expected.index is None else expected.index
        assert out.index is None or out.index == index, f"{where}: came back as frame {out.index}, expected {index}"
        assert_close(out.values, expected.values, expected.atol, expected.rtol, where)
        if out.time_s is not None and expected.time_s is not None:
            assert_close(out.time_s, expected.time_s, 0.0, 0.0, f"{where}: time")
        if out.plans is not None:
            assert out.plans == len(frame.plans), f"{where}: {out.plans} plans, {len(frame.plans)} made"


def _assert_counts(entry: SinkEntry, sink: Any, sent: int, changed: dict[str, int] | None = None) -> None:
    """The counts under the declared names: `sent` frames, no loss, and, when given, what the format's fields could
    not carry (`changed`, by ``stream.limits.REASONS``) exactly."""
    counts = entry.counts(sink)
    assert set(counts) == set(entry.count_names), f"counts {sorted(counts)}, declared {sorted(entry.count_names)}"
    assert all(isinstance(v, int) and v >= 0 for v in counts.values()), counts
    if entry.sent is not None:
        assert counts[entry.sent] == sent, f"{counts[entry.sent]} sent of {sent}: {counts}"
    assert not any(counts[k] for k in entry.lost), f"losses on a wire that took everything: {counts}"
    if changed is not None:
        got = {k: v for k, v in counts.items() if k in REASONS and v}
        want = {k: v for k, v in changed.items() if v}
        assert got == want, f"{entry.name}: counted {got}, the format's rules give {want}"
        assert set(want) <= set(entry.count_names), f"{sorted(want)} not all declared in {entry.count_names}"


def _send_and_read(entry: SinkEntry, data: CheckData, frames: list[Emitted], what: str) -> None:
    outlet = entry.open(data.model)
    try:
        outs = []
        changed: dict[str, int] = {}
        for k, frame in enumerate(frames):
            _send(outlet.sink, frame)
            for reason, n in entry.expect(data.model, frame).counts.items():
                changed[reason] = changed.get(reason, 0) + n
            if k % 16 == 0:  # as the receive loop does once a second
                outlet.sink.stats(k + 1, k, {"unparsable": k, "bad_value": 1})
            outs += outlet.receive(1, TIMEOUT_S)
        _assert_outs(entry, data.model, frames, outs, what)
        _assert_counts(entry, outlet.sink, len(frames), changed)
    finally:
        outlet.close()


def check_frames_decode_back(entry: SinkEntry, data: CheckData) -> None:
    """The emitted frames (plans included, stats between them) come back from the wire as the format carries
    them, in order."""
    _send_and_read(entry, data, data.emitted, f"{entry.name}: emitted frames")


def check_counts_under_declared_names(entry: SinkEntry, data: CheckData) -> None:
    """The counts are the declared names, before and after sending: every frame sent, nothing lost."""
    outlet = entry.open(data.model)
    try:
        _assert_counts(entry, outlet.sink, 0)
        frames = data.emitted[:8]
        for frame in frames:
            _send(outlet.sink, frame)
            outlet.receive(1, TIMEOUT_S)
        _assert_counts(entry, outlet.sink, len(frames))
    finally:
        outlet.close()


def check_close_flushes(entry: SinkEntry, data: CheckData) -> None:
    """Frames sent and then ``close()`` all come out; closing again is harmless."""
    outlet = entry.open(data.model)
    try:
        frames = data.emitted[:16]
        for frame in frames:
            _send(outlet.sink, frame)
        outlet.sink.close()
        _assert_outs(entry, data.model, frames, outlet.receive(len(frames), TIMEOUT_S), f"{entry.name}: after close")
    finally:
        outlet.close()


def check_non_finite_values_go_out(entry: SinkEntry, data: CheckData) -> None:
    """NaN, infinities, a signed zero and subnormals in positions and components, NaN times, no plans: sent
    without an exception or a warning, and they come back as the format carries them."""
    frames = _hostile(data, (*NON_FINITE, *EDGE_VALUES), data.seed + 3)
    _send_and_read(entry, data, frames, f"{entry.name}: non-finite values")


def check_values_past_float32_go_out(entry: SinkEntry, data: CheckData) -> None:
    """Values beyond float32's range (1e39, 1e300) are sent without an exception or a warning, come back as the
    format carries them (clamped, missing, not sent, or saturated) and are counted by reason."""
    frames = _hostile(data, PAST_FLOAT32, data.seed + 4)
    _send_and_read(entry, data, frames, f"{entry.name}: values past float32")


def check_times_indices_and_names_past_the_format_go_out(entry: SinkEntry, data: CheckData) -> None:
    """Times (1e308, NaN, infinities, past float32), indices past int32 and uint32 and, where a sink carries names,
    names and messages past what its format holds (`_past_the_format`) are sent without an exception or a warning,
    come back as the format carries them, and what its fields could not carry is counted by reason."""
    frames = _past_the_format(data, data.seed + 7)
    _send_and_read(entry, data, frames, f"{entry.name}: times, indices and names past the format")


def check_sink_leaves_the_frame_unchanged(entry: SinkEntry, data: CheckData) -> None:
    """Sending leaves the frame's arrays, plans and fields as they were."""
    frames = [*data.emitted[:8], *_hostile(data, NON_FINITE, data.seed + 5), *_past_the_format(data, data.seed + 8)]
    copies = [(f.index, f.time_s, f.positions.copy(), f.components.copy(), list(f.plans), f.extra) for f in frames]
    outlet = entry.open(data.model)
    try:
        for frame, (index, time_s, x, g, plans, extra) in zip(frames, copies, strict=True):
            _send(outlet.sink, frame)
            outlet.receive(1, TIMEOUT_S)
            assert frame.index == index and (frame.time_s == time_s or np.isnan(time_s))
            assert np.array_equal(frame.positions, x, equal_nan=True), "send() changed the frame's positions"
            assert np.array_equal(frame.components, g, equal_nan=True), "send() changed the frame's components"
            assert frame.plans == plans and frame.extra is extra
    finally:
        outlet.close()


def check_what_sources_carry_goes_out(entry: SinkEntry, data: CheckData) -> None:
    """Frames as every registered source of the sink's kind gives them (``Incoming.extra`` included: the packet,
    rotations, clips and bones they carry), from their valid and garbled traffic, go out without an exception or a
    warning and are counted as sent."""
    rng = np.random.default_rng(data.seed + 6)
    components = data.emitted[0].components
    incoming: list[Incoming] = []
    for source_entry in (s for s in SOURCES.values() if s.kind == entry.kind):
        traffic = valid_traffic(source_entry, data)
        wire = Wire(source_entry.build(data.model))
        for k, d in enumerate(traffic.datagrams):
            incoming += [f for g in (*garbled_copies(rng, d, k), *([d] if k % 4 < 2 else [])) for f in wire.feed(g)]
        incoming += wire.source.finish()
    frames = [Emitted(k, f.time_s, f.positions, components, [], k, f.extra) for k, f in enumerate(incoming)]
    outlet = entry.open(data.model)
    try:
        for frame in frames:
            _send(outlet.sink, frame)
            outlet.receive(1, 0.0)  # what has come, without waiting: the frames only need to go out
        _assert_counts(entry, outlet.sink, len(frames))
    finally:
        outlet.close()


SINK_CHECKS: tuple[Callable[[SinkEntry, CheckData], None], ...] = (
    check_frames_decode_back,
    check_counts_under_declared_names,
    check_close_flushes,
    check_non_finite_values_go_out,
    check_values_past_float32_go_out,
    check_times_indices_and_names_past_the_format_go_out,
    check_sink_leaves_the_frame_unchanged,
    check_what_sources_carry_goes_out,
)
