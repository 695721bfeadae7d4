"""The online force-estimation step: what a rehabilitation robot calls every control tick.

Per sample (coordinates ``q`` [rad], external force ``F`` [N] at point ``P`` [m] and free
moment ``M`` [N m] on the foot, all in the world frame):

1. coefficients ``C`` (n x m) and ``C_txy`` (2 x m) from the offline table, or computed
   directly with Pinocchio when there is no table or ``q`` is out of its band (flagged);
2. ``tau_Mus = -(tau_G + tau_Ext)`` (quasi-static, the paper's eq. 2) or, with velocities and
   accelerations, ``-(tau_I + tau_G + tau_Ext)`` (full dynamic model);
3. muscle forces by the closed form or the bounded QP (:mod:`online.solvers`);
4. knee internal forces from the tibia's free body (:mod:`online.knee`).

Bad samples never stop the loop: non-finite inputs give a row of NaN with ``FLAG_NONFINITE``;
coordinates outside the model's ranges are computed directly and flagged; a QP that needs its
reserve actuators is flagged infeasible (forces with the least torque residual are returned).

The streaming API (:meth:`ForceEstimator.step`) writes into buffers allocated once; the result
it returns is a view on them, valid until the next call (``.copy()`` to keep it).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from limb.errors import InputError
from limb.model import Configuration, LimbModel
from limb.paths import MusclePaths
from online import kernel
from online.knee import KNEE_COLUMNS
from online.solvers import make_solver
from online.table import KNEE_TRANSLATION_SCALE

_NEED_DIRECT = 1 << 10  # online.batch.NEED_DIRECT (kept here to import batch lazily)
_PRE_FAILED = 1 << 11  # online.batch.PRE_FAILED

FloatArray = NDArray[np.float64]

FLAG_NONFINITE = 1
"""A non-finite input (NaN/inf): the sample is skipped, its outputs are NaN."""
FLAG_OUT_OF_RANGE = 2
"""A coordinate is outside the model's range: coefficients computed directly."""
FLAG_OUT_OF_BAND = 4
"""Outside the table's functional-DOF band: coefficients computed directly with Pinocchio."""
FLAG_INFEASIBLE = 8
"""The muscles cannot produce tau within their bounds: reserve torques were needed."""
FLAG_SOLVER = 16
"""The solver failed (singular C W C^T, or the QP did not converge)."""
FLAG_BOUNDS = 32
"""Closed form only: some force is negative or above F_max (the unbounded solution)."""
FLAG_KNEE = 64
"""The knee reaction could not be split into compressive contact and cruciate tension, or the
four-bar could not close at this flexion."""

FLAGS = {"nonfinite": FLAG_NONFINITE, "out_of_range": FLAG_OUT_OF_RANGE,
         "out_of_band": FLAG_OUT_OF_BAND, "infeasible": FLAG_INFEASIBLE,
         "solver": FLAG_SOLVER, "bounds": FLAG_BOUNDS, "knee": FLAG_KNEE}


def describe_flags(flags: int) -> list[str]:
    return [name for name, bit in FLAGS.items() if flags & bit]


@dataclass
class StepResult:
    """One sample's outputs (views on the estimator's buffers).

    ``forces`` [N] (m,), ``activations`` F/F_max (m,), ``tau`` the generalized muscle force
    required, ``tau_Mus`` [N m] (n,), ``residual`` = C F - tau_Mus [N m] (n,), ``knee``
    (4,) in the order of :data:`online.knee.KNEE_COLUMNS` [N], ``flags`` (bit mask),
    ``time_us`` the step's wall time [us]."""

    forces: FloatArray
    activations: FloatArray
    tau: FloatArray
    residual: FloatArray
    knee: FloatArray
    flags: int
    time_us: float

    def copy(self) -> StepResult:
        return StepResult(self.forces.copy(), self.activations.copy(), self.tau.copy(),
                          self.residual.copy(), self.knee.copy(), self.flags, self.time_us)


