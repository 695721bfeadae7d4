"""Muscle-path wrapping over cylinders and spheres (OpenSim ``WrapCylinder`` / ``WrapSphere``).

Geometry (in the wrap frame)
    A wrap surface is placed in its body by ``translation`` ``t`` [m] and ``xyz_body_rotation``
    (body-fixed X-Y-Z angles [rad], ``R = Rx(a) Ry(b) Rz(c)``): ``x_body = R x_wrap + t``.

    **Cylinder** (axis = wrap-frame ``z``, radius ``r``). With ``rho_i = |(x_i, y_i)|``, polar
    angles ``phi_i`` and ``alpha_i = acos(r / rho_i)``, the path that winds in the sense
    ``s = +1`` (counter-clockwise about ``z``) or ``s = -1`` touches the circle at
    ``theta_1 = phi_1 + s alpha_1`` and ``theta_2 = phi_2 - s alpha_2`` and covers the arc
    ``Delta = s (theta_2 - theta_1) mod 2 pi``. The cross-section length is
    ``l = sqrt(rho_1^2 - r^2) + r Delta + sqrt(rho_2^2 - r^2)``; the tangent planes and the
    cylinder unroll into one plane, where the shortest path is a straight line, so the axial
    coordinate is linear in the unrolled length and (exact geodesic, a helix on the surface)

        L = sqrt(l^2 + (z_2 - z_1)^2),   z(T_1) = z_1 + (z_2 - z_1) t_1 / l,
        z(T_2) = z_1 + (z_2 - z_1) (t_1 + r Delta) / l,   surface length = r Delta L / l.

    The cylinder is infinite for the geometry; as OpenSim, the wrap is dropped when both tangent
    points lie beyond ``|z| > length / 2``.

    **Sphere** (radius ``r``, centre at the origin): the path lies in the plane of ``P_1``,
    ``P_2`` and the centre (a great circle), so the same two-dimensional construction applies in
    that plane with no axial part: ``L = t_1 + r Delta + t_2``.

When a segment wraps (OpenSim semantics, ``WrapCylinder::wrapLine`` / ``WrapSphere::wrapLine``)
    A segment with an end point inside the surface never wraps (OpenSim's ``insideRadius``).
    ``quadrant`` ``"all"``: a cylinder wraps when the straight segment cuts it (distance from the
    axis to the segment ``< r``, closest point strictly between the ends), in the shorter sense.
    ``quadrant`` ``"+x"``, ``"-y"``, ... (axis ``a``, sign ``sigma``): the path must pass on
    the ``sigma a`` side. If an end point lies on that side (``sigma x_a >= 0``; ``0`` counts
    as ``+``), the segment wraps when it cuts the cylinder, or when its ends lie on opposite sides
    and its closest point to the axis is on the other side; otherwise it does not wrap. If
    neither end lies on that side it always wraps. The sense is the one that puts the path on the
    constrained side: the side normal of the chord, ``s (d_y, -d_x)``, must have a positive
    ``sigma a`` component (the shorter sense on a tie). Arcs within :data:`TIE_TOL` of each
    other are a tie, won by the sense ``+1`` (two end points aligned with a sphere's centre, or
    opposite about a cylinder's axis, make both senses equally long: the choice then does not
    hang on rounding). A sphere wraps only when the segment
    cuts it (with or without a quadrant); with a quadrant and an end point off the constrained
    side the great circle is followed on the constrained side (possibly the long way).

    For each ``PathWrap`` (``range`` = 1-based first and last path point, ``-1`` = first / last;
    inactive points skipped), every segment of the current path in the range is tried; the first
    segment that cuts the surface is taken, otherwise the one whose length grows least. Several
    wraps on one muscle are applied in order and re-applied (up to 8 passes, until the length
    changes by less than 0.5 mm), as OpenSim's ``GeometryPath::applyWrapObjects``. The PathWrap
    ``method`` is ignored (the geometry above is exact for cylinders and spheres).

Approximations (documented departures from OpenSim)
    ``WrapEllipsoid`` is replaced by a sphere of radius ``mean(dimensions)`` at its centre (a
    :class:`WrapWarning` says so at construction); ``WrapTorus`` is ignored (warning). OpenSim
    finds the cylinder tangent points by an iteration to within 0.1 degree of tangency; here they
    are exact, so lengths can differ by a small fraction of a millimetre. Inactive wrap objects
    (``active`` false) are ignored, as in OpenSim.

Derivative (envelope theorem)
    The wrapped length is a minimum over the tangent points ``T_1, T_2`` taken as points of the
    surface, fixed on the wrap body: ``L(q) = min_T [|T_1 - P_1| + S(T_1, T_2) + |P_2 - T_2|]``
    where the surface length ``S`` does not depend on ``q`` when ``T`` is fixed on the body.
    At the optimum the partial derivative with respect to ``T`` vanishes, so

        dL/dq = u_1^T (J_T1 - J_P1) + u_2^T (J_P2 - J_T2) + (other straight segments),
        u_1 = (T_1 - P_1) / |T_1 - P_1|,  u_2 = (P_2 - T_2) / |P_2 - T_2|,

    i.e. the polyline formula of :mod:`limb.paths` with the tangent points held fixed on the
    wrap body (``J_T`` = Jacobian of the body-fixed point at ``T``). Moment arms follow as
    ``r = -dL/dq``, ``C = -(dL/dq)^T``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from limb.errors import ModelFileError
from limb.osim import WrapObject

if TYPE_CHECKING:  # pragma: no cover
    from limb.model import Configuration
    from limb.paths import MusclePaths

FloatArray = NDArray[np.float64]

TWO_PI = 2.0 * math.pi

MAX_PASSES = 8
"""Passes over the wraps of a muscle with several wraps (OpenSim ``applyWrapObjects``)."""

PASS_TOL = 5e-4
"""Stop re-applying several wraps when the length changes by less than this [m] (OpenSim)."""

TIE_TOL = 1e-12
"""Arcs [rad] of the two senses closer than this are equally long: the sense +1 is taken."""

DEFAULT_CYLINDER_LENGTH = 1.0
"""OpenSim's default ``WrapCylinder`` ``length`` [m], used when the file gives none (<= 0)."""

