"""The live monitor (``--monitor``): what its endpoint serves against frames pushed through a processor, a browser
that stops reading or goes away, bad addresses, the drops of a live input, and the page in a real Chromium.

Expected curves are computed apart from the monitor and the processor's graph code: the input's from offline's
filtered take, the output's from the frames that left, each projected on the model's axes here by hand (the mean
over a component's points of ``u_n . (x_n - x0_n)``).
"""

from __future__ import annotations

import array
import fcntl
import http.client
import json
import logging
import os
import re
import selectors
import shutil
import signal
import socket
import struct
import subprocess
import sys
import termios
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from offline import anticipate, learn, read_take
from offline.filtering import FilterSpec
from offline.options import sample_path
from stream.cli import main
from stream.driver import Driver
from stream.monitor import decode_rows, open_monitor
from stream.monitor.recorder import COLUMNS, Recorder
from stream.monitor.server import IDLE_S, MAX_CONNECTIONS, MIN_INTERVAL_S
from stream.net import parse_address
from stream.report import Recorder as Recording
from tests.waits import Waits

ROOT = Path(__file__).resolve().parents[1]
LOOKAHEAD = 6  # the show's default at 60 fps
WAIT_S = 60.0  # the ceiling of a wait on an event: what a loaded machine may take, never a pace
CHROMIUM = Path("/usr/bin/chromium")
EPS = np.finfo(np.float64).eps


def graphs_by_hand(model, x: np.ndarray) -> np.ndarray:
    """``G`` (T, C) of frames ``x`` (T, N, 3): per point ``u_n . (x_n - x0_n)``, averaged over each component."""
    proj = np.einsum("tnk,nk->tn", x - model.x0, model.axis)
    members = model.label >= 0
    sizes = np.bincount(model.label[members], minlength=model.components)
    out = np.zeros((x.shape[0], model.components))
    for c in range(model.components):
        out[:, c] = proj[:, model.label == c].sum(axis=1) / sizes[c]
    return out


def tolerance(model, x: np.ndarray) -> float:
    """Rounding of a float64 projection summed over at most N points of size ``|x|``, with room for the order."""
    return 16.0 * model.points * EPS * float(np.abs(x).max() + np.abs(model.x0).max())


def shown_plans(plans: list[dict]) -> np.ndarray:
    """The page's plans as rows: component, start, wind-up end, end, peak, aborted at (NaN: not aborted)."""
    keys = ("component", "start", "wind_end", "end", "peak", "aborted")
    return np.array([[np.nan if p[key] is None else p[key] for key in keys] for p in plans], dtype=np.float64)


def offline_plans(plans) -> np.ndarray:
    """Offline's plans as `shown_plans` has them: the window's onset, ``a``, last frame and ``t_p``."""
    return np.array(
        [
            [p.trigger.expression.component, p.window.onset, p.window.anticipation_end, p.window.last, p.window.peak,
             np.nan if p.aborted is None else p.aborted]
            for p in plans
        ],
        dtype=np.float64,
    )  # fmt: skip


def get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=WAIT_S) as answer:
        assert answer.headers["Content-Type"] == "application/json"
        return json.loads(answer.read())


@pytest.fixture(scope="module")
def sample():
    take = read_take(sample_path())
    return take, learn(take, filter=FilterSpec("oneeuro"))  # a live model, as `stream calibrate` makes it


@pytest.fixture(scope="module")
def model_file(sample, tmp_path_factory):
    path = tmp_path_factory.mktemp("monitor") / "model.npz"
    sample[1].save(path)
    return path


