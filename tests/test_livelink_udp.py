"""The Live Link Face UDP packet and the .gesichter capture (stream.livelink.packet), on the real capture and by
hand."""

from __future__ import annotations

import gzip
import io
import struct
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from offline.blendshapes import ARKIT_NAMES
from stream.livelink import packet as llu


def packet_by_hand(device: bytes = b"dev-1", subject: bytes = b"Face", count: int = 61) -> bytes:
    """A packet laid out field by field from the layout in the module's docstring."""
    values = np.arange(count, dtype=np.float64) / 100.0
    return (
        bytes([6])
        + struct.pack(">i", len(device))
        + device
        + struct.pack(">i", len(subject))
        + subject
        + struct.pack(">ifii", 1234, 0.25, 60, 1)
        + bytes([count])
        + values.astype(">f4").tobytes()
    )


@pytest.fixture(scope="module")
def packets(shared_data: Path) -> list[bytes]:
    return llu.read_capture(shared_data / "arkit" / "dao.gesichter")


def test_a_packet_by_hand() -> None:
    frame = llu.decode_packet(packet_by_hand())
    assert (frame.device_id, frame.subject, frame.frame, frame.subframe, frame.rate) == (
        "dev-1",
        "Face",
        1234,
        0.25,
        (60, 1),
    )
    expected = (np.arange(61) / 100.0).astype(np.float32)
    assert np.array_equal(frame.weights, expected[:52]) and np.array_equal(frame.rotations, expected[52:])
    assert frame.weights.dtype == np.float64 and frame.time_s == pytest.approx(1234.25 / 60)
    assert llu.encode_packet(frame) == packet_by_hand()


def test_the_real_capture_decodes_and_encodes_byte_for_byte(packets: list[bytes]) -> None:
    assert len(packets) == 180 and {len(p) for p in packets} == {320}
    frames = [llu.decode_packet(p) for p in packets]
    assert all(llu.encode_packet(f) == p for f, p in zip(frames, packets, strict=True))
    assert {(f.version, f.rate, f.device_id, f.subject) for f in frames} == {
        (6, (60, 1), "DEADC0DE-1337-1337-1337-CAFEBABE", "LLV Default Device")
    }
    weights = np.array([f.weights for f in frames])
    assert weights.shape == (180, len(ARKIT_NAMES)) and weights.min() >= 0.0 and weights.max() <= 1.1
    assert weights.max(axis=0)[ARKIT_NAMES.index("jawOpen")] > 0.2  # brows up with the jaw open ...
    assert weights.max(axis=0)[ARKIT_NAMES.index("eyeBlinkLeft")] > 0.5  # ... blinks
    rotations = np.array([f.rotations for f in frames])
    assert np.abs(rotations).max() < np.pi and np.ptp(rotations[:, 2]) > 0.1  # the head rolls
    times = np.array([f.time_s for f in frames])
    steps = np.rint(np.diff(times) * 60).astype(int)
    assert (steps >= 1).all() and sorted(set(steps.tolist())) == [1, 8]  # one gap of 7 missing frames
    fps = (steps.sum()) / (times[-1] - times[0])
    assert fps == pytest.approx(59.96, abs=0.01)  # the data README's rate, with the missing frames counted


def test_malformed_packets_raise_quickly(packets: list[bytes]) -> None:
    good = packets[0]
    tracemalloc.start()
    for n in range(len(good)):  # truncated anywhere
        with pytest.raises(ValueError):
            llu.decode_packet(good[:n])
    cases = {
        "bytes after the values": good + b"\x00",
        "version 7": bytes([7]) + good[1:],
        "length is 2147483647": good[:1] + struct.pack(">i", 2**31 - 1) + good[5:],
        "length is -2147483648": good[:1] + (2**31).to_bytes(4, "big") + good[5:],
        "subject name's length is -1": packet_by_hand()[:10] + struct.pack(">i", -1) + packet_by_hand()[14:],
        "60 values, expected 61": packet_by_hand(count=60),
        "62 values, expected 61": packet_by_hand(count=62),
        "0 values, expected 61": packet_by_hand(count=0),
        "device id is not UTF-8": packet_by_hand(device=b"\xff\xfe"),
        r"subject name \(900 bytes\) needs 900": good[:1]
        + struct.pack(">i", 1000)
        + b"x" * 1000
        + struct.pack(">i", 900),
    }
    for reason, data in cases.items():
        with pytest.raises(ValueError, match=reason):
            llu.decode_packet(data)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 1 << 20, peak  # bounded: nothing is read or allocated from a length field


