"""A run of ``python -m offline batch``: the pending takes submitted as Dask tasks, their summaries collected as
they finish, ``batch.json`` rewritten along the way (so an interrupted run can be resumed), Ctrl-C and SIGTERM
cancelling what is left, and the exit status.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
import time
from pathlib import Path

from offline.batch import engine
from offline.batch.summary import SUMMARY_CSV, SUMMARY_JSON, Progress, sweep, write_summaries
from offline.batch.task import run_take
from offline.formats.common import one_line

PROG = "python -m offline batch"
JOURNAL_EVERY_S = 1.0  # batch.json is rewritten at most this often during a run


@contextlib.contextmanager
def _sigterm_interrupts():
    """SIGTERM stops the run as Ctrl-C does, and so does SIGINT even where it was ignored when the process started
    (the background job of a script: Python then installs no KeyboardInterrupt of its own)."""

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def run(args: argparse.Namespace, records: list[dict], job: dict, model: str | None, outdir: Path, meta: dict) -> int:
    """Run the pending `records` (each take of `plan.layout` with its status) on the engine `args` name
    (`engine.start`) and write the summaries. Returns the exit status: 0, 1 when a take failed, 130 when
    interrupted, 2 when the engine does not start."""
    todo = [i for i, r in enumerate(records) if r["status"] == "pending"]
    progress = Progress(len(todo), args.verbosity)
    if args.verbosity >= 0 and len(todo) < len(records):
        print(f"resuming: {len(records) - len(todo)} of {len(records)} takes already done", file=sys.stderr)
    t0, cancelled, last_write, futures = time.perf_counter(), False, 0.0, {}
    with _sigterm_interrupts():
        try:
            client, cluster, meta["engine"] = engine.start(args) if todo else (None, None, None)
            marks = [time.perf_counter()]  # the engine is up, the takes are done, the engine is down
            if client is not None and args.verbosity >= 0:
                print(f"{PROG}: running on {engine.describe(client, cluster, meta['engine'])}", file=sys.stderr)
        except KeyboardInterrupt:
            print(f"{PROG}: interrupted while starting", file=sys.stderr)
            return 130
        except (OSError, ValueError) as exc:  # a scheduler that does not answer, a bad memory limit
            print(f"{PROG}: error: cannot start: {one_line(exc)}", file=sys.stderr)
            return 2
        try:
            try:
                if client is not None:
                    futures = {
                        client.submit(
                            run_take,
                            records[i]["source"],
                            {"take": records[i]["output"], "report": records[i]["report"]},
                            job,
                            model,
                            pure=True,
                        ): i
                        for i in todo
                    }
                    progress.start()
                    for future in engine.as_completed(futures):
                        i = futures.pop(future)
                        engine.collect(future, records[i], meta["engine"])
                        progress.update(records[i])
                        if time.perf_counter() - last_write > JOURNAL_EVERY_S:
                            write_summaries(outdir, meta, records)
                            last_write = time.perf_counter()
            except KeyboardInterrupt:
                cancelled = True
                for future, i in futures.items():  # done before the interrupt, not collected yet
                    if future.done():
                        engine.collect(future, records[i], meta["engine"])
                if client is not None:
                    client.cancel(list(futures))
            finally:
                marks.append(time.perf_counter())
                progress.close()
                if client is not None:
                    client.close()
                if cluster is not None:
                    cluster.close()
                marks.append(time.perf_counter())
        finally:
            sweep(records, outdir)
            for r in records:
                if r["status"] == "pending":
                    r["status"] = "cancelled"
                    r["error"] = "the run was interrupted" if cancelled else "the run stopped before this take"
            marks += [time.perf_counter()] * (3 - len(marks))  # (when closing the engine failed)
            meta["seconds"] = round(marks[2] - t0, 3)
            up, done, down = marks
            meta["phases_s"] = {"start": round(up - t0, 3), "takes": round(done - up, 3), "stop": round(down - done, 3)}
            write_summaries(outdir, meta, records)
    return _finish(records, outdir, cancelled, args.verbosity < 0)


def _finish(records: list[dict], outdir: Path, cancelled: bool, quiet: bool) -> int:
    counts = {s: sum(r["status"] == s for r in records) for s in ("ok", "skipped", "failed", "cancelled")}
    text = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
    if cancelled:
        print(f"{PROG}: interrupted: {text}; {outdir / SUMMARY_JSON} lists what was done", file=sys.stderr)
        return 130
    if not quiet:
        takes = "1 take" if len(records) == 1 else f"{len(records)} takes"
        print(f"{takes}: {text}; wrote {outdir / SUMMARY_JSON} and {outdir / SUMMARY_CSV}")
    return 1 if counts["failed"] else 0
