"""Marker trajectories: the ``.trc`` text format (OpenSim, Motion Analysis) and :class:`MarkerData`.

Layout of a ``.trc`` file (tab-separated)::

    PathFileType  4  (X/Y/Z)  <file name>
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  ...
    60.00     60.00       151        41          mm     60.00         1                   ...
    Frame#  Time  R.ASIS  <tab>  <tab>  L.ASIS ...
                  X1  Y1  Z1  X2  Y2  Z2 ...
    <blank line>
    1  0.000000  617.2  1055.3  170.8 ...

Positions are converted to metres by the ``Units`` field (``mm``, ``cm``, ``m``); missing entries
(empty fields, ``nan``, a row that stops early, or a marker at exactly (0, 0, 0): how many
exporters write a marker they lost) become NaN. The Time column must step as ``DataRate`` says
(within 10 %).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.errors import DataFileError, InputError, UnknownNameError
from limb.io.atomic import atomic_open
from limb.io.storage import check_time, format_time, read_text

__all__ = ["UNIT_SCALE", "MarkerData", "check_marker_units", "lost_as_missing", "read_trc",
           "write_trc"]

UNIT_SCALE: dict[str, float] = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
"""Length unit name -> metres per unit."""


def unit_scale(unit: str, where: str) -> float:
    """Metres per ``unit`` (``mm``, ``cm``, ``m``, case-insensitive); :class:`DataFileError`
    naming ``where`` otherwise."""
    try:
        return UNIT_SCALE[unit.strip().lower()]
    except KeyError:
        raise DataFileError(
            f"{where}: unknown length unit '{unit}'; valid units are: {', '.join(UNIT_SCALE)}"
        ) from None


@dataclass(frozen=True, eq=False)
class MarkerData:
    """Marker trajectories: ``positions`` (n, k, 3) [m] of the markers ``names`` at ``time``
    (n,) [s]; ``units`` is the unit the file used, ``rate`` its sample rate [Hz]; ``source``
    the file read (for messages). Arrays are float64, read-only; NaN marks a missing marker."""

    names: tuple[str, ...]
    time: NDArray[np.float64]
    positions: NDArray[np.float64]
    units: str
    rate: float
    source: str = ""

    def __post_init__(self) -> None:
        names = tuple(str(s) for s in self.names)
        t = np.array(self.time, dtype=np.float64).reshape(-1)
        pos = np.array(self.positions, dtype=np.float64)
        if pos.shape != (t.shape[0], len(names), 3):
            raise InputError(
                f"MarkerData positions shape {pos.shape} does not match (len(time), len(names), "
                f"3) = ({t.shape[0]}, {len(names)}, 3)"
            )
        dup = sorted({s for s in names if names.count(s) > 1})
        if dup:
            raise InputError(f"MarkerData names must be unique; repeated: {', '.join(dup)}")
        t.setflags(write=False)
        pos.setflags(write=False)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "rate", float(self.rate))

    @property
    def where(self) -> str:
        return self.source or "marker data"

    def has(self, name: str) -> bool:
        """Whether marker ``name`` exists."""
        return name in self.names

    def marker(self, name: str) -> NDArray[np.float64]:
        """Trajectory (n, 3) [m] of marker ``name``; :class:`UnknownNameError` lists the names."""
        try:
            return self.positions[:, self.names.index(name), :]
        except ValueError:
            raise UnknownNameError("marker", name, self.names) from None

    def require(self, names: Iterable[str]) -> None:
        """Raise :class:`DataFileError` if any of ``names`` is absent (lists expected and
        present markers)."""
        wanted = list(names)
        lacking = [n for n in wanted if n not in self.names]
        if lacking:
            raise DataFileError(
                f"{self.where}: missing markers: {', '.join(lacking)}; expected: "
                f"{', '.join(wanted)}; the file has: {', '.join(self.names) or 'no markers'}"
            )

    def select(self, names: Iterable[str]) -> MarkerData:
        """A new MarkerData with only ``names`` (in that order)."""
        wanted = tuple(names)
        self.require(wanted)
        idx = [self.names.index(n) for n in wanted]
        return MarkerData(
            wanted, self.time, self.positions[:, idx, :], self.units, self.rate, self.source
        )


BODY_EXTENT: tuple[float, float] = (0.25, 4.0)
"""Plausible extent [m] of a person's marker cloud in one frame (the diagonal of its bounding
box: ~1 m for a lower-limb set, ~1.6-2.3 m for a full body with the arms out)."""


def check_marker_units(data: MarkerData) -> float:
    """The trial-level unit check of markers: the median over frames (with at least 3 markers)
    of the extent of the marker cloud must lie in :data:`BODY_EXTENT` once converted by the
    file's units (a file in mm labelled m spans ~1700 m; one in m labelled mm, ~2 mm).

    Parameters
    ----------
    data : markers as read (positions in metres by the file's ``units``).

    Returns
    -------
    float : the median extent [m] (NaN with fewer than 3 markers in every frame).

    Raises
    ------
    DataFileError : an extent outside :data:`BODY_EXTENT`, naming it, the file's unit and
        the fix.
    """
    P = data.positions
    ok = np.asarray(np.isfinite(P).all(axis=2), dtype=bool)
    keep = ok.sum(axis=1) >= 3
    if not keep.any():
        return math.nan
    Pk = np.where(ok[keep, :, None], P[keep], np.nan)
    ext = float(np.median(np.linalg.norm(np.nanmax(Pk, axis=1) - np.nanmin(Pk, axis=1),
                                         axis=1)))
    lo, hi = BODY_EXTENT
    if not (lo <= ext <= hi):
        where = data.source or "markers"
        unit = data.units or "m"
        likely = min(UNIT_SCALE, key=lambda u: abs(math.log(ext / UNIT_SCALE[unit]
                                                            * UNIT_SCALE[u] / 1.7)))
        raise DataFileError(
            f"{where}: the markers span {ext:.4g} m in a frame (units '{unit}'), a person spans "
            f"{lo:g}-{hi:g} m: the values look like {likely}; fix the units field "
            "(a .trc's Units, a C3D's POINT:UNITS or read_c3d(point_units=...))")
    return ext


def _float(field: str) -> float:
    return float(field) if field else math.nan


def lost_as_missing(positions: NDArray[np.float64]) -> NDArray[np.float64]:
    """``positions`` (n, k, 3) with every marker at exactly (0, 0, 0) set to NaN (in place):
    how many exporters (.trc, C3D) write a marker they lost; read as a position, it put IK
    angles up to 23 deg off."""
    positions[np.all(positions == 0.0, axis=2)] = np.nan
    return positions


def read_trc(path: str | os.PathLike[str]) -> MarkerData:
    """Read a ``.trc`` file into :class:`MarkerData` (positions in metres).

    Raises :class:`DataFileError` naming the file and line for a malformed header, an unknown
    ``Units``, a bad number, a row with too many values, a count that disagrees with
    ``NumFrames``/``NumMarkers``, or a time that does not increase.
    """
    p = Path(path)
    text = read_text(p)
    lines = text.splitlines()
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise DataFileError(
            f"{p}:1: not a .trc file (expected a 'PathFileType' line and a 5-line header)"
        )
    keys = [f.strip() for f in lines[1].split("\t")]
    vals = [f.strip() for f in lines[2].split("\t")]
    info = {k: v for k, v in zip(keys, vals, strict=False) if k}
    for k in ("DataRate", "NumFrames", "NumMarkers", "Units"):
        if k not in info:
            raise DataFileError(f"{p}:2: header lacks '{k}'; it has: {', '.join(info)}")
    try:
        rate = float(info["DataRate"])
        n_frames = int(float(info["NumFrames"]))
        n_markers = int(float(info["NumMarkers"]))
    except ValueError:
        raise DataFileError(
            f"{p}:3: DataRate/NumFrames/NumMarkers = {info['DataRate']!r}, "
            f"{info['NumFrames']!r}, {info['NumMarkers']!r} are not numbers"
        ) from None
    units = info["Units"]
    scale = unit_scale(units, f"{p}:3")
    name_fields = [f.strip() for f in lines[3].split("\t")]
    if len(name_fields) < 2 or name_fields[0] != "Frame#":
        raise DataFileError(f"{p}:4: expected 'Frame#<TAB>Time<TAB>marker names...'")
    names = [f for f in name_fields[2:] if f]
    if len(names) != n_markers:
        raise DataFileError(
            f"{p}:4: header says NumMarkers={n_markers} but line 4 names {len(names)} markers"
        )
    dup = sorted({s for s in names if names.count(s) > 1})
    if dup:
        raise DataFileError(f"{p}:4: repeated marker names: {', '.join(dup)}")
    width = 2 + 3 * n_markers
    times: list[float] = []
    rows: list[list[float]] = []
    row_lines: list[int] = []
    for j in range(5, len(lines)):
        line = lines[j]
        if not line.strip():
            continue
        fields = [f.strip() for f in line.split("\t")]
        while len(fields) > width and fields[-1] == "":
            fields.pop()
        if len(fields) > width:
            raise DataFileError(
                f"{p}:{j + 1}: row has {len(fields)} values, more than Frame#, Time and "
                f"3 x {n_markers} coordinates ({width})"
            )
        fields += [""] * (width - len(fields))
        try:
            t = float(fields[1])
            coords = [_float(f) for f in fields[2:]]
        except ValueError:
            bad = next(f for f in fields[1:] if f and not _isnum(f))
            at = fields.index(bad, 1)
            col = "Time" if at == 1 else f"{names[(at - 2) // 3]} {'XYZ'[(at - 2) % 3]}"
            raise DataFileError(f"{p}:{j + 1}: value {bad!r} ({col}) is not a number") from None
        times.append(t)
        rows.append(coords)
        row_lines.append(j + 1)
    if len(rows) != n_frames:
        raise DataFileError(
            f"{p}: header says NumFrames={n_frames} but the file has {len(rows)} frames"
            + (" (truncated?)" if len(rows) < n_frames else "")
        )
    time = np.array(times, dtype=np.float64)
    check_time(p, time, row_lines)
    if rate > 0 and time.size > 1:
        step = float(np.median(np.diff(time)))
        if abs(step * rate - 1.0) > 0.1:
            raise DataFileError(
                f"{p}: the Time column steps {step:.6g} s but DataRate = {rate:g} Hz steps "
                f"{1.0 / rate:.6g} s: a Time column in milliseconds or frame numbers, or a "
                "wrong DataRate; give the Time in seconds and DataRate in Hz")
    pos = np.array(rows, dtype=np.float64).reshape(len(rows), n_markers, 3) * scale
    return MarkerData(tuple(names), time, lost_as_missing(pos), units, rate, str(p))


def _isnum(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def write_trc(
    path: str | os.PathLike[str],
    names: Sequence[str],
    time: ArrayLike,
    positions: ArrayLike,
    *,
    units: str = "mm",
    rate: float | None = None,
) -> None:
    """Write marker trajectories ``positions`` (n, k, 3) [m] at ``time`` (n,) [s] as a ``.trc``
    file in ``units`` (``mm``, ``cm`` or ``m``), atomically. ``rate`` [Hz] defaults to
    ``1 / median(diff(time))``. NaN (a missing marker) is written as ``NaN``, which OpenSim 4
    reads (it rejects rows whose trailing fields are empty)."""
    md = MarkerData(tuple(names), np.asarray(time), np.asarray(positions), units, 0.0)
    for n in md.names:
        if not n or any(c.isspace() for c in n):
            raise InputError(f"write_trc: marker name {n!r} must be non-empty, without whitespace")
    scale = unit_scale(units, "write_trc")
    n = md.time.shape[0]
    if n > 1 and np.any(np.diff(md.time) <= 0.0):
        raise InputError("write_trc: time must increase strictly")
    if rate is None:
        rate = float(1.0 / np.median(np.diff(md.time))) if n > 1 else 0.0
    k = len(md.names)
    pos = md.positions / scale

    def f(x: float) -> str:
        return "NaN" if math.isnan(x) else f"{x:.10g}"

    with atomic_open(path, "w") as fh:
        fh.write(f"PathFileType\t4\t(X/Y/Z)\t{Path(path).name}\n")
        fh.write(
            "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
            "OrigDataStartFrame\tOrigNumFrames\n"
        )
        fh.write(f"{rate:.6g}\t{rate:.6g}\t{n}\t{k}\t{units}\t{rate:.6g}\t1\t{n}\n")
        fh.write("Frame#\tTime\t" + "\t".join(f"{m}\t\t" for m in md.names).rstrip("\t") + "\n")
        fh.write("\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(k)) + "\n")
        fh.write("\n")
        for r in range(n):
            vals = [f(x) for x in pos[r].reshape(-1)]
            fh.write("\t".join([str(r + 1), format_time(md.time[r]), *vals]) + "\n")
