"""Benchmark: end-to-end wall latency per frame of the live OSC path, beside a bare python-osc echo.

For each point count this tool makes a synthetic take (``tools.bench_offline``'s face-like motion,
60 fps, seeded), learns a model from it with ``offline.learn`` and, in the same run, streams the take's
``/face/frame`` datagrams (``stream.osc.wire.encode_frame``, chunks of at most 8192 bytes) over 127.0.0.1 at
the frame rate, paced with ``time.perf_counter``, to two processes in turn:

- the echo: ``python -m tools.bench_io echo`` parses each datagram with python-osc (``OscPacket``) and sends
  the same bytes back. Its round trip is the floor: what one Python process costs on top of the loopback.
- the processor, as users run it: ``python -m stream run --model M --osc-in 127.0.0.1:0 --osc-out
  127.0.0.1:PORT --lookahead L``.

Every time is a kernel stamp (Linux ``SO_TIMESTAMPING``, software), taken as a datagram reaches the
loopback device, so neither this process's scheduling nor the moment it reads a socket counts: ``t_in(j)`` is
when input frame ``j``'s last datagram went into the loopback (on its way into the child's socket),
``t_out(k)`` when output frame ``k``'s last datagram did (on its way out of the child). Output ``k`` leaves
when input ``k + L`` is complete, so the processor's wall cost of the frame released by input ``j`` is
``t_out(j - L) - t_in(j)``: waiting in its socket, parsing, one ``push``, encoding and sending; the echo's is
``t_out(j) - t_in(j)``. The lookahead itself, ``L / fps``, is by design and reported beside them. Where the
kernel does not stamp, perf_counter after the last ``sendto`` and when a datagram is read stand in (the
table says which); both kinds are in the JSON.
The first ``--warmup`` input frames are sent but not counted.

The VMC path (``--paths`` ``vmc``) does the same at 52 channels: a synthetic ARKit weight take (seeded bumps and
dips per channel), its model, each frame as the bundles a VMC sender sends (``stream.vmc.messages.encode_frame``: three
bundles of at most 1200 bytes, ``Apply`` in the last), to the same echo and to ``python -m stream run --vmc-in
127.0.0.1:0 --vmc-out 127.0.0.1:PORT``. A frame's times are those of its last datagram (the one with ``Apply``),
in and out; output frame ``k`` is the ``k``-th ``Apply`` that comes back.

``BENCH_IO_PROFILE=DIR`` runs the processor under cProfile and leaves ``DIR/processor-<points>.prof``
(profiling slows it: use it to see where the time goes, not for the figures).

Run from the repository root (as a module: it imports ``tools.bench_offline`` and ``tools.common``)::

    python -m tools.bench_io --points 468,5023 --frames 600 --lookahead 6 --json bench_io.json
    python -m tools.bench_io --paths vmc
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import re
import select
import socket
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from pythonosc import osc_packet

from offline import Take
from offline.blendshapes import ARKIT_NAMES, WEIGHT_UNITS
from offline.pipeline import learn
from stream.osc.wire import END, FRAME_IN, FRAME_OUT, MAX_DATAGRAM, PLAN, encode_end, encode_frame
from stream.vmc import messages as vmc
from tools.bench_offline import synthetic_take
from tools.common import ROOT, add_common_arguments, child_env, log, tool_parser, write_json

FPS = 60.0
LOOKAHEAD = 6
DEFAULT_POINTS = "468,5023"
PATHS = ("osc", "vmc")
IDLE_S = 1.0  # the VMC processor stops after this long without traffic (VMC has no end of take)
RCVBUF = 1 << 22  # the processor asks the same of its input socket
START_TIMEOUT_S = 60.0  # a child's start-up, up to its "listening" line
END_TIMEOUT_S = 15.0  # after /face/end, on top of the processor's paced flush
LEAD_S = 0.25  # between a child's "listening" line and the first frame
LISTENING = re.compile(r"listening for \S+ on 127\.0\.0\.1:(\d+)")
PROFILE_ENV = "BENCH_IO_PROFILE"


# --- the echo (its own process) ----------------------------------------------------------------------


def echo(to: tuple[str, int], idle_s: float = 10.0, log=sys.stderr) -> int:
    """Parse every datagram on a fresh 127.0.0.1 port with python-osc and send its bytes on to ``to``.

    Stops at ``/face/end`` (not sent on) or after ``idle_s`` without traffic; returns datagrams sent.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = 0
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.05)
        log.write(f"listening for {FRAME_IN} on 127.0.0.1:{sock.getsockname()[1]}\n")
        log.flush()
        last = time.monotonic()
        while True:
            try:
                data = sock.recv(1 << 16)
            except TimeoutError:
                if time.monotonic() - last > idle_s:
                    break
                continue
            last = time.monotonic()
            try:
                packet = osc_packet.OscPacket(data)
            except osc_packet.ParseError:
                continue
            if any(timed.message.address == END for timed in packet.messages):
                break
            out.sendto(data, to)
            sent += 1
    finally:
        sock.close()
        out.close()
    return sent


