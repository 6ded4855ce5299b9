"""Serial out: exact packet bytes, the decoder, quantisation, and real transports (``loop://``, pseudo-terminals)."""

from __future__ import annotations

import errno
import os
import re
import select
import subprocess
import sys
import termios
import threading
import time
import tty
import warnings
from pathlib import Path

import numpy as np
import pytest
import serial

from offline import learn, read_take
from offline.analysis import analyse
from offline.options import SAMPLE_REFS, sample_path
from stream.serial.dump import PacketReader, dump, main_dump
from stream.serial.packet import (
    DELIMITER,
    MAX_FRAME,
    PacketError,
    crc16,
    decode_packet,
    dequantise,
    encode_packet,
    frame_bytes,
    quantise,
)
from stream.serial.port import DROP_REASONS, line_load, line_warning
from stream.serial.sink import COUNTS, SerialSink
from tests.waits import Waits

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}

# frame 1, q = [0, 256, -2]:  41 46 | 01 | 01 00 00 00 | 03 00 | 00 00 | 00 01 | FE FF | CRC 83 7D
# COBS: each run of non-zero bytes gets a code byte = its length + 1, the zero after it is dropped:
# [41 46 01 01] 0 [] 0 [] 0 [03] 0 [] 0 [] 0 [] 0 [01 FE FF 83 7D]  then the 0x00 delimiter
HAND_PACKET = bytes.fromhex("05 41 46 01 01 01 01 02 03 01 01 01 06 01 FE FF 83 7D 00")


