"""limb.kernel_cache: numba's cache folder follows the state of limb's sources."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numba

from limb import kernel_cache
from limb.kernel_cache import PACKAGES, configure, source_stamp


def _tree(base: Path) -> Path:
    for pkg in PACKAGES:
        (base / pkg / "__pycache__").mkdir(parents=True)
        (base / pkg / "__init__.py").write_text("x = 1\n")
    (base / "online" / "chain.py").write_text("def f():\n    return 1\n")
    return base / "online" / "chain.py"


def test_the_stamp_changes_with_any_source_of_the_three_packages(tmp_path):
    src = _tree(tmp_path)
    first = source_stamp(tmp_path)
    assert len(first) == 16 and source_stamp(tmp_path) == first
    # compiled caches and other files do not count
    (tmp_path / "online" / "__pycache__" / "chain.f-1.py311.nbi").write_bytes(b"x")
    (tmp_path / "online" / "notes.txt").write_text("x")
    assert source_stamp(tmp_path) == first
    # an edited kernel source (numba's own cache would keep the callers that inline it)
    src.write_text("def f():\n    return 2\n")
    st = src.stat()
    os.utime(src, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    second = source_stamp(tmp_path)
    assert second != first
    (tmp_path / "offline_tables" / "new.py").write_text("")
    assert source_stamp(tmp_path) not in (first, second)


def test_configure_sets_numba_s_folder_and_leaves_the_user_s(monkeypatch, tmp_path):
    monkeypatch.setenv("LIMB_KERNEL_CACHE", str(tmp_path))
    monkeypatch.setenv("LIMB_CACHE", str(tmp_path / "artefacts"))  # (not followed)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("LIMB_NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(numba.config, "CACHE_DIR", numba.config.CACHE_DIR)
    folder = configure()
    assert folder == str(tmp_path / "numba" / source_stamp())
    assert os.environ["NUMBA_CACHE_DIR"] == folder == numba.config.CACHE_DIR
    # limb's own setting, inherited (a subprocess): computed again
    monkeypatch.setenv("LIMB_KERNEL_CACHE", str(tmp_path / "other"))
    assert configure() == str(tmp_path / "other" / "numba" / source_stamp())
    # the user's setting stands
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert configure() is None
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "mine")


def test_a_fresh_process_caches_limb_s_kernels_in_the_stamped_folder(tmp_path):
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "LIMB_NUMBA_CACHE_DIR")}
    env["LIMB_KERNEL_CACHE"] = str(tmp_path)
    code = ("import limb\n"
            "from limb.thelen import thelen_max_force\n"
            "from online.tick_packed import tick_self\n"
            "print(thelen_max_force._cache._cache_path)\n"
            "print(tick_self._cache._cache_path)\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    folder = str(tmp_path / "numba" / kernel_cache.source_stamp())
    assert len(out) == 2 and all(p.startswith(folder + os.sep) for p in out), out


def test_the_tool_deletes_the_folders_of_other_states(monkeypatch, tmp_path,
                                                     clear_kernel_cache_tool):
    tool = clear_kernel_cache_tool
    monkeypatch.setenv("LIMB_KERNEL_CACHE", str(tmp_path))
    root = tmp_path / "tree"
    _tree(root)
    (root / "online" / "__pycache__" / "old.f-1.py311.nbi").write_bytes(b"x")
    current = tmp_path / "numba" / source_stamp(root)
    old = tmp_path / "numba" / "0123456789abcdef"
    for d in (current, old):
        (d / "online_x").mkdir(parents=True)
        (d / "online_x" / "f.nbi").write_bytes(b"x")
    assert tool.clear_stale(root) == 2  # the old folder and the in-tree file
    assert current.is_dir() and not old.exists()
    assert not (root / "online" / "__pycache__" / "old.f-1.py311.nbi").exists()
    assert tool.clear_stale(root, keep_current=False) == 1 and not current.exists()
