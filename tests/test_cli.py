"""The command line: outputs, report keys, and one clear line with exit code 2 for each bad input."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from offline.cli import main
from offline.options import write_json


def synthetic_take(frames: int = 400, seed: int = 3) -> np.ndarray:
    """Three groups of points moving along x, y, z with bumps of both signs."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames)
    base = rng.normal(size=(9, 3)) * 5.0

    def bump(c: float, w: float) -> np.ndarray:
        return np.where(np.abs(t - c) < w, 0.5 * (1 + np.cos(np.pi * (t - c) / w)), 0.0)

    signals = [
        bump(80, 25) - 0.6 * bump(200, 20) + bump(320, 25),
        -bump(100, 20) + 0.7 * bump(240, 25),
        bump(150, 30) - bump(300, 20),
    ]
    x = np.repeat(base[None], frames, axis=0)
    for g, s in enumerate(signals):
        x[:, 3 * g : 3 * g + 3, g] += s[:, None]
    return x


def write_npz(path: Path, positions: np.ndarray, fps: float = 60.0, **extra) -> Path:
    np.savez(path, positions=positions, fps=fps, **extra)
    return path


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_writes_take_report_in_every_format(tmp_path, capsys):
    src = write_npz(tmp_path / "in.npz", synthetic_take())
    for suffix in (".npz", ".csv", ".c3d"):
        out = tmp_path / f"out{suffix}"
        report = tmp_path / f"report{suffix}.json"
        code, stdout, _ = run([str(src), "-o", str(out), "--report", str(report), "--quiet"], capsys)
        assert code == 0
        assert out.exists()
        data = json.loads(report.read_text())
        for key in ("frames", "points", "fps", "components", "expressions", "targets", "skipped"):
            assert key in data
        assert data["frames"] == 400 and data["points"] == 9
        assert len(data["targets"]) >= 1
        target = data["targets"][0]
        for key in ("frame", "trigger", "window", "winner", "source_frame", "alpha", "candidates", "scores"):
            assert key in target
        for key in ("component", "start", "end", "peak"):
            assert key in target["trigger"]
        for key in ("component", "expression_peak", "peak", "cost"):
            assert key in target["candidates"][0]
        assert set(data["components"][0]) >= {"id", "points", "strength", "A"}
        assert set(data["expressions"][0]) >= {"component", "sign", "start", "end", "peak", "value", "complete"}


def test_summary_names_targets(tmp_path, capsys):
    src = write_npz(tmp_path / "in.npz", synthetic_take())
    code, stdout, _ = run([str(src)], capsys)
    assert code == 0
    assert "3 components" in stdout
    assert "winner" in stdout and "from the bank (its expression at frame" in stdout
    assert "moves into an expression, its key pose at frame" in stdout  # plain words before the figures
    assert "nothing written" in stdout


def test_explicit_frame_without_expression_is_skipped(tmp_path, capsys):
    src = write_npz(tmp_path / "in.npz", synthetic_take())
    report = tmp_path / "r.json"
    code, _, _ = run([str(src), "--frame", "5", "--report", str(report), "--quiet"], capsys)
    assert code == 0
    data = json.loads(report.read_text())
    assert data["targets"] == []
    assert data["skipped"] == [{"frame": 5.0, "trigger": None, "reason": "no_expression"}]


def bad_inputs(tmp_path: Path) -> list[tuple[str, Path, str]]:
    """(case, input file, a piece of the expected message)."""
    cases = []
    cases.append(("missing file", tmp_path / "nope.npz", "nope.npz"))
    odd = tmp_path / "take.xyz"
    odd.write_text("1 2 3\n")
    cases.append(("unknown suffix", odd, ".xyz"))
    cases.append(("wrong shape", write_npz(tmp_path / "shape.npz", np.zeros((10, 4, 2))), "(T, N, 3)"))
    cases.append(("no frames", write_npz(tmp_path / "empty.npz", np.zeros((0, 4, 3))), "no frames"))
    csv = tmp_path / "cells.csv"
    csv.write_text("frame,time_s,a_X,a_Y,a_Z\n0,0.0,1,2,3\n1,0.0166667,1,oops,3\n")
    cases.append(("non-numeric cells", csv, "oops"))
    gap = synthetic_take()
    gap[100:200, 4] = np.nan
    cases.append(("a gap too long", write_npz(tmp_path / "gap.npz", gap), "100"))
    still = np.repeat(np.random.default_rng(0).normal(size=(1, 6, 3)), 50, axis=0)
    still[:, 0, 0] += np.sin(np.arange(50) / 5.0)
    cases.append(("fewer than 2 moving points", write_npz(tmp_path / "still.npz", still), "fewer than 2 moving"))
    return cases


