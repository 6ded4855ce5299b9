"""Serial faults on real pseudo-terminals (issue 9): a reader that stops reading, a port that vanishes and returns.

Never waiting, not timed: no ``send`` gives up the CPU of its own accord (``tests.waits``: a sink that waited on
the line would; a busy machine that preempts it does not count).
"""

from __future__ import annotations

import os
import select
import tty
from contextlib import contextmanager

import numpy as np
import pytest

from stream.serial.dump import PacketReader
from stream.serial.packet import quantise
from stream.serial.port import DROP_REASONS
from stream.serial.sink import SerialSink
from tests.waits import Waits


@contextmanager
def raw_pty():
    """``(master, slave)`` of a new pseudo-terminal in raw mode; both closed at the end if still open."""
    master, slave = os.openpty()
    tty.setraw(slave)  # 0x00, 0x0A, 0x0D, 0x11, 0x13 pass unchanged
    try:
        yield master, slave
    finally:
        for fd in (master, slave):
            try:
                os.close(fd)
            except OSError:
                pass


def drain(master: int, reader: PacketReader, quiet: float = 0.2) -> list:
    """Read the master side until it has been quiet for ``quiet`` seconds; the packets decoded."""
    got: list = []
    while select.select([master], [], [], quiet)[0]:
        got += reader.feed(os.read(master, 65536))
    return got


def timed_send(sink: SerialSink, index: int, g: np.ndarray) -> tuple[bool, int]:
    """``(sent, waits)``: whether the packet went out, and the times the send waited of its own accord."""
    with Waits() as waits:
        ok = sink.send(index, g)
    return ok, waits.count


def test_reader_stops_reading_the_line_fills_then_drains():
    c = 64  # 143 bytes a packet: 2000 of them are 286 kB, several times what a pty holds
    amp = np.ones(c)
    g = np.random.default_rng(9).uniform(-1, 1, c)
    with raw_pty() as (master, slave), SerialSink(os.ttyname(slave), amp) as sink:
        worst = 0
        results = []
        for k in range(2000):  # nobody reads the master
            ok, dt = timed_send(sink, k, g)
            results.append(ok)
            worst = max(worst, dt)
        counts = sink.counts()
        assert worst == 0, f"a send waited {worst} times"
        assert counts["sent"] == sum(results) > 0
        assert counts["line_full"] == 2000 - counts["sent"] > 1000, counts
        assert counts["port_gone"] == counts["write_error"] == 0
        assert not any(results[-100:])  # once full it stays full while nobody reads

        reader = PacketReader()
        got = drain(master, reader)
        assert len(got) == counts["sent"]  # every packet sent arrives whole; a torn one is at most a bad frame
        assert [p.index for p in got] == [k for k, ok in enumerate(results) if ok]
        assert all(np.array_equal(p.values, quantise(g, amp)) for p in got)
        assert reader.bad <= 1

        # the reader drained the line: sending resumes, and the packets decode
        for k in range(2000, 2050):
            ok, dt = timed_send(sink, k, g)
            assert ok, sink.counts()
            worst = max(worst, dt)
        bad_before = reader.bad
        got = drain(master, reader)
        assert [p.index for p in got] == list(range(2000, 2050))
        assert reader.bad == bad_before  # the torn packet (if any) ended at the resync 0x00, nothing new is bad
        assert sink.counts()["sent"] == counts["sent"] + 50
        assert sink.counts()["line_full"] == counts["line_full"]
    assert worst == 0, f"a send waited {worst} times"


