"""The weights .npz (offline.formats.weights_npz): round trips, dialects and scales, the sniff."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from offline import blendshapes as bs
from offline.formats import HEAD_BYTES, format_for, read_take, weights_npz, write_take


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
