"""Knee internal forces from the free body of the tibia (and everything distal to it).

Joint reaction
    In the open chain of the URDF the tibia hangs from the femur by two prismatic joints along
    the femur's x and y axes (``knee_tx``, ``knee_ty``) and the flexion hinge. Their generalized
    forces are the components of the force that crosses the knee. In equilibrium every applied
    generalized force along ``knee_tx``/``knee_ty`` is balanced by the joint structures, so the
    force the tibia receives from the femur (contact plus cruciates), in the femur's sagittal
    plane, is

        R = -(C_txy F + tau_G,txy + tau_Ext,txy [+ tau_I,txy])   [N, femur frame x-y]

    where ``C_txy`` (2 x m) are the muscles' coefficients along the knee translations. The
    moment balance about the knee is the knee row of ``C F = tau_Mus`` (the muscles), so ``R``
    passes through the four-bar's instant centre. The quadriceps' columns are those of their
    patellar links (:mod:`online.patella`: the pull along the patellar ligament that gives
    each muscle's knee moment), not of their last path segment, whose end point on the tibia
    stands for the patella and would load the tibia with the patellofemoral force.

Decomposition (the plateau and the cruciates)
    With the tibial plateau normal ``n`` (the tibia's +y axis) and anterior direction ``t`` (its
    +x axis) — or, with a posterior tibial slope ``alpha`` (``tibial_slope``), those axes
    turned by ``alpha``: ``n = (-sin alpha, cos alpha)``, ``t = (cos alpha, sin alpha)`` in the
    tibia frame, i.e. the angle ``theta - alpha`` in place of ``theta`` below —
    ``R = -N n + T_lig u_lig``: a compressive, frictionless contact force ``N >= 0``
    along the plateau normal and the tension ``T_lig >= 0`` of the cruciate that resists the
    shear, along its link from the tibial to the femoral attachment (``u_acl``, ``u_pcl``). The
    ACL resists anterior tibial shear, the PCL posterior shear: the one whose tension comes out
    non-negative carries it, the other is slack (0). Reported:

    - ``knee_contact_normal_N`` = N (> 0: compression of the plateau);
    - ``knee_contact_tangential_N`` = R . t (> 0: the femur pushes the tibia anteriorly), the
      shear the cruciate carries;
    - ``acl_force_N``, ``pcl_force_N``: link tensions (> 0 tension).

    When neither choice gives a non-negative tension (shear and normal both pulling), the
    solution with the smaller violation is kept and the sample is flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from limb.fourbar import FourBarPose

KNEE_COLUMNS = ("knee_contact_normal_N", "knee_contact_tangential_N", "acl_force_N",
                "pcl_force_N")


def knee_forces(Rx: float, Ry: float, pose: FourBarPose, A: tuple[float, float],
                B: tuple[float, float], tibial_slope: float = 0.0
                ) -> tuple[float, float, float, float, bool]:
    """Decompose the joint reaction ``(Rx, Ry)`` [N, femur frame] at four-bar pose ``pose``,
    the plateau sloping posteriorly by ``tibial_slope`` [rad].

    Returns ``(normal, tangential, acl, pcl, ok)``; ``ok`` is False when no cruciate can carry
    the shear in tension with a compressive contact."""
    th = pose.theta - tibial_slope
    c, s = math.cos(th), math.sin(th)
    nx, ny = s, c  # tibia +y in the femur frame (R = Rz(-theta))
    tx, ty = c, -s  # tibia +x
    tangential = Rx * tx + Ry * ty
    best = None
    for which, (P, Q) in enumerate(((A, pose.C), (B, pose.D))):
        ux, uy = P[0] - Q[0], P[1] - Q[1]
        nrm = math.hypot(ux, uy)
        ux, uy = ux / nrm, uy / nrm
        # [-n, u] [N, T] = R
        det = -nx * uy + ny * ux
        if det == 0.0:
            continue
        N = (Rx * uy - Ry * ux) / det
        T = (-nx * Ry + ny * Rx) / det
        viol = max(0.0, -T) + max(0.0, -N)
        if best is None or viol < best[0]:
            best = (viol, which, N, T)
        if viol == 0.0:
            break
    if best is None:
        return (math.nan, tangential, math.nan, math.nan, False)
    viol, which, N, T = best
    acl, pcl = (T, 0.0) if which == 0 else (0.0, T)
    return (N, tangential, acl, pcl, viol == 0.0)


KNEE_LOAD_COLUMNS = ("knee_contact_normal_BW", "knee_resultant_angle_deg")
"""The knee-load columns for comparison with instrumented implants (:func:`knee_loads`)."""


@dataclass(frozen=True, eq=False)
class KneeLoads:
    """Knee loads for comparison with instrumented implants, per sample.

    Attributes
    ----------
    normal_bw : (N,) ``knee_contact_normal_N / (m g)`` [BW], ``m`` the subject's mass.
    axial : (N,) the reaction's component along the plateau normal, compressive positive,
        ``-R . n`` [N] (the cruciate's pull is part of ``R``: with a tensed cruciate the
        contact normal force exceeds it by ``T (u . n)``).
    shear : (N,) ``R . t`` [N] (= ``knee_contact_tangential_N``).
    resultant_angle_deg : (N,) the angle between the resultant ``R`` the tibia receives
        (contact and ligaments) and the plateau normal, ``atan2(|R . t|, -R . n)`` [deg]
        (0: along the normal, compressive; above 90: the resultant pulls).
    mass : the subject's mass used [kg].
    """

    normal_bw: NDArray[np.float64]
    axial: NDArray[np.float64]
    shear: NDArray[np.float64]
    resultant_angle_deg: NDArray[np.float64]
    mass: float


def _ligament_dir(fourbar: object, theta: float, which: int) -> tuple[float, float]:
    pose = fourbar.pose(theta)  # type: ignore[attr-defined]
    if which == 0:
        ux, uy = fourbar.A[0] - pose.C[0], fourbar.A[1] - pose.C[1]  # type: ignore[attr-defined]
    else:
        ux, uy = fourbar.B[0] - pose.D[0], fourbar.B[1] - pose.D[1]  # type: ignore[attr-defined]
    nrm = math.hypot(ux, uy)
    return ux / nrm, uy / nrm


def _reaction(fourbar: object, theta: float, k: NDArray[np.float64], slope: float = 0.0
              ) -> tuple[float, float, int]:
    """The reaction ``R`` (femur frame) from one row of knee outputs, and the ligament that
    carries the shear (0 ACL, 1 PCL, -1 none); ``slope`` the plateau's [rad]."""
    c, s = math.cos(theta - slope), math.sin(theta - slope)
    nx, ny = s, c
    which = 1 if k[3] != 0.0 else 0 if k[2] != 0.0 else -1
    if which < 0:  # no ligament: R = -N n + shear t
        tx, ty = c, -s
        return -k[0] * nx + k[1] * tx, -k[0] * ny + k[1] * ty, -1
    ux, uy = _ligament_dir(fourbar, theta, which)
    T = k[2] if which == 0 else k[3]
    return -k[0] * nx + T * ux, -k[0] * ny + T * uy, which


