"""Benchmark: ``python -m offline batch`` on the local Dask cluster against the same takes one after another.

Writes ``--takes`` synthetic takes (``tools.bench_offline``'s, seeds 0, 1, ...) as ``.npz`` into a temporary
folder, then, in the same run, three ways:

- **one process**: each take through :func:`offline.batch.run_take` (read, anticipate, write the output take and
  its report) one after another in this process;
- **batch, steady state** (gated): the whole folder through ``offline.batch.main --scheduler ADDRESS`` on a local
  cluster started beforehand exactly as batch starts its own (`offline.batch.engine.start`: one one-thread worker
  process per core) and warmed (every worker has run one small take: its imports done, its allocator warm, as
  this process is for the serial run). This is the throughput of a shoot of many takes, whose cluster start is
  paid once;
- **batch, end to end** (for information): ``offline.batch.main --workers N`` as a user runs it, the cluster's
  start (worker processes importing numpy, scipy and the pipeline) and stop included; with 24 takes of a
  second these fixed seconds are a large share.

The floor to beat: a steady-state throughput at least 0.8 x the core count that of one process (1.6x on 2
cores). The outputs of every run must be the same bytes. The workers' own seconds per take (``batch.json``) are
reported beside the serial ones: their ratio is what running N takes at once costs each (memory bandwidth,
shared caches), and the rest of the steady wall time is Dask's scheduling. With ``--repeat N`` (default 3) each
way runs N times, in turn, and the best time of each counts (the machine may be shared).

Run from the repository root (as a module: it imports ``tools.bench_offline`` and ``tools.common``)::

    python -m tools.bench_batch [--takes 24] [--size 3000x468] [--workers N] [--repeat N] [--json OUT]
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from offline import batch
from offline.batch import engine
from offline.formats import write_take
from tools.bench_offline import synthetic_take
from tools.common import add_common_arguments, log, parse_sizes, run_meta, tool_parser, write_json

FLOOR = 0.8  # throughput at least this many times the core count that of one process


def make_takes(folder: Path, count: int, frames: int, points: int, log) -> list[Path]:
    """``count`` synthetic takes ``take_00.npz ...`` of `frames` x `points` in `folder`."""
    paths = []
    for seed in range(count):
        take = synthetic_take(frames, points, seed=seed)
        path = folder / f"take_{seed:02d}.npz"
        write_take(path, take.positions, take.fps, take.names, take.units)
        paths.append(path)
    log(f"wrote {count} takes of {frames} x {points} into {folder}")
    return paths


def serial(paths: list[Path], outdir: Path) -> tuple[float, list[dict]]:
    """Every take through `offline.batch.run_take` in this process, one after another: (seconds, summaries)."""
    job, _, _ = batch.job_from(batch.parser().parse_args([str(paths[0].parent), "-o", str(outdir)]))
    t0 = time.perf_counter()
    out = [
        batch.run_take(str(p), {"take": str(outdir / p.name), "report": str(outdir / (p.name + ".report.json"))}, job)
        for p in paths
    ]
    return time.perf_counter() - t0, out


def differing(a: Path, b: Path, names: list[str]) -> list[str]:
    """The files of `names` whose bytes differ between folders `a` and `b`."""
    return [n for n in names if (a / n).read_bytes() != (b / n).read_bytes()]


def warm_cluster(workers: int, folder: Path, log):
    """A local cluster as batch starts its own, every worker having run one small take: (client, cluster)."""
    take = synthetic_take(600, 30, seed=99)
    source = folder / "warm.npz"
    write_take(source, take.positions, take.fps, take.names, take.units)
    args = batch.parser().parse_args([str(source), "-o", str(folder), "--workers", str(workers), "--quiet"])
    t0 = time.perf_counter()
    client, cluster, _ = engine.start(args)
    job = batch.job_from(args)[0]
    outputs = {"take": str(folder / "warm_out.npz"), "report": str(folder / "warm_out.npz.report.json")}
    done = client.run(batch.run_take, str(source), outputs, job)  # on every worker
    if any(r["status"] != "ok" for r in done.values()):
        raise RuntimeError(f"warming the cluster failed: {done}")
    log(f"cluster of {workers} workers started and warmed in {time.perf_counter() - t0:.2f} s")
    return client, cluster


def run_batch(argv: list[str], outdir: Path) -> tuple[float, dict]:
    """``offline.batch.main(argv)`` timed: (seconds, its batch.json)."""
    t0 = time.perf_counter()
    code = batch.main(argv)
    seconds = time.perf_counter() - t0
    if code != 0:
        raise RuntimeError(f"batch {' '.join(argv)} exited {code}")
    return seconds, json.loads((outdir / batch.SUMMARY_JSON).read_text())


def main(argv: list[str] | None = None) -> int:
    p = tool_parser(__doc__)
    p.add_argument("--takes", type=int, default=24, help="how many takes (default: %(default)s)")
    p.add_argument(
        "--size",
        type=parse_sizes,
        default=parse_sizes("3000x468"),
        metavar="TxN",
        help="frames x points of each take (default: 3000x468)",
    )
    p.add_argument("--workers", type=int, default=None, help="local workers (default: one per core)")
    add_common_arguments(
        p,
        repeat={"default": 3, "help": "best of N runs of each (default: %(default)s)"},
        json=True,
        check={"help": "exit 1 when the steady state is below the floor or the outputs differ"},
    )
    args = p.parse_args(argv)
    if args.takes < 1 or args.repeat < 1:
        p.error(f"--takes and --repeat must be at least 1, got {args.takes} and {args.repeat}")
    (frames, points), cores = args.size[0], len(os.sched_getaffinity(0))
    workers = args.workers or cores
    meta = run_meta(
        "bench_batch.py",
        argv,
        takes=args.takes,
        frames=frames,
        points=points,
        cores=cores,
        workers=workers,
        floor=FLOOR,
        repeat=args.repeat,
    )
    best = {"serial": (float("inf"), None), "steady": (float("inf"), None), "wall": (float("inf"), None)}
    same = True
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        root = Path(tmp)
        for sub in ("in", "warm"):
            (root / sub).mkdir()
        paths = make_takes(root / "in", args.takes, frames, points, log)
        names = [n for p in paths for n in (p.name, p.name + ".report.json")]
        for rep in range(args.repeat):  # each way in turn, nothing else of this run alive; the best of each counts
            (root / "serial").mkdir()
            seconds, summaries = serial(paths, root / "serial")
            best["serial"] = min(best["serial"], (seconds, summaries), key=lambda b: b[0])
            log(f"[{rep + 1}/{args.repeat}] one process: {seconds:.2f} s")
            for way in ("steady", "wall"):
                out = root / way
                argv = [str(root / "in"), "-o", str(out), "--quiet"]
                if way == "wall":
                    seconds, summary = run_batch([*argv, "--workers", str(workers)], out)
                else:
                    client, cluster = warm_cluster(workers, root / "warm", log)  # before the clock starts
                    try:
                        seconds, summary = run_batch([*argv, "--scheduler", cluster.scheduler_address], out)
                    finally:
                        client.close()
                        cluster.close()
                log(f"[{rep + 1}/{args.repeat}] batch, {way}: {seconds:.2f} s")
                differ = differing(root / "serial", out, names)
                if differ:
                    log(
                        f"[{rep + 1}/{args.repeat}] batch, {way}: {len(differ)} files differ from one process's: "
                        f"{', '.join(differ[:4])}"
                    )
                same = same and not differ
                best[way] = min(best[way], (seconds, summary), key=lambda b: b[0])
                shutil.rmtree(out)
            shutil.rmtree(root / "serial")
    (serial_s, summaries), (steady_s, steady), (wall_s, wall) = best["serial"], best["steady"], best["wall"]
    floor = FLOOR * cores
    serial_compute = sum(s["seconds"] for s in summaries)
    worker_compute = sum(t["seconds"] for t in steady["takes"])
    figures = {
        "serial_s": round(serial_s, 3),
        "steady_s": round(steady_s, 3),
        "wall_s": round(wall_s, 3),
        "steady_ratio": round(serial_s / steady_s, 3),
        "wall_ratio": round(serial_s / wall_s, 3),
        "floor": floor,
        "pass": serial_s / steady_s >= floor,
        "same_outputs": same,
        "serial_takes_per_s": round(args.takes / serial_s, 3),
        "steady_takes_per_s": round(args.takes / steady_s, 3),
        "wall_takes_per_s": round(args.takes / wall_s, 3),
        "wall_phases_s": wall["phases_s"],
        "steady_phases_s": steady["phases_s"],
        "serial_take_s": round(serial_compute / args.takes, 4),
        "worker_take_s": round(worker_compute / args.takes, 4),
        "per_take_slowdown": round(worker_compute / serial_compute, 3),
        "compute_bound_ratio": round(serial_s / (worker_compute / workers), 3),
        "serial_peak_mb": max(s["worker_peak_mb"] for s in summaries),
        "worker_peak_mb": max(t["worker_peak_mb"] for t in steady["takes"] if t.get("worker_peak_mb") is not None),
    }
    phases = wall["phases_s"]
    print(f"{args.takes} takes of {frames} x {points} on {cores} cores ({workers} workers), best of {args.repeat}:")
    print(
        f"  one process            {serial_s:7.2f} s  {figures['serial_takes_per_s']:.2f} takes/s  "
        f"{figures['serial_take_s']:.3f} s a take, peak {figures['serial_peak_mb']:.0f} MB"
    )
    print(
        f"  batch, steady state    {steady_s:7.2f} s  {figures['steady_takes_per_s']:.2f} takes/s  "
        f"{figures['worker_take_s']:.3f} s a take in a worker, peak {figures['worker_peak_mb']:.0f} MB a worker"
    )
    print(
        f"  batch, end to end      {wall_s:7.2f} s  {figures['wall_takes_per_s']:.2f} takes/s  (cluster start "
        f"{phases['start']:.2f} s, takes {phases['takes']:.2f} s, stop {phases['stop']:.2f} s)"
    )
    print(
        f"  a take costs {figures['per_take_slowdown']:.2f}x its serial seconds when {workers} run at once; the "
        f"workers' own seconds alone would give {figures['compute_bound_ratio']:.2f}x"
    )
    print(f"  end to end   {serial_s / wall_s:.3f}x one process (cluster start and stop included; not gated)")
    print(
        f"  throughput   {serial_s / steady_s:.3f}x one process in the steady state (floor {FLOOR:g} x {cores} "
        f"cores = {floor:.2f}x): {'PASS' if figures['pass'] else 'FAIL'}; outputs "
        f"{'the same bytes' if same else 'DIFFER'}"
    )
    before, after = meta["loadavg_before"][0], os.getloadavg()[0]
    print(
        f"  load average {before:.2f} before, {after:.2f} after"
        + (f" (other jobs on the {cores} cores: the parallel runs lose most)" if max(before, after) > 0.5 else "")
    )
    if args.json:
        write_json(args.json, {"meta": {**meta, "loadavg_after": os.getloadavg()}, "figures": figures})
    return 1 if args.check and not (figures["pass"] and same) else 0


if __name__ == "__main__":
    sys.exit(main())
