"""``python -m offline batch``: every take as ``python -m offline`` alone, on a real local cluster and on a
scheduler and a worker in their own processes; failures recorded, Ctrl-C, --resume, a worker killed for memory."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")

from offline import batch  # noqa: E402
from offline.batch import cli as batch_cli  # noqa: E402
from offline.batch import plan as batch_plan  # noqa: E402
from offline.blendshapes import is_weights  # noqa: E402
from offline.cli import main as offline_main  # noqa: E402
from offline.cli import parser as offline_parser  # noqa: E402
from offline.formats import read_take, write_take  # noqa: E402
from offline.options import sample_path  # noqa: E402
from offline.pipeline import anticipate  # noqa: E402
from tools import bench_batch  # noqa: E402
from tools import bench_offline as bench  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

WAIT_S = 60.0  # the longest any wait below may take


def synthetic(path: Path, frames: int = 600, points: int = 30, seed: int = 0) -> Path:
    take = bench.synthetic_take(frames, points, seed=seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_take(path, take.positions, take.fps, take.names, take.units)
    return path


def with_gap(path: Path) -> Path:
    """A take with a 60-frame gap in one point: too long to fill (at most 15 frames at 60 fps)."""
    x = bench.synthetic_take(600, 30, seed=9).positions
    x[100:160, 3] = np.nan
    np.savez(path, positions=x, fps=60.0)
    return path


def records(outdir: Path) -> dict[str, dict]:
    return {r["path"]: r for r in json.loads((outdir / "batch.json").read_text())["takes"]}


def assert_as_offline_alone(record: dict, tmp_path: Path, capsys, extra: tuple[str, ...] = ()) -> None:
    """The take's batch outputs are the bytes ``python -m offline`` writes for it alone, or both fail alike."""
    capsys.readouterr()
    out = tmp_path / "alone" / (record["path"] + Path(record["output"]).suffix)
    out.parent.mkdir(parents=True, exist_ok=True)
    report = out.with_name(out.name + ".json")
    code = offline_main([record["source"], "-o", str(out), "--report", str(report), "--quiet", *extra])
    err = capsys.readouterr().err
    if code == 0:
        assert record["status"] in ("ok", "skipped"), record
        assert Path(record["output"]).read_bytes() == out.read_bytes(), record["path"]
        assert Path(record["report"]).read_bytes() == report.read_bytes(), record["path"]
    else:
        assert record["status"] == "failed"
        assert err.strip() == f"python -m offline: error: {record['error']}"
        assert not Path(record["output"]).exists() and not Path(record["report"]).exists()


def no_temporaries(folder: Path) -> None:
    assert not [p for p in folder.rglob(".*") if p.is_file()], "a temporary file was left"


# --- without a cluster ----------------------------------------------------------------------------------------