def test_the_endpoint_serves_the_frames_that_left_their_inputs_and_the_plans(sample):
    take, model = sample
    server = open_monitor(("127.0.0.1", 0), model, LOOKAHEAD)
    recording = Recording()
    try:
        driver = Driver(model, LOOKAHEAD, [recording], monitor=server.recorder)
        for j in range(take.frames):
            driver.push(j, j / take.fps, take.positions[j])
        driver.close()
        snap = get(server.url + "data?since=0")
        rows = decode_rows(snap)
        late = get(server.url + f"data?since={take.frames - 5}")
        later = get(server.url + f"data?since={take.frames + 3}")
        with urllib.request.urlopen(server.url, timeout=WAIT_S) as answer:
            html = answer.read().decode()
        for bad, status in (("data?since=x", 400), ("nothing", 404)):
            with pytest.raises(urllib.error.HTTPError) as info:
                urllib.request.urlopen(server.url + bad, timeout=WAIT_S)
            assert info.value.code == status
    finally:
        server.close()
    meta = snap["meta"]
    c = model.components
    assert (meta["fps"], meta["lookahead"], meta["components"]) == (take.fps, LOOKAHEAD, c)
    assert meta["lookahead_ms"] == pytest.approx(1000.0 * LOOKAHEAD / take.fps, rel=1e-12)
    assert len(meta["labels"]) == c and meta["labels"][0].startswith("0: ")
    # The last ten seconds that left, in order: output frame k is input k of a replay, at k / fps.
    assert snap["count"] == take.frames and snap["n"] == len(rows) == take.frames - snap["first"]
    assert len(rows) >= 10 * take.fps - 1 and rows.shape[1] == len(COLUMNS) + 2 * c
    k = np.arange(snap["first"], take.frames)
    np.testing.assert_array_equal(rows[:, 0], k)
    np.testing.assert_array_equal(rows[:, 1], k)
    np.testing.assert_allclose(rows[:, 2], k / take.fps, rtol=1e-15)
    # The input curve: offline's filtered take at the same frames; the output's: the frames that left.
    offline = anticipate(take, model, horizon=LOOKAHEAD)
    x_f = offline.analysis.x_f
    np.testing.assert_allclose(rows[:, 4 : 4 + c], graphs_by_hand(model, x_f[k]), rtol=0, atol=tolerance(model, x_f))
    out = np.array(recording.positions)
    np.testing.assert_allclose(out, offline.positions, rtol=0, atol=1e-9 * np.ptp(offline.positions))
    np.testing.assert_allclose(rows[:, 4 + c :], graphs_by_hand(model, out[k]), rtol=0, atol=tolerance(model, out))
    moved = np.abs(rows[:, 4 + c :] - rows[:, 4 : 4 + c]).max()
    assert moved > 1e3 * tolerance(model, out), "no anticipation on screen: the two curves were not told apart"
    # Every push timed, the flush too.
    assert (rows[:, 3] > 0).all() and snap["pushes"] == take.frames + 1
    # Each plan whose window reaches the rows held, as offline makes it at the same horizon.
    expected = [p for p in offline.plans if p.window.last >= snap["first"]]
    assert expected, "no plan on screen"
    np.testing.assert_allclose(shown_plans(snap["plans"]), offline_plans(expected), rtol=0, atol=1e-9)
    assert all(p["decided"] <= p["start"] + LOOKAHEAD for p in snap["plans"])
    assert snap["dropped"] == {} and snap["ended"] is False
    # Asked from a row on, only the rows from there; past the last, none.
    assert late["first"] == take.frames - 5 and late["n"] == 5
    np.testing.assert_array_equal(decode_rows(late), rows[-5:])
    assert later["n"] == 0 and later["count"] == take.frames
    # One page, nothing fetched from elsewhere.
    assert "<canvas" in html and "://" not in html and "src=" not in html


def test_an_aborted_wind_up_is_marked_where_offline_aborts_it(shared_data):
    from offline.settings import Refinements
    from tests.test_stream import FACE_REFS

    take = read_take(shared_data / "animface" / "AnimFace_Eyebrows.npz")
    # Predicting at a margin of 0.8 at 8 frames, a wind-up is aborted (as in tests/test_predicted_rises.py).
    aborting, margin = 8, 0.8
    model = learn(take, stabilize=FACE_REFS, filter=FilterSpec("oneeuro"), refined=Refinements(predict_margin=margin))
    recorder = Recorder(model.components, model.fps, aborting, [str(c) for c in range(model.components)], seconds=20.0)
    driver = Driver(model, aborting, [], monitor=recorder)
    for j in range(take.frames):
        driver.push(j, j / take.fps, take.positions[j])
    driver.close()
    snap = recorder.snapshot()
    offline = anticipate(take, model, horizon=aborting)
    aborted = [p for p in offline.plans if p.aborted is not None]
    assert aborted
    np.testing.assert_allclose(shown_plans(snap["plans"]), offline_plans(offline.plans), rtol=0, atol=1e-9)
    rows = decode_rows(snap)
    np.testing.assert_allclose(
        rows[:, 4 : 4 + model.components],
        graphs_by_hand(model, offline.analysis.x_f),
        rtol=0,
        atol=tolerance(model, offline.analysis.x_f),
    )


