"""Live operation at the edges (issue 9): hostile datagrams, stops, bad settings, recordings in every format.

The datagram cases are built by hand from the OSC 1.0 layout (big-endian sizes, 4-padded strings), not with the
project's encoder, so a wrong check cannot hide behind a matching encoder. The process cases run the real
``python -m stream`` over 127.0.0.1.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_message import OscMessage

from offline import anticipate, learn, read_take
from offline.options import SAMPLE_REFS, sample_path
from stream.osc import datagram as osc_in
from stream.osc.wire import FRAME_IN, FRAME_OUT, FrameAssembler, encode_frame

ROOT = Path(__file__).resolve().parents[1]
REFS = tuple(SAMPLE_REFS.split(","))
WAIT_S = 60.0  # the ceiling of a wait on an event: what a loaded machine may take, never a pace


def s(text: bytes) -> bytes:
    """An OSC string: NUL-terminated, padded to 4 bytes."""
    b = text + b"\0"
    return b + b"\0" * (-len(b) % 4)


def bundle(*elements: bytes) -> bytes:
    return b"#bundle\0" + struct.pack(">Q", 1) + b"".join(struct.pack(">i", len(e)) + e for e in elements)


def frame_message(index: int, blob: bytes, tags: bytes = b",idiiib", chunk=0, chunks=1, first=0) -> bytes:
    return (
        s(b"/face/frame")
        + s(tags)
        + struct.pack(">i", index)
        + struct.pack(">d", 0.0)
        + struct.pack(">iii", chunk, chunks, first)
        + struct.pack(">i", len(blob))
        + blob
        + b"\0" * (-len(blob) % 4)
    )


def reason(data: bytes) -> str | None:
    """What the guard makes of a datagram: the first drop reason, or None when every message is usable."""
    start = time.thread_time()  # this thread's CPU: what a busy machine does not change
    try:
        for element in osc_in.elements(memoryview(data)):
            osc_in.message(element)
    except osc_in.Dropped as d:
        return d.reason
    finally:
        assert time.thread_time() - start < 0.005, "one datagram must cost well under 5 ms of CPU"
    return None


def test_python_osc_traps_are_dropped_cheaply():
    blob = np.zeros((2, 3), "<f4").tobytes()
    good = bundle(frame_message(0, blob))
    assert reason(good) is None
    # An element of size -4: python-osc's bundle parser loops for ever on it.
    assert reason(b"#bundle\0" + struct.pack(">Q", 1) + struct.pack(">i", -4) + b"\0" * 8) == "unparsable"
    # 1000 bundles inside each other: python-osc recurses until RecursionError.
    deep = s(b"/face/end") + s(b",")
    for _ in range(1000):
        deep = bundle(deep)
    assert reason(deep) == "too_deep"
    # 300 stars: python-osc's dispatcher turns it into a regular expression taking tens of seconds.
    assert reason(bundle(s(b"/" + b"*" * 300) + s(b","))) == "unknown_address"
    # Patterns are never expanded: /face/* does not end the stream.
    assert reason(bundle(s(b"/face/*") + s(b","))) == "unknown_address"
    assert reason(bundle(s(b"/face/\xff\xfe") + s(b","))) == "bad_address"
    # An int64 index ('h' where the frame has 'i'), unknown type tags: never handed to python-osc.
    assert reason(bundle(frame_message(0, blob, tags=b",hdiiib"))) == "bad_arguments"
    assert reason(bundle(frame_message(0, blob, tags=b",idiiiX"))) == "bad_arguments"
    # A 64 KB bundle of thousands of tiny messages.
    assert reason(bundle(*[s(b"/x") + s(b",")] * 5000)) == "too_many_messages"
    # A blob that claims more bytes than the datagram holds.
    bad_blob = frame_message(0, blob)[:-8]
    assert reason(bundle(bad_blob)) == "unparsable"
    # A bundle without a message (and bundles of them) carries nothing: counted, not silently taken.
    assert reason(bundle()) == "empty_bundle" and reason(bundle(bundle(), bundle())) == "empty_bundle"


def test_the_assembler_bounds_what_one_datagram_can_do():
    points = 2
    blob = np.ones((points, 3), "<f4").tobytes()
    a = FrameAssembler(points, max_lost=60, limit=1e6)
    args = lambda i, b=blob, chunk=0, chunks=1: [i, 0.0, chunk, chunks, 0, b]  # noqa: E731
    out = []
    for i in range(5):
        out += a.add(args(i), i / 60)
    assert [f.index for f in out] == [0, 1, 2, 3, 4]
    # One frame far ahead is held (it could be a jump) and dropped once the stream goes on: it froze nothing.
    assert a.add(args(2**31 - 1), 5 / 60) == []
    assert [f.index for f in a.add(args(5), 5.5 / 60)] == [5] and a.dropped["far_index"] == 1
    # A negative index, more chunks than points, a value of 1e38.
    assert a.add(args(-1), 6 / 60) == [] and a.dropped["bad_index"] == 1
    assert a.add(args(6, chunks=10**9), 6 / 60) == [] and a.dropped["wrong_point_count"] == 1
    huge = np.array([[1e38, 0, 0], [1, 2, 3]], "<f4").tobytes()
    (f,) = a.add(args(6, huge), 6 / 60)
    assert np.isnan(f.positions[0]).all() and np.array_equal(f.positions[1], [1, 2, 3])
    assert a.dropped["bad_value"] == 1
    # A signalling NaN is a missing sample, without a RuntimeWarning (a line on the console per datagram).
    signalling = struct.pack("<I", 0x7F800001) + np.array([0, 0, 1, 2, 3], "<f4").tobytes()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        (f,) = a.add(args(7, signalling), 7 / 60)
    assert np.isnan(f.positions[0, 0]) and np.array_equal(f.positions[1], [1, 2, 3])
    # Frames sent again at once are stale, never a restart; after a second of silence, 0 is a new take.
    assert [f for i in range(4) for f in a.add(args(i), 8 / 60)] == [] and a.dropped["old_frame"] == 4
    got = [f for i in range(3) for f in a.add(args(i), 2.0 + i / 60)]
    assert [(f.index, f.take) for f in got] == [(0, 1), (1, 1), (2, 1)] and a.new_takes == 1
    # A million chunks of one frame cannot grow memory: chunk ids are bounded by the frame's chunk count.
    b = FrameAssembler(4)
    one = np.ones((1, 3), "<f4").tobytes()
    for k in range(2000):
        b.add([0, 0.0, k % 4, 4, k % 4, one], 0.0)
    assert all(len(slot.have) <= 4 for slot in b.window.slots.values())


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    take = read_take(sample_path())
    path = tmp_path_factory.mktemp("model") / "model.npz"
    learn(take, stabilize=REFS).save(path)
    return path, take


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Outputs:
    """The processor's ``--osc-out`` (blob layout) on a socket of this process: which output frames came."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.last = -1

    def wait_for(self, index: int, timeout: float = WAIT_S) -> None:
        """Read until output frame ``index`` has come (the sender then never runs more than L frames ahead)."""
        deadline = time.monotonic() + timeout
        while self.last < index:
            left = deadline - time.monotonic()
            assert left > 0, f"output frame {index} did not come (the last was {self.last})"
            self.sock.settimeout(left)
            dgram = self.sock.recv(1 << 16)
            if OscBundle.dgram_is_bundle(dgram):
                for element in OscBundle(dgram):
                    if getattr(element, "address", None) == FRAME_OUT:
                        self.last = max(self.last, int(element.params[0]))

    def close(self) -> None:
        self.sock.close()


