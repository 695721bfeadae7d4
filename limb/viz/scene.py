"""Meshcat scenes of a Pinocchio model with muscle polylines and a force arrow.

Generic: a :class:`pinocchio.Model`, its visual :class:`pinocchio.GeometryModel` (meshes or
primitive shapes, loaded by :class:`pinocchio.visualize.MeshcatVisualizer`), a sequence of
configurations ``q`` (full Pinocchio vectors), per-frame polylines (``(n_points, 3)`` arrays in
the model's world frame [m]) with a scalar in [0, 1] each (force / F_max, activation...), and
per-frame arrows (origin [m], vector [m]). The result is an animated Meshcat scene exported as a
standalone HTML file (:func:`write_scene_html`), or sent to a live Meshcat server
(:func:`build_scene` with a :class:`meshcat.Visualizer`).

No server for static export
    ``meshcat.Visualizer()`` starts a ``meshcat-server`` subprocess (zmq + tornado) and its
    ``static_html()`` asks that server for the scene. :class:`StaticWindow` replaces the
    server's window in-process: it keeps the scene tree exactly as the server does
    (``set_object`` / ``set_transform`` / ``set_property`` / ``set_animation`` / ``delete``)
    and writes the HTML itself, so that no process is started and none can leak. Unlike the
    server's page, the commands are decoded synchronously at load (base64 strings, not
    ``fetch(data:...)`` promises) and the animation command comes last, after every object it
    drives exists; the page sets ``document.title`` to ``"MeshCat (ready)"`` once built.
    For a live view, :func:`live_visualizer` starts the server and kills it on exit.

Pictures
    With ``play=True`` (default) the page plays the animation once on load and stays on the
    last frame; with ``play=False`` it shows frame 0 until the user presses *play*. For a
    screenshot of one particular frame k (:func:`limb.viz.browser.screenshot_html`), export
    that frame alone (``configurations=[q_k]``, ``polylines=[lines_k]``, ``arrows=[arrow_k]``).

Drawing
    * Muscle polylines are tubes: one unit-height cylinder per segment, placed and stretched per
      frame (``position`` = segment midpoint, ``quaternion`` rotating the cylinder's +y axis onto
      the segment, ``scale`` = (1, length, 1)), with an unlit ``MeshBasicMaterial`` whose colour
      is :func:`colormap` of the scalar, animated through a ``.material.color`` track. A
      polyline may have a different number of points in each frame; unused segments are hidden.
    * Arrows: a cylinder shaft and a cone head (length ``min(max(0.2 L, 0.02), 0.08, L)`` [m]),
      fixed colour :data:`ARROW_COLOR`; a frame without an arrow hides it.
    * ``up="y"`` shows a y-up model (OpenSim frames, ``limb.conventions``) upright in Meshcat's
      z-up world (rotation +90 deg about x); the scene is translated so that the centre of the
      first frame's bounding box is at Meshcat's origin (the orbit-controls target).
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.errors import DependencyError, InputError
from limb.io.atomic import atomic_write
from limb.optional import install_hint, require

__all__ = [
    "ARROW_COLOR",
    "BACKGROUND",
    "MODEL_COLOR",
    "NO_VALUE_COLOR",
    "PALETTE",
    "Arrow",
    "Polyline",
    "StaticWindow",
    "build_scene",
    "colormap",
    "example_human_urdf",
    "hex_color",
    "live_visualizer",
    "scene_html",
    "static_visualizer",
    "write_scene_html",
]

PALETTE: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.30, 1.0),  # 0.00 blue
    (0.0, 0.75, 0.85),  # 0.25 cyan
    (1.0, 0.85, 0.0),  # 0.50 yellow
    (1.0, 0.45, 0.0),  # 0.75 orange
    (1.0, 0.0, 0.0),  # 1.00 red
)
"""Fixed colormap anchors (RGB in [0, 1]) at equally spaced scalars 0, 0.25, ..., 1; linear in
between. Blue = 0 (inactive), red = 1 (maximal); no legend needed."""

ARROW_COLOR: tuple[float, float, float] = (0.0, 0.6, 0.0)
"""Colour of the force arrows (green, not in :data:`PALETTE`)."""

MODEL_COLOR: tuple[float, float, float, float] = (0.80, 0.78, 0.74, 1.0)
"""Default colour (RGBA) of the model's visuals: a light bone grey, lit (Phong)."""

