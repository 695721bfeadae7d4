"""Trial-level processing before the online step: coordinates from files, filtered velocities
and accelerations, load resampling, and the floating-base inverse dynamics of gait.

Coordinates
    :func:`trial_coordinates` returns the coordinates a :class:`~limb.model.LimbModel` needs from
    a storage table: the leg through :func:`limb.io.coordinates.coordinates_from_storage`
    (OpenSim names and signs, degrees converted) and, for the floating base, OpenSim's
    ``ground_pelvis`` columns (``pelvis_tilt, pelvis_list, pelvis_rotation`` [deg or rad] and
    ``pelvis_tx, pelvis_ty, pelvis_tz`` [m], never scaled).

Velocities and accelerations (:func:`smooth_derivatives`)
    As OpenSim's inverse-dynamics tool does (low-pass the coordinates, then differentiate a
    spline of them): a zero-phase Butterworth low-pass of order 2 run forward and backward
    (``scipy.signal.filtfilt``, an effective 4th order, -6 dB at the cutoff; default 6 Hz, the
    cutoff of OpenSim's subject01 ``Setup_InverseDynamics``), then the exact first and second
    derivatives of the quintic interpolating spline (``scipy.interpolate.make_interp_spline``,
    ``k = 5``) of the filtered samples. Before the filter each end is extended by ``3 / f_c``
    with its autoregressive prediction (:func:`burg`, one cutoff period of memory, fitted to
    the last 10 s after their linear trend): the filter reaches that far beyond the data, and
    filtfilt's own padding (odd reflection, 9 samples; OpenSim's ``Storage::pad`` reflects
    oddly too) forces
    the end accelerations towards zero. On a 1 Hz sine (0.5 rad) the end accelerations are
    within 0.02 rad/s^2 of the truth at 60 Hz and 1 kHz (odd reflection: 20 and 54 rad/s^2);
    on subject01's walk cut short, the first and last 50 ms are within a median 12.7 rad/s^2
    of the uncut trial's (odd reflection: 19.0; ``tests/test_trial.py``). Rows with a
    non-finite coordinate are bridged by linear interpolation for the filter and returned as
    NaN (the estimator flags them).

Loads (:func:`resample_loads`)
    External loads are put onto the kinematics time base by linear interpolation of every force,
    point and moment column; samples outside the loads' time span are NaN (flagged, not
    extrapolated).

Floating-base inverse dynamics (:func:`floating_inverse_dynamics`)
    For gait the pelvis moves. With the floating limb (``LimbModel(floating_base=True)``: the six
    ``ground_pelvis`` coordinates, then the leg) the open-chain generalized forces that the
    joints must balance are, per sample,

        tau_full = J_foot^T w_ext - rnea(q_full, v_full, a_full)        [N m, N]

    with ``v_full = G v``, ``a_full = G a + (d^2 p/d theta^2) theta_dot^2`` in the knee
    translation rows (the four-bar), ``w_ext = (F, P x F + M)`` the foot load about the ground
    origin, and ``rnea`` Pinocchio's recursive Newton-Euler algorithm (inertia and gravity). Its
    leg rows depend only on the motion of the leg's own bodies (a tree: the forces at a joint
    come from the bodies distal to it), so they are what the leg's muscles balance; they are
    returned in the fixed-base model's velocity order for
    :meth:`online.estimator.ForceEstimator.step` (``tau_full=``). Its pelvis rows are the
    generalized forces the rest of the body (upper body, other leg; absent from the limb)
    applies on the pelvis: ``pelvis_load = -tau_full[pelvis]``. The independent-coordinate form
    ``tau_Mus = -G^T tau_full`` equals ``-(tau_I + tau_G + tau_Ext)`` of :mod:`limb.dynamics` on
    the floating model.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from limb.conventions import (
    COORDINATES,
    FLAG_IMPLAUSIBLE,
    GRAVITY,
    LOADED_FOOT_FORCE,
    MAX_FOOT_FORCE,
    MAX_FOOT_LOAD_BW,
    MAX_FOOT_TORQUE,
    MAX_JOINT_SPEED,
    MAX_POINT_DISTANCE,
    MIN_DERIVATIVE_RATE_HZ,
    MIN_GROUND_LOAD_BW,
    MIN_ROBOT_LOAD_BW,
    TRIAL_LOAD_SCALE_BW,
)
from limb.errors import DataFileError, InputError
from limb.io.coordinates import coordinates_from_storage
from limb.io.loads import FootLoads
from limb.io.storage import Storage
from limb.model import FLOATING_COORDINATES, Configuration, LimbModel, unknown_body

FloatArray = NDArray[np.float64]

__all__ = [
    "Derivatives",
    "FloatingDynamics",
    "PreparedTrial",
    "burg",
    "floating_inverse_dynamics",
    "floating_model",
    "has_pelvis",
    "ik_model_hash",
    "ik_model_note",
    "IMPLAUSIBLE_LOAD_NOTE",
    "ik_notes",
    "kinematics_gaps",
    "line_off_foot_note",
    "implausible_load",
    "prepare_trial",
    "reexpress_far_loads",
    "resample",
    "resample_loads",
    "smooth_derivatives",
    "trial_coordinates",
    "unloaded_stance_note",
]

_PELVIS_ROTATIONS = ("pelvis_tilt", "pelvis_list", "pelvis_rotation")


MAX_HORIZONTAL_FREE_MOMENT = 20.0
"""[N m] the largest horizontal component of a ground reaction's torque under load that
:func:`prepare_trial` passes without a warning. The free moment about the centre of pressure
is vertical (a few N m in gait; the real trials here: horizontal at most 1.8 N m, vertical
13.5 N m); a large horizontal torque says the torque columns hold the moment about another
point than the load's point (the plate's centre, the lab's origin)."""


def _torque_notes(F: FloatArray, M: FloatArray, gravity: FloatArray, bw: float) -> list[str]:
    """The warning of a ground reaction whose torque has a horizontal component above
    :data:`MAX_HORIZONTAL_FREE_MOMENT` under load (at least
    :data:`~limb.conventions.MIN_GROUND_LOAD_BW` body weights ``bw`` [N])."""
    g = np.asarray(gravity, float)
    up = -g / max(float(np.linalg.norm(g)), 1e-12)
    f = np.linalg.norm(F, axis=1)
    loaded = np.isfinite(f) & np.isfinite(M).all(axis=1) & (f >= MIN_GROUND_LOAD_BW * bw)
    if not loaded.any():
        return []
    horiz = np.linalg.norm(_horizontal(M[loaded], up), axis=1)
    n = int(np.count_nonzero(horiz > MAX_HORIZONTAL_FREE_MOMENT))
    if not n:
        return []
    return [f"warning: the foot torque has a horizontal component above "
            f"{MAX_HORIZONTAL_FREE_MOMENT:g} N m in {n} loaded samples (up to "
            f"{float(horiz.max()):.3g} N m): a free moment about the centre of pressure is "
            "vertical and a few N m, so the torque columns may hold the moment about another "
            "point than the load's point columns (the plate's centre or the lab's origin); "
            "give the centre of pressure with the free moment, or the point the torque is "
            "taken about"]


SYNC_COP_DISTANCE = 0.035
"""[m] the force-weighted mean horizontal distance of the centre of pressure from the foot's
heel-toe line (``calcn_r`` to ``toes_r``) under load above which :func:`sync_note` looks for
a time shift of the loads. Real gait trials here: 0.020-0.022 m (subject01's walk, walk36,
walking2.c3d); subject01's loads 0.05 s late: 0.042 m, 0.2 s late: 0.157 m."""


def _up(fl: LimbModel) -> FloatArray:
    """The model's vertical unit vector (against its gravity)."""
    up = -np.asarray(fl.gravity, float)
    return up / max(float(np.linalg.norm(up)), 1e-12)


def _heel_toe(fl: LimbModel, Qf: FloatArray) -> tuple[FloatArray, FloatArray]:
    """World positions [m] of the ``calcn_r`` and ``toes_r`` frames at each row of ``Qf``
    (the floating model's coordinates; NaN rows stay NaN)."""
    pm = fl.pin_model
    data = pm.createData()
    hid, tid = pm.getFrameId("calcn_r"), pm.getFrameId("toes_r")
    H = np.full((Qf.shape[0], 3), np.nan)
    T = np.full((Qf.shape[0], 3), np.nan)
    for i, q in enumerate(Qf):
        if not np.isfinite(q).all():
            continue
        try:
            qf = fl.full_q(q, fl.fourbar.pose(float(q[fl.knee_index])))
        except InputError:  # (a knee the four-bar cannot close: no foot there)
            continue
        pin.framesForwardKinematics(pm, data, qf)
        H[i] = data.oMf[hid].translation
        T[i] = data.oMf[tid].translation
    return H, T


TORQUE_LINE_OFFSET = 0.1
"""[m] a torque that puts a load's line of action, ``|F x M| / |F|^2``, this far from its
given point holds the moment about another point (:func:`reexpress_far_loads`): a free
moment about a centre of pressure moves it by millimetres (walk36's far crosstalk samples: at
most 4 mm), subject01's loads about the lab's origin by 0.27-0.82 m."""

