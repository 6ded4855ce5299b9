"""``python -m offline batch``: many takes through ``python -m offline`` at once, on a Dask cluster.

Each take is one Dask task, :func:`run_take`, a pure function of the take's path and the settings: it reads the
take, anticipates it exactly as ``python -m offline`` does, writes the output take and its report atomically
under the output folder and returns a small summary. Scheduling, retries and worker deaths are Dask's: with no
``--scheduler`` a ``LocalCluster`` of worker processes (one per core, one thread each, a memory limit each);
with ``--scheduler tcp://HOST:PORT`` the cluster there, whose workers must see the same files. The client keeps
the summaries and writes ``batch.json`` and ``batch.csv`` (atomically, also along the way so an interrupted run
can be resumed).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import glob
import hashlib
import io
import json
import logging
import os
import resource
import signal
import socket
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

from offline.cli import CHOOSING, REFINED_OPTIONS, add_settings_arguments, load_model, settings_from
from offline.cli import parser as offline_parser
from offline.errors import TakeError
from offline.formats import read_take, suffixes, write_take
from offline.formats.common import atomic_output, one_line
from offline.model import Model, Settings
from offline.pipeline import anticipate

PROG = "python -m offline batch"
SUMMARY_JSON, SUMMARY_CSV = "batch.json", "batch.csv"
REPORT_SUFFIX = ".report.json"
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
DONE = ("ok", "skipped")  # statuses whose outputs are complete
# The options of python -m offline that the batch's layout replaces: the input, the outputs, plots and models.
LAYOUT = ("help", "input", "output", "report", "plots", "save_model")
# Those run_take applies besides the settings and the choosing options.
APPLIED = ("model", "frame", "fps", "horizon", "live", "rescale", "resample", "performer_left", "verbosity")
JOURNAL_EVERY_S = 1.0  # batch.json is rewritten at most this often during a run


# --- the task (runs on a worker) ----------------------------------------------------------------------------


def run_take(source: str, outputs: dict[str, str], job: dict, model: str | None = None) -> dict:
    """Anticipate one take as ``python -m offline SOURCE -o OUTPUT --report REPORT`` does, on a worker.

    Parameters
    ----------
    source : str
        The take's path (absolute, so that any worker reads the same file; the report names it).
    outputs : {"take": str, "report": str}
        Where the output take and its report JSON go; each is written to a temporary file and renamed.
    job : dict
        ``settings`` (`Settings.to_json`, used without a model), ``choosing`` (the choosing and refined options
        given, which replace a model's), ``frames``, ``fps``, ``horizon``, ``live``: see :func:`job_from`.
    model : str | None
        A model file; None learns from the take itself.

    Returns
    -------
    dict
        ``status`` ("ok" or "failed"), ``error`` (one line, or None), ``frames``, ``points`` (or ``channels``
        for a take of channels), ``fps``, ``targets``, ``seconds``, ``worker`` (host:pid) and
        ``worker_peak_mb``: the peak resident memory of the worker process so far (``ru_maxrss``), shared by
        every task that worker ran. A take that cannot be read, analysed or written is "failed" with nothing
        of it left written; other exceptions and worker deaths are Dask's to handle.
    """
    t0 = time.perf_counter()
    summary: dict = {
        "status": "failed",
        "error": None,
        "warning": None,
        "frames": None,
        "points": None,
        "channels": None,
        "fps": None,
        "targets": None,
    }
    written: list[Path] = []
    try:
        take = read_take(source, fps=job["fps"], performer_left=job.get("performer_left"))
        summary.update(frames=take.frames, fps=take.fps, **_extent(take))
        if take.fps > 240 and job["fps"] is None:
            summary["warning"] = f"{take.fps:g} fps from the file's timestamps; pass --fps if that is wrong"
        chosen = _model(model, job["choosing"]) if model is not None else None
        settings = None if chosen is not None else Settings.from_json(job["settings"])
        result = anticipate(
            take,
            chosen,
            frames=job["frames"],
            settings=settings,
            horizon=job["horizon"],
            live=job["live"],
            rescale=job["rescale"],
            resample=job["resample"],
            consume=True,  # in the take's own memory: a worker holds one copy of a take, not three
        )
        out = Path(outputs["take"])
        out.parent.mkdir(parents=True, exist_ok=True)
        write_take(out, replace(take, positions=result.positions))  # a take of weights: its CSV layout
        written.append(out)
        report = Path(outputs["report"])
        with atomic_output(report) as tmp, open(tmp, "w") as fh:
            json.dump(result.report, fh, indent=1)  # the bytes offline.cli.write_json writes
        written.append(report)
        summary.update(status="ok", targets=len(result.report["targets"]))
    except (TakeError, ValueError, OSError, ModuleNotFoundError) as exc:
        if isinstance(exc, ModuleNotFoundError) and (exc.name or "").split(".")[0] != "ezc3d":
            raise  # a broken installation, not a take that cannot be read
        for f in written:
            f.unlink(missing_ok=True)
        summary["error"] = error_line(exc)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux, bytes on macOS
    summary.update(
        seconds=round(time.perf_counter() - t0, 4),
        worker=f"{socket.gethostname()}:{os.getpid()}",
        worker_peak_mb=round(rss / (1 << 20 if sys.platform == "darwin" else 1 << 10), 1),
    )
    return summary


def _extent(take) -> dict:
    """The take's size across: ``points``, or ``channels`` for a take of channels (blendshape weights)."""
    from offline.blendshapes import is_weights

    return {"channels": take.points} if is_weights(take) else {"points": take.points}


def _model(path: str, given: dict) -> Model:
    """The model at `path` with the choosing options `given` replacing its own, as ``python -m offline``."""
    return load_model(path, argparse.Namespace(**{**dict.fromkeys((*CHOOSING, *REFINED_OPTIONS)), **given}))


def error_line(exc: BaseException) -> str:
    """One line for a failed take: what ``python -m offline`` prints after "error: "."""
    if isinstance(exc, ModuleNotFoundError):
        return f"{exc.name} is not installed: pip install 'facial-anticipation[c3d]'"
    if isinstance(exc, OSError) and not isinstance(exc, TakeError):
        return str(TakeError(str(exc.filename or "output"), exc.strerror or one_line(exc)))
    return one_line(exc)


def dask_setup(worker) -> None:
    """Preload of the local cluster's workers: a Ctrl-C at the terminal is the client's to handle."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


# --- the plan (on the client) -------------------------------------------------------------------------------


def find_takes(inputs: list[str], outdir: Path) -> tuple[list[Path], Path]:
    """The takes named by `inputs` (files, folders searched recursively, glob patterns) and their common root.

    Folders give their files with a readable suffix (not hidden ones, nothing under `outdir`); a file named
    is taken whatever its suffix. Returns absolute paths in sorted order, without repeats, and the deepest
    folder holding them all (a folder input counts as its own root).

    Raises
    ------
    TakeError
        An input that does not exist or a pattern that matches nothing; no take at all.
    """
    readable = set(suffixes())
    outdir = Path(os.path.abspath(outdir))
    found: dict[Path, None] = {}
    roots: list[Path] = []

    def add_folder(folder: Path) -> None:
        roots.append(folder)
        for f in sorted(folder.rglob("*")):
            rel = f.relative_to(folder).parts
            if (
                f.suffix.lower() in readable
                and f.is_file()
                and not any(p.startswith(".") for p in rel)
                and outdir not in f.parents
            ):
                found[f] = None

    for text in inputs:
        path = Path(os.path.abspath(text))
        matches = [path] if path.exists() else []
        if not matches and glob.has_magic(text):
            matches = [Path(os.path.abspath(m)) for m in sorted(glob.glob(text, recursive=True))]
        if not matches:
            raise TakeError(text, "no such file or folder" if not glob.has_magic(text) else "matches no file")
        for m in matches:
            if m.is_dir():
                add_folder(m)
            else:
                roots.append(m.parent)
                found[m] = None
    if not found:
        raise TakeError(" ".join(inputs), f"no take found (readable suffixes: {', '.join(sorted(readable))})")
    return sorted(found), Path(os.path.commonpath(roots))


def layout(takes: list[Path], root: Path, outdir: Path, fmt: str | None) -> list[dict]:
    """Where each take's outputs go: ``OUTDIR/<path from root>`` (suffix `fmt` when given) and beside it
    ``<output name>.report.json``.

    Raises
    ------
    TakeError
        Two takes that would write the same file, or a take that would overwrite an input or the summaries.
    """
    outdir = Path(os.path.abspath(outdir))
    planned, owner = [], {str(outdir / SUMMARY_JSON): "the summary", str(outdir / SUMMARY_CSV): "the summary"}
    owner.update({str(t): f"input {t}" for t in takes})
    for take in takes:
        rel = take.relative_to(root)
        out = outdir / (rel.with_suffix("." + fmt) if fmt else rel)
        report = out.with_name(out.name + REPORT_SUFFIX)
        for target in (out, report):
            if str(target) in owner:
                raise TakeError(str(take), f"its output {target} is also written by {owner[str(target)]}")
            owner[str(target)] = f"take {take}"
        planned.append({"path": rel.as_posix(), "source": str(take), "output": str(out), "report": str(report)})
    return planned


def job_from(args: argparse.Namespace) -> tuple[dict, dict, str]:
    """The task's settings from the command line: (job for `run_take`, what batch.json records, its hash).

    The hash is the sha256 of the effective settings as sorted JSON (a model's own with the options given
    replacing them, and the model file's sha256, wherever it lies) and of the per-take options (frames, fps,
    horizon, live, rescale, resample, performer_left when given, output format).

    Raises
    ------
    ValueError
        Invalid settings; a model that does not load (`TakeError`).
    """
    settings = settings_from(args)
    if (args.rescale or args.resample) and args.model is None:
        raise ValueError("--rescale and --resample convert a model (--model) to the take")
    given = {name: getattr(args, name) for name in (*CHOOSING, *REFINED_OPTIONS) if getattr(args, name) is not None}
    job = {
        "settings": settings.to_json(),
        "choosing": given,
        "frames": args.frame,
        "fps": args.fps,
        "horizon": args.horizon,
        "live": args.live,
        "rescale": args.rescale,
        "resample": args.resample,
        "performer_left": args.performer_left,
    }
    recorded = {
        "settings": settings.to_json(),
        "model": None,
        "frames": args.frame,
        "fps": args.fps,
        "horizon": args.horizon,
        "live": args.live,
        "output_format": args.format,
    }
    recorded.update({k: True for k in ("rescale", "resample") if job[k]})
    if args.performer_left is not None:  # only then: the hashes of earlier runs stand
        recorded["performer_left"] = args.performer_left
    if args.model is not None:
        recorded["settings"] = _model(args.model, given).settings.to_json()
        recorded["model"] = {"path": os.path.abspath(args.model), "sha256": _file_sha256(args.model)}
    hashed = {**recorded, "model": recorded["model"]["sha256"] if recorded["model"] else None}  # not where it is
    digest = hashlib.sha256(json.dumps(hashed, sort_keys=True).encode()).hexdigest()
    return job, recorded, digest


def _file_sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _stamp(source: str) -> list[int]:
    st = os.stat(source)
    return [st.st_size, st.st_mtime_ns]


def resumable(previous: dict | None, take: dict, digest: str) -> bool:
    """Whether a previous record of `take` stands: done with the same settings hash, from the same input file
    (size and modification time) and with both outputs there."""
    return (
        previous is not None
        and previous.get("status") in DONE
        and previous.get("settings_hash") == digest
        and previous.get("input") == _stamp(take["source"])
        and all(Path(take[k]).is_file() for k in ("output", "report"))
    )


def previous_records(outdir: Path) -> dict[str, dict]:
    """The records of the last run into `outdir` (its batch.json) by source path; none when unreadable."""
    try:
        data = json.loads((outdir / SUMMARY_JSON).read_text())
        return {r["source"]: r for r in data["takes"]}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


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


def sweep(records: list[dict]) -> None:
    """Remove what a killed writer left: the temporary files `atomic_output` makes beside each output."""
    for r in records:
        for key in ("output", "report"):
            target = Path(r[key])
            for tmp in target.parent.glob(f".{glob.escape(target.name)}.*.tmp{target.suffix.lower()}"):
                tmp.unlink(missing_ok=True)


# --- progress -----------------------------------------------------------------------------------------------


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


# --- the command line ---------------------------------------------------------------------------------------


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Run 'python -m offline' on many takes at once, on a Dask cluster: each take's output and "
        "report go under OUTDIR at its path from the inputs' common root, with batch.json and "
        "batch.csv for the run. Exit status 1 when a take failed, 2 on bad settings, 130 when "
        "interrupted.",
    )
    p.add_argument(
        "inputs",
        nargs="+",
        metavar="INPUT",
        help=f"takes: files, folders (searched recursively for {', '.join(suffixes())}) or glob patterns",
    )
    p.add_argument("-o", "--output", dest="outdir", metavar="OUTDIR", required=True, help="output folder")
    p.add_argument(
        "--format",
        choices=[s.lstrip(".") for s in suffixes(writing=True)],
        default=None,
        help="format of the output takes (takes of blendshape weights: csv, Live Link Face, or npz) (default: "
        "each input's own)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="skip takes whose outputs exist from a run with the "
        "same settings hash and the same input file (default: run every take)",
    )
    engine = p.add_mutually_exclusive_group()
    engine.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a running Dask scheduler, tcp://HOST:PORT; its "
        "workers must see the inputs and OUTDIR at the same paths (default: a local cluster)",
    )
    engine.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="worker processes of the local cluster, one thread each (default: one per core)",
    )
    p.add_argument(
        "--memory-limit",
        default="auto",
        metavar="BYTES",
        help="memory limit of each local worker, "
        "e.g. 4GiB; a worker over it is restarted and its take fails once Dask gives up on it "
        "(default: %(default)s, the machine's memory shared out)",
    )
    add_offline_arguments(p)
    return p


def add_offline_arguments(p: argparse.ArgumentParser) -> None:
    """Every option of ``python -m offline`` but the `LAYOUT` it replaces, in its groups.

    They are the actions of `offline.cli.parser` itself, copied as ``parents=`` copies a parser's (argparse has
    no public way to leave some out), so an option ``python -m offline`` gains is one here too; `unapplied`
    refuses one that `run_take` does not apply yet.
    """
    source = offline_parser()
    for group in source._action_groups:
        actions = [a for a in group._group_actions if a.dest not in LAYOUT]
        if actions:
            into = p._optionals if group is source._optionals else p.add_argument_group(group.title)
            for action in actions:
                into._add_action(action)


def applied() -> set[str]:
    """The options of ``python -m offline`` that `run_take` applies: the settings (through `settings_from`), the
    choosing options and `APPLIED`."""
    settings = argparse.ArgumentParser(add_help=False)
    add_settings_arguments(settings)
    return {a.dest for a in settings._actions} | set(CHOOSING) | set(REFINED_OPTIONS) | set(APPLIED)


def unapplied(args: argparse.Namespace) -> list[str]:
    """The options given that `run_take` does not apply (an option ``python -m offline`` gained since)."""
    known = applied() | set(LAYOUT)
    return [
        "/".join(a.option_strings)
        for a in offline_parser()._actions
        if a.dest not in known and getattr(args, a.dest, a.default) != a.default
    ]


def _engine(args: argparse.Namespace):
    """(client, cluster or None, what batch.json records about them)."""
    import dask
    from distributed import Client, LocalCluster

    if args.scheduler is not None:
        client = Client(args.scheduler, timeout="10s")
        return client, None, {"scheduler": args.scheduler, "workers": len(client.scheduler_info()["workers"])}
    workers = args.workers or len(os.sched_getaffinity(0))
    # One task at a time per worker thread: none waits on a worker that may die of another's memory. No
    # statistical profiler in the workers (it is for a dashboard there is none of; it slows a take by ~8%). And
    # glibc's own trimming: Dask's MALLOC_TRIM_THRESHOLD_ of 64 KB has every take fault its arrays' pages in
    # afresh (three times the page faults, ~15% of a take's time); arrays above 32 MB go back to the system anyway.
    local = {
        "distributed.scheduler.worker-saturation": 1.0,
        "distributed.worker.profile.enabled": False,
        "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    }
    with dask.config.set(local):
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            memory_limit=args.memory_limit,
            dashboard_address=None,
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},  # its HTTP server: loopback, any free port
            silence_logs=logging.WARNING if args.verbosity > 0 else logging.CRITICAL,  # -v: Dask's warnings
            preload=[__name__],
        )
    try:
        client = Client(cluster)
    except BaseException:
        cluster.close()
        raise
    limit = next(iter(cluster.scheduler_info["workers"].values()))["memory_limit"]
    return client, cluster, {"scheduler": None, "workers": workers, "memory_limit_bytes": limit}


def _as_completed(futures):
    from distributed import as_completed

    return as_completed(futures)


def _collect(future, record: dict, engine: dict) -> None:
    """Put a finished task's summary into `record`, or the error Dask gives for it."""
    if future.status == "finished":
        record.update(future.result())
    else:
        record.update(status="failed", error=_failed(future, engine))


