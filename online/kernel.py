"""Compiled (numba) pieces of the online step, so that a tick costs microseconds.

Everything here is plain arithmetic on preallocated arrays; Pinocchio's calls (joint
Jacobians, generalized gravity) stay in :mod:`online.estimator` between the two kernels:

- :func:`pre` checks the sample (finite, in range), solves the four-bar in closed form (see
  :mod:`limb.fourbar`) and writes Pinocchio's configuration ``q_full``;
- :func:`post` maps the generalized forces through ``G`` (``tau = G^T tau_full``, with the
  knee column carrying ``dp/dtheta``), solves ``F = W C^T (C W C^T)^{-1} tau`` by a Cholesky
  factorisation (closed form), and computes the residual and the knee forces
  (:mod:`online.knee`: ``R = -(C_txy F + tau_full,txy)``, split into contact and cruciate).

The equations are those of the pure-Python reference implementations (``FourBar.pose``,
``ClosedForm``, ``knee_forces``), against which the kernels are tested.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from limb.conventions import (
    FLAG_BOUNDS,
    FLAG_CAPPED,
    FLAG_IMPLAUSIBLE,
    FLAG_INFEASIBLE,
    FLAG_KNEE,
    FLAG_NONFINITE,
    FLAG_OUT_OF_BAND,
    FLAG_OUT_OF_RANGE,
    FLAG_OVERLOAD,
    FLAG_SOLVER,
    FLAG_TENSION,
    LOADED_FOOT_FORCE,
    MAX_FOOT_FORCE,
    MAX_FOOT_TORQUE,
    MAX_JOINT_ACCELERATION,
    MAX_JOINT_SPEED,
    MAX_POINT_DISTANCE,
    MAX_RANGE_EXCESS,
)
from online.jit import kernel_jit

_jit = kernel_jit()
_jit_inline = kernel_jit(inline=True)

# flags (limb.conventions)
NONFINITE = FLAG_NONFINITE
OUT_OF_RANGE = FLAG_OUT_OF_RANGE
OUT_OF_BAND = FLAG_OUT_OF_BAND
INFEASIBLE = FLAG_INFEASIBLE
SOLVER = FLAG_SOLVER
BOUNDS = FLAG_BOUNDS
KNEE = FLAG_KNEE
CAPPED = FLAG_CAPPED
IMPLAUSIBLE = FLAG_IMPLAUSIBLE
SKIP = NONFINITE | KNEE | IMPLAUSIBLE
"""Flags of :func:`pre` after which nothing is computed (the outputs are NaN)."""

_F2 = MAX_FOOT_FORCE * MAX_FOOT_FORCE
_M2 = MAX_FOOT_TORQUE * MAX_FOOT_TORQUE
_D2 = MAX_POINT_DISTANCE * MAX_POINT_DISTANCE
_L2 = LOADED_FOOT_FORCE * LOADED_FOOT_FORCE
TENSION = FLAG_TENSION
OVERLOAD = FLAG_OVERLOAD


@_jit
def _cubic(fb, o, x):  # type: ignore[no-untyped-def]
    """``(f, f', f'')`` of the piecewise cubic packed at ``fb[o:]`` (``K``, knots, values,
    ``b``, ``c``, ``d``, one per knot; :class:`limb.functions.PiecewiseCubic`), extended
    linearly outside the knots."""
    K = int(fb[o])
    xs = o + 1
    ys, bs, cs, ds = xs + K, xs + 2 * K, xs + 3 * K, xs + 4 * K
    if x <= fb[xs]:
        return fb[ys] + fb[bs] * (x - fb[xs]), fb[bs], 0.0
    if x >= fb[xs + K - 1]:
        return fb[ys + K - 1] + fb[bs + K - 1] * (x - fb[xs + K - 1]), fb[bs + K - 1], 0.0
    lo, hi = 0, K - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if fb[xs + mid] <= x:
            lo = mid
        else:
            hi = mid
    t = x - fb[xs + lo]
    b, c, d = fb[bs + lo], fb[cs + lo], fb[ds + lo]
    return (fb[ys + lo] + t * (b + t * (c + t * d)), b + t * (2.0 * c + 3.0 * t * d),
            2.0 * c + 6.0 * t * d)


@_jit_inline
def fourbar_pose(theta, fb, pose):  # type: ignore[no-untyped-def]
    """Closed-form four-bar at ``theta``; ``fb`` = (Ax, Ay, Bx, By, cx, cy, dx, dy, l_a, l_p,
    sigma, spline start, patella start, ...); writes ``pose`` = (px, py, dpx, dpy, Cx, Cy, Dx,
    Dy). Returns False if it cannot close. With a spline block (``fb[11] > 0``, a
    :class:`limb.fourbar.SplineKnee`) the tibia origin comes from the knee functions of
    ``-theta`` and the links' tibial points move with it."""
    Ax, Ay, Bx, By = fb[0], fb[1], fb[2], fb[3]
    cx, cy, dx, dy = fb[4], fb[5], fb[6], fb[7]
    la, lp, sigma = fb[8], fb[9], fb[10]
    cs, sn = math.cos(theta), math.sin(theta)
    if fb[11] > 0.0:
        o = int(fb[11])
        px, dx_, _ = _cubic(fb, o, -theta)
        py, dy_, _ = _cubic(fb, o + 1 + 5 * int(fb[o]), -theta)
        pose[0], pose[1], pose[2], pose[3] = px, py, -dx_, -dy_
        pose[4], pose[5] = px + cs * cx + sn * cy, py - sn * cx + cs * cy
        pose[6], pose[7] = px + cs * dx + sn * dy, py - sn * dx + cs * dy
        return True
    ex = cs * (dx - cx) + sn * (dy - cy)
    ey = -sn * (dx - cx) + cs * (dy - cy)
    ox, oy = Bx - ex - Ax, By - ey - Ay
    s = math.sqrt(ox * ox + oy * oy)
    if s == 0.0:
        return False
    ux, uy = ox / s, oy / s
    a = (la * la - lp * lp + s * s) / (2.0 * s)
    h2 = la * la - a * a
    if h2 < 0.0:
        return False
    h = math.sqrt(h2) * sigma
    Cx, Cy = Ax + a * ux - h * uy, Ay + a * uy + h * ux
    px, py = Cx - (cs * cx + sn * cy), Cy - (-sn * cx + cs * cy)
    Dx, Dy = px + cs * dx + sn * dy, py - sn * dx + cs * dy
    rcx, rcy = -sn * cx + cs * cy, -cs * cx - sn * cy
    rdx, rdy = -sn * dx + cs * dy, -cs * dx - sn * dy
    m11, m12 = Cx - Ax, Cy - Ay
    m21, m22 = Dx - Bx, Dy - By
    det = m11 * m22 - m12 * m21
    if det == 0.0:
        return False
    r1 = -(m11 * rcx + m12 * rcy)
    r2 = -(m21 * rdx + m22 * rdy)
    pose[0], pose[1] = px, py
    pose[2] = (m22 * r1 - m12 * r2) / det
    pose[3] = (-m21 * r1 + m11 * r2) / det
    pose[4], pose[5], pose[6], pose[7] = Cx, Cy, Dx, Dy
    return True