QUADRANTS: dict[str, tuple[int, int]] = {
    **{name: (-1, 0) for name in ("all", "ALL", "All", "Unassigned")},
    **{f"{sg}{ax}": (i, 1 if sg in ("", "+") else -1)
       for i, a in enumerate("xyz") for ax in (a, a.upper()) for sg in ("", "+", "-")},
}
"""OpenSim ``quadrant`` names -> (axis index or -1 for all, sign)."""

SUPPORTED_KINDS = ("cylinder", "sphere", "ellipsoid", "torus")

KIND_CYLINDER = 0
"""``WrapArrays.kind`` of a cylinder."""

KIND_SPHERE = 1
"""``WrapArrays.kind`` of a sphere (ellipsoids included, as spheres of their mean radius)."""


class WrapWarning(UserWarning):
    """A wrap object is approximated (ellipsoid -> sphere) or ignored (torus)."""


def parse_quadrant(quadrant: str, where: str = "wrap object") -> tuple[int, int]:
    """OpenSim ``quadrant`` -> ``(axis, sign)``: axis 0/1/2 for x/y/z (-1 for ``"all"``),
    sign +1/-1 (0 for ``"all"``). Raises :class:`ModelFileError` on an unknown name."""
    q = quadrant.strip()
    if q not in QUADRANTS:
        raise ModelFileError(f"{where}: quadrant {quadrant!r} is not valid; valid quadrants are: "
                             "all, +x, -x, +y, -y, +z, -z (also x, y, z and upper case)")
    return QUADRANTS[q]


def body_fixed_xyz(angles: ArrayLike) -> FloatArray:
    """Rotation matrix of body-fixed X-Y-Z angles [rad]: ``R = Rx(a) Ry(b) Rz(c)``
    (OpenSim ``setRotationToBodyFixedXYZ``)."""
    a, b, c = (float(v) for v in np.asarray(angles, dtype=float).reshape(3))
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), \
        math.cos(c), math.sin(c)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    Ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    Rz = np.array([[cc, -sc, 0.0], [sc, cc, 0.0], [0.0, 0.0, 1.0]])
    return Rx @ Ry @ Rz