UNDER_FOOT = 0.1
"""[m] a point this close to the foot's heel-toe segment, horizontally, lies under the foot
(:func:`reexpress_far_loads`; a foot's centre of pressure: 0.02 m on average, see
:data:`SYNC_COP_DISTANCE`)."""


LOADED_BW = 0.2
"""[body weights] a foot load this large is judged by the load checks that look where it acts
(:func:`sync_note`'s centre of pressure, :func:`line_off_foot_note`, the stances of
:func:`unloaded_stance_note`): under it a plate's centre of pressure is noise."""


def _axis_point(P: FloatArray, F: FloatArray, M: FloatArray) -> FloatArray:
    """Row by row, the point of the wrench ``(F, M)`` given about ``P`` on its central axis
    (its line of action) nearest ``P``: ``P + F x M / |F|^2`` (NaN where ``F`` is 0)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return P + np.cross(F, M) / np.einsum("ij,ij->i", F, F)[:, None]  # type: ignore[no-any-return]


def _horizontal(v: FloatArray, up: FloatArray) -> FloatArray:
    """The rows of ``v`` (N, 3) without their component along the unit vector ``up``."""
    return v - np.outer(v @ up, up)


def _horizontal_segment_distance(X: FloatArray, A: FloatArray, B: FloatArray,
                                 up: FloatArray) -> FloatArray:
    """Row by row, the horizontal distance [m] of the points ``X`` from the segments
    ``A``-``B`` (N, 3)."""
    x, a, ab = _horizontal(X, up), _horizontal(A, up), _horizontal(B - A, up)
    L2 = np.einsum("ij,ij->i", ab, ab)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.clip(np.where(L2 > 0, np.einsum("ij,ij->i", x - a, ab) / L2, 0.0), 0.0, 1.0)
    return np.linalg.norm(x - a - s[:, None] * ab, axis=1)


def reexpress_far_loads(loads: FootLoads, time: FloatArray, heel: FloatArray,
                        toe: FloatArray, up: FloatArray, body: str = "calcn_r"
                        ) -> tuple[FootLoads, str | None]:
    """The same loads, those given with their torque about another point than the centre of
    pressure re-expressed at it.

    A foot's load is its force at the centre of pressure with a free moment about the
    vertical. Given about another point (a plate's centre, the lab's origin), the torque has a
    large horizontal component (above :data:`MAX_HORIZONTAL_FREE_MOMENT`), and the point may
    lie farther than :data:`~limb.conventions.MAX_POINT_DISTANCE` from the foot (then the
    estimate flags the sample implausible): yet it is a valid load. The same wrench acts along
    its line of action, the central axis ``r(l) = P + (F x M) / |F|^2 + l F`` (where the
    torque about ``r`` is parallel to ``F``). A loaded sample (``|F|`` at least
    :data:`~limb.conventions.LOADED_FOOT_FORCE`, mostly upward) is re-expressed at the line's
    point ``P*`` at the heel's height, with the torque about it ``M* = M - (P* - P) x F`` (the
    same force and moment about every point, so the same estimate, without the warning of a
    horizontal torque) when

    - its torque is about another point: horizontal, or a far point's torque puts the line
      more than :data:`TORQUE_LINE_OFFSET` from it (a light load about the origin);
    - ``P*`` lies under the foot (within :data:`UNDER_FOOT` of the heel-toe segment,
      horizontally) and ``P`` does not: a centre of pressure with the torque about another
      point (the line then passes beside the foot) stays as it is and is warned about.

    A far centre of pressure with its free moment (walk36's plate crosstalk in swing, 0.51-0.61
    m from the foot: its line within 4 mm of the point), a point in mm with a free moment, or a
    centre of pressure zeroed is not moved and stays flagged.

    Parameters
    ----------
    loads : the loads on their own time base.
    time : (N,) the kinematics times [s] of ``heel`` and ``toe``.
    heel, toe : (N, 3) the ``calcn_r`` and ``toes_r`` frames' world positions [m] (NaN rows:
        left out), interpolated onto the loads' times (held at the ends).
    up : (3,) the world's unit up vector (against gravity).
    body : the foot body's name, for the note.

    Returns
    -------
    ``(loads, note)``: ``loads`` itself and ``None`` when no sample is re-expressed.
    """
    ok = np.isfinite(heel).all(axis=1) & np.isfinite(toe).all(axis=1)
    if not ok.any():
        return loads, None
    Hl, Tl = (np.column_stack([np.interp(loads.time, time[ok], X[ok, k]) for k in range(3)])
              for X in (heel, toe))
    F, P, M = loads.force, loads.point, loads.moment
    with np.errstate(invalid="ignore", divide="ignore"):
        f2 = np.einsum("ij,ij->i", F, F)
        fu = F @ up
        r0 = _axis_point(P, F, M)
        Ps = r0 + (np.einsum("ij,j->i", Hl - r0, up) / fu)[:, None] * F
        dist = np.linalg.norm(P - Hl, axis=1)
        horiz = np.linalg.norm(_horizontal(M, up), axis=1)
        elsewhere = ((horiz > MAX_HORIZONTAL_FREE_MOMENT)
                     | ((dist > MAX_POINT_DISTANCE)
                        & (np.linalg.norm(r0 - P, axis=1) > TORQUE_LINE_OFFSET)))
        near = (np.isfinite(F).all(axis=1) & np.isfinite(P).all(axis=1)
                & np.isfinite(M).all(axis=1) & (np.sqrt(f2) >= LOADED_FOOT_FORCE)
                & (fu > 0.5 * np.sqrt(f2)) & elsewhere
                & (_horizontal_segment_distance(Ps, Hl, Tl, up) <= UNDER_FOOT)
                & (_horizontal_segment_distance(P, Hl, Tl, up) > UNDER_FOOT))
    n = int(np.count_nonzero(near))
    if not n:
        return loads, None
    P2 = np.where(near[:, None], Ps, P)
    M2 = np.where(near[:, None], M - np.cross(Ps - P, F), M)
    note = (f"{n} loaded samples of the loads hold their torque about another point than "
            f"their centre of pressure (points up to {float(dist[near].max()):.3g} m from "
            f"{body}, horizontal torques up to {float(horiz[near].max()):.3g} N m: a plate's "
            f"centre or the lab's origin?): each is the same load at its centre of pressure "
            "(its line of action at the heel's height, under the foot), with the torque about "
            "that point, and is estimated there")
    return replace(loads, point=P2, moment=M2), note


def _cop_distance(F: FloatArray, P: FloatArray, H: FloatArray, T: FloatArray,
                  up: FloatArray, bw: float) -> float:
    """The force-weighted mean horizontal distance [m] of the points ``P`` from the segments
    ``H``-``T`` over the rows loaded with at least :data:`LOADED_BW` (NaN: under 10 such)."""
    f = np.linalg.norm(F, axis=1)
    ok = np.isfinite(f) & (f >= LOADED_BW * bw) & np.isfinite(H).all(axis=1) \
        & np.isfinite(P).all(axis=1)
    if ok.sum() < 10:
        return math.nan
    d = _horizontal_segment_distance(P[ok], H[ok], T[ok], up)
    return float(np.sum(d * f[ok]) / np.sum(f[ok]))


LINE_OFF_FOOT = 0.08
"""[m] the median distance between a foot load's line of action (the wrench's central axis)
and the foot's heel-toe segment (``calcn_r`` to ``toes_r``), over the samples loaded with 0.2
body weights or more, above which :func:`line_off_foot_note` warns. A foot's own load passes
through its sole: the bundled leg-press squats 0.001 m, subject01's walk 0.018 m, walk36
0.012 m. A point 0.2 or 0.3 m off the centre of pressure with its torque unchanged (ux12 4):
0.12 and 0.22 m; walk36's points mirrored to the left foot (z - 0.24 m): 0.25 m."""
LINE_CHECK_ROWS = 2000
"""At most this many loaded samples (evenly spaced) are judged by :func:`line_off_foot_note`
in a fixed-base trial (the foot's pose is computed for them only)."""


def _line_segment_distance(P: FloatArray, F: FloatArray, M: FloatArray, A: FloatArray,
                           B: FloatArray) -> FloatArray:
    """Per row, the distance [m] between the line of action of the wrench ``(F, M)`` given
    about ``P`` (its central axis: through ``P + F x M / |F|^2``, along ``F``) and the
    segment ``A``-``B``: ``min_t`` of the distance of ``A + t (B - A)`` from the line,
    ``t`` in [0, 1] (a quadratic in ``t``)."""
    u = F / np.linalg.norm(F, axis=1)[:, None]
    w0 = A - _axis_point(P, F, M)
    v = B - A
    vu = np.einsum("ij,ij->i", v, u)
    den = np.einsum("ij,ij->i", v, v) - vu * vu
    num = vu * np.einsum("ij,ij->i", w0, u) - np.einsum("ij,ij->i", w0, v)
    safe = den > 1e-12
    t = np.clip(np.where(safe, num / np.where(safe, den, 1.0), 0.0), 0.0, 1.0)
    w = w0 + t[:, None] * v
    return np.sqrt(np.maximum(np.einsum("ij,ij->i", w, w)
                              - np.einsum("ij,ij->i", w, u) ** 2, 0.0))


