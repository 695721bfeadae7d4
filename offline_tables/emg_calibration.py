"""Calibration of the EMG-driven Hill model (:class:`limb.emgmodel.EmgModel`) on a trial.

The driven muscles' torques, EMG -> activation (shared dynamics, per-muscle gains) -> Hill force
``F_k = a_k F_max,k(L_k, dL_k/dt)`` (:func:`limb.thelen.thelen_max_force`, the calibrated
``l_0``, ``l_s``) -> ``tau_j = sum_k C_jk F_k``, are fitted to the trial's inverse-dynamics
torques (limb's own, :func:`limb.trial.prepare_trial`) of the chosen coordinates:

    J(x) = sum_j w_j mean_t (tau_j - tau_ID,j)^2 / var_t(tau_ID,j)
           + kappa sum_i ((x_i - x0_i) / sigma_i)^2

over the window, by CMA-ES in the parameters' box. The second term is a physiological prior
(CEINMS's calibration has none; here it keeps the fit near the model's anatomy so that it
generalises beyond the window: the 2024 paper's 22-parameter CMA-ES fit was better in the window
and worse on a faster walk). Parameters, their bounds and priors (sigma):

=======================  ================================  =============================
parameter                bounds                            prior (centre, sigma)
=======================  ================================  =============================
gain ``g_k``             [0.1, 10], log scale               log 1, 1.0 (log units)
delay                    [0.01, 0.10] s                     0.04 s, 0.02 s
pole ``c`` (c1 = c2)     [-0.95, -0.05]                     -0.5, 0.25
shape factor ``A``       [-3, -0.01]                        -1.5, 1.0
``l_0`` scale            [0.85, 1.15]                       1, 0.05
``l_s`` scale            [0.95, 1.05]                       1, 0.02
=======================  ================================  =============================

Weights ``w_j`` (default): ankle dorsiflexion 1, knee flexion 1, hip flexion 0.25 (the hip's
main flexors and extensors, iliopsoas and the glutei, have no EMG channel in walk36: the
measured muscles cannot carry its torque, the estimate's solver does).
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from limb.ankle.params import ActivationParams
from limb.conventions import EMG_NEGATIVE_TOLERANCE
from limb.emgmodel import EmgModel, EmgTiming
from limb.errors import InputError
from limb.model import LimbModel
from online.objective import (
    R_AF,
    R_FISO,
    R_FLEN,
    R_FVTH,
    R_H,
    R_KSHAPE,
    R_L0,
    R_LMIN,
    R_LS,
    R_VMAX,
    Objective,
    ObjectiveArrays,
    thelen_max_force,
)

__all__ = ["CalibrationData", "CalibrationResult", "DEFAULT_DOF_WEIGHTS", "calibrate",
           "calibration_timing", "predict_torques"]

FloatArray = NDArray[np.float64]

DEFAULT_DOF_WEIGHTS: dict[str, float] = {"ankle_dorsiflexion": 1.0, "knee_flexion": 1.0,
                                         "hip_flexion": 0.25}
"""The coordinates fitted and their weights (module documentation)."""

KAPPA = 0.01
"""The prior's weight against the normalised torque errors."""


@dataclass(frozen=True, eq=False)
class CalibrationData:
    """A trial window ready for the fit.

    Attributes
    ----------
    time : (T,) [s]; rate_hz [Hz].
    envelope : (T, channels) normalised EMG.
    lengths : (T, k) the driven muscles' musculotendon lengths [m].
    speeds : (T, k) their lengthening speeds ``-(C^T v)`` [m/s].
    arms : (T, k, J) their moment arms about the fitted coordinates [m].
    torques : (T, J) the inverse-dynamics generalized muscle forces [N m].
    coordinates : the fitted coordinates (J); weights : (J,).
    mp : (MP_ROWS, k) the driven muscles' curve constants (:class:`ObjectiveArrays`).
    dropped : samples of the window left out (a non-finite EMG, coordinate or torque).
    substituted : samples whose envelope was saturated at 1 or clipped from below
        ``-EMG_NEGATIVE_TOLERANCE`` (:meth:`limb.emgmodel.EmgModel.sanitise`).
    """

    time: FloatArray
    rate_hz: float
    envelope: FloatArray
    lengths: FloatArray
    speeds: FloatArray
    arms: FloatArray
    torques: FloatArray
    coordinates: tuple[str, ...]
    weights: FloatArray
    mp: FloatArray
    dropped: int = 0
    substituted: int = 0