def test_a_new_take_goes_on_after_the_last_on_the_time_axis(sample):
    take, model = sample
    recorder = Recorder(model.components, model.fps, LOOKAHEAD, [str(c) for c in range(model.components)])
    for _ in range(2):  # a sender that started again: a fresh driver, the same monitor
        driver = Driver(model, LOOKAHEAD, [], monitor=recorder)
        for j in range(100):
            driver.push(j, j / take.fps, take.positions[j])
        driver.close()
    rows = decode_rows(recorder.snapshot())
    np.testing.assert_array_equal(rows[:, 0], np.arange(200))
    np.testing.assert_array_equal(rows[:, 1], np.tile(np.arange(100), 2))


def queued(sock: socket.socket) -> int:
    """Bytes waiting unread in a socket's receive queue (FIONREAD)."""
    count = array.array("i", [0])
    fcntl.ioctl(sock, termios.FIONREAD, count)
    return count[0]


def asleep_on_a_socket(tid: int) -> bool:
    """Whether a thread sleeps in the kernel outside a futex (a socket's wait, not the interpreter's lock), or
    has ended (Linux's /proc)."""
    try:
        stat = Path(f"/proc/self/task/{tid}/stat").read_text()
        where = Path(f"/proc/self/task/{tid}/wchan").read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] in "SD" and "futex" not in where


def test_a_browser_that_stalls_stops_reading_or_vanishes_costs_the_processor_nothing(sample):
    if not Path("/proc/self/task").is_dir():
        pytest.skip("telling a thread asleep on a socket from one waiting for the interpreter needs Linux's /proc")
    take, model = sample
    before = set(threading.enumerate())
    server = open_monitor(("127.0.0.1", 0), model, LOOKAHEAD)
    address = ("127.0.0.1", server.port)
    request = b"GET /data?since=0 HTTP/1.1\r\nHost: monitor\r\n\r\n"
    clients = []
    try:
        driver = Driver(model, LOOKAHEAD, [], monitor=server.recorder)
        for j in range(300):
            driver.push(j, j / take.fps, take.positions[j])
        stalled = socket.create_connection(address)  # a request never finished
        stalled.sendall(request[:30])
        idle = http.client.HTTPConnection(*address, timeout=WAIT_S)  # a page that read once and went quiet
        idle.request("GET", "/data?since=0")
        assert idle.getresponse().read()
        stopped = socket.socket()  # a page that stopped reading its answers
        stopped.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stopped.connect(address)
        stopped.sendall(request * 60)  # 60 windows of 294 rows: more than the socket buffers hold
        assert stopped.recv(64).startswith(b"HTTP/1.1 200")
        vanished = socket.create_connection(address)  # a page closed mid-request, reset
        vanished.sendall(request)
        vanished.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        vanished.close()
        clients += [stalled, idle, stopped]
        # Served in order: by this answer every connection before is accepted.
        assert get(server.url + f"data?since={299 - LOOKAHEAD}")["n"] == 1
        threads = [t for t in set(threading.enumerate()) - before if t.native_id is not None]
        assert len(threads) >= 4  # the server's and at least the stalled, idle and stopped connections'
        # Wait until the page that stopped reading holds all it can (its queue the same twice) and the monitor's
        # threads are all asleep on their sockets, none waiting for the interpreter.
        # Its answers are paced (one every MIN_INTERVAL_S), so it has settled once no answer went out for three of
        # those.
        deadline = time.monotonic() + WAIT_S
        pause = threading.Event()
        last = (-1, -1)
        while (held := (queued(stopped), server.httpd.answered)) != last or not all(
            asleep_on_a_socket(t.native_id) for t in threads if t.native_id is not None
        ):
            assert time.monotonic() < deadline, "the monitor's threads did not settle"
            last = held
            pause.wait(3 * MIN_INTERVAL_S)
        with Waits() as waits:
            for j in range(300, take.frames):
                driver.push(j, j / take.fps, take.positions[j])
        assert waits.count == 0, "the processor's thread waited while the browsers stalled"
        assert driver.emitted == take.frames - LOOKAHEAD
        fresh = get(server.url + f"data?since={take.frames - LOOKAHEAD - 1}")
        assert fresh["n"] == 1 and decode_rows(fresh)[0, 1] == take.frames - LOOKAHEAD - 1
    finally:
        start = time.monotonic()
        server.close()
        closed_in = time.monotonic() - start
        for client in clients:
            client.close()
    assert closed_in < IDLE_S / 2, "the run's end waited for a stalled browser"


