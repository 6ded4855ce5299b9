"""The OpenFace 2.x CSV (offline.formats.openface_csv): its sniff, by hand, the real fixture, bad inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from offline.formats import openface_csv, read_take
from tests.test_formats import ANIMFACE_HEAD, OPENFACE_HEAD, BadInput, check_bad_input, write_bytes


def test_sniff_wants_x0_y0_and_z0_in_the_header_row() -> None:
    assert openface_csv.sniff(OPENFACE_HEAD)
    assert openface_csv.sniff(b"\xef\xbb\xbf\n\n X_0 ,Y_0,Z_0\r\n")  # BOM, blank lines, spaces, CRLF
    assert not openface_csv.sniff(ANIMFACE_HEAD)
    assert not openface_csv.sniff(b"X_0,Y_0\n1,2\n")
    assert not openface_csv.sniff(b"A_X,A_Y,A_Z\nX_0,Y_0,Z_0\n")
    assert not openface_csv.sniff(b"")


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


def test_openface_fixture(shared_data: Path) -> None:
    take = read_take(shared_data / "openface" / "OpenFace_Test.csv")
    assert take.positions.shape == (100, 68, 3)
    assert take.units == "mm" and np.isfinite(take.positions).all()
    assert take.fps == 1000.0  # the fixture's fake 1 ms timestamps
    assert take.positions[0, 0].tolist() == [-62.2713, 1.73505, 637.661]  # X_0, Y_0, Z_0 of row 1


BAD_INPUTS: dict[str, BadInput] = {
    "openface faces": (
        "multi.csv",
        lambda p: write_bytes(p, b"frame, face_id, timestamp, X_0, Y_0, Z_0\n1, 0, 0.0, 1, 2, 3\n1, 1, 0.0, 1, 2, 3\n"),
        "holds 2 faces",
    ),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_names_the_file_and_the_problem(tmp_path: Path, case: str) -> None:
    check_bad_input(tmp_path, BAD_INPUTS[case])