class ForceEstimator:
    """Streaming muscle and knee force estimation on a :class:`LimbModel`.

    Parameters
    ----------
    model : the limb.
    table : an :class:`online.table.CoefficientTable` (optional; without it the coefficients are
        computed directly with Pinocchio every tick).
    solver : ``"closed-form"``, ``"qp"`` (ProxSuite), ``"qp:<backend>"`` (qpsolvers) or
        ``"fusion"`` (EMG-informed QP, :class:`online.solvers.FusionQP`: pass ``emg_muscles``,
        ``fusion_weight`` and optionally ``free_coordinates``, then ``hill_forces`` to
        :meth:`step`).
    areas : cross-sectional areas A_i [m^2] (default: the muscle set's F_max / sigma).
    foot_body : the body the external load is applied to.
    patella : route the quadriceps' pull on the tibia through the patellar ligament
        (:mod:`online.patella`; the default). ``False``: the raw gait2392 segments act on the
        tibia (their last point is where the patella would be), which loads the knee split
        with the patellofemoral force.
    """

    def __init__(self, model: LimbModel, table: Any | None = None, *,
                 solver: str = "closed-form", areas: ArrayLike | None = None,
                 foot_body: str = "calcn_r", emg_muscles: tuple[str, ...] = (),
                 fusion_weight: float = 1.0, free_coordinates: tuple[str, ...] = (),
                 patella: bool = True, **solver_options: float):
        self.model = model
        self.paths = MusclePaths(model)
        self.table = table
        ms = model.muscles
        self.names = ms.names
        self.m, self.n = len(self.names), model.n
        self.f_max = ms.max_isometric_force
        self.areas = ms.areas if areas is None else np.asarray(areas, dtype=float)
        if self.areas.shape != (self.m,) or not np.all(self.areas > 0):
            raise InputError(f"areas must be {self.m} positive numbers [m^2]")
        self.solver_name = solver
        self.emg_index = np.array([ms.index(nm) for nm in emg_muscles], dtype=np.intp)
        self.solver: Any
        if solver == "fusion":
            from online.solvers import FusionQP

            if not emg_muscles:
                raise InputError("the fusion solver needs emg_muscles (e.g. tib_ant_r, "
                                 "soleus_r, med_gas_r, lat_gas_r)")
            free = tuple(model.coordinate_index(c) for c in free_coordinates)
            stress = (self.f_max / (self.areas * ms.specific_tension)) ** 2
            self.solver = FusionQP(self.n, self.f_max, stress, self.emg_index, fusion_weight,
                                   free, **solver_options)  # type: ignore[arg-type]
        else:
            self.solver = make_solver(solver, self.n, self.f_max, self.areas,
                                      ms.specific_tension, **solver_options)
        pm = model.pin_model
        if not pm.existFrame(foot_body):
            raise InputError(f"foot_body {foot_body!r} is not a body of the model")
        self._foot_joint = pm.frames[pm.getFrameId(foot_body)].parentJoint
        self._data = pm.createData()
        self._data_dyn = pm.createData()  # the dynamic path's RNEA (no allocation per tick)
        fb = model.fourbar
        # kernel constants and buffers
        self._closed_form = solver == "closed-form"
        self._w = (self.areas**2) / (self.areas**2).max()
        self._work = np.zeros((self.n, self.n + 1))
        from online.patella import no_links, patellar_links

        self.patella = patellar_links(model) if patella else no_links(model)
        self._fb = kernel.knee_vector(fb, self.patella)
        self._k = model.knee_index
        self._lo = model.ranges[:, 0].copy()
        self._hi = model.ranges[:, 1].copy()
        self._q_cols = model._q_cols.astype(np.int64)
        self._v_cols = model._v_cols.astype(np.int64)
        self._iq_tx, self._iq_ty = int(model._iq_tx), int(model._iq_ty)
        self._iv_tx, self._iv_ty = int(model._iv_tx), int(model._iv_ty)
        self._q_full = model._q_locked.copy()
        self._pose = np.zeros(8)
        self._tau_full = np.zeros(model.nv)
        from online.chain import ChainArrays

        self._chain = ChainArrays(pm, self._foot_joint)
        self.C = np.zeros((self.n, self.m))
        self.L = np.zeros(self.m)
        self.Ctxy = np.zeros((2, self.m))
        self._F = np.zeros(self.m)
        self._act = np.zeros(self.m)
        self._tau = np.zeros(self.n)
        self._res = np.zeros(self.n)
        self._knee = np.zeros(4)
        self._wrench = np.zeros(6)
        self.result = StepResult(self._F, self._act, self._tau, self._res, self._knee, 0, 0.0)
        self._geo: Any | None = None
        self._geo_dict = self._geometry_arrays()
        from online.geometry import CONSTANTS

        self._batch_geo = tuple(self._geo_dict[k] for k in CONSTANTS)
        # the one-call compiled tick (table path, see online.batch.tick / tick_packed)
        self._tick_pack: Any | None = None
        if table is not None:
            from online import batch

            self._tick = batch.tick_packed
            ch = self._chain
            tb = table
            K, P = tb._k_K, tb._k_P
            arrays = dict(
                t_nodes=tb._k_nodes, t_inv=tb._k_inv, t_band=tb._k_band, t_B=tb._B,
                t_dB=tb._dB, t_row_base=tb._k_row_base, t_cut_start=tb._k_cut_start,
                t_cut_coord=tb._k_cut_coord, t_cut_value=tb._k_cut_value,
                t_cut_stride=tb._k_cut_stride, t_centres=tb._k_centres, t_pa=tb._k_pa,
                t_pb=tb._k_pb, t_Mg=tb._k_Mg, t_gcols=tb._k_gcols, t_gstart=tb._k_gstart,
                t_gmono=tb._k_gmono, t_gnmono=tb._k_gnmono, t_goff=tb._k_goff,
                t_ccols=tb._k_ccols, w=self._w,
                f_max=self.f_max, lo=self._lo, hi=self._hi, fb=self._fb, q_cols=self._q_cols,
                v_cols=self._v_cols, q_locked=model._q_locked, parent=ch.parent, R0=ch.R0,
                p0=ch.p0, axis=ch.axis, revolute=ch.revolute, mass=ch.mass, com=ch.com,
                supports=ch.supports, gravity=ch.gravity, q_full=self._q_full,
                pose=self._pose, tf=self._tau_full, Rw=np.empty((model.nv, 3, 3)),
                ow=np.empty((model.nv, 3)), work=self._work, C=self.C, T=self.Ctxy, L=self.L,
                wk=np.empty(K), d=np.empty(self.n), buf=np.empty(P), tau=self._tau,
                forces=self._F, act=self._act, res=self._res, knee=self._knee,
                inertia=ch.inertia, v_in=np.zeros(self.n), a_in=np.zeros(self.n),
                vf=np.zeros(model.nv), af=np.zeros(model.nv), ti=np.zeros(model.nv),
                dW=np.zeros((model.nv, 18)))
            geo = self._geo_dict
            arrays.update({f"g_{k}": v for k, v in geo.items() if k != "mv_vcol"})
            scalars = dict(t_kn=tb.knee_index, t_klo=tb.knee_range[0],
                           t_khi=tb.knee_range[1], t_scale=KNEE_TRANSLATION_SCALE,
                           knee_index=self._k, iq_tx=self._iq_tx, iq_ty=self._iq_ty,
                           foot=ch.foot, t_gcoef=tb._k_gcoef,
                           has_geo=float(self._geo is not None), g_mv_vcol=geo["mv_vcol"],
                           tf_given=0.0, dyn_given=0.0)
            self._tick_pack = batch.TickPack(arrays, scalars)
            self._tf_slot = batch.TICK_SCALARS.index("tf_given")
            self._dyn_slot = batch.TICK_SCALARS.index("dyn_given")
            self._v_in, self._a_in = arrays["v_in"], arrays["a_in"]

    def _geometry_arrays(self) -> dict[str, Any]:
        """The compiled direct geometry's arrays (:mod:`online.geometry`) for the tick, or
        placeholders of the right types when these paths need the Python path (wrapping)."""
        from online.geometry import CONSTANTS, SCRATCH, GeometryArrays

        self._geo = GeometryArrays(self.paths) if GeometryArrays.supported(self.paths) else None
        if self._geo is None:
            return GeometryArrays.placeholders()
        return dict(zip(CONSTANTS + SCRATCH, self._geo.arrays(), strict=True))

    # ------------------------------------------------------------------ streaming
    def step(self, q: ArrayLike, force: ArrayLike = (0.0, 0.0, 0.0),
             point: ArrayLike = (0.0, 0.0, 0.0), moment: ArrayLike = (0.0, 0.0, 0.0),
             v: ArrayLike | None = None, a: ArrayLike | None = None, *,
             tau_full: ArrayLike | None = None, hill_forces: ArrayLike | None = None
             ) -> StepResult:
        """One control tick; see the module documentation. Pass float64 numpy arrays for the
        fastest path (tuples and lists are converted).

        ``tau_full`` (nv,) [N m, N]: precomputed open-chain generalized forces in Pinocchio's
        velocity order (``tau_full = J^T w_ext - rnea(q_full, v_full, a_full)``, the applied
        minus the inertial forces, knee translations included; e.g. the leg rows of a
        floating-base inverse dynamics, :mod:`limb.trial`). Then ``force``/``point``/``moment``
        and ``v``/``a`` are not used and ``tau_Mus = -G^T tau_full``."""
        t0 = time.perf_counter()
        r = self.result
        qa = q if type(q) is np.ndarray and q.dtype == np.float64 else np.asarray(q, float)
        Fe = (force if type(force) is np.ndarray and force.dtype == np.float64
              else np.asarray(force, float))
        Pe = (point if type(point) is np.ndarray and point.dtype == np.float64
              else np.asarray(point, float))
        Me = (moment if type(moment) is np.ndarray and moment.dtype == np.float64
              else np.asarray(moment, float))
        if qa.shape != (self.n,) or Fe.shape != (3,) or Pe.shape != (3,) or Me.shape != (3,):
            raise InputError(f"step needs q ({self.n},) and force, point, moment (3,), got "
                             f"{qa.shape}, {Fe.shape}, {Pe.shape}, {Me.shape}")
        dyn = v is not None and a is not None
        tf_in = None
        if tau_full is not None:
            tf_in = (tau_full if type(tau_full) is np.ndarray and tau_full.dtype == np.float64
                     else np.asarray(tau_full, dtype=float))
            if tf_in.shape != (self.model.nv,):
                raise InputError(f"tau_full must have shape ({self.model.nv},) (Pinocchio "
                                 f"velocity order), got {tf_in.shape}")
            if dyn:
                raise InputError("pass either v and a or tau_full, not both")
            if not math.isfinite(tf_in.sum()):
                return self._fail(FLAG_NONFINITE, t0)
        va = aa = None
        if dyn:
            va = np.asarray(v, dtype=float)
            aa = np.asarray(a, dtype=float)
            if va.shape != (self.n,) or aa.shape != (self.n,):
                raise InputError(f"v and a must have shape ({self.n},), got {va.shape}, "
                                 f"{aa.shape}")
            if not (math.isfinite(va.sum()) and math.isfinite(aa.sum())):
                return self._fail(FLAG_NONFINITE, t0)
        pk = self._tick_pack
        if pk is not None and hill_forces is None:
            slot = -1
            if tf_in is not None:
                self._tau_full[:] = tf_in
                slot = self._tf_slot
            elif dyn:
                self._v_in[:] = va
                self._a_in[:] = aa
                slot = self._dyn_slot
            if slot >= 0:
                pk.scalars[slot] = 1.0
            try:
                fl = self._tick(qa, Fe, Pe, Me, self._closed_form, pk.addr, pk.shape,
                                pk.scalars)
            finally:
                if slot >= 0:
                    pk.scalars[slot] = 0.0
            if not fl & (_NEED_DIRECT | _PRE_FAILED):
                if not self._closed_form:
                    F = self._F
                    if not self.solver.solve(self.C, self._tau, F):
                        fl |= FLAG_SOLVER
                    if not self.solver.feasible():
                        fl |= FLAG_INFEASIBLE
                    fl |= kernel.finish(self.C, self.Ctxy, F, self.f_max, self._tau,
                                        self._tau_full, self._iv_tx, self._iv_ty, qa[self._k],
                                        self._pose, self._fb, self._act, self._res,
                                        self._knee, False, self._k)
                r.flags = fl
                r.time_us = (time.perf_counter() - t0) * 1e6
                return r
            if fl & _PRE_FAILED:
                return self._fail(fl & ~_PRE_FAILED, t0)
            # out of range or band: the general path below computes C directly
        flags = kernel.pre(qa, Fe, Pe, Me, self._lo, self._hi, self._k, self._fb, self._q_cols,
                           self._iq_tx, self._iq_ty, self._q_full, self._pose)
        if flags & (FLAG_NONFINITE | FLAG_KNEE):
            return self._fail(flags, t0)
        model = self.model
        pm, data = model.pin_model, self._data
        q_full = self._q_full
        if tf_in is None:
            pin.computeJointJacobians(pm, data, q_full)
            g = pin.computeGeneralizedGravity(pm, data, q_full)
            J = pin.getJointJacobian(pm, data, self._foot_joint, pin.ReferenceFrame.WORLD)
        use_table = False
        if self.table is not None and not flags & FLAG_OUT_OF_RANGE:
            use_table = self.table.lookup(qa, self.C, self.L, self.Ctxy)
            if not use_table:
                flags |= FLAG_OUT_OF_BAND
        cfg = None
        if not use_table or dyn:
            cfg = Configuration(model, qa, check=False, data=self._data)
        if not use_table:
            geo = self.paths.compute(cfg)  # type: ignore[arg-type]
            self.C[:] = geo.C
            self.L[:] = geo.lengths
            self.Ctxy[:] = geo.C_knee_translation
        tau, tau_full = self._tau, self._tau_full
        if tf_in is not None:
            tau_full[:] = tf_in
            np.negative(tau_full[self._v_cols], out=tau)
            tau[self._k] -= (self._pose[2] * tau_full[self._iv_tx]
                             + self._pose[3] * tau_full[self._iv_ty])
        else:
            kernel.generalized(g, J, Fe, Pe, Me, self._v_cols, self._iv_tx, self._iv_ty,
                               self._k, self._pose, tau_full, tau)
        if dyn:
            tau_full -= self._inertial_full(cfg, va, aa)  # type: ignore[arg-type]
            np.dot(tau_full, cfg.G, out=tau)  # type: ignore[union-attr]
            np.negative(tau, out=tau)
        F = self._F
        if self._closed_form:
            if not kernel.closed_form(self.C, self._w, tau, F, self._work):
                F.fill(np.nan)
                flags |= FLAG_SOLVER
        elif hill_forces is not None and self.solver_name == "fusion":
            if not self.solver.solve_with_targets(self.C, tau, np.asarray(hill_forces, float),
                                                  F):
                flags |= FLAG_SOLVER
            if not self.solver.feasible():
                flags |= FLAG_INFEASIBLE
        else:
            if not self.solver.solve(self.C, tau, F):
                flags |= FLAG_SOLVER
            if not self.solver.feasible():  # type: ignore[union-attr]
                flags |= FLAG_INFEASIBLE
        flags |= kernel.finish(self.C, self.Ctxy, F, self.f_max, tau, tau_full, self._iv_tx,
                               self._iv_ty, qa[self._k], self._pose, self._fb, self._act,
                               self._res, self._knee, self._closed_form, self._k)
        r.flags = flags
        r.time_us = (time.perf_counter() - t0) * 1e6
        return r

    def _inertial_full(self, cfg: Configuration, v: FloatArray, a: FloatArray) -> FloatArray:
        m = self.model
        vf = cfg.G @ v
        af = cfg.G @ a
        k = m.knee_index
        af[m._iv_tx] += cfg.knee.ddp[0] * v[k] ** 2
        af[m._iv_ty] += cfg.knee.ddp[1] * v[k] ** 2
        pm = m.pin_model
        data = self._data_dyn
        return np.asarray(pin.rnea(pm, data, cfg.q_full, vf, af)
                          - pin.computeGeneralizedGravity(pm, data, cfg.q_full))

    def _run_compiled(self, Q: FloatArray, Fa: FloatArray, Pa: FloatArray, Ma: FloatArray
                      ) -> BatchResult:
        """The compiled closed form over a trial (:mod:`online.batch`), in two passes: the
        samples the table serves, then those outside the model's ranges or the table's band,
        with their coefficients computed directly (flagged ``FLAG_OUT_OF_RANGE`` /
        ``FLAG_OUT_OF_BAND``)."""
        from online import batch

        t0 = time.perf_counter()
        N = Q.shape[0]
        # every row is written: pass 1 solves the served samples and the non-finite ones
        # (NaN), pass 2 the rest
        out = BatchResult.empty(N, self.m, self.n, self.names, nan=False)
        Q, Fa, Pa, Ma = (np.ascontiguousarray(x) for x in (Q, Fa, Pa, Ma))
        tb = self.table
        no_fb = np.full(N, -1, dtype=np.int64)
        empty_fb = np.zeros((1, self.n, self.m)), np.zeros((1, 2, self.m))
        targs = self._table_args(tb) if tb is not None else self._no_table_args()
        if tb is not None or self._geo is not None:
            # pass 1: every sample; without the compiled geometry those the table cannot serve
            # are marked NEED_DIRECT
            self._batch_kernel(Q, Fa, Pa, Ma, no_fb, *empty_fb, targs, out, True)
            rows = np.flatnonzero(out.flags & batch.NEED_DIRECT)
            out.flags[rows] &= ~batch.NEED_DIRECT
            if tb is not None:
                inrange = np.all((Q[rows] >= self._lo) & (Q[rows] <= self._hi), axis=1)
                out.flags[rows[inrange]] |= FLAG_OUT_OF_BAND
        else:
            rows = np.arange(N)
        if rows.size:
            # pass 2: the coefficients of the remaining samples computed by limb.paths
            Cfb = np.zeros((rows.size, self.n, self.m))
            Tfb = np.zeros((rows.size, 2, self.m))
            finite = np.all(np.isfinite(Q[rows]), axis=1)
            for k, i in enumerate(rows):
                if not finite[k]:
                    continue  # flagged and NaN by the compiled loop
                try:
                    geo = self.paths.at(Q[i], check=False)
                except InputError:
                    continue  # the four-bar cannot close here: the compiled loop flags it
                Cfb[k] = geo.C
                Tfb[k] = geo.C_knee_translation
            sub = BatchResult.empty(rows.size, self.m, self.n, self.names)
            sub.flags[:] = out.flags[rows]
            self._batch_kernel(Q[rows], Fa[rows], Pa[rows], Ma[rows],
                               np.arange(rows.size, dtype=np.int64), Cfb, Tfb,
                               self._no_table_args(), sub, False)
            for name in ("forces", "activations", "tau", "residual", "knee", "flags"):
                getattr(out, name)[rows] = getattr(sub, name)
        out.time_us[:] = (time.perf_counter() - t0) * 1e6 / max(N, 1)
        return out

    def _table_args(self, tb: Any) -> tuple[Any, ...]:
        return (True, tb.knee_index, tb.knee_range[0], tb.knee_range[1], tb._k_nodes,
                tb._k_inv, tb._k_band, tb._B, tb._dB, tb._k_row_base, tb._k_cut_start,
                tb._k_cut_coord, tb._k_cut_value, tb._k_cut_stride, tb._k_centres,
                tb._k_pa, tb._k_pb, *tb._grouped(), KNEE_TRANSLATION_SCALE)

    def _batch_kernel(self, Q: FloatArray, Fa: FloatArray, Pa: FloatArray, Ma: FloatArray,
                      fb_index: NDArray[np.int64], Cfb: FloatArray, Tfb: FloatArray,
                      targs: tuple[Any, ...], out: BatchResult, mark_direct: bool) -> None:
        """One call of :func:`online.batch.closed_form_batch` writing into ``out``."""
        import numba

        from online import batch

        ch = self._chain
        N = Q.shape[0]
        batch.closed_form_batch(  # type: ignore[call-arg]
            Q, Fa, Pa, Ma, fb_index, Cfb, Tfb, *targs, self._w, self.f_max, self._lo,
            self._hi, self._k, self._fb, self._q_cols, self._v_cols, self.model._q_locked,
            self._iq_tx, self._iq_ty, ch.parent, ch.R0, ch.p0, ch.axis, ch.revolute, ch.mass,
            ch.com, ch.supports, ch.foot, ch.gravity, out.forces, out.activations, out.tau,
            out.residual, out.knee, out.flags, max(1, min(N, 4 * numba.get_num_threads())),
            mark_direct, self._geo is not None, *self._batch_geo)

    def _no_table_args(self) -> tuple[Any, ...]:
        """Placeholder table arrays (of the right types) for a batch without a table."""
        i1 = np.zeros(2, dtype=np.int64)
        f2 = np.zeros((2, 2))
        return (False, self._k, 0.0, 0.0, np.zeros(2), np.zeros(2), np.zeros(0, np.int64),
                f2, f2, i1, np.zeros(3, np.int64), np.zeros(0, np.int64), np.zeros(0),
                np.zeros(0, np.int64), np.zeros((1, self.n)), np.zeros(0, np.int64),
                np.zeros(0, np.int64), np.zeros(1, np.float32), np.zeros(1, np.int64),
                np.zeros(1, np.int64), np.zeros((0, 1), np.int64), np.zeros(0, np.int64),
                np.zeros(0, np.int64), 0, np.zeros(0, np.int64), 1.0)

    def _fail(self, flags: int, t0: float) -> StepResult:
        r = self.result
        for arr in (self._F, self._act, self._tau, self._res, self._knee):
            arr.fill(np.nan)
        r.flags = flags
        r.time_us = (time.perf_counter() - t0) * 1e6
        return r

    # ------------------------------------------------------------------ batch
    def run(self, Q: ArrayLike, force: ArrayLike | None = None, point: ArrayLike | None = None,
            moment: ArrayLike | None = None, V: ArrayLike | None = None,
            A: ArrayLike | None = None, *, tau_full: ArrayLike | None = None,
            hill_forces: ArrayLike | None = None) -> BatchResult:
        """Every sample of a trial (one output row per input row). The closed form without
        velocities runs compiled and vectorised (:mod:`online.batch`, ``time_us`` is then the
        mean per sample); the QP, the dynamic model and precomputed ``tau_full`` (N, nv) (see
        :meth:`step`) go through :meth:`step`."""
        Qa = np.asarray(Q, dtype=float)
        if Qa.ndim != 2 or Qa.shape[1] != self.n:
            raise InputError(f"Q must have shape (N, {self.n}), got {Qa.shape}")
        N = Qa.shape[0]

        def arr3(x: ArrayLike | None, name: str) -> FloatArray:
            if x is None:
                return np.zeros((N, 3))
            xa = np.asarray(x, dtype=float)
            if xa.shape != (N, 3):
                raise InputError(f"{name} must have shape ({N}, 3), got {xa.shape}")
            return xa

        Fa, Pa, Ma = arr3(force, "force"), arr3(point, "point"), arr3(moment, "moment")
        dyn = V is not None and A is not None
        TF = None
        if tau_full is not None:
            TF = np.asarray(tau_full, dtype=float)
            if TF.shape != (N, self.model.nv):
                raise InputError(f"tau_full must have shape ({N}, {self.model.nv}), got "
                                 f"{TF.shape}")
        HF = None if hill_forces is None else np.asarray(hill_forces, dtype=float)
        if HF is not None and HF.shape != (N, self.emg_index.size):
            raise InputError(f"hill_forces must have shape ({N}, {self.emg_index.size}), got "
                             f"{HF.shape}")
        if self._closed_form and not dyn and TF is None:
            return self._run_compiled(Qa, Fa, Pa, Ma)
        Va = np.asarray(V, dtype=float) if dyn else None
        Aa = np.asarray(A, dtype=float) if dyn else None
        out = BatchResult.empty(N, self.m, self.n, self.names)
        for i in range(N):
            res = self.step(Qa[i], Fa[i], Pa[i], Ma[i],
                            None if Va is None else Va[i], None if Aa is None else Aa[i],
                            tau_full=None if TF is None else TF[i],
                            hill_forces=None if HF is None else HF[i])
            out.store(i, res)
        return out


