"""Vectorised (compiled, multi-threaded) closed-form estimation over a whole trial.

One compiled loop runs, per sample: the table lookup of ``C`` and ``C_txy``
(:func:`online.table._lookup_kernel`; or coefficients computed directly beforehand for the
samples out of the table's band or without a table), the checks and four-bar of
:func:`online.kernel.pre`, the generalized forces of :func:`online.chain.tau_full`,
``tau = -(G^T tau_full)``, the closed form and :func:`online.kernel.finish` — the same
arithmetic as the streaming step, without a Python call per sample and without an (N, n, m)
array of coefficients. Samples are independent: chunks of them run in parallel (numba
``prange``), each with its scratch arrays allocated once.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from limb.errors import InputError
from online import chain, kernel
from online.geometry import muscle_geometry
from online.table import _lookup_kernel


@numba.njit(cache=True, nogil=True)
def _solve_one(i, Q, Fe, Pe, Me, Ci, Ti, w, f_max, lo, hi, knee_index, fb, q_cols, v_cols,  # type: ignore[no-untyped-def]  # noqa: E501
               q_locked, iq_tx, iq_ty, parent, R0, p0, axis, revolute, mass, com, supports,
               foot, gravity, forces, act, tau, res, knee, flags, q_full, pose, tf, Rw, ow,
               work):
    n = Q.shape[1]
    m = forces.shape[1]
    for k in range(q_locked.shape[0]):
        q_full[k] = q_locked[k]
    fl = kernel.pre(Q[i], Fe[i], Pe[i], Me[i], lo, hi, knee_index, fb, q_cols, iq_tx, iq_ty,
                    q_full, pose)
    if fl & (kernel.NONFINITE | kernel.KNEE):
        flags[i] |= fl
        for k in range(m):
            forces[i, k] = np.nan
            act[i, k] = np.nan
        for k in range(n):
            tau[i, k] = np.nan
            res[i, k] = np.nan
        for k in range(4):
            knee[i, k] = np.nan
        return
    chain.tau_full(q_full, Fe[i], Pe[i], Me[i], parent, R0, p0, axis, revolute, mass, com,
                   supports, foot, gravity, Rw, ow, tf)
    for k in range(n):
        tau[i, k] = -tf[v_cols[k]]
    tau[i, knee_index] -= pose[2] * tf[iq_tx] + pose[3] * tf[iq_ty]
    if not kernel.closed_form(Ci, w, tau[i], forces[i], work):
        fl |= kernel.SOLVER
        for k in range(m):
            forces[i, k] = np.nan
    fl |= kernel.finish(Ci, Ti, forces[i], f_max, tau[i], tf, iq_tx, iq_ty, Q[i, knee_index],
                        pose, fb, act[i], res[i], knee[i], True, knee_index)
    flags[i] |= fl


@numba.njit(cache=True, parallel=True, nogil=True)
def closed_form_batch(Q, Fe, Pe, Me, fb_index, Cfb, Tfb, use_table, t_kn, t_klo, t_khi,  # type: ignore[no-untyped-def]  # noqa: E501
                      t_nodes, t_inv, t_band, t_B, t_dB, t_row_base, t_cut_start, t_cut_coord,
                      t_cut_value, t_cut_stride, t_centres, t_pa, t_pb, t_Mg, t_gcols, t_gstart,
                      t_gmono, t_gnmono, t_goff, t_gcoef, t_ccols, t_scale,
                      w, f_max, lo, hi, knee_index, fb, q_cols, v_cols, q_locked, iq_tx, iq_ty,
                      parent, R0, p0, axis, revolute, mass, com, supports, foot, gravity,
                      forces, act, tau, res, knee, flags, nchunk, mark_direct, has_geo,
                      g_pt_joint, g_pt_x0, g_mus_start, g_cond_point, g_cond_col, g_cond_val,
                      g_mv_point, g_mv_col, g_mv_axis, g_mv_par, g_mv_x, g_mv_y, g_mv_b, g_mv_c,
                      g_mv_d, g_mv_vcol):
    """``fb_index[i] >= 0``: sample ``i`` uses ``Cfb/Tfb[fb_index[i]]`` (computed directly);
    otherwise the table (``use_table``). A finite sample the table cannot serve (out of the
    model's range or the band; every sample without a table) gets its coefficients from the
    compiled geometry with ``has_geo`` (:func:`online.geometry.muscle_geometry`; flag
    ``OUT_OF_BAND`` when a table was used and the sample is in range); otherwise, with
    ``mark_direct``, it is not solved: ``flags[i] |= NEED_DIRECT`` and its outputs are left as
    they are (the caller computes its coefficients and runs it again with ``fb_index``);
    without, it is solved with zero coefficients (flagged by the solve)."""
    N, n = Q.shape
    nj = q_locked.shape[0]
    m = forces.shape[1]
    K = t_gmono.shape[1]
    P = t_gcols.shape[0]
    nm = n * m
    for ch in numba.prange(nchunk):
        q_full = q_locked.copy()
        pose = np.zeros(8)
        tf = np.zeros(nj)
        Rw = np.empty((nj, 3, 3))
        ow = np.empty((nj, 3))
        work = np.zeros((n, n + 1))
        Cs = np.empty((n, m))
        Ts = np.empty((2, m))
        Ls = np.empty(m)
        wk = np.empty(K)
        d = np.empty(n)
        buf = np.empty(P)
        Cf = Cs.reshape(-1)
        Tf = Ts.reshape(-1)
        npt = g_pt_x0.shape[0]
        gP = np.empty((npt, 3))
        gdP = np.empty((npt, 3))
        gact = np.empty(npt, dtype=np.bool_)
        gg = np.empty(nj)
        gs = np.empty((nj, 3))
        for i in range(ch * N // nchunk, (ch + 1) * N // nchunk):
            k = fb_index[i]
            if k >= 0:
                Ci = Cfb[k]
                Ti = Tfb[k]
            else:
                served = use_table
                finite = True
                for j in range(n):
                    x = Q[i, j]
                    if not math.isfinite(x):
                        finite = False
                        served = False
                    elif not (lo[j] <= x <= hi[j]):
                        served = False
                served = served and _lookup_kernel(
                    Q[i], t_kn, t_klo, t_khi, t_nodes, t_inv, t_band, t_B, t_dB,
                    t_row_base, t_cut_start, t_cut_coord, t_cut_value, t_cut_stride,
                    t_centres, t_pa, t_pb, t_Mg, t_gcols, t_gstart, t_gmono, t_gnmono, t_goff,
                    t_gcoef, t_ccols, nm, t_scale, Cf, Tf, Ls, wk, d, buf, False)
                if not served:
                    direct = False
                    if has_geo and finite:
                        for kk in range(nj):
                            q_full[kk] = q_locked[kk]
                        pf = kernel.pre(Q[i], Fe[i], Pe[i], Me[i], lo, hi, knee_index, fb,
                                        q_cols, iq_tx, iq_ty, q_full, pose)
                        if not pf & (kernel.NONFINITE | kernel.KNEE):
                            if use_table and not pf & kernel.OUT_OF_RANGE:
                                flags[i] |= kernel.OUT_OF_BAND
                            muscle_geometry(Q[i], q_full, pose, v_cols, knee_index, iq_tx,
                                            iq_ty, parent, R0, p0, axis, revolute, supports,
                                            Rw, ow, g_pt_joint, g_pt_x0, g_mus_start,
                                            g_cond_point, g_cond_col, g_cond_val, g_mv_point,
                                            g_mv_col, g_mv_axis, g_mv_par, g_mv_x, g_mv_y,
                                            g_mv_b, g_mv_c, g_mv_d, g_mv_vcol, gP, gdP, gact,
                                            gg, gs, Cs, Ts, Ls)
                            direct = True
                    if not direct:
                        if mark_direct and finite and not has_geo:
                            flags[i] |= NEED_DIRECT
                            continue
                        # not finite or the four-bar cannot close (the solve flags it)
                        Cs.fill(0.0)
                        Ts.fill(0.0)
                Ci = Cs
                Ti = Ts
            _solve_one(i, Q, Fe, Pe, Me, Ci, Ti, w, f_max, lo, hi, knee_index, fb, q_cols,
                       v_cols, q_locked, iq_tx, iq_ty, parent, R0, p0, axis, revolute, mass,
                       com, supports, foot, gravity, forces, act, tau, res, knee, flags, q_full,
                       pose, tf, Rw, ow, work)


NEED_DIRECT = 1 << 10
""":func:`tick` could not use the table (out of range or band): the caller computes ``C``."""

PRE_FAILED = 1 << 11
""":func:`tick` stopped at its input checks (non-finite input, or the four-bar cannot close):
nothing was computed. (A ``KNEE`` flag without it comes from the knee split of a computed
sample, whose outputs stand.)"""


@numba.njit(cache=True, nogil=True)
def tick(q, Fe, Pe, Me, solve, t_kn, t_klo, t_khi, t_nodes, t_inv, t_band, t_B, t_dB,  # type: ignore[no-untyped-def]  # noqa: E501
         t_row_base, t_cut_start, t_cut_coord, t_cut_value, t_cut_stride, t_centres, t_pa, t_pb,
         t_Mg, t_gcols, t_gstart, t_gmono, t_gnmono, t_goff, t_gcoef, t_ccols, t_scale, w, f_max,
         lo, hi, knee_index, fb, q_cols, v_cols, q_locked,
         iq_tx, iq_ty, parent, R0, p0, axis, revolute, mass, com, supports, foot, gravity,
         q_full, pose, tf, Rw, ow, work, C, T, L, wk, d, buf, tau, forces, act, res, knee,
         has_geo, g_pt_joint, g_pt_x0, g_mus_start, g_cond_point, g_cond_col, g_cond_val,
         g_mv_point, g_mv_col, g_mv_axis, g_mv_par, g_mv_x, g_mv_y, g_mv_b, g_mv_c, g_mv_d,
         g_mv_vcol, g_P, g_dP, g_active, g_g, g_s, tf_given, inertia, v_in, a_in, vf, af, ti,
         dW, dyn_given):
    """One streaming tick in one compiled call (the table path): checks and four-bar, the
    generalized forces by the compiled chain (no Pinocchio call), the table lookup and, with
    ``solve``, the closed form and the knee split.

    With ``tf_given``, ``tf`` already holds the caller's open-chain generalized forces (e.g. a
    floating-base inverse dynamics) and ``tau = -G^T tf``. With ``dyn_given``, the full dynamic
    model: the inertial forces of :func:`online.chain.inertial` at ``v_in``, ``a_in`` mapped
    through the four-bar (``v_full = G v``, ``a_full = G a + p''(theta) v_knee^2``) are taken
    off ``tf``.

    When the table cannot serve ``q`` (out of the model's range or the band): with ``has_geo``
    the coefficients are computed directly by :func:`online.geometry.muscle_geometry` (flag
    ``OUT_OF_BAND`` when in range); without, the flags carry ``NEED_DIRECT`` (``tau``, ``tf``,
    ``pose``, ``q_full`` are then ready for the caller's own computation). Returns the flags
    (with ``PRE_FAILED`` when the input checks stopped it)."""
    n = q.shape[0]
    for k in range(q_locked.shape[0]):
        q_full[k] = q_locked[k]
    fl = kernel.pre(q, Fe, Pe, Me, lo, hi, knee_index, fb, q_cols, iq_tx, iq_ty, q_full, pose)
    if fl & (kernel.NONFINITE | kernel.KNEE):
        return fl | PRE_FAILED
    if not tf_given:
        chain.tau_full(q_full, Fe, Pe, Me, parent, R0, p0, axis, revolute, mass, com, supports,
                       foot, gravity, Rw, ow, tf)
    if dyn_given:
        if tf_given:  # (the estimator refuses both; the frames would be missing)
            chain.forward(q_full, parent, R0, p0, axis, revolute, Rw, ow)
        for k in range(vf.shape[0]):
            vf[k] = 0.0
            af[k] = 0.0
        for k in range(n):
            vf[v_cols[k]] = v_in[k]
            af[v_cols[k]] = a_in[k]
        kv, ka = v_in[knee_index], a_in[knee_index]
        ddx, ddy = kernel.fourbar_ddp(q[knee_index], fb, pose)
        vf[iq_tx], vf[iq_ty] = pose[2] * kv, pose[3] * kv
        af[iq_tx] = pose[2] * ka + ddx * kv * kv
        af[iq_ty] = pose[3] * ka + ddy * kv * kv
        chain.inertial(vf, af, parent, axis, revolute, mass, com, inertia, Rw, ow, dW, ti)
        for k in range(tf.shape[0]):
            tf[k] -= ti[k]
    for k in range(n):
        tau[k] = -tf[v_cols[k]]
    tau[knee_index] -= pose[2] * tf[iq_tx] + pose[3] * tf[iq_ty]
    if fl & kernel.OUT_OF_RANGE or not _lookup_kernel(
            q, t_kn, t_klo, t_khi, t_nodes, t_inv, t_band, t_B, t_dB, t_row_base, t_cut_start,
            t_cut_coord, t_cut_value, t_cut_stride, t_centres, t_pa, t_pb, t_Mg, t_gcols,
            t_gstart, t_gmono, t_gnmono, t_goff, t_gcoef, t_ccols, C.shape[0] * C.shape[1],
            t_scale, C.reshape(-1), T.reshape(-1), L, wk, d, buf,
            False):
        if not has_geo:
            return fl | NEED_DIRECT
        if not fl & kernel.OUT_OF_RANGE:
            fl |= kernel.OUT_OF_BAND
        muscle_geometry(q, q_full, pose, v_cols, knee_index, iq_tx, iq_ty, parent, R0, p0,
                        axis, revolute, supports, Rw, ow, g_pt_joint, g_pt_x0, g_mus_start,
                        g_cond_point, g_cond_col, g_cond_val, g_mv_point, g_mv_col, g_mv_axis,
                        g_mv_par, g_mv_x, g_mv_y, g_mv_b, g_mv_c, g_mv_d, g_mv_vcol, g_P, g_dP,
                        g_active, g_g, g_s, C, T, L, not tf_given)  # frames: chain.tau_full
    if solve:
        if not kernel.closed_form(C, w, tau, forces, work):
            fl |= kernel.SOLVER
            for k in range(forces.shape[0]):
                forces[k] = np.nan
        fl |= kernel.finish(C, T, forces, f_max, tau, tf, iq_tx, iq_ty, q[knee_index], pose,
                            fb, act, res, knee, True, knee_index)
    return fl


# ----------------------------------------------------------------------------- packed tick
# Each array argument of a numba call is unboxed on every call (~80 ns each on this VM): the
# 60-argument ``tick`` spent about half of a 9 us step there. ``tick_packed`` takes the
# addresses and shapes of its arrays in two int64 arrays and views them in place
# (``numba.carray``); :class:`TickPack` keeps the arrays alive and checks their types once.

TICK_ARRAYS: tuple[tuple[str, str, int], ...] = (
    ("t_nodes", "float64", 1), ("t_inv", "float64", 1), ("t_band", "int64", 1),
    ("t_B", "float64", 2), ("t_dB", "float64", 2), ("t_row_base", "int64", 1),
    ("t_cut_start", "int64", 1), ("t_cut_coord", "int64", 1), ("t_cut_value", "float64", 1),
    ("t_cut_stride", "int64", 1), ("t_centres", "float64", 2), ("t_pa", "int64", 1),
    ("t_pb", "int64", 1), ("t_Mg", "float32", 1), ("t_gcols", "int64", 1),
    ("t_gstart", "int64", 1), ("t_gmono", "int64", 2), ("t_gnmono", "int64", 1),
    ("t_goff", "int64", 1), ("t_ccols", "int64", 1),
    ("w", "float64", 1), ("f_max", "float64", 1), ("lo", "float64", 1), ("hi", "float64", 1),
    ("fb", "float64", 1), ("q_cols", "int64", 1), ("v_cols", "int64", 1),
    ("q_locked", "float64", 1), ("parent", "int64", 1), ("R0", "float64", 3),
    ("p0", "float64", 2), ("axis", "float64", 2), ("revolute", "bool", 1),
    ("mass", "float64", 1), ("com", "float64", 2), ("supports", "bool", 2),
    ("gravity", "float64", 1), ("q_full", "float64", 1), ("pose", "float64", 1),
    ("tf", "float64", 1), ("Rw", "float64", 3), ("ow", "float64", 2), ("work", "float64", 2),
    ("C", "float64", 2), ("T", "float64", 2), ("L", "float64", 1), ("wk", "float64", 1),
    ("d", "float64", 1), ("buf", "float64", 1), ("tau", "float64", 1),
    ("forces", "float64", 1), ("act", "float64", 1), ("res", "float64", 1),
    ("knee", "float64", 1),
    ("g_pt_joint", "int64", 1), ("g_pt_x0", "float64", 2), ("g_mus_start", "int64", 1),
    ("g_cond_point", "int64", 1), ("g_cond_col", "int64", 1), ("g_cond_val", "float64", 2),
    ("g_mv_point", "int64", 1), ("g_mv_col", "int64", 1), ("g_mv_axis", "float64", 2),
    ("g_mv_par", "float64", 2), ("g_mv_x", "float64", 2), ("g_mv_y", "float64", 2),
    ("g_mv_b", "float64", 2), ("g_mv_c", "float64", 2), ("g_mv_d", "float64", 2),
    ("g_P", "float64", 2), ("g_dP", "float64", 2), ("g_active", "bool", 1),
    ("g_g", "float64", 1), ("g_s", "float64", 2),
    ("inertia", "float64", 3), ("v_in", "float64", 1), ("a_in", "float64", 1),
    ("vf", "float64", 1), ("af", "float64", 1), ("ti", "float64", 1), ("dW", "float64", 2),
)
"""The arrays of :func:`tick` in :func:`tick_packed`'s order: name, dtype, ndim."""

TICK_SCALARS: tuple[str, ...] = ("t_kn", "t_klo", "t_khi", "t_scale", "knee_index", "iq_tx",
                                 "iq_ty", "foot", "t_gcoef", "has_geo", "g_mv_vcol",
                                 "tf_given", "dyn_given")
"""The scalars of :func:`tick` in the packed float64 vector (the integers stored exactly)."""


class TickPack:
    """The arguments of :func:`tick_packed`: ``addr`` (k,) and ``shape`` (k, 3) int64 for the
    arrays of :data:`TICK_ARRAYS` and ``scalars`` (float64) for :data:`TICK_SCALARS`.

    Every array is checked once here (C-contiguous, dtype, ndim) and referenced by the pack, so
    the addresses stay valid while the pack lives. The compiled tick reads and writes the
    arrays themselves: the caller's output buffers (e.g. ``C``, ``forces``) are updated in
    place."""

    def __init__(self, arrays: dict[str, np.ndarray], scalars: dict[str, float]):
        missing = [nm for nm, _, _ in TICK_ARRAYS if nm not in arrays]
        missing += [nm for nm in TICK_SCALARS if nm not in scalars]
        if missing:
            raise InputError(f"TickPack: missing {', '.join(missing)}")
        self.arrays = []
        self.addr = np.zeros(len(TICK_ARRAYS), dtype=np.int64)
        self.shape = np.zeros((len(TICK_ARRAYS), 3), dtype=np.int64)
        for j, (nm, dt, nd) in enumerate(TICK_ARRAYS):
            a = arrays[nm]
            if (not isinstance(a, np.ndarray) or a.dtype != np.dtype(dt) or a.ndim != nd
                    or not a.flags["C_CONTIGUOUS"]):
                raise InputError(f"TickPack: {nm} must be a C-contiguous {dt} array with {nd} "
                                 f"dimension(s)")
            self.arrays.append(a)
            self.addr[j] = a.ctypes.data
            self.shape[j, :nd] = a.shape
        self.scalars = np.array([float(scalars[nm]) for nm in TICK_SCALARS])


@intrinsic
def _ptr(typingctx, addr):  # type: ignore[no-untyped-def]
    """An int64 address as a ``void*`` (for ``numba.carray``)."""
    if not isinstance(addr, types.Integer):
        return None

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(addr), codegen


@numba.njit(cache=True, nogil=True, inline="always")
def _v1(a, s, j, dt):  # type: ignore[no-untyped-def]
    return numba.carray(_ptr(a[j]), (s[j, 0],), dt)  # type: ignore[call-arg]


@numba.njit(cache=True, nogil=True, inline="always")
def _v2(a, s, j, dt):  # type: ignore[no-untyped-def]
    return numba.carray(_ptr(a[j]), (s[j, 0], s[j, 1]), dt)  # type: ignore[call-arg]


@numba.njit(cache=True, nogil=True, inline="always")
def _v3(a, s, j, dt):  # type: ignore[no-untyped-def]
    return numba.carray(_ptr(a[j]), (s[j, 0], s[j, 1], s[j, 2]), dt)  # type: ignore[call-arg]


@numba.njit(cache=True, nogil=True)
def tick_packed(q, Fe, Pe, Me, solve, a, s, sc):  # type: ignore[no-untyped-def]
    """:func:`tick` with its arrays given by a :class:`TickPack` (``a`` = addr, ``s`` =
    shape, ``sc`` = scalars): eight arguments to unbox instead of eighty."""
    f8, i8, f4, b1 = np.float64, np.int64, np.float32, np.bool_
    return tick(q, Fe, Pe, Me, solve, int(sc[0]), sc[1], sc[2],
                _v1(a, s, 0, f8), _v1(a, s, 1, f8), _v1(a, s, 2, i8), _v2(a, s, 3, f8),
                _v2(a, s, 4, f8), _v1(a, s, 5, i8), _v1(a, s, 6, i8), _v1(a, s, 7, i8),
                _v1(a, s, 8, f8), _v1(a, s, 9, i8), _v2(a, s, 10, f8), _v1(a, s, 11, i8),
                _v1(a, s, 12, i8), _v1(a, s, 13, f4), _v1(a, s, 14, i8), _v1(a, s, 15, i8),
                _v2(a, s, 16, i8), _v1(a, s, 17, i8), _v1(a, s, 18, i8), int(sc[8]),
                _v1(a, s, 19, i8), sc[3],
                _v1(a, s, 20, f8), _v1(a, s, 21, f8), _v1(a, s, 22, f8), _v1(a, s, 23, f8),
                int(sc[4]), _v1(a, s, 24, f8), _v1(a, s, 25, i8), _v1(a, s, 26, i8),
                _v1(a, s, 27, f8), int(sc[5]), int(sc[6]), _v1(a, s, 28, i8),
                _v3(a, s, 29, f8), _v2(a, s, 30, f8), _v2(a, s, 31, f8), _v1(a, s, 32, b1),
                _v1(a, s, 33, f8), _v2(a, s, 34, f8), _v2(a, s, 35, b1), int(sc[7]),
                _v1(a, s, 36, f8), _v1(a, s, 37, f8), _v1(a, s, 38, f8), _v1(a, s, 39, f8),
                _v3(a, s, 40, f8), _v2(a, s, 41, f8), _v2(a, s, 42, f8), _v2(a, s, 43, f8),
                _v2(a, s, 44, f8), _v1(a, s, 45, f8), _v1(a, s, 46, f8), _v1(a, s, 47, f8),
                _v1(a, s, 48, f8), _v1(a, s, 49, f8), _v1(a, s, 50, f8), _v1(a, s, 51, f8),
                _v1(a, s, 52, f8), _v1(a, s, 53, f8),
                sc[9] != 0.0, _v1(a, s, 54, i8), _v2(a, s, 55, f8), _v1(a, s, 56, i8),
                _v1(a, s, 57, i8), _v1(a, s, 58, i8), _v2(a, s, 59, f8), _v1(a, s, 60, i8),
                _v1(a, s, 61, i8), _v2(a, s, 62, f8), _v2(a, s, 63, f8), _v2(a, s, 64, f8),
                _v2(a, s, 65, f8), _v2(a, s, 66, f8), _v2(a, s, 67, f8), _v2(a, s, 68, f8),
                int(sc[10]), _v2(a, s, 69, f8), _v2(a, s, 70, f8), _v1(a, s, 71, b1),
                _v1(a, s, 72, f8), _v2(a, s, 73, f8), sc[11] != 0.0,
                _v3(a, s, 74, f8), _v1(a, s, 75, f8), _v1(a, s, 76, f8), _v1(a, s, 77, f8),
                _v1(a, s, 78, f8), _v1(a, s, 79, f8), _v2(a, s, 80, f8), sc[12] != 0.0)
