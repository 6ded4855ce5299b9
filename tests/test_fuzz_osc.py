"""Tests of ``tools.fuzz_osc``'s pure parts: each kind of hostile datagram has the intended shape, under the UDP
limit, the same for the same seed; the schedule keeps its episodes apart; the drop ledger's arithmetic. No
network (one loopback socket is bound, never sent to)."""

from __future__ import annotations

import json
import os
import socket
import struct
import sys
from collections import Counter

import numpy as np
import pytest
from pythonosc import osc_packet

from tools import fuzz_osc as fz

POINTS = 41
LAYOUT = ((0, 13), (13, 13), (26, 13), (39, 2))


def _ctx(index: int = 40, mid: bool = False, position: int = 0) -> object:
    positions = np.random.default_rng(3).normal(0.0, 5.0, (POINTS, 3)).astype(np.float32)
    previous = tuple(fz.encode_frame_raw(index - 1, (index - 1) / 60, positions, 256))
    return fz.Context(index, POINTS, positions, index / 60, previous, LAYOUT, mid, position)


def _make(kind, seed: int = 0, count: int = 40) -> list:
    rng = fz.kind_rng(seed, kind.name)
    return [kind.make(rng, _ctx(mid=kind.mid_frame, position=i)) for i in range(count)]


def _unpack_bundle(data: bytes) -> list[bytes]:
    """A bundle's elements, read here (not by python-osc)."""
    assert data[:8] == b"#bundle\0"
    pos, out = 16, []
    while pos < len(data):
        (size,) = struct.unpack(">i", data[pos : pos + 4])
        out.append(data[pos + 4 : pos + 4 + size])
        pos += 4 + size
    return out


def _address(message: bytes) -> bytes:
    return message[: message.index(b"\0")]


def _valid_frame_params(params: list) -> bool:
    """A ``/face/frame`` argument list of the README's types."""
    return (
        len(params) == 6
        and isinstance(params[1], float)
        and isinstance(params[5], bytes)
        and all(isinstance(params[i], int) and not isinstance(params[i], bool) for i in (0, 2, 3, 4))
    )


def _possible_chunk(chunk: int, chunks: int, first: int, count: int) -> bool:
    """A chunk header a sender could mean for a face of ``POINTS`` points."""
    return (
        1 <= chunks <= POINTS
        and 0 <= chunk < chunks
        and first >= 0
        and count >= 1
        and first + count <= POINTS
        and (chunks > 1 or count == POINTS)
    )


def _raw_args(message: bytes) -> list[tuple[str, bytes]]:
    """Each argument's tag and bytes, read here."""
    pos = len(fz.osc_string(_address(message)))
    tags = message[pos : message.index(b"\0", pos)].decode()
    pos += len(fz.osc_string(tags.encode()))
    out = []
    for tag in tags[1:]:
        if tag in "if":
            size = 4
        elif tag in "dh":
            size = 8
        elif tag == "s":
            size = len(fz.osc_string(message[pos : message.index(b"\0", pos)]))
        elif tag == "b":
            size = 4 + len(fz.osc_blob(b"\0" * struct.unpack(">i", message[pos : pos + 4])[0])) - 4
        else:
            continue
        out.append((tag, message[pos : pos + size]))
        pos += size
    return out


@pytest.mark.parametrize("kind", fz.KINDS, ids=fz.KIND_NAMES)
def test_every_kind_makes_datagrams_under_the_udp_limit_the_same_for_a_seed(kind):
    first = _make(kind)
    again = _make(kind)
    assert [h.data for h in first] == [h.data for h in again]
    for h in first:
        assert isinstance(h.data, bytes) and len(h.data) <= fz.MAX_UDP
        assert h.reasons is None or set(h.reasons) <= set(fz.DROP_REASONS)
        assert 1 <= h.low <= h.high
        assert h.variant
    if kind.name not in ("negative_size_bundle", "star_pattern", "big_bundle", "repeated_index"):
        other = _make(kind, seed=1)
        assert [h.data for h in other] != [h.data for h in first]


def test_the_stand_in_encoder_is_the_projects_byte_for_byte():
    from stream.osc.wire import FRAME_IN, encode_end, encode_frame

    positions = np.random.default_rng(0).normal(0.0, 3.0, (POINTS, 3))
    for max_datagram in (256, 8192):
        assert fz.encode_frame_raw(7, 0.25, positions, max_datagram) == encode_frame(
            FRAME_IN, 7, 0.25, positions, max_datagram
        )
    assert fz.encode_end_raw() == encode_end()
    encode, _end, reasons, where = fz.project_codec()
    assert encode(7, 0.25, positions, 256) == fz.encode_frame_raw(7, 0.25, positions, 256)
    assert "unparsable" in reasons and where


