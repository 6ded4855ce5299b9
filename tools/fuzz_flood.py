"""Benchmark: a flood of hostile datagrams beside a 60 fps sender, ``python -m tools.fuzz_flood --flood RATE``.

Two measurements, each against a clean baseline taken in the same run:

- CPU per datagram by kind, in this process (``time.thread_time_ns`` around each ``feed``): every kind of
  ``tools.fuzz_osc.KINDS`` (the bundle of empty bundles among them) fed to a ``FaceSource`` that follows the sender,
  from the sender's own address (read in full, the worst case) and from another (counted unread), beside a valid
  frame's datagram; and VMC's (a frame of 80 names never seen, 8 KB bundles of 200 clips and of 113 bones, the
  largest bundles taken, of clips and of bones) fed to a ``VmcSource``, beside a frame of the 52 ARKit clips.
- End to end: ``python -m stream run --osc-in ... --osc-out ...`` in its own process is sent the sample take at 60
  frames a second in real time (``--seconds`` of it), once alone (the clean run) and once with ``RATE`` hostile
  datagrams a second from another socket (``--flood-from other``, a process of its own; ``sender`` sends them from
  the sender's own socket instead), every kind in turn. The outputs come back with the kernel's arrival stamps;
  each output frame's latency is from the send of input ``k + L``, which releases output ``k``. Reported: the valid
  frames lost or different from the clean run's (time, positions, components and plans, to the bit), latency p50,
  p99 and max beside the clean run's, the processor's CPU per hostile datagram (its thread's ``schedstat`` beyond
  the clean run's), and whether every datagram it received was counted (the last ``/anticipation/stats`` against
  what was sent, less the kernel's drops of its socket).

The checks (``--check`` exits 1 when one fails): every valid frame equal to the clean run's; latency p99 within 2
frames of the clean run's; no hostile datagram over ``--limit-ms`` (0.5) of CPU, by kind; every datagram
counted.
Everything goes over 127.0.0.1, every wait is bounded and the processor is killed at the end in any case.

    python -m tools.fuzz_flood --flood 20000 [--seconds 4] [--flood-from other|sender] [--json OUT] [--check]
"""

from __future__ import annotations

import gc
import math
import multiprocessing
import os
import platform
import select
import socket
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from tools import fuzz_osc as fz
from tools.common import add_common_arguments, tool_parser

SENDER = ("127.0.0.1", 40000)  # the followed sender, in this process's measurements
OTHER = ("127.0.0.1", 40001)
PER_KIND = 200  # datagrams of each kind measured in this process
VALID = ("valid_frame", "vmc_valid_frame")  # the baselines (a frame's own work), not floods


# --- CPU per datagram, in this process -------------------------------------------------------------------------


def _cost(feed, datagrams: list[bytes]) -> list[float]:
    """Microseconds of this thread's CPU for each ``feed(datagram)`` (what was made before out of the collector's
    way, as ``stream.serve`` has it)."""
    gc.collect()
    gc.freeze()
    out = []
    for d in datagrams:
        view = memoryview(d)
        t0 = time.thread_time_ns()
        feed(view)
        out.append((time.thread_time_ns() - t0) / 1e3)
    return out


def _stats(us: list[float]) -> dict[str, float]:
    return {"p50": fz.pct(us, 50), "p99": fz.pct(us, 99), "max": max(us, default=math.nan), "n": len(us)}


def face_costs(positions: np.ndarray, seed: int, encode) -> dict[str, dict]:
    """Per kind, the CPU of a followed ``FaceSource``'s ``feed``: read (from the sender) and unread (from another)."""
    from stream.osc.source import FaceSource

    points = positions.shape[1]
    source = FaceSource(points, 1e3 * max(1.0, float(np.abs(positions).max())))
    t = [0.0]

    def feed(sender, dt=1e-4):
        def one(view):
            t[0] += dt
            source.feed(view, sender, t[0])

        return one

    valid = [d for k in range(len(positions)) for d in encode(k, k / 60, positions[k], fz.MAX_UDP)]
    _cost(feed(SENDER, 1 / 60), valid[:3])  # followed from the third, as at 60 frames a second
    out = {"valid_frame": {"read": _stats(_cost(feed(SENDER, 1 / 60), valid[3:])), "unread": None}}
    half = points // 2
    layout = ((0, half), (half, points - half))
    for kind in fz.KINDS:
        rng = fz.kind_rng(seed, kind.name)
        made = []
        for i in range(PER_KIND):
            k = (i * 7) % len(positions)
            ctx = fz.Context(k, points, positions[k].astype(np.float32), k / 60, (valid[k - 1],) if k else (),
                             layout, kind.mid_frame, i)  # fmt: skip
            made.append(kind.make(rng, ctx).data)
        out[kind.name] = {"read": _stats(_cost(feed(SENDER), made)), "unread": _stats(_cost(feed(OTHER), made))}
    return out