@dataclass(frozen=True, eq=False)
class SurfaceWrap:
    """One wrapped segment ``P_1 -> T_1 -> (surface) -> T_2 -> P_2``, in the wrap frame.

    ``status`` ``"mandatory"`` (the straight segment cuts the surface) or ``"wrapped"``;
    ``t1``, ``t2`` tangent points [m] (3,); ``surface_length`` [m] from ``t1`` to ``t2`` on the
    surface; ``length`` [m] of the whole wrapped segment; ``angle`` [rad] the arc ``Delta``."""

    status: str
    t1: FloatArray
    t2: FloatArray
    surface_length: float
    length: float
    angle: float


def _sense_arc(p1: FloatArray, p2: FloatArray, r: float, s: int
               ) -> tuple[float, float, float, float, float]:
    """2-D tangent construction about a circle of radius ``r`` at the origin, winding in sense
    ``s``: returns ``(theta_1, theta_2, Delta, t_1, t_2)`` (angles [rad], tangent lengths [m])."""
    rho1, rho2 = math.hypot(p1[0], p1[1]), math.hypot(p2[0], p2[1])
    a1 = math.acos(min(1.0, r / rho1))
    a2 = math.acos(min(1.0, r / rho2))
    th1 = math.atan2(p1[1], p1[0]) + s * a1
    th2 = math.atan2(p2[1], p2[0]) - s * a2
    delta = (s * (th2 - th1)) % TWO_PI
    if delta > TWO_PI - 1e-12:  # tangent points coincide: no arc
        delta = 0.0
    t1 = math.sqrt(max(rho1 * rho1 - r * r, 0.0))
    t2 = math.sqrt(max(rho2 * rho2 - r * r, 0.0))
    return th1, th2, delta, t1, t2


def _closest_t(p1: FloatArray, d: FloatArray) -> float:
    """Parameter of the point of the line ``p1 + t d`` closest to the origin (0 if d = 0)."""
    dd = float(d @ d)
    return -float(p1 @ d) / dd if dd > 0.0 else 0.0


def _side(x: float) -> int:
    """OpenSim's ``DSIGN``: +1 for ``x >= 0``, else -1."""
    return 1 if x >= 0.0 else -1


def _choose_sense(p1: FloatArray, p2: FloatArray, r: float, axis: int, sign: int,
                  normal_of: Any) -> tuple[int, tuple[float, float, float, float, float]]:
    """The winding sense: the one on the constrained side when ``axis >= 0`` and the chord
    side normal decides it, else the shorter one (``+1`` when the arcs tie within
    :data:`TIE_TOL`)."""
    arcs = {s: _sense_arc(p1, p2, r, s) for s in (1, -1)}
    if axis >= 0:
        side = float(normal_of(1)[axis]) * sign  # side normal of sense +1, constrained axis
        if side > 1e-12:
            return 1, arcs[1]
        if side < -1e-12:
            return -1, arcs[-1]
    s = 1 if arcs[1][2] <= arcs[-1][2] + TIE_TOL else -1
    return s, arcs[s]


def wrap_cylinder(p1: ArrayLike, p2: ArrayLike, radius: float,
                  length: float = math.inf, quadrant: str = "all") -> SurfaceWrap | None:
    """Shortest path from ``p1`` to ``p2`` [m] (wrap frame) over the cylinder of axis ``z``,
    ``radius`` [m] and ``length`` [m] (centred on ``z = 0``), or ``None`` if the segment does
    not wrap (see the module docstring for the equations and the OpenSim rules)."""
    a = np.asarray(p1, dtype=float)
    b = np.asarray(p2, dtype=float)
    axis, sign = parse_quadrant(quadrant)
    r = float(radius)
    r2 = r * r
    if a[0] ** 2 + a[1] ** 2 < r2 or b[0] ** 2 + b[1] ** 2 < r2:
        return None  # an end point inside the cylinder: OpenSim's insideRadius
    d = b - a
    t = _closest_t(a[:2], d[:2])
    c = a + t * d  # closest point of the line to the axis (3-D, same t)
    cut = 0.0 < t < 1.0 and c[0] ** 2 + c[1] ** 2 < r2
    if axis < 0:
        if not cut:
            return None
        status = "mandatory"
    else:
        s1, s2 = _side(a[axis]), _side(b[axis])
        if s1 == sign or s2 == sign:
            if cut:
                status = "mandatory"
            elif s1 != s2 and _side(c[axis]) != sign:
                status = "wrapped"
            else:
                return None
        else:
            status = "wrapped"
    s, (th1, th2, delta, t1, t2) = _choose_sense(
        a, b, r, axis, sign, lambda s_: np.array([s_ * d[1], -s_ * d[0], 0.0]))
    ell = t1 + r * delta + t2
    dz = float(d[2])
    L = math.hypot(ell, dz)
    z1 = a[2] + (dz * t1 / ell if ell > 0.0 else 0.0)
    z2 = a[2] + (dz * (t1 + r * delta) / ell if ell > 0.0 else dz)
    half = 0.5 * length
    if abs(z1) > half and abs(z2) > half:
        return None
    T1 = np.array([r * math.cos(th1), r * math.sin(th1), z1])
    T2 = np.array([r * math.cos(th2), r * math.sin(th2), z2])
    surf = r * delta * L / ell if ell > 0.0 else 0.0
    return SurfaceWrap(status, T1, T2, surf, L, delta)


