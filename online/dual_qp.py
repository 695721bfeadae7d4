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

Why this method rather than an active-set method in the primal: the dual has n = 6 unknowns
whatever the number of muscles, every iteration costs O(n^2 m) flops with no allocation and no
combinatorial bookkeeping, and a warm start from the previous tick's multiplier needs one or two
steps. DAQP (an exact dual active-set solver on the m bounds) and ProxSuite are the references
in the tests.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from limb.errors import InputError
from online.kernel import cholesky_solve
from online.qp_base import BoundedQP, Status

FloatArray = NDArray[np.float64]

# reassociation lets LLVM vectorise the length-m sums (round-off-level changes only); no
# other fast-math flag (NaN and infinity keep their meaning)
_jit = numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})

# kernel outcomes
CONVERGED = 0
INFEASIBLE = 1  # certificate: g(y) > sum_i c_i >= every primal objective value
MAX_ITER = 2
LINE_SEARCH = 3  # no step of the line search raised g (round-off): give up
NONFINITE = 4

STATUS = {CONVERGED: "converged", INFEASIBLE: "infeasible", MAX_ITER: "iteration cap",
          LINE_SEARCH: "line search", NONFINITE: "non-finite"}

_ARMIJO = 1e-4  # sufficient-increase fraction
_BACKTRACKS = 40  # halvings of the step before giving up
_DELTA = 1e-13  # shift of H relative to its largest diagonal entry (zero rows of C)
_KAPPA = 1e-8  # Levenberg shift per unit gradient, H full rank
_KAPPA_SINGULAR = 1e-2  # with fewer free muscles than rows: the start, adapted (x0.1, x10)


@_jit
def _evaluate(A, b, c, ic2, y, s, a, r):  # type: ignore[no-untyped-def]
    """``s = A^T y``, ``a = a(y)``, ``r = A a - b``; returns ``g(y)`` and the sum of the
    magnitudes of its terms (the scale of its round-off)."""
    n, m = A.shape
    y0 = y[0]
    for k in range(m):
        s[k] = A[0, k] * y0
    for i in range(1, n):
        yi = y[i]
        for k in range(m):
            s[k] += A[i, k] * yi
    phi = 0.0
    mag = 0.0
    for k in range(m):
        sk = s[k]
        v = min(max(sk * ic2[k], 0.0), 1.0)
        a[k] = v
        q = c[k] * v * v
        phi += q - sk * v  # phi_k(s_k) = c a^2 - s a at the minimiser
        mag += q + abs(sk) * v
    by = 0.0
    for i in range(n):
        by += b[i] * y[i]
        t = 0.0
        for k in range(m):
            t += A[i, k] * a[k]
        r[i] = t - b[i]
    return by + phi, mag + abs(by)


@_jit
def _converged(r, thr):  # type: ignore[no-untyped-def]
    for i in range(r.shape[0]):
        if not abs(r[i]) <= thr[i]:
            return False
    return True


