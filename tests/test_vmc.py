"""VMC blendshape frames (stream.vmc.messages, stream.vmc.frames): bytes by hand, bundle sizes, round trips, hostile
input."""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.osc_packet import OscPacket

from offline.blendshapes import ARKIT_NAMES, EPIC_NAMES
from stream.vmc import messages as vmc
from stream.vmc.frames import VmcAssembler


def osc_string(text: str) -> bytes:
    raw = text.encode() + b"\x00"
    return raw + b"\x00" * (-len(raw) % 4)


def message(address: str, tags: str, *args: bytes) -> bytes:
    return osc_string(address) + osc_string(tags) + b"".join(args)


def bundle(*messages: bytes) -> bytes:
    return b"#bundle\x00" + (1).to_bytes(8, "big") + b"".join(len(m).to_bytes(4, "big") + m for m in messages)


def test_one_bundle_by_hand() -> None:
    out = vmc.encode_frame(["eyeBlinkLeft"], np.array([0.5]), 2.0)
    val = message("/VMC/Ext/Blend/Val", ",sf", osc_string("EyeBlinkLeft"), struct.pack(">f", 0.5))
    assert val == b"/VMC/Ext/Blend/Val\x00\x00,sf\x00EyeBlinkLeft\x00\x00\x00\x00\x3f\x00\x00\x00"
    apply = message("/VMC/Ext/Blend/Apply", ",")
    clock = message("/VMC/Ext/T", ",f", struct.pack(">f", 2.0))
    ok = message("/VMC/Ext/OK", ",i", struct.pack(">i", 1))
    assert out == [bundle(val, apply, clock, ok)]
    assert len(out[0]) == 16 + (4 + 44) + (4 + 28) + (4 + 20) + (4 + 20)


def builders_frame(names: list[str], values: np.ndarray, time_s: float) -> list[bytes]:
    """The same frame through python-osc's builders, bundle by bundle as `encode_frame` splits it."""
    messages = []
    for name, value in zip(names, values.tolist(), strict=True):
        b = OscMessageBuilder("/VMC/Ext/Blend/Val")
        b.add_arg(name, "s")
        b.add_arg(value, "f")
        messages.append(b.build())
    b = OscMessageBuilder("/VMC/Ext/T")
    b.add_arg(time_s, "f")
    o = OscMessageBuilder("/VMC/Ext/OK")
    o.add_arg(1, "i")
    messages += [OscMessageBuilder("/VMC/Ext/Blend/Apply").build(), b.build(), o.build()]
    out, bb, used = [], OscBundleBuilder(IMMEDIATELY), 16
    for m in messages:
        if used + 4 + m.size > vmc.MAX_BUNDLE:
            out.append(bb.build().dgram)
            bb, used = OscBundleBuilder(IMMEDIATELY), 16
        bb.add_content(m)  # type: ignore[arg-type]
        used += 4 + m.size
    out.append(bb.build().dgram)
    return out


def test_52_channels_fit_bundles_of_1200_bytes_laid_out_as_python_osc_does() -> None:
    rng = np.random.default_rng(11)
    values = rng.random(52)
    out = vmc.encode_frame(ARKIT_NAMES, values, 12.5)
    assert len(out) == 3 and all(len(d) <= 1200 for d in out)
    assert out == builders_frame(list(EPIC_NAMES), values, 12.5)
    for limit in (120, 300, 1500):
        split = vmc.encode_frame(ARKIT_NAMES, values, 12.5, max_bundle=limit)
        assert all(len(d) <= limit for d in split)
        messages = [m.message for d in split for m in OscPacket(d).messages]
        assert [m.address for m in messages[-3:]] == ["/VMC/Ext/Blend/Apply", "/VMC/Ext/T", "/VMC/Ext/OK"]
        assert len(messages) == 55
    with pytest.raises(ValueError, match="does not fit"):
        vmc.encode_frame(ARKIT_NAMES, values, 0.0, max_bundle=60)