@_jit
def fourbar_ddp(theta, fb, pose):  # type: ignore[no-untyped-def]
    """Second derivative ``d^2 p / d theta^2`` [m/rad^2] of the tibia origin at ``theta``,
    from ``pose`` of :func:`fourbar_pose` at the same angle (both links keep their lengths:
    ``(C - A) . C'' + |C'|^2 = 0``, likewise for ``D``; as :meth:`limb.fourbar.FourBar.pose`).
    Returns ``(ddpx, ddpy)``."""
    if fb[11] > 0.0:  # a spline knee: the functions' second derivatives
        o = int(fb[11])
        return (_cubic(fb, o, -theta)[2], _cubic(fb, o + 1 + 5 * int(fb[o]), -theta)[2])
    Ax, Ay, Bx, By = fb[0], fb[1], fb[2], fb[3]
    cx, cy, dx, dy = fb[4], fb[5], fb[6], fb[7]
    cs, sn = math.cos(theta), math.sin(theta)
    dpx, dpy = pose[2], pose[3]
    Cx, Cy, Dx, Dy = pose[4], pose[5], pose[6], pose[7]
    rcx, rcy = -sn * cx + cs * cy, -cs * cx - sn * cy
    rdx, rdy = -sn * dx + cs * dy, -cs * dx - sn * dy
    m11, m12 = Cx - Ax, Cy - Ay
    m21, m22 = Dx - Bx, Dy - By
    det = m11 * m22 - m12 * m21
    vCx, vCy = dpx + rcx, dpy + rcy
    vDx, vDy = dpx + rdx, dpy + rdy
    Rcx, Rcy = cs * cx + sn * cy, -sn * cx + cs * cy
    Rdx, Rdy = cs * dx + sn * dy, -sn * dx + cs * dy
    r1 = -(vCx * vCx + vCy * vCy - (m11 * Rcx + m12 * Rcy))
    r2 = -(vDx * vDx + vDy * vDy - (m21 * Rdx + m22 * Rdy))
    return (m22 * r1 - m12 * r2) / det, (-m21 * r1 + m11 * r2) / det