def crc_ccitt_false(data: bytes) -> int:
    """Bit by bit: poly 0x1021, init 0xFFFF, MSB first, no final xor (independent of binascii)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021 if crc & 0x8000 else crc << 1) & 0xFFFF
    return crc


def raw_packet(index: int, q: list[int], magic: bytes = b"AF", version: int = 1, crc: int | None = None) -> bytes:
    """An unframed packet built field by field, with the right CRC unless one is given."""
    body = magic + bytes([version]) + index.to_bytes(4, "little") + len(q).to_bytes(2, "little")
    body += b"".join(v.to_bytes(2, "little", signed=True) for v in q)
    return body + (crc_ccitt_false(body) if crc is None else crc).to_bytes(2, "little")


def cobs_frame(raw: bytes) -> bytes:
    """COBS by the definition (no run here reaches 254 bytes), plus the delimiter."""
    out = b""
    for run in raw.split(b"\x00"):
        assert len(run) < 254
        out += bytes([len(run) + 1]) + run
    return out + b"\x00"


def wait_lines(fd: int, n: int, timeout: float, buf: bytearray) -> list[str]:
    """Read ``fd`` (with select timeouts) until ``buf`` holds ``n`` complete lines; return and remove them."""
    deadline = time.monotonic() + timeout
    while (have := buf.count(b"\n")) < n:
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([fd], [], [], left)[0]:
            raise AssertionError(f"timed out waiting for {n} lines, have {have}: {bytes(buf[-300:])!r}")
        chunk = os.read(fd, 65536)
        if not chunk:
            raise AssertionError(f"stream ended with {have} of {n} lines: {bytes(buf[-300:])!r}")
        buf += chunk
    lines = buf.split(b"\n")
    del buf[: sum(len(x) + 1 for x in lines[:n])]
    return [x.decode() for x in lines[:n]]


def parse_dump_line(line: str) -> tuple[int, np.ndarray, np.ndarray | None]:
    head, _, rest = line.partition(": ")
    count_part, _, values = rest.partition(" values: ")
    ints, _, floats = values.partition(" | ")
    q = np.array([int(v) for v in ints.split()], dtype=np.int16)
    assert q.size == int(count_part)
    g = np.array([float(v) for v in floats.split()]) if floats else None
    return int(head.removeprefix("frame ")), q, g


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    tty.setraw(slave)  # 0x00, 0x0A, 0x0D, 0x11, 0x13 pass unchanged
    open_fds = {master, slave}
    yield master, slave, open_fds
    for fd in open_fds:
        try:
            os.close(fd)
        except OSError:
            pass


@pytest.fixture(scope="module")
def sample():
    """The bundled sample, its model, and its offline component values ``G_c`` : (T, C)."""
    take = read_take(sample_path())
    model = learn(take, stabilize=tuple(SAMPLE_REFS.split(",")))
    return model, analyse(take, model).graphs


# --- the packet ---------------------------------------------------------------------------------------------


def test_crc_check_value():
    assert crc16(b"123456789") == 0x29B1
    assert crc_ccitt_false(b"123456789") == 0x29B1
    data = np.random.default_rng(0).integers(0, 256, 300, dtype=np.uint8).tobytes()
    assert crc16(data) == crc_ccitt_false(data)


def test_encode_exact_bytes_by_hand():
    q = np.array([0, 256, -2], dtype=np.int16)
    raw = raw_packet(1, [0, 256, -2])
    assert raw == bytes.fromhex("41 46 01 01 00 00 00 03 00 00 00 00 01 FE FF 83 7D")
    assert cobs_frame(raw) == HAND_PACKET
    assert encode_packet(1, q) == HAND_PACKET
    assert HAND_PACKET.count(0) == 1
    p = decode_packet(HAND_PACKET)
    assert p.index == 1 and p.values.dtype == np.int16 and p.values.tolist() == [0, 256, -2]


def test_an_index_past_uint32_wraps_and_values_past_float32_saturate_byte_for_byte():
    """Frame 2**32 + 1 is sent as frame 1 and counted (``wrapped_index``); 1e308, an infinity and a value over a
    subnormal amplitude saturate at ±32767 without a warning (the packet's rule, not counted)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        q = quantise(np.array([1e308, -np.inf, 1.0]), np.array([1.0, 1.0, 1e-320]))
    assert q.tolist() == [32767, -32767, 32767]
    assert encode_packet(2**32 + 1, np.array([0, 256, -2], dtype=np.int16)) == HAND_PACKET
    with SerialSink("loop://", np.ones(3)) as sink:
        assert sink.send(2**32 + 1, np.array([0.0, 256 / 32767, -2 / 32767]))
        assert sink.send(2**32 - 1, np.zeros(3))
        assert sink.counts()["wrapped_index"] == 1
        sink.port.timeout = 2.0  # a read that waits, at most this long
        assert sink.port.read(len(HAND_PACKET)) == HAND_PACKET
    assert decode_packet(HAND_PACKET[:-1]).values.tolist() == [0, 256, -2]


def test_encode_decode_round_trip_and_limits():
    rng = np.random.default_rng(1)
    for c in (0, 1, 15, 200):  # 200 values: a run longer than 254 bytes in COBS
        q = rng.integers(-32767, 32768, c).astype(np.int16)
        index = int(rng.integers(0, 2**32))
        frame = encode_packet(index, q)
        assert frame.endswith(b"\x00") and frame.count(0) == 1
        p = decode_packet(frame)
        assert p.index == index and np.array_equal(p.values, q)
    assert decode_packet(encode_packet(2**32 - 1, np.zeros(2, np.int16))).index == 2**32 - 1
    with pytest.raises(ValueError, match="int16"):
        encode_packet(0, np.zeros(2, np.int32))


@pytest.mark.parametrize(
    "raw, message",
    [
        (raw_packet(5, [1, 2], magic=b"FA"), "bad magic"),
        (raw_packet(5, [1, 2], version=2), "unsupported version"),
        (raw_packet(5, [1, 2], crc=0x1234), "bad CRC"),
        (raw_packet(5, [1, 2])[:-3] + raw_packet(5, [1, 2])[-2:], "bad length"),
        (b"AF\x01", "too short"),
    ],
)
def test_decode_rejects(raw, message):
    with pytest.raises(PacketError, match=message):
        decode_packet(cobs_frame(raw))
    assert issubclass(PacketError, ValueError)


def test_decode_rejects_bad_cobs():
    with pytest.raises(PacketError, match="COBS"):
        decode_packet(b"\x05\x41\x46")  # the code byte promises 4 bytes, 2 follow


# --- the reader ---------------------------------------------------------------------------------------------


def test_reader_counts_bad_packets_and_resynchronises():
    good = [encode_packet(i, np.array([i, -i, 0], np.int16)) for i in range(4)]
    wrong = crc_ccitt_false(raw_packet(1, [1, -1, 0])[:-2]) ^ 0x0400
    bad_crc = cobs_frame(raw_packet(1, [1, -1, 0], crc=wrong))
    bad_magic = cobs_frame(raw_packet(9, [3], magic=b"AG"))
    stream = b"\x13\x0a garbage\x00" + good[0] + bad_crc + b"\x00\x00" + bad_magic + good[2] + good[3]
    rng = np.random.default_rng(2)
    for _ in range(20):  # any chunking gives the same packets
        reader = PacketReader()
        cuts = np.sort(rng.integers(0, len(stream), 6))
        packets = [p for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True) for p in reader.feed(stream[a:b])]
        assert [p.index for p in packets] == [0, 2, 3]
        assert [p.values.tolist() for p in packets] == [[0, 0, 0], [2, -2, 0], [3, -3, 0]]
        assert reader.packets == 3 and reader.bad == 3  # garbage, bad CRC, bad magic; empty frames are skipped
        assert reader.received == len(stream)


