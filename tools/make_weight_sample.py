"""Cut the bundled blendshape sample out of the shared Live Link Face recording alex_rom_3.csv.

The sample is frames [1890, 2940) of alex_rom_3 (30 fps: source times 63.0 s to 98.0 s, 35 s): brow raises,
smiles, mouth openings, puckers and frowns, starting on a near-rest face. It is a Live Link Face CSV: the header
line and the rows of those frames copied byte for byte (timecodes, weights, head and eye columns unchanged), so it
is also an example of the format, with one row the app did not write (source frame 2126, sample frame 236).
Frames are counted as ``offline.read_take`` counts them (a missing row is a missing frame).

Run from the repository root (as a module: it imports ``tools.common``)::

    python -m tools.make_weight_sample [--source PATH] [--out PATH] [--start 1890] [--frames 1050]
"""

from __future__ import annotations

from pathlib import Path

from offline.formats import atomic_output
from offline.formats.livelink_csv import read_csv
from tools.common import ROOT, SHARED_DATA, add_cut_arguments, tool_parser

SOURCE = SHARED_DATA / "arkit" / "alex_rom_3.csv"
OUT = ROOT / "offline" / "data" / "alex_rom_3_sample.csv"
START, FRAMES = 1890, 1050


def cut_weight_sample(source: Path, out: Path, start: int = START, frames: int = FRAMES) -> tuple[int, int]:
    """Write the header and the rows of frames ``[start, start + frames)`` of `source` to `out` atomically, byte
    for byte; return ``(rows written, rows missing in that range)``."""
    layout = read_csv(source, str(source), None).original
    assert layout is not None
    total = int(layout.rows[-1]) + 1
    if not 0 <= start < start + frames <= total:
        raise SystemExit(f"{source}: frames [{start}, {start + frames}) are outside its {total} frames")
    with open(source, "rb") as fh:
        lines = fh.read().splitlines(keepends=True)
    header, body = lines[0], lines[1:]
    if len(body) != len(layout.rows):  # a blank or padding line would shift every row after it
        raise SystemExit(f"{source}: {len(body)} lines after the header, {len(layout.rows)} rows read")
    keep = [i for i, f in enumerate(layout.rows.tolist()) if start <= f < start + frames]
    for i in (keep[0], keep[-1]):
        if not body[i].decode("utf-8").startswith(layout.timecodes[i]):
            raise SystemExit(f"{source}: line {i + 2} is not the row read there")
    with atomic_output(out) as tmp, open(tmp, "wb") as fh:
        fh.write(header)
        fh.writelines(body[i] for i in keep)
    return len(keep), frames - len(keep)


def main(argv: list[str] | None = None) -> int:
    parser = add_cut_arguments(tool_parser(__doc__), SOURCE, OUT, START, FRAMES)
    args = parser.parse_args(argv)
    rows, missing = cut_weight_sample(args.source, args.out, args.start, args.frames)
    print(
        f"wrote {args.out}: frames {args.start}-{args.start + args.frames - 1} of {args.source.name}, "
        f"{rows} rows ({missing} missing)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
