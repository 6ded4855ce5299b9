"""VMC in and out of the live processor (stream.vmc.link): the source and sink alone, then ``python -m stream run
--vmc-in ... --vmc-out ...`` in its own process against liblo (C, through pyliblo3) on 127.0.0.1.

liblo sends VMC bundles built here by hand from a real Live Link Face CSV, and a liblo server receives
``--vmc-out``: the weights must equal ``offline.anticipate`` for the same model and horizon (float32), exactly
``L`` frames late, with the bone messages and the clips the model has not delayed with their frame. Bad traffic
is counted by reason; Ctrl-C flushes the last ``L`` frames.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.osc_packet import OscPacket

from offline import Take, anticipate, learn
from offline.blendshapes import ARKIT_NAMES, EPIC_NAMES, canonical
from stream.receive import Emitted
from stream.vmc import messages as vmc
from stream.vmc.link import VmcSink, VmcSource
from stream.weight_frames import Carried
from tests.weight_takes import csv_take, float32_take, start_run

ROOT = Path(__file__).resolve().parents[1]
F32 = 4 * np.finfo(np.float32).eps
SENDER = ("127.0.0.1", 39540)  # the sender's address, as recvfrom gives it


def test_the_source_maps_names_and_carries_the_rest() -> None:
    src = VmcSource(["eyeBlinkLeft", "jawOpen", "mouthClose"], agree=1)  # followed at its first frame
    data = vmc.encode_frame(["EyeBlinkLeft", "JawOpen", "Joy", "tongueOut"], np.array([0.25, 0.5, 1.0, 0.125]), 0.0)
    bone = vmc.encode_messages([(vmc.BONE_POS, ["Head", 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0])])
    frames = [f for d in [*bone, *data] for f in src.feed(memoryview(d), SENDER, 10.0)]
    (f,) = frames
    assert f.index == 0 and f.time_s == 0.0
    np.testing.assert_array_equal(f.positions[:2], [[0.25, 0, 0], [0.5, 0, 0]])
    assert np.isnan(f.positions[2]).all()  # a channel the frame lacks is a missing sample
    assert f.extra.names == ["Joy", "tongueOut"] and f.extra.values.tolist() == [1.0, 0.125]
    assert f.extra.messages == [(vmc.BONE_POS, ["Head", 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0])]
    assert src.passed == {"unknown_names": 2} and src.dropped == {}
    (g,) = [
        g for d in vmc.encode_frame(["jawOpen"], np.array([0.75]), 0.0) for g in src.feed(memoryview(d), SENDER, 10.5)
    ]
    assert g.index == 1 and g.time_s == 0.5


def test_the_sink_sends_the_output_then_the_carried_clips_and_bones() -> None:
    sink = VmcSink(("127.0.0.1", 9), ["eyeBlinkLeft", "jawOpen"])
    carried = Carried(
        ["Joy"], np.array([1.0]), messages=[(vmc.BONE_POS, ["Head", *[0.5] * 7])], presets={"eyeBlinkLeft": "Blink_L"}
    )
    positions = np.array([[0.25, 0, 0], [0.5, 0, 0]], dtype=float)
    out = sink.datagrams(Emitted(3, 0.05, positions, np.zeros(1), [], extra=carried))
    messages = [(m.message.address, m.message.params) for d in out for m in OscPacket(d).messages]
    assert messages == [
        (vmc.BLEND_VAL, ["Blink_L", 0.25]),  # under the preset it came as
        (vmc.BLEND_VAL, ["JawOpen", 0.5]),  # Perfect Sync's spelling
        (vmc.BLEND_VAL, ["Joy", 1.0]),
        (vmc.BLEND_APPLY, []),
        (vmc.TIME, [pytest.approx(0.05)]),
        (vmc.OK, [1]),
        (vmc.BONE_POS, ["Head", *[0.5] * 7]),
    ]
    plain = sink.datagrams(Emitted(4, 0.0, positions, np.zeros(1), []))
    assert plain == vmc.encode_frame(["eyeBlinkLeft", "jawOpen"], positions[:, 0], 0.0)
    sink.close()


def test_the_sink_leaves_out_what_vmc_cannot_carry_and_counts_it() -> None:
    """A weight past float32 or infinite, a clip or preset name VMC cannot carry, a bone with a 1300-byte name, a nil
    name or an array for a name, a time past float32: left out, the rest sent; counted by reason."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))  # a port that listens: nothing is refused
    sink = VmcSink(rx.getsockname(), ["eyeBlinkLeft", "jawOpen"])
    pose = [0.5] * 7
    carried = Carried(
        ["Joy", "x" * 200, "Fun"],
        np.array([1.0, 1.0, np.inf]),
        messages=[
            (vmc.BONE_POS, ["b" * 1300, *pose]),
            (vmc.BONE_POS, [None, *pose]),
            (vmc.BONE_POS, [["x"], *pose]),
            (vmc.BONE_POS, ["Neck", *pose, None, [1.0]]),
        ],
        presets={"eyeBlinkLeft": "p" * 129},
    )
    positions = np.array([[0.25, 0, 0], [1e39, 0, 0]], dtype=float)
    out, counts = sink.encoded(Emitted(3, 3e38 * 10, positions, np.zeros(1), [], extra=carried))
    messages = [(m.message.address, m.message.params) for d in out for m in OscPacket(d).messages]
    assert messages == [
        (vmc.BLEND_VAL, ["Joy", 1.0]),
        (vmc.BLEND_APPLY, []),
        (vmc.OK, [1]),
        (vmc.BONE_POS, ["Neck", *pose, None]),
    ]
    assert counts == {"dropped_value": 2, "bad_time": 1, "dropped_message": 5}
    sink.send(Emitted(3, 3e38 * 10, positions, np.zeros(1), [], extra=carried))
    assert sink.out_of_range == counts and sink.sent == 1
    with pytest.raises(ValueError, match="vmc-out: the model's channel"):
        VmcSink(("127.0.0.1", 9), ["jawOpen", "n" * 200])
    sink.close()
    rx.close()