def test_round_trip_through_python_osc_and_the_assembler() -> None:
    rng = np.random.default_rng(12)
    values = rng.random(52) * 1.1
    values[7] = np.nan  # a missing sample is not sent
    names = [*ARKIT_NAMES]
    datagrams = vmc.encode_frame(names, values, 3.25, ok=(1, 3, 0))
    parsed = VmcAssembler()
    frames = []
    for d in datagrams:
        for m in OscPacket(d).messages:  # python-osc's parse
            frame = parsed.add(m.message.address, m.message.params)
            if frame is not None:
                frames.append(frame)
    assert len(frames) == 1 and parsed.dropped == {} and parsed.unknown_names == 0
    frame = frames[0]
    expected = values.astype(np.float32).astype(np.float64)
    assert np.array_equal(frame.vector(ARKIT_NAMES), expected, equal_nan=True)
    assert ARKIT_NAMES[7] not in frame.names and len(frame.names) == 51
    assert parsed.sender_time == 3.25 and parsed.loaded == 1
    checked = VmcAssembler()  # the checked path: elements, vmc_message, add
    again = [f for d in datagrams for f in checked.add_datagram(d)]
    assert len(again) == 1 and checked.dropped == {}
    assert again[0].names == frame.names and np.array_equal(again[0].values, frame.values)


def val(name: str, value: float | int | str, tag: str = "f") -> bytes:
    b = OscMessageBuilder("/VMC/Ext/Blend/Val")
    b.add_arg(name, "s")
    b.add_arg(value, tag)
    return b.build().dgram


def bone(address: str = "/VMC/Ext/Bone/Pos", name: str = "Head", floats: int = 7) -> bytes:
    b = OscMessageBuilder(address)
    b.add_arg(name, "s")
    for k in range(floats):
        b.add_arg(float(k), "f")
    return b.build().dgram


APPLY = message("/VMC/Ext/Blend/Apply", ",")


def test_names_presets_passthrough_and_time() -> None:
    a = VmcAssembler()
    first = a.add_datagram(
        bundle(
            message("/VMC/Ext/T", ",f", struct.pack(">f", 1.5)),
            bone(vmc.ROOT_POS, "root", 13),
            bone(),
            val("Blink_L", 0.25),
            val("EyeBlinkLeft", 0.75),
            val("Blink_R", 0.5),
            val("Joy", 1.0),
            val("jawOpen", 0.125),
            APPLY,
        )
    )
    assert len(first) == 1 and a.dropped == {}
    frame = first[0]
    assert frame.names == ["eyeBlinkLeft", "eyeBlinkRight", "Joy", "jawOpen"]
    assert frame.values.tolist() == [0.75, 0.5, 1.0, 0.125]  # the ARKit name wins over the VRM preset
    assert a.unknown_names == 1  # Joy: passed through as sent
    assert [address for address, _ in frame.passthrough] == [vmc.ROOT_POS, vmc.BONE_POS]
    assert frame.passthrough[0][1][0] == "root" and len(frame.passthrough[0][1]) == 14
    assert frame.sender_time == 1.5 and frame.index == 0
    second = a.add_datagram(bundle(val("EyeBlinkLeft", 0.5), val("Blink_L", 0.0), APPLY))
    assert second[0].names == ["eyeBlinkLeft"] and second[0].values.tolist() == [0.5] and second[0].passthrough == []
    third = a.add_datagram(bundle(val("Blink_L", 0.5), val("EyeBlinkLeft", 0.25), APPLY))
    assert third[0].values.tolist() == [0.25] and third[0].index == 2
    assert vmc.perfect_sync_name("eyeBlink_L") == "EyeBlinkLeft" and vmc.perfect_sync_name("Joy") == "Joy"
    assert vmc.perfect_sync_name("Blink_L") == "Blink_L"


