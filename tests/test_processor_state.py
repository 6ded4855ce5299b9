"""The processor's state is a value (STYLE 1, 16): a stream cut at any frame, its state saved, loaded and resumed
(in this process, in a new one, and in a ``stream run`` killed with SIGKILL) gives the uncut stream's output,
bit for bit; a state for another model, lookahead or bank, and a damaged state file, are refused in one line."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from offline import learn, read_take
from offline.errors import TakeError
from offline.filtering import FilterSpec
from offline.model import Model
from offline.options import SAMPLE_REFS, sample_path
from offline.settings import Settings
from offline.take import Take
from stream.osc.send import send_take
from stream.processor import Processor
from stream.processor.ring import Ring
from stream.processor.state_file import load_state, save_state
from stream.weight_demo import weight_sample_path

ROOT = Path(__file__).resolve().parents[1]
REFS = tuple(SAMPLE_REFS.split(","))
LOOKAHEAD = {"points": 18, "weights": 10}  # 0.3 s at 60 and 30 fps
ENV = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


@pytest.fixture(scope="module")
def takes() -> dict[str, Take]:
    return {"points": read_take(sample_path()), "weights": read_take(weight_sample_path())}


@pytest.fixture(scope="module")
def models(takes) -> dict[tuple[str, str], Model]:
    out = {}
    for method in ("paper", "refined"):
        settings = dataclasses.replace(Settings(), method=method)
        out["points", method] = learn(takes["points"], settings, stabilize=REFS)
        out["weights", method] = learn(takes["weights"], settings)
    # A causal filter's state (its low-passed speed) goes with the rest.
    euro = Settings(filter=FilterSpec("oneeuro"))
    out["points", "oneeuro"] = learn(takes["points"], euro, stabilize=REFS)
    out["weights", "oneeuro"] = learn(takes["weights"], euro)
    return out


def plans_of(events) -> list[tuple]:
    return [(e.frame, e.plan.window.start, e.plan.winner) for e in events]


def same_files(a: Path, b: Path) -> bool:
    """Two state files hold the same JSON and the same arrays."""
    with np.load(a, allow_pickle=False) as fa, np.load(b, allow_pickle=False) as fb:
        if sorted(fa.files) != sorted(fb.files) or str(fa["meta"]) != str(fb["meta"]):  # NaN != NaN: the texts
            return False
        arrays = [k for k in fa.files if k != "meta"]
        return all(fa[k].dtype == fb[k].dtype and np.array_equal(fa[k], fb[k], equal_nan=True) for k in arrays)


def frame_by_frame(model: Model, x: np.ndarray, lookahead: int, live: int):
    """A run one frame at a time: its output, its plans, and frames to cut at (frames pushed before the cut) by
    what is going on there."""
    p = Processor(model, lookahead, live=live)
    out, events, waiting, inside = [], [], [], []
    for k, frame in enumerate(x):
        out.append(p.push(frame))
        events += p.events
        queue = p.decider.pending if model.settings.method == "refined" else p.seg.undecided
        if queue:
            waiting.append(k + 1)
        # A window under way (its held pose or wind-up read), its first frame already out.
        if any(np.ceil(q.window.start) < p.emitted < q.window.end for q in p.plans):
            inside.append(k + 1)
    out.append(p.close())
    events += p.events
    decisions = [e.frame for e in events]
    assert decisions and waiting and inside
    t, lk = len(x), lookahead
    first = decisions[0] + lk  # input frame decisions[0] + L makes the decision for output decisions[0]
    cuts = {
        "start": 0,
        "inside the first L": lk // 2,
        "at the first frame out": lk,
        "before a decision": first,
        "after a decision": first + 1,
        "a segment waiting": waiting[len(waiting) // 2],
        "inside a window": inside[0],
        "deep inside a window": inside[len(inside) // 2],
        "one frame before the end": t - 1,
        "the end": t,
    }
    return np.concatenate(out), plans_of(events), cuts


# The quick loop keeps one case of the matrix (weights, paper, no live additions); the whole matrix is slow.
@pytest.mark.parametrize(
    ("kind", "method", "live"),
    [
        pytest.param(
            kind, method, live, marks=() if (kind, method, live) == ("weights", "paper", 0) else pytest.mark.slow
        )
        for kind in ("points", "weights")
        for method in ("paper", "refined")
        for live in (0, 3)
    ]
    + [pytest.param("weights", "oneeuro", 3), pytest.param("points", "oneeuro", 0, marks=pytest.mark.slow)],
)
def test_a_stream_cut_anywhere_and_resumed_from_its_saved_state_is_the_uncut_stream(
    takes, models, kind, method, live, tmp_path
):
    model, x, lk = models[kind, method], takes[kind].positions, LOOKAHEAD[kind]
    ref, ref_plans, cuts = frame_by_frame(model, x, lk, live)
    rng = np.random.default_rng(7)
    p, before, events, pushed = Processor(model, lk, live=live), [], [], 0
    for where, k in sorted(cuts.items(), key=lambda c: c[1]):
        while pushed < k:  # chunks of any size (scipy's zi test): the end equals the frame-by-frame run
            size = min(k - pushed, int(rng.integers(0, 60)))
            before.append(p.push(x[pushed : pushed + size]))
            events += p.events
            pushed += size
        path = tmp_path / f"{k}.state"
        save_state(path, p.state())
        state = load_state(path)
        assert state.received == k and state.emitted == max(0, k - lk)
        q = Processor(model, lk, live=live, state=state)
        again = tmp_path / f"{k}.again"
        save_state(again, q.state())
        assert same_files(path, again), f"{where}: the state does not survive a save and a load"
        rest = [q.push(x[k:])]
        rest_events = list(q.events)
        rest.append(q.close())
        rest_events += q.events
        out = np.concatenate(before + rest)
        assert np.array_equal(out, ref), (
            f"cut at {k} ({where}): differs from frame {np.argmax((out != ref).any(axis=(1, 2)))}"
        )
        assert plans_of(events + rest_events) == ref_plans, f"cut at {k} ({where})"
    # Taking states changed nothing: the processor they came from, pushed in chunks, is the frame-by-frame run (and
    # the cut at 0 pushed the whole take in one call).
    assert pushed == len(x)
    assert np.array_equal(np.concatenate([*before, p.close()]), ref)
    assert plans_of(events + p.events) == ref_plans


def test_a_state_saved_before_reservations_named_their_participants_holds_every_point(takes, models, tmp_path):
    # Reservations were (onset, end) before a target held only its own points: such a state resumes with each of
    # them holding every component, as they did when it was saved.
    model, x, lk = models["weights", "refined"], takes["weights"].positions, LOOKAHEAD["weights"]
    p = Processor(model, lk)
    p.push(x[:600])
    state = p.state()
    assert state.decider.reserved and all(len(r) == 3 for r in state.decider.reserved)
    old = dataclasses.replace(state.decider, reserved=tuple((lo, hi) for lo, hi, _ in state.decider.reserved))
    q = Processor(model, lk, state=dataclasses.replace(state, decider=old))
    every = tuple(range(model.components))
    assert q.decider.planner.reserved == [(lo, hi, every) for lo, hi in old.reserved]
    path = tmp_path / "now.state"
    save_state(path, state)
    r = Processor(model, lk, state=load_state(path))
    assert r.decider.planner.reserved == [(lo, hi, tuple(parts)) for lo, hi, parts in state.decider.reserved]


@pytest.fixture(scope="module")
def model_files(models, tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("models")
    out = {}
    for kind in ("points", "weights"):
        out[kind] = folder / f"{kind}.npz"
        models[kind, "refined"].save(out[kind])
    return out


CUT_IN_A_CHILD = """
import sys
from offline import read_take
from offline.model import Model
from stream.processor import Processor
from stream.processor.state_file import save_state
model, take, k, lookahead, path = Model.load(sys.argv[1]), read_take(sys.argv[2]), *map(int, sys.argv[3:5]), sys.argv[5]
p = Processor(model, lookahead, live=3)
p.push(take.positions[:k])
save_state(path, p.state())
"""


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["points", "weights"])
def test_a_replay_resumed_in_a_new_process_is_the_uncut_replay(takes, model_files, kind, tmp_path):
    path = {"points": sample_path(), "weights": weight_sample_path()}[kind]
    model, take, lk = Model.load(model_files[kind]), takes[kind], LOOKAHEAD[kind]
    p = Processor(model, lk, live=3)
    ref = np.concatenate([p.push(take.positions), p.close()])
    k, state, again, out = 301, tmp_path / "cut.state", tmp_path / "end.state", tmp_path / "rest.npz"
    child = [sys.executable, "-c", CUT_IN_A_CHILD, str(model_files[kind]), str(path), str(k), str(lk), str(state)]
    subprocess.run(child, check=True, env=ENV, cwd=ROOT, timeout=120)
    # A new process goes on from the frame after the state's last input frame; --lookahead and --live are the
    # state's, and --state writes the state before the flush at the end.
    run = ["run", "--model", str(model_files[kind]), "--replay", str(path), "--resume", str(state)]
    done = subprocess.run(
        [sys.executable, "-m", "stream", *run, "--out", str(out), "--state", str(again), "-q"],
        env=ENV,
        cwd=ROOT,
        timeout=120,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    with np.load(out, allow_pickle=False) as rec:
        got = rec["positions"] if kind == "points" else rec["weights"]
        index = rec["index"]
    assert np.array_equal(index, np.arange(k - lk, take.frames))
    want = ref[k - lk :] if kind == "points" else ref[k - lk :, :, 0]
    assert np.array_equal(got, want)
    end = load_state(again)
    assert (end.received, end.emitted, end.live, end.lookahead) == (take.frames, take.frames - lk, 3, lk)


def test_states_for_another_model_lookahead_or_bank_are_refused_in_one_line(takes, models):
    x = takes["points"].positions
    model = models["points", "refined"]
    p = Processor(model, 18, live=3)
    p.push(x[:300])
    state = p.state()
    other = learn(Take(x[:600], takes["points"].fps, names=takes["points"].names), stabilize=REFS)
    refused = {
        "the state is for the refined method, the model runs the paper method": (models["points", "paper"], 18, 3),
        "the state was made for another model": (other, 18, 3),
        "the state is for a lookahead of 18 frames, not 20": (model, 20, 3),
        "the state keeps 3 live expressions per component and sign, not 0": (model, 18, 0),
        "the state was made for another model (fingerprint": (models["weights", "refined"], 10, 3),
    }
    for message, (m, lk, live) in refused.items():
        with pytest.raises(ValueError) as exc:
            Processor(m, lk, live=live, state=state)
        assert str(exc.value).startswith(message) and "\n" not in str(exc.value)
    # A closed stream's state resumes closed.
    p.close()
    q = Processor(model, 18, live=3, state=p.state())
    assert q.closed and q.close().shape == (0, model.points, 3)
    with pytest.raises(RuntimeError):
        q.push(x[300])


def test_damaged_state_files_are_refused_in_one_line_naming_the_file(takes, models, model_files, tmp_path, capsys):
    from stream.cli import main

    p = Processor(models["points", "refined"], 18, live=3)
    p.push(takes["points"].positions[:300])
    good = tmp_path / "good.state"
    save_state(good, p.state())
    data = good.read_bytes()
    meta = json.loads(str(np.load(good, allow_pickle=False)["meta"]))
    key, (dtype, shape) = next(iter(meta["arrays"].items()))
    lying = tmp_path / "lying.state"
    with np.load(good, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files if k != "meta"}
    meta["arrays"][key] = [dtype, [shape[0] + 1, *shape[1:]]]
    with open(lying, "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
    deep = tmp_path / "deep.state"  # json.loads raised RecursionError on it
    with open(deep, "wb") as fh:
        text = json.dumps(meta)[:-1] + ', "deep": ' + "[" * 100_000 + "]" * 100_000 + "}"
        np.savez(fh, meta=np.array(text), **arrays)
    middle = data.index(b"intake.raw.data.npy") + 200  # inside the raw ring's bytes
    files = {
        "truncated": (data[: len(data) // 2], "not a state file (a damaged or truncated zip file"),
        "flipped": (data[:middle] + bytes([data[middle] ^ 0xFF]) + data[middle + 1 :], "damaged state file"),
        "empty": (b"", "not a state file (not a zip file)"),
        "a model": (model_files["points"].read_bytes(), "not a state file (format 'facial-anticipation-model')"),
    }
    for name, (content, message) in files.items():
        path = tmp_path / f"{name}.state"
        path.write_bytes(content)
        with pytest.raises(TakeError) as exc:
            load_state(path)
        assert str(exc.value).startswith(f"{path}: {message}") and "\n" not in str(exc.value), str(exc.value)
    with pytest.raises(TakeError, match=r"lying.state: damaged state file \(intake"):
        load_state(lying)
    with pytest.raises(TakeError, match=r"deep.state: damaged state file \(its metadata is JSON nested 100001 levels"):
        load_state(deep)
    with pytest.raises(TakeError, match="no such state file"):
        load_state(tmp_path / "absent.state")
    # The command line says the same in one line, and refuses a state for another lookahead by the file's name.
    run = ["run", "--model", str(model_files["points"]), "--replay", str(sample_path())]
    for args, message in (
        (["--resume", str(tmp_path / "truncated.state")], "truncated.state: not a state file"),
        (["--resume", str(good), "--lookahead", "20"], "good.state: the state is for a lookahead of 18 frames, not 20"),
    ):
        capsys.readouterr()
        assert main([*run, *args]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err, err


def test_ring_state_is_a_value():
    ring = Ring(6, (2,), mirror=2)
    for t in range(9):
        ring.put(t, np.full(2, float(t)))
    state = ring.state()
    ring.put(9, np.full(2, 9.0))
    other = Ring(6, (2,), mirror=2)
    other.restore(state)
    assert other.count == 9 and np.array_equal(other.block(3, 9)[:, 0], np.arange(3.0, 9.0))
    with pytest.raises(ValueError, match=r"ring holds float64 \(8, 2\), expected float64 \(9, 2\)"):
        Ring(7, (2,), mirror=2).restore(state)


def wait_for(what, until, timeout: float, proc: subprocess.Popen | None = None):
    """Poll ``until()`` (a value or None) until it gives one, or fail after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        got = until()
        if got is not None:
            return got
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the run ended while waiting for {what}: {proc.stderr.read()}")
        if time.monotonic() > deadline:
            raise AssertionError(f"no {what} after {timeout} s")
        time.sleep(0.05)


