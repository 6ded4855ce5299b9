"""The Live Link Face CSV (offline.formats.livelink_csv): timecodes, both header layouts, the performer's left,
round trips, files by hand and bad inputs.

The real Live Link Face takes are in ../shared/data/arkit (tests using them skip when it is absent).
"""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import offline.formats as formats
from offline import blendshapes as bs
from offline.cli import main as offline_main
from offline.errors import TakeError
from offline.formats import HEAD_BYTES, format_for, livelink_csv, read_take, timecode, write_take

FILES = ("alex_rom_3.csv", "MySlate_15_Vislabs_iPhone.csv", "SampleTest01.csv")
# rows in the file, frames after the missing rows are put back, missing frames, fps (and how close), layout
EXPECTED = {
    "alex_rom_3.csv": (4030, 4033, 3, 30.0, 0.01, "upper_camel"),
    "MySlate_15_Vislabs_iPhone.csv": (755, 755, 0, 59.9, 0.01, "upper_camel"),
    "SampleTest01.csv": (1188, 1206, 18, 60.0, 0.05, "lower_camel"),
}


def arkit(shared_data: Path, name: str) -> Path:
    return shared_data / "arkit" / name


def parsed(path: Path) -> tuple[str, list[list[str]]]:
    """The header line and the body rows of a CSV file, as text."""
    with open(path, newline="", encoding="utf-8-sig") as fh:
        rows = [r for r in csv.reader(fh) if r]
    with open(path, encoding="utf-8-sig", newline="") as fh:
        header = fh.readline().rstrip("\r\n")
    return header, rows[1:]


def as_number(cell: str) -> float:
    return float(cell) if cell.strip() else float("nan")


# ------------------------------------------------------------------------------------------------ timecodes


def test_timecodes() -> None:
    assert timecode.timecode_seconds("14:52:54:06.915") == pytest.approx(14 * 3600 + 52 * 60 + 54 + 6.915 / 60)
    assert timecode.timecode_seconds("100:42:37:22.001") == pytest.approx(100 * 3600 + 42 * 60 + 37 + 22.001 / 60)
    assert timecode.timecode_seconds("00:00:01:15", rate=30.0) == 1.5
    for bad in ("14:52:54", "14:60:00:00.000", "14:00:60:00.000", "14:00:00:60.000", "a:b:c:d", ""):
        with pytest.raises(ValueError):
            timecode.timecode_seconds(bad)
    for seconds in (0.0, 1 / 60, 53574.115, 362557.0 + 22.001 / 60):
        code = timecode.format_timecode(seconds)
        assert timecode.timecode_seconds(code) == pytest.approx(seconds, abs=1e-5 / 60)
    assert timecode.format_timecode(100 * 3600 + 1 / 60) == "100:00:00:01.000"


# ------------------------------------------------------------------------------------- the real Live Link takes


@pytest.mark.parametrize("name", FILES)
def test_real_takes_read(shared_data: Path, name: str) -> None:
    rows, frames, missing, fps, tol, layout = EXPECTED[name]
    take = livelink_csv.read_csv(arkit(shared_data, name), name, None)
    assert take.weights.shape == (frames, 52) and take.names == list(bs.ARKIT_NAMES)
    assert abs(take.fps - fps) <= tol and take.meta["fps_from"] == "timecodes"
    empty = np.isnan(take.weights).all(axis=1)
    assert empty.sum() == missing and np.isfinite(take.weights[~empty]).all()
    assert take.original is not None and take.original.rows.size == rows and take.original.layout == layout
    assert np.nanmin(take.weights) >= 0.0 and np.nanmax(take.weights) <= 1.1
    assert take.rotations is not None and take.rotations.shape == (frames, 9)
    assert sorted(take.rotation_names or []) == sorted(bs.ROTATION_NAMES)
    assert np.array_equal(np.isnan(take.rotations).all(axis=1), empty)
    assert take.dialect == ("epic" if layout == "upper_camel" else "arkit")
    assert take.meta["start_s"] == timecode.timecode_seconds(take.original.timecodes[0])


