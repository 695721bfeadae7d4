"""Joint coordinates between storage files and limb's order, signs and units.

limb's coordinate vector is ``q = (hip_flexion, hip_adduction, hip_rotation, knee_flexion,
ankle_dorsiflexion, subtalar_inversion)`` [rad] (:data:`limb.conventions.COORDINATES`). An OpenSim
gait2392 file names them ``hip_flexion_r, hip_adduction_r, hip_rotation_r, knee_angle_r,
ankle_angle_r, subtalar_angle_r``; with ``(name_os, s) = OPENSIM_COORDINATES[name]``::

    q_limb = s * q_os * (pi/180 if the file is in degrees else 1)

(``s = -1`` only for the knee: ``knee_angle_r`` is negative in flexion).
"""

from __future__ import annotations

import math
import os
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.conventions import COORDINATES, OPENSIM_COORDINATES
from limb.errors import DataFileError, InputError
from limb.io.storage import Storage, write_storage

__all__ = ["check_angle_units", "coordinates_from_storage", "coordinates_to_opensim",
           "write_coordinates_mot"]

_ANGLE_COLUMNS = frozenset(
    [*COORDINATES, *(os_name for os_name, _ in OPENSIM_COORDINATES.values()),
     "pelvis_tilt", "pelvis_list", "pelvis_rotation"])
"""The angle columns :func:`check_angle_units` looks at (limb's and OpenSim's leg names, the
pelvis rotations)."""

RADIANS_MAX: float = 1.02 * math.pi
"""A degree file whose angles all stay within +-this [the file's unit] looks like radians..."""
RADIANS_MIN_SPAN: float = 0.35
"""...if one of them moves by at least this much (20 deg read as radians, 0.35 deg as degrees:
a trial that moves that little is quiet standing, where the rule does not decide)."""
LEG_RADIANS_MIN_SPAN: float = 1.0
"""A degree file whose leg angles (hip, knee, ankle) all stay within +-:data:`RADIANS_MAX` while
one of them moves by at least this much (57 deg read as radians; 1 deg as degrees) and a pelvis
angle lies beyond: radians in the leg's columns, degrees in the pelvis's (a file of mixed
units)."""
DEGREES_MIN: float = 2.0 * math.pi + 0.2
"""A radian file with an angle beyond +-this looks like degrees (no joint turns 360 deg)."""


def _header(st: Storage) -> str:
    """Where a table's ``inDegrees`` goes: an OpenSim file's header, or a CSV's ``#`` line
    (a CSV without one is read as radians, an OpenSim file as degrees)."""
    if str(st.where).lower().endswith(".csv"):
        return ("in a '# inDegrees=...' line above the CSV's column names (without it a CSV "
                "is read as radians)")
    return "in the header"


