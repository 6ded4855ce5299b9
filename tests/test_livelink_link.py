"""Live Link Face in and out of the live processor (stream.livelink.link): the source and sink alone, then the real
packets of ``dao.gesichter`` replayed into ``python -m stream run --llf-in`` in its own process, and what
``--llf-out`` sends read by a decoder written here from the format's description (struct, not stream.livelink.packet).
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from offline import Model, anticipate
from offline.blendshapes import ARKIT_NAMES
from stream.livelink import packet as llu
from stream.livelink.link import LlfSource
from stream.livelink.sink import LlfSink, frame_rate
from stream.receive import Emitted
from stream.sequence import QUIET_S
from stream.weight_frames import Carried
from tests.weight_takes import capture_take, start_run

ROOT = Path(__file__).resolve().parents[1]
F32 = 4 * np.finfo(np.float32).eps
PHONE = ("192.168.1.20", 52000)  # the sender's address, as recvfrom gives it


def decode(data: bytes) -> dict:
    """A Live Link Face packet, from the data README's description: uint8 version, int32-length-prefixed device
    and subject strings, frame time (int32 frame, float32 subframe, int32 numerator, int32 denominator), uint8
    count, then count big-endian float32 (52 weights, head yaw/pitch/roll, left and right eye yaw/pitch/roll)."""
    (version,) = struct.unpack_from(">B", data, 0)
    pos = 1
    strings = []
    for _ in range(2):
        (n,) = struct.unpack_from(">i", data, pos)
        strings.append(data[pos + 4 : pos + 4 + n].decode())
        pos += 4 + n
    frame, subframe, numerator, denominator = struct.unpack_from(">ifii", data, pos)
    (count,) = struct.unpack_from(">B", data, pos + 16)
    values = struct.unpack_from(f">{count}f", data, pos + 17)
    assert pos + 17 + 4 * count == len(data), "nothing after the values"
    return {
        "version": version,
        "device": strings[0],
        "subject": strings[1],
        "time": (frame, subframe, numerator, denominator),
        "weights": np.array(values[:52]),
        "rotations": np.array(values[52:]),
    }


def _lost():
    """A stand-in for a lost packet in the expected take: every weight missing."""
    return llu.LiveLinkFrame("", "", 0, 0.0, (60, 1), np.full(len(ARKIT_NAMES), np.nan), np.zeros(9))


@pytest.fixture(scope="module")
def packets(shared_data: Path) -> list[bytes]:
    return llu.read_capture(shared_data / "arkit" / "dao.gesichter")


def test_the_source_reads_weights_by_position_and_carries_the_rest(packets) -> None:
    channels = ["jawOpen", "eyeBlinkLeft"]
    src = LlfSource(channels, agree=1)  # the first packet is followed at once (agreement: test_live_senders)
    (f,) = src.feed(memoryview(packets[0]), PHONE, 5.0)
    first = llu.decode_packet(packets[0])
    np.testing.assert_array_equal(f.positions[:, 0], [first.weights[17], first.weights[0]])
    assert (f.positions[:, 1:] == 0).all() and f.index == 0 and f.time_s == first.time_s
    assert f.extra.packet is not None and f.extra.rotations.tolist() == first.rotations.tolist()
    assert len(f.extra.names) == 50 and "jawOpen" not in f.extra.names
    other = llu.encode_packet(llu.LiveLinkFrame("Other", "d", 1, 0.0, (60, 1), np.zeros(52), np.zeros(9)))
    huge = bytearray(packets[1])
    huge[-4 * 61 : -4 * 60] = struct.pack(">f", 3e38)  # eyeBlinkLeft beyond any weight
    assert src.feed(memoryview(other), PHONE, 5.1) == [] and src.feed(memoryview(packets[0][:-1]), PHONE, 5.1) == []
    (g,) = src.feed(memoryview(bytes(huge)), PHONE, 5.2)
    assert np.isnan(g.positions[1]).all() and g.index == 1  # a missing sample, the frame goes on
    assert src.feed(memoryview(b"\x06" * 5000), PHONE, 5.3) == []
    assert src.dropped == {"other_subject": 1, "truncated": 1, "bad_value": 1, "oversized": 1}
    with pytest.raises(ValueError, match="'Joy' is no ARKit channel"):
        LlfSource(["jawOpen", "Joy"])


def _packet(frame: int, subframe: float = 0.0, rate=(60, 1), weights=None) -> memoryview:
    w = np.full(52, 0.25) if weights is None else weights
    return memoryview(llu.encode_packet(llu.LiveLinkFrame("S", "d", frame, subframe, rate, w, np.arange(9.0))))


def test_the_source_keeps_the_timeline_through_losses_rollovers_and_other_rates() -> None:
    clock = iter(np.arange(1000) / 60)  # a packet every 1/60 s

    def feed(src: LlfSource, *frames: int) -> list:
        return [f for n in frames for f in src.feed(_packet(n), PHONE, next(clock))]

    # Lost packets come in as missing frames, once the window (8 frames) has waited for them; their channels
    # outside the model hold their last values.
    src = LlfSource(["jawOpen"], fps=60.0)
    assert [f.index for f in feed(src, 100, 101, 102)] == [0, 1, 2]  # three packets agree: followed
    assert feed(src, 105, 106, 107, 108, 109, 110) == []  # 103, 104 may still come
    assert [f.index for f in feed(src, 111)] == [3]  # 8 frames on: the window gives 103 up
    got = feed(src, 112)  # and 104: what waited behind them goes on
    assert [f.index for f in got] == [4, 5, 6, 7, 8, 9, 10, 11, 12]
    assert np.isnan(got[0].positions).all() and not np.isnan(got[1].positions).any()
    assert [f.extra.packet.frame for f in got] == list(range(104, 113))
    assert np.isfinite(got[0].extra.values).all() and (got[0].extra.values == 0.25).all()
    # A duplicate is stale; a timecode that rolls over (or a restarted app) is followed as the next frame once
    # three packets agree on it and the old numbering has been quiet for QUIET_S (16 packets at 60 fps from the
    # last one followed, 112), with every packet held until then going on.
    assert feed(src, 110) == [] and src.dropped == {"stale": 1}
    first = math.ceil(QUIET_S * 60) + 1  # packet n comes (n - 1) / 60 s after 112: quiet long enough from here
    assert feed(src, *range(3, first)) == []
    got = feed(src, first) or feed(src, first + 1)  # at the boundary, a rounding of the clock decides which
    last = got[-1].extra.packet.frame
    assert [f.index for f in got] == list(range(13, 13 + last - 2))  # every packet held goes on, in order
    assert [f.extra.packet.frame for f in got] == list(range(3, last + 1))
    assert [f.index for f in feed(src, last + 1)] == [13 + last - 2]
    # 60 fps frames numbered in 30ths (frame, subframe 0 / 0.5) are each a frame; 30 fps in 60ths lose none.
    src = LlfSource(["jawOpen"], fps=60.0)
    frames = [f for k in range(6) for f in src.feed(_packet(50 + k // 2, 0.5 * (k % 2), (30, 1)), PHONE, k / 60)]
    assert [f.index for f in frames] == list(range(6)) and src.dropped == {}
    src = LlfSource(["jawOpen"], fps=30.0)
    frames = [f for k in range(6) for f in src.feed(_packet(200 + 2 * k), PHONE, k / 30)]
    assert [f.index for f in frames] == list(range(6)) and not any(np.isnan(f.positions).any() for f in frames)


def test_a_sender_whose_rate_is_no_rate_is_followed_by_its_frame_numbers() -> None:
    """A rate of 60/0 put every frame at 0 s (and -60/1 ran time backwards): every packet after the first two was
    stale and the output froze. Without a positive rate the frame numbers count."""
    for rate in ((60, 0), (0, 0), (-60, 1), (60, -1)):
        src = LlfSource(["jawOpen"], fps=60.0)
        got = [f for k in range(40) for f in src.feed(_packet(1000 + k, 0.0, rate), PHONE, k / 60)]
        got += src.finish()
        assert [f.extra.packet.frame for f in got] == list(range(1000, 1040)) and src.dropped == {}, rate


def test_lost_packets_after_one_without_a_usable_frame_time_come_in_and_go_out() -> None:
    """Lost frames after a packet whose rate has a zero denominator or whose subframe is NaN or infinite
    (ZeroDivisionError, ValueError, OverflowError), or near int32's last frame (the sink could not send the stand-in:
    ValueError), are counted by frame number; a signalling NaN weight is a missing sample, without a warning."""
    sink = LlfSink(("127.0.0.1", 9), ["jawOpen"], 60.0)
    cases = [
        ((0, 0.0, (60, 0)), 3),
        ((0, np.nan, (60, 1)), 3),
        ((0, np.inf, (60, 1)), 3),
        ((2_147_483_500, 0.0, (6000, 1)), 21_474_838),  # 3 frames on at 60 fps: 2_147_483_800 at 6000
    ]
    for first, after in cases:
        src = LlfSource(["jawOpen"], fps=60.0, agree=1)
        assert len(src.feed(_packet(*first), PHONE, 0.0)) == 1
        assert src.feed(_packet(after), PHONE, 0.05) == []  # frames 1 and 2 may still come
        got = src.tick(2.0)  # they did not: after a silent second, what the window holds goes on
        assert [f.index for f in got] == [1, 2, 3] and np.isnan(got[0].positions).all(), first
        for f in got:
            decode(sink.packet(Emitted(f.index, 0.0, f.positions, np.zeros(1), [], extra=f.extra)))
    src = LlfSource(["jawOpen"], fps=60.0, agree=1)
    signalling = bytearray(_packet(0))
    signalling[-4 * 61 + 4 * 17 : -4 * 61 + 4 * 18] = struct.pack(">I", 0x7F800001)  # jawOpen
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        (f,) = src.feed(memoryview(bytes(signalling)), PHONE, 0.0)
    assert np.isnan(f.positions).all() and src.dropped == {}
    sink.close()


def test_the_sink_keeps_the_input_frames_time_rotations_and_other_channels(packets) -> None:
    first = llu.decode_packet(packets[0])
    sink = LlfSink(("127.0.0.1", 9), ["jawOpen"], 59.96)
    carried = Carried([n for n in ARKIT_NAMES if n != "jawOpen"], np.delete(first.weights, 17), first.rotations, first)
    out = decode(sink.packet(Emitted(0, 0.0, np.array([[0.75, 0.0, 0.0]]), np.zeros(1), [], extra=carried)))
    assert out["subject"] == first.subject and out["device"] == first.device_id and out["version"] == 6
    assert out["time"] == (first.frame, pytest.approx(first.subframe), *first.rate)
    want = first.weights.copy()
    want[17] = 0.75
    np.testing.assert_array_equal(out["weights"], want.astype(np.float32))
    np.testing.assert_array_equal(out["rotations"], first.rotations.astype(np.float32))
    named = LlfSink(("127.0.0.1", 9), ["jawOpen"], 30000 / 1001, subject="Face2")
    bare = decode(named.packet(Emitted(12, 0.4, np.array([[0.5, 0.0, 0.0]]), np.zeros(1), [])))
    assert bare["subject"] == "Face2" and bare["time"] == (12, 0.0, 30000, 1001) and frame_rate(60.0) == (60, 1)
    assert bare["weights"][17] == 0.5 and (np.delete(bare["weights"], 17) == 0).all() and (bare["rotations"] == 0).all()
    with pytest.raises(ValueError, match="subject"):
        LlfSink(("127.0.0.1", 9), ["jawOpen"], 60.0, subject="x" * 2000)
    sink.close()
    named.close()


def test_the_sink_fits_what_the_packet_cannot_carry_and_counts_it() -> None:
    """A frame number past int32 wraps, a subframe that is not finite is 0, weights and rotations past float32 are
    clamped, a subject past 1024 bytes is cut: byte for byte (the decoder here), counted by reason."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))  # a port that listens: nothing is refused
    sink = LlfSink(rx.getsockname(), ["jawOpen"], 60.0)
    rotations = np.zeros(9)
    rotations[2] = -np.inf
    packet = llu.LiveLinkFrame("s" * 1500, "dev", 2**31 + 2, np.nan, (60, 1), np.zeros(52), np.zeros(9))
    carried = Carried(["eyeBlinkLeft", "Joy"], np.array([1e39, 5.0]), rotations, packet)
    frame = Emitted(0, 0.0, np.array([[3e300, 0.0, 0.0]]), np.zeros(1), [], extra=carried)
    data, counts = sink.encoded(frame)
    out = decode(data)
    big = float(np.finfo(np.float32).max)
    assert out["subject"] == "s" * 1024 and out["time"] == (2, 0.0, 60, 1)
    assert out["weights"][ARKIT_NAMES.index("eyeBlinkLeft")] == big and out["weights"][17] == big
    assert out["rotations"][2] == -big
    assert counts == {"clamped_value": 3, "wrapped_index": 1, "bad_time": 1, "truncated_name": 1}
    bare = Emitted(2**32 + 9, 0.0, np.array([[0.5, 0.0, 0.0]]), np.zeros(1), [])
    assert decode(sink.packet(bare))["time"] == (9, 0.0, 60, 1)
    sink.send(frame)
    sink.send(bare)
    assert sink.out_of_range == {"clamped_value": 3, "wrapped_index": 2, "bad_time": 1, "truncated_name": 1}
    assert sink.sent == 2
    with pytest.raises(ValueError, match="llf-subject"):
        LlfSink(("127.0.0.1", 9), ["jawOpen"], 60.0, subject="\ud800")
    sink.close()
    rx.close()


