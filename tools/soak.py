"""Soak: an hour of a real take through ``python -m stream run --osc-in ... --osc-out ...`` (issue 9).

The take is the bundled sample (``offline/data/animface_cheeks_sample.npz``, 720 frames x 41 markers) tiled
forth and back (``0 1 ... 719 718 ... 1 0 1 ...``, so the motion stays continuous) to ``--frames`` (216,000 by
default: an hour at 60 fps); ``--points N`` adds synthetic markers, each a fixed blend of two neighbouring real
ones, for a larger face. The model is learned from the untiled take by ``python -m stream calibrate ...
--stabilize ForeHead_M,ForeHead_L,ForeHead_R,NoseTop``. This script is the sender: it starts the processor as a
subprocess listening on 127.0.0.1, sends each frame as ``/face/frame`` bundles (``stream.osc.wire.encode_frame``)
at ``--fps`` or, with ``--fast``, as fast as the processor keeps up (at most ``--window`` frames in flight), then
``/face/end``, and decodes the ``/anticipation/frame`` bundles that come back (python-osc). Measured:

- the processor's resident memory (``VmRSS`` in ``/proc/PID/status``) before the first frame and after every
  ``--every`` frames sent; the goal is flat within 1 MB from the first checkpoint on;
- latency: output frame ``k`` is released by input ``k + L`` (README, "Live"), so it is the wall time from
  sending input ``k + L``'s last datagram to receiving output ``k``'s last one (the last ``L`` frames, flushed
  by ``/face/end``, are not counted). With ``--fast`` it includes waiting behind the frames in flight
  (``--window 1``: none);
- frames lost: every input frame's output must come back, once, in order, counted by index (goal: 0).

``--inprocess`` measures the processor alone, in this process: ``stream.processor.Processor(model, L)`` pushed
the same frames one at a time, with ``VmRSS``, glibc's heap (``mallinfo2``), optionally tracemalloc's traced
memory and its largest growth between checkpoints (``--trace``), ``gc.freeze()`` (``--gc-freeze``) or
``malloc_trim(0)`` at each checkpoint (``--trim``), and ``--stage driver`` to push through
``stream.driver.Driver`` (what ``serve`` runs) instead. Its per-push timings go into an array filled before the
first checkpoint: left to fault in as it is written (``--lazy-timings``, as an ``np.empty`` array does), that
array alone makes RSS creep 8 bytes a frame (156 KiB every 20,000 frames) with the heap and traced memory flat.
``--env NAME=VALUE`` sets the processor subprocess's environment (``MALLOC_ARENA_MAX=2``, ...).

``--flood RATE`` sends, beside the paced take, ``RATE`` hostile datagrams a second from a process of its own:
every kind of ``tools.fuzz_osc.KINDS`` in turn (``tools.fuzz_flood``'s pool), from another socket or, with
``--flood-from sender``, from the sender's own. The processor's last ``/anticipation/stats`` says how many it
counted; with a flood from another socket every valid frame must still come back (0 lost) and RSS stay flat.

Run from the repository root (as a module: it imports ``tools.common``)::

    python -m tools.soak --fast --json soak.json
    python -m tools.soak --flood 20000 --json soak_flood.json
    python -m tools.soak --inprocess --trace --frames 60000
"""

from __future__ import annotations

import ctypes
import gc
import re
import select
import socket
import subprocess
import sys
import tempfile
import time
import tracemalloc
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from pythonosc.osc_packet import OscPacket, ParseError

from offline.options import SAMPLE_REFS, sample_path
from stream.osc.wire import FRAME_IN, FRAME_OUT, PLAN, STATS, encode_end, encode_frame
from tools.common import ROOT, add_common_arguments, child_env, parse_refs, tool_parser, write_json

LOOKAHEAD = 18  # the default at 60 fps (0.3 s)
RSS_FLAT_KB = 1024
LISTENING = re.compile(r"listening for \S+ on ([\d.]+):(\d+)")
STALL_S = 1.0  # --fast: no output for this long with the window full -> the frames in flight count as lost


