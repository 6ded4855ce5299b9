"""Reading a NumPy ``.npz`` archive without trusting it: what each member holds is known before it is read.

An ``.npz`` is a zip of ``.npy`` members. `Archive` lists the members from the zip's directory (each one's
uncompressed size, ``ZipInfo.file_size``, an upper bound on what reading it can ever decompress) and reads each
member's ``.npy`` header (`numpy.lib.format.read_magic`, ``read_array_header_1_0`` / ``_2_0``) for its shape and
dtype. The caller checks shapes, dtypes and sizes against what it expects, and against `memory_budget`, before
any array is allocated. A member whose stored size is not the one its header describes (a decompression bomb, a
header that lies, a truncated member) and a member holding Python objects are refused when they are read.

Reads no take of its own: the ``.npz`` take reader (`npz`) and `offline.model.Model.load` are built on it.
"""

from __future__ import annotations

import math
import os
import stat
import zipfile
import zlib
from dataclasses import dataclass

import numpy as np

from offline.files import file_type
from offline.formats.common import one_line

MAX_BYTES = 4 << 30  # the most array bytes one file may bring, whatever the machine
MAX_MEMBERS = 1024  # members described at most (each costs a header read)
NPY_MAGIC = b"\x93NUMPY"


class ArchiveError(ValueError):
    """An archive (or one member of it) that cannot be read; the text says why, without the file's name."""


