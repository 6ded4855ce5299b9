"""Blendshape takes (offline.blendshapes): names and dialects, B1's regions, `WeightTake`.

The formats are tested in tests/test_formats_livelink_csv.py and tests/test_formats_weights_npz.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from offline import blendshapes as bs
from offline.errors import TakeError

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