@pytest.mark.slow
def test_real_take_details(shared_data: Path) -> None:
    alex = livelink_csv.read_csv(arkit(shared_data, "alex_rom_3.csv"), "alex", None)
    head = [alex.rotation_names.index(n) for n in ("headYaw", "headPitch", "headRoll")]
    assert np.nanmax(np.abs(alex.rotations[:, head])) == 0.0  # the README: head columns all zero
    assert (np.nanmax(alex.weights, axis=0) > 0.1).all()  # a range of motion: every channel moves
    sample = livelink_csv.read_csv(arkit(shared_data, "SampleTest01.csv"), "sample", None)
    steps = np.diff(sample.original.rows)
    assert sorted(steps[steps > 1].tolist()) == [7, 13]  # two gaps: 6 and 12 missing frames


def physical_columns(path: Path, take: bs.WeightTake) -> list[str]:
    """The channel each of the file's 52 weight columns, by position, was read into."""
    assert take.original is not None
    return [key for role, key in take.original.roles if role == "weight"]


@pytest.mark.slow
@pytest.mark.parametrize("performer_left", livelink_csv.PERFORMER_LEFT)
def test_both_layouts_give_the_same_physical_sides(shared_data: Path, performer_left: str) -> None:
    """Column k of either layout is the same physical channel (the data README), so it must land on the same
    canonical channel whatever the layout, for either choice of the performer's left."""
    newer = livelink_csv.read_csv(
        arkit(shared_data, "MySlate_15_Vislabs_iPhone.csv"), "n", None, performer_left=performer_left
    )
    older = livelink_csv.read_csv(arkit(shared_data, "SampleTest01.csv"), "o", None, performer_left=performer_left)
    assert physical_columns(shared_data, newer) == physical_columns(shared_data, older)
    assert sorted(physical_columns(shared_data, newer)) == sorted(bs.ARKIT_NAMES)
    trusted, other = (newer, older) if performer_left == "upper_camel" else (older, newer)
    assert trusted.original is not None and other.original is not None
    assert not trusted.original.swapped and other.original.swapped
    # the trusted layout is read as it is labelled
    labels = [
        c for c, (role, _) in zip(trusted.original.header, trusted.original.roles, strict=True) if role == "weight"
    ]
    assert [bs.canonical(c) for c in labels] == physical_columns(shared_data, trusted)


@pytest.mark.slow
@pytest.mark.parametrize("performer_left", livelink_csv.PERFORMER_LEFT)
@pytest.mark.parametrize("name", FILES)
def test_eye_rotations_follow_the_same_eye_as_the_weights(shared_data: Path, name: str, performer_left: str) -> None:
    """An eye's yaw is a linear function of its own look-in / look-out weights (yaw over look constant within 2%,
    against 20% and more for the other eye), with one sign per side in every file: channels and rotations agree
    on the eye, for both layouts and either choice."""
    take = livelink_csv.read_csv(arkit(shared_data, name), name, None, performer_left=performer_left)
    w, r = take.weights, take.rotations
    sign = {"left": 1.0, "right": -1.0} if performer_left == "upper_camel" else {"left": -1.0, "right": 1.0}
    for eye in ("left", "right"):
        if name == "SampleTest01.csv" and (eye == "left") == (performer_left == "upper_camel"):
            continue  # this file's RightEye* columns are a copy of its LeftEye* ones
        side = eye.capitalize()
        yaw = r[:, take.rotation_names.index(f"{eye}EyeYaw")]
        look_in, look_out = w[:, take.names.index(f"eyeLookIn{side}")], w[:, take.names.index(f"eyeLookOut{side}")]
        ratio = yaw[(look_in > 0.05) & (look_out == 0)] / look_in[(look_in > 0.05) & (look_out == 0)]
        assert ratio.size > 100
        assert np.std(ratio) / abs(np.mean(ratio)) < 0.02
        assert np.mean(ratio) == pytest.approx(0.6 * sign[eye], abs=0.02)
        other = "Right" if eye == "left" else "Left"
        o_in, o_out = w[:, take.names.index(f"eyeLookIn{other}")], w[:, take.names.index(f"eyeLookOut{other}")]
        wrong = yaw[(o_in > 0.05) & (o_out == 0)] / o_in[(o_in > 0.05) & (o_out == 0)]
        assert np.std(wrong) / abs(np.mean(wrong)) > 0.2


