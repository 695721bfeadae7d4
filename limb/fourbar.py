"""The crossed four-bar knee: closed-form position analysis and its derivatives.

Geometry (sagittal plane of the femur frame; x anterior, y superior)
    The femur carries the attachment points ``A`` (ACL) and ``B`` (PCL), the tibia carries
    ``c`` (ACL) and ``d`` (PCL) in its own frame. The links are the cruciate ligaments, of fixed
    lengths ``l_a = |A - C|`` and ``l_p = |B - D|``. The coupler (tibia) pose is

        R(theta) = Rz(-theta),   C(theta) = p + R c,   D(theta) = p + R d,

    with ``theta`` the knee flexion [rad] (+ flexion: the tibia rotates about -z of the femur)
    and ``p`` [m] the tibia origin in the femur frame.

Position analysis (closed form)
    With ``e = R (d - c)``, ``C`` lies on the circle (A, l_a) and on the circle (B - e, l_p).
    The two circles meet at ``C = m + sigma h n``, ``m = A + a u``, ``u = (B - e - A)/s``,
    ``s = |B - e - A|``, ``a = (l_a^2 - l_p^2 + s^2) / (2 s)``, ``h = sqrt(l_a^2 - a^2)``,
    ``n = (-u_y, u_x)``; ``sigma = +-1`` is the assembly branch, fixed at calibration. Then
    ``p = C - R c``.

Velocity and acceleration
    Differentiating ``|C - A|^2 = l_a^2`` and ``|D - B|^2 = l_p^2``:

        [ (C - A)^T ; (D - B)^T ] p'  = -[ (C - A).R'c ; (D - B).R'd ]
        [ (C - A)^T ; (D - B)^T ] p'' = -[ |C'|^2 + (C - A).R''c ; |D'|^2 + (D - B).R''d ]

    with ``C' = p' + R'c``. The matrix is singular only when the links are parallel (no instant
    centre).

The instant centre of the tibia's motion lies at the crossing of the lines AC and BD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from limb.errors import InputError, ModelFileError

Vec2 = tuple[float, float]


@dataclass(frozen=True)
class FourBarPose:
    """Tibia pose relative to the femur at one flexion angle.

    ``p``, ``dp``, ``ddp``: tibia origin in the femur frame and its first and second
    derivatives with respect to knee flexion [m, m/rad, m/rad^2]; ``C``, ``D``: the tibial
    attachment points in the femur frame [m]; ``residual``: closure error
    ``max(| |C - A| - l_a |, | |D - B| - l_p |)`` [m].
    """

    theta: float
    p: Vec2
    dp: Vec2
    ddp: Vec2
    C: Vec2
    D: Vec2
    residual: float


@dataclass(frozen=True)
class FourBar:
    """A crossed four-bar knee, see the module documentation.

    Parameters [m]: ``A``, ``B`` femoral attachments of the ACL and PCL (femur frame), ``c``,
    ``d`` tibial attachments (tibia frame), ``l_a``, ``l_p`` link lengths; ``sigma`` the
    assembly branch (+1 or -1).
    """

    A: Vec2
    B: Vec2
    c: Vec2
    d: Vec2
    l_a: float
    l_p: float
    sigma: float = 1.0

    def __post_init__(self) -> None:
        for name in ("l_a", "l_p"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ModelFileError(f"four-bar link length {name} = {v!r} must be > 0")
        if self.sigma not in (1.0, -1.0):
            raise ModelFileError(f"four-bar branch sigma = {self.sigma!r} must be +1 or -1")

    @classmethod
    def from_reference(cls, A: Vec2, B: Vec2, c: Vec2, d: Vec2, p0: Vec2, theta0: float = 0.0
                       ) -> FourBar:
        """Build the four-bar whose links have the lengths they have with the tibia at
        ``(p0, theta0)``; the branch is the one that reproduces that pose."""
        cs, sn = math.cos(theta0), math.sin(theta0)
        Cw = (p0[0] + cs * c[0] + sn * c[1], p0[1] - sn * c[0] + cs * c[1])
        Dw = (p0[0] + cs * d[0] + sn * d[1], p0[1] - sn * d[0] + cs * d[1])
        la = math.hypot(Cw[0] - A[0], Cw[1] - A[1])
        lp = math.hypot(Dw[0] - B[0], Dw[1] - B[1])
        fb = cls(tuple(A), tuple(B), tuple(c), tuple(d), la, lp, 1.0)  # type: ignore[arg-type]
        pose = fb.pose(theta0)
        if math.hypot(pose.p[0] - p0[0], pose.p[1] - p0[1]) > 1e-9:
            fb = cls(fb.A, fb.B, fb.c, fb.d, la, lp, -1.0)
        return fb

    # ------------------------------------------------------------------ scalar, fast path
    def pose(self, theta: float) -> FourBarPose:
        """Closed-form pose at flexion ``theta`` [rad]; raises InputError if it cannot close."""
        Ax, Ay = self.A
        Bx, By = self.B
        cx, cy = self.c
        dx, dy = self.d
        cs, sn = math.cos(theta), math.sin(theta)
        # R = Rz(-theta) = [[cs, sn], [-sn, cs]]; R' = [[-sn, cs], [-cs, -sn]]; R'' = -R
        ex = cs * (dx - cx) + sn * (dy - cy)
        ey = -sn * (dx - cx) + cs * (dy - cy)
        ox, oy = Bx - ex - Ax, By - ey - Ay
        s = math.hypot(ox, oy)
        if s == 0.0:
            raise InputError(f"four-bar cannot close at knee_flexion = {theta:.6g} rad")
        ux, uy = ox / s, oy / s
        a = (self.l_a * self.l_a - self.l_p * self.l_p + s * s) / (2.0 * s)
        h2 = self.l_a * self.l_a - a * a
        if h2 < 0.0:
            raise InputError(
                f"four-bar cannot close at knee_flexion = {theta:.6g} rad (links too short)")
        h = math.sqrt(h2) * self.sigma
        Cx, Cy = Ax + a * ux - h * uy, Ay + a * uy + h * ux
        px, py = Cx - (cs * cx + sn * cy), Cy - (-sn * cx + cs * cy)
        Dx, Dy = px + cs * dx + sn * dy, py - sn * dx + cs * dy
        # velocity
        rcx, rcy = -sn * cx + cs * cy, -cs * cx - sn * cy  # R'c
        rdx, rdy = -sn * dx + cs * dy, -cs * dx - sn * dy  # R'd
        m11, m12 = Cx - Ax, Cy - Ay
        m21, m22 = Dx - Bx, Dy - By
        det = m11 * m22 - m12 * m21
        if det == 0.0:
            raise InputError(f"four-bar links are parallel at knee_flexion = {theta:.6g} rad")
        r1 = -(m11 * rcx + m12 * rcy)
        r2 = -(m21 * rdx + m22 * rdy)
        dpx = (m22 * r1 - m12 * r2) / det
        dpy = (-m21 * r1 + m11 * r2) / det
        # acceleration, R''c = -R c
        vCx, vCy = dpx + rcx, dpy + rcy
        vDx, vDy = dpx + rdx, dpy + rdy
        Rcx, Rcy = cs * cx + sn * cy, -sn * cx + cs * cy
        Rdx, Rdy = cs * dx + sn * dy, -sn * dx + cs * dy
        r1 = -(vCx * vCx + vCy * vCy - (m11 * Rcx + m12 * Rcy))
        r2 = -(vDx * vDx + vDy * vDy - (m21 * Rdx + m22 * Rdy))
        ddpx = (m22 * r1 - m12 * r2) / det
        ddpy = (-m21 * r1 + m11 * r2) / det
        res = max(abs(math.hypot(m11, m12) - self.l_a), abs(math.hypot(m21, m22) - self.l_p))
        return FourBarPose(theta, (px, py), (dpx, dpy), (ddpx, ddpy), (Cx, Cy), (Dx, Dy), res)

    # ------------------------------------------------------------------ vectorised
    def positions(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """Tibia origin ``p(theta)`` [m] for an array of flexion angles, shape (n, 2).

        Angles where the mechanism cannot close give NaN (used by the calibration fit)."""
        th = np.asarray(theta, dtype=float)
        A, B = np.asarray(self.A), np.asarray(self.B)
        c, d = np.asarray(self.c), np.asarray(self.d)
        cs, sn = np.cos(th), np.sin(th)

        def rot(v: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.stack([cs * v[0] + sn * v[1], -sn * v[0] + cs * v[1]], axis=-1)

        e = rot(d - c)
        o = B - e - A
        s = np.linalg.norm(o, axis=-1)
        u = o / s[:, None]
        a = (self.l_a**2 - self.l_p**2 + s * s) / (2.0 * s)
        h2 = self.l_a**2 - a * a
        h = np.sqrt(np.where(h2 >= 0, h2, np.nan)) * self.sigma
        n = np.stack([-u[:, 1], u[:, 0]], axis=-1)
        C = A + a[:, None] * u + h[:, None] * n
        return C - rot(c)

    def assembly_margin(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """``h / l_a`` over an array of flexion angles: the distance of the ACL's tibial point
        from the line of the two circle centres, relative to the ACL length. It goes to 0 at a
        toggle (branch) point, where the mechanism locks and the closed form switches branch;
        NaN where the mechanism cannot close."""
        th = np.asarray(theta, dtype=float)
        A, B = np.asarray(self.A), np.asarray(self.B)
        c, d = np.asarray(self.c), np.asarray(self.d)
        cs, sn = np.cos(th), np.sin(th)
        e = np.stack([cs * (d - c)[0] + sn * (d - c)[1], -sn * (d - c)[0] + cs * (d - c)[1]],
                     axis=-1)
        s = np.linalg.norm(B - e - A, axis=-1)
        a = (self.l_a**2 - self.l_p**2 + s * s) / (2.0 * s)
        h2 = self.l_a**2 - a * a
        return np.sqrt(np.where(h2 >= 0, h2, np.nan)) / self.l_a

    def shear_components(self, theta: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                     NDArray[np.float64]]:
        """Anterior components ``u . t`` of the unit link pulls on the tibia (from the tibial
        to the femoral attachment; ``t`` = the tibia's +x axis) for the ACL and the PCL over an
        array of flexion angles. Anatomically the ACL pulls the tibia posteriorly (< 0) and the
        PCL anteriorly (> 0) throughout flexion."""
        th = np.asarray(theta, dtype=float)
        P = self.positions(th)
        cs, sn = np.cos(th), np.sin(th)
        t = np.stack([cs, -sn], axis=-1)

        def pull(F: Vec2, local: Vec2) -> NDArray[np.float64]:
            w = P + np.stack([cs * local[0] + sn * local[1], -sn * local[0] + cs * local[1]],
                             axis=-1)
            u = np.asarray(F) - w
            return (u * t).sum(axis=-1) / np.linalg.norm(u, axis=-1)

        return pull(self.A, self.c), pull(self.B, self.d)

    def instant_centre(self, theta: float) -> Vec2:
        """Crossing of the lines AC and BD [m, femur frame]."""
        ps = self.pose(theta)
        (x1, y1), (x2, y2) = self.A, ps.C
        (x3, y3), (x4, y4) = self.B, ps.D
        den = (x1 - x2) * (y3 - y4) - (y1 - y2) * (x3 - x4)
        t = ((x1 - x3) * (y3 - y4) - (y1 - y3) * (x3 - x4)) / den
        return (x1 + t * (x2 - x1), y1 + t * (y2 - y1))

    def link_directions(self, theta: float) -> tuple[Vec2, Vec2]:
        """Unit vectors from the tibial to the femoral attachment of the ACL and PCL
        (the direction of the pull a tensed link exerts on the tibia)."""
        ps = self.pose(theta)
        ax, ay = self.A[0] - ps.C[0], self.A[1] - ps.C[1]
        bx, by = self.B[0] - ps.D[0], self.B[1] - ps.D[1]
        na, nb = math.hypot(ax, ay), math.hypot(bx, by)
        return (ax / na, ay / na), (bx / nb, by / nb)

    def to_dict(self) -> dict[str, object]:
        return {"A": list(self.A), "B": list(self.B), "c": list(self.c), "d": list(self.d),
                "l_a": self.l_a, "l_p": self.l_p, "sigma": self.sigma}

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> FourBar:
        """A :class:`FourBar` from :meth:`to_dict`'s keys; with a ``path`` entry, the
        :class:`SplineKnee` whose tibia follows the model's own knee functions."""
        if "path" in d:
            return SplineKnee.from_dict(d)
        try:
            return cls(tuple(d["A"]), tuple(d["B"]), tuple(d["c"]),  # type: ignore[arg-type]
                       tuple(d["d"]), float(d["l_a"]), float(d["l_p"]),  # type: ignore[arg-type]
                       float(d.get("sigma", 1.0)))  # type: ignore[arg-type]
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFileError(f"four-bar parameters malformed: {exc!r}; expected keys "
                                 "A, B, c, d, l_a, l_p, sigma") from None


@dataclass(frozen=True)
class SplineKnee(FourBar):
    """A knee whose tibia follows the source model's own knee functions (OpenSim gait2392's
    ``knee_r`` translations, SimmSplines of ``knee_angle_r = -theta``), with the four-bar kept
    for the cruciate ligaments' attachments and directions:

        p(theta) = (t_x(-theta), t_y(-theta)),   p' = -(t_x', t_y'),   p'' = (t_x'', t_y''),
        C(theta) = p + R c,   D(theta) = p + R d                          (femur frame [m])

    The four-bar's links then keep their lengths only approximately (the fit's residual, under
    1 mm for gait2392; :attr:`FourBarPose.residual` reports it): they are the ligaments' lines of
    action, not the joint's kinematics. Muscle lengths and moment arms are then those of the
    OpenSim model (its ``computeMomentArm`` to round-off), where the fitted four-bar's differ by
    2-3 mm for the gastrocnemii and hamstrings in gait (``tests/test_opensim_rra_so.py``).

    Parameters
    ----------
    A, B, c, d, l_a, l_p, sigma : the four-bar (:class:`FourBar`), for the cruciates.
    tx, ty : the tibia origin's x and y in the femur frame [m] as exact piecewise cubics of
        OpenSim's knee angle [rad] (:func:`limb.functions.as_piecewise_cubic`).
    """

    tx: Any = None
    ty: Any = None

    def __post_init__(self) -> None:
        super().__post_init__()
        from limb.functions import PiecewiseCubic

        if not (isinstance(self.tx, PiecewiseCubic) and isinstance(self.ty, PiecewiseCubic)):
            raise ModelFileError("a spline knee needs tx and ty as piecewise cubics (SimmSpline, "
                                 "NaturalCubicSpline, PiecewiseLinear or a Multiplier of one)")

    def pose(self, theta: float) -> FourBarPose:
        """The tibia pose at flexion ``theta`` [rad] from the knee functions."""
        tx, ty = self.tx, self.ty
        x = -theta
        px, py = float(tx.value(x)), float(ty.value(x))
        dpx, dpy = -float(tx.d1(x)), -float(ty.d1(x))
        ddpx, ddpy = float(tx.d2(x)), float(ty.d2(x))
        cs, sn = math.cos(theta), math.sin(theta)
        cx, cy = self.c
        dx, dy = self.d
        Cx, Cy = px + cs * cx + sn * cy, py - sn * cx + cs * cy
        Dx, Dy = px + cs * dx + sn * dy, py - sn * dx + cs * dy
        res = max(abs(math.hypot(Cx - self.A[0], Cy - self.A[1]) - self.l_a),
                  abs(math.hypot(Dx - self.B[0], Dy - self.B[1]) - self.l_p))
        return FourBarPose(theta, (px, py), (dpx, dpy), (ddpx, ddpy), (Cx, Cy), (Dx, Dy), res)

    def positions(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """Tibia origin ``p(theta)`` [m] for an array of flexion angles, shape (n, 2)."""
        x = -np.asarray(theta, dtype=float)
        return np.stack([np.asarray(self.tx.value(x), dtype=float),
                         np.asarray(self.ty.value(x), dtype=float)], axis=-1)

    def four_bar(self) -> FourBar:
        """The fitted four-bar alone (its own closed-form kinematics)."""
        return FourBar(self.A, self.B, self.c, self.d, self.l_a, self.l_p, self.sigma)

    def to_dict(self) -> dict[str, object]:
        d = super().to_dict()
        d["path"] = {"coordinate": "knee_angle (= -knee_flexion)",
                     "x": self.tx.to_dict(), "y": self.ty.to_dict()}
        return d

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> SplineKnee:
        from limb import functions as fn

        base = FourBar.from_dict({k: v for k, v in d.items() if k != "path"})
        try:
            path = d["path"]
            tx = fn.as_piecewise_cubic(fn.from_dict(path["x"]))  # type: ignore[index]
            ty = fn.as_piecewise_cubic(fn.from_dict(path["y"]))  # type: ignore[index]
        except (KeyError, TypeError) as exc:
            raise ModelFileError(f"spline knee 'path' malformed: {exc!r}; expected keys x, y "
                                 "(functions of the knee angle)") from None
        return cls(base.A, base.B, base.c, base.d, base.l_a, base.l_p, base.sigma, tx, ty)

    @classmethod
    def from_functions(cls, fourbar: FourBar, fx: object, fy: object) -> SplineKnee:
        """A spline knee from a fitted four-bar and the model's knee translation functions
        (:mod:`limb.functions`, of OpenSim's knee angle)."""
        from limb import functions as fn

        tx, ty = fn.as_piecewise_cubic(fx), fn.as_piecewise_cubic(fy)  # type: ignore[arg-type]
        if tx is None or ty is None:
            raise ModelFileError("the knee translation functions are not piecewise cubics "
                                 "(SimmSpline, NaturalCubicSpline, PiecewiseLinear, Linear, "
                                 "Constant or a Multiplier of one); use the four-bar knee")
        return cls(fourbar.A, fourbar.B, fourbar.c, fourbar.d, fourbar.l_a, fourbar.l_p,
                   fourbar.sigma, tx, ty)