def test_browsers_that_poll_as_fast_as_they_can_share_one_snapshot_and_are_capped(sample):
    # Browsers share the interpreter with the processor: what they cost it is bounded by counts, not timed here.
    take, model = sample
    server = open_monitor(("127.0.0.1", 0), model, LOOKAHEAD)
    try:
        driver = Driver(model, LOOKAHEAD, [], monitor=server.recorder)
        for j in range(300):
            driver.push(j, j / take.fps, take.positions[j])
        host, port = "127.0.0.1", server.port
        conns = [http.client.HTTPConnection(host, port, timeout=WAIT_S) for _ in range(MAX_CONNECTIONS)]
        for conn in conns:
            conn.connect()
        # One more is answered 503 and closed, before it asks anything.
        with socket.create_connection((host, port), timeout=WAIT_S) as extra:
            extra.settimeout(WAIT_S)
            answer = b""
            while chunk := extra.recv(4096):
                answer += chunk
        assert answer.startswith(b"HTTP/1.1 503"), answer
        asked = [0] * len(conns)
        stop = threading.Event()

        def poll(n: int) -> None:  # each asks for the whole window, back to back
            while not stop.is_set():
                conns[n].request("GET", "/data?since=0")
                body = conns[n].getresponse().read()
                assert json.loads(body)["count"] == driver.emitted
                asked[n] += 1

        builds = server.httpd.builds
        threads = [threading.Thread(target=poll, args=(n,)) for n in range(len(conns))]
        started = time.monotonic()
        for t in threads:
            t.start()
        time.sleep(1.0)  # how long the flood lasts; the assertions count, they do not time
        stop.set()
        for t in threads:
            t.join(WAIT_S)
        elapsed = time.monotonic() - started
        built = server.httpd.builds - builds
        # Each connection is paced to a request every MIN_INTERVAL_S, and one snapshot serves them all in that time.
        assert max(asked) <= elapsed / MIN_INTERVAL_S + 2, asked
        assert built <= elapsed / MIN_INTERVAL_S + 2 < sum(asked), (built, asked)
        for conn in conns:
            conn.close()
    finally:
        server.close()


def test_a_port_in_use_a_bad_host_or_port_is_one_line_before_the_run(sample, model_file, tmp_path, capsys):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    out = tmp_path / "out.npz"
    base = ["run", "--model", str(model_file), "--replay", str(sample_path()), "--out", str(out), "--quiet"]
    try:
        for given, says in (
            (
                f"127.0.0.1:{port}",
                f"--monitor 127.0.0.1:{port}: cannot serve the monitor there: Address already in use",
            ),
            ("no-such-host.invalid:8000", "--monitor no-such-host.invalid:8000: cannot serve the monitor there: "),
            ("192.0.2.1:8000", "--monitor 192.0.2.1:8000: cannot serve the monitor there: "),  # not this machine's
            ("127.0.0.1:70000", "--monitor 127.0.0.1:70000: port must be 0..65535, got 70000"),
            ("here", "--monitor here: expected HOST:PORT or PORT, got 'here'"),
        ):
            assert main([*base, "--monitor", given]) == 2
            err = capsys.readouterr().err
            assert err.startswith(f"python -m stream: error: {says}") and err.count("\n") == 1, err
            assert not out.exists(), "the run started"
    finally:
        busy.close()


def test_a_non_loopback_host_is_served_only_when_given_and_said(sample, caplog):
    take, model = sample
    caplog.set_level(logging.INFO, logger="stream")
    local = open_monitor(parse_address("0"), model, LOOKAHEAD)  # --monitor 0: a port alone is loopback's
    anywhere = open_monitor(parse_address("0.0.0.0:0"), model, LOOKAHEAD)
    try:
        assert local.loopback and local.httpd.server_address[0] == "127.0.0.1"
        assert not anywhere.loopback and anywhere.httpd.server_address[0] == "0.0.0.0"
    finally:
        local.close()
        anywhere.close()
    said = [r.getMessage() for r in caplog.records]
    assert f"monitor on http://127.0.0.1:{local.port}/ (open it in a browser)" in said
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warned == [f"the monitor is open to the network at http://0.0.0.0:{anywhere.port}/: anyone who reaches "
                      "this machine can read it"]  # fmt: skip


