"""Compiled serial-chain kinematics for the batch API (no Python call per sample).

The limb's Pinocchio model is a serial chain of 1-DOF joints (revolute or prismatic, any
axis). For joint ``k`` with world axis ``s_k`` and origin ``o_k`` (from forward kinematics), the
generalized force of a force ``f`` applied at the world point ``x`` on a body the joint moves is

    revolute:   tau_k = s_k . ((x - o_k) x f)     prismatic:  tau_k = s_k . f

and of a free moment ``M``: ``s_k . M`` (revolute only). So, in the open-chain coordinates,

    tau_G,k   = sum_{bodies b moved by k} s_k . ((c_b - o_k) x m_b g)    (= -g_pin(q_full))
    tau_Ext,k = s_k . ((P - o_k) x F + M)   (k supports the foot)

which :func:`tau_full` evaluates for one sample; tested against Pinocchio. :func:`inertial`
gives the inertial generalized forces ``rnea(q, v, a) - g(q)`` by the recursive Newton-Euler
algorithm in the world frame (also tested against Pinocchio).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from limb.errors import ModelFileError
from limb.layout import Bundle, array_field, scalar_field
from online.jit import kernel_jit
from online.kernel import fourbar_ddp

_jit = kernel_jit()
_jit_inline = kernel_jit(inline=True)


@dataclass(frozen=True, eq=False)
class ChainArrays(Bundle):
    """Packed constants of a Pinocchio model made of 1-DOF joints (``nj = njoints - 1``
    joints, one velocity each, in order), from :meth:`from_model`.

    ``parent`` (nj,) chain index of each joint's parent (-1: the base); ``R0`` (nj, 3, 3),
    ``p0`` (nj, 3) [m] the joint placements in their parents; ``axis`` (nj, 3) the joint axis
    (unit; rotation axis or translation direction), ``revolute`` (nj,); ``mass`` (nj,) [kg],
    ``com`` (nj, 3) [m] and ``inertia`` (nj, 3, 3) [kg m^2] (about the centre of mass, joint
    frame) of each joint's body; ``supports`` (nj, nj): joint k moves joint j's body; ``foot``
    the chain index of the joint carrying the external load; ``gravity`` (3,) [m/s^2]."""

    name = "chain"
    parent: NDArray[np.int64] = array_field("int64", 1)
    R0: NDArray[np.float64] = array_field("float64", 3)
    p0: NDArray[np.float64] = array_field("float64", 2)
    axis: NDArray[np.float64] = array_field("float64", 2)
    revolute: NDArray[np.bool_] = array_field("bool", 1)
    mass: NDArray[np.float64] = array_field("float64", 1)
    com: NDArray[np.float64] = array_field("float64", 2)
    inertia: NDArray[np.float64] = array_field("float64", 3)
    supports: NDArray[np.bool_] = array_field("bool", 2)
    foot: int = scalar_field("int64")
    gravity: NDArray[np.float64] = array_field("float64", 1)
    nj: int = 0

    @classmethod
    def from_model(cls, pm: pin.Model, foot_joint: int) -> ChainArrays:
        """The chain of ``pm`` with the external load on the body of joint ``foot_joint``
        (a Pinocchio joint id). Raises :class:`~limb.errors.ModelFileError` when a joint has
        more than one degree of freedom."""
        nj = pm.njoints - 1
        if pm.nv != nj or pm.nq != nj:
            raise ModelFileError(
                f"the chain kernels need a model of 1-DOF joints; this one has {nj} joints, "
                f"nq = {pm.nq}, nv = {pm.nv} (use a fixed-base LimbModel)")
        parent = np.array([pm.parents[j] - 1 for j in range(1, nj + 1)], dtype=np.int64)
        R0 = np.array([pm.jointPlacements[j].rotation for j in range(1, nj + 1)])
        p0 = np.array([pm.jointPlacements[j].translation for j in range(1, nj + 1)])
        data = pm.createData()
        q0 = pin.neutral(pm)
        axis = np.zeros((nj, 3))
        revolute = np.zeros(nj, dtype=np.bool_)
        for j in range(1, nj + 1):
            S = pin.computeJointJacobian(pm, data, q0, j)[:, pm.joints[j].idx_v]
            if np.linalg.norm(S[3:]) > 0.5:
                axis[j - 1] = S[3:]
                revolute[j - 1] = True
            else:
                axis[j - 1] = S[:3]
        mass = np.array([pm.inertias[j].mass for j in range(1, nj + 1)])
        com = np.array([pm.inertias[j].lever for j in range(1, nj + 1)])
        inertia = np.array([pm.inertias[j].inertia for j in range(1, nj + 1)])
        sup = np.zeros((nj, nj), dtype=np.bool_)
        for j in range(1, nj + 1):
            for k in pm.supports[j]:
                if k > 0:
                    sup[k - 1, j - 1] = True
        g = pm.gravity.linear
        return cls(parent, np.ascontiguousarray(R0), np.ascontiguousarray(p0), axis, revolute,
                   mass, np.ascontiguousarray(com), np.ascontiguousarray(inertia), sup,
                   int(foot_joint - 1), np.array([g[0], g[1], g[2]]), nj)


@_jit_inline
def forward(q, parent, R0, p0, axis, revolute, Rw, ow):  # type: ignore[no-untyped-def]
    """World rotation ``Rw[j]`` and origin ``ow[j]`` of every joint frame at ``q``:
    ``oMi[j] = oMi[parent] (R0_j, p0_j) (R_joint(q_j), d_joint(q_j))``. Scalar temporaries
    only (no allocation)."""
    nj = q.shape[0]
    for j in range(nj):
        a0, a1, a2 = axis[j, 0], axis[j, 1], axis[j, 2]
        if revolute[j]:
            # Rodrigues: R = c I + s [a]x + (1 - c) a a^T
            c, s = math.cos(q[j]), math.sin(q[j])
            t = 1.0 - c
            l00, l01, l02 = c + a0 * a0 * t, a0 * a1 * t - a2 * s, a0 * a2 * t + a1 * s
            l10, l11, l12 = a1 * a0 * t + a2 * s, c + a1 * a1 * t, a1 * a2 * t - a0 * s
            l20, l21, l22 = a2 * a0 * t - a1 * s, a2 * a1 * t + a0 * s, c + a2 * a2 * t
            d0 = d1 = d2 = 0.0
        else:
            l00, l01, l02 = 1.0, 0.0, 0.0
            l10, l11, l12 = 0.0, 1.0, 0.0
            l20, l21, l22 = 0.0, 0.0, 1.0
            d0, d1, d2 = a0 * q[j], a1 * q[j], a2 * q[j]
        # A = R0 L, b = p0 + R0 d (the joint frame in its parent joint's frame)
        r00, r01, r02 = R0[j, 0, 0], R0[j, 0, 1], R0[j, 0, 2]
        r10, r11, r12 = R0[j, 1, 0], R0[j, 1, 1], R0[j, 1, 2]
        r20, r21, r22 = R0[j, 2, 0], R0[j, 2, 1], R0[j, 2, 2]
        A00 = r00 * l00 + r01 * l10 + r02 * l20
        A01 = r00 * l01 + r01 * l11 + r02 * l21
        A02 = r00 * l02 + r01 * l12 + r02 * l22
        A10 = r10 * l00 + r11 * l10 + r12 * l20
        A11 = r10 * l01 + r11 * l11 + r12 * l21
        A12 = r10 * l02 + r11 * l12 + r12 * l22
        A20 = r20 * l00 + r21 * l10 + r22 * l20
        A21 = r20 * l01 + r21 * l11 + r22 * l21
        A22 = r20 * l02 + r21 * l12 + r22 * l22
        b0 = p0[j, 0] + r00 * d0 + r01 * d1 + r02 * d2
        b1 = p0[j, 1] + r10 * d0 + r11 * d1 + r12 * d2
        b2 = p0[j, 2] + r20 * d0 + r21 * d1 + r22 * d2
        pj = parent[j]
        if pj < 0:
            ow[j, 0], ow[j, 1], ow[j, 2] = b0, b1, b2
            Rw[j, 0, 0], Rw[j, 0, 1], Rw[j, 0, 2] = A00, A01, A02
            Rw[j, 1, 0], Rw[j, 1, 1], Rw[j, 1, 2] = A10, A11, A12
            Rw[j, 2, 0], Rw[j, 2, 1], Rw[j, 2, 2] = A20, A21, A22
        else:
            for r in range(3):
                P0, P1, P2 = Rw[pj, r, 0], Rw[pj, r, 1], Rw[pj, r, 2]
                ow[j, r] = ow[pj, r] + P0 * b0 + P1 * b1 + P2 * b2
                Rw[j, r, 0] = P0 * A00 + P1 * A10 + P2 * A20
                Rw[j, r, 1] = P0 * A01 + P1 * A11 + P2 * A21
                Rw[j, r, 2] = P0 * A02 + P1 * A12 + P2 * A22


@_jit_inline
def tau_full(q, F, P, M, parent, R0, p0, axis, revolute, mass, com, supports, foot, gravity,
             Rw, ow, out):  # type: ignore[no-untyped-def]
    """Open-chain ``tau_G + tau_Ext`` at ``q`` (see the module documentation). On a serial
    chain (``parent[j] = j - 1``, a leg's; then joint ``k`` moves the bodies ``j >= k``,
    ``supports[k, j] = j >= k`` as :meth:`ChainArrays.from_model` builds it) the gravity
    term is summed from the foot up, in O(nj)::

        revolute:   tau_G,k = s_k . ((S_k - M_k o_k) x g)
        prismatic:  tau_G,k = M_k (s_k . g)
        S_k = sum_{j >= k} m_j c_j,   M_k = sum_{j >= k} m_j

    (each body's centre of mass transformed once instead of once per joint that moves it:
    0.15 us of the closed-form tick on the development VM); otherwise joint by joint."""
    forward(q, parent, R0, p0, axis, revolute, Rw, ow)
    nj = q.shape[0]
    serial = True
    for j in range(nj):
        if parent[j] != j - 1:
            serial = False
    if serial:
        g0, g1, g2 = gravity[0], gravity[1], gravity[2]
        S0 = S1 = S2 = Mt = 0.0
        for k in range(nj - 1, -1, -1):
            m = mass[k]
            if m != 0.0:
                S0 += m * (ow[k, 0] + Rw[k, 0, 0] * com[k, 0] + Rw[k, 0, 1] * com[k, 1]
                           + Rw[k, 0, 2] * com[k, 2])
                S1 += m * (ow[k, 1] + Rw[k, 1, 0] * com[k, 0] + Rw[k, 1, 1] * com[k, 1]
                           + Rw[k, 1, 2] * com[k, 2])
                S2 += m * (ow[k, 2] + Rw[k, 2, 0] * com[k, 0] + Rw[k, 2, 1] * com[k, 1]
                           + Rw[k, 2, 2] * com[k, 2])
                Mt += m
            s0 = Rw[k, 0, 0] * axis[k, 0] + Rw[k, 0, 1] * axis[k, 1] + Rw[k, 0, 2] * axis[k, 2]
            s1 = Rw[k, 1, 0] * axis[k, 0] + Rw[k, 1, 1] * axis[k, 1] + Rw[k, 1, 2] * axis[k, 2]
            s2 = Rw[k, 2, 0] * axis[k, 0] + Rw[k, 2, 1] * axis[k, 1] + Rw[k, 2, 2] * axis[k, 2]
            o0, o1, o2 = ow[k, 0], ow[k, 1], ow[k, 2]
            if revolute[k]:
                x0, x1, x2 = S0 - Mt * o0, S1 - Mt * o1, S2 - Mt * o2
                t = (s0 * (x1 * g2 - x2 * g1) + s1 * (x2 * g0 - x0 * g2)
                     + s2 * (x0 * g1 - x1 * g0))
            else:
                t = Mt * (s0 * g0 + s1 * g1 + s2 * g2)
            if supports[k, foot]:
                if revolute[k]:
                    x0, x1, x2 = P[0] - o0, P[1] - o1, P[2] - o2
                    t += (s0 * (x1 * F[2] - x2 * F[1] + M[0])
                          + s1 * (x2 * F[0] - x0 * F[2] + M[1])
                          + s2 * (x0 * F[1] - x1 * F[0] + M[2]))
                else:
                    t += s0 * F[0] + s1 * F[1] + s2 * F[2]
            out[k] = t
        return
    for k in range(nj):
        s0 = Rw[k, 0, 0] * axis[k, 0] + Rw[k, 0, 1] * axis[k, 1] + Rw[k, 0, 2] * axis[k, 2]
        s1 = Rw[k, 1, 0] * axis[k, 0] + Rw[k, 1, 1] * axis[k, 1] + Rw[k, 1, 2] * axis[k, 2]
        s2 = Rw[k, 2, 0] * axis[k, 0] + Rw[k, 2, 1] * axis[k, 1] + Rw[k, 2, 2] * axis[k, 2]
        o0, o1, o2 = ow[k, 0], ow[k, 1], ow[k, 2]
        t = 0.0
        for j in range(nj):
            if not supports[k, j] or mass[j] == 0.0:
                continue
            f0, f1, f2 = mass[j] * gravity[0], mass[j] * gravity[1], mass[j] * gravity[2]
            if revolute[k]:
                # world centre of mass of body j, relative to joint k's origin
                x0 = ow[j, 0] + Rw[j, 0, 0] * com[j, 0] + Rw[j, 0, 1] * com[j, 1] \
                    + Rw[j, 0, 2] * com[j, 2] - o0
                x1 = ow[j, 1] + Rw[j, 1, 0] * com[j, 0] + Rw[j, 1, 1] * com[j, 1] \
                    + Rw[j, 1, 2] * com[j, 2] - o1
                x2 = ow[j, 2] + Rw[j, 2, 0] * com[j, 0] + Rw[j, 2, 1] * com[j, 1] \
                    + Rw[j, 2, 2] * com[j, 2] - o2
                t += (s0 * (x1 * f2 - x2 * f1) + s1 * (x2 * f0 - x0 * f2)
                      + s2 * (x0 * f1 - x1 * f0))
            else:
                t += s0 * f0 + s1 * f1 + s2 * f2
        if supports[k, foot]:
            if revolute[k]:
                x0, x1, x2 = P[0] - o0, P[1] - o1, P[2] - o2
                t += (s0 * (x1 * F[2] - x2 * F[1] + M[0]) + s1 * (x2 * F[0] - x0 * F[2] + M[1])
                      + s2 * (x0 * F[1] - x1 * F[0] + M[2]))
            else:
                t += s0 * F[0] + s1 * F[1] + s2 * F[2]
        out[k] = t


@_jit
def inertial(v, a, parent, axis, revolute, mass, com, inertia, Rw, ow, W, out):  # type: ignore[no-untyped-def]  # noqa: E501
    """Open-chain inertial generalized forces ``out = M(q) a + C(q, v) v`` (Pinocchio's
    ``rnea(q, v, a) - g(q)``) with ``Rw``, ``ow`` from :func:`forward` at ``q`` and the fixed
    base at rest. ``W`` (nj, 18) scratch. Forward pass, joint ``j`` of parent ``p`` (world
    axis ``s``, ``r = o_j - o_p``):

        revolute:  w_j = w_p + s v_j,  al_j = al_p + s a_j + w_p x s v_j,
                   acc_j = acc_p + al_p x r + w_p x (w_p x r)
        prismatic: w_j = w_p,  al_j = al_p,
                   acc_j = acc_p + al_p x r + w_p x (w_p x r) + s a_j + 2 w_p x s v_j

    body ``j`` (centre ``c = o_j + R_j com_j``, ``rho = c - o_j``, ``I = R_j I_j R_j^T``):
    ``f = m (acc_j + al_j x rho + w_j x (w_j x rho))``, moment about ``o_j``
    ``n = I al_j + w_j x I w_j + rho x f``; backward pass ``f_p += f_j``,
    ``n_p += n_j + r x f_j``; ``out_j = s . n_j`` (revolute) or ``s . f_j`` (prismatic)."""
    nj = v.shape[0]
    for j in range(nj):
        s0 = Rw[j, 0, 0] * axis[j, 0] + Rw[j, 0, 1] * axis[j, 1] + Rw[j, 0, 2] * axis[j, 2]
        s1 = Rw[j, 1, 0] * axis[j, 0] + Rw[j, 1, 1] * axis[j, 1] + Rw[j, 1, 2] * axis[j, 2]
        s2 = Rw[j, 2, 0] * axis[j, 0] + Rw[j, 2, 1] * axis[j, 1] + Rw[j, 2, 2] * axis[j, 2]
        W[j, 15], W[j, 16], W[j, 17] = s0, s1, s2
        p = parent[j]
        if p < 0:
            w0 = w1 = w2 = 0.0
            l0 = l1 = l2 = 0.0
            c0 = c1 = c2 = 0.0
            r0, r1, r2 = 0.0, 0.0, 0.0
        else:
            w0, w1, w2 = W[p, 0], W[p, 1], W[p, 2]
            l0, l1, l2 = W[p, 3], W[p, 4], W[p, 5]
            c0, c1, c2 = W[p, 6], W[p, 7], W[p, 8]
            r0, r1, r2 = ow[j, 0] - ow[p, 0], ow[j, 1] - ow[p, 1], ow[j, 2] - ow[p, 2]
        # acc_j = acc_p + al_p x r + w_p x (w_p x r)
        x0, x1, x2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0
        c0 += l1 * r2 - l2 * r1 + w1 * x2 - w2 * x1
        c1 += l2 * r0 - l0 * r2 + w2 * x0 - w0 * x2
        c2 += l0 * r1 - l1 * r0 + w0 * x1 - w1 * x0
        qd, qdd = v[j], a[j]
        if revolute[j]:
            l0 += s0 * qdd + (w1 * s2 - w2 * s1) * qd
            l1 += s1 * qdd + (w2 * s0 - w0 * s2) * qd
            l2 += s2 * qdd + (w0 * s1 - w1 * s0) * qd
            w0 += s0 * qd
            w1 += s1 * qd
            w2 += s2 * qd
        else:
            c0 += s0 * qdd + 2.0 * (w1 * s2 - w2 * s1) * qd
            c1 += s1 * qdd + 2.0 * (w2 * s0 - w0 * s2) * qd
            c2 += s2 * qdd + 2.0 * (w0 * s1 - w1 * s0) * qd
        W[j, 0], W[j, 1], W[j, 2] = w0, w1, w2
        W[j, 3], W[j, 4], W[j, 5] = l0, l1, l2
        W[j, 6], W[j, 7], W[j, 8] = c0, c1, c2
        # the body: f and its moment about o_j
        m = mass[j]
        h0 = Rw[j, 0, 0] * com[j, 0] + Rw[j, 0, 1] * com[j, 1] + Rw[j, 0, 2] * com[j, 2]
        h1 = Rw[j, 1, 0] * com[j, 0] + Rw[j, 1, 1] * com[j, 1] + Rw[j, 1, 2] * com[j, 2]
        h2 = Rw[j, 2, 0] * com[j, 0] + Rw[j, 2, 1] * com[j, 1] + Rw[j, 2, 2] * com[j, 2]
        x0, x1, x2 = w1 * h2 - w2 * h1, w2 * h0 - w0 * h2, w0 * h1 - w1 * h0
        f0 = m * (c0 + l1 * h2 - l2 * h1 + w1 * x2 - w2 * x1)
        f1 = m * (c1 + l2 * h0 - l0 * h2 + w2 * x0 - w0 * x2)
        f2 = m * (c2 + l0 * h1 - l1 * h0 + w0 * x1 - w1 * x0)
        # I in the joint frame: b = R^T w, e = R^T al; world I w = R (I b), I al = R (I e)
        b0 = Rw[j, 0, 0] * w0 + Rw[j, 1, 0] * w1 + Rw[j, 2, 0] * w2
        b1 = Rw[j, 0, 1] * w0 + Rw[j, 1, 1] * w1 + Rw[j, 2, 1] * w2
        b2 = Rw[j, 0, 2] * w0 + Rw[j, 1, 2] * w1 + Rw[j, 2, 2] * w2
        e0 = Rw[j, 0, 0] * l0 + Rw[j, 1, 0] * l1 + Rw[j, 2, 0] * l2
        e1 = Rw[j, 0, 1] * l0 + Rw[j, 1, 1] * l1 + Rw[j, 2, 1] * l2
        e2 = Rw[j, 0, 2] * l0 + Rw[j, 1, 2] * l1 + Rw[j, 2, 2] * l2
        ib0 = inertia[j, 0, 0] * b0 + inertia[j, 0, 1] * b1 + inertia[j, 0, 2] * b2
        ib1 = inertia[j, 1, 0] * b0 + inertia[j, 1, 1] * b1 + inertia[j, 1, 2] * b2
        ib2 = inertia[j, 2, 0] * b0 + inertia[j, 2, 1] * b1 + inertia[j, 2, 2] * b2
        ie0 = inertia[j, 0, 0] * e0 + inertia[j, 0, 1] * e1 + inertia[j, 0, 2] * e2
        ie1 = inertia[j, 1, 0] * e0 + inertia[j, 1, 1] * e1 + inertia[j, 1, 2] * e2
        ie2 = inertia[j, 2, 0] * e0 + inertia[j, 2, 1] * e1 + inertia[j, 2, 2] * e2
        # local: n_c = I e + b x I b, then to world
        k0 = ie0 + b1 * ib2 - b2 * ib1
        k1 = ie1 + b2 * ib0 - b0 * ib2
        k2 = ie2 + b0 * ib1 - b1 * ib0
        n0 = Rw[j, 0, 0] * k0 + Rw[j, 0, 1] * k1 + Rw[j, 0, 2] * k2 + h1 * f2 - h2 * f1
        n1 = Rw[j, 1, 0] * k0 + Rw[j, 1, 1] * k1 + Rw[j, 1, 2] * k2 + h2 * f0 - h0 * f2
        n2 = Rw[j, 2, 0] * k0 + Rw[j, 2, 1] * k1 + Rw[j, 2, 2] * k2 + h0 * f1 - h1 * f0
        W[j, 9], W[j, 10], W[j, 11] = f0, f1, f2
        W[j, 12], W[j, 13], W[j, 14] = n0, n1, n2
    for j in range(nj - 1, -1, -1):
        f0, f1, f2 = W[j, 9], W[j, 10], W[j, 11]
        n0, n1, n2 = W[j, 12], W[j, 13], W[j, 14]
        if revolute[j]:
            out[j] = W[j, 15] * n0 + W[j, 16] * n1 + W[j, 17] * n2
        else:
            out[j] = W[j, 15] * f0 + W[j, 16] * f1 + W[j, 17] * f2
        p = parent[j]
        if p >= 0:
            r0, r1, r2 = ow[j, 0] - ow[p, 0], ow[j, 1] - ow[p, 1], ow[j, 2] - ow[p, 2]
            W[p, 9] += f0
            W[p, 10] += f1
            W[p, 11] += f2
            W[p, 12] += n0 + r1 * f2 - r2 * f1
            W[p, 13] += n1 + r2 * f0 - r0 * f2
            W[p, 14] += n2 + r0 * f1 - r1 * f0


def tau_full_py(chain: ChainArrays, q_full: NDArray[np.float64], F: NDArray[np.float64],
                P: NDArray[np.float64], M: NDArray[np.float64]) -> NDArray[np.float64]:
    """Convenience wrapper of :func:`tau_full` for one sample."""
    nj = chain.nj
    out = np.zeros(nj)
    tau_full(q_full, F, P, M, chain.parent, chain.R0, chain.p0, chain.axis, chain.revolute,
             chain.mass, chain.com, chain.supports, chain.foot, chain.gravity,
             np.zeros((nj, 3, 3)), np.zeros((nj, 3)), out)
    return out


@_jit
def subtract_inertial(v, a, q_knee, v_cols, knee_index, iv_tx, iv_ty, fb, pose, parent, axis,  # type: ignore[no-untyped-def]  # noqa: E501
                      revolute, mass, com, inertia, Rw, ow, W, vf, af, ti, tf):
    """``tf -= M(q) a_full + C v_full`` for the independent velocities ``v`` and
    accelerations ``a`` (n,) [rad/s, rad/s^2]: the open chain's ``v_full = G v`` and
    ``a_full = G a + dG/dq v v`` through the four-bar's tibia translation (``pose`` from
    :func:`online.kernel.fourbar_pose` at ``q_knee``, its second derivative
    :func:`online.kernel.fourbar_ddp`), then :func:`inertial` with the frames ``Rw``, ``ow``
    already at ``q``. ``vf``, ``af`` (nv,) and ``ti`` (nv,) scratch, ``W`` as
    :func:`inertial`'s."""
    for k in range(vf.shape[0]):
        vf[k] = 0.0
        af[k] = 0.0
    for k in range(v.shape[0]):
        vf[v_cols[k]] = v[k]
        af[v_cols[k]] = a[k]
    kv, ka = v[knee_index], a[knee_index]
    ddx, ddy = fourbar_ddp(q_knee, fb, pose)
    vf[iv_tx], vf[iv_ty] = pose[2] * kv, pose[3] * kv
    af[iv_tx] = pose[2] * ka + ddx * kv * kv
    af[iv_ty] = pose[3] * ka + ddy * kv * kv
    inertial(vf, af, parent, axis, revolute, mass, com, inertia, Rw, ow, W, ti)
    for k in range(tf.shape[0]):
        tf[k] -= ti[k]
