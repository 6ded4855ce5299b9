"""What every take format shares: atomic output, the errors that mean "cannot read/write", units, frame rates.

Reads and writes no format of its own. `atomic_output` is also what the drivers use to write their own ``.npz``
outputs (recordings, models).
"""

from __future__ import annotations

import contextlib
import csv
import os
import signal
import threading
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from offline.errors import TakeError
from offline.files import temporary_beside
from offline.take import Take

# Exceptions that mean "this file cannot be read/written" rather than a bug in a format module.
IO_ERRORS = (OSError, ValueError, EOFError, RuntimeError, zipfile.BadZipFile, zlib.error, csv.Error)

_UNIT_WORDS = {
    "px": "px", "pixel": "px", "pixels": "px",
    "mm": "mm", "millimeter": "mm", "millimeters": "mm", "millimetre": "mm", "millimetres": "mm",
    "cm": "cm", "centimeter": "cm", "centimeters": "cm", "centimetre": "cm", "centimetres": "cm",
    "m": "m", "meter": "m", "meters": "m", "metre": "m", "metres": "m",
}  # fmt: skip


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a fresh temporary path beside `path` (same suffix); rename it onto `path` on success.

    On any exception the temporary file is removed and the exception propagates, so no half-written file is
    ever left at `path` (an existing file there stays as it was).
    """
    target = Path(path)
    if not target.parent.is_dir():
        raise TakeError(str(path), f"cannot write: directory {str(target.parent)!r} does not exist")
    tmp = temporary_beside(target)
    created = False
    try:
        # A Ctrl-C between creating the file and knowing it was created would leave it behind: the signals wait.
        with _signals_deferred():
            # O_EXCL: never clobber a stranger's file; mode 0o666 lets the umask decide, as open() would.
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            created = True
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        if created:
            with contextlib.suppress(OSError), _signals_deferred():  # a second Ctrl-C must not leave it either
                tmp.unlink()
        raise


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM held back for the block (in the main thread, the only one Python delivers them to)."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    before = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


def one_line(exc: BaseException) -> str:
    """The text of `exc` on one line (its type's name when it has no text), for a `TakeError` message."""
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def unit_name(raw: str) -> str:
    """Short unit name for a unit string ("pixels (x,y ...)" -> "px"); unknown strings are kept."""
    text = raw.strip()
    word = text.split("(")[0].split()[0].lower() if text and text.split("(")[0].split() else ""
    return _UNIT_WORDS.get(word, text)


def written_rate(value: float, dtype: np.dtype) -> float:
    """A float32 rate (npz, C3D) read as the decimal it was written from: 59.94, not 59.9399986."""
    if dtype == np.float32:
        return float(str(np.float32(value)))
    return float(value)


def pick_fps(source: str, own: float | None, given: float | None, why_none: str) -> tuple[float, str]:
    """The frame rate to use and where it came from ("argument" or "file").

    `given` (the caller's ``fps``) wins over `own` (the file's); with neither, a `TakeError` says `why_none`.
    """
    if given is not None:
        return given, "argument"
    if own is not None:
        return own, "file"
    raise TakeError(source, f"{why_none}; give the frame rate with --fps")


def point_names(take: Take) -> list[str]:
    """The take's point names, or ``p0, p1, ...`` for formats that need a name per point (CSV, C3D)."""
    return take.names if take.names is not None else [f"p{n}" for n in range(take.points)]


# The largest sample a take may hold, in magnitude: float32's range, what every live input and output carries (a
# value past it cannot come live). No capture comes near it, and the analysis of what is within never overflows.
MAX_SAMPLE = float(np.finfo(np.float32).max)
_CHUNK = 1 << 20  # samples looked at a time on the error path


def check_values(take: Take) -> None:
    """Refuse a take holding a finite sample larger than `MAX_SAMPLE` in magnitude, in one line naming the
    point (or channel) and frame of the largest; non-finite samples are missing ones and pass.

    Every reader's take goes through it (`offline.formats.read_take`), so calibrating, replaying, sending and
    ``python -m offline`` refuse the same take with the same line."""
    x = take.positions
    if x.size == 0:
        return
    hi, lo = np.fmax.reduce(x, axis=None), np.fmin.reduce(x, axis=None)  # NaN ignored, no copy of the take
    if not (hi > MAX_SAMPLE or lo < -MAX_SAMPLE):
        return
    flat = x.reshape(x.shape[0], -1)
    step = max(1, _CHUNK // max(1, flat.shape[1]))
    largest, where = 0.0, None
    for start in range(0, flat.shape[0], step):
        a = np.abs(flat[start : start + step])
        a[~np.isfinite(a)] = 0.0
        k = int(np.argmax(a))
        if a.flat[k] > largest:
            largest, where = float(a.flat[k]), (start + k // flat.shape[1], (k % flat.shape[1]) // 3)
    if where is None or largest <= MAX_SAMPLE:
        return  # only infinities: missing samples
    from offline.blendshapes import WEIGHT_UNITS

    t, n = where
    what = "channel" if take.units == WEIGHT_UNITS else "point"
    raise TakeError(
        take.source,
        f"{what} {take.point_name(n)!r} has samples too large to analyse (the largest is {largest:.3g}, at frame "
        f"{t}; a take's samples are at most {MAX_SAMPLE:.3g} in magnitude, float32's range)",
    )