BACKGROUND: tuple[float, float, float] = (1.0, 1.0, 1.0)
"""Background colour (white; Meshcat's grid and axes are hidden)."""

_UP_Y = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)  # rotation +90 deg about x: model +y -> Meshcat +z


# --------------------------------------------------------------------------- values
@dataclass(frozen=True)
class Polyline:
    """A muscle path in one frame: ``points`` (n >= 2, 3) [m] in the model's world frame,
    ``value`` in [0, 1] (e.g. F / F_max) mapped through :func:`colormap`."""

    points: NDArray[np.float64]
    value: float
    name: str = ""

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
            raise InputError(
                f"polyline '{self.name}' points must have shape (n >= 2, 3), got {pts.shape}"
            )
        if not np.all(np.isfinite(pts)):
            raise InputError(f"polyline '{self.name}' points contain NaN or infinite values")
        if not math.isnan(float(self.value)):  # NaN: no estimate (drawn NO_VALUE_COLOR)
            _check_unit(f"polyline '{self.name}' value", self.value)
        object.__setattr__(self, "points", pts)


@dataclass(frozen=True)
class Arrow:
    """An arrow from ``origin`` [m] along ``vector`` [m] (scale a force before, e.g. 1 mm/N)."""

    origin: NDArray[np.float64]
    vector: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name in ("origin", "vector"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise InputError(f"arrow {name} must be 3 finite numbers [m], got {v.tolist()}")
            object.__setattr__(self, name, v)


def _check_unit(name: str, value: float) -> None:
    if not (isinstance(value, (int, float, np.floating)) and 0.0 <= float(value) <= 1.0):
        raise InputError(f"{name} = {value!r} must be in [0, 1]")


NO_VALUE_COLOR: tuple[float, float, float] = (0.62, 0.62, 0.62)
"""Colour of a muscle without an estimate (NaN force: a flagged sample), not in
:data:`PALETTE` (it was drawn as a relaxed muscle, blue)."""


def colormap(value: float) -> tuple[float, float, float]:
    """RGB in [0, 1] of a scalar in [0, 1], piecewise linear through :data:`PALETTE`; NaN
    (no value) is :data:`NO_VALUE_COLOR`."""
    if isinstance(value, (int, float, np.floating)) and math.isnan(float(value)):
        return NO_VALUE_COLOR
    _check_unit("colormap value", value)
    x = float(value) * (len(PALETTE) - 1)
    i = min(int(math.floor(x)), len(PALETTE) - 2)
    t = x - i
    a, b = PALETTE[i], PALETTE[i + 1]
    return (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2]))


def hex_color(rgb: Sequence[float]) -> int:
    """``0xRRGGBB`` of an RGB triple in [0, 1]."""
    r, g, b = (int(round(255 * min(1.0, max(0.0, float(c))))) for c in rgb)
    return (r << 16) | (g << 8) | b


# --------------------------------------------------------------------------- static window
@dataclass
class _Node:
    obj: bytes | None = None
    transform: bytes | None = None
    properties: list[bytes] = field(default_factory=list)
    children: dict[str, _Node] = field(default_factory=dict)

    def find(self, path: Sequence[str]) -> _Node:
        node = self
        for key in path:
            node = node.children.setdefault(key, _Node())
        return node

    def walk(self) -> list[_Node]:
        out = [self]
        for child in self.children.values():
            out.extend(child.walk())
        return out


_VIEWER_JS: str | None = None


def _viewer_js() -> str:
    global _VIEWER_JS
    if _VIEWER_JS is None:
        meshcat = require("meshcat", "viz", "the Meshcat view")
        path = Path(str(meshcat.__file__)).parent / "viewer" / "dist" / "main.min.js"
        if not path.is_file():
            raise DependencyError(
                f"the Meshcat viewer script {path} is missing: "
                "pip install --force-reinstall meshcat"
            )
        _VIEWER_JS = path.read_text(encoding="utf-8")
    return _VIEWER_JS