def test_reader_bounds_a_run_without_delimiter():
    reader = PacketReader(max_frame=100)
    assert reader.feed(b"\x01" * 250) == []
    assert reader.bad == 1 and len(reader._buffer) == 0
    assert reader.feed(b"\x01" * 50 + b"\x00" + encode_packet(7, np.array([1], np.int16)))[0].index == 7
    assert reader.bad == 1
    assert MAX_FRAME > len(encode_packet(0, np.zeros(65535, np.int16)))


def test_reader_reads_a_file_and_dump_prints():
    import io

    frames = [encode_packet(i, np.array([1000 * i, -5], np.int16)) for i in (3, 4)]
    reader = PacketReader(io.BytesIO(b"".join(frames)))
    assert [p.index for p in reader.read()] == [3, 4]
    assert reader.read() is None
    out = io.StringIO()
    assert dump(io.BytesIO(b"".join(frames)), out=out, amplitude=np.array([2.0, 1.0])) == 2
    assert out.getvalue().splitlines() == [
        "frame 3: 2 values: 3000 -5 | 0.183111 -0.000152593",
        "frame 4: 2 values: 4000 -5 | 0.244148 -0.000152593",
    ]


# --- quantisation -------------------------------------------------------------------------------------------


def test_quantise_edges():
    a = np.array([2.0, 2.0, 2.0, 2.0, 0.0, 2.0, 2.0, 2.0, 2.0, 1.0])
    g = np.array([2.0, -2.0, 5.0, -1e9, 0.7, np.nan, np.inf, -np.inf, 0.0, 1.5 / 32767])
    q = quantise(g, a)
    assert q.dtype == np.int16
    assert q.tolist() == [32767, -32767, 32767, -32767, 0, 0, 32767, -32767, 0, 2]  # 1.5 rounds half to even
    assert quantise(np.array([2.5 / 32767]), np.array([1.0])).tolist() == [2]
    assert quantise(np.array([-0.6 / 32767]), np.array([1.0])).tolist() == [-1]
    rng = np.random.default_rng(3)
    amp = rng.uniform(0.1, 3.0, 50)
    vals = rng.uniform(-1, 1, 50) * amp
    assert np.all(np.abs(dequantise(quantise(vals, amp), amp) - vals) <= 0.5 * amp / 32767 + 1e-12)
    with pytest.raises(ValueError, match=r"shape \(C,\), got \(3,\) and \(2,\)"):
        quantise(np.zeros(3), np.ones(2))
    with pytest.raises(ValueError, match="non-negative"):
        SerialSink("loop://", np.array([1.0, -1.0]))


# --- loop:// ------------------------------------------------------------------------------------------------


def read_packets(reader: PacketReader, n: int, timeout: float = 60.0) -> list:
    deadline = time.monotonic() + timeout
    got: list = []
    while len(got) < n and time.monotonic() < deadline:
        got += reader.read() or []  # each read waits at most the port's timeout
    return got