@pytest.mark.slow
@pytest.mark.parametrize("performer_left", livelink_csv.PERFORMER_LEFT)
@pytest.mark.parametrize("name", FILES)
def test_real_takes_round_trip(shared_data: Path, tmp_path: Path, name: str, performer_left: str) -> None:
    source = arkit(shared_data, name)
    take = livelink_csv.read_csv(source, name, None, performer_left=performer_left)
    out = tmp_path / name
    livelink_csv.write_csv(out, take)
    assert out.read_bytes().split(b"\n", 1)[0] == source.read_bytes().split(b"\n", 1)[0]  # byte-identical header
    header, rows = parsed(out)
    original_header, original_rows = parsed(source)
    assert header == original_header and len(rows) == len(original_rows)
    assert [r[0] for r in rows] == [r[0] for r in original_rows]  # the same timecodes, as text
    assert [r[1] for r in rows] == [r[1] for r in original_rows]  # the same BlendShapeCount cells
    values = np.array([[as_number(c) for c in r[2:]] for r in rows])
    original = np.array([[as_number(c) for c in r[2:]] for r in original_rows])
    assert np.array_equal(values, original)  # weights, head and eye columns: the same numbers
    again = livelink_csv.read_csv(out, "again", None, performer_left=performer_left)
    assert np.array_equal(again.weights, take.weights, equal_nan=True) and again.fps == take.fps
    assert np.array_equal(again.rotations, take.rotations, equal_nan=True)
    assert out.read_bytes() == source.read_bytes()  # and the very bytes: unchanged cells keep their text


def test_sniff_claims_live_link_csvs_only(shared_data: Path) -> None:
    for name in FILES:
        assert livelink_csv.sniff(arkit(shared_data, name).read_bytes()[:4096])
    assert not livelink_csv.sniff(b"frame,time_s,A_X,A_Y,A_Z\n0,0.0,1,2,3\n")
    assert not livelink_csv.sniff(b"frame, face_id, timestamp, confidence, success, x_0, y_0, X_0, Y_0, Z_0\n")
    assert not livelink_csv.sniff(("frame," + ",".join(bs.EPIC_NAMES) + "\n").encode())  # no Timecode


# -------------------------------------------------------------------------------------------- files by hand

SHORT_HEADER = "Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen,Note,HeadYaw,LeftEyeYaw"


def test_a_csv_by_hand_keeps_what_it_does_not_read(tmp_path: Path) -> None:
    path = tmp_path / "hand.csv"
    body = (
        "\ufeff" + SHORT_HEADER + "\r\n"
        '01:00:00:00.000,61,0.25,0.5,"a, b",0.1,0.2\r\n'
        "01:00:00:01.000,61,0.5,,x,0.1,0.2\r\n"
        "01:00:00:03.000,61,1.5e-1,0.75,,0.1,0.3\r\n"  # one row missing before this one
    )
    path.write_bytes(body.encode())
    take = livelink_csv.read_csv(path, "hand", None)
    assert take.fps == 60.0 and take.names == ["eyeBlinkLeft", "jawOpen"]
    expected = np.array([[0.25, 0.5], [0.5, np.nan], [np.nan, np.nan], [0.15, 0.75]])
    assert np.array_equal(take.weights, expected, equal_nan=True)
    assert take.rotation_names == ["headYaw", "rightEyeYaw"]  # upper_camel trusted: LeftEye* is the right eye
    assert take.original is not None and take.original.bom and take.original.newline == "\r\n"
    out = tmp_path / "out.csv"
    livelink_csv.write_csv(out, take)
    assert out.read_bytes() == body.encode()  # unchanged cells keep their text (1.5e-1)
    take.weights[3, 0] = 0.125
    take.weights[1, 1] = 1 / 3  # was missing
    take.weights[0, 1] = np.nan  # now missing
    livelink_csv.write_csv(out, take)
    assert (
        out.read_bytes()
        == (
            "\ufeff" + SHORT_HEADER + "\r\n"
            '01:00:00:00.000,61,0.25,,"a, b",0.1,0.2\r\n'
            "01:00:00:01.000,61,0.5,0.3333333333333333,x,0.1,0.2\r\n"
            "01:00:00:03.000,61,0.125,0.75,,0.1,0.3\r\n"
        ).encode()
    )
    lower = livelink_csv.read_csv(path, "hand", None, performer_left="lower_camel")
    assert lower.names == ["eyeBlinkRight", "jawOpen"] and lower.rotation_names == ["headYaw", "leftEyeYaw"]


