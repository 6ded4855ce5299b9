"""Smoke tests of tools.bench_offline: its synthetic takes, its floor, and one tiny run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from offline.filtering import FilterSpec, apply_filter
from offline.pca import covariances
from tools import bench_offline as bench
from tools.common import parse_sizes


def test_synthetic_take_is_seeded_float64_and_starts_neutral():
    a = bench.synthetic_take(600, 50, seed=3)
    b = bench.synthetic_take(600, 50, seed=3)
    assert a.positions.shape == (600, 50, 3)
    assert a.positions.dtype == np.float64
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.fps == 60.0
    # The first half second is rest: only noise around the neutral pose.
    assert np.abs(a.positions[:30] - a.positions[0]).max() < 0.1


def test_floor_does_the_pipelines_filter_and_covariance_work():
    x = bench.synthetic_take(300, 20, seed=1).positions
    x_f = apply_filter(x, FilterSpec())
    np.testing.assert_allclose(bench.floor_pass(x), covariances(x_f, x_f[0]), rtol=1e-9, atol=1e-12)


def test_parse_sizes_rejects_what_is_not_frames_by_points():
    assert parse_sizes("1500x41, 10000x468") == [(1500, 41), (10000, 468)]
    with pytest.raises(Exception, match="FRAMESxPOINTS"):
        parse_sizes("1500-41")


@pytest.mark.slow
def test_main_prints_a_table_and_saves_figures(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert bench.main(["--sizes", "900x30", "--gate", "900x30", "--repeat", "1", "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "900x30" in table and "e2e/floor" in table
    rows = json.loads(out.read_text())["rows"]
    assert len(rows) == 1 and rows[0]["size"] == "900x30"
    assert rows[0]["targets"] > 0 and rows[0]["components"] >= 2
    assert rows[0]["floor_s"] > 0 and rows[0]["peak_mb"] > 0
    assert rows[0]["rss_mb"] is None  # not an --rss-sizes size


@pytest.mark.slow
def test_the_command_lines_resident_peak_is_measured_in_a_process_of_its_own(tmp_path, capsys):
    out = tmp_path / "bench.json"
    argv = [
        "--sizes",
        "600x20",
        "--gate",
        "600x20",
        "--rss-sizes",
        "600x20",
        "--repeat",
        "1",
        "--json",
        str(out),
        "--check",
    ]
    assert bench.main(argv) == 1  # a tiny take is mostly the interpreter: far over 2x its size
    printed = capsys.readouterr().out
    assert "RSS/input" in printed and "RSS 600x20: " in printed and "FAIL" in printed
    row = json.loads(out.read_text())["rows"][0]
    assert row["rss_mb"] > 20 and row["rss_ratio"] == pytest.approx(row["rss_mb"] / row["input_mb"])
    assert row["rss_pass"] is False and "-m offline" in row["rss_command"]

    take = bench.synthetic_take(300, 20, seed=1)
    (tmp_path / "own").mkdir()
    resident, command = bench.command_peak(take, tmp_path / "own")
    assert resident > take.positions.nbytes and command.endswith("-q")
    assert list((tmp_path / "own").iterdir()) == []  # the take and the output it wrote are gone
