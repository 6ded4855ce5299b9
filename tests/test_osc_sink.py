"""The OSC output (stream.osc.sink and the encoders of stream.osc.wire and stream.osc.floats) past what its fields
carry: the datagrams by hand, byte for byte, and the counts by reason, in the sink and where its losses show."""

from __future__ import annotations

import socket
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from stream.osc.sink import OscSink
from stream.osc.wire import FRAME_OUT, encode_frame, encode_stats
from stream.outputs import describe_sink_errors, outputs_health, sink_errors
from stream.receive import Emitted

F32 = float(np.finfo(np.float32).max)


def osc_string(text: str) -> bytes:
    raw = text.encode() + b"\x00"
    return raw + b"\x00" * (-len(raw) % 4)


def bundle(*messages: bytes) -> bytes:
    return b"#bundle\x00" + struct.pack(">Q", 1) + b"".join(struct.pack(">i", len(m)) + m for m in messages)


def blob_frame(index: int, time_s: float, floats: list[float]) -> bytes:
    blob = struct.pack(f"<{len(floats)}f", *floats)
    return (
        osc_string(FRAME_OUT)
        + osc_string(",idiiib")
        + struct.pack(">idiii", index, time_s, 0, 1, 0)
        + struct.pack(">i", len(blob))
        + blob
    )


def plan(start: float, end: float, source: float | None, winner: int, alpha: float) -> SimpleNamespace:
    """A stand-in for a ``stream.processor.PlanEvent`` with the fields the sink reads."""
    window = SimpleNamespace(start=start, end=end, alpha=alpha)
    # A plan event carries the window as decided beside the plan (whose own an abort may change later).
    return SimpleNamespace(
        frame=0, window=window, plan=SimpleNamespace(window=None, source_frame=source, winner=winner)
    )


@pytest.fixture
def peer():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    yield rx
    rx.close()


def test_the_blob_encoder_clamps_values_and_wraps_the_index_byte_for_byte() -> None:
    pos = np.array([[1e39, -np.inf, np.nan], [0.5, 3.4e38, -1e300]])
    (dgram,) = encode_frame(FRAME_OUT, 2**31 + 7, 1e308, pos)
    assert dgram == bundle(blob_frame(7, 1e308, [F32, -F32, float("nan"), 0.5, 3.4e38, -F32]))
    assert encode_stats(2**40, 3, {"unparsable": 2**33}, ("unparsable",)) == bundle(
        osc_string("/anticipation/stats")
        + osc_string(",iisi")
        + struct.pack(">ii", 2**31 - 1, 3)
        + osc_string("unparsable")
        + struct.pack(">i", 2**31 - 1)
    )


def test_the_blob_sink_sends_clamped_values_and_counts_them(peer) -> None:
    sink = OscSink(peer.getsockname())
    positions = np.array([[1e39, 0.0, 0.0], [np.nan, -np.inf, 2.0]])
    plans = [plan(2**31 - 0.5, 2**31 + 0.5, None, 1, 1e39), plan(np.inf, 5.0, 3.0, 0, 0.5)]
    frame = Emitted(2**31 + 7, np.inf, positions, np.array([0.25, -1e39]), plans)  # type: ignore[arg-type]
    sink.send(frame)
    components = osc_string("/anticipation/components") + osc_string(",iff") + struct.pack(">iff", 7, 0.25, -F32)
    plan_message = osc_string("/anticipation/plan") + osc_string(",iifif") + struct.pack(">iifif", 0, 1, np.nan, 1, F32)
    expected = bundle(blob_frame(7, np.inf, [F32, 0.0, 0.0, np.nan, -F32, 2.0]), components, plan_message)
    assert peer.recv(65536) == expected  # the time is float64: an infinity goes as it is
    assert sink.out_of_range == {"clamped_value": 4, "wrapped_index": 3, "dropped_message": 1}
    assert sink.encoded(frame) == ([expected], {"wrapped_index": 3, "dropped_message": 1, "clamped_value": 4})
    sink.stats(2**40, 1, {"unparsable": 2**33, "bad_value": 1})
    assert sink.out_of_range["clamped_value"] == 6 and sink.sent == 1
    name = f"osc 127.0.0.1:{peer.getsockname()[1]}"
    assert sink_errors([sink]) == {name: {"clamped_value": 6, "wrapped_index": 3, "dropped_message": 1}}
    assert outputs_health([sink]) == f"{name} sent 1 clamped_value 6 wrapped_index 3 dropped_message 1"
    assert describe_sink_errors([sink]) == (
        f"; outputs lost or changed: {name} clamped_value 6 wrapped_index 3 dropped_message 1"
    )
    sink.close()


def test_the_floats_sink_sends_what_float32_cannot_carry_as_nan_and_counts_it(peer) -> None:
    sink = OscSink(peer.getsockname(), layout="floats", kind="weights")
    positions = np.array([[0.5, 0, 0], [1e39, 0, 0], [-np.inf, 0, 0], [np.nan, np.nan, np.nan]])
    for time_s in (1e308, -np.inf, np.nan, 3.4e38):  # the first two are not finite at float32
        sink.send(Emitted(2**31 + 1, time_s, positions, np.zeros(1), []))
        wire_time = time_s if abs(time_s) <= F32 else np.nan
        expected = (
            osc_string("/anticipation/floats")
            + osc_string(",ifiiiffff")
            + struct.pack(">ifiii", 1, wire_time, 0, 1, 0)
            + struct.pack(">ffff", 0.5, np.nan, np.nan, np.nan)
        )
        assert peer.recv(65536) == expected, time_s
    assert sink.out_of_range == {
        "clamped_value": 0,
        "dropped_value": 8,
        "wrapped_index": 4,
        "bad_time": 2,
        "dropped_message": 0,
    }
    sink.close()


def test_every_sink_counts_under_its_declared_reasons() -> None:
    from stream.limits import REASONS
    from stream.livelink.sink import LlfSink
    from stream.osc.sink import OUT_OF_RANGE
    from stream.serial.sink import OUT_OF_RANGE as SERIAL
    from stream.vmc.link import VmcSink

    for reasons in (*OUT_OF_RANGE.values(), LlfSink.out_of_range_reasons, VmcSink.out_of_range_reasons, SERIAL):
        assert set(reasons) <= set(REASONS), reasons