# ------------------------------------------------------------------------------------- against liblo, live

lo = pytest.importorskip("pyliblo3")


def start(model_path: Path, lookahead: int, *extra: str) -> tuple[subprocess.Popen, int]:
    return start_run(model_path, "--vmc-in", "listening for /VMC/Ext/Blend/Val", lookahead, *extra)


def frame_bundles(names: list[str], values: np.ndarray, j: int) -> list:
    """One frame as a VMC sender lays it out, built by hand: a Head bone whose x is the frame number, then the
    clips (Perfect Sync spelling, and Joy = j / 1000 which no model has) in bundles of about 1200 bytes, then
    Apply and the time."""
    messages = [lo.Message(vmc.BONE_POS, ("s", "Head"), ("f", float(j)), *[("f", 0.0)] * 5, ("f", 1.0))]
    messages += [
        lo.Message(vmc.BLEND_VAL, ("s", EPIC_NAMES[ARKIT_NAMES.index(n)]), ("f", float(v)))
        for n, v in zip(names, values, strict=True)
    ]
    messages += [
        lo.Message(vmc.BLEND_VAL, ("s", "Joy"), ("f", j / 1000)),
        lo.Message(vmc.BLEND_APPLY),
        lo.Message(vmc.TIME, ("f", j / 60)),
    ]
    return [lo.Bundle(*messages[k : k + 22]) for k in range(0, len(messages), 22)]


