"""The EMG-driven Hill model of any set of muscles: which EMG channel drives which muscle
lines, the per-muscle EMG gains, the shared activation dynamics, the musculotendon model and
its per-muscle parameters (the ``emg_model.json`` of ``limb emg calibrate``).

Activation
----------
Per sample ``n`` (rate ``fs``) and channel ``j`` with envelope ``E_j`` [EMG unit]::

    e_j[n] = clip(E_j[n] / E_max,j, 0, 1)                             (normalised, [0, 1])
    u_j[n] = alpha e_j[n - d] - beta1 u_j[n-1] - beta2 u_j[n-2]      (Qiu 2024 eq. 1)
    A_j[n] = (exp(A u_j) - 1) / (exp(A) - 1)                          (eq. 2, standard form)
    a_k[n] = min(g_k A_{j(k)}[n], 1)                                   (muscle k on channel j(k))

with the activation constants of :class:`limb.ankle.params.ActivationParams` (delay, poles,
shape factor ``A``; defined at ``reference_rate_hz`` and carried to ``fs``, as the 2024 paper's
ankle model does) shared by every muscle, one gain ``g_k`` per muscle line (a channel may
drive several lines: a vastus channel for vas_med and vas_int) and one EMG maximum ``E_max,j``
per channel (default 1: the envelopes are already normalised, as CEINMS's ``emgFilt.sto``;
the 2024 predictor's ``emg_max``). The start is at steady state (the samples before the record
equal its first one).

Musculotendon models (``hill``)
-------------------------------
``"thelen2003-rigid"`` (the default; files without the key)
    the Hill model of the limb's own muscle set, rigid tendon, at activation ``a_k``::

        F_k = a_k F_max,k(L_k, dL_k/dt)          (:func:`limb.thelen.thelen_max_force`)

    the force-length-velocity maximum of OpenSim's Thelen 2003 muscle (its passive force is
    left out, as OpenSim's static optimisation leaves it), with this model's optimal fibre
    length ``l_0`` and tendon slack length ``l_s`` (calibrated) and the muscle set's other
    constants (``F_iso``, pennation, ``v_max``, the curves' shapes). In the estimate this model
    *is* the solver's muscle model: the activations are the targets as they are.

``"qiu2024"`` (:meth:`EmgModel.from_ankle`: the 2024 paper's ankle model, Qiu et al. 2024)
    the paper's musculotendon unit (:mod:`limb.ankle.hill`, integrated by its kernels), with
    per-muscle ``F0`` [N], ``l_0``, ``l_s`` [m], ``phi_0`` [rad] stored here and the
    constants of :class:`limb.ankle.params.HillConstants` (``lambda``, ``v_0``, damping,
    pennation cap, ``tendon``)::

        l_0(t)  = l_0 (lambda (1 - a) + 1)                 activation-dependent optimum (eq. 7)
        sin phi = l_0 sin phi_0 / l^m                       constant-width pennation (eq. 19)
        elastic tendon (default): l^m integrated by RK4 from the damped equilibrium
            F0 f_T((L - l^m cos phi - l_s)/l_s) / cos phi - F0 f_P(l^m/l_0)
                = F0 (a f_A(l^m/l_0(t)) f_V(v) + beta v),   F = F0 f_T(e)
        rigid tendon: l^m = sqrt((L - l_s)^2 + h^2), F = (a f_A f_V + f_P) F0 cos phi

    its curves (eqs. 8, 9, 15, 17) and departures (damping, eq. 8 continued to its roots,
    static-equilibrium start) are :mod:`limb.ankle.hill`'s. The musculotendon lengths ``L``
    are the caller's: :meth:`EmgModel.forces` over a record with the 2024 predictor's own
    lengths (its :class:`~limb.ankle.geometry.AnkleGeometry`) gives the predictor's forces
    to rounding. In the estimate the lengths are the limb's own (its muscle paths), and since
    the solver's muscle model is the limb's Thelen 2003 one, a force ``F_k`` becomes the
    activation target ``t_k = clip(F_k / F_max,k(L_k, v_k), 0, 1)`` of that model at that
    sample (:func:`online.emg.force_activations`); the limb's own ``l_0``, ``l_s`` stay the
    solver's (this model's are its own MTU's). Whole trials only: the fibre states are
    integrated over the record before the solve (:meth:`online.session.Session.run`); per
    tick, use :class:`online.session.AnkleHill` with the ``fusion`` solver.

    Departures from :class:`~limb.ankle.predictor.AnklePredictor`: the lengths are given (the
    limb's paths in the estimate; on walk36 within 0.6 mm of the predictor's polynomials), so
    its angle clamping and angle flags are the caller's; an envelope below ``0`` is flagged
    below ``-EMG_NEGATIVE_TOLERANCE`` normalised (the predictor's default
    ``negative_tolerance``); gains other than 1 are allowed. In the estimate a force above the
    solver's muscle's maximum saturates its target at 1 (e.g. the paper's Table 3 on walk36:
    its tibialis anterior and soleus slack lengths exceed the walk's musculotendon lengths,
    zero force, and its medial gastrocnemius tendon is stretched far beyond its slack length).

The 2024 paper's four-muscle ankle model itself stays as it is (:mod:`limb.ankle`: the
predictor, its geometry and identification); ``qiu2024`` is its musculotendon model as one
configuration of this class, driving the limb's muscle lines of the same names.

In the estimate the activations become the EMG muscles' targets (:mod:`online.emg`): soft
(``hybrid``: ``c (a - a_emg)^2`` added with weight ``w``) or bounds (``assisted``: the
activation kept within ``band`` of the EMG's), CEINMS's hybrid and EMG-assisted ideas.

File (schema 2; schema 1 files, without ``hill``, ``emg_max``, ``F0_N``, ``phi0_rad``,
``hill_constants``, load as ``thelen2003-rigid`` with ``E_max = 1``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.ankle.params import ActivationParams, HillConstants
from limb.conventions import EMG_NEGATIVE_TOLERANCE
from limb.errors import InputError, UnknownNameError
from limb.muscleset import MuscleSet

if TYPE_CHECKING:  # pragma: no cover
    from limb.ankle.params import AnkleParams
    from limb.artefact import Artefact

__all__ = ["DEFAULT_CHANNELS", "EmgModel", "EmgTiming", "HILL_MODELS", "KIND",
           "calibration_notes", "emg_model_from_artefact", "emg_timing", "emg_timing_note",
           "envelopes_on", "identical_runs", "limb_identity", "load_emg_model"]

FloatArray = NDArray[np.float64]

KIND = "emg-model"
SCHEMA = 2

HILL_MODELS = ("thelen2003-rigid", "qiu2024")
"""The musculotendon models (module documentation)."""

DEFAULT_CHANNELS: dict[str, tuple[str, ...]] = {
    "soleus_r": ("soleus_r",),
    "med_gas_r": ("med_gas_r",),
    "lat_gas_r": ("lat_gas_r",),
    "tib_ant_r": ("tib_ant_r",),
    "semimem_r": ("semimem_r", "semiten_r"),
    "bifemlh_r": ("bifemlh_r", "bifemsh_r"),
    "vas_lat_r": ("vas_lat_r",),
    "vas_med_r": ("vas_med_r", "vas_int_r"),
    "rect_fem_r": ("rect_fem_r",),
}
"""Channel (an EMG column name) -> the muscle lines it drives: CEINMS-RT walk36's nine channels,
the medial hamstring channel driving semimembranosus and semitendinosus, the biceps femoris
channel both heads, the vastus medialis channel also the vastus intermedius (no surface EMG)."""


GAIN_RANGE = (0.01, 100.0)
"""The EMG gains an EMG model may hold [-] (the calibration's box is [0.1, 10])."""
L0_SCALE_RANGE = (0.5, 2.0)
LS_SCALE_RANGE = (0.5, 1.5)
"""The driven muscles' optimal fibre and tendon slack lengths an EMG model may hold, as
multiples of the limb model's (the calibration's box is 0.85-1.15 and 0.95-1.05): beyond them
the model was made for another limb model, or its lengths are in another unit (checked where
it meets the limb model, :meth:`EmgModel.muscle_set`)."""


def _floats(v: ArrayLike) -> tuple[float, ...]:
    return tuple(float(x) for x in np.asarray(v, dtype=float).reshape(-1))


def silent_channels(envelopes: ArrayLike, channels: Sequence[str]) -> tuple[list[str], float]:
    """The channels of ``envelopes`` (T, channels) [-] whose finite peak stays below
    :data:`limb.conventions.EMG_MIN_PEAK` (no signal: a detached electrode, or envelopes not
    normalised, e.g. in volts), and the largest peak of all channels (NaN: none finite)."""
    from limb.conventions import EMG_MIN_PEAK

    E = np.asarray(envelopes, dtype=float)
    fin = np.where(np.isfinite(E), np.abs(E), -np.inf)
    peaks = fin.max(axis=0) if E.shape[0] else np.full(E.shape[1], -np.inf)
    silent = [c for c, pk in zip(channels, peaks, strict=True) if np.isfinite(pk)
              and pk < EMG_MIN_PEAK]
    top = float(peaks.max()) if peaks.size and np.isfinite(peaks.max()) else math.nan
    return silent, top


def identical_runs(envelope: ArrayLike) -> NDArray[np.int64]:
    """The length [samples] of the run of identical finite values each sample of
    ``envelope`` (T, channels) ends (1 for a value unlike the one before it, 0 for a non-finite
    one: NaN breaks a run)."""
    e = np.asarray(envelope, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    fin = np.isfinite(e)
    same = np.zeros_like(fin)
    same[1:] = fin[1:] & fin[:-1] & (e[1:] == e[:-1])
    idx = np.arange(e.shape[0])[:, None]
    start = np.maximum.accumulate(np.where(same, 0, idx), axis=0)  # where each run began
    return np.where(fin, idx - start + 1, 0).astype(np.int64)


def limb_identity(leg: Any) -> dict[str, str]:
    """What an EMG model records of the limb model it was calibrated on (and
    :func:`calibration_notes` compares): its folder, URDF and muscle-set hashes."""
    return {"folder": str(leg.description.folder), "urdf_sha256": leg.urdf_sha256,
            "muscle_set_sha256": leg.muscle_set_sha256}


EMG_SCALE_RATIO = 3.0
"""A channel whose 95th percentile differs from the calibration window's by more than this
factor (either way) is warned about: another normalisation (gain, MVC, unit) or another task."""


@dataclass(frozen=True)
class EmgTiming:
    """How well the EMG envelopes explain the joint torques at each lead (:func:`emg_timing`).

    Attributes
    ----------
    leads : (L,) the leads tried [s] (positive: the envelope at ``t - lead`` explains the
        torque at ``t``).
    r2 : (L,) the share of the torques' variance explained at each lead [-].
    best : the lead of the largest ``r2`` [s].
    best_in_range : the lead of the largest ``r2`` inside
        :data:`~limb.conventions.EMG_LEAD_RANGE_S` [s].
    """

    leads: FloatArray
    r2: FloatArray
    best: float
    best_in_range: float

    def r2_at(self, lead: float) -> float:
        """``r2`` at the tried lead nearest ``lead``."""
        return float(self.r2[int(np.argmin(np.abs(self.leads - lead)))])


def emg_timing(rate_hz: float, envelope: ArrayLike, rows: ArrayLike, arms: ArrayLike,
               torques: ArrayLike, channel_of: Sequence[int]) -> EmgTiming | None:
    """The lead at which the envelopes best explain the joint torques.

    At each lead ``L`` (every sample within :data:`~limb.conventions.EMG_TIMING_SEARCH_S`)
    the torques at the sample ``rows`` are fitted as non-negative muscle scales ``a_k``
    (non-negative least squares) times moment arm times envelope ``L`` earlier::

        tau_j(t) ~= sum_k a_k r_kj(t) e_c(k)(t - L)

    and ``r2(L) = 1 - |residual|^2 / |tau - mean|^2`` over the coordinates. The lead of the
    best fit is the EMG's timing against the kinematics and loads: physiologically 0 to
    0.25 s (:data:`~limb.conventions.EMG_LEAD_RANGE_S`). ``rows`` index ``envelope`` on its
    own uniform time base (a row ``k`` samples earlier is ``k / rate_hz`` earlier).

    Parameters
    ----------
    rate_hz : the envelopes' rate (the rows' time base) [Hz].
    envelope : (T, channels) the normalised envelopes.
    rows : (R,) the samples fitted (indices into ``envelope``).
    arms : (R, k, J) the driven muscles' moment arms about J coordinates at those rows [m].
    torques : (R, J) the generalized muscle forces there [N m].
    channel_of : (k,) each muscle's channel.

    Returns
    -------
    :class:`EmgTiming`, or ``None`` when too few finite rows (under 50) leave nothing to fit.
    """
    from scipy.optimize import nnls

    from limb.conventions import EMG_LEAD_RANGE_S, EMG_TIMING_SEARCH_S

    E = np.asarray(envelope, dtype=float)
    R = np.asarray(rows, dtype=np.int64)
    A = np.asarray(arms, dtype=float)
    tau = np.asarray(torques, dtype=float)
    ch = np.asarray(channel_of, dtype=np.int64)
    T = E.shape[0]
    K = int(round(EMG_TIMING_SEARCH_S * rate_hz))
    ks = np.arange(-K, K + 1)
    leads = ks / rate_hz
    r2 = np.full(ks.size, np.nan)
    for i, k in enumerate(ks):
        src = R - k
        ok = (src >= 0) & (src < T)
        if ok.sum() < 50:
            continue
        e = E[src[ok]][:, ch]  # (r, k)
        X = (A[ok] * e[:, :, None]).transpose(0, 2, 1).reshape(-1, ch.size)
        y = tau[ok].reshape(-1)
        fin = np.isfinite(X).all(axis=1) & np.isfinite(y)
        if fin.sum() < 50:
            continue
        ss = float(np.sum((y[fin] - y[fin].mean()) ** 2))
        if ss <= 0.0:
            continue
        _, res = nnls(X[fin], y[fin])
        r2[i] = 1.0 - res * res / ss
    if not np.isfinite(r2).any():
        return None
    inside = (leads >= EMG_LEAD_RANGE_S[0] - 1e-9) & (leads <= EMG_LEAD_RANGE_S[1] + 1e-9)
    rr = np.where(np.isfinite(r2), r2, -np.inf)
    best = float(leads[int(np.argmax(rr))])
    rin = np.where(inside, rr, -np.inf)
    best_in = float(leads[int(np.argmax(rin))]) if np.isfinite(rin).any() else math.nan
    return EmgTiming(leads, r2, best, best_in)


EMG_TIMING_MIN_R2 = 0.3
"""The share of the torques' variance the envelopes must explain at their best lead for
:func:`emg_timing_note` to judge their timing."""
EMG_TIMING_MIN_GAIN = 0.1
"""How much more of it the best lead must explain than the best physiological one for
:func:`emg_timing_note` to warn (the bundled walk36 shifted by 0.2 s: 0.83 against 0.67)."""


def emg_timing_note(timing: EmgTiming | None, source: str = "the EMG") -> str | None:
    """A warning when the envelopes explain the joint torques clearly better at a lead
    outside :data:`~limb.conventions.EMG_LEAD_RANGE_S` (:func:`emg_timing`): the EMG is
    likely out of sync with the kinematics and loads. ``None`` otherwise."""
    from limb.conventions import EMG_LEAD_RANGE_S

    if timing is None:
        return None
    lo, hi = EMG_LEAD_RANGE_S
    if lo - 1e-9 <= timing.best <= hi + 1e-9:
        return None
    rb = timing.r2_at(timing.best)
    ri = timing.r2_at(timing.best_in_range) if math.isfinite(timing.best_in_range) else -1.0
    if rb < EMG_TIMING_MIN_R2 or rb - ri < EMG_TIMING_MIN_GAIN:
        return None
    mid = 0.5 * (lo + hi)
    shift = timing.best - mid
    return (f"warning: {source} looks out of sync with the kinematics and loads: its "
            f"envelopes explain the joint torques best when they "
            f"{'lead' if timing.best > 0 else 'lag'} them by {abs(timing.best):.2f} s "
            f"(R^2 {rb:.2f}; {max(ri, 0.0):.2f} at most with the physiological lead of "
            f"{lo:g} to {hi:g} s); check the synchronisation (a trigger offset, "
            f"another start time; shifting the EMG's time by about {shift:+.2f} s would "
            "bring it in range)")


def calibration_notes(model: EmgModel, leg_identity: Mapping[str, str], E: ArrayLike
                      ) -> list[str]:
    """Warnings for an EMG model used on another limb model than its calibration's (its
    ``info["limb_model"]`` hashes against ``leg_identity``'s ``urdf_sha256`` and
    ``muscle_set_sha256``) or on envelopes ``E`` (T, channels) scaled otherwise than its
    calibration window's (each channel's 95th percentile against ``info["emg_p95"]``, by more
    than :data:`EMG_SCALE_RATIO`). Models written before these were recorded: none."""
    notes: list[str] = []
    info = model.info or {}
    lm = info.get("limb_model")
    if isinstance(lm, Mapping) and any(lm.get(k) != leg_identity.get(k)
                                       for k in ("urdf_sha256", "muscle_set_sha256")):
        notes.append(f"warning: the EMG model was calibrated on another limb model "
                     f"({lm.get('folder', '?')}) than this estimate's "
                     f"({leg_identity.get('folder', '?')}): its gains and lengths are that "
                     "model's; calibrate it on this one (limb emg calibrate --model ...)")
    p95 = info.get("emg_p95")
    if isinstance(p95, Mapping):
        X = np.asarray(E, dtype=float)
        off = []
        for j, c in enumerate(model.channels):
            ref = p95.get(c)
            x = X[:, j][np.isfinite(X[:, j])] / model.emg_max[j]
            if not ref or not x.size:
                continue
            r = float(np.percentile(x, 95)) / float(ref)
            if not (1.0 / EMG_SCALE_RATIO <= r <= EMG_SCALE_RATIO):
                off.append(f"{c} x{r:.3g}")
        if off:
            notes.append(f"warning: EMG channel{'s' if len(off) > 1 else ''} {', '.join(off)} "
                         "against the calibration window (95th percentiles): another "
                         "normalisation (gain, MVC, unit: mV for V?) or another task; the "
                         "model's gains assume the calibration's scale")
    return notes


EMG_RAW_CHANGE = 0.2
"""An envelope channel whose median sample-to-sample change exceeds this share of its range
(5th-95th percentile) per 10 ms (``x fs / 100 Hz``) is raw EMG, not an envelope: walk36's
low-passed envelopes change 0.8-2.6 % per 10 ms, rectified unfiltered EMG at 1 kHz 41-170 %."""


EMG_NEGATIVE_SHARE = 0.25
"""An EMG channel negative (below ``-EMG_NEGATIVE_TOLERANCE``) in over this share of its
samples is raw or sign-flipped, not an envelope: warned about and flagged in an estimate
(:func:`envelopes_on`), refused in a calibration window
(:func:`offline_tables.emg_calibration.check_calibration_emg`)."""


def envelopes_on(emg_time: ArrayLike, emg_data: ArrayLike, channels: Sequence[str],
                 time: ArrayLike, source: str = "the EMG"
                 ) -> tuple[FloatArray, list[str], list[str]]:
    """The envelopes ``emg_data`` (N, channels) at ``emg_time`` (N,) [s] interpolated
    linearly onto ``time`` (T,) [s] (NaN outside the EMG), after checking the EMG's time
    base, and the warnings its values earn.

    Raises
    ------
    InputError : the EMG sampled below :data:`~limb.conventions.MIN_EMG_RATE_HZ` (its time in
        milliseconds or frame numbers), or no overlap at all between the EMG and ``time``.

    The warnings (one line each, ``"warning: ..."``): less than half of ``time`` covered; a
    channel above 1 in more than :data:`~limb.conventions.EMG_SATURATED_SHARE` of its samples
    (percent, or too small an MVC); a channel mostly negative (raw, unrectified EMG); a
    channel holding one value for :data:`~limb.conventions.EMG_FROZEN_S` or longer (a frozen
    stream, a dropout to zeros, clipping). The samples these reach are flagged by the
    estimate (:meth:`EmgModel.flagged_activations`). The third value: the channels that look
    raw (:data:`EMG_RAW_CHANGE`: rectify and low-pass them first), warned about too; a trial
    flags every sample for them."""
    from limb.conventions import (
        EMG_FROZEN_S,
        EMG_NEGATIVE_TOLERANCE,
        EMG_SATURATED_SHARE,
        MIN_EMG_RATE_HZ,
    )

    te = np.asarray(emg_time, dtype=float)
    D = np.asarray(emg_data, dtype=float)
    t = np.asarray(time, dtype=float)
    h = float(np.median(np.diff(te))) if te.size > 1 else 0.0
    fs = 1.0 / h if h > 0 else 0.0
    if te.size > 1:
        if h > 0 and fs < MIN_EMG_RATE_HZ:
            raise InputError(
                f"{source} is sampled every {h:.6g} s ({fs:.3g} Hz): envelopes come at "
                f"{MIN_EMG_RATE_HZ:g} Hz or more; its time column is probably in milliseconds "
                "or frame numbers: give it in seconds")
    if t.size and te.size:
        cover = (t >= te[0] - 1e-9) & (t <= te[-1] + 1e-9)
        if not cover.any():
            raise InputError(
                f"{source} ({te[0]:.6g}-{te[-1]:.6g} s) and the kinematics ({t[0]:.6g}-"
                f"{t[-1]:.6g} s) do not overlap: give both on one clock (shift the EMG's "
                "time, or cut both to the same trial)")
    else:
        cover = np.zeros(t.shape, dtype=bool)
    E = np.column_stack([np.interp(t, te, D[:, j], left=np.nan, right=np.nan)
                         for j in range(D.shape[1])]) if D.shape[1] else np.zeros((t.size, 0))
    notes: list[str] = []
    if t.size and cover.mean() < 0.5:
        notes.append(f"warning: {source} ({te[0]:.6g}-{te[-1]:.6g} s) covers "
                     f"{100 * cover.mean():.0f} % of the kinematics ({t[0]:.6g}-{t[-1]:.6g} s): "
                     "the other samples have no EMG (flagged emg); check the two files' clocks")
    sat, neg, frozen, raw = [], [], [], []
    n_fz = EmgModel.frozen_samples(fs)
    longest = identical_runs(D).max(axis=0) if D.size else np.zeros(D.shape[1], np.int64)
    for j, c in enumerate(channels):
        x = D[:, j]
        f = x[np.isfinite(x)]
        if not f.size:
            continue
        if np.mean(f > 1.0) > EMG_SATURATED_SHARE:
            sat.append(f"{c} ({100 * np.mean(f > 1.0):.0f} %, peak {f.max():.3g})")
        if np.mean(f < -EMG_NEGATIVE_TOLERANCE) > EMG_NEGATIVE_SHARE:
            neg.append(c)
        if longest[j] >= n_fz:
            frozen.append(f"{c} ({longest[j]} samples)")
        span = float(np.percentile(f, 95) - np.percentile(f, 5))
        if f.size > 10 and span > 0 and fs > 0:
            change = float(np.median(np.abs(np.diff(f)))) / span * fs / 100.0
            if change > EMG_RAW_CHANGE:
                raw.append(c)
    if sat:
        notes.append(f"warning: EMG channel{'s' if len(sat) > 1 else ''} {', '.join(sat)} "
                     f"above 1 in over {100 * EMG_SATURATED_SHARE:g} % of the samples: the "
                     "envelopes are normalised to [0, 1] by each channel's maximum (percent? "
                     "divide by 100; too small an MVC?); those samples are flagged emg")
    if neg:
        notes.append(f"warning: EMG channel{'s' if len(neg) > 1 else ''} {', '.join(neg)} "
                     "mostly negative: raw EMG? envelopes are rectified and low-passed "
                     "(>= 0); those samples are flagged emg")
    if frozen:
        notes.append(f"warning: EMG channel{'s' if len(frozen) > 1 else ''} "
                     f"{', '.join(frozen)} hold{'' if len(frozen) > 1 else 's'} one value for "
                     f"{EMG_FROZEN_S:g} s or longer: a frozen stream, a dropout written as "
                     "zeros, a stuck or clipped channel; those samples are flagged emg")
    if raw:
        notes.append(f"warning: EMG channel{'s' if len(raw) > 1 else ''} {', '.join(raw)} "
                     f"look{'' if len(raw) > 1 else 's'} raw, not an envelope (from one sample "
                     f"to the next {'they change' if len(raw) > 1 else 'it changes'} by over "
                     f"{100 * EMG_RAW_CHANGE:g} % of the range per 10 ms): rectify and "
                     "low-pass the EMG first (e.g. 6 Hz); every sample is flagged emg")
    return E, notes, raw


@dataclass(frozen=True)
class EmgModel:
    """An EMG-driven Hill model of some muscles, in one of two musculotendon configurations
    (module documentation: the equations and departures of each).

    ``hill="thelen2003-rigid"`` (default): ``F_k = a_k F_max,k(L, dL/dt)``, OpenSim's Thelen
    2003 force-length-velocity maximum, rigid tendon, with this model's ``l_0``, ``l_s`` and
    the limb's muscle set's other constants; its activations are the solver's targets as they
    are. ``hill="qiu2024"`` (:meth:`from_ankle`): the 2024 paper's musculotendon unit
    (activation-dependent optimal length, pennation, elastic or rigid tendon per
    ``hill_constants``) with this model's ``F0``, ``l_0``, ``l_s``, ``phi_0``, integrated over
    a record by :mod:`limb.ankle.hill`'s kernels; in the estimate its forces become activation
    targets of the solver's muscle model (whole trials; not per tick).

    Attributes
    ----------
    channels : the EMG channels (column names), in the order of an envelope vector.
    muscles : the driven muscle lines (names of the limb's muscle set).
    channel_of : (k,) each muscle's channel index into ``channels``.
    gains : (k,) the EMG gains ``g_k`` [-] (> 0).
    activation : the shared activation constants (delay [s], filter, shape factor).
    optimal_fiber_length, tendon_slack_length : (k,) ``l_0``, ``l_s`` [m] of the driven
        muscles (the muscle set's, calibrated, or the 2024 paper's).
    info : free description (calibration window, scores, bounds, source).
    hill : the musculotendon model, one of :data:`HILL_MODELS`.
    max_isometric_force : (k,) ``F0`` [N] (``qiu2024`` only; strength included).
    pennation_at_optimal : (k,) ``phi_0`` [rad] in [0, pi/2) (``qiu2024`` only).
    hill_constants : the 2024 model's fixed constants (``qiu2024`` only; default
        :class:`~limb.ankle.params.HillConstants`, elastic tendon).
    emg_max : (channels,) the envelope value that normalises to 1, per channel [EMG unit]
        (default all 1).

    Raises
    ------
    InputError : entries that disagree in number, non-positive gains, lengths, forces or EMG
        maxima, pennation outside [0, pi/2), an unknown ``hill``, ``qiu2024`` parameters
        given to ``thelen2003-rigid`` (one line each, naming the fix).
    """

    channels: tuple[str, ...]
    muscles: tuple[str, ...]
    channel_of: tuple[int, ...]
    gains: tuple[float, ...]
    activation: ActivationParams
    optimal_fiber_length: tuple[float, ...]
    tendon_slack_length: tuple[float, ...]
    info: Mapping[str, Any] | None = None
    hill: str = "thelen2003-rigid"
    max_isometric_force: tuple[float, ...] = ()
    pennation_at_optimal: tuple[float, ...] = ()
    hill_constants: HillConstants | None = None
    emg_max: tuple[float, ...] = field(default=())

    def __post_init__(self) -> None:
        k = len(self.muscles)
        if self.hill not in HILL_MODELS:
            raise InputError(f"EMG model: hill {self.hill!r} is unknown; choose "
                             f"{', '.join(HILL_MODELS)}")
        qiu = self.hill == "qiu2024"
        lists: list[tuple[str, tuple[Any, ...]]] = [
            ("channel_of", self.channel_of), ("gains", self.gains),
            ("optimal_fiber_length", self.optimal_fiber_length),
            ("tendon_slack_length", self.tendon_slack_length)]
        if qiu:
            lists += [("max_isometric_force", self.max_isometric_force),
                      ("pennation_at_optimal", self.pennation_at_optimal)]
        elif self.max_isometric_force or self.pennation_at_optimal or self.hill_constants:
            raise InputError("EMG model: max_isometric_force, pennation_at_optimal and "
                             "hill_constants are the qiu2024 model's; thelen2003-rigid takes "
                             "them from the limb's muscle set (drop them, or set "
                             "hill='qiu2024')")
        for name, v in lists:
            if len(v) != k:
                raise InputError(f"EMG model: {name} has {len(v)} entries, the muscles {k}; "
                                 "give one per driven muscle")
        if any(not (0 <= j < len(self.channels)) for j in self.channel_of):
            raise InputError(f"EMG model: channel indices {self.channel_of} must lie in "
                             f"[0, {len(self.channels)})")
        for what, names in (("muscle", self.muscles), ("channel", self.channels)):
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise InputError(f"EMG model: {what} {', '.join(dup)} listed more than once "
                                 "(one line per muscle; one channel may drive several "
                                 "muscles): drop the repeat")
        for name, g in zip(self.muscles, self.gains, strict=False):
            if not (GAIN_RANGE[0] <= g <= GAIN_RANGE[1]):
                raise InputError(f"EMG model: {name}'s gain {g!r} is outside "
                                 f"[{GAIN_RANGE[0]:g}, {GAIN_RANGE[1]:g}] (an activation is "
                                 "the gain times the channel's; calibration keeps it in "
                                 "[0.1, 10]): recalibrate (limb emg calibrate)")
        positive = [("optimal_fiber_length", self.optimal_fiber_length, "lengths [m]"),
                    ("tendon_slack_length", self.tendon_slack_length, "lengths [m]")]
        if qiu:
            positive.append(("max_isometric_force", self.max_isometric_force, "forces [N]"))
        for name, vals, what in positive:
            if any(not (v > 0 and np.isfinite(v)) for v in vals):
                raise InputError(f"EMG model: {name} {vals} must be positive {what}")
        if any(not (0.0 <= p < math.pi / 2) for p in self.pennation_at_optimal):
            raise InputError(f"EMG model: pennation_at_optimal {self.pennation_at_optimal} must "
                             "lie in [0, pi/2) rad")
        if qiu and self.hill_constants is None:
            object.__setattr__(self, "hill_constants", HillConstants())
        if not self.emg_max:
            object.__setattr__(self, "emg_max", (1.0,) * len(self.channels))
        if len(self.emg_max) != len(self.channels):
            raise InputError(f"EMG model: emg_max has {len(self.emg_max)} entries, the "
                             f"channels {len(self.channels)}; give one per channel")
        if any(not (v > 0 and np.isfinite(v)) for v in self.emg_max):
            raise InputError(f"EMG model: emg_max {self.emg_max} must be positive numbers "
                             "[EMG unit]")

    @classmethod
    def default(cls, muscle_set: MuscleSet, channels: Sequence[str],
                mapping: Mapping[str, Sequence[str]] | None = None) -> EmgModel:
        """The uncalibrated model of ``channels`` (gains 1, CEINMS's default activation
        constants, the muscle set's lengths, ``thelen2003-rigid``), each channel driving the
        lines of ``mapping`` (:data:`DEFAULT_CHANNELS`; a channel absent from it drives the
        muscle of its name).

        Raises
        ------
        UnknownNameError : a driven muscle that the muscle set lacks.
        """
        mp = DEFAULT_CHANNELS if mapping is None else mapping
        muscles: list[str] = []
        ch_of: list[int] = []
        for j, ch in enumerate(channels):
            for mus in mp.get(ch, (ch,)):
                muscle_set.index(mus)  # raises UnknownNameError
                muscles.append(mus)
                ch_of.append(j)
        ms = [muscle_set.muscles[muscle_set.index(n)] for n in muscles]
        return cls(tuple(channels), tuple(muscles), tuple(ch_of), (1.0,) * len(muscles),
                   ActivationParams.from_poles(-0.5, -0.5, delay=0.04, shape_factor=-1.5),
                   tuple(m.optimal_fiber_length for m in ms),
                   tuple(m.tendon_slack_length for m in ms))

    @classmethod
    def from_ankle(cls, params: AnkleParams, channels: Sequence[str] | None = None,
                   emg_max: float | Sequence[float] = 1.0,
                   muscle_set: MuscleSet | None = None) -> EmgModel:
        """The 2024 paper's ankle model (:mod:`limb.ankle`) as a ``qiu2024`` model: each
        muscle of ``params`` (TA, soleus, GM, GL: ``tib_ant_r``, ``soleus_r``, ``med_gas_r``,
        ``lat_gas_r``, the limb's muscle lines of the same names) driven with gain 1 by its
        channel, with the set's activation constants, ``F0`` (times its strength), ``l_0``,
        ``l_s``, ``phi_0`` and Hill constants: :meth:`forces` is then
        :class:`~limb.ankle.predictor.AnklePredictor`'s force for the same lengths.

        Parameters
        ----------
        params : the parameter set (e.g. ``limb.ankle.params.named_set("table3")``).
        channels : the EMG column of each muscle of ``params``, in its order (default: the
            muscle names, as CEINMS's ``emgFilt.sto``); muscles may share one.
        emg_max : the predictor's ``emg_max``: scalar or one per muscle of ``params`` (equal
            for muscles sharing a channel) [EMG unit].
        muscle_set : the limb's muscle set, to check the names against (optional).

        Raises
        ------
        InputError : a channel or maximum per muscle that disagrees in number, or differing
            maxima on one channel.
        UnknownNameError : a muscle the muscle set lacks.
        """
        names = tuple(params.muscle_names)
        chs = tuple(names if channels is None else (str(c) for c in channels))
        if len(chs) != len(names):
            raise InputError(f"from_ankle: {len(chs)} channels for the {len(names)} muscles "
                             f"{', '.join(names)}; give one EMG column per muscle")
        em = np.broadcast_to(np.asarray(emg_max, dtype=float), (len(names),)) \
            if np.ndim(emg_max) == 0 else np.asarray(emg_max, dtype=float)
        if em.shape != (len(names),):
            raise InputError(f"from_ankle: emg_max has {em.size} values for the {len(names)} "
                             f"muscles {', '.join(names)}; give one, or one per muscle")
        if muscle_set is not None:
            for n in names:
                muscle_set.index(n)  # raises UnknownNameError
        uniq: list[str] = []
        ch_of: list[int] = []
        ch_max: list[float] = []
        for c, e in zip(chs, em, strict=True):
            if c not in uniq:
                uniq.append(c)
                ch_max.append(float(e))
            j = uniq.index(c)
            if ch_max[j] != float(e):
                raise InputError(f"from_ankle: channel {c!r} has emg_max {ch_max[j]:g} and "
                                 f"{float(e):g}; muscles sharing a channel share its maximum")
            ch_of.append(j)
        mat = params.matrix()
        return cls(tuple(uniq), names, tuple(ch_of), (1.0,) * len(names), params.activation,
                   _floats(mat[:, 1]), _floats(mat[:, 2]),
                   {"source": f"limb.ankle parameter set '{params.name}' (Qiu et al. 2024)"},
                   hill="qiu2024", max_isometric_force=_floats(mat[:, 0]),
                   pennation_at_optimal=_floats(mat[:, 3]), hill_constants=params.hill,
                   emg_max=tuple(ch_max))

    def with_parameters(self, gains: ArrayLike, activation: ActivationParams,
                        l0: ArrayLike, ls: ArrayLike, info: Mapping[str, Any] | None = None
                        ) -> EmgModel:
        """A copy with new gains, activation constants and lengths."""
        return replace(self, gains=_floats(gains), activation=activation,
                       optimal_fiber_length=_floats(l0), tendon_slack_length=_floats(ls),
                       info=dict(info or {}))

    @property
    def per_tick(self) -> bool:
        """Whether the compiled tick can run this model sample by sample (its activations are
        the targets: ``thelen2003-rigid``); ``qiu2024`` runs over whole trials."""
        return self.hill == "thelen2003-rigid"

    def muscle_set(self, base: MuscleSet) -> MuscleSet:
        """The solver's muscle set: ``base`` with the driven muscles' optimal fibre and tendon
        slack lengths replaced by this model's (``thelen2003-rigid``: the
        force-length-velocity limit then uses them); ``base`` itself for ``qiu2024`` (its
        lengths are its own musculotendon unit's, not the solver's Thelen muscles')."""
        if self.hill != "thelen2003-rigid":
            return base
        ms = list(base.muscles)
        for name, l0, ls in zip(self.muscles, self.optimal_fiber_length,
                                self.tendon_slack_length, strict=True):
            i = base.index(name)
            for what, v, ref, (lo, hi) in (
                    ("optimal fibre length", l0, ms[i].optimal_fiber_length, L0_SCALE_RANGE),
                    ("tendon slack length", ls, ms[i].tendon_slack_length, LS_SCALE_RANGE)):
                if not (lo * ref <= v <= hi * ref):
                    raise InputError(
                        f"EMG model: {name}'s {what} {v:.4g} m is outside [{lo * ref:.4g}, "
                        f"{hi * ref:.4g}] m ({lo:g}-{hi:g} x the limb model's {ref:.4g} m): an "
                        "EMG model of another limb model, or lengths in another unit; "
                        "calibrate it on this model (limb emg calibrate --model ...)")
            ms[i] = replace(ms[i], optimal_fiber_length=l0, tendon_slack_length=ls)
        return replace(base, muscles=tuple(ms))

    def channel_columns(self, labels: Sequence[str]) -> list[int]:
        """The column of each channel among ``labels`` (an EMG file's).

        Raises
        ------
        UnknownNameError : a channel the file lacks.
        """
        out = []
        for ch in self.channels:
            if ch not in labels:
                missing = [c for c in self.channels if c not in labels]
                has = ", ".join(labels[:12]) + (f", ... ({len(labels)} columns)"
                                                 if len(labels) > 12 else "")
                raise UnknownNameError(
                    "EMG channel", ch, tuple(labels),
                    f"the EMG file has no channel {', '.join(map(repr, missing))} of the EMG "
                    f"model (its channels: {', '.join(self.channels)}; the file's: "
                    f"{has or 'none'}); label the file's columns with the "
                    "model's channel names, or calibrate a model on the file's channels "
                    "(limb emg calibrate)")
            out.append(list(labels).index(ch))
        return out

    def sanitise(self, envelope: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """The substitutions of the streaming tick (:func:`online.emg.emg_step`) over a
        record: NaN -> the channel's last valid value (0 before any), then divided by
        ``emg_max``, above 1 -> 1, below 0 -> 0. Returns the normalised copy (T, channels)
        and the rows (T,) where a value was substituted (NaN, above 1 or below
        ``-EMG_NEGATIVE_TOLERANCE`` once normalised; to be flagged ``FLAG_EMG``)."""
        e = np.array(envelope, dtype=float)
        if e.ndim != 2 or e.shape[1] != len(self.channels):
            raise InputError(f"EMG envelope of shape {e.shape}; expected (T, "
                             f"{len(self.channels)}) for channels {', '.join(self.channels)}")
        from limb.ankle.predictor import hold_last_valid

        rows = hold_last_valid(e, np.zeros(e.shape[1]))
        if any(v != 1.0 for v in self.emg_max):
            e /= np.asarray(self.emg_max)[None, :]
        rows |= np.any((e > 1.0) | (e < -EMG_NEGATIVE_TOLERANCE), axis=1)
        np.clip(e, 0.0, 1.0, out=e)
        return e, rows

    def activations(self, envelope: ArrayLike, rate_hz: float) -> FloatArray:
        """The driven muscles' activations (T, k) [-] from the channels' envelopes
        (T, channels) at ``rate_hz`` [Hz] (steady-state start; module documentation), after
        :meth:`sanitise`."""
        return self.flagged_activations(envelope, rate_hz)[0]

    @staticmethod
    def frozen_samples(rate_hz: float) -> int:
        """The run of identical envelope values [samples] that is not a live signal at
        ``rate_hz`` [Hz]: :data:`~limb.conventions.EMG_FROZEN_S`, at least 5 samples."""
        from limb.conventions import EMG_FROZEN_S

        return max(5, int(math.ceil(EMG_FROZEN_S * rate_hz - 1e-9)))

    def dead_rows(self, envelope: ArrayLike, rate_hz: float) -> NDArray[np.bool_]:
        """The rows (T,) of ``envelope`` (T, channels) that are not a live signal, as the
        streaming tick (:func:`online.emg.emg_step`) tells them: a channel in its
        :meth:`frozen_samples`-th (or later) sample of identical finite values (NaN breaks a
        run), or every channel's running peak ``|e / E_max|`` still below
        :data:`~limb.conventions.EMG_MIN_PEAK`."""
        from limb.conventions import EMG_MIN_PEAK

        e = np.asarray(envelope, dtype=float)
        T = e.shape[0]
        rows = np.zeros(T, dtype=bool)
        if T == 0:
            return rows
        fin = np.isfinite(e)
        rows |= np.any(identical_runs(e) >= self.frozen_samples(rate_hz), axis=1)
        mx = np.asarray(self.emg_max, dtype=float)[None, :]
        mag = np.where(fin, np.abs(e / mx), 0.0)
        rows |= np.all(np.maximum.accumulate(mag, axis=0) < EMG_MIN_PEAK, axis=1)
        return rows

    def flagged_activations(self, envelope: ArrayLike, rate_hz: float
                            ) -> tuple[FloatArray, NDArray[np.bool_]]:
        """:meth:`activations` and the rows (T,) whose activations a substituted envelope
        (:meth:`sanitise`) or one that is not a live signal (:meth:`dead_rows`) reaches: its
        own row and the :meth:`~limb.ankle.params.ActivationParams.flag_span` rows after it
        (the delay and the activation dynamics' settling), to be flagged ``FLAG_EMG``, as the
        streaming tick flags them."""
        from limb.ankle.hill import muscle_activation
        from limb.ankle.predictor import neural_activation

        e, sub = self.sanitise(envelope)
        sub = sub | self.dead_rows(envelope, rate_hz)
        rows = sub.copy()
        span = self.activation.flag_span(rate_hz)
        for r in np.flatnonzero(sub):
            rows[r:r + span + 1] = True
        u = neural_activation(e, rate_hz, self._as_ankle_params())
        A = np.clip(muscle_activation(u, self.activation.shape_factor), 0.0, 1.0)
        g = np.asarray(self.gains, dtype=float)
        return np.minimum(A[:, list(self.channel_of)] * g, 1.0), rows

    def _as_ankle_params(self) -> Any:
        from limb.ankle.params import TABLE1

        return replace(TABLE1, activation=self.activation)

    def forces(self, envelope: ArrayLike, lengths: ArrayLike, rate_hz: float, *,
               speeds: ArrayLike | None = None, muscle_set: MuscleSet | None = None
               ) -> FloatArray:
        """The driven muscles' forces (T, k) [N] over a record (module documentation).

        Parameters
        ----------
        envelope : (T, channels) the channels' envelopes [EMG unit] (:meth:`activations`).
        lengths : (T, k) the driven muscles' musculotendon lengths [m] (finite).
        rate_hz : the sample rate [Hz].
        speeds : (T, k) their lengthening speeds ``dL/dt`` [m/s] (``thelen2003-rigid``;
            default 0: the force-length limit alone). ``qiu2024`` differentiates or
            integrates ``lengths`` itself and does not read them.
        muscle_set : the limb's muscle set (``thelen2003-rigid``: the curves' constants and
            ``F_iso``; this model's ``l_0``, ``l_s`` replace its own).

        Returns
        -------
        (T, k) forces [N] (>= 0); ``qiu2024``: :class:`limb.ankle.predictor.AnklePredictor`'s
        arithmetic (the fibre states from the static equilibrium at the first sample).

        Raises
        ------
        InputError : shapes that disagree, non-finite lengths, ``thelen2003-rigid`` without
            ``muscle_set``.
        UnknownNameError : a driven muscle the muscle set lacks.
        """
        k = len(self.muscles)
        L = np.ascontiguousarray(lengths, dtype=float)
        e = np.asarray(envelope, dtype=float)
        if L.ndim != 2 or L.shape[1] != k or e.ndim != 2 or L.shape[0] != e.shape[0]:
            raise InputError(f"EMG model forces: lengths of shape {L.shape} for envelopes of "
                             f"shape {e.shape}; expected (T, {k}) for muscles "
                             f"{', '.join(self.muscles)}")
        bad = ~np.isfinite(L)
        if bad.any():
            t, r = (int(x[0]) for x in np.nonzero(bad))
            raise InputError(f"EMG model forces: length of {self.muscles[r]} at sample {t} is "
                             f"{float(L[t, r])!r}; give finite lengths (hold or drop the sample)")
        act = self.activations(e, rate_hz)
        if self.hill == "qiu2024":
            from limb.ankle import hill

            hc = self.hill_constants if self.hill_constants is not None else HillConstants()
            mat = np.column_stack([self.max_isometric_force, self.optimal_fiber_length,
                                   self.tendon_slack_length, self.pennation_at_optimal])
            force, _, _ = hill.simulate_muscles(mat, act, L, 1.0 / rate_hz, hc.lambda_,
                                                hc.max_velocity, hc.damping,
                                                hc.max_pennation, hc.tendon == "rigid")
            return force
        if muscle_set is None:
            raise InputError("EMG model forces: thelen2003-rigid needs the limb's muscle set "
                             "for its curves (muscle_set=LimbModel().muscles)")
        from limb.thelen import max_forces, thelen_constants

        ms = self.muscle_set(muscle_set)
        K = np.array([thelen_constants(ms.muscles[ms.index(n)]) for n in self.muscles])
        V = (np.zeros_like(L) if speeds is None
             else np.ascontiguousarray(speeds, dtype=float))
        if V.shape != L.shape:
            raise InputError(f"EMG model forces: speeds of shape {V.shape}; expected "
                             f"{L.shape} (the lengths')")
        fmax = np.empty_like(L)
        max_forces(L, V, K, fmax)
        return np.asarray(act * fmax)

    # ------------------------------------------------------------------ file
    def to_meta(self) -> dict[str, Any]:
        """The JSON description (:func:`load_emg_model` reads it back)."""
        qiu = self.hill == "qiu2024"
        mus = []
        for r, (n, j, g, l0, ls) in enumerate(zip(self.muscles, self.channel_of, self.gains,
                                                  self.optimal_fiber_length,
                                                  self.tendon_slack_length, strict=True)):
            row: dict[str, Any] = {"name": n, "channel": self.channels[j], "gain": g,
                                   "l0_m": l0, "ls_m": ls}
            if qiu:
                row["F0_N"] = self.max_isometric_force[r]
                row["phi0_rad"] = self.pennation_at_optimal[r]
            mus.append(row)
        meta: dict[str, Any] = {"schema": SCHEMA, "hill": self.hill,
                                "channels": list(self.channels), "emg_max": list(self.emg_max),
                                "muscles": mus, "activation": asdict(self.activation),
                                "info": dict(self.info or {})}
        if qiu and self.hill_constants is not None:
            meta["hill_constants"] = asdict(self.hill_constants)
        return meta

    def save(self, path: str | Path) -> None:
        """Write the model as an artefact of kind :data:`KIND` (``.json``; atomic)."""
        from limb.artefact import save_artefact

        save_artefact(path, KIND, self.to_meta(), {})

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any]) -> EmgModel:
        """Inverse of :meth:`to_meta` (schema 1, without the ``qiu2024`` keys, too)."""
        channels = tuple(str(c) for c in meta["channels"])
        mus = list(meta["muscles"])
        hill = str(meta.get("hill", "thelen2003-rigid"))
        qiu = hill == "qiu2024"
        hc = meta.get("hill_constants")
        for m in mus:
            if str(m["channel"]) not in channels:
                raise InputError(f"EMG model: muscle {m['name']}'s channel {m['channel']!r} is "
                                 f"not one of its channels ({', '.join(channels)}): name one of "
                                 "them, or add it to the channels")
        return cls(channels, tuple(str(m["name"]) for m in mus),
                   tuple(channels.index(str(m["channel"])) for m in mus),
                   tuple(float(m["gain"]) for m in mus),
                   ActivationParams(**meta["activation"]),
                   tuple(float(m["l0_m"]) for m in mus), tuple(float(m["ls_m"]) for m in mus),
                   dict(meta.get("info", {})), hill=hill,
                   max_isometric_force=tuple(float(m["F0_N"]) for m in mus) if qiu else (),
                   pennation_at_optimal=tuple(float(m["phi0_rad"]) for m in mus) if qiu else (),
                   hill_constants=HillConstants(**hc) if qiu and hc is not None else None,
                   emg_max=tuple(float(v) for v in meta.get("emg_max", ())))


REBUILD = "write it with 'limb emg calibrate ... -o emg_model.json'"
"""How to write an ``emg_model.json`` (the end of :func:`load_emg_model`'s errors)."""


def load_emg_model(path: str | Path) -> EmgModel:
    """Read an ``emg_model.json`` (:meth:`EmgModel.save`; schema 1 or 2).

    Raises
    ------
    ArtefactError : a missing, damaged or foreign file, or one of a newer schema (the
        message names the fix).
    """
    from limb.artefact import load_artefact

    return emg_model_from_artefact(load_artefact(path, KIND, rebuild_hint=REBUILD), path)


def emg_model_from_artefact(art: Artefact, path: str | Path) -> EmgModel:
    """The :class:`EmgModel` of an artefact of kind :data:`KIND` already loaded from ``path``
    (:func:`limb.artefact.load_artefact`; e.g. with ``kind=None``, by a caller that accepts
    several kinds from one read of the file).

    Parameters
    ----------
    art : the loaded artefact.
    path : the file it came from (for the messages).

    Returns
    -------
    :class:`EmgModel`.

    Raises
    ------
    ArtefactError : another kind, a newer schema, malformed contents (the message names the
        fix).
    """
    from limb.errors import ArtefactError

    if art.kind != KIND:
        raise ArtefactError(f"artefact '{path}' holds a {art.kind!r} artefact, not {KIND!r}; "
                            f"{REBUILD}", "mismatch")
    schema = art.meta.get("schema", 1)
    if not (isinstance(schema, int) and 1 <= schema <= SCHEMA):
        raise ArtefactError(f"{KIND} artefact '{path}' has schema {schema!r}; this limb reads "
                            f"schemas 1 to {SCHEMA} (update limb, or write it again)", "version")
    try:
        return EmgModel.from_meta(art.meta)
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtefactError(f"{KIND} artefact '{path}' is malformed ({exc!r}); write it again "
                            "with 'limb emg calibrate'", "corrupted") from None
