"""tools.bench_io's VMC path: how it finds a VMC frame's last datagram, and one tiny run over 127.0.0.1."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from stream.vmc import messages as vmc
from tools import bench_io as bench


def test_the_kth_apply_ends_frame_k():
    take = bench.synthetic_weights(600, seed=1)
    assert take.points == 52 and take.units == "weight"
    w = take.positions[:, :, 0]
    assert 0.0 <= w.min() and w.max() <= 1.0 and (np.ptp(w, axis=0) > 0.05).mean() > 0.9  # the channels move
    frames = [vmc.encode_frame(take.names, w[k], k / 60) for k in range(3)]
    assert all(len(f) == 3 for f in frames) and all(len(d) <= vmc.MAX_BUNDLE for f in frames for d in f)
    data = [*frames[0], b"not osc", *frames[1][:2]]  # frame 1 lacks its last datagram, frame 2 never came
    stamps = np.arange(len(data), dtype=np.int64) * 1000
    last, plan, blended, largest = bench.vmc_arrivals(data, stamps, vmc.BLEND_APPLY, 3)
    assert last[0] == 2000.0 and math.isnan(last[1]) and math.isnan(last[2])
    assert not plan.any() and not blended.any() and largest == max(len(d) for d in data)


@pytest.mark.slow
def test_tiny_vmc_run_writes_its_figures(tmp_path, capsys):
    out = tmp_path / "bench_io.json"
    argv = ["--paths", "vmc", "--frames", "60", "--warmup", "5", "--lookahead", "6", "--json", str(out)]
    assert bench.main(argv) == 0
    table = capsys.readouterr().out
    assert "VMC" in table and "processor p50 us" in table
    data = json.loads(out.read_text())
    assert data["rows"] == []
    (row,) = data["vmc_rows"]
    assert row["channels"] == 52 and row["datagrams_per_frame"] == 3 and row["counted"] == 60 - 6
    assert row["echo_lost"] == 0 and row["proc_lost"] == 0
    assert row["echo_returncode"] == 0 and row["proc_returncode"] == 0
    for key in ("echo_p50_us", "proc_p50_us", "proc_p99_us"):
        assert row[key] is not None and row[key] > 0, key
    if row["clock"] == "kernel":
        assert row["proc_early"] == 0