class Marionette:
    """A liblo server collecting ``--vmc-out``: per Apply a frame of clip values, then the bones that follow it."""

    def __init__(self):
        self.server = lo.Server()
        self.values: dict[str, float] = {}
        self.frames: list[dict[str, float]] = []
        self.bones: list[list] = []
        self.server.add_method(vmc.BLEND_VAL, "sf", lambda p, a, t, s: self.values.__setitem__(a[0], a[1]))
        self.server.add_method(vmc.BLEND_APPLY, None, self._apply)
        self.server.add_method(vmc.BONE_POS, None, lambda p, a, t, s: self.bones[-1].append(a))

    def _apply(self, path, args, types, src):
        self.frames.append(self.values)
        self.values = {}
        self.bones.append([])

    def wait(self, until, timeout: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout
        while not until():
            if time.monotonic() > deadline:
                return False
            self.server.recv(20)
        return True


class FloatsPeer:
    """A liblo server collecting ``--osc-out --osc-layout floats``: the frames and the info."""

    def __init__(self):
        self.server = lo.Server()
        self.frames: dict[int, list[float]] = {}
        self.info: list[list] = []
        self.stats: list[list] = []
        self.server.add_method("/anticipation/floats", None, lambda p, a, t, s: self.frames.__setitem__(a[0], a[5:]))
        self.server.add_method("/anticipation/info", None, lambda p, a, t, s: self.info.append(a))
        self.server.add_method("/anticipation/stats", None, lambda p, a, t, s: self.stats.append(a))

    def drain(self, wait_ms: int = 20) -> None:
        while self.server.recv(wait_ms):
            pass


@pytest.mark.slow
def test_real_take_through_liblo_vmc_in_and_out(shared_data, tmp_path):
    cal = csv_take(shared_data / "arkit" / "MySlate_15_Vislabs_iPhone.csv")
    take = float32_take(cal, 400)
    model = learn(cal)
    model.save(tmp_path / "model.npz")
    lookahead = 18
    expected = anticipate(take, model, horizon=lookahead)
    assert expected.plans, "the take should plan at least one anticipation"
    peer, floats = Marionette(), FloatsPeer()
    proc, port = start(
        tmp_path / "model.npz",
        lookahead,
        "--vmc-out",
        f"127.0.0.1:{peer.server.port}",
        "--osc-out",
        f"127.0.0.1:{floats.server.port}",
        "--osc-layout",
        "floats",
        "--report",
        str(tmp_path / "run.json"),
    )
    target = lo.Address("127.0.0.1", port)
    names = list(model.names)
    try:
        for j in range(take.frames):
            for b in frame_bundles(names, take.positions[j, :, 0], j):
                lo.send(target, b)
            if j >= lookahead:
                assert peer.wait(lambda j=j: len(peer.frames) >= j - lookahead + 1), proc.stderr.read()[-2000:]
            if j % 10 == 0:
                peer.server.recv(5)  # give an early frame the chance to show up
            assert len(peer.frames) == max(j - lookahead + 1, 0), (j, len(peer.frames))  # exactly L frames late
            floats.server.recv(0)
        proc.send_signal(signal.SIGINT)  # a stop flushes the last L frames
        assert peer.wait(lambda: len(peer.frames) == take.frames and len(peer.bones[-1]) == 1)
        assert proc.wait(timeout=30) == 0
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    floats.drain()
    got = np.array([[f[EPIC_NAMES[ARKIT_NAMES.index(n)]] for n in names] for f in peer.frames])
    want = expected.positions[:, :, 0]
    np.testing.assert_allclose(got, want, rtol=0, atol=F32 * max(1.0, np.abs(want).max()))
    for k, (frame, bones) in enumerate(zip(peer.frames, peer.bones, strict=True)):
        assert canonical("Joy") is None and frame["Joy"] == np.float32(k / 1000)  # passed through, delayed
        assert len(bones) == 1 and bones[0][0] == "Head" and bones[0][1] == k  # the head stays with its face
    np.testing.assert_allclose(
        np.array([floats.frames[k] for k in range(take.frames)]), want, rtol=0, atol=F32 * max(1.0, np.abs(want).max())
    )
    assert floats.info and floats.info[0][:5] == ["weights", "weight", pytest.approx(model.fps), lookahead, 52]
    assert floats.info[0][8:] == names
    assert f"{take.frames} frames in, {take.frames} out" in err, err
    assert f"passed through unanalysed: {take.frames} values of blendshape names the model has not" in err, err
    report = json.loads((tmp_path / "run.json").read_text())
    assert report["passed_through"] == {"unknown_names": take.frames} and report["dropped"] == {}
    assert len(report["targets"]) == len(expected.plans)


def raw_val(name: bytes, tags: bytes, arg: bytes) -> bytes:
    def s(b: bytes) -> bytes:
        b += b"\x00"
        return b + b"\x00" * (-len(b) % 4)

    return s(b"/VMC/Ext/Blend/Val") + s(tags) + s(name) + arg


def _osc(address: str, *args: tuple) -> bytes:
    b = OscMessageBuilder(address)
    for value, tag in args:
        b.add_arg(value, tag)
    return b.build().dgram


@pytest.mark.slow
def test_bad_vmc_traffic_is_counted_by_reason_and_the_frames_go_on(tmp_path):
    rng = np.random.default_rng(3)
    t = np.arange(240)
    weights = np.clip(0.5 + 0.4 * np.sin(t[:, None] / 9.0 + np.arange(52)) + 0.02 * rng.normal(size=(240, 52)), 0, 1)
    positions = np.zeros((240, 52, 3))
    positions[:, :, 0] = weights
    take = Take(positions, 60.0, names=list(ARKIT_NAMES), units="weight")
    learn(take).save(tmp_path / "model.npz")
    peer, floats = Marionette(), FloatsPeer()
    report = tmp_path / "run.json"
    proc, port = start(
        tmp_path / "model.npz",
        6,
        "--vmc-out",
        f"127.0.0.1:{peer.server.port}",
        "--report",
        str(report),
        "--idle",
        "1",
        "--osc-out",
        f"127.0.0.1:{floats.server.port}",
        "--osc-layout",
        "floats",
    )
    target = lo.Address("127.0.0.1", port)
    by_liblo = [
        lo.Message("/VMC/Ext/Blend/Nonsense", ("s", "x"), ("f", 1.0)),  # unknown address
        lo.Message(vmc.BLEND_VAL, ("s", "EyeBlinkLeft"), ("i", 1)),  # wrong type
        lo.Message(vmc.BLEND_VAL, ("f", 1.0), ("s", "EyeBlinkLeft")),  # wrong types
        lo.Bundle(lo.Message(vmc.BLEND_APPLY)),  # Apply without values
        lo.Message(vmc.BLEND_VAL, ("s", "EyeBlinkLeft"), ("f", float("inf"))),  # not a weight
    ]
    # The same from the frames' socket (liblo sends from one of its own: another sender, counted unread).
    by_python_osc = [
        _osc("/VMC/Ext/Blend/Nonsense", ("x", "s"), (1.0, "f")),
        _osc(vmc.BLEND_VAL, ("EyeBlinkLeft", "s"), (1, "i")),
        _osc(vmc.BLEND_VAL, (1.0, "f"), ("EyeBlinkLeft", "s")),
        vmc._pack([_osc(vmc.BLEND_APPLY)], 1200)[0],
        _osc(vmc.BLEND_VAL, ("EyeBlinkLeft", "s"), (float("inf"), "f")),
    ]
    (oversized,) = vmc.encode_frame([f"Clip{k}" for k in range(240)], np.full(240, 0.5), 0.0, max_bundle=65000)
    by_hand = [*by_python_osc, oversized, b"\x00\x01 garbage"]  # 11 KB in one datagram; unparsable
    assert len(oversized) > vmc.MAX_DATAGRAM_IN
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
            for j in range(take.frames):
                for d in vmc.encode_frame(ARKIT_NAMES, weights[j], j / 60):
                    raw.sendto(d, ("127.0.0.1", port))
                if j % 40 == 20:
                    for m in by_liblo:
                        lo.send(target, m)
                    for d in by_hand:
                        raw.sendto(d, ("127.0.0.1", port))
                assert j < 6 or peer.wait(lambda j=j: len(peer.frames) >= j - 5)  # the bad traffic stalled nothing
                floats.drain()
        while proc.poll() is None:  # the paced flush, then the last stats
            floats.drain()
        assert proc.wait(timeout=30) == 0
        err = proc.stderr.read()
        peer.wait(lambda: len(peer.frames) == take.frames, timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    dropped = json.loads(report.read_text())["dropped"]
    rounds = len(range(20, take.frames, 40))
    assert dropped == {
        "unknown_address": rounds,
        "bad_arguments": 2 * rounds,
        "empty_apply": rounds,
        "oversized": rounds,
        "unparsable": rounds,
        "bad_value": rounds,
        "other_sender": len(by_liblo) * rounds,
    }, dropped
    assert f"{take.frames} frames in, {take.frames} out" in err, err
    for reason in ("unknown address", "bad arguments", "empty apply", "oversized", "unparsable", "bad value"):
        assert err.count(f"dropping {reason} traffic") == 1, err
    assert len(peer.frames) == take.frames
    floats.drain()
    received, emitted, *pairs = floats.stats[-1]  # /anticipation/stats lists VMC's own reasons
    assert (received, emitted) == (take.frames, take.frames)
    assert dict(zip(pairs[::2], pairs[1::2], strict=True)) == {r: dropped.get(r, 0) for r in vmc.DROP_REASONS}
