"""Conventions used everywhere in limb, stated once.

Units
    SI everywhere inside the package: metres, radians, newtons, newton-metres, seconds, kilograms.
    Degrees appear only at file boundaries (OpenSim ``inDegrees=yes`` storage files, CLI
    ``--range`` arguments, ``angle_deg`` CSV columns).

Frames
    OpenSim gait2392 body frames: x anterior, y superior, z to the right (lateral for the right
    leg). Gravity is ``-9.80665 m/s^2`` along the ground ``y`` axis.

Independent coordinates (right leg), anatomical signs
    ``hip_flexion`` (+ flexion), ``hip_adduction`` (+ adduction), ``hip_rotation``
    (+ internal rotation), ``knee_flexion`` (+ flexion), ``ankle_dorsiflexion``
    (+ dorsiflexion), ``subtalar_inversion`` (+ inversion).

    The mapping from OpenSim gait2392 names is :data:`OPENSIM_COORDINATES`: every coordinate
    keeps OpenSim's sign except the knee, whose ``knee_angle_r`` is negative in flexion.

Moment arms
    As in OpenSim: ``r = -dL/dq`` [m or m/rad], with L the musculotendon length. The muscle
    coefficient matrix of the paper is ``C = -(dL/dq)^T`` with shape (coordinates, muscles), so
    that the generalized muscle force is ``tau_Mus = C @ F`` for muscle tensions ``F >= 0``.

Generalized forces
    ``tau`` entries are expressed in the independent coordinates (N m per rad of the
    coordinate). The quasi-static balance is ``tau_Mus = -(tau_G + tau_Ext)``.

Knee internal forces
    Reported as the force the tibia receives, expressed in the tibial-plateau frame (the tibia
    body frame): ``knee_contact_normal_N`` > 0 is compression (femur pushes the tibia distally,
    along -y of the tibia), ``knee_contact_tangential_N`` > 0 pushes the tibia anteriorly (+x);
    ``acl_force_N`` / ``pcl_force_N`` > 0 is tension in the link. With a posterior tibial
    slope ``alpha`` (``--tibial-slope``; 0 by default) the plateau frame is the tibia frame
    turned by ``alpha`` about its z axis: normal ``(-sin alpha, cos alpha)``, anterior
    ``(cos alpha, sin alpha)`` in the tibia's x-y (the plateau descends posteriorly).
"""

from __future__ import annotations

import math
from typing import Final

from limb.errors import InputError

GRAVITY: Final[float] = 9.80665
"""Standard gravity [m/s^2]; applied along -y of the ground frame."""

TIBIAL_SLOPE_RANGE: Final[tuple[float, float]] = (math.radians(-5.0), math.radians(20.0))
"""Allowed posterior tibial slope of the plateau [rad]: native plateaus measure 0-15 deg on MR
(mean 5.7 deg medial, 5.6 deg lateral over 143 knees: Haddad et al. 2012, Acta Orthop Belg
78:757), tibial components are cut at 0-10 deg."""

SPECIFIC_TENSION: Final[float] = 0.61e6
"""Muscle specific tension [N/m^2] (61 N/cm^2, as OpenSim gait2392's documentation and
Delp 1990 use), so that the physiological cross-sectional area is ``A = F_max / sigma``."""

COORDINATES: Final[tuple[str, ...]] = (
    "hip_flexion",
    "hip_adduction",
    "hip_rotation",
    "knee_flexion",
    "ankle_dorsiflexion",
    "subtalar_inversion",
)
"""Independent coordinates of the right-leg limb, in the order used by every array."""

MAIN_COORDINATE: Final[str] = "knee_flexion"
"""The functional-DOF main variable."""

OPENSIM_COORDINATES: Final[dict[str, tuple[str, float]]] = {
    # limb name: (OpenSim gait2392 name, sign such that limb = sign * opensim)
    "hip_flexion": ("hip_flexion_r", 1.0),
    "hip_adduction": ("hip_adduction_r", 1.0),
    "hip_rotation": ("hip_rotation_r", 1.0),
    "knee_flexion": ("knee_angle_r", -1.0),
    "ankle_dorsiflexion": ("ankle_angle_r", 1.0),
    "subtalar_inversion": ("subtalar_angle_r", 1.0),
}