def wrap_sphere(p1: ArrayLike, p2: ArrayLike, radius: float,
                quadrant: str = "all") -> SurfaceWrap | None:
    """Shortest path from ``p1`` to ``p2`` [m] (wrap frame) over the sphere of ``radius`` [m]
    centred at the origin (a great-circle arc in the plane of ``p1``, ``p2`` and the centre), or
    ``None`` if the straight segment does not cut the sphere."""
    a = np.asarray(p1, dtype=float)
    b = np.asarray(p2, dtype=float)
    axis, sign = parse_quadrant(quadrant)
    r = float(radius)
    if a @ a < r * r or b @ b < r * r:
        return None
    d = b - a
    t = _closest_t(a, d)
    c = a + t * d
    if not (0.0 < t < 1.0 and c @ c < r * r):
        return None
    # in-plane basis: e1 along p1, e2 completing the plane of p1, p2 and the centre
    e1 = a / math.sqrt(a @ a)
    n = np.cross(a, b)
    nn = math.sqrt(n @ n)
    if nn < 1e-12 * (a @ a):
        # p1, centre and p2 aligned: any plane through them; take the one containing the
        # constrained axis if possible (OpenSim gives up and reuses its previous result)
        ref = np.eye(3)[axis] if axis >= 0 else np.eye(3)[int(np.argmin(np.abs(e1)))]
        n = np.cross(e1, ref)
        if n @ n < 1e-24:
            n = np.cross(e1, np.eye(3)[int(np.argmin(np.abs(e1)))])
        nn = math.sqrt(n @ n)
    n = n / nn
    e2 = np.cross(n, e1)
    B = np.stack([e1, e2])  # (2, 3): 3-D -> plane
    a2, b2 = B @ a, B @ b
    d2 = b2 - a2
    status = "wrapped"
    ax_eff = -1
    if axis >= 0:
        s1, s2 = _side(a[axis]), _side(b[axis])
        if s1 == sign or s2 == sign:
            status = "mandatory"
        if not (s1 == sign and s2 == sign):
            ax_eff = axis
    s, (th1, th2, delta, t1, t2) = _choose_sense(
        a2, b2, r, ax_eff, sign, lambda s_: B.T @ np.array([s_ * d2[1], -s_ * d2[0]]))
    T1 = r * (math.cos(th1) * e1 + math.sin(th1) * e2)
    T2 = r * (math.cos(th2) * e1 + math.sin(th2) * e2)
    surf = r * delta
    return SurfaceWrap(status, T1, T2, surf, t1 + surf + t2, delta)


