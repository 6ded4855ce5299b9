"""One check suite over every live input and output (STYLE 16), as river's ``utils.estimator_checks`` over every
estimator: `yield_checks(entry)` gives the checks of a source or sink registered in ``stream.transports``, each
called as ``check(entry, data)`` with a `CheckData` of the entry's kind (`check_data`).

Sources: what they declare (``reasons``, ``what``, ``buffer_size``); valid traffic, by the format's own encoder,
gives the frames it encodes (to the format's rounding) and counts no drop, through one reused receive buffer as
``stream.receive.receive`` has it (a source that keeps a view of a datagram sees the next overwrite it); random
bytes, every truncation of a valid datagram and garbled ones never raise, and each is accounted for: it yields a
frame, counts a drop under a declared reason, or is held towards a later frame (what `SourceEntry.complete` and
``finish()`` then give differs from what they give a fresh source); ``finish()`` hands on what is pending; the
datagram given is never changed. The counts are the source's own, per message (``stream.receive.counts_of``): one
datagram may count several drops.

Sinks: the frames a processor emitted on a take (plans included) decode back from the wire to what the format
carries of them (`stream.transports.Expected`); NaN, infinities and values past float32 go out without an exception
or a warning; ``close()`` leaves nothing behind; the frame's arrays are not changed; the counts are reported under
the declared names, every frame sent and nothing lost; the frames every registered source of the sink's kind gives
(with what they carry: packets, rotations, clips, bones) go out, from valid and garbled traffic alike. Every wait
is on a socket or descriptor with a timeout.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, overload

import numpy as np

from offline.model import Model
from stream.commands import default_lookahead
from stream.driver import Driver
from stream.readback import Out
from stream.receive import Emitted, Incoming, Source, counts_of
from stream.transports import FLOAT32_MAX, SOURCES, Expected, SinkEntry, SourceEntry, Traffic

NOW = 1000.0  # the arrival time of the first datagram fed (time.monotonic seconds)
TRAFFIC_FRAMES = 24  # frames of valid traffic a check sends
SINK_FRAMES = 48  # emitted frames a sink check sends, around the first plan
TIMEOUT_S = 2.0  # the longest wait for what a sink sent
NON_FINITE = (np.nan, np.inf, -np.inf)
EDGE_VALUES = (-0.0, 1e-45, 1e-320, 3.4e38)  # a signed zero, subnormals (float32, float64), near float32's largest
PAST_FLOAT32 = (1e39, -1e39, 1e300, 1.5 * FLOAT32_MAX)


@dataclass(frozen=True)
class CheckData:
    """What the checks of one kind run on.

    Attributes
    ----------
    model : Model
        A model of the kind (points or weights).
    frames : (T, N, 3) float64
        A take of that kind, for the sources' traffic.
    emitted : list[Emitted]
        What a driver emitted on it at the default lookahead, a window around the first plan: the sinks' frames.
    seed : int
        For every random choice of the checks.
    """

    model: Model
    frames: np.ndarray
    emitted: list[Emitted]
    seed: int = 0


class _Collector:
    def __init__(self) -> None:
        self.frames: list[Emitted] = []

    def send(self, frame: Emitted) -> None:
        self.frames.append(frame)


def check_data(model: Model, frames: np.ndarray, seed: int = 0) -> CheckData:
    """`CheckData` of `model` and a take's `frames` (T, N, 3): runs a driver over them for the emitted frames."""
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim != 3 or frames.shape[1:] != (model.points, 3):
        raise ValueError(f"frames must have shape (T, {model.points}, 3), got {frames.shape}")
    collector = _Collector()
    driver = Driver(model, default_lookahead(model.fps, model.settings.filter.reach), [collector], keep_plans=False)
    for k, x in enumerate(frames):
        driver.push(k, k / model.fps, x)
    driver.close()
    planned = [k for k, f in enumerate(collector.frames) if f.plans]
    start = max(0, planned[0] - SINK_FRAMES // 2) if planned else 0
    return CheckData(model, frames, collector.frames[start : start + SINK_FRAMES], seed)


# ------------------------------------------------------------------------------------------------- helpers


def _close(actual: np.ndarray, expected: np.ndarray, atol: np.ndarray | float, rtol: float) -> np.ndarray:
    """Where `actual` is `expected` to within ``atol + rtol * |expected|``: NaN as NaN, an infinity as itself."""
    same = (actual == expected) | (np.isnan(actual) & np.isnan(expected))
    with np.errstate(invalid="ignore"):
        near = np.abs(actual - expected) <= atol + rtol * np.abs(expected)
    return same | (near & np.isfinite(expected))


def _assert_close(actual, expected, atol, rtol, what: str) -> None:
    actual, expected = np.asarray(actual, dtype=np.float64), np.asarray(expected, dtype=np.float64)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape}, expected {expected.shape}"
    bad = np.flatnonzero(~_close(actual, expected, atol, rtol))
    assert not bad.size, (
        f"{what}: {bad.size} of {actual.size} values differ, first at {bad[:5].tolist()}: "
        f"{actual.flat[bad[:5]].tolist()}, expected {expected.flat[bad[:5]].tolist()}"
    )


