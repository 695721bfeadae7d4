"""Marker inverse kinematics, one frame at a time (online pose reconstruction).

Problem (per frame)
    Given measured marker positions ``y_i`` [m] (lab or pelvis frame) and model markers
    ``x_i(q) = R_b(q) p_i + o_b(q)`` fixed in the limb's bodies (:mod:`limb.markers`), find the
    limb coordinates ``q`` (:class:`limb.model.LimbModel`, knee closed by the four-bar)::

        min_q  sum_{i present} w_i |y_i - x_i(q)|^2  +  sum_c w_c (q_c - q_c^*)^2
        s.t.   lo <= q <= hi                                     (joint limits)

    with the marker weights ``w_i`` (OpenSim ``IKMarkerTask`` weights) and optional coordinate
    tasks ``(q_c^*, w_c)`` (OpenSim ``IKCoordinateTask``, e.g. subtalar held at 0).

Method
    Bounded Levenberg-Marquardt. With ``e = y - x(q)`` (3k,), ``J = dx/dq`` (3k x n) and
    ``W = diag(w)``::

        H = J^T W J + W_c,   g = J^T W e + W_c (q^* - q)
        (H_FF + lambda diag(H_FF)) dq_F = g_F,    q <- clip(q + dq, lo, hi)

    ``F`` are the free coordinates: a coordinate at a bound whose gradient points outward is held
    there (projected Newton). ``lambda`` starts at ``1e-9``; a step that raises the cost is
    retried with ``lambda * 10`` (and ``lambda / 10`` after a success). The Jacobian of a marker
    on body ``b`` comes from Pinocchio's world-frame joint Jacobian ``J_b`` (6 x nv) of the
    serial chain and the four-bar velocity map ``G = dq_full/dq`` (:class:`limb.model.LimbModel`)::

        J_i = (J_b,lin - [x_i]_x J_b,ang) G

    all markers of a body at once (vectorised). Each frame starts from the previous solution
    (warm start); the first frame, or one after a failed frame, starts from the pelvis pose
    given by a weighted Kabsch fit of the pelvis markers (floating base) and the other
    coordinates at 0.

Upright check
    The trial must be in OpenSim's axes (Y up, gravity along -Y: what ``limb estimate``
    assumes). With a floating pelvis, the angle between the pelvis's up axis and Y is
    ``acos(cos(tilt) cos(list))`` (``R = Rz(tilt) Rx(list) Ry(rotation)``); :meth:`MarkerIK.solve`
    refuses a trial whose median angle exceeds :data:`UPRIGHT_LIMIT_DEG` (a z-up lab gives
    about 90 deg), with a :class:`~limb.errors.DataFileError` naming the fix.

Missing markers
    A NaN marker leaves that frame's fit (flag ``MISSING_MARKERS``). A frame whose present
    markers do not determine every coordinate (the column-scaled Jacobian of the present
    markers has a singular-value ratio below ``rank_tolerance``; cached per marker pattern) is
    flagged ``TOO_FEW_MARKERS`` and its row is NaN: it is not guessed.
"""

from __future__ import annotations

import enum
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray
from scipy.linalg.lapack import dposv as _dposv

from limb.conventions import COORDINATES
from limb.errors import DataFileError, InputError, UnknownNameError
from limb.io.coordinates import coordinates_to_opensim
from limb.io.storage import write_storage
from limb.io.trc import MarkerData
from limb.markers import (
    IKSetup,
    MarkerSet,
    check_marker_names,
    check_marker_scale,
    limb_coordinate_tasks,
)
from limb.model import FLOATING_COORDINATES, LimbModel

__all__ = ["UPRIGHT_LIMIT_DEG", "IKFlags", "IKFrame", "IKOptions", "IKResult", "MarkerIK",
           "check_upright", "kabsch", "pelvis_up_angle"]

FloatArray = NDArray[np.float64]


UPRIGHT_LIMIT_DEG = 45.0
"""Largest median angle [deg] between the pelvis's up axis and Y that a trial may have."""