FROM_OPENSIM: Final[dict[str, tuple[str, float]]] = {
    os_name: (name, sign) for name, (os_name, sign) in OPENSIM_COORDINATES.items()
}


def deg(x: float) -> float:
    """Radians to degrees."""
    return x * 180.0 / math.pi


def rad(x: float) -> float:
    """Degrees to radians."""
    return x * math.pi / 180.0


# ----------------------------------------------------------------------------- per-sample flags
# A bit mask per output row of the force estimation (``flags`` column of ``limb estimate``,
# :attr:`online.results.StepResult.flags`): a sample is never dropped silently; its row carries
# the reasons it is not a plain result. Bits 20-21 are internal to the compiled tick. A NaN
# output always carries a flag: FLAG_NONFINITE / FLAG_IMPLAUSIBLE / FLAG_KNEE (nothing
# computed), FLAG_SOLVER (the solve, or any output, came out non-finite).

FLAG_NONFINITE: Final[int] = 1
"""A non-finite input (NaN/inf): the sample is skipped, its outputs are NaN."""
FLAG_OUT_OF_RANGE: Final[int] = 2
"""A coordinate is outside the model's range: coefficients computed directly."""
FLAG_OUT_OF_BAND: Final[int] = 4
"""Outside the table's functional-DOF band: coefficients computed directly."""
FLAG_INFEASIBLE: Final[int] = 8
"""The muscles cannot produce tau within their bounds: reserve torques were needed."""
FLAG_SOLVER: Final[int] = 16
"""The solver failed (singular C W C^T, or the QP did not converge)."""
FLAG_BOUNDS: Final[int] = 32
"""Closed form only: some force is negative or above F_max (the unbounded solution; above
F_max sets ``FLAG_OVERLOAD`` too)."""
FLAG_KNEE: Final[int] = 64
"""The knee reaction could not be split into compressive contact and cruciate tension, or the
four-bar could not close at this flexion."""

FLAG_CAPPED: Final[int] = 128
"""The solver reached its iteration cap (the bound on a tick's time): the least-residual
forces were returned (with ``FLAG_INFEASIBLE`` when they needed reserves)."""

FLAG_IMPLAUSIBLE: Final[int] = 256
"""An implausible input: a foot force above :data:`MAX_FOOT_FORCE`, a foot torque above
:data:`MAX_FOOT_TORQUE`, or (under a load of at least :data:`LOADED_FOOT_FORCE`) the point of
application farther than :data:`MAX_POINT_DISTANCE` from the foot (points in mm, a plate's
origin instead of the centre of pressure); a coordinate more than :data:`MAX_RANGE_EXCESS`
outside its range (degrees as radians); precomputed generalized forces (``tau_full``) with a
torque above :data:`MAX_FOOT_TORQUE` or a knee-translation force above :data:`MAX_FOOT_FORCE`
(N mm as N m); a dynamic sample's speed above
:data:`MAX_JOINT_SPEED` or acceleration above :data:`MAX_JOINT_ACCELERATION`; in a trial, a
foot force above :data:`MAX_FOOT_LOAD_BW` body weights or loads of the wrong scale
(:data:`TRIAL_LOAD_SCALE_BW`): the sample is skipped, its outputs are NaN."""

FLAG_EMG: Final[int] = 512
"""An input of the EMG-driven Hill model was substituted (an envelope above its maximum
saturated at 1, a NaN held, an angle outside its geometry's fitted range clamped: the Hill
model's own flags), or missing (a tick of an EMG-informed session without its envelopes: no
targets, NaN EMG activations), or paced wrong (an EMG-informed session's samples arriving at
another rate than its ``rate_hz``), or without signal (envelopes not normalised): the forces
stand, with those targets or without. A substituted envelope flags its own sample and the
samples its delay and the activation dynamics' settling carry it to
(:meth:`limb.ankle.params.ActivationParams.flag_span`: 14 at 100 Hz for the default
activation), in the tick and over a trial alike."""

