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
    ``acl_force_N`` / ``pcl_force_N`` > 0 is tension in the link.
"""

from __future__ import annotations

import math
from typing import Final

GRAVITY: Final[float] = 9.80665
"""Standard gravity [m/s^2]; applied along -y of the ground frame."""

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
# the reasons it is not a plain result. Bits 10-11 are internal to the compiled tick.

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
"""Closed form only: some force is negative or above F_max (the unbounded solution)."""
FLAG_KNEE: Final[int] = 64
"""The knee reaction could not be split into compressive contact and cruciate tension, or the
four-bar could not close at this flexion."""

FLAG_CAPPED: Final[int] = 128
"""The solver reached its iteration cap (the bound on a tick's time): the least-residual
forces were returned (with ``FLAG_INFEASIBLE`` when they needed reserves)."""

FLAG_TENSION: Final[int] = 256
"""The knee's contact normal force came out negative: the solution pulls the femur and tibia
apart (the closed form's pushing antagonists can do that). A contact cannot pull: the contact
columns of such rows are not a contact force (``FLAG_KNEE`` is set too)."""

FLAGS: Final[dict[str, int]] = {
    "nonfinite": FLAG_NONFINITE, "out_of_range": FLAG_OUT_OF_RANGE,
    "out_of_band": FLAG_OUT_OF_BAND, "infeasible": FLAG_INFEASIBLE, "solver": FLAG_SOLVER,
    "bounds": FLAG_BOUNDS, "knee": FLAG_KNEE, "capped": FLAG_CAPPED, "tension": FLAG_TENSION}
"""Flag names (as in summaries and file headers) and their bits."""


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