def pelvis_up_angle(tilt: ArrayLike, list_: ArrayLike) -> FloatArray:
    """Angle [deg] between the pelvis's up axis and Y for ``pelvis_tilt``, ``pelvis_list``
    [rad]: ``acos(cos(tilt) cos(list))``."""
    c = np.cos(np.asarray(tilt, dtype=float)) * np.cos(np.asarray(list_, dtype=float))
    return np.asarray(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def check_upright(tilt: ArrayLike, list_: ArrayLike, where: str,
                  limit: float = UPRIGHT_LIMIT_DEG) -> float:
    """The median pelvis up angle [deg] over the finite samples (NaN if none); raises
    :class:`DataFileError` when it exceeds ``limit`` (module doc)."""
    t = np.asarray(tilt, dtype=float).reshape(-1)
    li = np.asarray(list_, dtype=float).reshape(-1)
    ok = np.isfinite(t) & np.isfinite(li)
    if not ok.any():
        return math.nan
    ang = float(np.median(pelvis_up_angle(t[ok], li[ok])))
    if ang > limit:
        raise DataFileError(
            f"{where}: the pelvis lies on its side (its up axis is {ang:.0f} deg from Y; median "
            f"pelvis_tilt {math.degrees(float(np.median(t[ok]))):.1f} deg, pelvis_list "
            f"{math.degrees(float(np.median(li[ok]))):.1f} deg; at most {limit:g} deg allowed): "
            "the markers are not in OpenSim's axes (Y up, gravity along -Y); convert them with "
            "'limb lab import' or give --lab-axes auto (or the axes, e.g. 'X=-y,Y=z,Z=-x')")
    return ang


class IKFlags(enum.IntFlag):
    """Per-frame status bits of the marker IK."""

    OK = 0
    MISSING_MARKERS = 1
    """Some markers were NaN and left out of this frame's fit."""
    TOO_FEW_MARKERS = 2
    """The present markers do not determine the coordinates: the row is NaN."""
    NOT_CONVERGED = 4
    """The iteration limit was reached before the step fell below the tolerance."""
    AT_LIMIT = 8
    """A coordinate ended at a joint limit."""


@dataclass(frozen=True)
class IKOptions:
    """Solver settings. ``tolerance`` [rad or m] on the largest step component;
    ``max_iterations`` per warm-started frame, ``cold_iterations`` for a cold start;
    ``rank_tolerance`` on ``s_min / s_max`` of the column-scaled Jacobian;
    ``max_marker_error`` [m]: a solution whose largest present-marker error exceeds it is flagged
    ``NOT_CONVERGED`` (a wrong local minimum)."""

    tolerance: float = 1e-4
    max_iterations: int = 20
    cold_iterations: int = 200
    rank_tolerance: float = 1e-6
    max_marker_error: float = 0.1

    def __post_init__(self) -> None:
        if not (self.tolerance > 0):
            raise InputError(f"tolerance = {self.tolerance!r} must be > 0")
        if self.max_iterations < 1 or self.cold_iterations < 1:
            raise InputError(f"max_iterations = {self.max_iterations} and cold_iterations = "
                             f"{self.cold_iterations} must be >= 1")


@dataclass(frozen=True)
class IKFrame:
    """One frame's solution: ``q`` (n,) [rad, m] (NaN if not solved), RMS and largest marker
    error [m] over the present markers, ``n_markers`` used, ``iterations``, ``flags``."""

    q: FloatArray
    rms_error: float
    max_error: float
    n_markers: int
    iterations: int
    flags: IKFlags


@dataclass(frozen=True, eq=False)
class IKResult:
    """IK of a trial: ``q`` (n_frames, n) in ``coordinates`` [rad, m]; per frame ``flags``
    (:class:`IKFlags` bits), ``rms_error``/``max_error`` [m], ``n_markers``, ``iterations``;
    ``marker_errors`` (n_frames, k) [m] distance model-measured per marker (NaN where missing);
    ``locked`` coordinates with their values [rad]."""

    time: FloatArray
    coordinates: tuple[str, ...]
    q: FloatArray
    flags: NDArray[np.int64]
    rms_error: FloatArray
    max_error: FloatArray
    n_markers: NDArray[np.int64]
    iterations: NDArray[np.int64]
    marker_names: tuple[str, ...]
    marker_errors: FloatArray
    locked: dict[str, float]

    def pelvis_up_angle(self) -> float:
        """Median angle [deg] between the pelvis's up axis and Y over the solved frames (NaN
        for a fixed base or no solved frame)."""
        if "pelvis_tilt" not in self.coordinates:
            return math.nan
        a = pelvis_up_angle(self.column("pelvis_tilt"), self.column("pelvis_list"))
        a = a[np.isfinite(a)]
        return float(np.median(a)) if a.size else math.nan

    def column(self, name: str) -> FloatArray:
        """The series of coordinate ``name``."""
        if name in self.locked:
            return np.full(self.time.shape, self.locked[name])
        try:
            return self.q[:, self.coordinates.index(name)]
        except ValueError:
            raise UnknownNameError("coordinate", name, self.coordinates) from None

    def limb_coordinates(self) -> FloatArray:
        """(n_frames, 6) in :data:`limb.conventions.COORDINATES` order [rad] (locked ones
        filled with their value)."""
        return np.stack([self.column(c) for c in COORDINATES], axis=1)

    def opensim_table(self) -> tuple[tuple[str, ...], FloatArray]:
        """OpenSim labels and values: pelvis rotations [deg], translations [m] (floating base
        only), then the six right-leg coordinates [deg] with OpenSim's signs."""
        labels: list[str] = []
        cols: list[FloatArray] = []
        for c in FLOATING_COORDINATES:
            if c in self.coordinates:
                v = self.column(c)
                labels.append(c)
                cols.append(v if c.endswith(("_tx", "_ty", "_tz")) else np.degrees(v))
        os_labels, deg = coordinates_to_opensim(self.limb_coordinates())
        labels += list(os_labels)
        data = np.column_stack(cols + [deg]) if cols else deg
        return tuple(labels), data

    def write_mot(self, path: str | os.PathLike[str], *, name: str = "Coordinates",
                  comments: Sequence[str] = ()) -> None:
        """Write an OpenSim-compatible ``.mot`` (``inDegrees=yes``; OpenSim names and signs);
        frames that were not solved are written as ``nan``."""
        labels, data = self.opensim_table()
        n_bad = int(np.count_nonzero(self.flags & IKFlags.TOO_FEW_MARKERS))
        extra = [f"limb marker IK: {self.time.size} frames, {n_bad} not solved (too few markers)"]
        write_storage(path, labels, self.time, data, name=name, in_degrees=True,
                      comments=list(comments) + extra)


def kabsch(local: FloatArray, world: FloatArray, w: FloatArray | None = None
           ) -> tuple[FloatArray, FloatArray]:
    """Rigid transform ``(R, t)`` minimising ``sum w_i |R p_i + t - y_i|^2`` (weighted Kabsch /
    Horn), for local points ``p`` (k, 3) and world points ``y`` (k, 3), k >= 3 non-collinear."""
    ww = np.ones(local.shape[0]) if w is None else np.asarray(w, float)
    ws = ww / ww.sum()
    pc = ws @ local
    yc = ws @ world
    Hm = (local - pc).T @ ((world - yc) * ws[:, None])
    U, _, Vt = np.linalg.svd(Hm)
    dfix = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, dfix]) @ U.T
    return R, yc - R @ pc


