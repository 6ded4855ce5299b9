"""What a run of ``python -m offline batch`` leaves and shows: ``batch.json`` and ``batch.csv`` (a record per take,
written atomically; what a killed writer left swept away), and its progress on the terminal.
"""

from __future__ import annotations

import csv
import glob
import io
import json
import sys
import time
from pathlib import Path

from offline.formats.common import atomic_output

SUMMARY_JSON, SUMMARY_CSV = "batch.json", "batch.csv"
COLUMNS = (
    "path",
    "status",
    "frames",
    "points",
    "channels",
    "fps",
    "targets",
    "seconds",
    "worker_peak_mb",
    "worker",
    "error",
    "warning",
    "settings_hash",
    "output",
    "report",
)


def write_summaries(outdir: Path, meta: dict, records: list[dict]) -> None:
    """batch.json (`meta` and every record) and batch.csv (a row per take, `COLUMNS`), each atomically."""
    counts = {s: sum(r["status"] == s for r in records) for s in ("ok", "failed", "skipped", "cancelled", "pending")}
    with atomic_output(outdir / SUMMARY_JSON) as tmp:
        tmp.write_text(json.dumps({**meta, "counts": counts, "takes": records}, indent=1))
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: ("" if r.get(k) is None else r[k]) for k in COLUMNS} for r in records)
    with atomic_output(outdir / SUMMARY_CSV) as tmp:
        tmp.write_text(text.getvalue())


def sweep(records: list[dict], outdir: Path | None = None) -> None:
    """Remove what a killed writer left: the temporary files `atomic_output` makes beside each output, and with
    `outdir` beside the summaries (an interrupt can land while one is written)."""
    targets = [Path(r[key]) for r in records for key in ("output", "report")]
    if outdir is not None:
        targets += [outdir / SUMMARY_JSON, outdir / SUMMARY_CSV]
    for target in targets:
        for tmp in target.parent.glob(f".{glob.escape(target.name)}.*.tmp{target.suffix.lower()}"):
            tmp.unlink(missing_ok=True)


def progress_bar(done: int, failed: int, total: int, elapsed: float, width: int = 30) -> str:
    """``[#########-----]  12/24 takes, 1 failed, ETA 0:32`` (the ETA from the pace so far)."""
    filled = width * done // total if total else width
    eta = "--:--" if done == 0 else _clock(elapsed / done * (total - done))
    count = f"{done:>{len(str(total))}}/{total}"
    return f"[{'#' * filled}{'-' * (width - filled)}] {count} takes, {failed} failed, ETA {eta}"


def _clock(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    return f"{m // 60}:{m % 60:02d}:{s:02d}" if m >= 60 else f"{m}:{s:02d}"


def take_line(r: dict) -> str:
    """One line for a finished take."""
    if r["status"] != "ok":
        return f"{r['status']:<7} {r['path']}: {r['error']}"
    size = f"{r['points']} points" if r.get("points") is not None else f"{r['channels']} channels"
    line = f"ok      {r['path']}: {r['frames']} frames x {size}, {r['targets']} targets, {r['seconds']:.2f} s"
    return line + (f" (warning: {r['warning']})" if r.get("warning") else "")


class Progress:
    """A status line on a terminal (under the lines of failed takes, of every take with ``-v``), a line per
    take otherwise; with ``-q`` the lines of failed takes only."""

    def __init__(self, total: int, verbosity: int, stream=None):
        self.total, self.stream = total, stream if stream is not None else sys.stderr
        self.bar = verbosity >= 0 and self.stream.isatty()
        self.every = verbosity > 0 or (verbosity == 0 and not self.bar)
        self.done = self.failed = 0
        self.t0 = time.perf_counter()

    def start(self) -> None:
        """The takes are submitted: the clock of the ETA starts."""
        self.t0 = time.perf_counter()
        if self.bar:
            self.stream.write(progress_bar(0, 0, self.total, 0.0))
            self.stream.flush()

    def update(self, r: dict) -> None:
        self.done += 1
        self.failed += r["status"] == "failed"
        line = take_line(r)
        if self.bar:
            if r["status"] != "ok" or self.every:
                self.stream.write("\r\033[K" + line + "\n")
            self.stream.write(
                "\r\033[K" + progress_bar(self.done, self.failed, self.total, time.perf_counter() - self.t0)
            )
        elif self.every or r["status"] != "ok":
            self.stream.write(f"[{self.done:>{len(str(self.total))}}/{self.total}] {line}\n")
        self.stream.flush()

    def close(self) -> None:
        if self.bar:
            self.stream.write("\n")
            self.stream.flush()
