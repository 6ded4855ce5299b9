"""Every file option of both command lines on real hostile files: a FIFO or a device as an input is refused before it
is opened (a FIFO would block ``open()`` for ever), as an output too (the rename would replace it); a CSV too large
for the memory budget is refused before it is read (a sparse file by its apparent size), one whose text would
outgrow it as it is read; and a sample too large to analyse is refused in one line by every read path (calibrate,
replay, send, ``python -m offline``), the same line everywhere."""

from __future__ import annotations

import contextlib
import os
import stat
import threading
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from offline.cli import main as offline_main
from offline.errors import TakeError
from offline.formats import read_take, write_take
from offline.formats.common import MAX_SAMPLE
from offline.model import Model
from offline.options import sample_path
from offline.pipeline import learn
from stream.cli import main as stream_main
from stream.processor.state_file import load_state

REFS = ("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop")
MEMORY_LIMIT = 64 << 20  # what refusing a hostile take may allocate at most (tracemalloc's peak)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> tuple[Path, Path]:
    """A model learned on the bundled sample and the sample as an AnimFace CSV."""
    tmp = tmp_path_factory.mktemp("files")
    take = read_take(sample_path())
    model = tmp / "model.npz"
    learn(take, stabilize=REFS).save(model)
    csv = tmp / "sample.csv"
    write_take(csv, take)
    return model, csv


def one_line(err: str, path: Path | str, problem: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("python -m ") and f"{path}: " in lines[0] and problem in lines[0], err


@contextlib.contextmanager
def never_blocks(fifo: Path):
    """If the code under test opens `fifo` for reading (and so blocks), a writer comes after 10 s and closes at
    once: the test then fails on what it reads instead of hanging for ever."""
    done = threading.Event()

    def unblock() -> None:
        if not done.wait(10):
            with contextlib.suppress(OSError):
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))

    watchdog = threading.Thread(target=unblock, daemon=True)
    watchdog.start()
    try:
        yield
    finally:
        done.set()
        watchdog.join()


# ---------------------------------------------------------------------------------------- FIFOs and devices


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_a_fifo_is_refused_by_every_input_before_it_is_opened(files, tmp_path, capsys, suffix):
    model, csv = files
    fifo = tmp_path / f"pipe{suffix}"
    os.mkfifo(fifo)
    problem = "is a FIFO (named pipe), not a regular file"
    with never_blocks(fifo):
        with pytest.raises(TakeError, match=r"is a FIFO \(named pipe\), not a regular file"):
            read_take(fifo)
        calls = [
            (stream_main, ["calibrate", str(fifo), "-o", str(tmp_path / "m.npz")]),
            (stream_main, ["run", "--model", str(model), "--replay", str(fifo), "-q"]),
            (stream_main, ["send", str(fifo), "--to", "127.0.0.1:9"]),
            (offline_main, [str(fifo), "-q"]),
        ]
        if suffix == ".npz":
            with pytest.raises(TakeError, match="is a FIFO"):
                Model.load(fifo)
            with pytest.raises(TakeError, match="is a FIFO"):
                load_state(fifo)
            calls += [
                (stream_main, ["run", "--model", str(fifo), "--replay", str(csv), "-q"]),
                (stream_main, ["run", "--model", str(model), "--replay", str(csv), "--resume", str(fifo), "-q"]),
                (offline_main, [str(csv), "--model", str(fifo), "-q"]),
            ]
        for main, argv in calls:
            assert main(argv) == 2, argv
            one_line(capsys.readouterr().err, fifo, problem)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert not (tmp_path / "m.npz").exists()


def test_a_device_is_refused_as_a_take_and_as_a_model(files, tmp_path, capsys):
    """/dev/zero never ends: named as a take or a model (through a link with the suffix), it is refused unread."""
    model, csv = files
    for suffix in (".csv", ".npz"):
        link = tmp_path / f"zero{suffix}"
        link.symlink_to("/dev/zero")
        with pytest.raises(TakeError, match="is a character device, not a regular file"):
            read_take(link)
    with pytest.raises(TakeError, match="is a character device"):
        Model.load(tmp_path / "zero.npz")
    assert stream_main(["run", "--model", str(tmp_path / "zero.npz"), "--replay", str(csv), "-q"]) == 2
    one_line(capsys.readouterr().err, tmp_path / "zero.npz", "is a character device, not a regular file")
    assert offline_main([str(tmp_path / "zero.csv"), "-q"]) == 2
    one_line(capsys.readouterr().err, tmp_path / "zero.csv", "is a character device, not a regular file")


