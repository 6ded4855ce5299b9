"""What every file option of both command lines checks: an input is a regular file before it is opened, an output
is proven writable before the run starts, and a final write that still fails goes to a fallback.

- `check_input` (takes, models, states): ``os.stat`` and ``stat.S_ISREG`` before any ``open()``, so a FIFO (which
  would block ``open()`` for ever), a device (which never ends) or a folder is one line naming it.
- `check_output` and `check_output_folder` (recordings, reports, models, states, plot folders): an existing path
  that is not a regular file (a folder) is refused, and a real temporary file named as `atomic_output` names its
  own is created, written and removed beside the path (or in the nearest folder that exists, where the missing
  ones would be made), so a read-only folder, a full disk or an overlong name is one line before anything runs.
- `check_not_inputs` refuses an output that is one of the run's inputs (the same file, through links too) unless
  the user says ``--overwrite``, and two outputs asked at one file.
- `save` writes one output at its path or, when that fails at the end of a run, at a fallback (the same name in
  the system's temporary folder, else in the current one; never over an existing file); `failure_line` says in
  one line what could not be written, why, and where each output went instead.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from offline.errors import TakeError


def file_type(mode: int) -> str:
    """What ``st_mode`` says a path is, for messages: ``"a FIFO (named pipe)"``, ``"a character device"``..."""
    if stat.S_ISREG(mode):
        return "a regular file"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _reason(exc: OSError) -> str:
    return exc.strerror or " ".join(str(exc).split()) or type(exc).__name__


def check_input(path: str | os.PathLike[str], missing: str = "no such file") -> os.stat_result:
    """The ``os.stat`` of an input that is a regular file (links followed), else a `TakeError` naming it.

    Raises
    ------
    TakeError
        `missing` for a path that does not exist; "is a FIFO (named pipe), not a regular file" (a device, a
        folder, a socket likewise); "cannot read it (Permission denied)" for a path that cannot be looked at.
    """
    source = str(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise TakeError(source, missing) from None
    except OSError as exc:
        raise TakeError(source, f"cannot read it ({_reason(exc)})") from None
    if not stat.S_ISREG(st.st_mode):
        raise TakeError(source, f"is {file_type(st.st_mode)}, not a regular file")
    return st


def temporary_beside(target: Path) -> Path:
    """A fresh name beside `target` for writing it atomically (``.NAME.XXXXXXXX.tmpSUFFIX``)."""
    return target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp{target.suffix.lower()}")


def _existing_folder(folder: Path, source: str) -> Path:
    """`folder`, or the nearest of its parents that exists (where the missing ones would be made); a `TakeError`
    when that is not a folder."""
    while True:
        try:
            st = os.stat(folder)
        except (FileNotFoundError, NotADirectoryError):
            if folder.parent == folder:
                raise TakeError(source, f"{folder} does not exist") from None
            folder = folder.parent
            continue
        except OSError as exc:
            raise TakeError(source, f"cannot write there ({_reason(exc)})") from None
        if not stat.S_ISDIR(st.st_mode):
            raise TakeError(source, f"{folder} is not a folder")
        return folder


def _probe(folder: Path, name: str, source: str) -> None:
    """Create, write one byte to and remove a temporary file named as `temporary_beside` names one in `folder`."""
    tmp = temporary_beside(folder / name)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise TakeError(source, f"cannot write there ({_reason(exc)})") from None
    try:
        os.write(fd, b"\0")
    except OSError as exc:
        raise TakeError(source, f"cannot write there ({_reason(exc)})") from None
    finally:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def check_output(path: str | os.PathLike[str]) -> None:
    """Prove, before a run, that the output file `path` can be written; else a `TakeError` naming it.

    Refused: an existing path that is a folder ("is a folder, not a file") or not a regular file (a FIFO, a
    device: it would be replaced by the rename), a path below a file ("x is not a folder"), and a folder where a
    temporary file cannot be created and written ("cannot write there (Read-only file system)").
    """
    source = str(path)
    target = Path(path)
    try:
        st = os.stat(target)
    except (FileNotFoundError, NotADirectoryError):
        pass
    except OSError as exc:
        raise TakeError(source, f"cannot write there ({_reason(exc)})") from None
    else:
        if stat.S_ISDIR(st.st_mode):
            raise TakeError(source, "is a folder, not a file")
        if not stat.S_ISREG(st.st_mode):
            raise TakeError(source, f"is {file_type(st.st_mode)}, not a regular file (outputs are files)")
    _probe(_existing_folder(target.parent, source), target.name, source)


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Whether two paths name one existing file (one inode: a symbolic or hard link to it too)."""
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        return False


