"""The bands a coefficient table covers: boxes of the coordinates as functions of knee flexion.

A *band* gives, for each knee flexion ``theta`` [rad] in its ``knee_range``, a box
``lo(theta) <= q <= hi(theta)`` of every coordinate (the knee entries are ``theta`` itself):
:meth:`Band.boxes` returns them as an (N, 2, n) array [rad]. Three kinds:

:class:`~offline_tables.fdof.FunctionalDOF`
    the paper's band, ``mu(theta) +- w`` around the fitted mean functions (a squat, a leg press:
    one coordinated motion); :func:`~offline_tables.fdof.generic_squat` is the built-in one.
:class:`EnvelopeBand`
    a per-knee envelope, linear between knee knots ``theta_k``: ``lo_k``, ``hi_k`` are the
    smallest and largest value of each coordinate over the calibration samples whose knee
    flexion lies within ``window`` of ``theta_k``, widened by ``margin`` on both sides
    (:func:`fit_envelope`, :func:`envelope_from_trials`). Made for motions that are loops in
    the coordinates (gait: at the same knee angle the hip is flexed in swing and extended in
    stance), where a mean curve with a narrow band would miss most samples.
:class:`BandUnion`
    the union of member bands (``limb tables build --calibration a.mot --calibration b.mot``,
    the default table's squat and gait bands). The table covers every member.

:func:`generic_gait` is the built-in gait envelope (see :data:`GENERIC_GAIT`) and
:func:`default_band` the default table's band, the generic squat band united with it.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.conventions import COORDINATES, MAIN_COORDINATE, OPENSIM_COORDINATES
from limb.errors import DataFileError, InputError, UnknownNameError

__all__ = [
    "ENVELOPE_FORMAT_VERSION",
    "GENERIC_GAIT",
    "Band",
    "BandUnion",
    "EnvelopeBand",
    "band_from_dict",
    "band_members",
    "default_band",
    "envelope_from_trials",
    "fit_envelope",
    "generic_gait",
    "read_trial_coordinates",
]

FloatArray = NDArray[np.float64]
ENVELOPE_FORMAT_VERSION = 1

# The built-in gait envelope, from `python tools/make_gait_band.py` (knee knots every 5 deg,
# window 5 deg, margin 5 deg): the bundled level-walking trials OpenSim subject01 walk1
# (tests/fixtures/subject01/subject01_walk1_ik.mot, 211 samples) and CEINMS-RT subject 06
# walk36 at 19-39 s (limb/data/ceinmsrt_subj06/walk36_knee/ik.sto, 2001 samples). These are
# the trials the default table's gait coverage is then measured on: they shaped the band
# (README "Measured" gives the held-out strides' numbers). Per knee knot [deg]: (lo, hi) of
# hip_flexion, hip_adduction, hip_rotation, ankle_dorsiflexion, subtalar_inversion.
GENERIC_GAIT: dict[str, Any] = {
    "knee_deg": [-6.01, 0, 5, 10, 15, 20, 25, 30, 35, 40, 45, 50, 55, 60, 65, 70, 75.33],
    "lo_deg": [
        [-20.5, -10.6, -15.4, -3.4, -7.3],
        [-26.4, -10.6, -15.4, -4.7, -8.1],
        [-27.4, -10.3, -16.8, -9.7, -10.4],
        [-27.4, -9.9, -17.7, -9.7, -11.3],
        [-27.1, -10.0, -18.6, -9.1, -11.3],
        [-26.6, -10.3, -19.7, -6.2, -10.5],
        [-26.1, -10.7, -19.7, -6.1, -10.0],
        [-24.2, -10.7, -19.7, -8.6, -10.3],
        [-22.1, -10.7, -19.3, -10.0, -11.2],
        [-21.1, -10.7, -19.3, -13.1, -12.7],
        [-18.9, -11.0, -18.4, -15.0, -13.1],
        [-16.3, -12.0, -17.1, -18.1, -13.3],
        [-13.3, -12.8, -16.6, -19.2, -13.3],
        [-10.7, -13.4, -16.5, -19.2, -14.3],
        [-8.1, -13.7, -16.1, -17.8, -15.0],
        [-3.7, -13.7, -15.5, -12.9, -15.0],
        [-3.7, -13.7, -15.2, -12.9, -15.0],
    ],
    "hi_deg": [
        [29.6, 13.6, 4.0, 13.4, 10.1],
        [30.0, 14.0, 8.0, 20.3, 10.1],
        [30.2, 16.6, 8.3, 22.8, 10.9],
        [30.7, 16.6, 8.7, 23.0, 12.0],
        [31.0, 16.2, 8.9, 23.0, 12.3],
        [31.1, 16.2, 8.9, 22.7, 12.5],
        [31.2, 15.6, 8.6, 20.3, 12.5],
        [31.2, 8.9, 7.2, 18.4, 12.0],
        [31.1, 5.9, 6.0, 15.5, 12.0],
        [30.5, 5.9, 6.0, 12.7, 11.5],
        [30.2, 4.8, 4.5, 12.8, 11.2],
        [29.1, 3.3, 3.1, 13.1, 10.1],
        [28.4, 2.7, 1.5, 13.1, 10.1],
        [27.0, 2.5, 0.4, 13.0, 10.1],
        [25.8, 2.1, 0.5, 12.7, 10.1],
        [23.1, 1.6, 0.5, 11.4, 10.1],
        [23.1, 1.6, 0.5, 11.4, 10.1],
    ],
    "settings": {"step_deg": 5, "window_deg": 5, "margin_deg": 5, "knee_margin_deg": 5,
                 "trials": ["tests/fixtures/subject01/subject01_walk1_ik.mot",
                            "limb/data/ceinmsrt_subj06/walk36_knee/ik.sto"],
                 "tool": "tools/make_gait_band.py"},
}
_GAIT_COORDS = ("hip_flexion", "hip_adduction", "hip_rotation", "ankle_dorsiflexion",
                "subtalar_inversion")


@runtime_checkable
class Band(Protocol):
    """What the table builder needs of a band (see the module docstring)."""

    @property
    def coordinates(self) -> tuple[str, ...]:
        """Coordinate names in the model's order (the knee among them)."""
        ...

    @property
    def knee_index(self) -> int:
        """Index of ``knee_flexion``."""
        ...

    @property
    def knee_range(self) -> tuple[float, float]:
        """``(lo, hi)`` [rad], the knee span the band covers."""
        ...

    @property
    def source(self) -> str:
        """Where the band comes from."""
        ...

    def boxes(self, theta: ArrayLike) -> FloatArray:
        """(N, 2, n) ``[lo; hi]`` [rad] at the knee angles ``theta`` (N,) [rad] (in range)."""
        ...

    def kinks(self) -> tuple[float, ...]:
        """Knee angles [rad] where the boxes are not smooth (the builder samples them)."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """JSON data."""
        ...

    def summary(self) -> str:
        """A few human-readable lines."""
        ...


def _knee_index(coordinates: Sequence[str]) -> int:
    if MAIN_COORDINATE not in coordinates:
        raise UnknownNameError("coordinate", MAIN_COORDINATE, tuple(coordinates))
    return list(coordinates).index(MAIN_COORDINATE)


@dataclass(frozen=True, eq=False)
class EnvelopeBand:
    """A per-knee envelope: ``lo``/``hi`` (M, n) [rad] at the knee knots ``theta`` (M,) [rad],
    linear in between (the knee columns are ignored: the knee entry of a box is ``theta``).

    Attributes
    ----------
    coordinates : coordinate names in the model's order (the knee among them).
    knee_index : index of ``knee_flexion``.
    theta : (M,) increasing knee knots [rad]; ``knee_range`` is ``(theta[0], theta[-1])``.
    lo, hi : (M, n) the envelope [rad], ``lo <= hi``.
    source : where it comes from (file names, ``"generic-gait"``).
    settings : how it was made (window, margin, ... ; JSON data).
    """

    coordinates: tuple[str, ...]
    knee_index: int
    theta: FloatArray
    lo: FloatArray
    hi: FloatArray
    source: str
    settings: dict[str, Any]

    def __post_init__(self) -> None:
        n = len(self.coordinates)
        th = np.array(self.theta, dtype=float).reshape(-1)
        lo = np.array(self.lo, dtype=float)
        hi = np.array(self.hi, dtype=float)
        if th.size < 2 or np.any(~np.isfinite(th)) or np.any(np.diff(th) <= 0):
            raise InputError(f"envelope knee knots must be >= 2 increasing finite values "
                             f"[rad], got {th.tolist()}")
        if lo.shape != (th.size, n) or hi.shape != (th.size, n):
            raise InputError(f"envelope lo/hi must have shape ({th.size}, {n}), got "
                             f"{lo.shape} and {hi.shape}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
            raise InputError("envelope lo/hi must be finite with lo <= hi [rad]")
        for a in (th, lo, hi):
            a.setflags(write=False)
        object.__setattr__(self, "coordinates", tuple(self.coordinates))
        object.__setattr__(self, "theta", th)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def n(self) -> int:
        """Number of coordinates."""
        return len(self.coordinates)

    @property
    def knee_range(self) -> tuple[float, float]:
        """``(theta[0], theta[-1])`` [rad]."""
        return float(self.theta[0]), float(self.theta[-1])

    def boxes(self, theta: ArrayLike) -> FloatArray:
        """(N, 2, n) the envelope at ``theta`` (N,) [rad], linear between the knots (clamped
        outside the knee range); the knee entries are ``theta``."""
        th = np.atleast_1d(np.asarray(theta, dtype=float))
        out = np.empty((th.size, 2, self.n))
        for j in range(self.n):
            out[:, 0, j] = np.interp(th, self.theta, self.lo[:, j])
            out[:, 1, j] = np.interp(th, self.theta, self.hi[:, j])
        out[:, 0, self.knee_index] = th
        out[:, 1, self.knee_index] = th
        return out

    def kinks(self) -> tuple[float, ...]:
        """The knee knots (the envelope is linear in between)."""
        return tuple(float(x) for x in self.theta)

    def contains(self, q: ArrayLike) -> NDArray[np.bool_]:
        """(N,) whether each row of ``q`` (N, n) [rad] lies in the envelope."""
        qa = np.atleast_2d(np.asarray(q, dtype=float))
        th = qa[:, self.knee_index]
        with np.errstate(invalid="ignore"):
            ok = (th >= self.theta[0]) & (th <= self.theta[-1])
            b = self.boxes(np.where(ok, th, self.theta[0]))
            ok &= np.all((qa >= b[:, 0]) & (qa <= b[:, 1]), axis=1)
        return ok

    def to_dict(self) -> dict[str, Any]:
        """JSON data."""
        return {
            "format": "limb-envelope-band",
            "format_version": ENVELOPE_FORMAT_VERSION,
            "coordinates": list(self.coordinates),
            "main": MAIN_COORDINATE,
            "knee_range": list(self.knee_range),
            "theta": [float(x) for x in self.theta],
            "lo": [[float(v) for v in row] for row in self.lo],
            "hi": [[float(v) for v in row] for row in self.hi],
            "source": self.source,
            "settings": dict(self.settings),
            "units": {"angle": "rad"},
        }

    def summary(self) -> str:
        """One line per coordinate: the envelope's range and its mean width [deg]."""
        lo_k, hi_k = (math.degrees(v) for v in self.knee_range)
        lines = [f"envelope from {self.source}, knee [{lo_k:.1f}, {hi_k:.1f}] deg, "
                 f"{self.theta.size} knots, settings {self.settings}"]
        for j, c in enumerate(self.coordinates):
            if j == self.knee_index:
                continue
            lines.append(
                f"  {c:20s} [{math.degrees(self.lo[:, j].min()):7.2f}, "
                f"{math.degrees(self.hi[:, j].max()):7.2f}] deg, mean width "
                f"{math.degrees(float(np.mean(self.hi[:, j] - self.lo[:, j]))):6.2f} deg")
        return "\n".join(lines)