def start(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "stream", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


def wait_listening(proc: subprocess.Popen) -> None:
    line = proc.stderr.readline()
    assert "listening" in line, line + proc.stderr.read()


@pytest.mark.slow
def test_hostile_traffic_between_real_frames_leaves_the_output_as_a_clean_run(model_file, tmp_path):
    path, take = model_file
    frames = 160
    port = free_port()
    receiver = Outputs()
    proc = start(
        [
            "run",
            "--model",
            str(path),
            "--osc-in",
            str(port),
            "--osc-out",
            f"127.0.0.1:{receiver.port}",
            "--lookahead",
            "18",
            "--out",
            str(tmp_path / "rec.npz"),
            "--idle",
            "5",
        ]
    )
    try:
        wait_listening(proc)
        rng = np.random.default_rng(5)
        blob = np.zeros((take.points, 3), "<f4").tobytes()
        hostile = [
            b"#bundle\0" + struct.pack(">Q", 1) + struct.pack(">i", -4) + b"\0" * 8,
            bundle(s(b"/" + b"*" * 300) + s(b",")),
            bundle(s(b"/face/*") + s(b",")),
            bundle(s(b"/face/\xff") + s(b",")),
            bundle(frame_message(2**31 - 1, blob)),
            bundle(frame_message(0, blob, tags=b",hdiiib")),
            bundle(*[s(b"/x") + s(b",")] * 5000),
        ]
        nested = s(b"/face/end") + s(b",")
        for _ in range(1000):
            nested = bundle(nested)
        hostile.append(nested)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for k in range(frames):
                for dgram in encode_frame(FRAME_IN, k, k / take.fps, take.positions[k]):
                    sender.sendto(dgram, ("127.0.0.1", port))
                for _ in range(3):
                    sender.sendto(hostile[int(rng.integers(len(hostile)))], ("127.0.0.1", port))
                sender.sendto(
                    bytes(rng.integers(0, 256, size=int(rng.integers(1, 200)), dtype=np.uint8)), ("127.0.0.1", port)
                )
                if k >= 18:  # output k - L is released by frame k: wait for it, however slow the machine
                    receiver.wait_for(k - 18)
            sender.sendto(bundle(s(b"/face/end") + s(b",")), ("127.0.0.1", port))
        assert proc.wait(timeout=60) == 0, proc.stderr.read()
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        receiver.close()
    with np.load(tmp_path / "rec.npz") as rec:
        got, index = rec["positions"], rec["index"]
    assert index.tolist() == list(range(frames)), err
    clean = take.__class__(take.positions[:frames].astype("<f4").astype(np.float64), take.fps, names=take.names)
    model = __import__("offline").Model.load(path)
    want = anticipate(clean, model, horizon=18).positions
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.ptp(want))
    for word in ("unparsable", "unknown address", "bad address", "far index", "too deep", "too many messages"):
        assert f"dropping {word}" in err, err