@_jit_inline
def pre(q, F, P, M, lo, hi, knee_index, fb, q_cols, iq_tx, iq_ty, q_full, pose):  # type: ignore[no-untyped-def]  # noqa: E501
    """Check the sample and write ``q_full`` and the four-bar ``pose``; returns the flags
    (``NONFINITE`` means: skip the sample; ``IMPLAUSIBLE``: a foot force or torque beyond
    :data:`~limb.conventions.MAX_FOOT_FORCE` / :data:`~limb.conventions.MAX_FOOT_TORQUE`, or
    a coordinate more than :data:`~limb.conventions.MAX_RANGE_EXCESS` outside its range,
    skip it; ``KNEE``: the four-bar cannot close)."""
    flags = 0
    for k in range(3):
        if not (math.isfinite(F[k]) and math.isfinite(P[k]) and math.isfinite(M[k])):
            return NONFINITE
    if (F[0] * F[0] + F[1] * F[1] + F[2] * F[2] > _F2
            or M[0] * M[0] + M[1] * M[1] + M[2] * M[2] > _M2):
        return IMPLAUSIBLE
    for k in range(q.shape[0]):
        v = q[k]
        if not math.isfinite(v):
            return NONFINITE
        if v < lo[k] or v > hi[k]:
            if v < lo[k] - MAX_RANGE_EXCESS or v > hi[k] + MAX_RANGE_EXCESS:
                return IMPLAUSIBLE  # (degrees as radians)
            flags |= OUT_OF_RANGE
    if not fourbar_pose(q[knee_index], fb, pose):
        return flags | KNEE
    for k in range(q.shape[0]):
        q_full[q_cols[k]] = q[k]
    q_full[iq_tx] = pose[0]
    q_full[iq_ty] = pose[1]
    return flags


@_jit_inline
def tau_full_flags(tf, iv_tx, iv_ty):  # type: ignore[no-untyped-def]
    """The flags of precomputed generalized forces ``tf`` (nv,), in one pass: ``NONFINITE``
    for a non-finite entry; ``IMPLAUSIBLE`` for one beyond what a foot load can give: a
    torque above :data:`~limb.conventions.MAX_FOOT_TORQUE` [N m], or a force along the knee
    translations ``iv_tx``, ``iv_ty`` above :data:`~limb.conventions.MAX_FOOT_FORCE` [N]
    (N mm read as N m: x1000); else 0."""
    fl = 0
    for k in range(tf.shape[0]):
        x = abs(tf[k])
        if not x <= (MAX_FOOT_FORCE if k == iv_tx or k == iv_ty else MAX_FOOT_TORQUE):
            if not math.isfinite(x):
                return NONFINITE
            fl = IMPLAUSIBLE
    return fl


