"""The .c3d take (offline.formats.c3d): round trips through ezc3d, missing samples, and every bad input."""

from __future__ import annotations

from pathlib import Path

import ezc3d
import numpy as np
import pytest

from offline.errors import TakeError
from offline.formats import read_take, write_take
from tests.test_formats import NAMES, BadInput, check_bad_input, listing, missing, seeded_take, write_bytes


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


def test_many_points_round_trip_through_c3d(tmp_path: Path) -> None:
    x = np.random.default_rng(1).normal(size=(4, 300, 3))  # more than 255 labels: LABELS and LABELS2
    names = [f"v{n}" for n in range(300)]
    write_take(tmp_path / "t.c3d", x, 30.0, names)
    take = read_take(tmp_path / "t.c3d")
    assert take.names == names
    np.testing.assert_allclose(take.positions, x, rtol=2.0**-23, atol=1e-7)


def test_ezc3d_failing_mid_write_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken_write(self: ezc3d.c3d, path: str, **kwargs: object) -> None:
        Path(path).write_bytes(b"\x02\x50half")
        raise RuntimeError("ezc3d gave up")

    monkeypatch.setattr(ezc3d.c3d, "write", broken_write)
    with pytest.raises(TakeError, match="ezc3d gave up"):
        write_take(tmp_path / "out.c3d", np.ones((2, 1, 3)), 60.0)
    assert listing(tmp_path) == []


# -------------------------------------------------------------------------------------------- bad inputs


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


BAD_INPUTS: dict[str, BadInput] = {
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
    check_bad_input(tmp_path, BAD_INPUTS[case])