def start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "stream", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        cwd=ROOT,
    )


def read_until(proc: subprocess.Popen, pattern: str) -> tuple[re.Match, str]:
    """Read the process's stderr until a line matches ``pattern`` (within `WAIT_S`)."""
    seen = ""
    deadline = time.monotonic() + WAIT_S
    with selectors.DefaultSelector() as selector:
        selector.register(proc.stderr, selectors.EVENT_READ)
        while True:
            left = deadline - time.monotonic()
            assert left > 0 and proc.poll() is None, f"no line like {pattern!r}: {seen}"
            if selector.select(left):
                line = proc.stderr.readline()
                seen += line
                found = re.search(pattern, line)
                if found:
                    return found, seen


def osc_string(text: bytes) -> bytes:
    """An OSC string: NUL-terminated, padded to 4 bytes (the OSC 1.0 layout, written out by hand)."""
    b = text + b"\0"
    return b + b"\0" * (-len(b) % 4)


def bundle(*elements: bytes) -> bytes:
    return b"#bundle\0" + struct.pack(">Q", 1) + b"".join(struct.pack(">i", len(e)) + e for e in elements)


@pytest.mark.slow
def test_a_live_inputs_drops_by_reason_are_on_the_page_with_its_frames(sample, model_file):
    from stream.osc.wire import FRAME_IN, encode_frame

    take, model = sample
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    proc = start(["run", "--model", str(model_file), "--osc-in", str(port), "--monitor", "127.0.0.1:0", "--idle", "20"])
    frames = 60
    junk = {
        "unknown_address": bundle(osc_string(b"/face/*") + osc_string(b",")),  # a pattern is never expanded
        "unparsable": b"#bundle\0" + struct.pack(">Q", 1) + struct.pack(">i", -4) + b"\0" * 8,  # an element of -4
    }
    try:
        url = read_until(proc, r"monitor on (http://\S+)")[0].group(1)
        read_until(proc, "listening")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            for k in range(frames):
                for dgram in encode_frame(FRAME_IN, k, k / take.fps, take.positions[k]):
                    sender.sendto(dgram, ("127.0.0.1", port))
                if k >= 20 and k % 10 == 0:
                    sender.sendto(junk["unknown_address"], ("127.0.0.1", port))
                    if k % 20 == 0:
                        sender.sendto(junk["unparsable"], ("127.0.0.1", port))
            # Every frame is in once output frame frames - L - 1 is on the page (one sender, one socket, in order).
            deadline = time.monotonic() + WAIT_S
            pause = threading.Event()
            while (snap := get(url + "data?since=0"))["count"] < frames - LOOKAHEAD:
                assert time.monotonic() < deadline, snap["count"]
                pause.wait(0.05)
            sender.sendto(bundle(osc_string(b"/face/end") + osc_string(b",")), ("127.0.0.1", port))
        assert proc.wait(timeout=WAIT_S) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert snap["dropped"] == {"unknown_address": 4, "unparsable": 2}, snap["dropped"]
    rows = decode_rows(snap)
    np.testing.assert_array_equal(rows[:, 1], np.arange(frames - LOOKAHEAD))
    # float32 on the wire: the input curve of the frames as they came.
    sent = take.positions[:frames].astype("<f4").astype(np.float64)
    x_f = anticipate(take.__class__(sent, take.fps, names=take.names), model, horizon=LOOKAHEAD).analysis.x_f
    c = model.components
    np.testing.assert_allclose(
        rows[:, 4 : 4 + c], graphs_by_hand(model, x_f[: frames - LOOKAHEAD]), rtol=0, atol=tolerance(model, x_f)
    )


