"""The patellar mechanism: how the quadriceps load the tibia in the knee split.

gait2392 has no patella body. Each quadriceps muscle ends at a point that moves on the tibia
(a ``MovingPathPoint``, functions of the knee angle) where the patella would be. Its path
length, hence its knee coefficient ``C_theta,k = -dL_k/dtheta``, is right; but the force of
its last segment acts at that moving point along the quadriceps tendon, which in deep flexion
runs along the femur. Applied to the tibia as it stands, that force pushes the tibia along
its plateau by kilonewtons: it is the patellofemoral contact force, which in the body goes
into the femur, not the tibia.

In the model gait2392 derives from (Delp et al. 1990, IEEE TBME 37:757), the patella's
position follows knee flexion and the patellar ligament keeps a constant length. Consistent
with that, each moving point ``P_k`` traces an arc about one tibial point: the least-squares
circle through its path over the knee's range (-10 to 120 deg) has, for the default model,
radius 10.0-15.1 cm and a largest residual of 0.7 mm. That centre ``T_k`` (tibia frame,
sagittal x-y) is taken as the ligament's tibial insertion, and ``P_k -> T_k`` as the line
along which muscle ``k`` pulls the tibia. The tension is the one that gives the tibia the
muscle's own knee moment:

    u_k(theta) = (P_k - T_k) / |P_k - T_k|                       (femur frame, unit)
    m_k(theta) = u_k . dT_k/dtheta = u_k . (p'(theta) + R'(theta) T_k)     [m]
    F_pt,k     = C_theta,k F_k / m_k                               [N]

with the tibia pose ``p(theta)``, ``R(theta) = Rz(-theta)`` of the four-bar. ``m_k`` is the
virtual work of a unit pull at ``T_k`` per radian of flexion, so the muscle's moment, and the
balance ``C F = tau``, are unchanged, and the joint reaction still passes through the
four-bar's instant centre. Only the muscle's columns of ``C_txy`` (the force it applies to the
tibia, femur frame) change, to

    C_txy[:, k] = C_theta,k w_k(theta),    w_k = u_k / m_k          [1/m].

The compiled knee split (:func:`online.kernel.finish`) reads ``w_k`` from a uniform grid
over flexion (linear interpolation, 0.05 deg steps; the grid rides at the end of the kernel's
knee vector, :func:`online.kernel.knee_vector`). The ratio ``F_pt / F`` (0.65-0.86 at
100 deg for the default model's four muscles, near 1 at 0-45 deg) is given by
:meth:`PatellarLinks.tendon_ratio`.

Muscles are taken as patellar when their last path point moves on the tibia with the knee
angle and its path fits a circle within ``max_residual`` (5 mm); others are left as they are.

Departures: the patella's own tilt is not modelled (the line of pull is ``P_k -> T_k``, not
the ligament from the patella's distal pole), and the ligament is inextensible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from limb.conventions import OPENSIM_COORDINATES
from limb.errors import InputError
from limb.model import LimbModel

FloatArray = NDArray[np.float64]

GRID_STEP = math.radians(0.05)
"""Flexion step of the compiled grid of ``w_k`` [rad]."""

MAX_RESIDUAL = 5e-3
"""Largest distance of a moving point's path from its fitted circle for the muscle to be
treated as patellar [m]."""

MIN_LEVER = 1e-3
"""Smallest ``|m_k|`` allowed over the grid [m]: below it the link cannot carry the muscle's
moment (a :class:`limb.errors.InputError` at construction)."""

TIBIA = "tibia_r"


@dataclass(frozen=True, eq=False)
class PatellarLinks:
    """The patellar links of a model (see the module documentation).

    ``muscles`` (nq,) their indices in the muscle set; ``names``; ``insertion`` (nq, 2) the
    fitted tibial insertions ``T_k`` [m, tibia frame x-y]; ``length`` (nq,) the link lengths
    [m]; ``residual`` (nq,) the circle fits' largest residuals [m]; ``theta0``, ``step`` [rad]
    and ``weights`` (nq, ng, 2) ``w_k`` on the grid [1/m, femur frame]."""

    muscles: NDArray[np.int64]
    names: tuple[str, ...]
    insertion: FloatArray
    length: FloatArray
    residual: FloatArray
    theta0: float
    step: float
    weights: FloatArray
    _model: LimbModel
    _points: tuple[tuple[object, object, float], ...]

    def patella_point(self, j: int, theta: float) -> FloatArray:
        """``P_k(theta)`` of link ``j`` [m, tibia frame x-y]."""
        fx, fy, s = self._points[j]
        x = s * theta
        return np.array([float(fx.value(x)), float(fy.value(x))])  # type: ignore[attr-defined]

    def direction(self, j: int, theta: float) -> tuple[FloatArray, float]:
        """``(u_k, m_k)`` of link ``j`` at flexion ``theta`` [rad] (exact, no grid)."""
        pose = self._model.fourbar.pose(theta)
        c, s = math.cos(theta), math.sin(theta)
        R = np.array([[c, s], [-s, c]])
        dR = np.array([[-s, c], [-c, -s]])
        T = self.insertion[j]
        d = R @ (self.patella_point(j, theta) - T)
        u = d / np.linalg.norm(d)
        return u, float(u @ (np.asarray(pose.dp, dtype=float) + dR @ T))

    def weight(self, j: int, theta: float) -> FloatArray:
        """``w_k = u_k / m_k`` of link ``j`` at ``theta`` [1/m] (exact, no grid)."""
        u, m = self.direction(j, theta)
        return u / m

    def tendon_ratio(self, j: int, theta: float, c_theta: float) -> float:
        """``F_pt,k / F_k = C_theta,k / m_k`` for the muscle's knee coefficient ``c_theta``
        [m] at ``theta``."""
        return c_theta / self.direction(j, theta)[1]

    def corrected(self, C_knee: FloatArray, C_txy: FloatArray, theta: float) -> FloatArray:
        """``C_txy`` (2, m) with the patellar muscles' columns replaced by
        ``C_theta,k w_k(theta)`` (exact; the Python reference of the compiled split)."""
        out = np.array(C_txy, dtype=float, copy=True)
        for j, k in enumerate(self.muscles):
            out[:, k] = C_knee[k] * self.weight(j, theta)
        return out

    def vector(self) -> FloatArray:
        """The grid as the tail of the kernel's knee vector: ``[nq, theta0, step, ng,
        muscles..., weights (nq, ng, 2) flattened]``."""
        nq, ng = self.weights.shape[0], self.weights.shape[1]
        head = np.array([nq, self.theta0, self.step, ng], dtype=float)
        return np.concatenate([head, self.muscles.astype(float), self.weights.reshape(-1)])


def _fit_circle(P: FloatArray) -> tuple[FloatArray, float, float]:
    x, y = P[:, 0], P[:, 1]
    A = np.column_stack([2.0 * x, 2.0 * y, np.ones_like(x)])
    cx, cy, c = np.linalg.lstsq(A, x**2 + y**2, rcond=None)[0]
    r = math.sqrt(c + cx**2 + cy**2)
    res = np.abs(np.hypot(x - cx, y - cy) - r)
    return np.array([cx, cy]), r, float(res.max())


def patellar_links(model: LimbModel, *, step: float = GRID_STEP,
                   max_residual: float = MAX_RESIDUAL) -> PatellarLinks:
    """Find the patellar muscles of ``model`` (circle fit over the knee's range) and tabulate
    their ``w_k`` over that range plus 5 deg each side."""
    knee = model.coordinates[model.knee_index]
    os_name, sign = OPENSIM_COORDINATES[knee]
    lo, hi = model.ranges[model.knee_index]
    margin = math.radians(5.0)
    ng = int(math.ceil((hi - lo + 2 * margin) / step)) + 1
    grid = lo - margin + step * np.arange(ng)
    muscles, names, ins, length, resid, points = [], [], [], [], [], []
    for k, mus in enumerate(model.muscles.muscles):
        last = mus.points[-1]
        if (last.kind != "moving" or last.body != TIBIA or last.moving is None
                or tuple(last.moving_coordinates[:2]) != (os_name, os_name)):
            continue
        fx, fy = last.moving[0], last.moving[1]
        fit = grid[(grid >= lo) & (grid <= hi)]
        P = np.column_stack([np.asarray(fx.value(sign * fit), dtype=float),
                             np.asarray(fy.value(sign * fit), dtype=float)])
        centre, r, res = _fit_circle(P)
        if res > max_residual:
            continue
        muscles.append(k)
        names.append(mus.name)
        ins.append(centre)
        length.append(r)
        resid.append(res)
        points.append((fx, fy, sign))
    insertion = np.array(ins, dtype=float).reshape(-1, 2)
    weights = np.zeros((len(muscles), ng, 2))
    if muscles:
        dp = np.array([model.fourbar.pose(float(th)).dp for th in grid])
        cs, sn = np.cos(grid), np.sin(grid)
    for j in range(len(muscles)):
        fx, fy, sg = points[j]
        T = insertion[j]
        ex = np.asarray(fx.value(sg * grid), dtype=float) - T[0]  # type: ignore[attr-defined]
        ey = np.asarray(fy.value(sg * grid), dtype=float) - T[1]  # type: ignore[attr-defined]
        ux, uy = cs * ex + sn * ey, -sn * ex + cs * ey  # R (P - T)
        nrm = np.hypot(ux, uy)
        ux, uy = ux / nrm, uy / nrm
        lever = ux * (dp[:, 0] - sn * T[0] + cs * T[1]) + uy * (dp[:, 1] - cs * T[0] - sn * T[1])
        i = int(np.argmin(np.abs(lever)))
        if abs(lever[i]) < MIN_LEVER:
            raise InputError(f"patellar link of {names[j]}: lever m = {lever[i]:.3g} m at "
                             f"{math.degrees(grid[i]):.2f} deg flexion; it must stay beyond "
                             f"{MIN_LEVER} m over the knee's range")
        weights[j, :, 0] = ux / lever
        weights[j, :, 1] = uy / lever
    return PatellarLinks(np.array(muscles, dtype=np.int64), tuple(names), insertion,
                         np.array(length), np.array(resid), float(grid[0]), float(step),
                         weights, model, tuple(points))


def no_links(model: LimbModel) -> PatellarLinks:
    """No patellar muscles (the raw gait2392 segments act on the tibia)."""
    return PatellarLinks(np.zeros(0, dtype=np.int64), (), np.zeros((0, 2)), np.zeros(0),
                         np.zeros(0), 0.0, GRID_STEP, np.zeros((0, 2, 2)), model, ())