def test_encode_checks_its_frame() -> None:
    frame = llu.decode_packet(packet_by_hand())
    for bad in (
        llu.LiveLinkFrame("s", "d", 0, 0.0, (60, 1), np.zeros(51), np.zeros(9)),
        llu.LiveLinkFrame("s", "d", 0, 0.0, (60, 1), np.zeros(52), np.zeros(6)),
        llu.LiveLinkFrame("s", "d", 0, 0.0, (60, 1), np.zeros(52), np.zeros(9), version=300),
    ):
        with pytest.raises(ValueError):
            llu.encode_packet(bad)
    assert llu.decode_packet(llu.encode_packet(frame)).subject == "Face"


def test_what_the_packet_cannot_carry_is_fitted_byte_for_byte() -> None:
    """Weights and rotations past float32 (infinities too) clamped to float32's largest, NaN kept; the frame number
    wrapped modulo 2**31; a subframe that is not finite at float32 sent as 0; a subject and a device id past 1024
    bytes cut at a character (a lone surrogate as ?); the rate saturated. Nothing raises."""
    weights = np.zeros(52)
    weights[:4] = [1e39, -np.inf, np.nan, 3.4e38]
    rotations = np.zeros(9)
    rotations[0] = -1e300
    for subframe in (np.nan, np.inf, 1e39):
        frame = llu.LiveLinkFrame("\u00e9" * 600, "d\ud800", 2**31 + 5, subframe, (2**40, 1), weights, rotations)
        values = np.zeros(61, dtype=">f4")
        values[:4] = [np.finfo(np.float32).max, -np.finfo(np.float32).max, np.nan, 3.4e38]
        values[52] = -np.finfo(np.float32).max
        by_hand = (
            bytes([6])
            + struct.pack(">i", 2)
            + b"d?"  # the lone surrogate as ?
            + struct.pack(">i", 1024)
            + "\u00e9".encode() * 512
            + struct.pack(">ifii", 5, 0.0, 2**31 - 1, 1)
            + bytes([61])
            + values.tobytes()
        )
        assert llu.encode_packet(frame) == by_hand
    back = llu.decode_packet(by_hand)
    assert back.subject == "\u00e9" * 512 and back.frame == 5 and np.isnan(back.weights[2])
    # cut at a character: 1023 bytes of two-byte characters and one more byte does not split one
    odd = llu.LiveLinkFrame("a" + "\u00e9" * 600, "d", 0, 0.0, (60, 1), np.zeros(52), np.zeros(9))
    assert llu.decode_packet(llu.encode_packet(odd)).subject == "a" + "\u00e9" * 511


def test_capture_round_trip_and_bad_captures(packets: list[bytes]) -> None:
    data = llu.encode_capture(packets)
    assert llu.read_capture(io.BytesIO(data)) == packets
    assert llu.encode_capture(packets) == data  # pure: no time stamp in the gzip header
    raw = gzip.decompress(data)
    bad = {
        "not a readable gzip": b"not gzip at all",
        "header takes 5": gzip.compress(raw[:3]),
        "capture version 5": gzip.compress(bytes([5]) + raw[1:]),
        "ends before packet 180": gzip.compress(raw[:1] + struct.pack(">I", 181) + raw[5:]),
        "ends before packet 1 of 4294967295": gzip.compress(raw[:1] + struct.pack(">I", 2**32 - 1) + raw[5:329]),
        "ends inside packet 0": gzip.compress(raw[:100]),
        "claims 4294967295 bytes": gzip.compress(raw[:5] + struct.pack(">I", 2**32 - 1) + raw[9:]),
        "bytes after the 180 packets": gzip.compress(raw + b"\x00"),
    }
    for reason, capture in bad.items():
        with pytest.raises(ValueError, match=reason):
            llu.read_capture(io.BytesIO(capture))


def test_every_malformed_packet_says_what_it_is_counted_under() -> None:
    good = packet_by_hand()
    cases = {
        "truncated": good[:-3],
        "trailing_bytes": good + b"\x00",
        "bad_version": bytes([5]) + good[1:],
        "bad_string": packet_by_hand(device=b"\xff"),
        "bad_count": packet_by_hand(count=60),
    }
    for reason, data in cases.items():
        with pytest.raises(llu.PacketError) as caught:
            llu.decode_packet(data)
        assert caught.value.reason == reason and reason in llu.PACKET_REASONS
