"""Lab axes -> OpenSim axes (X forward, Y up, Z to the right).

A lab states its axes (``--lab-axes "X=-y,Y=z,Z=-x"``: OpenSim's X is the lab's -y, ...) or they
are found from the data (``auto``). Either way the result is a rotation ``R`` (3 x 3, det +1)
with ``p_opensim = R p_lab`` for every point, force and moment, and a line per decision.

Automatic decision (:func:`detect_lab_axes`)
    Up. With force plates: the normal of the plates' surfaces (their corners), pointing to the
    side where the markers are (the subject stands on the plates). Without plates: the markers'
    vertical spread -- per frame, the direction of largest spread of the marker cloud (a
    standing or walking body is taller than it is long or wide), averaged as ``sum v v^T`` over
    the frames -- pointing from the foot markers towards the pelvis markers.
    Forward. The horizontal travel of the pelvis markers (each marker from its first to its last
    present frame, summed; the centroid of all markers without pelvis markers); if they travel
    less than 0.3 m (a static trial, a treadmill), the facing direction: from the posterior
    (PSIS, sacral) to the anterior (ASIS) pelvis markers, else from the heel to the toe markers.
    Snapping. A direction within 10 deg of a signed lab axis becomes that axis exactly (labs are
    set up along their axes); otherwise the measured direction is kept and the report says so.
    ``Z = X x Y`` completes the right-handed frame.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from limb.errors import InputError, OptionError
from limb.io.trc import MarkerData
from limb.lab.names import BodyMap, foot_markers, pelvis_front_back, pelvis_markers, toe_heel

__all__ = ["LabAxes", "detect_lab_axes", "lab_axes_argument", "parse_lab_axes"]

FloatArray = NDArray[np.float64]

SNAP_DEG = 10.0
"""A measured direction within this angle of a signed lab axis becomes that axis."""
MIN_TRAVEL_M = 0.3
"""Below this horizontal pelvis travel the walking direction is not used (static trials)."""

_AXIS = {"x": 0, "y": 1, "z": 2}
_SPEC_RE = re.compile(r"^\s*([XYZ])\s*=\s*([+-]?)\s*([xyz])\s*$")


def _spec_of(R: FloatArray) -> str:
    """``X=-y,Y=z,Z=-x`` for a signed permutation, else ""."""
    parts = []
    for i, name in enumerate("XYZ"):
        row = R[i]
        j = int(np.argmax(np.abs(row)))
        if abs(abs(row[j]) - 1.0) > 1e-12 or np.count_nonzero(np.abs(row) > 1e-12) != 1:
            return ""
        parts.append(f"{name}={'-' if row[j] < 0 else ''}{'xyz'[j]}")
    return ",".join(parts)


@dataclass(frozen=True, eq=False)
class LabAxes:
    """The lab -> OpenSim rotation: ``p_opensim = rotation @ p_lab``; ``how`` is ``"given"``,
    ``"auto"`` or ``"none"`` (the file's axes are OpenSim's); ``reasons`` say why, one line
    each."""

    rotation: FloatArray
    how: str = "given"
    reasons: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        R = np.array(self.rotation, dtype=np.float64)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)) or \
                not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
            raise InputError(f"lab axes rotation {R.tolist()} must be a 3 x 3 rotation matrix "
                             "(orthonormal, det +1)")
        R.setflags(write=False)
        object.__setattr__(self, "rotation", R)

    @classmethod
    def identity(cls, reason: str = "the file's axes are OpenSim's (no conversion)") -> LabAxes:
        return cls(np.eye(3), "none", (reason,))

    @property
    def spec(self) -> str:
        """``"X=-y,Y=z,Z=-x"`` when the axes are a signed permutation, else ``""``."""
        return _spec_of(self.rotation)

    def describe(self) -> str:
        """The mapping in one phrase: the spec, or the matrix rows."""
        return self.spec or "rotation " + "; ".join(
            " ".join(f"{v:+.4f}" for v in row) for row in self.rotation)

    def apply(self, p: FloatArray) -> FloatArray:
        """Points, forces or moments (..., 3) in the lab -> OpenSim axes."""
        return np.asarray(p, dtype=np.float64) @ self.rotation.T

    def markers(self, data: MarkerData) -> MarkerData:
        """The same trajectories in OpenSim axes."""
        return MarkerData(data.names, data.time, self.apply(data.positions), data.units,
                          data.rate, data.source)


def parse_lab_axes(text: str) -> LabAxes:
    """``"X=-y,Y=z,Z=-x"`` (two or three of OpenSim's X, Y, Z, each a signed lab axis; a
    missing third completes the right-handed frame) or ``"opensim"`` / ``"none"`` (the file's
    axes are OpenSim's). :class:`OptionError` (an :class:`InputError`) names what is wrong."""
    t = text.strip()
    if t.lower() in ("opensim", "none", "identity"):
        return LabAxes.identity()
    example = "e.g. 'X=-y,Y=z,Z=-x' (OpenSim's X forward, Y up, Z right, each a signed lab axis)"
    rows: dict[int, FloatArray] = {}
    for part in t.split(","):
        m = _SPEC_RE.match(part)
        if not m:
            raise OptionError(f"lab axes {text!r}: {part.strip()!r} is not AXIS=[-]axis; give "
                              f"'auto' or {example}")
        i = "XYZ".index(m.group(1))
        if i in rows:
            raise OptionError(f"lab axes {text!r}: OpenSim axis {m.group(1)} is given twice; "
                              f"{example}")
        v = np.zeros(3)
        v[_AXIS[m.group(3)]] = -1.0 if m.group(2) == "-" else 1.0
        rows[i] = v
    if len(rows) < 2:
        raise OptionError(f"lab axes {text!r}: give at least two of X, Y, Z; {example}")
    used = [int(np.argmax(np.abs(v))) for v in rows.values()]
    if len(set(used)) != len(used):
        lab = "xyz"[next(j for j in used if used.count(j) > 1)]
        raise OptionError(f"lab axes {text!r}: lab axis {lab} is used twice; each OpenSim axis "
                          f"needs its own lab axis, {example}")
    if len(rows) == 2:
        missing = next(i for i in range(3) if i not in rows)
        a, b = rows[(missing + 1) % 3], rows[(missing + 2) % 3]
        rows[missing] = np.cross(a, b)
    R = np.stack([rows[0], rows[1], rows[2]])
    if np.linalg.det(R) < 0:
        fixed = _spec_of(np.stack([R[0], R[1], np.cross(R[0], R[1])]))
        raise OptionError(f"lab axes {text!r} are left-handed (a mirror image); the right-handed "
                          f"axes with this X and Y are {fixed!r}")
    return LabAxes(R, "given", (f"lab axes given: {_spec_of(R)}",))


def lab_axes_argument(text: str) -> str | LabAxes:
    """argparse ``type=`` for ``--lab-axes``: ``"auto"`` or a :class:`LabAxes`."""
    if text.strip().lower() == "auto":
        return "auto"
    return parse_lab_axes(text)


# ----------------------------------------------------------------------------- auto
def _snap(v: FloatArray, candidates: Sequence[int] = (0, 1, 2)) -> tuple[FloatArray, float, str]:
    """The signed lab axis nearest ``v`` among ``candidates`` (within :data:`SNAP_DEG`: returned
    exactly), the angle [deg] to it and its name (``"-y"``); else ``v`` normalised."""
    u = v / np.linalg.norm(v)
    j = max(candidates, key=lambda k: abs(u[k]))
    ang = math.degrees(math.acos(min(1.0, abs(float(u[j])))))
    name = f"{'-' if u[j] < 0 else '+'}{'xyz'[j]}"
    if ang <= SNAP_DEG:
        e = np.zeros(3)
        e[j] = math.copysign(1.0, float(u[j]))
        return e, ang, name
    return u, ang, name


def _plate_normal(corners: FloatArray) -> FloatArray:
    n = np.cross(corners[1] - corners[0], corners[3] - corners[0])
    return n / np.linalg.norm(n)


def _spread_axis(P: FloatArray) -> FloatArray | None:
    """Sign-free principal direction of the marker clouds (frames with >= 6 markers)."""
    acc = np.zeros((3, 3))
    used = 0
    step = max(1, P.shape[0] // 400)
    for k in range(0, P.shape[0], step):
        x = P[k][np.all(np.isfinite(P[k]), axis=1)]
        if x.shape[0] < 6:
            continue
        w, V = np.linalg.eigh(np.cov(x.T))
        v = V[:, -1]
        acc += np.outer(v, v)
        used += 1
    if used == 0:
        return None
    w, V = np.linalg.eigh(acc / used)
    return np.asarray(V[:, -1])


def _centroid(P: FloatArray, idx: Sequence[int]) -> FloatArray | None:
    if not idx:
        return None
    x = P[:, list(idx)].reshape(-1, 3)
    x = x[np.all(np.isfinite(x), axis=1)]
    return x.mean(axis=0) if x.size else None


def detect_lab_axes(data: MarkerData, plate_corners: Sequence[FloatArray] = (), *,
                    body_map: BodyMap | None = None) -> LabAxes:
    """The lab -> OpenSim axes found from ``data`` (lab axes) and the plates' corners (4, 3)
    [m] (module doc). :class:`InputError` when up or forward cannot be told, naming the fix."""
    P = data.positions
    names = data.names
    reasons: list[str] = []
    pel = [names.index(n) for n in pelvis_markers(names, body_map)]
    feet = [names.index(n) for s in ("right", "left") for n in foot_markers(names, s, body_map)]
    fix = "state the axes with --lab-axes, e.g. 'X=-y,Y=z,Z=-x'"
    # up
    if len(plate_corners):
        normals = [_plate_normal(np.asarray(c, dtype=float)) for c in plate_corners]
        ref = normals[0]
        n = np.sum([v if v @ ref >= 0 else -v for v in normals], axis=0)
        n /= np.linalg.norm(n)
        spread = max(math.degrees(math.acos(min(1.0, abs(float(v @ n))))) for v in normals)
        surface = float(np.mean([np.mean(np.asarray(c, dtype=float), axis=0) @ n
                                 for c in plate_corners]))
        h = P.reshape(-1, 3) @ n - surface
        h = h[np.isfinite(h)]
        if h.size == 0:
            raise InputError(f"{data.where}: no marker is present, so the side of the plates the "
                             f"subject stands on is unknown; {fix}")
        med = float(np.median(h))
        if med < 0:
            n, med = -n, -med
        up, ang, name = _snap(n)
        what = f"normal of the {len(plate_corners)} plates' surfaces" if len(plate_corners) > 1 \
            else "normal of the plate's surface"
        reasons.append(f"up: {name} ({what}, {ang:.2f} deg from {name}"
                       + (f", plates within {spread:.2f} deg of each other" if len(normals) > 1
                          else "")
                       + f"; the markers lie above it, median {med:.2f} m)")
    else:
        v = _spread_axis(P)
        if v is None:
            raise InputError(f"{data.where}: no frame has 6 or more markers, so the vertical "
                             f"cannot be found from the markers' spread; {fix}")
        top = _centroid(P, pel) if pel else None
        bottom = _centroid(P, feet) if feet else None
        if bottom is None:
            raise InputError(f"{data.where}: without force plates the up direction comes from "
                             f"the foot markers (below the others), and none was recognised by "
                             f"name; give --bodies map.json or {fix}")
        if top is None:
            top = _centroid(P, list(range(len(names))))
        assert top is not None
        d = float((top - bottom) @ v)
        if d < 0:
            v, d = -v, -d
        up, ang, name = _snap(v)
        reasons.append(f"up: {name} (the markers' largest spread, {ang:.2f} deg from {name}; "
                       f"the {'pelvis' if pel else 'marker'} centroid lies {d:.2f} m above the "
                       f"foot markers)")
    # forward
    horiz = [j for j in range(3) if abs(up[j]) < 0.5] if np.count_nonzero(up) == 1 else [0, 1, 2]

    def flat(x: FloatArray) -> FloatArray:
        return np.asarray(x - (x @ up) * up)

    idx = pel if pel else list(range(len(names)))
    travel = np.zeros(3)
    lengths = []
    for j in idx:
        ok = np.flatnonzero(np.all(np.isfinite(P[:, j]), axis=1))
        if ok.size >= 2:
            d3 = flat(P[ok[-1], j] - P[ok[0], j])
            travel += d3
            lengths.append(float(np.linalg.norm(d3)))
    dist = float(np.median(lengths)) if lengths else 0.0
    who = f"the pelvis markers {', '.join(names[j] for j in pel)}" if pel else \
        "the markers' centroid (no pelvis marker recognised)"
    if dist >= MIN_TRAVEL_M and np.linalg.norm(travel) > 0:
        fwd_raw = travel
        fwd, ang, fname = _snap(fwd_raw, horiz)
        reasons.append(f"forward: {fname} ({who} travel {dist:.2f} m, {ang:.2f} deg from "
                       f"{fname})")
    else:
        front, back = pelvis_front_back(names)
        toes, heels = toe_heel(names)
        pairs = [(front, back, "from the posterior to the anterior pelvis markers"),
                 (toes, heels, "from the heel to the toe markers")]
        for a, b, text in pairs:
            ca = _centroid(P, [names.index(n) for n in a])
            cb = _centroid(P, [names.index(n) for n in b])
            if ca is not None and cb is not None and np.linalg.norm(flat(ca - cb)) > 0.03:
                fwd, ang, fname = _snap(flat(ca - cb), horiz)
                reasons.append(f"forward: {fname} (facing direction {text}, {ang:.2f} deg from "
                               f"{fname}; {who} travel only {dist:.2f} m)")
                break
        else:
            raise InputError(f"{data.where}: {who} travel {dist:.2f} m (at least "
                             f"{MIN_TRAVEL_M:g} m needed to take the walking direction) and no "
                             f"ASIS/PSIS or heel/toe markers were recognised by name to give "
                             f"the facing direction; {fix}")
    if np.count_nonzero(up) != 1 or np.count_nonzero(fwd) != 1:
        fwd = flat(fwd)
        fwd /= np.linalg.norm(fwd)
        reasons.append("the lab is not aligned with these directions: the measured ones are "
                       "used (the report's angles)")
    R = np.stack([fwd, up, np.cross(fwd, up)])
    axes = LabAxes(R, "auto", ())
    reasons.append(f"OpenSim axes: {axes.describe()}")
    return LabAxes(R, "auto", tuple(reasons))