def _axial(fourbar: object, th: NDArray[np.float64], kn: NDArray[np.float64], slope: float
           ) -> NDArray[np.float64]:
    """``-R . n`` of :func:`_reaction` over arrays (N,) and (N, 4) of finite values: the
    links' tibial points ``C = p + R c``, ``D = p + R d`` from the knee's ``positions``
    (the four-bar's closure or the spline knee's path) instead of a pose per sample (a
    million samples: 0.3 against ~20 s)."""
    fb: Any = fourbar
    P = fb.positions(th)
    cs, sn = np.cos(th), np.sin(th)
    (cx, cy), (dx, dy) = fb.c, fb.d
    ax, ay = fb.A[0] - (P[:, 0] + cs * cx + sn * cy), fb.A[1] - (P[:, 1] - sn * cx + cs * cy)
    bx, by = fb.B[0] - (P[:, 0] + cs * dx + sn * dy), fb.B[1] - (P[:, 1] - sn * dx + cs * dy)
    na, nb = np.hypot(ax, ay), np.hypot(bx, by)
    pcl = kn[:, 3] != 0.0
    acl = ~pcl & (kn[:, 2] != 0.0)
    tp = th - slope
    c, s = np.cos(tp), np.sin(tp)
    # R = -N n + (T u for the tensed cruciate, else the shear along t); axial = -R . n
    T = np.where(pcl, kn[:, 3], kn[:, 2])
    with np.errstate(invalid="ignore", divide="ignore"):
        ux = np.where(pcl, bx / nb, ax / na)
        uy = np.where(pcl, by / nb, ay / na)
    lig = pcl | acl
    Rx = -kn[:, 0] * s + np.where(lig, T * ux, kn[:, 1] * c)
    Ry = -kn[:, 0] * c + np.where(lig, T * uy, -kn[:, 1] * s)
    return -(Rx * s + Ry * c)  # type: ignore[no-any-return]


