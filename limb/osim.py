"""Importer for OpenSim ``.osim`` model files (format 4.x), plain XML, no ``opensim`` needed.

What is read
    ``Body`` (mass [kg], mass centre [m], inertia about the mass centre [kg m^2] as
    ``Ixx Iyy Izz Ixy Ixz Iyz``, wrap objects), joints (``CustomJoint`` with its
    ``SpatialTransform``, ``PinJoint``, ``WeldJoint``; parent/child ``PhysicalOffsetFrame``),
    ``Coordinate`` (default, range, locked), muscles of any ``*Muscle`` type
    (``max_isometric_force`` [N], ``optimal_fiber_length`` [m], ``tendon_slack_length`` [m],
    ``pennation_angle`` [rad]) with
    their ``GeometryPath``: ``PathPoint``, ``ConditionalPathPoint``, ``MovingPathPoint`` and
    ``PathWrap`` references to ``WrapCylinder``/``WrapEllipsoid``/``WrapSphere``/``WrapTorus``, and
    the ``MarkerSet``.

Errors
    A malformed file raises :class:`~limb.errors.ModelFileError` naming the file, the element and
    its line.
"""

from __future__ import annotations

import xml.parsers.expat
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from limb import functions as fn
from limb.errors import ModelFileError


# ----------------------------------------------------------------------------- XML with lines
@dataclass
class _Node:
    tag: str
    attrib: dict[str, str]
    line: int
    children: list[_Node] = field(default_factory=list)
    text: str = ""

    def find(self, tag: str) -> _Node | None:
        for c in self.children:
            if c.tag == tag:
                return c
        return None

    def iter(self, tag: str | None = None) -> Iterator[_Node]:
        if tag is None or self.tag == tag:
            yield self
        for c in self.children:
            yield from c.iter(tag)


def _parse_xml(path: Path) -> _Node:
    parser = xml.parsers.expat.ParserCreate()
    stack: list[_Node] = []
    root: list[_Node] = []

    def start(tag: str, attrib: dict[str, str]) -> None:
        node = _Node(tag, attrib, parser.CurrentLineNumber)
        if stack:
            stack[-1].children.append(node)
        else:
            root.append(node)
        stack.append(node)

    def end(tag: str) -> None:
        stack.pop()

    def chars(data: str) -> None:
        if stack:
            stack[-1].text += data

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = chars
    try:
        parser.Parse(path.read_bytes(), True)
    except xml.parsers.expat.ExpatError as exc:
        raise ModelFileError(f"{path}: malformed XML at line {exc.lineno}: {exc}") from None
    if not root:
        raise ModelFileError(f"{path}: empty XML document")
    return root[0]


class _Reader:
    """Helpers that read typed values from nodes and raise errors naming element and line."""

    def __init__(self, path: Path):
        self.path = path

    def err(self, node: _Node, msg: str) -> ModelFileError:
        name = node.attrib.get("name")
        what = f"<{node.tag}{' name=' + repr(name) if name else ''}>"
        return ModelFileError(f"{self.path}: {what} at line {node.line}: {msg}")

    def child(self, node: _Node, tag: str) -> _Node:
        c = node.find(tag)
        if c is None:
            raise self.err(node, f"missing <{tag}>")
        return c

    def text(self, node: _Node, tag: str, default: str | None = None) -> str:
        c = node.find(tag)
        if c is None:
            if default is None:
                raise self.err(node, f"missing <{tag}>")
            return default
        return c.text.strip()

    def floats(self, node: _Node, tag: str, n: int | None = None, default: str | None = None
               ) -> np.ndarray:
        c = node.find(tag)
        raw = self.text(node, tag, default)
        try:
            vals = np.array([float(v) for v in raw.split()], dtype=float)
        except ValueError:
            raise self.err(c or node, f"<{tag}> must hold numbers, got {raw!r}") from None
        if n is not None and vals.size != n:
            raise self.err(c or node, f"<{tag}> must hold {n} numbers, got {vals.size}")
        if not np.all(np.isfinite(vals)):
            raise self.err(c or node, f"<{tag}> holds a non-finite number: {raw!r}")
        return vals

    def float(self, node: _Node, tag: str, default: str | None = None) -> float:
        return float(self.floats(node, tag, 1, default)[0])

    def function(self, node: _Node) -> fn.Function:
        """Read the first function element below ``node``."""
        for c in node.children:
            if c.tag == "Constant":
                return fn.Constant(self.float(c, "value"))
            if c.tag == "LinearFunction":
                co = self.floats(c, "coefficients", 2)
                return fn.Linear(float(co[0]), float(co[1]))
            if c.tag == "PolynomialFunction":
                return fn.Polynomial(tuple(float(v) for v in self.floats(c, "coefficients")))
            if c.tag == "MultiplierFunction":
                inner = self.child(c, "function")
                return fn.Multiplier(self.float(c, "scale", "1"), self.function(inner))
            if c.tag in ("SimmSpline", "NaturalCubicSpline", "PiecewiseLinearFunction",
                         "GCVSpline"):
                x, y = self.floats(c, "x"), self.floats(c, "y")
                try:
                    if c.tag == "NaturalCubicSpline":
                        return fn.natural_cubic_spline(x, y)
                    if c.tag == "PiecewiseLinearFunction":
                        return fn.piecewise_linear(x, y)
                    # GCVSpline (degree-5 smoothing spline) is approximated by the FMM cubic
                    # through the same knots: documented departure.
                    return fn.simm_spline(x, y)
                except ModelFileError as exc:
                    raise self.err(c, str(exc)) from None
        raise self.err(node, "expected a function (Constant, LinearFunction, SimmSpline, ...)")