class _Wire:
    """One receive buffer for every datagram, as `stream.receive.receive` has it; checks that `feed` leaves the
    datagram it was given as it was."""

    def __init__(self, source: Source):
        self.source = source
        self.buffer = bytearray(source.buffer_size)
        self.view = memoryview(self.buffer)
        self.now = NOW

    def feed(self, data: bytes) -> list[Incoming]:
        size = len(data)
        assert size <= len(self.buffer), f"a datagram of {size} bytes, the source's buffer holds {len(self.buffer)}"
        self.buffer[:size] = data
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a warning per hostile datagram is a line on the show's console
            out = self.source.feed(self.view[:size], self.now)
        assert bytes(self.buffer[:size]) == data, "feed() changed the datagram it was given"
        self.now += 1 / 60
        return out


def _dropped(source: Source) -> int:
    return sum(source.dropped.values())


def _assert_declared(source: Source) -> None:
    extra = sorted(set(source.dropped) - set(source.reasons))
    assert not extra, f"drops counted under undeclared reasons {extra} (declared: {source.reasons})"
    assert list(counts_of(source)) == list(source.reasons)


def _traffic(entry: SourceEntry, data: CheckData) -> Traffic:
    return entry.traffic(data.model, data.frames[:TRAFFIC_FRAMES])


def _assert_frames(got: list[Incoming], traffic: Traffic, what: str) -> None:
    assert [f.index for f in got] == traffic.index.tolist(), f"{what}: frame indices"
    positions = np.array([f.positions for f in got], dtype=np.float64).reshape((len(got), *traffic.frames.shape[1:]))
    _assert_close(positions, traffic.frames, traffic.atol, traffic.rtol, f"{what}: frames")
    if traffic.times is not None:
        _assert_close([f.time_s for f in got], traffic.times, 1e-12, 1e-12, f"{what}: times")


def _same_frames(a: list[Incoming], b: list[Incoming]) -> bool:
    return len(a) == len(b) and all(
        f.index == g.index
        and f.positions.shape == g.positions.shape
        and bool(_close(f.positions, g.positions, 0.0, 0.0).all())
        and repr(f.extra) == repr(g.extra)
        for f, g in zip(a, b, strict=True)
    )


def _drain(entry: SourceEntry, model: Model, source: Source) -> list[Incoming]:
    wire = _Wire(source)
    out = [f for d in (entry.complete(model) if entry.complete else []) for f in wire.feed(d)]
    return out + source.finish()


def _accounted(entry: SourceEntry, model: Model, data: bytes) -> bool:
    """Whether `data` fed to a fresh source yields a frame, counts a drop, or is held towards a later frame."""
    source = entry.build(model)
    if _Wire(source).feed(data) or _dropped(source):
        _assert_declared(source)
        return True
    return not _same_frames(_drain(entry, model, source), _drain(entry, model, entry.build(model)))


def _assert_shapes(frames: list[Incoming], model: Model) -> None:
    for f in frames:
        assert isinstance(f.index, int) and f.index >= 0, f"frame index {f.index!r}"
        assert f.positions.shape == (model.points, 3) and f.positions.dtype == np.float64, f.positions.shape


# ------------------------------------------------------------------------------------------------- sources