_HTML = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>MeshCat</title>
<style>body {{margin: 0;}} #meshcat-pane {{width: 100vw; height: 100vh; overflow: hidden;}}
{extra_css}</style></head>
<body>
<div id="meshcat-pane"></div>
<script>{viewer_js}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var limbCommands = {commands};
function limbDecode(s) {{
  var b = atob(s), u = new Uint8Array(b.length);
  for (var i = 0; i < b.length; i++) u[i] = b.charCodeAt(i);
  return u;
}}
for (var i = 0; i < limbCommands.length; i++) {{
  viewer.handle_command_bytearray(limbDecode(limbCommands[i]));
}}
document.title = "MeshCat (ready)";
</script>
</body>
</html>
"""


class StaticWindow:
    """In-process stand-in for ``meshcat.visualizer.ViewerWindow``: records the scene, no server.

    Use through :func:`static_visualizer`; :meth:`get_scene` (what ``Visualizer.static_html()``
    calls) returns a standalone HTML page.
    """

    zmq_url: str | None = None
    web_url: str | None = None
    server_proc: None = None

    def __init__(self, show_controls: bool = True) -> None:
        self.tree = _Node()
        self.animation: bytes | None = None
        self.show_controls = show_controls

    def send(self, command: Any) -> None:
        data = command.lower()
        kind = str(data["type"])
        path = [p for p in str(data["path"]).split("/") if p]
        packed = packb(data)
        if kind == "set_animation":
            self.animation = packed
        elif kind == "delete":
            if path:
                self.tree.find(path[:-1]).children.pop(path[-1], None)
            else:
                self.tree = _Node()
        else:
            node = self.tree.find(path)
            if kind == "set_object":
                node.obj = packed
                node.properties = []
            elif kind == "set_transform":
                node.transform = packed
            elif kind == "set_property":
                node.properties.append(packed)
            else:
                raise InputError(
                    f"unknown Meshcat command '{kind}'; valid commands are: set_object, "
                    "set_transform, set_property, set_animation, delete"
                )

    def commands(self) -> list[bytes]:
        """The msgpack commands that rebuild the scene, animation last."""
        out: list[bytes] = []
        for node in self.tree.walk():
            if node.obj is not None:
                out.append(node.obj)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
        if self.animation is not None:
            out.append(self.animation)
        return out

    def get_scene(self) -> str:
        encoded = [base64.b64encode(c).decode("ascii") for c in self.commands()]
        return _HTML.format(
            viewer_js=_viewer_js(),
            commands=json.dumps(encoded),
            extra_css="" if self.show_controls else ".dg.main {display: none !important;}",
        )

    def _no_server(self, *_: object) -> Any:
        raise InputError(
            "a static Meshcat scene has no server: use meshcat.Visualizer() for a live view"
        )

    open = wait = get_image = _no_server

    def close(self) -> None:
        """Nothing to close (no server)."""


@contextlib.contextmanager
def live_visualizer(zmq_url: str | None = None) -> Iterator[Any]:
    """A live ``meshcat.Visualizer`` whose server is stopped on exit.

    Without ``zmq_url`` Meshcat starts a ``meshcat-server`` subprocess (its URL is printed);
    on leaving the ``with`` block the client socket is closed and that subprocess is killed and
    reaped (meshcat 0.3's ``Visualizer.close()`` cannot do it). With ``zmq_url`` an existing
    server is used and left running.
    """
    meshcat = require("meshcat", "viz", "the live Meshcat view")
    vis = meshcat.Visualizer(zmq_url=zmq_url)
    try:
        yield vis
    finally:
        sock = getattr(vis.window, "zmq_socket", None)
        if sock is not None:
            sock.close(linger=0)
        proc = getattr(vis.window, "server_proc", None)
        if proc is not None:
            proc.kill()
            proc.wait(timeout=10)
            for stream in (proc.stdout, proc.stderr):
                if stream is not None:
                    stream.close()


def static_visualizer(show_controls: bool = True) -> Any:
    """A ``meshcat.Visualizer`` recording into a :class:`StaticWindow` (no server process)."""
    meshcat = require("meshcat", "viz", "the Meshcat view")
    return meshcat.Visualizer(window=StaticWindow(show_controls=show_controls))


def packb(data: Any, single: bool = False) -> bytes:
    """MessagePack bytes of a lowered Meshcat command, as Meshcat's own ``umsgpack.packb``
    writes them (its numpy arrays are ``umsgpack.Ext`` typed arrays); ``single`` writes every
    float as ``float 32``. Packed by the C ``msgpack`` where it is installed (``limb[viz]``
    brings it; the demo's page of 200 frames, 370 commands: 0.03 s against umsgpack's 0.9
    s), else by ``umsgpack``."""
    umsgpack = require("umsgpack", "viz", "the Meshcat view")
    opts = {"force_float_precision": "single"} if single else {}
    try:
        msgpack = require("msgpack", "viz", "the quick Meshcat page")
    except DependencyError:
        return bytes(umsgpack.packb(data, **opts))

    def ext(obj: Any) -> Any:
        if isinstance(obj, umsgpack.Ext):
            return msgpack.ExtType(obj.type, obj.data)
        raise InputError(f"cannot pack a {type(obj).__name__!r} into a Meshcat command (numbers, "
                         "strings, bytes, lists, dicts and meshcat's typed arrays pack)")

    return bytes(msgpack.packb(data, default=ext, use_bin_type=True, use_single_float=single))


# --------------------------------------------------------------------------- geometry helpers
def _quat_y_to(direction: NDArray[np.float64] | Sequence[float]) -> list[float]:
    """Quaternion [x, y, z, w] rotating +y onto the unit vector ``direction``:
    ``q = [y x d, 1 + y . d] / |.|`` with ``y x d = (d_z, 0, -d_x)`` (floats, not numpy: a
    page of 200 frames calls it ~18,000 times)."""
    dx, dy, dz = (float(v) for v in direction)
    if dy < -1.0 + 1e-12:
        return [1.0, 0.0, 0.0, 0.0]  # 180 deg about x
    w = 1.0 + dy
    n = math.sqrt(dz * dz + dx * dx + w * w)
    return [dz / n, 0.0, -dx / n, w / n]


def _quat_from_rotation(r: NDArray[np.float64]) -> list[float]:
    """Quaternion [x, y, z, w] of a rotation matrix (Shepperd's method)."""
    m = r
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    return [float(v) for v in q]


@dataclass(frozen=True)
class SegmentPose:
    position: list[float]
    quaternion: list[float]
    scale: list[float]
    visible: bool = True

    def matrix(self) -> NDArray[np.float64]:
        x, y, z, w = self.quaternion
        r = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        t = np.eye(4)
        t[:3, :3] = r * np.asarray(self.scale)[None, :]
        t[:3, 3] = self.position
        return t


_HIDDEN = SegmentPose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [1.0, 1.0, 1.0], visible=False)


def segment_pose(a: NDArray[np.float64], b: NDArray[np.float64]) -> SegmentPose:
    """The pose of the unit cylinder (along +y) drawn from ``a`` to ``b`` [m]: centred at
    their midpoint, +y turned onto ``b - a``, scaled by ``|b - a|`` along y; hidden when the
    points coincide (below 1 nm)."""
    ax, ay, az = a.tolist()
    bx, by, bz = b.tolist()
    dx, dy, dz = bx - ax, by - ay, bz - az
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if length < 1e-9:
        return _HIDDEN
    return SegmentPose([(ax + bx) / 2, (ay + by) / 2, (az + bz) / 2],
                       _quat_y_to((dx / length, dy / length, dz / length)), [1.0, length, 1.0])


def _arrow_poses(arrow: Arrow | None) -> tuple[SegmentPose, SegmentPose]:
    if arrow is None:
        return _HIDDEN, _HIDDEN
    length = float(np.linalg.norm(arrow.vector))
    if length < 1e-9:
        return _HIDDEN, _HIDDEN
    u = arrow.vector / length
    head = min(max(0.2 * length, 0.02), 0.08, length)
    shaft = length - head
    q = _quat_y_to(u)
    shaft_pose = (
        SegmentPose((arrow.origin + u * shaft / 2).tolist(), q, [1.0, shaft, 1.0])
        if shaft > 1e-9
        else _HIDDEN
    )
    head_pose = SegmentPose((arrow.origin + u * (shaft + head / 2)).tolist(), q, [1.0, head, 1.0])
    return shaft_pose, head_pose


def _geometry_corners(visual_model: Any, vdata: Any, gid: int) -> list[NDArray[np.float64]]:
    """World corners [m] of geometry ``gid``'s local bounding box (its origin if unknown).

    Coal's ``aabb_local`` of a mesh loaded by Pinocchio already includes the mesh scale.
    """
    m = vdata.oMg[gid]
    rot, trans = np.asarray(m.rotation), np.asarray(m.translation)
    try:
        geom = visual_model.geometryObjects[gid].geometry
        geom.computeLocalAABB()
        lo = np.asarray(geom.aabb_local.min_, dtype=np.float64)
        hi = np.asarray(geom.aabb_local.max_, dtype=np.float64)
    except (AttributeError, RuntimeError, TypeError):
        return [trans.copy()]
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) or np.any(hi - lo > 1e3):
        return [trans.copy()]  # unbounded shapes (planes, half-spaces)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    return list(corners @ rot.T + trans)


