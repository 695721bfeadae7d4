"""A synthetic slow squat on a rehabilitation robot (demo input of ``limb estimate``).

Kinematics (fixed pelvis, limb coordinates, degrees in the formulas)
    ``reps`` repetitions of period ``period_s`` [s]: knee flexion
    ``k(t) = (k_max / 2) (1 - cos(2 pi t / period))`` from 0 to ``k_max`` (100 deg) and back;
    the other coordinates coupled to it (plausible squat synergies, ``k`` in degrees):

        hip_flexion        = 0.95 k - 0.001 k^2          (85 deg at k = 100)
        hip_adduction      = -0.03 k                     (3 deg abduction at depth)
        hip_rotation       = 0.05 k
        ankle_dorsiflexion = 0.42 k - 0.0008 k^2         (34 deg at k = 100)
        subtalar_inversion = 0

    plus, on every coordinate but the knee, a slow deviation (a sum of four sinusoids of
    0.05-0.4 Hz, random phases, SD ``drift_deg``) and white measurement noise (SD
    ``noise_deg``); the knee gets the white noise only.

Robot force on the foot (world = pelvis frame, gravity -y)
    A leg-press-like force that pushes the foot up and towards the hip: at the sole point
    ``SOLE`` of ``calcn_r`` (body frame [m]), along ``u = unit(u_hip + e_y)``, the bisector of
    the unit vector ``u_hip`` from that point to the hip centre (``femur_r`` origin) and the
    pelvis-frame vertical ``e_y`` (a pure hip-line force would leave the hip extensors idle, a
    vertical one the knee extensors: the bisector gives extensor moments at both, as in a
    squat), of magnitude ``0.5 (body_mass + load) g`` [N] (the body-weight share of
    one leg plus half the load, as in a two-leg squat with a backpack of ``load`` kg), plus white
    sensor noise of SD ``force_noise_n`` [N] per axis. The free moment is zero.

Closed-chain variant (:func:`closed_chain_squat`: the 2022 paper's protocol, section 2.4)
    The same coupled coordinates and drift, but the foot stands still on a force plate (or a
    robot's footplate) and the pelvis moves: the ground-frame pelvis pose (OpenSim's six
    ``ground_pelvis`` coordinates, :data:`limb.model.FLOATING_COORDINATES`) is what closes the
    chain through the fixed foot, ``T_ground_pelvis = T_ground_foot T_pelvis_foot(q)^-1``. The
    measurement noise (SD ``noise_deg``) is added to the six leg coordinates and the pelvis
    pose is then recomputed from the noisy ones, so the foot stays exactly where it stands (as
    a marker-based IK puts a foot that does not move; adding independent noise to the pelvis
    as well would shake the foot by millimetres every sample). The plate's force on the foot
    is ``0.5 (body_mass + load) (g e_y + a_pelvis)`` [N] (half the body's weight plus the
    inertia of its centre of mass, taken to move with the pelvis origin; ``a_pelvis`` by
    central differences of the noise-free motion, h = 1 ms), at the sole point ``SOLE`` (fixed
    on the plate), plus white sensor noise of SD ``force_noise_n`` [N] per axis; no free moment.

All random numbers come from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from limb.conventions import COORDINATES, GRAVITY
from limb.errors import InputError
from limb.model import FLOATING_COORDINATES, LimbModel

FloatArray = NDArray[np.float64]

SOLE = (0.10, -0.03, 0.0)
"""Point of application of the robot force in the ``calcn_r`` frame [m] (mid-foot sole)."""

LOADS_KG = (0.0, 6.0, 12.0)
"""The paper's three load conditions (no load, 6 kg and 12 kg backpacks)."""


@dataclass(frozen=True, eq=False)
class SquatTrial:
    """``time`` (N,) [s]; ``q`` (N, 6) [rad] in :data:`limb.conventions.COORDINATES` order;
    the foot load ``force`` [N] at ``point`` [m] plus ``moment`` [N m] (N, 3), world frame
    (the pelvis frame of a fixed-pelvis trial, the ground of a closed-chain one); ``load_kg``
    the backpack load; ``pelvis`` (N, 6) [rad, m] the ground-frame pelvis coordinates in
    :data:`limb.model.FLOATING_COORDINATES` order (closed-chain trials), else ``None``."""

    time: FloatArray
    q: FloatArray
    force: FloatArray
    point: FloatArray
    moment: FloatArray
    load_kg: float
    pelvis: FloatArray | None = None