def echo_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="bench_io.py echo", description="the bare python-osc round trip")
    p.add_argument("--to", required=True, type=int, metavar="PORT", help="send on to 127.0.0.1:PORT")
    p.add_argument("--idle", type=float, default=10.0, help="stop after this long without traffic")
    args = p.parse_args(argv)
    sent = echo(("127.0.0.1", args.to), args.idle)
    print(f"echoed {sent} datagrams", file=sys.stderr)
    return 0


# --- this process's end of the loopback ---------------------------------------------------------------

# Linux's kernel timestamping (linux/net_tstamp.h), which Python's socket module does not name.
SO_TIMESTAMPING = 37 if sys.platform.startswith("linux") else None
SOF_TX_SOFTWARE = 1 << 1
SOF_RX_SOFTWARE = 1 << 3
SOF_SOFTWARE = 1 << 4
SOF_OPT_ID = 1 << 7
SOF_OPT_TSONLY = 1 << 11


def _timestamping(sock: socket.socket, flags: int) -> bool:
    """Ask the kernel to stamp this socket's datagrams; False where it cannot."""
    if SO_TIMESTAMPING is None:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPING, flags | SOF_SOFTWARE)
    except OSError:
        return False
    return True


def _stamp_ns(ancillary: list) -> int | None:
    """The software stamp (CLOCK_REALTIME ns) of a ``SCM_TIMESTAMPING`` control message, if one came."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPING and len(data) >= 16:
            sec, nsec = struct.unpack("qq", data[:16])
            return sec * 1_000_000_000 + nsec
    return None


def _stamp_id(ancillary: list) -> int | None:
    """``ee_data`` of the ``sock_extended_err`` beside a transmit stamp: the datagram's number on its socket."""
    for level, _kind, data in ancillary:
        if level == socket.IPPROTO_IP and len(data) >= 16:
            return struct.unpack("IBBBBII", data[:16])[6]
    return None


class Sender:
    """A UDP socket whose datagrams the kernel stamps as they reach the loopback device.

    ``sent_ns[i]`` is the stamp of datagram ``i`` of this socket (CLOCK_REALTIME ns, the clock of the
    receiver's stamps), read from the error queue by ``collect()``; empty where stamps are not available.
    """

    def __init__(self, target: tuple[str, int]):
        self.target = target
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.kernel = _timestamping(self.sock, SOF_TX_SOFTWARE | SOF_OPT_ID | SOF_OPT_TSONLY)
        self.sent_ns: dict[int, int] = {}

    def send(self, dgrams: list[bytes]) -> int:
        """Send one frame's datagrams; perf_counter ns once the last sendto returned."""
        for dgram in dgrams:
            self.sock.sendto(dgram, self.target)
        return time.perf_counter_ns()

    def collect(self) -> None:
        """Read the stamps waiting in the error queue into ``sent_ns``."""
        while self.kernel:
            try:
                _data, anc, _flags, _addr = self.sock.recvmsg(64, 512, socket.MSG_ERRQUEUE | socket.MSG_DONTWAIT)
            except BlockingIOError:
                return
            stamp, number = _stamp_ns(anc), _stamp_id(anc)
            if stamp is not None and number is not None:
                self.sent_ns[number] = stamp

    def close(self) -> None:
        self.sock.close()


