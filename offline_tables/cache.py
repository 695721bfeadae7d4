"""The artefact cache: the one place that finds or builds the default offline artefacts.

Default artefacts are built on first use and kept in the cache folder, ``$LIMB_CACHE`` or
else ``~/.cache/limb/`` (:func:`cache_dir`):

- the default coefficient table of a model (:func:`default_table`, :func:`load_default_table`;
  the generic slow-squat band united with the generic gait envelope
  (:func:`offline_tables.band.default_band`), default build settings;
  ``coefficient-table-<hash>.npz``, about 19 MB and 10-20 s for the shipped limb on a 2-core
  machine);
- the quick coarse table of ``limb demo --quick`` (:func:`quick_table`;
  ``demo-quick-table-<hash>.npz``, about a second);
- any other artefact through the generic :func:`artefact` (a file name and a build function).

The hash in a file name covers everything the artefact depends on (the model identity, the
band, the build settings, a revision number), so a changed model or setting gets a new file
and an existing cache is reused as long as nothing changed. Superseded files are not deleted.

Locking
    Finding or building ``NAME`` in the cache takes an exclusive ``fcntl.flock`` on the lock
    file ``NAME.lock`` beside it (created on first use and left in place; it holds the pid of
    the process building, for the message below). A process that finds ``NAME`` present and
    loadable returns it without the lock. Otherwise it takes the lock, looks again (another
    process may have built it meanwhile) and builds only if it is still missing or damaged,
    so parallel processes build an artefact once. A process that finds the lock held prints
    one line (``limb: note: waiting for process PID, which is building the ...``) and waits
    for it. The kernel releases a ``flock`` when its process dies, so a lock file left by a
    killed build never blocks. Artefacts are written atomically (:mod:`limb.io.atomic`): a
    reader sees the old file or the complete new one.

Damaged files
    An artefact that is present but fails its check (:class:`~limb.errors.ArtefactError` from
    its load: truncated, corrupted, wrong version, stale identity) is rebuilt once, with a
    one-line note (``limb: note: the cached ... was damaged (...); rebuilding it``). If the
    fresh build fails its check too, that error is raised.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import os
import re
import shutil
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, Generic, TypeVar, overload

from limb.errors import ArtefactError, InputError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no cross-process lock
    fcntl = None  # type: ignore[assignment]

if TYPE_CHECKING:  # pragma: no cover
    from limb.model import LimbModel
    from offline_tables.fdof import FunctionalDOF
    from offline_tables.table import BuildSettings
    from online.table import CoefficientTable

__all__ = [
    "DEFAULT_TABLE_REVISION",
    "QUICK_TABLE_REVISION",
    "Cached",
    "artefact",
    "cache_dir",
    "default_table",
    "default_table_path",
    "load_default_table",
    "lock_path",
    "quick_spec",
    "quick_table",
    "quick_table_path",
]

T = TypeVar("T")
Report = Callable[[str], None]

DEFAULT_TABLE_REVISION: Final[int] = 7
"""Bumped when the default table's build changes, so that cached default tables are rebuilt
(5: format 3, blocks, the squat and gait band; 6: every corner of every cell probed,
``BuildSettings.corner_dims``; the band and the settings are hashed too; 7: a scaled model's
spline knots among the knee nodes, :func:`offline_tables.table.breakpoints`, and the table's
``model_folder``)."""
QUICK_TABLE_REVISION: Final[int] = 2
"""Bumped when the quick demo table's band, settings or build change (see
:func:`quick_spec`; 2: a scaled model's spline knots)."""
DEFAULT_TABLE_WHAT: Final[str] = "default coefficient table"
QUICK_TABLE_WHAT: Final[str] = "quick demo table (coarse, knee -2..102 deg)"
_KEY = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")