def test_hostile_input_is_counted_and_never_stalls() -> None:
    a = VmcAssembler(max_names=4, max_passthrough=2, max_datagram=65507)
    nested = val("A", 0.5)
    for _ in range(20):
        nested = bundle(nested)
    datagrams = {
        "bad_arguments": [
            bundle(
                val("EyeBlinkLeft", 1, "i"),
                val("EyeBlinkLeft", "x", "s"),
                message("/VMC/Ext/Blend/Val", ",s", osc_string("EyeBlinkLeft")),
                message("/VMC/Ext/Blend/Val", ",fs", struct.pack(">f", 1.0), osc_string("x")),
                message("/VMC/Ext/T", ",i", struct.pack(">i", 1)),
                bone(floats=6),
                message("/VMC/Ext/OK", ",f", struct.pack(">f", 1.0)),
            )
        ],
        "bad_value": [
            bundle(val("EyeBlinkLeft", float("nan")), val("EyeBlinkLeft", float("inf")), val("EyeBlinkLeft", 1e30))
        ],
        "unknown_address": [
            bundle(
                message("/VMC/Ext/Blend/*", ",sf", osc_string("A"), struct.pack(">f", 1.0)),
                message("/" + "*" * 300, ","),
                message("/VMC/Ext/Cam", ","),
            )
        ],
        "bad_address": [message("VMC/Ext/Blend/Val", ","), message("/VMC/\x01", ",")],
        "unparsable": [
            b"#bundle\x00" + (1).to_bytes(8, "big") + (-4).to_bytes(4, "big", signed=True) + b"\x00" * 8,
            bundle(val("EyeBlinkLeft", 0.5))[:-4],
            b"/VMC",
            b"/VMC/Ext/Blend/Val\x00\x00,sf\x00\xff\xfe\x00\x00" + struct.pack(">f", 0.5),
            b"#bundle\x00",
        ],
        "too_deep": [nested],
        "too_many_messages": [bundle(*[val("A", 0.5)] * 300)],
        "empty_bundle": [bundle(), bundle(bundle(), bundle())],  # a datagram that carries nothing is counted too
        "oversized": [b"\x00" * 65508],
        "empty_apply": [bundle(APPLY)],
        "too_many_names": [bundle(*[val(f"clip{k}", 0.5) for k in range(6)])],
        "too_many_passthrough": [bundle(bone(), bone(), bone())],
    }
    expected = {
        "bad_arguments": 7,
        "bad_value": 3,
        "unknown_address": 3,
        "bad_address": 2,
        "unparsable": 5,
        "too_deep": 1,
        "too_many_messages": 1,
        "empty_bundle": 2,
        "oversized": 1,
        "empty_apply": 1,
        "too_many_names": 2,
        "too_many_passthrough": 1,
    }
    start = time.thread_time()  # this thread's CPU: what a busy machine does not change
    for reason, grams in datagrams.items():
        before = a.dropped.get(reason, 0)
        for d in grams:
            assert a.add_datagram(d) == []
        assert a.dropped.get(reason, 0) - before == expected[reason], reason
    assert time.thread_time() - start < 0.5
    assert set(a.dropped) <= set(vmc.DROP_REASONS)
    # the assembler is still sound: the four names kept and both bones kept make the next frame
    frame = a.add_datagram(bundle(APPLY))[0]
    assert frame.names == ["clip0", "clip1", "clip2", "clip3"] and len(frame.passthrough) == 2


def test_encode_checks_its_arguments() -> None:
    with pytest.raises(ValueError, match="shape"):
        vmc.encode_frame(["a", "b"], np.zeros(3), 0.0)
    out = vmc.encode_frame(["Joy", "eyeBlink_L"], np.array([np.nan, 0.5]), 0.0, perfect_sync=False)
    names = [m.message.params[0] for m in OscPacket(out[0]).messages if m.message.address == vmc.BLEND_VAL]
    assert names == ["eyeBlink_L"]


def test_what_vmc_cannot_carry_is_not_sent_byte_for_byte() -> None:
    """A value infinite or past float32, a clip name empty, longer than 128 characters, with NUL or a lone surrogate,
    and a time past float32 are left out of the bundle, which is otherwise as a clean frame's; nothing raises."""
    names = ["jawOpen", "", "x" * 129, "nul\x00", "\ud800", "Joy", "mouthClose", "cheekPuff"]
    values = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 1e39, -np.inf, np.nan])
    apply = message("/VMC/Ext/Blend/Apply", ",")
    ok = message("/VMC/Ext/OK", ",i", struct.pack(">i", 1))
    jaw = message("/VMC/Ext/Blend/Val", ",sf", osc_string("JawOpen"), struct.pack(">f", 0.5))
    for time_s in (1e308, 3.5e38, np.inf, -np.inf, np.nan):
        assert vmc.encode_frame(names, values, time_s) == [bundle(jaw, apply, ok)], time_s
    clock = message("/VMC/Ext/T", ",f", struct.pack(">f", 3.4e38))
    assert vmc.encode_frame(names, values, 3.4e38) == [bundle(jaw, apply, clock, ok)]
    assert vmc.clip_name("x" * 128) == "x" * 128 and vmc.clip_name("x" * 129) is None
    assert vmc.clip_name("eyeBlink_L") == "EyeBlinkLeft" and vmc.clip_name(None) is None
    assert vmc.time_message(1e308).dgram == message("/VMC/Ext/T", ",f", b"\x7f\x7f\xff\xff")


