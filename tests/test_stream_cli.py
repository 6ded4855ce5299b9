"""``python -m stream``: calibrate, run, the recording's latency contract, models that do not fit."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from offline import anticipate, learn, read_take
from offline.errors import TakeError
from offline.model import Model
from stream.cli import main
from tests.test_stream import synthetic

ROOT = Path(__file__).resolve().parents[1]
MAIN_JOB_FILES = (
    "sample_anticipated.npz", "recording.npz", "report.json", "model.npz", "before_after.png", "before_after.gif"
)  # fmt: skip


@pytest.fixture()
def files(tmp_path):
    take = synthetic(400, head=True)
    path = tmp_path / "take.npz"
    np.savez(path, positions=take.positions, fps=take.fps, names=np.array(take.names))
    return tmp_path, path


def test_calibrate_then_run_records_the_latency_contract(files, capsys):
    tmp, path = files
    model_path = tmp / "model.npz"
    assert main(["calibrate", str(path), "-o", str(model_path), "--stabilize", "p4,p9,p14,p13"]) == 0
    out = tmp / "out.npz"
    report = tmp / "run.json"
    lookahead = 12
    assert (
        main(
            [
                "run",
                "--model",
                str(model_path),
                "--replay",
                str(path),
                "--lookahead",
                str(lookahead),
                "--out",
                str(out),
                "--report",
                str(report),
                "--quiet",
            ]
        )
        == 0
    )
    take = read_take(path)
    model = Model.load(model_path)
    with np.load(out) as rec:
        positions, after = rec["positions"], rec["emitted_after_input"]
    frames = take.frames
    # Output k left when input min(k + L, T - 1) arrived; the last L at close.
    np.testing.assert_array_equal(after, np.minimum(np.arange(frames) + lookahead, frames - 1))
    expected = anticipate(take, model, horizon=lookahead)
    np.testing.assert_allclose(positions, expected.positions, rtol=0, atol=1e-9 * np.ptp(expected.positions))
    data = json.loads(report.read_text())
    assert [t["window"][0] for t in data["targets"]] == pytest.approx(
        [p.window.start for p in expected.plans], abs=1e-9
    )
    assert data["lookahead"] == lookahead


def test_model_format_is_checked(files, tmp_path):
    tmp, path = files
    take = read_take(path)
    model = learn(take)
    good = tmp / "m.npz"
    model.save(good)
    with np.load(good) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    meta["version"] = 99
    arrays["meta"] = np.array(json.dumps(meta))
    bad = tmp / "future.npz"
    np.savez(bad, **arrays)
    with pytest.raises(TakeError, match="version 99"):
        Model.load(bad)
    plain = tmp / "plain.npz"
    np.savez(plain, positions=take.positions)
    with pytest.raises(TakeError, match="not a model"):
        Model.load(plain)
    with pytest.raises(TakeError, match="no such model"):
        Model.load(tmp / "missing.npz")


def test_run_refuses_a_take_that_does_not_fit(files, tmp_path, capsys):
    tmp, path = files
    model_path = tmp / "model.npz"
    assert main(["calibrate", str(path), "-o", str(model_path)]) == 0
    other = tmp / "other.npz"
    np.savez(other, positions=np.zeros((50, 7, 3)), fps=60.0)
    assert main(["run", "--model", str(model_path), "--replay", str(other), "--quiet"]) == 2
    assert "7 points, the model 15" in capsys.readouterr().err
    renamed = tmp / "renamed.npz"
    take = read_take(path)
    names = list(take.names)
    names[3] = "Chin"
    np.savez(renamed, positions=take.positions, fps=60.0, names=np.array(names))
    assert main(["run", "--model", str(model_path), "--replay", str(renamed), "--quiet"]) == 2
    assert "'Chin'" in capsys.readouterr().err
    assert main(["run", "--model", str(model_path), "--replay", str(path), "--lookahead", "1", "--quiet"]) == 2
    assert "at least r_f + 2" in capsys.readouterr().err


@pytest.mark.slow
def test_main_job_runs_on_the_bundled_sample(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "stream", "demo", "--fast"], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "stream-out"
    for name in MAIN_JOB_FILES:
        assert (out / name).exists(), name
    report = json.loads((out / "report.json").read_text())
    assert report["targets"]
    assert "anticipations" in proc.stderr


@pytest.mark.slow
def test_the_main_job_interrupted_keeps_what_went_through(tmp_path):
    # Ctrl-C halfway through the real-time replay: the frames through are flushed and every result is written
    # (exit 0, as run does), the recording as long as the summary says.
    import os
    import re
    import signal
    import time

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "stream"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        for line in proc.stdout:  # calibrated, now replaying in real time (12 s of take)
            if line.startswith("replaying"):
                break
        time.sleep(1.5)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    through = int(re.search(r"stopped: (\d+) of the take's 720 frames", out).group(1))
    assert 0 < through < 720
    folder = tmp_path / "stream-out"
    for name in MAIN_JOB_FILES:
        assert (folder / name).exists(), name
    assert read_take(folder / "sample_anticipated.npz").frames == through
    with np.load(folder / "recording.npz") as rec:
        assert len(rec["positions"]) == through


def test_run_takes_the_method_and_the_default_lookahead(files, capsys):
    tmp, path = files
    model_path = tmp / "model.npz"
    assert main(["calibrate", str(path), "-o", str(model_path), "--stabilize", "p4,p9,p14,p13"]) == 0
    assert Model.load(model_path).settings.method == "refined"
    for method in ("refined", "paper"):
        out = tmp / f"{method}.npz"
        assert (
            main(
                [
                    "run",
                    "--model",
                    str(model_path),
                    "--replay",
                    str(path),
                    "--out",
                    str(out),
                    "--quiet",
                    "--method",
                    method,
                ]
            )
            == 0
        )
        # 0.1 s at the take's 60 fps: 6 frames, and the output equals offline at that horizon with that method.
        assert "lookahead 6 frames (100 ms)" in capsys.readouterr().out
        model = Model.load(model_path)
        expected = anticipate(read_take(path), model, horizon=6, method=method)
        with np.load(out) as rec:
            motion = np.ptp(expected.analysis.x_f)
            np.testing.assert_allclose(rec["positions"], expected.positions, rtol=0, atol=1e-9 * motion)


def test_a_model_saved_before_the_refined_method_is_refused_by_name(files, capsys):
    tmp, path = files
    model_path = tmp / "old.npz"
    learn(read_take(path), stabilize=("p4", "p9", "p14", "p13")).save(model_path)
    with np.load(model_path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    del meta["a_max"], meta["settings"]["method"]  # as version 1 wrote it
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(model_path, **arrays)
    assert Model.load(model_path).settings.method == "paper"  # an old model keeps the method it was made with
    assert main(["run", "--model", str(model_path), "--replay", str(path), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["run", "--model", str(model_path), "--replay", str(path), "--quiet", "--method", "refined"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(model_path) in err[0] and "--method paper" in err[0]


def test_run_refuses_a_take_in_other_units_unless_asked_to_rescale(tmp_path, capsys):
    from offline.options import sample_path

    model_path = tmp_path / "model.npz"
    assert (
        main(
            [
                "calibrate",
                str(sample_path()),
                "-o",
                str(model_path),
                "--stabilize",
                "ForeHead_M,ForeHead_L,ForeHead_R,NoseTop",
                "-q",
            ]
        )
        == 0
    )
    take = read_take(sample_path())
    assert take.units == "cm"
    mm = tmp_path / "take_mm.npz"
    np.savez(mm, positions=take.positions * 10, fps=take.fps, names=np.array(take.names), units="mm")
    capsys.readouterr()
    assert main(["run", "--model", str(model_path), "--replay", str(mm), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "mm" in err[0] and "cm" in err[0] and "--rescale" in err[0]
    out = tmp_path / "out.npz"
    assert main(["run", "--model", str(model_path), "--replay", str(mm), "-q", "--rescale", "--out", str(out)]) == 0
    # Rescaled, the run in mm is the run in cm times 10 (the model's lengths converted, not the take).
    ref = tmp_path / "ref.npz"
    assert main(["run", "--model", str(model_path), "--replay", str(sample_path()), "-q", "--out", str(ref)]) == 0
    with np.load(out) as a, np.load(ref) as b:
        np.testing.assert_allclose(a["positions"], 10 * b["positions"], rtol=1e-9, atol=1e-9)