def test_loop_round_trip():
    rng = np.random.default_rng(4)
    amp = rng.uniform(0.2, 2.0, 7)
    amp[3] = 0.0
    values = rng.uniform(-1.3, 1.3, (40, 7)) * amp  # some beyond ±A_c
    port = serial.serial_for_url("loop://", baudrate=115200, timeout=0.2, write_timeout=0.01)
    with SerialSink(port, amp) as sink:
        for k, g in enumerate(values):
            assert sink.send(1000 + k, g)
        assert sink.counters["sent"] == 40 and sink.counters["line_full"] == 0
        got = read_packets(PacketReader(port), 40)
    assert [p.index for p in got] == list(range(1000, 1040))
    assert np.array_equal(np.array([p.values for p in got]), np.array([quantise(g, amp) for g in values]))


def test_loop_by_url_with_write_timeout_zero_drops_without_blocking():
    # pyserial's loop:// refuses any write longer than write_timeout takes at its baud rate: 0 refuses all
    with SerialSink("loop://", np.ones(4), write_timeout=0.0) as sink:
        with Waits() as waits:
            for k in range(100):
                assert not sink.send(k, np.zeros(4))
        assert waits.count == 0  # no send waited for the line
        assert sink.counters["line_full"] == 100 and sink.counters["sent"] == 0


def test_loop_torn_write_is_dropped_and_the_next_packet_resynchronises():
    port = serial.serial_for_url("loop://", baudrate=115200, timeout=0.2, write_timeout=0.01, do_not_open=True)
    port.buffer_size = 100  # a line that fills in the middle of a packet
    port.open()
    frame_len = len(encode_packet(0, quantise(np.zeros(2), np.ones(2))))
    with SerialSink(port, np.ones(2)) as sink:
        k = 0
        while sink.counters["line_full"] == 0:
            sink.send(k, np.array([0.5, k / 100]))
            k += 1
        assert sink.counters["sent"] == 100 // frame_len  # the next one went out in part
        reader = PacketReader(port)
        got = reader.feed(port.read(port.in_waiting))
        assert len(got) == sink.counters["sent"] and reader.bad == 0
        assert sink.send(k, np.array([0.5, -0.5]))  # begins with a 0x00 that ends the torn packet
        got += read_packets(reader, 1)
    assert reader.bad == 1 and reader.last_error is not None
    assert [p.index for p in got] == [*range(k - 1), k]


def test_loop_port_gone_then_reopened_once_a_second():
    now = [0.0]
    port = serial.serial_for_url("loop://", baudrate=115200, timeout=0.2, write_timeout=0.01)
    sink = SerialSink(port, np.ones(2), clock=lambda: now[0])
    assert sink.send(0, np.array([0.5, -0.5]))
    port.close()  # pulled from under the sink
    assert not sink.send(1, np.zeros(2))
    now[0] = 0.9
    assert not sink.send(2, np.zeros(2))
    assert sink.counters["port_gone"] == 2 and sink.counters["reopen_attempts"] == 0
    now[0] = 1.0
    assert sink.send(3, np.array([1.0, 0.25]))  # reopened (loop:// reopens empty)
    assert sink.counts() == {
        "sent": 2,
        "line_full": 0,
        "port_gone": 2,
        "write_error": 0,
        "wrapped_index": 0,
        "reopened": 1,
    }
    assert sink.counters["reopen_attempts"] == 1
    got = read_packets(PacketReader(port), 1)
    assert got[0].index == 3 and got[0].values.tolist() == [32767, 8192]
    sink.close()


# --- pseudo-terminals, across processes ---------------------------------------------------------------------


