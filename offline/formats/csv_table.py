"""The text table under every CSV layout: rows and cells, column names, a regular time column's frame rate.

Reads and writes no layout of its own: `animface_csv` and `openface_csv` read their columns from the `Cells`
that `read_table` returns, and their sniffs look at `header_cells` of the file's first bytes.
"""

from __future__ import annotations

import csv
import io
import itertools
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from offline.errors import TakeError
from offline.formats.archive import TAKE_HINT, human, memory_budget
from offline.formats.common import one_line

# Reading a CSV holds its cells as text, in Python's rows and then in numpy's table, before they are numbers. Before
# the file is opened: at least this many bytes of memory a byte of file (the bundled sample as an AnimFace CSV takes
# 8.8, a Live Link Face CSV 16, its short cells padded to its timecodes' width).
BYTES_PER_BYTE = 8
CELL_BYTES = 72  # a cell in Python's rows as the file is read: a short str (64 bytes, pymalloc's) and its slot
_BLOCK = 1 << 20  # cells converted to numbers at a time


@dataclass(frozen=True)
class Cells:
    """The body of a CSV file as text, with what error messages need."""

    table: np.ndarray  # (T, columns) str
    header: list[str]
    lines: list[int]  # the file line of each row
    source: str
    short: tuple[tuple[int, int], ...] = ()  # (row, cells it had) for the rows `read_table` padded with empty cells

    def numbers(self, cols: list[int]) -> np.ndarray:
        """Columns `cols` as (T, len(cols)) float64; empty cells and ``nan`` are NaN. Converted a block of rows at
        a time, so what it takes beyond the table is the numbers and one block's text."""
        out = np.empty((len(self.table), len(cols)))
        step = max(1, _BLOCK // max(1, len(cols)))
        for start in range(0, len(self.table), step):
            out[start : start + step] = self._numbers(start, self.table[start : start + step, cols], cols)
        return out

    def _numbers(self, first: int, block: np.ndarray, cols: list[int]) -> np.ndarray:
        cells = np.char.strip(block)
        cells = np.where(cells == "", "nan", cells)
        try:
            return cells.astype(np.float64)
        except ValueError:
            pass
        for r, row in enumerate(cells):  # error path only: find the first offending cell for the message
            for j, cell in enumerate(row):
                try:
                    float(cell)
                except ValueError:
                    t = first + r
                    where = f"line {self.lines[t]} (frame {t}), column {self.header[cols[j]]!r}"
                    raise TakeError(self.source, f"{where}: {str(cell)!r} is not a number") from None
        raise TakeError(self.source, "a cell is not a number")

    def fps(self, col: int) -> tuple[float | None, str]:
        """The rate of time column `col` when regular, else (None, why not)."""
        times = self.numbers([col])[:, 0]
        return fps_from_times(times, resolution(self.table[:, col]), self.header[col])


def read_table(
    file: Path, source: str, max_bytes: int | None = None, short_row: Callable[[list[str]], bool] | None = None
) -> tuple[Cells, dict[str, int]]:
    """The file's body as `Cells` and its column index by name (see `columns`).

    A CSV is read whole, its cells as text first: what that takes is bounded by `max_bytes` (None:
    `archive.memory_budget`, 4 GiB or half the free memory), checked before the file is opened (its apparent size,
    a sparse file's too, times `BYTES_PER_BYTE`), as its rows come in (`CELL_BYTES` a cell) and before the
    table of text is made (its longest cell sets every cell's width).

    Blank lines, and rows whose every cell is blank (a spreadsheet's ``,,,`` padding), are skipped; the first
    other row is the header. Raises `TakeError` for a file that is not UTF-8 (naming the line and the byte, or
    saying it is UTF-16), malformed CSV, an empty file, a header without rows, a file separated by semicolons or
    tabs instead of commas (refused, not guessed: such files usually write decimal commas too), a row whose cell
    count is not the header's and a column name that appears twice. A row with fewer cells than the header for
    which ``short_row(row)`` is true (a format's own short rows, such as Live Link Face's ``TIMECODE,0`` where the
    app lost the face) is padded with empty cells instead, and listed in `Cells.short`.
    """
    budget = memory_budget() if max_bytes is None else max_bytes
    why = f"({'4 GiB, or half the free memory' if max_bytes is None else 'the budget given'}; {TAKE_HINT})"
    size = os.stat(file).st_size  # the apparent size: what reading goes through, sparse or not
    if size * BYTES_PER_BYTE > budget:
        raise TakeError(
            source,
            f"a CSV of {human(size)} takes about {human(size * BYTES_PER_BYTE)} of memory to read; at most "
            f"{human(budget)} can be read {why}",
        )
    rows: list[list[str]] = []
    lines: list[int] = []
    cells = 0
    with open(file, "rb") as fh:
        raw = fh.read(2)
    if raw in (b"\xff\xfe", b"\xfe\xff"):
        raise TakeError(
            source,
            "is not a UTF-8 text file (it begins like UTF-16, a spreadsheet's 'Unicode text'); save it as CSV in UTF-8",
        )
    try:
        with open(file, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            try:
                for row in reader:
                    if any(cell.strip() for cell in row):
                        rows.append(row)
                        lines.append(reader.line_num)
                        cells += len(row)
                        if cells * CELL_BYTES > budget:
                            raise TakeError(
                                source,
                                f"line {reader.line_num}: {cells} cells so far, which take "
                                f"{human(cells * CELL_BYTES)} as text; at most {human(budget)} can be read {why}",
                            )
            except csv.Error as exc:
                raise TakeError(source, f"line {reader.line_num}: malformed CSV ({one_line(exc)})") from exc
    except UnicodeDecodeError as exc:
        raise TakeError(source, f"is not a UTF-8 text file ({_bad_byte(file)}); save it as UTF-8") from exc
    if not rows:
        raise TakeError(source, "the file is empty")
    header = [cell.strip() for cell in rows[0]]
    for sep, name in ((";", "semicolon"), ("\t", "tab")):
        if len(header) == 1 and sep in rows[0][0]:
            shown = rows[0][0].strip()
            shown = shown if len(shown) <= 40 else shown[:37] + "..."
            raise TakeError(
                source,
                f"looks {name}-separated (line {lines[0]}, {shown!r}, is one column): save it "
                "with commas between columns and points as decimal marks",
            )
    body, lines = rows[1:], lines[1:]
    if not body:
        raise TakeError(source, "the take has no frames (the file has only a header)")
    short: list[tuple[int, int]] = []
    for r, (row, line) in enumerate(zip(body, lines, strict=True)):
        if len(row) != len(header):
            if len(row) < len(header) and short_row is not None and short_row(row):
                short.append((r, len(row)))
                row.extend([""] * (len(header) - len(row)))
                continue
            raise TakeError(source, f"line {line} has {len(row)} cells, the header has {len(header)}")
    longest = max(1, max(map(len, itertools.chain.from_iterable(body))))
    table = len(body) * len(header) * 4 * longest  # numpy's text: 4 bytes a character, as wide as the longest
    if cells * CELL_BYTES + table > budget:
        raise TakeError(
            source,
            f"its {len(body)} x {len(header)} cells take {human(cells * CELL_BYTES + table)} as text (the longest "
            f"has {longest} characters, and sets every cell's width); at most {human(budget)} can be read {why}",
        )
    cells_read = Cells(np.array(body, dtype=f"<U{longest}"), header, lines, source, tuple(short))
    return cells_read, columns(header, source)


def _bad_byte(file: Path) -> str:
    """Where the file's first byte that is not UTF-8 is: "byte 0xe9 on line 3" (error path only)."""
    data = file.read_bytes()
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        return f"byte 0x{data[exc.start]:02x} on line {line}"
    return "a byte that is not UTF-8"


def header_cells(head: bytes) -> list[str]:
    """The header row's cells, stripped, as `read_table` would find them in a file that begins with `head`.

    For sniffing: never raises; bytes that are not UTF-8 or CSV give what can be read of them (or ``[]``), and
    `read_table` reports the problem when the file is read.
    """
    text = head.decode("utf-8-sig", errors="replace")
    try:
        for row in csv.reader(io.StringIO(text, newline="")):
            if len(row) > 1 or (row and row[0].strip()):
                return [cell.strip() for cell in row]
    except csv.Error:
        pass
    return []


def columns(header: list[str], source: str) -> dict[str, int]:
    """Column index by name; unnamed columns (a trailing comma) are ignored."""
    index: dict[str, int] = {}
    for col, name in enumerate(header):
        if not name:
            continue
        if name in index:
            raise TakeError(source, f"column {name!r} appears twice")
        index[name] = col
    return index


def resolution(cells: np.ndarray) -> float:
    """The step of the printed decimals of a column (1e-5 for "0.01667"); 0 for exponent notation."""
    cells = np.char.lower(np.char.strip(cells))
    if (np.char.find(cells, "e") >= 0).any():
        return 0.0
    dot = np.char.find(cells, ".")
    decimals = np.where(dot >= 0, np.char.str_len(cells) - dot - 1, 0)
    return 10.0 ** -int(decimals.max())


def fps_from_times(times: np.ndarray, resolution: float, column: str) -> tuple[float | None, str]:
    """The frame rate of a regular time column, else (None, why not).

    The rate is (T - 1) / span, snapped to the fewest decimals that the column's printed precision allows
    (AnimFace's 5-decimal times give 60, not 59.99999).
    """
    if times.size < 2:
        return None, f"a single frame has no time step in column {column!r}"
    if not np.isfinite(times).all():
        return None, f"column {column!r} has empty cells"
    steps = np.diff(times)
    if (steps <= 0).any():
        return None, f"the times in column {column!r} do not increase"
    span = float(times[-1] - times[0])
    fps_est = (times.size - 1) / span
    if np.abs(steps * fps_est - 1.0).max() > 0.01 + resolution * fps_est:
        return None, f"column {column!r} is not regular (steps {steps.min():.6g} to {steps.max():.6g} s)"
    return snap_rate(fps_est, resolution, span), ""


def snap_rate(fps: float, resolution: float, span: float) -> float:
    """A rate measured over ``span`` seconds of times printed to ``resolution``, snapped to the fewest decimals
    within what those digits can tell apart (5-decimal times give 60, not 59.99999)."""
    rel_tol = max(resolution / span, 1e-12)
    for decimals in range(7):
        snapped = round(fps, decimals)
        if snapped > 0 and abs(snapped - fps) <= rel_tol * fps:
            return snapped
    return fps