def line_off_foot_note(F: FloatArray, P: FloatArray, M: FloatArray, H: FloatArray,
                       T: FloatArray, bw: float) -> str | None:
    """A warning when a trial's foot load does not act through the foot: the median distance
    of its line of action from the heel-toe segment ``H``-``T`` (world positions (N, 3) [m]),
    over the rows loaded with :data:`LOADED_BW` body weights ``bw`` [N] or more (at least
    10), exceeds :data:`LINE_OFF_FOOT`. The line, not the point: a load given about another
    point with its torque about that point is the same load (its line passes through the
    foot); a point moved without its torque (a plate's centre or origin given as the point
    with the centre of pressure's free moment, points in another frame, the other foot's
    loads) is another load, whose knee and hip moments are wrong. ``None``: no sign of it."""
    f = np.linalg.norm(F, axis=1)
    ok = (np.isfinite(f) & (f >= LOADED_BW * bw) & np.isfinite(P).all(axis=1)
          & np.isfinite(M).all(axis=1) & np.isfinite(H).all(axis=1)
          & np.isfinite(T).all(axis=1))
    if ok.sum() < 10:
        return None
    d = _line_segment_distance(P[ok], F[ok], M[ok], H[ok], T[ok])
    med = float(np.median(d))
    if not med > LINE_OFF_FOOT:
        return None
    return (f"warning: the foot load's line of action passes {med:.3f} m from the foot (the "
            f"median over {int(ok.sum())} samples loaded with {LOADED_BW:g} body weights or "
            "more, from the heel-toe segment; a foot's own load passes through its sole, within "
            "about 0.02 m): a point of application off the foot without the torque about it (a "
            "plate's centre or origin given as the point, points in another frame), or "
            "another foot's loads (a left foot on the right leg's model); the knee and hip "
            "loads follow that line: check the point and torque columns")


WALK_STANCE_S = 0.45
"""The shortest stance [s] :func:`gait_load_notes` judges as a walk's (walking stances last
0.55-0.8 s; running's 0.2-0.3 s)."""
WALK_STANCE_MAX_S = 1.5
"""The longest (a longer loaded run is standing, a squat, a slow step: not judged)."""
WALK_PEAK_BW = 1.8
"""The largest plausible median of a walk's stance peaks of the vertical ground reaction
[body weights] (walking gives 1.0-1.5)."""
WALK_PEAK_MIN_BW = 0.85
"""The smallest (the slowest walks give about 0.9-1.0; walk36 1.05 of its 58 kg, 0.81 of the
model's 75 kg; a mass in lb about 0.5)."""


def gait_load_notes(time: FloatArray, H: FloatArray, T: FloatArray, F: FloatArray, bw: float,
                    up: FloatArray) -> list[str]:
    """Warnings for a walk's ground reaction on the right foot that no walk gives, judged on
    its walking stances (loaded runs of :data:`WALK_STANCE_S` to :data:`WALK_STANCE_MAX_S`;
    running and hopping stances are shorter, standing and squatting longer), along the foot's
    heel-toe direction ``T - H`` (world positions (N, 3) [m] of ``calcn_r`` and ``toes_r``;
    overground or on a treadmill):

    - the fore-aft force pushing forward in early stance and back in late stance in most
      stances (walking brakes, then propels: the force's sign along the walking direction is
      reversed, a plate's or the file's x polarity);
    - the side-to-side force pushing the foot outward over most stances (its integral along
      the foot's lateral ``d x up``, ``d`` the heel-toe direction; a walking foot is pushed
      toward the midline: inward over each of the 51 stances of subject01 walk1, walk36 and
      the C3D walking2; reversed, it moved subject01's hip adduction moment by up to 89 N m
      and gluteus medius 1 from 555 to 188 N, ux15 2);
    - the stances' vertical peaks above :data:`WALK_PEAK_BW` body weights ``bw`` [N] (a
      plate's gain, or another subject's mass), or below :data:`WALK_PEAK_MIN_BW` (a mass in
      lb, the model's mass for a lighter subject).

    ``F`` (N, 3) [N] the load at ``time``, ``up`` the vertical unit vector."""
    notes: list[str] = []
    if time.size < 10 or bw <= 0:
        return notes
    v = np.where(np.isfinite(F).all(axis=1), F @ up, 0.0)
    on = v > 0.05 * bw
    edges = np.diff(np.r_[0, on.astype(np.int8), 0])
    runs = [(a, b) for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1),
                                   strict=True)
            if WALK_STANCE_S <= time[b - 1] - time[a] <= WALK_STANCE_MAX_S]
    if not runs:
        return notes
    reversed_ = normal = outward = inward = 0
    for a, b in runs:
        d = np.nanmean(T[a:b] - H[a:b], axis=0)
        d = d - (d @ up) * up
        if not np.all(np.isfinite(d)) or np.linalg.norm(d) < 1e-3:
            continue
        d = d / np.linalg.norm(d)
        fa = F[a:b] @ d
        m = (b - a) // 2
        i1, i2 = float(np.nansum(fa[:m])), float(np.nansum(fa[m:]))
        if i1 > 0 > i2:
            reversed_ += 1
        elif i1 < 0 < i2:
            normal += 1
        ml = float(np.nansum(F[a:b] @ np.cross(d, up)))  # (+: lateral, the right foot's)
        if ml > 0:
            outward += 1
        elif ml < 0:
            inward += 1
    if reversed_ >= 1 and reversed_ > 2 * normal:
        notes.append(f"warning: the fore-aft ground force pushes forward in early stance and "
                     f"back in late stance in {reversed_} of {len(runs)} walking stances: a "
                     "walk brakes, then propels; its sign along the walking direction is "
                     "probably reversed (negate the loads' x force, e.g. ground_force_vx, or "
                     "check the plate's x channel)")
    if outward >= 1 and outward > 2 * inward:
        notes.append(f"warning: the side-to-side ground force pushes the right foot outward "
                     f"(laterally) over {outward} of {len(runs)} walking stances: a walking "
                     "foot's is mostly inward, toward the body's midline (every stance of "
                     "the bundled walks); its sign is probably reversed (negate the loads' z "
                     "force, e.g. ground_force_vz, or check the plate's channel), or the loads "
                     "are the left foot's")
    med = float(np.median([float(v[a:b].max()) / bw for a, b in runs]))
    if med > WALK_PEAK_BW:
        notes.append(f"warning: the vertical ground force peaks at {med:.2f} body weights "
                     f"(median over {len(runs)} walking stances): walking gives 1.0-1.5; "
                     "check the plates' gain (their scale) or the subject's mass (--mass)")
    elif med < WALK_PEAK_MIN_BW:
        notes.append(f"warning: the vertical ground force peaks at only {med:.2f} body weights "
                     f"of {bw / GRAVITY:.4g} kg (median over {len(runs)} walking stances): "
                     "walking gives 1.0-1.5; the body mass is too high (in lb? give kg with "
                     "--mass; without --mass the model's) or the plates' gain too low")
    return notes


STILL_FOOT_SPEED = 0.2
"""[m/s] below this speed of its heel or toe a foot near the ground stands on it
(:func:`unloaded_stance_note`; a stance foot rolls over its heel and toe at under 0.2 m/s,
a swinging foot moves at 1-5 m/s)."""


def unloaded_stance_note(time: FloatArray, H: FloatArray, T: FloatArray, F: FloatArray,
                         bw: float, up: FloatArray) -> str | None:
    """A warning when the right foot stands on the ground without a load for 0.15 s or more:
    its heel or toe within 3 cm of their heights in the loaded stances (``F . up`` above 0.2
    body weights ``bw`` [N]) and moving under :data:`STILL_FOOT_SPEED`, while its load is
    under :data:`~limb.conventions.LOADED_FOOT_FORCE` (a step beside the plates: walking2's
    right foot stands 1.8-2.2 s off the plates, its knee contact 3-266 N there against
    534-2693 N on the plate, every row ok; ux15 1). On a treadmill the stance foot moves with
    the belt: not judged. ``H``, ``T`` (N, 3) the heel and toe frames' world positions [m]
    (``calcn_r``, ``toes_r``), ``F`` (N, 3) the load [N] at ``time``. ``None``: no such
    time, or fewer than 10 loaded samples to tell the ground's height."""
    v = F @ up
    loaded = np.isfinite(v) & (v > LOADED_BW * bw)
    if time.size < 10 or loaded.sum() < 10:
        return None
    hH, hT = H @ up, T @ up
    with np.errstate(invalid="ignore"):
        sH = np.linalg.norm(np.gradient(H, time, axis=0), axis=1)
        sT = np.linalg.norm(np.gradient(T, time, axis=0), axis=1)
        low = np.minimum(hH - np.nanmedian(hH[loaded]), hT - np.nanmedian(hT[loaded])) < 0.03
        still = ((np.minimum(sH, sT) < STILL_FOOT_SPEED) & low & np.isfinite(v)
                 & (np.linalg.norm(F, axis=1) < LOADED_FOOT_FORCE))
    edges = np.diff(np.r_[0, still.astype(np.int8), 0])
    runs = [(int(a), int(b)) for a, b in zip(np.flatnonzero(edges == 1),
                                             np.flatnonzero(edges == -1), strict=True)
            if time[b - 1] - time[a] >= 0.15]
    if not runs:
        return None
    when = ", ".join(f"{time[a]:.6g}-{time[b - 1]:.6g} s" for a, b in runs[:3])
    more = f" and {len(runs) - 3} more" if len(runs) > 3 else ""
    return (f"warning: the right foot stands still on the ground at {when}{more} (its heel or "
            f"toe at their loaded stances' height, moving under {STILL_FOOT_SPEED:g} m/s) but "
            "carries no load: a step beside the plates? There its forces are those of a foot "
            "in the air; leave those times out (--time-range), or take a trial whose steps "
            "land on the plates")