def _check_fittable(model: EmgModel) -> None:
    if model.hill != "thelen2003-rigid":
        raise InputError(f"the EMG calibration fits the thelen2003-rigid model; a {model.hill} "
                         "model is identified with 'limb ankle identify' (limb.ankle.identify) "
                         "and made with EmgModel.from_ankle")


def prepare_calibration(model: EmgModel, leg: LimbModel, time: FloatArray, envelope: FloatArray,
                        Q: FloatArray, V: FloatArray, tau: FloatArray,
                        dof_weights: Mapping[str, float] | None = None) -> CalibrationData:
    """Geometry and targets of a window: the driven muscles' lengths, speeds and moment arms
    along ``Q`` (T, n) [rad] and ``V`` (T, n) [rad/s], the torques ``tau`` (T, n) [N m] of the
    fitted coordinates.

    Raises
    ------
    InputError : shapes that disagree, too few finite samples, an unknown coordinate, a
        ``qiu2024`` model.
    """
    from limb.paths import MusclePaths

    _check_fittable(model)
    dw = dict(DEFAULT_DOF_WEIGHTS if dof_weights is None else dof_weights)
    cols = [leg.coordinate_index(c) for c in dw]
    T = time.shape[0]
    if not (envelope.shape[0] == Q.shape[0] == V.shape[0] == tau.shape[0] == T):
        raise InputError(f"calibration inputs disagree: {T} times, {envelope.shape[0]} EMG, "
                         f"{Q.shape[0]} coordinate, {tau.shape[0]} torque rows")
    ok = (np.all(np.isfinite(Q), axis=1) & np.all(np.isfinite(V), axis=1)
          & np.all(np.isfinite(tau[:, cols]), axis=1) & np.all(np.isfinite(envelope), axis=1))
    idx = [leg.muscles.index(n) for n in model.muscles]
    from online.geometry import trial_lengths

    L, S, R = trial_lengths(MusclePaths(leg), Q, V, idx, cols)
    assert R is not None
    # a pose whose four-bar cannot close has no geometry: dropped, counted with the rest
    ok &= np.all(np.isfinite(L), axis=1)
    # envelopes above 1 saturate, below -EMG_NEGATIVE_TOLERANCE clip (counted), as the tick
    raw = envelope if all(v == 1.0 for v in model.emg_max) else envelope / np.asarray(
        model.emg_max)[None, :]
    envelope = np.clip(raw, 0.0, 1.0)
    with np.errstate(invalid="ignore"):
        substituted = int(np.count_nonzero(ok & np.any((raw > 1.0)
                                                       | (raw < -EMG_NEGATIVE_TOLERANCE), axis=1)))
    if ok.sum() < 20:
        raise InputError(f"only {int(ok.sum())} finite samples in the calibration window; "
                         "give a window of at least 0.2 s with EMG, kinematics and loads")
    ms = model.muscle_set(leg.muscles).subset(list(model.muscles))
    mp = ObjectiveArrays.build(ms, ms.areas, ms.specific_tension,
                               Objective(physiology=True)).mp
    return CalibrationData(time[ok], 1.0 / float(np.median(np.diff(time))), envelope[ok],
                           L[ok], S[ok], R[ok], tau[ok][:, cols], tuple(dw),
                           np.array(list(dw.values()), dtype=float), mp,
                           int(T - ok.sum()), substituted)


