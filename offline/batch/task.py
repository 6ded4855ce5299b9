"""The task of ``python -m offline batch``: one take through ``python -m offline``, on a worker.

`run_take` is a pure function of the take's path and the settings (`offline.batch.plan.job_from`): it reads the
take, anticipates it exactly as ``python -m offline`` does, writes the output take and its report atomically and
returns a small summary, which is all that travels back to the client.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import socket
import sys
import time
from dataclasses import replace
from pathlib import Path

from offline.errors import TakeError
from offline.formats import read_take, write_take
from offline.formats.common import atomic_output, one_line
from offline.model import Model
from offline.options import CHOOSING, REFINED_OPTIONS, load_model
from offline.pipeline import anticipate
from offline.regions import is_weight_units
from offline.settings import Settings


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
        take = read_take(
            source, fps=job["fps"], performer_left=job.get("performer_left"), max_bytes=job.get("max_bytes")
        )
        summary.update(frames=take.frames, fps=take.fps, **_extent(take))
        if take.fps > 240 and job["fps"] is None:
            summary["warning"] = f"{take.fps:g} fps from the file's timestamps; pass --fps if that is wrong"
        chosen = model_with(model, job["choosing"]) if model is not None else None
        settings = None if chosen is not None else Settings.from_json(job["settings"])
        if settings is not None and settings.stabilize and is_weight_units(take.units):
            # --stabilize over a shoot of markers and weights: the references are the markers'; weights have no
            # head motion to remove (their rotations are apart), so they go on without them.
            settings = replace(settings, stabilize=())
            note = "--stabilize applies to the marker takes, not to this take of blendshape weights"
            summary["warning"] = f"{summary['warning']}; {note}" if summary.get("warning") else note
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
            json.dump(result.report, fh, indent=1)  # the bytes offline.options.write_json writes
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


def model_with(path: str, given: dict) -> Model:
    """The model at `path` with the choosing options `given` replacing its own, as ``python -m offline``."""
    return load_model(path, argparse.Namespace(**{**dict.fromkeys((*CHOOSING, *REFINED_OPTIONS)), **given}))


def error_line(exc: BaseException) -> str:
    """One line for a failed take: what ``python -m offline`` prints after "error: "."""
    if isinstance(exc, ModuleNotFoundError):
        return f"{exc.name} is not installed: pip install 'facial-anticipation[c3d]'"
    if isinstance(exc, OSError) and not isinstance(exc, TakeError):
        return str(TakeError(str(exc.filename or "output"), exc.strerror or one_line(exc)))
    return one_line(exc)