IK_MODEL_HASH = "model sha256: "
"""The header line ``limb ik`` writes after ``markers: ...; model: FOLDER``:
``model sha256: urdf <16 hex> muscles <16 hex>`` (the solving model's URDF and muscle-set
hashes, which :func:`ik_model_note` compares; a folder path is not enough: two subjects
keep their models in ``model/``)."""


IK_WARNING = "ik warning: "
"""A header line of ``limb ik``'s output that repeats one of its warnings (frames with a
marker far off the model, frames that did not converge, marker errors of a model that does
not fit): :func:`ik_notes` passes them on to the estimate."""


def ik_notes(kinematics: Storage) -> list[str]:
    """The warnings ``limb ik`` wrote into the kinematics' header (:data:`IK_WARNING`), as
    the estimate's (its forces rest on those angles: 137 of 151 frames not converged, then
    "ok 151 of 151")."""
    return [f"warning: limb ik said of {kinematics.where or 'the kinematics'}: "
            f"{c[len(IK_WARNING):].strip()}" for c in kinematics.comments
            if c.startswith(IK_WARNING)]


def _ik_model_hashes(model: LimbModel) -> tuple[str, ...]:
    """The :data:`IK_MODEL_HASH` lines of ``model``'s folder: its fixed-base URDF's, then its
    floating-base URDF's (``limb ik`` solves on the floating-base model, the estimate runs the
    fixed-base leg: one model; a header of an earlier limb holds the floating-base URDF's)."""
    import hashlib

    desc = model.description
    lines = []
    for name in dict.fromkeys((desc.urdf, desc.urdf_floating)):
        path = desc.folder / name
        if path.is_file():
            digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
            lines.append(f"{IK_MODEL_HASH}urdf {digest} muscles "
                         f"{model.muscle_set_sha256[:16]}")
    return tuple(lines)


def ik_model_hash(model: LimbModel) -> str:
    """The :data:`IK_MODEL_HASH` line of ``model``: its folder's fixed-base URDF and its muscle
    set (the same line for the floating-base model of the folder, which ``limb ik`` solves
    on)."""
    lines = _ik_model_hashes(model)
    if lines:
        return lines[0]
    return f"{IK_MODEL_HASH}urdf {model.urdf_sha256[:16]} muscles {model.muscle_set_sha256[:16]}"


def ik_model_note(kinematics: Storage, model: LimbModel, model_name: str = "") -> str | None:
    """A warning when ``limb ik`` solved ``kinematics`` on another model than ``model``: its
    header's :data:`IK_MODEL_HASH` line against the model's hashes; a header of an earlier
    limb without it (its ``model: FOLDER`` only): judged by the folder when it is absolute
    (a relative one was relative to the IK's working directory, unknown here). The
    coordinates of one model on another's geometry give other forces (walking2's knee peak
    with dual: 2433 N on the default limb, 2696 N on its own model). ``None``: the same
    model, or no such header."""
    folder = ""
    digest = ""
    for c in kinematics.comments:
        head, sep, rest = c.rpartition("model: ")
        if sep and head.startswith("markers: "):
            folder = rest.strip()
        if c.startswith(IK_MODEL_HASH):
            digest = c.strip()
    runs = model_name or "the default limb"
    if digest:
        if digest in (*_ik_model_hashes(model), ik_model_hash(model)):
            return None
        return (f"warning: the kinematics were solved by 'limb ik' on another model "
                f"({folder or 'its header names no folder'}: its URDF or muscle set differs "
                f"from that of the model this estimate runs, {runs}): give --model "
                f"{folder or 'FOLDER'} (the model the IK solved on) for its geometry")
    if folder and Path(folder).is_absolute():
        try:
            if Path(folder).resolve() == Path(model.description.folder).resolve():
                return None
        except OSError:
            return None
        return (f"warning: the kinematics were solved by 'limb ik' on the model {folder} "
                f"(their header), this estimate runs {runs}: give --model {folder} for its "
                "geometry")
    return None


def sync_note(time: FloatArray, Qf: FloatArray, fl: LimbModel, loads: FootLoads,
              bw: float, heel_toe: tuple[FloatArray, FloatArray] | None = None) -> str | None:
    """A warning when a gait trial's loads look out of sync with its kinematics: under load
    the centre of pressure lies farther than :data:`SYNC_COP_DISTANCE` from the foot's
    heel-toe line on average, and the loads shifted in time (by up to 0.3 s, in steps of
    0.01 s) fit the foot at least a third closer. A foot on the ground does not move, so
    loads that are late or early land where the foot is not (subject01's loads 0.2 s late
    raised the knee contact peak by 70 %, every sample ok). ``None``: no sign of it, or the
    load is not on ``calcn_r``."""
    if loads.body not in ("", "calcn_r"):
        return None
    up = _up(fl)
    H, T = heel_toe if heel_toe is not None else _heel_toe(fl, Qf)
    rl = resample_loads(loads, time)
    d0 = _cop_distance(rl.force, rl.point, H, T, up, bw)
    if not d0 > SYNC_COP_DISTANCE:
        return None
    best, d_best = 0.0, d0
    for k in range(-30, 31):
        if k == 0:
            continue
        sh = FootLoads(loads.time + 0.01 * k, loads.force, loads.point, loads.moment,
                       loads.body, loads.columns, "")
        try:
            r2 = resample_loads(sh, time)
        except InputError:
            continue
        d = _cop_distance(r2.force, r2.point, H, T, up, bw)
        if d < d_best:
            best, d_best = 0.01 * k, d
    if d_best > d0 * (2.0 / 3.0):
        return None
    return (f"warning: under load the centre of pressure lies {d0:.3f} m on average from the "
            f"foot's heel-toe line (a foot's own load: about 0.02 m); with the loads "
            f"{abs(best):.2f} s {'earlier' if best < 0 else 'later'} it lies {d_best:.3f} m: "
            "the loads look out of sync with the kinematics (check the analog and video "
            "synchronisation, or the loads' time column)")


def floating_model(leg: LimbModel) -> LimbModel:
    """The floating-base limb of ``leg``'s folder, with its locks, gravity and muscle set (a
    gait trial's inverse dynamics run on it)."""
    return LimbModel(leg.description.folder, lock=leg.locked, floating_base=True,
                     gravity=leg.gravity, muscle_set=leg.muscles)


def has_pelvis(st: Storage) -> bool:
    """Whether the table has all six ``ground_pelvis`` columns (a floating-base trial; none:
    fixed base). Raises :class:`DataFileError` for some of them only (a floating-base trial
    missing its translations would run fixed base, the rotations given dropped)."""
    have = [c for c in FLOATING_COORDINATES if st.has(c)]
    if have and len(have) < len(FLOATING_COORDINATES):
        lack = [c for c in FLOATING_COORDINATES if not st.has(c)]
        raise DataFileError(
            f"{st.where}: has the pelvis columns {', '.join(have)} but not {', '.join(lack)}: a "
            "floating-base (gait) trial needs all six, a fixed-base trial (a leg press, a "
            "robot) none; add the missing ones (the IK's full output) or drop these")
    return len(have) == len(FLOATING_COORDINATES)


def kinematics_gaps(st: Storage, time: FloatArray, Q: FloatArray,
                    coordinates: Sequence[str]) -> str | None:
    """The note of the rows of ``Q`` (a trial's coordinates, :func:`trial_coordinates`) that
    hold NaN or inf, naming the coordinates and the first time (those rows are flagged
    nonfinite); ``None`` when there are none. A coordinate with no number in any row is a
    :class:`DataFileError` (ux17 7: an all-NaN column gave exit 0, a file of NaN, "ok 0 of
    1001" and no column named)."""
    bad = ~np.isfinite(Q)
    if not bad.any():
        return None
    empty = [c for j, c in enumerate(coordinates) if bad[:, j].all()]
    if empty:
        raise DataFileError(f"{st.where}: no number in any row for coordinate"
                            f"{'s' if len(empty) > 1 else ''} {', '.join(empty)} (NaN or "
                            "empty): fill the column, or hold the coordinate with --lock "
                            "NAME=DEG")
    rows = np.flatnonzero(bad.any(axis=1))
    names = [c for j, c in enumerate(coordinates) if bad[:, j].any()]
    return (f"{rows.size} kinematics rows hold NaN or inf (coordinate"
            f"{'s' if len(names) > 1 else ''} {', '.join(names)}; the first at t = "
            f"{time[rows[0]]:.6g} s): flagged nonfinite")


