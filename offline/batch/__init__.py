"""``python -m offline batch``: many takes through ``python -m offline`` at once, on a Dask cluster.

Each take is one Dask task, :func:`run_take`, a pure function of the take's path and the settings: it reads the
take, anticipates it exactly as ``python -m offline`` does, writes the output take and its report atomically
under the output folder and returns a small summary. Scheduling, retries and worker deaths are Dask's: with no
``--scheduler`` a ``LocalCluster`` of worker processes (one per core, one thread each, a memory limit each);
with ``--scheduler tcp://HOST:PORT`` the cluster there, whose workers must see the same files. The client keeps
the summaries and writes ``batch.json`` and ``batch.csv`` (atomically, also along the way so an interrupted run
can be resumed).

One concept a module: `task` (the task on a worker), `plan` (the takes, where their outputs go, the settings and
their hash, what ``--resume`` skips), `engine` (the Dask cluster), `run` (submitting, collecting, cancelling),
`summary` (``batch.json``, ``batch.csv`` and the progress) and `cli` (the command line).
"""

from offline.batch.cli import APPLIED, LAYOUT, applied, main, parser, unapplied
from offline.batch.plan import REPORT_SUFFIX, find_takes, job_from, layout, previous_records, resumable
from offline.batch.run import PROG
from offline.batch.summary import COLUMNS, SUMMARY_CSV, SUMMARY_JSON, Progress, progress_bar, take_line, write_summaries
from offline.batch.task import error_line, run_take

__all__ = [
    "APPLIED",
    "COLUMNS",
    "LAYOUT",
    "PROG",
    "REPORT_SUFFIX",
    "SUMMARY_CSV",
    "SUMMARY_JSON",
    "Progress",
    "applied",
    "error_line",
    "find_takes",
    "job_from",
    "layout",
    "main",
    "parser",
    "previous_records",
    "progress_bar",
    "resumable",
    "run_take",
    "take_line",
    "unapplied",
    "write_summaries",
]
