"""The limb model: a Pinocchio model of the URDF limb closed by the four-bar knee.

Coordinates
    The independent coordinates ``q`` [rad] are those of :data:`limb.conventions.COORDINATES`
    (minus any locked ones; plus the six pelvis coordinates ``pelvis_tilt, pelvis_list,
    pelvis_rotation`` [rad] and ``pelvis_tx, pelvis_ty, pelvis_tz`` [m] of OpenSim's
    ``ground_pelvis`` in the floating-base variant). Pinocchio's configuration ``q_full`` adds the
    knee translations ``knee_tx, knee_ty`` [m]: the tibia origin in the femur frame given by the
    four-bar's closed-form position analysis, ``(knee_tx, knee_ty) = p(knee_flexion)``.

Velocity map
    ``v_full = G v`` with ``G = d q_full / d q`` (nv_full x n): identity on the independent
    coordinates and ``dp/dtheta`` in the rows of the knee translations, column
    ``knee_flexion``; any frame Jacobian in the independent coordinates is ``J G``. The
    acceleration map adds ``G_dot v = (d^2 p / d theta^2) theta_dot^2`` in the knee rows.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from limb.conventions import COORDINATES, GRAVITY
from limb.errors import CoordinateRangeError, InputError, ModelFileError, UnknownNameError
from limb.fourbar import FourBar, FourBarPose
from limb.layout import Bundle, array_field, scalar_field
from limb.muscleset import MuscleSet, load_muscle_set

MODEL_FORMAT = "limb-model"
MODEL_FORMAT_VERSION = 1
DEFAULT_MODEL_FILE = "limb_right.json"

FLOATING_COORDINATES: tuple[str, ...] = (
    "pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty", "pelvis_tz")
"""Floating-base coordinates, OpenSim ``ground_pelvis`` names and signs ([rad], [m])."""

FloatArray = NDArray[np.float64]


def default_model_dir() -> Path:
    """The folder of the shipped default limb (package ``urdf``)."""
    return Path(str(resources.files("urdf")))


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclass(frozen=True)
class ModelDescription:
    """Contents of a model folder's ``limb_right.json``."""

    folder: Path
    urdf: str
    urdf_floating: str
    muscle_set: str
    fourbar: FourBar
    ranges: dict[str, tuple[float, float]]
    meta: dict[str, object]

    @classmethod
    def load(cls, folder: str | Path | None = None) -> ModelDescription:
        f = Path(folder) if folder is not None else default_model_dir()
        path = f / DEFAULT_MODEL_FILE if f.is_dir() else f
        try:
            d = json.loads(path.read_text())
        except FileNotFoundError:
            raise ModelFileError(f"{path}: no limb model description here (expected a folder "
                                 f"with {DEFAULT_MODEL_FILE}, e.g. from 'limb scale')") from None
        except json.JSONDecodeError as exc:
            raise ModelFileError(f"{path}: malformed JSON at line {exc.lineno}: {exc.msg}") \
                from None
        except (OSError, UnicodeDecodeError) as exc:
            why = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
            raise ModelFileError(f"{path}: cannot read the limb model description ({why}); "
                                 f"give a model folder with {DEFAULT_MODEL_FILE}, e.g. from "
                                 "'limb scale'") from None
        if not isinstance(d, dict):
            raise ModelFileError(f"{path}: a limb model description is a JSON object, got "
                                 f"{type(d).__name__}")
        if d.get("format") != MODEL_FORMAT or d.get("format_version") != MODEL_FORMAT_VERSION:
            raise ModelFileError(f"{path}: not a limb model description of format version "
                                 f"{MODEL_FORMAT_VERSION} (format={d.get('format')!r}, "
                                 f"format_version={d.get('format_version')!r})")
        try:
            ranges = {k: (float(v[0]), float(v[1])) for k, v in d["coordinates"].items()}
            return cls(path.parent, d["urdf"], d["urdf_floating"], d["muscle_set"],
                       FourBar.from_dict(d["fourbar"]), ranges, d)
        except KeyError as exc:
            raise ModelFileError(f"{path}: missing key {exc}") from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise ModelFileError(f"{path}: malformed 'coordinates' ({exc}); expected "
                                 '{"name": [lower, upper]} in radians') from None


