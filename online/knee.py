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
    +x axis), ``R = -N n + T_lig u_lig``: a compressive, frictionless contact force ``N >= 0``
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

from limb.fourbar import FourBarPose

KNEE_COLUMNS = ("knee_contact_normal_N", "knee_contact_tangential_N", "acl_force_N",
                "pcl_force_N")


def knee_forces(Rx: float, Ry: float, pose: FourBarPose, A: tuple[float, float],
                B: tuple[float, float]) -> tuple[float, float, float, float, bool]:
    """Decompose the joint reaction ``(Rx, Ry)`` [N, femur frame] at four-bar pose ``pose``.

    Returns ``(normal, tangential, acl, pcl, ok)``; ``ok`` is False when no cruciate can carry
    the shear in tension with a compressive contact."""
    th = pose.theta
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