def knee_loads(fourbar: object, theta: NDArray[np.float64], knee: NDArray[np.float64],
               mass: float, tibial_slope: float = 0.0) -> KneeLoads:
    """The implant-comparison loads of a trial's knee outputs (:class:`KneeLoads`).

    Parameters
    ----------
    fourbar : the model's four-bar (:attr:`limb.model.LimbModel.fourbar`), for the links.
    theta : (N,) knee flexion [rad].
    knee : (N, 4) the knee outputs (:data:`KNEE_COLUMNS`) [N].
    mass : the subject's mass [kg] (> 0).
    tibial_slope : the plateau's posterior slope [rad] (the estimate's): ``n`` and ``t`` are
        the plateau's.

    Returns
    -------
    :class:`KneeLoads`.

    Raises
    ------
    InputError : ``mass`` not a positive number, or shapes that do not agree.
    """
    from limb.conventions import GRAVITY
    from limb.errors import InputError

    if not (mass > 0 and math.isfinite(mass)):
        raise InputError(f"mass = {mass!r} kg must be a positive number (the subject's, for "
                         "the loads in body weights)")
    th = np.asarray(theta, dtype=float)
    kn = np.asarray(knee, dtype=float)
    if kn.shape != (th.size, 4):
        raise InputError(f"knee outputs {kn.shape} and {th.size} flexion angles do not agree")
    ok = np.isfinite(kn).all(axis=1) & np.isfinite(th)
    axial = _axial(fourbar, np.where(ok, th, 0.0), np.where(ok[:, None], kn, 0.0),
                   tibial_slope)
    axial[~ok] = np.nan
    shear = kn[:, 1].copy()
    angle = np.degrees(np.arctan2(np.abs(shear), axial))
    return KneeLoads(kn[:, 0] / (mass * GRAVITY), axial, shear, angle, float(mass))


@dataclass(frozen=True, eq=False)
class ContactBreakdown:
    """The contact normal force split into its sources, per sample: the force is linear in
    the reaction ``R`` (for the ligament that carries the shear), so each source's share is
    that of its own pull on the tibia, and they sum to ``total``.

    Attributes
    ----------
    names : (m,) the muscles.
    muscles : (N, m) each muscle's share [N] (``knee_contact_<muscle>_N``).
    gravity : (N,) the weight of the shank and foot [N].
    external : (N,) the external load on the foot [N].
    inertial : (N,) the inertial forces of the shank and foot [N] (what remains of the
        generalized forces; 0 in quasi-static trials).
    ligament_axial : (N,) the tensed cruciate's pull along the plateau normal, ``T (u . n)``
        [N]: included in the shares above (it is the contact's answer to their shear), given
        apart to show how much of the contact force the cruciate split adds to the axial load.
    total : (N,) ``knee_contact_normal_N`` [N].
    """

    names: tuple[str, ...]
    muscles: NDArray[np.float64]
    gravity: NDArray[np.float64]
    external: NDArray[np.float64]
    inertial: NDArray[np.float64]
    ligament_axial: NDArray[np.float64]
    total: NDArray[np.float64]

    def group(self, muscles: tuple[str, ...]) -> NDArray[np.float64]:
        """The summed share of some muscles (N,) [N] (names absent from the model count 0)."""
        idx = [self.names.index(n) for n in muscles if n in self.names]
        return self.muscles[:, idx].sum(axis=1)

    def columns(self) -> tuple[list[str], NDArray[np.float64]]:
        """``knee_contact_<muscle>_N``, then ``knee_contact_gravity_N``,
        ``knee_contact_external_N``, ``knee_contact_inertial_N``,
        ``knee_contact_ligament_axial_N`` (N, m + 4) [N]."""
        labels = [f"knee_contact_{n}_N" for n in self.names]
        labels += ["knee_contact_gravity_N", "knee_contact_external_N",
                   "knee_contact_inertial_N", "knee_contact_ligament_axial_N"]
        data = np.column_stack([self.muscles, self.gravity, self.external, self.inertial,
                                self.ligament_axial])
        return labels, data