# ----------------------------------------------------------------------------- data model
@dataclass(frozen=True)
class WrapObject:
    """A wrap surface fixed to a body. ``kind`` in cylinder / ellipsoid / sphere / torus.

    ``translation`` [m] and ``xyz_body_rotation`` [rad, body-fixed X-Y-Z] place the surface frame
    in the body; a cylinder's axis is the surface frame's z. ``radius`` [m], ``length`` [m],
    ``dimensions`` [m] (ellipsoid radii), ``quadrant`` (e.g. ``"+x"``, ``"all"``).
    """

    name: str
    kind: str
    body: str
    translation: tuple[float, float, float]
    xyz_body_rotation: tuple[float, float, float]
    radius: float
    length: float
    dimensions: tuple[float, float, float]
    quadrant: str
    active: bool


@dataclass(frozen=True)
class Body:
    name: str
    mass: float
    mass_center: tuple[float, float, float]
    inertia: tuple[float, float, float, float, float, float]
    wrap_objects: tuple[WrapObject, ...] = ()


@dataclass(frozen=True)
class Coordinate:
    name: str
    joint: str
    default: float
    range: tuple[float, float]
    locked: bool
    clamped: bool


@dataclass(frozen=True)
class TransformAxis:
    """One of the six ``SpatialTransform`` axes: ``value = function(coordinate)``."""

    name: str
    coordinates: tuple[str, ...]
    axis: tuple[float, float, float]
    function: fn.Function


@dataclass(frozen=True)
class Offset:
    """A ``PhysicalOffsetFrame``: ``translation`` [m], ``orientation`` [rad, body-fixed XYZ]."""

    body: str
    translation: tuple[float, float, float]
    orientation: tuple[float, float, float]


@dataclass(frozen=True)
class Joint:
    name: str
    kind: str
    parent: Offset
    child: Offset
    coordinates: tuple[str, ...]
    axes: tuple[TransformAxis, ...]  # CustomJoint: rotation1..3, translation1..3


@dataclass(frozen=True)
class PathPoint:
    """A path point. ``kind``: ``fixed`` / ``conditional`` (active while ``coordinate`` lies in
    ``range`` [rad]) / ``moving`` (location [m] = ``(fx, fy, fz)(coordinates)``)."""

    name: str
    kind: str
    body: str
    location: tuple[float, float, float]
    coordinate: str = ""
    range: tuple[float, float] = (0.0, 0.0)
    moving: tuple[fn.Function, fn.Function, fn.Function] | None = None
    moving_coordinates: tuple[str, str, str] = ("", "", "")


@dataclass(frozen=True)
class PathWrap:
    wrap_object: str
    method: str
    range: tuple[int, int]


MUSCLE_PROPERTIES: dict[str, tuple[str, ...]] = {
    "Thelen2003Muscle": ("max_contraction_velocity", "FmaxTendonStrain", "FmaxMuscleStrain",
                         "KshapeActive", "KshapePassive", "Af", "Flen",
                         "fv_linear_extrap_threshold"),
    "Millard2012EquilibriumMuscle": ("max_contraction_velocity",),
}
"""The curve parameters read per muscle class (OpenSim's property names)."""