FLAG_TENSION: Final[int] = 1024
"""The knee's contact normal force came out negative: the solution pulls the femur and tibia
apart (the closed form's pushing antagonists can do that). A contact cannot pull: the contact
columns of such rows are not a contact force (``FLAG_KNEE`` is set too)."""

EMG_NEGATIVE_TOLERANCE: Final[float] = 0.01
"""Normalised EMG envelopes in ``[-EMG_NEGATIVE_TOLERANCE, 0)`` [-] (a filter's undershoot)
are clipped to 0 unflagged; below it, above 1 or NaN the substitution is flagged ``FLAG_EMG``
(:meth:`limb.emgmodel.EmgModel.sanitise`, :func:`online.emg.emg_step`)."""

FLAG_OVERLOAD: Final[int] = 2048
"""Closed form only: a muscle force above its maximum (``F_max``, or with physiology its
force-length-velocity maximum): the muscles cannot carry this load as the model has them (a
bounded solver would need reserves: ``FLAG_INFEASIBLE``). ``FLAG_BOUNDS`` is set too; unlike
it, this one counts against ``ok``. The forces stand (the unbounded solution)."""

FLAGS: Final[dict[str, int]] = {
    "nonfinite": FLAG_NONFINITE, "out_of_range": FLAG_OUT_OF_RANGE,
    "out_of_band": FLAG_OUT_OF_BAND, "infeasible": FLAG_INFEASIBLE, "solver": FLAG_SOLVER,
    "bounds": FLAG_BOUNDS, "knee": FLAG_KNEE, "capped": FLAG_CAPPED,
    "implausible": FLAG_IMPLAUSIBLE, "emg": FLAG_EMG, "tension": FLAG_TENSION,
    "overload": FLAG_OVERLOAD}
"""Flag names (as in summaries and file headers) and their bits."""

FLAGS_SKIPPED: Final[int] = FLAG_NONFINITE | FLAG_IMPLAUSIBLE
"""Bits of a row whose inputs the estimator refused (non-finite or implausible): nothing is
computed for it (its outputs are NaN), so summaries of the outputs leave it out."""
FLAGS_INFORMATIONAL: Final[int] = FLAG_BOUNDS | FLAG_OUT_OF_BAND
"""Bits that describe a valid result rather than doubt it: ``bounds`` says the closed form's
(unbounded) forces leave [0, F_max], where a bounded solver would differ; ``out_of_band``
that the table did not serve the sample, whose coefficients were computed from the exact
geometry instead (slower, not less true). A row whose flags are only these counts as ``ok``
in summaries (:func:`online.trial.flag_counts`), as ``--strict`` accepts it (ux16 6: the
summary counted ``out_of_band`` against ``ok``, ``--strict`` passed it)."""

# ----------------------------------------------------------------------------- physical limits
# What a human foot can carry; beyond them the input is wrong (units, a bad channel), not a
# load: the sample is flagged FLAG_IMPLAUSIBLE and skipped (never a quiet result).

