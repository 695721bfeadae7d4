"""One streaming tick in one compiled call, and the ordered list of its arguments.

:func:`tick` runs, for one sample (``q`` [rad], foot force ``Fe`` [N] at ``Pe`` [m] with free
moment ``Me`` [N m], world frame): the input checks and the four-bar (:func:`online.kernel.pre`),
the generalized forces by the compiled chain (:func:`online.chain.tau_full`; or the caller's
``tf``, or with the inertial forces of :func:`online.chain.inertial`), the table lookup of ``C``
and ``C_txy`` (:func:`online.table.lookup_kernel`) or, where the table cannot serve, the compiled
muscle geometry (:func:`online.geometry.muscle_geometry`), and with ``solve`` the closed form and
the knee split (:func:`online.kernel.finish`).

Its arguments after ``(q, Fe, Pe, Me, solve)`` are the rooms' bundles, in the order of
:data:`TICK_GROUPS` (the table's ``t_``-prefixed, the model index, the chain, the tick's own
constants, the geometry's ``g_``-prefixed constants and scratch, the buffers, the switches):
:data:`TICK_SPEC` is that list, the packed wrapper :func:`online.tick_packed.tick_packed` is
generated from it (:mod:`online.packing`) and a test checks :func:`tick`'s signature against it.

Return: the flags (:mod:`limb.conventions` bits), with :data:`NEED_DIRECT` when the table cannot
serve the sample and there is no compiled geometry (``tau``, ``tf``, ``pose``, ``q_full`` are then
ready for the caller's own coefficients) and :data:`PRE_FAILED` when the input checks stopped
it (non-finite input, or the four-bar cannot close: nothing was computed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from limb.conventions import FLAG_EMG
from limb.layout import Bundle, Layout, array_field, scalar_field
from limb.model import ModelIndex
from online import chain, kernel
from online.chain import ChainArrays
from online.dual_kernels import OUT_CAPPED, OUT_FAILED, OUT_INFEASIBLE, dual_full
from online.dual_qp import DualArrays
from online.emg import EmgArrays, apply_targets, emg_step
from online.geometry import GeometryArrays, GeometryScratch, muscle_geometry
from online.jit import kernel_jit
from online.objective import ObjectiveArrays, muscle_limits
from online.table import TableArrays, lookup_kernel

__all__ = ["NEED_DIRECT", "PRE_FAILED", "SOLVE_CLOSED_FORM", "SOLVE_DUAL", "SOLVE_NONE",
           "TICK_GROUPS", "TICK_INPUTS", "TICK_LEADING", "TICK_SPEC",
           "TickBuffers", "TickConstants", "TickSwitches", "tick"]

FloatArray = NDArray[np.float64]

NEED_DIRECT = 1 << 20
""":func:`tick` could not use the table (out of range or band) and has no compiled geometry:
the caller computes ``C``."""

PRE_FAILED = 1 << 21
""":func:`tick` stopped at its input checks (non-finite or implausible input, or the four-bar
cannot close): nothing was computed. (A ``KNEE`` flag without it comes from the knee split of a
computed sample, whose outputs stand.)"""


@dataclass(frozen=True, eq=False)
class TickConstants(Bundle):
    """The solve's constants: closed-form weights ``w`` (m,) [-] (``A_i^2`` over its
    largest), ``f_max`` (m,) [N], the knee vector ``fb`` (:func:`online.kernel.knee_vector`)."""

    name = "tick constants"
    w: FloatArray = array_field("float64", 1)
    f_max: FloatArray = array_field("float64", 1)
    fb: FloatArray = array_field("float64", 1)


@dataclass(frozen=True, eq=False)
class TickBuffers(Bundle):
    """The tick's inputs, outputs and scratch, allocated once (:meth:`allocate`).

    Outputs: ``C`` (n, m) [m], ``T`` = ``C_txy`` (2, m) [-], ``L`` (m,) [m] (direct geometry
    only), ``tau`` (n,) [N m or N] the generalized muscle forces, ``forces`` (m,) [N],
    ``act`` (m,) [-], ``res`` (n,) = C F - tau, ``knee`` (4,) [N]; ``tf`` (nj,) the open-chain
    generalized forces (an input with the ``tf_given`` switch), ``pose`` (8,) the four-bar
    pose, ``q_full`` (nj,), ``fo`` (m,) the muscles' maximum forces of the tick [N] (``F_max``,
    or the force-length-velocity limit with physiology), ``wc`` (m,) the closed form's weights
    of the tick. Inputs of the dynamic model: ``v_in``, ``a_in`` (n,). Scratch: ``Rw``, ``ow``,
    ``work`` (n + e, n + e + 1; ``e`` locked-joint rows), ``wk``, ``d``, ``buf``, ``vf``,
    ``af``, ``ti``, ``dW``."""

    name = "tick buffers"
    q_full: FloatArray = array_field("float64", 1)
    pose: FloatArray = array_field("float64", 1)
    tf: FloatArray = array_field("float64", 1)
    Rw: FloatArray = array_field("float64", 3)
    ow: FloatArray = array_field("float64", 2)
    work: FloatArray = array_field("float64", 2)
    C: FloatArray = array_field("float64", 2)
    T: FloatArray = array_field("float64", 2)
    L: FloatArray = array_field("float64", 1)
    wk: FloatArray = array_field("float64", 1)
    d: FloatArray = array_field("float64", 1)
    buf: FloatArray = array_field("float64", 1)
    tau: FloatArray = array_field("float64", 1)
    forces: FloatArray = array_field("float64", 1)
    act: FloatArray = array_field("float64", 1)
    res: FloatArray = array_field("float64", 1)
    knee: FloatArray = array_field("float64", 1)
    v_in: FloatArray = array_field("float64", 1)
    a_in: FloatArray = array_field("float64", 1)
    vf: FloatArray = array_field("float64", 1)
    af: FloatArray = array_field("float64", 1)
    ti: FloatArray = array_field("float64", 1)
    dW: FloatArray = array_field("float64", 2)
    fo: FloatArray = array_field("float64", 1)
    wc: FloatArray = array_field("float64", 1)

    @classmethod
    def allocate(cls, index: ModelIndex, m: int, table: TableArrays,
                 f_max: FloatArray | None = None, locked: int = 0) -> TickBuffers:
        """Buffers for a model of ``index`` with ``m`` muscles, ``table``'s lookup sizes, the
        maximum forces ``f_max`` [N] (``fo``'s start) and ``locked`` locked-joint rows."""
        n, nj = index.lo.shape[0], index.nq
        nn = n + locked
        fo = np.ones(m) if f_max is None else np.array(f_max, dtype=float)
        return cls(index.q_locked.copy(), np.zeros(8), np.zeros(nj), np.zeros((nj, 3, 3)),
                   np.zeros((nj, 3)), np.zeros((nn, nn + 1)), np.zeros((n, m)),
                   np.zeros((2, m)), np.zeros(m), np.zeros(max(table.K, 1)), np.zeros(n),
                   np.zeros(max(table.P, 1)), np.zeros(n), np.zeros(m), np.zeros(m),
                   np.zeros(n), np.zeros(4), np.zeros(n), np.zeros(n), np.zeros(nj),
                   np.zeros(nj), np.zeros(nj), np.zeros((nj, 18)), fo, np.ones(m))


@dataclass(frozen=True, eq=False)
class TickSwitches(Bundle):
    """What the tick has and is given: ``has_table`` (a coefficient table), ``has_geo``
    (the compiled geometry), ``tf_given`` (``tf`` holds the caller's generalized forces),
    ``dyn_given`` (``v_in``/``a_in`` hold velocities and accelerations: full dynamic model).
    The last two are set per call in the pack."""

    name = "tick switches"
    has_table: bool = scalar_field("bool")
    has_geo: bool = scalar_field("bool")
    tf_given: bool = scalar_field("bool")
    dyn_given: bool = scalar_field("bool")


SOLVE_NONE = 0
"""``solve`` of :func:`tick`: coefficients and generalized forces only."""
SOLVE_CLOSED_FORM = 1
"""``solve`` of :func:`tick`: the closed form and the knee split."""
SOLVE_DUAL = 2
"""``solve`` of :func:`tick`: the bounded QP (dual Newton) and the knee split."""

TICK_LEADING: tuple[str, ...] = ("q", "Fe", "Pe", "Me", "solve")
""":func:`tick`'s per-call arguments, before the packed ones."""

TICK_INPUTS: tuple[str, ...] = ("q", "Fe", "Pe", "Me")
"""The per-call arrays that :func:`online.tick_packed.tick_self` reads from the pack (the
engine's input buffers, filled in place by the caller: :meth:`online.session.Session.sample`)."""

TICK_GROUPS: tuple[tuple[str, type[Bundle]], ...] = (
    ("t_", TableArrays), ("", ModelIndex), ("", ChainArrays), ("", TickConstants),
    ("g_", GeometryArrays), ("g_", GeometryScratch), ("", TickBuffers), ("d_", DualArrays),
    ("o_", ObjectiveArrays), ("", EmgArrays), ("", TickSwitches))
"""The bundles of :func:`tick`'s packed arguments, in order, with their name prefixes."""

TICK_SPEC: tuple[tuple[str, Layout], ...] = tuple(
    item for prefix, bundle in TICK_GROUPS for item in bundle.spec(prefix))
"""The packed arguments of :func:`tick` in order: ``(name, layout)``."""


@kernel_jit(fastmath=False, inline=True)
def tick(q, Fe, Pe, Me, solve,  # type: ignore[no-untyped-def]
         t_kn, t_klo, t_khi, t_nodes, t_inv, t_band, t_B, t_dB, t_blk, t_b_coords, t_b_pairs,
         t_node_grid, t_grid, t_cuts, t_cut_value, t_cell_row, t_centres, t_Mg, t_gdest, t_grp,
         t_gmono, t_scale, t_blend,
         q_cols, v_cols, q_locked, lo, hi, knee_index, iq_tx, iq_ty, iv_tx, iv_ty,
         parent, R0, p0, axis, revolute, mass, com, inertia, supports, foot, gravity,
         w, f_max, fb,
         g_pt_joint, g_pt_x0, g_mus_start, g_cond_point, g_cond_col, g_cond_val, g_mv_point,
         g_mv_col, g_mv_axis, g_mv_par, g_mv_x, g_mv_y, g_mv_b, g_mv_c, g_mv_d, g_mv_vcol,
         g_wr_int, g_wr_par, g_wr_frame, g_pw_start, g_pw_int, g_wr_nodes,
         g_P, g_dP, g_active, g_g, g_s, g_wf, g_nd_pos, g_nd_int, g_nd_arc, g_wT,
         q_full, pose, tf, Rw, ow, work, C, T, L, wk, d, buf, tau, forces, act, res, knee,
         v_in, a_in, vf, af, ti, dW, fo, wc,
         d_Mb, d_Nb,
         o_mp, o_E, o_kind, o_physio, o_vel_given,
         em, ea, eh, es, emg_in, et, e_given,
         has_table, has_geo, tf_given, dyn_given):
    """One streaming tick (see the module documentation). With ``tf_given``, ``tf`` already
    holds the caller's open-chain generalized forces (e.g. a floating-base inverse dynamics)
    and ``tau = -G^T tf``. With ``dyn_given``, the full dynamic model: the inertial forces of
    :func:`online.chain.inertial` at ``v_in``, ``a_in`` mapped through the four-bar
    (``v_full = G v``, ``a_full = G a + p''(theta) v_knee^2``) are taken off ``tf``.

    ``solve``: :data:`SOLVE_NONE` (coefficients and generalized forces only: the caller
    solves), :data:`SOLVE_CLOSED_FORM` or :data:`SOLVE_DUAL` (the bounded QP by
    :func:`online.dual_kernels.dual_full` in the dual QP's buffers ``d_Mb``, ``d_Nb``: exact,
    or the least-residual forces, flagged ``INFEASIBLE``), each followed by the knee split.
    With the activation objective or physiology (``o_kind``, ``o_physio``,
    :mod:`online.objective`) the tick first writes the muscles' maxima ``fo`` and the weights
    (:func:`online.objective.muscle_limits`; the lengths come from the table or the geometry,
    the speeds from ``v_in`` with ``dyn_given`` or ``o_vel_given``); the closed form meets the
    locked-joint rows ``o_E`` too. With an EMG mode (``ea``, :mod:`online.emg`) and the dual,
    the envelopes ``emg_in`` (``e_given``) give this tick's activations ``et``, the EMG
    muscles' targets or bounds."""
    n = q.shape[0]
    for k in range(q_locked.shape[0]):
        q_full[k] = q_locked[k]
    fl = kernel.pre(q, Fe, Pe, Me, lo, hi, knee_index, fb, q_cols, iq_tx, iq_ty, q_full, pose)
    if tf_given:
        fl |= kernel.tau_full_flags(tf, iv_tx, iv_ty)
    if dyn_given:
        fl |= kernel.motion_check(v_in, a_in)
    if fl & kernel.SKIP:
        return fl | PRE_FAILED
    if not tf_given:
        chain.tau_full(q_full, Fe, Pe, Me, parent, R0, p0, axis, revolute, mass, com, supports,
                       foot, gravity, Rw, ow, tf)
        if kernel.far_from_foot(Fe, Pe, ow[foot]):
            return fl | kernel.IMPLAUSIBLE | PRE_FAILED
    if dyn_given:
        if tf_given:  # (the estimator refuses both; the frames would be missing)
            chain.forward(q_full, parent, R0, p0, axis, revolute, Rw, ow)
        chain.subtract_inertial(v_in, a_in, q[knee_index], v_cols, knee_index, iv_tx, iv_ty,
                                fb, pose, parent, axis, revolute, mass, com, inertia, Rw, ow,
                                dW, vf, af, ti, tf)
    for k in range(n):
        tau[k] = -tf[v_cols[k]]
    tau[knee_index] -= pose[2] * tf[iv_tx] + pose[3] * tf[iv_ty]
    served = False
    if has_table and not fl & kernel.OUT_OF_RANGE:
        served = lookup_kernel(
            q, t_kn, t_klo, t_khi, t_nodes, t_inv, t_band, t_B, t_dB, t_blk, t_b_coords,
            t_b_pairs, t_node_grid, t_grid, t_cuts, t_cut_value, t_cell_row, t_centres, t_Mg,
            t_gdest, t_grp, t_gmono, t_scale, t_blend,
            C.shape[0] * C.shape[1], C.reshape(-1), T.reshape(-1), L, wk, d, buf, o_physio)
    if not served:
        if not has_geo:
            return fl | NEED_DIRECT
        if has_table and not fl & kernel.OUT_OF_RANGE:
            fl |= kernel.OUT_OF_BAND
        muscle_geometry(q, q_full, pose, v_cols, knee_index, iv_tx, iv_ty, parent, R0, p0,
                        axis, revolute, supports, Rw, ow, g_pt_joint, g_pt_x0, g_mus_start,
                        g_cond_point, g_cond_col, g_cond_val, g_mv_point, g_mv_col, g_mv_axis,
                        g_mv_par, g_mv_x, g_mv_y, g_mv_b, g_mv_c, g_mv_d, g_mv_vcol, g_wr_int,
                        g_wr_par, g_wr_frame, g_pw_start, g_pw_int, g_wr_nodes, g_P, g_dP,
                        g_active, g_g, g_s, g_wf, g_nd_pos, g_nd_int, g_nd_arc, g_wT, C, T, L,
                        not tf_given)  # frames: chain.tau_full
    custom = o_physio or o_kind == 1
    if custom and solve != SOLVE_NONE:
        muscle_limits(C, L, v_in, dyn_given or o_vel_given, o_mp, o_kind, o_physio, fo,
                      d_Mb[0:6], wc)
    if solve == SOLVE_CLOSED_FORM:
        if not kernel.closed_form_rows(C, o_E, wc if custom else w, tau, forces, work):
            fl |= kernel.SOLVER
            for k in range(forces.shape[0]):
                forces[k] = np.nan
        fl |= kernel.finish(C, T, forces, fo, tau, tf, iv_tx, iv_ty, q[knee_index], pose,
                            fb, act, res, knee, True, knee_index)
    elif solve == SOLVE_DUAL:
        if ea[5] > 0.0:
            if e_given:
                if emg_step(emg_in, em, ea, eh, es, et):
                    fl |= FLAG_EMG  # an envelope substituted: the targets stand, flagged
            else:  # an EMG-informed tick without its envelopes: no targets, flagged
                fl |= FLAG_EMG
                for r in range(et.shape[0]):
                    et[r] = np.nan
            apply_targets(et, em, ea, d_Mb[0:6])
        outcome = dual_full(C, tau, forces, d_Mb, d_Nb)
        if outcome & OUT_CAPPED:
            fl |= kernel.CAPPED
        outcome &= ~OUT_CAPPED
        if outcome == OUT_INFEASIBLE:
            fl |= kernel.INFEASIBLE
        elif outcome == OUT_FAILED:
            fl |= kernel.SOLVER
        fl |= kernel.finish(C, T, forces, fo, tau, tf, iv_tx, iv_ty, q[knee_index], pose,
                            fb, act, res, knee, False, knee_index)
    return fl
