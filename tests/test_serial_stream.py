"""The processor's serial output: into a pseudo-terminal read by serial-dump in another process, and loop://."""

from __future__ import annotations

import os
import subprocess
import sys
import tty

import numpy as np
import pytest
import serial

from offline import Take, anticipate, learn, read_take
from offline.graph.projection import animation_graphs
from offline.options import SAMPLE_REFS, sample_path
from offline.stabilize import stabilise
from stream.replay import replay
from stream.serial.dump import PacketReader
from stream.serial.packet import quantise
from stream.serial.sink import SerialFrames, SerialSink
from tests.test_serial import ENV, parse_dump_line, wait_lines

LOOKAHEAD = 12


def expected_packets(model, take):
    """The quantised component values of the offline output at the same horizon (a second path)."""
    result = anticipate(take, model, horizon=LOOKAHEAD)
    out = stabilise(result.positions, result.analysis.motion)
    graphs = animation_graphs(out, model.x0, model.axis, model.label, model.components)
    return np.array([quantise(g, model.amplitude) for g in graphs])


def sample(frames: int):
    take = read_take(sample_path())
    take = Take(take.positions[:frames], take.fps, names=take.names, units=take.units)
    model = learn(read_take(sample_path()), stabilize=tuple(SAMPLE_REFS.split(",")))
    return model, take


@pytest.mark.slow
def test_processor_into_a_pty_read_by_serial_dump_in_another_process(tmp_path):
    model, take = sample(240)
    np.savez(tmp_path / "take.npz", positions=take.positions, fps=take.fps, names=np.array(take.names))
    model.save(tmp_path / "model.npz")
    master, slave = os.openpty()
    tty.setraw(slave)
    code = (
        "import os, sys; from stream.serial.dump import dump; "
        "f = os.fdopen(int(sys.argv[1]), 'rb', buffering=0); "
        "sys.exit(dump(f, count=int(sys.argv[2]), timeout=30) != int(sys.argv[2]))"
    )
    dump = subprocess.Popen(
        [sys.executable, "-c", code, str(master), str(take.frames)], pass_fds=(master,), stdout=subprocess.PIPE, env=ENV
    )
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "stream",
            "run",
            "--model",
            str(tmp_path / "model.npz"),
            "--replay",
            str(tmp_path / "take.npz"),
            "--lookahead",
            str(LOOKAHEAD),
            "--realtime",
            "--serial",
            os.ttyname(slave),
            "--quiet",
        ],
        env=ENV,
        stderr=subprocess.PIPE,
    )
    try:
        lines = wait_lines(dump.stdout.fileno(), take.frames, 60, bytearray())
        assert run.wait(timeout=60) == 0, run.stderr.read()
        assert dump.wait(timeout=30) == 0
    finally:
        for p in (dump, run):
            if p.poll() is None:
                p.kill()
        os.close(master)
        os.close(slave)
    parsed = [parse_dump_line(x) for x in lines]
    assert [k for k, _, _ in parsed] == list(range(take.frames))
    np.testing.assert_array_equal(np.array([q for _, q, _ in parsed]), expected_packets(model, take))


def test_processor_on_loop_url():
    model, take = sample(200)
    port = serial.serial_for_url("loop://", baudrate=4_000_000, write_timeout=0.05, timeout=0)
    sink = SerialSink(port, model.amplitude)
    reader = PacketReader()
    got = []

    class Draining(SerialFrames):
        """Reads the loop back after each frame, as the far end of a line would."""

        def send(self, frame):
            super().send(frame)
            got.extend(reader.feed(port.read(port.in_waiting or 1)))

    replay(model, take, LOOKAHEAD, sinks=[Draining(sink)])
    got.extend(reader.feed(port.read(port.in_waiting)))
    assert sink.counters["sent"] == take.frames and reader.bad == 0
    assert [p.index for p in got] == list(range(take.frames))
    np.testing.assert_array_equal(np.array([p.values for p in got]), expected_packets(model, take))