@dataclass(frozen=True, eq=False)
class WrapSurface:
    """A wrap object compiled for computation: ``kind`` ``"cylinder"`` or ``"sphere"``
    (ellipsoids become spheres), ``radius`` [m], ``length`` [m] (cylinder), placement in its
    ``body``: ``rotation`` (3, 3) and ``translation`` [m] (3,) with
    ``x_body = rotation x_wrap + translation``; ``quadrant`` as in OpenSim."""

    name: str
    kind: str
    body: str
    radius: float
    length: float
    rotation: FloatArray
    translation: FloatArray
    quadrant: str
    source_kind: str

    @classmethod
    def from_object(cls, w: WrapObject) -> WrapSurface | None:
        """Compile a :class:`limb.osim.WrapObject`; ``None`` (with a :class:`WrapWarning`) for a
        torus. Raises :class:`ModelFileError` for a bad radius, kind or quadrant."""
        where = f"wrap object {w.name!r}"
        if w.kind not in SUPPORTED_KINDS:
            raise ModelFileError(f"{where}: kind {w.kind!r} is not valid; valid kinds are: "
                                 + ", ".join(SUPPORTED_KINDS))
        parse_quadrant(w.quadrant, where)
        if w.kind == "torus":
            warnings.warn(f"{where} (WrapTorus) is ignored: limb does not compute torus "
                          "wrapping; the muscles that use it follow their path points",
                          WrapWarning, stacklevel=3)
            return None
        length = 0.0
        if w.kind == "ellipsoid":
            radius = float(np.mean(w.dimensions))
            warnings.warn(f"{where} (WrapEllipsoid, dimensions {tuple(w.dimensions)} m) is "
                          f"approximated by a sphere of radius {radius:.6g} m (their mean)",
                          WrapWarning, stacklevel=3)
            kind = "sphere"
        elif w.kind == "sphere":
            radius, kind = float(w.radius), "sphere"
        else:
            radius, kind = float(w.radius), "cylinder"
            length = float(w.length) if w.length > 0 else DEFAULT_CYLINDER_LENGTH
        if not (radius > 0 and math.isfinite(radius)):
            raise ModelFileError(f"{where}: radius {radius!r} m must be > 0 and finite")
        return cls(w.name, kind, w.body, radius, length, body_fixed_xyz(w.xyz_body_rotation),
                   np.asarray(w.translation, dtype=float), w.quadrant.strip(), w.kind)

    def wrap(self, p1: FloatArray, p2: FloatArray) -> SurfaceWrap | None:
        """Wrap the segment ``p1 -> p2`` given in the wrap frame [m]."""
        if self.kind == "cylinder":
            return wrap_cylinder(p1, p2, self.radius, self.length, self.quadrant)
        return wrap_sphere(p1, p2, self.radius, self.quadrant)


@dataclass(frozen=True, eq=False)
class WrapArrays:
    """The wrapping of a :class:`limb.paths.MusclePaths` as arrays
    (:meth:`PathWrapper.arrays`, :meth:`limb.paths.MusclePaths.wrap_arrays`), for the rooms
    that evaluate it in their own way (:mod:`online.wrap_kernels`).

    Surfaces (the ``ns`` active ones that are computed: inactive objects and tori left out):
    ``surfaces`` (the :class:`WrapSurface` objects), ``kind`` (ns,) :data:`KIND_CYLINDER` or
    :data:`KIND_SPHERE`, ``radius`` [m], ``length`` [m] (cylinders; 0 for spheres),
    ``quadrant_axis`` (0/1/2 for x/y/z, -1 for ``"all"``) and ``quadrant_sign`` (+1/-1, 0 for
    ``"all"``), ``joint`` the Pinocchio joint id that carries the surface, ``rotation``
    (ns, 3, 3) and ``translation`` (ns, 3) [m] the wrap frame in that joint's frame
    (``x_joint = rotation x_wrap + translation``).

    PathWraps, muscle by muscle in the muscle's order (``npw`` of them): muscle ``k``'s are
    rows ``wrap_start[k]:wrap_start[k + 1]`` (``wrap_start`` (m+1,)) of ``wrap_surface``
    (npw,) (a surface row), ``wrap_first`` and ``wrap_last`` (npw,) the 0-based indices of the
    first and last path point of its range in the muscle's point list (``-1`` of the file
    resolved). Muscles without an active PathWrap have none (their paths are polylines)."""

    surfaces: tuple[WrapSurface, ...]
    kind: NDArray[np.intp]
    radius: FloatArray
    length: FloatArray
    quadrant_axis: NDArray[np.intp]
    quadrant_sign: NDArray[np.intp]
    joint: NDArray[np.intp]
    rotation: FloatArray
    translation: FloatArray
    wrap_start: NDArray[np.intp]
    wrap_surface: NDArray[np.intp]
    wrap_first: NDArray[np.intp]
    wrap_last: NDArray[np.intp]

    @classmethod
    def empty(cls, m: int) -> WrapArrays:
        """No surfaces and no PathWraps for ``m`` muscles."""
        i0 = np.zeros(0, dtype=np.intp)
        return cls((), i0, np.zeros(0), np.zeros(0), i0, i0, i0, np.zeros((0, 3, 3)),
                   np.zeros((0, 3)), np.zeros(m + 1, dtype=np.intp), i0, i0, i0)