def test_rows_of_a_lost_face_are_missing_frames_written_back_as_they_were(tmp_path: Path) -> None:
    # The app writes "TIMECODE,0" (a BlendShapeCount of 0, no other cell) while it has lost the face.
    path = tmp_path / "lost.csv"
    body = (
        SHORT_HEADER + "\n"
        "01:00:00:00.000,61,0.25,0.5,n,0.1,0.2\n"
        "01:00:00:01.000,0\n"
        "01:00:00:02.000,0\n"
        "01:00:00:03.000,61,0.5,0.75,,0.1,0.3\n"
    )
    path.write_text(body)
    take = livelink_csv.read_csv(path, "lost", None)
    assert take.fps == 60.0 and take.frames == 4  # the lost rows keep their frames, from their timecodes
    expected = np.array([[0.25, 0.5], [np.nan, np.nan], [np.nan, np.nan], [0.5, 0.75]])
    assert np.array_equal(take.weights, expected, equal_nan=True)
    assert np.isnan(take.rotations[1:3]).all()
    out = tmp_path / "out.csv"
    livelink_csv.write_csv(out, take)
    assert out.read_text() == body
    take.weights[1:3] = [[0.3, 0.6], [0.4, 0.7]]  # filled, as a gap is: the rows stay the app's
    livelink_csv.write_csv(out, take)
    assert out.read_text() == body
    (tmp_path / "all.csv").write_text(SHORT_HEADER + "\n01:00:00:00.000,0\n01:00:00:01.000,0\n")
    with pytest.raises(TakeError, match="every row is a lost face's"):
        livelink_csv.read_csv(tmp_path / "all.csv", "all", None)
    (tmp_path / "two.csv").write_text(SHORT_HEADER + "\n01:00:00:00.000,61,0.25,0.5,n,0.1,0.2\n01:00:00:01.000,3\n")
    with pytest.raises(TakeError, match="line 3 has 2 cells, the header has 7"):
        livelink_csv.read_csv(tmp_path / "two.csv", "two", None)


def test_the_sample_with_lost_rows_runs_and_keeps_them(tmp_path: Path) -> None:
    """The bundled take with rows 100-104 and 400 lost: python -m offline fills them as a gap and writes the
    rows back as the app did, and every other row has its values."""
    source = Path(formats.__file__).parents[1] / "data" / "alex_rom_3_sample.csv"
    lines = source.read_text().splitlines(keepends=True)
    lost = [100, 101, 102, 103, 104, 400]  # body rows (line = row + 2)
    for r in lost:
        lines[r + 1] = lines[r + 1].split(",", 1)[0] + ",0\n"
    take_path = tmp_path / "lost.csv"
    take_path.write_text("".join(lines))
    out = tmp_path / "out.csv"
    assert offline_main([str(take_path), "-o", str(out), "--quiet"]) == 0
    written = out.read_text().splitlines(keepends=True)
    assert len(written) == len(lines)
    for r in lost:
        assert written[r + 1] == lines[r + 1]
    held = read_take(take_path).meta["weight_take"]
    frames = held.original.rows[lost]
    assert np.isnan(held.weights[frames]).all()
    assert np.isfinite(held.weights[np.setdiff1d(held.original.rows, frames)]).all()
    result = read_take(out).meta["weight_take"]
    assert result.frames == held.frames and result.original.lost == tuple(lost)
    assert np.isfinite(result.weights[np.setdiff1d(held.original.rows, frames)]).all()