def check_source_declares_its_reasons(entry: SourceEntry, data: CheckData) -> None:
    """``reasons`` are distinct names, nothing is counted yet, and the valid datagrams fit the receive buffer with
    a byte to spare (to see an oversized one)."""
    source = entry.build(data.model)
    reasons = source.reasons
    assert isinstance(reasons, tuple) and reasons and all(isinstance(r, str) and r for r in reasons), reasons
    assert len(set(reasons)) == len(reasons), f"a reason declared twice: {reasons}"
    assert isinstance(source.what, str) and source.what
    assert source.ended is False
    assert counts_of(source) == dict.fromkeys(reasons, 0)
    largest = max(len(d) for d in _traffic(entry, data).datagrams)
    assert largest < source.buffer_size, f"a valid datagram of {largest} bytes, a buffer of {source.buffer_size}"


def check_valid_datagrams_give_their_frames(entry: SourceEntry, data: CheckData) -> None:
    """The traffic gives the frames it encodes, to the format's rounding, with no drop (through one reused
    buffer: no frame may be a view of a datagram)."""
    traffic = _traffic(entry, data)
    source = entry.build(data.model)
    wire = _Wire(source)
    got = [f for d in traffic.datagrams for f in wire.feed(d)] + source.finish()
    _assert_frames(got, traffic, f"{entry.name}: valid traffic")
    assert not _dropped(source), f"valid traffic counted drops: {source.dropped}"
    assert source.ended is False


def check_random_bytes_are_counted(entry: SourceEntry, data: CheckData) -> None:
    """Random datagrams (seeded) in the middle of valid traffic never raise, each yields no frame and counts a
    drop under a declared reason, and the traffic around them gives its frames as without them."""
    rng = np.random.default_rng(data.seed)
    traffic = _traffic(entry, data)
    source = entry.build(data.model)
    wire = _Wire(source)
    size = source.buffer_size
    sizes = [0, 1, 4, 16, size - 1, size, *rng.integers(0, 64, 150), *rng.integers(0, size + 1, 20)]
    half = len(traffic.datagrams) // 2
    got = [f for d in traffic.datagrams[:half] for f in wire.feed(d)]
    for n in sizes:
        before = _dropped(source)
        junk = rng.bytes(int(n))
        assert wire.feed(junk) == [], f"{n} random bytes gave a frame"
        assert _dropped(source) > before, f"{n} random bytes ({junk[:16]!r}...) were not counted"
    _assert_declared(source)
    got += [f for d in traffic.datagrams[half:] for f in wire.feed(d)] + source.finish()
    _assert_frames(got, traffic, f"{entry.name}: valid traffic around random bytes")


def check_truncated_datagrams_are_counted(entry: SourceEntry, data: CheckData) -> None:
    """Every truncation of a valid datagram (a frame's first and the traffic's last) never raises and yields a
    frame, counts a drop under a declared reason or is held towards a later frame."""
    traffic = _traffic(entry, data)
    for d in (traffic.datagrams[0], traffic.datagrams[-1]):
        for n in range(len(d)):
            assert _accounted(entry, data.model, d[:n]), (
                f"the first {n} of {len(d)} bytes of a valid datagram ({d[:n][-16:]!r}): no frame, no drop counted, "
                "nothing held"
            )


GARBLE_BYTES = (b"\x00", b"\x7f", b"\x80", b"\xff")
GARBLE_WORDS = (b"\x7f\xc0\x00\x00", b"\x7f\x80\x00\x00", b"\x00\x00\x00\x00", b"\xff\xff\xff\xff")  # NaN, inf, 0, -1


def _garbled(rng: np.random.Generator, d: bytes, variant: int) -> bytes:
    """`d` with a bit flipped (variant 0), a byte set to one of `GARBLE_BYTES` (1-4), four bytes to one of
    `GARBLE_WORDS` (5-8: a float32 NaN or infinity, an int32 0 or -1), or its tail random (9)."""
    bad = bytearray(d)
    at = int(rng.integers(len(d)))
    if variant == 0:
        bad[at] ^= 1 << int(rng.integers(8))
    elif variant < 5:
        bad[at : at + 1] = GARBLE_BYTES[variant - 1]
    elif variant < 9:
        at = min(at, max(0, len(d) - 4))
        bad[at : at + 4] = GARBLE_WORDS[variant - 5]
    else:
        bad[at:] = rng.bytes(len(d) - at)
    return bytes(bad[: len(d)])