@dataclass
class _Node:
    """A node of a wrapped path: an original path point (``point`` >= 0, global index) or a
    tangent point of wrap ``wrap`` (``point`` = -1) fixed on joint ``joint``."""

    pos: FloatArray
    point: int
    wrap: int = -1
    joint: int = 0
    arc: float = 0.0  # surface length from the previous node (second tangent point only)


@dataclass(frozen=True)
class _MuscleWraps:
    points: NDArray[np.intp]  # global indices of the muscle's points, path order
    moving: NDArray[np.intp]  # those that are moving points with a coordinate
    wraps: tuple[tuple[int, int, int], ...]  # (surface index, first, last) local point index


class PathWrapper:
    """Wrapped lengths and ``dL/dq`` for the muscles of a :class:`limb.paths.MusclePaths` that
    have ``PathWrap`` entries (built once by ``MusclePaths``)."""

    def __init__(self, paths: MusclePaths):
        self.paths = paths
        pm = paths.model.pin_model
        self._pm = pm
        self.surfaces: list[WrapSurface] = []
        self._frame: list[pin.SE3] = []  # wrap frame in its parent joint frame
        self._joint: list[int] = []
        index: dict[str, int] = {}
        objects = {w.name: w for w in paths.muscles.wrap_objects}
        for w in paths.muscles.wrap_objects:
            if not w.active:
                continue
            s = WrapSurface.from_object(w)
            if s is None:
                continue
            if not pm.existFrame(s.body):
                raise ModelFileError(f"wrap object {w.name!r}: body {s.body!r} is not in the "
                                     "model; valid bodies are: "
                                     + ", ".join(f.name for f in pm.frames))
            fr = pm.frames[pm.getFrameId(s.body)]
            index[w.name] = len(self.surfaces)
            self.surfaces.append(s)
            self._frame.append(fr.placement * pin.SE3(s.rotation, s.translation))
            self._joint.append(int(fr.parentJoint))
        self._muscles: dict[int, _MuscleWraps] = {}
        pa = self._pa = paths.arrays()
        for k in pa.wrapped:
            mus = paths.muscles.muscles[k]
            npts = len(mus.points)
            wl = []
            for pw in mus.wraps:
                if pw.wrap_object not in objects:
                    raise ModelFileError(
                        f"muscle {mus.name!r}: wrap object {pw.wrap_object!r} is not in the "
                        "muscle set; valid wrap objects are: " + ", ".join(objects))
                if pw.wrap_object not in index:
                    continue  # inactive or ignored (torus)
                lo = 0 if pw.range[0] < 1 else pw.range[0] - 1
                hi = npts - 1 if pw.range[1] < 1 else pw.range[1] - 1
                if not 0 <= lo < hi <= npts - 1:
                    raise ModelFileError(
                        f"muscle {mus.name!r}: PathWrap {pw.wrap_object!r} range "
                        f"{list(pw.range)} is not valid; it must be 1 <= start < end <= {npts} "
                        "(or -1 for the first / last point)")
                wl.append((index[pw.wrap_object], lo, hi))
            own = np.flatnonzero(pa.muscle_of_point == k)
            mov = np.intersect1d(own, pa.mvu_point).astype(np.intp)
            self._muscles[k] = _MuscleWraps(own, mov, tuple(wl))

    def arrays(self) -> WrapArrays:
        """The surfaces and every muscle's PathWraps as arrays.

        Returns
        -------
        :class:`WrapArrays` : new arrays (the surfaces are shared).
        """
        m = self.paths.m
        start = np.zeros(m + 1, dtype=np.intp)
        surf: list[int] = []
        first: list[int] = []
        last: list[int] = []
        for k in range(m):
            mw = self._muscles.get(k)
            for si, lo, hi in (mw.wraps if mw is not None else ()):
                surf.append(si)
                first.append(lo)
                last.append(hi)
            start[k + 1] = len(surf)
        quad = [parse_quadrant(s.quadrant) for s in self.surfaces]
        ns = len(self.surfaces)
        return WrapArrays(
            tuple(self.surfaces),
            np.array([KIND_CYLINDER if s.kind == "cylinder" else KIND_SPHERE
                      for s in self.surfaces], dtype=np.intp),
            np.array([s.radius for s in self.surfaces], dtype=float),
            np.array([s.length for s in self.surfaces], dtype=float),
            np.array([a for a, _ in quad], dtype=np.intp),
            np.array([g for _, g in quad], dtype=np.intp),
            np.array(self._joint, dtype=np.intp),
            np.array([f.rotation for f in self._frame], dtype=float).reshape(ns, 3, 3),
            np.array([f.translation for f in self._frame], dtype=float).reshape(ns, 3),
            start, np.array(surf, dtype=np.intp), np.array(first, dtype=np.intp),
            np.array(last, dtype=np.intp))

    # ------------------------------------------------------------------ path construction
    def _wrap_frames(self, cfg: Configuration) -> list[pin.SE3]:
        oMi = cfg.data.oMi
        return [oMi[j] * f for j, f in zip(self._joint, self._frame, strict=True)]

    def nodes(self, k: int, cfg: Configuration, P: FloatArray, active: NDArray[np.bool_],
              frames: list[pin.SE3] | None = None) -> list[_Node]:
        """The wrapped path of muscle ``k``: active path points and tangent points (world)."""
        mw = self._muscles[k]
        if frames is None:
            frames = self._wrap_frames(cfg)
        act = [int(i) for i in range(len(mw.points)) if active[mw.points[i]]]
        wraps = [(self.surfaces[si], frames[si], lo, hi, self._joint[si])
                 for si, lo, hi in mw.wraps]
        nodes = wrap_polyline(P[mw.points[act]], act, wraps)
        for n in nodes:
            if n.point >= 0:
                n.point = int(mw.points[act[n.point]])
        return nodes

    def world_path(self, k: int, cfg: Configuration, P: FloatArray,
                   active: NDArray[np.bool_]) -> FloatArray:
        """World positions [m] (K, 3) of muscle ``k``'s active path points with the tangent
        points inserted (for drawing; the surface arcs are not sampled)."""
        return np.array([n.pos for n in self.nodes(k, cfg, P, active)])

    # ------------------------------------------------------------------ length and gradient
    def muscle(self, k: int, cfg: Configuration, P: FloatArray, active: NDArray[np.bool_],
               dmov: FloatArray | None = None) -> tuple[float, FloatArray]:
        """Length ``L`` [m] and ``dL/dq`` (n,) in the independent coordinates of wrapped muscle
        ``k`` (the call :class:`limb.paths.MusclePaths` makes).

        ``P`` (N, 3) world positions [m] of all path points (moving points placed), ``active``
        (N,) their activity, ``dmov`` (N, 3) optional world-frame ``dP/dq_c`` of the moving
        points (computed here when ``None``). Straight segments contribute ``u^T (J_b - J_a)``;
        tangent points are held fixed on the wrap body (envelope theorem, module docstring)."""
        L, g = self.muscle_full(k, cfg, P, active, dmov)
        return L, g @ cfg.G

    def muscle_full(self, k: int, cfg: Configuration, P: FloatArray,
                    active: NDArray[np.bool_], dmov: FloatArray | None = None
                    ) -> tuple[float, FloatArray]:
        """As :meth:`muscle` but ``dL/dq_full`` (nv,) in Pinocchio's velocity space (before the
        four-bar map ``G``), e.g. for the knee-translation columns ``knee_tx``, ``knee_ty``."""
        path = self.nodes(k, cfg, P, active)
        pm, data = self._pm, cfg.data
        pa = self._pa
        slot, joints = pa.slot, pa.joints
        mw = self._muscles[k]
        if dmov is None and mw.moving.size:
            dmov = self._moving_derivative(cfg, mw.moving)
        jac: dict[int, FloatArray] = {}
        g = np.zeros(pm.nv)
        L = 0.0
        for a, b in zip(path[:-1], path[1:], strict=True):
            if a.wrap >= 0 and a.wrap == b.wrap:
                L += b.arc  # surface part: fixed on the wrap body, no first-order change
                continue
            dv = b.pos - a.pos
            ln = float(math.sqrt(dv @ dv))
            L += ln
            if ln == 0.0:
                continue
            u = dv / ln
            for node, sgn in ((b, 1.0), (a, -1.0)):
                j = int(joints[slot[node.point]]) if node.point >= 0 else node.joint
                J = jac.get(j)
                if J is None:
                    J = pin.getJointJacobian(pm, data, j, pin.ReferenceFrame.WORLD)
                    jac[j] = J
                # point velocity per column: v + w x p, so u.(v + w x p) = u.v + (p x u).w
                g += sgn * (u @ J[:3] + np.cross(node.pos, u) @ J[3:])
                if dmov is not None and node.point >= 0:
                    g[pa.mv_vcol] += sgn * float(u @ dmov[node.point])
        return L, g

    def _moving_derivative(self, cfg: Configuration, points: NDArray[np.intp]) -> FloatArray:
        """World-frame ``dP/dq_c`` [m/rad] (N, 3) of the moving points (rows ``points``) with
        respect to their coordinate, as :meth:`limb.paths.MusclePaths.compute` forms it."""
        pa = self._pa
        q = cfg.q
        qm = np.where(pa.mv_col >= 0, pa.mv_sign * q[pa.mv_col], pa.mv_fixed)
        _vals, ders = pa.mv_eval(qm)
        dloc = (pa.mvu_map @ (ders * pa.mv_sign)).reshape(-1, 3)
        out = np.zeros((pa.n_points, 3))
        row = {int(p): r for r, p in enumerate(pa.mvu_point)}
        oMi = cfg.data.oMi
        for i in points:
            R = oMi[pa.joints[pa.slot[i]]].rotation
            out[i] = R @ dloc[row[int(i)]]
        return out



