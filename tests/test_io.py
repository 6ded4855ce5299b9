"""Reading and writing takes (offline.io): round trips, the real files, and every bad input."""

from __future__ import annotations

import os
from pathlib import Path

import ezc3d
import numpy as np
import pytest

import offline.io as take_io
from offline.errors import TakeError
from offline.io import read_take, write_take

SAMPLE = Path(take_io.__file__).resolve().parent / "data" / "animface_cheeks_sample.npz"
NAMES = ["Chin", "Mouth_Lend", "lip up", "p_X"]


def seeded_take(frames: int = 25) -> np.ndarray:
    """(frames, 4, 3) positions with two missing samples (one NaN, one inf)."""
    rng = np.random.default_rng(7)
    x = rng.normal(scale=40.0, size=(frames, len(NAMES), 3))
    x[3, 1] = np.nan
    x[10, 2, 1] = np.inf
    return x


def missing(x: np.ndarray) -> np.ndarray:
    return ~np.isfinite(x).all(axis=2)


def listing(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


# ------------------------------------------------------------------------------------------------ round trips


def test_npz_round_trip_is_exact(tmp_path: Path) -> None:
    x = seeded_take()
    write_take(tmp_path / "t.npz", x, 59.94, NAMES, "mm")
    take = read_take(tmp_path / "t.npz")
    assert np.array_equal(take.positions, x, equal_nan=True)  # the inf stays an inf: npz keeps what it gets
    assert take.positions.dtype == np.float64
    assert (take.fps, take.names, take.units) == (59.94, NAMES, "mm")
    assert take.source == str(tmp_path / "t.npz")


def test_csv_round_trip_is_exact(tmp_path: Path) -> None:
    x = seeded_take()
    write_take(tmp_path / "t.csv", x, 59.94, NAMES, "mm")
    take = read_take(tmp_path / "t.csv")
    assert np.array_equal(missing(take.positions), missing(x))
    finite = ~missing(x)
    assert np.array_equal(take.positions[finite], x[finite])
    assert np.isnan(take.positions[3, 1]).all() and np.isnan(take.positions[10, 2, 1])
    assert (take.fps, take.names, take.units) == (59.94, NAMES, "")  # CSV has no place for units
    header = (tmp_path / "t.csv").read_text().splitlines()[0]
    assert header.startswith("frame,time_s,Chin_X,Chin_Y,Chin_Z,Mouth_Lend_X,")


@pytest.mark.parametrize("suffix", [".c3d", ".C3D"])
def test_c3d_round_trip_within_float32(tmp_path: Path, suffix: str) -> None:
    x = seeded_take()
    path = tmp_path / f"t{suffix}"
    write_take(path, x, 59.94, NAMES, "mm")
    assert listing(tmp_path) == [path.name]
    take = read_take(path)
    assert np.array_equal(missing(take.positions), missing(x))
    assert np.isnan(take.positions[missing(x)]).all()  # a missing sample loses all three coordinates
    finite = ~missing(x)
    np.testing.assert_allclose(take.positions[finite], x[finite], rtol=2.0**-23, atol=0)
    assert (take.fps, take.names, take.units) == (59.94, NAMES, "mm")


def test_c3d_marks_missing_samples_with_a_negative_residual(tmp_path: Path) -> None:
    x = seeded_take()
    write_take(tmp_path / "t.c3d", x, 60.0, NAMES, "mm")
    c3d = ezc3d.c3d(str(tmp_path / "t.c3d"))
    residuals = c3d["data"]["meta_points"]["residuals"][0]  # (N, T)
    assert np.array_equal(residuals < 0, missing(x).T)
    assert c3d["parameters"]["POINT"]["LABELS"]["value"] == NAMES
    assert c3d["parameters"]["POINT"]["UNITS"]["value"] == ["mm"]


@pytest.mark.parametrize("suffix", [".csv", ".c3d"])
def test_default_names_are_p0_p1(tmp_path: Path, suffix: str) -> None:
    write_take(tmp_path / f"t{suffix}", np.ones((3, 2, 3)), 30.0)
    assert read_take(tmp_path / f"t{suffix}").names == ["p0", "p1"]


def test_npz_without_names_reads_back_without_names(tmp_path: Path) -> None:
    write_take(tmp_path / "t.npz", np.ones((3, 2, 3)), 30.0)
    take = read_take(tmp_path / "t.npz")
    assert take.names is None and take.units == ""


def test_many_points_round_trip_through_c3d(tmp_path: Path) -> None:
    x = np.random.default_rng(1).normal(size=(4, 300, 3))  # more than 255 labels: LABELS and LABELS2
    names = [f"v{n}" for n in range(300)]
    write_take(tmp_path / "t.c3d", x, 30.0, names)
    take = read_take(tmp_path / "t.c3d")
    assert take.names == names
    np.testing.assert_allclose(take.positions, x, rtol=2.0**-23, atol=1e-7)


# ----------------------------------------------------------------------------------------- hand-made inputs


def test_animface_csv_by_hand(tmp_path: Path) -> None:
    path = tmp_path / "hand.csv"
    path.write_text(
        "frame,time_s,A_X,A_Y,A_Z,B_X,B_Y,B_Z\n"
        "0,0.00000,1,2,3,4,5,6\n"
        "1,0.03333,1.5,,3,nan,5,6\n"
        "2,0.06667,2,2,3,4,5,-6e1\n"
    )
    take = read_take(path)
    assert take.names == ["A", "B"]
    assert take.fps == 30.0  # 2 / 0.06667 = 29.9985, within the 5-decimal rounding of 30
    expected = np.array(
        [
            [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
            [[1.5, np.nan, 3.0], [np.nan, 5.0, 6.0]],
            [[2.0, 2.0, 3.0], [4.0, 5.0, -60.0]],
        ]
    )
    assert np.array_equal(take.positions, expected, equal_nan=True)
    assert take.meta["format"] == "csv"


def test_csv_without_time_needs_fps(tmp_path: Path) -> None:
    path = tmp_path / "notime.csv"
    path.write_text("A_X,A_Y,A_Z\n1,2,3\n4,5,6\n")
    with pytest.raises(TakeError) as err:
        read_take(path)
    assert str(path) in str(err.value) and "no time_s column" in str(err.value) and "--fps" in str(err.value)
    take = read_take(path, fps=25.0)
    assert take.fps == 25.0 and take.positions.shape == (2, 1, 3)


def test_irregular_time_needs_fps(tmp_path: Path) -> None:
    path = tmp_path / "jumpy.csv"
    path.write_text("frame,time_s,A_X,A_Y,A_Z\n0,0.000,1,2,3\n1,0.100,1,2,3\n2,0.300,1,2,3\n")
    with pytest.raises(TakeError, match=r"jumpy\.csv: column 'time_s' is not regular.*--fps"):
        read_take(path)
    assert read_take(path, fps=10.0).fps == 10.0


def test_fps_argument_overrides_the_file(tmp_path: Path) -> None:
    write_take(tmp_path / "t.npz", np.ones((3, 1, 3)), 60.0)
    take = read_take(tmp_path / "t.npz", fps=30.0)
    assert take.fps == 30.0 and take.meta["fps_from"] == "argument"
    assert read_take(tmp_path / "t.npz").meta["fps_from"] == "file"


def test_openface_csv_by_hand(tmp_path: Path) -> None:
    path = tmp_path / "of.csv"
    path.write_text(
        "frame, face_id, timestamp, confidence, success, x_0, x_1, y_0, y_1, "
        "X_0, X_1, Y_0, Y_1, Z_0, Z_1, AU01_r\n"
        "1, 0, 0.000, 0.98, 1, 100, 101, 200, 201, -1.5, 2.5, 3.5, 4.5, 600, 601, 0.2\n"
        "2, 0, 0.033, 0.10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0\n"
        "3, 0, 0.067, 0.97, 1, 102, 103, 202, 203, -1.0, 3.0, 4.0, 5.0, 610, 611, 0.1\n"
    )
    take = read_take(path)
    assert take.names == ["lm0", "lm1"] and take.units == "mm" and take.meta["format"] == "openface"
    assert take.fps == 30.0  # 0.033 / 0.034 steps at millisecond precision
    expected = np.array(
        [
            [[-1.5, 3.5, 600.0], [2.5, 4.5, 601.0]],
            [[np.nan] * 3, [np.nan] * 3],  # success == 0
            [[-1.0, 4.0, 610.0], [3.0, 5.0, 611.0]],
        ]
    )
    assert np.array_equal(take.positions, expected, equal_nan=True)


def test_npz_valid_mask_and_units_and_faces(tmp_path: Path) -> None:
    path = tmp_path / "mesh.npz"
    x = np.arange(4 * 3 * 3, dtype=np.float32).reshape(4, 3, 3)
    np.savez(
        path,
        positions=x,
        fps=np.float32(23.976025),
        valid=np.array([True, False, True, True]),
        marker_names=np.array(["a", "b", "c"]),
        units="pixels (x, y image coordinates)",
        faces=np.array([[0, 1, 2]]),
    )
    take = read_take(path)
    assert np.isnan(take.positions[1]).all()
    assert np.array_equal(take.positions[[0, 2, 3]], x[[0, 2, 3]].astype(np.float64))
    assert take.fps == 23.976025 and take.names == ["a", "b", "c"] and take.units == "px"
    assert take.faces is not None and take.faces.tolist() == [[0, 1, 2]]


# -------------------------------------------------------------------------------------------- the real files


def test_animface_npz_and_csv_agree(shared_data: Path) -> None:
    a = read_take(shared_data / "animface" / "AnimFace_Cheeks.npz")
    b = read_take(shared_data / "animface" / "AnimFace_Cheeks.csv")
    assert a.positions.shape == b.positions.shape == (1499, 41, 3)
    assert a.fps == b.fps == 60.0
    assert a.names == b.names and a.names is not None and a.names[:2] == ["ForeHead_M", "ForeHead_L"]
    assert a.units == "cm" and b.units == ""
    # the CSV holds 5 decimals of the same float32 values
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1.5e-5)


def test_animface_eyebrows(shared_data: Path) -> None:
    take = read_take(shared_data / "animface" / "AnimFace_Eyebrows.npz")
    assert take.positions.shape == (902, 41, 3) and take.fps == 60.0 and np.isfinite(take.positions).all()


def test_openface_fixture(shared_data: Path) -> None:
    take = read_take(shared_data / "openface" / "OpenFace_Test.csv")
    assert take.positions.shape == (100, 68, 3)
    assert take.units == "mm" and np.isfinite(take.positions).all()
    assert take.fps == 1000.0  # the fixture's fake 1 ms timestamps
    assert take.positions[0, 0].tolist() == [-62.2713, 1.73505, 637.661]  # X_0, Y_0, Z_0 of row 1


def test_mediapipe_npz(shared_data: Path) -> None:
    take = read_take(shared_data / "mediapipe468" / "wolfgang_mediapipe468.npz")
    assert take.positions.shape == (472, 468, 3)
    assert take.fps == pytest.approx(23.976, abs=1e-4) and take.units == "px"
    assert take.names is None


def test_bundled_sample() -> None:
    take = read_take(SAMPLE)
    assert take.positions.shape == (720, 41, 3)
    assert take.fps == 60.0 and take.units == "cm" and np.isfinite(take.positions).all()
    with np.load(SAMPLE) as raw:
        assert raw["positions"].dtype == np.float32
        assert sorted(raw.files) == ["fps", "marker_names", "positions", "time_s", "units"]
        assert raw["time_s"][0] == 0.0 and raw["time_s"][-1] == np.float32(719 / 60)


def test_bundled_sample_is_the_documented_cut(shared_data: Path) -> None:
    with np.load(SAMPLE) as sample, np.load(shared_data / "animface" / "AnimFace_Cheeks.npz") as source:
        assert np.array_equal(sample["positions"], source["positions"][60:780])
        assert np.array_equal(sample["marker_names"], source["marker_names"])


# -------------------------------------------------------------------------------------------- bad inputs


def write_bytes(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def bad_npz(path: Path, **arrays: object) -> Path:
    np.savez(path, **arrays)  # type: ignore[arg-type]
    return path


def valid_c3d(path: Path) -> Path:
    write_take(path, np.ones((50, 3, 3)), 60.0, ["a", "b", "c"])
    return path


def truncated_c3d(path: Path) -> Path:
    data = valid_c3d(path).read_bytes()  # 50 frames x 3 points x 16 bytes of data after the parameters
    return write_bytes(path, data[:3000])


def rateless_c3d(path: Path) -> Path:
    """A valid file whose POINT:RATE and header rate are 0 (ezc3d itself refuses to write one)."""
    data = bytearray(valid_c3d(path).read_bytes())
    entry = max(data.find(b"\x04\x01RATE"), data.find(b"\xfc\x01RATE"))  # POINT (group 1), maybe locked
    assert entry > 0 and data[entry + 8 : entry + 10] == b"\x04\x00"  # float, 0 dimensions
    data[entry + 10 : entry + 14] = bytes(4)
    data[20:24] = bytes(4)
    return write_bytes(path, bytes(data))


BAD_INPUTS = {
    "missing": ("gone.npz", lambda p: p, "no such file"),
    "suffix": ("take.txt", lambda p: write_bytes(p, b"1,2,3\n"), "unknown file type ('.txt'"),
    "corrupt npz": ("junk.npz", lambda p: write_bytes(p, b"PK\x03\x04 not a zip"), "not a readable .npz"),
    "no positions": ("nopos.npz", lambda p: bad_npz(p, fps=60.0), "no 'positions' array"),
    "npz shape": ("flat.npz", lambda p: bad_npz(p, positions=np.zeros((5, 4, 2)), fps=60.0), "(T, N, 3)"),
    "npz no frames": (
        "empty.npz",
        lambda p: bad_npz(p, positions=np.zeros((0, 4, 3)), fps=60.0),
        "no frames",
    ),
    "npz no points": (
        "nopts.npz",
        lambda p: bad_npz(p, positions=np.zeros((5, 0, 3)), fps=60.0),
        "no points",
    ),
    "npz text": ("text.npz", lambda p: bad_npz(p, positions=np.full((2, 1, 3), "a"), fps=1.0), "numeric"),
    "npz objects": (
        "pickled.npz",
        lambda p: bad_npz(p, positions=np.zeros((2, 2, 3)), fps=60.0, names=np.array(["a", 1], dtype=object)),
        "key 'names' holds Python objects",
    ),
    "npz no fps": (
        "nofps.npz",
        lambda p: bad_npz(p, positions=np.zeros((2, 2, 3))),
        "no 'fps' key; give the",
    ),
    "npz bad fps": (
        "zero.npz",
        lambda p: bad_npz(p, positions=np.zeros((2, 2, 3)), fps=0.0),
        "'fps' must be",
    ),
    "npz valid": (
        "valid.npz",
        lambda p: bad_npz(p, positions=np.zeros((2, 2, 3)), fps=1.0, valid=np.ones(3, bool)),
        "'valid' must be a (2,) bool array",
    ),
    "npz names": (
        "names.npz",
        lambda p: bad_npz(p, positions=np.zeros((2, 2, 3)), fps=1.0, names=np.array(["a"])),
        "'names' has 1 names for 2 points",
    ),
    "csv cell": (
        "cell.csv",
        lambda p: write_bytes(p, b"frame,time_s,A_X,A_Y,A_Z\n0,0.0,1,2,3\n1,0.1,1,abc,3\n"),
        "line 3 (frame 1), column 'A_Y': 'abc' is not a number",
    ),
    "csv time cell": (
        "time.csv",
        lambda p: write_bytes(p, b"frame,time_s,A_X,A_Y,A_Z\n0,0.0,1,2,3\n1,later,1,2,3\n"),
        "line 3 (frame 1), column 'time_s': 'later' is not a number",
    ),
    "csv empty": ("empty.csv", lambda p: write_bytes(p, b""), "the file is empty"),
    "csv header only": ("head.csv", lambda p: write_bytes(p, b"frame,time_s,A_X,A_Y,A_Z\n"), "no frames"),
    "csv no points": ("nopts.csv", lambda p: write_bytes(p, b"frame,time_s\n0,0.0\n1,0.1\n"), "no points"),
    "csv column": (
        "col.csv",
        lambda p: write_bytes(p, b"A_X,A_Y,A_Z,foo\n1,2,3,4\n"),
        "column 'foo' is neither",
    ),
    "csv no z": ("noz.csv", lambda p: write_bytes(p, b"A_X,A_Y\n1,2\n"), "point 'A' has no A_Z column"),
    "csv ragged": (
        "ragged.csv",
        lambda p: write_bytes(p, b"A_X,A_Y,A_Z\n1,2,3\n1,2\n"),
        "line 3 has 2 cells, the header has 3",
    ),
    "csv binary": ("bin.csv", lambda p: write_bytes(p, b"\xff\xfe\x00\x81garbage"), "not a UTF-8 text file"),
    "openface faces": (
        "multi.csv",
        lambda p: write_bytes(
            p, b"frame, face_id, timestamp, X_0, Y_0, Z_0\n1, 0, 0.0, 1, 2, 3\n1, 1, 0.0, 1, 2, 3\n"
        ),
        "holds 2 faces",
    ),
    "c3d garbage": ("junk.c3d", lambda p: write_bytes(p, b"\x02\x50" + bytes(100)), "not a C3D file"),
    "c3d truncated": ("cut.c3d", truncated_c3d, "the C3D file is truncated"),
    "c3d no rate": (
        "norate.c3d",
        rateless_c3d,
        "no frame rate (POINT:RATE is 0); give the frame rate with --fps",
    ),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_names_the_file_and_the_problem(tmp_path: Path, case: str) -> None:
    name, make, problem = BAD_INPUTS[case]
    path = make(tmp_path / name)
    with pytest.raises(TakeError) as err:
        read_take(path)
    message = str(err.value)
    assert message.startswith(f"{tmp_path / name}: ")
    assert problem in message
    assert "\n" not in message


def test_bad_fps_argument(tmp_path: Path) -> None:
    write_take(tmp_path / "t.npz", np.ones((2, 1, 3)), 60.0)
    with pytest.raises(TakeError, match="fps must be a positive number, got -1"):
        read_take(tmp_path / "t.npz", fps=-1)


# ------------------------------------------------------------------------------------------ atomic writing


def test_unknown_suffix_writes_nothing(tmp_path: Path) -> None:
    with pytest.raises(
        TakeError, match=r"out\.txt: unknown file type \('\.txt'; expected \.npz, \.csv or \.c3d\)"
    ):
        write_take(tmp_path / "out.txt", np.ones((2, 1, 3)), 60.0)
    with pytest.raises(TakeError, match="no suffix"):
        write_take(tmp_path / "out", np.ones((2, 1, 3)), 60.0)
    assert listing(tmp_path) == []


@pytest.mark.parametrize(
    ("positions", "fps", "names", "problem"),
    [
        (np.ones((2, 3)), 60.0, None, "positions must have shape (T, N, 3), got (2, 3)"),
        (np.ones((0, 1, 3)), 60.0, None, "the take has no frames"),
        (np.ones((2, 1, 3)), 0.0, None, "fps must be a positive number, got 0.0"),
        (np.ones((2, 2, 3)), 60.0, ["a", "a"], "point names are not unique: a"),
        (np.ones((2, 2, 3)), 60.0, ["a"], "1 point names for 2 points"),
    ],
)
def test_invalid_take_writes_nothing(
    tmp_path: Path, positions: np.ndarray, fps: float, names: list[str] | None, problem: str
) -> None:
    with pytest.raises(TakeError) as err:
        write_take(tmp_path / "out.c3d", positions, fps, names)
    assert str(err.value) == f"{tmp_path / 'out.c3d'}: {problem}"
    assert listing(tmp_path) == []


def test_missing_directory(tmp_path: Path) -> None:
    with pytest.raises(TakeError, match="does not exist"):
        write_take(tmp_path / "nowhere" / "out.npz", np.ones((2, 1, 3)), 60.0)


def half_then_fail(tmp: Path, take: object) -> None:
    tmp.write_text("frame,time_s,p0_X")
    raise OSError("disk full")


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".c3d"])
def test_failing_mid_write_leaves_no_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, suffix: str
) -> None:
    writer = {".csv": "_write_csv", ".npz": "_write_npz", ".c3d": "_write_c3d"}[suffix]
    monkeypatch.setattr(take_io, writer, half_then_fail)
    with pytest.raises(TakeError, match=r"cannot write the file \(disk full\)"):
        write_take(tmp_path / f"out{suffix}", np.ones((2, 1, 3)), 60.0)
    assert listing(tmp_path) == []


