"""What the checks share: the data they run on (`CheckData`, `check_data`), comparing values as a format carries
them, one receive buffer for a source's datagrams (`Wire`), the accounting of a datagram, garbled datagrams."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from offline.model import Model
from stream.commands import default_lookahead
from stream.driver import Driver
from stream.limits import FLOAT32_MAX
from stream.receive import Emitted, Incoming, Source, counts_of
from stream.transports import SourceEntry, Traffic

NOW = 1000.0  # the arrival time of the first datagram fed (time.monotonic seconds)
SENDER = ("127.0.0.1", 50000)  # who sends the traffic (the address recvfrom gives)
OTHER = ("127.0.0.1", 50001)  # another sender on the same port
TRAFFIC_FRAMES = 24  # frames of valid traffic a check sends
SINK_FRAMES = 48  # emitted frames a sink check sends, around the first plan
TIMEOUT_S = 2.0  # the longest wait for what a sink sent
NON_FINITE = (np.nan, np.inf, -np.inf)
EDGE_VALUES = (-0.0, 1e-45, 1e-320, 3.4e38)  # a signed zero, subnormals (float32, float64), near float32's largest
PAST_FLOAT32 = (1e39, -1e39, 1e300, 1.5 * FLOAT32_MAX)
# Times and indices past what a format's fields hold (float32, float64, int32, uint32), one per hostile frame.
PAST_TIMES = (1e308, np.nan, -np.inf, np.inf, 1e39, -3.5e38, 3.4e38, -0.0)
PAST_INDICES = (2**31 - 2, 2**31 - 1, 2**31, 2**31 + 1, 2**32 - 1, 2**32, 2**32 + 5, 2**40)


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


def values_close(actual: np.ndarray, expected: np.ndarray, atol: np.ndarray | float, rtol: float) -> np.ndarray:
    """Where `actual` is `expected` to within ``atol + rtol * |expected|``: NaN as NaN, an infinity as itself."""
    same = (actual == expected) | (np.isnan(actual) & np.isnan(expected))
    with np.errstate(invalid="ignore"):
        near = np.abs(actual - expected) <= atol + rtol * np.abs(expected)
    return same | (near & np.isfinite(expected))


def assert_close(actual, expected, atol, rtol, what: str) -> None:
    actual, expected = np.asarray(actual, dtype=np.float64), np.asarray(expected, dtype=np.float64)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape}, expected {expected.shape}"
    bad = np.flatnonzero(~values_close(actual, expected, atol, rtol))
    assert not bad.size, (
        f"{what}: {bad.size} of {actual.size} values differ, first at {bad[:5].tolist()}: "
        f"{actual.flat[bad[:5]].tolist()}, expected {expected.flat[bad[:5]].tolist()}"
    )


class Wire:
    """One receive buffer for every datagram, as `stream.receive.receive` has it; checks that `feed` leaves the
    datagram it was given as it was. Each datagram comes from `SENDER` unless told, 1/60 s after the one before."""

    def __init__(self, source: Source):
        self.source = source
        self.buffer = bytearray(source.buffer_size)
        self.view = memoryview(self.buffer)
        self.now = NOW

    def feed(self, data: bytes, sender: tuple[str, int] = SENDER) -> list[Incoming]:
        size = len(data)
        assert size <= len(self.buffer), f"a datagram of {size} bytes, the source's buffer holds {len(self.buffer)}"
        self.buffer[:size] = data
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a warning per hostile datagram is a line on the show's console
            out = self.source.feed(self.view[:size], sender, self.now)
        assert bytes(self.buffer[:size]) == data, "feed() changed the datagram it was given"
        self.now += 1 / 60
        return out


def dropped_count(source: Source) -> int:
    return sum(source.dropped.values())


def assert_declared(source: Source) -> None:
    extra = sorted(set(source.dropped) - set(source.reasons))
    assert not extra, f"drops counted under undeclared reasons {extra} (declared: {source.reasons})"
    assert list(counts_of(source)) == list(source.reasons)


def valid_traffic(entry: SourceEntry, data: CheckData) -> Traffic:
    return entry.traffic(data.model, data.frames[:TRAFFIC_FRAMES])


def assert_frames(got: list[Incoming], traffic: Traffic, what: str) -> None:
    assert [f.index for f in got] == traffic.index.tolist(), f"{what}: frame indices"
    positions = np.array([f.positions for f in got], dtype=np.float64).reshape((len(got), *traffic.frames.shape[1:]))
    assert_close(positions, traffic.frames, traffic.atol, traffic.rtol, f"{what}: frames")
    if traffic.times is not None:
        assert_close([f.time_s for f in got], traffic.times, 1e-12, 1e-12, f"{what}: times")


def same_frames(a: list[Incoming], b: list[Incoming]) -> bool:
    return len(a) == len(b) and all(
        f.index == g.index
        and f.positions.shape == g.positions.shape
        and bool(values_close(f.positions, g.positions, 0.0, 0.0).all())
        and repr(f.extra) == repr(g.extra)
        for f, g in zip(a, b, strict=True)
    )


def drain(entry: SourceEntry, model: Model, source: Source) -> list[Incoming]:
    wire = Wire(source)
    out = [f for d in (entry.complete(model) if entry.complete else []) for f in wire.feed(d)]
    return out + source.finish()


def accounted(entry: SourceEntry, model: Model, data: bytes) -> bool:
    """Whether `data` fed to a fresh source yields a frame, counts a drop, or is held towards a later frame."""
    source = entry.build(model)
    if Wire(source).feed(data) or dropped_count(source):
        assert_declared(source)
        return True
    return not same_frames(drain(entry, model, source), drain(entry, model, entry.build(model)))


def assert_shapes(frames: list[Incoming], model: Model) -> None:
    for f in frames:
        assert isinstance(f.index, int) and f.index >= 0, f"frame index {f.index!r}"
        assert f.positions.shape == (model.points, 3) and f.positions.dtype == np.float64, f.positions.shape


GARBLE_BYTES = (b"\x00", b"\x7f", b"\x80", b"\xff")
GARBLE_WORDS = (b"\x7f\xc0\x00\x00", b"\x7f\x80\x00\x00", b"\x00\x00\x00\x00", b"\xff\xff\xff\xff")  # NaN, inf, 0, -1


def garble(rng: np.random.Generator, d: bytes, variant: int) -> bytes:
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


def garbled_copies(rng: np.random.Generator, d: bytes, k: int) -> list[bytes]:
    """The garbled copies of the `k`-th datagram `d` that `check_garbled_datagrams_are_counted` feeds: one of each
    variant, none for every fourth datagram (lost with them)."""
    return [] if k % 4 == 3 else [garble(rng, d, variant) for variant in range(10)]