def wrap_polyline(points: FloatArray, index: list[int] | NDArray[np.intp],
                  wraps: list[tuple[WrapSurface, pin.SE3, int, int, int]]) -> list[_Node]:
    """Wrap one muscle's polyline (OpenSim ``GeometryPath::applyWrapObjects``).

    ``points`` (K, 3) [m] the active path points in one frame (world), ``index`` (K,) their
    0-based indices in the muscle's full point list, ``wraps`` the muscle's PathWraps in order as
    ``(surface, placement of the wrap frame in that frame, first, last point index, joint)``.
    Returns the nodes: path points (``point`` = position in ``index``) and inserted tangent
    points (``wrap`` = position in ``wraps``, ``arc`` = surface length before it)."""
    path = [_Node(np.asarray(p, dtype=float), j) for j, p in enumerate(points)]
    if not wraps:
        return path
    index = list(index)
    passes = 1 if len(wraps) < 2 else MAX_PASSES
    last = math.inf
    for _ in range(passes):
        for wi, (surf, M, lo, hi, joint) in enumerate(wraps):
            path = [n for n in path if n.wrap != wi]
            rng = [j for j, i in enumerate(index) if lo <= i <= hi]
            if len(rng) < 2:
                continue
            pos = {n.point: j for j, n in enumerate(path) if n.point >= 0}
            j0, j1 = pos[rng[0]], pos[rng[-1]]
            Rt, tr = M.rotation.T, M.translation
            best: tuple[int, SurfaceWrap] | None = None
            best_change = math.inf
            for j in range(j0, j1):
                a, b = path[j], path[j + 1]
                if a.wrap >= 0 and a.wrap == b.wrap:
                    continue  # the arc of another wrap
                res = surf.wrap(Rt @ (a.pos - tr), Rt @ (b.pos - tr))
                if res is None:
                    continue
                if res.status == "mandatory":
                    best = (j, res)
                    break
                change = res.length - float(np.linalg.norm(b.pos - a.pos))
                if change < best_change:
                    best, best_change = (j, res), change
            if best is not None:
                j, res = best
                path[j + 1:j + 1] = [_Node(M.act(res.t1), -1, wi, joint),
                                     _Node(M.act(res.t2), -1, wi, joint, res.surface_length)]
        if passes == 1:
            break
        length = path_length(path)
        if abs(length - last) < PASS_TOL:
            break
        last = length
    return path


def path_length(path: list[_Node]) -> float:
    """Length [m] of a wrapped path: straight segments plus the surface arcs."""
    L = 0.0
    for a, b in zip(path[:-1], path[1:], strict=True):
        L += b.arc if (a.wrap >= 0 and a.wrap == b.wrap) else float(np.linalg.norm(b.pos - a.pos))
    return L