@pytest.mark.slow
def test_ctrl_c_flushes_and_writes_the_recording_and_the_report(model_file, tmp_path):
    path, take = model_file
    port = free_port()
    rec, report = tmp_path / "rec.c3d", tmp_path / "run.json"
    outputs = Outputs()
    proc = start(
        ["run", "--model", str(path), "--osc-in", str(port), "--out", str(rec), "--report", str(report)]
        + ["--osc-out", f"127.0.0.1:{outputs.port}", "--lookahead", "12"]
    )
    try:
        wait_listening(proc)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for k in range(100):
                for dgram in encode_frame(FRAME_IN, k, k / take.fps, take.positions[k]):
                    sender.sendto(dgram, ("127.0.0.1", port))
                if k >= 12:  # output k - L is released by frame k: the processor has had every frame so far
                    outputs.wait_for(k - 12)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        outputs.close()
    assert "100 frames in, 100 out" in err, err
    back = read_take(rec)  # the recording is a take python -m offline reads: fps, names, units
    assert back.frames == 100 and back.names == take.names and back.fps == take.fps and back.units == take.units
    data = json.loads(report.read_text())
    assert data["frames"] == 100 and data["fps"] == take.fps
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "no temporary file left"


class FloatsOutputs:
    """The processor's ``--osc-out --osc-layout floats`` on a socket of this process: each frame's index and time."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.times: dict[int, float] = {}

    def wait_for(self, index: int, proc: subprocess.Popen, timeout: float = WAIT_S) -> None:
        """Read until output frame ``index`` has come; fail at once when `proc` has ended first."""
        deadline = time.monotonic() + timeout
        while index not in self.times:
            left = deadline - time.monotonic()
            assert left > 0, f"output frame {index} did not come (those that came: {sorted(self.times)[-3:]})"
            self.sock.settimeout(min(left, 0.5))
            try:
                message = OscMessage(self.sock.recv(1 << 16))
            except TimeoutError:
                assert proc.poll() is None, f"the processor ended before frame {index}: {proc.stderr.read()}"
                continue
            if message.address == "/anticipation/floats":
                self.times[int(message.params[0])] = float(message.params[1])

    def close(self) -> None:
        self.sock.close()


@pytest.mark.slow
def test_a_frame_time_past_float32_in_the_floats_layout_leaves_the_show_running(model_file, tmp_path):
    """A ``/face/frame`` whose time float32 cannot hold (1e308, an infinity) once stopped ``--osc-layout floats``
    with an OverflowError, losing the recording and the report: now that frame's time goes out as NaN, counted
    (``bad_time``), and the run goes on to a clean end with everything written."""
    path, take = model_file
    frames, lookahead, port = 40, 12, free_port()
    past = {5: 1e308, 9: -math.inf}
    receiver = FloatsOutputs()
    rec, report = tmp_path / "rec.npz", tmp_path / "run.json"
    proc = start(
        ["run", "--model", str(path), "--osc-in", str(port), "--osc-layout", "floats"]
        + ["--osc-out", f"127.0.0.1:{receiver.port}", "--lookahead", str(lookahead), "--idle", "20"]
        + ["--out", str(rec), "--report", str(report)]
    )
    try:
        wait_listening(proc)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for k in range(frames):
                for dgram in encode_frame(FRAME_IN, k, past.get(k, k / take.fps), take.positions[k]):
                    sender.sendto(dgram, ("127.0.0.1", port))
                if k >= lookahead:  # output k - L is released by frame k
                    receiver.wait_for(k - lookahead, proc)
            sender.sendto(bundle(s(b"/face/end") + s(b",")), ("127.0.0.1", port))
        for k in range(frames - lookahead, frames):  # the flush
            receiver.wait_for(k, proc)
        assert proc.wait(timeout=WAIT_S) == 0, proc.stderr.read()
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        receiver.close()
    assert f"{frames} frames in, {frames} out" in err and "bad_time 2" in err, err
    assert all(math.isnan(receiver.times[k]) for k in past)
    assert receiver.times[6] == pytest.approx(6 / take.fps)
    with np.load(rec) as r:
        assert r["index"].tolist() == list(range(frames))
    errors = json.loads(report.read_text())["sink_errors"]
    assert errors == {f"osc 127.0.0.1:{receiver.port}": {"bad_time": 2}}


@pytest.mark.slow
def test_idle_counts_from_the_start_and_bad_settings_are_one_line(model_file, tmp_path):
    path, _ = model_file
    port = free_port()
    proc = start(["run", "--model", str(path), "--osc-in", str(port), "--idle", "1"])
    # Idle from the start: it ends without a sender, and says so (a show whose sender never came did not run).
    assert proc.wait(timeout=WAIT_S) == 1
    last = proc.stderr.read().strip().splitlines()[-1]
    assert last.startswith("python -m stream: error: nothing came in") and "--idle 1 s" in last, last
    cases = [
        ["--osc-in", str(port), "--osc-out", "nosuchhost.invalid:9001"],
        ["--replay", str(sample_path()), "--out", str(tmp_path / "rec")],
        ["--replay", str(sample_path()), "--out", str(tmp_path)],
        ["--replay", str(sample_path()), "--lookahead", "1"],
    ]
    for extra in cases:
        proc = start(["run", "--model", str(path), *extra])
        assert proc.wait(timeout=60) == 2, extra
        err = proc.stderr.read().strip().splitlines()
        assert len(err) == 1 and err[0].startswith("python -m stream: error:"), err
    assert not (tmp_path / "rec").exists()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        proc = start(["run", "--model", str(path), "--osc-in", str(busy.getsockname()[1]), "--idle", "1"])
        assert proc.wait(timeout=20) == 2
        assert "in use" in proc.stderr.read()


@pytest.mark.parametrize("stabilised", [True, False])
def test_a_point_missing_from_the_start_comes_out_at_the_neutral_pose_not_at_the_origin(stabilised):
    from stream.processor import Processor

    take = read_take(sample_path())
    model = learn(take, stabilize=REFS if stabilised else ())
    x = take.positions.copy()
    x[:30, 20] = np.nan
    proc = Processor(model, 18)
    y = np.concatenate([proc.push(x), proc.close()])
    face = np.ptp(take.positions[0], axis=0).max()
    # Where it really was, it came out within 5% of the face's size (the origin is 77 cm away).
    assert np.linalg.norm(y[:30, 20] - take.positions[:30, 20], axis=1).max() < 0.05 * face


def test_a_chunk_that_disagrees_with_the_frame_being_put_together_is_dropped():
    points = 4
    a = FrameAssembler(points)
    two = np.ones((2, 3), "<f4")
    assert a.add([0, 0.0, 0, 2, 0, two.tobytes()], 0.0) == []
    # Another chunk count, or points the frame already has: dropped, the frame stays as its sender made it.
    assert a.add([0, 0.0, 1, 3, 2, (9 * two).tobytes()], 0.0) == []
    assert a.add([0, 0.0, 1, 2, 0, (9 * two).tobytes()], 0.0) == []
    assert a.dropped["wrong_point_count"] == 2
    (f,) = a.add([0, 0.0, 1, 2, 2, (2 * two).tobytes()], 0.0)
    assert f.complete and np.array_equal(f.positions, np.vstack([two, 2 * two]))


@pytest.mark.slow
def test_stabilised_stream_holds_dropped_samples_as_offline_does(shared_data):
    import offline
    from stream.processor import Processor

    take = offline.read_take(shared_data / "animface" / "AnimFace_Cheeks.npz")
    model = offline.learn(take, stabilize=("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop"))
    x = take.positions.copy()
    x[0, 5] = np.nan  # missing before it was ever seen, then dropped again, then a whole frame lost
    x[200:203, 5] = np.nan
    x[300:302] = np.nan
    off = offline.anticipate(dataclasses.replace(take, positions=x), model, horizon=18).positions
    proc = Processor(model, 18)
    out = np.concatenate([proc.push(x), proc.close()])
    np.testing.assert_allclose(out, off, rtol=0, atol=1e-9 * np.ptp(off, axis=0).max())


def test_frame_arguments_read_what_python_osc_reads_on_every_hostile_kind():
    """The frame's arguments are read with one struct call; python-osc's OscMessage is the second reader. Every
    element of every fuzz kind's datagrams (and valid frames) that reaches the arguments gives the same values, or
    both refuse it (python-osc takes a negative blob size for a slice from the end: refused here)."""
    import tools.fuzz_osc as fz

    rng = np.random.default_rng(7)
    points = 41
    positions = rng.normal(0.0, 10.0, (points, 3)).astype(np.float32)
    valid = [frame_message(99, positions.tobytes()), frame_message(99, positions[:20].tobytes(), chunks=2)]
    head = s(b"/face/frame") + s(b",idiiib")
    compared = refused = 0
    for kind in fz.KINDS:
        ctx = fz.Context(100, points, positions, 1.5, tuple(valid), ((0, 20), (20, 21)), kind.mid_frame)
        datagrams = [kind.make(rng, dataclasses.replace(ctx, position=i)).data for i in range(60)]
        for data in datagrams + valid:
            try:
                elements = osc_in.elements(memoryview(data))
            except osc_in.Dropped:
                continue
            for element in elements:
                if not element.startswith(head) or len(element) % 4:
                    continue
                size = struct.unpack_from(">i", element, len(head) + 24)[0] if len(element) >= len(head) + 28 else 0
                try:
                    theirs = list(OscMessage(element).params)
                except Exception:  # noqa: BLE001 - python-osc refuses it
                    theirs = None
                try:
                    ours = osc_in.message(element)[1]
                except osc_in.Dropped as d:
                    assert d.reason == "unparsable" and (theirs is None or size < 0), kind.name
                    refused += 1
                    continue
                assert theirs is not None and size >= 0, kind.name
                assert [type(v) for v in ours] == [type(v) for v in theirs], kind.name
                assert ours[:5] == theirs[:5] or all(
                    a == b or (a != a and b != b) for a, b in zip(ours[:5], theirs[:5], strict=True)
                ), kind.name
                assert ours[5] == theirs[5], kind.name
                compared += 1
    assert compared > 300 and refused > 5
