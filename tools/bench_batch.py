"""Benchmark: ``python -m offline batch`` on the local Dask cluster against the same takes one after another.

Writes ``--takes`` synthetic takes (``tools/bench_offline.py``'s, seeds 0, 1, ...) as ``.npz`` into a temporary
folder, then, in the same run: each take through :func:`offline.batch.run_take` (read, anticipate, write the
output take and its report) one after another in this process, and the whole folder through
``offline.batch.main`` on a local cluster of one worker per core, end to end (cluster start and shutdown
included). The floor to beat: a throughput at least 0.8 x the core count that of the serial run (1.6x on 2
cores). The outputs of both runs must be the same bytes. With ``--repeat N`` both run N times, alternately,
and the best time of each counts (the machine may be shared).

    PYTHONPATH=. python tools/bench_batch.py [--takes 24] [--size 3000x468] [--workers N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_offline import parse_sizes, run_meta, synthetic_take  # noqa: E402

from offline import batch  # noqa: E402
from offline.formats import write_take  # noqa: E402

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


def same_outputs(a: Path, b: Path, names: list[str]) -> bool:
    return all((a / n).read_bytes() == (b / n).read_bytes() for n in names)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--takes", type=int, default=24, help="how many takes (default: %(default)s)")
    p.add_argument(
        "--size",
        type=parse_sizes,
        default=parse_sizes("3000x468"),
        metavar="TxN",
        help="frames x points of each take (default: 3000x468)",
    )
    p.add_argument("--workers", type=int, default=None, help="local workers (default: one per core)")
    p.add_argument("--repeat", type=int, default=1, metavar="N", help="best of N runs of each (default: %(default)s)")
    p.add_argument("--json", metavar="OUT", default=None, help="also save the figures as JSON")
    p.add_argument("--check", action="store_true", help="exit 1 below the floor or when the outputs differ")
    args = p.parse_args(argv)
    if args.takes < 1 or args.repeat < 1:
        p.error(f"--takes and --repeat must be at least 1, got {args.takes} and {args.repeat}")
    (frames, points), cores = args.size[0], len(os.sched_getaffinity(0))
    workers = args.workers or cores

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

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
    serial_s = batch_s = float("inf")
    same = True
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        root = Path(tmp)
        (root / "in").mkdir()
        paths = make_takes(root / "in", args.takes, frames, points, log)
        names = [n for p in paths for n in (p.name, p.name + ".report.json")]
        for rep in range(args.repeat):  # one process, then the batch, each time; the best of each counts
            (root / "serial").mkdir()
            seconds, summaries = serial(paths, root / "serial")
            serial_s = min(serial_s, seconds)
            log(f"[{rep + 1}/{args.repeat}] one process: {seconds:.2f} s")
            t0 = time.perf_counter()
            code = batch.main([str(root / "in"), "-o", str(root / "batch"), "--workers", str(workers), "--quiet"])
            seconds = time.perf_counter() - t0
            log(f"[{rep + 1}/{args.repeat}] batch on {workers} workers: {seconds:.2f} s (exit status {code})")
            if code != 0:
                return 1
            same = same and same_outputs(root / "serial", root / "batch", names)
            if seconds < batch_s:
                batch_s, summary = seconds, json.loads((root / "batch" / batch.SUMMARY_JSON).read_text())
            shutil.rmtree(root / "serial")
            shutil.rmtree(root / "batch")
    takes, phases = summary["takes"], summary["phases_s"]
    ratio = serial_s / batch_s
    floor = FLOOR * cores
    figures = {
        "serial_s": round(serial_s, 3),
        "batch_s": round(batch_s, 3),
        "throughput_ratio": round(ratio, 3),
        "floor": floor,
        "pass": ratio >= floor,
        "same_outputs": same,
        "serial_takes_per_s": round(args.takes / serial_s, 3),
        "batch_takes_per_s": round(args.takes / batch_s, 3),
        "batch_phases_s": phases,
        "takes_phase_ratio": round(serial_s / phases["takes"], 3),
        "serial_peak_mb": max(s["worker_peak_mb"] for s in summaries),
        "worker_peak_mb": max(t["worker_peak_mb"] for t in takes if t.get("worker_peak_mb") is not None),
    }
    print(f"{args.takes} takes of {frames} x {points} on {cores} cores ({workers} workers):")
    print(
        f"  one process  {serial_s:8.2f} s  {figures['serial_takes_per_s']:.2f} takes/s  "
        f"peak {figures['serial_peak_mb']:.0f} MB"
    )
    print(
        f"  batch        {batch_s:8.2f} s  {figures['batch_takes_per_s']:.2f} takes/s  "
        f"peak {figures['worker_peak_mb']:.0f} MB per worker (cluster start and stop included)"
    )
    print(
        f"  (cluster start {phases['start']:.2f} s, takes {phases['takes']:.2f} s, stop {phases['stop']:.2f} s; "
        f"over the takes alone {figures['takes_phase_ratio']:.2f}x one process)"
    )
    print(
        f"  throughput   {ratio:.3f}x one process (floor {FLOOR:g} x {cores} cores = {floor:.2f}x): "
        f"{'PASS' if figures['pass'] else 'FAIL'}; outputs {'the same bytes' if same else 'DIFFER'}"
    )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"meta": {**meta, "loadavg_after": os.getloadavg()}, "figures": figures}, fh, indent=2)
            fh.write("\n")
    return 1 if args.check and not (figures["pass"] and same) else 0


if __name__ == "__main__":
    sys.exit(main())
