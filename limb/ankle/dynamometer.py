"""Dynamometer trials (Tecchio et al. 2023 layout): reading, the passive force-length fit and
the raw-EMG isometric check of the tibialis anterior.

Files are MATLAB v7.3 (HDF5) exports with one group per channel holding ``values`` and
``interval`` [s] (read with ``h5py``). Signs: the crank ``Angle`` is + in plantarflexion and
``Torque`` + in dorsiflexion, so in limb's convention ``ankle_dorsiflexion = -Angle`` [rad] and
the moment keeps its sign.

Passive fit (eq. 9 at the joint). With a rigid tendon of slack length ``ls`` the TA fibre
length at angle ``q`` is ``l^m = sqrt((l^mt(q) - ls)^2 + (l0 sin phi0)^2)`` and its passive
moment ``r(q) F0 f_P(l^m/l0) cos phi``; the dynamometer also measures gravity and the other
tissues, modelled as ``c0 + c1 q``::

    M_passive(q) = c0 + c1 q + r_TA(q) F0 exp(10 l^m(q)/l0 - 15) cos phi(q)

``ls`` is found by a bounded scalar search over Table 1's +/-15 % range, ``c0, c1`` by linear
least squares at each ``ls``. :func:`fit_passive_exponential` gives the model-free
``c0 + A exp(k q)`` for comparison.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.ankle import hill
from limb.ankle.geometry import PolynomialPath
from limb.ankle.params import MuscleParams
from limb.errors import DataFileError, InputError
from limb.optional import require


@dataclass(frozen=True, eq=False)
class Channels:
    """Channels of one trial: ``values[name]`` ``(T,)`` and the common rate [Hz]."""

    values: dict[str, NDArray[np.float64]]
    rate_hz: float

    @property
    def time(self) -> NDArray[np.float64]:
        n = next(iter(self.values.values())).size
        return np.arange(n) / self.rate_hz


def read_channels(path: str | Path, names: Sequence[str] = ("Angle", "Torque", "EMG_TA")
                  ) -> Channels:
    """Read channels from a MATLAB v7.3 (HDF5) export; :class:`DataFileError` if a channel is
    missing (the message lists the present ones) or the rates differ."""
    h5py = require("h5py", "ankle", "reading dynamometer .mat (HDF5) files")
    p = Path(path)
    try:
        fh = h5py.File(p, "r")
    except (OSError, FileNotFoundError) as exc:
        raise DataFileError(f"{p}: not a MATLAB v7.3 (HDF5) file ({exc})") from None
    with fh:
        present = sorted(fh.keys())
        out: dict[str, NDArray[np.float64]] = {}
        rates = set()
        for n in names:
            if n not in fh or "values" not in fh[n]:
                raise DataFileError(f"{p}: missing channel '{n}'; channels are: "
                                    f"{', '.join(present)}")
            out[n] = np.asarray(fh[n]["values"], dtype=float).reshape(-1)
            rates.add(round(1.0 / float(np.asarray(fh[n]["interval"]).reshape(-1)[0]), 6))
    if len(rates) != 1:
        raise DataFileError(f"{p}: channels {list(names)} have different rates {sorted(rates)}")
    return Channels(out, rates.pop())


@dataclass(frozen=True)
class PassiveFit:
    """Result of :func:`fit_passive_hill`: ``tendon_slack_length`` [m], ``offset`` [N m],
    ``slope`` [N m/rad], RMSE [N m] and the TA share of the passive moment at the extremes."""

    tendon_slack_length: float
    offset: float
    slope: float
    rmse: float
    muscle_moment_range: tuple[float, float]


def passive_moment(q: NDArray[np.float64], muscle: MuscleParams, path: PolynomialPath,
                   ls: float | None = None) -> NDArray[np.float64]:
    """The muscle's rigid-tendon passive moment ``r F_P cos phi`` [N m] at ankle angles ``q``
    [rad] (a path of the ankle angle only)."""
    lsv = muscle.tendon_slack_length if ls is None else ls
    qq = np.asarray(q, dtype=float).reshape(-1, 1)
    lmt = path.length(qq)
    r = path.moment_arm(qq)[:, 0]
    l0, h = muscle.optimal_fiber_length, muscle.optimal_fiber_length * math.sin(
        muscle.pennation_at_optimal)
    w = np.maximum(lmt - lsv, 0.0)
    lm = np.sqrt(w * w + h * h)
    cos = np.where(lm > 0, w / np.maximum(lm, 1e-12), 1.0)
    fp = np.asarray(hill.passive_force_length(lm / l0))
    return np.asarray(r * muscle.max_isometric_force * fp * cos * (w > 0))


def _check_moments(y: NDArray[np.float64]) -> None:
    """Refuse dynamometer moments beyond :data:`limb.conventions.MAX_JOINT_MOMENT` (ux18 7:
    torques in N mm were fitted, an offset of -12830 "N m")."""
    from limb.ankle.trial import moment_beyond_joint
    from limb.conventions import MAX_JOINT_MOMENT

    peak = moment_beyond_joint(y)
    if peak is not None:
        raise InputError(f"passive fit moments reach {peak:.6g} N m, above the "
                         f"{MAX_JOINT_MOMENT:g} N m a leg's joint can make: a torque in N mm? "
                         "divide it by 1000")


def fit_passive_hill(q: ArrayLike, moment: ArrayLike, muscle: MuscleParams,
                     path: PolynomialPath, rel_range: float = 0.15) -> PassiveFit:
    """Fit ``ls`` (and ``c0``, ``c1``) of the passive model of the module docstring."""
    from scipy.optimize import minimize_scalar

    qa = np.asarray(q, dtype=float).reshape(-1)
    y = np.asarray(moment, dtype=float).reshape(-1)
    if qa.shape != y.shape or qa.size < 3:
        raise InputError(f"passive fit needs >= 3 (angle, moment) pairs, got {qa.shape}, "
                         f"{y.shape}")
    _check_moments(y)
    lo, hi = path.lower[0], path.upper[0]
    if qa.min() < lo or qa.max() > hi:
        raise InputError(f"passive fit angles {math.degrees(qa.min()):.3g}.."
                         f"{math.degrees(qa.max()):.3g} deg exceed the path's range "
                         f"{math.degrees(lo):.3g}..{math.degrees(hi):.3g} deg")
    design = np.column_stack([np.ones_like(qa), qa])

    def resid(ls: float) -> tuple[float, NDArray[np.float64]]:
        mp = passive_moment(qa, muscle, path, ls)
        c, *_ = np.linalg.lstsq(design, y - mp, rcond=None)
        return float(np.sum((design @ c + mp - y) ** 2)), c

    ls0 = muscle.tendon_slack_length
    res = minimize_scalar(lambda v: resid(v)[0], bounds=(ls0 * (1 - rel_range),
                                                         ls0 * (1 + rel_range)),
                          method="bounded", options={"xatol": 1e-6})
    ls = float(res.x)
    sse, c = resid(ls)
    mp = passive_moment(qa, muscle, path, ls)
    return PassiveFit(ls, float(c[0]), float(c[1]), math.sqrt(sse / qa.size),
                      (float(mp.min()), float(mp.max())))


def fit_passive_exponential(q: ArrayLike, moment: ArrayLike) -> tuple[float, float, float,
                                                                       float]:
    """``(c0 [N m], A [N m], k [1/rad], rmse [N m])`` of ``M = c0 + A exp(k q)``."""
    from scipy.optimize import curve_fit

    qa = np.asarray(q, dtype=float).reshape(-1)
    y = np.asarray(moment, dtype=float).reshape(-1)
    _check_moments(y)

    def f(x: NDArray[np.float64], c0: float, a: float, k: float) -> NDArray[np.float64]:
        return c0 + a * np.exp(k * x)

    p0 = (float(y.min()), 1.0, -3.0)  # rising towards plantarflexion (q < 0)
    try:
        popt, _ = curve_fit(f, qa, y, p0=p0, maxfev=20000)
    except RuntimeError as exc:
        raise InputError(f"exponential passive fit did not converge: {exc}") from None
    rm = float(np.sqrt(np.mean((f(qa, *popt) - y) ** 2)))
    return float(popt[0]), float(popt[1]), float(popt[2]), rm