def _zxy_angles(R: FloatArray) -> tuple[float, float, float]:
    """(a, b, c) with ``R = Rz(a) Rx(b) Ry(c)`` (OpenSim ``ground_pelvis``: tilt, list,
    rotation)."""
    b = math.asin(max(-1.0, min(1.0, float(R[2, 1]))))
    c = math.atan2(-float(R[2, 0]), float(R[2, 2]))
    a = math.atan2(-float(R[0, 1]), float(R[1, 1]))
    return a, b, c


_LEVI = np.zeros((3, 3, 3))
for _a, _b, _d in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _LEVI[_a, _b, _d], _LEVI[_a, _d, _b] = 1.0, -1.0
_EPS = np.ascontiguousarray(_LEVI.transpose(1, 0, 2).reshape(9, 3))
"""``_EPS[(b, a), d] = eps_abd``: ``(x x w)_a = X_b (_EPS w)[(b, a)]``."""


class _Group:
    """Markers of one body: parent joint, local positions in the joint frame, v-prefix."""

    def __init__(self, jid: int, local: FloatArray, sl: slice, nvp: int):
        self.jid = jid
        self.local = local
        self.sl = sl
        self.n = sl.stop - sl.start
        self.nvp = nvp


class MarkerIK:
    """Per-frame marker IK for a :class:`LimbModel` and a :class:`MarkerSet`.

    Parameters
    ----------
    model : the limb (``floating_base=True`` for lab data in the lab frame; a fixed base for
        markers given in the pelvis frame).
    marker_set : the model markers.
    weights : marker -> weight; if given, only markers with a weight > 0 are used (as OpenSim's
        IK task set); default 1 for every marker of the set.
    coordinate_tasks : limb coordinate -> ``(target [rad or m], weight)`` (tasks on locked
        coordinates are ignored).
    options : :class:`IKOptions`.

    Raises
    ------
    InputError : a negative or non-finite marker weight, no marker with a weight > 0, or a
        coordinate task whose target or weight is not finite (or the weight < 0).
    UnknownNameError : a marker on a body the model lacks, a coordinate task on a name that
        is not a coordinate of the model.
    """

    def __init__(self, model: LimbModel, marker_set: MarkerSet, *,
                 weights: Mapping[str, float] | None = None,
                 coordinate_tasks: Mapping[str, tuple[float, float]] | None = None,
                 options: IKOptions | None = None):
        self.model = model
        self._marker_set = marker_set
        self.options = options or IKOptions()
        if weights is not None:
            for k, v in weights.items():
                if not (v >= 0 and math.isfinite(v)):
                    raise InputError(f"marker weight {k!r} = {v!r} must be finite and >= 0")
            used = [m for m in marker_set.markers if weights.get(m.name, 0.0) > 0.0]
        else:
            used = list(marker_set.markers)
        if not used:
            raise InputError(f"no marker of the set ({', '.join(marker_set.names)}) has a "
                             "weight > 0")
        pm = model.pin_model
        self._serial = all(pm.parents[i] == i - 1 for i in range(1, pm.njoints))
        order: list[int] = []
        groups: list[_Group] = []
        by_body: dict[str, list[int]] = {}
        for i, m in enumerate(used):
            by_body.setdefault(m.body, []).append(i)
        for body, ids in by_body.items():
            if not pm.existFrame(body):
                raise UnknownNameError("body", body, [f.name for f in pm.frames])
            fr = pm.frames[pm.getFrameId(body)]
            loc = np.array([fr.placement.act(np.asarray(used[i].location)) for i in ids])
            jid = int(fr.parentJoint)
            j = pm.joints[jid]
            nvp = int(j.idx_v + j.nv) if jid > 0 else 0
            start = len(order)
            order += ids
            groups.append(_Group(jid, loc, slice(start, len(order)), nvp))
        self._markers = tuple(used[i] for i in order)
        self.marker_names: tuple[str, ...] = tuple(m.name for m in self._markers)
        self.marker_bodies: tuple[str, ...] = tuple(m.body for m in self._markers)
        self._groups = groups
        self._gidx = np.concatenate([np.full(g.n, k) for k, g in enumerate(groups)])
        self._jids = [g.jid for g in groups]
        self._local = np.concatenate([g.local for g in groups])
        iv_coord = np.array([model.index().v_index[c] for c in model.coordinates])
        self._cmask = np.stack([(iv_coord < g.nvp).astype(float) for g in groups])[
            self._gidx][:, None, :]
        self.weights: FloatArray = np.array(
            [1.0 if weights is None else float(weights[m.name]) for m in self._markers])
        n = model.n
        self._wc = np.zeros(n)
        self._qc = np.zeros(n)
        for name, (target, w) in (coordinate_tasks or {}).items():
            if name in model.locked:
                continue
            ci = model.coordinate_index(name)
            if not (w >= 0 and math.isfinite(w) and math.isfinite(target)):
                raise InputError(f"coordinate task {name!r}: target {target!r} and weight "
                                 f"{w!r} must be finite, weight >= 0")
            self._qc[ci], self._wc[ci] = float(target), float(w)
        self._lo = model.ranges[:, 0].copy()
        self._hi = model.ranges[:, 1].copy()
        self._data = pm.createData()
        self._G = model.velocity_map(model.fourbar.pose(0.0))
        self._ki = model.knee_index
        self._iv_tx, self._iv_ty = model.index().iv_tx, model.index().iv_ty
        self._rank_cache: dict[bytes, bool] = {}
        self._q_prev: FloatArray | None = None
        self._q_prev2: FloatArray | None = None
        self._sw = np.sqrt(self.weights)
        self._has_tasks = bool(np.any(self._wc > 0))
        self._diag = np.diag_indices(n)
        self._bounded = bool(np.any(np.isfinite(self._lo)) or np.any(np.isfinite(self._hi)))
        self._pelvis = [i for i, m in enumerate(self._markers) if m.body == "pelvis"]
        self._floating = model.floating_base
        self._fl_idx = [model.coordinate_index(c) for c in FLOATING_COORDINATES] \
            if model.floating_base else []

    # ------------------------------------------------------------------ setup helpers
    @classmethod
    def from_setup(cls, model: LimbModel, marker_set: MarkerSet, setup: IKSetup,
                   options: IKOptions | None = None) -> MarkerIK:
        """Weights and coordinate tasks from an OpenSim IK setup (:func:`limb.markers.
        read_ik_setup`): marker tasks by name; coordinate tasks mapped to limb names (OpenSim
        signs, :data:`limb.conventions.FROM_OPENSIM`); ``default_value`` targets are 0 (the
        gait2392 defaults); tasks on coordinates the limb lacks (mtp, left leg) are ignored;
        ``from_file`` tasks are not supported and ignored.

        Parameters
        ----------
        model : the limb.
        marker_set : the model markers.
        setup : the OpenSim IK setup.
        options : :class:`IKOptions`.

        Returns
        -------
        :class:`MarkerIK`.

        Raises
        ------
        InputError, UnknownNameError : as the constructor (e.g. no task marker of the set
            with a weight > 0).
        """
        ct = {n: t for n, t in limb_coordinate_tasks(setup.coordinate_tasks).items()
              if n in model.coordinates}
        return cls(model, marker_set, weights=setup.marker_weights, coordinate_tasks=ct,
                   options=options)

    def reset(self) -> None:
        """Forget the warm start (the next frame starts cold)."""
        self._q_prev = None
        self._q_prev2 = None

    # ------------------------------------------------------------------ kinematics
    def _kin(self, q: FloatArray, want_j: bool = True) -> tuple[FloatArray, FloatArray | None]:
        """Model marker positions (k, 3) [m] and their Jacobian (k, 3, n)."""
        m = self.model
        pose = m.fourbar.pose(float(q[self._ki]))
        qf = m.full_q(q, pose)
        pm, d = m.pin_model, self._data
        G = self._G
        G[self._iv_tx, self._ki], G[self._iv_ty, self._ki] = pose.dp
        if want_j:
            pin.computeJointJacobians(pm, d, qf)
        else:
            pin.forwardKinematics(pm, d, qf)
        T = np.array([d.oMi[j].homogeneous for j in self._jids])[self._gidx]  # (k, 4, 4)
        X = (T[:, :3, :3] @ self._local[:, :, None])[:, :, 0] + T[:, :3, 3]
        if not want_j:
            return X, None
        n = m.n
        if self._serial:
            JG = d.J @ G  # (6, n) world-frame axes of every joint, in independent coordinates
            # x_i x w_c for every marker i and column c: C[i, a, c] = X[i, b] M[b, (a, c)]
            M = (_EPS @ JG[3:]).reshape(3, 3 * n)
            J = (JG[:3] - (X @ M).reshape(-1, 3, n)) * self._cmask
        else:
            A = np.stack([pin.getJointJacobian(pm, d, g.jid, pin.ReferenceFrame.WORLD) @ G
                          if g.jid > 0 else np.zeros((6, n)) for g in self._groups])[
                self._gidx]
            M3 = np.einsum("abd,kdc->kbac", _LEVI, A[:, 3:])
            J = A[:, :3] - np.einsum("kb,kbac->kac", X, M3)
        return X, J

    def marker_positions(self, q: ArrayLike) -> FloatArray:
        """Model marker positions at ``q``.

        Parameters
        ----------
        q : (n,) coordinates [rad or m].

        Returns
        -------
        (k, 3) world positions [m], in :attr:`marker_names` order.

        Raises
        ------
        InputError, CoordinateRangeError : from :meth:`LimbModel.check`, or the four-bar
            cannot close.
        """
        X, _ = self._kin(self.model.check(q), want_j=False)
        return X

    def marker_jacobian(self, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Model marker positions and their Jacobian at ``q``.

        Parameters
        ----------
        q : (n,) coordinates [rad or m].

        Returns
        -------
        (X, J) : positions (k, 3) [m] and Jacobian (k, 3, n) [m/rad or m/m], in
            :attr:`marker_names` order.

        Raises
        ------
        InputError, CoordinateRangeError : as :meth:`marker_positions`.
        """
        X, J = self._kin(self.model.check(q))
        assert J is not None
        return X, J

    # ------------------------------------------------------------------ one frame
    def _cold_start(self, y: FloatArray, present: NDArray[np.bool_]) -> FloatArray:
        q = self.model.neutral()
        if not self._floating:
            return q
        pel = [i for i in self._pelvis if present[i]]
        if len(pel) >= 3:
            X0, _ = self._kin(q, want_j=False)
            # pelvis markers relative to the pelvis frame at q = 0 (pelvis at the origin)
            R, t = kabsch(X0[pel], y[pel], self.weights[pel])
            tilt, lst, rot = _zxy_angles(R)
        else:
            R = np.eye(3)
            t = y[present].mean(axis=0) if present.any() else np.zeros(3)
            tilt = lst = rot = 0.0
        fi = self._fl_idx
        q[fi[0]], q[fi[1]], q[fi[2]] = tilt, lst, rot
        q[fi[3]], q[fi[4]], q[fi[5]] = t
        return q

    def _determined(self, present: NDArray[np.bool_], q: FloatArray) -> bool:
        key = present.tobytes()
        hit = self._rank_cache.get(key)
        if hit is not None:
            return hit
        _, J = self._kin(q)
        assert J is not None
        Jp = (J[present] * np.sqrt(self.weights[present])[:, None, None]).reshape(-1, self.model.n)
        free = self._wc == 0.0  # a coordinate task determines its coordinate
        ok = True
        if np.any(free):
            A = Jp[:, free]
            norms = np.linalg.norm(A, axis=0)
            if np.any(norms == 0.0):
                ok = False
            else:
                s = np.linalg.svd(A / norms, compute_uv=False)
                ok = bool(s[-1] > self.options.rank_tolerance * s[0]) and A.shape[0] >= A.shape[1]
        self._rank_cache[key] = ok
        return ok

    def solve_frame(self, y: ArrayLike, q0: ArrayLike | None = None) -> IKFrame:
        """Solve one frame. ``y`` (k, 3) [m]: measured positions of :attr:`marker_names` (NaN
        for a missing marker); ``q0`` overrides the warm start (by default the previous
        solution extrapolated at constant velocity, ``2 q_{t-1} - q_{t-2}``, clipped to the
        limits; after a single frame the previous solution). Never raises for missing
        markers: a frame that cannot be solved returns a NaN ``q`` with ``TOO_FEW_MARKERS``
        (and the next frame starts cold).

        Parameters
        ----------
        y : (k, 3) measured marker positions [m] (NaN for a missing marker).
        q0 : (n,) start [rad or m], clipped to the limits (default: the warm start).

        Returns
        -------
        :class:`IKFrame` : ``q``, the marker errors [m], the markers used, the iterations and
            the :class:`IKFlags`.

        Raises
        ------
        InputError : ``y`` not (k, 3), or ``q0`` not n finite numbers.
        """
        Y = np.asarray(y, dtype=float)
        k, n = len(self.marker_names), self.model.n
        if Y.shape != (k, 3):
            raise InputError(f"marker positions must have shape ({k}, 3) for markers "
                             f"{', '.join(self.marker_names)}; got {Y.shape}")
        present = np.isfinite(Y).all(axis=1)
        all_present = bool(present.all())
        flags = IKFlags.OK if all_present else IKFlags.MISSING_MARKERS
        n_used = int(present.sum())
        lo, hi = self._lo, self._hi
        cold = False
        if q0 is not None:
            q = np.asarray(q0, dtype=float).copy()
            if q.shape != (n,) or not np.all(np.isfinite(q)):
                raise InputError(f"q0 must be {n} finite numbers, got {q0!r}")
            q = np.minimum(np.maximum(q, lo), hi)
        elif self._q_prev is not None:
            if self._q_prev2 is not None:
                q = np.minimum(np.maximum(2.0 * self._q_prev - self._q_prev2, lo), hi)
            else:
                q = self._q_prev.copy()
        else:
            q = self._cold_start(Y, present)
            cold = True
        if n_used == 0 or not self._determined(present, q):
            self.reset()
            return IKFrame(np.full(n, np.nan), math.nan, math.nan, n_used, 0,
                           flags | IKFlags.TOO_FEW_MARKERS)
        if all_present:
            w, sw, Yp = self.weights, self._sw, Y
        else:
            w = self.weights[present]
            sw = np.sqrt(w)
            Yp = Y[present]
        sw3 = np.repeat(sw, 3)
        wc, qc = self._wc, self._qc
        has_tasks = self._has_tasks
        tol = self.options.tolerance
        max_it = self.options.cold_iterations if cold else self.options.max_iterations

        def evaluate(qq: FloatArray) -> tuple[float, FloatArray, FloatArray]:
            X, J = self._kin(qq)
            assert J is not None
            if all_present:
                e = (Yp - X).reshape(-1)
                Jr = J.reshape(-1, n)
            else:
                e = (Yp - X[present]).reshape(-1)
                Jr = J[present].reshape(-1, n)
            ew = e * sw3
            c = float(ew @ ew)
            if has_tasks:
                c += float(wc @ (qq - qc) ** 2)
            return c, ew, Jr * sw3[:, None]

        try:
            cost, ew, Jw = evaluate(q)
        except InputError:  # the four-bar cannot close at the start: restart cold
            q = self._cold_start(Y, present)
            cost, ew, Jw = evaluate(q)
        lam = 0.0  # Gauss-Newton until a step fails, then Levenberg-Marquardt
        it = 0
        converged = False
        diag = self._diag
        bounded = self._bounded
        while it < max_it:
            it += 1
            H = Jw.T @ Jw
            g = Jw.T @ ew
            if has_tasks:
                g += wc * (qc - q)
                H[diag] += wc
            free: NDArray[np.bool_] | None = None
            if bounded:
                at_lo, at_hi = q <= lo, q >= hi
                if at_lo.any() or at_hi.any():
                    blocked = (at_lo & (g < 0.0)) | (at_hi & (g > 0.0))
                    if blocked.any():
                        free = ~blocked
            if free is not None:
                Hf, gf = H[np.ix_(free, free)], g[free]
            else:
                Hf, gf = H, g
            accepted = False
            while lam < 1e12:
                if lam > 0.0:
                    dg = diag if free is None else np.diag_indices(Hf.shape[0])
                    Hl = Hf.copy()
                    Hl[dg] += lam * (Hf[dg] + 1e-12)
                else:
                    Hl = Hf
                _, dqf, info = _dposv(Hl, gf)
                if info != 0:  # not positive definite: damp
                    lam = max(lam * 10.0, 1e-9)
                    continue
                if free is not None:
                    dq = np.zeros(n)
                    dq[free] = dqf
                else:
                    dq = dqf
                q_new = np.minimum(np.maximum(q + dq, lo), hi) if bounded else q + dq
                step = q_new - q
                if abs(step).max() < tol and lam < 1e-3:
                    # converged: take the last (tiny) step; residual by linearisation
                    ew = ew - Jw @ step
                    q = q_new
                    converged = accepted = True
                    break
                try:
                    c_new, ew_new, Jw_new = evaluate(q_new)
                except InputError:  # the four-bar cannot close there: damp more
                    lam = max(lam * 10.0, 1e-9)
                    continue
                if c_new <= cost:
                    q, cost, ew, Jw = q_new, c_new, ew_new, Jw_new
                    lam = lam * 0.1 if lam > 1e-9 else 0.0
                    accepted = True
                    break
                lam = max(lam * 10.0, 1e-9)
            if not accepted:
                converged = True  # no descent step left: a (constrained) minimum
            if converged:
                break
        e3 = (ew / sw3).reshape(-1, 3)
        d2 = np.einsum("ij,ij->i", e3, e3)
        rms = math.sqrt(float(d2.sum()) / d2.shape[0])
        mx = math.sqrt(float(d2.max()))
        if not converged or mx > self.options.max_marker_error:
            flags |= IKFlags.NOT_CONVERGED
        if bounded and bool(((q <= lo) | (q >= hi)).any()):
            flags |= IKFlags.AT_LIMIT
        self._q_prev2 = self._q_prev
        self._q_prev = q.copy()
        return IKFrame(q, rms, mx, n_used, it, flags)

    # ------------------------------------------------------------------ a trial
    def solve(self, data: MarkerData, *, allow_missing: bool = False,
              time_range: tuple[float, float] | None = None, upright: bool = True) -> IKResult:
        """IK of every frame of ``data`` (in time order, warm-started).

        Every marker the IK uses must be a column of ``data``; otherwise
        :class:`~limb.errors.DataFileError` lists the missing, the expected and the present
        names, unless ``allow_missing`` (absent markers then count as missing in every frame).
        ``time_range`` [s] keeps frames with ``t0 <= t <= t1``. With ``upright`` (and a
        floating pelvis) a trial whose pelvis lies on its side is refused (module doc).

        Parameters
        ----------
        data : the marker trial (:class:`limb.io.trc.MarkerData`).
        allow_missing : let markers absent from ``data`` count as missing in every frame.
        time_range : ``(t0, t1)`` [s], or ``None`` (every frame).
        upright : refuse a trial whose pelvis lies on its side (floating pelvis only).

        Returns
        -------
        :class:`IKResult` : one row per kept frame.

        Raises
        ------
        DataFileError : a marker the IK uses is not a column of ``data`` (without
            ``allow_missing``), or ``data``'s distances do not match its declared length unit
            (:func:`limb.markers.check_marker_scale`).
        InputError : ``time_range`` selects no frame, or (``upright``) the pelvis lies on
            its side.
        """
        if not allow_missing:
            check_marker_names(self.marker_names, data.names, data.where)
        check_marker_scale(self._marker_set, data)
        t = data.time
        sel = np.ones(t.shape, bool) if time_range is None else \
            (t >= time_range[0] - 1e-9) & (t <= time_range[1] + 1e-9)
        if not sel.any():
            raise InputError(f"time_range {time_range} s selects no frame of {data.where} "
                             f"(time {t[0]:.6g} to {t[-1]:.6g} s)")
        idx = [data.names.index(nm) if nm in data.names else -1 for nm in self.marker_names]
        pos = np.full((int(sel.sum()), len(idx), 3), np.nan)
        for j, c in enumerate(idx):
            if c >= 0:
                pos[:, j] = data.positions[sel, c]
        nf, n = pos.shape[0], self.model.n
        Q = np.full((nf, n), np.nan)
        flags = np.zeros(nf, np.int64)
        rms = np.full(nf, np.nan)
        mx = np.full(nf, np.nan)
        nm = np.zeros(nf, np.int64)
        its = np.zeros(nf, np.int64)
        merr = np.full((nf, len(idx)), np.nan)
        self.reset()
        for f in range(nf):
            fr = self.solve_frame(pos[f])
            Q[f], flags[f], rms[f], mx[f] = fr.q, int(fr.flags), fr.rms_error, fr.max_error
            nm[f], its[f] = fr.n_markers, fr.iterations
            if not fr.flags & IKFlags.TOO_FEW_MARKERS:
                X, _ = self._kin(fr.q, want_j=False)
                merr[f] = np.linalg.norm(pos[f] - X, axis=1)
        res = IKResult(t[sel].copy(), self.model.coordinates, Q, flags, rms, mx, nm, its,
                       self.marker_names, merr, dict(self.model.locked))
        if upright and self._floating:
            check_upright(res.column("pelvis_tilt"), res.column("pelvis_list"), data.where)
        return res


def write_ik_mot(result: IKResult, path: str | Path) -> None:
    """Same as :meth:`IKResult.write_mot`."""
    result.write_mot(path)
