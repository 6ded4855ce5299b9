"""Blendshape takes through the command lines: --performer-left on python -m offline, its batch and python -m
stream (calibrate, run, demo), and a take of weights refused where no writer of its kind fits, before any work."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from offline import batch
from offline import blendshapes as bs
from offline.cli import main as offline_main
from offline.cli import parser as offline_parser
from offline.formats import read_take
from offline.options import sample_path
from stream.cli import main as stream_main
from stream.cli import parser as stream_parser


def live_link_csv(path: Path, frames: int = 40) -> Path:
    """A small Live Link Face CSV in the newer layout (every channel, no rotations)."""
    rng = np.random.default_rng(4)
    header = ["Timecode", "BlendShapeCount", *bs.EPIC_NAMES]
    lines = [",".join(header)]
    for f in range(frames):
        cells = [f"00:00:01:{f:02d}.000", "61", *(f"{w:.6f}" for w in rng.random(52))]
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def one_line(err: str, path: Path, problem: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert f"{path}: " in lines[0] and problem in lines[0], lines[0]


def test_a_take_of_weights_to_c3d_is_refused_before_the_analysis(tmp_path: Path, capsys) -> None:
    src = live_link_csv(tmp_path / "face.csv")
    out = tmp_path / "out.c3d"
    assert offline_main([str(src), "-o", str(out), "--report", str(tmp_path / "r.json"), "--quiet"]) == 2
    one_line(capsys.readouterr().err, out, "a take of blendshape weights cannot be written as .c3d (write .npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["face.csv"]


def test_an_unknown_output_format_names_the_live_link_csv(tmp_path: Path, capsys) -> None:
    src = live_link_csv(tmp_path / "face.csv")
    out = tmp_path / "out.txt"
    assert offline_main([str(src), "-o", str(out), "--quiet"]) == 2
    expected = "unknown output format '.txt': use .npz (points or blendshape weights), .csv (Live Link Face or "
    one_line(capsys.readouterr().err, out, expected + "AnimFace) or .c3d")


@pytest.mark.parametrize("value", ["upper_camel", "lower_camel"])
def test_performer_left_on_every_command_line(value: str) -> None:
    assert offline_parser().parse_args(["t.csv", "--performer-left", value]).performer_left == value
    assert offline_parser().parse_args(["t.csv"]).performer_left is None
    for argv in (["calibrate", "t.csv", "-o", "m.npz"], ["run", "--model", "m.npz", "--replay", "t.csv"], ["demo"]):
        assert stream_parser().parse_args([*argv, "--performer-left", value]).performer_left == value
        assert stream_parser().parse_args(argv).performer_left is None
    args = batch.parser().parse_args(["in", "-o", "out", "--performer-left", value])
    assert batch.unapplied(args) == []  # batch applies it, as python -m offline does
    job, recorded, digest = batch.job_from(args)
    assert job["performer_left"] == value and recorded["performer_left"] == value
    job, recorded, plain = batch.job_from(batch.parser().parse_args(["in", "-o", "out"]))
    assert job["performer_left"] is None and "performer_left" not in recorded  # earlier runs' hashes stand
    assert digest != plain


def test_a_bad_performer_left_is_one_argparse_line(capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        offline_main(["t.csv", "--performer-left", "left"])
    assert stop.value.code == 2
    assert "invalid choice: 'left'" in capsys.readouterr().err


def test_other_formats_take_no_notice_of_it(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out.npz"
    argv = [str(sample_path()), "-o", str(out), "--performer-left", "lower_camel", "--quiet"]
    assert offline_main(argv) == 0
    assert read_take(out).positions.shape == read_take(sample_path()).positions.shape
    model = tmp_path / "m.npz"
    refs = "ForeHead_M,ForeHead_L,ForeHead_R,NoseTop"
    argv = ["calibrate", str(sample_path()), "-o", str(model), "--stabilize", refs, "--performer-left", "lower_camel"]
    assert stream_main(argv) == 0 and model.exists()
    capsys.readouterr()


def test_python_m_offline_on_a_live_link_csv_writes_its_layout_back(shared_data: Path, tmp_path: Path) -> None:
    """The output of a Live Link Face CSV: its header, timecodes, counts and rotations as they were, only weight
    cells changed; the same through python -m offline batch, whose record counts channels."""
    src = shared_data / "arkit" / "MySlate_15_Vislabs_iPhone.csv"
    out = tmp_path / "out.csv"
    assert offline_main([str(src), "-o", str(out), "--quiet"]) == 0
    original, written = src.read_text().splitlines(), out.read_text().splitlines()
    assert written[0] == original[0] and len(written) == len(original)
    take = read_take(src)
    roles = [role for role, _ in take.meta["weight_take"].original.roles]
    cells = np.array([line.split(",") for line in written[1:]])
    before = np.array([line.split(",") for line in original[1:]])
    kept = [c for c, role in enumerate(roles) if role != "weight"]
    assert np.array_equal(cells[:, kept], before[:, kept])
    assert (cells != before).any()  # anticipation changed some weights
    back = read_take(out)
    assert bs.is_weights(back) and back.positions.shape == take.positions.shape and back.fps == take.fps
    job = batch.job_from(batch.parser().parse_args([str(src), "-o", str(tmp_path)]))[0]
    outputs = {"take": str(tmp_path / "b.csv"), "report": str(tmp_path / "b.csv.report.json")}
    summary = batch.run_take(str(src), outputs, job)
    assert summary["status"] == "ok" and summary["channels"] == 52 and summary["points"] is None
    assert (tmp_path / "b.csv").read_bytes() == out.read_bytes()
