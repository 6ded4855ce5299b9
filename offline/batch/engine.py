"""The Dask side of ``python -m offline batch``: a ``LocalCluster`` of one-thread worker processes or the cluster at
``--scheduler``, and what a finished task gives back. Scheduling, retries and worker deaths are Dask's.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import threading

from offline.formats.common import one_line


def dask_setup(worker) -> None:
    """Preload of the local cluster's workers: a Ctrl-C at the terminal is the client's to handle."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def describe(client, cluster, meta: dict) -> str:
    """What the batch runs on, as a Dask user reads it: the local cluster's workers or the scheduler's address,
    and the dashboard's link (none without Bokeh, Dask's dashboard server)."""
    if cluster is None:
        n = meta["workers"]
        where = f"the Dask scheduler at {meta['scheduler']}: {n} worker{'' if n == 1 else 's'}"
    else:
        gb = meta["memory_limit_bytes"] / 1e9
        where = f"Dask's local cluster: {meta['workers']} worker processes, 1 thread and {gb:.1f} GB each"
    try:
        import bokeh  # noqa: F401  # Dask serves its dashboard with it
    except ModuleNotFoundError:
        return where + "; no dashboard (pip install bokeh)"
    return where + f"; dashboard {client.dashboard_link}"


def start(args: argparse.Namespace):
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


def as_completed(futures):
    from distributed import as_completed

    return as_completed(futures)


def collect(future, record: dict, engine: dict) -> None:
    """Put a finished task's summary into `record`, or the error Dask gives for it."""
    if future.status == "finished":
        record.update(future.result())
    else:
        record.update(status="failed", error=failed(future, engine))


def failed(future, engine: dict) -> str:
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
