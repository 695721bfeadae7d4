"""What every muscle-force solver is: the :class:`Solver` protocol, its :class:`SolveInfo`,
and the parts the bounded solvers share (:class:`BoundedQP`, :func:`least_residual`).

A solver answers the redundancy problem ``C F = tau`` for one sample, in place:

    status = solver.solve(C, tau, out)            # out: (m,) forces [N]
    status = solver.solve(C, tau, out, targets)   # EMG-informed solvers: Hill forces [N]

``status`` is one of :class:`Status` (an ``int``: the hot loop compares it without allocating);
``solver.info()`` describes the last solve as a frozen :class:`SolveInfo` (it allocates: call it
when you want the details, before the next solve). :func:`online.solvers.make_solver` is the one
registry of solvers; the estimator and the session type their solver with this protocol.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from limb.errors import InputError
from online.kernel import accept_activations, block_changed

__all__ = ["BoundedQP", "SolveInfo", "Solver", "Status", "least_residual", "least_residual_bvls",
           "problem_block"]

FloatArray = NDArray[np.float64]


class Status(IntEnum):
    """Outcome of one solve."""

    SOLVED = 0
    """Exact solution within the solver's bounds (the closed form: unbounded)."""
    INFEASIBLE = 1
    """No force in the bounds meets ``tau``: the least-residual forces, reserves in
    :attr:`SolveInfo.reserve`."""
    FAILED = 2
    """No answer (singular ``C W C^T``, non-finite data): ``out`` is NaN."""
    CAPPED = 3
    """The iteration or time cap was reached: the least-residual forces were returned (the
    solver's ``infeasible`` says whether they needed reserves)."""


@dataclass(frozen=True, eq=False)
class SolveInfo:
    """The last solve of a solver, as a value.

    Attributes
    ----------
    solver : the solver's name (``closed-form``, ``dual``, ...).
    status : :class:`Status`.
    iterations : the solver's iterations (0 for the closed form).
    residual : (n,) ``C F - tau`` [N m or N].
    active_lower, active_upper : indices of the muscles at ``F = 0`` / ``F = F_max``
        (bounded solvers; empty for the closed form).
    reserve : (n,) reserve torques needed [N m or N] (0 when solved).
    multipliers : (n,) the equality constraints' multipliers [1/(N m)] where the solver has
        them (the dual QP's ``y``, ProxSuite's ``y``), else ``None``.
    """

    solver: str
    status: Status
    iterations: int
    residual: FloatArray
    active_lower: NDArray[np.intp]
    active_upper: NDArray[np.intp]
    reserve: FloatArray
    multipliers: FloatArray | None

    @property
    def solved(self) -> bool:
        return self.status == Status.SOLVED


@runtime_checkable
class Solver(Protocol):
    """A muscle-force solver (see the module documentation)."""

    name: str
    bounded: bool
    """Whether the forces respect ``0 <= F <= F_max`` (the closed form does not)."""

    def solve(self, C: FloatArray, tau: FloatArray, out: FloatArray,
              targets: FloatArray | None = None) -> int:
        """Forces for one sample, written into ``out``.

        Parameters
        ----------
        C : (n, m) muscle coefficients [m or -].
        tau : (n,) the generalized muscle forces to meet [N m or N].
        out : (m,) the forces' buffer [N], written in place.
        targets : (k,) Hill-model forces [N] of the EMG muscles (EMG-informed solvers; the
            others do not use them).

        Returns
        -------
        int : a :class:`Status` value.
        """
        ...

    def info(self) -> SolveInfo:
        """The last solve, as a value (it allocates: call it before the next solve; the
        built-in solvers raise :class:`~limb.errors.InputError` before any solve).

        Returns
        -------
        :class:`SolveInfo`.
        """
        ...

    def reset(self) -> None:
        """Forget any warm start."""
        ...


