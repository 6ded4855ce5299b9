"""Reading and writing takes (offline.formats): the registry, the checks every format shares, atomic writing.

The helpers here (`seeded_take`, `missing`, `listing`, `write_bytes`, `check_bad_input`) are shared by the tests
of each format module (tests/test_formats_<module>.py).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import offline.formats as formats
from offline.errors import TakeError
from offline.formats import format_for, read_take, write_take

NAMES = ["Chin", "Mouth_Lend", "lip up", "p_X"]
OPENFACE_HEAD = b"frame, face_id, timestamp, confidence, success, x_0, y_0, X_0, Y_0, Z_0\n1, 0, 0.0, 1, 1"
ANIMFACE_HEAD = b"frame,time_s,A_X,A_Y,A_Z\n0,0.0,1,2,3\n"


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


def write_bytes(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


BadInput = tuple[str, Callable[[Path], Path], str]  # file name, how to make it, what the message must say


def check_bad_input(tmp_path: Path, case: BadInput) -> None:
    """Reading the bad file raises a one-line `TakeError` that names the file and the problem."""
    name, make, problem = case
    path = make(tmp_path / name)
    with pytest.raises(TakeError) as err:
        read_take(path)
    message = str(err.value)
    assert message.startswith(f"{tmp_path / name}: ")
    assert problem in message
    assert "\n" not in message


# ----------------------------------------------------------------------------------------------- the registry


@pytest.mark.parametrize(
    ("path", "name"),
    [("t.npz", "npz"), ("T.NPZ", "npz"), ("t.c3d", "c3d"), ("t.C3D", "c3d"), ("t.csv", "animface_csv")],
)
def test_registry_picks_the_format_by_suffix(path: str, name: str) -> None:
    assert format_for(path).name == name
    assert format_for(path, writing=True).name == name


def test_registry_picks_the_csv_layout_by_its_header() -> None:
    assert format_for("t.csv", OPENFACE_HEAD).name == "openface_csv"
    assert format_for("t.CSV", b"\xef\xbb\xbf\r\n" + OPENFACE_HEAD.replace(b"\n", b"\r\n")).name == "openface_csv"
    assert format_for("t.csv", ANIMFACE_HEAD).name == "animface_csv"
    assert format_for("t.csv", b"X_0,Y_0\n1,2\n").name == "animface_csv"  # Z_0 too, or it is not OpenFace
    assert format_for("t.csv", b"A_X,A_Y,A_Z\nX_0,Y_0,Z_0\n").name == "animface_csv"  # the header row only
    assert format_for("t.csv", b"\xff\xfe\x00\x81garbage").name == "animface_csv"  # its reader will say why
    assert format_for("t.csv", b"").name == "animface_csv"
    assert format_for("t.csv", OPENFACE_HEAD, writing=True).name == "animface_csv"  # the only CSV writer


def test_read_take_reads_the_sniffed_csv_layout(tmp_path: Path) -> None:
    openface = write_bytes(tmp_path / "of.csv", b"\xef\xbb\xbf\n" + OPENFACE_HEAD + b", 2, 3, 4, 5, 6\n")
    animface = write_bytes(tmp_path / "af.csv", ANIMFACE_HEAD)
    assert read_take(openface, fps=30.0).meta["format"] == "openface"
    assert read_take(animface, fps=30.0).meta["format"] == "csv"
    with pytest.raises(TakeError, match="column 'X_0' is neither frame, time_s nor <name>_X"):
        read_take(write_bytes(tmp_path / "half.csv", b"X_0,Y_0\n1,2\n"), fps=30.0)


def test_the_registry_lists_every_format() -> None:
    assert list(formats.FORMATS) == [
        "npz", "weights_npz", "livelink_csv", "weights_csv", "openface_csv", "animface_csv", "c3d"
    ]  # fmt: skip
    assert formats.suffixes() == formats.suffixes(writing=True) == [".npz", ".csv", ".c3d"]
    assert formats.suffixes(writing=True, kind="weights") == [".npz", ".csv"]
    assert formats.FORMATS["openface_csv"].write is None and formats.FORMATS["weights_csv"].write is None
    sniffing = {"weights_npz", "livelink_csv", "weights_csv", "openface_csv"}
    assert all((f.sniff is None) == (name not in sniffing) for name, f in formats.FORMATS.items())
    weights = {name for name, f in formats.FORMATS.items() if f.kind == "weights"}
    assert weights == {"weights_npz", "livelink_csv", "weights_csv"}
    assert formats.described() == (
        ".npz (points or blendshape weights), .csv (Live Link Face, a table of time and blendshape weights, "
        "OpenFace 2.x or AnimFace) or .c3d"
    )


@pytest.mark.parametrize(("name", "shown"), [("take.txt", "'.txt'"), ("take.Json", "'.Json'"), ("take", "no suffix")])
def test_unknown_suffix_is_one_line(tmp_path: Path, name: str, shown: str) -> None:
    path = write_bytes(tmp_path / name, b"1,2,3\n")
    expected = f"{path}: unknown file type ({shown}; expected .npz, .csv or .c3d)"
    with pytest.raises(TakeError) as err:
        read_take(path)
    assert str(err.value) == expected
    with pytest.raises(TakeError) as err:
        format_for(path)
    assert str(err.value) == expected


# ---------------------------------------------------------------------------------------- every format


@pytest.mark.parametrize("suffix", [".csv", ".c3d"])
def test_default_names_are_p0_p1(tmp_path: Path, suffix: str) -> None:
    write_take(tmp_path / f"t{suffix}", np.ones((3, 2, 3)), 30.0)
    assert read_take(tmp_path / f"t{suffix}").names == ["p0", "p1"]


def test_fps_argument_overrides_the_file(tmp_path: Path) -> None:
    write_take(tmp_path / "t.npz", np.ones((3, 1, 3)), 60.0)
    take = read_take(tmp_path / "t.npz", fps=30.0)
    assert take.fps == 30.0 and take.meta["fps_from"] == "argument"
    assert read_take(tmp_path / "t.npz").meta["fps_from"] == "file"


def test_animface_npz_and_csv_agree(shared_data: Path) -> None:
    a = read_take(shared_data / "animface" / "AnimFace_Cheeks.npz")
    b = read_take(shared_data / "animface" / "AnimFace_Cheeks.csv")
    assert a.positions.shape == b.positions.shape == (1499, 41, 3)
    assert a.fps == b.fps == 60.0
    assert a.names == b.names and a.names is not None and a.names[:2] == ["ForeHead_M", "ForeHead_L"]
    assert a.units == "cm" and b.units == ""
    # the CSV holds 5 decimals of the same float32 values
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1.5e-5)


BAD_INPUTS: dict[str, BadInput] = {
    "missing": ("gone.npz", lambda p: p, "no such file"),
    "suffix": ("take.txt", lambda p: write_bytes(p, b"1,2,3\n"), "unknown file type ('.txt'"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_names_the_file_and_the_problem(tmp_path: Path, case: str) -> None:
    check_bad_input(tmp_path, BAD_INPUTS[case])


def test_bad_fps_argument(tmp_path: Path) -> None:
    write_take(tmp_path / "t.npz", np.ones((2, 1, 3)), 60.0)
    with pytest.raises(TakeError, match="fps must be a positive number, got -1"):
        read_take(tmp_path / "t.npz", fps=-1)


# ------------------------------------------------------------------------------------------ atomic writing


def test_unknown_suffix_writes_nothing(tmp_path: Path) -> None:
    with pytest.raises(TakeError, match=r"out\.txt: unknown file type \('\.txt'; expected \.npz, \.csv or \.c3d\)"):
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


def break_writer(monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    """Register format `name` with a writer that writes half a file, then fails."""
    monkeypatch.setitem(formats.FORMATS, name, replace(formats.FORMATS[name], write=half_then_fail))


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".c3d"])
def test_failing_mid_write_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, suffix: str) -> None:
    break_writer(monkeypatch, {".csv": "animface_csv", ".npz": "npz", ".c3d": "c3d"}[suffix])
    with pytest.raises(TakeError, match=r"cannot write the file \(disk full\)"):
        write_take(tmp_path / f"out{suffix}", np.ones((2, 1, 3)), 60.0)
    assert listing(tmp_path) == []


def test_failing_write_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "out.csv"
    write_take(target, np.ones((2, 1, 3)), 60.0)
    before = target.read_bytes()
    break_writer(monkeypatch, "animface_csv")
    with pytest.raises(TakeError):
        write_take(target, np.zeros((5, 1, 3)), 60.0)
    assert target.read_bytes() == before
    assert listing(tmp_path) == ["out.csv"]


def test_written_file_gets_the_usual_permissions(tmp_path: Path) -> None:
    write_take(tmp_path / "out.npz", np.ones((2, 1, 3)), 60.0)
    (tmp_path / "plain").write_bytes(b"")  # what open() gives under the current umask
    assert os.stat(tmp_path / "out.npz").st_mode == os.stat(tmp_path / "plain").st_mode