def test_negative_size_bundle_has_minus_4_at_offset_16():
    for h in _make(fz.KINDS[fz.KIND_NAMES.index("negative_size_bundle")], count=10):
        assert len(h.data) == 28
        assert h.data[:8] == b"#bundle\0"
        assert struct.unpack(">i", h.data[16:20]) == (-4,)


def test_nested_bundle_is_1000_deep_around_one_message():
    (h,) = _make(fz.KINDS[fz.KIND_NAMES.index("nested_bundle")], count=1)
    data, depth = h.data, 0
    while data.startswith(b"#bundle\0"):
        (element,) = _unpack_bundle(data)
        data, depth = element, depth + 1
    assert depth == 1000
    assert data.startswith(b"/") and len(h.data) == 1000 * 20 + len(data)


def test_star_pattern_is_a_300_byte_address_of_stars():
    for h in _make(fz.KINDS[fz.KIND_NAMES.index("star_pattern")], count=10):
        message = _unpack_bundle(h.data)[0] if h.data.startswith(b"#") else h.data
        address = _address(message)
        assert len(address) == 300 and address == b"/" + b"*" * 299
        assert message[len(fz.osc_string(address)) :] == b",\0\0\0"


@pytest.mark.filterwarnings("ignore::FutureWarning")  # re's, on python-osc's translation of "[[": "nested set"
def test_bracket_patterns_match_nothing_and_wildcards_match_the_face():
    """As python-osc's dispatcher expands them (these are quick for it; the stars are not)."""
    from pythonosc.dispatcher import Dispatcher

    dispatcher = Dispatcher()
    dispatcher.map("/face/frame", print)
    dispatcher.map("/face/end", print)
    for h in _make(fz.KINDS[fz.KIND_NAMES.index("bracket_pattern")], count=40):
        message = _unpack_bundle(h.data)[0] if h.data.startswith(b"#") else h.data
        address = _address(message)
        assert b"[" in address or b"{" in address
        assert list(dispatcher.handlers_for_address(address.decode())) == []
    addresses = set()
    for h in _make(fz.KINDS[fz.KIND_NAMES.index("wildcard_face")], count=40):
        message = _unpack_bundle(h.data)[0] if h.data.startswith(b"#") else h.data
        address = _address(message)
        addresses.add(address)
        assert list(dispatcher.handlers_for_address(address.decode()))
    assert b"/face/*" in addresses


def test_non_utf8_addresses_and_strings_do_not_decode():
    for h in _make(fz.KINDS[fz.KIND_NAMES.index("non_utf8_address")], count=20):
        message = _unpack_bundle(h.data)[0] if h.data.startswith(b"#") else h.data
        with pytest.raises(UnicodeDecodeError):
            _address(message).decode("utf-8")
    for h in _make(fz.KINDS[fz.KIND_NAMES.index("non_utf8_string")], count=20):
        message = _unpack_bundle(h.data)[0] if h.data.startswith(b"#") else h.data
        _address(message).decode("utf-8")
        (string,) = [data for tag, data in _raw_args(message) if tag == "s"]
        with pytest.raises(UnicodeDecodeError):
            string.rstrip(b"\0").decode("utf-8")


def test_64k_datagrams_and_the_big_bundle_fill_a_datagram():
    for name in ("datagram_64k", "address_64k"):
        sizes = [len(h.data) for h in _make(fz.KINDS[fz.KIND_NAMES.index(name)], count=30)]
        assert 64_000 <= min(sizes) and max(sizes) <= fz.MAX_UDP
    address = _make(fz.KINDS[fz.KIND_NAMES.index("address_64k")], count=1)[0].data
    message = _unpack_bundle(address)[0] if address.startswith(b"#") else address
    assert len(_address(message)) > 64_000
    (h,) = _make(fz.KINDS[fz.KIND_NAMES.index("big_bundle")], count=1)
    elements = _unpack_bundle(h.data)
    assert len(elements) == 5457 == h.high and len(h.data) <= fz.MAX_UDP
    assert all(len(e) == 8 and e.startswith(b"/") for e in elements)


