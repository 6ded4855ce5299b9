"""Smoke tests of the stream tools: ``tools.bench_stream`` and ``tools.latency_quality`` run on short
synthetic takes and write their JSON."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

import tools.bench_offline as bench_offline
import tools.bench_stream as bench
import tools.latency_quality as quality
from offline import write_take


def test_the_causal_floor_is_the_one_euro_filter_and_the_projection():
    # The bench's floor for a One Euro model, written out plainly, against the library's filter and graphs.
    from offline import learn
    from offline.filtering import FilterSpec, apply_filter
    from offline.graph.projection import animation_graphs

    take = bench_offline.synthetic_take(300, 20, seed=2)
    model = learn(take, filter=FilterSpec("oneeuro"))
    floor = bench.CausalFloor(bench.floor_state(model), model)
    got = np.array([floor.step(frame) for frame in take.positions])
    x_f = apply_filter(take.positions, model.settings.filter, fps=model.fps)
    want = animation_graphs(x_f, model.x0, model.axis, model.label, model.components)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.ptp(take.positions))


@pytest.mark.slow
def test_bench_stream_writes_its_figures(tmp_path, capsys):
    out = tmp_path / "bench.json"
    argv = [
        "--points",
        "41",
        "--frames",
        "60",
        "--warmup",
        "30",
        "--memory-frames",
        "100,300",
        "--json",
        str(out),
    ]
    assert bench.main(argv) == 0
    table = capsys.readouterr().out
    assert "push p50 us" in table and "gc enabled" in table
    data = json.loads(out.read_text())
    assert data["meta"]["gc"] == "enabled"
    (row,) = data["rows"]
    for key in (
        "points",
        "floor_p50_us",
        "floor_p99_us",
        "push_p50_us",
        "push_p99_us",
        "ratio_p50",
        "mem_bytes",
        "mem_growth_bytes",
        "ratio_pass",
        "p99_pass",
        "memory_pass",
    ):
        assert key in row, key
    assert row["points"] == 41 and row["frames"] == 60
    assert 0 < row["floor_p50_us"] <= row["floor_p99_us"]
    assert 0 < row["push_p50_us"] <= row["push_p99_us"]
    assert row["mem_checkpoints"] == [100, 300] and len(row["mem_bytes"]) == 2


@pytest.mark.slow
def test_bench_stream_times_the_driver_with_the_monitor_open(tmp_path, capsys):
    out = tmp_path / "bench.json"
    # 2000 frames: a tenth of a second at least, for the client polling every 40 ms to answer a few times.
    argv = ["--points", "41", "--frames", "2000", "--warmup", "30", "--monitor", "--memory-points", "none"]
    assert bench.main([*argv, "--json", str(out)]) == 0
    assert "monitor p50 us" in capsys.readouterr().out
    (row,) = json.loads(out.read_text())["rows"]
    m = row["monitor"]
    assert 0 < m["driver_p50_us"] <= m["driver_p99_us"] and 0 < m["monitor_p50_us"] <= m["monitor_p99_us"]
    assert m["ratio_p50"] == pytest.approx(m["monitor_p50_us"] / m["driver_p50_us"], rel=1e-12)
    assert m["ratio_p99"] == pytest.approx(m["monitor_p99_us"] / m["driver_p99_us"], rel=1e-12)
    assert m["polls_per_s"] > 0 and m["rows_per_poll"] > 0  # a client polled while the frames were timed


def test_floor_step_is_the_processors_graph_values():
    from offline import learn
    from stream.processor import Processor

    take = bench_offline.synthetic_take(300, 30, seed=2)
    model = learn(take)
    proc = Processor(model, 12)
    for frame in take.positions[:20]:
        proc.push(frame)
    state = bench.floor_state(model)
    t = 10  # an inner frame: the processor filtered it from the same five raw frames
    np.testing.assert_allclose(bench.floor_step(state, take.positions[t - 2 : t + 3]), proc.filt.g[t], atol=1e-12)


def test_looped_frames_go_forth_and_back():
    assert [bench.looped(j, 4) for j in range(9)] == [0, 1, 2, 3, 2, 1, 0, 1, 2]


@pytest.mark.slow
def test_latency_quality_writes_its_figures_and_matches_at_infinity(tmp_path, capsys):
    take = bench_offline.synthetic_take(600, 24, seed=1)
    path = tmp_path / "take.npz"
    write_take(path, take.positions, take.fps)
    out, png = tmp_path / "q.json", tmp_path / "q.png"
    assert quality.main([str(path), "--lookaheads", "12,inf", "--json", str(out), "--plot", str(png)]) == 0
    table = capsys.readouterr().out
    assert "| lookahead (frames) |" in table and "RMS diff / RMS motion of X_f" in table
    assert png.stat().st_size > 0
    data = json.loads(out.read_text())
    for key in ("frames", "points", "fps", "reference_targets", "eps_frames", "motion_rms", "rows"):
        assert key in data, key
    assert data["reference_targets"] > 0
    assert [r["lookahead"] for r in data["rows"]] == [12, None]
    for row in data["rows"]:
        for key in ("lookahead_ms", "plans", "share_triggered", "share_same_source", "rms_relative"):
            assert key in row, key
    assert data["rows"][0]["lookahead_ms"] == pytest.approx(200.0)
    # The stream with L = T decides knowing the whole take: it is the reference.
    inf = data["rows"][1]
    assert inf["share_triggered"] == 1.0 and inf["share_same_source"] == 1.0 and inf["extra"] == 0
    assert inf["rms_relative"] <= 1e-9


def test_match_counts_missed_moved_and_extra_targets():
    def plan(start, source):
        return SimpleNamespace(
            window=SimpleNamespace(start=start, end=start + 5.0),
            source_frame=source,
            trigger=SimpleNamespace(expression=SimpleNamespace(start=start)),
        )

    reference = [plan(10.0, 100.0), plan(50.0, 200.0), plan(90.0, 300.0)]
    stream = [plan(10.0 + 1e-8, 104.0), plan(50.0, 220.0), plan(70.0, 1.0)]
    missed, moved, extra = quality.match(reference, stream, eps=6.0)
    assert missed == [90.0] and moved == [50.0] and extra == 1


def test_match_reads_a_refined_targets_rise_to_its_key_pose_not_only_its_window(monkeypatch):
    # A refined reference released before its key pose (window [10, 16), key pose 24): a stream window over
    # [18, 22) overlaps its rise [10, 24], so it is planned; one over [25, 30) is not.
    class Refined(SimpleNamespace):
        pass

    monkeypatch.setattr(quality, "RefinedPlan", Refined)

    def plan(start, end, peak):
        return Refined(
            window=SimpleNamespace(start=start, end=end),
            rise=SimpleNamespace(peak=peak),
            source_frame=None,
            trigger=SimpleNamespace(expression=SimpleNamespace(start=start)),
        )

    reference = [plan(10.0, 16.0, 24.0)]
    assert quality.match(reference, [plan(18.0, 22.0, 21.0)], eps=6.0)[0] == []
    assert quality.match(reference, [plan(25.0, 30.0, 29.0)], eps=6.0)[0] == [10.0]


def test_latency_quality_refuses_a_lookahead_below_reach_plus_two(tmp_path, capsys):
    take = bench_offline.synthetic_take(200, 12, seed=3)
    path = tmp_path / "take.npz"
    write_take(path, take.positions, take.fps)
    assert quality.main([str(path), "--lookaheads", "3"]) == 2
    assert "every lookahead is under the filter's floor r_f + 2 = 4 frames (mrf)" in capsys.readouterr().err
    assert quality.main([str(path), "--lookaheads", "3,inf"]) == 0  # the one that runs does
    assert "lookaheads 3 are under the filter's floor" in capsys.readouterr().err
    assert quality.main([str(path), "--lookaheads", "3", "--filter", "binomial"]) == 0  # reach 1: floor 3
    assert "| 3 " in capsys.readouterr().out
    with pytest.raises(Exception, match="'inf'"):
        quality.parse_lookaheads("6,soon")


def test_show_coverage_counts_what_latency_quality_counts_and_pools_the_takes(tmp_path, capsys):
    from offline import learn, read_take
    from offline.filtering import FilterSpec
    from stream.weight_demo import weight_sample_path
    from tools import show_coverage

    path = weight_sample_path()
    row = show_coverage.cover(path, None, (), "oneeuro", None)
    take = read_take(path)
    model = learn(take, filter=FilterSpec("oneeuro"))
    assert row.lookahead == 3  # round(0.1 * 30 fps), over the One Euro filter's floor of 2
    q, _ = quality.measure(take, model, [row.lookahead])
    assert (row.targets, row.planned) == (q.rows[0].targets, q.rows[0].triggered)
    assert row.plans == q.rows[0].plans
    total = show_coverage.pooled([row, row])
    assert (total.targets, total.planned, total.plans, total.aborted) == (
        2 * row.targets, 2 * row.planned, 2 * row.plans, 2 * row.aborted
    )  # fmt: skip
    out = tmp_path / "cov.json"
    missing = tmp_path / "missing.csv"
    assert show_coverage.main([str(path), str(missing), "--json", str(out)]) == 2  # a take failed: said, not lost
    captured = capsys.readouterr()
    assert f"error: {missing}" in captured.err and "pooled, 1 takes" in captured.out
    assert json.loads(out.read_text())["rows"][0]["planned"] == row.planned
