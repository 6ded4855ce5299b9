"""Blendshape takes (offline.blendshapes): names and dialects, B1's regions, `WeightTake`.

The formats are tested in tests/test_formats_livelink_csv.py and tests/test_formats_weights_npz.py.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from offline import blendshapes as bs
from offline.errors import TakeError
from offline.take import Take

# Epic's EARFaceBlendShape order (think-biq/LLV's list, Unreal's enum), the order of the UDP packet.
EAR_ORDER = (
    "EyeBlinkLeft EyeLookDownLeft EyeLookInLeft EyeLookOutLeft EyeLookUpLeft EyeSquintLeft EyeWideLeft EyeBlinkRight "
    "EyeLookDownRight EyeLookInRight EyeLookOutRight EyeLookUpRight EyeSquintRight EyeWideRight JawForward JawLeft "
    "JawRight JawOpen MouthClose MouthFunnel MouthPucker MouthLeft MouthRight MouthSmileLeft MouthSmileRight "
    "MouthFrownLeft MouthFrownRight MouthDimpleLeft MouthDimpleRight MouthStretchLeft MouthStretchRight "
    "MouthRollLower MouthRollUpper MouthShrugLower MouthShrugUpper MouthPressLeft MouthPressRight MouthLowerDownLeft "
    "MouthLowerDownRight MouthUpperUpLeft MouthUpperUpRight BrowDownLeft BrowDownRight BrowInnerUp BrowOuterUpLeft "
    "BrowOuterUpRight CheekPuff CheekSquintLeft CheekSquintRight NoseSneerLeft NoseSneerRight TongueOut"
).split()


# --------------------------------------------------------------------------------------------- names, regions


def test_the_52_names_are_apples_in_apples_order() -> None:
    assert len(bs.ARKIT_NAMES) == 52 == len(set(bs.ARKIT_NAMES))
    assert bs.ARKIT_NAMES[0] == "eyeBlinkLeft" and bs.ARKIT_NAMES[-1] == "tongueOut"
    assert list(bs.EPIC_NAMES) == EAR_ORDER  # Apple's documented order is Epic's enum order
    assert all(n[0].islower() for n in bs.ARKIT_NAMES)


@pytest.mark.parametrize(
    ("name", "expected", "dialect"),
    [
        ("eyeBlinkLeft", "eyeBlinkLeft", "arkit"),
        ("EyeBlinkLeft", "eyeBlinkLeft", "epic"),
        ("eyeBlink_L", "eyeBlinkLeft", "suffix"),
        ("mouthSmile_R", "mouthSmileRight", "suffix"),
        ("EYEBLINKRIGHT", "eyeBlinkRight", "other"),
        (" jawOpen ", "jawOpen", "arkit"),
        ("Blink_L", "eyeBlinkLeft", "vrm"),
        ("blinkRight", "eyeBlinkRight", "vrm"),
        ("TongueOut", "tongueOut", "epic"),
        ("Joy", None, None),
        ("A", None, None),
        ("Blink", None, None),
        ("HeadYaw", None, None),
    ],
)
def test_dialects_map_onto_apples_names(name: str, expected: str | None, dialect: str | None) -> None:
    assert bs.canonical(name) == expected
    assert bs.dialect_of(name) == dialect


def test_identify_names_the_dialect_seen() -> None:
    assert bs.identify(list(bs.EPIC_NAMES))[1] == "epic"
    assert bs.identify(list(bs.ARKIT_NAMES))[1] == "arkit"
    mapped, dialect = bs.identify(["eyeBlink_L", "EyeBlinkRight", "Joy"])
    assert mapped == ["eyeBlinkLeft", "eyeBlinkRight", None] and dialect == "mixed"
    assert bs.identify(["Joy"])[1] == "none"


def test_sides_and_rotation_names() -> None:
    assert bs.swap_sides("eyeBlinkLeft") == "eyeBlinkRight" and bs.swap_sides("mouthRight") == "mouthLeft"
    assert bs.swap_sides("leftEyeYaw") == "rightEyeYaw" and bs.swap_sides("rightEyeRoll") == "leftEyeRoll"
    assert bs.swap_sides("jawOpen") == "jawOpen" and bs.swap_sides("headYaw") == "headYaw"
    assert all(bs.swap_sides(bs.swap_sides(n)) == n for n in bs.ARKIT_NAMES + bs.ROTATION_NAMES)
    assert bs.rotation_name("LeftEyePitch") == "leftEyePitch" and bs.rotation_name("HeadRoll") == "headRoll"
    assert bs.rotation_name("EyeBlinkLeft") is None


def test_regions_partition_the_channels_as_b1_says() -> None:
    sizes = {r: len(m) for r, m in bs.REGIONS.items()}
    assert sizes == {"brows": 5, "left_eye": 3, "right_eye": 3, "cheeks_nose": 5, "jaw": 4, "mouth": 23, "tongue": 1}
    members = [n for m in bs.REGIONS.values() for n in m] + list(bs.GAZE)
    assert sorted(members) == sorted(bs.ARKIT_NAMES)  # every channel once: regions and gaze
    assert len(bs.GAZE) == 8 and all(n.startswith("eyeLook") for n in bs.GAZE)
    assert bs.region_of("browInnerUp") == "brows" and bs.region_of("noseSneerLeft") == "cheeks_nose"
    assert bs.region_of("eyeLookUpLeft") == "gaze" and bs.region_of("Joy") is None
    for members in bs.REGIONS.values():  # each region's channels in Apple's order
        assert list(members) == sorted(members, key=bs.ARKIT_INDEX.__getitem__)
    names = ["jawOpen", "Joy", "eyeBlinkLeft", "eyeLookInLeft", "jawLeft"]
    found = bs.region_indices(names)
    assert list(found) == ["left_eye", "jaw"]
    assert found["jaw"].tolist() == [4, 0] and found["left_eye"].tolist() == [2]


def test_to_unit_brings_0_100_senders_to_0_1() -> None:
    assert np.array_equal(bs.to_unit(np.array([0.0, 50.0, 100.0]), bs.SCALES["ifacialmocap"]), [0.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="scale"):
        bs.to_unit(np.zeros(2), 0.0)


def test_weight_take_checks_its_shapes() -> None:
    with pytest.raises(TakeError, match="shape"):
        bs.WeightTake(np.zeros(3), 30.0, ["a"])
    with pytest.raises(TakeError, match="2 channel names for 3"):
        bs.WeightTake(np.zeros((2, 3)), 30.0, ["a", "b"])
    with pytest.raises(TakeError, match="not unique"):
        bs.WeightTake(np.zeros((2, 2)), 30.0, ["a", "a"])
    with pytest.raises(TakeError, match="fps"):
        bs.WeightTake(np.zeros((2, 1)), 0.0, ["a"])
    with pytest.raises(TakeError, match="rotations must have shape"):
        bs.WeightTake(np.zeros((2, 1)), 30.0, ["a"], np.zeros((3, 1)), ["headYaw"])
    with pytest.raises(TakeError, match="come together"):
        bs.WeightTake(np.zeros((2, 1)), 30.0, ["a"], np.zeros((2, 1)))


# ------------------------------------------------------------------------------------------------ the bridge


def weight_take(frames: int = 6, seed: int = 11) -> bs.WeightTake:
    rng = np.random.default_rng(seed)
    weights = rng.random((frames, 4))
    weights[2, 1] = np.nan  # a missing sample
    rotations = rng.normal(size=(frames, 2))
    meta = {"format": "livelink_csv", "fps_from": "timecodes", "start_s": 3.5}
    names = ["eyeBlinkLeft", "jawOpen", "browInnerUp", "Joy"]
    return bs.WeightTake(weights, 59.94, names, rotations, ["headYaw", "leftEyeYaw"], "w.csv", "epic", 100.0,
                         None, meta)  # fmt: skip


def test_take_of_makes_each_channel_a_point_on_the_x_axis() -> None:
    wt = weight_take()
    take = bs.take_of(wt)
    assert take.positions.shape == (6, 4, 3) and take.positions.dtype == np.float64
    assert np.array_equal(take.positions[:, :, 0], wt.weights, equal_nan=True)
    finite = np.isfinite(wt.weights)
    assert (take.positions[:, :, 1:][finite] == 0.0).all()
    assert np.isnan(take.positions[2, 1]).all()  # a missing weight is a missing sample: all three coordinates
    assert np.isfinite(take.positions[finite]).all()
    assert take.names == wt.names and take.units == "weight" and take.fps == 59.94 and take.source == "w.csv"
    assert take.meta == {**wt.meta, "kind": "weights", "weight_take": wt} and take.meta["weight_take"] is wt
    assert bs.is_weights(take)
    assert not bs.is_weights(Take(np.zeros((2, 1, 3)), 30.0))


def test_weight_take_of_is_the_inverse_of_take_of() -> None:
    wt = weight_take()
    back = bs.weight_take_of(bs.take_of(wt))
    assert np.array_equal(back.weights, wt.weights, equal_nan=True)
    assert back.names == wt.names and back.fps == wt.fps and back.source == wt.source
    assert back.rotations is wt.rotations and back.rotation_names == wt.rotation_names  # passed through
    assert (back.dialect, back.scale, back.original, back.meta) == (wt.dialect, wt.scale, wt.original, wt.meta)
    again = bs.take_of(back)
    assert np.array_equal(again.positions, bs.take_of(wt).positions, equal_nan=True)


def test_weight_take_of_an_output_take_keeps_the_inputs_rotations() -> None:
    wt = weight_take()
    take = bs.take_of(wt)
    out = replace(take, positions=take.positions * 0.5, source="out.csv")  # what an analysis gives back
    back = bs.weight_take_of(out)
    assert np.array_equal(back.weights, wt.weights * 0.5, equal_nan=True) and back.source == "out.csv"
    assert back.rotations is wt.rotations and back.scale == 100.0 and back.dialect == "epic"
    # a take of weights from elsewhere: no rotations, no layout
    plain = bs.weight_take_of(Take(np.ones((3, 2, 3)), 30.0, units="weight"))
    assert plain.names == ["c0", "c1"] and plain.rotations is None and plain.original is None
    assert np.array_equal(plain.weights, np.ones((3, 2)))


def test_weight_take_of_a_take_that_no_longer_fits_its_rotations() -> None:
    take = bs.take_of(weight_take())
    shorter = replace(take, positions=take.positions[:4], source="out.csv")
    with pytest.raises(TakeError) as err:
        bs.weight_take_of(shorter)
    assert str(err.value) == (
        "out.csv: the take has 4 frames at 59.94 fps, the blendshape take it came from 6 at 59.94: its rotations "
        "and rows do not fit"
    )
