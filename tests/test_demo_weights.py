"""``python -m stream demo --weights``: the demo on the bundled blendshape take, and the take itself."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from offline import anticipate, read_take
from offline.blendshapes import is_weights
from offline.model import Model
from stream.weight_demo import OUTPUTS, weight_sample_path


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo run once, in a folder of its own (no ../shared beside it: the take comes from the package)."""
    cwd = tmp_path_factory.mktemp("demo")
    proc = subprocess.run(
        [sys.executable, "-m", "stream", "demo", "--weights", "--fast", "-q"],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )
    return proc, cwd / "stream-out-weights"


@pytest.mark.slow
def test_the_weight_demo_writes_its_outputs(demo):
    proc, out = demo
    assert proc.returncode == 0, proc.stderr
    for name in OUTPUTS:
        assert (out / name).is_file(), name
    assert "anticipations planned" in proc.stdout and "blendshape take" in proc.stdout
    report = json.loads((out / "report.json").read_text())
    assert report["method"] == "refined" and report["lookahead"] == 10  # a replay's 0.3 s at 30.004 fps: ceil(9.0012)
    assert len(report["targets"]) >= 3
    names = set(read_take(weight_sample_path()).names)
    for t in report["targets"]:
        assert t["channels_moved"] and set(t["channels_moved"]) <= names
    model = Model.load(out / "model.npz")
    assert model.units == "weight" and model.upper is not None


@pytest.mark.slow
def test_the_weight_demo_recording_is_the_stream_and_a_live_link_csv_in_the_inputs_layout(demo):
    proc, out = demo
    assert proc.returncode == 0, proc.stderr
    sample = weight_sample_path()
    take = read_take(sample)
    model = Model.load(out / "model.npz")
    lookahead = json.loads((out / "report.json").read_text())["lookahead"]
    expected = anticipate(take, model, horizon=lookahead).positions[:, :, 0]
    with np.load(out / "recording.npz") as rec:
        weights, after = rec["weights"], rec["emitted_after_input"]
        assert list(rec["names"]) == take.names and float(rec["fps"]) == take.fps
    frames = take.frames
    np.testing.assert_array_equal(after, np.minimum(np.arange(frames) + lookahead, frames - 1))
    np.testing.assert_allclose(weights, expected, rtol=0, atol=1e-9 * np.ptp(expected))
    # The CSV: the input's header and timecodes, row for row; the weights those of the recording.
    lines_in = sample.read_text(encoding="utf-8").splitlines()
    lines_out = (out / "recording.csv").read_text(encoding="utf-8").splitlines()
    assert lines_out[0] == lines_in[0]
    assert [r.split(",", 1)[0] for r in lines_out] == [r.split(",", 1)[0] for r in lines_in]
    back = read_take(out / "recording.csv")
    assert is_weights(back) and back.frames == frames
    rows = np.isfinite(take.positions[:, :, 0]).all(axis=1)  # the row the app did not write stays missing
    np.testing.assert_allclose(back.positions[rows, :, 0], weights[rows], rtol=0, atol=1e-9)


def test_the_bundled_take_is_its_source_rows_byte_for_byte(shared_data):
    source = (shared_data / "arkit" / "alex_rom_3.csv").read_bytes().splitlines(keepends=True)
    sample = weight_sample_path().read_bytes().splitlines(keepends=True)
    assert sample[0] == source[0]
    start = source.index(sample[1])
    assert sample[1:] == source[start : start + len(sample) - 1]
    take, whole = read_take(weight_sample_path()), read_take(shared_data / "arkit" / "alex_rom_3.csv")
    assert take.frames == 1050
    np.testing.assert_array_equal(take.positions, whole.positions[1890:2940])


def test_the_bundled_take_carries_its_license():
    folder = weight_sample_path().parent
    assert "Copyright (c) 2021 Alexandre Donciu-Julin" in (folder / "LICENSE.alexdjulin").read_text()
    text = (folder / "alex_rom_3_sample.md").read_text()
    assert "alexdjulin/LiveLinkFace-CSV-Retarget-For-Motionbuilder" in text and "MIT" in text
