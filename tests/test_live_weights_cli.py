"""``python -m stream run``'s live weight options: defaults, and every bad setting as one line before anything runs."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from offline import Take, learn
from offline.blendshapes import ARKIT_NAMES
from stream.cli import parser

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> dict[str, Path]:
    rng = np.random.default_rng(7)
    t = np.arange(200)
    weights = np.clip(0.5 + 0.4 * np.sin(t[:, None] / 11.0 + np.arange(52)) + 0.02 * rng.normal(size=(200, 52)), 0, 1)
    positions = np.zeros((200, 52, 3))
    positions[:, :, 0] = weights
    folder = tmp_path_factory.mktemp("models")
    out = {}
    for name, names in (("weights", list(ARKIT_NAMES)), ("other", [*ARKIT_NAMES[:51], "Joy"])):
        out[name] = folder / f"{name}.npz"
        learn(Take(positions, 60.0, names=names, units="weight")).save(out[name])
    out["points"] = folder / "points.npz"
    learn(Take(rng.normal(size=(200, 6, 3)).cumsum(axis=0) * 0.1, 60.0, units="cm")).save(out["points"])
    return out


def test_defaults_of_the_options_given_alone() -> None:
    args = parser().parse_args(["run", "--model", "m.npz", "--llf-in", "--vmc-out", "--vmc-out", "10.0.0.2:39539"])
    assert args.llf_in == "127.0.0.1:11111" and args.vmc_out == ["127.0.0.1:39539", "10.0.0.2:39539"]
    assert args.osc_layout == "blob" and args.llf_out == [] and args.llf_subject is None
    args = parser().parse_args(
        ["run", "--model", "m.npz", "--vmc-in", "39540", "--osc-out", "9000", "--osc-layout", "floats"]
    )
    assert args.vmc_in == "39540" and args.osc_layout == "floats"


def run(*argv: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "stream", "run", *argv], capture_output=True, text=True, env=env, cwd=ROOT, timeout=60
    )


@pytest.mark.slow
def test_bad_settings_are_one_line(models, tmp_path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        in_use = str(busy.getsockname()[1])
        cases = {
            "needs a model calibrated on a blendshape take": ["--model", str(models["points"]), "--llf-in", "0"],
            "--vmc-out carries blendshape weights": ["--model", str(models["points"]), "--osc-in", "0", "--vmc-out"],
            "'Joy' is no ARKit channel": ["--model", str(models["other"]), "--llf-in", "0", "--idle", "1"],
            "--llf-out: the model's channel 'Joy'": [
                "--model",
                str(models["other"]),
                "--vmc-in",
                "0",
                "--llf-out",
                "127.0.0.1:9",
            ],
            "in use": ["--model", str(models["weights"]), "--vmc-in", in_use],
            "cannot send to nosuchhost.invalid:9": [
                "--model",
                str(models["weights"]),
                "--vmc-in",
                "0",
                "--llf-out",
                "nosuchhost.invalid:9",
            ],
            "cannot listen on nosuchhost.invalid:11111": [
                "--model",
                str(models["weights"]),
                "--llf-in",
                "nosuchhost.invalid:11111",
            ],
            "expected HOST:PORT or PORT": ["--model", str(models["weights"]), "--vmc-in", "localhost:abc"],
            "--llf-subject names the subject of --llf-out": [
                "--model",
                str(models["weights"]),
                "--vmc-in",
                "0",
                "--llf-subject",
                "Face",
            ],
            "--osc-layout floats is the layout of --osc-out": [
                "--model",
                str(models["weights"]),
                "--vmc-in",
                "0",
                "--osc-layout",
                "floats",
            ],
        }
        for expected, argv in cases.items():
            done = run(*argv)
            lines = done.stderr.strip().splitlines()
            assert done.returncode == 2 and len(lines) == 1, (argv, done.stderr)
            assert lines[0].startswith("python -m stream: error:") and expected in lines[0], (argv, lines)


@pytest.mark.slow
def test_a_weight_model_runs_every_output_and_stops_when_idle(models, tmp_path) -> None:
    done = run(
        "--model",
        str(models["weights"]),
        "--vmc-in",
        "0",
        "--idle",
        "0.5",
        "--vmc-out",
        "--llf-out",
        "127.0.0.1:9",
        "--osc-out",
        "127.0.0.1:9",
        "--osc-layout",
        "floats",
        "--out",
        str(tmp_path / "r.npz"),
    )
    assert done.returncode == 1, done.stderr  # no sender came: said, and a failed run
    assert "0 frames in, 0 out" in done.stderr and "error: nothing came in" in done.stderr
