"""Anticipation for facial animation, on a whole take (Choi, Kim, Lee, CASA 2004).

The public API::

    from offline import learn, anticipate, read_take, write_take
    take = read_take("take.c3d")
    result = anticipate(take, stabilize=("ForeHead_M", "ForeHead_L", "ForeHead_R", "NoseTop"))
    write_take("out.c3d", result.positions, take.fps, take.names, take.units)
"""

from offline.analysis import analyse
from offline.errors import TakeError
from offline.model import Model
from offline.pipeline import Result, anticipate, learn
from offline.settings import Settings
from offline.take import Take


def read_take(path, fps=None, performer_left=None):
    """Read a take (.npz, .csv including the Live Link Face CSV, .c3d); see :func:`offline.formats.read_take`."""
    from offline.formats import read_take as _read

    return _read(path, fps=fps, performer_left=performer_left)


def write_take(path, positions, fps=None, names=None, units=""):
    """Write a take atomically, ``write_take(path, take)`` or ``write_take(path, positions, fps, names, units)``;
    the format follows the suffix and the take's kind; see :func:`offline.formats.write_take`."""
    from offline.formats import write_take as _write

    return _write(path, positions, fps, names, units)


__all__ = [
    "Model",
    "Result",
    "Settings",
    "Take",
    "TakeError",
    "analyse",
    "anticipate",
    "learn",
    "read_take",
    "write_take",
]
