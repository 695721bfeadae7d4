"""The EMG-driven Hill model of any set of muscles: which EMG channel drives which muscle
lines, the per-muscle EMG gains, the shared activation dynamics, and the calibrated fibre
and tendon lengths (the ``emg_model.json`` of ``limb emg calibrate``).

Per sample ``n`` (rate ``fs``) and channel ``j`` with normalised envelope ``e_j`` [0, 1]::

    u_j[n] = alpha e_j[n - d] - beta1 u_j[n-1] - beta2 u_j[n-2]      (Qiu 2024 eq. 1)
    A_j[n] = (exp(A u_j) - 1) / (exp(A) - 1)                          (eq. 2, standard form)
    a_k[n] = min(g_k A_{j(k)}[n], 1)                                   (muscle k on channel j(k))

with the activation constants of :class:`limb.ankle.params.ActivationParams` (delay, poles,
shape factor ``A``; defined at ``reference_rate_hz`` and carried to ``fs``, as the 2024 paper's
ankle model does) shared by every muscle, and one gain ``g_k`` per muscle line (a channel may
drive several lines: a vastus channel for vas_med and vas_int). The muscle's force is the Hill
model of the limb's own muscle set, rigid tendon, at activation ``a_k``::

    F_k = a_k F_max,k(L_k, dL_k/dt)          (:func:`online.objective.thelen_max_force`)

(the force-length-velocity maximum of OpenSim's Thelen 2003 muscle; its passive force is left
out, as OpenSim's static optimisation leaves it), with the calibrated optimal fibre length
``l_0`` and tendon slack length ``l_s`` of the driven muscles. The 2024 paper's four-muscle
ankle model (elastic tendon, its own curves: :mod:`limb.ankle`) stays as it is: another Hill
model, :class:`online.session.AnkleHill`.

In the estimate the activations become the EMG muscles' targets (:mod:`online.emg`): soft
(``hybrid``: ``c (a - a_emg)^2`` added with weight ``w``) or bounds (``assisted``: the
activation kept within ``band`` of the EMG's), CEINMS's hybrid and EMG-assisted ideas.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.ankle.params import ActivationParams
from limb.conventions import EMG_NEGATIVE_TOLERANCE
from limb.errors import InputError, UnknownNameError
from limb.muscleset import MuscleSet

__all__ = ["DEFAULT_CHANNELS", "EmgModel", "KIND", "load_emg_model"]

FloatArray = NDArray[np.float64]

KIND = "emg-model"
SCHEMA = 1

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


@dataclass(frozen=True)
class EmgModel:
    """An EMG-driven Hill model of some muscles (module documentation).

    Attributes
    ----------
    channels : the EMG channels (column names), in the order of an envelope vector.
    muscles : the driven muscle lines (names of the limb's muscle set).
    channel_of : (k,) each muscle's channel index into ``channels``.
    gains : (k,) the EMG gains ``g_k`` [-] (> 0).
    activation : the shared activation constants (delay [s], filter, shape factor).
    optimal_fiber_length, tendon_slack_length : (k,) ``l_0``, ``l_s`` [m] of the driven
        muscles (the muscle set's, or calibrated).
    info : free description (calibration window, scores, bounds).
    """

    channels: tuple[str, ...]
    muscles: tuple[str, ...]
    channel_of: tuple[int, ...]
    gains: tuple[float, ...]
    activation: ActivationParams
    optimal_fiber_length: tuple[float, ...]
    tendon_slack_length: tuple[float, ...]
    info: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        k = len(self.muscles)
        for name, v in (("channel_of", self.channel_of), ("gains", self.gains),
                        ("optimal_fiber_length", self.optimal_fiber_length),
                        ("tendon_slack_length", self.tendon_slack_length)):
            if len(v) != k:
                raise InputError(f"EMG model: {name} has {len(v)} entries, the muscles {k}; "
                                 "give one per driven muscle")
        if any(not (0 <= j < len(self.channels)) for j in self.channel_of):
            raise InputError(f"EMG model: channel indices {self.channel_of} must lie in "
                             f"[0, {len(self.channels)})")
        if any(not (g > 0 and np.isfinite(g)) for g in self.gains):
            raise InputError(f"EMG model: gains {self.gains} must be positive numbers")
        for name, vals in (("optimal_fiber_length", self.optimal_fiber_length),
                           ("tendon_slack_length", self.tendon_slack_length)):
            if any(not (v > 0 and np.isfinite(v)) for v in vals):
                raise InputError(f"EMG model: {name} {vals} must be positive lengths [m]")

    @classmethod
    def default(cls, muscle_set: MuscleSet, channels: Sequence[str],
                mapping: Mapping[str, Sequence[str]] | None = None) -> EmgModel:
        """The uncalibrated model of ``channels`` (gains 1, CEINMS's default activation
        constants, the muscle set's lengths), each channel driving the lines of ``mapping``
        (:data:`DEFAULT_CHANNELS`; a channel absent from it drives the muscle of its name).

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

    def with_parameters(self, gains: ArrayLike, activation: ActivationParams,
                        l0: ArrayLike, ls: ArrayLike, info: Mapping[str, Any] | None = None
                        ) -> EmgModel:
        """A copy with new gains, activation constants and lengths."""
        return replace(self, gains=tuple(float(v) for v in np.asarray(gains, float)),
                       activation=activation,
                       optimal_fiber_length=tuple(float(v) for v in np.asarray(l0, float)),
                       tendon_slack_length=tuple(float(v) for v in np.asarray(ls, float)),
                       info=dict(info or {}))

    def muscle_set(self, base: MuscleSet) -> MuscleSet:
        """``base`` with the driven muscles' optimal fibre and tendon slack lengths replaced
        by this model's (the force-length-velocity limit then uses them)."""
        ms = list(base.muscles)
        for name, l0, ls in zip(self.muscles, self.optimal_fiber_length,
                                self.tendon_slack_length, strict=True):
            i = base.index(name)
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
                raise UnknownNameError("EMG channel", ch, tuple(labels))
            out.append(list(labels).index(ch))
        return out

    def sanitise(self, envelope: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """The substitutions of the streaming tick (:func:`online.emg.emg_step`) over a
        record: NaN -> the channel's last valid value (0 before any), above 1 -> 1, below 0
        -> 0. Returns the substituted copy (T, channels) and the rows (T,) where a value was
        substituted (NaN, above 1 or below ``-EMG_NEGATIVE_TOLERANCE``; to be flagged
        ``FLAG_EMG``)."""
        e = np.array(envelope, dtype=float)
        if e.ndim != 2 or e.shape[1] != len(self.channels):
            raise InputError(f"EMG envelope of shape {e.shape}; expected (T, "
                             f"{len(self.channels)}) for channels {', '.join(self.channels)}")
        from limb.ankle.predictor import hold_last_valid

        rows = hold_last_valid(e, np.zeros(e.shape[1]))
        rows |= np.any((e > 1.0) | (e < -EMG_NEGATIVE_TOLERANCE), axis=1)
        np.clip(e, 0.0, 1.0, out=e)
        return e, rows

    def activations(self, envelope: ArrayLike, rate_hz: float) -> FloatArray:
        """The driven muscles' activations (T, k) [-] from the channels' normalised envelopes
        (T, channels) at ``rate_hz`` [Hz] (steady-state start; module documentation), after
        :meth:`sanitise`."""
        return self.flagged_activations(envelope, rate_hz)[0]

    def flagged_activations(self, envelope: ArrayLike, rate_hz: float
                            ) -> tuple[FloatArray, NDArray[np.bool_]]:
        """:meth:`activations` and the rows (T,) whose envelope :meth:`sanitise` substituted
        (to be flagged ``FLAG_EMG``)."""
        from limb.ankle.hill import muscle_activation
        from limb.ankle.predictor import neural_activation

        e, rows = self.sanitise(envelope)
        u = neural_activation(e, rate_hz, self._as_ankle_params())
        A = np.clip(muscle_activation(u, self.activation.shape_factor), 0.0, 1.0)
        g = np.asarray(self.gains, dtype=float)
        return np.minimum(A[:, list(self.channel_of)] * g, 1.0), rows

    def _as_ankle_params(self) -> Any:
        from limb.ankle.params import TABLE1

        return replace(TABLE1, activation=self.activation)

    # ------------------------------------------------------------------ file
    def to_meta(self) -> dict[str, Any]:
        """The JSON description (:func:`load_emg_model` reads it back)."""
        return {"schema": SCHEMA, "channels": list(self.channels),
                "muscles": [{"name": n, "channel": self.channels[j], "gain": g, "l0_m": l0,
                             "ls_m": ls}
                            for n, j, g, l0, ls in zip(self.muscles, self.channel_of,
                                                       self.gains, self.optimal_fiber_length,
                                                       self.tendon_slack_length, strict=True)],
                "activation": asdict(self.activation), "info": dict(self.info or {})}

    def save(self, path: str | Path) -> None:
        """Write the model as an artefact of kind :data:`KIND` (``.json``; atomic)."""
        from limb.artefact import save_artefact

        save_artefact(path, KIND, self.to_meta(), {})

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any]) -> EmgModel:
        """Inverse of :meth:`to_meta`."""
        channels = tuple(str(c) for c in meta["channels"])
        mus = list(meta["muscles"])
        return cls(channels, tuple(str(m["name"]) for m in mus),
                   tuple(channels.index(str(m["channel"])) for m in mus),
                   tuple(float(m["gain"]) for m in mus),
                   ActivationParams(**meta["activation"]),
                   tuple(float(m["l0_m"]) for m in mus), tuple(float(m["ls_m"]) for m in mus),
                   dict(meta.get("info", {})))


def load_emg_model(path: str | Path) -> EmgModel:
    """Read an ``emg_model.json`` (:meth:`EmgModel.save`).

    Raises
    ------
    ArtefactError : a missing, damaged or foreign file (the message names the fix).
    """
    from limb.artefact import load_artefact
    from limb.errors import ArtefactError

    art = load_artefact(path, KIND, rebuild_hint="write it with 'limb emg calibrate ... -o "
                                                  "emg_model.json'")
    try:
        return EmgModel.from_meta(art.meta)
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtefactError(f"{KIND} artefact '{path}' is malformed ({exc!r}); write it again "
                            "with 'limb emg calibrate'", "corrupted") from None
