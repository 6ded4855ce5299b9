"""Outputs: every output path is proven writable before a run starts (a real temporary file made and removed beside
it), a final write that still fails goes to a fallback named in one line (exit status 1, nothing lost), and the
datagrams a port where nothing listens refuses are counted (``refused``) in the status line, the summary and the
report.

The final write is made to fail honestly, without patching: while the run goes on, the output's folder is replaced
by a file (so it fails for root too). A folder nothing can be written to is a read-only one, or for root /sys.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from offline.cli import main as offline_main
from offline.errors import TakeError
from offline.files import Saved, check_output, check_output_folder, failure_line, fallbacks, save
from offline.formats import read_take, write_take
from offline.options import sample_path, write_json
from offline.pipeline import learn
from stream.cli import main as stream_main
from stream.receive import Emitted

REFS = "ForeHead_M,ForeHead_L,ForeHead_R,NoseTop"
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> tuple[Path, Path]:
    """A model learned on the bundled sample and its first 180 frames (3 s at 60 fps)."""
    tmp = tmp_path_factory.mktemp("outputs")
    take = read_take(sample_path())
    model = tmp / "model.npz"
    learn(take, stabilize=tuple(REFS.split(","))).save(model)
    short = tmp / "short.npz"
    write_take(short, take.positions[:180], take.fps, take.names, take.units)
    return model, short


@pytest.fixture()
def unwritable(tmp_path):
    """A folder where no file can be created: a read-only one (mode 0o500), or for root (who writes into those)
    /sys, which refuses new files to root too; skipped where neither holds."""
    if os.geteuid() != 0:
        folder = tmp_path / "read-only"
        folder.mkdir()
        folder.chmod(0o500)
        try:
            (folder / "x").touch()
        except OSError:
            yield folder
            folder.chmod(0o700)
            return
        folder.chmod(0o700)
        pytest.skip("a read-only folder is writable here")
    probe = Path("/sys") / f"probe-{os.getpid()}"
    try:
        probe.touch()
    except OSError:
        yield Path("/sys")
        return
    probe.unlink()
    pytest.skip("no folder refuses root here")


def closed_port() -> int:
    """A loopback UDP port where nothing listens (bound, then closed)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def run(argv: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, timeout=300, **kw)


def env_with(tmpdir: Path) -> dict[str, str]:
    return {**os.environ, "TMPDIR": str(tmpdir), "PYTHONPATH": str(ROOT)}


# ------------------------------------------------------------------------------------- before the run starts


def test_an_output_where_nothing_can_be_written_is_refused_before_the_run(files, unwritable, tmp_path, capsys):
    model, short = files
    out, report = unwritable / "rec.npz", unwritable / "run.json"
    for main, argv, path in (
        (stream_main, ["run", "--model", str(model), "--replay", str(short), "--out", str(out)], out),
        (stream_main, ["run", "--model", str(model), "--replay", str(short), "--report", str(report)], report),
        (stream_main, ["run", "--model", str(model), "--replay", str(short), "--state", str(unwritable / "s")], None),
        (stream_main, ["calibrate", str(short), "-o", str(unwritable / "m.npz")], unwritable / "m.npz"),
        (offline_main, [str(short), "-o", str(out)], out),
        (offline_main, [str(short), "--report", str(report)], report),
        (offline_main, [str(short), "--plots", str(unwritable / "plots")], unwritable / "plots"),
    ):
        assert main([*argv, "-q"]) == 2, argv
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and "cannot write there (" in lines[0], captured.err
        if path is not None:
            assert f"{path}: cannot write there" in lines[0]
        assert "frames through" not in captured.out  # nothing ran
    assert not out.exists() and not report.exists()


def test_the_start_check_leaves_nothing_behind_and_refuses_what_is_not_a_file(tmp_path):
    check_output(tmp_path / "new" / "deeper" / "rec.npz")  # missing folders: proven in the nearest that exists
    check_output_folder(tmp_path / "plots")
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "file").write_text("x")
    with pytest.raises(TakeError, match="file is not a folder"):
        check_output(tmp_path / "file" / "rec.npz")
    with pytest.raises(TakeError, match="is a folder, not a file"):
        check_output(tmp_path)
    with pytest.raises(TakeError, match="is not a folder"):
        check_output_folder(tmp_path / "file")
    with pytest.raises(TakeError, match="File name too long"):
        check_output(tmp_path / ("x" * 250 + ".npz"))  # the temporary name beside it would be too long
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


# --------------------------------------------------------------------------------------- when the end fails


