"""EMG-informed estimation in the compiled tick: CEINMS's hybrid and EMG-assisted modes.

The driven muscles' activations ``t_k`` (:class:`limb.emgmodel.EmgModel`: the channels'
envelopes through the shared activation dynamics and the per-muscle gains) enter the dual QP
(:mod:`online.dual_qp`) of activations ``a`` (physiology on: ``F_k = a_k F_max,k(L, v)``, the
Hill model of every muscle, :mod:`online.objective`):

``hybrid``
    soft targets: ``min sum_i c_i a_i^2 + w sum_{k in EMG} c_k (a_k - t_k)^2`` (the weight
    ``w`` [-] relative to each muscle's own weight), i.e. ``c_k -> (1 + w) c_k`` and the linear
    term ``g_k = 2 w c_k t_k``; the joint torques are met exactly, or, when the targets and
    bounds cannot, by the least-residual fallback with the residual reported (flag
    ``infeasible``);
``assisted``
    bounds: ``max(lo, (1 - band) t_k) <= a_k <= min(1, (1 + band) t_k)`` for the EMG muscles;
    the others are solved for.

Per tick (:func:`emg_step`, inside :func:`online.tick.tick`): the envelope ``emg_in``
(channels,) [0, 1] through the activation filter (a ring buffer of the delay, the two-pole
recursion, the shape factor), then :func:`apply_targets` writes the dual's per-muscle rows
after the force-length-velocity limits. Over a trial (:func:`online.batch.run_batch`) the
targets are computed beforehand (:meth:`limb.emgmodel.EmgModel.activations`: the same
recursion) and passed per sample.

A ``qiu2024`` model (:meth:`limb.emgmodel.EmgModel.from_ankle`, the 2024 paper's
musculotendon unit) gives forces, not the solver's activations: over a trial
(:meth:`online.session.Session.emg_targets`) its forces ``F_k`` along the limb's own
musculotendon lengths ``L_k`` become the targets::

    t_k = clip(F_k / F_max,k(L_k, v_k), 0, 1)                     (:func:`force_activations`)

the activation at which the solver's muscle model (the objective's physiology, Thelen 2003,
rigid tendon: :func:`limb.thelen.thelen_max_force`, the limb's own ``l_0``, ``l_s``) gives
that force at that sample (``v_k`` the lengthening speed where the trial has velocities, else
0). A force above that muscle's maximum saturates at 1. Not per tick (the fibre states are
integrated over the record): :meth:`online.estimator.ForceEstimator.step` refuses its
envelopes with one line naming what to use instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from limb.conventions import EMG_MIN_PEAK, EMG_NEGATIVE_TOLERANCE
from limb.errors import OptionError, UnknownNameError
from limb.layout import Bundle, array_field, scalar_field
from limb.thelen import thelen_max_force
from online.jit import kernel_jit

__all__ = ["BOUNDED_SOLVERS", "EA_LEN", "EmgArrays", "MODES", "NOT_PER_TICK", "apply_targets",
           "check_options", "check_solver", "emg_step", "force_activations"]

FloatArray = NDArray[np.float64]

MODES = ("hybrid", "assisted")
"""The EMG-informed modes (module documentation)."""

NOT_PER_TICK = ("a {} EMG model integrates its fibre states over whole trials: run them "
                "(Session.run, estimate_trial, limb estimate --emg-model), or per tick use "
                "online.session.AnkleHill with solver='fusion'")
"""The one-line refusal of a model's per-tick envelopes (``.format(model.hill)``; a
``qiu2024`` model: :meth:`online.estimator.ForceEstimator.step`, ``limb stream``)."""


BOUNDED_SOLVERS = ("dual", "qp", "daqp")
"""The solvers that run the EMG-informed modes (``qp:<backend>`` too): the bounded QPs."""


def check_solver(solver: str) -> None:
    """Refuse a solver that cannot run the EMG-informed modes (not a bounded QP).

    Parameters
    ----------
    solver : the solver name (:data:`BOUNDED_SOLVERS`, or ``qp:<backend>``).

    Raises
    ------
    OptionError : any other solver, in one line naming it and the bounded ones.
    """
    if solver not in BOUNDED_SOLVERS and not solver.startswith("qp:"):
        raise OptionError(f"EMG-informed modes need a bounded solver (dual, qp, daqp); got "
                          f"solver {solver!r}")


def check_options(mode: str, weight: float, band: float = 0.25) -> None:
    """Refuse an EMG-informed mode's options (what :meth:`EmgArrays.build` checks, for a
    caller that wants the refusal before any other work).

    Parameters
    ----------
    mode : one of :data:`MODES`.
    weight : the hybrid targets' weight [-], >= 0.
    band : the assisted band [-], in [0, 1].

    Raises
    ------
    OptionError : an unknown mode, a negative or non-finite weight, a band outside [0, 1].
    """
    if mode not in MODES:
        raise OptionError(f"EMG mode {mode!r}; choose {', '.join(MODES)}")
    if not (weight >= 0 and math.isfinite(weight)):
        raise OptionError(f"--emg-weight {weight!r} must be a finite number >= 0 (default "
                          "1; 0: the targets do nothing)")
    if not (0.0 <= band <= 1.0):
        raise OptionError(f"--emg-band {band!r} must lie in [0, 1] (a fraction of the EMG "
                          "activation; default 0.25)")

EA_LEN = 13
# ea: alpha, beta1, beta2, shape A, delay samples, mode (0 off, 1 hybrid, 2 assisted), weight,
# band, base lower bound, started, flag span [samples], flagged ticks left, frozen run
# [samples] (EmgModel.frozen_samples)
(_ALPHA, _B1, _B2, _SHAPE, _DELAY, _MODE, _W, _BAND, _LO, _STARTED, _SPAN,
 _LEFT, _FROZEN) = range(EA_LEN)
ES_ROWS = 7
# es rows: u[n-1], u[n-2], the ring's write index (es[2, 0]), E_max, the last finite envelope
# (NaN: none), the length of its run of identical values [samples], the running peak |e / E_max|

_jit = kernel_jit()


@dataclass(frozen=True, eq=False)
class EmgArrays(Bundle):
    """The compiled tick's EMG model and state: ``em`` (3, k) rows muscle index, channel
    index, gain; ``ea`` (:data:`EA_LEN`,) the activation constants at the tick's rate and the
    mode; ``eh`` (d + 1, channels) the delay's ring buffer; ``es`` (3, channels) the filter
    state ``u[n-1]``, ``u[n-2]`` and the ring's write index (in ``es[2, 0]``); ``es`` row 3:
    the channels' EMG maxima ``E_max`` (kept by :meth:`reset`); rows 4-6: each channel's last
    finite envelope, the length of its run of identical values and its running peak
    (:data:`ES_ROWS` rows in all; :func:`emg_step`); ``emg_in`` (channels,) this
    tick's envelopes [EMG unit] (an input, filled in place); ``et`` (k,)
    this tick's activations ``t_k`` [-] (an output); ``e_given`` (set per call: the sample has
    EMG)."""

    name = "EMG model"
    em: FloatArray = array_field("float64", 2)
    ea: FloatArray = array_field("float64", 1)
    eh: FloatArray = array_field("float64", 2)
    es: FloatArray = array_field("float64", 2)
    emg_in: FloatArray = array_field("float64", 1)
    et: FloatArray = array_field("float64", 1)
    e_given: bool = scalar_field("bool")

    @classmethod
    def build(cls, model: object, muscle_names: tuple[str, ...], rate_hz: float, mode: str,
              weight: float, band: float, min_activation: float) -> EmgArrays:
        """From a :class:`limb.emgmodel.EmgModel` at the tick rate ``rate_hz`` [Hz].

        Raises
        ------
        OptionError : an unknown mode, a negative weight or a band outside [0, 1].
        UnknownNameError : a muscle of the EMG model that the limb model lacks.
        """
        check_options(mode, weight, band)
        ms = model.muscles  # type: ignore[attr-defined]
        for n in ms:
            if n not in muscle_names:  # an EMG model made for another limb model
                raise UnknownNameError("muscle", n, muscle_names)
        k = len(ms)
        em = np.zeros((3, k))
        em[0] = [muscle_names.index(n) for n in ms]
        em[1] = model.channel_of  # type: ignore[attr-defined]
        em[2] = model.gains  # type: ignore[attr-defined]
        alpha, b1, b2, d = model.activation.at_rate(rate_hz)  # type: ignore[attr-defined]
        ea = np.array([alpha, b1, b2, model.activation.shape_factor, d,  # type: ignore[attr-defined]
                       1 + MODES.index(mode), weight, band, min_activation, 0.0,
                       model.activation.flag_span(rate_hz), 0.0,  # type: ignore[attr-defined]
                       model.frozen_samples(rate_hz)])  # type: ignore[attr-defined]
        nch = len(model.channels)  # type: ignore[attr-defined]
        es = np.zeros((ES_ROWS, nch))
        es[3] = model.emg_max  # type: ignore[attr-defined]
        es[4] = np.nan
        return cls(em, ea, np.zeros((d + 1, nch)), es, np.zeros(nch), np.zeros(k), False)

    @classmethod
    def placeholders(cls) -> EmgArrays:
        """No EMG model (mode 0)."""
        es = np.zeros((ES_ROWS, 1))
        es[3] = 1.0
        es[4] = np.nan
        return cls(np.zeros((3, 0)), np.zeros(EA_LEN), np.zeros((1, 1)), es, np.zeros(1),
                   np.zeros(0), False)

    def reset(self) -> None:
        """Forget the activation state (the next EMG sample starts at steady state)."""
        self.eh.fill(0.0)
        self.es[:3].fill(0.0)
        self.es[4].fill(np.nan)
        self.es[5:].fill(0.0)
        self.ea[_STARTED] = 0.0
        self.ea[_LEFT] = 0.0
        self.et.fill(0.0)


@_jit
def emg_step(emg_in, em, ea, eh, es, et):  # type: ignore[no-untyped-def]
    """One sample of the activation dynamics: the envelopes ``emg_in`` (channels,) divided by
    their maxima ``es[3]`` (NaN: the last value; above 1: 1; below 0: 0) into the ring
    buffer, the delayed sample through ``u = alpha e - beta1 u1 - beta2 u2`` and
    ``(exp(A u) - 1) / (exp(A) - 1)``, the gains: writes ``et`` (k,). The first call starts
    at steady state (as the record's :meth:`limb.emgmodel.EmgModel.activations`). Returns
    True when an envelope was substituted (NaN, above 1, or below
    ``-EMG_NEGATIVE_TOLERANCE``: the caller flags ``FLAG_EMG``; the small undershoot of real
    envelopes is clipped unflagged) or is not a live signal (a channel holding the same value
    for ``ea[_FROZEN]`` samples: a frozen stream or a dropout to zeros; every channel's peak
    so far below :data:`~limb.conventions.EMG_MIN_PEAK`: volts, not normalised) on this tick
    or within the flag span before it (its
    delay and settling: the ticks whose activations it reaches, as
    :meth:`limb.emgmodel.EmgModel.flagged_activations` flags a record's rows)."""
    nch = emg_in.shape[0]
    depth = eh.shape[0]
    first = ea[_STARTED] == 0.0
    idx = int(es[2, 0])
    alpha, b1, b2, A = ea[_ALPHA], ea[_B1], ea[_B2], ea[_SHAPE]
    gain0 = 1.0 + b1 + b2
    substituted = False
    frozen = ea[_FROZEN]
    live = False
    for j in range(nch):
        x = emg_in[j]
        if not math.isfinite(x):
            x = eh[(idx - 1) % depth, j] if not first else 0.0
            substituted = True
            es[4, j] = np.nan
            es[5, j] = 0.0
        else:
            es[5, j] = es[5, j] + 1.0 if x == es[4, j] else 1.0
            es[4, j] = x
            if frozen > 0.0 and es[5, j] >= frozen:
                substituted = True
            if es[3, j] != 1.0:
                x = x / es[3, j]
            if abs(x) > es[6, j]:
                es[6, j] = abs(x)
        if es[6, j] >= EMG_MIN_PEAK:
            live = True
        if x < 0.0:
            substituted = substituted or x < -EMG_NEGATIVE_TOLERANCE
            x = 0.0
        elif x > 1.0:
            x = 1.0
            substituted = True
        if first:
            for i in range(depth):
                eh[i, j] = x
        eh[idx, j] = x
    if not live:
        substituted = True
    delayed = (idx + 1) % depth
    es[2, 0] = (idx + 1) % depth
    ea[_STARTED] = 1.0
    if substituted:
        ea[_LEFT] = ea[_SPAN]
    elif ea[_LEFT] > 0.0:
        ea[_LEFT] -= 1.0
        substituted = True
    # per channel: neural activation, then the shape; the muscles read their channel
    for j in range(nch):
        xd = eh[delayed, j] if depth > 1 else eh[idx, j]
        if first:
            u0 = alpha * xd / gain0
            es[0, j] = u0
            es[1, j] = u0
        u = alpha * xd - b1 * es[0, j] - b2 * es[1, j]
        es[1, j] = es[0, j]
        es[0, j] = u
    for r in range(em.shape[1]):
        j = int(em[1, r])
        u = es[0, j]
        a = u if abs(A) < 1e-9 else math.expm1(A * u) / math.expm1(A)
        a = min(max(a, 0.0), 1.0) * em[2, r]
        et[r] = a if a < 1.0 else 1.0
    return substituted


@_jit
def apply_targets(t, em, ea, Pd):  # type: ignore[no-untyped-def]
    """Write the EMG muscles' rows of the dual's block ``Pd`` (6, m) for targets ``t`` (k,)
    [-] (NaN: no target this sample): ``hybrid`` weights and linear term, ``assisted``
    bounds (module documentation). Call after :func:`online.objective.muscle_limits` (it
    rewrites ``F_max``, ``c``, ``1/(2c)``)."""
    mode = int(ea[_MODE])
    w, band, lo0 = ea[_W], ea[_BAND], ea[_LO]
    for r in range(em.shape[1]):
        k = int(em[0, r])
        tr = t[r]
        if not math.isfinite(tr):
            Pd[3, k] = lo0
            Pd[4, k] = 1.0
            Pd[5, k] = 0.0
            continue
        if mode == 1:
            c = Pd[1, k]
            Pd[1, k] = c * (1.0 + w)
            Pd[2, k] = 0.5 / Pd[1, k]
            Pd[5, k] = 2.0 * w * c * tr
        elif mode == 2:
            lo = max(lo0, (1.0 - band) * tr)
            hi = min(1.0, (1.0 + band) * tr)
            Pd[3, k] = lo
            Pd[4, k] = hi if hi > lo else lo


@_jit
def force_activations(F, L, S, K, out):  # type: ignore[no-untyped-def]
    """The activations ``out`` (N, k) [-] that give the forces ``F`` (N, k) [N] in the
    solver's muscle model at lengths ``L`` (N, k) [m] and lengthening speeds ``S`` (N, k)
    [m/s]: ``clip(F / F_max(L, S), 0, 1)`` with :func:`limb.thelen.thelen_max_force` of the
    constants ``K`` (k, :data:`limb.thelen.N_CONSTANTS`) (module documentation); NaN where
    ``F`` or ``L`` is (no target that sample)."""
    for t in range(F.shape[0]):
        for r in range(F.shape[1]):
            f = F[t, r]
            if not (math.isfinite(f) and math.isfinite(L[t, r])):
                out[t, r] = np.nan
                continue
            v = S[t, r] if math.isfinite(S[t, r]) else 0.0
            fm = thelen_max_force(L[t, r], v, K[r, 0], K[r, 1], K[r, 2], K[r, 3], K[r, 4],
                                  K[r, 5], K[r, 6], K[r, 7], K[r, 8], K[r, 9])
            a = f / fm
            out[t, r] = 0.0 if a < 0.0 else (1.0 if a > 1.0 else a)