MAX_FOOT_FORCE: Final[float] = 15000.0
"""Largest plausible foot force [N]: ~15 body weights of 100 kg (landing from a jump peaks at
5-10 BW, running at 2-3 BW)."""
MAX_FOOT_TORQUE: Final[float] = 1000.0
"""Largest plausible foot torque about the point of application [N m] (ankle moments stay
below ~300 N m, a plate's free moment below ~50 N m)."""
MAX_JOINT_MOMENT: Final[float] = 1000.0
"""Largest plausible inverse-dynamics moment of a leg's joint [N m] (a sprint's hip and
ankle moments stay below ~500 N m): a moments file beyond it is in N mm, or not a leg's
(:func:`limb.ankle.trial.load_trial` refuses it)."""
MAX_POINT_DISTANCE: Final[float] = 0.5
"""Largest plausible distance [m] from the foot body's origin (the calcaneus, at the heel) to
the point of application of a foot load (a foot is ~0.25 m long)."""
MAX_MODEL_OFFSET: Final[float] = 1.5
"""Largest plausible distance [m] of a leg model's geometry from its body's origin: path
points, joint offsets, mass centres, wrap surfaces (gait2392's reach 0.43 m), and the largest
optimal fibre or tendon slack length [m] (0.52 m, 0.43 m). An ``.osim`` beyond it is in
millimetres or centimetres: ``limb build-model`` refuses it."""
MAX_RANGE_EXCESS: Final[float] = 1.0
"""Largest plausible excess [rad] (57 deg) of a coordinate beyond its range (the limb's knee
flexion [-10, 120] deg: a full deep squat's 160 deg is 0.7 rad beyond): a sample farther
outside (degrees given as radians, an angle wrapped by 2 pi) is flagged ``FLAG_IMPLAUSIBLE``
and skipped; closer, it is ``FLAG_OUT_OF_RANGE`` (coefficients computed directly)."""
MAX_JOINT_SPEED: Final[float] = 50.0
"""Largest plausible speed of a leg coordinate [rad/s] (~2900 deg/s; a kick's knee extension
peaks near 35 rad/s): a dynamic sample above it (velocities in deg/s, a bad derivative) is
flagged ``FLAG_IMPLAUSIBLE`` and skipped."""
MIN_DERIVATIVE_RATE_HZ: Final[float] = 5.0
"""Slowest sampling [Hz] of kinematics whose velocities and accelerations are taken (the full
dynamic model, ``--dynamic``): below it a time column in milliseconds or frame numbers (read as
seconds) would make the inertial forces vanish (x1e-6) without a sign; refused."""
MAX_JOINT_ACCELERATION: Final[float] = 10000.0
"""Largest plausible acceleration of a leg coordinate [rad/s^2] (a kick's knee peaks at
1000-2000 rad/s^2; unfiltered derivatives of noisy angles reach 1e4-1e5): above it the
sample is flagged ``FLAG_IMPLAUSIBLE`` and skipped."""
MAX_FOOT_LOAD_BW: Final[float] = 10.0
"""Largest plausible foot force in body weights (the subject's mass, or the model's): a sample
above it is flagged ``FLAG_IMPLAUSIBLE`` in a trial (:func:`limb.trial.check_load_scale`)."""
TRIAL_LOAD_SCALE_BW: Final[float] = 4.0
"""A trial whose foot force exceeds this many body weights in a tenth of its samples (the 90th
percentile: walking ~1.1, running ~2.5, landings peak briefly) has loads of the wrong scale (a
unit: kN read as N, N x 1000, or another subject's mass): every sample is flagged
``FLAG_IMPLAUSIBLE`` and skipped."""
MIN_GROUND_LOAD_BW: Final[float] = 0.1
"""A floating-base (gait lab) trial whose foot force never reaches this many body weights but
is not zero either gets a warning note: forces in kN, or a foot never on a plate."""
MIN_ROBOT_LOAD_BW: Final[float] = 0.01
"""A fixed-base (robot, leg press) trial whose foot force never reaches this many body weights
(0.7 N at 75 kg) but is not zero gets a warning note: forces in kN (a relaxed leg on a
footplate still presses with its weight, ~0.06 body weights)."""
LOADED_FOOT_FORCE: Final[float] = 10.0
"""Below this foot force [N] the point of application is not checked (an unloaded plate's
centre of pressure is undefined)."""