@pytest.mark.slow
def test_serial_dump_process_reads_a_pty(pty_pair, sample, tmp_path):
    """The sink writes the offline G_c into a pty; ``python -m stream.serial.dump`` (serial-dump) reads the
    other end in its own process; what it prints is the quantised offline values."""
    master, slave, _ = pty_pair
    model, graphs = sample
    model_path = tmp_path / "model.npz"
    model.save(model_path)
    n = graphs.shape[0]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "stream.serial.dump",
            os.ttyname(slave),
            "--count",
            str(n),
            "--timeout",
            "20",
            "--model",
            str(model_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=ENV,
        cwd=tmp_path,
    )
    try:
        err = bytearray()
        assert wait_lines(proc.stderr.fileno(), 1, 60, err)[0].startswith("serial-dump: reading")
        os.set_blocking(master, False)
        sink = SerialSink(os.fdopen(os.dup(master), "wb", buffering=0), model.amplitude)
        out = bytearray()
        lines: list[str] = []
        for start in range(0, n, 60):  # a batch fits in the pty; the next waits for the dump to print this one
            for k in range(start, min(n, start + 60)):
                assert sink.send(k, graphs[k]), sink.counters
            lines += wait_lines(proc.stdout.fileno(), min(n, start + 60) - start, 20, out)
        assert proc.wait(timeout=20) == 0
        sink.close()
    finally:
        proc.kill()
        proc.wait()
    assert sink.counters["sent"] == n and sink.counters["line_full"] == 0
    parsed = [parse_dump_line(x) for x in lines]
    assert [k for k, _, _ in parsed] == list(range(n))
    expected = np.array([quantise(g, model.amplitude) for g in graphs])
    assert np.array_equal(np.array([q for _, q, _ in parsed]), expected)
    assert np.abs(expected).max() == 32767  # A_c = max |G_c| over this very take
    g_back = np.array([g for _, _, g in parsed])
    assert np.allclose(g_back, graphs, rtol=1e-5, atol=model.amplitude.max() / 32767)


@pytest.mark.slow
def test_sink_on_a_pty_device_path_read_in_another_process(pty_pair):
    """The sink opens the slave by its path (as ``--serial /dev/pts/N`` would); a child process decodes the
    master side; bytes that a cooked tty would change (0x0A, 0x0D, 0x11, 0x13) pass."""
    master, slave, _ = pty_pair
    rng = np.random.default_rng(5)
    amp = rng.uniform(0.5, 1.5, 9)
    values = rng.uniform(-1, 1, (50, 9)) * amp
    tricky = np.array([0x0A0D, 0x1113, 0x0D0A, 0x1311, 10, 13, 0, -1, 256], dtype=np.int16)
    code = (
        "import os, sys; from stream.serial.dump import dump; "
        "f = os.fdopen(int(sys.argv[1]), 'rb', buffering=0); sys.exit(dump(f, count=51, timeout=20) != 51)"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(master)], pass_fds=(master,), stdout=subprocess.PIPE, env=ENV
    )
    try:
        with SerialSink(os.ttyname(slave), amp) as sink:
            assert sink.send_bytes(encode_packet(77, tricky))
            for k, g in enumerate(values):
                assert sink.send(k, g), sink.counters
            out = bytearray()
            lines = wait_lines(proc.stdout.fileno(), 51, 60, out)
        assert proc.wait(timeout=20) == 0
    finally:
        proc.kill()
        proc.wait()
    parsed = [parse_dump_line(x) for x in lines]
    assert parsed[0][0] == 77 and np.array_equal(parsed[0][1], tricky)
    assert [k for k, _, _ in parsed[1:]] == list(range(50))
    assert np.array_equal(np.array([q for _, q, _ in parsed[1:]]), np.array([quantise(g, amp) for g in values]))


def test_sink_never_blocks_on_a_full_pty(pty_pair):
    master, slave, _ = pty_pair
    c = 64
    amp = np.ones(c)
    g = np.random.default_rng(6).uniform(-1, 1, c)
    with SerialSink(os.ttyname(slave), amp) as sink:
        k = 0
        with Waits() as waits:
            while sink.counters["line_full"] < 200 and k < 20000:  # nobody reads the master
                sink.send(k, g)
                k += 1
        assert sink.counters["line_full"] >= 200, sink.counters
        assert sink.counters["sent"] > 0
        assert waits.count == 0  # no send waited for the line
        # drain the master: every packet that was sent decodes, torn ones (if any) are bad frames
        reader = PacketReader()
        got = []
        while select.select([master], [], [], 0.5)[0]:
            got += reader.feed(os.read(master, 65536))
        assert len(got) == sink.counters["sent"]
        assert all(np.array_equal(p.values, quantise(g, amp)) for p in got)
        # room again: sending resumes
        assert sink.send(k, g)