def vmc_costs() -> dict[str, dict]:
    """VMC's floods on a followed ``VmcSource``: read from the sender, unread from another, beside a valid frame."""
    from offline.blendshapes import ARKIT_NAMES
    from stream.vmc import messages as vmc
    from stream.vmc.link import VmcSource

    source = VmcSource(list(ARKIT_NAMES))
    t = [0.0]

    def feed(sender, dt=1e-4):
        def one(view):
            t[0] += dt
            source.feed(view, sender, t[0])

        return one

    rng = np.random.default_rng(7)
    frames = [d for _ in range(PER_KIND) for d in vmc.encode_frame(ARKIT_NAMES, rng.random(52), 0.0)]
    step = 1 / 60 / (len(frames) // PER_KIND)  # a frame's datagrams at 60 frames a second
    _cost(feed(SENDER, step), frames[:12])  # followed
    names = (f"clip{k}" for k in range(10**6))
    unknown = [b"".join(vmc.encode_frame([next(names) for _ in range(80)], np.full(80, 0.5), 0.0, max_bundle=8192))
               for _ in range(PER_KIND)]  # fmt: skip
    blends = vmc._pack([vmc.blend_message(f"x{k}", 0.5).dgram for k in range(200)], 8192)[:1] * PER_KIND
    bones = vmc.encode_messages([(vmc.BONE_POS, [f"b{k}", 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0]) for k in range(113)],
                                8192)[:1] * PER_KIND  # fmt: skip
    widest = vmc._pack([vmc.blend_message(f"y{k}", 0.5).dgram for k in range(vmc.MAX_MESSAGES - 1)]
                       + [vmc.apply_message().dgram], 8192)[:1] * PER_KIND  # fmt: skip
    skeleton = vmc.encode_messages([(vmc.BONE_POS, [f"b{k}", 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0])
                                    for k in range(vmc.MAX_MESSAGES)], 8192)[:1] * PER_KIND  # fmt: skip
    out = {"vmc_valid_frame": {"read": _stats(_cost(feed(SENDER, step), frames)), "unread": None}}
    for name, made in (("vmc_new_names", unknown), ("vmc_8k_clips", blends), ("vmc_8k_bones", bones),
                       ("vmc_widest_clips", widest), ("vmc_widest_bones", skeleton)):  # fmt: skip
        out[name] = {"read": _stats(_cost(feed(SENDER), made)), "unread": _stats(_cost(feed(OTHER), made))}
    return out


# --- end to end ------------------------------------------------------------------------------------------------


def hostile_pool(positions: np.ndarray, frames: list[list[bytes]], seed: int, per_kind: int) -> list[bytes]:
    """`per_kind` datagrams of every kind, the kinds in turn, each from its own seeded generator, their contexts
    spread over the stream."""
    points = positions.shape[1]
    half = points // 2
    layout = ((0, half), (half, points - half))
    made: list[list[bytes]] = []
    for kind in fz.KINDS:
        rng = fz.kind_rng(seed + 1, kind.name)
        mine = []
        for i in range(per_kind):
            k = (i * 11) % len(frames)
            ctx = fz.Context(k, points, positions[k], k / 60, tuple(frames[k - 1]) if k else (), layout,
                             kind.mid_frame, i)  # fmt: skip
            mine.append(kind.make(rng, ctx).data)
        made.append(mine)
    return [made[j][i] for i in range(per_kind) for j in range(len(made))]


@dataclass
class StreamRun:
    """One run of the stream: its outputs, their latencies, the processor's CPU and counts."""

    name: str
    outputs: dict[int, tuple] = field(default_factory=dict)
    latency_ms: list[float] = field(default_factory=list)
    cpu_s: float = math.nan
    hostile_sent: int = 0
    send_errors: int = 0
    kernel_drops: int = 0
    counted: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    exit: int | None = None
    problem: str = ""


def stream_run(name, model: Path, frames, end: bytes, lookahead: int, fps: float, workdir: Path,
               pool: list[bytes] | None, rate: float, from_sender: bool) -> StreamRun:  # fmt: skip
    """The take through a fresh processor at `fps` in real time, with `rate` datagrams a second of `pool` beside
    it (None: alone)."""
    res = StreamRun(name)
    outputs = fz.Outputs()
    port = fz.free_port()
    cmd = [sys.executable, "-m", "stream", "run", "--model", str(model), "--osc-in", f"127.0.0.1:{port}",
           "--osc-out", f"127.0.0.1:{outputs.port}", "--lookahead", str(lookahead), "--idle", "30"]  # fmt: skip
    child = fz.Child(cmd, workdir / f"{name}.log")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target = ("127.0.0.1", port)
    flood = None
    try:
        why = child.wait_listening(port, fz.START_TIMEOUT_S)
        if why is not None:
            res.problem = why
            return res
        mon = child.mon
        assert mon is not None
        cpu0 = mon.sched()[0]
        start = time.monotonic() + 0.3
        if pool is not None:
            queue: multiprocessing.Queue = multiprocessing.get_context("fork").Queue()
            args = (pool, rate, start, start + len(frames) / fps, target, sock if from_sender else None, queue)
            flood = multiprocessing.get_context("fork").Process(target=_flood_main, args=args, daemon=True)
            flood.start()
        sent_ns: dict[int, int] = {}
        for k, dgrams in enumerate(frames):
            due = start + k / fps
            while (left := due - time.monotonic()) > 0:
                outputs.poll()
                select.select([outputs.sock], [], [], min(left, 0.004))
            for d in dgrams:
                sock.sendto(d, target)
            sent_ns[k] = time.time_ns()
            outputs.poll()
        if flood is not None:
            flood.join(timeout=30)
            res.hostile_sent, res.send_errors = queue.get(timeout=10)
        q = mon.queue()
        res.kernel_drops = q[1] if q else 0
        res.cpu_s = (mon.sched()[0] - cpu0) / 1e9  # the stream's, before the flush at the end
        sock.sendto(end, target)
        deadline = time.monotonic() + 60
        while child.proc.poll() is None and time.monotonic() < deadline:
            outputs.poll()
            select.select([outputs.sock], [], [], 0.05)
        time.sleep(0.05)
        outputs.poll()
        res.exit = child.proc.poll()
        for j in range(len(frames)):
            out = outputs.complete(j)
            if out is None:
                continue
            res.outputs[j] = out.key()
            if j + lookahead in sent_ns and out.done_ns is not None:
                res.latency_ms.append((out.done_ns - sent_ns[j + lookahead]) / 1e6)
        stats = outputs.stats or []
        res.dropped = {str(r): int(n) for r, n in zip(stats[2::2], stats[3::2], strict=False) if n}
        res.counted = sum(res.dropped.values())
    finally:
        if flood is not None and flood.is_alive():
            flood.kill()
        child.stop()
        outputs.close()
        sock.close()
    return res


def _flood_main(pool, rate, start, stop, target, sock, queue) -> None:
    """A process of its own: `rate` datagrams a second of `pool` in turn to `target` from `start` to `stop`
    (``time.monotonic``), from `sock` (None: a socket of its own); puts (sent, errors) on `queue`."""
    n = errors = 0
    sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    while time.monotonic() < start:
        time.sleep(0.001)
    while (now := time.monotonic()) < stop:
        due = int((now - start) * rate)
        while n < due:
            try:
                sock.sendto(pool[n % len(pool)], target)
            except OSError:
                errors += 1
            n += 1
        time.sleep(0.0005)
    queue.put((n, errors))


# --- the report ------------------------------------------------------------------------------------------------


def verdicts(clean: StreamRun, flooded: StreamRun, costs: dict, frames: int, fps: float, limit_ms: float) -> dict:
    equal = sum(1 for j, key in clean.outputs.items() if flooded.outputs.get(j) == key)
    lost = frames - equal
    p99c, p99f = fz.pct(clean.latency_ms, 99), fz.pct(flooded.latency_ms, 99)
    slack = 2000.0 / fps
    worst = max(
        ((v["max"], name, side) for name, c in costs.items() for side, v in c.items() if v and name not in VALID),
        default=None,
    )
    received = flooded.hostile_sent - flooded.send_errors - flooded.kernel_drops
    return {
        "frames": {"pass": len(clean.outputs) == frames and lost == 0,
                   "detail": f"{equal} / {frames} equal to the clean run's ({len(flooded.outputs)} came)"},
        "on_time": {"pass": p99f <= p99c + slack,
                    "detail": f"latency p99 {p99f:.2f} ms, the clean run's {p99c:.2f} ms (2 frames: {slack:.1f} ms)"},
        "cost": {"pass": worst is not None and worst[0] <= 1e3 * limit_ms,
                 "detail": "worst {:.0f} us of CPU ({}, {})".format(*worst) if worst else "not measured"},
        "counted": {"pass": flooded.counted >= received and flooded.kernel_drops == 0,
                    "detail": f"{flooded.counted} counted of {received} received ({flooded.kernel_drops} dropped "
                              f"by the kernel, {flooded.send_errors} not sent)"},
    }  # fmt: skip


def print_report(report: dict, out) -> None:
    cfg, clean, flooded = report["config"], report["clean"], report["flood"]
    print(f"flood: {cfg['rate']:g} hostile datagrams/s from {cfg['flood_from']} beside a {cfg['fps']:g} fps sender, "
          f"{cfg['frames']} frames, lookahead {cfg['lookahead']}", file=out)  # fmt: skip
    print("\n| run | latency p50 / p99 / max ms | processor CPU s | hostile sent | kernel drops | counted |", file=out)
    print("|---|---|---|---|---|---|", file=out)
    for r in (clean, flooded):
        lat = r["latency_ms"]
        print(f"| {r['name']} | {lat[0]:.2f} / {lat[1]:.2f} / {lat[2]:.2f} | {r['cpu_s']:.2f} | {r['hostile_sent']} "
              f"| {r['kernel_drops']} | {r['counted']} |", file=out)  # fmt: skip
    print(f"\nprocessor CPU per hostile datagram: {report['cpu_per_hostile_us']:.1f} us", file=out)
    print("\n| kind | read: p50 / p99 / max us | unread: p50 / p99 / max us | x valid (p50) |", file=out)
    print("|---|---|---|---|", file=out)
    base = report["costs"]["valid_frame"]["read"]["p50"]
    vbase = report["costs"].get("vmc_valid_frame", {}).get("read", {}).get("p50", base)
    for name, c in report["costs"].items():
        r, u = c["read"], c["unread"]
        ref = vbase if name.startswith("vmc") else base
        unread = f"{u['p50']:.1f} / {u['p99']:.1f} / {u['max']:.1f}" if u else "-"
        print(f"| {name} | {r['p50']:.1f} / {r['p99']:.1f} / {r['max']:.1f} | {unread} | {r['p50'] / ref:.2f} |",
              file=out)  # fmt: skip
    print("\n| check | result |\n|---|---|", file=out)
    for name, c in report["checks"].items():
        print(f"| {name} | {'PASS' if c['pass'] else 'FAIL'}: {c['detail']} |", file=out)


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.fuzz_flood [--flood RATE] [--seconds S] [--flood-from other|sender] [OPTIONS]``."""
    p = tool_parser(__doc__)
    p.add_argument("--take", type=Path, default=fz.SAMPLE, help="the real take streamed (default: the bundled sample)")
    p.add_argument(
        "--flood",
        type=float,
        default=20_000.0,
        metavar="RATE",
        help="hostile datagrams a second, of every kind, beside a 60 fps sender (default: %(default)g)",
    )
    p.add_argument("--seconds", type=float, default=4.0, help="seconds of stream (default: %(default)s)")
    p.add_argument(
        "--flood-from",
        choices=("other", "sender"),
        default="other",
        help="the flood from another socket, or from the sender's own (default: %(default)s)",
    )
    p.add_argument("--limit-ms", type=float, default=0.5, help="CPU per datagram allowed (default: %(default)s)")
    p.add_argument(
        "--chunk-bytes",
        type=int,
        default=8192,
        help="largest input datagram of a valid frame (default: %(default)s, a frame a datagram)",
    )
    add_common_arguments(
        p,
        model={"type": Path, "help": "a model from 'python -m stream calibrate' (default: calibrate one on the take)"},
        stabilize={"help": f"calibration references (default for the sample: {fz.SAMPLE_REFS})"},
        lookahead={"help": "L in frames (default: 0.3 s at the take's rate)"},
        seed={"help": "(default: %(default)s)"},
        json={"type": Path, "help": "also write the figures as JSON"},
        check=True,
    )
    args = p.parse_args(argv)
    if not args.flood > 0 or not args.seconds > 0:
        p.error("--flood and --seconds must be positive")
    for option, path in (("--take", args.take), ("--model", args.model)):
        if path is not None and not path.is_file():
            p.error(f"{option} {path}: no such file")
    return run(args)


def run(args) -> int:
    """The flood benchmark with `args` as `main` parses them (``--flood``, ``--seconds``, ``--flood-from``,
    ``--take``, ``--model``, ``--stabilize``, ``--lookahead``, ``--seed``, ``--limit-ms``, ``--json``, ``--check``)."""
    import tempfile

    started = time.monotonic()
    encode, encode_end, _, where = fz.project_codec()
    positions, fps_take, _ = fz.read_positions(args.take)
    fps = 60.0
    lookahead = args.lookahead or max(math.ceil(0.3 * fps_take - 1e-9), 4)
    count = int(round(args.seconds * fps))
    limit_ms = args.limit_ms
    with tempfile.TemporaryDirectory(prefix="fuzz_flood-") as tmp:
        workdir = Path(tmp)
        model = args.model.resolve() if args.model else workdir / "model.npz"
        if args.model is None:
            refs = args.stabilize or (fz.SAMPLE_REFS if args.take.resolve() == fz.SAMPLE.resolve() else None)
            why = fz.calibrate(args.take, model, refs, 120.0)
            if why:
                print(f"fuzz_flood: cannot learn a model: {why}", file=sys.stderr)
                return 1 if args.check else 0
        frames, _, stream_positions, _ = fz.stream_frames(positions, count, fps_take, encode, args.chunk_bytes)
        fz_log = lambda msg: print(f"[{time.monotonic() - started:6.1f} s] {msg}", file=sys.stderr, flush=True)  # noqa: E731
        fz_log("CPU per datagram by kind, in this process")
        costs = face_costs(stream_positions.astype(np.float64), args.seed, encode) | vmc_costs()
        pool = hostile_pool(stream_positions, frames, args.seed, max(1, min(400, int(args.flood) // 50)))
        fz_log(f"clean run: {count} frames at {fps:g} fps")
        clean = stream_run("clean", model, frames, encode_end(), lookahead, fps, workdir, None, 0.0, False)
        fz_log(f"flood run: {args.flood:g} datagrams/s from {args.flood_from} ({len(pool)} in the pool)")
        flooded = stream_run("flood", model, frames, encode_end(), lookahead, fps, workdir, pool, float(args.flood),
                             args.flood_from == "sender")  # fmt: skip
        for r in (clean, flooded):
            if r.problem or r.exit != 0:
                fz_log(f"{r.name}: {r.problem or f'exit {r.exit}'}: {fz.log_tail(workdir / f'{r.name}.log', 1500)}")
    extra_s = flooded.cpu_s - clean.cpu_s
    report = {
        "meta": {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count(),
                 "loadavg": os.getloadavg(), "encoder": where, "seconds": time.monotonic() - started},
        "config": {"rate": float(args.flood), "flood_from": args.flood_from, "fps": fps, "frames": count,
                   "lookahead": lookahead, "seed": args.seed, "limit_ms": limit_ms},
        "clean": _run_json(clean),
        "flood": _run_json(flooded),
        "cpu_per_hostile_us": 1e6 * extra_s / flooded.hostile_sent if flooded.hostile_sent else math.nan,
        "costs": costs,
        "checks": verdicts(clean, flooded, costs, count, fps, limit_ms),
    }  # fmt: skip
    print_report(report, sys.stdout)
    if args.json:
        import json

        args.json.write_text(json.dumps(fz._clean_floats(report), indent=1))
    return 1 if args.check and not all(c["pass"] for c in report["checks"].values()) else 0


def _run_json(r: StreamRun) -> dict:
    out = asdict(r)
    out.pop("outputs")
    lat = r.latency_ms
    out["latency_ms"] = [fz.pct(lat, 50), fz.pct(lat, 99), max(lat, default=math.nan)]
    out["frames_out"] = len(r.outputs)
    return out


if __name__ == "__main__":
    sys.exit(main())
