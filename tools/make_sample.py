"""Cut the bundled sample take out of the shared AnimFace recording.

The sample is frames [60, 780) of AnimFace_Cheeks (1.000 s to 12.983 s at 60 fps): it starts in the calm
stretch before the first smile and ends in the calm moment between the mouth-stretch and the long pucker, so
frame 0 is a rest pose and the window holds whole smile / narrowing / stretch cycles. Positions, names, units
and fps are copied unchanged; time_s is re-based to start at 0.

Run from the repository root (as a module: it imports ``tools.common``)::

    python -m tools.make_sample [--source PATH] [--out PATH] [--start 60] [--frames 720]
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from offline.formats import atomic_output
from tools.common import ROOT, SHARED_DATA, add_cut_arguments, tool_parser

SOURCE = SHARED_DATA / "animface" / "AnimFace_Cheeks.npz"
OUT = ROOT / "offline" / "data" / "animface_cheeks_sample.npz"
START, FRAMES = 60, 720


def cut_sample(source: Path, out: Path, start: int = START, frames: int = FRAMES) -> dict[str, np.ndarray]:
    """Write frames ``[start, start + frames)`` of `source` to `out` atomically; return the arrays written."""
    with np.load(source, allow_pickle=False) as src:
        positions = src["positions"]
        if not 0 <= start < start + frames <= positions.shape[0]:
            total = positions.shape[0]
            raise SystemExit(f"{source}: frames [{start}, {start + frames}) are outside its {total} frames")
        fps = src["fps"]
        arrays = {
            "positions": positions[start : start + frames].copy(),  # float32, values unchanged
            "fps": fps,
            "marker_names": src["marker_names"],
            "units": src["units"],
            "time_s": (np.arange(frames) / float(fps)).astype(src["time_s"].dtype),
        }
    with atomic_output(out) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return arrays


def main(argv: list[str] | None = None) -> int:
    parser = add_cut_arguments(tool_parser(__doc__), SOURCE, OUT, START, FRAMES)
    args = parser.parse_args(argv)
    arrays = cut_sample(args.source, args.out, args.start, args.frames)
    t, n, _ = arrays["positions"].shape
    last = args.start + t - 1
    print(f"wrote {args.out}: frames {args.start}-{last} of {args.source.name}, {t} frames x {n} points")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