@dataclass(frozen=True)
class Muscle:
    name: str
    kind: str
    max_isometric_force: float
    optimal_fiber_length: float
    tendon_slack_length: float
    pennation_angle: float
    points: tuple[PathPoint, ...]
    wraps: tuple[PathWrap, ...]
    properties: tuple[tuple[str, float], ...] = ()
    """The curve parameters of the muscle's own model, as ``(name, value)`` pairs with OpenSim's
    property names (:data:`MUSCLE_PROPERTIES`; e.g. ``max_contraction_velocity`` [l0/s],
    Thelen 2003's ``KshapeActive``, ``Af``, ``Flen``), where the file has them."""

    def property(self, name: str, default: float) -> float:
        """The value of curve parameter ``name`` (OpenSim's property name), or ``default``."""
        for k, v in self.properties:
            if k == name:
                return v
        return default


@dataclass(frozen=True)
class Marker:
    name: str
    body: str
    location: tuple[float, float, float]
    fixed: bool


@dataclass(frozen=True)
class OsimModel:
    name: str
    path: str
    gravity: tuple[float, float, float]
    bodies: dict[str, Body]
    joints: dict[str, Joint]
    coordinates: dict[str, Coordinate]
    muscles: dict[str, Muscle]
    markers: dict[str, Marker]
    disabled: tuple[str, ...] = ()
    """The forces of the ``ForceSet`` with ``appliesForce`` false (OpenSim leaves them out)."""
    path_actuators: tuple[str, ...] = ()
    """The ``PathActuator`` forces (not muscles: limb has no such actuator)."""
    couplers: tuple[tuple[str, tuple[str, ...]], ...] = ()
    """The enforced ``CoordinateCouplerConstraint``'s: ``(dependent, independents)``."""

    def joint_of_body(self, body: str) -> Joint:
        for j in self.joints.values():
            if j.child.body == body:
                return j
        raise ModelFileError(f"{self.path}: no joint has child body {body!r}")


def _tuple3(a: np.ndarray) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


def _socket_name(s: str) -> str:
    """``/bodyset/tibia_r`` -> ``tibia_r``; ``/jointset/knee_r/knee_angle_r`` ->
    ``knee_angle_r``."""
    return s.strip().rstrip("/").split("/")[-1]


_WRAP_KINDS = {"WrapCylinder": "cylinder", "WrapEllipsoid": "ellipsoid", "WrapSphere": "sphere",
               "WrapTorus": "torus"}


