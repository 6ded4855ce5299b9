"""A recorded Live Link Face CSV replayed through ``python -m stream run``: the recording keeps the take's layout,
and ``--llf-out`` sends the take's own head and eye rotations with each frame (real processes, 127.0.0.1)."""

from __future__ import annotations

import csv
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from offline import anticipate, learn, read_take
from offline.blendshapes import ROTATION_NAMES
from tests.test_livelink_link import decode

pytestmark = pytest.mark.slow  # every test here runs python -m stream on a real take

ROOT = Path(__file__).resolve().parents[1]
LOOKAHEAD = 18


def _rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def test_replay_writes_the_takes_layout_with_the_streams_weights(shared_data, tmp_path):
    src = shared_data / "arkit" / "MySlate_15_Vislabs_iPhone.csv"
    take = read_take(src)
    model = learn(take)
    model.save(tmp_path / "m.npz")
    out = tmp_path / "rec.csv"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "stream",
            "run",
            "--model",
            str(tmp_path / "m.npz"),
            "--replay",
            str(src),
            "--lookahead",
            str(LOOKAHEAD),
            "--out",
            str(out),
            "-q",
        ],
        cwd=ROOT,
        check=True,
        timeout=120,
    )
    got, want = _rows(out), _rows(src)
    assert got[0] == want[0] and len(got) == len(want)
    header = [h.strip().lower() for h in want[0]]
    keep = [
        i for i, h in enumerate(header) if h in ("timecode", "blendshapecount") or h.endswith(("yaw", "pitch", "roll"))
    ]
    assert len(keep) == 2 + 9
    for g, w in zip(got[1:], want[1:], strict=True):
        assert [g[i] for i in keep] == [w[i] for i in keep]
    expected = anticipate(take, model, horizon=LOOKAHEAD).positions[:, :, 0]
    back = read_take(out).positions[:, :, 0]
    np.testing.assert_allclose(back, expected, rtol=0, atol=1e-12)


def test_replay_into_llf_out_sends_the_takes_rotations(shared_data, tmp_path):
    src = shared_data / "arkit" / "MySlate_15_Vislabs_iPhone.csv"
    take = read_take(src)
    learn(take).save(tmp_path / "m.npz")
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(10.0)
    port = rx.getsockname()[1]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "stream",
            "run",
            "--model",
            str(tmp_path / "m.npz"),
            "--replay",
            str(src),
            "--lookahead",
            str(LOOKAHEAD),
            "--llf-out",
            f"127.0.0.1:{port}",
            "--fast",
            "-q",
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        got = []
        while len(got) < take.frames:
            got.append(decode(rx.recv(4096)))
        assert proc.wait(timeout=60) == 0
    finally:
        proc.kill()
        rx.close()
    wt = take.meta["weight_take"]
    col = {n: i for i, n in enumerate(wt.rotation_names)}
    want = np.column_stack([wt.rotations[:, col[n]] for n in ROTATION_NAMES]).astype(np.float32)
    sent = np.array([p["rotations"] for p in got], dtype=np.float32)
    np.testing.assert_array_equal(sent, np.nan_to_num(want, nan=0.0))


def test_a_weight_recording_in_a_format_that_cannot_hold_weights_is_refused_before_the_run(shared_data, tmp_path):
    src = shared_data / "arkit" / "MySlate_15_Vislabs_iPhone.csv"
    learn(read_take(src)).save(tmp_path / "m.npz")
    got = subprocess.run(
        [
            sys.executable,
            "-m",
            "stream",
            "run",
            "--model",
            str(tmp_path / "m.npz"),
            "--replay",
            str(src),
            "--out",
            str(tmp_path / "rec.c3d"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert got.returncode == 2
    lines = got.stderr.strip().splitlines()
    assert len(lines) == 1 and "rec.c3d" in lines[0] and "blendshape weights" in lines[0], got.stderr
    assert "frames through" not in got.stdout and not (tmp_path / "rec.c3d").exists()