def test_save_goes_to_the_temporary_folder_then_the_current_one_and_never_over_a_file(
    tmp_path, monkeypatch, unwritable
):
    blocked = tmp_path / "blocked"
    blocked.write_text("a file where the folder should be")
    target = blocked / "run.json"
    tmp, cwd = tmp_path / "tmp", tmp_path / "cwd"
    tmp.mkdir()
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    (tmp / "run.json").write_text("another run's")
    saved = save("the report", target, lambda p: write_json(p, {"a": 1}))
    assert saved == Saved("the report", str(target), str(tmp / "run-1.json"), f"{blocked} is not a folder")
    assert json.loads((tmp / "run-1.json").read_text()) == {"a": 1}
    assert (tmp / "run.json").read_text() == "another run's"
    assert failure_line([saved]) == (
        f"cannot write {target} ({blocked} is not a folder); wrote the report to {tmp / 'run-1.json'}"
    )
    monkeypatch.setattr(tempfile, "tempdir", str(unwritable))  # the temporary folder refuses too: the current one
    saved = save("the report", target, lambda p: write_json(p, {"a": 2}))
    assert saved.wrote == str(cwd / "run.json") and json.loads((cwd / "run.json").read_text()) == {"a": 2}
    assert fallbacks(cwd / "x.json") == [unwritable / "x.json"]  # never the failing path's own folder


def test_an_output_that_cannot_be_written_anywhere_is_said_lost(tmp_path):
    def refuse(path: str) -> None:
        raise OSError(28, "No space left on device")

    saved = save("the recording", tmp_path / "rec.npz", refuse)
    assert saved.wrote is None and saved.reason == "No space left on device"
    line = failure_line([saved, Saved("the report", "r.json", "r.json")])
    assert line is not None and line.startswith(f"cannot write {tmp_path / 'rec.npz'} (No space left on device); ")
    assert line.endswith(
        "the recording could not be written in "
        + " or ".join(str(p.parent) for p in fallbacks(tmp_path / "rec.npz"))
        + " either: lost"
    )


def wait_then_block(proc: subprocess.Popen, marker: str, folder: Path) -> tuple[str, str]:
    """Once `marker` is on the run's stderr (it has started: the start check is behind it), replace `folder` by a
    file, then wait for the end."""
    assert proc.stderr is not None
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if marker in line:
            break
    shutil.rmtree(folder)
    folder.write_text("no longer a folder")
    out, err = proc.communicate(timeout=300)
    return out, "".join(seen) + err