MIN_EMG_RATE_HZ: Final[float] = 20.0
"""Slowest sampling [Hz] of an EMG envelope file: below it the time column is in another unit
(milliseconds read as seconds: a 100 Hz file reads as 0.1 Hz, every target a constant);
refused."""
EMG_SATURATED_SHARE: Final[float] = 0.05
"""A share of an envelope channel's samples above 1 (its maximum) beyond which it is not
normalised to [0, 1] (percent, or too small an MVC): warned about (an estimate; those samples
are flagged ``FLAG_EMG``), refused in a calibration window."""
EMG_FROZEN_S: Final[float] = 0.1
"""An EMG envelope channel that holds the same value (bit for bit) for this long [s] (at least
5 samples) is not a live signal: a frozen stream (a stale LSL inlet, a stuck amplifier), a
dropout written as zeros, a clipped channel; those samples are flagged ``FLAG_EMG``
(:meth:`limb.emgmodel.EmgModel.frozen_samples`; the bundled walk's envelopes never hold a value
for more than 2 samples)."""
EMG_MIN_PEAK: Final[float] = 0.01
"""A normalised EMG envelope channel whose peak over a trial stays below this [-] carries no
signal (a detached electrode, or envelopes not normalised: volts instead of a fraction of the
maximum): named in a warning; every channel so gives ``FLAG_EMG`` on every sample of an
estimate and refuses a calibration (:func:`limb.emgmodel.silent_channels`)."""
MASS_RATIO_MAX: Final[float] = 1.6
"""A subject's mass more than this many times a model's (or under its inverse) is warned about:
``limb scale`` against the scaled segments' mass (subject01's 72.6 kg is 0.91 times its 79.9
kg), ``limb estimate`` and the cohort against the model's body mass
(:func:`online.trial.model_mass_note`). A mass in lb is 2.2 times the kg."""
IN_VIVO_KNEE_PEAK_BW: Final[float] = 3.46
"""[BW] The highest average peak tibiofemoral force instrumented knees measure in daily
activities: stair descent, 346 % body weight (Kutzner I, Heinlein B, Graichen F, et al. 2010,
J Biomech 43:2164-2173, five knee replacements; knee bending 253 %, walking 261 %, stair
ascent 316 %, standing up 246 %, two-legged stance 107 %). An estimate whose contact peak
exceeds it is warned about (:func:`online.trial.output_notes`): an estimate above every
activity's average, not a rule that no knee ever carries more."""
PUSHING_FORCE_N: Final[float] = 1.0
"""[N] A muscle force below ``-PUSHING_FORCE_N`` pushes (the unbounded closed form allows
it): the rows are counted and the most negative named (:func:`online.trial.output_notes`);
``FLAG_BOUNDS`` marks every row below -1e-9 N."""

BODY_MASS_RANGE: Final[tuple[float, float]] = (10.0, 500.0)
"""Plausible body masses of a subject [kg]: a mass outside (grams, tonnes, a typo) is refused
by :func:`check_body_mass` wherever one is given (``limb estimate --mass``, ``limb scale
--mass`` and a scale setup's ``<mass>``, a cohort manifest's ``mass_kg``, the trial API)."""


def check_body_mass(mass: float, what: str = "mass") -> float:
    """``mass`` [kg] if it lies in :data:`BODY_MASS_RANGE`, else :class:`InputError` naming
    ``what``, the value, the range and the fix.

    Parameters
    ----------
    mass : the subject's body mass [kg].
    what : how the caller names it in the message (an option, a column).

    Returns
    -------
    float : ``mass``.
    """
    lo, hi = BODY_MASS_RANGE
    m = float(mass)
    if not (math.isfinite(m) and lo <= m <= hi):
        raise InputError(f"{what} {mass:g} is not a body mass in {lo:g}-{hi:g} kg: give the "
                         "subject's mass in kilograms (not grams, pounds or tonnes)")
    return m


def describe_flags(flags: int) -> list[str]:
    """The names of the bits set in ``flags``.

    Parameters
    ----------
    flags : a bit mask of :data:`FLAGS` (bits outside it are ignored).

    Returns
    -------
    list of str : the names of its set bits, in :data:`FLAGS` order (empty for 0).
    """
    return [name for name, bit in FLAGS.items() if flags & bit]


def flag_legend() -> str:
    """``"1 nonfinite, 2 out_of_range, ... (0: ok)"`` for file headers."""
    return ", ".join(f"{b} {n}" for n, b in FLAGS.items()) + " (0: ok)"


# ----------------------------------------------------------------------------- alarm reasons
# A bit mask per tick of the safety monitor (:class:`online.monitor.Monitor`; the
# ``alarm_reasons`` column of ``limb monitor`` and of the ``limb stream`` outlet), separate from
# the estimator's flags above: why the monitor raised its alarm level (warning or stop) this
# tick. 0 with level 0 is "all limits respected".

