"""The .npz take (offline.formats.npz): round trips, the real files, and every bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import offline
from offline.formats import read_take, write_take
from tests.test_formats import NAMES, BadInput, check_bad_input, seeded_take, write_bytes

SAMPLE = Path(offline.__file__).resolve().parent / "data" / "animface_cheeks_sample.npz"


def test_npz_round_trip_is_exact(tmp_path: Path) -> None:
    x = seeded_take()
    write_take(tmp_path / "t.npz", x, 59.94, NAMES, "mm")
    take = read_take(tmp_path / "t.npz")
    assert np.array_equal(take.positions, x, equal_nan=True)  # the inf stays an inf: npz keeps what it gets
    assert take.positions.dtype == np.float64
    assert (take.fps, take.names, take.units) == (59.94, NAMES, "mm")
    assert take.source == str(tmp_path / "t.npz")


def test_npz_without_names_reads_back_without_names(tmp_path: Path) -> None:
    write_take(tmp_path / "t.npz", np.ones((3, 2, 3)), 30.0)
    take = read_take(tmp_path / "t.npz")
    assert take.names is None and take.units == ""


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


def test_animface_eyebrows(shared_data: Path) -> None:
    take = read_take(shared_data / "animface" / "AnimFace_Eyebrows.npz")
    assert take.positions.shape == (902, 41, 3) and take.fps == 60.0 and np.isfinite(take.positions).all()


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


def bad_npz(path: Path, **arrays: object) -> Path:
    np.savez(path, **arrays)  # type: ignore[arg-type]
    return path


BAD_INPUTS: dict[str, BadInput] = {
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
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_names_the_file_and_the_problem(tmp_path: Path, case: str) -> None:
    check_bad_input(tmp_path, BAD_INPUTS[case])
