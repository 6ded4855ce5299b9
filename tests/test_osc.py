"""OSC against an independent implementation: liblo (C, through pyliblo3), in separate processes on 127.0.0.1.

The processor runs as ``python -m stream run --osc-in ... --osc-out ...`` in its own process; this process
sends with liblo and receives with a liblo server. What comes out must equal the offline output for the same
model and horizon (float32 precision), with a latency of exactly ``L`` frames.
"""

from __future__ import annotations

import os
import re
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from offline import Take, anticipate, learn, read_take
from stream.osc.wire import FRAME_IN, FrameAssembler, encode_frame, points_per_chunk

lo = pytest.importorskip("pyliblo3")

FACE_REFS = ("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop")
ROOT = Path(__file__).resolve().parents[1]


def osc_string(s: str) -> bytes:
    b = s.encode() + b"\0"
    return b + b"\0" * (-len(b) % 4)


def test_frame_bytes_match_the_osc_spec_by_hand():
    pos = np.array([[1.0, 2.0, 3.0], [-0.5, 0.25, 8.0]])
    (dgram,) = encode_frame(FRAME_IN, 7, 0.125, pos)
    blob = struct.pack("<6f", 1.0, 2.0, 3.0, -0.5, 0.25, 8.0)
    message = (
        osc_string("/face/frame")
        + osc_string(",idiiib")
        + struct.pack(">i", 7)
        + struct.pack(">d", 0.125)
        + struct.pack(">iii", 0, 1, 0)
        + struct.pack(">i", len(blob))
        + blob
    )
    expected = b"#bundle\0" + struct.pack(">Q", 1) + struct.pack(">i", len(message)) + message
    assert dgram == expected