def test_bad_inputs_exit_2_with_one_line_and_no_output(tmp_path, capsys):
    for case, path, piece in bad_inputs(tmp_path):
        out = tmp_path / f"out_{case.replace(' ', '_')}.npz"
        code, stdout, stderr = run([str(path), "-o", str(out), "--quiet"], capsys)
        assert code == 2, case
        lines = [ln for ln in stderr.splitlines() if ln.strip()]
        assert len(lines) == 1, (case, stderr)
        assert path.name in lines[0], (case, lines[0])
        assert piece in lines[0], (case, lines[0])
        assert not out.exists(), case
        assert not [p for p in tmp_path.iterdir() if p.name.startswith("out_")], case


def test_unknown_output_suffix_writes_nothing(tmp_path, capsys):
    src = write_npz(tmp_path / "in.npz", synthetic_take())
    code, _, stderr = run([str(src), "-o", str(tmp_path / "out.bvh"), "--quiet"], capsys)
    assert code == 2
    assert "out.bvh" in stderr and ".bvh" in stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.npz"]


@pytest.mark.slow
def test_help_documents_every_option_with_its_default():
    proc = subprocess.run([sys.executable, "-m", "offline", "--help"], capture_output=True, text=True, check=True)
    text = " ".join(proc.stdout.split())
    for option in (
        "--stabilize",
        "--filter",
        "--theta",
        "--select",
        "--vote-weight",
        "--ratio",
        "--neutral-band",
        "--max-expression",
        "--trigger-ratio",
        "--amp-ratio",
        "--min-frames",
        "--static-ratio",
        "--frame",
        "--report",
        "--plots",
        "--eps",
        "--w1",
        "--w2",
        "--max-gain",
        "--linkage",
        "--connectivity",
        "--knn",
        "--gains",
        "--sigma",
        "--neutral",
    ):
        assert option in text, option
    assert text.count("default") >= 20


@pytest.mark.slow
def test_module_runs_on_the_bundled_sample(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "offline"], cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "anticipation-out"
    assert (out / "sample_anticipated.npz").exists()
    report = json.loads((out / "report.json").read_text())
    assert len(report["targets"]) >= 1
    assert list((out / "plots").glob("*.png"))
    with np.load(out / "sample_anticipated.npz") as data:
        assert data["positions"].shape == (report["frames"], report["points"], 3)


@pytest.mark.parametrize("option", ["--theta", "--ratio"])
def test_out_of_range_settings_exit_2(tmp_path, capsys, option):
    src = write_npz(tmp_path / "in.npz", synthetic_take())
    code, _, stderr = run([str(src), option, "400", "--quiet"], capsys)
    assert code == 2
    assert option.strip("-") in stderr


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(old)


def test_outputs_get_the_permissions_of_the_umask(tmp_path, capsys, umask_022):
    """Report, model and take are 0o644 under umask 022, as open() makes them (mkstemp made 0o600)."""
    src = write_npz(tmp_path / "in.npz", synthetic_take())
    out = tmp_path / "out"
    code, _, _ = run(
        [
            str(src),
            "-o",
            str(out / "t.csv"),
            "--report",
            str(out / "r.json"),
            "--save-model",
            str(out / "m.npz"),
            "--quiet",
        ],
        capsys,
    )
    assert code == 0
    for name in ("t.csv", "r.json", "m.npz"):
        assert stat.S_IMODE(os.stat(out / name).st_mode) == 0o644, name
    write_json(tmp_path / "direct.json", {"a": 1})
    assert stat.S_IMODE(os.stat(tmp_path / "direct.json").st_mode) == 0o644
    os.umask(0o027)
    write_json(tmp_path / "group.json", {"a": 1})
    assert stat.S_IMODE(os.stat(tmp_path / "group.json").st_mode) == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["direct.json", "group.json", "in.npz", "out"]


def test_a_take_in_other_units_needs_rescale(tmp_path, capsys):
    x = synthetic_take()
    model = tmp_path / "m.npz"
    code, _, _ = run(
        [str(write_npz(tmp_path / "cm.npz", x, units="cm")), "--save-model", str(model), "--quiet"], capsys
    )
    assert code == 0
    mm = write_npz(tmp_path / "mm.npz", x * 10, units="mm")
    code, _, stderr = run([str(mm), "--model", str(model), "--quiet"], capsys)
    assert code == 2 and stderr.count("\n") == 1
    assert "the take is at 60 fps in mm, the model at 60 fps in cm; rescaling (--rescale)" in stderr
    code, _, _ = run([str(mm), "--model", str(model), "--rescale", "-o", str(tmp_path / "o.npz"), "--quiet"], capsys)
    assert code == 0
