"""``python -m stream demo --weights``: the main job on the bundled blendshape take (SPEC B1-B2).

The bundled take `WEIGHT_SAMPLE` is 35 s of a real Live Link Face recording (ARKit's 52 weights at 30 fps; MIT,
``offline/data/alex_rom_3_sample.md``). The demo calibrates a weight model on it, replays it through the live
processor and writes, beside the model and the report, what left the stream as a Live Link Face CSV (the input's
header, timecodes and head and eye columns, only the weight cells changed: Unreal's importer reads it as it read
the input) and as a weights ``.npz`` with each frame's release, and a picture of a few channels before and after.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from offline.formats import atomic_output, write_take
from offline.model import Model
from offline.take import Take

WEIGHT_SAMPLE = "alex_rom_3_sample.csv"
OUTPUTS = ("recording.csv", "recording.npz", "report.json", "model.npz", "before_after.png", "before_after.gif")


def weight_sample_path() -> Path:
    """The bundled blendshape take (a trimmed real Live Link Face CSV, MIT)."""
    return Path(str(resources.files("offline") / "data" / WEIGHT_SAMPLE))


def write_weight_recording(out: Path, result, take: Take) -> list[Path]:
    """What left the stream, atomically: ``out/recording.csv`` (a Live Link Face CSV in the input's layout) and
    ``out/recording.npz`` (``weights`` (T, C), ``names``, ``fps``, ``emitted_after_input`` (T,), ``latency_s``
    (T,); `offline.read_take` reads it as a take of weights).

    Parameters
    ----------
    out : Path
        An existing folder.
    result : stream.replay.Replay
        ``positions`` (T, C, 3), channel ``n``'s weight in ``[:, n, 0]``.
    take : Take
        The take replayed (its ``meta`` carries the CSV layout the first file is written in).
    """
    positions = np.asarray(result.positions)
    csv = out / "recording.csv"
    write_take(csv, Take(positions, take.fps, list(take.names or []), take.units, source=str(csv), meta=take.meta))
    npz = out / "recording.npz"
    with atomic_output(npz) as tmp:
        np.savez(
            tmp,
            weights=positions[:, :, 0],
            names=np.array(take.names),
            fps=take.fps,
            emitted_after_input=np.asarray(result.emitted_after_input),
            latency_s=np.asarray(result.latency_s),
        )
    return [csv, npz]


def plot(model: Model, take: Take, result, path: Path) -> Path | None:
    """The before/after picture (`stream.figures.weights`), or None without matplotlib."""
    try:
        from stream.figures.weights import plot_weights_before_after
    except ModuleNotFoundError:
        return None
    return plot_weights_before_after(model, take, result, path)