@_jit_inline
def motion_check(v, a):  # type: ignore[no-untyped-def]
    """The flags of a dynamic sample's velocities ``v`` [rad/s] and accelerations ``a``
    [rad/s^2] (n,): ``NONFINITE``, ``IMPLAUSIBLE`` (a speed above
    :data:`~limb.conventions.MAX_JOINT_SPEED` or an acceleration above
    :data:`~limb.conventions.MAX_JOINT_ACCELERATION`: deg/s, a bad derivative) or 0."""
    flags = 0
    for k in range(v.shape[0]):
        vk, ak = v[k], a[k]
        if not (math.isfinite(vk) and math.isfinite(ak)):
            return NONFINITE
        if abs(vk) > MAX_JOINT_SPEED or abs(ak) > MAX_JOINT_ACCELERATION:
            flags = IMPLAUSIBLE
    return flags


@_jit_inline
def far_from_foot(F, P, o):  # type: ignore[no-untyped-def]
    """Whether the foot load ``F`` [N] (at least :data:`~limb.conventions.LOADED_FOOT_FORCE`)
    acts at ``P`` [m] farther than :data:`~limb.conventions.MAX_POINT_DISTANCE` from the foot
    body's origin ``o`` [m] (same frame)."""
    if F[0] * F[0] + F[1] * F[1] + F[2] * F[2] < _L2:
        return False
    dx, dy, dz = P[0] - o[0], P[1] - o[1], P[2] - o[2]
    return dx * dx + dy * dy + dz * dz > _D2


@_jit
def generalized(g, J, F, P, M, v_cols, iv_tx, iv_ty, knee_index, pose, tau_full, tau):  # type: ignore[no-untyped-def]  # noqa: E501
    """``tau_full = -g + J_v^T F + J_w^T (P x F + M)`` (open chain) and
    ``tau = -(G^T tau_full)`` = tau_Mus (quasi-static)."""
    wx = P[1] * F[2] - P[2] * F[1] + M[0]
    wy = P[2] * F[0] - P[0] * F[2] + M[1]
    wz = P[0] * F[1] - P[1] * F[0] + M[2]
    nv = g.shape[0]
    for j in range(nv):
        tau_full[j] = (-g[j] + J[0, j] * F[0] + J[1, j] * F[1] + J[2, j] * F[2]
                       + J[3, j] * wx + J[4, j] * wy + J[5, j] * wz)
    for k in range(v_cols.shape[0]):
        tau[k] = -tau_full[v_cols[k]]
    tau[knee_index] -= pose[2] * tau_full[iv_tx] + pose[3] * tau_full[iv_ty]