@dataclass(frozen=True)
class Cached(Generic[T]):
    """What :func:`artefact` found or built.

    Attributes
    ----------
    path : Path
        The artefact file in the cache folder.
    value : T
        What the load function returned for it (for :func:`artefact` without one: ``path``).
    status : str
        ``"cached"`` (found, possibly after waiting for another process that built it),
        ``"built"`` (was missing) or ``"rebuilt"`` (was damaged).
    damaged : str or None
        For ``"rebuilt"``: the :attr:`~limb.errors.ArtefactError.reason` of the damaged file.
    waited_s : float
        Time spent waiting for another process's lock [s] (0 when the lock was free or not
        needed).
    """

    path: Path
    value: T
    status: str
    damaged: str | None = None
    waited_s: float = 0.0


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------- locations
def cache_dir() -> Path:
    """The cache folder: ``$LIMB_CACHE`` when set and not empty, else ``~/.cache/limb``.

    Returns
    -------
    Path
        The folder (not created here; :func:`artefact` creates it when it builds).
    """
    env = os.environ.get("LIMB_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "limb"


def _check_key(key: str) -> str:
    if not isinstance(key, str) or not _KEY.fullmatch(key) or key.endswith(".lock"):
        raise InputError(
            f"artefact key {key!r} must be a plain file name matching "
            f"{_KEY.pattern} and not ending in '.lock', e.g. 'coefficient-table-<hash>.npz'")
    return key


def lock_path(path: str | os.PathLike[str]) -> Path:
    """The lock file of the cached artefact ``path``: ``path`` with ``.lock`` appended.

    Parameters
    ----------
    path : str or os.PathLike
        An artefact file, e.g. ``~/.cache/limb/coefficient-table-<hash>.npz``.

    Returns
    -------
    Path
        ``<path>.lock`` in the same folder.
    """
    p = Path(path)
    return p.with_name(p.name + ".lock")


def _model(model: LimbModel | None) -> LimbModel:
    if model is not None:
        return model
    from limb.model import LimbModel

    return LimbModel()


def default_table_path(model: LimbModel | None = None) -> Path:
    """Where :func:`default_table` keeps the default table of ``model``; nothing is built or
    checked.

    Parameters
    ----------
    model : LimbModel, optional
        The model (default: the shipped limb).

    Returns
    -------
    Path
        ``cache_dir() / "coefficient-table-<hash>.npz"``, the 16-hex-digit hash covering the
        model identity (:func:`online.table.model_identity`), the table format version, the
        band (:func:`offline_tables.band.default_band`), the default build settings and
        :data:`DEFAULT_TABLE_REVISION`.
    """
    from limb.artefact import canonical_hash
    from offline_tables.band import default_band
    from offline_tables.table import BuildSettings
    from online.table import TABLE_FORMAT_VERSION, model_identity

    m = _model(model)
    key = hashlib.sha256(
        canonical_hash({"identity": model_identity(m),
                        "table_format_version": TABLE_FORMAT_VERSION,
                        "band": default_band(m.coordinates).to_dict(),
                        "settings": dataclasses.asdict(BuildSettings()),
                        "revision": DEFAULT_TABLE_REVISION}).encode()
    ).hexdigest()[:16]
    return cache_dir() / f"coefficient-table-{key}.npz"


def quick_spec(model: LimbModel) -> tuple[FunctionalDOF, BuildSettings]:
    """The quick demo table's band (the generic squat band, knee -2..102 deg) and its coarse
    build settings.

    Parameters
    ----------
    model : LimbModel
        The model (its coordinates give the band's).

    Returns
    -------
    (FunctionalDOF, BuildSettings)
        The band and the settings :func:`quick_table` builds with.
    """
    import math

    from offline_tables.fdof import generic_squat
    from offline_tables.table import BuildSettings

    fd = dataclasses.replace(generic_squat(model.coordinates),
                             knee_range=(math.radians(-2.0), math.radians(102.0)))
    st = BuildSettings(knee_step_fraction=0.1, check_points=0, axis_tolerance=1e-3,
                       refinements=0, max_subdivisions=3)
    return fd, st


def quick_table_path(model: LimbModel) -> Path:
    """Where :func:`quick_table` keeps the quick demo table of ``model``; nothing is built or
    checked.

    Parameters
    ----------
    model : LimbModel
        The model.

    Returns
    -------
    Path
        ``cache_dir() / "demo-quick-table-<hash>.npz"``, the hash covering the model identity,
        :data:`QUICK_TABLE_REVISION`, the band and the build settings.
    """
    import numpy as np

    from limb.artefact import canonical_hash
    from online.table import model_identity

    fd, st = quick_spec(model)
    spec = {"identity": model_identity(model), "demo-quick": QUICK_TABLE_REVISION,
            "knee_range": list(fd.knee_range), "coef": np.asarray(fd.coef).tolist(),
            "half_width": np.asarray(fd.half_width).tolist(),
            "settings": dataclasses.asdict(st)}
    key = hashlib.sha256(canonical_hash(spec).encode()).hexdigest()[:16]
    return cache_dir() / f"demo-quick-table-{key}.npz"


# ------------------------------------------------------------------------------- locking
def _holder(fd: int) -> str:
    """Who holds the lock, as written in the lock file by the holder (best effort)."""
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
    except OSError:
        text = ""
    return f"process {text}" if text.isdigit() else "another process"


@contextlib.contextmanager
def _locked(path: Path, what: str, report: Report) -> Iterator[float]:
    """Hold the exclusive lock of ``path`` (:func:`lock_path`); yields the wait [s]."""
    lock = lock_path(path)
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as exc:
        raise ArtefactError(
            f"cannot create the lock file '{lock}' of the {what} ({exc.strerror or exc}); set "
            "LIMB_CACHE to a writable folder", "missing") from None
    waited = 0.0
    locked = False
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                locked = True
            except BlockingIOError:
                report(f"limb: note: waiting for {_holder(fd)}, which is building the {what} "
                       f"{path} (lock file {lock.name})")
                t0 = time.monotonic()
                fcntl.flock(fd, fcntl.LOCK_EX)
                waited = time.monotonic() - t0
                locked = True
            except OSError as exc:  # e.g. a file system without locks
                report(f"limb: note: cannot lock '{lock}' ({exc.strerror or exc}); building "
                       f"the {what} without the lock")
        if locked:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield waited
    finally:
        if locked:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
        os.close(fd)  # releases the flock


# ------------------------------------------------------------------------------- the cache
def _stamp(path: Path) -> tuple[int, int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_size, st.st_mtime_ns)


def _why(exc: ArtefactError, path: Path) -> str:
    """A short reason for the damaged-file note: the reason and the load error's detail."""
    text = str(exc).splitlines()[0] if str(exc) else ""
    head = f"'{path}' "
    if head in text:
        text = text.split(head, 1)[1]
    text = text.split("; rebuild it", 1)[0].strip()
    lead = f"is {exc.reason}"
    if text.startswith(lead):  # "is corrupted (detail)" -> "detail"
        text = text[len(lead):].strip().lstrip(":").strip()
        if text.startswith("(") and text.endswith(")"):
            text = text[1:-1]
    if len(text) > 160:
        text = text[:157] + "..."
    return f"{exc.reason}: {text}" if text else exc.reason


def _exists(path: Path) -> Path:
    if not path.is_file():
        raise ArtefactError(f"artefact '{path}' is missing; it is rebuilt on the next use",
                            "missing")
    return path


@overload
def artefact(key: str, build: Callable[[Path], object], load: None = None, *,
             what: str = ..., note: str = ..., report: Report | None = ...,
             need_bytes: int = ...) -> Cached[Path]: ...


@overload
def artefact(key: str, build: Callable[[Path], object], load: Callable[[Path], T], *,
             what: str = ..., note: str = ..., report: Report | None = ...,
             need_bytes: int = ...) -> Cached[T]: ...


def artefact(key: str, build: Callable[[Path], object],
             load: Callable[[Path], Any] | None = None, *, what: str = "artefact",
             note: str = "", report: Report | None = None,
             need_bytes: int = 0) -> Cached[Any]:
    """Find the cached artefact ``key``, or build it once (under its lock) when it is missing
    or damaged.

    Parameters
    ----------
    key : str
        The file name in :func:`cache_dir` (``[A-Za-z0-9][A-Za-z0-9_.+-]*``), carrying a hash
        of everything the artefact depends on, e.g. ``"coefficient-table-<hash>.npz"``.
    build : callable
        ``build(path)`` writes the artefact at ``path`` atomically (``limb.io.atomic`` or
        :func:`limb.artefact.save_artefact`); its return value is ignored. It runs at most once
        per call, with the lock held; the cache folder exists.
    load : callable, optional
        ``load(path)`` checks and loads the file, raising :class:`~limb.errors.ArtefactError`
        when it cannot be used (then it is rebuilt once); its result is :attr:`Cached.value`.
        Default: the file must exist, the value is the path.
    what : str
        What the artefact is, for the messages (e.g. ``"default coefficient table"``).
    note : str
        Added to the "building" line, e.g. ``"10-20 s, about 19 MB"``.
    report : callable, optional
        Receives the one-line messages (building, waiting for another process, damaged file
        rebuilt); default: printed to stderr.
    need_bytes : int
        About the artefact's size [bytes]: a cache folder with less free space (twice it, for
        the temporary file beside the old one) is refused before the build (a full cache was
        found only after the table's ~20 s build, ux17 9); 0: not checked.

    Returns
    -------
    Cached
        The path, the loaded value, the status (``cached``, ``built``, ``rebuilt``), the
        damaged file's reason and the time spent waiting for another process [s].

    Raises
    ------
    InputError
        ``key`` is not a plain file name.
    ArtefactError
        The cache folder or the lock file cannot be written (``missing``; the message says to
        set ``LIMB_CACHE`` to a writable folder), or the freshly built artefact fails ``load``.
    """
    name = _check_key(key)
    loader: Callable[[Path], Any] = load if load is not None else _exists
    say = report if report is not None else _stderr
    folder = cache_dir()
    path = folder / name
    damaged: ArtefactError | None = None
    seen = _stamp(path)
    if seen is not None:  # present: load it without the lock (writes are atomic)
        try:
            return Cached(path, loader(path), "cached")
        except ArtefactError as exc:
            damaged = exc  # perhaps being rebuilt by another process right now: look again
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ArtefactError(
            f"cannot create the cache folder '{folder}' for the {what} "
            f"({exc.strerror or exc}); set LIMB_CACHE to a writable folder", "missing") from None
    with _locked(path, what, say) as waited:
        now = _stamp(path)
        if now is not None and (damaged is None or now != seen):
            try:  # built (or rebuilt) by another process meanwhile
                return Cached(path, loader(path), "cached", waited_s=waited)
            except ArtefactError as exc:
                damaged = exc
        if damaged is not None and now is not None:
            say(f"limb: note: the cached {what} {path} was damaged ({_why(damaged, path)}); "
                "rebuilding it")
        else:
            damaged = None
            extra = f", {note}" if note else ""
            say(f"limb: note: building the {what} (first use{extra}); it is cached as {path}")
        if need_bytes:
            try:
                free = shutil.disk_usage(folder).free
            except OSError:
                free = None
            if free is not None and free < 2 * need_bytes:
                raise ArtefactError(
                    f"the cache folder '{folder}' has {free / 1e6:.1f} MB free, and the {what} "
                    f"needs about {need_bytes / 1e6:.0f} MB (twice, while it is written): free "
                    "space there, or set LIMB_CACHE to another folder", "missing")
        try:
            build(path)
        except OSError as exc:
            raise ArtefactError(
                f"cannot write the {what} to '{path}' ({exc.strerror or exc}); set LIMB_CACHE "
                "to a writable folder", "missing") from None
        value = loader(path)  # a fresh build that fails its check is an error, not a loop
    return Cached(path, value, "rebuilt" if damaged is not None else "built",
                  damaged.reason if damaged is not None else None, waited)


# ------------------------------------------------------------------------------- tables
TABLE_BYTES = 20_000_000
"""About a default coefficient table's size [bytes] (18.9 MB for the shipped limb)."""


def load_default_table(model: LimbModel | None = None, *,
                       report: Report | None = None) -> Cached[CoefficientTable]:
    """The default coefficient table of ``model``, loaded (built on first use, rebuilt once
    when damaged; see :func:`artefact`).

    The generic slow-squat band united with the generic gait envelope
    (:func:`offline_tables.band.default_band`) with the default
    :class:`~offline_tables.table.BuildSettings`. For the shipped limb the build takes 10-20 s
    on a 2-core machine (two worker processes) and writes about 19 MB.

    Parameters
    ----------
    model : LimbModel, optional
        The fixed-base model (default: the shipped limb).
    report : callable, optional
        Receives the one-line messages; default: stderr.

    Returns
    -------
    Cached[CoefficientTable]
        ``.value`` is the table, ``.path`` its file (:func:`default_table_path`).

    Raises
    ------
    ArtefactError
        The cache cannot be written, or the fresh build fails its check.
    InputError
        ``model`` has a floating base (tables are built on the fixed-base model).
    """
    from limb.model import default_model_dir
    from online.table import CoefficientTable

    m = _model(model)

    def build(path: Path) -> None:
        from offline_tables.table import build_table

        build_table(m, None, path, progress=True)

    return artefact(default_table_path(m).name, build,
                    lambda p: CoefficientTable.load(p, m), what=DEFAULT_TABLE_WHAT,
                    note=("10-20 s and about 19 MB for the shipped limb"
                          if m.description.folder == default_model_dir()
                          else f"for the model {m.description.folder}, 10-30 s"),
                    report=report, need_bytes=TABLE_BYTES)


def default_table(model: LimbModel | None = None, *, report: Report | None = None) -> Path:
    """Path of the default coefficient table of ``model``, built on first use and rebuilt
    when damaged (it is loaded once to check it).

    Parameters
    ----------
    model : LimbModel, optional
        The fixed-base model (default: the shipped limb).
    report : callable, optional
        Receives the one-line messages; default: stderr.

    Returns
    -------
    Path
        The table file, ``$LIMB_CACHE/coefficient-table-<hash>.npz`` (or under
        ``~/.cache/limb``), for :meth:`online.table.CoefficientTable.load`.

    Raises
    ------
    ArtefactError
        The cache cannot be written, or the fresh build fails its check.
    """
    return load_default_table(model, report=report).path


def quick_table(model: LimbModel, *, report: Report | None = None) -> Cached[CoefficientTable]:
    """The quick (coarse) table of ``limb demo --quick``, loaded (built on first use in about
    a second, rebuilt once when damaged; see :func:`artefact`).

    Parameters
    ----------
    model : LimbModel
        The fixed-base model.
    report : callable, optional
        Receives the one-line messages; default: stderr.

    Returns
    -------
    Cached[CoefficientTable]
        ``.value`` is the table, ``.path`` its file (:func:`quick_table_path`).

    Raises
    ------
    ArtefactError
        The cache cannot be written, or the fresh build fails its check.
    """
    from online.table import CoefficientTable

    def build(path: Path) -> None:
        from offline_tables.table import build_table

        fd, st = quick_spec(model)
        build_table(model, fd, path, settings=st, progress=True)

    return artefact(quick_table_path(model).name, build,
                    lambda p: CoefficientTable.load(p, model), what=QUICK_TABLE_WHAT,
                    report=report)
