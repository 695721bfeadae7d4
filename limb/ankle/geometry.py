"""Musculotendon lengths as polynomials of the joint angles (eqs. 24-25) and their moment arms.

Eq. 24 of the paper fits ``l^mt(theta) = mu0 + mu1 theta + mu2 theta^2 + mu3 theta^3`` and
eq. 25 takes ``r(theta) = dl^mt/dtheta``. This module generalises the cubic to a polynomial of
total degree 3 in several coordinates, because the gastrocnemii cross the knee::

    l^mt(q) = sum_k c_k prod_j q_j^(e_kj),       sum_j e_kj <= 3         [m], q [rad]

* tibialis anterior and soleus: cubic in ``ankle_dorsiflexion`` only (eq. 24 exactly);
* gastrocnemii: total degree 3 in ``(ankle_dorsiflexion, knee_flexion)`` (10 terms);
* optionally an additive cubic in ``subtalar_inversion`` (no cross terms), fitted to a
  separate subtalar sweep, for the inversion/eversion moment.

**Sign convention.** The project (and OpenSim) define the moment arm as ``r = -dl^mt/dq``
(:mod:`limb.conventions`), so that ``M = sum r_i F_i`` (eq. 22) is a moment in the positive
direction of ``q`` for tensions ``F_i >= 0``: with ``q = ankle_dorsiflexion`` the tibialis
anterior has ``r > 0`` and ``M`` is a dorsiflexion moment, the sign of OpenSim's
``ankle_angle_r_moment``. The paper's eq. 25 (``r = +dl/dtheta``) is the opposite sign; with
it ``M`` would be positive in plantarflexion.

The coordinates are limb names (:data:`limb.conventions.COORDINATES`, anatomical signs, knee
flexion positive); :func:`opensim_to_limb` converts OpenSim columns (``knee_angle_r`` is
negative in flexion). The source of the lengths is pluggable: :func:`fit_path` takes
``(angles, lengths)`` arrays from anywhere (OpenSim, the limb model's ``paths`` module);
:func:`gait2392_geometry` fits the bundled OpenSim gait2392 table.
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.conventions import COORDINATES, FROM_OPENSIM, OPENSIM_COORDINATES
from limb.errors import CoordinateRangeError, DataFileError, InputError, UnknownNameError

KNEE_MUSCLES = ("med_gas_r", "lat_gas_r")
"""Muscles whose path also depends on the knee."""


def monomial_exponents(n_coords: int, degree: int) -> NDArray[np.int64]:
    """All exponent tuples of total degree ``<= degree`` in ``n_coords`` variables,
    ``(K, n_coords)``, ordered by degree then lexicographically."""
    rows = [e for d in range(degree + 1)
            for e in sorted(itertools.product(range(d + 1), repeat=n_coords), reverse=True)
            if sum(e) == d]
    return np.array(rows, dtype=np.int64).reshape(-1, n_coords)


def _design(q: NDArray[np.float64], exps: NDArray[np.int64]) -> NDArray[np.float64]:
    """``(N, K)`` monomials ``prod_j q_j^e_kj``."""
    out = np.ones((q.shape[0], exps.shape[0]))
    for j in range(exps.shape[1]):
        out *= q[:, j : j + 1] ** exps[None, :, j]
    return out


def _design_grad(q: NDArray[np.float64], exps: NDArray[np.int64]) -> NDArray[np.float64]:
    """``(N, K, C)`` derivatives of the monomials with respect to each coordinate."""
    n, c = q.shape
    out = np.empty((n, exps.shape[0], c))
    for j in range(c):
        e = exps.copy()
        coef = e[:, j].astype(float)
        e[:, j] = np.maximum(e[:, j] - 1, 0)
        out[:, :, j] = coef[None, :] * _design(q, e)
    return out


@dataclass(frozen=True, eq=False)
class PolynomialPath:
    """One muscle's musculotendon length polynomial.

    Attributes:
        muscle: muscle name.
        coordinates: limb coordinate names the polynomial depends on.
        exponents: ``(K, C)`` integer exponents.
        coefficients: ``(K,)`` coefficients [m / rad^(sum e)].
        lower, upper: ``(C,)`` range of the fitted data [rad]; outside it the polynomial is an
            extrapolation and the predictor refuses (batch) or flags (streaming) the sample.
        rms_error: RMS length residual of the fit [m].
    """

    muscle: str
    coordinates: tuple[str, ...]
    exponents: NDArray[np.int64]
    coefficients: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    rms_error: float = 0.0

    def _q(self, q: ArrayLike) -> NDArray[np.float64]:
        qa = np.atleast_2d(np.asarray(q, dtype=float))
        if qa.shape[-1] != len(self.coordinates):
            raise InputError(
                f"{self.muscle}: angles have {qa.shape[-1]} columns; expected "
                f"{len(self.coordinates)} ({', '.join(self.coordinates)})"
            )
        return qa

    def length(self, q: ArrayLike) -> NDArray[np.float64]:
        """``l^mt(q)`` [m] for ``q`` of shape ``(N, C)`` [rad]."""
        return _design(self._q(q), self.exponents) @ self.coefficients

    def gradient(self, q: ArrayLike) -> NDArray[np.float64]:
        """``dl^mt/dq`` ``(N, C)`` [m/rad]."""
        return np.einsum("nkc,k->nc", _design_grad(self._q(q), self.exponents), self.coefficients)

    def moment_arm(self, q: ArrayLike) -> NDArray[np.float64]:
        """``r = -dl^mt/dq`` ``(N, C)`` [m] (project convention; eq. 25 with the sign flipped)."""
        return -self.gradient(q)

    def to_dict(self) -> dict[str, Any]:
        return {
            "muscle": self.muscle,
            "coordinates": list(self.coordinates),
            "exponents": self.exponents.tolist(),
            "coefficients": [float(c) for c in self.coefficients],
            "lower": [float(x) for x in self.lower],
            "upper": [float(x) for x in self.upper],
            "rms_error": float(self.rms_error),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PolynomialPath:
        try:
            return cls(
                muscle=str(d["muscle"]),
                coordinates=tuple(str(c) for c in d["coordinates"]),
                exponents=np.asarray(d["exponents"], dtype=np.int64),
                coefficients=np.asarray(d["coefficients"], dtype=float),
                lower=np.asarray(d["lower"], dtype=float),
                upper=np.asarray(d["upper"], dtype=float),
                rms_error=float(d.get("rms_error", 0.0)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"malformed polynomial path entry: {exc}") from None


def fit_path(
    muscle: str,
    coordinates: Sequence[str],
    angles: ArrayLike,
    lengths: ArrayLike,
    degree: int = 3,
    exponents: NDArray[np.int64] | None = None,
) -> PolynomialPath:
    """Least-squares polynomial ``l^mt(q)`` (eq. 24 generalised).

    Args:
        muscle: name.
        coordinates: limb coordinate names, one per column of ``angles``.
        angles: ``(N,)`` or ``(N, C)`` [rad].
        lengths: ``(N,)`` musculotendon lengths [m].
        degree: total degree (3 = the paper's cubic).
        exponents: explicit ``(K, C)`` exponents instead of all monomials of ``degree``.
    """
    coords = tuple(coordinates)
    for c in coords:
        if c not in COORDINATES:
            raise UnknownNameError("coordinate", c, COORDINATES)
    q = np.asarray(angles, dtype=float)
    q = q.reshape(-1, 1) if q.ndim == 1 else q
    y = np.asarray(lengths, dtype=float).reshape(-1)
    if q.shape != (y.size, len(coords)):
        raise InputError(
            f"{muscle}: angles shape {q.shape} does not match {y.size} lengths x "
            f"{len(coords)} coordinates"
        )
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(y))):
        raise InputError(f"{muscle}: angles and lengths must be finite")
    exps = monomial_exponents(len(coords), degree) if exponents is None else exponents
    if y.size < exps.shape[0]:
        raise InputError(f"{muscle}: {y.size} samples cannot fit {exps.shape[0]} coefficients")
    a = _design(q, exps)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    res = a @ coef - y
    return PolynomialPath(
        muscle, coords, exps, coef, q.min(axis=0), q.max(axis=0),
        float(np.sqrt(np.mean(res**2))),
    )


def add_additive_term(
    path: PolynomialPath, coordinate: str, angles: ArrayLike, lengths: ArrayLike,
    degree: int = 3,
) -> PolynomialPath:
    """Extend ``path`` with ``sum_{d=1..degree} b_d q^d`` of a new coordinate, fitted to a 1-D
    sweep ``lengths(angles)`` taken with the other coordinates at 0 (no cross terms)."""
    if coordinate in path.coordinates:
        raise InputError(f"{path.muscle}: coordinate '{coordinate}' is already in the path")
    q = np.asarray(angles, dtype=float).reshape(-1)
    y = np.asarray(lengths, dtype=float).reshape(-1)
    zero = np.zeros((1, len(path.coordinates)))
    base = float(path.length(zero)[0])
    a = np.stack([q**d for d in range(1, degree + 1)], axis=1)
    b, *_ = np.linalg.lstsq(a, y - base, rcond=None)
    res = a @ b - (y - base)
    k = path.exponents.shape[0]
    exps = np.zeros((k + degree, len(path.coordinates) + 1), dtype=np.int64)
    exps[:k, :-1] = path.exponents
    exps[k:, -1] = np.arange(1, degree + 1)
    return PolynomialPath(
        path.muscle, (*path.coordinates, coordinate), exps,
        np.concatenate([path.coefficients, b]),
        np.append(path.lower, q.min()), np.append(path.upper, q.max()),
        float(math.hypot(path.rms_error, float(np.sqrt(np.mean(res**2))))),
    )


@dataclass(frozen=True, eq=False)
class AnkleGeometry:
    """The muscles' paths over a common coordinate vector.

    Attributes:
        paths: one :class:`PolynomialPath` per muscle.
        coordinates: the union of the paths' coordinates: ``ankle_dorsiflexion`` first, the
            others in :data:`COORDINATES` order.
        source: free text naming where the lengths came from.
    """

    paths: tuple[PolynomialPath, ...]
    coordinates: tuple[str, ...]
    source: str = ""

    @classmethod
    def from_paths(cls, paths: Sequence[PolynomialPath], source: str = "") -> AnkleGeometry:
        used = {c for p in paths for c in p.coordinates}
        if "ankle_dorsiflexion" not in used:
            raise InputError("ankle geometry needs the coordinate 'ankle_dorsiflexion'")
        order = ("ankle_dorsiflexion",) + tuple(
            c for c in COORDINATES if c in used and c != "ankle_dorsiflexion")
        return cls(tuple(paths), order, source)

    @property
    def muscles(self) -> tuple[str, ...]:
        return tuple(p.muscle for p in self.paths)

    @property
    def moment_coordinates(self) -> tuple[str, ...]:
        """Coordinates about which the predictor reports a moment (the ankle's axes)."""
        return tuple(c for c in self.coordinates if c in ("ankle_dorsiflexion",
                                                          "subtalar_inversion"))

    def path(self, muscle: str) -> PolynomialPath:
        for p in self.paths:
            if p.muscle == muscle:
                return p
        raise UnknownNameError("muscle", muscle, self.muscles)

    def subset(self, muscles: Sequence[str]) -> AnkleGeometry:
        return AnkleGeometry.from_paths([self.path(m) for m in muscles], self.source)

    def range(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(lower, upper)`` over :attr:`coordinates` [rad]: the intersection of the paths'
        fitted ranges."""
        lo = np.full(len(self.coordinates), -np.inf)
        hi = np.full(len(self.coordinates), np.inf)
        for p in self.paths:
            for j, c in enumerate(p.coordinates):
                i = self.coordinates.index(c)
                lo[i] = max(lo[i], p.lower[j])
                hi[i] = min(hi[i], p.upper[j])
        return lo, hi

    def packed(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """``(exponents (M, K, C), coefficients (M, K))`` over :attr:`coordinates`, zero-padded
        (for the compiled streaming kernel)."""
        kmax = max(p.exponents.shape[0] for p in self.paths)
        c = len(self.coordinates)
        exps = np.zeros((len(self.paths), kmax, c), dtype=np.int64)
        coef = np.zeros((len(self.paths), kmax))
        for m, p in enumerate(self.paths):
            idx = [self.coordinates.index(n) for n in p.coordinates]
            k = p.exponents.shape[0]
            exps[m, :k][:, idx] = p.exponents
            coef[m, :k] = p.coefficients
        return exps, coef

    def check_range(self, q: NDArray[np.float64], labels: Sequence[str] | None = None,
                    unit_deg: bool = True) -> None:
        """Raise :class:`CoordinateRangeError` for the first sample outside the fitted range."""
        lo, hi = self.range()
        for j, c in enumerate(self.coordinates):
            bad = np.flatnonzero(~((q[:, j] >= lo[j] - 1e-12) & (q[:, j] <= hi[j] + 1e-12)))
            if bad.size:
                name = labels[j] if labels is not None else c
                v = float(q[bad[0], j])
                if unit_deg:
                    raise CoordinateRangeError(name, math.degrees(v), math.degrees(lo[j]),
                                               math.degrees(hi[j]), "deg")
                raise CoordinateRangeError(name, v, lo[j], hi[j])

    def _cols(self, q: ArrayLike) -> NDArray[np.float64]:
        qa = np.atleast_2d(np.asarray(q, dtype=float))
        if qa.shape[-1] != len(self.coordinates):
            raise InputError(
                f"angles have {qa.shape[-1]} columns; expected {len(self.coordinates)} "
                f"({', '.join(self.coordinates)})"
            )
        return qa

    def lengths(self, q: ArrayLike) -> NDArray[np.float64]:
        """``(N, M)`` musculotendon lengths [m] for ``q`` ``(N, C)`` [rad]."""
        qa = self._cols(q)
        out = np.empty((qa.shape[0], len(self.paths)))
        for m, p in enumerate(self.paths):
            idx = [self.coordinates.index(n) for n in p.coordinates]
            out[:, m] = p.length(qa[:, idx])
        return out

    def moment_arms(self, q: ArrayLike) -> NDArray[np.float64]:
        """``(N, M, C)`` moment arms ``r = -dl^mt/dq`` [m] (zero for a coordinate a muscle's
        path does not depend on)."""
        qa = self._cols(q)
        out = np.zeros((qa.shape[0], len(self.paths), len(self.coordinates)))
        for m, p in enumerate(self.paths):
            idx = [self.coordinates.index(n) for n in p.coordinates]
            out[:, m, idx] = p.moment_arm(qa[:, idx])
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "paths": [p.to_dict() for p in self.paths]}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> AnkleGeometry:
        try:
            paths = [PolynomialPath.from_dict(p) for p in d["paths"]]
        except (KeyError, TypeError) as exc:
            raise InputError(f"malformed ankle geometry: {exc}") from None
        return cls.from_paths(paths, str(d.get("source", "")))


def opensim_to_limb(label: str) -> tuple[str, float]:
    """``(limb coordinate, sign)`` for an OpenSim coordinate name (``knee_angle_r`` ->
    ``("knee_flexion", -1)``)."""
    if label in FROM_OPENSIM:
        return FROM_OPENSIM[label]
    raise UnknownNameError("OpenSim coordinate", label, tuple(FROM_OPENSIM))


def limb_to_opensim(coordinate: str) -> tuple[str, float]:
    """``(OpenSim name, sign)`` with ``limb = sign * opensim``."""
    if coordinate in OPENSIM_COORDINATES:
        return OPENSIM_COORDINATES[coordinate]
    raise UnknownNameError("coordinate", coordinate, COORDINATES)


def _read_csv(path: Path | Any) -> tuple[list[str], NDArray[np.float64]]:
    try:
        with path.open("r", newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except FileNotFoundError:
        raise DataFileError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else (
            "not UTF-8 text" if isinstance(exc, UnicodeDecodeError) else str(exc))
        raise DataFileError(f"{path}: cannot read it as CSV ({why}); give a CSV of muscle "
                            "lengths against ankle angles") from None
    if len(rows) < 2:
        raise DataFileError(f"{path}: no data rows")
    header = [h.strip() for h in rows[0]]
    try:
        data = np.array([[float(x) for x in r] for r in rows[1:] if r], dtype=float)
    except ValueError as exc:
        raise DataFileError(f"{path}: non-numeric value ({exc})") from None
    return header, data


def _col(header: list[str], data: NDArray[np.float64], name: str, path: Any
         ) -> NDArray[np.float64]:
    if name not in header:
        raise DataFileError(f"{path}: missing column '{name}'; columns are: {', '.join(header)}")
    return data[:, header.index(name)]


def geometry_from_csv(
    path: str | Path | Any,
    muscles: Sequence[str] = ("tib_ant_r", "soleus_r", "med_gas_r", "lat_gas_r"),
    subtalar_sweep: str | Path | Any | None = None,
    degree: int = 3,
) -> AnkleGeometry:
    """Fit the paths to a table with columns ``knee_flexion_deg`` (optional),
    ``ankle_angle_deg`` and ``<muscle>_length_m`` (the layout of
    ``tools/opensim_reference.py``'s ``ankle_muscle_lengths.csv``).

    Muscles in :data:`KNEE_MUSCLES` get a polynomial in ankle and knee when the table has more
    than one knee angle; the others a cubic in the ankle angle, fitted at the knee angle closest
    to 0. ``subtalar_sweep`` (a ``moment_arms_subtalar_inversion.csv`` table: ``angle_deg`` and
    ``<muscle>_length_m``) adds an additive subtalar cubic.
    """
    header, data = _read_csv(Path(path) if isinstance(path, str) else path)
    ankle = np.radians(_col(header, data, "ankle_angle_deg", path))
    knee = (np.radians(_col(header, data, "knee_flexion_deg", path))
            if "knee_flexion_deg" in header else np.zeros_like(ankle))
    k0 = knee[np.argmin(np.abs(knee))]
    straight = np.isclose(knee, k0)
    multi_knee = np.unique(knee).size > 1
    paths = []
    for m in muscles:
        y = _col(header, data, f"{m}_length_m", path)
        if m in KNEE_MUSCLES and multi_knee:
            p = fit_path(m, ("ankle_dorsiflexion", "knee_flexion"),
                         np.stack([ankle, knee], axis=1), y, degree)
        else:
            p = fit_path(m, ("ankle_dorsiflexion",), ankle[straight], y[straight], degree)
        paths.append(p)
    src = f"polynomial fit (degree {degree}) to {Path(str(path)).name}"
    if subtalar_sweep is not None:
        sp = Path(subtalar_sweep) if isinstance(subtalar_sweep, str) else subtalar_sweep
        sh, sd = _read_csv(sp)
        sq = np.radians(_col(sh, sd, "angle_deg", subtalar_sweep))
        paths = [add_additive_term(p, "subtalar_inversion", sq,
                                   _col(sh, sd, f"{p.muscle}_length_m", subtalar_sweep), degree)
                 for p in paths]
        src += f" + additive subtalar cubic from {Path(str(subtalar_sweep)).name}"
    return AnkleGeometry.from_paths(paths, src)


def gait2392_geometry(subtalar: bool = True,
                      muscles: Sequence[str] = ("tib_ant_r", "soleus_r", "med_gas_r",
                                                "lat_gas_r")) -> AnkleGeometry:
    """The default geometry: fits to OpenSim gait2392 lengths shipped in
    ``limb/data/gait2392/`` (see its PROVENANCE.md); with ``subtalar`` the additive subtalar
    term for the inversion moment."""
    base = resources.files("limb") / "data" / "gait2392"
    return geometry_from_csv(
        base / "ankle_muscle_lengths.csv", muscles,
        base / "subtalar_sweep_lengths.csv" if subtalar else None,
    )


def limb_geometry(model: Any = None, subtalar: bool = True,
                  muscles: Sequence[str] = ("tib_ant_r", "soleus_r", "med_gas_r", "lat_gas_r"),
                  degree: int = 4,
                  lengths: Callable[[NDArray[np.float64], list[int]], NDArray[np.float64]]
                  | None = None) -> AnkleGeometry:
    """Eq. 24's polynomials, generalised, fitted to the limb model's own musculotendon lengths
    (:class:`limb.paths.MusclePaths` on ``model``, default: the shipped limb) over the model's
    whole coordinate ranges, so that no angle the model accepts is outside the fit: a
    polynomial of total ``degree`` in ankle dorsiflexion and subtalar inversion (without
    ``subtalar``: ankle only, at subtalar 0) for every muscle, and in knee flexion as well for
    the gastrocnemii; the samples are a grid over the ranges (ankle every 2 deg and subtalar
    every 2.5 deg, or 5 deg for the three-coordinate gastrocnemii, knee every 10 deg).

    Departures from the paper (cubic in the ankle, and the knee for the gastrocnemii, fitted
    over a gait range): degree 4 with the subtalar cross terms. On the shipped limb over its
    whole ranges (ankle -50..40, knee -10..120, subtalar -35..35 deg; 300 random
    configurations) the lengths are within 0.31 mm and the ankle moment arms within 1.7 mm of
    the model's; the former cubic with an additive subtalar term, fitted over ankle -40..30,
    knee 0..90 and subtalar -20..20 deg, was within 1.5 mm and 3.8 mm inside that range only.
    Same layout as :func:`geometry_from_csv` (which fits OpenSim's curves).

    ``lengths(Q, muscles)``: the musculotendon lengths (N, k) [m] of the muscle indices
    ``muscles`` at the rows of ``Q`` (N, n) (default :meth:`limb.paths.MusclePaths.at` row by
    row; the apps pass the compiled geometry, :func:`online.geometry.trial_lengths`, the same
    lengths about 20 times faster)."""
    from limb.model import LimbModel
    from limb.paths import MusclePaths

    m = LimbModel() if model is None else model
    mp = MusclePaths(m)
    ix = m.index()
    idx = [mp.muscles.index(name) for name in muscles]
    ka, kk = m.coordinate_index("ankle_dorsiflexion"), m.coordinate_index("knee_flexion")
    ks = (m.coordinate_index("subtalar_inversion")
          if subtalar and "subtalar_inversion" in m.coordinates else None)

    def grid(step_deg: float, k: int) -> NDArray[np.float64]:
        lo, hi = float(ix.lo[k]), float(ix.hi[k])
        n = max(2, int(math.ceil((hi - lo) / math.radians(step_deg))) + 1)
        return np.linspace(lo, hi, n)

    def sample(axes: list[tuple[int, NDArray[np.float64]]]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        mesh = np.meshgrid(*(g for _, g in axes), indexing="ij")
        Q = np.zeros((mesh[0].size, m.n))
        for (k, _), x in zip(axes, mesh, strict=True):
            Q[:, k] = x.ravel()
        if lengths is not None:
            return Q, np.asarray(lengths(Q, idx), dtype=float)
        return Q, np.array([mp.at(q).lengths[idx] for q in Q])

    two = [(ka, grid(2.0, ka))] + ([(ks, grid(2.5, ks))] if ks is not None else [])
    Q2, L2 = sample(two)
    three = [(ka, grid(5.0, ka)), (kk, grid(10.0, kk))] + (
        [(ks, grid(5.0, ks))] if ks is not None else [])
    Q3, L3 = (sample(three) if any(n in KNEE_MUSCLES for n in muscles)
              else (np.zeros((0, m.n)), np.zeros((0, len(idx)))))
    paths = []
    for j, name in enumerate(muscles):
        axes, Q, L = (three, Q3, L3) if name in KNEE_MUSCLES else (two, Q2, L2)
        coords = tuple(m.coordinates[k] for k, _ in axes)
        paths.append(fit_path(name, coords, Q[:, [k for k, _ in axes]], L[:, j], degree))
    src = (f"polynomial fit (degree {degree}) to the limb model's lengths "
           f"({m.description.folder}) over its whole ranges"
           + (" with the subtalar cross terms" if ks is not None else ""))
    return AnkleGeometry.from_paths(paths, src)