@dataclass(frozen=True, eq=False)
class ModelIndex(Bundle):
    """Where the independent coordinates sit in Pinocchio's vectors (:meth:`LimbModel.index`).

    The kernel fields (``q_cols`` to ``iv_ty``) declare their dtype and ndim
    (:mod:`limb.layout`); the plain fields (``coordinates`` to ``v_index``) do not reach the
    kernels.

    Attributes
    ----------
    q_cols, v_cols : (n,) int64 the configuration / velocity index of each independent
        coordinate in Pinocchio's ``q_full`` / ``v_full``.
    q_locked : (nq,) [rad] the configuration with every independent coordinate and knee
        translation at 0 and the locked coordinates at their values.
    lo, hi : (n,) the coordinate ranges [rad or m].
    knee_index : the knee flexion's position in ``q``.
    iq_tx, iq_ty : the knee translations' configuration indices.
    iv_tx, iv_ty : the knee translations' velocity indices.
    coordinates : (n,) names of the independent coordinates, in ``q`` order.
    nq, nv : sizes of Pinocchio's configuration and velocity vectors.
    v_index : every joint name -> velocity index (locked and knee joints included).
    """

    name = "model index"
    q_cols: NDArray[np.int64] = array_field("int64", 1)
    v_cols: NDArray[np.int64] = array_field("int64", 1)
    q_locked: FloatArray = array_field("float64", 1)
    lo: FloatArray = array_field("float64", 1)
    hi: FloatArray = array_field("float64", 1)
    knee_index: int = scalar_field("int64")
    iq_tx: int = scalar_field("int64")
    iq_ty: int = scalar_field("int64")
    iv_tx: int = scalar_field("int64")
    iv_ty: int = scalar_field("int64")
    coordinates: tuple[str, ...] = ()
    nq: int = 0
    nv: int = 0
    v_index: Mapping[str, int] = dataclasses.field(default_factory=dict)



def unknown_body(what: str, body: str, pin_model: pin.Model) -> str:
    """The one-line message of a body the model lacks (``--body calcn_l``): the valid bodies,
    and that the limb is a right leg (raise it as an :class:`~limb.errors.InputError`)."""
    bodies = [f.name for f in pin_model.frames
              if f.type == pin.FrameType.BODY and not f.name.endswith("_link")]
    return (f"{what} {body!r} is not a body of the model; valid bodies are: "
            f"{', '.join(bodies)} (the limb is a right leg: mirror a left leg's trial onto "
            "it and give its foot's load as calcn_r's; README, Conventions)")