def test_sink_pty_gone_drops_and_retries_once_a_second(pty_pair):
    master, slave, open_fds = pty_pair
    now = [10.0]
    sink = SerialSink(os.ttyname(slave), np.ones(3), clock=lambda: now[0])
    assert sink.send(0, np.zeros(3))
    os.close(master)  # the far end goes away: the slave hangs up, its path disappears
    open_fds.discard(master)
    with Waits() as waits:
        for step, t in enumerate([10.0, 10.5, 10.99, 11.0, 11.3, 12.1]):
            now[0] = t
            assert not sink.send(step + 1, np.zeros(3))
    assert sink.counters["port_gone"] == 6 and sink.counters["sent"] == 1
    assert sink.counters["reopen_attempts"] == 2  # at 11.0 and 12.1
    assert sink.counters["reopened"] == 0
    assert waits.count == 0  # a gone port is dropped, and retried, without waiting
    sink.close()


def test_main_dump_on_a_missing_port(capsys):
    assert main_dump(["/dev/does-not-exist-anticipation", "--timeout", "0.1"]) == 2
    assert "cannot open" in capsys.readouterr().err


# --- the line: baud rate and load (issue 9) -----------------------------------------------------------------


def test_frame_bytes_and_line_load_by_hand():
    # C = 52: packet 9 + 104 + 2 = 115 bytes, COBS 116 (one code byte under 254), + 0x00 = 117 bytes = 1170 bits
    assert frame_bytes(52) == 117
    assert len(encode_packet(0, np.full(52, 0x0101, dtype=np.int16))) == 117  # no zero in it: the longest
    assert line_load(115200, 52, 60.0) == pytest.approx(70200 / 115200) == pytest.approx(0.609375)
    assert line_load(9600, 52, 60.0) == pytest.approx(7.3125)
    # C = 150: 311 bytes, COBS 313 (a code byte per 254 bytes of data), + 0x00 = 314 bytes
    assert frame_bytes(150) == 314
    assert len(encode_packet(0, np.full(150, 0x0101, dtype=np.int16))) == 314
    assert line_load(115200, 150, 60.0) == pytest.approx(314 * 10 * 60 / 115200)
    # C = 0: 11 bytes, COBS 12, + 0x00
    assert frame_bytes(0) == 13 == len(encode_packet(0, np.zeros(0, dtype=np.int16)))
    for bad in [(0, 52, 60.0), (9600, -1, 60.0), (9600, 52, 0.0), (9600, 70000, 60.0)]:
        with pytest.raises(ValueError, match="must be"):
            line_load(*bad)


def test_line_warning_only_above_the_line_rate():
    assert line_warning(115200, 52, 60.0) is None
    assert line_warning(70200, 52, 60.0) is None  # exactly full still fits
    text = line_warning(9600, 52, 60.0, url="/dev/ttyUSB0")
    assert text == (
        "serial /dev/ttyUSB0: 52 components at 60 fps need 70200 bit/s, 7.31 times what 9600 baud carries: "
        "about 86% of the frames will be dropped (raise the baud rate or lower the frame rate)"
    )
    assert "\n" not in text
    assert line_warning(9600, 52, 60.0).startswith("serial: 52 components")


def test_loop_url_opens_at_115200_by_default_and_sends():
    """``--serial loop://`` used to open at pyserial's 9600 baud with no write timeout: every packet dropped."""
    amp = np.ones(52)
    with SerialSink("loop://", amp) as sink:
        assert sink.port.baudrate == 115200
        for k in range(20):
            assert sink.send(k, np.full(52, 0.25)), sink.counts()
        got = read_packets(PacketReader(sink.port), 20)
        assert sink.counts()["sent"] == 20
    assert [p.index for p in got] == list(range(20))
    with SerialSink("loop://", amp, baud=9600) as sink:
        assert sink.port.baudrate == 9600
        assert sink.send(0, np.zeros(52))


def test_pty_opened_at_the_given_baud(pty_pair):
    master, slave, _ = pty_pair
    with SerialSink(os.ttyname(slave), np.ones(3)):
        assert termios.tcgetattr(slave)[5] == termios.B115200  # ospeed, seen through our own descriptor
    with SerialSink(os.ttyname(slave), np.ones(3), baud=57600):
        assert termios.tcgetattr(slave)[5] == termios.B57600