def _drift_function(rng: np.random.Generator, sd: float) -> Callable[[FloatArray], FloatArray]:
    f = rng.uniform(0.05, 0.4, 4)
    ph = rng.uniform(0.0, 2.0 * math.pi, 4)

    def drift(t: FloatArray) -> FloatArray:
        s = np.sin(2.0 * math.pi * f[:, None] * t[None, :] + ph[:, None]).sum(axis=0)
        return sd * s / math.sqrt(2.0)  # 4 unit sinusoids have variance 2

    return drift


def _drift(rng: np.random.Generator, t: FloatArray, sd: float) -> FloatArray:
    return _drift_function(rng, sd)(t)


def _coupled_degrees(k: FloatArray) -> dict[str, FloatArray]:
    """The squat synergy: each coordinate [deg] as a function of knee flexion ``k`` [deg]."""
    return {
        "hip_flexion": 0.95 * k - 0.001 * k**2,
        "hip_adduction": -0.03 * k,
        "hip_rotation": 0.05 * k,
        "knee_flexion": k,
        "ankle_dorsiflexion": 0.42 * k - 0.0008 * k**2,
        "subtalar_inversion": np.zeros_like(k),
    }


def _check_arguments(name: str, reps: int, period_s: float, rate_hz: float, load_kg: float,
                     body_mass_kg: float) -> None:
    if reps < 1 or period_s <= 0 or rate_hz <= 0 or load_kg < 0 or body_mass_kg <= 0:
        raise InputError(f"{name} needs reps >= 1, period_s > 0, rate_hz > 0, "
                         f"load_kg >= 0, body_mass_kg > 0; got {reps}, {period_s}, {rate_hz}, "
                         f"{load_kg}, {body_mass_kg}")


