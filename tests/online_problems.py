"""Shared test problems for the online solvers: configurations and loads with known character."""

from __future__ import annotations

import numpy as np

from limb.model import LimbModel


def foot_load(model: LimbModel, q: np.ndarray, fy: float = 300.0, fx: float = 0.0):
    """A robot force on the heel region of the foot (world frame)."""
    cfg = model.configuration(q)
    P = cfg.body_placement("calcn_r").act(np.array([0.08, -0.03, 0.0]))
    return np.array([fx, fy, 0.0]), P, np.zeros(3)


# (name, q [deg], fy [N]): loads the muscles can carry without hitting a bound (light), and one
# they cannot (infeasible)
LIGHT = [("squat_30", [20, 0, 0, 30, 10, 0], 30.0), ("squat_60", [40, 2, 0, 60, 15, 0], 40.0),
         ("squat_90", [60, 0, 3, 90, 20, 2], 20.0)]
HEAVY = ("overload", [30, 0, 0, 60, 10, 0], 6000.0)


def under_foot(model: LimbModel, Q: np.ndarray, offset=(0.08, -0.03, 0.0)) -> np.ndarray:
    """Points on the sole, ``offset`` [m] in the calcaneus frame, for ``Q`` (n,) or (N, n)
    (world frame; NaN for a non-finite row): a foot load elsewhere than under the foot is
    implausible (FLAG_IMPLAUSIBLE beyond limb.conventions.MAX_POINT_DISTANCE)."""
    Qa = np.asarray(Q, dtype=float)
    rows = np.atleast_2d(Qa)
    out = np.full((rows.shape[0], 3), np.nan)
    for i, q in enumerate(rows):
        if np.all(np.isfinite(q)):
            out[i] = model.configuration(q, check=False).body_placement("calcn_r").act(
                np.asarray(offset, dtype=float))
    return out[0] if Qa.ndim == 1 else out
