"""Benchmark: end-to-end seconds and peak memory of ``offline.pipeline.anticipate`` on synthetic takes.

Each size is measured beside a floor computed in the same run over the same array: one pass of the
5-tap filter ``[1, 4, 6, 4, 1]/16`` along time plus the per-point 3x3 covariances (SPEC steps 2 and 4),
written as the plainest numpy. Floors to beat (at the gated sizes, 10000 x 5023 by default): end-to-end
at most 4x the floor's time, and a peak of traced memory at most 3x the input array (float64).

Timing and memory are separate passes, since tracemalloc slows allocation-heavy code. The traced peak is
what tracemalloc sees (numpy reports its buffers to it) above the level when the call starts, the
returned result included; the input array is allocated before and not counted.

Beside it, at the ``--rss-sizes`` (5000 x 5023 and 10000 x 5023 by default), the peak resident memory of the
command line itself: the take is written to a temporary ``.npz`` and ``python -m offline TAKE -o OUT.npz -q``
runs in a process of its own under ``/usr/bin/time -f %M`` (its maximum resident set in KiB, from the kernel:
the interpreter, the libraries, every page the run touched). The floor: at most 2x the input as float64
(``frames * points * 3 * 8`` bytes), checked at every size it is measured at.

Run from the repository root (as a module: it imports ``tools.common``)::

    python -m tools.bench_offline --sizes 1500x41,10000x468,5000x5023,10000x5023 --json bench.json
"""

from __future__ import annotations

import gc
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from offline.formats import write_take
from offline.pipeline import anticipate
from offline.take import Take
from tools.common import ROOT, add_common_arguments, child_env, log, parse_sizes, run_meta, save_json, tool_parser

FPS = 60.0
W = np.array([1.0, 4.0, 6.0, 4.0, 1.0]) / 16.0
TIME_FLOOR = 4.0  # end-to-end at most this many floors
MEMORY_FLOOR = 3.0  # peak at most this many input arrays
RSS_FLOOR = 2.0  # peak resident memory of python -m offline at most this many input arrays (float64)
DEFAULT_SIZES = "1500x41,10000x468,5000x5023,10000x5023"
DEFAULT_GATE = "10000x5023"
DEFAULT_RSS = "5000x5023,10000x5023"
TIME = "/usr/bin/time"
# Frames written at once when building a take: bounds its temporaries.
_BUILD_FRAMES = 256


def size_name(frames: int, points: int) -> str:
    return f"{frames}x{points}"


# --- synthetic takes -------------------------------------------------------------------------------


