"""What a run of ``python -m offline batch`` will do, decided on the client: the takes its inputs name, where
each one's outputs go, the settings every task runs with and their hash, and which takes ``--resume`` skips.
"""

from __future__ import annotations

import argparse
import glob
import hashlib
import json
import os
from pathlib import Path

from offline import bounded_json
from offline.batch.summary import SUMMARY_CSV, SUMMARY_JSON
from offline.batch.task import model_with
from offline.errors import TakeError
from offline.formats import suffixes
from offline.options import CHOOSING, REFINED_OPTIONS, settings_from, take_budget

REPORT_SUFFIX = ".report.json"
DONE = ("ok", "skipped")  # statuses whose outputs are complete
MAX_SUMMARY_DEPTH = 16  # the nesting of a batch.json read back (its own is 4)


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
        "max_bytes": take_budget(args),  # how much a take may take to read: not a setting, not hashed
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
        recorded["settings"] = model_with(args.model, given).settings.to_json()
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


def input_stamp(source: str) -> list[int]:
    st = os.stat(source)
    return [st.st_size, st.st_mtime_ns]


def resumable(previous: dict | None, take: dict, digest: str) -> bool:
    """Whether a previous record of `take` stands: done with the same settings hash, from the same input file
    (size and modification time) and with both outputs there."""
    return (
        previous is not None
        and previous.get("status") in DONE
        and previous.get("settings_hash") == digest
        and previous.get("input") == input_stamp(take["source"])
        and all(Path(take[k]).is_file() for k in ("output", "report"))
    )


def previous_records(outdir: Path) -> dict[str, dict]:
    """The records of the last run into `outdir` (its batch.json) by source path; none when unreadable."""
    try:
        data = bounded_json.loads((outdir / SUMMARY_JSON).read_text(), MAX_SUMMARY_DEPTH)
        return {r["source"]: r for r in data["takes"]}
    except (OSError, ValueError, KeyError, TypeError):
        return {}