@_jit_inline
def cholesky_solve(work, n):  # type: ignore[no-untyped-def]
    """Solve ``M y = b`` in place: ``work[:, :n]`` holds the lower triangle of the symmetric
    ``M`` (overwritten by its Cholesky factor), ``work[:, n]`` holds ``b`` (overwritten by
    ``y``). Returns False if ``M`` is not positive definite."""
    L = work
    for j in range(n):
        s = L[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if s <= 0.0:
            return False
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            t = L[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / L[j, j]
    y = work[:, n]
    for i in range(n):
        s = y[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * y[k]
        y[i] = s / L[i, i]
    return True


@_jit_inline
def closed_form(C, w, tau, Fout, work):  # type: ignore[no-untyped-def]
    """``F = W C^T (C W C^T)^{-1} tau`` by Cholesky; ``work`` is (n, n+1) scratch. Returns
    False if ``C W C^T`` is not positive definite (``Fout`` is then scratch: fill it)."""
    n, m = C.shape
    L = work
    for i in range(n):
        # Fout holds row i of C W while the normal matrix is formed (overwritten below)
        for k in range(m):
            Fout[k] = C[i, k] * w[k]
        for j in range(i + 1):
            s = 0.0
            for k in range(m):
                s += Fout[k] * C[j, k]
            L[i, j] = s
    y = work[:, n]
    for i in range(n):
        y[i] = tau[i]
    if not cholesky_solve(work, n):
        return False
    # F = W C^T y, by rows of C (contiguous; the same sum order as by columns)
    for k in range(m):
        Fout[k] = 0.0
    for i in range(n):
        yi = y[i]
        for k in range(m):
            Fout[k] += C[i, k] * yi
    for k in range(m):
        Fout[k] *= w[k]
    return True


@_jit_inline
def closed_form_rows(C, E, w, tau, Fout, work):  # type: ignore[no-untyped-def]
    """:func:`closed_form` with ``e`` more equality rows ``E`` (e, m) whose right-hand side is
    0 (the locked joints', :meth:`limb.model.LimbModel.locked_rows`): ``F = W B^T (B W B^T)^-1
    [tau; 0]``, ``B = [C; E]``; ``work`` is (n + e, n + e + 1) scratch. Without rows it is
    :func:`closed_form`."""
    n, m = C.shape
    e = E.shape[0]
    if e == 0:
        return closed_form(C, w, tau, Fout, work)
    nn = n + e
    L = work
    for i in range(nn):
        Ri = C[i] if i < n else E[i - n]
        for k in range(m):
            Fout[k] = Ri[k] * w[k]
        for j in range(i + 1):
            Rj = C[j] if j < n else E[j - n]
            s = 0.0
            for k in range(m):
                s += Fout[k] * Rj[k]
            L[i, j] = s
    y = work[:, nn]
    for i in range(nn):
        y[i] = tau[i] if i < n else 0.0
    if not cholesky_solve(work, nn):
        return False
    for k in range(m):
        Fout[k] = 0.0
    for i in range(nn):
        Ri = C[i] if i < n else E[i - n]
        yi = y[i]
        for k in range(m):
            Fout[k] += Ri[k] * yi
    for k in range(m):
        Fout[k] *= w[k]
    return True


@_jit_inline
def finish(C, Ctxy, Fm, f_max, tau, tau_full, iv_tx, iv_ty, theta, pose, fb, act, res, knee,
           check_bounds, knee_row):  # type: ignore[no-untyped-def]
    """Activations, residual ``C F - tau`` and the knee forces; returns flags. ``fb`` is the
    knee vector of :func:`knee_vector` (the four-bar, then optionally the patellar links),
    ``knee_row`` the row of knee flexion in ``C``."""
    n, m = C.shape
    flags = 0
    for k in range(m):
        act[k] = Fm[k] / f_max[k]
        if check_bounds and (Fm[k] < -1e-9 or act[k] > 1.0 + 1e-9):
            flags |= BOUNDS
            if act[k] > 1.0 + 1e-9:  # (not a NaN: a non-finite force is SOLVER's below)
                flags |= OVERLOAD
    for i in range(n):
        s = -tau[i]
        for k in range(m):
            s += C[i, k] * Fm[k]
        res[i] = s
    Rx = -tau_full[iv_tx]
    Ry = -tau_full[iv_ty]
    for k in range(m):
        Rx -= Ctxy[0, k] * Fm[k]
        Ry -= Ctxy[1, k] * Fm[k]
    if fb[12] > 0.0:
        # patellar links (online.patella): muscle k pulls the tibia along its link with the
        # tension that gives its knee moment, C_txy[:, k] -> C[knee, k] w_k(theta)
        b = int(fb[12])
        nq = int(fb[b])
        g0, gs, ng = fb[b + 1], fb[b + 2], int(fb[b + 3])
        x = (theta - g0) / gs
        i0 = min(max(int(math.floor(x)), 0), ng - 2)
        f = min(max(x - i0, 0.0), 1.0)
        wb = b + 4 + nq
        for j in range(nq):
            k = int(fb[b + 4 + j])
            o = wb + (j * ng + i0) * 2
            wx = (1.0 - f) * fb[o] + f * fb[o + 2]
            wy = (1.0 - f) * fb[o + 1] + f * fb[o + 3]
            ck = C[knee_row, k] * Fm[k]
            Rx += Ctxy[0, k] * Fm[k] - ck * wx
            Ry += Ctxy[1, k] * Fm[k] - ck * wy
    # the plateau frame: the tibia's (R = Rz(-theta)) turned by the posterior slope fb[14]
    cs, sn = math.cos(theta - fb[14]), math.sin(theta - fb[14])
    nx, ny = sn, cs
    knee[1] = Rx * cs - Ry * sn
    mode = fb[13]  # LIGAMENTS: 0 cruciates, 1 none, 2 the PCL alone
    best_v = 1e300
    best_N = math.nan
    best_T = math.nan
    best_w = -1
    if mode != 1.0:
        for which in range(2):
            if which == 0 and mode == 2.0:
                continue  # no ACL (a cruciate-retaining replacement)
            if which == 0:
                ux, uy = fb[0] - pose[4], fb[1] - pose[5]
            else:
                ux, uy = fb[2] - pose[6], fb[3] - pose[7]
            nrm = math.sqrt(ux * ux + uy * uy)
            ux, uy = ux / nrm, uy / nrm
            det = -nx * uy + ny * ux
            if det == 0.0:
                continue
            N = (Rx * uy - Ry * ux) / det
            T = (-nx * Ry + ny * Rx) / det
            v = max(0.0, -T) + max(0.0, -N)
            if v < best_v:
                best_v, best_N, best_T, best_w = v, N, T, which
            if v == 0.0:
                break
        if mode == 2.0 and not best_T >= 0.0:
            best_w = -1  # the shear would need the ACL: the insert carries it
    if best_w < 0 and mode == 0.0:
        knee[0], knee[2], knee[3] = math.nan, math.nan, math.nan  # degenerate links
        flags |= KNEE
    elif best_w < 0:
        # no cruciate carries the shear (a replaced knee without them, or the PCL alone
        # facing anterior shear): the insert carries it, the contact force is the whole
        # reaction, its normal component the axial load
        best_N = -(Rx * nx + Ry * ny)
        knee[0] = best_N
        knee[2], knee[3] = 0.0, 0.0
        if best_N < 0.0:
            flags |= KNEE
    else:
        knee[0] = best_N
        if best_w == 0:
            knee[2], knee[3] = best_T, 0.0
        else:
            knee[2], knee[3] = 0.0, best_T
        if best_v != 0.0:
            flags |= KNEE
    # a NaN output always carries a flag: any non-finite force, activation, residual or knee
    # force (a table or a solve gone wrong) is a solver failure
    s = knee[0] + knee[1] + knee[2] + knee[3]
    for k in range(m):
        s += Fm[k] + act[k]
    for i in range(n):
        s += res[i]
    if not math.isfinite(s) and not flags & KNEE:
        flags |= SOLVER
    if best_N < 0.0:
        flags |= TENSION  # the joint is pulled apart: a contact cannot pull
    return flags


@_jit
def kkt_ok(A, a, c, tol, work):  # type: ignore[no-untyped-def]
    """First-order optimality of ``min sum c_i a_i^2 s.t. A a = b, 0 <= a <= 1`` at ``a``:
    with the multipliers ``lam`` fitted on the muscles strictly inside their bounds
    (``2 c_i a_i = (A^T lam)_i``, normal equations by Cholesky in ``work`` (n, n+1)), the
    reduced gradient ``A^T lam - 2 c a`` must be <= 0 where ``a`` is at 0 and >= 0 at 1."""
    n, m = A.shape
    nfree = 0
    gmax = 0.0
    for k in range(m):
        if tol < a[k] < 1.0 - tol:
            nfree += 1
        gmax = max(gmax, abs(2.0 * c[k] * a[k]))
    if nfree < n:
        return True  # too few free muscles to fit the multipliers: no verdict
    L = work
    y = work[:, n]
    for i in range(n):
        s = 0.0
        for k in range(m):
            if tol < a[k] < 1.0 - tol:
                s += A[i, k] * 2.0 * c[k] * a[k]
        y[i] = s
        for j in range(i + 1):
            t = 0.0
            for k in range(m):
                if tol < a[k] < 1.0 - tol:
                    t += A[i, k] * A[j, k]
            L[i, j] = t
    if not cholesky_solve(work, n):
        return True  # degenerate free set: no verdict
    scale = 1e-6 * max(1.0, gmax)
    for k in range(m):
        if tol < a[k] < 1.0 - tol:
            continue
        g = -2.0 * c[k] * a[k]
        for i in range(n):
            g += A[i, k] * y[i]
        if a[k] <= tol and g > scale:
            return False
        if a[k] >= 1.0 - tol and g < -scale:
            return False
    return True


FOURBAR_LEN = 15
"""Length of the knee vector's head: the four-bar's 11 parameters, then the start of the
spline block (0: none), of the patellar block (0: none), the ligament mode (0: the
cruciates carry the shear, 1: none, 2: the PCL alone, :data:`LIGAMENTS`) and the posterior
tibial slope of the plateau [rad] (index 14)."""

LIGAMENTS = ("cruciates", "none", "pcl")
"""The knee split's ligament modes: the cruciate that resists the shear takes it in tension
(the natural knee, the default); no cruciates (a total knee replacement without them: the
insert carries the shear, the contact force is the whole reaction); or the PCL alone (a
cruciate-retaining replacement: the PCL takes posterior tibial shear in tension, the insert
the anterior shear the absent ACL would)."""


def knee_vector(fb: object, links: object | None = None, ligaments: str = "cruciates",
                tibial_slope: float = 0.0) -> np.ndarray:
    """The kernel's knee vector: :func:`fourbar_vector` then, when ``links`` (an
    :class:`online.patella.PatellarLinks`) has muscles, its grid
    (:meth:`~online.patella.PatellarLinks.vector`), whose start is written at index 12; the
    ligament mode (:data:`LIGAMENTS`) at index 13, the posterior tibial slope [rad] at 14."""
    v = fourbar_vector(fb)
    v[13] = float(LIGAMENTS.index(ligaments))
    v[14] = float(tibial_slope)
    if links is None or len(links.muscles) == 0:  # type: ignore[attr-defined]
        return v
    v[12] = v.shape[0]
    return np.concatenate([v, links.vector()])  # type: ignore[attr-defined]


def _cubic_block(f: Any) -> np.ndarray:
    x = np.asarray(f.x, dtype=np.float64)
    return np.concatenate([[x.size], x, np.asarray(f.y, dtype=np.float64), f.b, f.c, f.d])


def fourbar_vector(fb: Any) -> np.ndarray:
    """The kernel's packing of a :class:`limb.fourbar.FourBar` (:data:`FOURBAR_LEN` floats;
    a :class:`limb.fourbar.SplineKnee` appends its two knee functions, their start at index
    11)."""
    head = np.array([fb.A[0], fb.A[1], fb.B[0], fb.B[1], fb.c[0], fb.c[1],
                     fb.d[0], fb.d[1], fb.l_a, fb.l_p, fb.sigma, 0.0, 0.0, 0.0, 0.0],
                    dtype=np.float64)
    tx = getattr(fb, "tx", None)
    if tx is None:
        return head
    head[11] = FOURBAR_LEN
    return np.concatenate([head, _cubic_block(tx), _cubic_block(fb.ty)])


@_jit
def block_changed(seen, block):  # type: ignore[no-untyped-def]
    """Whether the 2-D ``block`` differs from ``seen`` (then copied into it): a bounded
    solver's test for changed weights, bounds or linear term, one pass, no allocation."""
    changed = False
    for i in range(block.shape[0]):
        for j in range(block.shape[1]):
            if seen[i, j] != block[i, j]:
                changed = True
                seen[i, j] = block[i, j]
    return changed


@_jit
def accept_activations(a, P, out):  # type: ignore[no-untyped-def]
    """``out = clip(a, P[3], P[4]) * P[0]``: exact activations ``a`` (met to a solver's
    tolerance) clipped into their bounds, as forces [N]."""
    for k in range(out.shape[0]):
        x = a[k]
        if x < P[3, k]:
            x = P[3, k]
        elif x > P[4, k]:
            x = P[4, k]
        out[k] = x * P[0, k]