def test_find_takes_searches_folders_and_globs_and_skips_the_output_folder(tmp_path):
    for rel in ("a/x.npz", "a/b/y.csv", "a/b/.hidden.npz", "a/.cache/z.npz", "a/notes.txt", "c/w.c3d"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(b"")
    (tmp_path / "a" / "out").mkdir()
    (tmp_path / "a" / "out" / "x.npz").write_bytes(b"")
    takes, root = batch.find_takes([str(tmp_path / "a"), str(tmp_path / "c" / "*.c3d")], tmp_path / "a" / "out")
    assert [t.relative_to(tmp_path).as_posix() for t in takes] == ["a/b/y.csv", "a/x.npz", "c/w.c3d"]
    assert root == tmp_path
    takes, root = batch.find_takes([str(tmp_path / "a" / "b" / "y.csv")], tmp_path / "out")
    assert root == tmp_path / "a" / "b"
    with pytest.raises(ValueError, match="no such file"):
        batch.find_takes([str(tmp_path / "missing.npz")], tmp_path / "out")
    with pytest.raises(ValueError, match="matches no file"):
        batch.find_takes([str(tmp_path / "*.bvh")], tmp_path / "out")


def test_layout_mirrors_the_inputs_and_refuses_collisions(tmp_path):
    takes = [tmp_path / "in" / "x.npz", tmp_path / "in" / "sub" / "x.csv"]
    plan = batch.layout(takes, tmp_path / "in", tmp_path / "out", "c3d")
    assert [(p["path"], p["output"], p["report"]) for p in plan] == [
        ("x.npz", str(tmp_path / "out" / "x.c3d"), str(tmp_path / "out" / "x.c3d.report.json")),
        ("sub/x.csv", str(tmp_path / "out" / "sub" / "x.c3d"), str(tmp_path / "out" / "sub" / "x.c3d.report.json")),
    ]
    with pytest.raises(ValueError, match="also written by"):
        batch.layout([tmp_path / "x.npz", tmp_path / "x.csv"], tmp_path, tmp_path / "out", "npz")
    with pytest.raises(ValueError, match="the summary"):
        batch.layout([tmp_path / "batch.csv"], tmp_path, tmp_path / "out", None)
    with pytest.raises(ValueError, match="input"):
        batch.layout([tmp_path / "x.npz"], tmp_path, tmp_path, None)


def test_batch_takes_and_applies_every_option_of_python_m_offline(tmp_path, monkeypatch, capsys):
    def flags(p):
        return {s for a in p._actions for s in a.option_strings}

    layout = {"-o", "--output", "--report", "--plots", "--save-model", "--overwrite"}
    assert flags(offline_parser()) - layout <= flags(batch.parser())
    assert {a.dest for a in offline_parser()._actions} - set(batch.LAYOUT) <= batch.applied()
    # An option python -m offline gains before run_take applies it is refused, not ignored.
    monkeypatch.setattr(batch_cli, "APPLIED", tuple(a for a in batch.APPLIED if a != "live"))
    assert batch.main([str(sample_path()), "-o", str(tmp_path / "out"), "--live", "3"]) == 2
    assert "--live: not applied by python -m offline batch yet" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_gain_with_a_model_is_refused_before_the_run(tmp_path, capsys):
    model = tmp_path / "m.npz"
    model.write_bytes(b"")  # refused before it is read
    code = batch.main([str(tmp_path), "-o", str(tmp_path / "out"), "--model", str(model), "--gain", "mouth=1.2"])
    assert code == 2 and "--gain is learned into a model" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_settings_hash_follows_the_settings_the_options_and_the_model(tmp_path):
    def digest(*argv):
        return batch.job_from(batch.parser().parse_args(["in", "-o", "out", *argv]))[2]

    base = digest()
    assert digest() == base
    assert len({base, digest("--ratio", "0.25"), digest("--horizon", "18"), digest("--format", "csv")}) == 4
    model = tmp_path / "m.npz"
    assert offline_main([str(sample_path()), "--save-model", str(model), "--quiet"]) == 0
    with_model = digest("--model", str(model))
    assert with_model != base and digest("--model", str(model), "--ratio", "0.4") != with_model
    job, recorded, _ = batch.job_from(batch.parser().parse_args(["in", "-o", "out", "--model", str(model)]))
    assert recorded["model"]["sha256"] == batch_plan._file_sha256(str(model)) and job["choosing"] == {}


def test_resumable_needs_the_same_hash_the_same_input_and_both_outputs(tmp_path):
    src = synthetic(tmp_path / "in" / "a.npz")
    take = batch.layout([src], src.parent, tmp_path / "out", None)[0]
    done = {**take, "status": "ok", "settings_hash": "h", "input": batch_plan.input_stamp(str(src))}
    assert not batch.resumable(done, take, "h")  # no outputs yet
    (tmp_path / "out").mkdir()
    Path(take["output"]).write_bytes(b"x")
    Path(take["report"]).write_text("{}")
    assert batch.resumable(done, take, "h") and batch.resumable({**done, "status": "skipped"}, take, "h")
    assert not batch.resumable(done, take, "other settings")
    assert not batch.resumable({**done, "status": "cancelled"}, take, "h")
    assert not batch.resumable(None, take, "h")
    os.utime(src, ns=(1, 1))
    assert not batch.resumable(done, take, "h")


def test_run_take_alone_fails_a_take_with_a_gap_too_long_and_writes_nothing(tmp_path, capsys):
    src = with_gap(tmp_path / "gap.npz")
    job = batch.job_from(batch.parser().parse_args([str(src), "-o", str(tmp_path)]))[0]
    out = {"take": str(tmp_path / "out.npz"), "report": str(tmp_path / "out.npz.report.json")}
    summary = batch.run_take(str(src), out, job)
    assert summary["status"] == "failed" and "missing in frames 100-159" in summary["error"]
    assert summary["frames"] == 600 and summary["points"] == 30 and summary["worker_peak_mb"] > 0
    record = {**summary, "path": "gap.npz", "source": str(src), "output": out["take"], "report": out["report"]}
    assert_as_offline_alone(record, tmp_path, capsys)


def test_progress_bar_and_one_line_per_take():
    assert batch.progress_bar(0, 0, 24, 0.0, width=10) == "[----------]  0/24 takes, 0 failed, ETA --:--"
    assert batch.progress_bar(6, 1, 24, 30.0, width=10) == "[##--------]  6/24 takes, 1 failed, ETA 1:30"
    assert batch.progress_bar(24, 1, 24, 99.0, width=10) == "[##########] 24/24 takes, 1 failed, ETA 0:00"
    ok = {"status": "ok", "path": "a/x.npz", "frames": 600, "points": 30, "targets": 3, "seconds": 0.5}
    assert batch.take_line(ok) == "ok      a/x.npz: 600 frames x 30 points, 3 targets, 0.50 s"
    failed = {"status": "failed", "path": "b.npz", "error": "b.npz: no frames"}
    assert batch.take_line(failed) == "failed  b.npz: b.npz: no frames"


# --- on a real cluster ----------------------------------------------------------------------------------------


@pytest.mark.slow
def test_local_cluster_writes_every_take_as_offline_alone_and_reports_the_broken_one(tmp_path, capsys):
    folder = tmp_path / "takes"
    folder.mkdir()
    (folder / "sample.npz").write_bytes(sample_path().read_bytes())  # real capture, bundled
    synthetic(folder / "synthetic" / "a.npz", seed=1)
    synthetic(folder / "synthetic" / "b.csv", seed=2)
    synthetic(folder / "synthetic" / "deeper" / "c.c3d", seed=3)
    with_gap(folder / "gap.npz")
    (folder / "broken.npz").write_bytes(b"not a take")
    (folder / "notes.txt").write_text("not a take either")
    out = tmp_path / "out"
    code = batch.main([str(folder), "-o", str(out), "--workers", "2"])
    err = capsys.readouterr().err
    assert code == 1
    assert "failed  broken.npz" in err and err.count("\n") >= 6  # a line per take when not on a terminal
    # What it runs on, as Dask users expect: the local cluster, and its dashboard's link.
    engine = next(line for line in err.splitlines() if "running on" in line)
    assert "Dask's local cluster: 2 worker processes" in engine and "dashboard http://127.0.0.1:" in engine, engine
    got = records(out)
    assert sorted(got) == ["broken.npz", "gap.npz", "sample.npz", "synthetic/a.npz", "synthetic/b.csv",
                           "synthetic/deeper/c.c3d"]  # fmt: skip
    assert [p for p, r in got.items() if r["status"] != "ok"] == ["broken.npz", "gap.npz"]
    assert got["broken.npz"]["error"].startswith(str(folder / "broken.npz"))
    for record in got.values():
        assert_as_offline_alone(record, tmp_path, capsys)
    sample = got["sample.npz"]
    assert (sample["frames"], sample["points"], sample["fps"]) == (720, 41, 60.0)
    assert sample["targets"] >= 1 and sample["seconds"] > 0 and sample["worker_peak_mb"] > 50
    assert (out / "synthetic" / "deeper" / "c.c3d").is_file()
    summary = json.loads((out / "batch.json").read_text())
    assert summary["counts"] == {"ok": 4, "failed": 2, "skipped": 0, "cancelled": 0, "pending": 0}
    assert summary["settings"]["method"] == "refined" and summary["engine"]["workers"] == 2
    assert all(r["settings_hash"] == summary["settings_hash"] for r in got.values())
    with open(out / "batch.csv", newline="") as fh:
        rows = {r["path"]: r for r in csv.DictReader(fh)}
    assert rows["sample.npz"]["points"] == "41" and rows["gap.npz"]["status"] == "failed"
    assert rows["gap.npz"]["error"] == got["gap.npz"]["error"]
    no_temporaries(out)


@pytest.mark.slow
def test_a_folder_of_point_and_weight_takes_goes_through_one_batch(shared_data, tmp_path, capsys):
    """Takes of points and of blendshape weights (a Live Link Face CSV, a weights .npz) side by side: each as
    python -m offline alone, its record and its line in points or channels."""
    folder = tmp_path / "shoot"
    synthetic(folder / "markers.npz", seed=4)
    live_link = shared_data / "arkit" / "MySlate_15_Vislabs_iPhone.csv"
    (folder / "phone").mkdir()
    (folder / "phone" / "slate.csv").write_bytes(live_link.read_bytes())
    write_take(folder / "phone" / "slate_weights.npz", read_take(live_link))
    out = tmp_path / "out"
    assert batch.main([str(folder), "-o", str(out), "--workers", "2", "-v"]) == 0
    err = capsys.readouterr().err
    got = records(out)
    assert sorted(got) == ["markers.npz", "phone/slate.csv", "phone/slate_weights.npz"]
    assert all(r["status"] == "ok" for r in got.values()), got
    assert (got["markers.npz"]["points"], got["markers.npz"]["channels"]) == (30, None)
    for path in ("phone/slate.csv", "phone/slate_weights.npz"):
        assert (got[path]["points"], got[path]["channels"], got[path]["frames"]) == (None, 52, 755)
        assert f"{path}: 755 frames x 52 channels" in err
    assert "markers.npz: 600 frames x 30 points" in err
    with open(out / "batch.csv", newline="") as fh:
        rows = {r["path"]: r for r in csv.DictReader(fh)}
    assert (rows["phone/slate.csv"]["points"], rows["phone/slate.csv"]["channels"]) == ("", "52")
    assert (rows["markers.npz"]["points"], rows["markers.npz"]["channels"]) == ("30", "")
    assert all(is_weights(read_take(out / "phone" / name)) for name in ("slate.csv", "slate_weights.npz"))
    for record in got.values():
        assert_as_offline_alone(record, tmp_path, capsys)
    no_temporaries(out)
    # --stabilize names the markers' references: the weight takes go on without them, each said in its record.
    again = tmp_path / "again"
    refs = "0,1,2,3"
    assert batch.main([str(folder), "-o", str(again), "--workers", "2", "--stabilize", refs, "--format", "npz"]) == 0
    capsys.readouterr()
    got = records(again)
    assert all(r["status"] == "ok" for r in got.values()), got
    assert "--stabilize applies to the marker takes" in got["phone/slate.csv"]["warning"]
    assert not got["markers.npz"].get("warning")
    stable = anticipate(read_take(folder / "markers.npz"), stabilize=tuple(refs.split(",")))
    np.testing.assert_array_equal(read_take(again / "markers.npz").positions, stable.positions)


@pytest.mark.slow
def test_real_takes_through_batch_as_offline_alone(shared_data, tmp_path, capsys):
    patterns = [
        str(shared_data / d / f)
        for d, f in (("animface", "*.npz"), ("animface", "*.csv"), ("mediapipe468", "*.npz"), ("arkit", "*.csv"))
    ]
    options = ("--stabilize", "ForeHead_M,ForeHead_L,ForeHead_R,NoseTop")
    out = tmp_path / "out"
    code = batch.main([*patterns, "-o", str(out), "--workers", "2", "--quiet", "--ratio", "0.3"])
    got = records(out)
    assert len(got) >= 4 and "animface/AnimFace_Cheeks.csv" in got
    assert code == (1 if any(r["status"] == "failed" for r in got.values()) else 0)
    for record in got.values():
        assert_as_offline_alone(record, tmp_path, capsys, ("--ratio", "0.3"))
    # The AnimFace takes stabilised on the forehead (the mediapipe and arkit takes have no such points).
    code = batch.main([patterns[0], "-o", str(tmp_path / "stable"), "--workers", "1", "--quiet", *options])
    assert code == 0
    for record in records(tmp_path / "stable").values():
        assert_as_offline_alone(record, tmp_path / "stable-alone", capsys, options)


@contextlib.contextmanager
def dask_processes(tmp_path: Path):
    """``dask scheduler`` and one ``dask worker`` on 127.0.0.1, each its own process group; yields the address."""
    scheduler_file = tmp_path / "scheduler.json"
    procs: list[subprocess.Popen] = []
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "start_new_session": True, "cwd": ROOT}
    dask = [sys.executable, "-m", "dask"]
    try:
        procs.append(subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                       "--scheduler-file", str(scheduler_file)], **quiet))  # fmt: skip
        deadline = time.monotonic() + WAIT_S
        while not scheduler_file.exists():
            assert time.monotonic() < deadline and procs[0].poll() is None, "the scheduler did not start"
            time.sleep(0.05)
        procs.append(subprocess.Popen([*dask, "worker", "--scheduler-file", str(scheduler_file), "--nthreads", "1",
                                       "--no-dashboard", "--host", "127.0.0.1"], **quiet))  # fmt: skip
        from distributed import Client

        with Client(scheduler_file=str(scheduler_file), timeout="30s") as client:
            client.wait_for_workers(1, timeout=WAIT_S)
        yield json.loads(scheduler_file.read_text())["address"]
    finally:
        for p in procs:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.mark.slow
