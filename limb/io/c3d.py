"""C3D motion-capture files (markers, analog channels, force plates) through ``ezc3d``.

Markers come from the ``POINT`` group (``POINT:LABELS``/``LABELS2``..., units ``POINT:UNITS``);
points listed in ``POINT:ANGLES``, ``FORCES``, ``MOMENTS``, ``POWERS`` or ``SCALARS`` (model
outputs of Vicon Nexus and the like) are not markers and are left out.

Force plates are computed by ezc3d (``ezc3d.c3d(path, extract_forceplat_data=True)``, plate types
1 to 4): for plate axes ``R`` (from ``FORCE_PLATFORM:CORNERS``, z up), plate-frame force ``f`` and
moment ``m`` at the transducer origin, and ``FORCE_PLATFORM:ORIGIN`` ``o``::

    m_c   = m + f x o                       moment about the plate's surface centre c
    F     = R f,   M = R m_c                (lab frame)
    CoP   = c + R (-m_c,y / f_z, m_c,x / f_z, 0)
    T_z   = R (m_c - f x (-CoP_plate))      free moment about the CoP

The sign is the plate channels' own (ezc3d changes none): whether ``F`` is the load on the plate
or the reaction on the subject depends on the plate and the lab. OpenSim's Vicon Nexus test files
(``walking2.c3d``, ``walking5.c3d``, ``test_walking.c3d``: AMTI plates, plate z down) give
``F_z > 0`` (up) during support, i.e. the reaction on the foot; :mod:`limb.lab.plates` decides it
per plate from the data and writes the reaction. Values are converted to N, N m, m from ezc3d's
units. The CoP is NaN where ``f_z`` is 0. Time is ``(first_frame + i) / rate`` for both streams.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from limb.errors import DataFileError
from limb.io.trc import MarkerData, lost_as_missing, unit_scale
from limb.optional import require

__all__ = ["C3DData", "ForcePlate", "read_c3d"]

_MOMENT_SCALE = {"nmm": 1e-3, "n.mm": 1e-3, "ncm": 1e-2, "n.cm": 1e-2, "nm": 1.0, "n.m": 1.0}
_FORCE_SCALE = {"n": 1.0}


def _readonly(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class ForcePlate:
    """One force plate, sampled at the analog rate, everything in the lab frame.

    ``force`` (n, 3) [N], ``moment`` (n, 3) [N m] about ``centre``, ``cop`` (n, 3) [m] (NaN
    where the vertical force is 0), ``free_moment`` (n, 3) [N m] about the CoP, ``corners``
    (4, 3) [m] (lab), ``centre`` (3,) [m] (mean of the corners), ``origin`` (3,) [m] (transducer
    origin relative to the surface centre, plate frame, as in ``FORCE_PLATFORM:ORIGIN``),
    ``plate_type`` the C3D plate type, ``time`` (n,) [s], ``rate`` [Hz], ``channels`` the
    analog labels it reads (``FORCE_PLATFORM:CHANNEL``).
    """

    index: int
    plate_type: int
    time: NDArray[np.float64]
    force: NDArray[np.float64]
    moment: NDArray[np.float64]
    cop: NDArray[np.float64]
    free_moment: NDArray[np.float64]
    corners: NDArray[np.float64]
    centre: NDArray[np.float64]
    origin: NDArray[np.float64]
    rate: float
    channels: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class C3DData:
    """A C3D file: ``markers``, ``force_plates``, ``analogs`` (label -> (n_a,) array, as ezc3d
    returns them: ``SCALE``, ``GEN_SCALE`` and ``OFFSET`` applied), ``analog_rate`` [Hz],
    ``analog_units`` (label -> unit text) and ``source`` (the file)."""

    markers: MarkerData
    force_plates: tuple[ForcePlate, ...]
    analogs: dict[str, NDArray[np.float64]]
    analog_rate: float
    analog_units: dict[str, str]
    source: str
    n_plates_declared: int = 0

    def require_force_plates(self, count: int = 1) -> tuple[ForcePlate, ...]:
        """The force plates; :class:`DataFileError` if the file has fewer than ``count``."""
        if len(self.force_plates) < count:
            if self.n_plates_declared == 0:
                raise DataFileError(
                    f"{self.source}: has no force plates (FORCE_PLATFORM:USED = 0); loads were "
                    "requested"
                )
            raise DataFileError(
                f"{self.source}: has {len(self.force_plates)} force plates "
                f"(FORCE_PLATFORM:USED = {self.n_plates_declared}), {count} needed"
            )
        return self.force_plates


def _has_channels(c: Any) -> bool:
    """Whether the file declares any point or analog channel (else frames carry no data)."""
    return bool(c["header"]["points"]["size"] or c["header"]["analogs"]["size"])


def _param(params: Any, group: str, name: str) -> Any | None:
    try:
        return params[group][name]["value"]
    except KeyError:
        return None


def _labels(params: Any, group: str) -> list[str]:
    out: list[str] = []
    for key in ("LABELS", *(f"LABELS{i}" for i in range(2, 100))):
        v = _param(params, group, key)
        if v is None:
            if key != "LABELS":
                break
            continue
        out.extend(str(s).strip() for s in v)
    return out


def _unique(labels: list[str], prefix: str) -> list[str]:
    seen: dict[str, int] = {}
    out: list[str] = []
    for i, s in enumerate(labels):
        name = s or f"{prefix}{i + 1}"
        if name in seen:
            name = f"{name}_{i + 1}"
        seen[name] = i
        out.append(name)
    return out


def _scale(table: dict[str, float], unit: str, what: str, where: str) -> float:
    try:
        return table[unit.strip().lower()]
    except KeyError:
        raise DataFileError(
            f"{where}: unknown {what} unit '{unit}' from ezc3d; valid units are: {', '.join(table)}"
        ) from None


def _declared_frames(path: Path) -> int | None:
    """Frame count written in the C3D header (words 4-5: first and last frame), or None.

    ezc3d adjusts its header to the frames it could read, so a truncated file is detected by
    comparing with the raw header."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(512)
            if len(head) < 12 or head[1] != 0x50 or head[0] < 2:
                return None
            fh.seek((head[0] - 1) * 512)
            param = fh.read(4)
    except OSError:
        return None
    if len(param) < 4:
        return None
    order = ">" if param[3] == 86 else "<"  # 84 Intel, 85 DEC (little-endian), 86 MIPS
    first, last = struct.unpack_from(order + "HH", head, 6)
    if last < first:  # > 65535 frames are stored elsewhere (TRIAL group)
        return None
    return last - first + 1


