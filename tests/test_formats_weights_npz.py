"""The weights .npz (offline.formats.weights_npz): round trips, dialects and scales, the sniff, hostile archives
(built with the helpers of tests/test_hostile_files.py)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from offline import blendshapes as bs
from offline.cli import main as offline_main
from offline.errors import TakeError
from offline.formats import HEAD_BYTES, format_for, read_take, weights_npz, write_take
from tests.test_hostile_files import (
    BOMB_BYTES,
    deflated,
    low_memory,
    npy,
    npy_header,
    one_line_error,
    write_zip,
    zero_bomb,
)


def test_npz_round_trip_and_dialects(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    weights = rng.random((20, 3)) * 100.0
    path = tmp_path / "w.npz"
    np.savez(
        path,
        weights=weights,
        names=np.array(["eyeBlink_L", "jawOpen", "Joy"]),
        fps=np.float32(59.94),
        scale=100.0,
        rotations=np.zeros((20, 1)),
        rotation_names=np.array(["HeadYaw"]),
    )
    assert weights_npz.sniff(path.read_bytes()[:4096])
    take = weights_npz.read_npz(path, str(path), None)
    assert take.names == ["eyeBlinkLeft", "jawOpen", "Joy"] and take.dialect == "mixed" and take.scale == 100.0
    assert take.fps == 59.94 and np.array_equal(take.weights, weights / 100.0)
    assert take.rotation_names == ["headYaw"]
    out = tmp_path / "out.npz"
    weights_npz.write_npz(out, take)
    assert weights_npz.sniff(out.read_bytes()[:4096])
    back = weights_npz.read_npz(out, str(out), 25.0)
    assert back.fps == 25.0 and back.names == take.names and np.array_equal(back.weights, take.weights)
    assert back.rotations is not None and np.array_equal(back.rotations, take.rotations)
    np.savez(tmp_path / "pos.npz", positions=np.zeros((2, 1, 3)))
    assert not weights_npz.sniff((tmp_path / "pos.npz").read_bytes()[:4096])


# ---------------------------------------------------------------------------- through read_take and write_take


def weights_take(frames: int = 30) -> bs.WeightTake:
    rng = np.random.default_rng(9)
    weights = rng.random((frames, 52))
    weights[4, 7] = np.nan
    rotations = rng.normal(scale=0.1, size=(frames, 9))
    return bs.WeightTake(weights, 59.94, list(bs.ARKIT_NAMES), rotations, list(bs.ROTATION_NAMES), "synthetic")


def test_read_take_and_write_take_round_trip(tmp_path: Path) -> None:
    wt = weights_take()
    path = tmp_path / "w.npz"
    write_take(path, bs.take_of(wt))
    take = read_take(path)
    assert bs.is_weights(take) and take.meta["format"] == "weights_npz" and take.units == "weight"
    assert np.array_equal(take.positions, bs.take_of(wt).positions, equal_nan=True)
    assert take.fps == 59.94 and take.names == list(bs.ARKIT_NAMES)
    held = take.meta["weight_take"]
    assert np.array_equal(held.rotations, wt.rotations) and held.rotation_names == list(bs.ROTATION_NAMES)
    write_take(tmp_path / "again.npz", take)
    with np.load(path) as a, np.load(tmp_path / "again.npz") as b:
        assert a.files == b.files and all(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f") for k in a)


def test_a_live_link_csv_goes_to_npz_and_back(shared_data: Path, tmp_path: Path) -> None:
    take = read_take(shared_data / "arkit" / "MySlate_15_Vislabs_iPhone.csv")
    write_take(tmp_path / "w.npz", take)
    back = read_take(tmp_path / "w.npz")
    assert np.array_equal(back.positions, take.positions, equal_nan=True) and back.fps == take.fps
    held, original = back.meta["weight_take"], take.meta["weight_take"]
    assert np.array_equal(held.rotations, original.rotations, equal_nan=True)
    assert held.rotation_names == original.rotation_names


def test_the_sniff_reads_member_names_not_bytes(tmp_path: Path) -> None:
    write_take(tmp_path / "points.npz", np.ones((3, 2, 3)), 30.0)
    assert format_for("t.npz", (tmp_path / "points.npz").read_bytes()[:HEAD_BYTES]).name == "npz"
    assert not bs.is_weights(read_take(tmp_path / "points.npz"))
    # a take of points with a member called weights is a take of points, whichever comes first
    for order in (("positions", "weights"), ("weights", "positions")):
        arrays = {"positions": np.zeros((2, 1, 3)), "weights": np.zeros((2, 1)), "fps": 30.0}
        np.savez(tmp_path / "both.npz", **{k: arrays[k] for k in (*order, "fps")})
        assert read_take(tmp_path / "both.npz").meta["format"] == "npz"
    # the name inside a member's data is not a member
    np.savez(tmp_path / "text.npz", positions=np.zeros((2, 1, 3)), note=np.array("weights.npy"), fps=30.0)
    assert weights_npz.member_names((tmp_path / "text.npz").read_bytes()) == ["positions.npy", "note.npy", "fps.npy"]
    np.savez(tmp_path / "late.npz", names=np.array(["jawOpen"]), weights=np.zeros((2, 1)), fps=30.0)
    assert read_take(tmp_path / "late.npz").meta["format"] == "weights_npz"
    assert weights_npz.member_names(b"") == [] and weights_npz.member_names(b"PK\x03\x04\x00") == []
    assert weights_npz.member_names((tmp_path / "late.npz").read_bytes()[:36]) == []  # a name cut off


# ------------------------------------------------------------------------------------------- hostile archives

GOOD = {
    "weights.npy": deflated(npy(np.zeros((5, 2)))),
    "names.npy": deflated(npy(np.array(["jawOpen", "eyeBlinkLeft"]))),
    "fps.npy": deflated(npy(np.float64(60.0))),
}


@pytest.mark.slow
def test_a_weights_bomb_is_refused_before_it_is_inflated(tmp_path: Path, capsys) -> None:
    """A few MB that inflate to 4.66 GB of float32 weights, refused from the header (as a take they would be 37 GB
    of float64); weights whose header says (100, 2) over 4.66 GB, refused from the zip's directory."""
    frames = BOMB_BYTES // (52 * 4)
    names = deflated(npy(np.array(bs.ARKIT_NAMES)))
    members = {**GOOD, "weights.npy": zero_bomb(npy_header((frames, 52), "<f4"), frames * 52 * 4), "names.npy": names}
    path = write_zip(tmp_path / "bomb.npz", members)
    assert path.stat().st_size < 8_000_000 and format_for(path, path.read_bytes()[:HEAD_BYTES]).name == "weights_npz"
    low_memory(lambda: read_take(path))
    problem = f"'weights' (float32 ({frames}, 52), as a take's float64 positions) would take 37.3 GB; at most"
    with pytest.raises(TakeError, match=re.escape(problem)):
        read_take(path)
    assert offline_main([str(path), "--quiet"]) == 2
    one_line_error(capsys.readouterr().err, path, problem)
    lying = write_zip(tmp_path / "lying.npz", {**GOOD, "weights.npy": zero_bomb(npy_header((100, 2), "<f4"),
                                                                                 BOMB_BYTES)})  # fmt: skip
    low_memory(lambda: read_take(lying))
    with pytest.raises(TakeError, match=r"key 'weights': its header describes float32 \(100, 2\) \(800 B\), but the "
                                        r"member holds 4.66 GB"):  # fmt: skip
        read_take(lying)