class LimbModel:
    """The right lower limb: Pinocchio model, four-bar knee, muscle set.

    Parameters
    ----------
    folder : a model folder (default: the shipped gait2392-based limb).
    lock : coordinates to lock at the given values [rad], e.g. ``{"subtalar_inversion": 0.0}``
        for the 2022 paper's one-DOF ankle; they leave ``coordinates``.
    floating_base : prepend the six pelvis coordinates (OpenSim ``ground_pelvis``).
    gravity : gravity vector in the world frame [m/s^2] (the pelvis frame for a fixed base;
        default ``(0, -9.80665, 0)``, a standing subject). Set it for a seated or supine patient.
    muscle_set : the muscle set to use instead of the folder's (:mod:`limb.muscleset`).

    Raises
    ------
    ModelFileError : a missing or malformed model description, a URDF that is missing, that
        Pinocchio cannot read or that lacks a coordinate or knee-translation joint.
    InputError : ``gravity`` not 3 finite numbers; ``knee_flexion`` locked.
    UnknownNameError : a locked name that is not a coordinate.
    CoordinateRangeError : a locked value outside its coordinate's range.
    """

    def __init__(self, folder: str | Path | None = None, *, lock: Mapping[str, float] | None = None,
                 floating_base: bool = False, gravity: ArrayLike | None = None,
                 muscle_set: MuscleSet | None = None):
        desc = ModelDescription.load(folder)
        self.description = desc
        self.floating_base = floating_base
        urdf_name = desc.urdf_floating if floating_base else desc.urdf
        self.urdf_path = desc.folder / urdf_name
        if not self.urdf_path.is_file():
            raise ModelFileError(f"{self.urdf_path}: URDF missing from the model folder")
        try:
            self.pin_model: pin.Model = pin.buildModelFromUrdf(str(self.urdf_path))
        except (RuntimeError, ValueError) as exc:
            raise ModelFileError(f"{self.urdf_path}: Pinocchio cannot read it: {exc}") from None
        g = np.array([0.0, -GRAVITY, 0.0]) if gravity is None else np.asarray(gravity, float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise InputError(f"gravity must be 3 finite numbers [m/s^2], got {g!r}")
        self.pin_model.gravity = pin.Motion(g, np.zeros(3))
        self.gravity = g
        self.fourbar = desc.fourbar
        self.muscles = muscle_set if muscle_set is not None else load_muscle_set(
            desc.folder / desc.muscle_set)
        self.urdf_sha256 = _sha256(self.urdf_path)
        self.muscle_set_sha256 = self.muscles.hash()

        lock = dict(lock or {})
        all_coords = (FLOATING_COORDINATES if floating_base else ()) + COORDINATES
        for name in lock:
            if name not in COORDINATES:
                raise UnknownNameError("coordinate", name, COORDINATES)
            if name == "knee_flexion":
                raise InputError("knee_flexion is the main coordinate and cannot be locked")
        self.locked = lock
        self.coordinates: tuple[str, ...] = tuple(c for c in all_coords if c not in lock)
        self.n = len(self.coordinates)
        m = self.pin_model
        self.nq, self.nv = m.nq, m.nv
        self._jid = {}
        for name in all_coords + ("knee_tx", "knee_ty"):
            if not m.existJointName(name):
                raise ModelFileError(f"{self.urdf_path}: joint {name!r} is missing")
            self._jid[name] = m.getJointId(name)
        self._iq = {k: m.joints[j].idx_q for k, j in self._jid.items()}
        self._iv = {k: m.joints[j].idx_v for k, j in self._jid.items()}
        rng = dict(desc.ranges)
        for c in FLOATING_COORDINATES:
            rng.setdefault(c, (-math.inf, math.inf))
        self.ranges: FloatArray = np.array([rng[c] for c in self.coordinates], dtype=float)
        for name, v in lock.items():
            lo, hi = rng[name]
            if not lo <= v <= hi:
                raise CoordinateRangeError(name, v, lo, hi)
        self.knee_index = self.coordinates.index("knee_flexion")
        self._q_cols = np.array([self._iq[c] for c in self.coordinates])
        self._v_cols = np.array([self._iv[c] for c in self.coordinates])
        self._iq_tx, self._iq_ty = self._iq["knee_tx"], self._iq["knee_ty"]
        self._iv_tx, self._iv_ty = self._iv["knee_tx"], self._iv["knee_ty"]
        self._q_locked = np.zeros(self.nq)
        for name, v in lock.items():
            self._q_locked[self._iq[name]] = v
        self._G0 = np.zeros((self.nv, self.n))
        self._G0[self._v_cols, np.arange(self.n)] = 1.0
        self._index = ModelIndex(
            self._q_cols.astype(np.int64), self._v_cols.astype(np.int64),
            self._q_locked.copy(), self.ranges[:, 0].copy(), self.ranges[:, 1].copy(),
            self.knee_index, int(self._iq_tx), int(self._iq_ty), int(self._iv_tx),
            int(self._iv_ty), self.coordinates, self.nq, self.nv, dict(self._iv))

    def index(self) -> ModelIndex:
        """The index maps the kernels need.

        Returns
        -------
        :class:`ModelIndex` : one object per model, shared (its arrays must not be written).
        """
        return self._index

    @property
    def body_mass(self) -> float | None:
        """The whole subject's mass [kg] of the source model (``body_mass_kg`` of the model
        description: every body of the ``.osim``, both legs and the trunk), or ``None`` when the
        description does not state it."""
        v = self.description.meta.get("body_mass_kg")
        return None if v is None else float(v)  # type: ignore[arg-type]

    def locked_rows(self) -> tuple[tuple[str, ...], FloatArray]:
        """The equilibrium rows of the joints the limb welds that muscles cross (the model
        description's ``locked_joints``: gait2392's ``mtp``): for each, the muscles' moment arms
        ``r_k = -dL_k/d alpha`` [m] about its axis at zero angle. With the toes welded, a muscle
        that crosses the mtp still loads it: OpenSim's static optimisation balances the
        ``mtp_angle_r`` equation with those muscles; the bounded solvers can too
        (``ForceEstimator(..., locked_joints=True)``).

        Only path segments from a point on the joint's parent to a point on its child (or back)
        cross it, so the rows are constant (checked: every crossing segment must join the two
        bodies directly).

        Returns
        -------
        (names, R) : the locked coordinates' names and ``R`` (e, m) [m].

        Raises
        ------
        ModelFileError : a malformed ``locked_joints`` entry, or a muscle whose path jumps over
            the parent to the child (its moment arm would depend on the coordinates).
        """
        import pinocchio

        entries = self.description.meta.get("locked_joints") or []
        names: list[str] = []
        rows: list[FloatArray] = []
        for e in entries:  # type: ignore[attr-defined]
            try:
                parent, child = str(e["parent"]), str(e["child"])
                O = np.asarray(e["origin"], dtype=float)
                o = np.asarray(e["orientation"], dtype=float)
                axis = np.asarray(e["axis"], dtype=float)
                coord = str(e["coordinate"])
            except (KeyError, TypeError, ValueError) as exc:
                raise ModelFileError(f"locked_joints entry malformed: {exc!r}; expected keys "
                                     "parent, child, origin, orientation, axis, coordinate") \
                    from None
            R = (pinocchio.utils.rotate("x", o[0]) @ pinocchio.utils.rotate("y", o[1])
                 @ pinocchio.utils.rotate("z", o[2]))
            r = np.zeros(len(self.muscles.muscles))
            for k, mus in enumerate(self.muscles.muscles):
                pts = mus.points
                for a, b in zip(pts[:-1], pts[1:], strict=True):
                    if (a.body == child) == (b.body == child):
                        continue
                    inner, outer = (b, a) if b.body == child else (a, b)
                    if outer.body != parent:
                        raise ModelFileError(
                            f"muscle {mus.name}: the segment {outer.name} -> {inner.name} "
                            f"crosses {coord} from {outer.body}, not from {parent}; its "
                            "moment arm about the locked joint is not constant")
                    X = O + R @ np.asarray(inner.location, dtype=float)
                    u = X - np.asarray(outer.location, dtype=float)
                    r[k] -= float(u @ np.cross(axis, X - O)) / float(np.linalg.norm(u))
            names.append(coord)
            rows.append(r)
        m = len(self.muscles.muscles)
        return tuple(names), np.array(rows, dtype=float).reshape(len(rows), m)

    # ------------------------------------------------------------------ names and checks
    def coordinate_index(self, name: str) -> int:
        """The position of coordinate ``name`` in ``q``.

        Parameters
        ----------
        name : an independent coordinate (limb name, e.g. ``"knee_flexion"``).

        Returns
        -------
        int : its index in :attr:`coordinates`.

        Raises
        ------
        UnknownNameError : ``name`` is not an independent coordinate (locked ones are not).
        """
        try:
            return self.coordinates.index(name)
        except ValueError:
            raise UnknownNameError("coordinate", name, self.coordinates) from None

    def joint_id(self, name: str) -> int:
        """Pinocchio's joint id of a coordinate or knee-translation joint.

        Parameters
        ----------
        name : a coordinate of the model (locked ones included) or ``knee_tx``/``knee_ty``
            (an unknown name is a plain ``KeyError``).

        Returns
        -------
        int : the joint id in :attr:`pin_model`.
        """
        return self._jid[name]

    def check(self, q: ArrayLike) -> FloatArray:
        """``q`` as a float array after checking its shape and ranges.

        The range test also rejects NaN; the floating-base coordinates have infinite ranges,
        so an infinite value passes there.

        Parameters
        ----------
        q : (n,) independent coordinates [rad or m].

        Returns
        -------
        (n,) float array : ``q``.

        Raises
        ------
        InputError : ``q`` does not have shape (n,).
        CoordinateRangeError : a coordinate outside its range, or NaN.
        """
        qa = np.asarray(q, dtype=float)
        if qa.shape != (self.n,):
            raise InputError(f"q must have shape ({self.n},) for coordinates "
                             f"{', '.join(self.coordinates)}; got shape {qa.shape}")
        for k in range(self.n):
            v = qa[k]
            lo, hi = self.ranges[k]
            if not (lo <= v <= hi):  # also catches NaN
                raise CoordinateRangeError(self.coordinates[k], float(v), lo, hi)
        return qa

    def in_range(self, q: FloatArray) -> bool:
        """Whether every coordinate lies in its range (no shape check; NaN is out of range).

        Parameters
        ----------
        q : (n,) independent coordinates [rad or m].

        Returns
        -------
        bool
        """
        return bool(np.all((q >= self.ranges[:, 0]) & (q <= self.ranges[:, 1])))

    def neutral(self) -> FloatArray:
        """All independent coordinates at 0 (clipped into range).

        Returns
        -------
        (n,) coordinates [rad or m].
        """
        return np.clip(np.zeros(self.n), self.ranges[:, 0], self.ranges[:, 1])

    # ------------------------------------------------------------------ maps
    def knee_pose(self, theta: float) -> FourBarPose:
        """The four-bar's pose at knee flexion ``theta`` (:meth:`limb.fourbar.FourBar.pose`).

        Parameters
        ----------
        theta : knee flexion [rad].

        Returns
        -------
        :class:`~limb.fourbar.FourBarPose` : tibia origin in the femur frame and its
            derivatives [m, m/rad, m/rad^2].

        Raises
        ------
        InputError : the four-bar cannot close at ``theta`` (raised by ``FourBar.pose``).
        """
        return self.fourbar.pose(theta)

    def full_q(self, q: FloatArray, pose: FourBarPose | None = None) -> FloatArray:
        """Pinocchio configuration ``q_full`` of the independent coordinates ``q``: the locked
        values, ``q`` in its columns and the knee translations ``p(knee_flexion)``.

        Parameters
        ----------
        q : (n,) independent coordinates [rad or m] (not checked).
        pose : the four-bar pose at ``q``'s knee flexion (default: computed).

        Returns
        -------
        (nq,) configuration [rad, m].

        Raises
        ------
        InputError : without ``pose``, the four-bar cannot close at the knee flexion.
        """
        if pose is None:
            pose = self.fourbar.pose(float(q[self.knee_index]))
        qf = self._q_locked.copy()
        qf[self._q_cols] = q
        qf[self._iq_tx], qf[self._iq_ty] = pose.p
        return qf

    def velocity_map(self, pose: FourBarPose) -> FloatArray:
        """``G = d q_full / d q`` (see the module documentation).

        Parameters
        ----------
        pose : the four-bar pose at the configuration's knee flexion.

        Returns
        -------
        (nv, n) velocity map ``G`` [-, m/rad in the knee-translation rows] (a new array).
        """
        G = self._G0.copy()
        G[self._iv_tx, self.knee_index], G[self._iv_ty, self.knee_index] = pose.dp
        return G

    def configuration(self, q: ArrayLike, *, check: bool = True) -> Configuration:
        """The kinematics at ``q`` (a new :class:`Configuration`).

        Parameters
        ----------
        q : (n,) independent coordinates [rad or m].
        check : check ``q`` with :meth:`check` first.

        Returns
        -------
        :class:`Configuration`.
        """
        return Configuration(self, q, check=check)


class Configuration:
    """A limb configuration with its kinematics computed (forward kinematics, joint Jacobians,
    frame placements), in the style of pink's ``Configuration``.

    Parameters
    ----------
    model : the limb.
    q : (n,) independent coordinates [rad or m].
    check : check ``q`` with :meth:`LimbModel.check` first.
    data : Pinocchio data to compute into (reused, e.g. by :meth:`limb.paths.MusclePaths.at`);
        default a new one.

    Attributes
    ----------
    q : (n,) independent coordinates [rad or m].
    q_full : (nq,) Pinocchio configuration.
    knee : the four-bar pose (:class:`~limb.fourbar.FourBarPose`).
    G : (nv, n) the velocity map.
    data : Pinocchio data.

    Raises
    ------
    InputError, CoordinateRangeError : from :meth:`LimbModel.check` (with ``check``), or the
        four-bar cannot close at the knee flexion.
    """

    def __init__(self, model: LimbModel, q: ArrayLike, *, check: bool = True,
                 data: pin.Data | None = None):
        self.model = model
        self.q = model.check(q) if check else np.asarray(q, dtype=float)
        self.knee = model.fourbar.pose(float(self.q[model.knee_index]))
        self.q_full = model.full_q(self.q, self.knee)
        self.G = model.velocity_map(self.knee)
        self.data = data if data is not None else model.pin_model.createData()
        pin.computeJointJacobians(model.pin_model, self.data, self.q_full)
        pin.updateFramePlacements(model.pin_model, self.data)

    def body_placement(self, body: str) -> pin.SE3:
        """World placement of a body frame.

        Parameters
        ----------
        body : a frame of the model (``pelvis``, ``femur_r``, ...).

        Returns
        -------
        ``pinocchio.SE3`` : the frame's placement in the world [m].

        Raises
        ------
        UnknownNameError : ``body`` is not a frame of the model.
        """
        m = self.model.pin_model
        if not m.existFrame(body):
            raise UnknownNameError("body", body, [f.name for f in m.frames])
        return self.data.oMf[m.getFrameId(body)]

    def point_jacobian(self, body: str, point: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """World position of a point fixed in ``body`` and its Jacobian in the independent
        coordinates.

        Parameters
        ----------
        body : a frame of the model (not checked: an unknown name fails inside Pinocchio with
            an ``IndexError``; :meth:`body_placement` checks it).
        point : (3,) the point in the body frame [m].

        Returns
        -------
        (p, J) : position (3,) [m] and Jacobian (3, n) [m/rad or m/m].
        """
        m = self.model.pin_model
        fid = m.getFrameId(body)
        frame = m.frames[fid]
        M = self.data.oMi[frame.parentJoint]
        local = frame.placement.act(np.asarray(point, dtype=float))
        p = M.act(local)
        J = pin.getJointJacobian(m, self.data, frame.parentJoint, pin.ReferenceFrame.WORLD)
        Jp = J[:3] + np.cross(J[3:].T, p).T
        return p, Jp @ self.G

    def body_angular_jacobian(self, body: str) -> FloatArray:
        """Angular-velocity Jacobian of a body in the world frame.

        Parameters
        ----------
        body : a frame of the model (not checked, as in :meth:`point_jacobian`).

        Returns
        -------
        (3, n) Jacobian [rad/rad or rad/m].
        """
        m = self.model.pin_model
        frame = m.frames[m.getFrameId(body)]
        J = pin.getJointJacobian(m, self.data, frame.parentJoint, pin.ReferenceFrame.WORLD)
        return J[3:] @ self.G
