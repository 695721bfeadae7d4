"""The safety monitor: every tick, is the force the robot is about to cause safe for this
patient? (issue 12; the hazards it covers are in ``docs/safety.md``.)

A :class:`PatientProfile` (a versioned JSON file, :func:`load_profile`) sets, for the knee
contact force [N or BW], the ACL and PCL tensions [N or BW], any muscle's force [N] or
activation ``F/F_max`` [-] and each joint torque [N m], a warning and a stop level on the value
and on its rate of change [unit/s]; a hysteresis and a hold time; and what a sample the
estimator flags, or a tick that overran its time budget, raises. A :class:`Monitor` judges one
:class:`online.session.SessionResult` per call (``Session(..., monitor=Monitor(profile))``):

    x_j = |value_j| * scale_j             (scale: 1, or 1/BW for a limit in body weights)
    r_j = |value_j(t) - value_j(t')| * scale_j / (t - t')   (t' the previous tick)

Latch of one level ``L`` (warning or stop) of one channel, with release level
``R = L (1 - hysteresis)`` and hold time ``H`` [s]::

    x > L                 -> on, t_hi = t          (raised on the tick of the crossing)
    on and x > R          -> on, t_hi = t          (held while above the release level)
    on and t - t_hi >= H  -> off                   (released H after it fell below R)

so a crossing raises the alarm at once and an alarm lasts at least ``H``; it never chatters
about a level. Each tick gives the alarm level (:data:`limb.conventions.ALARM_LEVELS`: 0 ok,
1 warning, 2 stop), the reasons (bits :data:`limb.conventions.ALARMS`) and the margin of each
limit to its stop level (else its warning level) in the limit's unit (negative: crossed).

Bounded time: all limits are checked in one compiled call (:func:`check_kernel`) on arrays
allocated when the monitor is attached (no allocation, no branch on the data's size, no loop
but over the profile's channels); it never raises. A monitored value that is not a number
raises a stop alarm (``nonfinite``): a force that is not known cannot be judged safe. Time
stamps that advance by over :data:`~limb.conventions.CLOCK_GAP_PERIODS` sample periods on
three ticks in a row (time in milliseconds against a period in seconds: every rate limit
1000 times too lenient, every hold time 1000 times too short) raise a stop alarm (``clock``).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numba
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

from limb.conventions import (
    ALARM_ACL,
    ALARM_CLOCK,
    ALARM_FLAGGED,
    ALARM_KNEE_CONTACT,
    ALARM_MUSCLE,
    ALARM_NONFINITE,
    ALARM_OVERRUN,
    ALARM_PCL,
    ALARM_RATE,
    ALARM_STOP,
    ALARM_TORQUE,
    ALARM_UNATTACHED,
    ALARM_WARNING,
    CLOCK_GAP_PERIODS,
    FLAGS,
    GRAVITY,
)
from limb.errors import ArtefactError, DataFileError, InputError

if TYPE_CHECKING:  # pragma: no cover
    from online.results import StepResult
    from online.session import SessionResult

__all__ = ["ACTIONS", "PROFILE_FORMAT", "PROFILE_FORMAT_VERSION", "QUANTITIES", "UNITS",
           "Limit", "Monitor", "MonitorRecord", "MonitorState", "PatientProfile", "check_kernel",
           "example_profile", "load_profile", "monitor_record", "profile_from_dict",
           "save_profile"]

FloatArray = NDArray[np.float64]

PROFILE_FORMAT: Final[str] = "limb-patient-profile"
PROFILE_FORMAT_VERSION: Final[int] = 1

#: quantity -> (the units it may be limited in, the alarm reason bit)
QUANTITIES: Final[dict[str, tuple[tuple[str, ...], int]]] = {
    "knee_contact_normal": (("N", "BW"), ALARM_KNEE_CONTACT),
    "knee_contact_tangential": (("N", "BW"), ALARM_KNEE_CONTACT),
    "acl": (("N", "BW"), ALARM_ACL),
    "pcl": (("N", "BW"), ALARM_PCL),
    "muscle": (("N", "F/F_max"), ALARM_MUSCLE),
    "torque": (("N m",), ALARM_TORQUE),
}
#: unit -> its tag in column names (``margin_acl_N``)
UNITS: Final[dict[str, str]] = {"N": "N", "BW": "BW", "F/F_max": "Fmax", "N m": "Nm"}
#: what a flagged sample or an overrun raises
ACTIONS: Final[dict[str, int]] = {"ignore": 0, "warning": ALARM_WARNING, "stop": ALARM_STOP}
_KNEE_INDEX: Final[dict[str, int]] = {"knee_contact_normal": 0, "knee_contact_tangential": 1,
                                      "acl": 2, "pcl": 3}

# source arrays of a channel (kind), in the kernel's address list
_FORCES, _ACT, _KNEE, _TAU = 0, 1, 2, 3
# cfg columns (the last three derived: the quiet level below which a channel with no alarm on
# needs no latch, the margin's level, whether it has a rate level)
(_C_KIND, _C_IDX, _C_SCALE, _C_WARN, _C_STOP, _C_RWARN, _C_RSTOP, _C_BIT, _C_HYST, _C_QUIET,
 _C_MLEVEL, _C_RATED) = range(12)
_NCFG = 12
# state columns: previous signed value, then (on, t_hi) for warn, stop, rate warn, rate stop
_S_PREV = 0
_NST = 9
# par entries
_P_HOLD, _P_PERIOD, _P_BUDGET, _P_FWARN, _P_FSTOP, _P_OVERRUN, _P_ATTACHED = range(7)
# res entries: level, reasons, the previous tick's time
_R_LEVEL, _R_REASONS, _R_LAST_T = 0, 1, 2


# ----------------------------------------------------------------------------- the profile
@dataclass(frozen=True)
class Limit:
    """One monitored quantity's levels.

    Attributes
    ----------
    quantity : one of :data:`QUANTITIES` (``knee_contact_normal``, ``knee_contact_tangential``,
        ``acl``, ``pcl``, ``muscle``, ``torque``).
    unit : ``N`` or ``BW`` (knee, cruciates), ``N`` or ``F/F_max`` (muscle), ``N m`` (torque).
    target : the muscle (``muscle``: a name of the model's muscle set, or ``*`` for every
        muscle) or the coordinate (``torque``); empty for the knee quantities.
    warning, stop : levels on ``|value|`` [unit] (``inf``: none).
    rate_warning, rate_stop : levels on ``|d value / dt|`` [unit/s] (``inf``: none).
    hysteresis : the release fraction of this limit (``None``: the profile's).
    """

    quantity: str
    unit: str
    target: str = ""
    warning: float = math.inf
    stop: float = math.inf
    rate_warning: float = math.inf
    rate_stop: float = math.inf
    hysteresis: float | None = None

    def names(self, muscles: Sequence[str]) -> list[str]:
        """The channel names this limit expands to (``*`` gives one per muscle)."""
        if self.quantity == "muscle":
            kind = "force" if self.unit == "N" else "activation"
            targets = list(muscles) if self.target == "*" else [self.target]
            return [f"{m}_{kind}" for m in targets]
        if self.quantity == "torque":
            return [f"{self.target}_torque"]
        return [self.quantity]


@dataclass(frozen=True)
class PatientProfile:
    """A patient's limits (see the module documentation; file format :func:`load_profile`).

    Attributes
    ----------
    limits : the :class:`Limit` entries.
    patient : a label (no identifying data is needed).
    body_mass_kg : the patient's mass [kg] (needed by limits in ``BW``; BW = m g [N]).
    hysteresis : release fraction of every level, ``R = L (1 - hysteresis)`` [-], in [0, 1).
    hold_s : hold time [s] >= 0: an alarm lasts at least this long after its quantity fell
        below the release level.
    sample_period_s : the samples' period [s]: stamps over 100 periods apart on three
        ticks in a row raise the clock alarm (give the stream's or file's own period: a
        5 Hz file against the default 0.001 s is a clock stop); and the rate's time step
        when the ticks' time stamps do not advance
        or advance by less than half of it (stamps bunched after a stall of the sender: a rate
        over microseconds would be the delivery's jitter, not the load's; at 1 kHz 372 of 5000
        replayed samples stopped on rate alone). Set it to the stream's period.
    tick_budget_us : a tick slower than this is an overrun [us] (``inf``: not checked).
    on_overrun : ``stop``, ``warning`` or ``ignore``.
    on_flag : per estimator flag name (:data:`limb.conventions.FLAGS`) the level a flagged
        sample raises (``stop``, ``warning``, ``ignore``); flags not named: ``stop``.
    """

    limits: tuple[Limit, ...]
    patient: str = ""
    body_mass_kg: float | None = None
    hysteresis: float = 0.05
    hold_s: float = 0.05
    sample_period_s: float = 0.001
    tick_budget_us: float = math.inf
    on_overrun: str = "warning"
    on_flag: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_profile(self, "profile")
        # every flag named (the default 'stop' made explicit), so equal profiles compare equal
        object.__setattr__(self, "on_flag", {name: self.on_flag.get(name, "stop")
                                             for name in FLAGS})

    @property
    def body_weight_N(self) -> float | None:
        """Body weight [N] (``None`` without a mass)."""
        return None if self.body_mass_kg is None else self.body_mass_kg * GRAVITY

    def flag_action(self, flag: str) -> str:
        """What a sample with estimator flag ``flag`` raises (default ``stop``)."""
        return self.on_flag.get(flag, "stop")

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready file content (levels that are not set are left out)."""
        def num(x: float) -> float | None:
            return None if not math.isfinite(x) else float(x)

        limits = []
        for lim in self.limits:
            d: dict[str, Any] = {"quantity": lim.quantity, "unit": lim.unit}
            if lim.quantity == "muscle":
                d["muscle"] = lim.target
            elif lim.quantity == "torque":
                d["coordinate"] = lim.target
            for k in ("warning", "stop", "rate_warning", "rate_stop"):
                v = num(getattr(lim, k))
                if v is not None:
                    d[k] = v
            if lim.hysteresis is not None:
                d["hysteresis"] = lim.hysteresis
            limits.append(d)
        out: dict[str, Any] = {
            "format": PROFILE_FORMAT, "format_version": PROFILE_FORMAT_VERSION,
            "patient": self.patient,
            "units": {"force": "N or BW (body weight)", "activation": "F/F_max",
                      "torque": "N m", "rate": "unit/s", "time": "s", "budget": "us"},
        }
        if self.body_mass_kg is not None:
            out["body_mass_kg"] = self.body_mass_kg
        out.update({"hysteresis": self.hysteresis, "hold_s": self.hold_s,
                    "sample_period_s": self.sample_period_s})
        if math.isfinite(self.tick_budget_us):
            out["tick_budget_us"] = self.tick_budget_us
        out["on_overrun"] = self.on_overrun
        out["on_flag"] = {name: self.flag_action(name) for name in FLAGS}
        out["limits"] = limits
        return out

    def sha256(self) -> str:
        """SHA-256 (hex) of the canonical JSON of :meth:`to_dict` (for records)."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


MAX_HOLD_S: Final[float] = 10.0
"""Longest hold time of an alarm [s] a profile takes (``hold_s``; 50 was 50 ms typed as
seconds: every alarm held for 50 s)."""


PROFILE_KEYS: Final[frozenset[str]] = frozenset({
    "format", "format_version", "patient", "units", "body_mass_kg", "hysteresis", "hold_s",
    "sample_period_s", "tick_budget_us", "on_overrun", "on_flag", "limits", "note"})
"""The keys of a profile file (another is refused: a misspelt ``tick_budget_ms`` turned the
overrun check off)."""
MAX_SAMPLE_PERIOD_S: Final[float] = 1.0
"""Longest ``sample_period_s`` a profile takes [s] (1000 was a period in milliseconds)."""
MAX_LEVEL: Final[dict[str, float]] = {"BW": 20.0, "F/F_max": 5.0, "N m": 2000.0}
"""The highest level a limit takes in its unit (a knee contact of 2100 "BW" was meant in N, an
F/F_max of 80 in percent: the monitor never alarmed)."""


def _fail(where: str, msg: str) -> DataFileError:
    return DataFileError(f"{where}: {msg}")


def _check_profile(p: PatientProfile, where: str) -> None:
    if not p.limits:
        raise _fail(where, "'limits' is empty; give at least one limit, e.g. {\"quantity\": "
                    "\"knee_contact_normal\", \"unit\": \"BW\", \"warning\": 2.5, \"stop\": 3}")
    if not (0.0 <= p.hysteresis < 1.0):
        raise _fail(where, f"hysteresis {p.hysteresis!r} must be a fraction in [0, 1) of each "
                    "level (e.g. 0.05)")
    if not (0.0 <= p.hold_s <= MAX_HOLD_S):
        raise _fail(where, f"hold_s {p.hold_s!r} must be a time in [0, {MAX_HOLD_S:g}] s (e.g. "
                    "0.05; a time in milliseconds? give seconds)")
    if not (0.0 < p.sample_period_s <= MAX_SAMPLE_PERIOD_S):
        raise _fail(where, f"sample_period_s {p.sample_period_s!r} must be in (0, "
                    f"{MAX_SAMPLE_PERIOD_S:g}] s (e.g. 0.001 for 1 kHz; a period in "
                    "milliseconds? give seconds)")
    if not (p.tick_budget_us > 0.0):
        raise _fail(where, f"tick_budget_us {p.tick_budget_us!r} must be > 0 [us] (leave it "
                    "out for no budget)")
    if p.on_overrun not in ACTIONS:
        raise _fail(where, f"on_overrun {p.on_overrun!r} must be one of: {', '.join(ACTIONS)}")
    for name, act in p.on_flag.items():
        if name not in FLAGS:
            raise _fail(where, f"on_flag names unknown flag {name!r}; valid flags are: "
                        f"{', '.join(FLAGS)}")
        if act not in ACTIONS:
            raise _fail(where, f"on_flag {name} = {act!r} must be one of: "
                        f"{', '.join(ACTIONS)}")
    if p.body_mass_kg is not None and not (0.0 < p.body_mass_kg < 1000.0):
        raise _fail(where, f"body_mass_kg {p.body_mass_kg!r} must be in (0, 1000) [kg]")
    for i, lim in enumerate(p.limits):
        at = f"limits[{i}]"
        if lim.quantity not in QUANTITIES:
            raise _fail(where, f"{at}: quantity {lim.quantity!r} is unknown; valid quantities "
                        f"are: {', '.join(QUANTITIES)}")
        units = QUANTITIES[lim.quantity][0]
        if lim.unit not in units:
            raise _fail(where, f"{at}: unit {lim.unit!r} of {lim.quantity} must be one of: "
                        f"{', '.join(units)}")
        if lim.unit == "BW" and p.body_mass_kg is None:
            raise _fail(where, f"{at}: a limit in BW needs 'body_mass_kg' in the profile (or "
                        "give the limit in N)")
        if lim.quantity in ("muscle", "torque") and not lim.target:
            key = "muscle" if lim.quantity == "muscle" else "coordinate"
            raise _fail(where, f"{at}: a {lim.quantity} limit needs '{key}' (a name"
                        + (", or '*' for every muscle)" if key == "muscle" else ")"))
        levels = (lim.warning, lim.stop, lim.rate_warning, lim.rate_stop)
        if any(not (v > 0.0) for v in levels):
            raise _fail(where, f"{at}: levels warning, stop, rate_warning, rate_stop "
                        f"{[v for v in levels]} must be > 0 (leave a level out for none)")
        top = MAX_LEVEL.get(lim.unit)
        high = [v for v in (lim.warning, lim.stop) if math.isfinite(v)]
        if top is not None and high and max(high) > top:
            hint = {"BW": "a level in N? give \"unit\": \"N\"",
                    "F/F_max": "a percentage? give the fraction, e.g. 0.8",
                    "N m": "a torque in N mm? give N m"}[lim.unit]
            raise _fail(where, f"{at}: {lim.quantity} level {max(high):g} {lim.unit} is above "
                        f"the {top:g} {lim.unit} a {lim.unit} limit takes ({hint})")
        if all(math.isinf(v) for v in levels):
            raise _fail(where, f"{at}: {lim.quantity} has no level; give warning, stop, "
                        "rate_warning or rate_stop")
        if ((math.isfinite(lim.warning) and lim.warning > lim.stop)
                or (math.isfinite(lim.rate_warning) and lim.rate_warning > lim.rate_stop)):
            raise _fail(where, f"{at}: warning levels ({lim.warning:g}, {lim.rate_warning:g}) "
                        f"must not exceed the stop levels ({lim.stop:g}, {lim.rate_stop:g})")
        if lim.hysteresis is not None and not (0.0 <= lim.hysteresis < 1.0):
            raise _fail(where, f"{at}: hysteresis {lim.hysteresis!r} must be in [0, 1)")


def _num(d: Mapping[str, Any], key: str, where: str, default: float) -> float:
    v = d.get(key, default)
    if v is None:
        return default
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _fail(where, f"{key} {v!r} must be a number")
    return float(v)


def profile_from_dict(d: Mapping[str, Any], where: str = "profile") -> PatientProfile:
    """A :class:`PatientProfile` from the file content (see :func:`load_profile`)."""
    if not isinstance(d, Mapping):
        raise _fail(where, "the file must hold one JSON object")
    if d.get("format") != PROFILE_FORMAT:
        raise ArtefactError(f"{where}: format {d.get('format')!r} is not a patient profile "
                            f"(expected \"format\": \"{PROFILE_FORMAT}\"); start from 'limb "
                            "monitor --example-profile FILE'", "mismatch")
    version = d.get("format_version")
    if isinstance(version, str) and version.strip() == str(PROFILE_FORMAT_VERSION):
        raise _fail(where, f"format_version {version!r} is a string; write the number: "
                    f"\"format_version\": {PROFILE_FORMAT_VERSION}")
    if version != PROFILE_FORMAT_VERSION:
        raise ArtefactError(f"{where}: format_version {version!r} is not supported (this limb "
                            f"reads {PROFILE_FORMAT_VERSION}); rewrite it from 'limb monitor "
                            "--example-profile FILE'", "version")
    extra = sorted(set(d) - PROFILE_KEYS)
    if extra:
        import difflib

        near = difflib.get_close_matches(extra[0], sorted(PROFILE_KEYS), n=1)
        raise _fail(where, f"unknown key {extra[0]!r}"
                    + (f" (did you mean {near[0]!r}?)" if near else "")
                    + f"; valid keys are: {', '.join(sorted(PROFILE_KEYS))}")
    raw = d.get("limits")
    if not isinstance(raw, list):
        raise _fail(where, "'limits' must be a list of limits")
    limits = []
    for i, e in enumerate(raw):
        at = f"{where}: limits[{i}]"
        if not isinstance(e, Mapping):
            raise _fail(at, "must be an object")
        known = {"quantity", "unit", "muscle", "coordinate", "warning", "stop", "rate_warning",
                 "rate_stop", "hysteresis", "note"}
        extra = sorted(set(e) - known)
        if extra:
            raise _fail(at, f"unknown key {extra[0]!r}; valid keys are: {', '.join(sorted(known))}")
        q = str(e.get("quantity", ""))
        target = str(e.get("muscle", "") if q == "muscle" else e.get("coordinate", "")
                     if q == "torque" else "")
        h = e.get("hysteresis")
        limits.append(Limit(q, str(e.get("unit", "")), target,
                            _num(e, "warning", at, math.inf), _num(e, "stop", at, math.inf),
                            _num(e, "rate_warning", at, math.inf),
                            _num(e, "rate_stop", at, math.inf),
                            None if h is None else _num(e, "hysteresis", at, 0.0)))
    on_flag = d.get("on_flag", {})
    if not isinstance(on_flag, Mapping):
        raise _fail(where, "'on_flag' must be an object {flag name: stop|warning|ignore}")
    mass = d.get("body_mass_kg")
    try:
        return PatientProfile(
            tuple(limits), str(d.get("patient", "")),
            None if mass is None else _num(d, "body_mass_kg", where, 0.0),
            _num(d, "hysteresis", where, 0.05), _num(d, "hold_s", where, 0.05),
            _num(d, "sample_period_s", where, 0.001),
            _num(d, "tick_budget_us", where, math.inf), str(d.get("on_overrun", "warning")),
            {str(k): str(v) for k, v in on_flag.items()})
    except DataFileError as exc:  # name the file, not "profile"
        raise DataFileError(str(exc).replace("profile: ", f"{where}: ", 1)) from None


def load_profile(path: str | Path) -> PatientProfile:
    """Read a patient profile file.

    The file is one JSON object::

        {"format": "limb-patient-profile", "format_version": 1, "patient": "P01",
         "body_mass_kg": 72, "hysteresis": 0.05, "hold_s": 0.05, "sample_period_s": 0.001,
         "tick_budget_us": 1000, "on_overrun": "warning",
         "on_flag": {"out_of_band": "warning", ...},
         "limits": [{"quantity": "knee_contact_normal", "unit": "BW", "warning": 2.5,
                     "stop": 3.0, "rate_stop": 40},
                    {"quantity": "muscle", "muscle": "*", "unit": "F/F_max", "stop": 1.0},
                    {"quantity": "torque", "coordinate": "knee_flexion", "unit": "N m",
                     "stop": 120}, ...]}

    Parameters
    ----------
    path : the profile file (``.json``; ``limb monitor --example-profile FILE`` writes one).

    Returns
    -------
    :class:`PatientProfile` : the limits, checked.

    Raises
    ------
    DataFileError : unreadable file, bad JSON, or a value outside its range (one line naming
        the key, the value and what is allowed).
    ArtefactError : not a patient profile (``mismatch``) or another format version
        (``version``).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise DataFileError(f"{p}: cannot read the patient profile ({exc.strerror or exc}); "
                            "give an existing file ('limb monitor --example-profile FILE' "
                            "writes one)") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataFileError(f"{p}: not JSON ({exc.msg} at line {exc.lineno} column "
                            f"{exc.colno}); fix the file") from None
    return profile_from_dict(d, str(p))


def save_profile(path: str | Path, profile: PatientProfile) -> None:
    """Write ``profile`` (atomically) as :func:`load_profile` reads it."""
    from limb.io.atomic import atomic_write

    atomic_write(path, json.dumps(profile.to_dict(), indent=2) + "\n")


def example_profile() -> PatientProfile:
    """An example profile (illustrative levels for a 70 kg adult in a slow squat: edit them for
    the patient; they are not clinical recommendations)."""
    return PatientProfile(
        (Limit("knee_contact_normal", "BW", warning=2.5, stop=3.0, rate_stop=60.0),
         Limit("knee_contact_tangential", "N", warning=300.0, stop=450.0),
         Limit("acl", "N", warning=250.0, stop=400.0),
         Limit("pcl", "N", warning=250.0, stop=400.0),
         Limit("muscle", "F/F_max", "*", warning=0.8, stop=1.0),
         Limit("torque", "N m", "knee_flexion", warning=90.0, stop=120.0, rate_stop=2000.0)),
        patient="example", body_mass_kg=70.0, hysteresis=0.05, hold_s=0.05,
        sample_period_s=0.001, tick_budget_us=1000.0, on_overrun="warning",
        # bounds is informational (the closed form's unbounded forces): not an alarm
        on_flag={"out_of_band": "ignore", "bounds": "ignore"})


# ----------------------------------------------------------------------------- the kernel
_NARR: Final[int] = 11  # arrays in the kernel's address list


@intrinsic
def _pointer(typingctx, addr):  # type: ignore[no-untyped-def]
    """An int64 address as a ``void*`` (for ``numba.carray``)."""
    if not isinstance(addr, types.Integer):
        return None

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(addr), codegen


@numba.njit(cache=True, nogil=True, inline="always")
def _v1(a, j):  # type: ignore[no-untyped-def]
    """Array ``j`` of the address list ``a`` (addresses, then two extents per array), 1-d."""
    return numba.carray(_pointer(a[j]), (a[_NARR + 2 * j],), np.float64)  # type: ignore[call-arg]


@numba.njit(cache=True, nogil=True, inline="always")
def _v2(a, j):  # type: ignore[no-untyped-def]
    """Array ``j`` of the address list ``a``, 2-d."""
    return numba.carray(_pointer(a[j]), (a[_NARR + 2 * j], a[_NARR + 2 * j + 1]),  # type: ignore[call-arg]
                        np.float64)

@numba.njit(cache=True, nogil=True, inline="always")
def _latch(x, level, release, t, hold, st, i, j):  # type: ignore[no-untyped-def]
    """One level's latch (module documentation); ``st[i, j]`` on, ``st[i, j + 1]`` t_hi.
    A NaN ``x`` leaves the latch as it is."""
    if x != x:
        return st[i, j] != 0.0
    if x > level:
        st[i, j] = 1.0
        st[i, j + 1] = t
    elif st[i, j] != 0.0:
        if x > release:
            st[i, j + 1] = t
        elif t - st[i, j + 1] >= hold:
            st[i, j] = 0.0
    return st[i, j] != 0.0


@numba.njit(cache=True, nogil=True)
def check_kernel(a, t, flags, time_us):  # type: ignore[no-untyped-def]
    """All limits of one tick (see the module documentation). ``a`` (int64): the addresses of
    forces, activations, knee, tau, cfg, state, special state, par, margins, rate margins,
    res, then two extents per array (:class:`Monitor` builds it: one array argument, so the
    call unboxes one array); ``t`` [s], the estimator's ``flags``, the tick's ``time_us``
    [us]. Writes the level and reasons into ``res``; returns the reasons."""
    src0 = _v1(a, 0)
    src1 = _v1(a, 1)
    src2 = _v1(a, 2)
    src3 = _v1(a, 3)
    cfg = _v2(a, 4)
    st = _v2(a, 5)
    sp = _v2(a, 6)
    par = _v1(a, 7)
    margins = _v1(a, 8)
    rmargins = _v1(a, 9)
    res = _v1(a, 10)
    hold = par[_P_HOLD]
    dt = t - res[_R_LAST_T]
    # stamps far slower than the period, tick after tick (time in ms): the clock alarm
    if dt > CLOCK_GAP_PERIODS * par[_P_PERIOD]:
        sp[4, 0] += 1.0
    else:
        sp[4, 0] = 0.0
    if not dt >= 0.5 * par[_P_PERIOD]:
        dt = par[_P_PERIOD]  # (stamps that did not advance, or bunched after a stall)
    res[_R_LAST_T] = t
    level = 0
    reasons = 0
    nan = False
    for i in range(cfg.shape[0]):
        k = int(cfg[i, _C_KIND])
        j = int(cfg[i, _C_IDX])
        if k == 0:
            v = src0[j]
        elif k == 1:
            v = src1[j]
        elif k == 2:
            v = src2[j]
        else:
            v = src3[j]
        v = v * cfg[i, _C_SCALE]
        x = abs(v)
        margins[i] = cfg[i, _C_MLEVEL] - x
        h = 1.0 - cfg[i, _C_HYST]
        if not (x <= cfg[i, _C_QUIET] and st[i, 1] == 0.0 and st[i, 3] == 0.0):
            # near or above a level, an alarm on, or NaN: the latches (else they stay off)
            if x != x:
                nan = True
            bit = int(cfg[i, _C_BIT])
            w, sl = cfg[i, _C_WARN], cfg[i, _C_STOP]
            on_w = _latch(x, w, w * h, t, hold, st, i, 1)
            on_s = _latch(x, sl, sl * h, t, hold, st, i, 3)
            if on_s:
                level = ALARM_STOP
                reasons |= bit
            elif on_w:
                reasons |= bit
                if level < 1:
                    level = 1
        prev = st[i, _S_PREV]
        st[i, _S_PREV] = v
        if cfg[i, _C_RATED] != 0.0:
            rw, rs = cfg[i, _C_RWARN], cfg[i, _C_RSTOP]
            r = abs(v - prev) / dt  # NaN when either is NaN: the latches keep their state
            on_w = _latch(r, rw, rw * h, t, hold, st, i, 5)
            on_s = _latch(r, rs, rs * h, t, hold, st, i, 7)
            rmargins[i] = (rs if rs < np.inf else rw) - r
            if on_s:
                level = 2
                reasons |= ALARM_RATE
            elif on_w:
                reasons |= ALARM_RATE
                if level < 1:
                    level = 1
    # the special channels: flagged sample (0 warn, 1 stop), nonfinite output (2), overrun (3)
    fl = int(flags)
    xw = 1.0 if fl & int(par[_P_FWARN]) else 0.0
    xs = 1.0 if fl & int(par[_P_FSTOP]) else 0.0
    if _latch(xs, 0.5, 0.5, t, hold, sp, 0, 0):
        level = 2
        reasons |= ALARM_FLAGGED
    if _latch(xw, 0.5, 0.5, t, hold, sp, 1, 0):
        reasons |= ALARM_FLAGGED
        if level < 1:
            level = 1
    if _latch(1.0 if nan else 0.0, 0.5, 0.5, t, hold, sp, 2, 0):
        level = 2
        reasons |= ALARM_NONFINITE
    ov = int(par[_P_OVERRUN])
    if ov > 0 and _latch(1.0 if time_us > par[_P_BUDGET] else 0.0, 0.5, 0.5, t, hold, sp, 3, 0):
        reasons |= ALARM_OVERRUN
        if level < ov:
            level = ov
    if par[_P_ATTACHED] == 0.0:
        level = 2
        reasons |= ALARM_UNATTACHED
    if sp[4, 0] >= 3.0:
        level = 2
        reasons |= ALARM_CLOCK
    res[_R_LEVEL] = level
    res[_R_REASONS] = reasons
    return reasons


def _entry_point() -> Any:
    """:func:`check_kernel` compiled for ``(int64[:], float, int, float)``, called without
    numba's type dispatch (0.1 us less per tick here); the dispatcher if that is not
    available."""
    sig = (types.Array(types.int64, 1, "C"), types.float64, types.int64, types.float64)
    try:
        check_kernel.compile(sig)
        return check_kernel.overloads[sig].entry_point  # type: ignore[attr-defined]
    except Exception:  # pragma: no cover - another numba: the dispatcher is as exact
        return check_kernel


# ----------------------------------------------------------------------------- the monitor
@dataclass(frozen=True)
class MonitorState:
    """The monitor's outputs of the last tick: views on its buffers, updated in place.

    Attributes
    ----------
    res : (3,) ``[level, reasons, time of the last tick [s]]`` (floats holding integers).
    margins : (channels,) stop level (else warning level) minus ``|value|`` [limit unit];
        negative: crossed; NaN: not a number.
    rate_margins : (channels,) the same for the rate [unit/s] (NaN: no rate level or no
        previous tick).
    names : the channel names (:meth:`Limit.names`), in the order of the margins.
    units : each channel's unit.
    """

    res: FloatArray
    margins: FloatArray
    rate_margins: FloatArray
    names: tuple[str, ...]
    units: tuple[str, ...]

    @property
    def level(self) -> int:
        """The alarm level (0 ok, 1 warning, 2 stop)."""
        return int(self.res[_R_LEVEL])

    @property
    def reasons(self) -> int:
        """The alarm reason bits (:data:`limb.conventions.ALARMS`)."""
        return int(self.res[_R_REASONS])


class Monitor:
    """The safety monitor of a :class:`PatientProfile` (see the module documentation).

    Parameters
    ----------
    profile : the patient's limits (or a path to a profile file).
    muscles, coordinates : the model's muscle and coordinate names (the order of the result's
        ``forces`` and ``tau``). A :class:`online.session.Session` attaches them itself
        (:meth:`attach`); a monitor that was never attached reports a stop alarm
        (``unattached``) on every tick.

    Raises
    ------
    UnknownNameError : a limit names a muscle or coordinate the model does not have.
    """

    def __init__(self, profile: PatientProfile | str | Path, *,
                 muscles: Sequence[str] | None = None,
                 coordinates: Sequence[str] | None = None):
        self.profile = profile if isinstance(profile, PatientProfile) else \
            load_profile(profile)
        self._bound: object = None
        self._cfg = np.zeros((0, _NCFG))
        self.state = MonitorState(np.zeros(3), np.zeros(0), np.zeros(0), (), ())
        self._attached = False
        self._par = np.zeros(7)
        self._sp = np.zeros((5, 2))
        self._st = np.zeros((0, _NST))
        self._src = [np.zeros(1)] * 4
        self._pack(self._src)
        self._kernel = check_kernel
        if muscles is not None and coordinates is not None:
            self.attach(muscles, coordinates)

    # -------------------------------------------------------------- set-up (not per tick)
    def attach(self, muscles: Sequence[str], coordinates: Sequence[str]) -> None:
        """Resolve the limits on a model's names and allocate the monitor's arrays (resets its
        state).

        Parameters
        ----------
        muscles : the model's muscle names, in the force columns' order.
        coordinates : the model's coordinate names, in the torque columns' order.

        Raises
        ------
        UnknownNameError : a muscle or coordinate the model does not have.
        InputError : two limits on the same channel.
        """
        from limb.errors import UnknownNameError

        p = self.profile
        muscles, coordinates = tuple(muscles), tuple(coordinates)
        bw = p.body_weight_N
        rows: list[list[float]] = []
        names: list[str] = []
        units: list[str] = []
        for lim in p.limits:
            scale = 1.0 / bw if (lim.unit == "BW" and bw is not None) else 1.0
            bit = QUANTITIES[lim.quantity][1]
            hyst = p.hysteresis if lim.hysteresis is None else lim.hysteresis
            if lim.quantity == "muscle":
                if lim.target != "*" and lim.target not in muscles:
                    raise UnknownNameError("muscle", lim.target, muscles)
                idx = range(len(muscles)) if lim.target == "*" else \
                    [muscles.index(lim.target)]
                kinds = [(_FORCES if lim.unit == "N" else _ACT, j) for j in idx]
            elif lim.quantity == "torque":
                if lim.target not in coordinates:
                    raise UnknownNameError("coordinate", lim.target, coordinates)
                kinds = [(_TAU, coordinates.index(lim.target))]
            else:
                kinds = [(_KNEE, _KNEE_INDEX[lim.quantity])]
            for (kind, j), nm in zip(kinds, lim.names(muscles), strict=True):
                if nm in names:  # a '*' limit and a named one on the same muscle: the named
                    k = names.index(nm)  # one wins (a later entry overrides an earlier one)
                    del rows[k], names[k], units[k]
                quiet = min(lim.warning, lim.stop) * (1.0 - hyst)
                mlevel = lim.stop if math.isfinite(lim.stop) else lim.warning
                rated = math.isfinite(lim.rate_warning) or math.isfinite(lim.rate_stop)
                rows.append([kind, j, scale, lim.warning, lim.stop, lim.rate_warning,
                             lim.rate_stop, bit, hyst, quiet, mlevel, float(rated)])
                names.append(nm)
                units.append(lim.unit)
        self._cfg = np.array(rows, dtype=np.float64).reshape(-1, _NCFG)
        n = self._cfg.shape[0]
        self._st = np.zeros((n, _NST))
        self._st[:, _S_PREV] = np.nan
        self._sp = np.zeros((5, 2))
        warn = stop = 0
        for name, bit in FLAGS.items():
            act = p.flag_action(name)
            if act == "stop":
                stop |= bit
            elif act == "warning":
                warn |= bit
        self._par = np.array([p.hold_s, p.sample_period_s, p.tick_budget_us, warn, stop,
                              ACTIONS[p.on_overrun] if math.isfinite(p.tick_budget_us) else 0,
                              1.0])
        res = np.array([0.0, 0.0, -np.inf])
        self.state = MonitorState(res, np.full(n, np.nan), np.full(n, np.nan), tuple(names),
                                  tuple(units))
        self._attached = True
        self._bound = None
        self._pack(self._src)
        self._kernel = _entry_point()

    def reset(self) -> None:
        """Forget the latches and the previous tick (a new trial)."""
        self._st[:] = 0.0
        self._st[:, _S_PREV] = np.nan
        self._sp[:] = 0.0
        self.state.res[:] = (0.0, 0.0, -np.inf)
        self.state.margins.fill(np.nan)
        self.state.rate_margins.fill(np.nan)

    def _pack(self, src: Sequence[np.ndarray]) -> None:
        arrays = [*src, self._cfg, self._st, self._sp, self._par, self.state.margins,
                  self.state.rate_margins, self.state.res]
        for arr in arrays:
            if arr.dtype != np.float64 or not arr.flags["C_CONTIGUOUS"]:
                raise InputError("Monitor: every monitored array must be C-contiguous "
                                 f"float64, got {arr.dtype}")
        self._keep = arrays  # the addresses stay valid while these live
        addr = np.zeros(3 * _NARR, dtype=np.int64)
        for j, arr in enumerate(arrays):
            addr[j] = arr.ctypes.data
            addr[_NARR + 2 * j:_NARR + 2 * j + arr.ndim] = arr.shape
        self._addr = addr

    def _bind(self, step: StepResult) -> None:
        src = [np.ascontiguousarray(step.forces, dtype=np.float64),
               np.ascontiguousarray(step.activations, dtype=np.float64),
               np.ascontiguousarray(step.knee, dtype=np.float64),
               np.ascontiguousarray(step.tau, dtype=np.float64)]
        if any(a is not b for a, b in zip(src, (step.forces, step.activations, step.knee,
                                                 step.tau), strict=True)):
            self._bound = None  # copies: bind again next tick
        else:
            self._bound = step
        if self._attached and (self._cfg.shape[0] and not self._fits(src)):
            self._par[_P_ATTACHED] = 0.0  # names that do not fit the arrays: never silent
        self._src = src
        self._pack(src)

    def _fits(self, src: Sequence[np.ndarray]) -> bool:
        k = self._cfg[:, _C_KIND].astype(np.intp)
        j = self._cfg[:, _C_IDX].astype(np.intp)
        return all(bool(np.all(j[k == kind] < src[kind].size)) for kind in range(4))

    # -------------------------------------------------------------- per tick
    def check(self, result: SessionResult) -> int:
        """Judge one result (bounded time, never raises). The level and margins are in
        :attr:`state`.

        Parameters
        ----------
        result : the tick's :class:`~online.session.SessionResult`.

        Returns
        -------
        int : the alarm reason bits (:data:`limb.conventions.ALARMS`).
        """
        step = result.step
        if step is not self._bound:
            self._bind(step)
        return self._kernel(self._addr, result.time, step.flags,  # type: ignore[no-any-return]
                            step.time_us)

    def check_step(self, step: StepResult, t: float) -> int:
        """:meth:`check` for an estimator result alone.

        Parameters
        ----------
        step : the estimator's :class:`~online.results.StepResult`.
        t : its time [s].

        Returns
        -------
        int : the alarm reason bits.
        """
        if step is not self._bound:
            self._bind(step)
        return self._kernel(self._addr, t, step.flags,  # type: ignore[no-any-return]
                            step.time_us)

    @property
    def level(self) -> int:
        """The last tick's alarm level."""
        return self.state.level

    @property
    def names(self) -> tuple[str, ...]:
        """The monitored channels (:meth:`Limit.names`)."""
        return self.state.names

    def levels(self) -> FloatArray:
        """Each channel's levels.

        Returns
        -------
        (channels, 4) : ``[warning, stop, rate_warning, rate_stop]`` in the channel's unit
            (``inf``: none; a copy).
        """
        return self._cfg[:, [_C_WARN, _C_STOP, _C_RWARN, _C_RSTOP]].copy()


# ----------------------------------------------------------------------------- a whole record
@dataclass(frozen=True, eq=False)
class MonitorRecord:
    """The monitor's outputs over a record (:func:`monitor_record`): one row per tick.

    Attributes
    ----------
    time : (N,) [s].
    level : (N,) alarm levels (0 ok, 1 warning, 2 stop).
    reasons : (N,) alarm reason bits (:data:`limb.conventions.ALARMS`).
    flags : (N,) the estimator's flags of each row.
    margins, rate_margins : (N, channels) as :class:`MonitorState` [limit unit], [unit/s].
    names, units : the channels.
    rated : (channels,) which channels have a rate level.
    """

    time: FloatArray
    level: NDArray[np.int64]
    reasons: NDArray[np.int64]
    flags: NDArray[np.int64]
    margins: FloatArray
    rate_margins: FloatArray
    names: tuple[str, ...]
    units: tuple[str, ...]
    rated: NDArray[np.bool_]

    def columns(self) -> tuple[list[str], FloatArray]:
        """Labels and data for ``alarms.csv``: ``alarm_level``, ``alarm_reasons``, ``flags``,
        ``margin_<channel>_<unit>``, ``rate_margin_<channel>_<unit>_per_s`` (channels with a
        rate level)."""
        labels = ["alarm_level", "alarm_reasons", "flags"]
        labels += [f"margin_{n}_{UNITS[u]}" for n, u in zip(self.names, self.units,
                                                            strict=True)]
        labels += [f"rate_margin_{n}_{UNITS[u]}_per_s"
                   for n, u, r in zip(self.names, self.units, self.rated, strict=True) if r]
        data = np.hstack([self.level[:, None].astype(float), self.reasons[:, None].astype(float),
                          self.flags[:, None].astype(float), self.margins,
                          self.rate_margins[:, self.rated]])
        return labels, data


def monitor_record(monitor: Monitor, time: FloatArray, forces: FloatArray,
                   activations: FloatArray, knee: FloatArray, tau: FloatArray,
                   flags: NDArray[np.int64], time_us: FloatArray | None = None
                   ) -> MonitorRecord:
    """Run ``monitor`` (attached) over a recorded trial, tick by tick (the same kernel as in the
    loop; the monitor is :meth:`Monitor.reset` first).

    Parameters
    ----------
    time : (N,) [s]; forces, activations : (N, m) [N], [-]; knee : (N, 4) [N]
        (:data:`online.knee.KNEE_COLUMNS`); tau : (N, n) [N m]; flags : (N,) estimator flags;
    time_us : (N,) tick times [us] (``None``: no overrun check, 0).

    Raises
    ------
    InputError : shapes that disagree.
    """
    from online.results import StepResult

    N = time.shape[0]
    m = forces.shape[1] if forces.ndim == 2 else -1
    if (forces.shape != (N, m) or activations.shape != (N, m) or knee.shape != (N, 4)
            or tau.ndim != 2 or tau.shape[0] != N or flags.shape != (N,)):
        raise InputError(f"monitor_record: time ({N},), forces and activations (N, m), knee "
                         f"(N, 4), tau (N, n), flags (N,); got {forces.shape}, "
                         f"{activations.shape}, {knee.shape}, {tau.shape}, {flags.shape}")
    step = StepResult(np.zeros(m), np.zeros(m), np.zeros(tau.shape[1]), np.zeros(tau.shape[1]),
                      np.zeros(4), 0, 0.0)
    monitor.reset()
    st = monitor.state
    n = len(st.names)
    level = np.zeros(N, dtype=np.int64)
    reasons = np.zeros(N, dtype=np.int64)
    margins = np.full((N, n), np.nan)
    rates = np.full((N, n), np.nan)
    tu = np.zeros(N) if time_us is None else np.asarray(time_us, dtype=float)
    for i in range(N):
        step.forces[:] = forces[i]
        step.activations[:] = activations[i]
        step.knee[:] = knee[i]
        step.tau[:] = tau[i]
        step.flags = int(flags[i])
        step.time_us = float(tu[i])
        reasons[i] = monitor.check_step(step, float(time[i]))
        level[i] = st.level
        margins[i] = st.margins
        rates[i] = st.rate_margins
    lv = monitor.levels()
    rated = np.isfinite(lv[:, 2]) | np.isfinite(lv[:, 3])
    return MonitorRecord(np.asarray(time, dtype=float), level, reasons,
                         np.asarray(flags, dtype=np.int64), margins, rates, st.names,
                         st.units, rated)
