"""A sender is a sender (issue 16): each attack on the live inputs' sequence, fed to the source directly with the
arrival times given (deterministic, no network), then the worst of them against ``python -m stream run`` processes
over 127.0.0.1.

A take follows one sender (its address, and for Live Link its subject) chosen by agreement; another's datagrams are
``other_sender``; ``/face/end`` counts only from the followed sender at or after its last frame; duplicates are
stale, reordering within the window is re-sequenced; a jump or a restart is followed only after agreeing frames or
silence. So one datagram can neither end, restart, freeze nor shift the take.
"""

from __future__ import annotations

import socket
import struct
import subprocess
import time

import numpy as np
import pytest

from offline import Model, anticipate, learn, read_take
from offline.blendshapes import ARKIT_NAMES, WEIGHT_UNITS
from offline.options import SAMPLE_REFS, sample_path
from offline.take import Take
from stream.livelink import packet as llu
from stream.livelink.link import LlfSource
from stream.osc import datagram as osc_in
from stream.osc.source import END_GRACE_S, FaceSource
from stream.osc.wire import FRAME_IN, encode_end, encode_frame
from stream.sequence import QUIET_S, SILENCE_S
from stream.vmc import messages as vmc
from stream.vmc.link import VmcSource
from tests.weight_takes import start_run

SENDER = ("127.0.0.1", 40000)  # the real sender
OTHER = ("127.0.0.1", 40001)  # another socket on the machine
DT = 1 / 60
POINTS = 5
RNG = np.random.default_rng(16)
FACE = RNG.normal(0.0, 10.0, (900, POINTS, 3))
END = encode_end()


def frame(k: int, positions: np.ndarray | None = None) -> memoryview:
    x = FACE[k % len(FACE)] if positions is None else positions
    (d,) = encode_frame(FRAME_IN, k, k * DT, x)
    return memoryview(d)


class Run:
    """A source fed by the test: ``send`` a datagram from a sender, a tick after each, the frames gathered."""

    def __init__(self, source) -> None:
        self.source = source
        self.out: list = []
        self.t = 0.0

    def send(self, data, sender=SENDER, dt: float = 0.0) -> None:
        self.t += dt
        self.out += self.source.feed(memoryview(data), sender, self.t)
        self.out += self.source.tick(self.t)

    def finish(self) -> list:
        return self.out + self.source.finish()


def assert_take(frames, count: int) -> None:
    """`frames` are the real sender's `count` frames, in order, each as it sent it, in one take."""
    assert [f.index for f in frames] == list(range(count))
    assert {f.take for f in frames} == {0}
    got = np.array([f.positions for f in frames])
    np.testing.assert_array_equal(got, FACE[:count].astype("<f4").astype(np.float64))


# --- /face/frame -------------------------------------------------------------------------------------------------


def test_a_spoofed_face_end_ends_nothing():
    run = Run(FaceSource(POINTS))
    for k in range(720):
        run.send(frame(k), dt=DT)
        if k == 200:
            run.send(END, OTHER)  # another sender's end: counted, unread
            run.send(END)  # the sender's own address, spoofed: the frames go on past it, so it was not its end
    assert not run.source.ended
    run.send(END, dt=DT)  # the real end: the take ends once no frame comes after it
    run.send(b"", OTHER, dt=END_GRACE_S / 2)
    assert not run.source.ended
    run.send(b"", OTHER, dt=END_GRACE_S / 2)
    assert run.source.ended
    assert_take(run.finish(), 720)
    assert run.source.dropped == {"other_sender": 3, "early_end": 1}


def test_an_end_that_overtook_the_last_frames_ends_the_take_after_them():
    run = Run(FaceSource(POINTS))
    for k in range(10):
        run.send(frame(k), dt=DT)
    run.send(END, dt=DT)
    run.send(frame(11), dt=0.001)  # overtaken on the way (and 10 lost)
    run.send(frame(10), dt=0.001)
    run.source.tick(run.t + END_GRACE_S)
    assert run.source.ended
    assert_take(run.finish(), 12)
    assert run.source.dropped == {}


def test_duplicates_and_reordering_never_start_a_new_take():
    run = Run(FaceSource(POINTS))
    order = list(range(100)) + [97, 98, 99]  # a burst delivered again
    order += [100, 103, 101, 102, 104]  # reordered on the way
    order += [105, 106, 107, 106, 108, 112, 109, 110, 111] + list(range(113, 720))
    for k in order:
        run.send(frame(k), dt=DT)
    assert_take(run.finish(), 720)
    assert run.source.dropped == {"old_frame": 4}