def synthetic_squat(load_kg: float = 0.0, *, seed: int = 0, reps: int = 5,
                    period_s: float = 5.0, rate_hz: float = 40.0, knee_max_deg: float = 100.0,
                    body_mass_kg: float = 60.0, noise_deg: float = 0.2, drift_deg: float = 1.5,
                    force_noise_n: float = 2.0, model: LimbModel | None = None) -> SquatTrial:
    """One trial of the slow squat (see the module documentation)."""
    _check_arguments("synthetic_squat", reps, period_s, rate_hz, load_kg, body_mass_kg)
    model = model if model is not None else LimbModel()
    rng = np.random.default_rng(seed)
    N = int(round(reps * period_s * rate_hz)) + 1
    t = np.arange(N) / rate_hz
    k = 0.5 * knee_max_deg * (1.0 - np.cos(2.0 * math.pi * t / period_s))
    deg = _coupled_degrees(k)
    q = np.zeros((N, len(COORDINATES)))
    for j, c in enumerate(COORDINATES):
        x = deg[c] + rng.normal(0.0, noise_deg, N)
        if c != "knee_flexion":
            x = x + _drift(rng, t, drift_deg)
        q[:, j] = np.radians(x)
    q = np.clip(q, model.ranges[:, 0], model.ranges[:, 1])
    mag = 0.5 * (body_mass_kg + load_kg) * GRAVITY
    force = np.empty((N, 3))
    point = np.empty((N, 3))
    for i in range(N):
        cfg = model.configuration(q[i])
        P = cfg.body_placement("calcn_r").act(np.array(SOLE))
        hip = cfg.body_placement("femur_r").translation
        u = (hip - P) / np.linalg.norm(hip - P) + np.array([0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        point[i] = P
        force[i] = mag * u
    force += rng.normal(0.0, force_noise_n, (N, 3))
    return SquatTrial(t, q, force, point, np.zeros((N, 3)), float(load_kg))


def _pelvis_euler(R: FloatArray) -> tuple[float, float, float]:
    """``(tilt, list, rotation)`` [rad] of ``R = Rz(tilt) Rx(list) Ry(rotation)`` (OpenSim's
    ``ground_pelvis`` body-fixed Z-X-Y order; ``|list| < pi/2``)."""
    return (math.atan2(-R[0, 1], R[1, 1]), math.asin(max(-1.0, min(1.0, R[2, 1]))),
            math.atan2(-R[2, 0], R[2, 2]))


def closed_chain_squat(load_kg: float = 0.0, *, seed: int = 0, reps: int = 5,
                       period_s: float = 5.0, rate_hz: float = 40.0,
                       knee_max_deg: float = 100.0, body_mass_kg: float = 60.0,
                       noise_deg: float = 0.2, drift_deg: float = 1.5,
                       force_noise_n: float = 2.0, model: LimbModel | None = None
                       ) -> SquatTrial:
    """One closed-chain trial of the slow squat: the foot stands on a force plate, the pelvis
    moves (see the module documentation). ``force``, ``point``, ``moment`` and ``pelvis`` are
    in the ground frame (OpenSim's: y up); the foot's sole point ``SOLE`` is at height 0."""
    _check_arguments("closed_chain_squat", reps, period_s, rate_hz, load_kg, body_mass_kg)
    import pinocchio as pin

    model = model if model is not None else LimbModel()
    if model.floating_base:
        raise InputError("closed_chain_squat needs the fixed-base limb model (the pelvis pose "
                         "is computed from it)")
    rng = np.random.default_rng(seed)
    N = int(round(reps * period_s * rate_hz)) + 1
    t = np.arange(N) / rate_hz
    drift = {c: _drift_function(rng, drift_deg) for c in COORDINATES
             if c not in ("knee_flexion", "subtalar_inversion")}
    noise = np.radians(rng.normal(0.0, noise_deg, (N, len(COORDINATES))))
    lo, hi = model.ranges[:, 0], model.ranges[:, 1]

    def coordinates(tt: FloatArray) -> FloatArray:
        k = 0.5 * knee_max_deg * (1.0 - np.cos(2.0 * math.pi * tt / period_s))
        deg = _coupled_degrees(k)
        q = np.empty((tt.shape[0], len(COORDINATES)))
        for j, c in enumerate(COORDINATES):
            q[:, j] = np.radians(deg[c] + (drift[c](tt) if c in drift else 0.0))
        return q

    standing = model.configuration(np.zeros(len(COORDINATES))).body_placement("calcn_r")
    sole = standing.act(np.array(SOLE))
    foot = pin.SE3(standing.rotation, standing.translation - np.array([0.0, sole[1], 0.0]))

    def pelvis(q: FloatArray) -> FloatArray:
        out = np.empty((q.shape[0], len(FLOATING_COORDINATES)))
        for i in range(q.shape[0]):
            T = foot * model.configuration(q[i]).body_placement("calcn_r").inverse()
            out[i, :3] = _pelvis_euler(T.rotation)
            out[i, 3:] = T.translation
        return out

    h = 1e-3
    clean = np.clip(coordinates(t), lo, hi)
    p0 = pelvis(clean)[:, 3:]
    acc = (pelvis(np.clip(coordinates(t + h), lo, hi))[:, 3:] - 2.0 * p0
           + pelvis(np.clip(coordinates(t - h), lo, hi))[:, 3:]) / h**2
    q = np.clip(clean + noise, lo, hi)
    force = 0.5 * (body_mass_kg + load_kg) * (acc + np.array([0.0, GRAVITY, 0.0]))
    force += rng.normal(0.0, force_noise_n, (N, 3))
    point = np.tile(foot.act(np.array(SOLE)), (N, 1))
    return SquatTrial(t, q, force, point, np.zeros((N, 3)), float(load_kg), pelvis(q))


def loads_table(trial: SquatTrial) -> tuple[list[str], FloatArray]:
    """Labels and data of the OpenSim-style loads file (``ground_force_v[xyz]`` [N],
    ``ground_force_p[xyz]`` [m], ``ground_torque_[xyz]`` [N m])."""
    labels = [f"ground_force_v{a}" for a in "xyz"] + [f"ground_force_p{a}" for a in "xyz"]
    labels += [f"ground_torque_{a}" for a in "xyz"]
    return labels, np.hstack([trial.force, trial.point, trial.moment])