def _safe(name: str) -> str:
    return "".join(c if (c.isalnum() or c in "-_") else "_" for c in name) or "unnamed"


# --------------------------------------------------------------------------- scene
def _as_frames(
    model: Any,
    configurations: Sequence[ArrayLike] | NDArray[np.float64],
    polylines: Sequence[Sequence[Polyline]] | None,
    arrows: Sequence[Arrow | None] | None,
) -> tuple[list[NDArray[np.float64]], list[Sequence[Polyline]], list[Arrow | None]]:
    qs = [np.asarray(q, dtype=np.float64) for q in configurations]
    if not qs:
        raise InputError("configurations is empty; give at least one configuration q")
    for i, q in enumerate(qs):
        if q.shape != (model.nq,):
            raise InputError(
                f"configurations[{i}] has shape {q.shape}; the model needs ({model.nq},)"
            )
        if not np.all(np.isfinite(q)):
            raise InputError(f"configurations[{i}] contains NaN or infinite values")
    n = len(qs)
    lines: list[Sequence[Polyline]] = (
        [() for _ in range(n)] if polylines is None else list(polylines)
    )
    if len(lines) != n:
        raise InputError(f"polylines has {len(lines)} frames; configurations has {n}")
    counts = {len(f) for f in lines}
    if len(counts) > 1:
        raise InputError(
            f"every frame must have the same number of polylines, got {sorted(counts)}"
        )
    arr: list[Arrow | None] = [None] * n if arrows is None else list(arrows)
    if len(arr) != n:
        raise InputError(f"arrows has {len(arr)} frames; configurations has {n}")
    return qs, lines, arr