@_jit
def dual_solve(C, tau, P, y, reserve, A, Mw, Nw, work, out, tol, max_iter):  # type: ignore[no-untyped-def]  # noqa: E501
    """Solve the bounded QP by semismooth Newton on its dual (module docstring).

    Inputs: ``C`` (n, m), ``tau`` (n,), ``P`` (3, m) = rows ``F_max``, ``c``, ``1 / (2 c)``.
    State: ``y`` (n,), the multiplier, read as the warm start and written at the end.
    Scratch, preallocated:
    ``A`` (n, m) receives ``C diag(F_max)`` (for the caller's fallback), ``Mw`` (4, m),
    ``Nw`` (6, >= n), ``work`` (n, n + 1). On convergence ``out`` (m,) = ``a F_max`` [N] and
    ``reserve`` (n,) = 0. Returns ``(status, iterations)``, status one of ``CONVERGED``,
    ``INFEASIBLE``, ``MAX_ITER``, ``LINE_SEARCH``, ``NONFINITE``."""
    n, m = C.shape
    fm = P[0]
    c = P[1]
    ic2 = P[2]
    s, a, s_t, a_t = Mw[0], Mw[1], Mw[2], Mw[3]
    thr, grad, d = Nw[0, :n], Nw[1, :n], Nw[2, :n]
    y_t, r, r_t = Nw[3, :n], Nw[4, :n], Nw[5, :n]
    csum = 0.0
    for k in range(m):
        csum += c[k]
    rnmax = 0.0
    h0 = 0.0
    for i in range(n):
        q = 0.0
        h = 0.0
        for k in range(m):
            v = C[i, k] * fm[k]
            A[i, k] = v
            q += v * v
            h += v * v * ic2[k]
        thr[i] = math.sqrt(q)
        rnmax = max(rnmax, thr[i])
        h0 = max(h0, h)
        if not math.isfinite(tau[i]) or not math.isfinite(q):
            return NONFINITE, 0
    cbar = csum / m
    floor = 1e-12 * rnmax
    for i in range(n):
        thr[i] = tol * max(thr[i], floor)
        if not math.isfinite(y[i]):
            y[:] = 0.0
    g, mag = _evaluate(A, tau, c, ic2, y, s, a, r)
    it = 0
    lam = _KAPPA_SINGULAR
    while True:
        if not math.isfinite(g):
            return NONFINITE, it
        if _converged(r, thr):
            for k in range(m):
                out[k] = a[k] * fm[k]
            reserve[:] = 0.0
            return CONVERGED, it
        # weak duality: g(y) <= p* <= sum_i c_i whenever a feasible a exists
        if g > csum * (1.0 + 1e-9) + 1e-14 * mag:
            return INFEASIBLE, it
        if it >= max_iter:
            return MAX_ITER, it
        it += 1
        # generalized Hessian over the free muscles (kinks included: y = 0 gives the
        # closed-form step); the weights 1/(2 c_F) go in a_t (scratch until the line search)
        w = a_t
        nfree = 0
        for k in range(m):
            if 0.0 <= s[k] <= 2.0 * c[k]:
                w[k] = ic2[k]
                nfree += 1
            else:
                w[k] = 0.0
        gn = 0.0
        for i in range(n):
            grad[i] = -r[i]
            gn = max(gn, abs(r[i]))
        for i in range(n):
            for j in range(i + 1):
                t = 0.0
                for k in range(m):
                    t += A[i, k] * A[j, k] * w[k]
                work[j, i] = t  # H in the upper triangle (the factor only writes the lower)
            d[i] = work[i, i]  # and its diagonal (the factor overwrites it)
        mu = _DELTA * h0 + (_KAPPA if nfree >= n else lam) * gn * rnmax / cbar
        ok = False
        for _ in range(8):
            for i in range(n):
                for j in range(i):
                    work[i, j] = work[j, i]
                work[i, i] = d[i] + mu
                work[i, n] = grad[i]
            ok = cholesky_solve(work, n)
            if ok:
                break
            mu = max(100.0 * mu, 1e-12 * h0 + 1e-300)
        if not ok:
            return NONFINITE, it
        slope = 0.0
        for i in range(n):
            d[i] = work[i, n]
            slope += grad[i] * d[i]
        # backtracking on g; a trial point that meets the residual test is taken whatever g
        # says (it is then the exact optimum), and g may fall by round-off only
        step = 1.0
        accepted = False
        for _ in range(_BACKTRACKS):
            for i in range(n):
                y_t[i] = y[i] + step * d[i]
            g_t, mag_t = _evaluate(A, tau, c, ic2, y_t, s_t, a_t, r_t)
            if _converged(r_t, thr) or (
                    g_t >= g + _ARMIJO * step * slope - 1e-15 * (mag + mag_t)):
                accepted = True
                break
            step *= 0.5
        if not accepted:
            return LINE_SEARCH, it
        if nfree < n:  # Levenberg: longer steps after a full one, shorter after backtracking
            lam = max(0.1 * lam, _KAPPA) if step == 1.0 else min(10.0 * lam, _KAPPA_SINGULAR)
        g, mag = g_t, mag_t
        for i in range(n):
            y[i] = y_t[i]
            r[i] = r_t[i]
        for k in range(m):
            s[k] = s_t[k]
            a[k] = a_t[k]


@_jit
def solve_packed(C, tau, out, Mb, Nb):  # type: ignore[no-untyped-def]
    """:func:`dual_solve` with its arrays in two preallocated buffers (five arguments, so the
    call from Python costs little; row slices, no reshape): ``Mb`` (7 + n, m) = rows ``P``
    (3), ``Mw`` (4), ``A`` (n); ``Nb`` (9 + n, n + 1) = ``[tol, max_iter, ...]``, ``y``,
    ``reserve``, ``Nw`` (6 rows), ``work`` (n rows), the n-vectors in the first n columns."""
    n = C.shape[0]
    return dual_solve(C, tau, Mb[0:3], Nb[1, :n], Nb[2, :n], Mb[7:7 + n], Mb[3:7], Nb[3:9],
                      Nb[9:9 + n], out, Nb[0, 0], int(Nb[0, 1]))