def test_a_scheduler_and_a_worker_in_their_own_processes_with_a_model(tmp_path, capsys):
    folder = tmp_path / "takes"
    synthetic(folder / "a.npz", seed=4)
    synthetic(folder / "sub" / "b.npz", seed=5)
    (folder / "sample.npz").write_bytes(sample_path().read_bytes())  # 41 points: not the model's 30
    model = tmp_path / "model.npz"
    assert offline_main([str(folder / "a.npz"), "--save-model", str(model), "--quiet"]) == 0
    options = ("--model", str(model), "--ratio", "0.3")
    out = tmp_path / "out"
    with dask_processes(tmp_path) as address:
        assert address.startswith("tcp://127.0.0.1:")
        code = batch.main([str(folder), "-o", str(out), "--scheduler", address, "--format", "csv", *options])
    assert code == 1
    assert f"running on the Dask scheduler at {address}: 1 worker;" in capsys.readouterr().err
    got = records(out)
    assert sorted(got) == ["a.npz", "sample.npz", "sub/b.npz"]
    assert [k for k, r in got.items() if r["status"] == "failed"] == ["sample.npz"]
    summary = json.loads((out / "batch.json").read_text())
    assert summary["engine"] == {"scheduler": address, "workers": 1}
    assert summary["model"]["sha256"] == batch_plan._file_sha256(str(model)) and summary["settings"]["ratio"] == 0.3
    assert len({r["worker"] for r in got.values()}) == 1 and (out / "sub" / "b.csv").is_file()
    for record in got.values():
        assert_as_offline_alone(record, tmp_path, capsys, options)