def load_osim(path: str | Path) -> OsimModel:
    """Read an OpenSim 4.x ``.osim`` file into an :class:`OsimModel`."""
    p = Path(path)
    if not p.is_file():
        raise ModelFileError(f"{p}: no such model file")
    root = _parse_xml(p)
    rd = _Reader(p)
    model = root.find("Model") if root.tag == "OpenSimDocument" else root
    if model is None or model.tag != "Model":
        raise rd.err(root, "expected <OpenSimDocument><Model ...>")
    version = root.attrib.get("Version", "")
    if version and version.isdigit() and int(version) < 30000:
        raise rd.err(root, f"OpenSim document version {version} is too old; save it in OpenSim 4")

    gravity = _tuple3(rd.floats(model, "gravity", 3, "0 -9.80665 0"))

    bodies: dict[str, Body] = {}
    bodyset = model.find("BodySet")
    if bodyset is None:
        raise rd.err(model, "missing <BodySet>")
    for b in bodyset.iter("Body"):
        name = b.attrib.get("name")
        if not name:
            raise rd.err(b, "a Body needs a name")
        wraps: list[WrapObject] = []
        for tag, kind in _WRAP_KINDS.items():
            for w in b.iter(tag):
                dims = rd.floats(w, "dimensions", 3, "0 0 0")
                wraps.append(WrapObject(
                    name=w.attrib.get("name", ""), kind=kind, body=name,
                    translation=_tuple3(rd.floats(w, "translation", 3, "0 0 0")),
                    xyz_body_rotation=_tuple3(rd.floats(w, "xyz_body_rotation", 3, "0 0 0")),
                    radius=rd.float(w, "radius", "0"), length=rd.float(w, "length", "0"),
                    dimensions=_tuple3(dims), quadrant=rd.text(w, "quadrant", "all"),
                    active=rd.text(w, "active", "true").lower() == "true"))
        inertia = rd.floats(b, "inertia", 6, "0 0 0 0 0 0")
        mass = rd.float(b, "mass", "0")
        if mass < 0:
            raise rd.err(b, f"<mass> must be >= 0, got {mass}")
        bodies[name] = Body(name, mass, _tuple3(rd.floats(b, "mass_center", 3, "0 0 0")),
                            tuple(float(v) for v in inertia), tuple(wraps))  # type: ignore[arg-type]
    ground = model.find("Ground")
    bodies.setdefault("ground", Body("ground", 0.0, (0, 0, 0), (0, 0, 0, 0, 0, 0)))
    if ground is not None:
        pass

    joints: dict[str, Joint] = {}
    coordinates: dict[str, Coordinate] = {}
    jointset = model.find("JointSet")
    if jointset is None:
        raise rd.err(model, "missing <JointSet>")
    objects = jointset.find("objects") or jointset
    for j in objects.children:
        if not j.tag.endswith("Joint"):
            continue
        jname = j.attrib.get("name", "")
        frames: dict[str, Offset] = {}
        fr = j.find("frames")
        for f in (fr.children if fr is not None else []):
            if f.tag != "PhysicalOffsetFrame":
                continue
            frames[f.attrib.get("name", "")] = Offset(
                _socket_name(rd.text(f, "socket_parent")),
                _tuple3(rd.floats(f, "translation", 3, "0 0 0")),
                _tuple3(rd.floats(f, "orientation", 3, "0 0 0")))

        def frame(sock: str, node: _Node = j, frames: dict[str, Offset] = frames) -> Offset:
            ref = _socket_name(rd.text(node, sock))
            if ref in frames:
                return frames[ref]
            return Offset(ref, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

        parent, child = frame("socket_parent_frame"), frame("socket_child_frame")
        cnames: list[str] = []
        cs = j.find("coordinates")
        for c in (cs.children if cs is not None else []):
            if c.tag != "Coordinate":
                continue
            cname = c.attrib.get("name", "")
            rng = rd.floats(c, "range", 2, "-3.14159265 3.14159265")
            if rng[0] > rng[1]:
                raise rd.err(c, f"<range> lower {rng[0]} exceeds upper {rng[1]}")
            coordinates[cname] = Coordinate(
                cname, jname, rd.float(c, "default_value", "0"), (float(rng[0]), float(rng[1])),
                rd.text(c, "locked", "false").lower() == "true",
                rd.text(c, "clamped", "false").lower() == "true")
            cnames.append(cname)
        axes: list[TransformAxis] = []
        st = j.find("SpatialTransform")
        if j.tag == "CustomJoint":
            if st is None:
                raise rd.err(j, "a CustomJoint needs a <SpatialTransform>")
            for ta in st.children:
                if ta.tag != "TransformAxis":
                    continue
                crd = tuple(rd.text(ta, "coordinates", "").split())
                for cc in crd:
                    if cc not in cnames:
                        raise rd.err(ta, f"coordinate {cc!r} is not one of the joint's {cnames}")
                func_node = ta.find("function") or ta
                axes.append(TransformAxis(ta.attrib.get("name", ""), crd,
                                          _tuple3(rd.floats(ta, "axis", 3)),
                                          rd.function(func_node)))
            if len(axes) != 6:
                raise rd.err(st, f"expected 6 TransformAxis, found {len(axes)}")
        elif j.tag == "PinJoint":
            axes = [TransformAxis("rotation1", tuple(cnames[:1]), (0.0, 0.0, 1.0), fn.Linear(1.0))]
        elif j.tag != "WeldJoint":
            raise rd.err(j, f"joint type {j.tag} is not supported (CustomJoint, PinJoint, "
                            "WeldJoint are)")
        joints[jname] = Joint(jname, j.tag, parent, child, tuple(cnames), tuple(axes))

    muscles: dict[str, Muscle] = {}
    forceset = model.find("ForceSet")
    for m in (forceset.iter() if forceset is not None else iter(())):
        if not m.tag.endswith("Muscle") or m is forceset:
            continue
        try:
            muscles[m.attrib.get("name", "")] = _read_muscle(rd, m, coordinates)
        except ModelFileError as exc:
            raise ModelFileError(f"{exc} (in muscle {m.attrib.get('name', '')!r})") from None

    disabled = tuple(
        f.attrib.get("name", "") for f in (forceset.iter() if forceset is not None else ())
        if f is not forceset and f.find("appliesForce") is not None
        and rd.text(f, "appliesForce", "true").strip().lower() == "false")
    actuators = tuple(f.attrib.get("name", "")
                      for f in (forceset.iter("PathActuator") if forceset is not None else ()))
    couplers: list[tuple[str, tuple[str, ...]]] = []
    cset = model.find("ConstraintSet")
    for c in (cset.iter("CoordinateCouplerConstraint") if cset is not None else ()):
        if rd.text(c, "isEnforced", "true").strip().lower() == "false":
            continue
        couplers.append((rd.text(c, "dependent_coordinate_name", "").strip(),
                         tuple(rd.text(c, "independent_coordinate_names", "").split())))

    markers: dict[str, Marker] = {}
    ms = model.find("MarkerSet")
    for mk in (ms.iter("Marker") if ms is not None else iter(())):
        markers[mk.attrib.get("name", "")] = Marker(
            mk.attrib.get("name", ""), _socket_name(rd.text(mk, "socket_parent_frame")),
            _tuple3(rd.floats(mk, "location", 3)), rd.text(mk, "fixed", "false") == "true")

    for mu in muscles.values():
        for pp in mu.points:
            if pp.body not in bodies:
                raise ModelFileError(f"{p}: muscle {mu.name!r} point {pp.name!r} is on unknown "
                                     f"body {pp.body!r}")
    return OsimModel(model.attrib.get("name", p.stem), str(p), gravity, bodies, joints,
                     coordinates, muscles, markers, disabled, actuators, tuple(couplers))


def _read_muscle(rd: _Reader, m: _Node, coordinates: dict[str, Coordinate]) -> Muscle:
    name = m.attrib.get("name", "")
    gp = rd.child(m, "GeometryPath")
    pps = gp.find("PathPointSet")
    if pps is None:
        raise rd.err(gp, "missing <PathPointSet>")
    pts: list[PathPoint] = []
    for pt in pps.iter():
        if pt.tag not in ("PathPoint", "ConditionalPathPoint", "MovingPathPoint"):
            continue
        body = _socket_name(rd.text(pt, "socket_parent_frame"))
        pname = pt.attrib.get("name", "")
        if pt.tag == "PathPoint":
            pts.append(PathPoint(pname, "fixed", body, _tuple3(rd.floats(pt, "location", 3))))
        elif pt.tag == "ConditionalPathPoint":
            coord = _socket_name(rd.text(pt, "socket_coordinate"))
            if coord not in coordinates:
                raise rd.err(pt, f"unknown coordinate {coord!r}")
            rng = rd.floats(pt, "range", 2)
            pts.append(PathPoint(pname, "conditional", body,
                                 _tuple3(rd.floats(pt, "location", 3)), coord,
                                 (float(rng[0]), float(rng[1]))))
        else:
            fs = []
            cs = []
            for ax in "xyz":
                node = rd.child(pt, f"{ax}_location")
                fs.append(rd.function(node))
                c = _socket_name(rd.text(pt, f"socket_{ax}_coordinate", ""))
                if c and c not in coordinates:
                    raise rd.err(pt, f"unknown coordinate {c!r}")
                cs.append(c)
            loc = tuple(float(f.value(0.0)) for f in fs)
            pts.append(PathPoint(pname, "moving", body, loc,  # type: ignore[arg-type]
                                 moving=(fs[0], fs[1], fs[2]),
                                 moving_coordinates=(cs[0], cs[1], cs[2])))
    if len(pts) < 2:
        raise rd.err(gp, f"muscle {name!r} needs at least 2 path points, has {len(pts)}")
    wraps: list[PathWrap] = []
    pws = gp.find("PathWrapSet")
    for w in (pws.iter("PathWrap") if pws is not None else iter(())):
        rng = rd.floats(w, "range", 2, "-1 -1")
        wraps.append(PathWrap(rd.text(w, "wrap_object"), rd.text(w, "method", "hybrid"),
                              (int(rng[0]), int(rng[1]))))
    fmax = rd.float(m, "max_isometric_force")
    lopt = rd.float(m, "optimal_fiber_length")
    lts = rd.float(m, "tendon_slack_length")
    penn = rd.float(m, "pennation_angle_at_optimal",
                    rd.text(m, "pennation_angle", "0"))
    for label, v in (("max_isometric_force", fmax), ("optimal_fiber_length", lopt),
                     ("tendon_slack_length", lts)):
        if v <= 0:
            raise rd.err(m, f"<{label}> must be > 0, got {v}")
    props = []
    for tag in MUSCLE_PROPERTIES.get(m.tag, ()):
        if m.find(tag) is not None:
            props.append((tag, rd.float(m, tag)))
    return Muscle(name, m.tag, fmax, lopt, lts, penn, tuple(pts), tuple(wraps), tuple(props))
