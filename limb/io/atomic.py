"""Atomic file writes: a reader sees either the old file or the complete new one, never a part.

The data are written to a temporary file in the destination's directory (so that the final
``os.replace`` is a rename within one file system), flushed and ``fsync``-ed, then renamed over
the destination. On any exception the temporary file is removed and the destination is left as
it was. A destination that cannot be written (a directory, a full or read-only disk, no
permission) is a :class:`~limb.errors.WriteError` naming it and the fix. A process killed
while writing (``kill -9``) leaves its temporary file behind: the next write of the same
destination removes such files once untouched for :data:`STALE_TMP_S` (a live writer's keeps
moving).
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, Literal, overload

from limb.errors import InputError, WriteError

__all__ = ["STALE_TMP_S", "atomic_open", "atomic_write"]

_MODES = ("w", "wb")

STALE_TMP_S = 600.0
"""[s] a destination's temporary file untouched this long was left by a killed writer."""

_WHY = {errno.ENOSPC: "the disk is full: free space, or write elsewhere",
        errno.EDQUOT: "the disk quota is full: free space, or write elsewhere",
        errno.EROFS: "a read-only file system: write elsewhere",
        errno.EACCES: "no permission to write there: write elsewhere",
        errno.EPERM: "no permission to write there: write elsewhere",
        errno.EFBIG: "the file is too large for its file system: write elsewhere"}


def _write_error(path: Path, exc: OSError) -> WriteError:
    """The one-line error of ``path`` that could not be written (``exc`` names the
    temporary file)."""
    if exc.errno == errno.EISDIR or path.is_dir():
        return WriteError(f"cannot write '{path}': it is a directory; give a file name, e.g. "
                          f"'{path / 'out.sto'}'")
    why = _WHY.get(exc.errno or 0, "write elsewhere")
    return WriteError(f"cannot write '{path}': {exc.strerror or exc} ({why})")


def _sweep_stale(directory: Path, name: str) -> None:
    """Remove ``directory``'s temporary files of ``name`` untouched for :data:`STALE_TMP_S`."""
    now = time.time()
    try:
        for old in directory.glob(f".{name}.*.tmp"):
            with contextlib.suppress(OSError):
                if now - old.stat().st_mtime > STALE_TMP_S:
                    old.unlink()
    except OSError:
        pass


def _fsync_dir(directory: Path) -> None:
    """Make the rename durable where the platform allows opening a directory (POSIX)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some file systems refuse fsync on directories
        pass
    finally:
        os.close(fd)


def _current_umask() -> int:
    """The process umask, read without changing it (Linux ``/proc``), else assumed 0o022."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    return 0o022


@overload
def atomic_open(
    path: str | os.PathLike[str], mode: Literal["w"] = "w", *, encoding: str = "utf-8"
) -> contextlib.AbstractContextManager[IO[str]]: ...


@overload
def atomic_open(
    path: str | os.PathLike[str], mode: Literal["wb"], *, encoding: str = "utf-8"
) -> contextlib.AbstractContextManager[IO[bytes]]: ...


def atomic_open(
    path: str | os.PathLike[str], mode: str = "w", *, encoding: str = "utf-8"
) -> contextlib.AbstractContextManager[IO[str]] | contextlib.AbstractContextManager[IO[bytes]]:
    """Open ``path`` for writing atomically, as a context manager.

    ``mode`` is ``"w"`` (text, ``encoding``, newlines written as ``\\n``) or ``"wb"`` (bytes).
    The destination is replaced only when the ``with`` block exits without an exception; the
    parent directory must exist. A new file gets the permission bits ``0o666 & ~umask``; an
    existing file's permission bits are kept.
    """
    if mode not in _MODES:
        raise InputError(f"atomic_open mode '{mode}' is not supported; valid modes are: w, wb")
    return _atomic_open(Path(path), mode, encoding)


@contextlib.contextmanager
def _atomic_open(path: Path, mode: str, encoding: str) -> Iterator[IO[Any]]:
    directory = path.parent
    if not directory.is_dir():
        raise InputError(f"cannot write '{path}': directory '{directory}' does not exist")
    if path.is_dir():
        raise _write_error(path, IsADirectoryError(errno.EISDIR, "Is a directory"))
    _sweep_stale(directory, path.name)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise _write_error(path, exc) from None
    tmp = Path(tmp_name)
    fh: IO[Any]
    try:
        if mode == "wb":
            fh = os.fdopen(fd, "wb")
        else:
            fh = os.fdopen(fd, "w", encoding=encoding, newline="\n")
    except BaseException:
        os.close(fd)
        tmp.unlink(missing_ok=True)
        raise
    try:
        with fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        try:
            mode_bits = path.stat().st_mode & 0o7777
        except FileNotFoundError:
            mode_bits = 0o666 & ~_current_umask()
        os.chmod(tmp, mode_bits)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, WriteError) or exc.errno not in (*_WHY, errno.EISDIR):
            raise
        raise _write_error(path, exc) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(directory)


def atomic_write(
    path: str | os.PathLike[str], data: bytes | str, *, encoding: str = "utf-8"
) -> None:
    """Write ``data`` (bytes, or text encoded with ``encoding``) to ``path`` atomically."""
    if isinstance(data, bytes | bytearray | memoryview):
        with atomic_open(path, "wb") as fb:
            fb.write(bytes(data))
    elif isinstance(data, str):
        with atomic_open(path, "w", encoding=encoding) as ft:
            ft.write(data)
    else:
        raise InputError(f"atomic_write data must be bytes or str, got {type(data).__name__}")
