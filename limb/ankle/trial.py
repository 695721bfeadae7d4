"""Trial data for the ankle model: storage files -> aligned arrays, the scoring filter, the
stance/swing split and the scores.

* The EMG columns are the muscles' OpenSim names (``tib_ant_r``, ...), the angle columns
  OpenSim's (``ankle_angle_r``, ``knee_angle_r``, ``subtalar_angle_r``; degrees when the file
  says ``inDegrees=yes``), the moment column ``ankle_angle_r_moment`` [N m, + dorsiflexion].
* Time bases must agree sample by sample (|dt| <= 1e-6 s): otherwise :class:`DataFileError`
  naming both files. A column missing: :class:`DataFileError` listing the present ones.
* Scoring target: the inverse-dynamics moment low-passed at 10 Hz by a 4th-order Butterworth
  filter run forward and backward (``scipy.signal.sosfiltfilt``, zero phase, effective order
  8): CEINMS's ``id.sto`` is unfiltered and has heel-strike spikes.
* Stance: right vertical ground reaction force ``ground_force_vy`` > 20 N (``XLD.mot``);
  swing otherwise. Without a GRF file, stance is undefined and only whole-trial scores exist.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.conventions import EMG_MIN_PEAK, MAX_JOINT_MOMENT, MIN_EMG_RATE_HZ
from limb.errors import DataFileError, InputError
from limb.io.coordinates import check_angle_units
from limb.io.storage import Storage, read_storage

STANCE_THRESHOLD_N = 20.0
"""Vertical GRF above which the right foot is in stance [N]."""

SCORE_CUTOFF_HZ = 10.0
"""Low-pass cut-off of the inverse-dynamics moment before scoring [Hz]."""


@dataclass(frozen=True, eq=False)
class Trial:
    """Aligned trial arrays.

    Attributes:
        time: ``(T,)`` [s]; rate_hz [Hz].
        emg: ``(T, M)`` EMG in the file's unit; muscles: their names.
        q: ``(T, C)`` angles [rad] in ``coordinates`` order (limb names and signs);
            q_labels: the files' column names for them.
        moment: ``(T,)`` measured ankle moment [N m] or ``None``.
        stance: ``(T,)`` bool or ``None``.
        notes: what was done to the inputs (an EMG resampled onto the kinematics' times).
    """

    time: NDArray[np.float64]
    rate_hz: float
    emg: NDArray[np.float64]
    muscles: tuple[str, ...]
    q: NDArray[np.float64]
    coordinates: tuple[str, ...]
    q_labels: tuple[str, ...]
    moment: NDArray[np.float64] | None
    stance: NDArray[np.bool_] | None
    notes: tuple[str, ...] = ()

    def window(self, start: float, stop: float) -> NDArray[np.bool_]:
        """Mask of ``start <= t <= stop`` [s]."""
        return (self.time >= start - 1e-9) & (self.time <= stop + 1e-9)


def _column(st: Storage, label: str, path: object) -> NDArray[np.float64]:
    if label not in st.labels:
        raise DataFileError(f"{path}: missing column '{label}'; columns are: "
                            f"{', '.join(st.labels)}")
    return np.asarray(st.column(label), dtype=float)


def _same_time(a: Storage, pa: object, b: Storage, pb: object) -> None:
    if a.time.shape != b.time.shape or not np.allclose(a.time, b.time, rtol=0, atol=1e-6):
        sa = float(a.time[-1] - a.time[0]) if a.time.size else 0.0
        sb = float(b.time[-1] - b.time[0]) if b.time.size else 0.0
        ms = next((p for p, x, y in ((pa, sa, sb), (pb, sb, sa)) if y > 0 and 500 < x / y < 2000),
                  None)
        raise DataFileError(
            f"time bases differ: {pa} has {a.time.size} rows {a.time[0]:.6g}..{a.time[-1]:.6g} s, "
            f"{pb} has {b.time.size} rows {b.time[0]:.6g}..{b.time[-1]:.6g} s"
            + (f" ({ms}'s time looks like milliseconds: give it in seconds)" if ms else "")
            + "; resample them to one time column (an EMG spanning the kinematics is "
            "resampled onto their times)"
        )


def moment_beyond_joint(moment: ArrayLike) -> float | None:
    """The largest ``|moment|`` [N m] when it exceeds :data:`~limb.conventions.
    MAX_JOINT_MOMENT` (a torque in N mm, or not a leg's), else ``None`` (non-finite values
    left out): the check of the ID moments here and of the dynamometer's torques."""
    m = np.asarray(moment, dtype=float)
    fin = np.abs(m[np.isfinite(m)])
    peak = float(fin.max()) if fin.size else 0.0
    return peak if peak > MAX_JOINT_MOMENT else None


def _emg_onto(se: Storage, emg: object, e: NDArray[np.float64], sk: Storage
              ) -> tuple[NDArray[np.float64], str] | None:
    """The EMG ``e`` (rows of ``se``) linearly interpolated onto the kinematics' times when
    it spans them on another time base (ux18 8: a 1 kHz EMG was refused), and the note
    saying so; ``None`` when the time bases agree or the EMG does not span the kinematics
    (then :func:`_same_time` refuses, naming both)."""
    te, tk = np.asarray(se.time, dtype=float), np.asarray(sk.time, dtype=float)
    if te.shape == tk.shape and np.allclose(te, tk, rtol=0, atol=1e-6):
        return None
    if te.size < 2 or tk.size < 2 or te[0] > tk[0] + 1e-6 or te[-1] < tk[-1] - 1e-6:
        return None
    fe = 1.0 / float(np.median(np.diff(te)))
    fk = 1.0 / float(np.median(np.diff(tk)))
    if not fe >= MIN_EMG_RATE_HZ:  # (a time in ms: refused, named)
        return None
    out = np.column_stack([np.interp(tk, te, e[:, j]) for j in range(e.shape[1])])
    return out, (f"the EMG ({emg}, {fe:.4g} Hz, {te[0]:.6g}..{te[-1]:.6g} s) linearly "
                 f"resampled onto the kinematics' times ({fk:.4g} Hz, {tk[0]:.6g}.."
                 f"{tk[-1]:.6g} s)")


_OS_NAMES = {"ankle_dorsiflexion": ("ankle_angle_r", 1.0),
             "knee_flexion": ("knee_angle_r", -1.0),
             "subtalar_inversion": ("subtalar_angle_r", 1.0)}


def load_trial(
    emg: str | Path, kinematics: str | Path, coordinates: Sequence[str],
    muscles: Sequence[str] = ("tib_ant_r", "soleus_r", "med_gas_r", "lat_gas_r"),
    moments: str | Path | None = None, grf: str | Path | None = None,
    moment_column: str = "ankle_angle_r_moment", grf_column: str = "ground_force_vy",
    unit_check: bool = True,
) -> Trial:
    """Read and align EMG, kinematics, and optionally moments and GRF storage files (the
    kinematics' angle units checked against their header unless ``unit_check`` is False:
    :func:`limb.io.coordinates.check_angle_units`)."""
    se = read_storage(emg)
    sk = read_storage(kinematics)
    if unit_check:
        check_angle_units(sk)
    e = np.stack([_column(se, m, emg) for m in muscles], axis=1)
    notes: tuple[str, ...] = ()
    ref, ref_path = se, emg  # (the time base the other files must share)
    moved = _emg_onto(se, emg, e, sk)
    if moved is not None:
        e, note = moved
        notes = (note,)
        ref, ref_path = sk, kinematics
    _same_time(ref, ref_path, sk, kinematics)
    cols, labels = [], []
    for c in coordinates:
        if c not in _OS_NAMES:
            raise InputError(f"coordinate '{c}' has no OpenSim column; valid: "
                             f"{', '.join(_OS_NAMES)}")
        name, sign = _OS_NAMES[c]
        v = _column(sk, name, kinematics)
        cols.append(sign * (np.radians(v) if sk.in_degrees else v))
        labels.append(name)
    from limb.emgmodel import silent_channels

    silent, top = silent_channels(e, muscles)
    if silent and len(silent) == len(muscles):  # (ux18 3: predicted as "ok", volts)
        raise DataFileError(f"{emg}: the EMG envelopes peak at {top:.3g} (every channel below "
                            f"{EMG_MIN_PEAK:g}): no signal, or not normalised (volts?); "
                            "normalise each channel by its maximum (e.g. an MVC) to [0, 1]")
    mom = None
    if moments is not None:
        sm = read_storage(moments)
        _same_time(ref, ref_path, sm, moments)
        mom = _column(sm, moment_column, moments)
        peak = moment_beyond_joint(mom)
        if peak is not None:  # (ux18 4: N mm fitted, RMSE 36515)
            raise DataFileError(
                f"{moments}: {moment_column} reaches {peak:.6g} N m, above the "
                f"{MAX_JOINT_MOMENT:g} N m a leg's joint can make: moments in N mm? divide "
                "them by 1000")
    stance = None
    if grf is not None:
        sg = read_storage(grf)
        _same_time(ref, ref_path, sg, grf)
        stance = _column(sg, grf_column, grf) > STANCE_THRESHOLD_N
    t = np.asarray(ref.time, dtype=float)
    dt = np.diff(t)
    if dt.size == 0 or not np.allclose(dt, dt.mean(), rtol=1e-3, atol=1e-7):
        lo, hi = (float(dt.min()), float(dt.max())) if dt.size else (0.0, 0.0)
        raise DataFileError(f"{ref_path}: the time column is not uniformly sampled "
                            f"(dt {lo:.6g}..{hi:.6g} s)")
    return Trial(t, 1.0 / float(dt.mean()), e, tuple(muscles), np.stack(cols, axis=1),
                 tuple(coordinates), tuple(labels), mom, stance, notes)


def bundled_walk36() -> dict[str, Path]:
    """Paths of the bundled CEINMS-RT subject-06 ``walk36`` files (see their PROVENANCE.md):
    keys ``emg``, ``kinematics``, ``moments``, ``grf``."""
    base = Path(str(resources.files("limb") / "data" / "ceinmsrt_subj06" / "walk36"))
    return {"emg": base / "emgFilt.sto", "kinematics": base / "ik.sto",
            "moments": base / "id.sto", "grf": base / "XLD.mot"}


def lowpass(x: ArrayLike, rate_hz: float, cutoff_hz: float = SCORE_CUTOFF_HZ, order: int = 4
            ) -> NDArray[np.float64]:
    """Zero-phase Butterworth low-pass (``sosfiltfilt``) along axis 0."""
    from scipy.signal import butter, sosfiltfilt

    if not (0 < cutoff_hz < rate_hz / 2):
        raise InputError(f"cut-off {cutoff_hz!r} Hz must lie in (0, {rate_hz / 2:.6g}) Hz")
    sos = butter(order, cutoff_hz, btype="low", fs=rate_hz, output="sos")
    return np.asarray(sosfiltfilt(sos, np.asarray(x, dtype=float), axis=0))


@dataclass(frozen=True)
class Scores:
    """RMSE [N m], R^2 [-] (``1 - SS_res/SS_tot``) and Pearson r [-] over ``n`` samples."""

    rmse: float
    r2: float
    r: float
    n: int


def scores(measured: ArrayLike, predicted: ArrayLike, mask: ArrayLike | None = None) -> Scores:
    """:class:`Scores` of ``predicted`` against ``measured`` (on ``mask`` if given); ``r`` is
    NaN where either is constant (undefined: e.g. a fit that found no moment at all)."""
    from limb.stats import pearson_r, r2_score, rmse

    y = np.asarray(measured, dtype=float)
    p = np.asarray(predicted, dtype=float)
    if mask is not None:
        mk = np.asarray(mask, dtype=bool)
        y, p = y[mk], p[mk]
    if y.size < 3:
        return Scores(math.nan, math.nan, math.nan, int(y.size))
    try:
        r = pearson_r(y, p)
    except InputError:  # (a constant series: ux18 4's negated moments fitted by nothing)
        r = math.nan
    return Scores(rmse(y, p), r2_score(y, p), r, int(y.size))


def phase_scores(measured: ArrayLike, predicted: ArrayLike,
                 stance: NDArray[np.bool_] | None, mask: NDArray[np.bool_] | None = None
                 ) -> dict[str, Scores]:
    """``{"all", "stance", "swing"}`` :class:`Scores` (only ``"all"`` without stance)."""
    mk = np.ones(np.asarray(measured).shape[0], dtype=bool) if mask is None else mask
    out = {"all": scores(measured, predicted, mk)}
    if stance is not None:
        out["stance"] = scores(measured, predicted, mk & stance)
        out["swing"] = scores(measured, predicted, mk & ~stance)
    return out
