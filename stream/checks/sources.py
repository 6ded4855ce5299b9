"""The checks of a live input (a registered ``stream.transports.SourceEntry``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from stream.checks.common import (
    NOW,
    OTHER,
    SENDER,
    CheckData,
    Wire,
    accounted,
    assert_close,
    assert_declared,
    assert_frames,
    assert_shapes,
    dropped_count,
    garbled_copies,
    valid_traffic,
)
from stream.receive import counts_of
from stream.transports import SourceEntry


def check_source_declares_its_reasons(entry: SourceEntry, data: CheckData) -> None:
    """``reasons`` are distinct names, nothing is counted yet, and the valid datagrams fit the receive buffer with
    a byte to spare (to see an oversized one)."""
    source = entry.build(data.model)
    reasons = source.reasons
    assert isinstance(reasons, tuple) and reasons and all(isinstance(r, str) and r for r in reasons), reasons
    assert len(set(reasons)) == len(reasons), f"a reason declared twice: {reasons}"
    assert isinstance(source.what, str) and source.what
    assert source.ended is False and source.heard is None
    assert counts_of(source) == dict.fromkeys(reasons, 0)
    assert "other_sender" in reasons, "a take follows one sender: another's datagrams are counted as other_sender"
    largest = max(len(d) for d in valid_traffic(entry, data).datagrams)
    assert largest < source.buffer_size, f"a valid datagram of {largest} bytes, a buffer of {source.buffer_size}"


def check_valid_datagrams_give_their_frames(entry: SourceEntry, data: CheckData) -> None:
    """The traffic gives the frames it encodes, to the format's rounding, with no drop (through one reused
    buffer: no frame may be a view of a datagram)."""
    traffic = valid_traffic(entry, data)
    source = entry.build(data.model)
    wire = Wire(source)
    got = [f for d in traffic.datagrams for f in wire.feed(d)] + source.finish()
    assert_frames(got, traffic, f"{entry.name}: valid traffic")
    assert not dropped_count(source), f"valid traffic counted drops: {source.dropped}"
    assert source.ended is False


def check_random_bytes_are_counted(entry: SourceEntry, data: CheckData) -> None:
    """Random datagrams (seeded) in the middle of valid traffic never raise, each yields no frame and counts a
    drop under a declared reason, and the traffic around them gives its frames as without them."""
    rng = np.random.default_rng(data.seed)
    traffic = valid_traffic(entry, data)
    source = entry.build(data.model)
    wire = Wire(source)
    size = source.buffer_size
    sizes = [0, 1, 4, 16, size - 1, size, *rng.integers(0, 64, 150), *rng.integers(0, size + 1, 20)]
    half = len(traffic.datagrams) // 2
    got = [f for d in traffic.datagrams[:half] for f in wire.feed(d)]
    for n in sizes:
        before = dropped_count(source)
        junk = rng.bytes(int(n))
        assert wire.feed(junk) == [], f"{n} random bytes gave a frame"
        assert dropped_count(source) > before, f"{n} random bytes ({junk[:16]!r}...) were not counted"
    assert_declared(source)
    got += [f for d in traffic.datagrams[half:] for f in wire.feed(d)] + source.finish()
    assert_frames(got, traffic, f"{entry.name}: valid traffic around random bytes")


def check_truncated_datagrams_are_counted(entry: SourceEntry, data: CheckData) -> None:
    """Every truncation of a valid datagram (a frame's first and the traffic's last) never raises and yields a
    frame, counts a drop under a declared reason or is held towards a later frame."""
    traffic = valid_traffic(entry, data)
    for d in (traffic.datagrams[0], traffic.datagrams[-1]):
        for n in range(len(d)):
            assert accounted(entry, data.model, d[:n]), (
                f"the first {n} of {len(d)} bytes of a valid datagram ({d[:n][-16:]!r}): no frame, no drop counted, "
                "nothing held"
            )


def check_garbled_datagrams_are_counted(entry: SourceEntry, data: CheckData) -> None:
    """Valid datagrams with bytes changed (seeded, `garble`), fed before the valid one, never raise, count only
    declared reasons and give frames of the model's shape; each, fed alone, is accounted for (a frame, a counted
    drop, or held). Of every four datagrams the third is lost and the fourth lost with its garbled copies, so that
    a garbled datagram is the last before a gap (lost frames are made from the last one taken)."""
    rng = np.random.default_rng(data.seed + 1)
    traffic = valid_traffic(entry, data)
    source = entry.build(data.model)
    wire = Wire(source)
    got = []
    for k, d in enumerate(traffic.datagrams):
        for garbled in garbled_copies(rng, d, k):
            got += wire.feed(garbled)
            assert accounted(entry, data.model, garbled), f"a garbled datagram: {garbled[:64]!r}"
        if k % 4 < 2:
            got += wire.feed(d)
    got += source.finish()
    assert_declared(source)
    assert_shapes(got, data.model)


def check_finish_flushes(entry: SourceEntry, data: CheckData) -> None:
    """``finish()`` hands on what is pending, then nothing: after the whole traffic nothing is; after all but its
    last datagram, the last frame in part for a source that hands on partial frames (`SourceEntry.partial`)."""
    traffic = valid_traffic(entry, data)
    source = entry.build(data.model)
    wire = Wire(source)
    got = [f for d in traffic.datagrams for f in wire.feed(d)] + source.finish()
    assert_frames(got, traffic, f"{entry.name}: the whole traffic and finish()")
    assert source.finish() == [], "a second finish() handed on frames"

    source = entry.build(data.model)
    wire = Wire(source)
    got = [f for d in traffic.datagrams[:-1] for f in wire.feed(d)]
    rest = source.finish()
    before = dataclasses.replace(traffic, frames=traffic.frames[:-1], index=traffic.index[:-1])
    if traffic.times is not None:
        before = dataclasses.replace(before, times=traffic.times[:-1])
    assert_frames(got, before, f"{entry.name}: all but the last datagram")
    if entry.partial:
        assert len(rest) == 1, f"finish() handed on {len(rest)} frames, expected the last one in part"
        (last,) = rest
        assert last.index == traffic.index[-1]
        came = ~np.isnan(last.positions)
        assert came.any() and not came.all(), "the last frame, in part, should have some samples and miss some"
        assert_close(last.positions[came], traffic.frames[-1][came], traffic.atol, traffic.rtol, "the partial frame")
    else:
        assert rest == [], f"finish() handed on {len(rest)} frames from part of a frame"
    assert source.finish() == [], "a second finish() handed on frames"


def check_source_leaves_its_input_unchanged(entry: SourceEntry, data: CheckData) -> None:
    """Valid, truncated and random datagrams, given as read-only views (a write raises) and in a writable buffer
    (compared after each `feed`), are left as they came."""
    rng = np.random.default_rng(data.seed + 2)
    traffic = valid_traffic(entry, data)
    datagrams = [*traffic.datagrams, *(d[: len(d) // 2] for d in traffic.datagrams[:4])]
    datagrams += [rng.bytes(int(n)) for n in rng.integers(0, 256, 16)]
    source = entry.build(data.model)
    for d in datagrams:
        source.feed(memoryview(d), SENDER, NOW)  # read-only: writing into it raises
    wire = Wire(entry.build(data.model))
    for d in datagrams:
        wire.feed(d)


def check_other_senders_change_nothing(entry: SourceEntry, data: CheckData) -> None:
    """The traffic from one sender, with a copy of each datagram from another (and one more before the first, so
    the other is heard first), gives the traffic's frames: a take follows the sender whose frames agree, not the
    first datagram, and each of the other's datagrams is counted once, as ``other_sender``."""
    traffic = valid_traffic(entry, data)
    source = entry.build(data.model)
    wire = Wire(source)
    got = wire.feed(traffic.datagrams[0], OTHER)
    for d in traffic.datagrams:
        got += wire.feed(d)
        got += wire.feed(d, OTHER)
    got += source.finish()
    assert_frames(got, traffic, f"{entry.name}: valid traffic beside another sender's copy")
    assert source.dropped == {"other_sender": len(traffic.datagrams) + 1}, source.dropped


SOURCE_CHECKS: tuple[Callable[[SourceEntry, CheckData], None], ...] = (
    check_source_declares_its_reasons,
    check_valid_datagrams_give_their_frames,
    check_other_senders_change_nothing,
    check_random_bytes_are_counted,
    check_truncated_datagrams_are_counted,
    check_garbled_datagrams_are_counted,
    check_finish_flushes,
    check_source_leaves_its_input_unchanged,
)