def trial_coordinates(st: Storage, coordinates: Sequence[str]) -> FloatArray:
    """The (n, len(coordinates)) coordinates [rad, m] named ``coordinates`` (a model's
    ``coordinates``) from a storage table; raises :class:`DataFileError` naming what is
    missing."""
    leg = coordinates_from_storage(st, missing="error")
    scale = np.pi / 180.0 if st.in_degrees else 1.0
    out = np.empty((st.n_rows, len(coordinates)))
    missing = [c for c in coordinates if c in FLOATING_COORDINATES and not st.has(c)]
    if missing:
        raise DataFileError(
            f"{st.where}: missing pelvis columns {', '.join(missing)} (needed by the floating-base "
            f"model); the file has: {', '.join(st.labels)}")
    for j, c in enumerate(coordinates):
        if c in COORDINATES:
            out[:, j] = leg[:, COORDINATES.index(c)]
        elif c in FLOATING_COORDINATES:
            out[:, j] = st.column(c) * (scale if c in _PELVIS_ROTATIONS else 1.0)
        else:
            raise InputError(f"coordinate {c!r} is not a limb coordinate; valid: "
                             f"{', '.join(FLOATING_COORDINATES + COORDINATES)}")
    return out


@dataclass(frozen=True)
class Derivatives:
    """Filtered coordinates ``q`` (N, n), velocities ``v`` [rad/s, m/s] and accelerations
    ``a`` [rad/s^2, m/s^2]; NaN rows where the input row was not finite."""

    q: FloatArray
    v: FloatArray
    a: FloatArray
    cutoff_hz: float | None
    description: str


_AR_RATE = 20.0
"""The ends' autoregressive predictor runs at ``_AR_RATE * cutoff_hz`` (decimated if faster)."""

_AR_SPAN = 10.0
"""Seconds of data at each end to which the predictor is fitted (at most)."""


def burg(x: FloatArray, order: int) -> FloatArray:
    """Burg's autoregressive coefficients ``a`` (order + 1,), ``a[0] = 1``, of ``x`` (n,):
    the prediction ``x[k] = -sum_{i>=1} a[i] x[k - i]`` minimises the sum of forward and
    backward prediction errors lattice stage by stage; the predictor is stable (all reflection
    coefficients ``|k_m| <= 1``), so an extrapolation decays instead of growing.

    Burg, J. P. (1975) *Maximum entropy spectral analysis*, PhD thesis, Stanford; the
    recursion as in Kay, S. M. (1988) *Modern spectral estimation*, sec. 7.4."""
    f = np.array(x, dtype=float)
    b = f.copy()
    a = np.ones(1)
    for m in range(order):
        ff, bb = f[m + 1:], b[m:-1]
        den = float(ff @ ff + bb @ bb)
        k = -2.0 * float(ff @ bb) / den if den > 0.0 else 0.0
        f_new, b_new = ff + k * bb, bb + k * ff
        f[m + 1:], b[m + 1:] = f_new, b_new
        a = np.r_[a, 0.0]
        a = a + k * a[::-1]
    return a


def _predict(x: FloatArray, a: FloatArray, n: int) -> FloatArray:
    """The next ``n`` samples after ``x`` by the autoregressive predictor ``a``."""
    p = a.shape[0] - 1
    y = np.r_[x[-p:], np.zeros(n)]
    for i in range(n):
        y[p + i] = -(a[1:] @ y[p + i - 1::-1][:p]) if p else 0.0
    return y[p:]


