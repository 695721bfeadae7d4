"""Synthetic motion-lab C3D files with a known lab rotation, plate placement and marker set.

A walk of the default limb (gait2392 right leg, floating pelvis) along OpenSim's +X: the right
leg's 19 gait2392 markers from the model, left-foot markers ``L.Heel``, ``L.Toe.Tip``,
``L.Midfoot.Sup`` (the right foot half a cycle later, mirrored), a right-foot contact on
plate 1, a left-foot contact on plate 2 and an unloaded plate 3. Everything is built in
OpenSim axes, then rotated into the lab (``p_lab = R^T p_opensim`` for the given
``p_opensim = R p_lab``) and written with ezc3d: markers in mm, type-2 plates whose channels
hold the reaction (``sign=+1``) or the load on the plate (``sign=-1``), two raw EMG channels.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import ezc3d
import numpy as np

from limb.markers import default_marker_set
from limb.model import LimbModel

RATE = 100.0
RATIO = 10
N_FRAMES = 140
LEFT = ("L.Heel", "L.Toe.Tip", "L.Midfoot.Sup")
Z_UP = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
"""OpenSim = Z_UP @ lab: 'X=-y,Y=z,Z=-x' (a z-up lab whose walkway runs along -y)."""


@dataclass
class Synthetic:
    time: np.ndarray          # (n,) marker frames [s]
    q: np.ndarray             # (n, 12) floating limb coordinates [rad, m]
    names: tuple[str, ...]
    markers: np.ndarray       # (n, k, 3) OpenSim axes [m]
    t_analog: np.ndarray      # (n * RATIO,)
    loads: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # foot -> F, CoP, T (OpenSim)
    corners: list[np.ndarray]  # per plate (4, 3) OpenSim axes [m]


def walk() -> Synthetic:
    model = LimbModel(floating_base=True)
    ms = default_marker_set()
    n = N_FRAMES
    t = np.arange(n) / RATE
    ph = 2 * np.pi * t / (n / RATE)
    q = np.zeros((n, model.n))
    c = {nm: i for i, nm in enumerate(model.coordinates)}
    q[:, c["pelvis_tilt"]] = np.radians(3.0) * np.sin(ph)
    q[:, c["pelvis_list"]] = np.radians(2.0) * np.sin(2 * ph)
    q[:, c["pelvis_rotation"]] = np.radians(4.0) * np.cos(ph)
    q[:, c["pelvis_tx"]] = 1.2 * t
    q[:, c["pelvis_ty"]] = 0.95 + 0.01 * np.cos(2 * ph)
    q[:, c["pelvis_tz"]] = 0.3
    q[:, c["hip_flexion"]] = np.radians(15.0) * np.sin(ph)
    q[:, c["hip_adduction"]] = np.radians(3.0) * np.cos(ph)
    q[:, c["knee_flexion"]] = np.radians(5.0 + 25.0 * (1 - np.cos(ph)) / 2)
    q[:, c["ankle_dorsiflexion"]] = np.radians(5.0) * np.sin(ph + 0.5)
    q[:, c["subtalar_inversion"]] = np.radians(2.0) * np.sin(ph)

    def positions(qq: np.ndarray) -> np.ndarray:
        cfg = model.configuration(qq)
        return np.array([cfg.body_placement(m.body).act(np.asarray(m.location))
                         for m in ms.markers])

    right = np.array([positions(q[i]) for i in range(n)])
    shift = np.roll(q, n // 2, axis=0)
    shift[:, c["pelvis_tx"]] = q[:, c["pelvis_tx"]]
    foot = [ms.names.index(s) for s in ("R.Heel", "R.Toe.Tip", "R.Midfoot.Sup")]
    left = np.array([positions(shift[i])[foot] for i in range(n)])
    left[:, :, 2] = 2 * 0.3 - left[:, :, 2] - 0.0  # mirrored about the pelvis' sagittal plane
    names = ms.names + LEFT
    X = np.concatenate([right, left], axis=1)
    X[5:9, names.index("R.Thigh.Rear")] = np.nan  # a gap
    # contacts (0.5 s each): the CoP on the floor (Y = 0) under the foot markers' centroid
    ta = np.arange(n * RATIO) / (RATE * RATIO)
    loads = {}
    corners = []
    for foot_name, feet, (a, b) in (("right", ("R.Heel", "R.Toe.Tip", "R.Midfoot.Sup"),
                                     (0.15, 0.65)), ("left", LEFT, (0.75, 1.25))):
        s = np.clip((ta - a) / (b - a), 0.0, 1.0)
        on = (ta > a) & (ta < b)
        centre = X[:, [names.index(f) for f in feet]].mean(axis=1)
        cop = np.column_stack([np.interp(ta, t, centre[:, 0]) + 0.05 * s, np.zeros_like(s),
                               np.interp(ta, t, centre[:, 2])])
        F = np.zeros((ta.size, 3))
        F[:, 1] = 700.0 * np.sin(np.pi * s) + 150.0 * np.sin(2 * np.pi * s) ** 2
        F[:, 0] = 90.0 * np.sin(2 * np.pi * s)
        F[:, 2] = 20.0 * np.sin(np.pi * s)
        T = np.zeros((ta.size, 3))
        T[:, 1] = 4.0 * np.sin(np.pi * s)
        F[~on] = 0.0
        T[~on] = 0.0
        loads[foot_name] = (F, cop, T)
        lo = cop[on].min(axis=0) - 0.15
        hi = cop[on].max(axis=0) + 0.15
        corners.append(np.array([[hi[0], 0, lo[2]], [lo[0], 0, lo[2]], [lo[0], 0, hi[2]],
                                 [hi[0], 0, hi[2]]]))
    corners.append(corners[0] + np.array([0.0, 0.0, -1.5]))  # plate 3, away from the walk
    return Synthetic(t, q, names, X, ta, loads, corners)


def _plate_axes(corners: np.ndarray) -> np.ndarray:
    ax = corners[0] - corners[1]
    ay = corners[0] - corners[3]
    az = np.cross(ax, ay)
    ay = np.cross(az, ax)
    return np.column_stack([v / np.linalg.norm(v) for v in (ax, ay, az)])


def write(path: Path, syn: Synthetic, R: np.ndarray = Z_UP, *, sign: float = 1.0,
          emg: bool = True, corner_order: tuple[int, ...] = (0, 1, 2, 3),
          moment_unit: str = "Nmm", point_unit: str = "mm") -> None:
    """Write ``syn`` as a C3D file in the lab whose axes are ``p_opensim = R p_lab``;
    ``corner_order`` lists plate 1's corners in that order (the channels stay those of the
    true axes: a file whose corners are misordered); ``moment_unit`` ``"Nm"`` writes the moment
    channels in N m and labels them so (ezc3d takes N mm from POINT:UNITS); ``point_unit``
    ``"cm"`` writes the markers, corners and origin in cm and the moments in N cm."""
    u = {"mm": 1e3, "cm": 1e2}[point_unit]
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [RATE]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(syn.names)
    c["parameters"]["POINT"]["UNITS"]["value"] = [point_unit]
    pts = np.ones((4, len(syn.names), syn.time.size))
    pts[:3] = np.transpose(syn.markers @ R * u, (2, 1, 0))  # (p_os @ R) = (R^T p_os)^T
    c["data"]["points"] = pts
    origin_mm = np.array([0.0, 0.0, -40.0]) * u / 1e3  # (in the point unit)
    chans, labels, units = [], [], []
    corners_lab = []
    na = syn.t_analog.size
    plate_loads = [syn.loads["right"], syn.loads["left"],
                   (np.zeros((na, 3)), np.zeros((na, 3)), np.zeros((na, 3)))]
    for k, corners in enumerate(syn.corners):
        F, cop, T = plate_loads[k]
        cl = corners @ R  # lab, m
        corners_lab.append(cl)
        Rp = _plate_axes(cl)
        centre = cl.mean(axis=0)
        F_lab, cop_lab, T_lab = F @ R, cop @ R, T @ R
        M_c = np.cross(cop_lab - centre, F_lab) + T_lab  # about the surface centre [N m]
        f = sign * F_lab @ Rp           # plate axes
        m_c = sign * M_c @ Rp * u       # N mm (N cm)
        m = m_c - np.cross(f, origin_mm)
        for j, a in enumerate("xyz"):
            chans.append(f[:, j])
            labels.append(f"F{a}{k + 1}")
            units.append("N")
        for j, a in enumerate("xyz"):
            chans.append(m[:, j] * (1e-3 if moment_unit == "Nm" else 1.0))
            labels.append(f"M{a}{k + 1}")
            units.append(moment_unit if point_unit == "mm" else "N" + point_unit)
    if emg:
        rng = np.random.default_rng(3)
        burst = (np.sin(2 * np.pi * syn.t_analog / 1.4) > 0.3).astype(float)
        for j in range(2):
            chans.append((0.2 + burst * (1 + j)) * rng.standard_normal(na) * 1e-4)
            labels.append(f"EMG{j + 1}")
            units.append("V")
    c["parameters"]["ANALOG"]["RATE"]["value"] = [RATE * RATIO]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = tuple(labels)
    c["parameters"]["ANALOG"]["UNITS"]["value"] = units
    c["data"]["analogs"] = np.array(chans)[np.newaxis]
    fp = c["parameters"]["FORCE_PLATFORM"]
    n_pl = len(syn.corners)
    fp["USED"]["value"] = [n_pl]
    fp["TYPE"]["value"] = [2] * n_pl
    fp["ZERO"]["value"] = [1, 0]
    corners_lab[0] = corners_lab[0][list(corner_order)]
    fp["CORNERS"]["value"] = np.stack([cl.T * u for cl in corners_lab], axis=2)
    fp["ORIGIN"]["value"] = np.tile(origin_mm.reshape(3, 1), (1, n_pl))
    fp["CHANNEL"]["value"] = np.arange(1, 6 * n_pl + 1, dtype=float).reshape(n_pl, 6).T
    c.write(str(path))
