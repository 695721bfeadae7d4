"""Vectorised (compiled, multi-threaded) estimation over a whole trial.

One compiled loop runs, per sample: the table lookup of ``C`` and ``C_txy``
(:func:`online.table.lookup_kernel`; or the compiled muscle geometry out of the band, or
coefficients computed directly beforehand), the checks and four-bar of
:func:`online.kernel.pre`, the generalized forces (:func:`online.chain.tau_full` of the foot
load, or precomputed ``tau_full``; minus the inertial forces of :func:`online.chain.inertial`
for the full dynamic model), ``tau = -(G^T tau_full)``, the closed form or the dual QP
(:func:`online.dual_kernels.dual_full`) and :func:`online.kernel.finish` — the same arithmetic
as the streaming tick (:mod:`online.tick`), without a Python call per sample and without an
(N, n, m) array of coefficients. Chunks of samples run in parallel (numba ``prange``), each
with its scratch arrays allocated once (the dual QP warm-started along its chunk).
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
from numpy.typing import NDArray

from limb.conventions import FLAG_OUT_OF_BAND
from limb.errors import InputError
from limb.layout import Bundle
from limb.model import ModelIndex
from limb.paths import MusclePaths
from online import chain, kernel
from online.chain import ChainArrays
from online.dual_kernels import OUT_CAPPED, OUT_FAILED, OUT_INFEASIBLE, dual_full
from online.dual_qp import DualArrays
from online.emg import EmgArrays, apply_targets
from online.engine import TickEngine
from online.geometry import GeometryArrays, muscle_geometry
from online.jit import kernel_jit
from online.objective import ObjectiveArrays, muscle_limits
from online.results import BatchResult
from online.table import TableArrays, lookup_kernel
from online.tick import NEED_DIRECT, SOLVE_CLOSED_FORM, SOLVE_DUAL, TickConstants

__all__ = ["BATCH_GROUPS", "run_batch", "run_closed_form", "trial_batch"]

FloatArray = NDArray[np.float64]


@kernel_jit(fastmath=False, inline=True)
def _solve_one(i, Q, Fe, Pe, Me, TF, V, A, Ci, Ti, w, f_max, lo, hi, knee_index, fb,  # type: ignore[no-untyped-def]  # noqa: E501
               q_cols, v_cols, q_locked, iv_tx, iv_ty, parent, R0, p0, axis, revolute, mass,
               com, inertia, supports, foot, gravity, forces, act, tau, res, knee, flags,
               q_full, pose, tf, Rw, ow, work, zero3, vf, af, ti, dW, Mb, Nb, mode, tf_given,
               dyn_given, Li, o_mp, o_E, o_kind, o_physio, vel_given, fo, wc, TG, em, ea):
    """Sample ``i`` of a trial with its coefficients ``Ci``, ``Ti`` and lengths ``Li``: checks
    and four-bar, the generalized forces (the chain's; ``TF[i]`` with ``tf_given``; minus the
    inertial forces at ``V[i]``, ``A[i]`` with ``dyn_given``), the objective's maxima and
    weights (:func:`online.objective.muscle_limits`; muscle speeds from ``V[i]`` with
    ``dyn_given`` or ``vel_given``), the EMG targets ``TG[i]`` (an EMG mode in ``ea``: the
    dual's rows, :func:`online.emg.apply_targets`), the solve (``mode``: closed form or the
    dual QP in ``Mb``/``Nb``) and the knee split, as :func:`online.tick.tick` does."""
    n = Q.shape[1]
    m = forces.shape[1]
    for k in range(q_locked.shape[0]):
        q_full[k] = q_locked[k]
    if tf_given:
        fl = kernel.pre(Q[i], zero3, zero3, zero3, lo, hi, knee_index, fb, q_cols, iv_tx,
                        iv_ty, q_full, pose)
        for k in range(tf.shape[0]):
            tf[k] = TF[i, k]
        fl |= kernel.tau_full_flags(tf, iv_tx, iv_ty)
    else:
        fl = kernel.pre(Q[i], Fe[i], Pe[i], Me[i], lo, hi, knee_index, fb, q_cols, iv_tx,
                        iv_ty, q_full, pose)
    if dyn_given:
        fl |= kernel.motion_check(V[i], A[i])
    if not fl & kernel.SKIP and not tf_given:
        chain.tau_full(q_full, Fe[i], Pe[i], Me[i], parent, R0, p0, axis, revolute, mass, com,
                       supports, foot, gravity, Rw, ow, tf)
        if kernel.far_from_foot(Fe[i], Pe[i], ow[foot]):
            fl |= kernel.IMPLAUSIBLE
    if fl & kernel.SKIP:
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
    if dyn_given:
        if tf_given:
            chain.forward(q_full, parent, R0, p0, axis, revolute, Rw, ow)
        chain.subtract_inertial(V[i], A[i], Q[i, knee_index], v_cols, knee_index, iv_tx,
                                iv_ty, fb, pose, parent, axis, revolute, mass, com, inertia,
                                Rw, ow, dW, vf, af, ti, tf)
    for k in range(n):
        tau[i, k] = -tf[v_cols[k]]
    tau[i, knee_index] -= pose[2] * tf[iv_tx] + pose[3] * tf[iv_ty]
    custom = o_physio or o_kind == 1
    if custom:
        use_v = dyn_given or vel_given
        muscle_limits(Ci, Li, V[i if use_v else 0], use_v, o_mp, o_kind, o_physio, fo,
                      Mb[0:6], wc)
    if mode == SOLVE_DUAL:
        if ea[5] > 0.0:
            apply_targets(TG[i], em, ea, Mb[0:6])
        outcome = dual_full(Ci, tau[i], forces[i], Mb, Nb)
        if outcome & OUT_CAPPED:
            fl |= kernel.CAPPED
        outcome &= ~OUT_CAPPED
        if outcome == OUT_INFEASIBLE:
            fl |= kernel.INFEASIBLE
        elif outcome == OUT_FAILED:
            fl |= kernel.SOLVER
        bounds = False
    else:
        if not kernel.closed_form_rows(Ci, o_E, wc if custom else w, tau[i], forces[i], work):
            fl |= kernel.SOLVER
            for k in range(m):
                forces[i, k] = np.nan
        bounds = True
    fl |= kernel.finish(Ci, Ti, forces[i], fo, tau[i], tf, iv_tx, iv_ty, Q[i, knee_index],
                        pose, fb, act[i], res[i], knee[i], bounds, knee_index)
    flags[i] |= fl


@numba.njit(cache=True, parallel=True, nogil=True)
def trial_batch(Q, Fe, Pe, Me, TF, V, A, fb_index, Cfb, Tfb, Lfb, TG,  # type: ignore[no-untyped-def]
                t_kn, t_klo, t_khi, t_nodes, t_inv, t_band, t_B, t_dB, t_blk, t_b_coords,
                t_b_pairs, t_node_grid, t_grid, t_cuts, t_cut_value, t_cell_row,
                t_centres, t_Mg, t_gdest, t_grp, t_gmono, t_scale, t_blend,
                q_cols, v_cols, q_locked, lo, hi, knee_index, iq_tx, iq_ty, iv_tx, iv_ty,
                parent, R0, p0, axis, revolute, mass, com, inertia, supports, foot,
                gravity,
                w, f_max, fb,
                g_pt_joint, g_pt_x0, g_mus_start, g_cond_point, g_cond_col, g_cond_val,
                g_mv_point, g_mv_col, g_mv_axis, g_mv_par, g_mv_x, g_mv_y, g_mv_b, g_mv_c,
                g_mv_d, g_mv_vcol, g_wr_int, g_wr_par, g_wr_frame, g_pw_start, g_pw_int,
                g_wr_nodes,
                d_Mb, d_Nb,
                o_mp, o_E, o_kind, o_physio, o_vel_given,
                em, ea, eh, es, emg_in, et, e_given,
                forces, act, tau, res, knee, flags, nchunk, mark_direct, has_table,
                has_geo, mode, tf_given, dyn_given):
    """Every sample of a trial, compiled and in parallel chunks (numba ``prange``).

    ``fb_index[i] >= 0``: sample ``i`` uses ``Cfb/Tfb/Lfb[fb_index[i]]`` (computed directly);
    ``TG`` (N, k) the EMG muscles' target activations (an EMG mode; NaN: none that sample);
    otherwise the table (``has_table``). The constants come in the order of
    :data:`BATCH_GROUPS` (the bundles' fields). A finite sample the table cannot serve (out of
    the model's range or the band; every sample without a table) gets its coefficients from
    the compiled geometry with ``has_geo`` (:func:`online.geometry.muscle_geometry`; flag
    ``OUT_OF_BAND`` when a table was used and the sample is in range); otherwise, with
    ``mark_direct``, it is not solved: ``flags[i] |= NEED_DIRECT`` and its outputs are left as
    they are (the caller computes its coefficients and runs it again with ``fb_index``);
    without, it is solved with zero coefficients (flagged by the solve).

    The generalized forces: the foot load ``Fe``, ``Pe``, ``Me`` (N, 3) through the chain, or
    ``TF`` (N, nj) with ``tf_given``; with ``dyn_given`` minus the inertial forces at ``V``,
    ``A`` (N, n) (``V`` also gives the muscles' speeds with ``o_vel_given``, for the
    objective's physiology). ``mode``: :data:`online.tick.SOLVE_CLOSED_FORM` or
    :data:`online.tick.SOLVE_DUAL` (each chunk solves in its own copy of the dual QP's
    buffers ``d_Mb``, ``d_Nb``, warm-started along the chunk)."""
    N, n = Q.shape
    nj = q_locked.shape[0]
    m = forces.shape[1]
    K = max(t_gmono.shape[1], 1)
    P = max(t_gdest.shape[0], 1)
    nm = n * m
    for ch in numba.prange(nchunk):
        q_full = q_locked.copy()
        pose = np.zeros(8)
        tf = np.zeros(nj)
        Rw = np.empty((nj, 3, 3))
        ow = np.empty((nj, 3))
        nn = n + o_E.shape[0]
        work = np.zeros((nn, nn + 1))
        Cs = np.empty((n, m))
        Ts = np.empty((2, m))
        Ls = np.zeros(m)
        fo = f_max.copy()
        wc = np.ones(m)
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
        gwf = np.empty((g_wr_int.shape[0], 3, 4))
        gnd_pos = np.empty((g_wr_nodes, 3))
        gnd_int = np.empty((g_wr_nodes, 2), dtype=np.int64)
        gnd_arc = np.empty(g_wr_nodes)
        gwT = np.empty((4, 3))
        zero3 = np.zeros(3)
        vf = np.zeros(nj)
        af = np.zeros(nj)
        ti = np.zeros(nj)
        dW = np.zeros((nj, 18))
        Mb = d_Mb.copy()
        Nb = d_Nb.copy()
        if mode == SOLVE_DUAL:
            for j in range(n):
                Nb[1, j] = 0.0  # each chunk starts cold (y = 0)
        for i in range(ch * N // nchunk, (ch + 1) * N // nchunk):
            # a non-finite input: nothing is computed (as the step), the row is NaN, flagged
            ok = True
            if tf_given:
                for j in range(TF.shape[1]):
                    ok = ok and math.isfinite(TF[i, j])
            else:
                for j in range(3):
                    ok = ok and math.isfinite(Fe[i, j]) and math.isfinite(Pe[i, j]) \
                        and math.isfinite(Me[i, j])
            if dyn_given:
                for j in range(n):
                    ok = ok and math.isfinite(V[i, j]) and math.isfinite(A[i, j])
            for j in range(n):
                ok = ok and math.isfinite(Q[i, j])
            if not ok:
                flags[i] |= kernel.NONFINITE
                for kk in range(m):
                    forces[i, kk] = np.nan
                    act[i, kk] = np.nan
                for kk in range(n):
                    tau[i, kk] = np.nan
                    res[i, kk] = np.nan
                for kk in range(4):
                    knee[i, kk] = np.nan
                continue
            k = fb_index[i]
            if k >= 0:
                Ci = Cfb[k]
                Ti = Tfb[k]
                Li = Lfb[k]
            else:
                served = has_table
                finite = True
                for j in range(n):
                    x = Q[i, j]
                    if not math.isfinite(x):
                        finite = False
                        served = False
                    elif not (lo[j] <= x <= hi[j]):
                        served = False
                served = served and lookup_kernel(
                    Q[i], t_kn, t_klo, t_khi, t_nodes, t_inv, t_band, t_B, t_dB, t_blk,
                    t_b_coords, t_b_pairs, t_node_grid, t_grid, t_cuts, t_cut_value,
                    t_cell_row, t_centres, t_Mg, t_gdest, t_grp, t_gmono, t_scale, t_blend,
                    nm, Cf, Tf, Ls, wk, d, buf, o_physio)
                if not served:
                    direct = False
                    if has_geo and finite:
                        for kk in range(nj):
                            q_full[kk] = q_locked[kk]
                        pf = kernel.pre(Q[i], zero3, zero3, zero3, lo, hi, knee_index, fb,
                                        q_cols, iq_tx, iq_ty, q_full, pose)
                        if not pf & kernel.SKIP:
                            if has_table and not pf & kernel.OUT_OF_RANGE:
                                flags[i] |= kernel.OUT_OF_BAND
                            muscle_geometry(Q[i], q_full, pose, v_cols, knee_index, iv_tx,
                                            iv_ty, parent, R0, p0, axis, revolute, supports,
                                            Rw, ow, g_pt_joint, g_pt_x0, g_mus_start,
                                            g_cond_point, g_cond_col, g_cond_val, g_mv_point,
                                            g_mv_col, g_mv_axis, g_mv_par, g_mv_x, g_mv_y,
                                            g_mv_b, g_mv_c, g_mv_d, g_mv_vcol, g_wr_int,
                                            g_wr_par, g_wr_frame, g_pw_start, g_pw_int,
                                            g_wr_nodes, gP, gdP, gact, gg, gs, gwf, gnd_pos,
                                            gnd_int, gnd_arc, gwT, Cs, Ts, Ls)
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
                Li = Ls
            _solve_one(i, Q, Fe, Pe, Me, TF, V, A, Ci, Ti, w, f_max, lo, hi, knee_index, fb,
                       q_cols, v_cols, q_locked, iv_tx, iv_ty, parent, R0, p0, axis, revolute,
                       mass, com, inertia, supports, foot, gravity, forces, act, tau, res,
                       knee, flags, q_full, pose, tf, Rw, ow, work, zero3, vf, af, ti, dW, Mb,
                       Nb, mode, tf_given, dyn_given, Li, o_mp, o_E, o_kind, o_physio,
                       o_vel_given, fo, wc, TG, em, ea)


BATCH_GROUPS: tuple[tuple[str, type[Bundle]], ...] = (
    ("t_", TableArrays), ("", ModelIndex), ("", ChainArrays), ("", TickConstants),
    ("g_", GeometryArrays), ("d_", DualArrays), ("o_", ObjectiveArrays), ("", EmgArrays))
"""The bundles of :func:`trial_batch`'s constants, in its order (after the samples and the
direct coefficients; before the outputs)."""


def _batch_call(engine: TickEngine, Q: FloatArray, Fa: FloatArray, Pa: FloatArray,
                Ma: FloatArray, TF: FloatArray, V: FloatArray, A: FloatArray,
                fb_index: NDArray[np.int64], Cfb: FloatArray, Tfb: FloatArray, Lfb: FloatArray,
                TG: FloatArray, out: BatchResult, mark_direct: bool, has_table: bool,
                mode: int, tf_given: bool, dyn_given: bool, vel_given: bool) -> None:
    N = Q.shape[0]
    table = engine.table if has_table else TableArrays.placeholders(
        engine.index.lo.shape[0], engine.index.knee_index)
    ob = engine.objective
    trial_batch(  # type: ignore[call-arg]
        Q, Fa, Pa, Ma, TF, V, A, fb_index, Cfb, Tfb, Lfb, TG, *table.args(),
        *engine.index.args(), *engine.chain.args(), *engine.constants.args(),
        *engine.geometry.args(), *engine.dual.args(), ob.mp, ob.E, ob.kind, ob.physio,
        vel_given, *engine.emg.args(), out.forces, out.activations, out.tau, out.residual, out.knee,
        out.flags, max(1, min(N, 4 * numba.get_num_threads())), mark_direct, has_table,
        engine.has_geo, mode, tf_given, dyn_given)


def run_batch(engine: TickEngine, paths: MusclePaths, names: tuple[str, ...], Q: FloatArray,
              Fa: FloatArray, Pa: FloatArray, Ma: FloatArray, *, TF: FloatArray | None = None,
              V: FloatArray | None = None, A: FloatArray | None = None,
              speeds: FloatArray | None = None, targets: FloatArray | None = None
              ) -> BatchResult:
    """A whole trial compiled and in parallel (the engine's solve: the closed form or the
    dual QP), in two passes: every sample the table or the compiled geometry serves (flagged
    ``FLAG_OUT_OF_BAND`` / ``FLAG_OUT_OF_RANGE`` off the table), then, without the compiled
    geometry, the rest with coefficients computed by :meth:`limb.paths.MusclePaths.at`.

    Parameters
    ----------
    engine : the wired tick (its bundles and :attr:`~online.engine.TickEngine.solve_mode`).
    paths : the muscle paths (the second pass).
    names : the muscle names of the result.
    Q : (N, n) coordinates [rad]; Fa, Pa, Ma : (N, 3) foot force [N], point [m], moment [N m].
    TF : (N, nv) precomputed open-chain generalized forces (then the loads are not used).
    V, A : (N, n) velocities and accelerations: the full dynamic model.
    speeds : (N, n) the coordinates' velocities [rad/s] for the muscles' lengthening speeds
        alone (the objective's physiology; with ``V`` and ``A``, ``V`` serves).
    targets : (N, k) the EMG muscles' target activations [-] (the engine's EMG mode).

    Returns
    -------
    :class:`~online.results.BatchResult` (``time_us``: the mean per sample).

    Raises
    ------
    InputError : a solve mode the batch does not run (the Python solvers: use the step).
    """
    t0 = time.perf_counter()
    mode = engine.solve_mode
    if mode not in (SOLVE_CLOSED_FORM, SOLVE_DUAL):
        raise InputError(f"the compiled batch runs the closed form and the dual QP; solve "
                         f"mode {mode} is run sample by sample (ForceEstimator.step)")
    N, n = Q.shape
    m = len(names)
    ix = engine.index
    out = BatchResult.empty(N, m, n, names, nan=False)
    Q, Fa, Pa, Ma = (np.ascontiguousarray(x, dtype=float) for x in (Q, Fa, Pa, Ma))
    tf_given, dyn_given = TF is not None, V is not None and A is not None
    TFa = np.ascontiguousarray(TF, dtype=float) if TF is not None else np.zeros((1, ix.nv))
    vel_given = speeds is not None and not dyn_given
    Va = (np.ascontiguousarray(V, dtype=float) if dyn_given
          else np.ascontiguousarray(speeds, dtype=float) if vel_given else np.zeros((1, n)))
    Aa = np.ascontiguousarray(A, dtype=float) if dyn_given else np.zeros((1, n))
    no_fb = np.full(N, -1, dtype=np.int64)
    empty_C, empty_T, empty_L = np.zeros((1, n, m)), np.zeros((1, 2, m)), np.zeros((1, m))
    vrows = dyn_given or vel_given
    k_emg = engine.emg.em.shape[1]
    TG = (np.ascontiguousarray(targets, dtype=float) if targets is not None
          else np.full((N, k_emg), np.nan))
    if engine.available:
        # pass 1: every sample; without the compiled geometry those the table cannot serve
        # are marked NEED_DIRECT
        _batch_call(engine, Q, Fa, Pa, Ma, TFa, Va, Aa, no_fb, empty_C, empty_T, empty_L, TG,
                    out, True, engine.has_table, mode, tf_given, dyn_given, vel_given)
        rows = np.flatnonzero(out.flags & NEED_DIRECT)
        out.flags[rows] &= ~NEED_DIRECT
        if engine.has_table:
            inrange = np.all((Q[rows] >= ix.lo) & (Q[rows] <= ix.hi), axis=1)
            out.flags[rows[inrange]] |= FLAG_OUT_OF_BAND
    else:
        rows = np.arange(N)
    if rows.size:
        # pass 2: the coefficients of the remaining samples computed by limb.paths
        Cfb = np.zeros((rows.size, n, m))
        Tfb = np.zeros((rows.size, 2, m))
        Lfb = np.zeros((rows.size, m))
        finite = np.all(np.isfinite(Q[rows]), axis=1)
        for k, i in enumerate(rows):
            if not finite[k]:
                continue  # flagged and NaN by the compiled loop
            try:
                geo = paths.at(Q[i], check=False)
            except InputError:
                continue  # the four-bar cannot close here: the compiled loop flags it
            Cfb[k] = geo.C
            Tfb[k] = geo.C_knee_translation
            Lfb[k] = geo.lengths
        sub = BatchResult.empty(rows.size, m, n, names)
        sub.flags[:] = out.flags[rows]
        _batch_call(engine, Q[rows], Fa[rows], Pa[rows], Ma[rows],
                    TFa[rows] if tf_given else TFa, Va[rows] if vrows else Va,
                    Aa[rows] if dyn_given else Aa, np.arange(rows.size, dtype=np.int64), Cfb,
                    Tfb, Lfb, TG[rows], sub, False, False, mode, tf_given, dyn_given,
                    vel_given)
        for name in ("forces", "activations", "tau", "residual", "knee", "flags"):
            getattr(out, name)[rows] = getattr(sub, name)
    out.time_us[:] = (time.perf_counter() - t0) * 1e6 / max(N, 1)
    return out


def run_closed_form(engine: TickEngine, paths: MusclePaths, names: tuple[str, ...],
                    Q: FloatArray, Fa: FloatArray, Pa: FloatArray, Ma: FloatArray
                    ) -> BatchResult:
    """:func:`run_batch` for the foot loads (the former name)."""
    return run_batch(engine, paths, names, Q, Fa, Pa, Ma)