def test_a_far_ahead_frame_before_the_show_is_not_frame_0():
    for spoofer in (OTHER, SENDER):
        run = Run(FaceSource(POINTS))
        run.send(frame(10**6, np.zeros((POINTS, 3))), spoofer)
        for k in range(100):
            run.send(frame(k), dt=DT)
        assert_take(run.finish(), 100)
        assert run.source.dropped == {"other_sender" if spoofer == OTHER else "far_index": 1}


def test_far_ahead_frames_and_a_stale_one_at_120_a_second_do_not_lock_the_sender_out():
    for spoofer in (OTHER, SENDER):
        run = Run(FaceSource(POINTS))
        attack = [frame(5000 + j, np.zeros((POINTS, 3))) for j in range(3)]
        for k in range(720):
            run.send(frame(k), dt=DT)
            if 100 <= k < 400:  # two datagrams a frame: three far ahead, then a stale one, over and over
                for j in (2 * k) % 4, (2 * k + 1) % 4:
                    run.send(attack[j] if j < 3 else frame(k - 5, np.zeros((POINTS, 3))), spoofer, dt=DT / 2)
        assert_take(run.finish(), 720)
        assert sum(run.source.dropped.values()) == 600


def test_a_flood_before_the_show_does_not_take_it():
    run = Run(FaceSource(POINTS))
    junk = [b"\x00junk", END, b"#bundle\x00" + bytes(12)]
    index = np.random.default_rng(1).integers(0, 1000, 3000)
    for j in range(3000):  # frames of any number among junk, 20,000 a second, and a burst of frames that agree
        run.send(frame(int(index[j])) if j % 4 else junk[j % 3], OTHER, dt=0.00005)
    for k in range(3):
        run.send(frame(500 + k), ("127.0.0.1", 40002))
    for k in range(100):
        run.send(frame(k), dt=DT)
    assert_take(run.finish(), 100)
    assert run.source.dropped.keys() == {"other_sender", "unparsable"}


def test_frames_of_other_numbers_from_the_senders_address_before_the_show_cost_none_of_its_frames():
    run = Run(FaceSource(POINTS))
    for k in range(100):
        run.send(frame(k), dt=DT)
        if k < 5:
            run.send(frame(2**31 - 1, np.zeros((POINTS, 3))))  # a stray (a forged one, or a bad sender's)
    assert_take(run.finish(), 100)
    assert run.source.dropped == {"far_index": 5}


def test_a_sender_that_restarts_is_followed_after_agreement_or_silence():
    run = Run(FaceSource(POINTS))
    for k in range(200):
        run.send(frame(k), dt=DT)
    for k in range(3):  # it counts from 0 again, the old count quiet: a new take at the third agreeing frame
        run.send(frame(k), dt=QUIET_S + 0.01 if k == 0 else DT)
    assert [(f.index, f.take) for f in run.out[-3:]] == [(0, 1), (1, 1), (2, 1)]
    run.send(frame(0), dt=SILENCE_S + 0.1)  # after a silent second: at once
    assert (run.out[-1].index, run.out[-1].take) == (0, 2)
    # Another sender after that silence is followed too, after agreement, as a new take.
    for k in range(3):
        run.send(frame(k), OTHER, dt=SILENCE_S + 0.1 if k == 0 else DT)
    assert [(f.index, f.take) for f in run.out[-3:]] == [(0, 3), (1, 3), (2, 3)]
    run.send(frame(1))  # the first one again: another sender now
    assert run.source.dropped == {"other_sender": 1}


def test_a_flood_from_another_sender_is_counted_unread():
    run = Run(FaceSource(POINTS))
    for k in range(3):
        run.send(frame(k), dt=DT)
    calls = []
    real = osc_in.elements
    osc_in.elements = lambda data, *a: calls.append(1) or real(data, *a)  # type: ignore[assignment]
    try:
        for junk in (b"\x00" * 9000, END, frame(4).tobytes(), b"#bundle\x00" * 8):
            for _ in range(250):
                run.send(junk, OTHER)
    finally:
        osc_in.elements = real  # type: ignore[assignment]
    assert calls == [] and run.source.dropped == {"other_sender": 1000}


def test_a_flood_of_junk_with_consistent_frames_in_it_loses_to_the_sender():
    # From the show's start, beside the real sender: a source sending its own consistent frames (40, 41, ...), each
    # among nine junk datagrams and a little ahead of the real one's. Its frames agree with one another, but while
    # the two compete its junk counts against it.
    run = Run(FaceSource(POINTS))
    for k in range(100):
        run.send(frame(40 + k), OTHER, dt=DT / 2)
        for _ in range(9):
            run.send(b"\x00" * 64, OTHER)
        run.send(frame(k), dt=DT / 2)
    run.out += run.source.finish()
    assert_take(run.out, 100)
    assert run.source.dropped["other_sender"] >= 97 * 10