def least_residual(Ab: FloatArray, tau: FloatArray, c: FloatArray, r_opt: float,
                   lower: FloatArray | None = None, linear: FloatArray | None = None
                   ) -> tuple[FloatArray, FloatArray]:
    """Activations with the least torque residual when ``tau`` cannot be met within bounds:

        min_a  sum_j (r_j / r_opt)^2 + sum_i c_i a_i^2 - g_i a_i,   r = tau - Ab a,
        lo_i <= a_i <= 1,

    i.e. reserve actuators of optimal torque ``r_opt`` [N m] (OpenSim's static optimisation
    adds such reserves), solved exactly by the compiled semismooth Newton method on the
    problem's strongly concave dual (:func:`online.dual_kernels.residual_solve`; tens of
    microseconds, no allocation in the solvers' own fallback, :class:`BoundedQP`). Should that
    iteration not converge (never seen), the bounded least squares of
    :func:`least_residual_bvls` answers.

    Parameters
    ----------
    Ab : (n, m) ``C diag(F_max)`` [N m or N per unit activation].
    tau : (n,) [N m or N].
    c : (m,) activation weights [-] (> 0).
    r_opt : the reserves' optimal torque [N m].
    lower : (m,) lower activation bounds ``lo`` [-] (default 0).
    linear : (m,) the linear term ``g`` [-] (default 0).

    Returns
    -------
    (a, r) : activations (m,) [-] and reserve torques ``tau - Ab a`` (n,) [N m or N].
    """
    n, m = Ab.shape
    scratch = _ResidualScratch(n, m)
    P = problem_block(np.ones(m), c, lower, linear)
    return scratch.solve(np.ascontiguousarray(Ab, dtype=float),
                         np.ascontiguousarray(tau, dtype=float), P, r_opt)


def problem_block(f_max: FloatArray, c: FloatArray, lower: FloatArray | float | None = None,
                  linear: FloatArray | None = None) -> FloatArray:
    """The compiled solvers' per-muscle block ``P`` (:data:`online.dual_kernels.P_ROWS` rows):
    ``F_max`` [N], ``c`` [-], ``1/(2c)``, ``lo`` [-], ``hi`` = 1, ``g`` [-].

    Parameters
    ----------
    f_max : (m,) [N]; c : (m,) > 0; lower : lower activation bounds (default 0); linear :
        (m,) the linear term (default 0).

    Returns
    -------
    (6, m) float64.
    """
    fm = np.asarray(f_max, dtype=float)
    m = fm.size
    P = np.zeros((6, m))
    P[0] = fm
    P[1] = c
    P[2] = 0.5 / np.asarray(c, dtype=float)
    P[3] = 0.0 if lower is None else lower
    P[4] = 1.0
    if linear is not None:
        P[5] = linear
    return P


def least_residual_bvls(Ab: FloatArray, tau: FloatArray, c: FloatArray, r_opt: float
                        ) -> tuple[FloatArray, FloatArray]:
    """:func:`least_residual` by scipy's bounded-variable least squares (BVLS) on the stacked
    system ``[Ab / r_opt; diag(sqrt(c))] a = [tau / r_opt; 0]``: the reference the compiled
    kernel is tested against (milliseconds per call).

    Parameters
    ----------
    Ab, tau, c, r_opt : as :func:`least_residual`.

    Returns
    -------
    (a, r) : activations (m,) [-] and reserve torques (n,) [N m or N].
    """
    from scipy.optimize import lsq_linear

    m = Ab.shape[1]
    M = np.vstack([Ab / r_opt, np.diag(np.sqrt(c))])
    rhs = np.concatenate([tau / r_opt, np.zeros(m)])
    sol = lsq_linear(M, rhs, bounds=(0.0, 1.0), method="bvls", tol=1e-12)
    a = np.clip(sol.x, 0.0, 1.0)
    return a, tau - Ab @ a


