"""The artefact cache (``offline_tables.cache``): one build across processes, damaged files
rebuilt once with a note, a dead holder's lock does not block, ``LIMB_CACHE``.

The cross-process tests start real Python processes (``subprocess``) on a child script written
into ``tmp_path``; every test points ``LIMB_CACHE`` at ``tmp_path`` (never the real cache).
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import math
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from limb.errors import ArtefactError, InputError
from offline_tables import cache

ROOT = Path(__file__).resolve().parents[1]

CHILD = textwrap.dedent('''
    """A process asking the cache for an artefact (argv: mode, shared folder)."""
    import json, os, sys, time
    from pathlib import Path

    mode, root = sys.argv[1], Path(sys.argv[2])
    sleep = float(os.environ.get("BUILD_SLEEP", "1.5"))
    from limb.errors import ArtefactError
    from limb.io.atomic import atomic_write
    from offline_tables import cache

    def record_run():
        with open(root / "runs", "a") as fh:  # one short O_APPEND write per build
            fh.write(f"{os.getpid()}\\n")
        (root / f"started-{os.getpid()}").touch()

    if mode == "quick":  # the real quick demo table, builds counted around build_table
        import offline_tables.table as ot
        from limb.model import LimbModel

        real = ot.build_table

        def counting(*args, **kwargs):
            record_run()
            return real(*args, **kwargs)

        ot.build_table = counting
        model = LimbModel()
        (root / f"ready-{os.getpid()}").touch()
        while not (root / "go").exists():
            time.sleep(0.002)
        got = cache.quick_table(model)
        print(json.dumps({"pid": os.getpid(), "status": got.status, "waited_s": got.waited_s,
                          "path": str(got.path), "nodes": len(got.value.theta_nodes)}))
        sys.exit(0)

    def build(path):
        record_run()
        time.sleep(600.0 if mode == "hang" else sleep)
        atomic_write(path, f"built by {os.getpid()}\\n")

    def load(path):
        text = path.read_text()
        if not text.startswith("built by "):
            raise ArtefactError(f"test artefact '{path}' is corrupted (bad text)", "corrupted")
        return text

    if mode == "race":
        (root / f"ready-{os.getpid()}").touch()
        while not (root / "go").exists():
            time.sleep(0.002)
    got = cache.artefact("thing.txt", build, load, what="test artefact")
    print(json.dumps({"pid": os.getpid(), "status": got.status, "waited_s": got.waited_s,
                      "value": got.value}))
''')


@pytest.fixture
def shared(tmp_path, monkeypatch):
    """A shared folder with the child script; ``LIMB_CACHE`` = ``tmp_path / "cache"``."""
    root = tmp_path / "shared"
    root.mkdir()
    (root / "child.py").write_text(CHILD)
    monkeypatch.setenv("LIMB_CACHE", str(tmp_path / "cache"))
    return root


def _start(root: Path, mode: str, sleep: float = 1.5) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1",
           "BUILD_SLEEP": str(sleep)}
    return subprocess.Popen([sys.executable, str(root / "child.py"), mode, str(root)],
                            cwd=root, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _finish(p: subprocess.Popen[str], timeout: float = 120.0) -> tuple[dict, str]:
    out, err = p.communicate(timeout=timeout)
    assert p.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1]), err


def _runs(root: Path) -> list[str]:
    f = root / "runs"
    return f.read_text().split() if f.exists() else []


def _wait_for(pred, timeout: float = 60.0) -> None:  # type: ignore[no-untyped-def]
    t0 = time.monotonic()
    while not pred():
        assert time.monotonic() - t0 < timeout, "timed out"
        time.sleep(0.01)


# ------------------------------------------------------------------------------ processes
def test_two_processes_asking_at_once_build_once(shared):
    ps = [_start(shared, "race"), _start(shared, "race")]
    _wait_for(lambda: len(list(shared.glob("ready-*"))) == 2)  # both poll for the signal
    (shared / "go").touch()
    res = [_finish(p) for p in ps]
    runs = _runs(shared)
    assert len(runs) == 1  # one build
    builder = int(runs[0])
    assert {r["value"] for r, _ in res} == {f"built by {builder}\n"}
    assert sorted(r["status"] for r, _ in res) == ["built", "cached"]
    for r, err in res:
        if r["pid"] != builder and r["waited_s"] > 0:  # it found the lock held
            assert err.count("limb: note: waiting for ") == 1


def test_a_process_waiting_for_a_build_says_so_and_loads_it(shared):
    a = _start(shared, "now", sleep=3.0)
    _wait_for(lambda: _runs(shared))  # a holds the lock and is building
    b = _start(shared, "now")
    (ra, err_a), (rb, err_b) = _finish(a), _finish(b)
    assert _runs(shared) == [str(ra["pid"])]
    assert ra["status"] == "built" and rb["status"] == "cached" and rb["waited_s"] > 0
    assert rb["value"] == ra["value"] == f"built by {ra['pid']}\n"
    path = Path(os.environ["LIMB_CACHE"]) / "thing.txt"
    waiting = [ln for ln in err_b.splitlines() if "waiting" in ln]
    assert waiting == [f"limb: note: waiting for process {ra['pid']}, which is building the "
                       f"test artefact {path} (lock file thing.txt.lock)"]
    assert f"limb: note: building the test artefact (first use); it is cached as {path}" \
        in err_a and err_b.splitlines() == waiting  # b built nothing


def test_two_processes_build_the_real_quick_table_once(shared):
    ps = [_start(shared, "quick"), _start(shared, "quick")]
    _wait_for(lambda: len(list(shared.glob("ready-*"))) == 2, 120.0)  # models made, polling
    (shared / "go").touch()
    res = [_finish(p, timeout=300.0) for p in ps]
    assert len(_runs(shared)) == 1
    assert sorted(r["status"] for r, _ in res) == ["built", "cached"]
    assert len({r["path"] for r, _ in res}) == 1 and res[0][0]["nodes"] == res[1][0]["nodes"]
    assert Path(res[0][0]["path"]).name.startswith("demo-quick-table-")


def test_a_lock_left_by_a_killed_build_does_not_block(shared):
    p = _start(shared, "hang")
    _wait_for(lambda: _runs(shared))  # the child holds the lock, building "forever"
    path = Path(os.environ["LIMB_CACHE"]) / "thing.txt"
    lock = cache.lock_path(path)
    assert lock == path.with_name("thing.txt.lock")
    with open(lock, "rb") as fh:
        with pytest.raises(BlockingIOError):  # held by the live child
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert fh.read().decode().strip() == str(p.pid)  # the holder's pid, for the message
    os.kill(p.pid, signal.SIGKILL)
    p.communicate(timeout=30)
    assert p.returncode == -signal.SIGKILL
    assert lock.exists() and not path.exists()  # the lock file stays, the artefact never came
    with open(lock, "rb") as fh:  # the kernel released the dead process's lock
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.flock(fh, fcntl.LOCK_UN)
    said: list[str] = []
    t0 = time.monotonic()
    got = cache.artefact("thing.txt", lambda q: q.write_text("ok"), what="test artefact",
                         report=said.append)
    assert time.monotonic() - t0 < 10.0
    assert got.status == "built" and got.waited_s == 0.0 and path.read_text() == "ok"
    assert not any("waiting" in s for s in said)


# ------------------------------------------------------------------------------ in process
def _counting(builds: list[Path], text: str = "good"):  # type: ignore[no-untyped-def]
    def build(path: Path) -> None:
        builds.append(path)
        from limb.io.atomic import atomic_write

        atomic_write(path, text)

    return build


def _load(path: Path) -> str:
    text = path.read_text()
    if text != "good":
        raise ArtefactError(f"test artefact '{path}' is corrupted (bad text); rebuild it with "
                            "'make it'", "corrupted")
    return text


def test_missing_then_cached(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("LIMB_CACHE", str(tmp_path / "new" / "cache"))
    builds: list[Path] = []
    got = cache.artefact("a.txt", _counting(builds), _load, what="test artefact")
    path = tmp_path / "new" / "cache" / "a.txt"
    assert got == cache.Cached(path, "good", "built")
    assert capsys.readouterr().err == (f"limb: note: building the test artefact (first use); "
                                       f"it is cached as {path}\n")
    assert cache.artefact("a.txt", _counting(builds), _load).status == "cached"
    assert builds == [path] and capsys.readouterr().err == ""
    assert cache.artefact("a.txt", _counting(builds)).value == path  # no load: the path


def test_damaged_artefact_is_rebuilt_once_with_a_note(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("LIMB_CACHE", str(tmp_path))
    path = tmp_path / "a.txt"
    path.write_text("garbage")
    builds: list[Path] = []
    got = cache.artefact("a.txt", _counting(builds), _load, what="test artefact")
    assert got.status == "rebuilt" and got.damaged == "corrupted" and got.value == "good"
    assert builds == [path]
    assert capsys.readouterr().err.splitlines() == [
        f"limb: note: the cached test artefact {path} was damaged (corrupted: bad text); "
        "rebuilding it"]
    assert cache.artefact("a.txt", _counting(builds), _load).status == "cached"
    assert len(builds) == 1 and capsys.readouterr().err == ""


def test_a_build_that_fails_its_check_raises_instead_of_looping(tmp_path, monkeypatch):
    monkeypatch.setenv("LIMB_CACHE", str(tmp_path))
    (tmp_path / "a.txt").write_text("garbage")
    builds: list[Path] = []
    with pytest.raises(ArtefactError, match="is corrupted") as exc:
        cache.artefact("a.txt", _counting(builds, "still bad"), _load, report=lambda s: None)
    assert exc.value.reason == "corrupted" and len(builds) == 1


def test_default_table_cached_and_damaged_table_rebuilt(tmp_path, monkeypatch, capsys,
                                                        limb_model):
    import offline_tables.table as ot
    from offline_tables.fdof import generic_squat
    from online.table import CoefficientTable

    small = ot.BuildSettings(knee_step=math.radians(4.0), check_points=0, refinements=0)
    calls = []
    real = ot.build_table

    def fast(model, fdof, path, **kw):  # the real default build takes minutes
        calls.append(path)
        fd = dataclasses.replace(generic_squat(model.coordinates),
                                 knee_range=(math.radians(30.0), math.radians(50.0)))
        return real(model, fd, path, settings=small, progress=False)

    monkeypatch.setattr(ot, "build_table", fast)
    monkeypatch.setenv("LIMB_CACHE", str(tmp_path / "cache"))
    p = cache.default_table(limb_model)
    assert p == cache.default_table_path(limb_model) and p.parent == tmp_path / "cache"
    assert p.is_file() and len(calls) == 1
    assert "building the default coefficient table (first use, 10-20 s" in capsys.readouterr().err
    got = cache.load_default_table(limb_model)
    assert got.status == "cached" and len(calls) == 1
    assert isinstance(got.value, CoefficientTable) and capsys.readouterr().err == ""
    raw = bytearray(p.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    p.write_bytes(bytes(raw))
    assert cache.default_table(limb_model) == p and len(calls) == 2  # damaged: rebuilt
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(
        f"limb: note: the cached default coefficient table {p} was damaged (corrupted: ")
    assert err[0].endswith("; rebuilding it")
    CoefficientTable.load(p, limb_model)


# ------------------------------------------------------------------------------ locations
def test_cache_dir_honours_limb_cache(tmp_path, monkeypatch, limb_model):
    monkeypatch.setenv("LIMB_CACHE", str(tmp_path / "c"))
    assert cache.cache_dir() == tmp_path / "c"
    p = cache.default_table_path(limb_model)
    assert p.parent == tmp_path / "c" and re.fullmatch(r"coefficient-table-[0-9a-f]{16}\.npz",
                                                       p.name)
    q = cache.quick_table_path(limb_model)
    assert q.parent == tmp_path / "c" and re.fullmatch(r"demo-quick-table-[0-9a-f]{16}\.npz",
                                                       q.name)
    assert cache.lock_path(p) == p.with_name(p.name + ".lock")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("LIMB_CACHE", "")
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "limb"
    monkeypatch.delenv("LIMB_CACHE")
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "limb"
    assert cache.default_table_path(limb_model).name == p.name  # same name, other folder


@pytest.mark.parametrize("key", ["", "a/b.npz", "../x.npz", ".hidden", "x.npz.lock"])
def test_a_key_must_be_a_plain_file_name(key, tmp_path, monkeypatch):
    monkeypatch.setenv("LIMB_CACHE", str(tmp_path))
    with pytest.raises(InputError, match="must be a plain file name"):
        cache.artefact(key, lambda p: None)


def test_an_unwritable_cache_is_one_error_naming_limb_cache(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    monkeypatch.setenv("LIMB_CACHE", str(blocker / "cache"))
    with pytest.raises(ArtefactError) as exc:
        cache.artefact("a.txt", lambda p: None, what="test artefact")
    msg = str(exc.value)
    assert exc.value.reason == "missing" and len(msg.splitlines()) == 1
    assert msg.startswith(f"cannot create the cache folder '{blocker / 'cache'}' for the test "
                          "artefact (") and msg.endswith("set LIMB_CACHE to a writable folder")


def test_a_full_cache_is_refused_before_the_build(tmp_path, monkeypatch, capsys):
    """ux17 9: a full $LIMB_CACHE was found only after the table's ~20 s build."""
    import shutil
    from collections import namedtuple

    monkeypatch.setenv("LIMB_CACHE", str(tmp_path))
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 5 * 10**6,
                                                              5 * 10**6))
    builds: list[Path] = []
    with pytest.raises(ArtefactError, match=rf"^the cache folder '{tmp_path}' has 5\.0 MB free, "
                       r"and the test artefact needs about 20 MB \(twice, while it is "
                       r"written\): free space there, or set LIMB_CACHE to another folder$"):
        cache.artefact("a.txt", _counting(builds), _load, what="test artefact",
                       need_bytes=20_000_000)
    assert builds == []
    # with room (or no size given) it builds
    assert cache.artefact("a.txt", _counting(builds), _load, need_bytes=1000).status == "built"