def start_run(model: Path, *extra: str) -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "stream", "run", "--model", str(model), "--osc-in", "127.0.0.1:0", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        cwd=ROOT,
    )
    line = proc.stderr.readline()
    match = re.search(r"listening for /face/frame on 127\.0\.0\.1:(\d+)", line)
    assert match, line + proc.stderr.read()
    return proc, int(match.group(1))


@pytest.mark.slow
def test_a_show_killed_with_sigkill_resumes_from_its_last_state_as_the_uncut_show(takes, model_files, tmp_path):
    take, lk, k, total = takes["points"], 18, 290, 480
    x = take.positions[:total].astype("<f4").astype(np.float64)  # what the wire carries
    model = Model.load(model_files["points"])
    p = Processor(model, lk, live=3)
    ref = np.concatenate([p.push(x), p.close()])
    state, rec = tmp_path / "show.state", tmp_path / "rec.npz"

    def state_of(received: int):
        if not state.exists():
            return None
        s = load_state(state)  # written atomically: always a whole state
        return s if s.received == received else None

    show, port = start_run(
        model_files["points"], "--lookahead", str(lk), "--live", "3", "--state", str(state), "--state-every", "0.2"
    )
    try:
        send_take(x[:k], 120.0, ("127.0.0.1", port), realtime=True, end=False)
        saved = wait_for(f"a state of {k} frames", lambda: state_of(k), 60.0, show)
        assert saved.emitted == k - lk and sum(len(q) for _, q in saved.pool.queues) > 0  # the live bank
        show.send_signal(signal.SIGKILL)
        assert show.wait(timeout=30) == -signal.SIGKILL
    finally:
        if show.poll() is None:
            show.kill()
        show.stderr.close()
        show.stdout.close()
    # The sender goes on from where it was; the show starts again from the state (its lookahead and --live).
    again, port = start_run(model_files["points"], "--resume", str(state), "--out", str(rec))
    try:
        send_take(x[k:], 120.0, ("127.0.0.1", port), realtime=True, first_index=k)
        assert again.wait(timeout=60) == 0, again.stderr.read()
    finally:
        if again.poll() is None:
            again.kill()
        err = again.stderr.read()
        again.stderr.close()
        again.stdout.close()
    assert "resuming after input frame 289" in err, err
    with np.load(rec, allow_pickle=False) as r:
        index, positions = r["index"], r["positions"]
    assert np.array_equal(index, np.arange(k - lk, total))
    assert np.array_equal(positions, ref[k - lk :])