def test_truncated_datagrams_are_never_whole_and_python_osc_refuses_them():
    whole = {"truncated_message": (12,), "truncated_bundle": (16, 32)}  # a message without arguments, an empty bundle
    for name, never in whole.items():
        for h in _make(fz.KINDS[fz.KIND_NAMES.index(name)], count=200):
            assert 0 < len(h.data) and len(h.data) not in never
            with pytest.raises(osc_packet.ParseError):
                osc_packet.OscPacket(h.data)


def test_frame_like_kinds_are_not_good_frames_for_the_next_index():
    """Wrong and unknown type tags, absurd chunk headers: none is a well-formed whole next frame as python-osc
    and the README read it (some unknown-tag ones are, to python-osc: that is their point)."""
    lenient = Counter()
    for name in ("wrong_type_tags", "unknown_type_tags", "absurd_chunks"):
        for h in _make(fz.KINDS[fz.KIND_NAMES.index(name)], count=60):
            try:
                messages = [m.message for m in osc_packet.OscPacket(h.data).messages]
            except osc_packet.ParseError:
                continue
            (m,) = messages
            params = m.params
            if name == "absurd_chunks":
                _index, _t, chunk, chunks, first, blob = params
                assert not _possible_chunk(chunk, chunks, first, len(blob) // 12), h.variant
            elif _valid_frame_params(params):
                lenient[name] += 1
    assert lenient["wrong_type_tags"] == 0 and lenient["unknown_type_tags"] > 0


def test_index_kinds_point_where_they_should():
    ctx = _ctx()
    for name, check in (
        ("old_index", lambda i: 0 <= i < ctx.index),
        ("negative_index", lambda i: i < 0),
        ("future_index", lambda i: i >= ctx.index + 1000 and i <= fz.INT32_MAX),
        ("int64_index", lambda i: i > fz.INT32_MAX),
    ):
        for h in _make(fz.KINDS[fz.KIND_NAMES.index(name)], count=30):
            (m,) = [t.message for t in osc_packet.OscPacket(h.data).messages]
            assert check(m.params[0]), (name, m.params[0])
    for h in _make(fz.KINDS[fz.KIND_NAMES.index("repeated_index")], count=10):
        assert h.data in ctx.previous


def test_chunk_flood_is_one_index_a_million_chunks_one_new_chunk_each():
    hs = _make(fz.KINDS[fz.KIND_NAMES.index("chunk_flood")], count=50)
    params = [[t.message for t in osc_packet.OscPacket(h.data).messages][0].params for h in hs]
    assert {p[0] for p in params} == {40} and {p[3] for p in params} == {10**6}
    assert [p[2] for p in params] == list(range(1000, 1050))
    assert all(len(p[5]) == 12 for p in params)


def test_mid_frame_datagrams_claim_the_frame_being_put_together():
    hs = _make(fz.KINDS[fz.KIND_NAMES.index("mid_frame")], count=80)
    variants = Counter(h.variant for h in hs)
    assert set(variants) >= {"repeated_first_chunk", "other_chunk_count", "overlapping_points"}
    for h in hs:
        if h.variant == "repeated_first_chunk":
            (m,) = [t.message for t in osc_packet.OscPacket(h.data).messages]
            assert m.params[0] == 40 and m.params[2:5] == [0, 4, 0] and len(m.params[5]) == 13 * 12


def test_random_bytes_never_start_like_osc():
    for h in _make(fz.KINDS[fz.KIND_NAMES.index("random_bytes")], count=200):
        assert h.data[:1] not in (b"/", b"#")
        assert len(h.data) <= 1500


def test_budgets_add_up_and_respect_the_caps():
    counts = fz.budgets(list(fz.KINDS), 100_000, 40_000)
    assert sum(counts.values()) == 100_000
    assert counts["chunk_flood"] == 40_000 and counts["big_bundle"] == 100 and counts["negative_size_bundle"] == 20
    small = fz.budgets(list(fz.KINDS), 3000, 40_000)
    assert sum(small.values()) == 3000 and small["chunk_flood"] == 1500


def test_the_plan_keeps_episodes_apart_and_is_the_same_for_a_seed():
    lookahead = 18
    plan = fz.build_plan(list(fz.KINDS), 10_000, 4000, lookahead, seed=5)
    again = fz.build_plan(list(fz.KINDS), 10_000, 4000, lookahead, seed=5)
    assert plan.bursts == again.bursts and [e.kind for e in plan.episodes] == [e.kind for e in again.episodes]
    assert sum(n for _, n in plan.bursts.values()) == 10_000
    per_kind = Counter(e.kind for e in plan.episodes)
    assert all(per_kind[k.name] == k.episodes for k in fz.KINDS)
    starts = [e.start for e in plan.episodes]
    assert starts == sorted(starts) and starts[0] >= lookahead + 1
    for a, b in zip(plan.episodes, plan.episodes[1:], strict=False):
        assert b.start - (a.start + a.frames) >= lookahead + 1  # an output sees one episode at most
    for frame, (kind, _n) in plan.bursts.items():
        episode = plan.episode_at(frame)
        assert episode is not None and episode.kind == kind
    flood = [f for f, (k, _n) in plan.bursts.items() if k == "chunk_flood"]
    assert len(flood) == 1
    first_pass = {e.kind for e in plan.episodes if e.start < plan.pass1_end}
    assert first_pass == set(fz.KIND_NAMES)
    assert plan.frames >= plan.episodes[-1].start + 2 * (lookahead + 1)
    assert fz.build_plan([], 0, 0, lookahead, 5, frames=plan.frames).frames == plan.frames


def test_the_plan_keeps_bursts_small_and_the_quiet_long_enough_for_the_stats():
    """A sender held back by long bursts would be quiet long enough for three forged frames to pass for a
    restart: bursts hold at most ``per_frame`` datagrams (the chunk flood's one index aside), episodes grow."""
    plan = fz.build_plan(list(fz.KINDS), 100_000, 4000, 6, seed=2, per_frame=20, quiet=72)
    assert sum(n for _, n in plan.bursts.values()) == 100_000
    for kind, n in plan.bursts.values():
        assert n <= 20 or kind == "chunk_flood"
    for a, b in zip(plan.episodes, plan.episodes[1:], strict=False):
        assert b.start - (a.start + a.frames) == 72
    episode = next(e for e in plan.episodes if e.kind == "random_bytes")
    assert episode.frames >= plan.counts["random_bytes"] / 2 / 20


def test_pingpong_goes_forth_and_back():
    assert fz.pingpong(9, 4).tolist() == [0, 1, 2, 3, 2, 1, 0, 1, 2]
    assert fz.pingpong(3, 1).tolist() == [0, 0, 0]


def test_the_ledger_cuts_at_each_stats_and_leaves_the_last_datagram_on_both_sides():
    u = fz.Hostile(b"x", ("unparsable",))
    big = fz.Hostile(b"y", ("unknown_address", "too_many_messages"), 1, 50)

    def stats(**counts):
        out = [0, 0]
        for reason, n in counts.items():
            out += [reason, n]
        return out

    ledger = fz.Ledger()
    ledger.sent("random_bytes", u)
    ledger.sent("random_bytes", u)
    ledger.sent(None, None)  # a valid chunk: both before it are sure
    ledger.stats(stats(unparsable=2), straddle=True)
    ledger.sent("big_bundle", big)
    ledger.stats(stats(unparsable=2, too_many_messages=1), straddle=True)  # read right after it: a maybe
    ledger.sent(None, None)
    ledger.stats(stats(unparsable=2, too_many_messages=1), straddle=False)
    first, second, third = ledger.intervals
    assert first.kinds == Counter(random_bytes=2) and not first.problems()
    assert second.expected.total_low == 0 and second.expected.total_high == 50 and not second.problems()
    assert third.counted == {"unparsable": 0, "too_many_messages": 0} and not third.problems()
    ledger.sent("random_bytes", u)
    ledger.sent("random_bytes", u)
    ledger.stats(stats(unparsable=3, too_many_messages=1), straddle=False)  # one of two was not counted
    assert ledger.intervals[-1].problems() == ["unparsable 1 (expected 2..2)", "1 in all (expected 2..2)"]
    ledger.sent("random_bytes", u)
    ledger.stats(stats(unparsable=3, too_many_messages=1, brand_new_reason=1), straddle=False)
    assert not ledger.intervals[-1].problems()  # a reason this tool does not know stands for any


def test_a_held_datagram_is_counted_when_the_next_valid_frame_is_handled_and_a_maybe_across_stats():
    """The processor holds a frame far from the sequence as a possible jump (no count) and counts it when the
    sequence goes on; hand-made stats stand for the processor's."""
    far = fz.Hostile(b"f", ("far_index",), held=True)
    ledger = fz.Ledger()
    ledger.sent("future_index", far)
    ledger.sent(None, None)  # the valid frame that makes it counted
    ledger.sent(None, None)  # ... and has been handled
    ledger.stats([0, 0, "far_index", 1], straddle=False)
    assert not ledger.intervals[-1].problems() and ledger.intervals[-1].expected.total_low == 1
    ledger.sent("future_index", far)
    ledger.sent("future_index", far)
    ledger.stats([0, 0, "far_index", 1], straddle=True)  # both held, not counted yet: a maybe here
    ledger.sent(None, None)
    ledger.sent(None, None)
    ledger.stats([0, 0, "far_index", 3], straddle=False)  # ... and in the next stretch
    before, after = ledger.intervals[-2:]
    assert not before.problems() and not after.problems()
    assert (before.expected.total_low, before.expected.total_high) == (0, 2)
    assert (after.expected.total_low, after.expected.total_high) == (0, 2)
    # Not held, the same datagrams must be counted in their own stretch.
    ledger.sent("future_index", fz.Hostile(b"f", ("far_index",)))
    ledger.sent(None, None)
    ledger.stats([0, 0, "far_index", 3], straddle=False)
    assert ledger.intervals[-1].problems() == ["far_index 0 (expected 1..1)", "0 in all (expected 1..1)"]
    assert fz._held(fz.Context(100, 1, None, 0.0, (), (), False), 39)
    assert not fz._held(fz.Context(100, 1, None, 0.0, (), (), False), 40)
    assert fz._held(fz.Context(100, 1, None, 0.0, (), (), False), 108)


def test_monitor_reads_a_thread_and_a_socket_from_proc():
    if not sys.platform.startswith("linux"):
        pytest.skip("Linux /proc")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        mon = fz.Monitor(os.getpid(), s.getsockname()[1])
        try:
            assert mon.queue() == (0, 0)
            assert mon.state() in (b"R", b"S")
            cpu, runs = mon.sched()
            assert cpu > 0 and runs > 0
            assert mon.rss_kb() > 1000
        finally:
            mon.close()
    assert (
        fz.last_error('x\nTraceback (most recent call last):\n  File "a", line 1\nValueError: boom\n')
        == "ValueError: boom"
    )


def test_unknown_kinds_are_refused_by_name():
    with pytest.raises(SystemExit):
        fz.main(["--kinds", "random_bytes,no_such_kind"])


def test_the_bare_baseline_times_every_datagram_it_sends(tmp_path):
    if not sys.platform.startswith("linux"):
        pytest.skip("Linux /proc")
    out = tmp_path / "bare.json"
    # A limit of a nanosecond: every datagram costs more, so every one is over it.
    assert fz.main(["--bare", "120", "--per-frame", "40", "--limit-ms", "1e-6", "--json", str(out)]) == 0
    bare = json.loads(out.read_text())["bare"]
    p50, p99, most = bare["cpu_us"]
    assert bare["datagrams"] == 120 and bare["over_limit"] == 120
    assert 0 < p50 <= p99 <= most


def test_the_machine_allowance_is_the_bare_rate_per_cpu_second_scaled_plus_its_noise():
    # 7 in 35 CPU seconds for the bare receiver, the processor 35 s too: 7 + 2 sqrt(7) + 1 = 13.29.
    assert fz.machine_allowance(7, 35.0, 35.0) == 13
    # Half the CPU time: 3.5 + 2 sqrt(3.5) + 1 = 8.24; none over for the bare receiver: 1.
    assert fz.machine_allowance(7, 35.0, 17.5) == 8
    assert fz.machine_allowance(0, 35.0, 100.0) == 1


def test_the_time_check_beside_a_bare_receiver_passes_as_often_and_fails_more_often():
    def view(over: int) -> dict:
        ks = fz.KindStats(sent=1000, over=over, cpu_us=[100.0] * (1000 - over) + [700.0] * over)
        return {"random_bytes": (None, ks, None)}

    # The bare receiver: 2 over in 0.1 CPU s; the processor's view(5): 0.103 s, 2.06 + 2 sqrt(2.06) + 1 = 5.93.
    bare = {"datagrams": 1000, "over_limit": 2, "cpu_s": 0.1, "cpu_us": [30.0, 90.0, 900.0]}
    slow = [(0.7, "random_bytes")]
    assert fz.time_against_bare(view(5), bare, 0.5, slow)["pass"]
    # view(6): 0.1036 s, the same allowance of 5: six do not pass.
    assert not fz.time_against_bare(view(6), bare, 0.5, slow)["pass"]
    # A kind whose p99 is over the limit fails whatever the bare receiver did.
    assert not fz.time_against_bare(view(20), bare | {"over_limit": 100}, 0.5, slow)["pass"]
