"""The functional degree of freedom (fDOF): each coordinate as a smooth function of knee flexion.

Farhat et al. 2022 (sec. 2.2, item 4) reduce the workspace of a repetitive exercise to the range
of the main variable (knee flexion ``theta`` [rad]) plus a narrow band of the other coordinates
around their mean functions ``mu_j(theta)``, fitted from a calibration trial.

Form of the fit
    A natural cubic regression spline in ``theta`` with ``K`` knots (default 5) at the quantiles
    of the trial's knee angles (Hastie, Tibshirani & Friedman, *ESL* 2nd ed., eqs. 5.4-5.5)::

        mu_j(theta) = sum_k beta_jk N_k(theta),
        N_1 = 1,  N_2 = theta,  N_{k+2} = d_k(theta) - d_{K-1}(theta),  k = 1..K-2,
        d_k(theta) = ((theta - xi_k)_+^3 - (theta - xi_K)_+^3) / (xi_K - xi_k)

    fitted by linear least squares. Why: it is as smooth as a cubic (C2), has only ``K``
    parameters per coordinate (no over-fitting of the up/down hysteresis of a squat), and is
    *linear* beyond the boundary knots, so the table's knee margin beyond the trial's range
    extrapolates gently, where a global polynomial would swing. ``K = 2`` gives a straight line.

Coefficient of determination (per coordinate, over the trial's valid samples)::

    R^2_j = 1 - sum_t (q_jt - mu_j(theta_t))^2 / sum_t (q_jt - mean_t q_jt)^2

(undefined, stored as NaN, when the coordinate does not move: total sum of squares below
``(1e-6 rad)^2`` per sample).

Band half-width (per coordinate, ``rule="sd"``, the default)::

    w_j = clip(k * s_j, floor, ceiling),   s_j = sqrt(sum_t r_jt^2 / (N - K))

with residuals ``r_jt = q_jt - mu_j(theta_t)``; ``rule="quantile"`` uses ``k * Q_p(|r_j|)``
instead of ``k * s_j``. Defaults ``k = 3``, ``floor = 1 deg``, ``ceiling = 5 deg``: the
ceiling is where the second-order table still meets its 0.1 mm moment-arm target (see
:mod:`offline_tables.table`); samples outside the band fall back to direct computation.

Generic band (:func:`generic_squat`, no calibration trial): a slow squat with the pelvis near
upright, knee ``theta`` in ``[-10, 120] deg``::

    hip_flexion        =  0.84 theta    w = 6 deg
    ankle_dorsiflexion =  0.34 theta    w = 5 deg
    hip_adduction      = -0.02 theta    w = 4 deg
    hip_rotation       =  0.05 theta    w = 4 deg
    subtalar_inversion =  0             w = 4 deg

(with an upright pelvis, knee flexion = hip flexion + ankle dorsiflexion; 0.84 + 0.34 > 1
leaves room for the forward trunk lean that adds hip flexion). These are the bundled synthetic
squat's synergies (:mod:`limb.squat`) linearised: 97 % of its samples lie in the band.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.conventions import COORDINATES, MAIN_COORDINATE, OPENSIM_COORDINATES
from limb.errors import DataFileError, InputError, UnknownNameError

__all__ = [
    "FDOF_FORMAT_VERSION",
    "FunctionalDOF",
    "fdof_from_trial",
    "fit_fdof",
    "generic_squat",
    "natural_spline_basis",
]

FloatArray = NDArray[np.float64]
FDOF_FORMAT_VERSION = 1

GENERIC_KNEE_RANGE_DEG = (-10.0, 120.0)
# the slow-squat coordination of the bundled synthetic squat (limb.squat), linearised: 97 % of
# its samples (three loads, with their drift and noise) lie inside these half-widths
GENERIC_SLOPES: dict[str, float] = {"hip_flexion": 0.84, "hip_adduction": -0.02,
                                    "hip_rotation": 0.05, "ankle_dorsiflexion": 0.34}
GENERIC_WIDTHS_DEG: dict[str, float] = {
    "hip_flexion": 6.0,
    "hip_adduction": 4.0,
    "hip_rotation": 4.0,
    "ankle_dorsiflexion": 5.0,
    "subtalar_inversion": 4.0,
}
_SST_MIN = 1e-12  # (1e-6 rad)^2 per sample


def natural_spline_basis(
    theta: ArrayLike, knots: Sequence[float], derivative: int = 0
) -> FloatArray:
    """Natural cubic spline basis ``N_k(theta)`` (N, K) or its first derivative (ESL eq. 5.4-5.5).

    ``knots`` increasing ``xi_1 < ... < xi_K`` [rad]; ``K = 2`` gives ``(1, theta)``.
    """
    x = np.atleast_1d(np.asarray(theta, dtype=float))
    xi = np.asarray(knots, dtype=float)
    kk = xi.size
    if kk < 2 or np.any(np.diff(xi) <= 0):
        raise InputError(f"spline knots must be >= 2 increasing values, got {xi.tolist()}")
    out = np.empty((x.size, kk))
    if derivative == 0:
        out[:, 0] = 1.0
        out[:, 1] = x
    elif derivative == 1:
        out[:, 0] = 0.0
        out[:, 1] = 1.0
    else:
        raise InputError(f"derivative={derivative} is not allowed; valid values are: 0, 1")

    def d(k: int) -> FloatArray:
        a = np.maximum(x - xi[k], 0.0)
        b = np.maximum(x - xi[-1], 0.0)
        if derivative == 0:
            return (a**3 - b**3) / (xi[-1] - xi[k])
        return 3.0 * (a**2 - b**2) / (xi[-1] - xi[k])

    if kk > 2:
        d_last = d(kk - 2)
        for k in range(kk - 2):
            out[:, k + 2] = d(k) - d_last
    return out


@dataclass(frozen=True, eq=False)
class FunctionalDOF:
    """Mean functions ``mu_j(theta)`` of knee flexion ``theta`` and the band around them.

    Attributes
    ----------
    coordinates : coordinate names, in the model's order (the knee among them).
    knee_index : index of ``knee_flexion`` in ``coordinates``.
    knee_range : ``(lo, hi)`` [rad], the knee span the band covers.
    knots : natural-spline knots in knee flexion [rad] (shared by every coordinate).
    coef : (n, K) spline coefficients; the knee row is ``(0, 1, 0, ...)`` (``mu = theta``).
    half_width : (n,) band half-widths ``w_j`` [rad]; 0 for the knee (its span is
        ``knee_range``).
    r2 : (n,) coefficient of determination of each fit (NaN: knee, no trial, or still coordinate).
    residual_sd : (n,) residual standard deviation ``s_j`` [rad] (NaN without a trial).
    source : ``"generic-squat"`` or the calibration file name.
    n_samples : valid samples used in the fit (0 for the generic band).
    settings : the band rule and fit settings (JSON data).
    """

    coordinates: tuple[str, ...]
    knee_index: int
    knee_range: tuple[float, float]
    knots: tuple[float, ...]
    coef: FloatArray
    half_width: FloatArray
    r2: FloatArray
    residual_sd: FloatArray
    source: str
    n_samples: int
    settings: dict[str, Any]

    def __post_init__(self) -> None:
        n = len(self.coordinates)
        coef = np.array(self.coef, dtype=float)
        if coef.shape != (n, len(self.knots)):
            raise InputError(
                f"fDOF coef must have shape ({n}, {len(self.knots)}), got {coef.shape}"
            )
        for name in ("half_width", "r2", "residual_sd"):
            a = np.array(getattr(self, name), dtype=float).reshape(-1)
            if a.shape != (n,):
                raise InputError(f"fDOF {name} must have shape ({n},), got {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if np.any(~np.isfinite(self.half_width)) or np.any(self.half_width < 0):
            raise InputError(f"fDOF half_width must be finite and >= 0, got {self.half_width}")
        lo, hi = (float(v) for v in self.knee_range)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InputError(f"fDOF knee_range ({lo}, {hi}) must be finite with lo < hi [rad]")
        coef.setflags(write=False)
        object.__setattr__(self, "coef", coef)
        object.__setattr__(self, "coordinates", tuple(self.coordinates))
        object.__setattr__(self, "knots", tuple(float(k) for k in self.knots))
        object.__setattr__(self, "knee_range", (lo, hi))

    @property
    def n(self) -> int:
        """Number of coordinates."""
        return len(self.coordinates)

    def mean(self, theta: ArrayLike) -> FloatArray:
        """``mu(theta)`` [rad]: (n,) for a scalar ``theta``, (N, n) for an array (knee entry =
        ``theta``)."""
        out = natural_spline_basis(theta, self.knots) @ self.coef.T
        return out[0] if np.ndim(theta) == 0 else out

    def derivative(self, theta: ArrayLike) -> FloatArray:
        """``d mu / d theta`` [rad/rad]: (n,) or (N, n) as :meth:`mean` (knee entry = 1)."""
        out = natural_spline_basis(theta, self.knots, derivative=1) @ self.coef.T
        return out[0] if np.ndim(theta) == 0 else out

    def boxes(self, theta: ArrayLike) -> FloatArray:
        """(N, 2, n) the band's boxes ``mu(theta) -+ w`` [rad] at ``theta`` (N,) [rad] (the
        knee entries are ``theta``): the :class:`offline_tables.band.Band` protocol."""
        th = np.atleast_1d(np.asarray(theta, dtype=float))
        mu = natural_spline_basis(th, self.knots) @ self.coef.T
        mu[:, self.knee_index] = th
        out = np.stack([mu - self.half_width, mu + self.half_width], axis=1)
        return out

    def kinks(self) -> tuple[float, ...]:
        """None: the mean functions are C2 splines."""
        return ()

    def residuals(self, q: ArrayLike) -> FloatArray:
        """``q - mu(theta)`` (N, n) [rad] for coordinates ``q`` (N, n) in this order."""
        qa = np.asarray(q, dtype=float)
        return qa - self.mean(qa[:, self.knee_index])

    def to_dict(self) -> dict[str, Any]:
        """JSON data (NaN written as ``None``)."""

        def lst(a: FloatArray) -> list[float | None]:
            return [float(v) if math.isfinite(v) else None for v in a]

        return {
            "format": "limb-fdof",
            "format_version": FDOF_FORMAT_VERSION,
            "form": "natural cubic regression spline in knee_flexion",
            "coordinates": list(self.coordinates),
            "main": MAIN_COORDINATE,
            "knee_range": list(self.knee_range),
            "knots": list(self.knots),
            "coef": [[float(v) for v in row] for row in self.coef],
            "half_width": lst(self.half_width),
            "r2": lst(self.r2),
            "residual_sd": lst(self.residual_sd),
            "source": self.source,
            "n_samples": int(self.n_samples),
            "settings": dict(self.settings),
            "units": {"angle": "rad"},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FunctionalDOF:
        """Inverse of :meth:`to_dict`; raises :class:`InputError` on a malformed dict."""
        if d.get("format") != "limb-fdof" or d.get("format_version") != FDOF_FORMAT_VERSION:
            raise InputError(
                f"not a limb-fdof dict of format_version {FDOF_FORMAT_VERSION} "
                f"(format={d.get('format')!r}, format_version={d.get('format_version')!r})"
            )

        def arr(v: Sequence[float | None]) -> FloatArray:
            return np.array([math.nan if x is None else float(x) for x in v], dtype=float)

        try:
            coords = tuple(str(c) for c in d["coordinates"])
            return cls(
                coordinates=coords,
                knee_index=coords.index(MAIN_COORDINATE),
                knee_range=(float(d["knee_range"][0]), float(d["knee_range"][1])),
                knots=tuple(float(k) for k in d["knots"]),
                coef=np.array(d["coef"], dtype=float),
                half_width=arr(d["half_width"]),
                r2=arr(d["r2"]),
                residual_sd=arr(d["residual_sd"]),
                source=str(d["source"]),
                n_samples=int(d["n_samples"]),
                settings=dict(d["settings"]),
            )
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise InputError(f"malformed limb-fdof dict: {exc!r}") from None

    def with_half_width(self, half_width: Mapping[str, float]) -> FunctionalDOF:
        """A copy with some half-widths replaced (``{name: w [rad]}``)."""
        w = self.half_width.copy()
        for name, v in half_width.items():
            if name not in self.coordinates or name == MAIN_COORDINATE:
                valid = [c for c in self.coordinates if c != MAIN_COORDINATE]
                raise UnknownNameError("band coordinate", name, valid)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"half-width of {name} = {v} rad must be finite and >= 0")
            w[self.coordinates.index(name)] = v
        return FunctionalDOF(
            self.coordinates, self.knee_index, self.knee_range, self.knots, self.coef, w,
            self.r2, self.residual_sd, self.source, self.n_samples, dict(self.settings),
        )

    def summary(self) -> str:
        """One line per coordinate: R^2 [%], residual SD and half-width [deg]."""
        lines = [
            f"fDOF from {self.source} ({self.n_samples} samples), knee "
            f"[{math.degrees(self.knee_range[0]):.1f}, {math.degrees(self.knee_range[1]):.1f}] "
            f"deg, {len(self.knots)} knots"
        ]
        for j, c in enumerate(self.coordinates):
            if j == self.knee_index:
                continue
            r2 = "   n/a" if math.isnan(self.r2[j]) else f"{100 * self.r2[j]:6.2f}"
            sd = "  n/a" if math.isnan(self.residual_sd[j]) else (
                f"{math.degrees(self.residual_sd[j]):5.2f}")
            lines.append(
                f"  {c:20s} R2 {r2} %  residual SD {sd} deg  half-width "
                f"{math.degrees(self.half_width[j]):5.2f} deg"
            )
        return "\n".join(lines)


def _knee_index(coordinates: Sequence[str]) -> int:
    if MAIN_COORDINATE not in coordinates:
        raise UnknownNameError("coordinate", MAIN_COORDINATE, tuple(coordinates))
    return list(coordinates).index(MAIN_COORDINATE)


def generic_squat(coordinates: Sequence[str] = COORDINATES) -> FunctionalDOF:
    """The built-in slow-squat band (see the module docstring) over ``coordinates``.

    Parameters
    ----------
    coordinates : limb coordinate names, ``knee_flexion`` among them (e.g. a model's
        ``coordinates`` with locks).

    Returns
    -------
    :class:`FunctionalDOF` : knee span [-10, 120] deg, linear mean functions, no fit
        statistics (``source="generic-squat"``).

    Raises
    ------
    UnknownNameError : a name that is not a limb coordinate, or no ``knee_flexion``.
    """
    coords = tuple(coordinates)
    for c in coords:
        if c not in COORDINATES:
            raise UnknownNameError("coordinate", c, COORDINATES)
    k = _knee_index(coords)
    lo, hi = (math.radians(v) for v in GENERIC_KNEE_RANGE_DEG)
    coef = np.zeros((len(coords), 2))
    w = np.zeros(len(coords))
    for j, c in enumerate(coords):
        if j == k:
            coef[j, 1] = 1.0
            continue
        coef[j, 1] = GENERIC_SLOPES.get(c, 0.0)
        w[j] = math.radians(GENERIC_WIDTHS_DEG[c])
    nan = np.full(len(coords), math.nan)
    return FunctionalDOF(
        coords, k, (lo, hi), (lo, hi), coef, w, nan, nan.copy(), "generic-squat", 0,
        {"slopes": dict(GENERIC_SLOPES), "half_width_deg": dict(GENERIC_WIDTHS_DEG)},
    )


def fit_fdof(
    q: ArrayLike,
    coordinates: Sequence[str] = COORDINATES,
    *,
    knots: int = 5,
    rule: Literal["sd", "quantile"] = "sd",
    k: float = 3.0,
    quantile: float = 0.99,
    floor: float = math.radians(1.0),
    ceiling: float = math.radians(5.0),
    margin: float = math.radians(5.0),
    knee_range: tuple[float, float] | None = None,
    source: str = "calibration",
) -> FunctionalDOF:
    """Fit the fDOF to a calibration trial ``q`` (N, n) [rad], columns in ``coordinates`` order.

    Rows with a non-finite entry are dropped. ``knots``: number ``K`` of natural-spline knots,
    placed at the knee-angle quantiles ``0, 1/(K-1), ..., 1``. The band rule is
    ``w = clip(k * s, floor, ceiling)`` (``rule="sd"``) or ``clip(k * Q_quantile(|r|), floor,
    ceiling)`` (``rule="quantile"``) [rad]. ``knee_range`` defaults to the trial's knee span
    widened by ``margin`` [rad] on each side.

    Parameters
    ----------
    q : (N, n) the trial's coordinates [rad].
    coordinates : (n,) their names, ``knee_flexion`` among them.
    knots : number ``K >= 2`` of natural-spline knots.
    rule : ``"sd"`` or ``"quantile"``, the band rule.
    k : the band's multiple of ``s`` or of the quantile, > 0.
    quantile : the quantile of ``|r|`` for ``rule="quantile"``, in (0, 1].
    floor, ceiling : the half-widths' bounds [rad], ``0 <= floor <= ceiling``.
    margin : the knee span's widening on each side [rad], >= 0.
    knee_range : ``(lo, hi)`` the knee span [rad] (default: from the trial and ``margin``).
    source : the trial's name (recorded, used in messages).

    Returns
    -------
    :class:`FunctionalDOF` : with the fit's ``r2`` and ``residual_sd`` per coordinate.

    Raises
    ------
    UnknownNameError : no ``knee_flexion`` in ``coordinates``.
    InputError : ``q`` not (N, n), a setting out of range, fewer than ``K + 2`` valid rows
        or less than 5 deg of knee flexion, or knee quantiles that do not give ``K`` distinct
        knots.
    """
    coords = tuple(coordinates)
    kn = _knee_index(coords)
    qa = np.asarray(q, dtype=float)
    if qa.ndim != 2 or qa.shape[1] != len(coords):
        raise InputError(
            f"calibration coordinates must have shape (N, {len(coords)}) for "
            f"{', '.join(coords)}; got shape {qa.shape}"
        )
    if rule not in ("sd", "quantile"):
        raise InputError(f"band rule '{rule}' is not allowed; valid rules are: sd, quantile")
    if not (isinstance(knots, int) and knots >= 2):
        raise InputError(f"knots = {knots!r} must be an integer >= 2")
    if not (k > 0 and 0 < quantile <= 1 and 0 <= floor <= ceiling and margin >= 0):
        raise InputError(
            f"band settings k={k} (> 0), quantile={quantile} (in (0, 1]), floor={floor} <= "
            f"ceiling={ceiling} (>= 0) [rad], margin={margin} (>= 0) [rad] out of range"
        )
    ok = np.all(np.isfinite(qa), axis=1)
    qv = qa[ok]
    n_s = qv.shape[0]
    theta = qv[:, kn]
    spread = float(np.ptp(theta)) if n_s else 0.0
    if n_s < knots + 2 or spread < math.radians(5.0):
        raise InputError(
            f"calibration trial '{source}' has {n_s} valid samples spanning "
            f"{math.degrees(spread):.2f} deg of knee flexion; the fDOF fit needs at least "
            f"{knots + 2} samples over at least 5 deg"
        )
    xi = np.quantile(theta, np.linspace(0.0, 1.0, knots))
    if np.any(np.diff(xi) <= 1e-9):
        raise InputError(
            f"calibration trial '{source}': knee-angle quantiles {np.degrees(xi).round(3)} deg "
            f"do not give {knots} distinct knots; use fewer knots"
        )
    B = natural_spline_basis(theta, xi)
    coef = np.zeros((len(coords), knots))
    r2 = np.full(len(coords), math.nan)
    sd = np.full(len(coords), math.nan)
    w = np.zeros(len(coords))
    beta, *_ = np.linalg.lstsq(B, qv, rcond=None)
    dof = max(n_s - knots, 1)
    for j in range(len(coords)):
        if j == kn:
            coef[j, 1] = 1.0
            continue
        coef[j] = beta[:, j]
        res = qv[:, j] - B @ beta[:, j]
        sse = float(res @ res)
        sst = float(np.sum((qv[:, j] - qv[:, j].mean()) ** 2))
        if sst > _SST_MIN * n_s:
            r2[j] = 1.0 - sse / sst
        sd[j] = math.sqrt(sse / dof)
        spread_j = k * (sd[j] if rule == "sd" else float(np.quantile(np.abs(res), quantile)))
        w[j] = min(max(spread_j, floor), ceiling)
    if knee_range is None:
        knee_range = (float(theta.min()) - margin, float(theta.max()) + margin)
    settings = {
        "knots": knots,
        "rule": rule,
        "k": k,
        "quantile": quantile,
        "floor": floor,
        "ceiling": ceiling,
        "margin": margin,
        "dropped_rows": int((~ok).sum()),
    }
    return FunctionalDOF(
        coords, kn, (float(knee_range[0]), float(knee_range[1])), tuple(xi), coef, w, r2, sd,
        source, n_s, settings,
    )


def fdof_from_trial(
    path: str | os.PathLike[str], coordinates: Sequence[str] = COORDINATES, **kwargs: Any
) -> FunctionalDOF:
    """Read a calibration trial (OpenSim IK ``.mot``/``.sto`` or ``.csv``, OpenSim or limb
    column names, degrees per the file's ``inDegrees``) and :func:`fit_fdof` it.

    Coordinates absent from ``coordinates`` (e.g. a locked subtalar) need not be in the file.

    Parameters
    ----------
    path : the trial file.
    coordinates : limb coordinate names (:data:`limb.conventions.COORDINATES`), the fit's
        columns.
    **kwargs : :func:`fit_fdof`'s settings (``source`` defaults to the file name).

    Returns
    -------
    :class:`FunctionalDOF`.

    Raises
    ------
    DataFileError : a coordinate column is missing, or the file cannot be read
        (:func:`limb.io.storage.read_table`).
    InputError, UnknownNameError : from :func:`fit_fdof`.
    """
    from limb.io.coordinates import coordinates_from_storage
    from limb.io.storage import read_table

    st = read_table(path)
    absent = [
        c for c in coordinates if not (st.has(OPENSIM_COORDINATES[c][0]) or st.has(c))
    ]
    if absent:
        lacking = ", ".join(f"{OPENSIM_COORDINATES[c][0]} (or {c})" for c in absent)
        raise DataFileError(
            f"{st.where}: calibration trial lacks coordinate columns: {lacking}; the file has: "
            f"{', '.join(st.labels) if st.labels else 'no data columns'}"
        )
    q6 = coordinates_from_storage(st, missing="zero")
    cols = [COORDINATES.index(c) for c in coordinates]
    kwargs.setdefault("source", Path(path).name)
    return fit_fdof(q6[:, cols], coordinates, **kwargs)