def _lines(stream) -> queue.Queue:
    """The lines of `stream` as they come, read by a thread (so that every wait can have a timeout)."""
    lines: queue.Queue = queue.Queue()

    def read() -> None:
        for line in stream:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=read, daemon=True).start()
    return lines


@pytest.mark.slow
def test_ctrl_c_leaves_no_partial_file_and_resume_writes_only_what_was_missing(tmp_path, capsys):
    folder = tmp_path / "takes"
    # Takes of about half a second each: the run is still going when the interrupt lands, whatever the machine.
    for seed in range(10):
        synthetic(folder / f"take_{seed}.npz", frames=3000, points=300, seed=seed)
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "offline", "batch", str(folder), "-o", str(out), "--workers", "2"]
    # Started with SIGINT ignored, as a script's background job is (Python then installs no KeyboardInterrupt): the
    # run still stops on it.
    p = subprocess.Popen(
        argv,
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        lines = _lines(p.stderr)
        while True:
            line = lines.get(timeout=WAIT_S)
            assert line is not None, "the run ended before a take was done"
            if line.startswith("[") and "ok      take_" in line:
                break
        os.killpg(p.pid, signal.SIGINT)  # as a terminal's Ctrl-C: to the workers too
        assert p.wait(timeout=WAIT_S) == 130
        deadline = time.monotonic() + WAIT_S
        while True:  # every worker process of the run is gone with it
            try:
                os.killpg(p.pid, 0)
            except ProcessLookupError:
                break
            assert time.monotonic() < deadline, "a worker outlived the run"
            time.sleep(0.05)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    no_temporaries(out)
    first = records(out)
    done = sorted(k for k, r in first.items() if r["status"] == "ok")
    assert done and len(done) < 10
    assert {r["status"] for k, r in first.items() if k not in done} == {"cancelled"}
    stats = {k: os.stat(first[k]["output"]).st_mtime_ns for k in done}
    code = batch.main([str(folder), "-o", str(out), "--workers", "2", "--resume"])
    assert code == 0 and "resuming: " in capsys.readouterr().err
    second = records(out)
    assert sorted(k for k, r in second.items() if r["status"] == "skipped") == done
    assert sorted(k for k, r in second.items() if r["status"] == "ok") == sorted(set(first) - set(done))
    assert {k: os.stat(first[k]["output"]).st_mtime_ns for k in done} == stats  # not written again
    for record in second.values():
        assert_as_offline_alone(record, tmp_path, capsys)


def write_hog(path: Path, frames: int = 800, points: int = 4000) -> Path:
    """A take of 77 MB (float64) in a file of 0.4 MB: every point on one sine, deflated frame by frame.

    Analysing it takes a few seconds and about 250 MB above the input at its peak."""
    header = {"descr": "<f8", "fortran_order": False, "shape": (frames, points, 3)}
    base = np.array([1.0, 2.0, 3.0])
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        with zf.open("positions.npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array_header_1_0(fh, header)
            for f in range(frames):
                fh.write(np.broadcast_to(base + np.sin(0.1 * f), (points, 3)).tobytes())
        with zf.open("fps.npy", "w") as fh:
            np.lib.format.write_array(fh, np.asarray(60.0))
    return path


@pytest.mark.slow
def test_a_worker_killed_for_memory_fails_its_take_and_the_run_goes_on(tmp_path):
    import dask

    folder = tmp_path / "takes"
    folder.mkdir()
    write_hog(folder / "huge.npz")
    (folder / "sample.npz").write_bytes(sample_path().read_bytes())
    out = tmp_path / "out"
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):  # Dask's retries: none, to be quick
        code = batch.main([str(folder), "-o", str(out), "--workers", "2", "--memory-limit", "250MB", "--quiet"])
    assert code == 1
    got = records(out)
    assert got["sample.npz"]["status"] == "ok"
    assert got["huge.npz"]["status"] == "failed"
    assert got["huge.npz"]["error"].startswith("KilledWorker: ") and "memory limit" in got["huge.npz"]["error"]
    assert not (out / "huge.npz").exists()
    no_temporaries(out)


@pytest.mark.slow
def test_bench_batch_runs_and_prints_the_ratio(capsys):
    assert bench_batch.main(["--takes", "2", "--size", "300x20", "--workers", "1", "--repeat", "1"]) == 0
    printed = capsys.readouterr().out
    assert "throughput" in printed and "outputs the same bytes" in printed
    assert "in the steady state" in printed and "cluster start and stop included" in printed
