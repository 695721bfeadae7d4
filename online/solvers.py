"""Muscle-force solvers for ``C F = tau_Mus`` (the redundancy problem).

Both minimise the squared sum of muscle stresses, the 2022 paper's criterion,

    min_F  sum_i (F_i / A_i)^2     s.t.  C F = tau,

with ``A_i`` the physiological cross-sectional areas.

Closed form (the paper's eq. 6 for several DOFs, Lagrange multipliers)
    ``F = W C^T (C W C^T)^{-1} tau`` with ``W = diag(A_i^2)``. Unbounded: it can return
    negative (pushing) or supramaximal forces; the estimator flags those samples.

Bounded QP (ProxSuite dense, built once, warm-started)
    Variables: activations ``a_i = F_i / F_max,i``:

        min  sum_i c_i a_i^2     s.t.  C diag(F_max) a = tau,   0 <= a <= 1,

    with ``c_i = (F_max,i / (A_i sigma))^2`` (1 for ``A = F_max / sigma``): the paper's objective
    divided by ``sigma^2``. When no bound is active it equals the closed form (tested to 1e-6 N).
    When the muscles cannot produce ``tau`` within their bounds, the forces with the least torque
    residual are returned (reserve actuators of optimal torque ``r_opt`` = 1e-3 N m, as OpenSim's
    static optimisation adds; :func:`least_residual`) and the sample is flagged infeasible.
    ProxSuite runs on unit-normalised equality rows with ``eps_abs = 1e-10`` and a duality-gap
    test; a warm start is capped at 20 iterations; a result that fails a first-order
    (complementarity, reduced gradient within 1e-6) check or the cap is solved again
    from the equality-constrained guess (:meth:`ProxQP._kkt_ok`). Checked against the exact
    active-set solvers DAQP and quadprog in the tests, single solves and a whole squat.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from limb.errors import DependencyError, InputError, SolverError
from limb.optional import install_hint, require
from online.dual_qp import DualQP
from online.kernel import kkt_ok
from online.qp_base import BoundedQP, SolveInfo, Solver, Status, least_residual

__all__ = ["SOLVERS", "ClosedForm", "DaqpQP", "DualQP", "FusionQP", "ProxQP",
           "QpsolversBackend", "Solver", "SolveInfo", "Status", "least_residual",
           "make_solver"]

FloatArray = NDArray[np.float64]


class ClosedForm:
    """``F = W C^T (C W C^T)^{-1} tau``, ``W = diag(w)``, ``w = A^2`` [m^4] (unbounded).

    Parameters
    ----------
    weights : (m,) ``A_i^2`` [m^4] (any common factor: the solution does not change).
    """

    name = "closed-form"
    bounded = False

    def __init__(self, weights: FloatArray):
        w = np.asarray(weights, dtype=float)
        if w.ndim != 1 or not np.all(w > 0):
            raise InputError("closed-form weights (A_i^2) must be a vector of positive numbers")
        # scale for conditioning: the solution is invariant to a common factor of W
        self.w = w / w.max()
        self.status = Status.SOLVED
        self._last: tuple[FloatArray, FloatArray, FloatArray] | None = None

    def solve(self, C: FloatArray, tau: FloatArray, out: FloatArray,
              targets: FloatArray | None = None) -> int:
        """Write the forces [N] into ``out``; :attr:`Status.FAILED` (``out`` NaN) if
        ``C W C^T`` is singular. ``targets`` are not used."""
        self._last = (C, tau, out)
        CW = C * self.w
        M = CW @ C.T
        try:
            lam = np.linalg.solve(M, tau)
        except np.linalg.LinAlgError:
            out.fill(np.nan)
            self.status = Status.FAILED
            return Status.FAILED
        np.dot(lam, CW, out=out)
        self.status = Status.SOLVED
        return Status.SOLVED

    def info(self) -> SolveInfo:
        """The last solve (no bounds, no reserves)."""
        if self._last is None:
            raise InputError("solver 'closed-form': info() before any solve")
        C, tau, out = self._last
        none = np.zeros(0, dtype=np.intp)
        return SolveInfo(self.name, Status(self.status), 0, C @ out - tau, none, none,
                         np.zeros(tau.shape[0]), None)

    def reset(self) -> None:
        """Nothing to forget."""


_CHUNK = 10
"""ProxSuite iterations per chunk of the capped cold restart."""


class ProxQP(BoundedQP):
    """The bounded QP above with ProxSuite's dense solver, built once and warm-started.

    Phase 1 solves ``min sum c_i a_i^2 s.t. C diag(F_max) a = tau, 0 <= a <= 1`` with ProxSuite.
    When ProxSuite reports the sample infeasible, phase 2 returns the least-residual
    activations of :func:`least_residual` (status ``INFEASIBLE`` when they need reserves).
    (ProxSuite is not used for phase 2: with reserve weights large enough to leave feasible
    samples unchanged, its iterations stall.)

    A tick's time is bounded: the warm start runs at most ``warm_max_iter`` iterations (~25 us
    each on the 43-muscle limb); the cold restart runs in chunks of 10 iterations, each
    continuing from the last, until solved, ``max_iter`` iterations, or ``time_cap_us`` since
    the solve began (checked between chunks, so a tick overruns it by one chunk at most); a
    sample that reaches a cap gets the least-residual activations and the status ``CAPPED``
    (flag ``FLAG_CAPPED``). The default time cap (5 ms) only stops pathological solves, so
    that results do not depend on the machine's load; a control loop with a hard budget sets
    its own (e.g. ``time_cap_us=600``), knowing that a sample can then be capped on a busy
    machine and not on a quiet one (the fast bounded solver is ``dual``)."""

    name = "qp"

    def __init__(self, n: int, f_max: FloatArray, stress_weights: FloatArray, *,
                 r_opt: float = 1e-3, eps_abs: float = 1e-10, max_iter: int = 200,
                 reserve_tolerance: float = 1e-6, warm_max_iter: int = 20,
                 time_cap_us: float = 5000.0, max_iter_in: int = 1500,
                 min_activation: float = 0.0, locked: FloatArray | None = None):
        if not (max_iter >= 1 and warm_max_iter >= 1 and time_cap_us > 0):
            raise InputError(f"max_iter = {max_iter!r}, warm_max_iter = {warm_max_iter!r} "
                             f"must be >= 1 and time_cap_us = {time_cap_us!r} > 0")
        self.time_cap_s = time_cap_us * 1e-6
        try:
            import proxsuite
        except ImportError:  # pragma: no cover
            raise DependencyError("the QP solver needs ProxSuite: pip install proxsuite") \
                from None
        super().__init__(n, f_max, stress_weights, r_opt, reserve_tolerance, min_activation,
                         locked)
        m = self.m
        n = n + self.e  # the equality rows: the coordinates, then the locked joints
        self._As = np.zeros((n, m))
        self._bs = np.zeros(n)
        self._rn = np.ones(n)
        self._kkt_work = np.zeros((n, n + 1))
        self._H = np.zeros((m, m))
        dense = proxsuite.proxqp.dense
        qp = dense.QP(m, n, 0, True, dense.HessianType.Diagonal)
        qp.settings.eps_abs = eps_abs
        qp.settings.eps_rel = 0.0
        # a warm start normally needs ~4 iterations; after a jump it can wander for 200+
        # (2-3 ms) where a cold start needs ~12: cap it and restart cold
        self._max_iter, self._warm_max_iter = max_iter, min(warm_max_iter, max_iter)
        qp.settings.max_iter = self._warm_max_iter
        qp.settings.max_iter_in = max_iter_in  # inner iterations (1500 by default)
        qp.settings.verbose = False
        self._warm_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._cold_guess = proxsuite.proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
        self.resolves = 0
        qp.settings.initial_guess = self._warm_guess
        # the residual tests alone accepted a point 5e-4 (activation) from the optimum on a
        # squat sample; the duality-gap test closes it
        qp.settings.check_duality_gap = True
        qp.settings.eps_duality_gap_abs = eps_abs
        qp.settings.eps_duality_gap_rel = 0.0
        qp.init(np.diag(2.0 * self.c), np.zeros(m), self._As, np.zeros(n), None, None, None,
                self.lower.copy(), np.ones(m))
        self._solved_status = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        self._max_iter_status = proxsuite.proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED
        self.qp = qp
        # the KKT check's skip (a lower bound or a linear term), refreshed with the weights
        self._kkt_skip = bool(np.any(self.P[3] != 0.0) or np.any(self.P[5] != 0.0))

    def solve(self, C: FloatArray, tau: FloatArray, out: FloatArray,
              targets: FloatArray | None = None) -> int:
        """Write the forces [N] into ``out``; returns a :class:`Status` (phase 2 always gives
        an answer). ``targets`` are not used."""
        self._last = (C, tau, out)
        A, b = self._rows(C, tau)
        self._A = A
        # unit rows: ProxSuite's absolute tolerances then mean the same for every coordinate
        np.sqrt(np.einsum("ij,ij->i", A, A), out=self._rn)
        np.maximum(self._rn, 1e-12, out=self._rn)
        np.divide(A, self._rn[:, None], out=self._As)
        np.divide(b, self._rn, out=self._bs)
        if self._changed():
            np.fill_diagonal(self._H, 2.0 * self.c)
            self.qp.update(H=self._H, g=-self.P[5], A=self._As, b=self._bs,
                           l_box=self.lower, u_box=self.P[4], update_preconditioner=False)
            self._kkt_skip = bool(np.any(self.P[3] != 0.0) or np.any(self.P[5] != 0.0))
        else:
            self.qp.update(A=self._As, b=self._bs, update_preconditioner=False)
        t0 = time.perf_counter()
        self.qp.solve()
        res = self.qp.results
        self.iterations = res.info.iter
        capped = False
        status = res.info.status
        retry = status == self._max_iter_status or (
            status == self._solved_status and not self._kkt_ok(res.x))
        if retry and time.perf_counter() - t0 > self.time_cap_s:
            capped = True  # no time left for a cold restart
        elif retry:
            # a warm start can stop at a point that passes ProxSuite's residual and gap tests
            # but not the bounds' complementarity (seen once in 1000 squat ticks, 5e-4 off; and
            # a barely active muscle, 6e-6 at the optimum, left at 0: the check's threshold is
            # 1e-6), or not converge within warm_max_iter: solve that sample again from the
            # equality-constrained guess
            self.resolves += 1
            st = self.qp.settings
            # the cold restart runs in chunks of _CHUNK iterations, each continuing from the
            # last, until solved, max_iter iterations in all, or time_cap_us since the start
            st.initial_guess, st.max_iter = self._cold_guess, min(_CHUNK, self._max_iter)
            done = 0
            while True:
                self.qp.solve()
                res = self.qp.results
                done += res.info.iter
                if (res.info.status != self._max_iter_status or done >= self._max_iter
                        or time.perf_counter() - t0 > self.time_cap_s):
                    break
                st.initial_guess = self._warm_guess
                st.max_iter = min(_CHUNK, self._max_iter - done)
            st.initial_guess, st.max_iter = self._warm_guess, self._warm_max_iter
            self.iterations += done
            capped = res.info.status == self._max_iter_status
        if res.info.status == self._solved_status and not capped:
            # ProxSuite meets the box to ~eps_abs: clip the round-off (a ~1e-9 change)
            return self._accept(res.x, out)
        return self._fallback(A, b, out, capped=capped)

    def _kkt_ok(self, a: FloatArray, tol: float = 1e-6) -> bool:
        """First-order optimality of activations ``a`` (:func:`online.kernel.kkt_ok`; with a
        lower bound or a linear term the check is skipped: ProxSuite's own tests stand)."""
        if self._kkt_skip:
            return True
        return bool(kkt_ok(self._As, a, self.c, tol, self._kkt_work))

    def multipliers(self) -> FloatArray | None:
        """ProxSuite's equality multipliers ``y`` of the last solve, in the unscaled rows
        [1/(N m)]."""
        return (np.asarray(self.qp.results.y) / self._rn)[:self.n]


QPSOLVERS_KNOWN: tuple[str, ...] = (
    "clarabel", "cvxopt", "daqp", "ecos", "gurobi", "highs", "hpipm", "jaxopt_osqp", "kvxopt",
    "mosek", "osqp", "piqp", "proxqp", "qpalm", "qpax", "qpoases", "qpswift", "qtqp",
    "quadprog", "scs", "sip")
"""The backends qpsolvers 4 can call (``qp:<name>``; installed or not)."""


class QpsolversBackend(BoundedQP):
    """The same QP through ``qpsolvers`` (e.g. ``daqp``, ``quadprog``): exact active-set
    solvers used to check ProxSuite, and for users who prefer them (slower per tick)."""

    def __init__(self, solver: str, n: int, f_max: FloatArray, stress_weights: FloatArray, *,
                 r_opt: float = 1e-3, reserve_tolerance: float = 1e-6,
                 min_activation: float = 0.0, locked: FloatArray | None = None):
        qpsolvers = require("qpsolvers", "qp", f"solver 'qp:{solver}'")
        if solver not in qpsolvers.available_solvers:
            have = ", ".join(qpsolvers.available_solvers)
            if solver not in QPSOLVERS_KNOWN:  # (a typo: no package to install)
                raise DependencyError(f"QP solver {solver!r} is not one qpsolvers knows; the "
                                      f"installed ones are: {have}")
            raise DependencyError(f"QP solver {solver!r} is not installed (available: "
                                  f"{have}); pip install {solver} (or {install_hint('qp')})")
        super().__init__(n, f_max, stress_weights, r_opt, reserve_tolerance, min_activation,
                         locked)
        self._qpsolvers = qpsolvers
        self.name = solver
        self.solver = solver
        self.ub = np.ones(self.m)

    def solve(self, C: FloatArray, tau: FloatArray, out: FloatArray,
              targets: FloatArray | None = None) -> int:
        """Write the forces [N] into ``out``; returns a :class:`Status`."""
        self._last = (C, tau, out)
        A, b = self._rows(C, tau)
        x = self._qpsolvers.solve_qp(np.diag(2.0 * self.c), -self.P[5], A=A, b=b,
                                     lb=self.lower, ub=self.P[4], solver=self.solver)
        if x is not None:
            return self._accept(x, out)
        return self._fallback(A, b, out)


class DaqpQP(BoundedQP):
    """The same bounded QP with DAQP's native interface (an exact dual active-set solver):
    no qpsolvers layer, bounds and equalities in one call. Several times faster per tick than
    ProxSuite on this small dense problem (``benchmarks/online_step.py``); infeasible samples
    fall back to :func:`least_residual`. Its ``iter_limit`` and ``time_limit_us`` (DAQP's own)
    bound a tick's time; a sample that reaches them gets the least-residual activations and
    the status ``CAPPED``."""

    name = "daqp"

    def __init__(self, n: int, f_max: FloatArray, stress_weights: FloatArray, *,
                 r_opt: float = 1e-3, reserve_tolerance: float = 1e-6, iter_limit: int = 200,
                 time_limit_us: float = 400.0, min_activation: float = 0.0,
                 locked: FloatArray | None = None):
        if not (iter_limit >= 1 and time_limit_us > 0):
            raise InputError(f"iter_limit = {iter_limit!r} must be >= 1 and time_limit_us = "
                             f"{time_limit_us!r} > 0")
        self.iter_limit = int(iter_limit)
        self.time_limit_s = float(time_limit_us) * 1e-6
        daqp = require("daqp", "qp", "solver 'daqp'")
        super().__init__(n, f_max, stress_weights, r_opt, reserve_tolerance, min_activation,
                         locked)
        self._daqp = daqp
        m = self.m
        n = n + self.e
        self._H = np.diag(2.0 * self.c)
        self._f = np.zeros(m)
        self._bu = np.concatenate([np.ones(m), np.zeros(n)])
        self._bl = np.concatenate([np.zeros(m), np.zeros(n)])
        # sense 5: an equality (immutable active constraint); 0: an inequality / bound
        self._sense = np.concatenate([np.zeros(m, dtype=np.int32), np.full(n, 5, np.int32)])
        self._bl[:m] = self.lower
        self._bu[:m] = self.P[4]
        np.negative(self.P[5], out=self._f)

    def solve(self, C: FloatArray, tau: FloatArray, out: FloatArray,
              targets: FloatArray | None = None) -> int:
        """Write the forces [N] into ``out``; returns a :class:`Status`."""
        self._last = (C, tau, out)
        m = self.m
        A, b = self._rows(C, tau)
        self._bu[m:] = b
        self._bl[m:] = b
        if self._changed():  # the weights, bounds or linear term (else as last tick)
            self._bl[:m] = self.lower
            self._bu[:m] = self.P[4]
            np.fill_diagonal(self._H, 2.0 * self.c)
            np.negative(self.P[5], out=self._f)
        x, _f, flag, info = self._daqp.solve(self._H, self._f, A, self._bu, self._bl,
                                             self._sense, iter_limit=self.iter_limit,
                                             time_limit=self.time_limit_s)
        self.iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        if flag == 1:
            return self._accept(x, out)
        # DAQP's exit flags: -1 infeasible, -4 iteration limit, -6 time limit (others: failed)
        return self._fallback(A, b, out, capped=flag in (-4, -6))


class FusionQP(BoundedQP):
    """EMG-informed muscle forces (CEINMS's hybrid / EMG-assisted idea) with ProxSuite:

        min  sum_i c_i a_i^2 + w sum_{i in EMG} (a_i - a_i^Hill)^2
        s.t. C_r diag(F_max) a = tau_r,   0 <= a <= 1,

    where ``a_i^Hill = F_i^Hill / F_max,i`` are the Hill model's predictions for the
    EMG-driven muscles (soft targets of weight ``w``; ``w = 0`` is the plain QP) and ``r`` are
    the rows of the coordinates whose generalized force is known. With ``free`` coordinates
    (e.g. the ankle when its torque is not measured) those rows are dropped: the EMG targets then
    set the muscles there, and ``C F`` on the free rows is the EMG-predicted torque. Infeasible
    samples fall back to :func:`least_residual` on the kept rows (without the targets)."""

    name = "fusion"

    def __init__(self, n: int, f_max: FloatArray, stress_weights: FloatArray,
                 emg_index: NDArray[np.intp] | list[int], weight: float,
                 free_rows: tuple[int, ...] = (), *, r_opt: float = 1e-3,
                 eps_abs: float = 1e-9, max_iter: int = 1000, reserve_tolerance: float = 1e-6):
        try:
            import proxsuite
        except ImportError:  # pragma: no cover
            raise DependencyError("the fusion solver needs ProxSuite: pip install proxsuite") \
                from None
        if weight < 0 or not np.isfinite(weight):
            raise InputError(f"fusion weight w = {weight!r} must be >= 0")
        super().__init__(n, f_max, stress_weights, r_opt, reserve_tolerance)
        m = self.m
        self.emg = np.asarray(emg_index, dtype=np.intp)
        if self.emg.size and (self.emg.min() < 0 or self.emg.max() >= m):
            raise InputError(f"EMG muscle indices must be in [0, {m})")
        self.weight = float(weight)
        self.rows = np.array([i for i in range(n) if i not in set(free_rows)], dtype=np.intp)
        h = 2.0 * self.c.copy()
        h[self.emg] += 2.0 * self.weight
        self._H = np.diag(h)
        self._g = np.zeros(m)
        self._A = np.zeros((self.rows.size, m))
        dense = proxsuite.proxqp.dense
        qp = dense.QP(m, self.rows.size, 0, True, dense.HessianType.Diagonal)
        qp.settings.eps_abs = eps_abs
        qp.settings.eps_rel = 0.0
        qp.settings.max_iter = max_iter
        qp.settings.verbose = False
        qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        qp.init(self._H, self._g, self._A, np.zeros(self.rows.size), None, None, None,
                np.zeros(m), np.ones(m))
        self._solved = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        self.qp = qp
        self._no_targets = np.full(self.emg.shape, np.nan)

    def solve(self, C: FloatArray, tau: FloatArray, out: FloatArray,
              targets: FloatArray | None = None) -> int:
        """Forces [N] into ``out`` given ``targets``, the Hill forces [N] of the EMG muscles
        (NaN entries, or ``targets=None``, are ignored for that sample: the plain QP on the
        kept rows); returns a :class:`Status`."""
        self._last = (C, tau, out)
        if targets is None:
            targets = self._no_targets
        hf = np.asarray(targets, dtype=float)
        if hf.shape != self.emg.shape:
            raise InputError(f"hill_forces must have shape {self.emg.shape}, got {hf.shape}")
        a_hat = hf / self.f_max[self.emg]
        ok_t = np.isfinite(a_hat)
        h = 2.0 * self.c.copy()
        h[self.emg[ok_t]] += 2.0 * self.weight
        self._g.fill(0.0)
        self._g[self.emg[ok_t]] = -2.0 * self.weight * a_hat[ok_t]
        np.multiply(C[self.rows], self.f_max, out=self._A)
        self.qp.update(H=np.diag(h), g=self._g, A=self._A, b=tau[self.rows],
                       update_preconditioner=False)
        self.qp.solve()
        res = self.qp.results
        self.iterations = res.info.iter
        if res.info.status == self._solved:
            return self._accept(res.x, out)
        return self._fallback(self._A, tau[self.rows], out, self.rows)

    def solve_with_targets(self, C: FloatArray, tau: FloatArray, hill_forces: FloatArray,
                           out: FloatArray) -> int:
        """:meth:`solve` with ``targets=hill_forces`` (the former name)."""
        return self.solve(C, tau, out, hill_forces)


def _closed_form(n: int, f_max: FloatArray, areas: FloatArray, sigma: float,
                 **kw: Any) -> Solver:
    return ClosedForm(np.asarray(areas, dtype=float) ** 2, **kw)


_closed_form.__wrapped__ = ClosedForm  # type: ignore[attr-defined]


def _stress(f_max: FloatArray, areas: FloatArray, sigma: float) -> FloatArray:
    return (np.asarray(f_max, float) / (np.asarray(areas, dtype=float) * sigma)) ** 2


def _bounded(cls: Callable[..., Solver]) -> Callable[..., Solver]:
    def build(n: int, f_max: FloatArray, areas: FloatArray, sigma: float, **kw: Any) -> Solver:
        return cls(n, f_max, _stress(f_max, areas, sigma), **kw)

    build.__wrapped__ = cls  # type: ignore[attr-defined]  # for the option check
    return build


def _fusion(n: int, f_max: FloatArray, areas: FloatArray, sigma: float, *,
            emg_index: Any = (), weight: float = 1.0, free_rows: tuple[int, ...] = (),
            **kw: Any) -> Solver:
    if len(emg_index) == 0:
        raise InputError("the fusion solver needs the muscles of its Hill forces: "
                         "emg_muscles=(...) in Python (e.g. tib_ant_r, soleus_r, med_gas_r, "
                         "lat_gas_r) or Session(..., hill=...); limb estimate does not run it "
                         "(its EMG-informed modes: --emg --emg-model)")
    return FusionQP(n, f_max, _stress(f_max, areas, sigma), emg_index, weight, free_rows, **kw)


_fusion.__wrapped__ = FusionQP  # type: ignore[attr-defined]

SOLVERS: dict[str, Callable[..., Solver]] = {
    "closed-form": _closed_form, "qp": _bounded(ProxQP), "daqp": _bounded(DaqpQP),
    "dual": _bounded(DualQP), "fusion": _fusion}
"""The registry: solver name -> builder ``(n, f_max, areas, sigma, **options)``; plus
``qp:<qpsolvers backend>``."""


def _check_options(kind: str, builder: Callable[..., Any], kw: dict[str, Any]) -> None:
    target = getattr(builder, "__wrapped__", builder)
    params = inspect.signature(target).parameters
    if any(p.kind is p.VAR_KEYWORD for p in params.values()):
        return
    names = [nm for nm, p in params.items() if p.kind is p.KEYWORD_ONLY]
    if builder is _fusion:
        names = ["emg_index", "weight", "free_rows", *names]
    bad = [k for k in kw if k not in names]
    if bad:
        raise SolverError(f"solver {kind!r} has no option {bad[0]!r}; its options are: "
                          f"{', '.join(names) or 'none'}")


def make_solver(kind: str, n: int, f_max: FloatArray, areas: FloatArray, sigma: float,
                **options: Any) -> Solver:
    """A solver by name: the one registry (:data:`SOLVERS`).

    Parameters
    ----------
    kind : ``closed-form``, ``qp`` (ProxSuite), ``daqp`` (DAQP's native interface), ``dual``
        (compiled dual Newton, :class:`online.dual_qp.DualQP`), ``fusion`` (EMG-informed,
        :class:`FusionQP`: options ``emg_index``, ``weight``, ``free_rows``) or
        ``qp:<qpsolvers name>`` (e.g. ``qp:daqp``).
    n : number of coordinates.
    f_max : (m,) maximum isometric forces [N].
    areas : (m,) physiological cross-sectional areas [m^2].
    sigma : specific tension [Pa] (``A = F_max / sigma`` gives unit activation weights).
    **options : the solver's own keyword options (e.g. ``tol``, ``max_iter``).

    Returns
    -------
    A :class:`~online.qp_base.Solver`.

    Raises
    ------
    SolverError : an unknown name or option (one line listing the valid ones).
    DependencyError : the backend is not installed.
    """
    if kind.startswith("qp:"):
        backend = kind[3:]
        _check_options(kind, QpsolversBackend, options)
        return QpsolversBackend(backend, n, f_max, _stress(f_max, areas, sigma), **options)
    builder = SOLVERS.get(kind)
    if builder is None:
        raise SolverError(f"unknown solver {kind!r}; choose "
                          f"{', '.join(k for k in SOLVERS if k != 'fusion')}, or qp:<backend> "
                          "(e.g. qp:daqp, qp:quadprog); in Python also fusion (with the "
                          "Hill model's emg_muscles)")
    _check_options(kind, builder, options)
    return builder(n, f_max, areas, sigma, **options)