@numba.njit(cache=True, nogil=True)
def _activation(e, alpha, b1, b2, d, A, out):  # type: ignore[no-untyped-def]
    """Channels' activations (T, channels) of the envelopes ``e`` (steady-state start)."""
    T, nch = e.shape
    gain = 1.0 + b1 + b2
    for j in range(nch):
        u1 = alpha * e[0, j] / gain
        u2 = u1
        for t in range(T):
            x = e[t - d, j] if t >= d else e[0, j]
            u = alpha * x - b1 * u1 - b2 * u2
            u2 = u1
            u1 = u
            a = u if abs(A) < 1e-9 else math.expm1(A * u) / math.expm1(A)
            out[t, j] = min(max(a, 0.0), 1.0)


@numba.njit(cache=True, nogil=True)
def _torques(act, ch, gains, l0s, lss, L, S, R, mp, out):  # type: ignore[no-untyped-def]
    """``tau (T, J) = sum_k R[:, k, :] a_k F_max,k`` for scaled lengths ``l0s``, ``lss``."""
    T, k, J = R.shape
    for t in range(T):
        for j in range(J):
            out[t, j] = 0.0
    for m in range(k):
        l0 = mp[R_L0, m] * l0s[m]
        ls = mp[R_LS, m] * lss[m]
        h = mp[R_H, m] * l0s[m]
        lmin = mp[R_LMIN, m] * l0s[m]
        for t in range(T):
            a = min(act[t, ch[m]] * gains[m], 1.0)
            f = a * thelen_max_force(L[t, m], S[t, m], mp[R_FISO, m], l0, ls, h,
                                     mp[R_VMAX, m], mp[R_KSHAPE, m], mp[R_AF, m],
                                     mp[R_FLEN, m], mp[R_FVTH, m], lmin)
            for j in range(J):
                out[t, j] += R[t, m, j] * f


class _Problem:
    """The parameter vector: ``log g`` (k), delay, pole, shape, ``l_0`` scales (k), ``l_s``
    scales (k)."""

    def __init__(self, model: EmgModel, data: CalibrationData, kappa: float = KAPPA):
        self.model, self.data, self.kappa = model, data, float(kappa)
        k = len(model.muscles)
        self.k = k
        self.lower = np.concatenate([np.full(k, math.log(0.1)), [0.01, -0.95, -3.0],
                                     np.full(k, 0.85), np.full(k, 0.95)])
        self.upper = np.concatenate([np.full(k, math.log(10.0)), [0.10, -0.05, -0.01],
                                     np.full(k, 1.15), np.full(k, 1.05)])
        self.centre = np.concatenate([np.zeros(k), [0.04, -0.5, -1.5], np.ones(k), np.ones(k)])
        self.sigma = np.concatenate([np.ones(k), [0.02, 0.25, 1.0], np.full(k, 0.05),
                                     np.full(k, 0.02)])
        self.var = np.maximum(np.var(data.torques, axis=0), 1e-9)
        self.act = np.zeros_like(data.envelope)
        self.tau = np.zeros_like(data.torques)
        self.ch = np.asarray(model.channel_of, dtype=np.int64)

    def split(self, x: FloatArray) -> tuple[FloatArray, ActivationParams, FloatArray,
                                            FloatArray]:
        k = self.k
        act = ActivationParams.from_poles(float(x[k + 1]), float(x[k + 1]),
                                          delay=float(x[k]), shape_factor=float(x[k + 2]))
        return np.exp(x[:k]), act, x[k + 3:2 * k + 3], x[2 * k + 3:3 * k + 3]

    def torques(self, x: FloatArray) -> FloatArray:
        g, act, l0s, lss = self.split(x)
        alpha, b1, b2, d = act.at_rate(self.data.rate_hz)
        _activation(self.data.envelope, alpha, b1, b2, d, act.shape_factor, self.act)
        _torques(self.act, self.ch, g, l0s, lss, self.data.lengths, self.data.speeds,
                 self.data.arms, self.data.mp, self.tau)
        return self.tau

    def cost(self, x: FloatArray) -> tuple[float, float]:
        """(J, the weighted normalised torque error alone)."""
        tau = self.torques(x)
        err = float(np.sum(self.data.weights * np.mean((tau - self.data.torques) ** 2, axis=0)
                           / self.var))
        prior = float(np.sum(((x - self.centre) / self.sigma) ** 2))
        return err + self.kappa * prior, err


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """The calibrated model and how it fits: ``model``; ``rmse`` {coordinate: [N m]} in the
    window (before the prior); ``rmse_start`` the same for the uncalibrated model;
    ``evaluations``; ``seconds``."""

    model: EmgModel
    rmse: dict[str, float]
    rmse_start: dict[str, float]
    evaluations: int
    seconds: float