ALARM_OK: Final[int] = 0
"""Alarm level: every limit respected."""
ALARM_WARNING: Final[int] = 1
"""Alarm level: a warning level is crossed (or held)."""
ALARM_STOP: Final[int] = 2
"""Alarm level: a stop level is crossed (or held)."""
ALARM_LEVELS: Final[dict[str, int]] = {"ok": ALARM_OK, "warning": ALARM_WARNING,
                                       "stop": ALARM_STOP}
"""Alarm level names and values (``alarm_level`` column)."""

ALARM_KNEE_CONTACT: Final[int] = 1
"""A knee contact force limit (normal or tangential) [N or BW]."""
ALARM_ACL: Final[int] = 2
"""The ACL tension limit [N or BW]."""
ALARM_PCL: Final[int] = 4
"""The PCL tension limit [N or BW]."""
ALARM_MUSCLE: Final[int] = 8
"""A muscle force limit [N] or activation limit F/F_max [-]."""
ALARM_TORQUE: Final[int] = 16
"""A joint torque limit (generalized muscle force of a coordinate) [N m]."""
ALARM_RATE: Final[int] = 32
"""A rate-of-change limit of any monitored quantity [unit/s]."""
ALARM_FLAGGED: Final[int] = 64
"""The estimator flagged the sample (any bit of :data:`FLAGS`), at the profile's level for
that flag (``on_flag``; a flag it does not name stops)."""
ALARM_NONFINITE: Final[int] = 128
"""A monitored output is not a number: it cannot be judged safe (always stop level)."""
ALARM_OVERRUN: Final[int] = 256
"""The tick took longer than the profile's budget (a clock overrun)."""
ALARM_UNATTACHED: Final[int] = 512
"""The monitor was not attached to a model's muscle and coordinate names (always stop)."""
ALARM_CLOCK: Final[int] = 1024
"""The samples' time stamps advance by more than :data:`CLOCK_GAP_PERIODS` sample periods
(the profile's ``sample_period_s``) on three ticks in a row: time in milliseconds, or the
wrong period; rate limits and hold times cannot be judged (always stop)."""
CLOCK_GAP_PERIODS: Final[float] = 100.0
"""A tick whose time stamp is more than this many sample periods after the previous one is a
gap (one, after a stall, is not an alarm; three in a row are: :data:`ALARM_CLOCK`)."""

ALARMS: Final[dict[str, int]] = {
    "knee_contact": ALARM_KNEE_CONTACT, "acl": ALARM_ACL, "pcl": ALARM_PCL,
    "muscle": ALARM_MUSCLE, "torque": ALARM_TORQUE, "rate": ALARM_RATE,
    "flagged": ALARM_FLAGGED, "nonfinite": ALARM_NONFINITE, "overrun": ALARM_OVERRUN,
    "unattached": ALARM_UNATTACHED, "clock": ALARM_CLOCK}
"""Alarm reason names and their bits."""


def describe_alarms(reasons: int) -> list[str]:
    """The names of the alarm reason bits set in ``reasons`` (:data:`ALARMS` order)."""
    return [name for name, bit in ALARMS.items() if reasons & bit]


def alarm_legend() -> str:
    """``"1 knee_contact, 2 acl, ... (0: none)"`` for file headers."""
    return ", ".join(f"{b} {n}" for n, b in ALARMS.items()) + " (0: none)"


EMG_LEAD_RANGE_S: Final[tuple[float, float]] = (0.0, 0.25)
"""[s] how far an EMG envelope may lead the joint torques it explains (the electromechanical
delay and the activation dynamics; a causal envelope filter takes some 0.05 s off: the bundled
walk36's envelopes explain its inverse-dynamics torques best 0.12 s ahead). An EMG whose
envelopes explain the torques clearly better at a lead outside this range
(:func:`limb.emgmodel.emg_timing`) is likely out of sync with the kinematics and loads (a
trigger offset, another start time): warned about (walk36 shifted by 0.2 s either way is;
by 0.1 s it is not)."""
EMG_TIMING_SEARCH_S: Final[float] = 0.6
"""[s] the leads :func:`limb.emgmodel.emg_timing` tries, either way (about half a stride)."""