def build_scene(
    vis: Any,
    model: Any,
    visual_model: Any,
    configurations: Sequence[ArrayLike] | NDArray[np.float64],
    polylines: Sequence[Sequence[Polyline]] | None = None,
    arrows: Sequence[Arrow | None] | None = None,
    *,
    fps: float = 30.0,
    play: bool = True,
    repetitions: int = 1,
    up: Literal["z", "y"] = "y",
    tube_radius: float = 0.004,
    arrow_radius: float = 0.006,
    camera_direction: Sequence[float] = (0.6, -1.0, 0.3),
    camera_distance: float | None = None,
    model_color: Sequence[float] | None = MODEL_COLOR,
) -> None:
    """Build the scene into ``vis`` (a ``meshcat.Visualizer``, live or :func:`static_visualizer`).

    ``configurations``: n frames of q (nq,); ``polylines``: n lists of :class:`Polyline`, the
    i-th entry of every frame being the same muscle; ``arrows``: n entries, an :class:`Arrow` or
    ``None``. Frame 0 is the static state; with n > 1 an animation at ``fps`` [1/s] is added
    (``play``: start on load, ``repetitions`` loops). ``tube_radius``, ``arrow_radius`` [m].
    ``camera_direction`` (Meshcat z-up frame, from the target to the camera) and
    ``camera_distance`` [m] (default: fits the first frame's bounding sphere).
    ``model_color`` (RGBA in [0, 1]) overrides the visual model's colours so that they cannot be
    mistaken for the muscle palette; ``None`` keeps the model's own.
    """
    mg = require("meshcat.geometry", "viz", "the Meshcat view")
    Animation = require("meshcat.animation", "viz", "the Meshcat view").Animation
    import pinocchio as pin
    from pinocchio.visualize import MeshcatVisualizer

    qs, lines, arrs = _as_frames(model, configurations, polylines, arrows)
    if not fps > 0:
        raise InputError(f"fps = {fps!r} must be > 0")
    if up not in ("z", "y"):
        raise InputError(f"up = {up!r} must be 'z' or 'y'")
    n = len(qs)
    n_lines = len(lines[0])

    data = model.createData()
    vdata = visual_model.createData()

    # ---- per-frame poses, in the model's world frame
    geom_names = [g.name for g in visual_model.geometryObjects]
    geom_poses: list[list[SegmentPose]] = []
    for q in qs:
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, visual_model, vdata)
        frame: list[SegmentPose] = []
        for gid, g in enumerate(visual_model.geometryObjects):
            m = vdata.oMg[gid]
            frame.append(
                SegmentPose(
                    [float(v) for v in m.translation],
                    _quat_from_rotation(np.asarray(m.rotation)),
                    [float(v) for v in np.asarray(g.meshScale).ravel()],
                )
            )
        geom_poses.append(frame)
    n_seg = [max(f[i].points.shape[0] for f in lines) - 1 for i in range(n_lines)]
    line_names = [_safe(f"{i:03d}_{lines[0][i].name}") for i in range(n_lines)]
    seg_poses = [
        [
            [
                segment_pose(f[i].points[j], f[i].points[j + 1])
                if j + 1 < f[i].points.shape[0]
                else _HIDDEN
                for j in range(n_seg[i])
            ]
            for i in range(n_lines)
        ]
        for f in lines
    ]
    arrow_poses = [_arrow_poses(a) for a in arrs]

    # ---- root transform: up axis, then centre the first frame at the origin
    pin.forwardKinematics(model, data, qs[0])
    pin.updateGeometryPlacements(model, data, visual_model, vdata)
    pts = [c for gid in range(len(geom_names)) for c in _geometry_corners(visual_model, vdata, gid)]
    pts += [pt for pl in lines[0] for pt in pl.points]
    if arrs[0] is not None:
        pts += [arrs[0].origin, arrs[0].origin + arrs[0].vector]
    up_t = _UP_Y if up == "y" else np.eye(4)
    cloud = np.array(pts) if pts else np.zeros((1, 3))
    cloud_up = cloud @ up_t[:3, :3].T
    lo, hi = cloud_up.min(axis=0), cloud_up.max(axis=0)
    centre = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.1)
    root_t = np.eye(4)
    root_t[:3, 3] = -centre
    root_t = root_t @ up_t

    vis["/Background"].set_property("top_color", list(BACKGROUND))
    vis["/Background"].set_property("bottom_color", list(BACKGROUND))
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    direction = np.asarray(camera_direction, dtype=np.float64)
    if direction.shape != (3,) or not np.linalg.norm(direction) > 0:
        raise InputError(f"camera_direction = {list(camera_direction)} must be a non-zero 3-vector")
    fov = math.radians(75.0)  # Meshcat's default camera
    dist = camera_distance if camera_distance is not None else 1.05 * radius / math.sin(fov / 2)
    cam = direction / np.linalg.norm(direction) * dist
    # The camera lives in Meshcat's y-up "rotated" frame: (x, y, z) -> (x, z, -y).
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [float(cam[0]), float(cam[2]), float(-cam[1])]
    )

    world = vis["limb_scene"]
    world.set_transform(root_t)

    # ---- model geometry (Pinocchio's loader: meshes and primitive shapes)
    viz = MeshcatVisualizer(model, None, visual_model)
    viz.initViewer(viewer=world)
    if model_color is not None and len(model_color) != 4:
        raise InputError(f"model_color = {list(model_color)} must be RGBA (4 numbers in [0, 1])")
    viz.loadViewerModel(
        rootNodeName="model",
        visual_color=None if model_color is None else [float(c) for c in model_color],
    )
    geom_paths = [f"model/visuals/{name}" for name in geom_names]

    # ---- muscles and arrow
    seg_paths: list[list[str]] = []
    for i in range(n_lines):
        color = hex_color(colormap(lines[0][i].value))
        paths = []
        for j in range(n_seg[i]):
            p = f"muscles/{line_names[i]}/s{j:02d}"
            world[p].set_object(
                mg.Mesh(mg.Cylinder(1.0, tube_radius), mg.MeshBasicMaterial(color=color))
            )
            paths.append(p)
        seg_paths.append(paths)
    arrow_color = hex_color(ARROW_COLOR)
    world["arrow/shaft"].set_object(
        mg.Mesh(mg.Cylinder(1.0, arrow_radius), mg.MeshBasicMaterial(color=arrow_color))
    )
    world["arrow/head"].set_object(
        mg.Mesh(
            mg.Cylinder(1.0, radiusTop=0.0, radiusBottom=2.5 * arrow_radius),
            mg.MeshBasicMaterial(color=arrow_color),
        )
    )

    def place(path: str, pose: SegmentPose) -> None:
        node = world[path]
        node.set_transform(pose.matrix())
        node.set_property("visible", pose.visible)

    # ---- frame 0 (the static state)
    for gid, path in enumerate(geom_paths):
        world[path].set_transform(geom_poses[0][gid].matrix())
    for i in range(n_lines):
        for j, path in enumerate(seg_paths[i]):
            place(path, seg_poses[0][i][j])
    place("arrow/shaft", arrow_poses[0][0])
    place("arrow/head", arrow_poses[0][1])

    if n == 1:
        return

    # ---- animation over frames (keys at frame indices; clip fps converts to seconds)
    anim = Animation(default_framerate=fps)

    def key(path: str, k: int, pose: SegmentPose, with_visible: bool = True) -> None:
        fv = anim.at_frame(world, k)[path]
        fv.set_property("position", "vector3", pose.position)
        fv.set_property("quaternion", "quaternion", pose.quaternion)
        fv.set_property("scale", "vector3", pose.scale)
        if with_visible:
            fv.set_property("visible", "boolean", pose.visible)

    for k in range(n):
        for gid, path in enumerate(geom_paths):
            key(path, k, geom_poses[k][gid], with_visible=False)
        for i in range(n_lines):
            rgb = list(colormap(lines[k][i].value))
            for j, path in enumerate(seg_paths[i]):
                key(path, k, seg_poses[k][i][j])
                anim.at_frame(world, k)[path]["<object>"].set_property(
                    "material.color", "color", rgb
                )
        key("arrow/shaft", k, arrow_poses[k][0])
        key("arrow/head", k, arrow_poses[k][1])
    vis.set_animation(anim, play=play, repetitions=repetitions)