# --- counts (issue 9): sent, dropped by reason, reopened ----------------------------------------------------


def test_counts_on_loop_url_nobody_reading():
    """Nobody reads the loop: its 4096-byte queue fills, then each frame is a ``line_full`` drop, at once."""
    c = 40
    n_fit = 4096 // frame_bytes(c)
    with SerialSink("loop://", np.ones(c)) as sink:
        assert sink.counts() == dict.fromkeys(COUNTS, 0)
        with Waits() as waits:
            for k in range(200):
                sink.send(k, np.full(c, 0.5))
        counts = sink.counts()
    assert counts["sent"] == n_fit
    assert counts["line_full"] == 200 - n_fit
    assert counts["port_gone"] == counts["write_error"] == counts["reopened"] == 0
    assert set(DROP_REASONS) == {"line_full", "port_gone", "write_error"} <= set(counts)
    assert waits.count <= 1  # the write that finds the queue full waits its time on the line, the rest drop at once


def test_counts_is_a_snapshot():
    with SerialSink("loop://", np.ones(2)) as sink:
        before = sink.counts()
        sink.send(0, np.zeros(2))
        assert before["sent"] == 0 and sink.counts()["sent"] == 1


def test_counts_port_gone_and_reopened_on_loop():
    now = [0.0]
    port = serial.serial_for_url("loop://", baudrate=115200, timeout=0.2, write_timeout=0.01)
    with SerialSink(port, np.ones(2), clock=lambda: now[0], reopen_interval=0.25) as sink:
        assert sink.send(0, np.zeros(2))
        port.close()
        assert not sink.send(1, np.zeros(2))
        now[0] = 0.2
        assert not sink.send(2, np.zeros(2))
        now[0] = 0.25
        assert sink.send(3, np.zeros(2))
        counts = sink.counts()
    assert counts == {"sent": 2, "line_full": 0, "port_gone": 2, "write_error": 0, "wrapped_index": 0, "reopened": 1}


class FlakyPort:
    """A port whose writes fail with a given error while ``fail`` is set (no file descriptor, like loop://)."""

    def __init__(self, error: Exception):
        self.error = error
        self.fail = True
        self.is_open = True
        self.written = bytearray()

    def write(self, data: bytes) -> int:
        if self.fail:
            raise self.error
        self.written += data
        return len(data)

    def close(self) -> None:
        self.is_open = False


@pytest.mark.parametrize(
    ("error", "reason"),
    [
        (OSError(errno.EINVAL, "Invalid argument"), "write_error"),
        (serial.SerialException("write failed: something odd"), "write_error"),
        (OSError(errno.EIO, "Input/output error"), "port_gone"),
        (OSError(errno.ENXIO, "No such device or address"), "port_gone"),
        (serial.PortNotOpenError(), "port_gone"),
        (BlockingIOError(errno.EAGAIN, "Resource temporarily unavailable"), "line_full"),
        (serial.SerialTimeoutException("Write timeout"), "line_full"),
    ],
)
def test_counts_by_reason_of_the_write_failure(error, reason):
    port = FlakyPort(error)
    with SerialSink(port, np.ones(2), reopen_interval=3600.0) as sink:
        assert not sink.send(0, np.zeros(2))
        assert sink.counts()[reason] == 1
        assert sum(sink.counts()[r] for r in DROP_REASONS) == 1
        port.fail = False
        # a write error keeps the port (the next frame goes out, after a 0x00 in case part of the last one did);
        # a gone port waits for its reopen; a full line is tried again at once
        assert sink.send(1, np.zeros(2)) == (reason != "port_gone")
    if reason == "write_error":
        assert port.written == DELIMITER + encode_packet(1, np.zeros(2, dtype=np.int16))


def test_write_error_on_a_gone_port_wrapped_by_pyserial():
    # pyserial's posix write turns EIO into SerialException("write failed: ..."), the OSError as its context
    try:
        try:
            raise OSError(errno.EIO, "Input/output error")
        except OSError as e:
            raise serial.SerialException(f"write failed: {e}")  # noqa: B904 (as pyserial does)
    except serial.SerialException as wrapped:
        port = FlakyPort(wrapped)
    with SerialSink(port, np.ones(2), reopen_interval=3600.0) as sink:
        sink.send(0, np.zeros(2))
        assert sink.counts()["port_gone"] == 1