class _ResidualScratch:
    """Preallocated arrays of :func:`online.dual_kernels.residual_solve` for (n, m)."""

    def __init__(self, n: int, m: int):
        self.y = np.zeros(n)
        self.reserve = np.zeros(n)
        self.Mw = np.zeros((4, m))
        self.Nw = np.zeros((6, n))
        self.work = np.zeros((n, n + 1))
        self.a = np.zeros(m)
        self.iterations = 0

    def solve(self, Ab: FloatArray, tau: FloatArray, P: FloatArray, r_opt: float,
              y0: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        from online.dual_kernels import CONVERGED, residual_solve

        if y0 is not None and y0.shape == self.y.shape and np.all(np.isfinite(y0)):
            self.y[:] = y0
        else:
            self.y.fill(0.0)
        status, self.iterations = residual_solve(Ab, tau, P, self.y, self.reserve, self.Mw,
                                                 self.Nw, self.work, self.a, 1e-10, 200, r_opt)
        if status != CONVERGED:  # pragma: no cover - a safety net, never seen
            return least_residual_bvls(Ab, tau, P[1], r_opt)
        return self.a, self.reserve


class BoundedQP:
    """What the bounded-QP solvers share: their problem data (``m``, ``n``, the per-muscle
    block :attr:`P`: ``f_max`` [N], weights ``c``, lower activation bounds ``lo`` and the
    linear term ``g`` of ``sum c a^2 - g a``; ``r_opt`` [N m], ``reserve_tolerance``,
    ``reserve`` (n,), ``iterations``), the locked-joint rows ``E`` (e, m) [m] met with the
    coordinates' (``E F = tau_E``, :meth:`limb.model.LimbModel.locked_rows`), the
    exact-solution acceptance and the least-residual fallback (reserve torques), and
    :meth:`info`. Subclasses call :meth:`_accept` / :meth:`_fallback` from ``solve``; the
    estimator sets the per-tick maxima and weights (force-length-velocity physiology) with
    :meth:`set_muscles`.

    Parameters
    ----------
    n : number of coordinates (rows of ``C``).
    f_max : (m,) maximum isometric forces [N].
    stress_weights : (m,) the activation weights ``c_i`` [-].
    r_opt : reserve actuators' optimal torque [N m].
    reserve_tolerance : reserves above this [N m] make the sample infeasible.
    min_activation : the lower activation bound [-] (scalar or (m,); OpenSim's static
        optimisation uses 0.01, the muscles' ``min_control``), in [0, 1).
    locked : (e, m) locked-joint rows [m] (``None``: none).
    """

    name = "qp"
    bounded = True

    def __init__(self, n: int, f_max: FloatArray, stress_weights: FloatArray, r_opt: float,
                 reserve_tolerance: float, min_activation: float | FloatArray = 0.0,
                 locked: FloatArray | None = None, P: FloatArray | None = None):
        fm = np.asarray(f_max, dtype=float)
        c = np.asarray(stress_weights, dtype=float)
        if fm.ndim != 1 or c.shape != fm.shape:
            raise InputError(f"f_max and stress_weights must be vectors of one length, got "
                             f"{fm.shape} and {c.shape}")
        if not (r_opt > 0 and reserve_tolerance >= 0):
            raise InputError(f"r_opt = {r_opt!r} must be > 0 and reserve_tolerance = "
                             f"{reserve_tolerance!r} >= 0")
        lo = np.broadcast_to(np.asarray(min_activation, dtype=float), fm.shape)
        if not np.all((lo >= 0.0) & (lo < 1.0)):
            raise InputError(f"min_activation = {min_activation!r} must lie in [0, 1) (OpenSim "
                             "uses 0.01)")
        self.m, self.n = fm.size, n
        self.E = (np.zeros((0, fm.size)) if locked is None
                  else np.ascontiguousarray(locked, dtype=float).reshape(-1, fm.size))
        self.e = self.E.shape[0]
        self.P = problem_block(fm, c, lo) if P is None else P
        if P is not None:
            P[:] = problem_block(fm, c, lo)
        self.r_opt = r_opt
        self.reserve_tolerance = reserve_tolerance
        self.reserve = np.zeros(n)
        self.iterations = 0
        self.status = Status.SOLVED
        self.infeasible = False
        self._last: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._rows_scratch: dict[int, _ResidualScratch] = {}
        self._Ax = np.zeros((n + self.e, fm.size))
        self._bx = np.zeros(n + self.e)
        self._seen = self.P[1:6].copy()

    def _changed(self) -> bool:
        """Whether the weights, bounds or linear term changed since the last call (a solver
        that keeps a factorised Hessian updates it then)."""
        return bool(block_changed(self._seen, self.P[1:6]))

    @property
    def f_max(self) -> FloatArray:
        """(m,) the muscles' maximum forces of the current solve [N] (a view of :attr:`P`)."""
        return self.P[0]

    @property
    def c(self) -> FloatArray:
        """(m,) the activation weights ``c_i`` [-] (a view of :attr:`P`)."""
        return self.P[1]

    @property
    def lower(self) -> FloatArray:
        """(m,) the lower activation bounds [-] (a view of :attr:`P`)."""
        return self.P[3]

    def set_muscles(self, f_max: FloatArray | None = None, c: FloatArray | None = None,
                    linear: FloatArray | None = None) -> None:
        """Set this tick's maximum forces [N], weights and linear term in place (the compiled
        tick writes :attr:`P` itself).

        Parameters
        ----------
        f_max, c, linear : (m,) each, or ``None`` to keep.
        """
        if f_max is not None:
            self.P[0] = f_max
        if c is not None:
            self.P[1] = c
            np.divide(0.5, self.P[1], out=self.P[2])
        if linear is not None:
            self.P[5] = linear

    def _rows(self, C: FloatArray, tau: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``([C; E] diag(f_max), [tau; 0])`` in preallocated arrays."""
        n = C.shape[0]
        np.multiply(C, self.P[0], out=self._Ax[:n])
        if self.e:
            np.multiply(self.E, self.P[0], out=self._Ax[n:])
        self._bx[:n] = tau
        return self._Ax, self._bx

    def _accept(self, a: FloatArray, out: FloatArray) -> int:
        """An exact solution ``a`` (activations, met to the solver's tolerance)."""
        accept_activations(np.asarray(a, dtype=float), self.P, out)
        self.reserve.fill(0.0)
        self.status = Status.SOLVED
        return Status.SOLVED

    def _fallback(self, Ab: FloatArray, tau: FloatArray, out: FloatArray,
                  rows: NDArray[np.intp] | None = None, capped: bool = False) -> int:
        """No exact solution: the least-residual activations (:func:`least_residual`, compiled,
        on preallocated scratch)."""
        n = Ab.shape[0]
        scratch = self._rows_scratch.get(n)
        if scratch is None:
            scratch = self._rows_scratch[n] = _ResidualScratch(n, self.m)
        a, r = scratch.solve(np.ascontiguousarray(Ab), np.ascontiguousarray(tau, dtype=float),
                             self.P, self.r_opt, self._residual_start(n))
        np.multiply(a, self.f_max, out=out)
        self.reserve.fill(0.0)
        k = self.reserve.shape[0]
        if rows is None:
            self.reserve[:] = r[:k]
        else:
            self.reserve[rows] = r[:rows.size]
        self.infeasible = bool(np.abs(r).max() > self.reserve_tolerance)
        if capped:
            self.status = Status.CAPPED
        elif not self.infeasible:
            self.status = Status.SOLVED
        else:
            self.status = Status.INFEASIBLE
        return self.status

    def attach(self, C: FloatArray, tau: FloatArray, out: FloatArray) -> None:
        """Name the arrays a compiled tick solves in (its ``C``, ``tau`` and forces), so that
        :meth:`info` describes a solve the tick made.

        Parameters
        ----------
        C : (n, m) [m]; tau : (n,) [N m]; out : (m,) [N].
        """
        self._last = (C, tau, out)

    def _residual_start(self, n: int) -> FloatArray | None:
        """The least-residual iteration's start (the dual QP passes its multiplier)."""
        return None

    def multipliers(self) -> FloatArray | None:
        """The equality multipliers of the last solve, where the solver has them."""
        return None

    def info(self) -> SolveInfo:
        """The last solve (:class:`SolveInfo`; the residual from the arrays of that call,
        so call it before the next solve)."""
        if self._last is None:
            raise InputError(f"solver {self.name!r}: info() before any solve")
        C, tau, out = self._last
        res = C @ out - tau
        tol = 1e-9
        act = out / self.f_max
        y = self.multipliers()
        return SolveInfo(self.name, Status(self.status), int(self.iterations), res,
                         np.flatnonzero(act <= self.P[3] + tol),
                         np.flatnonzero(act >= 1.0 - tol),
                         self.reserve.copy(), None if y is None else y.copy())

    def reset(self) -> None:
        """Forget any warm start (nothing to forget here)."""