class Receiver:
    """A UDP socket on 127.0.0.1 that keeps every datagram with its arrival time.

    ``kernel_ns`` are the kernel's stamps, taken as each datagram reached the loopback device (CLOCK_REALTIME,
    empty where not available), ``user_ns`` perf_counter when this process read it; ``clear()`` empties the
    lists.
    """

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
        self.kernel = _timestamping(self.sock, SOF_RX_SOFTWARE)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.clear()

    def clear(self) -> None:
        self.data: list[bytes] = []
        self.kernel_ns: list[int] = []
        self.user_ns: list[int] = []

    def drain(self, until: float, sender: Sender | None = None) -> None:
        """Read whatever comes until perf_counter reaches ``until`` (at least one look), and the sender's stamps."""
        while True:
            left = until - time.perf_counter()
            if select.select([self.sock], [], [], max(left, 0.0))[0]:
                self._read_all()
            if sender is not None:
                sender.collect()
            if left <= 0:
                return

    def _read_all(self) -> None:
        while True:
            try:
                data, anc, _flags, _addr = self.sock.recvmsg(1 << 16, 512)
            except BlockingIOError:
                return
            self.user_ns.append(time.perf_counter_ns())
            self.data.append(data)
            stamp = _stamp_ns(anc) if self.kernel else None
            if stamp is None:
                self.kernel = False  # accepted but not honoured: user-space stamps only
            else:
                self.kernel_ns.append(stamp)

    def close(self) -> None:
        self.sock.close()


def frame_arrivals(
    data: list[bytes], stamps_ns: np.ndarray, address: str, frames: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """When each frame's last chunk arrived.

    Parameters
    ----------
    data : the datagrams, in arrival order
    stamps_ns : (D,) int64 their arrival times

    Returns
    -------
    (frames,) float64 ns (NaN where a chunk is missing); (frames,) bool whether the frame carried a
    ``/anticipation/plan``; (frames,) bool whether it lies in a planned window (blended); the largest datagram
    in bytes.
    """
    last = np.full(frames, np.nan)
    plan = np.zeros(frames, dtype=bool)
    blended = np.zeros(frames, dtype=bool)
    seen: dict[int, set[int]] = {}
    for dgram, t in zip(data, stamps_ns, strict=True):
        try:
            messages = [timed.message for timed in osc_packet.OscPacket(dgram).messages]
        except osc_packet.ParseError:
            continue
        frame = next((m for m in messages if m.address == address), None)
        if frame is None:
            continue
        index, _time_s, chunk, chunks = frame.params[:4]
        if not 0 <= index < frames:
            continue
        seen.setdefault(index, set()).add(chunk)
        for m in messages:
            if m.address == PLAN:
                plan[index] = True
                start, end = m.params[:2]  # the window's first frame and one past its last
                blended[max(start, 0) : max(end, 0)] = True
        if len(seen[index]) == chunks:
            last[index] = float(t) if np.isnan(last[index]) else max(last[index], float(t))
    return last, plan, blended, max((len(d) for d in data), default=0)


# --- one pass: a child fed the take at the frame rate --------------------------------------------------


@dataclass
class Pass:
    """What one child did with the take; (T,) float64 ns per frame."""

    t_in: np.ndarray  # each input frame's last datagram at the loopback device (kernel stamps)
    t_out: np.ndarray  # each output frame's last datagram at the loopback device, NaN if lost (kernel stamps)
    t_in_user: np.ndarray  # perf_counter once the last sendto of each input frame returned
    t_out_user: np.ndarray  # perf_counter when this process read each output frame's last datagram
    late_ns: np.ndarray  # how late each input frame was sent against the schedule
    plan: np.ndarray  # (T,) bool the output frame carried a plan
    blended: np.ndarray  # (T,) bool the output frame lies in a planned window
    out_max_bytes: int
    clock: str  # "kernel" when t_in and t_out are kernel stamps; else they are the user-space ones
    returncode: int | None
    log_tail: str


def start_child(cmd: list[str], log_path: Path, env: dict) -> tuple[subprocess.Popen, int]:
    """Start ``cmd`` with stderr to ``log_path``; wait (bounded) for its "listening ... :PORT" line."""
    with open(log_path, "w") as log:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log, env=env, cwd=ROOT)
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        match = LISTENING.search(log_path.read_text(errors="replace"))
        if match:
            return proc, int(match.group(1))
        if proc.poll() is not None:
            break
        time.sleep(0.02)
    proc.kill()
    proc.wait(timeout=10)
    raise RuntimeError(f"{' '.join(cmd[:4])} ... did not start listening: {log_path.read_text()[-2000:]}")


