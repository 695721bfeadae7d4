"""The ankle torque predictor: batch (whole records) and streaming (one sample per call).

Pipeline per sample ``n`` (rate ``fs``), eqs. 1, 2, 24, 3-21, 22::

    e_n   = EMG_n / EMG_max                         normalised envelope [0, 1]
    u_n   = alpha e_{n-d} - beta1 u_{n-1} - beta2 u_{n-2}     (eq. 1, d = round(d_e fs))
    a_n   = (exp(A u_n) - 1) / (exp(A) - 1)                    (eq. 2)
    l^mt_n, r_n = polynomial(q_n), -dl^mt/dq                    (eqs. 24-25, project sign)
    l^m_n = RK4(l^m_{n-1}; a_{n-1..n}, l^mt_{n-1..n})          (eq. 21 damped, see hill)
    F_n   = F0 f_T(e(l^m_n, l^mt_n));   M_n = sum_i r_i F_i      (eqs. 17, 22)

The first sample initialises every state at steady state (EMG history and ``u`` equal to the
first sample's, fibre at static equilibrium). Batch and streaming run the same arithmetic: the
streaming output equals the batch output to rounding.

Bad input is processed, not refused: both entry points substitute (last valid EMG for NaN,
clipping to ``[0, EMG_max]`` - an envelope above its maximum saturates at 1 -, the last valid
angle for NaN, clamping angles to the polynomials' fitted range) and set per-sample flag bits
(:data:`FLAG_NAMES`; :meth:`AnklePredictor.sanitise`). ``predict(..., strict=True)`` raises
instead, a typed error naming the column, the value and the allowed range.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.ankle import hill
from limb.ankle.geometry import AnkleGeometry
from limb.ankle.params import AnkleParams
from limb.errors import InputError

FLAG_EMG_NAN = 1
FLAG_EMG_NEGATIVE = 2
FLAG_EMG_ABOVE_MAX = 4
FLAG_ANGLE_OUT_OF_RANGE = 8
FLAG_ANGLE_NAN = 16
FLAG_OUTPUT_HELD = 32
FLAG_NAMES: dict[int, str] = {
    FLAG_EMG_NAN: "emg_nan",
    FLAG_EMG_NEGATIVE: "emg_negative",
    FLAG_EMG_ABOVE_MAX: "emg_above_max",
    FLAG_ANGLE_OUT_OF_RANGE: "angle_out_of_range",
    FLAG_ANGLE_NAN: "angle_nan",
    FLAG_OUTPUT_HELD: "output_held",
}
"""Streaming flag bits: the substitution made for that sample."""


def describe_flags(flags: int) -> tuple[str, ...]:
    """Names of the bits set in ``flags``."""
    return tuple(n for b, n in FLAG_NAMES.items() if flags & b)


# ------------------------------------------------------------------------------ activation
@numba.njit(cache=True, nogil=True)
def _neural_kernel(e: NDArray[np.float64], d: int, alpha: float, b1: float, b2: float,
                   out: NDArray[np.float64]) -> None:  # pragma: no cover - compiled
    nt, nm = e.shape
    gain = 1.0 + b1 + b2
    for m in range(nm):
        u0 = alpha * e[0, m] / gain
        u1 = u0
        u2 = u0
        for t in range(nt):
            x = e[t - d, m] if t >= d else e[0, m]
            u = alpha * x - b1 * u1 - b2 * u2
            out[t, m] = u
            u2 = u1
            u1 = u


def neural_activation(emg: ArrayLike, rate_hz: float, params: AnkleParams) -> NDArray[np.float64]:
    """Eq. 1 over a record: ``(T, M)`` normalised EMG -> neural activation ``u`` [-], with the
    coefficients carried to ``rate_hz`` (:meth:`ActivationParams.at_rate`) and steady-state
    start (samples before the record equal the first one)."""
    e = np.ascontiguousarray(emg, dtype=float)
    alpha, b1, b2, d = params.activation.at_rate(rate_hz)
    out = np.empty_like(e)
    _neural_kernel(e, d, alpha, b1, b2, out)
    return out


def activation(emg: ArrayLike, rate_hz: float, params: AnkleParams) -> NDArray[np.float64]:
    """Eqs. 1-2: muscle activation ``a`` [-] ``(T, M)`` from normalised EMG ``(T, M)``."""
    u = neural_activation(emg, rate_hz, params)
    return np.clip(hill.muscle_activation(u, params.activation.shape_factor), 0.0, 1.0)


# ------------------------------------------------------------------------------ results
@dataclass(frozen=True, eq=False)
class Prediction:
    """Predictor output over a record.

    Attributes:
        time: ``(T,)`` [s].
        moment: ``(T, C)`` joint moments [N m] about ``coordinates`` (+ in the coordinate's
            positive direction: dorsiflexion, inversion).
        coordinates: names of ``moment``'s columns.
        force: ``(T, M)`` musculotendon forces [N] (>= 0).
        activation: ``(T, M)`` muscle activation [-].
        fibre_length: ``(T, M)`` [m].
        muscles: names of the columns of ``force``.
        flags: ``(T,)`` flag bits of the substitutions made (:data:`FLAG_NAMES`; zeros for
            clean input).
        substeps: total RK4 sub-steps used.
    """

    time: NDArray[np.float64]
    moment: NDArray[np.float64]
    coordinates: tuple[str, ...]
    force: NDArray[np.float64]
    activation: NDArray[np.float64]
    fibre_length: NDArray[np.float64]
    muscles: tuple[str, ...]
    flags: NDArray[np.int64]
    substeps: int = 0

    def moment_about(self, coordinate: str = "ankle_dorsiflexion") -> NDArray[np.float64]:
        if coordinate not in self.coordinates:
            from limb.errors import UnknownNameError

            raise UnknownNameError("moment coordinate", coordinate, self.coordinates)
        return self.moment[:, self.coordinates.index(coordinate)]


# ------------------------------------------------------------------------------ streaming
# float state rows (per muscle): u1, u2, a_prev, lmt_prev, lm, e_last
_U1, _U2, _APREV, _LMTPREV, _LM, _ELAST = range(6)
# constant vector K
(_K_ALPHA, _K_B1, _K_B2, _K_A, _K_LAM, _K_VMAX, _K_BETA, _K_DT, _K_RIGID, _K_MAXPEN) = range(10)


@numba.njit(cache=True, nogil=True)
def _stream_step(
    emg: NDArray[np.float64], q: NDArray[np.float64],
    mus: NDArray[np.float64], kc: NDArray[np.float64],
    exps: NDArray[np.int64], coef: NDArray[np.float64],
    qlo: NDArray[np.float64], qhi: NDArray[np.float64],
    hist: NDArray[np.float64], st: NDArray[np.float64], ist: NDArray[np.int64],
    qlast: NDArray[np.float64], out: NDArray[np.float64], moment: NDArray[np.float64],
) -> int:  # pragma: no cover - compiled
    """One streaming tick; writes ``out`` (rows force, activation, fibre length, arm about
    coordinate 0) and ``moment`` (C,); returns the flag bits."""
    nm = mus.shape[0]
    nc = q.shape[0]
    flags = 0
    first = ist[1] == 0
    # --- angles: NaN -> last valid, clamp to the fitted range
    qq = qlast  # the sanitised angles of this tick (preallocated)
    for j in range(nc):
        v = q[j]
        if not math.isfinite(v):
            flags |= 16
            v = qlast[j] if ist[1] != 0 else 0.5 * (qlo[j] + qhi[j])
        if v < qlo[j]:
            v = qlo[j]
            flags |= 8
        elif v > qhi[j]:
            v = qhi[j]
            flags |= 8
        qq[j] = v
    # --- EMG sanitising and ring buffer (depth D + 1)
    depth = hist.shape[0]
    for m in range(nm):
        x = emg[m]
        if not math.isfinite(x):
            flags |= 1
            x = st[_ELAST, m] if not first else 0.0
        else:
            x = x / mus[m, 6]
            if x < 0.0:
                if x < -mus[m, 7]:
                    flags |= 2
                x = 0.0
            elif x > 1.0:
                flags |= 4
                x = 1.0
        st[_ELAST, m] = x
        if first:
            for i in range(depth):
                hist[i, m] = x
    idx = ist[0]
    for m in range(nm):
        hist[idx, m] = st[_ELAST, m]
    delayed = (idx + 1) % depth  # the oldest entry: sample n - D
    ist[0] = (idx + 1) % depth
    alpha = kc[_K_ALPHA]
    b1 = kc[_K_B1]
    b2 = kc[_K_B2]
    for j in range(nc):
        moment[j] = 0.0
    for m in range(nm):
        x = hist[delayed, m] if depth > 1 else hist[idx, m]
        if first:
            u0 = alpha * x / (1.0 + b1 + b2)
            st[_U1, m] = u0
            st[_U2, m] = u0
        u = alpha * x - b1 * st[_U1, m] - b2 * st[_U2, m]
        st[_U2, m] = st[_U1, m]
        st[_U1, m] = u
        a = hill.muscle_activation_s(u, kc[_K_A])
        a = 0.0 if a < 0.0 else (1.0 if a > 1.0 else a)
        # --- geometry: length and gradient of the polynomial
        lmt = 0.0
        for k in range(exps.shape[1]):
            c = coef[m, k]
            if c == 0.0:
                continue
            term = c
            for j in range(nc):
                e = exps[m, k, j]
                for _ in range(e):
                    term *= qq[j]
            lmt += term
        f0 = mus[m, 0]
        l0 = mus[m, 1]
        ls = mus[m, 2]
        h = mus[m, 4]
        lmin = mus[m, 5]
        if kc[_K_RIGID] != 0.0:
            d = (lmt - st[_LMTPREV, m]) / kc[_K_DT] if not first else 0.0
            f, lmv = hill.rigid_force(a, lmt, d, f0, l0, ls, h, lmin, kc[_K_LAM], kc[_K_VMAX])
        else:
            if first:
                lmv = hill.equilibrium_length(a, lmt, l0, ls, h, lmin, kc[_K_LAM])
            else:
                lmv, _ = hill.advance_fibre(st[_LM, m], st[_APREV, m], a, st[_LMTPREV, m], lmt,
                                            kc[_K_DT], l0, ls, h, lmin, kc[_K_LAM],
                                            kc[_K_VMAX], kc[_K_BETA])
            f = hill.tendon_force(lmv, lmt, f0, l0, ls, h)
        if not math.isfinite(f):
            flags |= 32
            f = out[0, m]
            lmv = st[_LM, m]
        st[_LM, m] = lmv
        st[_APREV, m] = a
        st[_LMTPREV, m] = lmt
        out[0, m] = f
        out[1, m] = a
        out[2, m] = lmv
        # moment arms r_j = -dl/dq_j
        for j in range(nc):
            g = 0.0
            for k in range(exps.shape[1]):
                c = coef[m, k]
                e = exps[m, k, j]
                if c == 0.0 or e == 0:
                    continue
                term = c * e
                for i in range(nc):
                    p = exps[m, k, i] - (1 if i == j else 0)
                    for _ in range(p):
                        term *= qq[i]
                g += term
            if j == 0:
                out[3, m] = -g
            moment[j] += -g * f
    ist[1] = 1
    return flags


def hold_last_valid(X: NDArray[np.float64], first: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Replace, in place, each non-finite value of ``X`` (T, C) by the last finite value of its
    column (``first[c]`` before any, and throughout a column that has none: e.g. the first
    sample of a trial whose EMG starts later); returns the rows (T,) that had one."""
    bad = ~np.isfinite(X)
    rows: NDArray[np.bool_] = np.asarray(bad.any(axis=1))
    for j in np.flatnonzero(bad.any(axis=0)):
        good = np.flatnonzero(~bad[:, j])
        if good.size == 0:
            X[:, j] = first[j]
            continue
        prev = np.searchsorted(good, np.arange(X.shape[0]), side="right") - 1
        X[:, j] = np.where(prev >= 0, X[good[np.maximum(prev, 0)], j], first[j])
    return rows