def check_angle_units(st: Storage) -> str | None:
    """Refuse a coordinates table whose angles look like the other unit than its
    ``inDegrees`` header says (the trial-level unit check of ``limb estimate``, ``limb ankle
    identify/predict`` and ``limb view``; ``--no-unit-check`` skips it).

    With ``inDegrees=yes``: every angle column (:data:`_ANGLE_COLUMNS` present) within
    +-:data:`RADIANS_MAX` and one spanning at least :data:`RADIANS_MIN_SPAN` - radians (a
    squat's knee 0..1.75) written under a degree header. With ``inDegrees=no``: an angle
    beyond +-:data:`DEGREES_MIN` - degrees under a radian header.

    Parameters
    ----------
    st : the table (as read: values in the file's unit).

    Returns
    -------
    ``None``, or a warning where the rule cannot decide: a degree file whose angles all stay
    within +-:data:`RADIANS_MAX` and move less than :data:`RADIANS_MIN_SPAN` (a held pose:
    radians under a degree header look the same).

    Raises
    ------
    DataFileError : naming the column, its values, the rule and the fix.
    """
    cols = [c for c in st.labels if c in _ANGLE_COLUMNS]
    if not cols:
        return None
    X = np.column_stack([st.column(c) for c in cols])
    good = np.isfinite(X)
    if not good.any():
        return None
    absmax = np.where(good, np.abs(X), 0.0).max(axis=0)
    lo = np.where(good, X, np.inf).min(axis=0)
    hi = np.where(good, X, -np.inf).max(axis=0)
    span = np.where(np.isfinite(hi - lo), hi - lo, 0.0)
    if st.in_degrees:
        j = int(np.argmax(span))
        leg = [k for k, c in enumerate(cols) if not c.startswith("pelvis_")]
        other = [k for k in range(len(cols)) if k not in leg and absmax[k] > RADIANS_MAX]
        if leg and other and absmax[leg].max() <= RADIANS_MAX:
            jl = leg[int(np.argmax(span[leg]))]
            if span[jl] >= LEG_RADIANS_MIN_SPAN:  # (ux18 13: only pelvis_tilt in degrees)
                o = other[0]
                raise DataFileError(
                    f"{st.where}: inDegrees=yes but the leg's angles lie within "
                    f"+-{RADIANS_MAX:.2f} ({cols[jl]} spans {lo[jl]:.3g}..{hi[jl]:.3g}: "
                    f"radians) while {cols[o]} reaches {hi[o] if hi[o] > -lo[o] else lo[o]:.4g}"
                    " (degrees): a file of mixed units? Give every angle in one unit, as its "
                    "header says, or pass --no-unit-check if they really are degrees")
        if absmax.max() <= RADIANS_MAX and span[j] >= RADIANS_MIN_SPAN:
            raise DataFileError(
                f"{st.where}: inDegrees=yes but every angle lies within +-{RADIANS_MAX:.2f} "
                f"({cols[j]} spans {lo[j]:.3g}..{hi[j]:.3g}): these look like radians; set "
                f"inDegrees=no {_header(st)}, or pass --no-unit-check if they really are "
                "degrees")
        if absmax.max() <= RADIANS_MAX:
            return (f"warning: {st.where}: the angles' unit was not checked: inDegrees=yes, "
                    f"but every angle stays within +-{RADIANS_MAX:.2f} and moves less than "
                    f"{RADIANS_MIN_SPAN:g} (a held pose, where radians under a degree header "
                    f"look the same: {cols[j]} {lo[j]:.3g}..{hi[j]:.3g}); make sure they are "
                    "degrees")
    else:
        j = int(np.argmax(absmax))
        if absmax[j] > DEGREES_MIN:
            peak = lo[j] if -lo[j] > hi[j] else hi[j]
            raise DataFileError(
                f"{st.where}: inDegrees=no but {cols[j]} reaches {peak:.4g}, "
                f"beyond +-{DEGREES_MIN:.2f} rad (a full turn): these look like degrees; set "
                f"inDegrees=yes {_header(st)}, or pass --no-unit-check if they really are "
                "radians")
    check_knee_sign(st)
    return None


KNEE_SIGN_DEG = 10.0
"""A knee hyperextended beyond this [deg] in most of a trial's samples has the other sign
convention (flexion positive in ``knee_angle_r``, or negative in limb's ``knee_flexion``)."""


def check_knee_sign(st: Storage) -> None:
    """Refuse a coordinates table whose knee angle has the other sign convention: OpenSim's
    ``knee_angle_r``/``_l`` above +:data:`KNEE_SIGN_DEG` (limb's ``knee_flexion`` below minus
    it), i.e. hyperextended, in more than half of the finite samples (part of
    :func:`check_angle_units`; ``--no-unit-check`` skips it).

    Raises
    ------
    DataFileError : naming the column, the share, its peak and the fix.
    """
    scale = 1.0 if st.in_degrees else 180.0 / math.pi
    for col, sign, other in (("knee_angle_r", 1.0, "negative"), ("knee_angle_l", 1.0, "negative"),
                             ("knee_flexion", -1.0, "positive")):
        if col not in st.labels:
            continue
        x = st.column(col) * scale * sign
        x = x[np.isfinite(x)]
        if x.size and np.mean(x > KNEE_SIGN_DEG) > 0.5:
            raise DataFileError(
                f"{st.where}: {col} is hyperextended beyond {KNEE_SIGN_DEG:g} deg in "
                f"{100 * np.mean(x > KNEE_SIGN_DEG):.0f} % of the samples (peak "
                f"{sign * x.max():+.3g} deg): {col} is {other} in flexion (OpenSim's sign); "
                "negate the column, or pass --no-unit-check if the knee really is "
                "hyperextended")