def test_failing_write_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "out.csv"
    write_take(target, np.ones((2, 1, 3)), 60.0)
    before = target.read_bytes()
    monkeypatch.setattr(take_io, "_write_csv", half_then_fail)
    with pytest.raises(TakeError):
        write_take(target, np.zeros((5, 1, 3)), 60.0)
    assert target.read_bytes() == before
    assert listing(tmp_path) == ["out.csv"]


def test_ezc3d_failing_mid_write_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken_write(self: ezc3d.c3d, path: str, **kwargs: object) -> None:
        Path(path).write_bytes(b"\x02\x50half")
        raise RuntimeError("ezc3d gave up")

    monkeypatch.setattr(ezc3d.c3d, "write", broken_write)
    with pytest.raises(TakeError, match="ezc3d gave up"):
        write_take(tmp_path / "out.c3d", np.ones((2, 1, 3)), 60.0)
    assert listing(tmp_path) == []


def test_written_file_gets_the_usual_permissions(tmp_path: Path) -> None:
    write_take(tmp_path / "out.npz", np.ones((2, 1, 3)), 60.0)
    (tmp_path / "plain").write_bytes(b"")  # what open() gives under the current umask
    assert os.stat(tmp_path / "out.npz").st_mode == os.stat(tmp_path / "plain").st_mode