class DualQP(BoundedQP):
    """The bounded QP of :class:`online.solvers.ProxQP`, solved exactly through its dual by a
    compiled semismooth Newton method (this module's docstring), warm-started:

        min  sum_i c_i a_i^2     s.t.  C diag(F_max) a = tau,   0 <= a <= 1,

    activations ``a`` [-], moment arms ``C`` [m or -], ``F_max`` [N], ``tau`` [N m or N],
    stress weights ``c_i`` [-]. With the dual multiplier ``y`` [1 / (N m)],
    ``a_i = clip((A^T y)_i / (2 c_i), 0, 1)`` and ``A = C diag(F_max)``; Newton steps on
    ``g(y) = b^T y + sum_i min_{0<=a<=1} (c_i a^2 - (A^T y)_i a)`` until
    ``|C F - tau|_j <= tol ||A_j||_2`` on every row (``tol`` = 1e-10 [-], relative to the row's
    largest torque per unit activation), at most ``max_iter`` Newton steps. The multiplier ``y``
    is kept between calls: each solve starts from the previous sample's ``y`` (reset to 0, the
    closed-form start, after a failure).

    Infeasible samples (no ``a`` in the box meets ``C F = tau``): the dual is unbounded above.
    The kernel stops as soon as ``g(y) > sum_i c_i`` (weak duality: every feasible ``a`` costs at
    most ``sum_i c_i``, so this certifies infeasibility; strongly infeasible samples are caught on
    the first step, since ``g`` is then above the closed-form cost), or at the iteration cap.
    Then, as :class:`~online.solvers.ProxQP` and :class:`~online.solvers.DaqpQP`, the
    least-residual activations of :func:`online.solvers.least_residual` are returned, with the
    reserve torques in ``reserve`` [N m or N], and the status is ``INFEASIBLE`` when they exceed
    ``reserve_tolerance``. ``kernel_status`` names the kernel's outcome of the last call,
    ``iterations`` its Newton steps."""

    name = "dual"

    def __init__(self, n: int, f_max: FloatArray, stress_weights: FloatArray, *,
                 r_opt: float = 1e-3, reserve_tolerance: float = 1e-6, tol: float = 1e-10,
                 max_iter: int = 100):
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
        super().__init__(n, fm, c, r_opt, reserve_tolerance)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self._Mb = np.zeros((7 + n, m))
        self._Nb = np.zeros((9 + n, n + 1))
        self._Nb[0, 0], self._Nb[0, 1] = self.tol, self.max_iter
        self._Mb[0:3] = np.vstack([fm, c, 0.5 / c])
        self.y = self._Nb[1, :n]  # views: the kernel writes them
        self.reserve = self._Nb[2, :n]
        self._A = self._Mb[7:7 + n]
        self.kernel_status = CONVERGED

    def solve(self, C: FloatArray, tau: FloatArray, out: FloatArray,
              targets: FloatArray | None = None) -> int:
        """Write the forces [N] into ``out``; returns a :class:`~online.qp_base.Status`
        (``FAILED`` with ``out`` NaN for non-finite inputs; the fallback answers otherwise).
        ``targets`` are not used. ``kernel_status`` keeps the kernel's own outcome."""
        self._last = (C, tau, out)
        status, self.iterations = solve_packed(C, tau, out, self._Mb, self._Nb)
        self.kernel_status = status
        if status == CONVERGED:
            self.status = Status.SOLVED
            return Status.SOLVED
        self.y.fill(0.0)
        if status == NONFINITE:
            out.fill(np.nan)
            self.reserve.fill(np.nan)
            self.status = Status.FAILED
            return Status.FAILED
        # the iteration cap reached: the least-residual forces, reported as CAPPED (flagged)
        return self._fallback(self._A, tau, out, capped=status == MAX_ITER)

    def multipliers(self) -> FloatArray | None:
        """The dual multiplier ``y`` (n,) [1/(N m)] of the last solve (0 after a fallback)."""
        return self.y

    def reset(self) -> None:
        """Forget the warm start (the next solve starts from ``y = 0``)."""
        self.y.fill(0.0)