def browser_or_skip():
    """Playwright's sync API and the system's Chromium; skipped where either is absent, failed in CI."""
    why = None
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        why = "playwright is not installed (pip install playwright; the browser is the system's Chromium)"
    if why is None and not (CHROMIUM.exists() or shutil.which("chromium")):
        why = f"no Chromium at {CHROMIUM} (Debian's package chromium)"
    if why is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"the monitor's browser test cannot run in CI: {why}")
        pytest.skip(why)
    return sync_playwright


@pytest.mark.slow
def test_the_page_in_chromium_draws_the_frames_sent_ten_times_a_second(sample, model_file, tmp_path):
    sync_playwright = browser_or_skip()
    take, model = sample
    shown = int(9.5 * take.fps)  # the screenshot 9.5 s in: four plans on screen
    proc = start(["run", "--model", str(model_file), "--replay", str(sample_path()), "--realtime"]
                 + ["--monitor", "127.0.0.1:0"])  # fmt: skip
    try:
        url = read_until(proc, r"monitor on (http://127\.0\.0\.1:\d+/)")[0].group(1)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
            try:
                page = browser.new_page(viewport={"width": 1100, "height": 960})
                page.goto(url)
                page.wait_for_function("window.monitorData.updates >= 3", timeout=1000 * WAIT_S)
                # Updates over two seconds of the page's own clock.
                rate = page.evaluate(
                    """() => new Promise(done => {
                        const u0 = monitorData.updates, t0 = performance.now();
                        setTimeout(() => done((monitorData.updates - u0) * 1000 / (performance.now() - t0)), 2000);
                    })"""
                )
                page.wait_for_function(
                    f"monitorData.x.length && monitorData.x[monitorData.x.length - 1] >= {shown}",
                    timeout=1000 * WAIT_S,
                )
                data = page.evaluate(
                    "({x: monitorData.x, index: monitorData.index, input: monitorData.input, "
                    "output: monitorData.output, push: monitorData.push, pushUs: monitorData.pushUs, "
                    "plans: monitorData.plans, meta: monitorData.meta})"
                )
                page.screenshot(path=str(tmp_path / "monitor.png"))
            finally:
                browser.close()
        # A copy in 64 colours, the picture the README shows (under 150 KB): kept beside the screenshot, and
        # written over docs/images/monitor.png only when asked (SAVE_DOCS_IMAGES=1), so a run leaves the tree clean.
        with Image.open(tmp_path / "monitor.png") as shot:
            small = shot.convert("RGB").quantize(64)
            small.save(tmp_path / "monitor_64.png", optimize=True)
            if os.environ.get("SAVE_DOCS_IMAGES") == "1":
                small.save(ROOT / "docs" / "images" / "monitor.png", optimize=True)
        proc.send_signal(signal.SIGINT)  # the page has what it needs: the run flushes and ends
        assert proc.wait(timeout=WAIT_S) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rate >= 10, f"the page updated {rate:.1f} times a second"
    # What the page drew: the frames that left, in order, each component's input and output curve.
    x = np.array(data["x"])
    assert x[-1] >= shown and len(x) >= 2 * take.fps
    np.testing.assert_array_equal(x, np.arange(x[0], x[0] + len(x)))
    np.testing.assert_array_equal(data["index"], x)
    k = x.astype(int)
    offline = anticipate(take, model, horizon=LOOKAHEAD)
    c = model.components
    assert data["meta"]["components"] == c and data["meta"]["lookahead"] == LOOKAHEAD
    g_in, g_out = np.array(data["input"]).T, np.array(data["output"]).T
    x_f = offline.analysis.x_f
    np.testing.assert_allclose(g_in, graphs_by_hand(model, x_f[k]), rtol=0, atol=tolerance(model, x_f))
    out = offline.positions
    np.testing.assert_allclose(
        g_out, graphs_by_hand(model, out[k]), rtol=0, atol=tolerance(model, out) + 1e-9 * np.ptp(out)
    )
    # Each push timed; the page's p50 and max are of the rows it holds (nearest rank).
    push = np.sort(data["push"])
    assert push[0] > 0 and data["pushUs"]["max"] == push[-1]
    assert data["pushUs"]["p50"] == push[int(np.floor(0.5 * (len(push) - 1) + 0.5))]  # JavaScript rounds half up
    starts = {(p.trigger.expression.component, p.window.onset) for p in offline.plans}
    assert data["plans"] and {(p["component"], p["start"]) for p in data["plans"]} <= starts
