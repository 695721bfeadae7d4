"""OpenSim storage files (``.sto``, ``.mot``): reading, writing, and the in-memory :class:`Storage`.

Format (OpenSim ``Storage`` version 1)::

    <name>
    version=1
    nRows=<n>
    nColumns=<m + 1>          (time included)
    inDegrees=yes|no
    <free comment lines>
    endheader
    time<TAB>label_1<TAB>...<TAB>label_m
    t_0<TAB>x_01<TAB>...        (n rows)

The reader also accepts the older header styles that OpenSim 2.x/3.x and SIMM wrote and that
OpenSim's own ``Storage::parseHeaders`` still accepts: no ``version`` line, ``nr``/``datarows``
for the row count, ``nc``/``datacolumns`` for the column count, ``name <name>`` lines and SIMM
keywords (``range``, ``otherdata``, ``wrap``, ...), whitespace instead of tabs between values.

``inDegrees`` absent from the header: a ``.mot`` file (SIMM motion file convention) or a file whose
comments say ``Angles are in degrees`` is taken to be in degrees; anything else in radians.

The first column is always the time [s]; it must increase strictly. ``NaN`` entries (``nan``,
``NaN``, or an empty tab-separated field) are kept as NaN: the consumers flag them.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.errors import DataFileError, InputError, UnknownNameError
from limb.io.atomic import atomic_open

__all__ = ["Storage", "read_csv", "read_storage", "read_table", "write_csv", "write_storage",
           "write_table"]

_ROW_KEYS = ("nRows", "nr", "datarows")
_COL_KEYS = ("nColumns", "nc", "datacolumns")
_SIMM_KEYS = (
    "range",
    "otherdata",
    "wrap",
    "enforce_loops",
    "enforce_constraints",
    "calc_derivatives",
    "units",
    "version",
    "inDegrees",
    "nd",
    "nDescrip",
)
_RESERVED = frozenset(("name", "endheader", *_ROW_KEYS, *_COL_KEYS, *_SIMM_KEYS))
_KEY_SPLIT = re.compile(r"[ \t=]")
_KEY_VALUE = re.compile(r"^([A-Za-z_][\w.]*)[ \t]*=(.*)$")


def _readonly(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Storage:
    """A table of time series, one data column per label.

    Values are stored as read (no unit conversion). Arrays are float64 and read-only.

    Attributes
    ----------
    name : the table's name (a storage file's first header line or ``name`` entry; a CSV
        file's stem).
    labels : (m,) the data columns' labels (unique; time is not among them).
    time : (n,) sample times [s].
    data : (n, m) the values, one column per label.
    in_degrees : whether rotational columns are in degrees (OpenSim's ``inDegrees`` header
        field).
    header : every ``key=value`` (or SIMM ``key value``) header entry, as text.
    comments : the free header lines.
    source : the file it was read from (empty if built in memory; used in error messages).

    Raises
    ------
    InputError : ``data`` does not have shape (len(time), len(labels)), or repeated labels.
    """

    name: str
    labels: tuple[str, ...]
    time: NDArray[np.float64]
    data: NDArray[np.float64]
    in_degrees: bool
    header: dict[str, str]
    comments: tuple[str, ...] = field(default=())
    source: str = ""

    def __post_init__(self) -> None:
        labels = tuple(str(s) for s in self.labels)
        time = np.array(self.time, dtype=np.float64).reshape(-1)
        data = np.array(self.data, dtype=np.float64)
        if data.ndim == 1 and len(labels) == 1:
            data = data.reshape(-1, 1)
        if data.ndim != 2 or data.shape != (time.shape[0], len(labels)):
            raise InputError(
                f"Storage data shape {data.shape} does not match (len(time), len(labels)) = "
                f"({time.shape[0]}, {len(labels)})"
            )
        dup = sorted({s for s in labels if labels.count(s) > 1})
        if dup:
            where = f"{self.source}: " if self.source else ""
            raise InputError(f"{where}Storage labels must be unique; repeated: "
                             f"{', '.join(dup)}: rename or drop the repeated columns")
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "time", _readonly(time))
        object.__setattr__(self, "data", _readonly(data))
        object.__setattr__(self, "header", dict(self.header))
        object.__setattr__(self, "comments", tuple(self.comments))

    @property
    def where(self) -> str:
        """``source`` if known, else ``name``, else ``"table"`` (for messages)."""
        return self.source or self.name or "table"

    @property
    def n_rows(self) -> int:
        """Number of samples n."""
        return int(self.time.shape[0])

    def has(self, label: str) -> bool:
        """Whether a data column ``label`` exists (time is not a data column).

        Parameters
        ----------
        label : a column label.

        Returns
        -------
        bool
        """
        return label in self.labels

    def index(self, label: str) -> int:
        """Column index of ``label`` in ``data``.

        Parameters
        ----------
        label : a column label.

        Returns
        -------
        int : the column of ``data``.

        Raises
        ------
        UnknownNameError : no such column (the message lists the labels).
        """
        try:
            return self.labels.index(label)
        except ValueError:
            raise UnknownNameError("column", label, self.labels) from None

    def column(self, label: str) -> NDArray[np.float64]:
        """The column ``label``.

        Parameters
        ----------
        label : a column label.

        Returns
        -------
        (n,) read-only view of ``data``, in the file's units.

        Raises
        ------
        UnknownNameError : no such column (raised by :meth:`index`).
        """
        return self.data[:, self.index(label)]

    def select(self, labels: Iterable[str]) -> Storage:
        """A new Storage with only ``labels``, in the given order (time kept).

        Parameters
        ----------
        labels : the columns to keep.

        Returns
        -------
        :class:`Storage`.

        Raises
        ------
        UnknownNameError : a label that is not a column (raised by :meth:`index`).
        """
        wanted = tuple(labels)
        idx = [self.index(s) for s in wanted]
        return Storage(
            self.name,
            wanted,
            self.time,
            self.data[:, idx],
            self.in_degrees,
            self.header,
            self.comments,
            self.source,
        )

    def slice_time(self, t0: float, t1: float) -> Storage:
        """A new Storage with the rows whose time t satisfies ``t0 <= t <= t1``.

        Parameters
        ----------
        t0, t1 : the interval's ends [s].

        Returns
        -------
        :class:`Storage`.

        Raises
        ------
        InputError : ``t0 > t1`` (or either is NaN), or no sample lies in the interval.
        """
        if not (t0 <= t1):
            raise InputError(f"slice_time: t0 = {t0:.6g} s must be <= t1 = {t1:.6g} s")
        keep = (self.time >= t0) & (self.time <= t1)
        if not np.any(keep):
            span = f"[{self.time[0]:.6g}, {self.time[-1]:.6g}] s" if self.n_rows else "no samples"
            raise InputError(
                f"slice_time: no sample in [{t0:.6g}, {t1:.6g}] s; the table covers {span}"
            )
        return Storage(
            self.name,
            self.labels,
            self.time[keep],
            self.data[keep],
            self.in_degrees,
            self.header,
            self.comments,
            self.source,
        )


# --------------------------------------------------------------------------------------------
# reading


def _split_fields(line: str) -> list[str]:
    """Split a data or label line: by tabs when there are tabs (empty fields kept), else by
    whitespace; fields stripped."""
    if "\t" in line:
        return [f.strip() for f in line.rstrip("\r\n").split("\t")]
    return line.split()


def _fast_rows(lines: list[str], first: int, ncols: int) -> NDArray[np.float64] | None:
    """The data rows ``lines[first:]`` parsed by numpy's C reader (``np.loadtxt``: ~10 times
    faster than the row loop, 0.7 against 6.2 s for a million rows of 7 columns), or ``None``
    when the careful row loop must read them: any line numpy does not read as exactly
    ``ncols`` numbers (an empty field, which the loop reads as NaN; a comment; a number
    ``float`` reads but numpy does not, e.g. ``1_0``), a blank line (the loop skips it and
    numbers the rows' lines), a row of another length. What numpy reads, ``float`` reads
    alike (the same values), so the result is the loop's; the loop also gives the errors."""
    body = lines[first:]
    if not body or not body[0].strip():
        return None
    delim = "\t" if "\t" in body[0] else None
    try:
        a = np.loadtxt(body, delimiter=delim, comments=None, dtype=np.float64, ndmin=2)
    except (ValueError, IndexError):
        return None
    if a.shape != (len(body), ncols):
        return None
    return a


def _parse_bool(text: str) -> bool | None:
    t = text.strip().lower()
    if t in ("yes", "true", "1"):
        return True
    if t in ("no", "false", "0"):
        return False
    return None


def _decode(raw: bytes) -> str:
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def read_text(p: Path) -> str:
    """The text of a data file (UTF-8 with or without BOM, else Latin-1); a missing or
    unreadable file is a :class:`DataFileError` naming it. Shared by the .sto/.mot, .csv and
    .trc readers."""
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise DataFileError(f"{p}: file not found") from None
    except OSError as exc:
        raise DataFileError(f"{p}: cannot read ({exc.strerror})") from None
    kind = binary_kind(raw[:1024])
    if kind:
        raise DataFileError(f"{p}: not a text table (.sto, .mot, .csv, .trc) but {kind}")
    return _decode(raw)


def binary_kind(head: bytes) -> str:
    """What a binary data file is, with where limb reads it, from its first bytes (``""``: a
    text file, or nothing known). A text reader raising on these says so, instead of a line
    it did not find (an HDF5 .mat read as a storage file had "no 'endheader' line")."""
    if head.startswith(b"MATLAB") or head.startswith(b"\x89HDF") or head[512:516] == b"\x89HDF":
        return ("a MATLAB .mat file: read a dynamometer recording with "
                "limb.ankle.dynamometer.read_channels or 'python tools/ankle_tecchio.py DIR' "
                "(docs/ankle.md), or export its channels to .csv")
    if len(head) > 1 and head[1] == 0x50 and head[0] in range(1, 128) and b"\0" in head:
        return "a C3D file: import it with 'limb lab import' (docs/markers.md)"
    if b"\0" in head:
        return "a binary file"
    return ""


def check_time(p: Path, time: np.ndarray, row_lines: Sequence[int]) -> None:
    """Times must be finite and increase strictly; the error names the file line."""
    bad = np.flatnonzero(~np.isfinite(time))
    if bad.size:
        r = int(bad[0])
        raise DataFileError(f"{p}:{row_lines[r]}: time {time[r]!r} is not a finite number")
    dec = np.flatnonzero(np.diff(time) <= 0.0)
    if dec.size:
        r = int(dec[0]) + 1
        raise DataFileError(
            f"{p}:{row_lines[r]}: time {time[r]:.10g} s does not increase (previous row "
            f"{time[r - 1]:.10g} s); times must increase strictly"
        )


def read_storage(path: str | os.PathLike[str]) -> Storage:
    """Read an OpenSim ``.sto``/``.mot`` file (version 1 or the older header styles).

    Raises :class:`DataFileError` naming the file and the line for: a missing ``endheader``, a
    missing label row, an entry that is not a number, a row whose length differs from the label
    row, a count that disagrees with ``nRows``/``nColumns``, a time that does not increase.
    """
    p = Path(path)
    text = read_text(p)
    lines = text.splitlines()

    # header
    end = None
    for i, line in enumerate(lines):
        if line.strip() == "endheader":
            end = i
            break
    if end is None:
        raise DataFileError(
            f"{p}: no 'endheader' line in {len(lines)} lines; an OpenSim storage file has a "
            "header ending with a line 'endheader'"
        )
    name = ""
    header: dict[str, str] = {}
    comments: list[str] = []
    first = True
    for raw in lines[:end]:
        line = raw.strip()
        if not line:
            continue
        key = _KEY_SPLIT.split(line, maxsplit=1)[0]
        m = re.match(r"[^ \t=]*[ \t=]+(.*)$", line)
        rest = m.group(1).strip() if m else ""
        kv = _KEY_VALUE.match(line)
        if key == "name":
            name = rest
        elif key in _RESERVED:
            header[key] = rest
        elif kv is not None:
            k_ = kv.group(1)
            if k_.lower() == "indegrees" and k_ != "inDegrees":
                k_ = "inDegrees"  # OpenSim writes inDegrees; InDegrees, indegrees mean it
            header[k_] = kv.group(2).strip()
        elif first:
            name = line
        else:
            comments.append(line)
        first = False

    # labels
    li = end + 1
    while li < len(lines) and not lines[li].strip():
        li += 1
    if li >= len(lines):
        raise DataFileError(f"{p}:{end + 1}: no column-label row after 'endheader'")
    all_labels = _split_fields(lines[li])
    while all_labels and all_labels[-1] == "":
        all_labels.pop()
    if not all_labels:
        raise DataFileError(f"{p}:{li + 1}: empty column-label row")
    if "" in all_labels:
        raise DataFileError(
            f"{p}:{li + 1}: empty column label at column {all_labels.index('') + 1}"
        )
    if len(all_labels) == 1 and all_labels[0].count(",") >= 1:
        raise DataFileError(
            f"{p}:{li + 1}: the column labels are separated by commas "
            f"({all_labels[0][:60]}...); an OpenSim {p.suffix or 'storage'} file separates "
            "them (and the values) by tabs: write it with tabs, or name it .csv to read it as "
            "a CSV table")
    if all_labels[0].lower() != "time":
        raise DataFileError(
            f"{p}:{li + 1}: the first column is {all_labels[0]!r}, not 'time'; an OpenSim "
            "storage file's first column is the time [s] (frame numbers or milliseconds "
            "would be read as seconds): put the time in seconds first, labelled 'time'")
    ncols = len(all_labels)
    for k in _COL_KEYS:
        if k in header:
            try:
                declared = int(header[k])
            except ValueError:
                raise DataFileError(f"{p}: header {k}={header[k]!r} is not an integer") from None
            if declared != ncols:
                raise DataFileError(
                    f"{p}:{li + 1}: header says {k}={declared} but the label row has {ncols} "
                    f"columns: {', '.join(all_labels)}"
                )
            break

    # rows
    fast = _fast_rows(lines, li + 1, ncols)
    rows: list[list[float]] = []
    row_lines: list[int] = []
    for j in range(li + 1, len(lines) if fast is None else li + 1):
        line = lines[j]
        if not line.strip():
            continue
        if line.lstrip().startswith("#"):
            raise DataFileError(f"{p}:{j + 1}: a comment line ('#') after the column labels; "
                                "a storage file has only numbers there: delete the line")
        fields = _split_fields(line)
        while len(fields) > ncols and fields[-1] == "":
            fields.pop()
        if len(fields) != ncols:
            raise DataFileError(
                f"{p}:{j + 1}: row has {len(fields)} values but the label row has {ncols} columns"
            )
        try:
            rows.append([float(f) if f else math.nan for f in fields])
        except ValueError:
            bad = next(f for f in fields if f and not _is_float(f))
            col = fields.index(bad)
            raise DataFileError(
                f"{p}:{j + 1}: value {bad!r} in column '{all_labels[col]}' is not a number"
            ) from None
        row_lines.append(j + 1)
    if fast is not None:
        arr = fast
        row_lines = list(range(li + 2, li + 2 + arr.shape[0]))
    else:
        arr = np.array(rows, dtype=np.float64).reshape(len(rows), ncols)
    for k in _ROW_KEYS:
        if k in header:
            try:
                declared = int(header[k])
            except ValueError:
                raise DataFileError(f"{p}: header {k}={header[k]!r} is not an integer") from None
            if declared != arr.shape[0]:
                raise DataFileError(
                    f"{p}: header says {k}={declared} but the file has {arr.shape[0]} data "
                    "rows" + (" (truncated?)" if arr.shape[0] < declared else "")
                )
            break

    time = arr[:, 0]
    check_time(p, time, row_lines)

    in_deg_text = header.get("inDegrees")
    in_degrees: bool
    if in_deg_text is not None:
        parsed = _parse_bool(in_deg_text)
        if parsed is None:
            raise DataFileError(
                f"{p}: header inDegrees={in_deg_text!r} is not one of: yes, no, true, false"
            )
        in_degrees = parsed
    else:
        in_degrees = p.suffix.lower() == ".mot" or any(
            "angles are in degrees" in c.lower() for c in comments
        )
    return Storage(
        name=name,
        labels=tuple(all_labels[1:]),
        time=time,
        data=arr[:, 1:],
        in_degrees=in_degrees,
        header=header,
        comments=tuple(comments),
        source=str(p),
    )


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


# --------------------------------------------------------------------------------------------
# writing


def _check_table(
    labels: Sequence[str], time: ArrayLike, data: ArrayLike, what: str
) -> tuple[tuple[str, ...], NDArray[np.float64], NDArray[np.float64]]:
    labs = tuple(labels)
    t = np.asarray(time, dtype=np.float64)
    d = np.asarray(data, dtype=np.float64)
    if t.ndim != 1:
        raise InputError(f"{what}: time must be 1-D (n,), got shape {t.shape}")
    if d.ndim == 1 and len(labs) == 1:
        d = d.reshape(-1, 1)
    if d.ndim != 2 or d.shape != (t.shape[0], len(labs)):
        raise InputError(
            f"{what}: data shape {d.shape} does not match (len(time), len(labels)) = "
            f"({t.shape[0]}, {len(labs)})"
        )
    for s in labs:
        if not s or any(c.isspace() for c in s) or "," in s:
            raise InputError(
                f"{what}: column label {s!r} must be non-empty, without whitespace or commas"
            )
        if s.lower() == "time":
            raise InputError(f"{what}: label {s!r} is reserved for the time column")
    dup = sorted({s for s in labs if labs.count(s) > 1})
    if dup:
        raise InputError(f"{what}: labels must be unique; repeated: {', '.join(dup)}")
    if not np.all(np.isfinite(t)):
        raise InputError(f"{what}: time values must be finite")
    if t.size > 1 and np.any(np.diff(t) <= 0.0):
        r = int(np.flatnonzero(np.diff(t) <= 0.0)[0]) + 1
        raise InputError(
            f"{what}: time must increase strictly; time[{r}] = {t[r]:.10g} s <= "
            f"time[{r - 1}] = {t[r - 1]:.10g} s"
        )
    return labs, t, d


_CHUNK_ROWS = 10000


def _write_rows(fh: IO[str], t: NDArray[np.float64], d: NDArray[np.float64], sep: str) -> None:
    """The rows ``time, d[i]`` joined by ``sep``: the time by :func:`format_time`, the values
    ``%.10g`` (NaN as ``nan``), one ``%`` format per row over Python floats and one write per
    :data:`_CHUNK_ROWS` rows (the same text as a ``f"{x:.10g}"`` per value, 2.4 times
    faster: 1e5 rows of 70 values in 3.7 against 9.0 s)."""
    fmt = sep.join(["%.10g"] * d.shape[1])
    for a in range(0, t.shape[0], _CHUNK_ROWS):
        rows = d[a:a + _CHUNK_ROWS].tolist()
        times = t[a:a + _CHUNK_ROWS].tolist()
        if d.shape[1]:
            text = "\n".join([format_time(ti) + sep + fmt % tuple(r)
                              for ti, r in zip(times, rows, strict=True)])
        else:
            text = "\n".join([format_time(ti) for ti in times])
        fh.write(text + "\n")


def format_time(x: float) -> str:
    """A time to 1 ns whatever its size: ten significant digits below 10 s (as the values),
    more above (ten digits rounded a lab clock's epoch times, 1001 rows to 26 distinct times,
    and an LSL clock's of a machine up for months to 10 ms), at most 17 (every float)."""
    a = abs(x)
    digits = 10 if not (a >= 10.0 and math.isfinite(a)) else min(17, 10 + int(math.log10(a)))
    return f"{x:.{digits}g}"


def write_storage(
    path: str | os.PathLike[str],
    labels: Sequence[str],
    time: ArrayLike,
    data: ArrayLike,
    *,
    name: str = "limb",
    in_degrees: bool = False,
    comments: Sequence[str] = (),
) -> None:
    """Write an OpenSim version-1 storage file atomically (readable by OpenSim 4).

    ``labels`` are the m data columns (time excluded), ``time`` (n,) [s] increasing strictly,
    ``data`` (n, m) written with ``%.10g`` and ``time`` to 1 ns (:func:`format_time`) (NaN as
    ``nan``: OpenSim 4's ``TimeSeriesTable``
    reads it, the legacy ``opensim.Storage`` stops reading at the first ``nan``).
    ``in_degrees`` is only recorded in the header (``inDegrees=yes|no``): the values are written
    as given. ``comments`` are free header lines (one line each, not starting with an OpenSim
    header keyword).
    """
    labs, t, d = _check_table(labels, time, data, "write_storage")
    if not name.strip() or "\n" in name or "\r" in name:
        raise InputError(f"write_storage: name {name!r} must be one non-empty line")
    if _KEY_SPLIT.split(name.strip(), maxsplit=1)[0] in _RESERVED:
        raise InputError(f"write_storage: name {name!r} starts with an OpenSim header keyword")
    for c in comments:
        if "\n" in c or "\r" in c:
            raise InputError(f"write_storage: comment {c!r} must be a single line")
        key = _KEY_SPLIT.split(c.strip(), maxsplit=1)[0]
        if key in _RESERVED:
            raise InputError(
                f"write_storage: comment {c!r} starts with the OpenSim header keyword '{key}'"
            )
    with atomic_open(path, "w") as fh:
        fh.write(f"{name.strip()}\n")
        fh.write("version=1\n")
        fh.write(f"nRows={t.shape[0]}\n")
        fh.write(f"nColumns={len(labs) + 1}\n")
        fh.write(f"inDegrees={'yes' if in_degrees else 'no'}\n")
        for c in comments:
            fh.write(f"{c}\n")
        fh.write("endheader\n")
        fh.write("\t".join(("time", *labs)) + "\n")
        _write_rows(fh, t, d, "\t")


def read_table(path: str | os.PathLike[str]) -> Storage:
    """Read a time table by extension: ``.sto``/``.mot`` (OpenSim, :func:`read_storage`) or
    ``.csv`` (``time`` column, :func:`read_csv`).

    Parameters
    ----------
    path : the file (extension case-insensitive).

    Returns
    -------
    :class:`Storage` : values as in the file (no unit conversion), ``source`` the path.

    Raises
    ------
    DataFileError : another extension, naming the supported ones; or, from the readers, a
        missing, unreadable or malformed file (the message names the file and line).
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext in (".sto", ".mot"):
        return read_storage(p)
    if ext == ".csv":
        return read_csv(p)
    raise DataFileError(
        f"{p}: unsupported table extension '{ext}'; supported extensions are: .sto, .mot, .csv"
    )


# ------------------------------------------------------------------ CSV time tables
# ``time`` may be any column; ``# key=value`` comment lines go to ``Storage.header``; empty
# fields and ``nan`` are NaN; ``in_degrees`` comes from an ``inDegrees`` entry (default: no).

_KEY_VALUE = re.compile(r"^([A-Za-z_][\w.]*)[ \t]*=(.*)$")

def read_csv(path: str | os.PathLike[str]) -> Storage:
    """Read a CSV table with a ``time`` column; raises :class:`DataFileError` naming file/line."""
    p = Path(path)
    text = read_text(p)
    header: dict[str, str] = {}
    comments: list[str] = []
    labels: list[str] | None = None
    rows: list[list[float]] = []
    row_lines: list[int] = []
    reader = csv.reader(io.StringIO(text))
    for fields in reader:
        lineno = reader.line_num
        if not fields or all(not f.strip() for f in fields):
            continue
        if labels is None and fields[0].lstrip().startswith("#"):
            line = ",".join(fields).lstrip()[1:].strip()
            kv = _KEY_VALUE.match(line)
            if kv is not None:
                header[kv.group(1)] = kv.group(2).strip()
            elif line:
                comments.append(line)
            continue
        fields = [f.strip() for f in fields]
        if labels is None:
            labels = fields
            if "time" not in labels:
                raise DataFileError(
                    f"{p}:{lineno}: no 'time' column; the columns are: {', '.join(labels)}"
                )
            if any(not s for s in labels):
                raise DataFileError(f"{p}:{lineno}: empty column name in the header row")
            dup = sorted({s for s in labels if labels.count(s) > 1})
            if dup:
                raise DataFileError(f"{p}:{lineno}: repeated column names: {', '.join(dup)}")
            continue
        if len(fields) != len(labels):
            raise DataFileError(
                f"{p}:{lineno}: row has {len(fields)} values but the header row has "
                f"{len(labels)} columns"
            )
        vals: list[float] = []
        for k, f in enumerate(fields):
            try:
                vals.append(float(f) if f else math.nan)
            except ValueError:
                raise DataFileError(
                    f"{p}:{lineno}: value {f!r} in column '{labels[k]}' is not a number"
                ) from None
        rows.append(vals)
        row_lines.append(lineno)
    if labels is None:
        raise DataFileError(f"{p}: no header row (expected a row naming the columns, with 'time')")
    arr = np.array(rows, dtype=np.float64).reshape(len(rows), len(labels))
    ti = labels.index("time")
    time = arr[:, ti]
    check_time(p, time, row_lines)
    in_degrees = False
    if "inDegrees" in header:
        parsed = _parse_bool(header["inDegrees"])
        if parsed is None:
            raise DataFileError(
                f"{p}: header inDegrees={header['inDegrees']!r} is not one of: yes, no, true, false"
            )
        in_degrees = parsed
    keep = [k for k in range(len(labels)) if k != ti]
    return Storage(
        name=p.stem,
        labels=tuple(labels[k] for k in keep),
        time=time,
        data=arr[:, keep],
        in_degrees=in_degrees,
        header=header,
        comments=tuple(comments),
        source=str(p),
    )


def write_csv(
    path: str | os.PathLike[str],
    labels: Sequence[str],
    time: ArrayLike,
    data: ArrayLike,
    *,
    in_degrees: bool = False,
    comments: Sequence[str] = (),
) -> None:
    """Write a CSV table (``time`` first, ``%.10g``) atomically, readable by :func:`read_csv`.

    ``comments`` become ``# ...`` lines before the header row, then ``# inDegrees=yes|no``.
    """
    labs, t, d = _check_table(labels, time, data, "write_csv")
    for c in comments:
        if "\n" in c or "\r" in c:
            raise InputError(f"write_csv: comment {c!r} must be a single line")
    with atomic_open(path, "w") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        fh.write(f"# inDegrees={'yes' if in_degrees else 'no'}\n")
        fh.write(",".join(("time", *labs)) + "\n")
        _write_rows(fh, t, d, ",")


def write_table(path: str | os.PathLike[str], labels: Sequence[str], time: ArrayLike,
                data: ArrayLike, *, name: str = "limb", in_degrees: bool = False,
                comments: Sequence[str] = ()) -> None:
    """Write a time table by extension (atomically): ``.sto``/``.mot`` (:func:`write_storage`)
    or ``.csv`` (:func:`write_csv`).

    Parameters
    ----------
    path : the file (extension case-insensitive).
    labels : (m,) the data columns' labels (time excluded; non-empty, no whitespace or
        commas, unique, not ``time``).
    time : (n,) sample times [s], finite and strictly increasing.
    data : (n, m) the values, written as given with ``%.10g`` (NaN as ``nan``).
    name : the storage name (first header line; ``.sto``/``.mot`` only).
    in_degrees : recorded in the header (``inDegrees=yes|no``); the values are not converted.
    comments : free header lines, one line each.

    Raises
    ------
    DataFileError : another extension, naming the supported ones.
    InputError : from the writers: bad labels, shapes, times, name or comments.
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext in (".sto", ".mot"):
        write_storage(p, labels, time, data, name=name, in_degrees=in_degrees,
                      comments=comments)
    elif ext == ".csv":
        write_csv(p, labels, time, data, in_degrees=in_degrees, comments=comments)
    else:
        raise DataFileError(f"{p}: unsupported output extension '{ext}'; supported extensions "
                            "are: .sto, .mot, .csv")