def test_a_fifo_or_a_device_as_an_output_is_refused_and_left_as_it_is(files, tmp_path, capsys):
    """An output is written to a temporary file renamed over it: a FIFO or a device there (/dev/null through a
    link) would be replaced, so it is refused before anything runs."""
    model, csv = files
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    null = tmp_path / "null.json"
    null.symlink_to("/dev/null")
    cases = [
        (stream_main, ["run", "--model", str(model), "--replay", str(csv), "--out", str(fifo)], fifo),
        (stream_main, ["run", "--model", str(model), "--replay", str(csv), "--report", str(null)], null),
        (stream_main, ["run", "--model", str(model), "--replay", str(csv), "--state", str(fifo)], fifo),
        (stream_main, ["calibrate", str(csv), "-o", str(fifo)], fifo),
        (offline_main, [str(csv), "-o", str(tmp_path / "out.csv"), "--report", str(null)], null),
        (offline_main, [str(csv), "--save-model", str(fifo)], fifo),
    ]
    for main, argv, path in cases:
        assert main([*argv, "-q"]) == 2, argv
        kind = "a FIFO (named pipe)" if path == fifo else "a character device"
        one_line(capsys.readouterr().err, path, f"is {kind}, not a regular file")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and stat.S_ISCHR(os.stat(null).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null.json", "pipe.npz"]


# -------------------------------------------------------------------------------------------- memory budget


def test_a_sparse_csv_of_2_gb_is_refused_by_its_apparent_size_before_it_is_read(files, tmp_path, capsys):
    sparse = tmp_path / "sparse.csv"
    with open(sparse, "wb") as fh:
        fh.truncate(2 << 30)  # 2 GiB of holes: nothing on disk, 2 GiB of NULs to read
    assert os.stat(sparse).st_blocks * 512 < 1 << 20
    tracemalloc.start()
    try:
        with pytest.raises(TakeError) as err:
            read_take(sparse)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < MEMORY_LIMIT
    message = str(err.value)
    assert message.startswith(f"{sparse}: a CSV of 2.15 GB takes about 17.2 GB of memory to read; at most ")
    assert "--max-take-mb" in message and "\n" not in message
    model, _ = files
    assert stream_main(["run", "--model", str(model), "--replay", str(sparse), "-q"]) == 2
    one_line(capsys.readouterr().err, sparse, "a CSV of 2.15 GB takes about 17.2 GB")
    assert stream_main(["calibrate", str(sparse), "-o", str(tmp_path / "m.npz")]) == 2
    one_line(capsys.readouterr().err, sparse, "a CSV of 2.15 GB takes about 17.2 GB")


def test_max_take_mb_sets_the_budget(files, tmp_path, capsys):
    """The sample's CSV (1.6 MB) fits the default budget; with --max-take-mb 5 (5 MB) it does not, before it is
    read; 50 MB fits again, and the .npz take is held to the same budget."""
    model, csv = files
    assert read_take(csv, max_bytes=50_000_000).frames == 720
    with pytest.raises(TakeError, match=r"at most 5 MB can be read \(the budget given; --max-take-mb"):
        read_take(csv, max_bytes=5_000_000)
    with pytest.raises(
        TakeError, match=r"'positions' \(float32 \(720, 41, 3\), as float64\) would take 708 KB; at most 500 KB"
    ):
        read_take(sample_path(), max_bytes=500_000)
    assert stream_main(["calibrate", str(csv), "-o", str(tmp_path / "m.npz"), "--max-take-mb", "5"]) == 2
    one_line(capsys.readouterr().err, csv, "at most 5 MB can be read")
    assert stream_main(["run", "--model", str(model), "--replay", str(csv), "--max-take-mb", "5", "-q"]) == 2
    one_line(capsys.readouterr().err, csv, "at most 5 MB can be read")
    assert offline_main([str(csv), "--max-take-mb", "5", "-q"]) == 2
    one_line(capsys.readouterr().err, csv, "at most 5 MB can be read")
    assert stream_main(["run", "--model", str(model), "--replay", str(csv), "--max-take-mb", "50", "-q"]) == 0
    capsys.readouterr()
    assert stream_main(["send", str(csv), "--to", "127.0.0.1:9", "--max-take-mb", "-1"]) == 2
    assert "--max-take-mb must be a positive number of MB, got -1" in capsys.readouterr().err


def test_a_csv_whose_text_would_outgrow_the_budget_is_refused_before_its_table_is_made(tmp_path):
    """One cell of 100 000 characters among 50 000 short ones: numpy's table of text would give every cell its
    width (20 GB) from a file of 200 KB; refused before the table is made."""
    path = tmp_path / "wide.csv"
    rows = ["frame,time_s,a_X,a_Y,a_Z"] + [f"{t},{t / 60!r},1,2,3" for t in range(10_000)]
    rows[5] = "4,0.0666,1,2," + "3" * 100_000
    path.write_text("\n".join(rows) + "\n")
    tracemalloc.start()
    try:
        with pytest.raises(TakeError) as err:
            read_take(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < MEMORY_LIMIT
    assert "its 10000 x 5 cells take 20 GB as text (the longest has 100000 characters" in str(err.value)


def test_a_csv_of_many_small_cells_is_stopped_as_its_rows_come_in(tmp_path):
    """Cells are counted as the rows come in: a file of short cells stops at the budget, not at its end."""
    path = tmp_path / "many.csv"
    rows = ["frame,time_s," + ",".join(f"p{n}_{a}" for n in range(100) for a in "XYZ")]
    rows += [f"{t},{t / 60!r}," + ",".join(["1"] * 300) for t in range(2000)]
    path.write_text("\n".join(rows) + "\n")
    budget = 10 * path.stat().st_size  # passes the check before reading (8 bytes a byte), not the cells' (36)
    with pytest.raises(TakeError, match=r"line \d+: \d+ cells so far, which take .* as text; at most .* can be read"):
        read_take(path, max_bytes=budget)
    assert read_take(path, max_bytes=100 * path.stat().st_size).frames == 2000


# ------------------------------------------------------------------------------------------- value checks


def test_a_sample_too_large_to_analyse_is_refused_by_every_read_path_with_the_same_line(files, tmp_path, capsys):
    """A 1e300 cell: calibrate, replay, send and python -m offline all refuse the take with the same line (replay
    once sent it on, as 3.75e299 in the output)."""
    model, csv = files
    lines = csv.read_text().splitlines()
    cells = lines[50].split(",")
    cells[5] = "1e300"  # ForeHead_L's X at frame 49
    lines[50] = ",".join(cells)
    huge = tmp_path / "huge.csv"
    huge.write_text("\n".join(lines) + "\n")
    line = (
        f"{huge}: point 'ForeHead_L' has samples too large to analyse (the largest is 1e+300, at frame 49; a "
        "take's samples are at most 3.4e+38 in magnitude, float32's range)"
    )
    with pytest.raises(TakeError) as err:
        read_take(huge)
    assert str(err.value) == line
    seen = set()
    for main, argv in (
        (stream_main, ["calibrate", str(huge), "-o", str(tmp_path / "m.npz")]),
        (stream_main, ["run", "--model", str(model), "--replay", str(huge), "--out", str(tmp_path / "o.npz"), "-q"]),
        (stream_main, ["send", str(huge), "--to", "127.0.0.1:9"]),
        (offline_main, [str(huge), "-q"]),
    ):
        assert main(argv) == 2, argv
        err_text = capsys.readouterr().err.strip()
        assert err_text.endswith(line) and len(err_text.splitlines()) == 1, err_text
        seen.add(err_text.split(": error: ", 1)[1])
    assert seen == {line}
    assert not (tmp_path / "m.npz").exists() and not (tmp_path / "o.npz").exists()


def test_the_largest_sample_read_is_float32s_and_infinities_are_missing_samples(tmp_path):
    take = read_take(sample_path())
    x = take.positions.copy()
    x[3, 7, 1] = MAX_SAMPLE
    x[4, 7, 1] = -np.inf
    ok = tmp_path / "ok.npz"
    np.savez(ok, positions=x, fps=60.0, names=np.array(take.names))
    assert read_take(ok).positions[3, 7, 1] == MAX_SAMPLE
    x[5, 2, 0] = -1e39
    bad = tmp_path / "bad.npz"
    np.savez(bad, positions=x, fps=60.0, names=np.array(take.names))
    with pytest.raises(
        TakeError, match=r"point 'ForeHead_R' has samples too large to analyse \(the largest is 1e\+39, at frame 5"
    ):
        read_take(bad)


def test_a_weight_take_names_the_channel(tmp_path):
    from stream.weight_demo import weight_sample_path

    lines = Path(weight_sample_path()).read_text().splitlines()
    header = lines[0].split(",")
    col = header.index("JawOpen")
    cells = lines[10].split(",")
    cells[col] = "-1e300"
    lines[10] = ",".join(cells)
    path = tmp_path / "weights.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(TakeError, match=r"channel 'jawOpen' has samples too large to analyse \(the largest is 1e\+300"):
        read_take(path)


def test_batch_applies_max_take_mb_to_every_take(files, tmp_path):
    pytest.importorskip("distributed")
    from offline import batch
    from offline.batch import cli as batch_cli

    _, csv = files
    args = batch.parser().parse_args([str(csv), "-o", str(tmp_path / "out"), "--max-take-mb", "5"])
    assert batch_cli.unapplied(args) == []
    job, _, digest = batch.job_from(args)
    assert job["max_bytes"] == 5_000_000
    assert digest == batch.job_from(batch.parser().parse_args([str(csv), "-o", str(tmp_path / "out")]))[2]
    out = {"take": str(tmp_path / "out.csv"), "report": str(tmp_path / "out.csv.report.json")}
    summary = batch.run_take(str(csv), out, job)
    assert summary["status"] == "failed" and "at most 5 MB can be read" in summary["error"]
    assert not (tmp_path / "out.csv").exists()


def _digest(path: Path) -> bytes:
    import hashlib

    return hashlib.sha256(path.read_bytes()).digest()


def test_an_output_that_is_an_input_is_refused_through_links_and_kept_unless_overwrite(files, tmp_path, capsys):
    # The capture is the one file a run must never lose: -o over the input (by its name, a symbolic link or a hard
    # link: one inode) is one line naming both, exit status 2, and the file is byte for byte what it was.
    model, csv = files
    take = tmp_path / "take.csv"
    take.write_bytes(csv.read_bytes())
    (tmp_path / "soft.csv").symlink_to(take)
    os.link(take, tmp_path / "hard.csv")
    before = _digest(take)
    cases = [
        (offline_main, [str(take), "--stabilize", ",".join(REFS), "-o", str(take)], take),
        (offline_main, [str(take), "--stabilize", ",".join(REFS), "-o", str(tmp_path / "soft.csv")], "soft.csv"),
        (offline_main, [str(take), "--stabilize", ",".join(REFS), "-o", str(tmp_path / "hard.csv")], "hard.csv"),
        (stream_main, ["run", "--model", str(model), "--replay", str(take), "--out", str(take)], take),
        (stream_main, ["run", "--model", str(model), "--replay", str(take), "--report", str(model)], model),
    ]
    for main, argv, named in cases:
        assert main(["-q", *argv] if main is offline_main else [argv[0], "-q", *argv[1:]]) == 2, argv
        one_line(capsys.readouterr().err, named if isinstance(named, Path) else tmp_path / named, "would replace it")
    assert _digest(take) == before
    # Two outputs at one file: refused whatever --overwrite says.
    out = tmp_path / "out.npz"
    assert (
        offline_main(
            ["-q", str(take), "--stabilize", ",".join(REFS), "-o", str(out), "--save-model", str(out), "--overwrite"]
        )
        == 2
    )
    one_line(capsys.readouterr().err, out, "both the output take and the model")
    # --overwrite: asked for, done.
    assert offline_main(["-q", str(take), "--stabilize", ",".join(REFS), "-o", str(take), "--overwrite"]) == 0
    capsys.readouterr()
    assert _digest(take) != before and read_take(take).frames == read_take(csv).frames


def test_calibrate_refuses_a_model_name_that_is_not_npz(files, tmp_path, capsys):
    _, csv = files
    for name in ("model.json", "model"):
        assert stream_main(["calibrate", "-q", str(csv), "-o", str(tmp_path / name)]) == 2
        one_line(capsys.readouterr().err, tmp_path / name, "a model is saved as .npz")
        assert not (tmp_path / name).exists()
