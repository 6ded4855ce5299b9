"""Real blendshape takes for the live weight tests: a Live Link Face CSV or capture as the processor's Take."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from offline import Take
from offline.blendshapes import ARKIT_NAMES, WEIGHT_UNITS, is_weights, take_of
from offline.errors import TakeError


def csv_take(path: Path) -> Take:
    """A Live Link Face CSV as a weight take (``read_take`` where it reads them, else the CSV reader and
    ``take_of``)."""
    from offline.formats import read_take

    try:
        take = read_take(path)
        if is_weights(take):
            return take
    except TakeError:
        pass
    from offline.formats.livelink_csv import read_csv

    return take_of(read_csv(path, str(path), None))


def float32_take(take: Take, frames: int | None = None) -> Take:
    """The first `frames` frames of `take` at float32 precision (what a wire of float32 carries)."""
    x = take.positions[:frames].astype(np.float32).astype(np.float64)
    return Take(x, take.fps, names=take.names, units=take.units)


def capture_take(frames, fps: float = 59.96) -> Take:
    """Live Link Face packets (decoded, ``stream.livelink.packet.LiveLinkFrame``) as a weight take of their 52."""
    weights = np.array([f.weights for f in frames])
    positions = np.zeros((len(frames), len(ARKIT_NAMES), 3))
    positions[:, :, 0] = weights
    return Take(positions, fps, names=list(ARKIT_NAMES), units=WEIGHT_UNITS)


ROOT = Path(__file__).resolve().parents[1]


def start_run(
    model_path: Path, option: str, listening: str, lookahead: int, *extra: str
) -> tuple[subprocess.Popen, int]:
    """``python -m stream run --model MODEL OPTION 127.0.0.1:0 --lookahead L EXTRA...`` in a process of its own;
    returns it and the port its first line says it listens on (``listening``: that line's words before it)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "stream",
            "run",
            "--model",
            str(model_path),
            option,
            "127.0.0.1:0",
            "--lookahead",
            str(lookahead),
            *extra,
        ],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    line = proc.stderr.readline()
    match = re.search(re.escape(listening) + r" on 127\.0\.0\.1:(\d+)", line)
    assert match, line + proc.stderr.read()
    return proc, int(match.group(1))