# --- the take --------------------------------------------------------------------------------------------


def tile_index(k: int, n: int) -> int:
    """Frame of an ``n``-frame take shown at step ``k`` when it is played forth and back without repeating its
    end frames (``0 1 .. n-1 n-2 .. 1 0 1 ..``)."""
    period = 2 * n - 2
    m = k % period
    return m if m < n else period - m


def synthetic_face(positions: np.ndarray, names: list[str], points: int, seed: int = 0):
    """The take with ``points - N`` extra markers, each a fixed blend of a real marker and its nearest neighbour
    (plus a fixed offset): a larger face that moves like the real one.

    Parameters
    ----------
    positions : (T, N, 3) float

    Returns
    -------
    positions : (T, points, 3) float, names : list of str
    """
    n = positions.shape[1]
    if points <= n:
        return positions, list(names)
    rng = np.random.default_rng(seed)
    rest = positions[0]
    dist = np.linalg.norm(rest[:, None] - rest[None], axis=2)
    np.fill_diagonal(dist, np.inf)
    a = rng.integers(0, n, points - n)
    b = dist[a].argmin(axis=1)
    w = rng.uniform(0.2, 0.8, points - n)[:, None]
    offset = 0.2 * dist[a, b][:, None] * rng.standard_normal((points - n, 3))
    extra = (1 - w) * positions[:, a] + w * positions[:, b] + offset
    return np.concatenate([positions, extra], axis=1), list(names) + [f"Synth_{i}" for i in range(points - n)]


def base_take(points: int):
    """The sample take, with synthetic markers up to ``points``: (T, N, 3) float32, fps, names, units, and whether
    markers were added."""
    from offline import read_take

    take = read_take(str(sample_path()))
    positions, names = synthetic_face(take.positions, take.names or [], points)
    return positions.astype(np.float32), float(take.fps), names, take.units, positions.shape[1] > take.points