def torque_rmse(tau: FloatArray, ref: FloatArray, names: tuple[str, ...]) -> dict[str, float]:
    """The RMSE [N m] of the torques ``tau`` (T, J) against ``ref`` per coordinate of
    ``names``."""
    return {n: float(np.sqrt(np.mean((tau[:, j] - ref[:, j]) ** 2)))
            for j, n in enumerate(names)}


def calibrate(model: EmgModel, data: CalibrationData, *, max_evaluations: int = 4000,
              seed: int = 0, info: Mapping[str, object] | None = None,
              kappa: float = KAPPA) -> CalibrationResult:
    """Fit ``model``'s gains, shared activation constants and lengths to ``data`` (module
    documentation) by CMA-ES (``cmaes``), started at the priors' centres; ``kappa`` [-] the
    prior's weight (0: none, as CEINMS)."""
    from cmaes import CMA

    _check_fittable(model)
    if not (math.isfinite(kappa) and kappa >= 0.0):
        raise InputError(f"EMG calibration: kappa {kappa} must be >= 0; pass 0 for no prior "
                         f"or the default {KAPPA}")
    pb = _Problem(model, data, kappa)
    span = pb.upper - pb.lower
    x0 = np.clip(pb.centre, pb.lower, pb.upper)
    opt = CMA(mean=(x0 - pb.lower) / span, sigma=0.15, bounds=np.tile([0.0, 1.0], (x0.size, 1)),
              seed=seed)
    t0 = _time.perf_counter()
    best, best_x, evals = math.inf, x0.copy(), 0
    while evals + opt.population_size <= max_evaluations:
        sols = []
        for _ in range(opt.population_size):
            z = opt.ask()
            x = pb.lower + span * z
            J, _ = pb.cost(x)
            J = J if math.isfinite(J) else 1e300
            sols.append((z, J))
            if J < best:
                best, best_x = J, x.copy()
        evals += len(sols)
        opt.tell(sols)
        if opt.should_stop():
            break
    secs = _time.perf_counter() - t0
    start = torque_rmse(pb.torques(x0).copy(), data.torques, data.coordinates)
    fit = torque_rmse(pb.torques(best_x).copy(), data.torques, data.coordinates)
    g, act, l0s, lss = pb.split(best_x)
    l0 = np.asarray(model.optimal_fiber_length) * l0s
    ls = np.asarray(model.tendon_slack_length) * lss
    meta = {"method": "cmaes", "evaluations": evals, "seed": seed, "kappa": pb.kappa,
            "dof_weights": dict(zip(data.coordinates, data.weights.tolist(), strict=True)),
            "rmse_Nm": fit, "rmse_uncalibrated_Nm": start, **dict(info or {})}
    return CalibrationResult(model.with_parameters(g, act, l0, ls, meta), fit, start, evals,
                             secs)