def test_large_frames_are_chunked_under_the_datagram_size():
    pos = np.random.default_rng(0).normal(size=(5023, 3))
    dgrams = encode_frame(FRAME_IN, 3, 0.05, pos, max_datagram=8192)
    per = points_per_chunk(8192)
    assert len(dgrams) == -(-5023 // per) and all(len(d) <= 8192 for d in dgrams)
    assembler = FrameAssembler(5023)
    from pythonosc.osc_packet import OscPacket

    ready = []
    for d in reversed(dgrams):  # any order of chunks
        for timed in OscPacket(d).messages:
            ready += assembler.add(list(timed.message.params), 0.0)
    assert len(ready) == 1 and ready[0].complete
    np.testing.assert_array_equal(ready[0].positions, pos.astype("<f4").astype(np.float64))


class Peer:
    """A liblo server collecting what the processor sends."""

    def __init__(self, points: int):
        self.server = lo.Server()
        # The processor's last L frames leave together at the end (5023 points are 60 KB a frame): a socket buffer
        # of the system's default (about 200 KB) overflows whenever this process is slow to read, as under load.
        with socket.fromfd(self.server.fileno(), socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.points = points
        self.chunks: dict[int, dict[int, tuple[int, np.ndarray]]] = {}
        self.counts: dict[int, int] = {}
        self.components: dict[int, tuple] = {}
        self.plans: list[tuple] = []
        self.stats: list[tuple] = []
        self.server.add_method("/anticipation/frame", None, self._frame)
        self.server.add_method(
            "/anticipation/components", None, lambda p, a, t, s: self.components.__setitem__(a[0], tuple(a[1:]))
        )
        self.server.add_method("/anticipation/plan", None, lambda p, a, t, s: self.plans.append(tuple(a)))
        self.server.add_method("/anticipation/stats", None, lambda p, a, t, s: self.stats.append(tuple(a)))

    @property
    def port(self) -> int:
        return int(self.server.port)

    def _frame(self, path, args, types, src):
        index, _time_s, chunk, chunks, first, blob = args
        self.chunks.setdefault(index, {})[chunk] = (first, np.frombuffer(bytes(blob), "<f4").reshape(-1, 3))
        if len(self.chunks[index]) == chunks:
            self.counts[index] = chunks

    def complete(self) -> set[int]:
        return set(self.counts)

    def wait(self, until, timeout: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout
        while not until():
            if time.monotonic() > deadline:
                return False
            self.server.recv(20)
        return True

    def frames(self, count: int) -> np.ndarray:
        out = np.empty((count, self.points, 3))
        for k in range(count):
            for first, pts in self.chunks[k].values():
                out[k, first : first + len(pts)] = pts
        return out


def start_processor(model_path: Path, lookahead: int, out_port: int, *extra: str) -> tuple[subprocess.Popen, int]:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "stream",
            "run",
            "--model",
            str(model_path),
            "--osc-in",
            "127.0.0.1:0",
            "--osc-out",
            f"127.0.0.1:{out_port}",
            "--lookahead",
            str(lookahead),
            *extra,
        ],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    line = proc.stderr.readline()
    match = re.search(r"listening for /face/frame on 127\.0\.0\.1:(\d+)", line)
    assert match, line + proc.stderr.read()
    return proc, int(match.group(1))


def liblo_frame_bundles(index: int, positions: np.ndarray, max_points: int) -> list:
    chunks = -(-positions.shape[0] // max_points)
    out = []
    for c in range(chunks):
        first = c * max_points
        blob = np.ascontiguousarray(positions[first : first + max_points], "<f4").tobytes()
        out.append(
            lo.Bundle(
                lo.Message(
                    "/face/frame", ("i", index), ("d", index / 60.0), ("i", c), ("i", chunks), ("i", first), ("b", blob)
                )
            )
        )
    return out


def run_lockstep(model, model_path, take, lookahead, max_points=600):
    """Send frame j with liblo, then wait until output j - L is in, and check nothing later came."""
    peer = Peer(take.points)
    proc, port = start_processor(model_path, lookahead, peer.port)
    target = lo.Address("127.0.0.1", port)
    try:
        for j, frame in enumerate(take.positions):
            for bundle in liblo_frame_bundles(j, frame, max_points):
                lo.send(target, bundle)
            if j >= lookahead and not peer.wait(lambda j=j: j - lookahead in peer.complete()):
                proc.kill()
                raise AssertionError(
                    f"output {j - lookahead} missing; have {sorted(peer.complete())[-5:]}, "
                    f"chunks {sorted(peer.chunks.get(j - lookahead, {}))}; processor said: "
                    + proc.stderr.read()[-2000:]
                )
            if j % 10 == 0:
                peer.server.recv(5)  # give an early frame the chance to show up
            # Output k leaves when input k + L arrives, never earlier.
            assert max(peer.complete(), default=-1) == max(j - lookahead, -1), (j, max(peer.complete(), default=-1))
        lo.send(target, lo.Message("/face/end"))
        assert peer.wait(lambda: len(peer.complete()) == take.frames)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, proc.stderr.read()
    exact = Take(take.positions.astype("<f4").astype(np.float64), take.fps, names=take.names)
    expected = anticipate(exact, model, horizon=lookahead)
    got = peer.frames(take.frames)
    scale = np.abs(expected.positions).max()
    np.testing.assert_allclose(got, expected.positions, rtol=0, atol=4 * np.finfo(np.float32).eps * scale)
    assert len(peer.plans) == len(expected.plans)
    for (start, _end, source, winner, _alpha), plan in zip(peer.plans, expected.plans, strict=True):
        assert winner == plan.winner and start == int(np.ceil(plan.window.start))
        if plan.source_frame is None:  # the refined method's counter-pose
            assert np.isnan(source)
        else:
            assert source == pytest.approx(plan.source_frame, rel=1e-6)
    return peer


@pytest.mark.slow
def test_real_take_through_liblo(shared_data, tmp_path):
    cal = read_take(shared_data / "animface" / "AnimFace_Cheeks.npz")
    take = read_take(shared_data / "animface" / "AnimFace_Eyebrows.npz")
    take = Take(take.positions[:600], take.fps, names=take.names)
    model = learn(cal, stabilize=FACE_REFS)
    model.save(tmp_path / "model.npz")
    peer = run_lockstep(model, tmp_path / "model.npz", take, 18)
    assert peer.plans, "the take should plan at least one anticipation"


@pytest.mark.slow
def test_5023_points_in_chunks_through_liblo(tmp_path):
    rng = np.random.default_rng(4)
    frames, points = 90, 5023
    t = np.arange(frames)
    base = rng.normal(size=(points, 3)) * 5
    x = np.repeat(base[None], frames, axis=0)
    bump = np.where(np.abs(t - 45) < 20, 0.5 * (1 + np.cos(np.pi * (t - 45) / 20)), 0.0)
    dip = -0.5 * np.where(np.abs(t - 20) < 10, 0.5 * (1 + np.cos(np.pi * (t - 20) / 10)), 0.0)
    x[:, : points // 2, 1] += (bump + dip)[:, None]
    x[:, points // 2 :, 0] += (0.8 * bump - dip)[:, None]
    take = Take(x, 60.0)
    model = learn(take)
    model.save(tmp_path / "model.npz")
    run_lockstep(model, tmp_path / "model.npz", take, 6, max_points=672)


def test_bad_traffic_is_counted_and_never_stops_the_processor(tmp_path):
    rng = np.random.default_rng(2)
    take = Take(rng.normal(size=(80, 6, 3)).cumsum(axis=0) * 0.1, 60.0)
    model = learn(take)
    model.save(tmp_path / "model.npz")
    peer = Peer(6)
    proc, port = start_processor(tmp_path / "model.npz", 4, peer.port)
    target = lo.Address("127.0.0.1", port)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def good(j):
        for b in liblo_frame_bundles(j, take.positions[j], 100):
            lo.send(target, b)

    try:
        for j in range(20):
            good(j)
        assert peer.wait(lambda: 15 in peer.complete(), timeout=30.0)  # liblo's socket is the sender followed
        blob = np.zeros((6, 3), "<f4").tobytes()
        lo.send(target, lo.Message("/face/nonsense", ("i", 1)))  # unknown address
        lo.send(
            target, lo.Message("/face/frame", ("s", "x"), ("d", 0.0), ("i", 0), ("i", 1), ("i", 0), ("b", blob))
        )  # wrong types
        lo.send(
            target, lo.Message("/face/frame", ("i", 20), ("d", 0.0), ("i", 0), ("i", 1), ("i", 0), ("b", blob[:-5]))
        )  # truncated blob
        lo.send(
            target, lo.Message("/face/frame", ("i", 20), ("d", 0.0), ("i", 0), ("i", 1), ("i", 0), ("b", blob[:-12]))
        )  # 5 of 6 points
        good(5)  # old frame
        good(19)  # repeated frame
        # From another socket: another sender, counted unread (the take follows liblo's).
        raw.sendto(b"\x00\x01garbage that is not OSC", ("127.0.0.1", port))
        raw.sendto(b"#bundle\x00" + b"\x00" * 7, ("127.0.0.1", port))
        # A bundle timed 100 s ahead must not stall the server.
        future = lo.Bundle(
            lo.time() + 100.0,
            *[
                m
                for m in [
                    lo.Message(
                        "/face/frame",
                        ("i", 20),
                        ("d", 0.0),
                        ("i", 0),
                        ("i", 1),
                        ("i", 0),
                        ("b", np.ascontiguousarray(take.positions[20], "<f4").tobytes()),
                    )
                ]
            ],
        )
        lo.send(target, future)
        assert peer.wait(lambda: 16 in peer.complete(), timeout=30.0), (
            "a future timetag (100 s ahead) stalled the server"
        )
        for j in range(21, take.frames):
            good(j)
        lo.send(target, lo.Message("/face/end"))
        assert peer.wait(lambda: len(peer.complete()) == take.frames)
        proc.wait(timeout=30)
        assert peer.wait(lambda: bool(peer.stats))
    finally:
        raw.close()
        if proc.poll() is None:
            proc.kill()
    stats = peer.stats[-1]
    received, emitted = stats[0], stats[1]
    counts = dict(zip(stats[2::2], stats[3::2], strict=True))
    assert received == take.frames and emitted == take.frames
    assert counts["unknown_address"] == 1
    assert counts["bad_arguments"] == 1
    assert counts["bad_blob"] == 1
    assert counts["wrong_point_count"] == 1
    assert counts["old_frame"] == 2
    assert counts["other_sender"] == 2
    err = proc.stderr.read()
    for reason in ("unknown address", "bad arguments", "bad blob", "wrong point count", "old frame"):
        assert err.count(f"dropping {reason} traffic") == 1, err


def test_send_command_streams_a_take(tmp_path):
    take = Take(np.random.default_rng(1).normal(size=(30, 700, 3)), 240.0)
    np.savez(tmp_path / "t.npz", positions=take.positions, fps=take.fps)
    got: dict[int, set] = {}
    ended = []
    server = lo.Server()
    server.add_method("/face/frame", None, lambda p, a, t, s: got.setdefault(a[0], set()).add(a[2]))
    server.add_method("/face/end", None, lambda p, a, t, s: ended.append(True))
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    sender = subprocess.Popen(
        [sys.executable, "-m", "stream", "send", str(tmp_path / "t.npz"), "--to", f"127.0.0.1:{server.port}"],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 30
    while not ended and time.monotonic() < deadline:
        server.recv(20)
    sender.wait(timeout=30)
    assert sender.returncode == 0, sender.stderr.read()
    chunks = -(-700 // points_per_chunk())
    assert sorted(got) == list(range(30)) and all(len(c) == chunks for c in got.values())


def test_datagrams_with_components_and_plans_stay_under_the_limit():
    from stream.osc.wire import components_message, plan_message

    pos = np.random.default_rng(1).normal(size=(5023, 3))
    extra = (components_message(4, np.ones(40)), plan_message(3, 90, 512.5, 2, 0.4))
    dgrams = encode_frame("/anticipation/frame", 4, 0.1, pos, max_datagram=8192, extra=extra)
    assert all(len(d) <= 8192 for d in dgrams), [len(d) for d in dgrams]
    from pythonosc.osc_packet import OscPacket

    assembler = FrameAssembler(5023)
    ready = []
    for d in dgrams:
        for timed in OscPacket(d).messages:
            if timed.message.address == "/anticipation/frame":
                ready += assembler.add(list(timed.message.params), 0.0)
    assert len(ready) == 1 and ready[0].complete


def test_stats_bytes_packed_here_are_python_oscs():
    """``/anticipation/stats`` is packed with struct (python-osc's builder took 0.1 ms on the receive thread): the
    same bytes as python-osc's, bundle and all, counts past int32 saturated."""
    from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder

    from stream.osc.wire import DROP_REASONS, encode_stats, stats_datagram, stats_message

    cases = [({}, DROP_REASONS), ({r: i for i, r in enumerate(DROP_REASONS)}, DROP_REASONS)]
    cases.append(({"unparsable": 2**40, "a_reason_of_seventeen": 3}, ("unparsable", "a_reason_of_seventeen", "x")))
    for dropped, reasons in cases:
        message = stats_message(12, 2**35, dropped, reasons)
        assert stats_datagram(12, 2**35, dropped, reasons) == message.dgram
        bundle = OscBundleBuilder(IMMEDIATELY)
        bundle.add_content(message)
        assert encode_stats(12, 2**35, dropped, reasons) == bundle.build().dgram