def run_pass(
    cmd: list[str],
    env: dict,
    frames: list[list[bytes]],
    fps: float,
    receiver: Receiver,
    address: str,
    log_path: Path,
    flush_s: float,
    arrivals=None,
) -> Pass:
    """Start the child, send ``frames`` at ``fps`` and ``/face/end``, collect until it exits (bounded).

    ``arrivals(data, stamps_ns, address, frames)`` finds each output frame's last datagram (`frame_arrivals`
    unless given)."""
    arrivals = frame_arrivals if arrivals is None else arrivals
    receiver.clear()
    count = len(frames)
    t_in_user = np.zeros(count)
    late = np.zeros(count)
    proc, port = start_child(cmd, log_path, env)
    sender = Sender(("127.0.0.1", port))
    was = gc.isenabled()
    try:
        gc.collect()
        gc.disable()  # this process's pauses would only make the schedule late, but keep them out
        t0 = time.perf_counter() + LEAD_S
        for j, dgrams in enumerate(frames):
            due = t0 + j / fps
            receiver.drain(due, sender)
            if proc.poll() is not None:
                raise RuntimeError(f"{cmd[1]} ... exited at frame {j}: {log_path.read_text()[-2000:]}")
            t_in_user[j] = sender.send(dgrams)
            late[j] = t_in_user[j] - due * 1e9
        sender.send([encode_end()])
        deadline = time.perf_counter() + flush_s + END_TIMEOUT_S
        while proc.poll() is None and time.perf_counter() < deadline:
            receiver.drain(time.perf_counter() + 0.02, sender)
        receiver.drain(time.perf_counter() + 0.05, sender)
    finally:
        if was:
            gc.enable()
        sender.close()
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
    user = np.array(receiver.user_ns, dtype=np.int64)
    t_out_user, plan, blended, out_max = arrivals(receiver.data, user, address, count)
    last_of = np.cumsum([len(d) for d in frames]) - 1
    sent = [sender.sent_ns.get(int(i)) for i in last_of]
    if receiver.kernel and len(receiver.kernel_ns) == len(user) and sender.kernel and None not in sent:
        t_out, _, _, _ = arrivals(receiver.data, np.array(receiver.kernel_ns, dtype=np.int64), address, count)
        t_in, clock = np.array(sent, dtype=np.float64), "kernel"
    else:
        t_in, t_out, clock = t_in_user, t_out_user, "user"
    tail = "\n".join(log_path.read_text(errors="replace").splitlines()[-3:])
    return Pass(t_in, t_out, t_in_user, t_out_user, late, plan, blended, out_max, clock, proc.returncode, tail)