def coordinates_from_storage(
    st: Storage, *, missing: Literal["zero", "error"] = "error"
) -> NDArray[np.float64]:
    """The (n, 6) coordinates [rad] in limb's order and signs from a storage table.

    Each coordinate is taken from its OpenSim column (``knee_angle_r``, ...; sign applied) or
    from a column with limb's name (``knee_flexion``, ...; limb's sign already). Values are
    converted from degrees when ``st.in_degrees``. NaN entries stay NaN.

    ``missing="error"`` raises :class:`DataFileError` listing the expected and the present
    columns; ``missing="zero"`` fills absent coordinates with 0. A file holding both names of
    one coordinate is refused (ambiguous).
    """
    if missing not in ("zero", "error"):
        raise InputError(f"missing='{missing}' is not allowed; valid values are: zero, error")
    scale = math.pi / 180.0 if st.in_degrees else 1.0
    q = np.zeros((st.n_rows, len(COORDINATES)), dtype=np.float64)
    absent: list[str] = []
    for j, name in enumerate(COORDINATES):
        os_name, sign = OPENSIM_COORDINATES[name]
        has_os, has_limb = st.has(os_name), st.has(name)
        if has_os and has_limb:
            raise DataFileError(
                f"{st.where}: has both '{os_name}' (OpenSim) and '{name}' (limb) columns for "
                f"coordinate {name}; keep one"
            )
        if has_os:
            q[:, j] = sign * scale * st.column(os_name)
        elif has_limb:
            q[:, j] = scale * st.column(name)
        else:
            absent.append(name)
    if absent and missing == "error":
        expected = ", ".join(f"{OPENSIM_COORDINATES[n][0]} (or {n})" for n in COORDINATES)
        lacking = ", ".join(f"{OPENSIM_COORDINATES[n][0]} (or {n})" for n in absent)
        raise DataFileError(
            f"{st.where}: missing coordinate columns: {lacking}; expected: {expected}; "
            f"the file has: {', '.join(st.labels) if st.labels else 'no data columns'}"
        )
    return q


def coordinates_to_opensim(q: ArrayLike) -> tuple[tuple[str, ...], NDArray[np.float64]]:
    """OpenSim gait2392 labels and values [deg] for limb coordinates ``q`` [rad].

    ``q`` is (6,) or (n, 6) in limb's order; returns ``(labels, data_deg)`` with ``data_deg``
    of shape (n, 6) (n = 1 for a single vector), ``data_deg = s * q * 180/pi``.
    """
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] != len(COORDINATES):
        raise InputError(
            f"coordinates must have shape (6,) or (n, 6) in the order {', '.join(COORDINATES)}; "
            f"got shape {np.shape(q)}"
        )
    labels = tuple(OPENSIM_COORDINATES[n][0] for n in COORDINATES)
    signs = np.array([OPENSIM_COORDINATES[n][1] for n in COORDINATES])
    return labels, arr * signs * (180.0 / math.pi)


def write_coordinates_mot(
    path: str | os.PathLike[str],
    time: ArrayLike,
    q: ArrayLike,
    *,
    name: str = "Coordinates",
    comments: list[str] | tuple[str, ...] = (),
) -> None:
    """Write limb coordinates ``q`` (n, 6) [rad] at ``time`` (n,) [s] as an OpenSim ``.mot``
    (``inDegrees=yes``, gait2392 names and signs), atomically."""
    labels, deg = coordinates_to_opensim(q)
    write_storage(path, labels, time, deg, name=name, in_degrees=True, comments=list(comments))
