"""Vectorised (compiled, multi-threaded) closed-form estimation over a whole trial.

One compiled loop runs, per sample: the table lookup of ``C`` and ``C_txy``
(:func:`online.table.lookup_kernel`; or coefficients computed directly beforehand for the
samples out of the table's band or without a table), the checks and four-bar of
:func:`online.kernel.pre`, the generalized forces of :func:`online.chain.tau_full`,
``tau = -(G^T tau_full)``, the closed form and :func:`online.kernel.finish` — the same
arithmetic as the streaming step, without a Python call per sample and without an (N, n, m)
array of coefficients. Samples are independent: chunks of them run in parallel (numba
``prange``), each with its scratch arrays allocated once.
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
from online.engine import TickEngine
from online.geometry import GeometryArrays, muscle_geometry
from online.results import BatchResult
from online.table import TableArrays, lookup_kernel
from online.tick import NEED_DIRECT, TickConstants

__all__ = ["BATCH_GROUPS", "closed_form_batch", "run_closed_form"]

FloatArray = NDArray[np.float64]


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
def closed_form_batch(Q, Fe, Pe, Me, fb_index, Cfb, Tfb,  # type: ignore[no-untyped-def]
                      t_kn, t_klo, t_khi, t_nodes, t_inv, t_band, t_B, t_dB, t_blk, t_b_coords,
                      t_b_pairs, t_node_grid, t_grid, t_cuts, t_cut_value, t_cell_row,
                      t_centres, t_Mg, t_gdest, t_grp, t_gmono, t_scale,
                      q_cols, v_cols, q_locked, lo, hi, knee_index, iq_tx, iq_ty, iv_tx, iv_ty,
                      parent, R0, p0, axis, revolute, mass, com, inertia, supports, foot,
                      gravity,
                      w, f_max, fb,
                      g_pt_joint, g_pt_x0, g_mus_start, g_cond_point, g_cond_col, g_cond_val,
                      g_mv_point, g_mv_col, g_mv_axis, g_mv_par, g_mv_x, g_mv_y, g_mv_b, g_mv_c,
                      g_mv_d, g_mv_vcol,
                      forces, act, tau, res, knee, flags, nchunk, mark_direct, has_table,
                      has_geo):
    """``fb_index[i] >= 0``: sample ``i`` uses ``Cfb/Tfb[fb_index[i]]`` (computed directly);
    otherwise the table (``has_table``). The constants come in the order of
    :data:`BATCH_GROUPS` (the bundles' fields). A finite sample the table cannot serve (out of the
    model's range or the band; every sample without a table) gets its coefficients from the
    compiled geometry with ``has_geo`` (:func:`online.geometry.muscle_geometry`; flag
    ``OUT_OF_BAND`` when a table was used and the sample is in range); otherwise, with
    ``mark_direct``, it is not solved: ``flags[i] |= NEED_DIRECT`` and its outputs are left as
    they are (the caller computes its coefficients and runs it again with ``fb_index``);
    without, it is solved with zero coefficients (flagged by the solve)."""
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
                    t_cell_row, t_centres, t_Mg, t_gdest, t_grp, t_gmono, t_scale,
                    nm, Cf, Tf, Ls, wk, d, buf, False)
                if not served:
                    direct = False
                    if has_geo and finite:
                        for kk in range(nj):
                            q_full[kk] = q_locked[kk]
                        pf = kernel.pre(Q[i], Fe[i], Pe[i], Me[i], lo, hi, knee_index, fb,
                                        q_cols, iq_tx, iq_ty, q_full, pose)
                        if not pf & (kernel.NONFINITE | kernel.KNEE):
                            if has_table and not pf & kernel.OUT_OF_RANGE:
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




BATCH_GROUPS: tuple[tuple[str, type[Bundle]], ...] = (
    ("t_", TableArrays), ("", ModelIndex), ("", ChainArrays), ("", TickConstants),
    ("g_", GeometryArrays))
"""The bundles of :func:`closed_form_batch`'s constants, in its order (after the samples and
the direct coefficients; before the outputs)."""


def _batch_call(engine: TickEngine, Q: FloatArray, Fa: FloatArray, Pa: FloatArray,
                Ma: FloatArray, fb_index: NDArray[np.int64], Cfb: FloatArray, Tfb: FloatArray,
                out: BatchResult, mark_direct: bool, has_table: bool) -> None:
    N = Q.shape[0]
    table = engine.table if has_table else TableArrays.placeholders(
        engine.index.lo.shape[0], engine.index.knee_index)
    closed_form_batch(  # type: ignore[call-arg]
        Q, Fa, Pa, Ma, fb_index, Cfb, Tfb, *table.args(), *engine.index.args(),
        *engine.chain.args(), *engine.constants.args(), *engine.geometry.args(), out.forces,
        out.activations, out.tau, out.residual, out.knee, out.flags,
        max(1, min(N, 4 * numba.get_num_threads())), mark_direct, has_table, engine.has_geo)


def run_closed_form(engine: TickEngine, paths: MusclePaths, names: tuple[str, ...],
                    Q: FloatArray, Fa: FloatArray, Pa: FloatArray, Ma: FloatArray
                    ) -> BatchResult:
    """The compiled closed form over a trial, in two passes: every sample the table or the
    compiled geometry serves (flagged ``FLAG_OUT_OF_BAND`` / ``FLAG_OUT_OF_RANGE`` off the
    table), then, without the compiled geometry, the rest with coefficients computed by
    :meth:`limb.paths.MusclePaths.at`.

    Parameters
    ----------
    engine : the wired tick (its bundles).
    paths : the muscle paths (the second pass).
    names : the muscle names of the result.
    Q : (N, n) coordinates [rad]; Fa, Pa, Ma : (N, 3) foot force [N], point [m], moment [N m].

    Returns
    -------
    :class:`~online.results.BatchResult` (``time_us``: the mean per sample).
    """
    t0 = time.perf_counter()
    N, n = Q.shape
    m = len(names)
    ix = engine.index
    # every row is written: pass 1 solves the served samples and the non-finite ones (NaN),
    # pass 2 the rest
    out = BatchResult.empty(N, m, n, names, nan=False)
    Q, Fa, Pa, Ma = (np.ascontiguousarray(x, dtype=float) for x in (Q, Fa, Pa, Ma))
    no_fb = np.full(N, -1, dtype=np.int64)
    empty_C, empty_T = np.zeros((1, n, m)), np.zeros((1, 2, m))
    if engine.available:
        # pass 1: every sample; without the compiled geometry those the table cannot serve
        # are marked NEED_DIRECT
        _batch_call(engine, Q, Fa, Pa, Ma, no_fb, empty_C, empty_T, out, True,
                    engine.has_table)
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
        sub = BatchResult.empty(rows.size, m, n, names)
        sub.flags[:] = out.flags[rows]
        _batch_call(engine, Q[rows], Fa[rows], Pa[rows], Ma[rows],
                    np.arange(rows.size, dtype=np.int64), Cfb, Tfb, sub, False, False)
        for name in ("forces", "activations", "tau", "residual", "knee", "flags"):
            getattr(out, name)[rows] = getattr(sub, name)
    out.time_us[:] = (time.perf_counter() - t0) * 1e6 / max(N, 1)
    return out