def _garbled_copies(rng: np.random.Generator, d: bytes, k: int) -> list[bytes]:
    """The garbled copies of the `k`-th datagram `d` that `check_garbled_datagrams_are_counted` feeds: one of each
    variant, none for every fourth datagram (lost with them)."""
    return [] if k % 4 == 3 else [_garbled(rng, d, variant) for variant in range(10)]


def check_garbled_datagrams_are_counted(entry: SourceEntry, data: CheckData) -> None:
    """Valid datagrams with bytes changed (seeded, `_garbled`), fed before the valid one, never raise, count only
    declared reasons and give frames of the model's shape; each, fed alone, is accounted for (a frame, a counted
    drop, or held). Of every four datagrams the third is lost and the fourth lost with its garbled copies, so that
    a garbled datagram is the last before a gap (lost frames are made from the last one taken)."""
    rng = np.random.default_rng(data.seed + 1)
    traffic = _traffic(entry, data)
    source = entry.build(data.model)
    wire = _Wire(source)
    got = []
    for k, d in enumerate(traffic.datagrams):
        for garbled in _garbled_copies(rng, d, k):
            got += wire.feed(garbled)
            assert _accounted(entry, data.model, garbled), f"a garbled datagram: {garbled[:64]!r}"
        if k % 4 < 2:
            got += wire.feed(d)
    got += source.finish()
    _assert_declared(source)
    _assert_shapes(got, data.model)


def check_finish_flushes(entry: SourceEntry, data: CheckData) -> None:
    """``finish()`` hands on what is pending, then nothing: after the whole traffic nothing is; after all but its
    last datagram, the last frame in part for a source that hands on partial frames (`SourceEntry.partial`)."""
    traffic = _traffic(entry, data)
    source = entry.build(data.model)
    wire = _Wire(source)
    got = [f for d in traffic.datagrams for f in wire.feed(d)] + source.finish()
    _assert_frames(got, traffic, f"{entry.name}: the whole traffic and finish()")
    assert source.finish() == [], "a second finish() handed on frames"

    source = entry.build(data.model)
    wire = _Wire(source)
    got = [f for d in traffic.datagrams[:-1] for f in wire.feed(d)]
    rest = source.finish()
    before = dataclasses.replace(traffic, frames=traffic.frames[:-1], index=traffic.index[:-1])
    if traffic.times is not None:
        before = dataclasses.replace(before, times=traffic.times[:-1])
    _assert_frames(got, before, f"{entry.name}: all but the last datagram")
    if entry.partial:
        assert len(rest) == 1, f"finish() handed on {len(rest)} frames, expected the last one in part"
        (last,) = rest
        assert last.index == traffic.index[-1]
        came = ~np.isnan(last.positions)
        assert came.any() and not came.all(), "the last frame, in part, should have some samples and miss some"
        _assert_close(last.positions[came], traffic.frames[-1][came], traffic.atol, traffic.rtol, "the partial frame")
    else:
        assert rest == [], f"finish() handed on {len(rest)} frames from part of a frame"
    assert source.finish() == [], "a second finish() handed on frames"


