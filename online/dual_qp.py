"""The bounded muscle-force QP solved exactly through its n-dimensional dual (compiled).

The problem of :class:`online.solvers.ProxQP`, in activations ``a`` (m,) [-]:

    min  sum_i c_i a_i^2     s.t.  A a = b,   0 <= a <= 1,     A = C diag(F_max),  b = tau,

with ``C`` (n, m) the moment arms [m or -], ``F_max`` [N], ``tau`` [N m or N] and the weights
``c_i > 0`` [-]. Here n = 6 coordinates and m = 43 muscles: the dual lives in R^n, the primal
in R^m, so the dual is the small problem. For a multiplier ``y`` (n,) [1 / (N m)]:

    s = A^T y,     a_i(y) = clip(s_i / (2 c_i), 0, 1)                          (the minimiser)
    g(y) = b^T y + sum_i phi_i(s_i),   phi_i(s) = min_{0<=a<=1} (c_i a^2 - s a)
         = 0 (s <= 0),   -s^2 / (4 c_i) (0 <= s <= 2 c_i),   c_i - s (s >= 2 c_i),
    grad g(y) = b - A a(y),

``g`` is concave, piecewise quadratic and once continuously differentiable. It is maximised by
semismooth Newton:

    (H + mu I) d = grad g,   H = A_F diag(1 / (2 c_F)) A_F^T,   F = {i : 0 <= s_i <= 2 c_i},

a 6x6 Cholesky (:func:`online.kernel.cholesky_solve`), then ``y += t d`` with ``t`` from a
backtracking (Armijo) line search on ``g``. The kinks count as free, so from ``y = 0`` the first
step is the closed form's multiplier. The shift is
``mu = 1e-13 max_j H0_jj + kappa |grad g|_inf max_j ||A_j||_2 / mean(c)`` (``H0``: ``H`` with
every muscle free): ``kappa = 1e-8`` when at least n muscles are free, otherwise a Levenberg
factor that starts at 1e-2 and is divided by 10 after a full step, multiplied by 10 (up to 1)
after a shortened one. It keeps the system positive definite when too few muscles are free or a
row of ``C`` is zero, and vanishes with the gradient. Once ``F`` is the optimal free set the full
step lands on the dual optimum, so the iteration ends after a finite number of steps (2-3 warm
started on a squat). At any ``y``, ``a(y)`` meets the bounds exactly and is the exact QP
optimum for the right-hand side ``A a(y)`` (KKT holds by construction: ``2 c_i a_i = s_i`` on
the free muscles, the multipliers of the active bounds have the right sign), so the solver stops
as soon as

    |A a(y) - b|_j <= tol ||A_j||_2   on every row j

(``tol`` [-] = 1e-10 by default: the tolerance of ``ProxQP``'s unit rows; the activations then
match DAQP to ~1e-9 on real and random problems, 1e-6 is tested).

Infeasible (no ``a`` in the box meets ``A a = b``): ``g`` is unbounded above. Weak duality,
``g(y) <= p* <= sum_i c_i`` for a feasible problem, makes ``g(y) > sum_i c_i`` (less a round-off
margin) a certificate of infeasibility, tested every iteration; from ``y = 0`` a sample whose
closed-form cost exceeds ``sum_i c_i`` is certified after one step (``g`` is above the
closed-form cost there). An iteration cap and a line search that cannot increase ``g`` also end
the iteration; the caller then falls back to the least-residual solution.

Generalisations (same method, :func:`online.dual_kernels.dual_solve`): the weights ``c_i`` per
call (the activation objective, physiology's per-tick ``F_max,i(t)``: :mod:`online.objective`),
a lower bound ``lo_i`` (OpenSim's ``min_control``, 0.01) and a linear term ``g_i`` (soft EMG
targets ``c_i (a_i - t_i)^2`` give ``g_i = 2 c_i t_i``): ``a_i(y) = clip((s_i + g_i) / (2 c_i),
lo_i, 1)``, a muscle is free while that clip is inactive, and the infeasibility bound is the
objective's largest value over the box, ``sum_i max(c_i lo_i^2 - g_i lo_i, c_i - g_i)``. Extra
equality rows ``E diag(F_max) a = 0`` (joints the limb welds that muscles cross, the mtp:
:meth:`limb.model.LimbModel.locked_rows`) make the dual ``n + e``-dimensional.

Why this method rather than an active-set method in the primal: the dual has n = 6 unknowns
whatever the number of muscles, every iteration costs O(n^2 m) flops with no allocation and no
combinatorial bookkeeping, and a warm start from the previous tick's multiplier needs one or two
steps. DAQP (an exact dual active-set solver on the m bounds) and ProxSuite are the references
in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from limb.errors import InputError
from limb.layout import Bundle, array_field
from online.dual_kernels import (
    CONVERGED,
    INFEASIBLE,
    LINE_SEARCH,
    MAX_ITER,
    NONFINITE,
    OUT_CAPPED,
    OUT_FAILED,
    OUT_INFEASIBLE,
    OUT_SOLVED,
    P_ROWS,
    STATUS,
    dual_full,
    dual_solve,
    mb_rows,
    nb_rows,
    residual_solve,
    solve_packed,
)
from online.qp_base import BoundedQP, Status

__all__ = [
    "CONVERGED",
    "DualArrays",
    "DualQP",
    "INFEASIBLE",
    "LINE_SEARCH",
    "MAX_ITER",
    "NONFINITE",
    "OUT_FAILED",
    "OUT_INFEASIBLE",
    "OUT_SOLVED",
    "P_ROWS",
    "STATUS",
    "dual_full",
    "dual_solve",
    "mb_rows",
    "nb_rows",
    "residual_solve",
    "solve_packed",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class DualArrays(Bundle):
    """The dual QP's buffers for the compiled tick (:meth:`DualQP.arrays`; layout in
    :func:`online.dual_kernels.dual_full`): ``Mb`` (:func:`~online.dual_kernels.mb_rows`, m),
    ``Nb`` (:func:`~online.dual_kernels.nb_rows`, max(n + e + 1, 8)). The placeholders of
    :meth:`placeholders` stand in when the tick does not run the dual QP."""

    name = "dual QP"
    Mb: FloatArray = array_field("float64", 2)
    Nb: FloatArray = array_field("float64", 2)

    @classmethod
    def placeholders(cls) -> DualArrays:
        """Arrays of the right types for a tick that does not run the dual QP."""
        return cls(np.zeros((1, 1)), np.zeros((1, 1)))


class DualQP(BoundedQP):
    """The bounded QP of :class:`online.solvers.ProxQP`, solved exactly through its dual by a
    compiled semismooth Newton method (this module's docstring), warm-started:

        min  sum_i c_i a_i^2 - g_i a_i   s.t.  C diag(F_max) a = tau,  E diag(F_max) a = 0,
             lo_i <= a_i <= 1,

    activations ``a`` [-], moment arms ``C`` [m or -], ``F_max`` [N], ``tau`` [N m or N],
    weights ``c_i`` [-], the lower bounds ``lo`` (``min_activation``, 0 by default; OpenSim
    uses 0.01), the linear term ``g`` (0 unless EMG targets set it: ``c (a - t)^2``), and the
    locked-joint rows ``E`` (``locked``, e.g. the mtp). With the dual multiplier ``y``
    [1 / (N m)], ``a_i = clip(((A^T y)_i + g_i) / (2 c_i), lo_i, 1)`` and
    ``A = [C; E] diag(F_max)``; Newton steps on ``g(y)`` until ``|A a - b|_j <= tol ||A_j||_2``
    on every row (``tol`` = 1e-10 [-], relative to the row's largest torque per unit
    activation), at most ``max_iter`` Newton steps. The multiplier ``y`` is kept between calls:
    each solve starts from the previous sample's ``y`` (reset to 0, the closed-form start,
    after a failure).

    Infeasible samples (no ``a`` in the box meets the rows): the dual is unbounded above.
    The kernel stops as soon as ``g(y)`` exceeds the objective's largest value over the box
    (weak duality: this certifies infeasibility; strongly infeasible samples are caught on the
    first step), or at the iteration cap. Then, as :class:`~online.solvers.ProxQP` and
    :class:`~online.solvers.DaqpQP`, the least-residual activations of
    :func:`online.solvers.least_residual` are returned, with the reserve torques in
    ``reserve`` [N m or N], and the status is ``INFEASIBLE`` when they exceed
    ``reserve_tolerance``. ``kernel_status`` names the kernel's outcome of the last call,
    ``iterations`` its Newton steps."""

    name = "dual"

    def __init__(self, n: int, f_max: FloatArray, stress_weights: FloatArray, *,
                 r_opt: float = 1e-3, reserve_tolerance: float = 1e-6, tol: float = 1e-10,
                 max_iter: int = 100, min_activation: float = 0.0,
                 locked: FloatArray | None = None):
        fm = np.asarray(f_max, dtype=float)
        c = np.asarray(stress_weights, dtype=float)
        m = fm.size
        if fm.ndim != 1 or c.shape != fm.shape:
            raise InputError(f"f_max and stress_weights must be vectors of one length, got "
                             f"{fm.shape} and {c.shape}")
        if not (np.all(c > 0) and np.all(np.isfinite(c)) and np.all(fm > 0)):
            raise InputError("the dual QP needs positive, finite stress weights and F_max")
        if not (tol > 0 and max_iter >= 1):
            raise InputError(f"tol = {tol!r} must be > 0 and max_iter = {max_iter!r} >= 1")
        e = 0 if locked is None else np.asarray(locked).reshape(-1, m).shape[0]
        nn = n + e
        self._Mb = np.zeros((mb_rows(n, e), m))
        # before the base sets status and iterations (they live in Nb)
        self._Nb = np.zeros((nb_rows(n, e), max(nn + 1, 8)))
        super().__init__(n, fm, c, r_opt, reserve_tolerance, min_activation, locked,
                         P=self._Mb[0:P_ROWS])
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self._Nb[0, :8] = (self.tol, self.max_iter, CONVERGED, 0, 0, self.r_opt,
                           self.reserve_tolerance, e)
        if e:
            self._Mb[15 + nn:15 + nn + e] = self.E
        self.y = self._Nb[1, :nn]  # views: the kernel writes them
        self._reserve_all = self._Nb[2, :nn]
        self.reserve = self._Nb[2, :n]
        self._A = self._Mb[10:10 + nn]

    def arrays(self) -> DualArrays:
        """The solver's buffers as a bundle, for the compiled tick (which then solves in
        them: :attr:`y`, :attr:`reserve`, the status and iterations are shared)."""
        return DualArrays(self._Mb, self._Nb)

    @property
    def kernel_status(self) -> int:
        """The dual kernel's outcome of the last solve (``CONVERGED``, ``INFEASIBLE``,
        ``MAX_ITER``, ``LINE_SEARCH``, ``NONFINITE``; :data:`STATUS` names them)."""
        return int(self._Nb[0, 2])

    @property
    def iterations(self) -> int:  # type: ignore[override]
        """Newton steps of the last solve (the dual's, plus the least-residual ones)."""
        return int(self._Nb[0, 3])

    @iterations.setter
    def iterations(self, value: int) -> None:
        self._Nb[0, 3] = value

    @property
    def status(self) -> Status:  # type: ignore[override]
        """The last solve's :class:`~online.qp_base.Status` (``CAPPED`` when the dual hit its
        iteration cap before the least-residual fallback)."""
        if self._Nb[0, 2] in (MAX_ITER, LINE_SEARCH) and self._Nb[0, 4] != Status.FAILED:
            return Status.CAPPED
        return Status(int(self._Nb[0, 4]))

    @status.setter
    def status(self, value: int) -> None:
        self._Nb[0, 4] = int(value)

    def solve(self, C: FloatArray, tau: FloatArray, out: FloatArray,
              targets: FloatArray | None = None) -> int:
        """Write the forces [N] into ``out``; returns a :class:`~online.qp_base.Status`
        (``FAILED`` with ``out`` NaN for non-finite inputs; the least-residual forces answer
        when no exact solution exists, all in one compiled call, :func:`dual_full`).
        ``targets`` are not used (EMG targets enter through the linear term,
        :meth:`set_muscles`)."""
        self._last = (C, tau, out)
        outcome = int(dual_full(C, tau, out, self._Mb, self._Nb))
        self.infeasible = (outcome & ~OUT_CAPPED) == OUT_INFEASIBLE
        return Status.CAPPED if outcome & OUT_CAPPED else outcome

    def multipliers(self) -> FloatArray | None:
        """The dual multiplier ``y`` (n + e,) [1/(N m)] of the last solve (0 after a
        fallback)."""
        return self.y

    def reset(self) -> None:
        """Forget the warm start (the next solve starts from ``y = 0``)."""
        self.y.fill(0.0)
