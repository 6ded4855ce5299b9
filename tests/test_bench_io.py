"""Smoke tests of tools.bench_io: how it reads frames off the wire, and one tiny run over 127.0.0.1."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from stream.osc.wire import FRAME_OUT, encode_frame, plan_message
from tools import bench_io as bench


def test_frame_arrivals_takes_each_frames_last_chunk_and_marks_plans():
    rng = np.random.default_rng(0)
    frames = [encode_frame(FRAME_OUT, k, k / 60, rng.normal(size=(1500, 3))) for k in range(4)]
    frames[2] = encode_frame(FRAME_OUT, 2, 2 / 60, rng.normal(size=(1500, 3)), extra=(plan_message(2, 4, 1.5, 0, 0.3),))
    assert all(len(f) == 3 for f in frames)
    # Frame 1's chunks out of order, frame 3 missing a chunk; a non-OSC datagram in between.
    order = [(0, 0), (0, 1), (0, 2), (1, 2), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2), (3, 0), (3, 2)]
    data = [frames[k][c] for k, c in order]
    data.insert(4, b"not osc")
    stamps = np.arange(len(data), dtype=np.int64) * 1000
    last, plan, blended, largest = bench.frame_arrivals(data, stamps, FRAME_OUT, 5)
    np.testing.assert_array_equal(last[:3], [2000.0, 6000.0, 9000.0])
    assert math.isnan(last[3]) and math.isnan(last[4])
    np.testing.assert_array_equal(plan, [False, False, True, False, False])
    np.testing.assert_array_equal(blended, [False, False, True, True, False])
    assert largest == max(len(d) for d in data)


@pytest.mark.slow
def test_tiny_run_writes_its_figures(tmp_path, capsys):
    out = tmp_path / "bench_io.json"
    argv = ["--points", "41", "--frames", "60", "--warmup", "5", "--lookahead", "6", "--json", str(out)]
    assert bench.main(argv) == 0
    table = capsys.readouterr().out
    assert "echo p50 us" in table and "processor p99 us" in table
    data = json.loads(out.read_text())
    assert data["meta"]["fps"] == 60.0
    (row,) = data["rows"]
    for key in ("echo_p50_us", "echo_p99_us", "proc_p50_us", "proc_p99_us", "ratio_p50", "ratio_p99"):
        assert row[key] is not None and row[key] > 0, key
    assert row["points"] == 41 and row["datagrams_per_frame"] == 1 and row["lookahead_ms"] == 100.0
    assert row["counted"] == 60 - 6 and row["clock"] in ("kernel", "user")
    assert row["echo_lost"] == 0 and row["proc_lost"] == 0
    assert row["echo_returncode"] == 0 and row["proc_returncode"] == 0
    if row["clock"] == "kernel":
        # Output k never leaves before input k + L is in.
        assert row["proc_early"] == 0