def test_a_take_of_another_source_is_written_in_the_newer_layout(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    weights = rng.random((12, 52))
    weights[5] = np.nan  # a missing frame: no row
    weights[7, 3] = np.nan  # a missing sample: an empty cell
    take = bs.WeightTake(weights, 30.0, list(bs.ARKIT_NAMES), source="synthetic")
    out = tmp_path / "fresh.csv"
    livelink_csv.write_csv(out, take)
    header, rows = parsed(out)
    cells = header.split(",")
    assert cells[:2] == ["Timecode", "BlendShapeCount"] and cells[-9:] == [
        "HeadYaw",
        "HeadPitch",
        "HeadRoll",
        "LeftEyeYaw",
        "LeftEyePitch",
        "LeftEyeRoll",
        "RightEyeYaw",
        "RightEyePitch",
        "RightEyeRoll",
    ]
    assert cells[17:19] == ["JawRight", "JawLeft"] and cells[23:25] == ["MouthRight", "MouthLeft"]
    assert len(rows) == 11 and rows[0][:2] == ["00:00:00:00.000", "61"] and rows[1][0] == "00:00:00:02.000"
    assert all(r[-9:] == ["0.0"] * 9 for r in rows)  # no rotations: zeros, as the app writes without head tracking
    back = livelink_csv.read_csv(out, "back", None)
    assert back.fps == 30.0 and np.array_equal(back.weights, weights, equal_nan=True)


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("EyeBlinkLeft,JawOpen\n0.1,0.2\n", "no Timecode column"),
        ("Timecode,Note\n00:00:00:00.000,a\n", "no blendshape column"),
        ("Timecode,EyeBlinkLeft,eyeBlink_L\n00:00:00:00.000,1,1\n00:00:00:01.000,1,1\n", "are both eyeBlinkLeft"),
        ("Timecode,EyeBlinkLeft\n00:00:00:01.000,1\n00:00:00:01.000,1\n", "line 3: the timecode does not come after"),
        ("Timecode,EyeBlinkLeft\n00:00:00:01.000,1\n00:00:00:00.000,1\n", "line 3: the timecode does not come after"),
        (
            "Timecode,EyeBlinkLeft\n00:00:00:00.000,1\n00:00:00:01.000,1\n00:00:00:01.400,1\n00:00:00:02.400,1\n",
            "line 4: less than half a frame",
        ),
        ("Timecode,EyeBlinkLeft\n00:00:00:00.000,1\nnoon,1\n", "line 3: 'noon' is not a timecode"),
        ("Timecode,EyeBlinkLeft\n00:00:00:00.000,1\n00:00:00:01.000,x\n", "line 3 (frame 1), column 'EyeBlinkLeft'"),
        ("Timecode,EyeBlinkLeft\n00:00:00:00.000,1\n00:00:00:01.000,1\n00:05:00:00.000,1\n", "two takes in one"),
        ("Timecode,EyeBlinkLeft\n00:00:00:00.000,1\n", "give the frame rate with --fps"),
    ],
)
def test_bad_csvs_are_one_line_errors(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(TakeError) as err:
        livelink_csv.read_csv(path, str(path), None)
    assert str(err.value).startswith(f"{path}: ") and problem in str(err.value) and "\n" not in str(err.value)


def test_given_fps_places_the_rows(tmp_path: Path) -> None:
    path = tmp_path / "one.csv"
    path.write_text("Timecode,EyeBlinkLeft\n00:00:00:00.000,0.5\n00:00:00:04.000,0.25\n")
    take = livelink_csv.read_csv(path, "one", 30.0)  # 4/60 s is two frames at 30 fps
    assert take.fps == 30.0 and take.meta["fps_from"] == "argument"
    assert np.array_equal(take.weights[:, 0], [0.5, np.nan, 0.25], equal_nan=True)
    single = tmp_path / "single.csv"
    single.write_text("Timecode,EyeBlinkLeft\n00:00:00:00.000,0.5\n")
    assert livelink_csv.read_csv(single, "single", 60.0).frames == 1
    with pytest.raises(ValueError, match="performer_left"):
        livelink_csv.read_csv(path, "one", None, performer_left="left")


# ---------------------------------------------------------------------------- through read_take and write_take


@pytest.mark.slow
@pytest.mark.parametrize("name", FILES)
def test_read_take_gives_the_bridged_take(shared_data: Path, name: str) -> None:
    path = arkit(shared_data, name)
    take = read_take(path)
    wt = livelink_csv.read_csv(path, str(path), None)
    assert bs.is_weights(take) and take.units == "weight" and take.meta["format"] == "livelink_csv"
    assert take.positions.shape == (wt.frames, 52, 3) and take.names == list(bs.ARKIT_NAMES)
    assert np.array_equal(take.positions[:, :, 0], wt.weights, equal_nan=True) and take.fps == wt.fps
    held = take.meta["weight_take"]
    assert isinstance(held, bs.WeightTake) and np.array_equal(held.rotations, wt.rotations, equal_nan=True)
    assert format_for(path, path.read_bytes()[:HEAD_BYTES]).name == "livelink_csv"


@pytest.mark.slow
@pytest.mark.parametrize("performer_left", livelink_csv.PERFORMER_LEFT)
def test_read_take_passes_the_performers_left(shared_data: Path, performer_left: str) -> None:
    older = read_take(arkit(shared_data, "SampleTest01.csv"), performer_left=performer_left)
    direct = livelink_csv.read_csv(arkit(shared_data, "SampleTest01.csv"), "o", None, performer_left=performer_left)
    assert older.meta["weight_take"].original.swapped == (performer_left == "upper_camel")
    assert np.array_equal(older.positions[:, :, 0], direct.weights, equal_nan=True)
    animface = read_take(shared_data / "animface" / "AnimFace_Cheeks.csv", performer_left=performer_left)
    assert animface.meta["format"] == "csv"  # other formats take no notice


def test_read_take_refuses_another_performer_left(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("Timecode,BlendShapeCount,EyeBlinkLeft\n00:00:00:00.000,61,0.5\n00:00:00:01.000,61,0.25\n")
    with pytest.raises(TakeError) as err:
        read_take(path, performer_left="left")
    assert str(err.value) == f"{path}: performer_left must be 'upper_camel' or 'lower_camel', got 'left'"


@pytest.mark.parametrize(
    ("head", "name"),
    [
        (b"Timecode,BlendShapeCount,EyeBlinkLeft\n", "livelink_csv"),
        (b"\xef\xbb\xbfTimecode,BlendShapeCount,Note\n", "livelink_csv"),  # no channel: its reader says so
        (b"timecode,eyeBlink_L,jawOpen\n", "livelink_csv"),
        (b"Timecode,Note\n", "animface_csv"),  # neither a count nor a channel
        (b"Timecode,Blink_L\n", "animface_csv"),  # a VRM preset is no Live Link column
        (b"frame,time_s,EyeBlinkLeft_X,EyeBlinkLeft_Y,EyeBlinkLeft_Z\n", "animface_csv"),  # no Timecode
        (b"frame, face_id, timestamp, confidence, success, x_0, y_0, X_0, Y_0, Z_0\n", "openface_csv"),
        (b"frame,time_s,A_X,A_Y,A_Z\n0,0.0,1,2,3\nTimecode,BlendShapeCount\n", "animface_csv"),  # header row only
    ],
)
def test_the_sniff_claims_live_link_headers_only(head: bytes, name: str) -> None:
    assert format_for("t.csv", head).name == name


def test_the_sniff_leaves_the_other_real_csvs(shared_data: Path) -> None:
    for path, name in (
        (shared_data / "animface" / "AnimFace_Cheeks.csv", "animface_csv"),
        (shared_data / "openface" / "OpenFace_Test.csv", "openface_csv"),
    ):
        assert format_for(path, path.read_bytes()[:HEAD_BYTES]).name == name
        assert not bs.is_weights(read_take(path, fps=30.0))


def test_write_take_picks_the_writer_of_the_takes_kind(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    wt = bs.WeightTake(rng.random((5, 52)), 60.0, list(bs.ARKIT_NAMES), source="synthetic")
    write_take(tmp_path / "w.csv", bs.take_of(wt))
    assert (tmp_path / "w.csv").read_text().startswith("Timecode,BlendShapeCount,EyeBlinkLeft,")
    back = read_take(tmp_path / "w.csv")
    assert bs.is_weights(back) and np.array_equal(back.positions[:, :, 0], wt.weights)
    write_take(tmp_path / "p.csv", np.ones((3, 2, 3)), 30.0)  # a take of points: the AnimFace layout
    assert (tmp_path / "p.csv").read_text().startswith("frame,time_s,p0_X")
    write_take(tmp_path / "u.csv", bs.take_of(wt).positions, 60.0, list(bs.ARKIT_NAMES), "weight")  # by its units
    assert np.array_equal(read_take(tmp_path / "u.csv").positions, back.positions)


def test_a_take_of_weights_is_not_written_as_c3d(tmp_path: Path) -> None:
    wt = bs.WeightTake(np.zeros((3, 2)), 60.0, ["jawOpen", "eyeBlinkLeft"])
    with pytest.raises(TakeError) as err:
        write_take(tmp_path / "out.c3d", bs.take_of(wt))
    assert str(err.value) == (
        f"{tmp_path / 'out.c3d'}: a take of blendshape weights cannot be written as .c3d (write .npz (blendshape "
        "weights) or .csv (Live Link Face))"
    )
    assert list(tmp_path.iterdir()) == []


def test_a_kind_without_a_writer_of_the_suffix(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """A suffix whose only writer is for weights refuses a take of points (none such is registered today)."""
    monkeypatch.setitem(formats.FORMATS, "animface_csv", replace(formats.FORMATS["animface_csv"], write=None))
    with pytest.raises(TakeError) as err:
        write_take(tmp_path / "out.csv", np.ones((2, 1, 3)), 30.0)
    assert str(err.value) == (
        f"{tmp_path / 'out.csv'}: a take of points cannot be written as .csv (write .npz (points) or .c3d)"
    )
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize("performer_left", livelink_csv.PERFORMER_LEFT)
@pytest.mark.parametrize("name", FILES)
def test_a_real_take_written_back_unchanged_is_the_same_file(
    shared_data: Path, tmp_path: Path, name: str, performer_left: str
) -> None:
    source = arkit(shared_data, name)
    out = tmp_path / name
    write_take(out, read_take(source, performer_left=performer_left))
    assert out.read_bytes() == source.read_bytes()


@pytest.mark.slow
@pytest.mark.parametrize("name", FILES)
def test_changed_weights_change_only_the_weight_cells(shared_data: Path, tmp_path: Path, name: str) -> None:
    """What python -m offline writes for a Live Link Face input: the same header, timecodes, BlendShapeCount,
    head and eye rotations, as text; only the weight cells whose value changed differ."""
    source = arkit(shared_data, name)
    take = read_take(source)
    held = take.meta["weight_take"]
    rng = np.random.default_rng(8)
    weights = take.positions[:, :, 0].copy()
    changed = rng.random(weights.shape) < 0.3
    weights[changed] = np.clip(weights[changed] + rng.normal(scale=0.05, size=int(changed.sum())), 0.0, 1.0)
    positions = take.positions.copy()
    positions[:, :, 0] = weights  # the frames without a row stay missing
    out = tmp_path / name
    write_take(out, replace(take, positions=positions))
    header, rows = parsed(out)
    original_header, original_rows = parsed(source)
    assert header == original_header and len(rows) == len(original_rows)
    assert out.read_bytes().split(b"\n", 1)[0] == source.read_bytes().split(b"\n", 1)[0]
    roles = [role for role, _ in held.original.roles]
    cells, original = np.array(rows), np.array(original_rows)
    kept = [c for c, role in enumerate(roles) if role != "weight"]
    assert np.array_equal(cells[:, kept], original[:, kept])  # timecodes, counts, rotations: the same text
    weight_cols = [c for c, role in enumerate(roles) if role == "weight"]
    differs = cells[:, weight_cols] != original[:, weight_cols]
    # a cell differs exactly where its weight changed (the row of file row r is frame rows[r])
    by_column = [take.names.index(key) for role, key in held.original.roles if role == "weight"]
    moved = weights[held.original.rows][:, by_column] != take.positions[held.original.rows][:, by_column, 0]
    assert np.array_equal(differs, moved) and moved.sum() > 1000
    back = read_take(out)
    assert np.array_equal(back.positions[:, :, 0], weights, equal_nan=True)
    assert np.array_equal(back.meta["weight_take"].rotations, held.rotations, equal_nan=True)


LIVE_LINK = "Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen\n00:00:00:00.000,61,0.1,0.2\n00:00:00:01.000,61,0.3,0.4\n"


@pytest.mark.parametrize(
    ("data", "problem"),
    [
        (LIVE_LINK.replace(",", ";").encode(), "looks semicolon-separated"),
        (LIVE_LINK.encode("utf-16"), "not a UTF-8 text file (it begins like UTF-16"),
        (LIVE_LINK.replace("0.4", "0.4\xe9").encode("latin-1"), "not a UTF-8 text file (byte 0xe9 on line 3)"),
        (LIVE_LINK.replace(",0.4\n", "\n").encode(), "line 3 has 3 cells, the header has 4"),
        (LIVE_LINK.replace("0.3", "0,3").encode(), "line 3 has 5 cells, the header has 4"),  # a decimal comma
        (LIVE_LINK.replace("00:00:00:01.000", "00:00:00:01,000").encode(), "line 3 has 5 cells"),
        (LIVE_LINK.replace("00:00:00:01.000", "1e308").encode(), "line 3: '1e308' is not a timecode"),
        (LIVE_LINK.replace("0.3", "1e999x").encode(), "line 3 (frame 1), column 'EyeBlinkLeft': '1e999x' is not"),
        (LIVE_LINK.replace("00:00:00:01.000", "99999999999999999999:00:00:01.000").encode(), "more than 60 s"),
        (b"Timecode,BlendShapeCount,EyeBlinkLeft\n", "the take has no frames (the file has only a header)"),
        (b"Timecode,BlendShapeCount,Note\n00:00:00:00.000,61,a\n", "no blendshape column"),
        (b"\xef\xbb\xbf", "the file is empty"),
    ],
    ids=["semicolons", "utf-16", "latin-1", "short row", "decimal comma", "timecode comma", "number timecode",
         "bad number", "hours overflow", "header only", "no channel", "bom only"],
)  # fmt: skip
def test_a_hostile_live_link_csv_is_one_line(tmp_path: Path, data: bytes, problem: str, capsys) -> None:
    path = tmp_path / "take.csv"
    path.write_bytes(data)
    with pytest.raises(TakeError) as err:
        read_take(path)
    message = str(err.value)
    assert message.startswith(f"{path}: ") and problem in message and "\n" not in message, message
    assert offline_main([str(path), "--quiet"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and problem in lines[0]
