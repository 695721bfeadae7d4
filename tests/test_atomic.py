from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from limb.errors import InputError
from limb.io.atomic import atomic_open, atomic_write


def _leftovers(directory: Path, name: str) -> list[str]:
    return [p.name for p in directory.iterdir() if p.name.startswith(f".{name}.")]


def test_atomic_write_text_and_bytes(tmp_path: Path) -> None:
    p = tmp_path / "a.txt"
    atomic_write(p, "héllo\nworld\n")
    assert p.read_bytes() == "héllo\nworld\n".encode()
    atomic_write(p, b"\x00\x01\xff")
    assert p.read_bytes() == b"\x00\x01\xff"
    assert _leftovers(tmp_path, "a.txt") == []


def test_exception_mid_write_leaves_old_file_intact(tmp_path: Path) -> None:
    p = tmp_path / "table.json"
    p.write_text("old content")
    with pytest.raises(RuntimeError, match="boom"), atomic_open(p, "w") as fh:
        fh.write("new partial con")
        raise RuntimeError("boom")
    assert p.read_text() == "old content"
    assert _leftovers(tmp_path, "table.json") == []


def test_exception_mid_binary_write_on_new_file_creates_nothing(tmp_path: Path) -> None:
    p = tmp_path / "new.bin"
    with pytest.raises(KeyError), atomic_open(p, "wb") as fh:
        fh.write(b"abc")
        raise KeyError("x")
    assert not p.exists()
    assert list(tmp_path.iterdir()) == []


def test_replace_keeps_permissions_and_new_file_follows_umask(tmp_path: Path) -> None:
    p = tmp_path / "perm.txt"
    p.write_text("x")
    os.chmod(p, 0o640)
    atomic_write(p, "y")
    assert stat.S_IMODE(p.stat().st_mode) == 0o640
    old = os.umask(0o027)
    try:
        q = tmp_path / "fresh.txt"
        atomic_write(q, "z")
        assert stat.S_IMODE(q.stat().st_mode) == 0o640
    finally:
        os.umask(old)


def test_bad_mode_data_and_directory(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="^atomic_open mode 'a' is not supported; valid modes"):
        atomic_open(tmp_path / "x", "a")  # type: ignore[call-overload]
    with pytest.raises(InputError, match="^atomic_write data must be bytes or str, got int"):
        atomic_write(tmp_path / "x", 3)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="does not exist$"):
        atomic_write(tmp_path / "nodir" / "x", "a")


def test_an_unwritable_destination_is_one_line_naming_it(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """ux17 5: an -o that is a directory, a full disk or a read-only one gave a traceback
    (the read-only one naming the hidden temporary file): a WriteError naming the destination
    and the fix now, nothing left behind."""
    import errno
    import os
    import tempfile

    from limb.errors import WriteError

    d = tmp_path / "out.sto"
    d.mkdir()
    with pytest.raises(WriteError, match=rf"^cannot write '{d}': it is a directory; give a file "
                       rf"name, e.g. '{d / 'out.sto'}'$"):
        atomic_write(d, "x")
    dest = tmp_path / "f.sto"

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(WriteError, match=rf"^cannot write '{dest}': No space left on device "
                       r"\(the disk is full: free space, or write elsewhere\)$"):
        atomic_write(dest, "x" * 1000)
    monkeypatch.undo()

    def read_only(*a: object, **k: object) -> tuple[int, str]:
        raise OSError(errno.EROFS, "Read-only file system", str(tmp_path / ".f.sto.x.tmp"))

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    with pytest.raises(WriteError, match=rf"^cannot write '{dest}': Read-only file system \(a "
                       r"read-only file system: write elsewhere\)$"):
        atomic_write(dest, "x")
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.sto"]


def test_a_killed_writers_temporary_file_is_swept(tmp_path: Path) -> None:
    """ux17 6: kill -9 while writing left a 62-68 MB '.out.sto.*.tmp' that no later run
    removed: the next write of the same destination removes those untouched for 10 min."""
    import os
    import time

    from limb.io.atomic import STALE_TMP_S

    old = tmp_path / ".out.sto.abc123.tmp"
    new = tmp_path / ".out.sto.def456.tmp"  # (a live writer's: recent)
    other = tmp_path / ".other.sto.abc123.tmp"
    for p in (old, new, other):
        p.write_text("partial")
    t = time.time() - STALE_TMP_S - 5
    os.utime(old, (t, t))
    os.utime(other, (t, t))
    atomic_write(tmp_path / "out.sto", "whole")
    assert not old.exists() and new.exists() and other.exists()
    assert (tmp_path / "out.sto").read_text() == "whole"