def scene_html(
    model: Any,
    visual_model: Any,
    configurations: Sequence[ArrayLike] | NDArray[np.float64],
    polylines: Sequence[Sequence[Polyline]] | None = None,
    arrows: Sequence[Arrow | None] | None = None,
    *,
    show_controls: bool = True,
    **options: Any,
) -> str:
    """The standalone HTML page of :func:`build_scene` (options passed through)."""
    vis = static_visualizer(show_controls=show_controls)
    build_scene(vis, model, visual_model, configurations, polylines, arrows, **options)
    html: str = vis.static_html()
    return html


def write_scene_html(
    path: str | os.PathLike[str],
    model: Any,
    visual_model: Any,
    configurations: Sequence[ArrayLike] | NDArray[np.float64],
    polylines: Sequence[Sequence[Polyline]] | None = None,
    arrows: Sequence[Arrow | None] | None = None,
    *,
    show_controls: bool = True,
    **options: Any,
) -> Path:
    """Write :func:`scene_html` to ``path`` atomically; returns the path."""
    html = scene_html(
        model, visual_model, configurations, polylines, arrows,
        show_controls=show_controls, **options,
    )
    out = Path(path)
    atomic_write(out, html)
    return out


# --------------------------------------------------------------------------- test subject
def example_human_urdf() -> tuple[Path, Path]:
    """``(urdf, package_dir)`` of example-robot-data's human model (BSD-2-Clause).

    Found under ``<prefix>/share/example-robot-data`` of the cmeel prefix that ships
    Pinocchio (``cmeel.prefix`` next to the site-packages on ``sys.path``). Load with
    ``pin.buildModelsFromUrdf(str(urdf), package_dirs=[str(package_dir)])``. It is the
    mesh-based subject of the generic scene's tests: example-robot-data (414 MB) comes with
    ``limb[test]``, not with ``limb[viz]``.
    """
    rel = Path("example-robot-data") / "robots" / "human_description" / "robots" / "human.urdf"
    candidates: list[Path] = []
    for entry in sys.path:
        p = Path(entry)
        if "cmeel.prefix" in p.parts:
            idx = p.parts.index("cmeel.prefix")
            candidates.append(Path(*p.parts[: idx + 1]) / "share")
        candidates.append(p / "cmeel.prefix" / "share")
    candidates.append(Path(sys.prefix) / "share")
    for share in candidates:
        if (share / rel).is_file():
            return share / rel, share
    raise DependencyError(
        "the example human model needs example-robot-data (its human.urdf is under no "
        f"cmeel.prefix/share on sys.path): {install_hint('test')}"
    )