@dataclass
class BatchResult:
    """Outputs of a whole trial: one row per input sample."""

    names: tuple[str, ...]
    forces: FloatArray
    activations: FloatArray
    tau: FloatArray
    residual: FloatArray
    knee: FloatArray
    flags: NDArray[np.int64]
    time_us: FloatArray

    @classmethod
    def empty(cls, N: int, m: int, n: int, names: tuple[str, ...], *, nan: bool = True
              ) -> BatchResult:
        """Outputs for ``N`` samples: NaN (``nan=False``: uninitialised, for a writer that
        fills every row; flags are always zero)."""
        new = (lambda shape: np.full(shape, np.nan)) if nan else np.empty  # noqa: E731
        return cls(names, new((N, m)), new((N, m)), new((N, n)), new((N, n)), new((N, 4)),
                   np.zeros(N, dtype=np.int64), np.zeros(N))

    def store(self, i: int, r: StepResult) -> None:
        """Copy one step's result into row ``i``."""
        self.forces[i] = r.forces
        self.activations[i] = r.activations
        self.tau[i] = r.tau
        self.residual[i] = r.residual
        self.knee[i] = r.knee
        self.flags[i] = r.flags
        self.time_us[i] = r.time_us

    def columns(self) -> tuple[list[str], FloatArray]:
        """Labels and data for a results file: forces, knee forces, residuals, flags."""
        labels = [f"{n}_force_N" for n in self.names] + list(KNEE_COLUMNS)
        labels += [f"residual_{i}_Nm" for i in range(self.residual.shape[1])]
        labels += ["flags"]
        data = np.hstack([self.forces, self.knee, self.residual,
                          self.flags[:, None].astype(float)])
        return labels, data
