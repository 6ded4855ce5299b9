"""The command line of ``python -m offline batch``: every option of ``python -m offline`` but the input and the
outputs, the settings checked and the run planned (`offline.batch.plan`) before anything runs, then the run
(`offline.batch.run`).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from offline.batch.plan import find_takes, input_stamp, job_from, layout, previous_records, resumable
from offline.batch.run import PROG, run
from offline.batch.task import error_line
from offline.cli import parser as offline_parser
from offline.errors import TakeError
from offline.files import check_output_folder
from offline.formats import suffixes
from offline.options import CHOOSING, REFINED_OPTIONS, add_settings_arguments

# The options of python -m offline that the batch's layout replaces: the input, the outputs, plots and models.
LAYOUT = ("help", "input", "output", "report", "plots", "save_model", "overwrite")  # OUTDIR: no input written over
# Those run_take applies besides the settings and the choosing options.
APPLIED = (
    "model",
    "frame",
    "fps",
    "horizon",
    "live",
    "rescale",
    "resample",
    "performer_left",
    "max_take_mb",
    "verbosity",
)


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
        check_output_folder(outdir)  # not a folder, or one where nothing can be written: refused before the run
        refused = unapplied(args)
        if refused:
            raise ValueError(f"{', '.join(refused)}: not applied by {PROG} yet")
        if getattr(args, "region_gains", None) and args.model is not None:
            raise ValueError(f"--gain is learned into a model: {args.model} applies its own")
        job, recorded, digest = job_from(args)
        takes, root = find_takes(args.inputs, outdir)
        plan = layout(takes, root, outdir, args.format)
        for take in plan:
            take["input"] = input_stamp(take["source"])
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
    return run(args, records, job, model, outdir, meta)