class AnklePredictor:
    """EMG-driven Hill ankle torque predictor (Qiu et al. 2024), batch and streaming.

    Args:
        params: the parameter set (:mod:`limb.ankle.params`).
        geometry: the muscles' length polynomials; its muscles must be ``params``'s, in any
            order (reordered to ``params``'s).
        rate_hz: sample rate of EMG and angles [Hz].
        emg_max: EMG value that normalises to 1 (scalar or one per muscle) [EMG unit].
        negative_tolerance: EMG values in ``[-negative_tolerance * emg_max, 0)`` (the
            undershoot of a zero-phase low-pass envelope) are taken as 0 without an error or a
            flag; below that they are an error (batch) or a flagged sample (streaming).
            Default 0.01.

    Streaming: :meth:`step` takes one sample (EMG per muscle, angles per
    :attr:`coordinates`, in radians, limb signs) and returns the ankle dorsiflexion moment
    [N m]; :attr:`forces`, :attr:`moments`, :attr:`activations` and :attr:`flags` are
    preallocated arrays overwritten at each call (no allocation per tick).
    """

    def __init__(self, params: AnkleParams, geometry: AnkleGeometry, rate_hz: float,
                 emg_max: float | Sequence[float] = 1.0, negative_tolerance: float = 0.01):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise InputError(f"rate_hz = {rate_hz!r} must be finite and > 0")
        self.params = params
        self.geometry = geometry.subset(params.muscle_names)
        self.rate_hz = float(rate_hz)
        em = np.broadcast_to(np.asarray(emg_max, dtype=float), (len(params.muscles),)).copy()
        if not np.all((em > 0) & np.isfinite(em)):
            raise InputError(f"emg_max = {em.tolist()} must be finite and > 0")
        self.emg_max = em
        if not (0.0 <= negative_tolerance < 1.0):
            raise InputError(f"negative_tolerance = {negative_tolerance!r} is outside [0, 1)")
        self.negative_tolerance = float(negative_tolerance)
        self.coordinates = self.geometry.coordinates
        self.moment_coordinates = self.geometry.moment_coordinates
        hc = params.hill
        mat = params.matrix()
        nm = len(params.muscles)
        self._mus = np.zeros((nm, 8))
        self._mus[:, :4] = mat[:, :4]
        self._mus[:, 4] = mat[:, 1] * np.sin(mat[:, 3])
        self._mus[:, 5] = [hill.min_fibre_length(float(r[1]), float(r[3]), hc.max_pennation)
                           for r in mat]
        self._mus[:, 6] = em
        self._mus[:, 7] = self.negative_tolerance
        alpha, b1, b2, d = params.activation.at_rate(self.rate_hz)
        self.delay_samples = d
        self._kc = np.array([alpha, b1, b2, params.activation.shape_factor, hc.lambda_,
                             hc.max_velocity, hc.damping, 1.0 / self.rate_hz,
                             1.0 if hc.tendon == "rigid" else 0.0, hc.max_pennation])
        self._exps, self._coef = self.geometry.packed()
        self._qlo, self._qhi = self.geometry.range()
        self._hist = np.zeros((d + 1, nm))
        self._st = np.zeros((6, nm))
        self._ist = np.zeros(2, dtype=np.int64)
        self._qlast = np.zeros(len(self.coordinates))
        self._out = np.zeros((4, nm))
        self._moment = np.zeros(len(self.coordinates))
        self._mom_idx = [self.coordinates.index(c) for c in self.moment_coordinates]
        self.flags = 0
        self._eshape = (nm,)
        self._qshape = (len(self.coordinates),)

    # -- streaming
    @property
    def forces(self) -> NDArray[np.float64]:
        """Last tick's musculotendon forces ``(M,)`` [N] (a view, overwritten)."""
        return self._out[0]

    @property
    def activations(self) -> NDArray[np.float64]:
        return self._out[1]

    @property
    def moments(self) -> NDArray[np.float64]:
        """Last tick's moments ``(C,)`` about :attr:`coordinates` [N m] (a view)."""
        return self._moment

    def reset(self) -> None:
        """Forget the state: the next :meth:`step` initialises at steady state."""
        self._ist[:] = 0
        self._st[:] = 0.0
        self._out[:] = 0.0
        self.flags = 0

    def step(self, emg: NDArray[np.float64], q: NDArray[np.float64]) -> float:
        """One sample: ``emg`` ``(M,)`` [EMG unit], ``q`` ``(C,)`` [rad]; returns the ankle
        dorsiflexion moment [N m]. Flags of the sample in :attr:`flags`."""
        if emg.shape != self._eshape or q.shape != self._qshape:
            raise InputError(f"step expects EMG of shape {self._eshape} and angles of shape "
                             f"{self._qshape} ({', '.join(self.coordinates)}), got "
                             f"{emg.shape} and {q.shape}")
        self.flags = _stream_step(emg, q, self._mus, self._kc, self._exps, self._coef,
                                  self._qlo, self._qhi, self._hist, self._st, self._ist,
                                  self._qlast, self._out, self._moment)
        return float(self._moment[0])

    def stream(self, emg: ArrayLike, q: ArrayLike, time: ArrayLike | None = None) -> Prediction:
        """Run :meth:`step` over a record (from a reset state); same output as
        :meth:`predict` for valid input, with flags for invalid input."""
        e = np.ascontiguousarray(emg, dtype=float)
        qa = np.ascontiguousarray(q, dtype=float)
        nt = e.shape[0]
        self.reset()
        nm = len(self.params.muscles)
        force = np.empty((nt, nm))
        act = np.empty((nt, nm))
        lm = np.empty((nt, nm))
        mom = np.empty((nt, len(self._mom_idx)))
        flags = np.empty(nt, dtype=np.int64)
        for t in range(nt):
            self.step(e[t], qa[t])
            force[t] = self._out[0]
            act[t] = self._out[1]
            lm[t] = self._out[2]
            mom[t] = self._moment[self._mom_idx]
            flags[t] = self.flags
        tt = np.arange(nt) / self.rate_hz if time is None else np.asarray(time, dtype=float)
        return Prediction(tt, mom, self.moment_coordinates, force, act, lm,
                          self.params.muscle_names, flags)

    # -- batch
    def _check_shapes(self, emg: NDArray[np.float64], q: NDArray[np.float64]) -> None:
        nm = len(self.params.muscles)
        if emg.ndim != 2 or emg.shape[1] != nm:
            raise InputError(f"EMG has shape {emg.shape}; expected (T, {nm}) for muscles "
                             f"{', '.join(self.params.muscle_names)}")
        if q.shape != (emg.shape[0], len(self.coordinates)):
            raise InputError(f"angles have shape {q.shape}; expected ({emg.shape[0]}, "
                             f"{len(self.coordinates)}) for {', '.join(self.coordinates)}")

    def check(self, emg: NDArray[np.float64], q: NDArray[np.float64],
              emg_labels: Sequence[str] | None = None, q_labels: Sequence[str] | None = None,
              time: NDArray[np.float64] | None = None) -> None:
        """Raise :class:`InputError` / :class:`CoordinateRangeError` for invalid input."""
        self._check_shapes(emg, q)
        nm = len(self.params.muscles)
        names = list(emg_labels) if emg_labels is not None else list(self.params.muscle_names)
        tt = time if time is not None else np.arange(emg.shape[0]) / self.rate_hz
        for m in range(nm):
            col = emg[:, m]
            for bad, what in ((~np.isfinite(col), "is not finite"),
                              (col < -self.negative_tolerance * self.emg_max[m],
                               f"is negative beyond the tolerance "
                               f"-{self.negative_tolerance * self.emg_max[m]:.6g}"),
                              (col > self.emg_max[m] * (1 + 1e-9),
                               f"is above the maximum {self.emg_max[m]:.6g}")):
                idx = np.flatnonzero(bad)
                if idx.size:
                    i = int(idx[0])
                    raise InputError(
                        f"EMG column '{names[m]}' = {float(col[i]):.6g} at t = {tt[i]:.6g} s "
                        f"{what} "
                        f"(allowed range [0, {self.emg_max[m]:.6g}]; {idx.size} samples)"
                    )
        if not np.all(np.isfinite(q)):
            j = int(np.flatnonzero(~np.all(np.isfinite(q), axis=0))[0])
            i = int(np.flatnonzero(~np.isfinite(q[:, j]))[0])
            name = q_labels[j] if q_labels is not None else self.coordinates[j]
            raise InputError(f"angle column '{name}' = {float(q[i, j])!r} at t = {tt[i]:.6g} s is "
                             f"not finite")
        self.geometry.check_range(q, q_labels)

    def sanitise(self, emg: ArrayLike, q: ArrayLike
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
        """The substitutions of the streaming tick over a whole record, vectorised: EMG NaN ->
        the last valid value (0 before any), below ``-negative_tolerance * emg_max`` -> 0
        (flagged; above it, silently 0), above ``emg_max`` -> ``emg_max`` (saturated at 1
        once normalised); angles NaN -> the last valid (mid-range before any), outside the
        fitted range -> clamped.

        Args:
            emg: ``(T, M)`` EMG [EMG unit]; q: ``(T, C)`` angles [rad].

        Returns:
            ``(emg, q, flags)``: the substituted copies and ``(T,)`` flag bits
            (:data:`FLAG_NAMES`).
        """
        e = np.array(emg, dtype=float)
        qa = np.array(q, dtype=float)
        self._check_shapes(e, qa)
        nm = len(self.params.muscles)
        flags = np.zeros(e.shape[0], dtype=np.int64)
        for X, bit, first in ((e, FLAG_EMG_NAN, np.zeros(nm)),
                              (qa, FLAG_ANGLE_NAN, 0.5 * (self._qlo + self._qhi))):
            flags[hold_last_valid(X, first)] |= bit
        em = self.emg_max[None, :]
        neg = e < -self.negative_tolerance * em
        flags[neg.any(axis=1)] |= FLAG_EMG_NEGATIVE
        high = e > em * (1 + 1e-9)
        flags[high.any(axis=1)] |= FLAG_EMG_ABOVE_MAX
        np.clip(e, 0.0, em, out=e)
        out = (qa < self._qlo[None, :] - 1e-12) | (qa > self._qhi[None, :] + 1e-12)
        flags[out.any(axis=1)] |= FLAG_ANGLE_OUT_OF_RANGE
        np.clip(qa, self._qlo[None, :], self._qhi[None, :], out=qa)
        return e, qa, flags

    def predict(self, emg: ArrayLike, q: ArrayLike, time: ArrayLike | None = None, *,
                emg_labels: Sequence[str] | None = None,
                q_labels: Sequence[str] | None = None, strict: bool = False) -> Prediction:
        """Whole-record prediction: invalid samples substituted and flagged
        (:meth:`sanitise`, the streaming tick's rules), or with ``strict`` refused (see
        :meth:`check`).

        Args:
            emg: ``(T, M)`` EMG [EMG unit], columns in ``params.muscle_names`` order.
            q: ``(T, C)`` angles [rad] in :attr:`coordinates` order.
            time: ``(T,)`` [s] (default ``n / rate_hz``).
            emg_labels, q_labels: column names used in error messages (the files' own).
            strict: raise for the first invalid sample instead.
        """
        e = np.ascontiguousarray(emg, dtype=float)
        qa = np.ascontiguousarray(q, dtype=float)
        tt = np.arange(e.shape[0]) / self.rate_hz if time is None else np.asarray(time, float)
        if strict:
            self.check(e, qa, emg_labels, q_labels, tt)
            flags = np.zeros(e.shape[0], dtype=np.int64)
        else:
            self._check_shapes(e, qa)
            e, qa, flags = self.sanitise(e, qa)
        act = activation(np.maximum(e / self.emg_max, 0.0), self.rate_hz, self.params)
        lmt = self.geometry.lengths(qa)
        arms = self.geometry.moment_arms(qa)
        hc = self.params.hill
        force, lm, n = hill.simulate_muscles(
            self.params.matrix()[:, :4], act, lmt, 1.0 / self.rate_hz, hc.lambda_,
            hc.max_velocity, hc.damping, hc.max_pennation, hc.tendon == "rigid")
        mom = np.einsum("tmc,tm->tc", arms, force)[:, self._mom_idx]
        return Prediction(tt, mom, self.moment_coordinates, force, act, lm,
                          self.params.muscle_names, flags, n)
