"""The weights .npz (offline.formats.weights_npz): round trips, dialects and scales, the sniff."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from offline.formats import weights_npz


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