def wall_us(p: Pass, shift: int, warmup: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per counted input ``j``: ``t_out(j - shift) - t_in(j)`` in us (NaN if lost), the same from the user-space
    stamps, and whether the output carried a plan and was blended."""
    j = np.arange(max(shift, warmup), len(p.t_in))
    return (
        (p.t_out[j - shift] - p.t_in[j]) / 1e3,
        (p.t_out_user[j - shift] - p.t_in_user[j]) / 1e3,
        p.plan[j - shift],
        p.blended[j - shift],
    )


def pct(x: np.ndarray, q: float) -> float:
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if x.size else float("nan")


# --- one point count ------------------------------------------------------------------------------------


@dataclass
class Row:
    """The figures of one point count; latencies in microseconds."""

    points: int
    components: int
    bank: int
    frames: int
    counted: int
    lookahead: int
    lookahead_ms: float
    datagrams_per_frame: int
    in_datagram_max_bytes: int
    out_datagram_max_bytes: int
    clock: str
    echo_p50_us: float
    echo_p99_us: float
    echo_max_us: float
    echo_lost: int
    proc_p50_us: float
    proc_p99_us: float
    proc_max_us: float
    proc_lost: int
    proc_early: int  # outputs that came before the input that releases them: should be 0
    ratio_p50: float
    ratio_p99: float
    plan_frames: int  # output frames that carried a plan (decided while that input was in)
    plan_p50_us: float
    blended_frames: int  # output frames inside a planned window
    blended_p50_us: float
    blended_p99_us: float
    plain_p50_us: float  # the others
    plain_p99_us: float
    echo_user_p50_us: float  # from the user-space stamps, a cross-check (includes this process's wake-ups)
    echo_user_p99_us: float
    proc_user_p50_us: float
    proc_user_p99_us: float
    send_late_p99_us: float
    send_late_max_us: float
    echo_returncode: int | None
    proc_returncode: int | None
    proc_log_tail: str


def bench_points(
    points: int, frames: int, lookahead: int, fps: float, warmup: int, seed: int, receiver: Receiver, workdir: Path, log
) -> Row:
    t0 = time.perf_counter()
    take = synthetic_take(frames, points, seed=seed, fps=fps)
    model = learn(take)
    model_path = workdir / f"model-{points}.npz"
    model.save(model_path)
    dgrams = [encode_frame(FRAME_IN, k, k / fps, take.positions[k], MAX_DATAGRAM) for k in range(frames)]
    log(
        f"{points} points: learned in {time.perf_counter() - t0:.1f} s ({model.components} components, "
        f"{model.bank.size} expressions in the bank), {len(dgrams[0])} datagrams a frame; "
        f"echo pass ({frames / fps:.0f} s)"
    )
    env = child_env()
    py = [sys.executable]
    echo_cmd = [*py, "-m", "tools.bench_io", "echo", "--to", str(receiver.port)]
    base = run_pass(echo_cmd, env, dgrams, fps, receiver, FRAME_IN, workdir / f"echo-{points}.log", 0.0)
    profile = os.environ.get(PROFILE_ENV)
    if profile:
        Path(profile).mkdir(parents=True, exist_ok=True)
        py += ["-m", "cProfile", "-o", str(Path(profile) / f"processor-{points}.prof")]
    proc_cmd = [
        *py,
        "-m",
        "stream",
        "run",
        "--model",
        str(model_path),
        "--osc-in",
        "127.0.0.1:0",
        "--osc-out",
        f"127.0.0.1:{receiver.port}",
        "--lookahead",
        str(lookahead),
        "--idle",
        "10",
    ]
    log(f"{points} points: processor pass{' (under cProfile)' if profile else ''}")
    proc = run_pass(
        proc_cmd, env, dgrams, fps, receiver, FRAME_OUT, workdir / f"processor-{points}.log", lookahead / fps
    )
    e_us, e_user, _, _ = wall_us(base, 0, warmup)
    p_us, p_user, plan, blended = wall_us(proc, lookahead, warmup)
    if proc.out_max_bytes > MAX_DATAGRAM:
        log(
            f"{points} points: the processor sent a datagram of {proc.out_max_bytes} bytes, over its "
            f"--max-datagram {MAX_DATAGRAM}"
        )
    late_us = np.concatenate([base.late_ns, proc.late_ns]) / 1e3
    return Row(
        points=points,
        components=model.components,
        bank=model.bank.size,
        frames=frames,
        counted=len(p_us),
        lookahead=lookahead,
        lookahead_ms=1000.0 * lookahead / fps,
        datagrams_per_frame=len(dgrams[0]),
        in_datagram_max_bytes=max(len(d) for d in dgrams[0]),
        out_datagram_max_bytes=proc.out_max_bytes,
        clock=proc.clock if proc.clock == base.clock else "mixed",
        echo_p50_us=pct(e_us, 50),
        echo_p99_us=pct(e_us, 99),
        echo_max_us=pct(e_us, 100),
        echo_lost=int(np.isnan(e_us).sum()),
        proc_p50_us=pct(p_us, 50),
        proc_p99_us=pct(p_us, 99),
        proc_max_us=pct(p_us, 100),
        proc_lost=int(np.isnan(p_us).sum()),
        proc_early=int((p_us < 0).sum()),
        ratio_p50=pct(p_us, 50) / pct(e_us, 50),
        ratio_p99=pct(p_us, 99) / pct(e_us, 99),
        plan_frames=int(plan.sum()),
        plan_p50_us=pct(p_us[plan], 50),
        blended_frames=int(blended.sum()),
        blended_p50_us=pct(p_us[blended], 50),
        blended_p99_us=pct(p_us[blended], 99),
        plain_p50_us=pct(p_us[~blended], 50),
        plain_p99_us=pct(p_us[~blended], 99),
        echo_user_p50_us=pct(e_user, 50),
        echo_user_p99_us=pct(e_user, 99),
        proc_user_p50_us=pct(p_user, 50),
        proc_user_p99_us=pct(p_user, 99),
        send_late_p99_us=pct(late_us, 99),
        send_late_max_us=pct(late_us, 100),
        echo_returncode=base.returncode,
        proc_returncode=proc.returncode,
        proc_log_tail=proc.log_tail,
    )


# --- the VMC path ---------------------------------------------------------------------------------------


def synthetic_weights(frames: int, seed: int = 0, fps: float = FPS) -> Take:
    """A seeded take of ARKit's 52 weights: each channel at a resting level with raised-cosine rises and dips of
    0.3-0.8 s at random times, clipped to 0..1."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    w = np.tile(rng.uniform(0.1, 0.4, size=len(ARKIT_NAMES)), (frames, 1))
    for c in range(len(ARKIT_NAMES)):
        for _ in range(max(1, int(t[-1] / 2.0))):
            at, width, size = rng.uniform(0, t[-1]), rng.uniform(0.3, 0.8), rng.uniform(-0.3, 0.6)
            u = np.clip((t - at) / width, -1.0, 1.0)
            w[:, c] += size * 0.5 * (1 + np.cos(np.pi * u)) * (np.abs(t - at) < width)
    positions = np.zeros((frames, len(ARKIT_NAMES), 3))
    positions[:, :, 0] = np.clip(w, 0.0, 1.0)
    return Take(positions, fps, names=list(ARKIT_NAMES), units=WEIGHT_UNITS)


def vmc_arrivals(
    data: list[bytes], stamps_ns: np.ndarray, address: str, frames: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """When each VMC frame's last datagram arrived: the ``k``-th datagram with ``/VMC/Ext/Blend/Apply`` ends
    frame ``k`` (``address`` is not read). Returns as `frame_arrivals` does, with no plans (VMC carries none)."""
    last = np.full(frames, np.nan)
    k = 0
    for dgram, t in zip(data, stamps_ns, strict=True):
        try:
            messages = [timed.message for timed in osc_packet.OscPacket(dgram).messages]
        except osc_packet.ParseError:
            continue
        if k < frames and any(m.address == vmc.BLEND_APPLY for m in messages):
            last[k] = float(t)
            k += 1
    none = np.zeros(frames, dtype=bool)
    return last, none, none, max((len(d) for d in data), default=0)


@dataclass
class VmcRow:
    """The figures of the VMC path; latencies in microseconds."""

    channels: int
    components: int
    frames: int
    counted: int
    lookahead: int
    lookahead_ms: float
    datagrams_per_frame: int
    in_datagram_max_bytes: int
    out_datagram_max_bytes: int
    clock: str
    echo_p50_us: float
    echo_p99_us: float
    echo_max_us: float
    echo_lost: int
    proc_p50_us: float
    proc_p99_us: float
    proc_max_us: float
    proc_lost: int
    proc_early: int  # outputs that came before the input that releases them: should be 0
    ratio_p50: float
    ratio_p99: float
    echo_user_p50_us: float
    proc_user_p50_us: float
    echo_returncode: int | None
    proc_returncode: int | None
    proc_log_tail: str


def bench_vmc(
    frames: int, lookahead: int, fps: float, warmup: int, seed: int, receiver: Receiver, workdir: Path, log
) -> VmcRow:
    """The VMC path at 52 channels: the echo, then ``python -m stream run --vmc-in ... --vmc-out ...``."""
    take = synthetic_weights(frames, seed, fps)
    model = learn(take)
    model_path = workdir / "model-vmc.npz"
    model.save(model_path)
    dgrams = [vmc.encode_frame(take.names, take.positions[k, :, 0], k / fps) for k in range(frames)]
    log(f"VMC, {take.points} channels: {model.components} components, {len(dgrams[0])} datagrams a frame; echo pass")
    env = child_env()
    echo_cmd = [sys.executable, "-m", "tools.bench_io", "echo", "--to", str(receiver.port)]
    base = run_pass(echo_cmd, env, dgrams, fps, receiver, vmc.BLEND_APPLY, workdir / "echo-vmc.log", 0.0, vmc_arrivals)
    proc_cmd = [
        sys.executable,
        "-m",
        "stream",
        "run",
        "--model",
        str(model_path),
        "--vmc-in",
        "127.0.0.1:0",
        "--vmc-out",
        f"127.0.0.1:{receiver.port}",
        "--lookahead",
        str(lookahead),
        "--idle",
        str(IDLE_S),
    ]
    log("VMC: processor pass")
    proc = run_pass(
        proc_cmd,
        env,
        dgrams,
        fps,
        receiver,
        vmc.BLEND_APPLY,
        workdir / "processor-vmc.log",
        lookahead / fps + IDLE_S,
        vmc_arrivals,
    )
    e_us, e_user, _, _ = wall_us(base, 0, warmup)
    p_us, p_user, _, _ = wall_us(proc, lookahead, warmup)
    return VmcRow(
        channels=take.points,
        components=model.components,
        frames=frames,
        counted=len(p_us),
        lookahead=lookahead,
        lookahead_ms=1000.0 * lookahead / fps,
        datagrams_per_frame=len(dgrams[0]),
        in_datagram_max_bytes=max(len(d) for d in dgrams[0]),
        out_datagram_max_bytes=proc.out_max_bytes,
        clock=proc.clock if proc.clock == base.clock else "mixed",
        echo_p50_us=pct(e_us, 50),
        echo_p99_us=pct(e_us, 99),
        echo_max_us=pct(e_us, 100),
        echo_lost=int(np.isnan(e_us).sum()),
        proc_p50_us=pct(p_us, 50),
        proc_p99_us=pct(p_us, 99),
        proc_max_us=pct(p_us, 100),
        proc_lost=int(np.isnan(p_us).sum()),
        proc_early=int((p_us < 0).sum()),
        ratio_p50=pct(p_us, 50) / pct(e_us, 50),
        ratio_p99=pct(p_us, 99) / pct(e_us, 99),
        echo_user_p50_us=pct(e_user, 50),
        proc_user_p50_us=pct(p_user, 50),
        echo_returncode=base.returncode,
        proc_returncode=proc.returncode,
        proc_log_tail=proc.log_tail,
    )


def format_vmc(row: VmcRow, fps: float) -> str:
    """The VMC path's figures as a short markdown table."""
    head = (
        "path",
        "channels",
        "datagrams/frame",
        "echo p50 us",
        "echo p99 us",
        "processor p50 us",
        "processor p99 us",
        "p50 ratio",
        "lost",
        "lookahead ms",
    )
    body = (
        "VMC",
        str(row.channels),
        str(row.datagrams_per_frame),
        f"{row.echo_p50_us:.0f}",
        f"{row.echo_p99_us:.0f}",
        f"{row.proc_p50_us:.0f}",
        f"{row.proc_p99_us:.0f}",
        f"{row.ratio_p50:.1f}",
        f"{row.echo_lost}/{row.proc_lost}",
        f"{row.lookahead_ms:.0f}",
    )
    widths = [max(len(a), len(b)) for a, b in zip(head, body, strict=True)]
    lines = ["| " + " | ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)) + " |" for line in (head, body)]
    lines.insert(1, "|" + "|".join("-" * (w + 1) + ":" for w in widths) + "|")
    note = (
        f"wall time over 127.0.0.1 from a VMC frame's last datagram (the one with Blend/Apply) in to the last "
        f"datagram of the frame it releases ({row.clock} stamps), {row.counted} frames counted of {row.frames} at "
        f"{fps:g} fps; echo: the same datagrams parsed and sent back by one python-osc process"
    )
    return "\n".join(lines) + "\n\n" + note


# --- output ---------------------------------------------------------------------------------------------


def format_table(rows: list[Row], fps: float) -> str:
    """A markdown table, one row per point count."""
    head = (
        "points",
        "datagrams/frame",
        "echo p50 us",
        "echo p99 us",
        "processor p50 us",
        "processor p99 us",
        "p50 ratio",
        "p99 ratio",
        "lost",
        "lookahead ms",
    )
    body = [
        (
            str(r.points),
            str(r.datagrams_per_frame),
            f"{r.echo_p50_us:.0f}",
            f"{r.echo_p99_us:.0f}",
            f"{r.proc_p50_us:.0f}",
            f"{r.proc_p99_us:.0f}",
            f"{r.ratio_p50:.1f}",
            f"{r.ratio_p99:.1f}",
            f"{r.echo_lost}/{r.proc_lost}",
            f"{r.lookahead_ms:.0f}",
        )
        for r in rows
    ]
    widths = [max(len(line[i]) for line in [head, *body]) for i in range(len(head))]
    lines = ["| " + " | ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)) + " |" for line in [head, *body]]
    lines.insert(1, "|" + "|".join("-" * (w + 1) + ":" for w in widths) + "|")
    r0 = rows[0] if rows else None
    note = (
        f"wall time over 127.0.0.1 from an input frame's last datagram into the loopback to the last datagram "
        f"of the output frame it releases ({r0.clock if r0 else '-'} stamps), {r0.counted if r0 else 0} frames "
        f"counted of {r0.frames if r0 else 0} at {fps:g} fps; echo: python-osc parse and re-send of the same "
        f"datagrams in its own process; lost: frames echo/processor; the lookahead (L / fps) comes on top "
        f"by design"
    )
    return "\n".join(lines) + "\n\n" + note


def save_json(path: str, meta: dict, rows: list[Row], vmc_rows: list[VmcRow] | None = None) -> None:
    """``{"meta": ..., "rows": [...], "vmc_rows": [...]}``; a figure with nothing to measure (NaN) is null."""

    def clean(rows: list) -> list[dict]:
        return [
            {k: None if isinstance(v, float) and not np.isfinite(v) else v for k, v in asdict(r).items()} for r in rows
        ]

    write_json(path, {"meta": meta, "rows": clean(rows), "vmc_rows": clean(vmc_rows or [])}, allow_nan=False)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["echo"]:
        return echo_main(argv[1:])
    p = tool_parser(__doc__)
    p.add_argument("--frames", type=int, default=600, help="frames sent per pass (default: %(default)s)")
    p.add_argument("--warmup", type=int, default=60, help="first input frames not counted (default: %(default)s)")
    p.add_argument(
        "--paths",
        default=",".join(PATHS),
        metavar="PATH,...",
        help="osc (the point counts over /face/frame), vmc (52 weights over VMC) (default: %(default)s)",
    )
    add_common_arguments(
        p,
        fps={"default": FPS, "help": "send rate (default: %(default)s)"},
        points={"default": DEFAULT_POINTS},
        lookahead={"default": LOOKAHEAD},
        seed=True,
        json=True,
    )
    args = p.parse_args(argv)
    paths = [x.strip() for x in args.paths.split(",") if x.strip()]
    if not paths or set(paths) - set(PATHS):
        p.error(f"--paths takes {' and '.join(PATHS)}, got {args.paths!r}")
    if args.lookahead < 1:
        p.error(f"--lookahead must be at least 1, got {args.lookahead}")
    if not 0 <= args.warmup < args.frames - args.lookahead - 10:
        p.error(
            f"--warmup must be 0 .. frames - lookahead - 11 = {args.frames - args.lookahead - 11}, got {args.warmup}"
        )
    if not 1.0 <= args.fps <= 1000.0:
        p.error(f"--fps must be 1 .. 1000, got {args.fps}")
    meta = {
        "argv": ["bench_io.py", *argv],
        "python": platform.python_version(),
        "numpy": np.__version__,
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "loadavg_before": os.getloadavg(),
        "seed": args.seed,
        "fps": args.fps,
        "warmup": args.warmup,
        "max_datagram": MAX_DATAGRAM,
        "profiled": bool(os.environ.get(PROFILE_ENV)),
    }
    rows: list[Row] = []
    vmc_rows: list[VmcRow] = []
    receiver = Receiver()
    try:
        with tempfile.TemporaryDirectory(prefix="bench_io-") as tmp:
            for points in args.points if "osc" in paths else []:
                rows.append(
                    bench_points(
                        points, args.frames, args.lookahead, args.fps, args.warmup, args.seed, receiver, Path(tmp), log
                    )
                )
                if args.json:  # after every size, so a run cut short keeps the sizes before
                    save_json(args.json, {**meta, "loadavg_after": os.getloadavg()}, rows)
            if "vmc" in paths:
                vmc_rows.append(
                    bench_vmc(args.frames, args.lookahead, args.fps, args.warmup, args.seed, receiver, Path(tmp), log)
                )
                if args.json:
                    save_json(args.json, {**meta, "loadavg_after": os.getloadavg()}, rows, vmc_rows)
    finally:
        receiver.close()
    if rows:
        print(format_table(rows, args.fps))
    for row in vmc_rows:
        print(("\n" if rows else "") + format_vmc(row, args.fps))
    return 0


if __name__ == "__main__":
    sys.exit(main())