@pytest.mark.slow
def test_a_replay_whose_outputs_fail_at_the_end_saves_them_to_the_fallback(files, tmp_path):
    model, short = files
    folder, tmp, cwd = tmp_path / "show", tmp_path / "tmp", tmp_path / "cwd"
    for d in (folder, tmp, cwd):
        d.mkdir()
    out, report = folder / "rec.npz", folder / "run.json"
    argv = ["stream", "run", "--model", str(model), "--replay", str(short), "--realtime", "--out", str(out)]
    proc = subprocess.Popen(
        [sys.executable, "-m", *argv, "--report", str(report)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=cwd,
        env=env_with(tmp),
    )
    stdout, stderr = wait_then_block(proc, "frame", folder)
    assert proc.returncode == 1, stderr
    errors = [line for line in stderr.splitlines() if "error" in line]
    why = f"{folder} is not a folder"
    assert errors == [
        f"python -m stream: error: cannot write {out} ({why}), {report} ({why}); wrote the recording to "
        f"{tmp / 'rec.npz'} and the report to {tmp / 'run.json'}"
    ], stderr
    assert stdout.startswith("180 frames through") and "wrote" not in stdout
    assert read_take(tmp / "rec.npz").frames == 180
    assert json.loads((tmp / "run.json").read_text())["frames"] == 180


@pytest.mark.slow
def test_python_m_offline_whose_outputs_fail_at_the_end_saves_them_to_the_fallback(tmp_path):
    take = read_take(sample_path())
    tiled = tmp_path / "tiled.npz"  # 72 s: long enough to replace the folder while it is analysed
    np.savez(tiled, positions=np.concatenate([take.positions] * 6), fps=60.0, names=np.array(take.names), units="cm")
    folder, tmp, cwd = tmp_path / "out", tmp_path / "tmp", tmp_path / "cwd"
    for d in (folder, tmp, cwd):
        d.mkdir()
    out, report = folder / "anticipated.npz", folder / "report.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "offline", str(tiled), "--stabilize", REFS, "--horizon", "18", "-o", str(out)]
        + ["--report", str(report)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=cwd,
        env=env_with(tmp),
    )
    stdout, stderr = wait_then_block(proc, "analysing", folder)
    assert proc.returncode == 1, stderr
    why = f"{folder} is not a folder"
    assert stderr.strip().splitlines()[-1] == (
        f"python -m offline: error: cannot write {out} ({why}), {report} ({why}); wrote the take to "
        f"{tmp / 'anticipated.npz'} and the report to {tmp / 'report.json'}"
    ), stderr
    assert read_take(tmp / "anticipated.npz").frames == 4320
    assert json.loads((tmp / "report.json").read_text())["targets"]


# ----------------------------------------------------------------------------------------- refused datagrams


def test_every_udp_sink_counts_what_a_port_where_nothing_listens_refuses():
    """Linux reports the ICMP "port unreachable" of one datagram as the next send's ECONNREFUSED: counted as
    ``refused``, apart from other send errors."""
    from stream.livelink.sink import LlfSink
    from stream.osc.sink import OscSink
    from stream.outputs import outputs_health, sink_errors
    from stream.vmc.link import VmcSink

    if not sys.platform.startswith("linux"):
        pytest.skip("refusals are reported to a connected UDP socket on Linux")
    sinks = [
        OscSink(("127.0.0.1", closed_port())),
        LlfSink(("127.0.0.1", closed_port()), ["jawOpen"], 60.0),
        VmcSink(("127.0.0.1", closed_port()), ["jawOpen"]),
    ]
    try:
        for k in range(20):
            for s in sinks:
                s.send(Emitted(k, k / 60, np.array([[0.5, 0.0, 0.0]]), np.zeros(1), []))
    finally:
        for s in sinks:
            s.close()
    for s in sinks:
        assert s.refused >= 5 and s.errors == 0, (s.label, s.refused, s.errors)
    health = outputs_health(sinks)
    assert all(f"{s.label} 127.0.0.1:{s.address[1]} sent " in health for s in sinks)
    assert health.count(" refused ") == 3 and " errors " not in health
    assert all(set(v) == {"refused"} for v in sink_errors(sinks).values())


@pytest.mark.slow
def test_a_replay_to_a_port_where_nothing_listens_counts_refused_in_the_summary_and_report(files, tmp_path):
    if not sys.platform.startswith("linux"):
        pytest.skip("refusals are reported to a connected UDP socket on Linux")
    model, short = files
    port = closed_port()
    report = tmp_path / "run.json"
    proc = run(
        ["stream", "run", "--model", str(model), "--replay", str(short), "--osc-out", f"127.0.0.1:{port}"]
        + ["--report", str(report), "--fast"],
        env=env_with(tmp_path),
    )
    assert proc.returncode == 0, proc.stderr
    refused = json.loads(report.read_text())["sink_errors"][f"osc 127.0.0.1:{port}"]["refused"]
    assert refused >= 50
    assert f"outputs lost or changed: osc 127.0.0.1:{port} refused {refused}" in proc.stdout
    assert f"osc 127.0.0.1:{port} sent 180 refused {refused}" in proc.stderr  # the status line's last show


@pytest.mark.slow
def test_a_replay_to_a_live_output_goes_at_the_takes_pace_unless_fast(files, tmp_path):
    # A receiver of --osc-out expects a show, not the whole take in a second: the replay paces at the take's rate
    # (its 180 frames over at least most of their 3 s; a loaded machine is only slower), and --fast does not.
    import threading

    model, short = files
    take = read_take(short)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    arrivals: list[float] = []

    def listen() -> None:
        with contextlib.suppress(OSError):
            while True:
                rx.recv(65536)
                arrivals.append(time.monotonic())

    reader = threading.Thread(target=listen, daemon=True)
    reader.start()
    argv = [
        "stream",
        "run",
        "--model",
        str(model),
        "--replay",
        str(short),
        "--osc-out",
        f"127.0.0.1:{rx.getsockname()[1]}",
        "-q",
    ]
    assert run(argv, env=env_with(tmp_path)).returncode == 0
    paced = arrivals[-1] - arrivals[0]
    assert paced >= 0.8 * (take.frames - 1) / take.fps, paced
    arrivals.clear()
    assert run([*argv, "--fast"], env=env_with(tmp_path)).returncode == 0
    assert arrivals  # it went through; how fast is the machine's business
    rx.close()
    done = run([*argv, "--fast", "--realtime"], env=env_with(tmp_path))
    assert done.returncode == 2 and "--realtime and --fast" in done.stderr