def start(model_path: Path, lookahead: int, *extra: str) -> tuple[subprocess.Popen, int]:
    return start_run(model_path, "--llf-in", "listening for Live Link Face packets", lookahead, *extra)


@pytest.mark.slow
def test_the_real_capture_through_llf_in_and_out(shared_data, packets, tmp_path):
    # The model calibrated by the command line on another real take.
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    subprocess.run(
        [
            sys.executable,
            "-m",
            "stream",
            "calibrate",
            str(shared_data / "arkit" / "MySlate_15_Vislabs_iPhone.csv"),
            "-o",
            str(tmp_path / "model.npz"),
        ],
        check=True,
        env=env,
        cwd=ROOT,
        capture_output=True,
        timeout=120,
    )
    model = Model.load(tmp_path / "model.npz")
    assert model.units == "weight" and model.names == list(ARKIT_NAMES)
    frames = [llu.decode_packet(p) for p in packets]
    # The app numbers its frames; the capture lost 7 packets in one place, which come in as missing frames.
    first = frames[0].frame
    span = frames[-1].frame - first + 1
    slot = [f.frame - first for f in frames]
    assert span == len(frames) + 7
    by_slot = {k: f for k, f in zip(slot, frames, strict=True)}
    timeline = [by_slot.get(k) for k in range(span)]
    take = capture_take([f if f is not None else _lost() for f in timeline])
    lookahead = 12
    expected = anticipate(take, model, horizon=lookahead)
    assert expected.plans, "the capture should plan at least one anticipation"
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(10.0)
    report = tmp_path / "run.json"
    proc, port = start(
        tmp_path / "model.npz", lookahead, "--llf-out", f"127.0.0.1:{rx.getsockname()[1]}", "--report", str(report)
    )
    got: list[dict] = []
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            for j, packet in enumerate(packets):
                if j == len(packets) - 1:  # before the last packet, whose output then proves both were read:
                    tx.sendto(packets[-3], ("127.0.0.1", port))  # a duplicate, overtaken: stale
                    tx.sendto(b"\x07 not a packet", ("127.0.0.1", port))
                tx.sendto(packet, ("127.0.0.1", port))
                while len(got) < slot[j] + 1 - lookahead:  # output k is released by input frame k + L
                    got.append(decode(rx.recv(65536)))
                if j % 10 == 0:  # and never earlier
                    assert not select.select([rx], [], [], 0.005)[0], f"an output came early at input {j}"
        proc.send_signal(signal.SIGINT)  # the stop flushes the last L frames
        while len(got) < span:
            got.append(decode(rx.recv(65536)))
        assert proc.wait(timeout=30) == 0
        err = proc.stderr.read()
    finally:
        rx.close()
        if proc.poll() is None:
            proc.kill()
    assert f"{span} frames in, {span} out" in err, err
    assert json.loads(report.read_text())["dropped"] == {"bad_version": 1, "stale": 1}
    want = expected.positions[:, :, 0]
    np.testing.assert_allclose([g["weights"] for g in got], want, rtol=0, atol=F32 * max(1.0, np.abs(want).max()))
    held = None
    for k, (g, f) in enumerate(zip(got, timeline, strict=True)):  # the rotations, subject and frame time
        if f is None:  # a lost frame: a frame on from the last one at the model's rate, the head and eyes held
            t, t_held = g["time"][0] + g["time"][1], held.frame + held.subframe
            lost_k = k - (held.frame - first)
            assert abs(t - (t_held + lost_k * 60.0 / model.fps)) < 1e-3
            np.testing.assert_array_equal(g["rotations"], held.rotations.astype(np.float32))
            continue
        held = f
        assert g["subject"] == f.subject and g["device"] == f.device_id
        assert g["time"] == (f.frame, np.float32(f.subframe), *f.rate)
        np.testing.assert_array_equal(g["rotations"], f.rotations.astype(np.float32))


def test_a_sender_at_another_rate_than_the_model_is_said_once() -> None:
    # 60 fps packets into a 30 fps model: measured on the packets' frame times (a timecode's rate field may differ
    # from the capture's, as for 60 fps frames numbered in 30ths), said once; at the model's own rate nothing.
    def run(fps: float, rate, step: float) -> LlfSource:
        src = LlfSource(["jawOpen"], fps=fps, agree=1)
        for k in range(40):
            frame, sub = divmod(k * step, 1.0)
            src.feed(_packet(100 + int(frame), sub, rate), PHONE, k / 60)
        return src

    assert "60 fps" in run(30.0, (60, 1), 1.0).details["rate"]
    assert "rate" not in run(60.0, (60, 1), 1.0).details
    assert "rate" not in run(60.0, (30, 1), 0.5).details  # 60 fps numbered in 30ths
    assert "30 fps" in run(60.0, (30, 1), 1.0).details["rate"]
