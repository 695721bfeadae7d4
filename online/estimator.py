"""The online force-estimation step: what a rehabilitation robot calls every control tick.

Per sample (coordinates ``q`` [rad], external force ``F`` [N] at point ``P`` [m] and free
moment ``M`` [N m] on the foot, all in the world frame):

1. coefficients ``C`` (n x m) and ``C_txy`` (2 x m) from the offline table, or computed
   directly when there is no table or ``q`` is out of its band (flagged);
2. ``tau_Mus = -(tau_G + tau_Ext)`` (quasi-static, the paper's eq. 2) or, with velocities and
   accelerations, ``-(tau_I + tau_G + tau_Ext)`` (full dynamic model);
3. muscle forces by the closed form or a bounded solver (:mod:`online.solvers`, behind the
   :class:`~online.qp_base.Solver` protocol);
4. knee internal forces from the tibia's free body (:mod:`online.knee`).

Steps 1-2 (and 3-4 for the closed form) run in one compiled call (:mod:`online.tick`, wired
by :class:`online.engine.TickEngine`; paths that wrap included); samples it cannot serve (moving
points whose functions are not piecewise cubic, out of the band) go through the Python
reference (:mod:`online.reference`). Trials
(:meth:`ForceEstimator.run`) run the compiled, parallel batch for the closed form
(:func:`online.batch.run_batch`) for the closed form and the dual QP, and the step otherwise.

Bad samples never stop the loop: non-finite inputs give a row of NaN with ``FLAG_NONFINITE``,
implausible foot loads (beyond :data:`limb.conventions.MAX_FOOT_FORCE` and its companions) one
with ``FLAG_IMPLAUSIBLE``; coordinates outside the model's ranges are computed directly and
flagged; a QP that needs its reserve actuators is flagged infeasible (forces with the least
torque residual are returned).

The streaming API (:meth:`ForceEstimator.step`) writes into buffers allocated once; the result
it returns is a view on them, valid until the next call (``.copy()`` to keep it).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.conventions import (
    FLAG_BOUNDS,
    FLAG_CAPPED,
    FLAG_EMG,
    FLAG_IMPLAUSIBLE,
    FLAG_INFEASIBLE,
    FLAG_KNEE,
    FLAG_NONFINITE,
    FLAG_OUT_OF_BAND,
    FLAG_OUT_OF_RANGE,
    FLAG_SOLVER,
    FLAGS,
    TIBIAL_SLOPE_RANGE,
    describe_flags,
)
from limb.errors import InputError, OptionError
from limb.model import LimbModel, unknown_body
from limb.paths import MusclePaths
from online import kernel
from online.batch import run_batch
from online.emg import NOT_PER_TICK, EmgArrays, apply_targets, check_solver, emg_step
from online.engine import TickEngine
from online.jit import bound_entry
from online.objective import Objective, ObjectiveArrays, muscle_limits
from online.patella import no_links, patellar_links
from online.qp_base import Solver, Status
from online.reference import ReferenceTick
from online.results import BatchResult, StepResult
from online.solvers import make_solver
from online.tick import NEED_DIRECT, PRE_FAILED, SOLVE_NONE
from online.tick_call import FAILED, tick_call
from online.tick_packed import tick_self

if TYPE_CHECKING:  # pragma: no cover
    from limb.emgmodel import EmgModel
    from online.table import CoefficientTable

__all__ = ["FLAGS", "FLAG_BOUNDS", "FLAG_CAPPED", "FLAG_IMPLAUSIBLE", "FLAG_INFEASIBLE",
           "FLAG_KNEE", "FLAG_NONFINITE",
           "FLAG_OUT_OF_BAND", "FLAG_OUT_OF_RANGE", "FLAG_SOLVER", "BatchResult",
           "ForceEstimator", "StepResult", "describe_flags"]

FloatArray = NDArray[np.float64]

_STATUS_FLAGS: dict[int, int] = {Status.SOLVED: 0, Status.INFEASIBLE: FLAG_INFEASIBLE,
                                  Status.FAILED: FLAG_SOLVER, Status.CAPPED: FLAG_CAPPED}


def _f64(x: ArrayLike, what: str = "input") -> FloatArray:
    if type(x) is np.ndarray and x.dtype == np.float64:
        return x
    return _as_float(x, what)


def _as_float(x: ArrayLike, what: str) -> FloatArray:
    """``x`` as float64, or one line naming ``what``: a string or a complex number is no
    coordinate or force (numpy would raise a bare ValueError, or drop the imaginary part)."""
    a = np.asarray(x)
    if a.dtype.kind not in "biuf":
        if a.dtype.kind == "O":
            try:
                return np.asarray(a, float)
            except (TypeError, ValueError):
                pass
        raise InputError(f"{what} must be real numbers, got {a.dtype} "
                         f"({str(x)[:40]!r}); pass a float array (SI units, radians)")
    return np.asarray(a, float)


_NO_EMG_MODEL = ("{0} was given to an estimator without an EMG model: it would change "
                 "nothing; build the estimator with emg_model="
                 "limb.emgmodel.load_emg_model('emg_model.json') (or leave {0} out)")
_ONE_OF_VA = ("{0} was given without {1}: the full dynamic model needs both the velocities "
              "and the accelerations (pass both, or neither for the quasi-static model)")

class ForceEstimator:
    """Streaming muscle and knee force estimation on a :class:`LimbModel`.

    Parameters
    ----------
    model : the limb.
    table : an :class:`online.table.CoefficientTable` (optional; without it the coefficients
        are computed directly every tick: compiled where the paths allow, else Pinocchio).
    solver : ``"closed-form"``, ``"dual"``, ``"qp"`` (ProxSuite), ``"daqp"``,
        ``"qp:<backend>"`` (qpsolvers) or ``"fusion"`` (EMG-informed QP,
        :class:`online.solvers.FusionQP`: pass ``emg_muscles``, ``fusion_weight`` and
        optionally ``free_coordinates``, then ``hill_forces`` to :meth:`step`); see
        :func:`online.solvers.make_solver`.
    areas : (m,) cross-sectional areas A_i [m^2] (default: the muscle set's F_max / sigma).
    foot_body : the body the external load is applied to.
    emg_muscles : the muscles with Hill-model targets (``fusion``).
    fusion_weight : the targets' weight ``w`` [-] (``fusion``).
    free_coordinates : coordinates whose generalized force is not imposed (``fusion``).
    patella : route the quadriceps' pull on the tibia through the patellar ligament
        (:mod:`online.patella`; the default). ``False``: the raw gait2392 segments act on the
        tibia (their last point is where the patella would be), which loads the knee split
        with the patellofemoral force.
    compiled : ``False``: every sample through the Python reference (:mod:`online.reference`,
        Pinocchio, ~100 us; the oracle of the tests), the batch included.
    emg_model : an EMG-driven Hill model (:class:`limb.emgmodel.EmgModel`): its muscles'
        activations become targets (``emg_mode`` ``"hybrid"``, weight ``emg_weight``) or
        bounds (``"assisted"``, ``emg_band``) of the bounded solver (:mod:`online.emg`); the
        objective's physiology is then on (the Hill model of every muscle), the driven
        muscles' lengths the model's. Pass the envelopes to :meth:`step` (``emg=``) at
        ``rate_hz`` [Hz], or :meth:`run` the model's activations (``targets=``).
    ligaments : the knee split (:data:`online.kernel.LIGAMENTS`): ``"cruciates"`` (the cruciate
        that resists the shear takes it in tension) or ``"none"`` (a total knee replacement
        without cruciates: the insert carries the shear, the contact normal force is the
        reaction's axial component) or ``"pcl"`` (a cruciate-retaining replacement: the PCL
        takes posterior tibial shear, the insert the anterior shear the ACL would).
    tibial_slope : the plateau's posterior slope [rad] (:data:`limb.conventions.
        TIBIAL_SLOPE_RANGE`; default 0: the plateau normal is the tibia's long axis): the
        contact normal and the shear the cruciate or insert carries are the sloped plateau's
        (:mod:`online.knee`). The muscle forces do not change.
    objective : the objective and OpenSim's static-optimisation options
        (:class:`online.objective.Objective`: ``kind`` stress or activation, ``exponent`` 2,
        ``physiology``, ``min_activation``, ``locked_joints``); default the stress objective.
    **solver_options : the solver's own options (e.g. ``tol``, ``max_iter``).

    Raises
    ------
    InputError : bad areas, unknown foot body.
    UnknownNameError : an EMG muscle or (``fusion``) a free coordinate that the model lacks.
    SolverError : unknown solver or option.
    """

    def __init__(self, model: LimbModel, table: CoefficientTable | None = None, *,
                 solver: str = "closed-form", areas: ArrayLike | None = None,
                 foot_body: str = "calcn_r", emg_muscles: tuple[str, ...] = (),
                 fusion_weight: float = 1.0, free_coordinates: tuple[str, ...] = (),
                 patella: bool = True, compiled: bool = True,
                 objective: Objective | None = None, ligaments: str = "cruciates",
                 emg_model: EmgModel | None = None, emg_mode: str = "hybrid",
                 emg_weight: float = 1.0, emg_band: float = 0.25, rate_hz: float = 100.0,
                 tibial_slope: float = 0.0, **solver_options: float):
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
        ob = objective if objective is not None else Objective()
        self.emg_model = emg_model
        self.rate_hz = float(rate_hz)
        if emg_model is not None:
            check_solver(solver)
            ob = replace(ob, physiology=True)
            ms = emg_model.muscle_set(ms)
        if solver == "closed-form" and ob.min_activation:
            raise InputError(f"min_activation {ob.min_activation:g} with the closed form: it is "
                             "unbounded (its forces leave [0, F_max], flagged bounds), so a "
                             "lower activation bound cannot hold; give solver dual, qp or daqp "
                             "(--solver dual), or drop it")
        if solver == "closed-form" and ob.physiology and ob.kind == "stress":
            raise InputError("physiology with the closed form and the stress objective changes "
                             "nothing: the closed form's weights are the areas' (its maxima "
                             "bound nothing); give the activation objective (--objective "
                             "activation), or a bounded solver (--solver dual), or drop it")
        self.objective = ob
        self.locked_names: tuple[str, ...] = ()
        locked: FloatArray | None = None
        if ob.locked_joints:
            self.locked_names, locked = model.locked_rows()
        if locked is not None and locked.shape[0] == 0:
            locked = None
        options: dict[str, object] = dict(solver_options)
        if solver != "closed-form":
            if ob.min_activation:
                options["min_activation"] = ob.min_activation
            if locked is not None:
                options["locked"] = locked
        if solver == "fusion":
            options.update(emg_index=self.emg_index, weight=fusion_weight,
                           free_rows=tuple(model.coordinate_index(c) for c in free_coordinates))
        self.solver: Solver = make_solver(solver, self.n, self.f_max, self.areas,
                                          ms.specific_tension, **options)
        pm = model.pin_model
        if not pm.existFrame(foot_body):
            raise InputError(unknown_body("foot_body", foot_body, pm))
        foot_joint = pm.frames[pm.getFrameId(foot_body)].parentJoint
        self._closed_form = solver == "closed-form"
        w = (self.areas**2) / (self.areas**2).max()
        self.patella = patellar_links(model) if patella else no_links(model)
        if ligaments not in kernel.LIGAMENTS:
            from limb.errors import OptionError

            raise OptionError(f"knee ligaments {ligaments!r}; choose "
                              f"{', '.join(kernel.LIGAMENTS)}")
        self.ligaments = ligaments
        lo_s, hi_s = TIBIAL_SLOPE_RANGE
        if not (lo_s <= tibial_slope <= hi_s):  # also NaN
            raise InputError(f"tibial slope {math.degrees(tibial_slope):g} deg is outside "
                             f"[{math.degrees(lo_s):g}, {math.degrees(hi_s):g}] deg: pass the "
                             "plateau's posterior slope in radians (tibial_slope=0.0995 for "
                             "5.7 deg; --tibial-slope takes degrees)")
        self.tibial_slope = float(tibial_slope)
        fb = kernel.knee_vector(model.fourbar, self.patella, ligaments, self.tibial_slope)
        self.objective_arrays = ObjectiveArrays.build(ms, self.areas, ms.specific_tension, ob,
                                                      locked)
        self.emg_arrays = (EmgArrays.build(emg_model, self.names, rate_hz, emg_mode,
                                           emg_weight, emg_band, ob.min_activation)
                           if emg_model is not None else EmgArrays.placeholders())
        self.engine = TickEngine(model, self.paths, table, foot_joint, w, self.f_max, fb,
                                 self.solver, self.objective_arrays, self.emg_arrays)
        self._custom = ob.physiology or ob.kind == "activation"
        self._P = getattr(self.solver, "P", np.zeros((1, 1)))
        b = self.buffers = self.engine.buffers
        self.reference = ReferenceTick(model, self.paths, table, foot_joint, fb, b)
        # public views of the buffers (kept for users of earlier versions)
        self.C, self.L, self.Ctxy = b.C, b.L, b.T
        self.result = StepResult(b.forces, b.act, b.tau, b.res, b.knee, 0, 0.0)
        # the hot path's constants, bound once
        pk = self.engine.pack
        self._sc = pk.scalars
        self._tf_slot, self._dyn_slot = self.engine.tf_slot, self.engine.dyn_slot
        self._vel_slot = self.engine.vel_slot
        self._emg_slot = self.engine.emg_slot
        self.emg_targets = self.emg_arrays.et
        """(k,) this tick's EMG activations of the driven muscles [-] (a view)."""
        self._compiled = compiled and self.engine.available
        # the closed form and the dual QP solve inside the compiled tick
        self._mode = self.engine.solve_mode
        self._in_tick = self._mode != SOLVE_NONE
        attach = getattr(self.solver, "attach", None)
        if attach is not None:
            attach(b.C, b.tau, b.forces)
        self._batch = compiled
        ix = model.index()
        self._k, self._iv_tx, self._iv_ty = ix.knee_index, ix.iv_tx, ix.iv_ty
        self._fb, self._w = fb, w
        self._outputs = (b.forces, b.act, b.tau, b.res, b.knee)
        self.inputs = self.engine.inputs
        """The input buffers of :meth:`step_inputs`: ``q`` (n,) [rad], ``Fe``, ``Pe``, ``Me``
        (3,) [N, m, N m] (fill them in place)."""
        self._table = pk.table
        # step()'s own input buffers (not the session's: a Session's sample keeps its values)
        # and the pack table that points the self-contained tick at them
        self._step_in = {nm: np.zeros_like(a) for nm, a in self.inputs.items()}
        self._sq, self._sF, self._sP, self._sM = self._step_in.values()
        self._step_table = pk.table_with(self._step_in)
        self._fast = self._compiled and self._in_tick
        self.fast_tick = (pk.table, self._mode) if self._fast else None
        """``(table, mode)`` when :meth:`step_inputs` runs in one compiled call: ``fl =
        online.tick_packed.tick_self(mode, table)`` is then the whole tick (results in
        :attr:`result`'s arrays; ``fl & (NEED_DIRECT | PRE_FAILED)``: call
        :meth:`step_inputs` instead). ``None`` otherwise."""
        self._tick: Callable[[int, NDArray[np.int64]], int] = self._bind_tick
        # step()'s compiled tick on its own buffers, per solve code: a built-in of no
        # arguments (online.tick_call, ~0.2 us less than the entry point), made on first use
        self._step_calls: list[Callable[[], int] | None] = [None] * 8

    def _step_call(self, mode: int) -> int:
        """``tick_self(mode, step_table)`` through its built-in (made now if need be); an
        exception inside the tick comes back as :data:`online.tick_call.FAILED`, and the entry
        point then runs the tick again to raise it."""
        f = self._step_calls[mode]
        if f is None:
            f = self._step_calls[mode] = tick_call(mode, self._step_table)
        fl = f()
        if fl == FAILED:
            return int(self._tick(mode, self._step_table))
        return fl

    def _bind_tick(self, mode: int, table: NDArray[np.int64]) -> int:
        """The first compiled tick: binds :attr:`_tick` to its entry point for this mode and
        pack (:func:`online.jit.bound_entry`; compiled or loaded now, as on a first call),
        then runs it."""
        self._tick = bound_entry(tick_self, mode, table)
        return int(self._tick(mode, table))

    # ------------------------------------------------------------------ streaming
    def step(self, q: ArrayLike, force: ArrayLike = (0.0, 0.0, 0.0),
             point: ArrayLike = (0.0, 0.0, 0.0), moment: ArrayLike = (0.0, 0.0, 0.0),
             v: ArrayLike | None = None, a: ArrayLike | None = None, *,
             tau_full: ArrayLike | None = None, hill_forces: ArrayLike | None = None,
             speeds: ArrayLike | None = None, emg: ArrayLike | None = None,
             emg_targets: ArrayLike | None = None) -> StepResult:
        """One control tick; see the module documentation. Pass float64 numpy arrays for the
        fastest path (tuples and lists are converted).

        Parameters
        ----------
        q : (n,) coordinates [rad].
        force, point, moment : (3,) the foot load in the world frame [N], [m], [N m].
        v, a : (n,) velocities [rad/s] and accelerations [rad/s^2]: the full dynamic model.
        tau_full : (nv,) [N m, N] precomputed open-chain generalized forces in Pinocchio's
            velocity order (``tau_full = J^T w_ext - rnea(q_full, v_full, a_full)``, the applied
            minus the inertial forces, knee translations included; e.g. the leg rows of a
            floating-base inverse dynamics, :mod:`limb.trial`). Then ``force``/``point``/
            ``moment`` and ``v``/``a`` are not used and ``tau_Mus = -G^T tau_full``.
        hill_forces : Hill-model forces [N] of the ``emg_muscles`` (``fusion`` solver).
        speeds : (n,) the coordinates' velocities [rad/s] for the muscles' speeds alone (the
            objective's physiology, e.g. with ``tau_full``; with ``v`` and ``a``, ``v``
            serves).
        emg : (channels,) this tick's normalised EMG envelopes (an ``emg_model``: through its
            activation dynamics into :attr:`emg_targets`).
        emg_targets : (k,) precomputed activations of the ``emg_model``'s muscles (instead of
            ``emg``; :meth:`run` passes them; the only way for a ``qiu2024`` model, whose
            envelopes are refused here: :meth:`online.session.Session.emg_targets`).

        Returns
        -------
        :class:`~online.results.StepResult`, a view valid until the next call.

        Raises
        ------
        InputError : wrong shapes (bad values are flagged, never raised).
        OptionError : ``emg`` for a ``qiu2024`` EMG model (its fibre states are integrated
            over whole trials).
        """
        t0 = time.perf_counter()
        r = self.result
        # inline (no function call per argument): the tick's Python part is ~1 us
        f8 = np.float64
        qa = q if type(q) is np.ndarray and q.dtype == f8 else _as_float(q, "q")
        Fe = force if type(force) is np.ndarray and force.dtype == f8 else _as_float(force,
                                                                                    "force")
        Pe = point if type(point) is np.ndarray and point.dtype == f8 else _as_float(point,
                                                                                    "point")
        Me = (moment if type(moment) is np.ndarray and moment.dtype == f8
              else _as_float(moment, "moment"))
        if qa.shape != (self.n,) or Fe.shape != (3,) or Pe.shape != (3,) or Me.shape != (3,):
            raise InputError(f"step needs q ({self.n},) and force, point, moment (3,), got "
                             f"{qa.shape}, {Fe.shape}, {Pe.shape}, {Me.shape}")
        dyn = v is not None and a is not None
        if not dyn and (v is not None or a is not None):
            raise InputError(_ONE_OF_VA.format(*(("v", "a") if a is None else ("a", "v"))))
        tf_in = va = aa = None
        if tau_full is not None:
            tf_in = _f64(tau_full)
            if tf_in.shape != (self.model.nv,):
                raise InputError(f"tau_full must have shape ({self.model.nv},) (Pinocchio "
                                 f"velocity order), got {tf_in.shape}")
            if dyn:
                raise InputError("pass either v and a or tau_full, not both")
            tff = kernel.tau_full_flags(tf_in, self._iv_tx, self._iv_ty)
            if tff:  # non-finite, or implausible (N mm as N m): nothing computed
                return self._fail(FLAG_NONFINITE if tff & kernel.NONFINITE
                                  else FLAG_IMPLAUSIBLE, t0)
        if dyn:
            va, aa = _f64(v), _f64(a)  # type: ignore[arg-type]
            if va.shape != (self.n,) or aa.shape != (self.n,):
                raise InputError(f"v and a must have shape ({self.n},), got {va.shape}, "
                                 f"{aa.shape}")
            mf = kernel.motion_check(va, aa)  # non-finite or implausible: nothing computed
            if mf:
                return self._fail(mf, t0)
        eg = emg_given = False
        if (emg is not None or emg_targets is not None) and self.emg_model is None:
            raise InputError(_NO_EMG_MODEL.format("emg" if emg is not None else "emg_targets"))
        if emg is not None and self.emg_model is not None:
            if not self.emg_model.per_tick:
                raise OptionError(NOT_PER_TICK.format(self.emg_model.hill))
            ev = _f64(emg)
            ein = self.emg_arrays.emg_in
            if ev.shape != ein.shape:
                raise InputError(f"emg must have shape {ein.shape} (channels "
                                 f"{', '.join(self.emg_model.channels)}), got {ev.shape}")
            ein[:] = ev
            emg_given = True
        if emg_targets is not None and self.emg_model is not None:
            self.emg_targets[:] = _f64(emg_targets)
            eg = True
        sp = None
        if speeds is not None and not dyn:
            sp = _f64(speeds)
            if sp.shape != (self.n,):
                raise InputError(f"speeds must have shape ({self.n},), got {sp.shape}")
        fl = NEED_DIRECT
        if self._compiled:
            b = self.buffers
            slot = -1
            if tf_in is not None:
                b.tf[:] = tf_in
                slot = self._tf_slot
            elif dyn:
                b.v_in[:] = va
                b.a_in[:] = aa
                slot = self._dyn_slot
            sc = self._sc
            if slot >= 0:
                sc[slot] = 1.0
            if sp is not None:
                b.v_in[:] = sp
                sc[self._vel_slot] = 1.0
            # this call's EMG only (a Session's own tick leaves the slot set: its buffer)
            emg_on = emg_given and self._in_tick
            sc[self._emg_slot] = 1.0 if emg_on else 0.0
            mode = self._mode
            if eg and self._in_tick:
                mode = SOLVE_NONE  # precomputed targets: solved below
            # the caller's arrays (any layout: read-only rows of a Storage, strided columns)
            # copied into step's own C buffers: one compiled signature for every layout
            self._sq[...] = qa  # ([...] = : half the time of [:] = for these sizes)
            self._sF[...] = Fe
            self._sP[...] = Pe
            self._sM[...] = Me
            try:
                fl = self._step_call(mode)
            finally:  # (each slot set above back to 0)
                if slot >= 0:
                    sc[slot] = 0.0
                if sp is not None:
                    sc[self._vel_slot] = 0.0
                if emg_on:
                    sc[self._emg_slot] = 0.0
            if fl & PRE_FAILED:
                return self._fail(fl & ~PRE_FAILED, t0)
            if not fl & NEED_DIRECT and self._in_tick and mode != SOLVE_NONE:
                r.flags = fl
                r.time_us = (time.perf_counter() - t0) * 1e6
                return r
        b = self.buffers
        direct = bool(fl & NEED_DIRECT)
        if direct:
            # no compiled coefficients for this sample: the Python reference
            fl = self.reference.prepare(qa, Fe, Pe, Me, va, aa, tf_in)
            if fl & kernel.SKIP:
                return self._fail(fl, t0)
        if self._custom:
            ob = self.objective_arrays
            vv = va if va is not None else sp
            muscle_limits(b.C, b.L, b.v_in if vv is None else vv, vv is not None, ob.mp,
                          ob.kind, ob.physio, b.fo, self._P, b.wc)
        if self.emg_model is not None and not self._closed_form:
            e = self.emg_arrays
            if emg_given and not eg:
                emg_step(e.emg_in, e.em, e.ea, e.eh, e.es, e.et)
            elif not eg:  # no envelopes this tick: no targets, flagged (as the tick)
                e.et.fill(np.nan)
                fl |= FLAG_EMG
            apply_targets(e.et, e.em, e.ea, self._P)
        if direct and self._closed_form:
            if not kernel.closed_form_rows(b.C, self.objective_arrays.E,
                                           b.wc if self._custom else self._w, b.tau, b.forces,
                                           b.work):
                b.forces.fill(np.nan)
                fl |= FLAG_SOLVER
        if not self._closed_form:
            st = self.solver.solve(b.C, b.tau, b.forces,
                                   None if hill_forces is None else _f64(hill_forces))
            fl |= _STATUS_FLAGS[st]
            if st == Status.CAPPED and getattr(self.solver, "infeasible", False):
                fl |= FLAG_INFEASIBLE
        r.flags = fl | kernel.finish(b.C, b.T, b.forces, b.fo, b.tau, b.tf, self._iv_tx,
                                     self._iv_ty, qa[self._k], b.pose, self._fb, b.act, b.res,
                                     b.knee, self._closed_form, self._k)
        r.time_us = (time.perf_counter() - t0) * 1e6
        return r

    def step_inputs(self) -> StepResult:
        """One tick on the inputs written in place into :attr:`inputs` (``q``, ``Fe``, ``Pe``,
        ``Me``): the same as ``step(inputs["q"], inputs["Fe"], inputs["Pe"], inputs["Me"])``
        in one compiled call with a single array to pass (the fastest way to run the closed
        form or the dual QP: what :meth:`online.session.Session.tick` calls).

        Returns
        -------
        :class:`~online.results.StepResult`, a view valid until the next call.
        """
        t0 = time.perf_counter()
        if self._fast:
            fl = self._tick(self._mode, self._table)
            if fl & PRE_FAILED:  # a non-finite input or an open four-bar: nothing computed
                return self._fail(fl & ~PRE_FAILED, t0)
            if not fl & NEED_DIRECT:
                r = self.result
                r.flags = fl
                r.time_us = (time.perf_counter() - t0) * 1e6
                return r
        ins = self.inputs
        per_tick = self.emg_model is not None and self.emg_model.per_tick
        return self.step(ins["q"], ins["Fe"], ins["Pe"], ins["Me"],
                         emg=self.emg_arrays.emg_in if per_tick else None)

    def warmup(self, batch: bool = True) -> float:
        """Run every path a tick can take once, so that no later tick loads or compiles a
        kernel: the compiled tick on its own inputs and on caller arrays, in and out of the
        table's band and the model's range, with a non-finite input, a load no muscle forces
        can meet (the least-residual fallback), ``tau_full`` and the dynamic model, and with
        ``batch`` the compiled trial batch. :meth:`step` copies the caller's ``q``, ``force``,
        ``point`` and ``moment`` into its own C-contiguous buffers (four copies, ~1 us on the
        development VM), so one compiled signature serves every layout (read-only rows of a
        :class:`limb.io.storage.Storage`, strided columns); other dtypes (float32, int,
        lists) are converted to float64 on each call. The solver's warm start and the buffers
        are restored or left as after a reset. Kernels come from numba's on-disk cache when it
        has them (about a second), else they are compiled (minutes, once).

        Parameters
        ----------
        batch : also the compiled trial batch (:meth:`run`).

        Returns
        -------
        The wall time it took [s].
        """
        t0 = time.perf_counter()
        model = self.model
        lo, hi = model.ranges[:, 0], model.ranges[:, 1]
        q_mid = np.clip(np.zeros(self.n), lo, hi)
        q_mid[self._k] = 0.5 * (max(lo[self._k], 0.0) + min(hi[self._k], 1.5))
        qs = [q_mid]
        if self.table is not None:
            qs.append(self.table.sample_in_band(np.random.default_rng(0), 1)[0])
        q_out = q_mid.copy()
        q_out[np.argmax(hi - lo)] = hi[np.argmax(hi - lo)] + 0.1  # out of range
        qs.append(q_out)
        F, P, M = np.array([0.0, 200.0, 0.0]), np.array([0.05, -0.85, 0.0]), np.zeros(3)
        heavy = F * 1e3
        nan_q = q_mid.copy()
        nan_q[0] = np.nan
        ins = self.inputs
        ro = np.array(q_mid)
        ro.flags.writeable = False
        strided = np.repeat(q_mid, 2)[::2]
        for q in [*qs, nan_q]:
            for f in (F, heavy):
                ins["q"][:], ins["Fe"][:], ins["Pe"][:], ins["Me"][:] = q, f, P, M
                self.step_inputs()
                self.step(q, f, P, M)
                self.step(q, f, P, M, np.zeros(self.n), np.zeros(self.n))
            self.step(q, tau_full=np.zeros(model.nv))
        def ro_(x: FloatArray) -> FloatArray:
            y = np.array(x)
            y.flags.writeable = False
            return y

        def strided_(x: FloatArray) -> FloatArray:
            return np.repeat(x, 2)[::2]

        # the layouts users pass (each a compiled signature): read-only kinematics rows (a
        # Storage's arrays) with computed loads; everything read-only; everything strided
        for q in (ro, strided):
            self.step(q, F, P, M)
        self.step(ro_(q_mid), ro_(F), ro_(P), ro_(M))
        self.step(strided_(q_mid), strided_(F), strided_(P), strided_(M))
        if batch:
            Q = np.vstack([*qs, nan_q])
            N = Q.shape[0]
            self.run(Q, np.tile(F, (N, 1)), np.tile(P, (N, 1)), np.tile(M, (N, 1)))
            self.run(Q, tau_full=np.zeros((N, model.nv)))
            self.run(Q, np.tile(F, (N, 1)), np.tile(P, (N, 1)), np.tile(M, (N, 1)),
                     np.zeros((N, self.n)), np.zeros((N, self.n)))
        self.solver.reset()
        for arr in self._outputs:
            arr.fill(np.nan)
        self.result.flags = 0
        return time.perf_counter() - t0

    def _fail(self, flags: int, t0: float) -> StepResult:
        r = self.result
        for arr in self._outputs:
            arr.fill(np.nan)
        r.flags = flags
        r.time_us = (time.perf_counter() - t0) * 1e6
        return r

    # ------------------------------------------------------------------ batch
    def run(self, Q: ArrayLike, force: ArrayLike | None = None, point: ArrayLike | None = None,
            moment: ArrayLike | None = None, V: ArrayLike | None = None,
            A: ArrayLike | None = None, *, tau_full: ArrayLike | None = None,
            hill_forces: ArrayLike | None = None, speeds: ArrayLike | None = None,
            targets: ArrayLike | None = None) -> BatchResult:
        """Every sample of a trial (one output row per input row).

        The closed form and the dual QP run compiled and in parallel
        (:func:`online.batch.run_batch`: foot loads, precomputed ``tau_full`` (N, nv) or the
        full dynamic model; ``time_us`` is then the mean per sample); the other solvers go
        through :meth:`step`.

        Parameters
        ----------
        Q : (N, n) coordinates [rad].
        force, point, moment : (N, 3) foot loads [N], [m], [N m] (default 0).
        V, A : (N, n) velocities [rad/s] and accelerations [rad/s^2] (full dynamic model).
        tau_full : (N, nv) precomputed open-chain generalized forces [N m, N] (see :meth:`step`).
        hill_forces : (N, len(emg_muscles)) Hill forces [N] (``fusion``).
        speeds : (N, n) the coordinates' velocities [rad/s] for the muscles' speeds alone (the
            objective's physiology; see :meth:`step`).
        targets : (N, k) the ``emg_model``'s muscle activations [-] (its
            :meth:`~limb.emgmodel.EmgModel.activations` of the trial's envelopes).

        Returns
        -------
        :class:`~online.results.BatchResult`.

        Raises
        ------
        InputError : wrong shapes (bad values are flagged, never raised).
        """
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
        if not dyn and (V is not None or A is not None):
            raise InputError(_ONE_OF_VA.format(*(("V", "A") if A is None else ("A", "V"))))
        TF = None
        if tau_full is not None:
            TF = np.asarray(tau_full, dtype=float)
            if TF.shape != (N, self.model.nv):
                raise InputError(f"tau_full must have shape ({N}, {self.model.nv}), got "
                                 f"{TF.shape}")
        SP = None
        if speeds is not None and self.objective.physiology:
            SP = np.asarray(speeds, dtype=float)
            if SP.shape != (N, self.n):
                raise InputError(f"speeds must have shape ({N}, {self.n}), got {SP.shape}")
        TG = None
        if targets is not None and self.emg_model is None:
            raise InputError(_NO_EMG_MODEL.format("targets"))
        if targets is not None and self.emg_model is not None:
            TG = np.asarray(targets, dtype=float)
            k = len(self.emg_model.muscles)
            if TG.shape != (N, k):
                raise InputError(f"targets must have shape ({N}, {k}), got {TG.shape}")
        HF = None if hill_forces is None else np.asarray(hill_forces, dtype=float)
        if HF is not None and HF.shape != (N, self.emg_index.size):
            raise InputError(f"hill_forces must have shape ({N}, {self.emg_index.size}), got "
                             f"{HF.shape}")
        if self._in_tick and self._batch and HF is None:
            return run_batch(self.engine, self.paths, self.names, Qa, Fa, Pa, Ma, TF=TF,
                             V=None if not dyn else np.asarray(V, dtype=float),
                             A=None if not dyn else np.asarray(A, dtype=float),
                             speeds=SP, targets=TG)
        Va = np.asarray(V, dtype=float) if dyn else None
        Aa = np.asarray(A, dtype=float) if dyn else None
        out = BatchResult.empty(N, self.m, self.n, self.names)
        for i in range(N):
            res = self.step(Qa[i], Fa[i], Pa[i], Ma[i],
                            None if Va is None else Va[i], None if Aa is None else Aa[i],
                            tau_full=None if TF is None else TF[i],
                            hill_forces=None if HF is None else HF[i],
                            speeds=None if SP is None else SP[i],
                            emg_targets=None if TG is None else TG[i])
            out.store(i, res)
        return out