def human(n: float) -> str:
    """A byte count for messages: ``"4.66 GB"``, ``"24 TB"``, ``"96 B"`` (decimal units)."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("KB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def available_memory() -> int | None:
    """The memory available to allocate now, in bytes (Linux ``MemAvailable``), or None when unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def memory_budget() -> int:
    """The most bytes of arrays one file may bring: `MAX_BYTES` (4 GiB), or half the available memory if less
    (what is read is then copied and filtered a few times)."""
    avail = available_memory()
    return MAX_BYTES if avail is None else max(0, min(MAX_BYTES, avail // 2))


# What a take's refusal adds: the command lines' option that sets another budget.
TAKE_HINT = "--max-take-mb sets another"


def over_budget(what: str, nbytes: int, budget: int | None = None, hint: str = "") -> str | None:
    """The message refusing `nbytes` for `what` when they exceed `budget` (default `memory_budget()`), else None;
    `hint` ends the parenthesis (`TAKE_HINT`)."""
    why = "4 GiB, or half the free memory" if budget is None else "the budget given"
    budget = memory_budget() if budget is None else budget
    if nbytes <= budget:
        return None
    why += f"; {hint}" if hint else ""
    return f"{what} would take {human(nbytes)}; at most {human(budget)} can be read ({why})"


@dataclass(frozen=True)
class Member:
    """One ``.npy`` member as its header and the zip's directory describe it (no data read).

    Attributes
    ----------
    key : str
        The member's name without ``.npy`` (the key ``numpy.load`` gives it).
    shape : tuple[int, ...]
    dtype : numpy.dtype
    fortran_order : bool
    stored : int
        Uncompressed bytes of the member (header and data), from the zip's directory.
    offset : int
        Bytes of the ``.npy`` header before the data.
    """

    key: str
    shape: tuple[int, ...]
    dtype: np.dtype
    fortran_order: bool
    stored: int
    offset: int

    @property
    def size(self) -> int:
        """Elements, as a Python int (no overflow for a header claiming terabytes)."""
        return math.prod(self.shape)

    @property
    def nbytes(self) -> int:
        return self.size * self.dtype.itemsize

    @property
    def ndim(self) -> int:
        return len(self.shape)

    def describe(self) -> str:
        """``"float64 (720, 41, 3)"``, for messages."""
        return f"{self.dtype} {self.shape}"


class Archive:
    """An open ``.npz`` whose members are described (`members`) before any is read (`read`).

    Parameters
    ----------
    file : path
        The archive.

    Raises
    ------
    ArchiveError
        Not a regular file (a FIFO, a device), not a zip file (a text file, a truncated archive: "not a zip
        file"), a single ``.npy`` array, too many
        members, a member whose ``.npy`` header cannot be read. ``OSError`` for a file that cannot be opened.
    """

    def __init__(self, file: str | os.PathLike[str]):
        mode = os.stat(file).st_mode
        if not stat.S_ISREG(mode):  # before open(): a FIFO would block it for ever, a device never end
            raise ArchiveError(f"it is {file_type(mode)}, not a regular file")
        with open(file, "rb") as fh:
            head = fh.read(len(NPY_MAGIC))
        if head == NPY_MAGIC:
            raise ArchiveError("it holds a single .npy array, not an .npz archive")
        try:
            self._zip = zipfile.ZipFile(file)
        except zipfile.BadZipFile as exc:
            why = f"a damaged or truncated zip file: {one_line(exc)}" if head.startswith(b"PK") else "not a zip file"
            raise ArchiveError(why) from exc
        try:
            infos = [i for i in self._zip.infolist() if i.filename.endswith(".npy") and not i.is_dir()]
            if len(infos) > MAX_MEMBERS:
                raise ArchiveError(f"{len(infos)} arrays; at most {MAX_MEMBERS} are read")
            self.members: dict[str, Member] = {}
            self._infos: dict[str, zipfile.ZipInfo] = {}
            for info in infos:
                key = info.filename[: -len(".npy")]
                self.members[key] = self._describe(key, info)
                self._infos[key] = info
        except BaseException:
            self._zip.close()
            raise

    def _describe(self, key: str, info: zipfile.ZipInfo) -> Member:
        try:
            with self._zip.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                elif version == (2, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
                else:
                    raise ArchiveError(f"key {key!r}: .npy format version {version[0]}.{version[1]} is not read here")
                offset = fh.tell()
        except ArchiveError:
            raise
        except (
            ValueError,
            EOFError,
            OSError,
            RuntimeError,
            NotImplementedError,
            zipfile.BadZipFile,
            zlib.error,
        ) as exc:
            raise ArchiveError(f"key {key!r} is not a readable array ({one_line(exc)})") from exc
        return Member(key, tuple(int(n) for n in shape), np.dtype(dtype), bool(fortran), int(info.file_size), offset)

    def read(self, key: str) -> np.ndarray:
        """Member `key` as an array (a new, writable one).

        The caller has checked its shape, dtype and size (`members`); here the data the member stores must be
        exactly what its header describes, and hold no Python objects.

        Raises
        ------
        ArchiveError
            Objects, a stored size that is not the header's, a damaged (CRC, zlib) or short member.
        """
        m = self.members[key]
        if m.dtype.hasobject:
            raise ArchiveError(f"key {key!r} holds Python objects; store plain arrays")
        if m.stored != m.offset + m.nbytes:
            raise ArchiveError(
                f"key {key!r}: its header describes {m.describe()} ({human(m.nbytes)}), "
                f"but the member holds {human(max(0, m.stored - m.offset))}"
            )
        try:
            with self._zip.open(self._infos[key]) as fh:
                return np.lib.format.read_array(fh, allow_pickle=False)
        except (
            ValueError,
            EOFError,
            OSError,
            RuntimeError,
            NotImplementedError,
            zipfile.BadZipFile,
            zlib.error,
        ) as exc:
            raise ArchiveError(f"key {key!r} is damaged ({one_line(exc)})") from exc

    def close(self) -> None:
        self._zip.close()

    def __enter__(self) -> Archive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_take_archive(file, source: str) -> Archive:
    """The `Archive` of a take's ``.npz``, or a `TakeError` naming `source`: "not a readable .npz archive (...)"."""
    from offline.errors import TakeError
    from offline.formats.common import IO_ERRORS

    try:
        return Archive(file)
    except ArchiveError as exc:
        raise TakeError(source, f"not a readable .npz archive ({exc})") from exc
    except IO_ERRORS as exc:
        raise TakeError(source, f"not a readable .npz archive ({one_line(exc)})") from exc