def predict_torques(model: EmgModel, data: CalibrationData) -> FloatArray:
    """The driven muscles' torques (T, J) [N m] about ``data.coordinates`` with ``model``'s
    own parameters (open loop: EMG -> forces -> torques)."""
    pb = _Problem(model, data)
    k = pb.k
    x = np.concatenate([np.log(model.gains), [model.activation.delay,
                                              model.activation.poles()[0],
                                              model.activation.shape_factor],
                        np.ones(k), np.ones(k)])
    # the lengths are the model's own (data.mp was built from them): scales 1
    return pb.torques(x).copy()


def trial_data(model: EmgModel, leg: LimbModel, emg: object, kinematics: object,
               loads: object, *, window: tuple[float, float] | None = None,
               cutoff_hz: float | None = 6.0,
               dof_weights: Mapping[str, float] | None = None) -> CalibrationData:
    """:class:`CalibrationData` of a trial's files: the EMG (:class:`limb.io.storage.Storage`
    with the model's channels; linearly interpolated onto the kinematics' times), the
    kinematics and the foot loads (:func:`limb.trial.prepare_trial`, the full dynamic model
    low-passed at ``cutoff_hz``; limb's own inverse dynamics, compiled for a floating-base
    trial: :class:`online.dynamics.FloatingDynamicsKernel`), cut to ``window`` [s].

    Raises
    ------
    InputError : a window outside the data, or too few samples in it.
    UnknownNameError : an EMG channel the file lacks.
    """
    from limb.trial import floating_model, has_pelvis, prepare_trial
    from online.dynamics import FloatingDynamicsKernel
    from online.estimator import ForceEstimator

    floating = idyn = None
    if has_pelvis(kinematics):  # type: ignore[arg-type]  # compiled (as limb estimate)
        floating = floating_model(leg)
        idyn = FloatingDynamicsKernel(floating, leg)
    prep = prepare_trial(kinematics, loads, leg, dynamic=True,  # type: ignore[arg-type]
                         cutoff_hz=cutoff_hz, floating=floating, inverse_dynamics=idyn)
    est = ForceEstimator(leg)
    if prep.tau_full is not None:
        tau = est.run(prep.Q, tau_full=prep.tau_full).tau
        V = prep.V if prep.V is not None else np.zeros_like(prep.Q)
    else:
        tau = est.run(prep.Q, prep.force, prep.point, prep.moment, prep.V, prep.A).tau
        V = prep.V if prep.V is not None else np.zeros_like(prep.Q)
    from limb.emgmodel import envelopes_on

    st = emg
    cols = model.channel_columns(st.labels)  # type: ignore[attr-defined]
    E, _, raw = envelopes_on(st.time, st.data[:, cols], model.channels,  # type: ignore[attr-defined]
                             prep.time, getattr(st, "source", "") or "the EMG")
    if raw:
        raise InputError(f"EMG channel{'s' if len(raw) > 1 else ''} {', '.join(raw)} look "
                         "raw, not an envelope (sample-to-sample changes over "
                         "20 % of the range per 10 ms): rectify and low-pass the EMG first "
                         "(e.g. 6 Hz), then calibrate")
    keep = np.ones(prep.time.size, dtype=bool)
    if window is not None:
        a, b = window
        keep = (prep.time >= a - 1e-9) & (prep.time <= b + 1e-9)
        span = float(prep.time[keep][-1] - prep.time[keep][0]) if keep.sum() > 1 else 0.0
        if span < MIN_WINDOW_S - 1e-9:
            raise InputError(f"--window {a:g}:{b:g} holds {span:.3g} s of the kinematics "
                             f"({int(keep.sum())} samples; the trial runs {prep.time[0]:g}-"
                             f"{prep.time[-1]:g} s); give a window of at least "
                             f"{MIN_WINDOW_S:g} s (a gait cycle, stance and swing) inside it")
    check_calibration_emg(E[keep], model.channels, model.frozen_samples(
        1.0 / float(np.median(np.diff(prep.time)))))
    return prepare_calibration(model, leg, prep.time[keep], E[keep], prep.Q[keep], V[keep],
                               tau[keep], dof_weights)


