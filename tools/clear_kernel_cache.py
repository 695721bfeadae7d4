"""Delete numba's caches of limb's kernels that belong to other states of the sources.

numba keys a cached function on *its own* source file only, so limb keeps its kernels in one
folder per state of its sources (:mod:`limb.kernel_cache`: ``<kernel root>/numba/<stamp>``) and
a stale inlined kernel never loads. The folders of earlier states stay on disk; this removes
them (and the in-tree ``.nbi``/``.nbc`` files of limb before that folder existed):

    python tools/clear_kernel_cache.py          # keep the current state's folder
    python tools/clear_kernel_cache.py --force  # delete it too (the next run compiles)

The test suite runs :func:`clear_stale` first (``tests/conftest.py``). A process still running
on an older state's folder compiles again what it cannot load.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from limb.kernel_cache import PACKAGES, kernel_root, source_stamp  # noqa: E402


def clear_stale(root: Path = ROOT, *, keep_current: bool = True) -> int:
    """Delete the other states' folders under ``<kernel root>/numba`` (with ``keep_current``
    False, the current one too) and the in-tree ``.nbi``/``.nbc`` files under ``root``'s
    packages; returns how many folders and files were deleted (what cannot be deleted is
    skipped)."""
    n = 0
    base = kernel_root() / "numba"
    current = source_stamp(root)
    if base.is_dir():
        for d in base.iterdir():
            if d.is_dir() and not (keep_current and d.name == current):
                shutil.rmtree(d, ignore_errors=True)
                n += not d.exists()
    for pkg in PACKAGES:
        for p in list((root / pkg).rglob("*.nbi")) + list((root / pkg).rglob("*.nbc")):
            try:
                p.unlink()
                n += 1
            except OSError:
                pass
    return n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true",
                    help="delete the current state's folder too")
    args = ap.parse_args(argv)
    n = clear_stale(keep_current=not args.force)
    print(f"deleted {n} cached kernel folders and files", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
