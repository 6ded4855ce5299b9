"""The AnimFace CSV layout (offline.formats.animface_csv, over csv_table): round trip, by hand, bad inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from offline.errors import TakeError
from offline.formats import read_take, write_take
from tests.test_formats import NAMES, BadInput, check_bad_input, missing, seeded_take, write_bytes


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


BAD_INPUTS: dict[str, BadInput] = {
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
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_names_the_file_and_the_problem(tmp_path: Path, case: str) -> None:
    check_bad_input(tmp_path, BAD_INPUTS[case])