def calibration_timing(data: CalibrationData, channel_of: Sequence[int]) -> EmgTiming | None:
    """:func:`limb.emgmodel.emg_timing` of a calibration window: its envelopes against its
    inverse-dynamics torques, on the window's own time grid (the samples dropped for a
    non-finite input leave gaps: a lead of ``k`` rows is ``k / rate_hz`` seconds)."""
    from limb.emgmodel import emg_timing

    if data.time.size == 0:
        return None
    grid = np.rint((data.time - data.time[0]) * data.rate_hz).astype(np.int64)
    env = np.full((int(grid[-1]) + 1, data.envelope.shape[1]), np.nan)
    env[grid] = data.envelope
    return emg_timing(data.rate_hz, env, grid, data.arms, data.torques, channel_of)


MIN_WINDOW_S = 1.0
"""The shortest calibration window [s]: about a gait cycle (a 0.2 s or a swing-only window fit
its 39 parameters to 0.6-5.9 N m and predicted the rest of walk36 at 28-33 N m)."""


def check_calibration_emg(E: FloatArray, channels: Sequence[str], frozen: int = 0) -> None:
    """Refuse a calibration window whose envelopes ``E`` (T, channels) carry no signal (every
    channel below :data:`limb.conventions.EMG_MIN_PEAK`: volts, or not normalised), have a
    channel negative in over :data:`limb.emgmodel.EMG_NEGATIVE_SHARE` of the samples (raw
    EMG, a sign flipped), saturate (a channel above 1 in more than twice
    :data:`limb.conventions.EMG_SATURATED_SHARE` of the samples: percent, too small an MVC) or
    hold one value for ``frozen`` samples or more (a flat, stuck or clipped channel): a model
    fitted to them would be useless."""
    from limb.conventions import EMG_MIN_PEAK, EMG_NEGATIVE_TOLERANCE, EMG_SATURATED_SHARE
    from limb.emgmodel import EMG_NEGATIVE_SHARE, identical_runs, silent_channels

    for j, c in enumerate(channels):
        x = E[:, j]
        f = x[np.isfinite(x)]
        neg = float(np.mean(f < -EMG_NEGATIVE_TOLERANCE)) if f.size else 0.0
        if neg > EMG_NEGATIVE_SHARE:  # (the estimate's rule: ux18 10 calibrated raw EMG)
            raise InputError(f"EMG channel {c} is negative in {100 * neg:.0f} % of the "
                             "calibration window: raw EMG, or a sign flipped? Envelopes are "
                             "rectified and low-passed (>= 0): rectify and low-pass the EMG "
                             "(e.g. 6 Hz), or check the file's sign")
        if f.size and np.mean(f > 1.0) > 2 * EMG_SATURATED_SHARE:
            raise InputError(
                f"EMG channel {c} is above 1 in {100 * np.mean(f > 1.0):.0f} % of the "
                f"calibration window (peak {f.max():.3g}): envelopes are normalised to [0, 1] "
                "by each channel's maximum (percent? divide by 100; too small an MVC?)")
        if frozen:
            hit = np.flatnonzero(identical_runs(x)[:, 0] >= frozen)
            if hit.size:
                raise InputError(
                    f"EMG channel {c} holds one value ({x[hit[0]]:.6g}) for {frozen} samples "
                    "or more in the calibration window: a flat, stuck or clipped channel "
                    "(or a dropout); fix the channel, leave it out (--channels), or pick "
                    "another window")

    silent, top = silent_channels(E, channels)
    if silent and len(silent) == len(channels):
        raise InputError(f"the EMG envelopes peak at {top:.3g} in the calibration window "
                         f"(every channel below {EMG_MIN_PEAK:g}): no signal, or not "
                         "normalised (volts?); normalise each channel by its maximum (e.g. "
                         "an MVC) to [0, 1]")