def _extend_end(t: FloatArray, x: FloatArray, pad: int, cutoff_hz: float) -> FloatArray | None:
    """``pad`` samples after the end of ``x`` (n,) sampled at ``t``: the linear trend of the
    last :data:`_AR_SPAN` s plus the Burg predictor (order ``fs_ar / cutoff_hz``, one cutoff
    period of memory) of the residual at ``fs_ar = min(fs, _AR_RATE * cutoff_hz)``; ``None``
    when there are too few samples for a predictor."""
    h = t[1] - t[0]
    step = max(1, int(1.0 / (h * _AR_RATE * cutoff_hz)))
    span = min(t.shape[0], int(round(_AR_SPAN / h)))
    ts, xs = t[-span:], x[-span:]
    n_dec = (span - 1) // step + 1
    if n_dec < 9:
        return None
    c = np.polyfit(ts - ts[-1], xs, 1)
    r = (xs - np.polyval(c, ts - ts[-1]))[::-1][::step][::-1]  # decimated, ending at the end
    order = max(2, min(int(round(1.0 / (step * h * cutoff_hz))), n_dec // 3))
    n_pred = pad // step + 2
    pred = np.r_[r[-1], _predict(r, burg(r, order), n_pred)]
    tp = h * np.arange(1, pad + 1)
    return np.interp(tp, step * h * np.arange(n_pred + 1), pred) + np.polyval(c, tp)


def glitch_rows(time: ArrayLike, Q: ArrayLike, cutoff_hz: float | None
                ) -> tuple[NDArray[np.bool_], str]:
    """The rows whose smoothed velocities and accelerations use a glitch of the kinematics:
    a step between two samples faster than :data:`~limb.conventions.MAX_JOINT_SPEED`
    (a frame of another trial, a wrapped angle), and every row within one cutoff period
    (``fs / cutoff_hz`` samples; 2 samples without a filter) of it, where the filter and the
    spline spread it (a 90 deg step in one frame of the 6 kg squat moved forces of the ten
    frames either side by up to 865 N, unflagged). Returns the (N,) mask and its note."""
    t = np.asarray(time, dtype=float)
    X = np.asarray(Q, dtype=float)
    N = t.shape[0]
    mask = np.zeros(N, dtype=bool)
    if N < 2:
        return mask, ""
    dt = np.diff(t)
    with np.errstate(invalid="ignore"):
        speed = np.abs(np.diff(X, axis=0)) / dt[:, None]
    jump = np.flatnonzero(np.nan_to_num(speed, nan=0.0).max(axis=1) > MAX_JOINT_SPEED)
    if not jump.size:
        return mask, ""
    h = float(np.median(dt))
    span = 2 if cutoff_hz is None else max(2, int(math.ceil(1.0 / (cutoff_hz * h))))
    for k in jump:
        mask[max(0, k + 1 - span):min(N, k + 1 + span)] = True
    first = float(t[jump[0] + 1])
    return mask, (
        f"{int(mask.sum())} samples lie within {span} samples of a step of the kinematics "
        f"faster than {MAX_JOINT_SPEED:g} rad/s ({jump.size} such step"
        f"{'s' if jump.size > 1 else ''}, the first at t = {first:.6g} s: a glitch, a "
        "wrapped angle): their velocities and accelerations used it, so they are flagged "
        "implausible and skipped")


def smooth_derivatives(time: ArrayLike, Q: ArrayLike, cutoff_hz: float | None = 6.0,
                       order: int = 2) -> Derivatives:
    """Low-pass (zero-phase Butterworth of ``order``, forward-backward, at ``cutoff_hz`` [Hz];
    ``None``: no filter) and differentiate the quintic interpolating spline of the result.

    ``time`` (N,) [s] strictly increasing and near-uniform (each step within 10 % of the median
    step; the filter assumes uniform sampling), ``Q`` (N, n). Needs N >= 12."""
    from scipy.interpolate import make_interp_spline
    from scipy.signal import butter, filtfilt

    t = np.asarray(time, dtype=float)
    X = np.array(Q, dtype=float)
    if X.ndim != 2 or t.ndim != 1 or X.shape[0] != t.shape[0]:
        raise InputError(f"time (N,) and Q (N, n) must agree, got {t.shape} and {X.shape}")
    N = t.shape[0]
    if N < 12:
        raise InputError(f"smooth_derivatives needs at least 12 samples, got {N}")
    dt = np.diff(t)
    h = float(np.median(dt))
    if not np.all(dt > 0) or np.abs(dt - h).max() > 0.1 * h:
        raise InputError(f"sampling must be near-uniform (steps within 10 % of {h:.6g} s); "
                         f"steps range over [{dt.min():.6g}, {dt.max():.6g}] s")
    bad = ~np.all(np.isfinite(X), axis=1)
    if bad.sum() > N - 12:
        raise InputError(f"only {N - int(bad.sum())} of {N} rows are finite; need at least 12")
    if bad.any():
        good = ~bad
        for j in range(X.shape[1]):
            X[bad, j] = np.interp(t[bad], t[good], X[good, j])
    fs = 1.0 / h
    if fs < MIN_DERIVATIVE_RATE_HZ:
        raise InputError(
            f"the kinematics are sampled every {h:.6g} s ({fs:.3g} Hz): velocities and "
            f"accelerations need at least {MIN_DERIVATIVE_RATE_HZ:g} Hz; a time column in "
            "milliseconds or frame numbers is read as seconds: give the time in seconds")
    desc = "quintic interpolating spline derivatives"
    T = t
    pad = 0
    if cutoff_hz is not None:
        if not (0.0 < cutoff_hz):
            raise InputError(f"cutoff_hz = {cutoff_hz} must be > 0 [Hz]")
        if cutoff_hz < 0.5 * fs:
            # the filter needs data beyond the ends: extend each end by 3/fc with its
            # autoregressive prediction (Burg), so that the ends keep their velocity and
            # acceleration (filtfilt's own odd padding, 9 samples, left a start-up transient:
            # 36-40 rad/s^2 over the last 50 ms of a 1 Hz sine at 1 kHz)
            pad = int(round(3.0 / cutoff_hz * fs))
            los = [_extend_end(t[::-1] * -1.0, X[::-1, j], pad, cutoff_hz)
                   for j in range(X.shape[1])]
            his = [_extend_end(t, X[:, j], pad, cutoff_hz) for j in range(X.shape[1])]
            lo_ok = [x for x in los if x is not None]
            hi_ok = [x for x in his if x is not None]
            if len(lo_ok) == len(hi_ok) == X.shape[1]:
                X = np.vstack([np.column_stack([x[::-1] for x in lo_ok]), X,
                               np.column_stack(hi_ok)])
                T = np.concatenate([t[0] - h * np.arange(pad, 0, -1), t,
                                    t[-1] + h * np.arange(1, pad + 1)])
                how = "the ends extended by autoregressive (Burg) prediction"
            else:
                pad = 0
                how = "the ends padded by odd reflection (too short for a predictor)"
            b, a = butter(order, cutoff_hz / (0.5 * fs))
            X = filtfilt(b, a, X, axis=0, padlen=0) if pad else filtfilt(b, a, X, axis=0)
            desc = (f"zero-phase Butterworth low-pass order {order} (filtfilt) at "
                    f"{cutoff_hz:g} Hz, {how}, then " + desc)
        else:
            desc = f"no filter (cutoff {cutoff_hz:g} Hz >= Nyquist {0.5 * fs:g} Hz), " + desc
    sp = make_interp_spline(T, X, k=5)
    V = sp.derivative(1)(t)
    A = sp.derivative(2)(t)
    X = X[pad:pad + N] if pad else X
    for arr in (X, V, A):
        arr[bad] = np.nan
    return Derivatives(X, V, A, cutoff_hz, desc)


def resample(t_src: ArrayLike, values: ArrayLike, t_dst: ArrayLike) -> FloatArray:
    """Linear interpolation of the columns of ``values`` (N_src, k) from ``t_src`` onto
    ``t_dst``; NaN outside ``[t_src[0], t_src[-1]]``."""
    ts = np.asarray(t_src, float)
    vs = np.asarray(values, float)
    td = np.asarray(t_dst, float)
    out = np.empty((td.shape[0], vs.shape[1]))
    for j in range(vs.shape[1]):
        out[:, j] = np.interp(td, ts, vs[:, j], left=np.nan, right=np.nan)
    return out


MAX_LOADS_INTERVAL = 0.1
"""[s] external loads sampled this sparsely, and 20 times more sparsely than the
kinematics, are refused by :func:`resample_loads` (a time column in frame numbers or ms)."""


def resample_loads(loads: FootLoads, time: ArrayLike) -> FootLoads:
    """``loads`` on the time base ``time`` [s] (linear interpolation, NaN outside the loads'
    span). Raises :class:`InputError` when the two time spans do not overlap."""
    t = np.asarray(time, float)
    t0, t1 = float(loads.time[0]), float(loads.time[-1])
    if t.size == 0 or t[-1] < t0 or t[0] > t1:
        span = f"[{t[0]:.6g}, {t[-1]:.6g}] s" if t.size else "no samples"
        hint = ""
        if t.size > 1 and t1 > t0:
            r = (t[-1] - t[0]) / (t1 - t0)
            if r >= 100.0 or r <= 0.01:
                hint = (f"; the {'kinematics' if r > 1 else 'loads'}' span is {max(r, 1 / r):.3g}"
                        " times the other's: a time column in ms or in frame numbers? give "
                        "both in seconds")
        raise InputError(f"kinematics time {span} and external loads time [{t0:.6g}, "
                         f"{t1:.6g}] s do not overlap{hint}")
    if t.size > 1 and loads.time.size > 1:
        dk = float(np.median(np.diff(t)))
        dl = float(np.median(np.diff(loads.time)))
        if dk > 0.0 and dl >= MAX_LOADS_INTERVAL and dl > 20.0 * dk:
            raise InputError(
                f"the external loads are sampled every {dl:.6g} s, the kinematics every "
                f"{dk:.6g} s: the loads' time looks like frame numbers or ms (a force plate "
                f"samples faster than every {MAX_LOADS_INTERVAL:g} s); give it in seconds")
    allv = resample(loads.time, np.hstack([loads.force, loads.point, loads.moment]), t)
    return FootLoads(t, allv[:, :3], allv[:, 3:6], allv[:, 6:], loads.body, loads.columns,
                     loads.description + " (linearly interpolated onto the kinematics times)")


@dataclass(frozen=True)
class FloatingDynamics:
    """Floating-base inverse dynamics of a trial (see the module documentation).

    ``tau_full`` (N, nv_leg): the leg's open-chain generalized forces (applied minus inertial)
    in the fixed-base model's Pinocchio velocity order [N m, N]; ``tau_muscle`` (N, n_leg):
    ``-G^T tau_full`` in the leg's independent coordinates [N m]; ``pelvis_load`` (N, 6): the
    generalized forces the rest of the body applies on the pelvis, in the order of
    :data:`limb.model.FLOATING_COORDINATES` [N m, N]. NaN rows for non-finite inputs, and for
    implausible loads (:func:`implausible_load`), which ``flags`` (N,) marks
    :data:`~limb.conventions.FLAG_IMPLAUSIBLE` (``None``: no row marked)."""

    tau_full: FloatArray
    tau_muscle: FloatArray
    pelvis_load: FloatArray
    flags: NDArray[np.int64] | None = None


def implausible_load(F: FloatArray, P: FloatArray, M: FloatArray, foot: FloatArray) -> bool:
    """Whether a foot load is beyond what a foot can carry (``FLAG_IMPLAUSIBLE``): force
    ``|F|`` above :data:`~limb.conventions.MAX_FOOT_FORCE` [N], torque ``|M|`` above
    :data:`~limb.conventions.MAX_FOOT_TORQUE` [N m], or, under at least
    :data:`~limb.conventions.LOADED_FOOT_FORCE`, the point ``P`` farther than
    :data:`~limb.conventions.MAX_POINT_DISTANCE` from the foot body's origin ``foot`` [m]
    (the rule of the compiled :func:`online.kernel.pre` and ``far_from_foot``)."""
    f = math.hypot(*F)  # (no overflow for a finite 1e306 N)
    if f > MAX_FOOT_FORCE or math.hypot(*M) > MAX_FOOT_TORQUE:
        return True
    return f >= LOADED_FOOT_FORCE and math.hypot(*(P - foot)) > MAX_POINT_DISTANCE


def floating_inverse_dynamics(floating: LimbModel, leg: LimbModel, Q: ArrayLike, V: ArrayLike,
                              A: ArrayLike, force: ArrayLike, point: ArrayLike,
                              moment: ArrayLike, body: str = "calcn_r") -> FloatingDynamics:
    """``tau_full = J^T w_ext - rnea`` on ``floating`` (coordinates ``floating.coordinates``:
    pelvis then leg) for every row of ``Q``, ``V``, ``A`` (N, 12) and the ground-frame load
    ``force`` [N] at ``point`` [m] plus ``moment`` [N m] (N, 3) on ``body``; the leg rows are
    mapped onto the joints of ``leg`` (the fixed-base model of the same folder)."""
    if not floating.floating_base or leg.floating_base:
        raise InputError("floating_inverse_dynamics needs a floating-base model and the "
                         "fixed-base leg model of the same folder")
    Qa, Va, Aa = (np.asarray(x, float) for x in (Q, V, A))
    N, n = Qa.shape[0], floating.n
    F, P, M = (np.asarray(x, float) for x in (force, point, moment))
    for name, x in (("Q", Qa), ("V", Va), ("A", Aa)):
        if x.shape != (N, n):
            raise InputError(f"{name} must have shape ({N}, {n}) for coordinates "
                             f"{', '.join(floating.coordinates)}, got {x.shape}")
    for name, x in (("force", F), ("point", P), ("moment", M)):
        if x.shape != (N, 3):
            raise InputError(f"{name} must have shape ({N}, 3), got {x.shape}")
    pf, pl = floating.pin_model, leg.pin_model
    if not pf.existFrame(body):
        raise InputError(unknown_body("body", body, pf))
    foot = pf.frames[pf.getFrameId(body)].parentJoint
    rows_f, rows_l = [], []
    for j in range(1, pl.njoints):
        name = pl.names[j]
        jf = pf.getJointId(name)
        for k in range(pl.joints[j].nv):
            rows_l.append(pl.joints[j].idx_v + k)
            rows_f.append(pf.joints[jf].idx_v + k)
    pelvis_rows = [pf.joints[pf.getJointId(c)].idx_v for c in FLOATING_COORDINATES]
    leg_cols = [floating.coordinates.index(c) for c in leg.coordinates]
    tau_full = np.full((N, leg.nv), np.nan)
    tau_mus = np.full((N, leg.n), np.nan)
    pelvis = np.full((N, 6), np.nan)
    k = floating.knee_index
    fix = floating.index()
    data = pf.createData()
    flags = np.zeros(N, dtype=np.int64)
    for i in range(N):
        if not (np.all(np.isfinite(Qa[i])) and np.all(np.isfinite(Va[i]))
                and np.all(np.isfinite(Aa[i])) and np.all(np.isfinite(F[i]))
                and np.all(np.isfinite(P[i])) and np.all(np.isfinite(M[i]))):
            continue
        try:
            cfg = Configuration(floating, Qa[i], check=False, data=data)
        except InputError:
            continue  # the four-bar cannot close: the estimator flags the row
        if implausible_load(F[i], P[i], M[i], data.oMi[foot].translation):
            flags[i] = FLAG_IMPLAUSIBLE
            continue
        J = pin.getJointJacobian(pf, data, foot, pin.ReferenceFrame.WORLD)
        ext = J[:3].T @ F[i] + J[3:].T @ (np.cross(P[i], F[i]) + M[i])
        vf = cfg.G @ Va[i]
        af = cfg.G @ Aa[i]
        af[fix.iv_tx] += cfg.knee.ddp[0] * Va[i, k] ** 2
        af[fix.iv_ty] += cfg.knee.ddp[1] * Va[i, k] ** 2
        tf = ext - pin.rnea(pf, data, cfg.q_full, vf, af)
        tau_full[i, rows_l] = tf[rows_f]
        tau_mus[i] = -(tf @ cfg.G)[leg_cols]
        pelvis[i] = -tf[pelvis_rows]
    return FloatingDynamics(tau_full, tau_mus, pelvis, flags)


@dataclass(frozen=True, eq=False)
class PreparedTrial:
    """A trial ready for the estimator (:func:`prepare_trial`): one row per kinematics sample.

    Attributes
    ----------
    time : (N,) [s].
    Q : (N, n) the leg's coordinates [rad] (filtered with ``dynamic``).
    force, point, moment : (N, 3) foot load on the kinematics times, world frame [N], [m],
        [N m] (NaN outside the loads' span: flagged rows).
    V, A : (N, n) velocities and accelerations (fixed base with ``dynamic``; a floating-base
        trial keeps ``V`` with ``dynamic``, for the muscles' speeds: its inertia is in
        ``tau_full``), else ``None``.
    tau_full : (N, nv) the leg's open-chain generalized forces (floating base), else ``None``.
    pelvis_load : (N, 6) the rest of the body's load on the pelvis (floating base) [N m, N].
    coordinates : the names of ``Q``'s columns.
    notes : what was done (loads, filter, samples outside the loads' span).
    mode : ``"quasi-static, fixed base"``, ``"full dynamic model, floating base"``, ...
    flags : (N,) flags found while preparing (``FLAG_IMPLAUSIBLE`` rows: a floating-base
        trial's implausible foot loads, whose ``tau_full`` is NaN, and the rows
        :func:`check_load_scale` refuses, whose loads are NaN), or ``None``; the estimator's
        run ORs them in.
    floating_Q : (N, 6 + n) the floating-base coordinates (pelvis first) the inverse dynamics
        used (floating base only, else ``None``).
    """

    time: FloatArray
    Q: FloatArray
    force: FloatArray
    point: FloatArray
    moment: FloatArray
    V: FloatArray | None
    A: FloatArray | None
    tau_full: FloatArray | None
    pelvis_load: FloatArray | None
    coordinates: tuple[str, ...]
    notes: tuple[str, ...]
    mode: str
    flags: NDArray[np.int64] | None = None
    floating_Q: FloatArray | None = None

    @property
    def floating(self) -> bool:
        return self.tau_full is not None

    def rows(self, keep: NDArray[np.bool_] | NDArray[np.intp]) -> PreparedTrial:
        """The trial restricted to some rows.

        Parameters
        ----------
        keep : (N,) bool mask or row indices.

        Returns
        -------
        :class:`PreparedTrial` : the kept rows (names, notes and mode unchanged).
        """
        def sub(x: FloatArray | None) -> FloatArray | None:
            return None if x is None else x[keep]

        return PreparedTrial(self.time[keep], self.Q[keep], self.force[keep], self.point[keep],
                             self.moment[keep], sub(self.V), sub(self.A), sub(self.tau_full),
                             sub(self.pelvis_load), self.coordinates, self.notes, self.mode,
                             None if self.flags is None else self.flags[keep],
                             sub(self.floating_Q))


def check_load_scale(F: FloatArray, mass: float | None, *, ground: bool
                     ) -> tuple[NDArray[np.bool_], list[str]]:
    """The trial's foot forces ``F`` (N, 3) [N] against the body weight ``mass`` [kg] times
    standard gravity (:data:`~limb.conventions.GRAVITY`, whatever the model's gravity): the
    samples to refuse (``FLAG_IMPLAUSIBLE``) and the notes that say why.

    - a sample above :data:`~limb.conventions.MAX_FOOT_LOAD_BW` body weights;
    - every sample when the 90th percentile of ``|F|`` exceeds
      :data:`~limb.conventions.TRIAL_LOAD_SCALE_BW` body weights (the file's scale is wrong:
      a foot at that load most of the time is no human's);
    - with ``ground`` (a floating-base trial: ground reactions), a note only when ``|F|``
      never reaches :data:`~limb.conventions.MIN_GROUND_LOAD_BW` body weights but is not
      zero (forces in kN, or a foot never on a plate: which, the loads cannot tell); and the
      direction (:func:`_ground_direction`: a foot pulled down is refused, every sample when
      it is most of them: the plate's load, not the reaction; a force mostly horizontal under
      load is warned about: other axes); without ``ground`` (a robot's footplate, a leg
      press), a note when ``|F|`` never reaches :data:`~limb.conventions.MIN_ROBOT_LOAD_BW`
      body weights but is not zero (kN).

    A scale error within human loads (e.g. x2 on a walk) cannot be told from the loads alone.
    Without a mass nothing is checked."""
    N = F.shape[0]
    bad = np.zeros(N, dtype=bool)
    notes: list[str] = []
    if mass is None or N == 0:
        return bad, notes
    bw = mass * GRAVITY
    f = np.linalg.norm(F, axis=1)
    ok = np.isfinite(f)
    if not ok.any():
        return bad, notes
    fo = f[ok]
    p90 = float(np.percentile(fo, 90))
    peak = float(fo.max())
    if p90 > TRIAL_LOAD_SCALE_BW * bw:
        bad[ok] = True
        notes.append(f"the foot force exceeds {p90:.6g} N = {p90 / bw:.3g} body weights (of "
                     f"{mass:g} kg) in a tenth of the samples (a human foot: below "
                     f"{TRIAL_LOAD_SCALE_BW:g} there): every sample flagged implausible; check "
                     "the loads' units (N, not kN or N x 1000) and the subject's mass (--mass)")
        return bad, notes
    over = ok & (f > MAX_FOOT_LOAD_BW * bw)
    if over.any():
        bad |= over
        notes.append(f"{int(over.sum())} samples have a foot force above {MAX_FOOT_LOAD_BW:g} "
                     f"body weights ({MAX_FOOT_LOAD_BW * bw:.6g} N at {mass:g} kg; peak "
                     f"{peak:.6g} N): flagged implausible; check the loads' channels")
    if ground and 0.0 < peak < MIN_GROUND_LOAD_BW * bw:
        notes.append(f"warning: the foot force never exceeds {peak:.3g} N = {peak / bw:.2g} "
                     f"body weights (of {mass:g} kg): a foot on the ground carries more; the "
                     "loads may be in kN (give N), or the foot was never on a plate")
    if not ground and 0.0 < peak < MIN_ROBOT_LOAD_BW * bw:
        notes.append(f"warning: the foot force never exceeds {peak:.3g} N = {peak / bw:.2g} "
                     f"body weights (of {mass:g} kg): a leg on a footplate presses with more "
                     "(its weight alone is ~0.06); the loads may be in kN (give N)")
    if ground:
        bad |= _ground_direction(F, f, ok, bw, notes)
    return bad, notes


def _ground_direction(F: FloatArray, f: FloatArray, ok: NDArray[np.bool_], bw: float,
                      notes: list[str]) -> NDArray[np.bool_]:
    """The ground reactions' direction (world y up, OpenSim's axes): the ground pushes, so a
    foot pulled down by more than :data:`~limb.conventions.MIN_GROUND_LOAD_BW` body weights
    is refused (every sample when it is most of the loaded ones: the file holds the load on
    the plate, not its reaction on the foot); a force mostly horizontal under load is warned
    about (the loads' axes are not Y up)."""
    loaded = ok & (f >= MIN_GROUND_LOAD_BW * bw)
    n_loaded = int(loaded.sum())
    down = loaded & (F[:, 1] < -MIN_GROUND_LOAD_BW * bw)
    n_down = int(down.sum())
    if n_loaded and n_down > n_loaded // 2:
        notes.append(f"the vertical foot force points down (the ground pulling the foot) in "
                     f"{n_down} of the {n_loaded} loaded samples: every sample flagged "
                     "implausible; the file holds the load on the plate, not its reaction on "
                     "the foot: negate the forces and moments (limb lab import checks this "
                     "for C3D: --plate-sign)")
        return ok.copy()
    if n_down:
        notes.append(f"{n_down} samples have a vertical foot force pulling the foot down by "
                     f"more than {MIN_GROUND_LOAD_BW:g} body weights (the ground only "
                     "pushes): flagged implausible; check the plate's zero offset and channels")
    if n_loaded:
        up = np.abs(F[loaded, 1]) / f[loaded]
        if float(np.median(up)) < 0.5:
            notes.append(f"warning: the foot force is mostly horizontal under load (its "
                         f"vertical, y, share {float(np.median(up)):.2f} at the median): the "
                         "loads are not in OpenSim's axes (Y up, as the kinematics)? Give them "
                         "in the ground frame of the kinematics")
    return down


IMPLAUSIBLE_LOAD_NOTE = "samples have an implausible foot load ("
"""How :func:`prepare_trial`'s note of the samples its inverse dynamics flagged implausible
goes on after their count (``limb estimate`` says them once, in its own warning)."""


def prepare_trial(kinematics: Storage, loads: FootLoads | None, leg: LimbModel, *,
                  dynamic: bool = False, cutoff_hz: float | None = 6.0,
                  body: str = "calcn_r", floating: LimbModel | None = None,
                  inverse_dynamics: Callable[..., FloatingDynamics] | None = None,
                  mass: float | None = None) -> PreparedTrial:
    """The one place a trial is prepared for the estimator: coordinates from the file,
    loads resampled onto the kinematics times, derivatives, and for a floating-base trial the
    inverse dynamics (see the module documentation).

    Parameters
    ----------
    kinematics : the coordinates (OpenSim or limb names; with the six ``ground_pelvis``
        columns: a floating-base trial, loads in the ground frame).
    loads : the foot load, or ``None`` (no external load).
    leg : the fixed-base limb (its folder, locks and gravity are reused for the floating one).
    dynamic : the full dynamic model (velocities and accelerations by
        :func:`smooth_derivatives`); otherwise quasi-static.
    cutoff_hz : low-pass cutoff for ``dynamic`` [Hz] (``None``: no filter).
    body : the body the load acts on.
    floating : the floating-base limb of ``leg``'s folder (default: built here).
    inverse_dynamics : the floating-base inverse dynamics, with the signature of
        :func:`floating_inverse_dynamics` (the default, Pinocchio; the online room passes its
        compiled one, :class:`online.dynamics.FloatingDynamicsKernel`).
    mass : the subject's mass [kg] for the loads' scale check (:func:`check_load_scale`;
        default the model's ``body_mass``): the samples it refuses are flagged implausible
        and skipped.

    Returns
    -------
    :class:`PreparedTrial`.

    Raises
    ------
    DataFileError : missing coordinate columns.
    InputError : loads that do not overlap the kinematics, too few samples to differentiate.
    """
    t = kinematics.time
    N = t.shape[0]
    notes: list[str] = []
    floating_trial = has_pelvis(kinematics)
    fl = Qf = ht = None
    if floating_trial:
        fl = floating if floating is not None else floating_model(leg)
        Qf = trial_coordinates(kinematics, fl.coordinates)
        gaps = kinematics_gaps(kinematics, t, Qf, fl.coordinates)
        if gaps:
            notes.append(gaps)
        if loads is not None and loads.body in ("", "calcn_r"):
            ht = _heel_toe(fl, Qf)  # (the load checks below judge the right foot's)
            if body == "calcn_r":
                loads, far_note = reexpress_far_loads(loads, t, *ht, _up(fl), body)
                if far_note:
                    notes.append(far_note)
    if loads is None:
        F = P = M = np.zeros((N, 3))
        notes.append("no external load")
    else:
        rl = resample_loads(loads, t)
        F, P, M = rl.force, rl.point, rl.moment
        gone = ~(np.isfinite(F).all(axis=1) & np.isfinite(P).all(axis=1)
                 & np.isfinite(M).all(axis=1))
        span = (t >= loads.time[0]) & (t <= loads.time[-1])
        outside = int(np.count_nonzero(gone & ~span))
        inside = np.flatnonzero(gone & span)
        notes.append(f"loads on {body}: {rl.description}")
        if outside:
            notes.append(f"{outside} kinematics samples lie outside the loads' time span "
                         f"[{loads.time[0]:.6g}, {loads.time[-1]:.6g}] s (flagged nonfinite)")
        if inside.size:  # (ux16 9: a NaN in the loads was said to lie outside their span)
            notes.append(f"{inside.size} kinematics samples fall where the loads hold NaN or "
                         f"inf (the first at t = {t[inside[0]]:.6g} s; flagged nonfinite): "
                         "a gap in the loads file")
    if loads is not None and floating_trial:
        fin = np.isfinite(F).all(axis=1)
        if fin.any() and not np.any(F[fin]):
            notes.append(f"warning: the load on {body} is zero in every sample: a foot on the "
                         "ground carries its share of the body weight; the loads' columns for "
                         "this foot may be empty, or the plate mapped to the other foot (the "
                         "loads .xml's applied_to_body)")
        body_kg = mass if mass is not None else leg.body_mass
        if body_kg is not None:
            notes += _torque_notes(F, M, leg.gravity, body_kg * GRAVITY)
    scale_bad, scale_notes = check_load_scale(
        F, mass if mass is not None else leg.body_mass, ground=floating_trial)
    notes += scale_notes
    if scale_bad.any():  # refused: nothing is computed from these loads
        F, P, M = (np.where(scale_bad[:, None], np.nan, x) for x in (F, P, M))
    kind = "full dynamic model" if dynamic else "quasi-static"
    if floating_trial:
        assert fl is not None and Qf is not None
        idyn = inverse_dynamics or floating_inverse_dynamics
        if loads is not None:
            body_kg = mass if mass is not None else leg.body_mass
            if body_kg and ht is not None:
                sync = sync_note(t, Qf, fl, loads, body_kg * GRAVITY, ht)
                if sync:
                    notes.append(sync)
                notes += gait_load_notes(t, *ht, F, body_kg * GRAVITY, _up(fl))
                if not sync:  # (loads out of sync land off the foot too: said there)
                    off = line_off_foot_note(F, P, M, *ht, body_kg * GRAVITY)
                    if off:
                        notes.append(off)
                still = unloaded_stance_note(t, *ht, F, body_kg * GRAVITY, _up(fl))
                if still:
                    notes.append(still)
        if dynamic:
            glitch, gnote = glitch_rows(t, Qf, cutoff_hz)
            if glitch.any():
                notes.append(gnote)
                scale_bad = scale_bad | glitch
                F, P, M = (np.where(glitch[:, None], np.nan, x) for x in (F, P, M))
            d = smooth_derivatives(t, Qf, cutoff_hz)
            Qf, Vf, Af = d.q, d.v, d.a
            notes.append(f"velocities and accelerations: {d.description}")
        else:
            Vf = Af = np.zeros_like(Qf)
        fd = idyn(fl, leg, Qf, Vf, Af, F, P, M, body)
        cols = [fl.coordinates.index(c) for c in leg.coordinates]
        bad = 0 if fd.flags is None else int(np.count_nonzero(fd.flags & FLAG_IMPLAUSIBLE))
        if bad:
            notes.append(f"{bad} {IMPLAUSIBLE_LOAD_NOTE}force above "
                         f"{MAX_FOOT_FORCE:g} N, torque above {MAX_FOOT_TORQUE:g} N m, or the "
                         f"point more than {MAX_POINT_DISTANCE:g} m from {body}; flagged "
                         "implausible: check the units of the loads file, or whether the load "
                         "is this foot's: another foot's, or a plate's crosstalk in swing)")
        flags = fd.flags
        if scale_bad.any():
            flags = np.zeros(N, dtype=np.int64) if flags is None else flags.copy()
            flags[scale_bad] = FLAG_IMPLAUSIBLE
        return PreparedTrial(t, Qf[:, cols], F, P, M, Vf[:, cols] if dynamic else None, None,
                             fd.tau_full, fd.pelvis_load, leg.coordinates, tuple(notes),
                             f"{kind}, floating base", flags=flags, floating_Q=Qf)
    Q = trial_coordinates(kinematics, leg.coordinates)
    gaps = kinematics_gaps(kinematics, t, Q, leg.coordinates)
    if gaps:
        notes.append(gaps)
    body_kg = mass if mass is not None else leg.body_mass
    if loads is not None and body == "calcn_r" and body_kg:
        f = np.linalg.norm(F, axis=1)
        rows = np.flatnonzero(np.isfinite(f) & (f >= LOADED_BW * body_kg * GRAVITY))
        if rows.size > LINE_CHECK_ROWS:
            rows = rows[np.linspace(0, rows.size - 1, LINE_CHECK_ROWS).astype(int)]
        if rows.size >= 10:
            off = line_off_foot_note(F[rows], P[rows], M[rows], *_heel_toe(leg, Q[rows]),
                                     body_kg * GRAVITY)
            if off:
                notes.append(off)
    V = A = None
    if dynamic:
        glitch, gnote = glitch_rows(t, Q, cutoff_hz)
        if glitch.any():
            notes.append(gnote)
            scale_bad = scale_bad | glitch
            F, P, M = (np.where(glitch[:, None], np.nan, x) for x in (F, P, M))
        d = smooth_derivatives(t, Q, cutoff_hz)
        notes.append(f"velocities and accelerations: {d.description}")
        Q, V, A = d.q, d.v, d.a
    return PreparedTrial(t, Q, F, P, M, V, A, None, None, leg.coordinates, tuple(notes),
                         f"{kind}, fixed base",
                         flags=np.where(scale_bad, FLAG_IMPLAUSIBLE, 0).astype(np.int64)
                         if scale_bad.any() else None)
