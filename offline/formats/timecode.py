"""Live Link Face timecodes (``HH:MM:SS:FF.fff``, ``FF.fff`` in 1/60 s in every known recording): read, written and
the step they are printed at."""

from __future__ import annotations

import re

TIMECODE_RATE = 60.0  # what FF.fff counts per second in every known Live Link Face CSV
TIMECODE = re.compile(r"\s*(\d+):(\d{1,2}):(\d{1,2}):(\d{1,2}(?:\.\d*)?)\s*")


def timecode_seconds(code: str, rate: float = TIMECODE_RATE) -> float:
    """Seconds of a Live Link Face timecode ``HH:MM:SS:FF.fff`` (``FF.fff`` in 1/`rate` s; any number of hours).

    Raises
    ------
    ValueError
        Not of that form, or minutes, seconds or frames out of range.
    """
    match = TIMECODE.fullmatch(code)
    if match is None:
        raise ValueError(f"{code!r} is not a timecode HH:MM:SS:FF.fff")
    hours, minutes, seconds = (int(g) for g in match.groups()[:3])
    frames = float(match.group(4))
    if minutes >= 60 or seconds >= 60 or frames >= rate:
        raise ValueError(f"{code!r} is not a timecode (minutes and seconds below 60, frames below {rate:g})")
    return hours * 3600.0 + minutes * 60.0 + seconds + frames / rate


def format_timecode(seconds: float, rate: float = TIMECODE_RATE) -> str:
    """The Live Link Face timecode of a time in seconds (``HH:MM:SS:FF.fff``, at least two digits of hours)."""
    thousandths = int(round(seconds * rate * 1000.0))
    per_second = int(round(rate * 1000.0))
    whole, frac = divmod(thousandths, per_second)
    minutes, secs = divmod(whole, 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours:02d}:{minutes:02d}:{secs:02d}:{frac // 1000:02d}.{frac % 1000:03d}"


def timecode_resolution(timecodes: list[str], rate: float) -> float:
    """The step of the printed timecodes in seconds (their FF fraction's last digit)."""
    last = [c.strip().rpartition(":")[2] for c in timecodes]
    digits = max(len(f.rpartition(".")[2]) if "." in f else 0 for f in last)
    return 10.0**-digits / rate