def _failed(future, engine: dict) -> str:
    """One line for a task Dask itself failed (a worker that died, an exception a take does not explain)."""
    try:
        exc = future.exception()
    except BaseException as e:  # a cancelled future raises instead of giving its exception
        exc = e
    text = one_line(exc)
    if type(exc).__name__ == "KilledWorker":
        text = text.split(". ")[0]  # Dask's first sentence: how many workers died running it
        if engine.get("memory_limit_bytes"):
            text += f" (a local worker is restarted when over its memory limit, {engine['memory_limit_bytes']} bytes)"
    return f"{type(exc).__name__}: {text}"


@contextlib.contextmanager
def _sigterm_interrupts():
    """SIGTERM stops the run as Ctrl-C does."""

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    outdir = Path(os.path.abspath(args.outdir))
    try:
        import distributed  # noqa: F401
    except ImportError:
        print(f"{PROG}: error: needs Dask: pip install 'facial-anticipation[batch]'", file=sys.stderr)
        return 2
    try:
        if args.workers is not None and args.workers < 1:
            raise ValueError(f"--workers must be at least 1, got {args.workers}")
        if outdir.exists() and not outdir.is_dir():
            raise TakeError(str(outdir), "is not a folder")
        refused = unapplied(args)
        if refused:
            raise ValueError(f"{', '.join(refused)}: not applied by {PROG} yet")
        job, recorded, digest = job_from(args)
        takes, root = find_takes(args.inputs, outdir)
        plan = layout(takes, root, outdir, args.format)
        for take in plan:
            take["input"] = _stamp(take["source"])
        outdir.mkdir(parents=True, exist_ok=True)
    except (TakeError, ValueError, OSError) as exc:
        print(f"{PROG}: error: {error_line(exc)}", file=sys.stderr)
        return 2
    model = os.path.abspath(args.model) if args.model is not None else None
    before = previous_records(outdir) if args.resume else {}
    records = []
    for take in plan:
        old = before.get(take["source"])
        if old is not None and resumable(old, take, digest):
            records.append({**old, **take, "status": "skipped"})
        else:
            records.append({**take, "status": "pending", "settings_hash": digest})
    todo = [i for i, r in enumerate(records) if r["status"] == "pending"]
    meta = {
        "format": "offline-batch",
        "version": 1,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "argv": sys.argv[1:] if argv is None else list(argv),
        "root": str(root),
        "outdir": str(outdir),
        "settings_hash": digest,
        **recorded,
    }
    progress = Progress(len(todo), args.verbosity)
    if args.verbosity >= 0 and len(todo) < len(records):
        print(f"resuming: {len(records) - len(todo)} of {len(records)} takes already done", file=sys.stderr)
    t0, cancelled, last_write, futures = time.perf_counter(), False, 0.0, {}
    with _sigterm_interrupts():
        try:
            client, cluster, meta["engine"] = _engine(args) if todo else (None, None, None)
            marks = [time.perf_counter()]  # the engine is up, the takes are done, the engine is down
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
                    for future in _as_completed(futures):
                        i = futures.pop(future)
                        _collect(future, records[i], meta["engine"])
                        progress.update(records[i])
                        if time.perf_counter() - last_write > JOURNAL_EVERY_S:
                            write_summaries(outdir, meta, records)
                            last_write = time.perf_counter()
            except KeyboardInterrupt:
                cancelled = True
                for future, i in futures.items():  # done before the interrupt, not collected yet
                    if future.done():
                        _collect(future, records[i], meta["engine"])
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
            sweep(records)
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
        print(f"{len(records)} takes: {text}; wrote {outdir / SUMMARY_JSON} and {outdir / SUMMARY_CSV}")
    return 1 if counts["failed"] else 0