def test_port_vanishes_and_comes_back_behind_a_symlink(tmp_path):
    """``--serial /tmp/.../ttyX`` where ``ttyX -> /dev/pts/N``: the pty goes away and a new one takes its name."""
    c = 8
    amp = np.ones(c)
    link = tmp_path / "ttyX"
    worst = 0
    index = 0

    def send(g: np.ndarray) -> bool:
        nonlocal worst, index
        ok, dt = timed_send(sink, index, g)
        worst = max(worst, dt)
        index += 1
        return ok

    with raw_pty() as (master, slave):
        os.symlink(os.ttyname(slave), link)
        now = [0.0]  # the sink's clock, stepped here: how often it retries does not depend on the machine's speed
        sink = SerialSink(str(link), amp, reopen_interval=0.05, clock=lambda: now[0])
        for _ in range(10):
            assert send(np.full(c, 0.5))
        reader = PacketReader()
        assert [p.index for p in drain(master, reader)] == list(range(10))
    # the pty is gone (both its ends closed here; the sink still holds the slave it opened) and so is the link
    link.unlink()

    gone_sends = 0
    for _ in range(30):  # 0.3 s of frames at 100 fps: about six reopen intervals
        now[0] += 0.01
        assert not send(np.zeros(c))  # never raises, never blocks
        gone_sends += 1
    counts = sink.counts()
    assert counts["port_gone"] == gone_sends and counts["sent"] == 10
    assert counts["line_full"] == counts["write_error"] == counts["reopened"] == 0
    assert 2 <= sink.counters["reopen_attempts"] <= 7  # about once per reopen_interval, not per frame

    with raw_pty() as (master2, slave2):
        os.symlink(os.ttyname(slave2), link)
        for _ in range(100):  # a second of frames: the next reopen attempt finds the new pty
            now[0] += 0.01
            send(np.zeros(c))
            if sink.counts()["reopened"]:
                break
        assert sink.counts()["reopened"] == 1, sink.counts()
        first = index - 1  # the send that reopened the port also sent its packet
        g = np.linspace(-1, 1, c)
        for _ in range(20):
            assert send(g)
        reader2 = PacketReader()
        got = drain(master2, reader2)
        sink.close()
    assert [p.index for p in got] == list(range(first, first + 21))
    assert all(np.array_equal(p.values, quantise(g, amp)) for p in got[1:])
    assert reader2.bad == 0
    final = sink.counts()
    assert final["sent"] == 10 + 21
    assert sum(final[r] for r in DROP_REASONS) == final["port_gone"] == index - 31
    assert worst == 0, f"a send waited {worst} times"


class Watched:
    """A sink whose sends are watched for waits (`tests.waits`): the most any one send waited."""

    def __init__(self, sink) -> None:
        self.sink = sink
        self.worst = 0

    def send(self, frame) -> None:
        with Waits() as waits:
            self.sink.send(frame)
        self.worst = max(self.worst, waits.count)

    def stats(self, received: int, emitted: int, dropped: dict[str, int]) -> None:
        self.sink.stats(received, emitted, dropped)

    def close(self) -> None:
        self.sink.close()


@pytest.mark.slow
def test_a_stalled_serial_line_never_delays_the_osc_output_of_the_processor():
    """The processor with a serial sink whose reader stopped and an OSC sink: every push stays fast, every OSC
    frame goes out, serial drops are counted, and packets flow again once the reader reads."""
    import socket

    from offline import learn, read_take
    from offline.options import SAMPLE_REFS, sample_path
    from stream.driver import Driver
    from stream.osc.sink import OscSink
    from stream.serial.sink import SerialFrames

    take = read_take(sample_path())
    model = learn(take, stabilize=tuple(SAMPLE_REFS.split(",")))
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    receiver.setblocking(False)
    with raw_pty() as (master, slave):
        serial = SerialFrames(SerialSink(os.ttyname(slave), model.amplitude), "serial pty")
        osc = OscSink(receiver.getsockname())
        # The outputs' sends are what a stalled line could hold up (the processor's own work may wait on the
        # allocator or a library's threads, which says nothing of the line).
        watched = [Watched(serial), Watched(osc)]
        driver = Driver(model, 18, watched, keep_plans=False)
        for k in range(600):  # nobody reads the pty: its buffer fills within the first frames
            driver.push(k, k / take.fps, take.positions[k])
        counts = serial.counts()
        assert counts["line_full"] > 0 and counts["sent"] + counts["line_full"] == driver.emitted
        worst = max(w.worst for w in watched)
        assert worst == 0, f"a send waited {worst} times behind a stalled line"
        frames = 0
        while True:
            try:
                data = receiver.recv(65536)
            except BlockingIOError:
                break
            frames += data.count(b"/anticipation/frame")
        assert frames >= driver.emitted, "every frame went out over OSC"
        reader = PacketReader()
        assert drain(master, reader)  # the reader comes back: what the line held
        before = counts["sent"]
        for k in range(600, 640):
            driver.push(k, k / take.fps, take.positions[k])
            drain(master, reader, quiet=0.01)
        assert serial.counts()["sent"] > before, "packets flow again once the line drains"
        osc.close()
        serial.close()
    receiver.close()