@dataclass(frozen=True, eq=False)
class BandUnion:
    """The union of ``members`` (bands over the same coordinates).

    The table built over a union covers every member; its node box is the hull of the
    members' boxes (:mod:`offline_tables.table`).

    Attributes
    ----------
    members : the member bands (:class:`Band`: a
        :class:`~offline_tables.fdof.FunctionalDOF`, an :class:`EnvelopeBand`, ...), at least
        one, all over the same coordinates in the same order; a member that is itself a
        :class:`BandUnion` is replaced by its members (the union is flat).

    Raises
    ------
    InputError : no member, or a member over other coordinates (or another order) than the
        first one's.
    """

    members: tuple[Band, ...]

    def __post_init__(self) -> None:
        ms = tuple(self.members)
        if not ms:
            raise InputError("a band union needs at least one member band")
        flat: list[Band] = []
        for b in ms:
            flat.extend(b.members if isinstance(b, BandUnion) else (b,))
        c0 = tuple(flat[0].coordinates)
        for b in flat[1:]:
            if tuple(b.coordinates) != c0:
                raise InputError(
                    f"band {b.source!r} has coordinates ({', '.join(b.coordinates)}), the "
                    f"union's first band ({', '.join(c0)}); give every band the same ones")
        object.__setattr__(self, "members", tuple(flat))

    @property
    def coordinates(self) -> tuple[str, ...]:
        """The members' coordinates."""
        return tuple(self.members[0].coordinates)

    @property
    def knee_index(self) -> int:
        """Index of ``knee_flexion``."""
        return self.members[0].knee_index

    @property
    def knee_range(self) -> tuple[float, float]:
        """The hull of the members' knee ranges [rad]."""
        return (min(b.knee_range[0] for b in self.members),
                max(b.knee_range[1] for b in self.members))

    @property
    def source(self) -> str:
        """The members' sources joined by ``" + "``."""
        return " + ".join(b.source for b in self.members)

    def to_dict(self) -> dict[str, Any]:
        """JSON data (read back by :func:`band_from_dict`).

        Returns
        -------
        dict : ``format="limb-band-union"``, ``format_version=1``, ``members`` (each member's
            ``to_dict()``) and ``source`` (:attr:`source`).
        """
        return {"format": "limb-band-union", "format_version": 1,
                "members": [b.to_dict() for b in self.members], "source": self.source}

    def summary(self) -> str:
        """The members' summaries.

        Returns
        -------
        str : each member's ``summary()``, in member order, joined by newlines.
        """
        return "\n".join(b.summary() for b in self.members)