def test_root_and_bone_messages_vmc_cannot_carry_are_left_out_and_counted() -> None:
    """A bone whose name is not a string VMC carries, whose spec floats are not float32's, or that does not fit a
    bundle is left out (``encode_passthrough`` counts it); one with a nil or an array past the spec goes on, the
    array and what follows left out, and an infinity goes as it came."""
    pose = [float(k) for k in range(7)]
    messages = [
        (vmc.BONE_POS, ["b" * 1300, *pose]),
        (vmc.BONE_POS, [None, *pose]),
        (vmc.BONE_POS, [["x"], *pose]),
        (vmc.BONE_POS, ["Head", 1e39, *pose[1:]]),
        (vmc.BONE_POS, ["Head", 1, *pose[1:]]),
        (vmc.BONE_POS, ["Head", *pose[:6]]),
        (vmc.BONE_POS, ["Big", *pose, b"\x00" * 1200]),
        (vmc.BLEND_VAL, ["jawOpen", 0.5]),
        (vmc.BONE_POS, ["Neck", *pose, None, [1, 2], 7]),
        (vmc.ROOT_POS, ["root", np.inf, *pose[1:]]),
    ]
    out, left_out = vmc.encode_passthrough(messages)
    assert left_out == 8
    neck = message("/VMC/Ext/Bone/Pos", ",sfffffffN", osc_string("Neck"), struct.pack(">7f", *pose))
    root = message("/VMC/Ext/Root/Pos", ",sfffffff", osc_string("root"), struct.pack(">7f", np.inf, *pose[1:]))
    assert out == [bundle(neck, root)] == vmc.encode_messages(messages)


def test_presets_are_kept_with_the_name_they_came_under() -> None:
    a = VmcAssembler()
    (frame,) = a.add_datagram(bundle(val("Blink_L", 0.25), val("blink_r", 0.5), val("EyeBlinkRight", 0.75), APPLY))
    assert frame.presets == {"eyeBlinkLeft": "Blink_L"}  # the ARKit name took eyeBlinkRight back
    (frame,) = a.add_datagram(bundle(val("EyeBlinkLeft", 0.5), APPLY))
    assert frame.presets == {}


def test_root_and_bone_messages_are_sent_on_as_they_came() -> None:
    messages = [
        (vmc.ROOT_POS, ["root", 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.25, 0.125]),
        *[(vmc.BONE_POS, [f"Bone{k}", float(k), 0.5, -0.5, 0.0, 0.0, 0.0, 1.0]) for k in range(55)],
        (vmc.BONE_POS, ["Odd", 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0, 7, "x", True, 1e300]),
    ]
    out = vmc.encode_messages(messages)
    assert len(out) > 1 and all(len(d) <= vmc.MAX_BUNDLE for d in out)
    back = [(m.message.address, list(m.message.params)) for d in out for m in OscPacket(d).messages]
    f32 = [
        (a, [np.float32(x).item() if isinstance(x, float) and abs(x) < 1e38 else x for x in args])
        for a, args in messages
    ]
    assert back == f32
    head = bone(name="Head")  # the fast path lays the message out byte for byte as python-osc's builder does
    assert vmc.message_dgram(vmc.BONE_POS, ["Head", *[float(k) for k in range(7)]]) == head
    a = VmcAssembler()
    frames = [f for d in [*out, bundle(val("jawOpen", 0.5), APPLY)] for f in a.add_datagram(d)]
    assert a.dropped == {} and frames[0].passthrough == back


def test_bone_arguments_past_the_spec_of_any_type_go_on_without_an_exception() -> None:
    """A bone message may carry arguments past the spec's (the assembler keeps them all); nil and MIDI go on as they
    came, and what python-osc reads but cannot write (a time tag, an array) is left out with what follows it
    (building the message raised BuildError in the sink, L frames after the input had taken it)."""
    pose = struct.pack(">7f", *range(7))
    nil_midi = message("/VMC/Ext/Bone/Pos", ",sfffffffNm", osc_string("Neck"), pose, bytes([0, 144, 60, 100]))
    timetag = message("/VMC/Ext/Bone/Pos", ",sfffffffti", osc_string("Neck"), pose, struct.pack(">Qi", 5, 7))
    array = message("/VMC/Ext/Bone/Pos", ",sfffffff[i]", osc_string("Neck"), pose, struct.pack(">i", 7))
    a = VmcAssembler()
    (frame,) = a.add_datagram(bundle(nil_midi, timetag, array, val("jawOpen", 0.5), APPLY))
    assert a.dropped == {} and len(frame.passthrough) == 3
    out = vmc.encode_messages(frame.passthrough)
    back = [list(m.message.params) for d in out for m in OscPacket(d).messages]
    pose_back = [float(k) for k in range(7)]
    assert back == [["Neck", *pose_back, None, (0, 144, 60, 100)], ["Neck", *pose_back], ["Neck", *pose_back]]
