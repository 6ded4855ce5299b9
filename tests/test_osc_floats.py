"""The floats layout for game engines and /anticipation/info (stream.osc.floats): bytes by hand, parts, the sink."""

from __future__ import annotations

import socket
import struct

import numpy as np
import pytest
from pythonosc.osc_message import OscMessage

from offline.blendshapes import ARKIT_NAMES
from stream.osc import floats as of
from stream.osc.sink import OscSink
from stream.receive import Emitted


def osc_string(text: str) -> bytes:
    raw = text.encode() + b"\x00"
    return raw + b"\x00" * (-len(raw) % 4)


def test_one_frame_by_hand() -> None:
    (dgram,) = of.encode_floats(7, 0.5, np.array([0.25, -1.0]))
    expected = (
        osc_string("/anticipation/floats")
        + osc_string(",ifiiiff")
        + struct.pack(">ifiii", 7, 0.5, 0, 1, 0)
        + struct.pack(">ff", 0.25, -1.0)
    )
    assert dgram == expected  # a plain message: no bundle, only int32 and float32 arguments


def test_52_weights_are_one_message_and_large_frames_go_in_parts() -> None:
    (dgram,) = of.encode_floats(3, 1.25, np.linspace(0, 1, 52))
    assert len(dgram) == 312
    msg = OscMessage(dgram)
    assert msg.address == of.FLOATS and msg.params[:5] == [3, 1.25, 0, 1, 0]
    np.testing.assert_array_equal(msg.params[5:], np.linspace(0, 1, 52).astype(np.float32))
    values = np.random.default_rng(0).normal(size=5023 * 3)
    parts = of.encode_floats(9, 2.0, values)
    per = of.floats_per_part()
    assert per == 808 and len(parts) == -(-values.size // per)
    assert all(len(p) <= of.ENGINE_DATAGRAM for p in parts)
    got = np.full(values.size, np.nan)
    for p in reversed(parts):
        index, time_s, part, count, first, *floats = OscMessage(p).params
        assert (index, time_s, count) == (9, 2.0, len(parts)) and first == part * per
        got[first : first + len(floats)] = floats
    np.testing.assert_array_equal(got, values.astype(np.float32))
    assert len(of.encode_floats(0, 0.0, np.zeros(per + 1), 4096)) == 2
    with pytest.raises(ValueError, match="at least 59"):
        of.floats_per_part(58)


def test_info_names_every_channel_in_parts_that_repeat_the_header() -> None:
    (one,) = of.encode_info("weights", "weight", 59.94, 18, list(ARKIT_NAMES))
    msg = OscMessage(one)
    assert msg.address == of.INFO
    assert msg.params[:8] == ["weights", "weight", pytest.approx(59.94), 18, 52, 0, 1, 0]
    assert msg.params[8:] == list(ARKIT_NAMES)
    names = of.channel_names("points", [f"Marker{n}" for n in range(500)], 500)
    assert names[:4] == ["Marker0_X", "Marker0_Y", "Marker0_Z", "Marker1_X"]
    parts = of.encode_info("points", "cm", 60.0, 18, names)
    assert len(parts) > 1 and all(len(p) <= of.ENGINE_DATAGRAM for p in parts)
    back: list[str] = []
    for k, p in enumerate(parts):
        kind, units, fps, lookahead, count, part, total, first, *chunk = OscMessage(p).params
        assert (kind, units, fps, lookahead, count, part, total, first) == (
            "points",
            "cm",
            60.0,
            18,
            1500,
            k,
            len(parts),
            len(back),
        )
        back += chunk
    assert back == names
    assert of.channel_names("points", None, 2) == ["p0_X", "p0_Y", "p0_Z", "p1_X", "p1_Y", "p1_Z"]
    with pytest.raises(ValueError, match="does not fit"):
        of.encode_info("weights", "weight", 60.0, 4, ["x" * 5000])


def test_the_sink_sends_info_at_once_then_frames_plainly() -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    try:
        info = of.encode_info("weights", "weight", 60.0, 6, ["a", "b"])
        sink = OscSink(rx.getsockname(), layout="floats", info=info, kind="weights")
        assert OscMessage(rx.recv(65536)).params[8:] == ["a", "b"]  # at start
        positions = np.array([[0.5, 0.0, 0.0], [0.75, 0.0, 0.0]])
        sink.send(Emitted(4, 0.25, positions, np.zeros(1), []))
        assert OscMessage(rx.recv(65536)).params == [4, 0.25, 0, 1, 0, 0.5, 0.75]
        sink.stats(10, 4, {"unparsable": 1, "bad_value": 0})
        stats = OscMessage(rx.recv(65536))  # plain too, with the input's reasons
        assert stats.address == "/anticipation/stats" and stats.params == [10, 4, "unparsable", 1, "bad_value", 0]
        sink.close()
        with pytest.raises(ValueError, match="layout"):
            OscSink(rx.getsockname(), layout="xml")
    finally:
        rx.close()