def band_members(band: Band | BandUnion) -> tuple[Band, ...]:
    """The member bands of ``band`` (itself when it is not a union)."""
    return band.members if isinstance(band, BandUnion) else (band,)


def band_from_dict(d: Mapping[str, Any]) -> Band | BandUnion:
    """Inverse of ``to_dict`` for the three kinds; raises :class:`InputError` when malformed."""
    from offline_tables.fdof import FunctionalDOF

    fmt = d.get("format")
    if fmt == "limb-fdof":
        return FunctionalDOF.from_dict(d)
    if fmt == "limb-band-union":
        return BandUnion(tuple(band_from_dict(m) for m in d.get("members", [])))  # type: ignore[misc]
    if fmt == "limb-envelope-band" and d.get("format_version") == ENVELOPE_FORMAT_VERSION:
        try:
            coords = tuple(str(c) for c in d["coordinates"])
            return EnvelopeBand(coords, _knee_index(coords), np.array(d["theta"], float),
                                np.array(d["lo"], float), np.array(d["hi"], float),
                                str(d["source"]), dict(d["settings"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"malformed limb-envelope-band dict: {exc!r}") from None
    raise InputError(f"not a band dict (format={fmt!r}, format_version="
                     f"{d.get('format_version')!r}); valid formats: limb-fdof, "
                     "limb-envelope-band, limb-band-union")


def fit_envelope(
    trials: Sequence[ArrayLike],
    coordinates: Sequence[str] = COORDINATES,
    *,
    step: float = math.radians(5.0),
    window: float = math.radians(5.0),
    margin: float = math.radians(5.0),
    knee_margin: float = math.radians(5.0),
    source: str = "calibration",
) -> EnvelopeBand:
    """The envelope of the samples of ``trials`` (each (N, n) [rad], columns in
    ``coordinates`` order; rows with a non-finite entry are dropped).

    Knee knots at the smallest knee angle minus ``knee_margin``, the largest plus
    ``knee_margin`` and the multiples of ``step`` [rad] in between (at least ``step / 2`` from
    the ends); at knot ``theta_k`` each coordinate's ``lo_k``/``hi_k`` is the
    smallest/largest value over the samples with ``|theta - theta_k| <= window`` (the knot
    clamped into the samples' knee range first, so the knee margin repeats the end boxes),
    then widened by ``margin`` [rad]. With ``window >= step`` and ``knee_margin >= step / 2``
    (the defaults) every sample is inside the boxes of the two knots around it, hence inside
    the linear envelope (with a smaller ``knee_margin`` the first or last inner knot can lie up
    to ``1.5 step`` from the samples' end, and a sample near that end outside the envelope
    when ``margin`` does not cover it). Knots without samples in their window (a gap in the
    trials' knee angles) take the hull of the nearest knots with samples on both sides.

    Parameters
    ----------
    trials : the calibration trials, each (N, n) coordinates [rad] in ``coordinates`` order.
    coordinates : limb coordinate names, ``knee_flexion`` among them (e.g. a model's
        ``coordinates`` with locks).
    step : knot spacing in knee flexion [rad] (> 0).
    window : half-width [rad] of the knee interval whose samples make a knot's box (>= 0).
    margin : widening [rad] of every box on both sides (>= 0).
    knee_margin : extension [rad] of the knee span beyond the samples' on both sides (>= 0).
    source : where the trials come from (stored in the band and its messages).

    Returns
    -------
    :class:`EnvelopeBand` : knots ``theta`` (M,) [rad], ``lo``/``hi`` (M, n) [rad] (the
        knee columns are the knots), ``settings`` with the four settings [rad] and the
        numbers of valid samples and trials.

    Raises
    ------
    UnknownNameError : ``knee_flexion`` is not among ``coordinates``.
    InputError : a setting out of range, a trial not of shape (N, n), or fewer than 2 valid
        samples or a knee span under 5 deg over all trials.
    """
    coords = tuple(coordinates)
    kn = _knee_index(coords)
    if not (step > 0 and window >= 0 and margin >= 0 and knee_margin >= 0):
        raise InputError(f"envelope settings step={step} (> 0), window={window}, margin="
                         f"{margin}, knee_margin={knee_margin} (>= 0) [rad] out of range")
    rows = []
    for q in trials:
        qa = np.asarray(q, dtype=float)
        if qa.ndim != 2 or qa.shape[1] != len(coords):
            raise InputError(f"calibration coordinates must have shape (N, {len(coords)}) for "
                             f"{', '.join(coords)}; got shape {qa.shape}")
        rows.append(qa[np.all(np.isfinite(qa), axis=1)])
    Q = np.concatenate(rows) if rows else np.zeros((0, len(coords)))
    th = Q[:, kn]
    if Q.shape[0] < 2 or float(np.ptp(th)) < math.radians(5.0):
        raise InputError(
            f"calibration trials '{source}' have {Q.shape[0]} valid samples spanning "
            f"{math.degrees(float(np.ptp(th)) if th.size else 0.0):.2f} deg of knee flexion; "
            "the envelope needs at least 2 samples over at least 5 deg")
    t0, t1 = float(th.min()), float(th.max())
    a, b = t0 - knee_margin, t1 + knee_margin
    inner = step * np.arange(math.ceil((a + 0.5 * step) / step - 1e-9),
                             math.floor((b - 0.5 * step) / step + 1e-9) + 1, dtype=float)
    knots = np.concatenate([[a], inner[(inner > a) & (inner < b)], [b]])
    n = len(coords)
    lo = np.full((knots.size, n), np.nan)
    hi = np.full((knots.size, n), np.nan)
    for k, x in enumerate(knots):
        xc = min(max(x, t0), t1)
        sel = np.abs(th - xc) <= window + 1e-12
        if np.any(sel):
            lo[k], hi[k] = Q[sel].min(axis=0), Q[sel].max(axis=0)
    have = np.flatnonzero(np.isfinite(lo[:, 0]))
    for gap in np.flatnonzero(~np.isfinite(lo[:, 0])).tolist():
        left, right = have[have < gap], have[have > gap]
        nb = [int(left[-1])] if left.size else []
        nb += [int(right[0])] if right.size else []
        lo[gap], hi[gap] = lo[nb].min(axis=0), hi[nb].max(axis=0)
    lo -= margin
    hi += margin
    lo[:, kn] = knots
    hi[:, kn] = knots
    settings = {"step": step, "window": window, "margin": margin, "knee_margin": knee_margin,
                "samples": int(Q.shape[0]), "trials": len(rows)}
    return EnvelopeBand(coords, kn, knots, lo, hi, source, settings)


def read_trial_coordinates(path: str | os.PathLike[str],
                           coordinates: Sequence[str] = COORDINATES) -> FloatArray:
    """A calibration trial's coordinates (N, n) [rad] in ``coordinates`` order (OpenSim IK
    ``.mot``/``.sto`` or ``.csv``, OpenSim or limb column names). Coordinates absent from
    ``coordinates`` (e.g. a locked subtalar) need not be in the file; raises
    :class:`DataFileError` naming the missing columns."""
    from limb.io.coordinates import coordinates_from_storage
    from limb.io.storage import read_table

    st = read_table(path)
    absent = [c for c in coordinates if not (st.has(OPENSIM_COORDINATES[c][0]) or st.has(c))]
    if absent:
        lacking = ", ".join(f"{OPENSIM_COORDINATES[c][0]} (or {c})" for c in absent)
        raise DataFileError(
            f"{st.where}: calibration trial lacks coordinate columns: {lacking}; the file has: "
            f"{', '.join(st.labels) if st.labels else 'no data columns'}"
        )
    q6 = coordinates_from_storage(st, missing="zero")
    return q6[:, [COORDINATES.index(c) for c in coordinates]]


def envelope_from_trials(paths: Sequence[str | os.PathLike[str]],
                         coordinates: Sequence[str] = COORDINATES, **kwargs: Any
                         ) -> EnvelopeBand:
    """:func:`fit_envelope` of the trials in ``paths`` (see :func:`read_trial_coordinates`).

    Parameters
    ----------
    paths : the calibration trials: OpenSim IK ``.mot``/``.sto`` or ``.csv`` files (OpenSim or
        limb column names, angles as the file's header states them).
    coordinates : limb coordinate names, ``knee_flexion`` among them; a coordinate not in it
        (e.g. a locked subtalar) need not be in the files.
    **kwargs : :func:`fit_envelope`'s ``step``, ``window``, ``margin``, ``knee_margin`` [rad]
        and ``source`` (default: the files' names joined by ``" + "``).

    Returns
    -------
    :class:`EnvelopeBand` : the envelope of every valid sample of the trials together.

    Raises
    ------
    DataFileError : a file is malformed or lacks a coordinate column.
    UnknownNameError, InputError : as :func:`fit_envelope`.
    """
    kwargs.setdefault("source", " + ".join(Path(p).name for p in paths))
    return fit_envelope([read_trial_coordinates(p, coordinates) for p in paths], coordinates,
                        **kwargs)


def generic_gait(coordinates: Sequence[str] = COORDINATES) -> EnvelopeBand:
    """The built-in level-walking envelope (:data:`GENERIC_GAIT`) over ``coordinates`` (a
    locked coordinate is dropped).

    Parameters
    ----------
    coordinates : limb coordinate names, ``knee_flexion`` among them (e.g. a model's
        ``coordinates`` with locks).

    Returns
    -------
    :class:`EnvelopeBand` : knee knots [-6.01, 75.33] deg (every 5 deg in between), the
        tabulated ``lo``/``hi`` [rad] of the other coordinates, ``source="generic-gait"``.

    Raises
    ------
    UnknownNameError : a name that is not a limb coordinate, or no ``knee_flexion``.
    """
    coords = tuple(coordinates)
    for c in coords:
        if c not in COORDINATES:
            raise UnknownNameError("coordinate", c, COORDINATES)
    kn = _knee_index(coords)
    th = np.radians(np.array(GENERIC_GAIT["knee_deg"], dtype=float))
    lo6 = np.radians(np.array(GENERIC_GAIT["lo_deg"], dtype=float))
    hi6 = np.radians(np.array(GENERIC_GAIT["hi_deg"], dtype=float))
    lo = np.zeros((th.size, len(coords)))
    hi = np.zeros((th.size, len(coords)))
    for j, c in enumerate(coords):
        if j == kn:
            lo[:, j] = hi[:, j] = th
            continue
        g = _GAIT_COORDS.index(c)
        lo[:, j], hi[:, j] = lo6[:, g], hi6[:, g]
    return EnvelopeBand(coords, kn, th, lo, hi, "generic-gait", dict(GENERIC_GAIT["settings"]))


def default_band(coordinates: Sequence[str] = COORDINATES) -> BandUnion:
    """The default table's band: the generic slow squat united with the generic gait
    envelope.

    Parameters
    ----------
    coordinates : limb coordinate names, ``knee_flexion`` among them (e.g. a model's
        ``coordinates`` with locks).

    Returns
    -------
    :class:`BandUnion` : members :func:`~offline_tables.fdof.generic_squat` (knee
        [-10, 120] deg) and :func:`generic_gait` (knee [-6.01, 75.33] deg), in that order.

    Raises
    ------
    UnknownNameError : a name that is not a limb coordinate, or no ``knee_flexion``.
    """
    from offline_tables.fdof import generic_squat

    return BandUnion((generic_squat(coordinates), generic_gait(coordinates)))
