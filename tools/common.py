"""What the tools share: the checkout's places, the options their command lines repeat, and small helpers.

The options (`COMMON`, added by `add_common_arguments`) are defined once here; a tool names the ones it takes and
changes only what is its own (the help sentence, a default). The helpers: a tool's parser (`tool_parser`), its
progress lines (`log`), the argument types for lists of sizes and counts (`parse_sizes`, `parse_ints`,
`parse_refs`), what a benchmark's JSON records about its run (`run_meta`) and the JSON itself (`write_json`,
`save_json`), and the environment of a child ``python -m ...`` that must import this checkout (`child_env`).

It imports the standard library only (and numpy where a JSON records its version), so that a tool that must run
without the project's packages (``tools.fuzz_osc``, which tests another checkout) can import it too.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]  # the checkout: the tools are run from here as python -m tools.NAME
SHARED_DATA = ROOT.parent / "shared" / "data"  # the real takes beside the project (see its README.md)

# --- argument types --------------------------------------------------------------------------------


def parse_sizes(text: str) -> list[tuple[int, int]]:
    """``"1500x41,10000x468"`` -> ``[(1500, 41), (10000, 468)]`` (frames x points)."""
    out = []
    for item in text.split(","):
        item = item.strip().lower()
        if not item:
            continue
        parts = item.split("x")
        if len(parts) != 2 or not all(p.isdigit() for p in parts):
            raise argparse.ArgumentTypeError(f"a size is FRAMESxPOINTS, e.g. 1500x41, got {item!r}")
        frames, points = int(parts[0]), int(parts[1])
        if frames < 60 or points < 2:
            raise argparse.ArgumentTypeError(f"a size needs at least 60 frames and 2 points, got {item!r}")
        out.append((frames, points))
    if not out:
        raise argparse.ArgumentTypeError(f"no sizes in {text!r}")
    return out


def parse_ints(text: str, what: str = "a point count", least: int = 2) -> list[int]:
    """``"41,468"`` -> ``[41, 468]``; every value at least ``least``."""
    out = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        if not item.isdigit() or int(item) < least:
            raise argparse.ArgumentTypeError(f"{what} is an integer of at least {least}, got {item!r}")
        out.append(int(item))
    if not out:
        raise argparse.ArgumentTypeError(f"no values in {text!r}")
    return out


def parse_refs(text: str | None) -> tuple[str, ...]:
    """``"A, B,,C"`` -> ``("A", "B", "C")``: ``--stabilize``'s reference points; none for ``None`` or ``""``."""
    return tuple(r.strip() for r in text.split(",") if r.strip()) if text else ()


# The options the tools repeat, in the order they are added: add_argument's settings, which a tool may change.
COMMON: dict[str, dict[str, Any]] = {
    "model": {"default": None, "metavar": "MODEL", "help": "a saved model (default: learn one from the take)"},
    "stabilize": {"default": None, "metavar": "REFS", "help": "reference points, comma-separated (default: none)"},
    "fps": {"type": float, "default": None, "help": "frame rate; overrides the file's own"},
    "points": {"type": parse_ints, "metavar": "N,...", "help": "point counts (default: %(default)s)"},
    "lookahead": {"type": int, "default": None, "help": "L in frames (default: %(default)s)"},
    "repeat": {"type": int, "default": None, "metavar": "N", "help": "best of N timings"},
    "seed": {"type": int, "default": 0, "help": "seed of the synthetic takes (default: %(default)s)"},
    "json": {"default": None, "metavar": "OUT", "help": "also save the figures as JSON"},
    "check": {"action": "store_true", "help": "exit 1 when a check fails"},
}


def tool_parser(doc: str | None, **kwargs: Any) -> argparse.ArgumentParser:
    """A tool's parser, described by the first paragraph of its docstring ``doc``, as written (not re-wrapped)."""
    return argparse.ArgumentParser(
        description=(doc or "").split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter, **kwargs
    )


def add_common_arguments(parser: argparse.ArgumentParser, **options: bool | dict[str, Any]) -> argparse.ArgumentParser:
    """Add the options of `COMMON` named in ``options``, in `COMMON`'s order.

    Parameters
    ----------
    parser : the tool's parser; changed in place (and returned)
    options : ``name=True`` adds ``--name`` as `COMMON` defines it; ``name={...}`` with those settings changed
        (``check={"help": "exit 1 when ..."}``, ``lookahead={"default": 18}``); ``name=False`` leaves it out.
        ``--points`` takes its default as text (``points={"default": "41,468"}``): argparse parses a text default
        as it parses a value given, and the help shows it as written.

    Raises
    ------
    TypeError
        For a name `COMMON` has not.
    """
    unknown = sorted(set(options) - set(COMMON))
    if unknown:
        raise TypeError(f"no common option {', '.join(unknown)}; the common options: {', '.join(COMMON)}")
    for name, settings in COMMON.items():
        given = options.get(name, False)
        if given is False:
            continue
        changed = given if isinstance(given, dict) else {}
        parser.add_argument("--" + name.replace("_", "-"), **{**settings, **changed})
    return parser


def add_cut_arguments(
    parser: argparse.ArgumentParser, source: Path, out: Path, start: int, frames: int
) -> argparse.ArgumentParser:
    """``--source``, ``--out``, ``--start``, ``--frames``: where a bundled sample is cut from, where it goes, and
    which frames (``tools.make_sample``, ``tools.make_weight_sample``); ``parser`` is changed in place."""
    parser.add_argument("--source", type=Path, default=source, help=source.name)
    parser.add_argument("--out", type=Path, default=out, help=f"the sample {out.suffix} to write")
    parser.add_argument("--start", type=int, default=start, help="first frame of the cut")
    parser.add_argument("--frames", type=int, default=frames, help="number of frames")
    return parser


def log(msg: str) -> None:
    """A progress line, on stderr at once (stdout holds the figures)."""
    print(msg, file=sys.stderr, flush=True)


# --- a run's record --------------------------------------------------------------------------------


def run_meta(script: str, argv: list[str] | None, **extra: Any) -> dict:
    """What a benchmark's JSON records about its run: command, versions, machine, load, then ``extra``."""
    import numpy as np
    import scipy

    return {
        "argv": sys.argv if argv is None else [script, *argv],
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "cpus": os.cpu_count(),
        "loadavg_before": os.getloadavg(),
        **extra,
    }


def write_json(path: str | os.PathLike, data: Any, **dump: Any) -> None:
    """``data`` as JSON indented by 2, and a newline; ``dump`` goes to `json.dump` (``allow_nan=False``, ...)."""
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=2, **dump)
        fh.write("\n")


def save_json(path: str | os.PathLike, meta: dict, rows: list) -> None:
    """``{"meta": meta, "rows": [...]}``, each row a dataclass (a benchmark's table, one row per size)."""
    write_json(path, {"meta": meta, "rows": [asdict(r) for r in rows]})


def child_env(extra: dict[str, str] | None = None, root: Path = ROOT) -> dict[str, str]:
    """This process's environment with ``root`` first on ``PYTHONPATH`` (a child ``python -m stream ...`` imports
    that checkout, not an installed copy), and ``extra`` on top."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(root), env.get("PYTHONPATH")]))
    env.update(extra or {})
    return env