def prepare(points: int, work: Path, model: str | None) -> tuple[np.ndarray, float, Path]:
    """The base take (T, N, 3) float32, its frame rate and a model for it (calibrated into ``work``)."""
    positions, fps, names, units, synthetic = base_take(points)
    if model is not None:
        return positions, fps, Path(model)
    source = sample_path()
    if synthetic:
        source = work / "take.npz"
        np.savez(source, positions=positions, fps=fps, names=np.array(names), units=units)
    model_path = work / "model.npz"
    cmd = [sys.executable, "-m", "stream", "calibrate", str(source), "-o", str(model_path), "--stabilize", SAMPLE_REFS]
    done = subprocess.run(cmd, cwd=ROOT, env=child_env(), capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        raise RuntimeError(f"calibration failed ({' '.join(cmd)}): {done.stderr.strip()[-2000:]}")
    return positions, fps, model_path


def status_kb(pid: int | str = "self", fields: tuple[str, ...] = ("VmRSS",)) -> dict[str, int]:
    """Fields of ``/proc/PID/status`` in kB (``VmRSS``, ``RssAnon``, ``RssFile``, ...)."""
    out = {}
    with open(f"/proc/{pid}/status", encoding="ascii") as fh:
        for line in fh:
            name, _, value = line.partition(":")
            if name in fields:
                out[name] = int(value.split()[0])
    if len(out) != len(fields):
        raise RuntimeError(f"no {', '.join(sorted(set(fields) - set(out)))} for process {pid}")
    return out


def rss_kb(pid: int | str = "self") -> int:
    """``VmRSS`` of a process in kB."""
    return status_kb(pid)["VmRSS"]


def checkpoint(frames: int, pid: int | str = "self", extra: dict | None = None) -> Checkpoint:
    """Resident memory now: ``VmRSS``, and its anonymous part (the heap, numpy buffers) in ``extra``."""
    kb = status_kb(pid, ("VmRSS", "RssAnon"))
    return Checkpoint(frames, kb["VmRSS"], {"anon_kb": kb["RssAnon"], **(extra or {})})


# --- the soak over OSC -----------------------------------------------------------------------------------


@dataclass
class Checkpoint:
    frames: int  # frames sent (or pushed) when measured
    rss_kb: int
    extra: dict = field(default_factory=dict)


@dataclass
class Outputs:
    """What came back, by output index."""

    frames: int
    received_at: np.ndarray = field(init=False)
    chunks: dict[int, set] = field(default_factory=dict)  # frames with some of their chunks in
    count: int = 0
    duplicated: int = 0
    out_of_order: int = 0
    unexpected: int = 0
    unparsable: int = 0
    plans: int = 0
    stats: list = field(default_factory=list)
    newest: int = -1

    def __post_init__(self) -> None:
        self.received_at = np.full(self.frames, np.nan)

    def take(self, dgram: bytes, now: float) -> None:
        """Decode one datagram (python-osc) and record the frame it completes."""
        try:
            messages = OscPacket(dgram).messages
        except ParseError:
            self.unparsable += 1
            return
        for timed in messages:
            msg = timed.message
            if msg.address == STATS:
                self.stats = list(msg.params)
            elif msg.address == PLAN:
                self.plans += 1
            elif msg.address == FRAME_OUT:
                index, _, chunk, chunks = msg.params[:4]
                if not 0 <= index < self.frames:
                    self.unexpected += 1
                    continue
                if chunks > 1:
                    have = self.chunks.setdefault(index, set())
                    have.add(chunk)
                    if len(have) < chunks:
                        continue
                    del self.chunks[index]
                if not np.isnan(self.received_at[index]):
                    self.duplicated += 1
                    continue
                if index < self.newest:
                    self.out_of_order += 1
                self.newest = max(self.newest, index)
                self.received_at[index] = now
                self.count += 1


def drain(sock: socket.socket, outputs: Outputs, buffer: bytearray) -> int:
    """Read every datagram waiting on ``sock``; returns how many."""
    got = 0
    while True:
        try:
            size = sock.recv_into(buffer)
        except BlockingIOError:
            return got
        outputs.take(bytes(buffer[:size]), time.perf_counter())
        got += 1


def wait_for_port(log: Path, proc: subprocess.Popen, timeout_s: float = 60.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = LISTENING.search(log.read_text(errors="replace")) if log.exists() else None
        if found:
            return int(found.group(2))
        if proc.poll() is not None:
            break
        time.sleep(0.02)
    raise RuntimeError(f"the processor did not start listening: {log.read_text(errors='replace')[-2000:]}")


def soak(
    base: np.ndarray,
    fps: float,
    model: Path,
    frames: int,
    every: int,
    lookahead: int,
    fast: bool,
    window: int,
    max_datagram: int,
    env: dict[str, str],
    work: Path,
    flood: float = 0.0,
    flood_from: str = "other",
    seed: int = 0,
) -> dict:
    """Run the processor as a subprocess and send it ``frames`` tiled frames (with ``flood`` hostile datagrams a
    second beside them, paced only); returns the measurements."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    log = work / "processor.log"
    proc = None
    flooder = None
    hostile = (0, 0)
    kernel_drops = 0
    try:
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        out_port = rx.getsockname()[1]
        cmd = [
            sys.executable,
            "-m",
            "stream",
            "run",
            "--model",
            str(model),
            "--osc-in",
            "127.0.0.1:0",
            "--osc-out",
            f"127.0.0.1:{out_port}",
            "--lookahead",
            str(lookahead),
            "--max-datagram",
            str(max_datagram),
        ]
        with open(log, "wb") as err:
            proc = subprocess.Popen(
                cmd, cwd=ROOT, env=child_env(env), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err
            )
        target = ("127.0.0.1", wait_for_port(log, proc))
        tx.connect(target)
        outputs = Outputs(frames)
        sent_at = np.full(frames, np.nan)
        buffer = bytearray(1 << 16)
        checkpoints = [checkpoint(0, proc.pid)]
        stalls = forgiven = 0
        if flood > 0:
            flooder, queue = start_flood(base, fps, max_datagram, flood, frames / fps, target,
                                         tx if flood_from == "sender" else None, seed)  # fmt: skip
        start = time.perf_counter()

        def in_flight() -> int:
            return max(0, sent - lookahead) - outputs.count - forgiven

        sent = 0
        while sent < frames:
            now = time.perf_counter()
            due = start + sent / fps
            if (in_flight() < window) if fast else now >= due:
                k = tile_index(sent, len(base))
                for dgram in encode_frame(FRAME_IN, sent, sent / fps, base[k], max_datagram):
                    tx.send(dgram)
                sent_at[sent] = time.perf_counter()
                sent += 1
                if sent % every == 0:
                    checkpoints.append(checkpoint(sent, proc.pid))
                if sent % 1024 == 0 and proc.poll() is not None:
                    raise RuntimeError(f"the processor stopped: {log.read_text(errors='replace')[-2000:]}")
                drain(rx, outputs, buffer)
                continue
            ready, _, _ = select.select([rx], [], [], STALL_S if fast else max(0.0, due - now))
            if ready:
                drain(rx, outputs, buffer)
            elif fast:
                if proc.poll() is not None:
                    raise RuntimeError(f"the processor stopped: {log.read_text(errors='replace')[-2000:]}")
                stalls += 1
                forgiven += in_flight()
        # Every released frame back (or given up on), then the end: the last L leave at the frame rate.
        deadline = time.perf_counter() + 5.0
        while outputs.count + forgiven < frames - lookahead and time.perf_counter() < deadline:
            if select.select([rx], [], [], 0.1)[0]:
                drain(rx, outputs, buffer)
        if checkpoints[-1].frames != frames:
            checkpoints.append(checkpoint(frames, proc.pid))
        wall = time.perf_counter() - start
        if flooder is not None:
            flooder.join(timeout=30)
            hostile = queue.get(timeout=10)
            kernel_drops = kernel_drops_at(proc.pid, target[1])
        tx.send(encode_end())
        deadline = time.perf_counter() + 10.0 + lookahead / fps
        while outputs.count < frames and time.perf_counter() < deadline:
            if select.select([rx], [], [], 0.1)[0]:
                drain(rx, outputs, buffer)
            elif proc.poll() is not None:
                break
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass  # reported as no exit status; stopped below
        time.sleep(0.05)
        drain(rx, outputs, buffer)
        exit_status = proc.poll()
    finally:
        if flooder is not None and flooder.is_alive():
            flooder.kill()
        rx.close()
        tx.close()
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    released = np.arange(frames - lookahead)
    latency = outputs.received_at[released] - sent_at[released + lookahead]
    latency = latency[np.isfinite(latency)]
    summary = log.read_text(errors="replace").strip().splitlines()
    return {
        "mode": "fast" if fast else "paced",
        "window": window if fast else None,
        "sent": frames,
        "received": outputs.count,
        "lost": frames - outputs.count,
        "out_of_order": outputs.out_of_order,
        "duplicated": outputs.duplicated,
        "unexpected": outputs.unexpected + outputs.unparsable,
        "stalls": stalls,
        "anticipations": outputs.plans,
        "processor_stats": outputs.stats,
        "missing": missing_frames(outputs.stats),
        "flood": {
            "rate": flood,
            "from": flood_from,
            "sent": hostile[0],
            "send_errors": hostile[1],
            "kernel_drops": kernel_drops,
            "counted": counted(outputs.stats),
        }
        if flood > 0
        else None,  # fmt: skip
        "processor_exit": exit_status,
        "processor_summary": summary[-1] if summary else "",
        "wall_s": wall,
        "checkpoints": [asdict(c) for c in checkpoints],
        "latency_ms": percentiles(1e3 * latency),
    }


def start_flood(base: np.ndarray, fps: float, max_datagram: int, rate: float, seconds: float, target, sock, seed: int):
    """A process of its own sending ``rate`` hostile datagrams a second to ``target`` for ``seconds`` from now
    (from ``sock``, or a socket of its own when None): ``tools.fuzz_flood``'s pool of every kind, made for this
    take. Returns the process and the queue it puts (sent, send errors) on at the end."""
    import multiprocessing

    from tools import fuzz_flood

    frames = [encode_frame(FRAME_IN, k, k / fps, base[k], max_datagram) for k in range(min(len(base), 600))]
    pool = fuzz_flood.hostile_pool(base[: len(frames)], frames, seed, max(1, min(400, int(rate) // 50)))
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    begin = time.monotonic()
    args = (pool, rate, begin, begin + seconds, target, sock, queue)
    process = context.Process(target=fuzz_flood._flood_main, args=args, daemon=True)
    process.start()
    return process, queue


def kernel_drops_at(pid: int, port: int) -> int:
    """Datagrams the kernel dropped at the processor's socket on 127.0.0.1:``port`` (``tools.fuzz_osc.Monitor``)."""
    from tools.fuzz_osc import Monitor

    mon = Monitor(pid, port)
    try:
        queue = mon.queue()
    finally:
        mon.close()
    return queue[1] if queue else 0


def missing_frames(stats: list) -> int:
    """Frames that came back as missing: the processor's ``lost_frame`` count (a valid frame's datagram lost on
    the way, here to the kernel's drops at a full socket), from its last ``/anticipation/stats``."""
    return int(dict(zip(stats[2::2], stats[3::2], strict=False)).get("lost_frame", 0)) if stats else 0


def counted(stats: list) -> int:
    """Datagrams the processor counted as dropped, from its last ``/anticipation/stats`` (received, emitted, then
    reason, count pairs)."""
    return int(sum(stats[3::2])) if stats else 0


def percentiles(values: np.ndarray) -> dict:
    if not len(values):
        return {"n": 0, "p50": None, "p99": None, "max": None}
    return {
        "n": int(len(values)),
        "p50": float(np.percentile(values, 50)),
        "p99": float(np.percentile(values, 99)),
        "max": float(values.max()),
    }


# --- the processor alone ---------------------------------------------------------------------------------


class _NullSink:
    def send(self, frame) -> None:
        pass

    def stats(self, received: int, emitted: int, dropped: dict[str, int]) -> None:
        pass

    def close(self) -> None:
        pass


def _libc():
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallinfo2.restype = _Mallinfo2
        return libc
    except (OSError, AttributeError):
        return None


class _Mallinfo2(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena",
            "ordblks",
            "smblks",
            "hblks",
            "hblkhd",
            "usmblks",
            "fsmblks",
            "uordblks",
            "fordblks",
            "keepcost",
        )
    ]


def inprocess(
    points: int,
    frames: int,
    every: int,
    lookahead: int,
    stage: str,
    trace: bool,
    gc_freeze: bool,
    trim: bool,
    lazy_timings: bool = False,
) -> dict:
    """Push ``frames`` tiled frames through the processor in this process; RSS, heap and traced memory at
    every checkpoint."""
    from offline import learn
    from offline.take import Take
    from stream.processor import Processor

    base, fps, names, units, _ = base_take(points)
    model = learn(Take(base.astype(np.float64), fps, names, units), stabilize=parse_refs(SAMPLE_REFS))
    frames64 = base.astype(np.float64)
    if stage == "driver":
        from stream.driver import Driver

        driver = Driver(model, lookahead, [_NullSink()])

        def push(k: int, x: np.ndarray) -> None:
            driver.push(k, k / fps, x)
    else:
        proc = Processor(model, lookahead)

        def push(k: int, x: np.ndarray) -> None:
            proc.push(x)

    libc = _libc()
    if trace:
        tracemalloc.start(8)
    if gc_freeze:
        gc.collect()
        gc.freeze()
    # One timing per push. np.empty maps fresh zero pages for a large array, and each becomes resident when first
    # written: 8 bytes a frame, 156 KiB every 20,000 frames of RSS that is the harness's, not the processor's.
    # Filled now, before the first checkpoint, unless --lazy-timings asks for that creep.
    times = np.empty(frames)
    if not lazy_timings:
        times.fill(0.0)
    address = times.ctypes.data

    def timings_kb() -> dict:
        return {"timings_map_kb": mapping_rss_kb(address)}

    checkpoints = [checkpoint(0, extra={**_heap(libc, trace), **timings_kb()})]
    growth: list[dict] = []
    snapshot = tracemalloc.take_snapshot() if trace else None
    for k in range(frames):
        x = frames64[tile_index(k, len(base))]
        t0 = time.perf_counter_ns()
        push(k, x)
        times[k] = time.perf_counter_ns() - t0
        if (k + 1) % every == 0 or k + 1 == frames:
            extra = {**_heap(libc, trace), **timings_kb()}
            if trim and libc is not None:
                libc.malloc_trim(0)
                extra["rss_after_trim_kb"] = rss_kb()
            checkpoints.append(checkpoint(k + 1, extra=extra))
            if snapshot is not None:
                now = tracemalloc.take_snapshot().filter_traces([tracemalloc.Filter(False, tracemalloc.__file__)])
                top = now.compare_to(snapshot, "lineno")[:3]
                growth.append({"frames": k + 1, "top": [str(s) for s in top]})
                snapshot = now
    warm = times[min(600, frames // 2) :] / 1e3
    return {
        "mode": f"inprocess ({stage})",
        "sent": frames,
        "checkpoints": [asdict(c) for c in checkpoints],
        "push_us": percentiles(warm),
        "traced_growth": growth,
        "gc_freeze": gc_freeze,
        "trim": trim,
        "lazy_timings": lazy_timings,
        "points": base.shape[1],
        "fps": fps,
    }


def mapping_rss_kb(address: int) -> int | None:
    """Resident kB of the memory mapping of this process that holds ``address`` (``/proc/self/smaps``)."""
    inside = False
    with open("/proc/self/smaps", encoding="ascii", errors="replace") as fh:
        for line in fh:
            head = line.split(maxsplit=1)[0]
            if "-" in head and not head.endswith(":"):
                lo, hi = (int(x, 16) for x in head.split("-"))
                inside = lo <= address < hi
            elif inside and head == "Rss:":
                return int(line.split()[1])
    return None


def _heap(libc, trace: bool) -> dict:
    out: dict[str, int] = {}
    if libc is not None:
        info = libc.mallinfo2()
        out.update(
            heap_kb=info.arena // 1024,
            heap_used_kb=info.uordblks // 1024,
            heap_free_kb=info.fordblks // 1024,
            mmap_kb=info.hblkhd // 1024,
        )
    if trace:
        out["traced_kb"] = tracemalloc.get_traced_memory()[0] // 1024
    return out


# --- the report ------------------------------------------------------------------------------------------


def verdicts(result: dict) -> dict:
    """RSS flat within 1 MB from the first checkpoint on (None when there are fewer than two); 0 lost."""
    after = [c["rss_kb"] for c in result["checkpoints"][1:]]
    spread = max(after) - min(after) if len(after) >= 2 else None
    out = {"rss_spread_kb": spread, "rss_flat": None if spread is None else spread <= RSS_FLAT_KB}
    if len(after) >= 2:
        frames = [c["frames"] for c in result["checkpoints"][1:]]
        out["rss_slope_kb_per_20000"] = float(np.polyfit(frames, after, 1)[0] * 20000)
    if "lost" in result:
        out["none_lost"] = (
            result["lost"] == 0
            and result["out_of_order"] == 0
            and result["duplicated"] == 0
            and result.get("missing", 0) == 0
        )
    flood = result.get("flood")
    if flood:
        out["flood_counted"] = flood["counted"] >= flood["sent"] - flood["send_errors"] - flood["kernel_drops"]
    return out


def table(result: dict, verdict: dict) -> str:
    lines = []
    if "lost" in result:
        lines += [
            "| frames sent | received | lost | out of order | duplicated | anticipations | wall s | frames/s |",
            "|---:|---:|---:|---:|---:|---:|---:|---:|",
            f"| {result['sent']} | {result['received']} | {result['lost']} | {result['out_of_order']} | "
            f"{result['duplicated']} | {result['anticipations']} | {result['wall_s']:.1f} | "
            f"{result['sent'] / result['wall_s']:.0f} |",
            "",
        ]
    keys = sorted({k for c in result["checkpoints"] for k in c["extra"]})
    lines += [
        "| frames | VmRSS kB | vs first checkpoint kB |" + "".join(f" {k} |" for k in keys),
        "|---:|---:|---:|" + "---:|" * len(keys),
    ]
    first = result["checkpoints"][1]["rss_kb"] if len(result["checkpoints"]) > 1 else None
    for i, c in enumerate(result["checkpoints"]):
        delta = "" if i == 0 or first is None else f"{c['rss_kb'] - first:+d}"
        lines.append(
            f"| {'start' if i == 0 else c['frames']} | {c['rss_kb']} | {delta} |"
            + "".join(f" {c['extra'].get(k, '')} |" for k in keys)
        )
    lat = result.get("latency_ms") or result.get("push_us")
    unit = "ms (send of input k+L -> output k back)" if "latency_ms" in result else "us (push, after warm-up)"
    if lat and lat["n"]:
        lines += [
            "",
            f"latency {unit}: p50 {lat['p50']:.3f}, p99 {lat['p99']:.3f}, max {lat['max']:.3f} (n = {lat['n']})",
        ]
    flat = verdict["rss_flat"]
    rss = (
        "n/a (fewer than two checkpoints)"
        if flat is None
        else (
            f"{'yes' if flat else 'NO'} (spread {verdict['rss_spread_kb']} kB, "
            f"slope {verdict['rss_slope_kb_per_20000']:+.0f} kB per 20,000 frames)"
        )
    )
    lines += ["", f"verdict: RSS flat within 1 MB after the first checkpoint: {rss}"]
    if "none_lost" in verdict:
        lines.append(
            f"verdict: 0 lost: {'yes' if verdict['none_lost'] else 'NO'} ({result.get('missing', 0)} came back as "
            "missing frames: their datagrams were lost on the way)"
        )
    flood = result.get("flood")
    if flood:
        lines.append(
            f"verdict: every hostile datagram counted: {'yes' if verdict['flood_counted'] else 'NO'} "
            f"({flood['counted']:,} counted of {flood['sent'] - flood['send_errors']:,} sent at {flood['rate']:g}/s "
            f"from {flood['from']}, {flood['kernel_drops']} dropped by the kernel)"
        )
    if "none_lost" in verdict:
        lines.append(f"processor: {result['processor_summary']}")
    for g in result.get("traced_growth", []):
        lines.append(f"traced growth to {g['frames']}: " + "; ".join(g["top"]))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = tool_parser(__doc__)
    p.add_argument("--frames", type=int, default=216_000, help="frames to send (default: %(default)s, an hour)")
    p.add_argument("--fast", action="store_true", help="send as fast as the processor keeps up")
    p.add_argument(
        "--window",
        type=int,
        default=1,
        help="--fast: frames in flight at most (default: %(default)s: latency without queueing)",
    )
    p.add_argument("--points", type=int, default=0, help="a synthetic larger face of this many points")
    p.add_argument("--every", type=int, default=20_000, help="frames between RSS checkpoints (default: %(default)s)")
    p.add_argument("--max-datagram", type=int, default=8192, help="largest datagram (default: %(default)s)")
    p.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="environment of the processor subprocess (repeatable)",
    )
    p.add_argument(
        "--flood",
        type=float,
        default=0.0,
        metavar="RATE",
        help="hostile datagrams a second beside the paced take, every kind in turn (default: none)",
    )
    p.add_argument(
        "--flood-from",
        choices=("other", "sender"),
        default="other",
        help="--flood from another socket or from the sender's own (default: %(default)s)",
    )
    p.add_argument("--inprocess", action="store_true", help="the processor alone, in this process")
    p.add_argument(
        "--stage",
        choices=("processor", "driver"),
        default="processor",
        help="--inprocess: push into the Processor or through stream.driver.Driver",
    )
    p.add_argument("--trace", action="store_true", help="--inprocess: tracemalloc, growth between checkpoints")
    p.add_argument("--gc-freeze", action="store_true", help="--inprocess: gc.freeze() before the first frame")
    p.add_argument("--trim", action="store_true", help="--inprocess: malloc_trim(0) at each checkpoint")
    p.add_argument(
        "--lazy-timings",
        action="store_true",
        help="--inprocess: leave the per-push timing array's pages untouched until written (the RSS "
        "creep of a harness that allocates one with np.empty)",
    )
    add_common_arguments(
        p,
        model={"help": "use this model instead of calibrating one on the take"},
        fps={"help": "send rate (default: the take's, 60)"},
        lookahead={"default": LOOKAHEAD},
        json={"help": "write the measurements as JSON"},
        seed={"help": "--flood's generators (default: %(default)s)"},
    )
    args = p.parse_args(argv)
    if args.flood < 0 or (args.flood and (args.fast or args.inprocess)):
        p.error("--flood is a positive rate beside the paced take (not with --fast or --inprocess)")
    if args.frames < args.lookahead + 1 or args.every < 1 or args.window < 1:
        p.error("need --frames > --lookahead, --every >= 1 and --window >= 1")
    env = {}
    for item in args.env:
        name, eq, value = item.partition("=")
        if not eq or not name:
            p.error(f"--env expects NAME=VALUE, got {item!r}")
        env[name] = value
    with tempfile.TemporaryDirectory(prefix="soak-") as tmp:
        work = Path(tmp)
        if args.inprocess:
            result = inprocess(
                args.points,
                args.frames,
                args.every,
                args.lookahead,
                args.stage,
                args.trace,
                args.gc_freeze,
                args.trim,
                args.lazy_timings,
            )
            points, fps = result.pop("points"), result.pop("fps")
        else:
            base, take_fps, model = prepare(args.points, work, args.model)
            fps, points = args.fps or take_fps, base.shape[1]
            result = soak(
                base,
                fps,
                model,
                args.frames,
                args.every,
                args.lookahead,
                args.fast,
                args.window,
                args.max_datagram,
                env,
                work,
                args.flood,
                args.flood_from,
                args.seed,
            )
    result.update(points=int(points), fps=fps, lookahead=args.lookahead, env=env)
    verdict = verdicts(result)
    print(
        f"soak: {args.frames} frames x {points} points, lookahead {args.lookahead}, {result['mode']}"
        + (f" (window {args.window})" if result.get("window") else "")
        + (f", env {' '.join(args.env)}" if args.env else "")
        + (f", flood {args.flood:g}/s from {args.flood_from}" if args.flood else "")
    )
    print(table(result, verdict))
    if args.json:
        write_json(args.json, {"argv": sys.argv if argv is None else argv, **result, "verdicts": verdict})
    gates = ("rss_flat", "none_lost", "flood_counted")
    return 0 if all(v is not False for k, v in verdict.items() if k in gates) else 1


def _main() -> int:
    """`main`, with Ctrl-C one line: the processor and the flood are stopped on the way out, nothing is written."""
    try:
        return main()
    except KeyboardInterrupt:
        print("soak: interrupted; the processor and the flood are stopped, nothing written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(_main())