def contact_breakdown(model: Any, links: Any, Q: NDArray[np.float64],
                      forces: NDArray[np.float64], knee: NDArray[np.float64],
                      femur_rotation: NDArray[np.float64], force: NDArray[np.float64],
                      tibial_slope: float = 0.0) -> ContactBreakdown:
    """Split each sample's contact normal force into its sources (:class:`ContactBreakdown`).

    The reaction the tibia receives is ``R = -(C_txy F + tau_txy)`` (:mod:`online.knee`; the
    quadriceps' columns those of their patellar links). Its generalized forces ``tau_txy``
    along the knee translations (the femur's x and y) are split into the shank and foot's
    weight ``m_d (R_f^T g)_xy``, the foot load ``(R_f^T F)_xy`` and the rest (inertial). The
    contact normal force is ``N = (R_x u_y - R_y u_x) / det`` for the tensed cruciate's
    direction ``u`` (``-R . n`` without one), applied to each source's ``R``.

    Parameters
    ----------
    model : the :class:`limb.model.LimbModel` of the estimate (fixed base).
    links : its patellar links (:class:`online.patella.PatellarLinks`; ``no_links`` for the
        raw segments).
    Q : (N, n) coordinates [rad]; forces : (N, m) muscle forces [N]; knee : (N, 4) the knee
        outputs [N].
    femur_rotation : (N, 3, 3) the femur's orientation in the frame of ``force`` and of
        gravity (the world: the pelvis frame for a fixed base, the ground for a floating one).
    force : (N, 3) the external force on the foot in that frame [N].
    tibial_slope : the plateau's posterior slope [rad] (the estimate's).

    Returns
    -------
    :class:`ContactBreakdown`.
    """
    from limb.paths import MusclePaths

    m_model = model
    paths = MusclePaths(m_model)
    geo = None
    try:
        from online.geometry import CompiledGeometry, GeometryArrays

        if GeometryArrays.supported(paths):
            geo = CompiledGeometry(paths)
    except ImportError:  # pragma: no cover
        geo = None
    pm = m_model.pin_model
    jtx = pm.getJointId("knee_tx")
    distal = sum(pm.inertias[j].mass for j in pm.subtrees[jtx])
    g = np.asarray(m_model.gravity, dtype=float)
    fb = m_model.fourbar
    ki = m_model.knee_index
    N, m = forces.shape
    out_m = np.full((N, m), np.nan)
    grav = np.full(N, np.nan)
    ext = np.full(N, np.nan)
    inert = np.full(N, np.nan)
    lig = np.full(N, np.nan)
    for i in range(N):
        q = Q[i]
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(knee[i]))
                and np.all(np.isfinite(forces[i]))):
            continue
        theta = float(q[ki])
        if geo is not None:
            _, C, T = geo.at(q)
        else:
            gg = paths.at(q, check=False)
            C, T = gg.C, gg.C_knee_translation
        Tc = links.corrected(C[ki], T, theta)
        Rx, Ry, which = _reaction(fb, theta, knee[i], tibial_slope)
        c, s = math.cos(theta - tibial_slope), math.sin(theta - tibial_slope)
        nx, ny = s, c
        # N is linear in R: N = ax R_x + ay R_y for the ligament that carries the shear
        if which < 0:
            ax, ay = -nx, -ny
            lig[i] = 0.0
        else:
            ux, uy = _ligament_dir(fb, theta, which)
            det = -nx * uy + ny * ux
            ax, ay = uy / det, -ux / det
            Tl = knee[i, 2] if which == 0 else knee[i, 3]
            lig[i] = Tl * (ux * nx + uy * ny)
        F = forces[i]
        RmX = -Tc[0] * F
        RmY = -Tc[1] * F
        out_m[i] = ax * RmX + ay * RmY
        tf = np.array([RmX.sum() - Rx, RmY.sum() - Ry])  # tau_txy: R = -(C_txy F + tau_txy)
        Rf = femur_rotation[i]
        tg = distal * (Rf.T @ g)[:2]
        te = (Rf.T @ np.asarray(force[i], dtype=float))[:2] if np.all(
            np.isfinite(force[i])) else np.zeros(2)
        ti = tf - tg - te
        grav[i] = -(ax * tg[0] + ay * tg[1])
        ext[i] = -(ax * te[0] + ay * te[1])
        inert[i] = -(ax * ti[0] + ay * ti[1])
    return ContactBreakdown(tuple(m_model.muscles.names), out_m, grav, ext, inert, lig,
                            np.asarray(knee[:, 0], dtype=float).copy())


def femur_rotations(model: object, Q: NDArray[np.float64]) -> NDArray[np.float64]:
    """The femur's orientation in the world frame for each row of ``Q`` (N, 3, 3) [-]: of the
    fixed-base limb (world = pelvis) or, for a floating-base model, with the six pelvis
    coordinates first (world = ground). Rows with non-finite coordinates are NaN.

    Parameters
    ----------
    model : a :class:`limb.model.LimbModel` (fixed or floating base).
    Q : (N, model.n) its coordinates [rad, m].

    Returns
    -------
    (N, 3, 3) float64.
    """
    out = np.full((Q.shape[0], 3, 3), np.nan)
    for i, q in enumerate(np.asarray(Q, dtype=float)):
        if np.all(np.isfinite(q)):
            cfg = model.configuration(q, check=False)  # type: ignore[attr-defined]
            out[i] = cfg.body_placement("femur_r").rotation
    return out