def check_not_inputs(
    outputs: list[tuple[str, str | None]], inputs: list[tuple[str, str | None]], overwrite: bool = False
) -> None:
    """Refuse, before a run, an output that is one of its inputs (``(what, path)`` pairs; None: not given), which
    the run would replace (the capture lost), unless ``overwrite``; and two outputs given one file (never allowed:
    one would replace the other). A `TakeError` naming the output and the input."""
    outs = [(what, str(path)) for what, path in outputs if path]
    ins = [(what, str(path)) for what, path in inputs if path]
    for i, (what, path) in enumerate(outs):
        for other, earlier in outs[:i]:
            if same_file(path, earlier) or Path(path).resolve() == Path(earlier).resolve():
                raise TakeError(path, f"is asked for both {other} and {what}: give each output its own file")
        if overwrite:
            continue
        for source, given in ins:
            if same_file(path, given):
                also = "" if path == given else f" ({given}, the same file)"
                raise TakeError(
                    path,
                    f"is {source}{also}: writing {what} there would replace it; choose another path, "
                    "or pass --overwrite to replace it",
                )


def check_output_folder(path: str | os.PathLike[str]) -> None:
    """Prove, before a run, that files can be written into the folder `path` (made if missing); else a
    `TakeError` naming it ("is not a folder", "cannot write there (...)")."""
    source = str(path)
    folder = Path(path)
    try:
        st = os.stat(folder)
    except (FileNotFoundError, NotADirectoryError):
        folder = _existing_folder(folder.parent, source)
    except OSError as exc:
        raise TakeError(source, f"cannot write there ({_reason(exc)})") from None
    else:
        if not stat.S_ISDIR(st.st_mode):
            raise TakeError(source, "is not a folder")
    _probe(folder, "probe", source)


@dataclass(frozen=True)
class Saved:
    """One output of a run: what it is, where it was asked for, where it is and why it is not there.

    Attributes
    ----------
    what : str
        For messages: "the recording", "the report".
    path : str
        The path asked for.
    wrote : str | None
        Where it was written: `path`, a fallback, or None when nothing could be written.
    reason : str
        Why `path` could not be written ("" when it was).
    """

    what: str
    path: str
    wrote: str | None
    reason: str = ""

    @property
    def failed(self) -> bool:
        return self.wrote != self.path


def fallbacks(path: str | os.PathLike[str]) -> list[Path]:
    """Where an output that cannot be written at `path` goes: the same file name in the system's temporary folder,
    then in the current folder (each skipped when it is `path`'s own), numbered (``name-1.npz``) rather than
    written over an existing file."""
    target = Path(path)
    try:
        own: Path | None = target.parent.resolve()
    except OSError:
        own = None
    out = []
    for folder in (Path(tempfile.gettempdir()), Path.cwd()):
        try:
            if folder.resolve() == own:
                continue
        except OSError:
            continue
        candidate, n = folder / target.name, 1
        while os.path.lexists(candidate):
            candidate = folder / f"{target.stem}-{n}{target.suffix}"
            n += 1
        out.append(candidate)
    return out


def _why(exc: BaseException) -> str:
    if isinstance(exc, FileExistsError) and exc.filename:  # making the folder: a file is in the way
        return f"{exc.filename} is not a folder"
    text = exc.what if isinstance(exc, TakeError) else _reason(exc) if isinstance(exc, OSError) else str(exc)
    for prefix in ("cannot write the file (", "cannot write: "):
        if text.startswith(prefix):
            text = text[len(prefix) :]
            if prefix.endswith("(") and text.endswith(")"):
                text = text[:-1]
    return " ".join(text.split()) or type(exc).__name__


def save(what: str, path: str | os.PathLike[str], write: Callable[[str], object]) -> Saved:
    """``write(path)``; when it fails (a `TakeError` or an ``OSError``), ``write`` at each of `fallbacks` until one
    works. Nothing is raised: the `Saved` says where the output went (None when nowhere)."""
    source = str(path)
    try:
        write(source)
        return Saved(what, source, source)
    except (TakeError, OSError) as exc:
        reason = _why(exc)
    for alt in fallbacks(source):
        try:
            write(str(alt))
        except (TakeError, OSError):
            continue
        return Saved(what, source, str(alt), reason)
    return Saved(what, source, None, reason)


def failure_line(saved: list[Saved]) -> str | None:
    """One line for the outputs that could not be written where asked: ``cannot write OUT (reason); wrote the
    recording to FALLBACK and the report to FALLBACK2``; None when every one was."""
    failed = [s for s in saved if s.failed]
    if not failed:
        return None
    line = "cannot write " + ", ".join(f"{s.path} ({s.reason})" for s in failed)
    went = [f"{s.what} to {s.wrote}" for s in failed if s.wrote is not None]
    lost = [s.what for s in failed if s.wrote is None]
    if went:
        line += "; wrote " + " and ".join(went)
    if lost:
        tried = " or ".join(str(p.parent) for p in fallbacks(failed[0].path)) or "another folder"
        line += f"; {' and '.join(lost)} could not be written in {tried} either: lost"
    return line


def written(saved: list[Saved]) -> list[str]:
    """The outputs written where they were asked for."""
    return [s.path for s in saved if not s.failed]
