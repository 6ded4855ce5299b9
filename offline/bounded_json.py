"""JSON read with its nesting bounded: the depth of a text's arrays and objects is measured before ``json.loads``
parses it, so a file of a million ``[`` is refused in one line instead of raising RecursionError in the parser.

The measure is one pass of NumPy over the text's brackets, quotes and backslashes: a bracket inside a string is
not counted, a quote after an odd run of backslashes does not end one. On any text whose beginning ``json`` parses,
it is the depth the parser reaches, so no text gets past it deeper than allowed.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

_QUOTE, _BACKSLASH = ord('"'), ord("\\")
_STEP = np.zeros(256, dtype=np.int8)  # what a byte does to the depth outside strings
_STEP[[ord("["), ord("{")]], _STEP[[ord("]"), ord("}")]] = 1, -1
_SPECIAL = _STEP != 0
_SPECIAL[[_QUOTE, _BACKSLASH]] = True


class TooDeepError(ValueError):
    """JSON nested deeper than allowed: the message says how deep and the bound."""


def nesting(text: str) -> int:
    """The deepest nesting of arrays and objects in a JSON text (0 for a number or a string; brackets inside
    strings are not counted)."""
    raw = np.frombuffer(text.encode("utf-8", "surrogatepass"), dtype=np.uint8)
    at = np.flatnonzero(_SPECIAL[raw])
    if not at.size:
        return 0
    code = raw[at]
    backslash = code == _BACKSLASH
    # A backslash's run of backslashes right before it: its length decides whether the character after is escaped.
    follows = np.zeros(at.size, dtype=bool)
    follows[1:] = backslash[1:] & backslash[:-1] & (at[1:] == at[:-1] + 1)
    run_start = np.maximum.accumulate(np.where(backslash & ~follows, np.arange(at.size), 0))
    run = np.where(backslash, np.arange(at.size) - run_start + 1, 0)
    escaped = np.zeros(at.size, dtype=bool)
    escaped[1:] = backslash[:-1] & (at[:-1] == at[1:] - 1) & (run[:-1] % 2 == 1)
    quote = (code == _QUOTE) & ~escaped
    outside = np.cumsum(quote) % 2 == 0  # a bracket with an even number of quotes before it is outside strings
    depth = np.cumsum(np.where(outside, _STEP[code], 0), dtype=np.int64)
    return int(max(depth.max(), 0))


def loads(text: str, max_depth: int) -> Any:
    """``json.loads(text)`` when its nesting is at most `max_depth`.

    Raises
    ------
    TooDeepError
        Nesting deeper than `max_depth` (a ValueError), before anything is parsed.
    json.JSONDecodeError
        Not JSON (a ValueError too).
    """
    depth = nesting(text)
    if depth > max_depth:
        raise TooDeepError(f"JSON nested {depth} levels deep, at most {max_depth} are read")
    return json.loads(text)