def _spread_centres(x0: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``count`` points spread over the face (farthest-point sampling from a random start)."""
    chosen = [int(rng.integers(x0.shape[0]))]
    dist = np.linalg.norm(x0 - x0[chosen[0]], axis=1)
    for _ in range(count - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(x0 - x0[chosen[-1]], axis=1))
    return np.asarray(chosen, dtype=np.int64)


def _distinct_axes(count: int, rng: np.random.Generator, min_deg: float = 30.0) -> np.ndarray:
    """``count`` unit axes, pairwise at least ``min_deg`` apart as lines where rejection finds them."""
    axes: list[np.ndarray] = []
    cos_max = np.cos(np.deg2rad(min_deg))
    for _ in range(20000):
        if len(axes) == count:
            break
        u = rng.standard_normal(3)
        u /= np.linalg.norm(u)
        if all(abs(float(u @ v)) < cos_max for v in axes):
            axes.append(u)
    while len(axes) < count:  # crowded: accept what comes
        u = rng.standard_normal(3)
        axes.append(u / np.linalg.norm(u))
    return np.array(axes)


def _raised_cosine(frames: int, start: float, duration: float) -> tuple[slice, np.ndarray]:
    """A bump ``0.5 (1 - cos(2 pi (t - start) / duration))`` on ``[start, start + duration]``, in frames."""
    lo, hi = max(0, int(np.ceil(start))), min(frames, int(np.floor(start + duration)) + 1)
    t = np.arange(lo, hi, dtype=np.float64)
    return slice(lo, hi), 0.5 * (1.0 - np.cos(2.0 * np.pi * (t - start) / duration))


def activations(frames: int, regions: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    """(T, R) float64: per region, a sequence of expressions (raised-cosine bumps of 0.3-1.5 s, either
    sign) separated by rests, half of them led by a smaller bump of the opposite sign, so that every
    region has expressions of both signs to choose anticipation from."""
    a = np.zeros((frames, regions))
    for r in range(regions):
        t = rng.uniform(0.5, 1.5) * fps  # rest first: frame 0 is the neutral pose
        while True:
            sign = rng.choice((-1.0, 1.0))
            amp = rng.uniform(0.5, 1.0)
            if rng.random() < 0.5:
                lead = rng.uniform(0.3, 0.8) * fps
                if t + lead >= frames - 1:
                    break
                sl, bump = _raised_cosine(frames, t, lead)
                a[sl, r] -= sign * amp * rng.uniform(0.2, 0.5) * bump
                t += lead + rng.uniform(0.1, 0.4) * fps
            duration = rng.uniform(0.3, 1.5) * fps
            if t + duration >= frames - 1:
                break
            sl, bump = _raised_cosine(frames, t, duration)
            a[sl, r] += sign * amp * bump
            t += duration + rng.uniform(0.3, 1.5) * fps
    return a


def synthetic_take(frames: int, points: int, seed: int = 0, fps: float = FPS, noise: float = 0.005) -> Take:
    """A facial-like synthetic take.

    A neutral face of ``points`` points on the front of an ellipsoid (cm), cut by position into 6-12
    regions; each region moves along its own direction (each point's axis a few degrees off it, its
    reach falling off from the region's centre) by its :func:`activations`, plus Gaussian noise of
    ``noise`` cm.

    Returns
    -------
    Take with positions (frames, points, 3) float64, built in frame blocks so that no temporary is the
    size of the take.
    """
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((points, 3))
    u[:, 2] = np.abs(u[:, 2]) + 0.3  # the front of the head
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    x0 = u * np.array([7.0, 9.0, 6.0]) + 0.05 * rng.standard_normal((points, 3))
    regions = int(np.clip(points // 40, 6, 12))
    centres = _spread_centres(x0, regions, rng)
    region = np.argmin(np.linalg.norm(x0[:, None, :] - x0[centres][None], axis=2), axis=1)
    axes = _distinct_axes(regions, rng)
    axis = axes[region] + 0.05 * rng.standard_normal((points, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    dist = np.linalg.norm(x0 - x0[centres][region], axis=1)
    radius = np.array([np.median(dist[region == r]) + 1e-9 for r in range(regions)])[region]
    reach = rng.uniform(0.5, 1.5, regions)[region] * (0.4 + 0.6 * np.exp(-((dist / radius) ** 2)))
    a = activations(frames, regions, fps, rng)
    positions = np.empty((frames, points, 3))
    for lo in range(0, frames, _BUILD_FRAMES):
        hi = min(frames, lo + _BUILD_FRAMES)
        block = positions[lo:hi]
        np.multiply((a[lo:hi, region] * reach)[:, :, None], axis, out=block)
        block += x0
        block += noise * rng.standard_normal(block.shape)
    return Take(positions, fps=fps, units="cm", source=f"synthetic {size_name(frames, points)} seed {seed}")


# --- the floor -------------------------------------------------------------------------------------


def floor_pass(x: np.ndarray) -> np.ndarray:
    """One pass of ``[1, 4, 6, 4, 1]/16`` along time and the per-point covariances (plain numpy).

    Parameters
    ----------
    x : (T, N, 3) float64

    Returns
    -------
    (N, 3, 3) float64, covariances of ``D_n = X_f(t, n) - X_f(0, n)`` (mean removed, divisor T).
    """
    x_f = ndimage.correlate1d(x, W, axis=0, mode="reflect")
    d = x_f - x_f[0]
    del x_f
    d -= d.mean(axis=0)
    return np.einsum("tni,tnj->nij", d, d) / x.shape[0]


# --- measuring -------------------------------------------------------------------------------------


def best_time(run: Callable[[], object], repeat: int) -> float:
    """Best wall time of ``repeat`` calls, in seconds (results dropped between calls)."""
    best = np.inf
    for _ in range(repeat):
        gc.collect()
        t0 = time.perf_counter()
        out = run()
        elapsed = time.perf_counter() - t0
        del out
        best = min(best, elapsed)
    return float(best)


def command_peak(take: Take, folder: Path) -> tuple[int, str]:
    """Peak resident bytes of ``python -m offline TAKE -o OUT.npz -q`` on `take` (written into `folder` first),
    as ``/usr/bin/time -f %M`` reports it (KiB), and the command run.

    Without ``/usr/bin/time`` the same figure comes from the kernel directly (``os.wait4``'s ``ru_maxrss``, the
    number time prints). The files are removed afterwards.

    Raises
    ------
    RuntimeError
        When the command fails (its last line of stderr).
    """
    source, output = folder / "bench_take.npz", folder / "bench_out.npz"
    write_take(source, take.positions, take.fps, take.names, take.units)
    command = [sys.executable, "-m", "offline", str(source), "-o", str(output), "-q"]
    env = child_env()
    try:
        if shutil.which(TIME):
            proc = subprocess.run([TIME, "-f", "%M", *command], capture_output=True, text=True, env=env, cwd=ROOT)
            lines = proc.stderr.strip().splitlines()
            if proc.returncode != 0 or not lines or not lines[-1].strip().isdigit():
                raise RuntimeError(f"{' '.join(command)} failed: {lines[-1] if lines else proc.returncode}")
            return int(lines[-1]) * 1024, f"{TIME} -f %M {' '.join(command)}"
        child = subprocess.Popen(command, env=env, cwd=ROOT, stderr=subprocess.PIPE, text=True)
        _, status, usage = os.wait4(child.pid, 0)
        err = child.stderr.read() if child.stderr else ""
        if os.waitstatus_to_exitcode(status) != 0:
            raise RuntimeError(f"{' '.join(command)} failed: {err.strip().splitlines()[-1:]}")
        return int(usage.ru_maxrss) * 1024, f"(wait4 ru_maxrss) {' '.join(command)}"
    finally:
        source.unlink(missing_ok=True)
        output.unlink(missing_ok=True)


def traced_peak(run: Callable[[], object]) -> tuple[int, object]:
    """Peak bytes tracemalloc sees during one call, above the level at its start; and the call's result."""
    gc.collect()
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        out = run()
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    return int(peak), out


@dataclass
class Row:
    """The figures of one size."""

    size: str
    frames: int
    points: int
    input_mb: float
    floor_s: float
    e2e_s: float
    time_ratio: float
    floor_peak_mb: float
    peak_mb: float
    memory_ratio: float
    components: int
    expressions: int
    complete: int
    targets: int
    skipped: int
    repeat: int
    gated: bool
    time_pass: bool
    memory_pass: bool
    rss_mb: float | None = None  # python -m offline's peak resident memory, when measured
    rss_ratio: float | None = None
    rss_pass: bool | None = None
    rss_command: str | None = None


def bench_size(
    frames: int, points: int, repeat: int, seed: int, gated: bool, log: Callable[[str], None], rss: bool = False
) -> Row:
    """Build one take, time floor and end-to-end, then trace their peaks (and with `rss`, measure the command
    line's resident peak on it); frees everything it made."""
    t0 = time.perf_counter()
    take = synthetic_take(frames, points, seed=seed)
    input_bytes = take.positions.nbytes
    log(
        f"{size_name(frames, points)}: built in {time.perf_counter() - t0:.1f} s "
        f"({input_bytes / 1e6:.0f} MB); timing x{repeat}"
    )
    floor_s = best_time(lambda: floor_pass(take.positions), repeat)
    e2e_s = best_time(lambda: anticipate(take), repeat)
    log(f"{size_name(frames, points)}: floor {floor_s:.2f} s, end-to-end {e2e_s:.2f} s; tracing memory")
    floor_peak, _ = traced_peak(lambda: floor_pass(take.positions))
    peak, result = traced_peak(lambda: anticipate(take))
    report = result.report  # type: ignore[attr-defined]
    del result
    exprs = report["expressions"]
    row = Row(
        size=size_name(frames, points),
        frames=frames,
        points=points,
        input_mb=input_bytes / 1e6,
        floor_s=floor_s,
        e2e_s=e2e_s,
        time_ratio=e2e_s / floor_s,
        floor_peak_mb=floor_peak / 1e6,
        peak_mb=peak / 1e6,
        memory_ratio=peak / input_bytes,
        components=len(report["components"]),
        expressions=len(exprs),
        complete=sum(1 for x in exprs if x["complete"]),
        targets=len(report["targets"]),
        skipped=len(report["skipped"]),
        repeat=repeat,
        gated=gated,
        time_pass=e2e_s <= TIME_FLOOR * floor_s,
        memory_pass=peak <= MEMORY_FLOOR * input_bytes,
    )
    if rss:
        log(f"{size_name(frames, points)}: peak resident memory of python -m offline on it")
        with tempfile.TemporaryDirectory(prefix="bench_offline_") as tmp:
            resident, row.rss_command = command_peak(take, Path(tmp))
        row.rss_mb, row.rss_ratio = resident / 1e6, resident / input_bytes
        row.rss_pass = resident <= RSS_FLOOR * input_bytes
    return row  # the take and the result go with this frame


def _verdict(ok: bool, gated: bool) -> str:
    word = "PASS" if ok else "FAIL"
    return word if gated else f"({word.lower()})"


def format_table(rows: list[Row]) -> str:
    """A fixed-width table, one row per size; verdicts in parentheses are not gated."""
    head = (
        "size",
        "input MB",
        "floor s",
        "e2e s",
        "e2e/floor",
        f"<={TIME_FLOOR:g}x",
        "peak MB",
        "peak/input",
        f"<={MEMORY_FLOOR:g}x",
        "RSS MB",
        "RSS/input",
        f"<={RSS_FLOOR:g}x",
        "comps",
        "exprs",
        "targets",
    )
    body = [
        (
            r.size,
            f"{r.input_mb:.1f}",
            f"{r.floor_s:.3f}",
            f"{r.e2e_s:.3f}",
            f"{r.time_ratio:.1f}",
            _verdict(r.time_pass, r.gated),
            f"{r.peak_mb:.1f}",
            f"{r.memory_ratio:.2f}",
            _verdict(r.memory_pass, r.gated),
            "-" if r.rss_mb is None else f"{r.rss_mb:.1f}",
            "-" if r.rss_ratio is None else f"{r.rss_ratio:.2f}",
            "-" if r.rss_pass is None else _verdict(r.rss_pass, True),
            str(r.components),
            f"{r.expressions} ({r.complete})",
            str(r.targets) if r.targets > 0 else "0 (!)",
        )
        for r in rows
    ]
    widths = [max(len(line[i]) for line in [head, *body]) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(line, widths, strict=True)) for line in [head, *body]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = tool_parser(__doc__)
    p.add_argument(
        "--sizes",
        type=parse_sizes,
        default=parse_sizes(DEFAULT_SIZES),
        metavar="TxN,...",
        help=f"frames x points per take (default: {DEFAULT_SIZES})",
    )
    p.add_argument(
        "--gate",
        type=parse_sizes,
        default=parse_sizes(DEFAULT_GATE),
        metavar="TxN,...",
        help=f"sizes held to the floors (default: {DEFAULT_GATE}); others are for information",
    )
    p.add_argument(
        "--rss-sizes",
        type=lambda text: [] if text.strip().lower() == "none" else parse_sizes(text),
        default=parse_sizes(DEFAULT_RSS),
        metavar="TxN,...|none",
        help=f"sizes of --sizes at which python -m offline's peak resident memory is measured in a process of its "
        f"own (floor <= {RSS_FLOOR:g}x the input, checked wherever measured; default: {DEFAULT_RSS})",
    )
    add_common_arguments(
        p,
        repeat={"help": "best of N timings (default: 3, and 1 for takes of 100M values or more)"},
        seed=True,
        json=True,
        check={
            "help": "exit 1 when a gated size misses a floor or plans nothing, or a measured resident peak is over "
            "its floor"
        },
    )
    args = p.parse_args(argv)
    if args.repeat is not None and args.repeat < 1:
        p.error(f"--repeat must be at least 1, got {args.repeat}")
    meta = run_meta(
        "bench_offline.py",
        argv,
        seed=args.seed,
        fps=FPS,
        time_floor=TIME_FLOOR,
        memory_floor=MEMORY_FLOOR,
        rss_floor=RSS_FLOOR,
    )
    rows: list[Row] = []
    for frames, points in args.sizes:
        repeat = args.repeat or (1 if frames * points * 3 >= 100_000_000 else 3)
        rows.append(
            bench_size(
                frames,
                points,
                repeat,
                args.seed,
                (frames, points) in args.gate,
                log,
                rss=(frames, points) in args.rss_sizes,
            )
        )
        gc.collect()
        log(format_table(rows[-1:]))
        if args.json:  # after every size, so a size killed for memory keeps the ones before it
            save_json(args.json, {**meta, "loadavg_after": os.getloadavg()}, rows)
    print(format_table(rows))
    print(
        f"floors: end-to-end <= {TIME_FLOOR:g}x (filter pass + covariances), traced peak of anticipate() <= "
        f"{MEMORY_FLOOR:g}x the input (float64), RSS (peak resident memory of python -m offline TAKE -o OUT.npz, "
        f"/usr/bin/time -f %M) <= {RSS_FLOOR:g}x the input; verdicts in parentheses are not gated; exprs (complete)"
    )
    for r in rows:
        if r.rss_command is not None:
            print(
                f"RSS {r.size}: {r.rss_mb * 1e6 / 1024:.0f} KiB = {r.rss_ratio:.2f}x the input "
                f"({r.input_mb:.1f} MB as float64; floor {RSS_FLOOR:g}x): {'PASS' if r.rss_pass else 'FAIL'}"
            )
    missing = [f"{t}x{n}" for t, n in args.rss_sizes if (t, n) not in args.sizes]
    if missing:
        print(f"(--rss-sizes not in --sizes, not measured: {', '.join(missing)})")
    failed = [r.size for r in rows if r.gated and not (r.time_pass and r.memory_pass and r.targets > 0)]
    failed += [r.size for r in rows if r.rss_pass is False]
    return 1 if args.check and failed else 0


if __name__ == "__main__":
    sys.exit(main())