def test_junk_from_the_senders_own_address_alone_does_not_stop_it_being_followed():
    # Nobody competes: the sender is judged on its frames (junk forged with its address is counted and dropped).
    run = Run(FaceSource(POINTS))
    for k in range(30):
        run.send(frame(k), dt=DT)
        for _ in range(9):
            run.send(b"\x00" * 64)
    assert [f.index for f in run.out] == list(range(30 - len(run.out), 30)) and len(run.out) >= 27


def test_a_bundle_of_empty_bundles_is_counted_after_a_bounded_walk(monkeypatch):
    header = b"#bundle\x00" + struct.pack(">Q", 1)
    empties = header + (struct.pack(">i", 16) + header) * ((65000 - 16) // 20)
    steps = []
    real = osc_in._SIZE

    class Counting:
        def unpack_from(self, data, pos):
            steps.append(pos)
            return real.unpack_from(data, pos)

    monkeypatch.setattr(osc_in, "_SIZE", Counting())
    with pytest.raises(osc_in.Dropped, match="too_many_messages"):
        osc_in.elements(empties)
    assert len(steps) <= osc_in.MAX_BUNDLES  # a few element sizes read, not 3,249
    with pytest.raises(osc_in.Dropped, match="empty_bundle"):
        osc_in.elements(header + (struct.pack(">i", 16) + header) * 3)
    steps.clear()
    with pytest.raises(osc_in.Dropped, match="too_many_messages"):
        osc_in.elements(header + (struct.pack(">i", 8) + b"/a\x00\x00,\x00\x00\x00") * 5000)
    assert len(steps) == osc_in.MAX_MESSAGES + 1


# --- Live Link Face ---------------------------------------------------------------------------------------------


def packet(k: int, subject: str = "iPhone", weights=None) -> bytes:
    w = np.full(52, (k % 100) / 100) if weights is None else weights
    return llu.encode_packet(llu.LiveLinkFrame(subject, "phone", 1000 + k, 0.0, (60, 1), w, np.zeros(9)))


def assert_timeline(frames, count: int) -> None:
    assert [f.index for f in frames] == list(range(count))
    assert [f.extra.packet.frame for f in frames] == [1000 + k for k in range(count)]


def test_another_subjects_packet_before_the_phones_first_leaves_the_phone_followed():
    for other in (SENDER, OTHER):  # from the phone's address or another
        run = Run(LlfSource(["jawOpen"], fps=60.0))
        run.send(packet(-50, "Other"), other)
        for k in range(755):
            run.send(packet(k), dt=DT)
        assert_timeline(run.finish(), 755)
        assert run.source.dropped == {"other_subject" if other == SENDER else "other_sender": 1}
        assert run.source.subject == "iPhone"


def test_the_phones_subject_far_ahead_drops_one_packet_and_shifts_nothing():
    for spoofer in (SENDER, OTHER):
        run = Run(LlfSource(["jawOpen"], fps=60.0))
        for k in range(200):
            run.send(packet(k), dt=DT)
            if k in (50, 120):
                run.send(packet(k + 30 if k == 50 else k + 10**6, weights=np.zeros(52)), spoofer)
        assert_timeline(run.finish(), 200)
        assert run.source.dropped == {"far_frame" if spoofer == SENDER else "other_sender": 2}


def test_live_link_duplicates_and_reordering_are_re_sequenced():
    run = Run(LlfSource(["jawOpen"], fps=60.0))
    for k in [*range(50), 47, 48, 49, 50, 53, 51, 52, *range(54, 100)]:
        run.send(packet(k), dt=DT)
    assert_timeline(run.finish(), 100)
    assert run.source.dropped == {"stale": 3}


# --- VMC -----------------------------------------------------------------------------------------------------------


def test_vmc_follows_one_sender():
    run = Run(VmcSource(["jawOpen"]))
    for k in range(3):
        for d in vmc.encode_frame(["jawOpen", "Joy"], np.array([k / 10, 1.0]), k * DT):
            run.send(d, dt=DT)
    assert [f.index for f in run.out] == [0, 1, 2]
    for d in vmc.encode_frame(["jawOpen"], np.array([0.9]), 0.0):
        run.send(d, OTHER)  # another sender's frame: counted, unread
    assert run.source.dropped == {"other_sender": 1}


def test_vmc_bounds_the_names_it_analyses_and_the_bundles_it_walks(monkeypatch):
    run = Run(VmcSource(["jawOpen"]))
    for k in range(3):
        for d in vmc.encode_frame(["jawOpen", "Joy"], np.array([k / 10, 1.0]), k * DT):
            run.send(d, dt=DT)
    # 10,000 names never seen: each looked up at most once, the table bounded, past it counted and dropped.
    from stream.vmc import frames as vmc_frames

    looked = []
    real = vmc_frames._spelled
    monkeypatch.setattr(vmc_frames, "_spelled", lambda n: looked.append(n) or real(n))
    names = [f"clip{k}" for k in range(10_000)]
    for j in range(0, len(names), 80):
        for d in vmc.encode_frame(["jawOpen", *names[j : j + 80]], np.full(81, 0.5), 0.0, max_bundle=8192):
            run.send(d, dt=DT / 100)
            assert len(looked) <= vmc.MAX_NEW * (j // 80 + 1)  # a few new names a datagram, the rest later
    assert len(looked) == vmc.MAX_KNOWN - 1  # Joy was known already
    assert run.source.dropped["name_table_full"] == 10_000 - len(looked)
    assert np.isfinite(run.out[-1].positions[0, 0])  # the model's channel still comes
    # An 8 KB bundle of 200 messages is refused after a bounded walk.
    flood = vmc._pack([vmc.blend_message(f"x{k}", 0.5).dgram for k in range(200)], 8192)[0]
    run.send(flood)
    assert run.source.dropped["too_many_messages"] == 1 and len(flood) > 7000


# --- --idle ---------------------------------------------------------------------------------------------------------


class NoDriver:
    """A driver that keeps nothing (``stream.receive.Drives``)."""

    received = emitted = plan_count = aborted = 0
    plans: list = []

    def push(self, index, time_s, positions, extra=None) -> None:
        self.received += 1

    def tick(self) -> None:
        pass

    def close(self, pace_s: float = 0.0) -> None:
        pass


def test_the_receive_loop_idles_on_valid_frames_only():
    from stream.receive import receive

    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk,
    ):
        sock.bind(("127.0.0.1", 0))
        turns = []

        def should_stop() -> bool:  # every turn of the loop: junk on the socket, so it is never quiet for long
            junk.sendto(b"\x00 junk", sock.getsockname())
            turns.append(1)
            return len(turns) > 10**6

        result = receive(FaceSource(POINTS), sock, NoDriver, [], 60.0, idle_s=0.3, should_stop=should_stop)
    assert not result.stopped and result.received == 0 and result.dropped["unparsable"] > 2


# --- python -m stream run over 127.0.0.1 ----------------------------------------------------------------------------

WAIT_S = 60.0  # the ceiling of a wait on an event, never a pace


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    take = read_take(sample_path())
    path = tmp_path_factory.mktemp("model") / "model.npz"
    learn(take, stabilize=tuple(SAMPLE_REFS.split(","))).save(path)
    return path, take


def read_outputs(sock: socket.socket, until, timeout: float = WAIT_S) -> dict[int, np.ndarray]:
    """``/anticipation/frame`` (one chunk each) read from `sock` until `until(frames)` holds."""
    from pythonosc.osc_packet import OscPacket

    frames: dict[int, np.ndarray] = {}
    deadline = time.monotonic() + timeout
    while not until(frames):
        left = deadline - time.monotonic()
        assert left > 0, f"{len(frames)} output frames came, the last {max(frames, default=None)}"
        sock.settimeout(left)
        for m in OscPacket(sock.recv(1 << 16)).messages:
            if m.message.address == "/anticipation/frame":
                index, _, _, _, _, blob = m.message.params
                frames[index] = np.frombuffer(blob, "<f4").reshape(-1, 3)
    return frames


@pytest.mark.slow
def test_the_attacks_on_a_real_run_leave_its_output_as_a_clean_run(model_file, tmp_path):
    path, take = model_file
    frames, lookahead = 400, 12
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    rx.bind(("127.0.0.1", 0))
    proc, port = start_run(path, "--osc-in", "listening for /face/frame", lookahead, "--osc-out",
                           f"127.0.0.1:{rx.getsockname()[1]}", "--report", str(tmp_path / "run.json"))  # fmt: skip
    to = ("127.0.0.1", port)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    zeros = np.zeros((take.points, 3))
    out: dict[int, np.ndarray] = {}
    try:
        attacker.sendto(encode_frame(FRAME_IN, 10**6, 0.0, zeros)[0], to)  # before the show
        order = [*range(150), 147, 148, 149]  # a duplicate burst
        order += [*range(150, 200), 200, 203, 201, 202, *range(204, frames)]  # reordered
        for j, k in enumerate(order):
            for d in encode_frame(FRAME_IN, k, k / take.fps, take.positions[k]):
                sender.sendto(d, to)
            if k == 100:
                attacker.sendto(END, to)
            if 250 <= k < 300:
                for a in (5000 + k, 5001 + k, 5002 + k, k - 3):  # far ahead three times, then stale
                    attacker.sendto(encode_frame(FRAME_IN, a, 0.0, zeros)[0], to)
            if k - lookahead >= 0 and j % 20 == 0:  # output k - L is released by input k: never far ahead
                out |= read_outputs(rx, lambda got, want=k - lookahead - 8: max(got, default=-1) >= want)
        sender.sendto(END, to)
        out |= read_outputs(rx, lambda got: len(got | out) >= frames)
        assert proc.wait(timeout=WAIT_S) == 0
        err = proc.stderr.read()
    finally:
        for s in (rx, sender, attacker):
            s.close()
        if proc.poll() is None:
            proc.kill()
    assert f"{frames} frames in, {frames} out" in err, err
    assert sorted(out) == list(range(frames))
    want = anticipate(Take(take.positions[:frames].astype("<f4").astype(np.float64), take.fps, names=take.names),
                      Model.load(path), horizon=lookahead).positions  # fmt: skip
    np.testing.assert_allclose(np.array([out[k] for k in range(frames)]), want, rtol=2**-23, atol=1e-9 * np.ptp(want))
    import json

    dropped = json.loads((tmp_path / "run.json").read_text())["dropped"]
    assert dropped == {"other_sender": 1 + 1 + 200, "old_frame": 3}, dropped


@pytest.mark.slow
def test_the_phone_stays_followed_beside_another_subject_and_spoofed_packets(tmp_path):
    names = list(ARKIT_NAMES)
    rng = np.random.default_rng(3)
    w = np.clip(np.cumsum(rng.normal(0, 0.02, (400, 52)), axis=0) + 0.3, 0, 1)
    positions = np.zeros((400, 52, 3))
    positions[:, :, 0] = w
    learn(Take(positions, 60.0, names=names, units=WEIGHT_UNITS)).save(tmp_path / "face.npz")
    lookahead = 12
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(WAIT_S)
    proc, port = start_run(tmp_path / "face.npz", "--llf-in", "listening for Live Link Face packets", lookahead,
                           "--llf-out", f"127.0.0.1:{rx.getsockname()[1]}")  # fmt: skip
    to = ("127.0.0.1", port)
    phone = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    got = []
    try:
        attacker.sendto(packet(0, "Other"), to)  # another subject before the phone's first
        for k in range(300):
            phone.sendto(packet(k, weights=w[k]), to)
            if k in (100, 150):
                attacker.sendto(packet(k + (30 if k == 100 else 10**6)), to)  # the phone's subject, far ahead
            while len(got) < k + 1 - lookahead:
                got.append(llu.decode_packet(rx.recv(1 << 16)))
        proc.send_signal(2)
        while len(got) < 300:
            got.append(llu.decode_packet(rx.recv(1 << 16)))
        assert proc.wait(timeout=WAIT_S) == 0
        err = proc.stderr.read()
    finally:
        for s in (rx, phone, attacker):
            s.close()
        if proc.poll() is None:
            proc.kill()
    assert "300 frames in, 300 out" in err and "dropped: other_sender 3" in err, err
    assert [g.frame for g in got] == [1000 + k for k in range(300)] and {g.subject for g in got} == {"iPhone"}


@pytest.mark.slow
def test_idle_counts_valid_frames_only(model_file):
    path, take = model_file
    proc, port = start_run(path, "--osc-in", "listening for /face/frame", 12, "--idle", "2")
    started = time.monotonic()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk:
        for k in range(3):
            for d in encode_frame(FRAME_IN, k, k / take.fps, take.positions[k]):
                junk.sendto(d, ("127.0.0.1", port))
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        while proc.poll() is None and time.monotonic() - started < WAIT_S:
            junk.sendto(b"\x00 junk", ("127.0.0.1", port))  # every half second: it keeps nothing alive,
            other.sendto(encode_frame(FRAME_IN, 7, 0.0, take.positions[7])[0], ("127.0.0.1", port))  # nor this
            try:
                proc.wait(timeout=0.5)
            except subprocess.TimeoutExpired:
                pass
        other.close()
    assert proc.wait(timeout=WAIT_S) == 0
    err = proc.stderr.read()
    assert "3 frames in, 3 out" in err and "unparsable" in err and "other_sender" in err, err