@pytest.mark.parametrize(
    ("members", "problem"),
    [
        ({"names.npy": deflated(npy_header((2,), "<U10000000") + bytes(80_000_000))}, "holds strings of 40000000"),
        ({"names.npy": deflated(npy(np.array(["jawOpen"])))}, "'names' must be 2 strings, got <U7 (1,)"),
        ({"names.npy": None}, "no 'names' array (keys: weights, fps)"),
        ({"weights.npy": deflated(npy(np.array([["a", "b"]])))}, "'weights' must be a numeric (T, C) array, got <U1"),
        ({"weights.npy": deflated(npy_header((5, 2), "|O") + bytes(80))}, "key 'weights' holds Python objects"),
        ({"fps.npy": deflated(npy(np.float64(1e7)))}, "fps must be at most 10000, got 1e+07"),
        ({"fps.npy": deflated(npy_header((10**10,), "<f8"))}, "'fps' must be one positive number, got float64"),
        ({"fps.npy": deflated(npy(np.float64(np.nan)))}, "'fps' must be one positive number, got nan"),
        ({"scale.npy": deflated(npy(np.float64(-100.0)))}, "'scale' must be one positive number, got -100.0"),
        ({"rotations.npy": deflated(npy(np.zeros((5, 1))))}, "'rotations' and 'rotation_names' come together"),
        (
            {"rotations.npy": deflated(npy(np.zeros((4, 1)))), "rotation_names.npy": deflated(npy(np.array(["a"])))},
            "'rotations' must be a numeric (5, K) array, got float64 (4, 1)",
        ),
        (
            {"rotations.npy": deflated(npy_header((5, 10**6), "<f8")), "rotation_names.npy": deflated(npy([""]))},
            "'rotations' has 1000000 columns; at most 64 are read",
        ),
    ],
    ids=["huge names", "too few names", "no names", "text weights", "objects", "fps 1e7", "huge fps", "nan fps",
         "negative scale", "rotations alone", "rotations short", "rotations wide"],
)  # fmt: skip
def test_a_key_out_of_proportion_is_one_line(tmp_path: Path, members: dict, problem: str) -> None:
    given = {k: v for k, v in {**GOOD, **members}.items() if v is not None}
    path = write_zip(tmp_path / "w.npz", given)
    assert format_for(path, path.read_bytes()[:HEAD_BYTES]).name == "weights_npz"
    with pytest.raises(TakeError) as err:
        read_take(path)
    message = str(err.value)
    assert message.startswith(f"{path}: ") and problem in message and "\n" not in message


def test_a_truncated_weights_archive_is_one_line(tmp_path: Path) -> None:
    np.savez(tmp_path / "w.npz", weights=np.zeros((500, 52)), names=np.array(bs.ARKIT_NAMES), fps=60.0)
    data = (tmp_path / "w.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(TakeError) as err:
        read_take(tmp_path / "cut.npz")
    assert str(err.value).startswith(f"{tmp_path / 'cut.npz'}: not a readable .npz archive (a damaged or truncated")
