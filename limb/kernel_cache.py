"""Where numba keeps limb's compiled kernels: one folder per state of the sources.

numba's on-disk cache (``cache=True``) checks only the file of the function it caches: a
kernel that inlines a function of another file (the tick inlines the table lookup, the chain,
the closed form, ...) is loaded stale after that other file changed, and computes with the
old code without a word (a ``git pull`` into an editable install, an edited kernel). So
limb gives numba a cache folder of its own per state of its three packages' sources::

    <kernel root>/numba/<stamp>,   stamp = sha256 of (path, mtime [ns], size) of every .py
                                   file of limb, online and offline_tables, 16 hex digits

(the kernel root is ``$LIMB_KERNEL_CACHE`` when set and not empty, else ``~/.cache/limb``,
where :mod:`offline_tables.cache` keeps the tables by default. It does not follow
``$LIMB_CACHE``: a process given its own artefact cache, as the tests and a cohort's workers
are, still finds the kernels compiled). Any change of any source gives a new folder,
and the kernels are compiled again on first use (``limb warmup``); a folder of an older state
stays until it is removed by hand. :func:`configure` runs when :mod:`limb` is imported, before
any kernel is compiled, without importing numba: it sets ``NUMBA_CACHE_DIR`` (or, when numba
is already imported, ``numba.config.CACHE_DIR``). A ``NUMBA_CACHE_DIR`` set by the user is left
as it is (the user's folder then holds whatever was cached there). The setting is the
process's: numba functions of other packages cached in the same process go there too. A
subprocess inherits it marked as limb's (``LIMB_NUMBA_CACHE_DIR``) and computes its own.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

__all__ = ["PACKAGES", "configure", "kernel_cache_dir", "kernel_root", "source_stamp"]

_MARK = "LIMB_NUMBA_CACHE_DIR"
"""Set beside ``NUMBA_CACHE_DIR`` when limb set it, so that a subprocess tells limb's setting
(computed again) from the user's (left alone)."""
PACKAGES = ("limb", "online", "offline_tables")
"""The packages whose sources the stamp covers (siblings of :mod:`limb`'s folder)."""


def kernel_root() -> Path:
    """The compiled kernels' root: ``$LIMB_KERNEL_CACHE`` when set and not empty, else
    ``~/.cache/limb`` (not created here)."""
    env = os.environ.get("LIMB_KERNEL_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "limb"


def source_stamp(base: Path | None = None) -> str:
    """16 hex digits of the sha256 of ``(relative path, mtime [ns], size)`` of every ``.py``
    file under ``base``'s :data:`PACKAGES` (default: the folder holding :mod:`limb`), in
    sorted order; a package that is missing is skipped."""
    root = Path(__file__).resolve().parents[1] if base is None else Path(base)
    h = hashlib.sha256()
    for pkg in PACKAGES:
        entries = []
        for dirpath, dirnames, filenames in os.walk(root / pkg):
            dirnames[:] = [d for d in dirnames if d != "__pycache__"]
            for fn in filenames:
                if fn.endswith(".py"):
                    p = os.path.join(dirpath, fn)
                    st = os.stat(p)
                    entries.append((os.path.relpath(p, root), st.st_mtime_ns, st.st_size))
        for rel, mtime, size in sorted(entries):
            h.update(f"{rel}\0{mtime}\0{size}\n".encode())
    return h.hexdigest()[:16]


def kernel_cache_dir() -> Path:
    """numba's cache folder for this state of the sources (see the module docstring)."""
    return kernel_root() / "numba" / source_stamp()


def configure() -> str | None:
    """Point numba's cache at :func:`kernel_cache_dir` unless ``NUMBA_CACHE_DIR`` is set.

    Returns
    -------
    str or None : the folder set, or ``None`` when the user's ``NUMBA_CACHE_DIR`` stands.
    """
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given and given != os.environ.get(_MARK):
        return None
    folder = str(kernel_cache_dir())
    os.environ["NUMBA_CACHE_DIR"] = folder
    os.environ[_MARK] = folder  # (inherited by subprocesses: ours, not the user's, there too)
    config = getattr(sys.modules.get("numba"), "config", None)
    if config is not None:  # numba imported before limb: its config read the environment
        config.CACHE_DIR = folder
    return folder