# --- opening a port that is not there (issue 9) -------------------------------------------------------------


def test_missing_port_is_a_one_line_value_error_at_construction(tmp_path):
    missing = str(tmp_path / "no-such-tty")
    with pytest.raises(ValueError) as info:
        SerialSink(missing, np.ones(2))
    text = str(info.value)
    assert text == f"{missing}: cannot open the serial port: No such file or directory"
    not_a_tty = tmp_path / "plain-file"
    not_a_tty.write_bytes(b"")
    with pytest.raises(ValueError, match=rf"^{re.escape(str(not_a_tty))}: cannot open the serial port: .+$"):
        SerialSink(str(not_a_tty), np.ones(2))
    with pytest.raises(ValueError, match=r"^nope://x: cannot open the serial port: .*nope"):
        SerialSink("nope://x", np.ones(2))
    with pytest.raises(ValueError, match="baud must be a positive integer, got 0"):
        SerialSink("loop://", np.ones(2), baud=0)


@pytest.mark.slow
def test_run_with_a_missing_serial_port_says_so_in_one_line(sample, tmp_path):
    model, _ = sample
    model.save(tmp_path / "model.npz")
    missing = str(tmp_path / "ttyNOPE")
    proc = subprocess.run(
        [sys.executable, "-m", "stream", "run", "--model", str(tmp_path / "model.npz"), "--replay",
         str(sample_path()), "--serial", missing, "--quiet"],
        capture_output=True, text=True, env=ENV, cwd=tmp_path, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"python -m stream: error: {missing}: cannot open the serial port: No such file or directory"
    ]


# --- serial-dump's command line (issue 9) -------------------------------------------------------------------


def test_main_dump_help_exits_0(capsys):
    assert main_dump(["--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: python -m stream serial-dump")
    assert "--baud" in out and "--count" in out
    assert main_dump(["--count"]) == 2  # argparse's own error, as an exit code
    assert "expected one argument" in capsys.readouterr().err


@pytest.fixture
def feeding_pty(pty_pair):
    """A pty whose master is fed packets 0, 1, 2 ... every few ms by a thread, until the test ends."""
    master, slave, _ = pty_pair
    stop = threading.Event()
    os.set_blocking(master, False)

    def feed():
        k = 0
        while not stop.wait(0.002):
            try:
                os.write(master, encode_packet(k, np.array([k, -k], dtype=np.int16)))
            except BlockingIOError:
                continue
            k += 1

    thread = threading.Thread(target=feed, daemon=True)
    thread.start()
    yield os.ttyname(slave)
    stop.set()
    thread.join(5)


@pytest.mark.parametrize(
    "order",
    [
        ["--count", "3", "--baud", "57600", "{url}", "--timeout", "10"],
        ["{url}", "--count", "3", "--timeout", "10"],
        ["--timeout", "10", "{url}", "--baud", "9600", "--count", "3"],
    ],
)
def test_main_dump_options_in_any_order(feeding_pty, capsys, order):
    assert main_dump([x.format(url=feeding_pty) for x in order]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert len(lines) == 3, captured
    indices = [parse_dump_line(x)[0] for x in lines]
    assert indices == list(range(indices[0], indices[0] + 3))
    assert captured.err.startswith(f"serial-dump: reading {feeding_pty}")


@pytest.mark.slow
def test_serial_dump_help_in_a_process_of_its_own():
    proc = subprocess.run(
        [sys.executable, "-m", "stream.serial.dump", "--help"], capture_output=True, text=True, env=ENV, timeout=60
    )
    assert proc.returncode == 0 and "--baud" in proc.stdout, proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize("args", [["--help"], ["--count", "0", "loop://", "--timeout", "0.1"]])
def test_python_m_stream_serial_dump_takes_options_first(args):
    proc = subprocess.run(
        [sys.executable, "-m", "stream", "serial-dump", *args], capture_output=True, text=True, env=ENV, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    if args == ["--help"]:
        assert proc.stdout.startswith("usage: python -m stream serial-dump") and "--baud" in proc.stdout