def read_c3d(path: str | os.PathLike[str], *, point_units: str | None = None) -> C3DData:
    """Read markers, analogs and force plates of a C3D file.

    ``point_units`` overrides ``POINT:UNITS`` (for files that lack it). Raises
    :class:`DataFileError` for an unreadable file, an unknown or absent unit, or a force-plate
    description that ezc3d cannot use; :class:`DependencyError` without ``ezc3d``.
    """
    ezc3d = require("ezc3d", "c3d", "reading .c3d files")
    p = Path(path)
    if not p.is_file():
        raise DataFileError(f"{p}: file not found")
    try:
        c = ezc3d.c3d(str(p), extract_forceplat_data=False)
    except (RuntimeError, ValueError, IndexError, OSError) as exc:
        raise DataFileError(f"{p}: not a readable C3D file ({exc})") from None
    params = c["parameters"]
    declared = _declared_frames(p)
    got = int(np.asarray(c["data"]["points"]).shape[2])
    if declared is not None and got < declared and _has_channels(c):
        raise DataFileError(
            f"{p}: truncated: the header declares {declared} frames but the file holds {got}"
        )
    used = _param(params, "FORCE_PLATFORM", "USED")
    n_plates = int(np.asarray(used).reshape(-1)[0]) if used is not None and len(used) else 0
    platforms: list[Any] = []
    if n_plates > 0:
        try:
            platforms = list(ezc3d.c3d(str(p), extract_forceplat_data=True)["data"]["platform"])
        except (RuntimeError, ValueError, IndexError, OSError) as exc:
            raise DataFileError(
                f"{p}: FORCE_PLATFORM:USED = {n_plates} but ezc3d cannot compute the plates ({exc})"
            ) from None

    # markers
    rate_v = _param(params, "POINT", "RATE")
    point_rate = float(np.asarray(rate_v).reshape(-1)[0]) if rate_v is not None else 0.0
    first = int(c["header"]["points"]["first_frame"])
    pts = np.asarray(c["data"]["points"], dtype=np.float64)  # (4, k, n)
    labels = _unique(_labels(params, "POINT"), "point_")
    if len(labels) < pts.shape[1]:
        labels += [f"point_{i + 1}" for i in range(len(labels), pts.shape[1])]
    labels = labels[: pts.shape[1]]
    not_markers: set[str] = set()
    for key in ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS"):
        v = _param(params, "POINT", key)
        if v is not None:
            not_markers.update(str(s).strip() for s in v)
    keep = [i for i, s in enumerate(labels) if s not in not_markers]
    unit_v = _param(params, "POINT", "UNITS")
    units = point_units if point_units is not None else (str(unit_v[0]).strip() if unit_v else "")
    n_frames = pts.shape[2]
    if keep and n_frames and not units:
        raise DataFileError(
            f"{p}: POINT:UNITS is empty; pass point_units='mm' (or 'cm', 'm') to read_c3d"
        )
    scale = unit_scale(units, str(p)) if (keep and n_frames) else 1.0
    positions = np.transpose(pts[:3, keep, :], (2, 1, 0)) * scale
    lost_as_missing(positions)  # (ezc3d gives NaN for a residual < 0; (0, 0, 0) too now)
    if point_rate <= 0.0 and n_frames > 1:
        raise DataFileError(f"{p}: POINT:RATE = {point_rate} must be > 0")
    t_points = (first + np.arange(n_frames)) / point_rate if n_frames else np.zeros(0)
    markers = MarkerData(
        tuple(labels[i] for i in keep), t_points, positions, units or "m", point_rate, str(p)
    )

    # analogs
    an = np.asarray(c["data"]["analogs"], dtype=np.float64)  # (1, channels, samples)
    a_rate_v = _param(params, "ANALOG", "RATE")
    analog_rate = float(np.asarray(a_rate_v).reshape(-1)[0]) if a_rate_v is not None else 0.0
    a_labels = _unique(_labels(params, "ANALOG"), "channel_")
    n_ch = an.shape[1] if an.ndim == 3 else 0
    if len(a_labels) < n_ch:
        a_labels += [f"channel_{i + 1}" for i in range(len(a_labels), n_ch)]
    a_units_v = _param(params, "ANALOG", "UNITS") or []
    a_units_list = [str(s).strip() for s in a_units_v]
    analogs: dict[str, NDArray[np.float64]] = {}
    analog_units: dict[str, str] = {}
    for i in range(n_ch):
        analogs[a_labels[i]] = _readonly(an[0, i, :])
        analog_units[a_labels[i]] = a_units_list[i] if i < len(a_units_list) else ""
    n_samples = an.shape[2] if an.ndim == 3 else 0
    ratio = round(analog_rate / point_rate) if point_rate > 0 and analog_rate > 0 else 1
    t_analog = (
        (first * ratio + np.arange(n_samples)) / analog_rate
        if analog_rate > 0
        else np.zeros(n_samples)
    )

    # force plates
    chan_v = _param(params, "FORCE_PLATFORM", "CHANNEL")
    chan = np.asarray(chan_v if chan_v is not None else [], dtype=float)
    if chan.ndim == 1:
        chan = chan.reshape(-1, 1)
    plates: list[ForcePlate] = []
    for k, pf in enumerate(platforms):
        where = f"{p} (force plate {k + 1})"
        pos_s = unit_scale(str(pf["unit_position"]), where)
        f_s = _scale(_FORCE_SCALE, str(pf["unit_force"]), "force", where)
        m_s = _scale(_MOMENT_SCALE, str(pf["unit_moment"]), "moment", where)
        names = (tuple(a_labels[int(i) - 1] for i in chan[:, k] if 0 < int(i) <= len(a_labels))
                 if chan.shape[1] > k else ())
        ptype = _param(params, "FORCE_PLATFORM", "TYPE")
        ptype_k = int(np.asarray(ptype).reshape(-1)[k]) if ptype is not None else 0
        if len(names) >= 6 and ptype_k in (2, 4):
            for lab in names[3:6]:
                u = analog_units.get(lab, "")
                su = _MOMENT_SCALE.get(u.lower().replace(" ", "").replace("\u00b7", "."))
                if su is not None and su != m_s:
                    raise DataFileError(
                        f"{where}: moment channel {lab!r} is in {u!r} (ANALOG:UNITS) but ezc3d "
                        f"reads the plate's moments in {pf['unit_moment']!r} (from POINT:UNITS "
                        f"{units!r}): its centre of pressure would be off by the factor; "
                        f"if POINT:UNITS is right, rescale the plate's moment channels to "
                        f"{pf['unit_moment']!r} (their ANALOG:SCALE x {su / m_s:g}, and "
                        "ANALOG:UNITS); else correct POINT:UNITS (read_c3d's point_units)")
        force = np.asarray(pf["force"], dtype=np.float64).T * f_s
        cop = np.asarray(pf["center_of_pressure"], dtype=np.float64).T * pos_s
        cop[~np.all(np.isfinite(cop), axis=1)] = math.nan
        corners = np.asarray(pf["corners"], dtype=np.float64).T * pos_s
        plates.append(
            ForcePlate(
                index=k,
                plate_type=ptype_k,
                time=_readonly(t_analog[: force.shape[0]]),
                force=_readonly(force),
                moment=_readonly(np.asarray(pf["moment"], dtype=np.float64).T * m_s),
                cop=_readonly(cop),
                free_moment=_readonly(np.asarray(pf["Tz"], dtype=np.float64).T * m_s),
                corners=_readonly(corners),
                centre=_readonly(corners.mean(axis=0)),
                origin=_readonly(np.asarray(pf["origin"], dtype=np.float64).reshape(3) * pos_s),
                rate=analog_rate,
                channels=names,
            )
        )
    return C3DData(
        markers=markers,
        force_plates=tuple(plates),
        analogs=analogs,
        analog_rate=analog_rate,
        analog_units=analog_units,
        source=str(p),
        n_plates_declared=n_plates,
    )
