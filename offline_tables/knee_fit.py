"""Functional calibration of the four-bar knee (offline).

Given observed tibia-in-femur positions ``p_ref(theta)`` [m] (from a reference model's knee
splines, or from a knee-motion marker trial), find the four attachment points whose four-bar
reproduces them:

    min_{A, B, c, d}  sum_k |p(theta_k; A, B, c, d) - p_ref(theta_k)|^2
                      + w sum_links relu(25 mm - l)^2 + relu(l - 45 mm)^2

where the link lengths follow from the reference pose at ``theta_0`` (so the fitted knee passes
exactly through it), and soft penalties keep the mechanism anatomical:

- cruciate lengths in their physiological range (roughly 25-45 mm);
- the links cross between their attachments (crossing parameter in [0.15, 0.85] on both);
- each bone's two attachments at least 12 mm apart (a non-degenerate mechanism);
- away from toggle (branch) points over -10..120 deg (assembly margin ``h / l_a >= 0.2``, see
  ``FourBar.assembly_margin``);
- the sagittal obliquity of the links at the reference pose: the ACL runs from posterior on the
  femur to anterior on the tibia, the PCL from anterior on the femur to posterior on the tibia,
  each by at least ``slant`` = 15 mm; and over the whole range the ACL pulls the tibia
  posteriorly and the PCL anteriorly (``FourBar.shear_components``, by at least 0.3 of the unit
  pull; a steeper link carries shear only with a large tension),
  so that each cruciate resists its own shear direction at every flexion.

Several anatomical starting guesses are tried (multi-start) and the best kept. Optionally the
derivative ``dp/dtheta`` is matched too (it places the instant centre, hence the moment arms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from limb.errors import InputError
from limb.fourbar import FourBar


@dataclass(frozen=True)
class KneeFit:
    """Result of :func:`fit_fourbar`. Errors [m] are tibia-origin position errors."""

    fourbar: FourBar
    rms_error: float
    max_error: float
    theta: NDArray[np.float64]
    errors: NDArray[np.float64]
    starts: int

    def report(self) -> str:
        fb = self.fourbar
        return (f"four-bar fit over {math.degrees(self.theta[0]):.0f}-"
                f"{math.degrees(self.theta[-1]):.0f} deg ({self.theta.size} poses): "
                f"RMS {self.rms_error * 1e3:.3f} mm, max {self.max_error * 1e3:.3f} mm; "
                f"ACL {fb.l_a * 1e3:.1f} mm, PCL {fb.l_p * 1e3:.1f} mm")


_LENGTH_RANGE = (0.025, 0.045)
_MIN_SEPARATION = 0.012
_MIN_MARGIN = 0.2
_MIN_SHEAR = 0.3  # the cruciates' pull has at least 0.3 of its unit along the plateau


def crossing_parameters(fb: FourBar, theta: float) -> tuple[float, float]:
    """Where the links cross: ``(t_a, t_p)`` with the crossing at ``A + t_a (C - A)`` and
    ``B + t_p (D - B)``; both in (0, 1) for a crossed four-bar."""
    ps = fb.pose(theta)
    ax, ay = ps.C[0] - fb.A[0], ps.C[1] - fb.A[1]
    bx, by = ps.D[0] - fb.B[0], ps.D[1] - fb.B[1]
    wx, wy = fb.B[0] - fb.A[0], fb.B[1] - fb.A[1]
    den = ax * by - ay * bx
    if den == 0.0:
        return (math.inf, math.inf)
    ta = (wx * by - wy * bx) / den
    tp = (wx * ay - wy * ax) / den
    return (ta, tp)


def fit_fourbar(theta: NDArray[np.float64], p_ref: NDArray[np.float64], *,
                theta0: float = 0.0, p0: tuple[float, float] | None = None,
                length_weight: float = 1.0, seed: int = 0, n_starts: int = 12,
                slant: float = 0.015, dp_ref: NDArray[np.float64] | None = None,
                velocity_weight: float = 1.0, anatomical: bool = True) -> KneeFit:
    """Fit a crossed four-bar to tibia-in-femur positions.

    Parameters
    ----------
    theta : (n,) knee flexion [rad]
    p_ref : (n, 2) tibia origin in the femur frame [m]
    theta0, p0 : reference pose (flexion [rad], tibia origin [m]) the fitted knee passes
        through exactly; without ``p0``, the sample nearest ``theta0``.
    length_weight : weight of the link-length, separation and obliquity penalties [-].
    seed : seed of the multi-start's generator.
    n_starts : number of starts (the first is the anatomical guess, the others add normal
        noise of 8 mm standard deviation to it).
    slant : minimum anterior-posterior extent [m] of each link at the reference pose (the
        cruciates' sagittal obliquity).
    dp_ref : (n, 2) ``dp/dtheta`` [m/rad] of the reference motion (optional). Matching it places
        the instant centre, which sets the knee moment arms; its residual [mm/rad] is weighted
        by ``velocity_weight`` against the position residual [mm].
    velocity_weight : the weight of the ``dp_ref`` residual [rad].
    anatomical : apply the anatomical penalties (default); False fits positions only.

    Returns
    -------
    :class:`KneeFit` : the best four-bar and its position errors [m] over ``theta``.

    Raises
    ------
    InputError : shapes other than (n,) and (n, 2) with n >= 5, non-finite data, or a best
        four-bar that does not close over the whole range.
    """
    th = np.asarray(theta, dtype=float)
    P = np.asarray(p_ref, dtype=float)
    if th.ndim != 1 or P.shape != (th.size, 2) or th.size < 5:
        raise InputError(f"fit_fourbar needs theta (n,) and p_ref (n, 2) with n >= 5, got "
                         f"{th.shape} and {P.shape}")
    if not (np.all(np.isfinite(th)) and np.all(np.isfinite(P))):
        raise InputError("fit_fourbar: theta and p_ref must be finite")
    if p0 is None:
        k = int(np.argmin(np.abs(th - theta0)))
        theta0, p0 = float(th[k]), (float(P[k, 0]), float(P[k, 1]))
    scale = 1e3  # residuals in mm
    dP = None if dp_ref is None else np.asarray(dp_ref, dtype=float)
    n_res = 2 * th.size * (1 if dP is None else 2) + 11
    # the mechanism must stay away from toggle points over the whole model range
    th_check = np.linspace(min(th.min(), math.radians(-10.0)), max(th.max(), 2.0944), 140)

    def build(x: NDArray[np.float64]) -> FourBar:
        return FourBar.from_reference((x[0], x[1]), (x[2], x[3]), (x[4], x[5]), (x[6], x[7]),
                                      p0, theta0)

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        try:
            fb = build(x)
        except Exception:
            return np.full(n_res, 1e3)
        err = (fb.positions(th) - P).ravel() * scale
        if dP is not None:
            h = 1e-6
            dp = (fb.positions(th + h) - fb.positions(th - h)) / (2 * h)
            err = np.concatenate([err, velocity_weight * scale * (dp - dP).ravel()])
        err = np.where(np.isfinite(err), err, 1e2)
        if not anatomical:
            return np.concatenate([err, np.zeros(n_res - err.size)])
        lo, hi = _LENGTH_RANGE
        pen = [length_weight * scale * (max(0.0, lo - v) + max(0.0, v - hi))
               for v in (fb.l_a, fb.l_p)]
        ta, tp = crossing_parameters(fb, theta0)
        cross = [100.0 * (max(0.0, 0.15 - t) + max(0.0, t - 0.85)) for t in (ta, tp)]
        sep = [length_weight * scale * max(0.0, _MIN_SEPARATION - math.dist(u, v))
               for u, v in ((fb.A, fb.B), (fb.c, fb.d))]
        ps0 = fb.pose(theta0)
        orient = [length_weight * scale * max(0.0, fb.A[0] + slant - ps0.C[0]),
                  length_weight * scale * max(0.0, ps0.D[0] + slant - fb.B[0])]
        margin = fb.assembly_margin(th_check)
        mmin = float(np.nanmin(margin)) if np.any(np.isfinite(margin)) else 0.0
        if not np.all(np.isfinite(margin)):
            mmin = 0.0
        toggle = [10.0 * scale * max(0.0, _MIN_MARGIN - mmin)]
        sa, sp = fb.shear_components(th_check)
        sa_max = float(np.nanmax(sa)) if np.all(np.isfinite(sa)) else 1.0
        sp_min = float(np.nanmin(sp)) if np.all(np.isfinite(sp)) else -1.0
        shear = [scale * 0.1 * max(0.0, sa_max + _MIN_SHEAR),
                 scale * 0.1 * max(0.0, _MIN_SHEAR - sp_min)]
        return np.concatenate([err, pen, cross, sep, orient, toggle, shear])

    # anatomical start: ACL from posterior femur to anterior tibia, PCL the other way round
    base = np.array([p0[0] - 0.015, p0[1] + 0.012, p0[0] + 0.010, p0[1] + 0.012,
                     0.015, -0.012, -0.020, -0.015])
    rng = np.random.default_rng(seed)
    best = None
    for k in range(n_starts):
        x0 = base if k == 0 else base + rng.normal(0.0, 0.008, base.size)
        sol = least_squares(residuals, x0, method="lm", x_scale=0.01, max_nfev=4000)
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    fb = build(best.x)
    err = np.linalg.norm(fb.positions(th) - P, axis=1)
    if not np.all(np.isfinite(err)):
        raise InputError("fit_fourbar: the best four-bar does not close over the whole range")
    return KneeFit(fb, float(np.sqrt(np.mean(err**2))), float(err.max()), th, err, n_starts)