def check_source_leaves_its_input_unchanged(entry: SourceEntry, data: CheckData) -> None:
    """Valid, truncated and random datagrams, given as read-only views (a write raises) and in a writable buffer
    (compared after each `feed`), are left as they came."""
    rng = np.random.default_rng(data.seed + 2)
    traffic = _traffic(entry, data)
    datagrams = [*traffic.datagrams, *(d[: len(d) // 2] for d in traffic.datagrams[:4])]
    datagrams += [rng.bytes(int(n)) for n in rng.integers(0, 256, 16)]
    source = entry.build(data.model)
    for d in datagrams:
        source.feed(memoryview(d), NOW)  # read-only: writing into it raises
    wire = _Wire(entry.build(data.model))
    for d in datagrams:
        wire.feed(d)


SOURCE_CHECKS: tuple[Callable[[SourceEntry, CheckData], None], ...] = (
    check_source_declares_its_reasons,
    check_valid_datagrams_give_their_frames,
    check_random_bytes_are_counted,
    check_truncated_datagrams_are_counted,
    check_garbled_datagrams_are_counted,
    check_finish_flushes,
    check_source_leaves_its_input_unchanged,
)


# ------------------------------------------------------------------------------------------------- sinks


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


def _assert_outs(entry: SinkEntry, model: Model, frames: list[Emitted], outs: list[Out], what: str) -> None:
    assert len(outs) == len(frames), f"{what}: {len(outs)} of {len(frames)} frames came back"
    for frame, out in zip(frames, outs, strict=True):
        where = f"{what}, frame {frame.index}"
        assert out.index is None or out.index == frame.index, f"{where}: came back as frame {out.index}"
        expected: Expected = entry.expect(model, frame)
        _assert_close(out.values, expected.values, expected.atol, expected.rtol, where)
        if out.time_s is not None and expected.time_s is not None:
            _assert_close(out.time_s, expected.time_s, 0.0, 0.0, f"{where}: time")
        if out.plans is not None:
            assert out.plans == len(frame.plans), f"{where}: {out.plans} plans, {len(frame.plans)} made"


def _assert_counts(entry: SinkEntry, sink: Any, sent: int) -> None:
    counts = entry.counts(sink)
    assert set(counts) == set(entry.count_names), f"counts {sorted(counts)}, declared {sorted(entry.count_names)}"
    assert all(isinstance(v, int) and v >= 0 for v in counts.values()), counts
    if entry.sent is not None:
        assert counts[entry.sent] == sent, f"{counts[entry.sent]} sent of {sent}: {counts}"
    assert not any(counts[k] for k in entry.lost), f"losses on a wire that took everything: {counts}"


def _send_and_read(entry: SinkEntry, data: CheckData, frames: list[Emitted], what: str) -> None:
    outlet = entry.open(data.model)
    try:
        outs = []
        for k, frame in enumerate(frames):
            _send(outlet.sink, frame)
            if k % 16 == 0:  # as the receive loop does once a second
                outlet.sink.stats(k + 1, k, {"unparsable": k, "bad_value": 1})
            outs += outlet.receive(1, TIMEOUT_S)
        _assert_outs(entry, data.model, frames, outs, what)
        _assert_counts(entry, outlet.sink, len(frames))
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
    """Values beyond float32's range (1e39, 1e300) are sent without an exception or a warning, and come back as
    the format carries them (infinite, not sent, or saturated)."""
    frames = _hostile(data, PAST_FLOAT32, data.seed + 4)
    _send_and_read(entry, data, frames, f"{entry.name}: values past float32")


def check_sink_leaves_the_frame_unchanged(entry: SinkEntry, data: CheckData) -> None:
    """Sending leaves the frame's arrays, plans and fields as they were."""
    frames = [*data.emitted[:8], *_hostile(data, NON_FINITE, data.seed + 5)]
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
        traffic = _traffic(source_entry, data)
        wire = _Wire(source_entry.build(data.model))
        for k, d in enumerate(traffic.datagrams):
            incoming += [f for g in (*_garbled_copies(rng, d, k), *([d] if k % 4 < 2 else [])) for f in wire.feed(g)]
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
    check_sink_leaves_the_frame_unchanged,
    check_what_sources_carry_goes_out,
)


@overload
def yield_checks(entry: SourceEntry) -> Iterator[Callable[[SourceEntry, CheckData], None]]: ...
@overload
def yield_checks(entry: SinkEntry) -> Iterator[Callable[[SinkEntry, CheckData], None]]: ...
def yield_checks(entry: SourceEntry | SinkEntry) -> Iterator[Callable[[Any, CheckData], None]]:
    """The checks of a registered source or sink (``stream.transports.SOURCES``, ``SINKS``), each to be called as
    ``check(entry, data)`` with a `CheckData` of ``entry.kind``."""
    if isinstance(entry, SourceEntry):
        yield from SOURCE_CHECKS
    elif isinstance(entry, SinkEntry):
        yield from SINK_CHECKS
    else:
        raise TypeError(f"a SourceEntry or SinkEntry of stream.transports, got {type(entry).__name__}")
