"""Meshcat scene of the limb through a motion: bones, four-bar links, muscles, foot force.

What is drawn (per frame, in the limb's world frame = the pelvis frame, y up)
    * Bones: the URDF's visual shapes (boxes, cylinders, spheres of ``urdf/limb_right.urdf``),
      loaded as Pinocchio's visual ``GeometryModel``
      (``pin.buildGeomFromUrdf(model, urdf, pin.GeometryType.VISUAL)``), placed by forward
      kinematics of ``q_full = LimbModel.full_q(q)`` and drawn in :data:`~limb.viz.scene.
      MODEL_COLOR` (light bone grey, lit).
    * The crossed four-bar: the ACL link ``A -> C`` and the PCL link ``B -> D`` as tubes of
      colour :data:`ACL_COLOR` / :data:`PCL_COLOR`. ``A``, ``B`` are fixed in the femur,
      ``C(theta)``, ``D(theta)`` come from the four-bar pose (femur frame, x-y plane, z = 0);
      in the world ``X_w = M_femur * (X_x, X_y, 0)``. The links lie inside the bone shapes, so
      they are drawn without depth test, on top of everything (a see-through view of the
      knee).
    * Muscles: each muscle's active path points (:meth:`limb.paths.MusclePaths.world_paths`,
      straight segments between path points, no wrapping surfaces) as a tube coloured by
      :func:`~limb.viz.scene.colormap` of its activation ``a = F / F_max`` (blue = 0, cyan,
      yellow, orange, red = 1). Values are clipped into [0, 1]; a non-finite activation (a
      flagged estimator sample) is drawn as 0. Without activations every muscle is drawn at 0.
    * Foot force: an arrow of ``force_scale * F`` [m] (default 1 mm/N) whose head touches the
      point of application (the force pushes the foot there); without a point, the mid-sole
      point :data:`FOOT_POINT` of ``calcn_r``. A zero or non-finite force hides the arrow.

Frames and size
    At most ``max_frames`` frames are kept (every ``s``-th input row, ``s = ceil(N /
    max_frames)``), played at ``fps / s`` so that the animation runs in real time (three.js
    interpolates between key frames). The page holds Meshcat's viewer script (~1 MB) plus, per
    frame, the keys of every bone, muscle segment, link and arrow part that changes (tracks
    that stay constant are dropped; the animation's floats are stored as float32). A 30 s
    squat at 100 Hz (188 frames) gives a 4.3 MB page (``benchmarks/limb_view.py``).

Live view
    :func:`show_live` builds the same scene on a running Meshcat server
    (:func:`limb.viz.scene.live_visualizer`): the server keeps the animation and plays it in
    every browser that connects.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.errors import InputError, LimbError
from limb.io.atomic import atomic_write
from limb.model import LimbModel
from limb.optional import require
from limb.viz.scene import (
    ARROW_COLOR,
    NO_VALUE_COLOR,
    PALETTE,
    Arrow,
    Polyline,
    SegmentPose,
    StaticWindow,
    build_scene,
    hex_color,
    packb,
    segment_pose,
)

__all__ = [
    "ACL_COLOR",
    "DEFAULT_CAMERA",
    "FOOT_POINT",
    "PCL_COLOR",
    "LimbFrames",
    "build_limb_scene",
    "knee_sweep",
    "legend_html",
    "limb_animation_html",
    "limb_frames",
    "show_live",
    "visual_model",
    "wait_for_browser",
    "write_limb_html",
]

FloatArray = NDArray[np.float64]

ACL_COLOR: tuple[float, float, float] = (0.85, 0.0, 0.85)
"""Colour of the ACL link A -> C (magenta: neither bone, palette nor arrow colour)."""

PCL_COLOR: tuple[float, float, float] = (0.45, 0.0, 0.65)
"""Colour of the PCL link B -> D (purple)."""

FOOT_POINT: tuple[float, float, float] = (0.09, -0.015, 0.0)
"""Default point of application of the foot force in the ``calcn_r`` frame [m]: the centre of
the sole of the URDF's foot box."""

DEFAULT_CAMERA: tuple[float, float, float] = (0.3, -1.0, 0.12)
"""Default camera direction (Meshcat z-up frame, target to camera): from the right leg's
lateral side, a little anterior and above, so that the sagittal-plane four-bar faces it."""

MAX_FRAMES = 200

CAMERA_FIT = 1.55
"""Default camera distance / radius of the sphere around the scene centre that holds every
frame (Meshcat's camera has a 75 deg vertical field of view, ``1 / sin(37.5 deg) = 1.64``: a
still limb's height fills ~90 % of the picture)."""


@dataclass(frozen=True)
class LimbFrames:
    """What the scene draws, frame by frame (after subsampling).

    ``rows`` (k,) the input rows kept; ``q`` (k, n) [rad] independent coordinates; ``q_full``
    (k, nq) Pinocchio configurations; ``muscles`` k lists of m :class:`Polyline` (muscle order
    of ``model.muscles``); ``links`` (k, 2, 2, 3) [m] world end points of the ACL (``A, C``)
    and PCL (``B, D``) links; ``arrows`` k entries (:class:`Arrow` or ``None``); ``fps`` [1/s]
    the playback rate of the kept frames.
    """

    rows: NDArray[np.int64]
    q: FloatArray
    q_full: FloatArray
    muscles: list[list[Polyline]]
    links: FloatArray
    arrows: list[Arrow | None]
    fps: float


def visual_model(model: LimbModel) -> Any:
    """Pinocchio visual ``GeometryModel`` of ``model``'s URDF (meshes resolved next to it)."""
    import pinocchio as pin

    folder = str(model.urdf_path.parent)
    try:
        return pin.buildGeomFromUrdf(
            model.pin_model, str(model.urdf_path), pin.GeometryType.VISUAL,
            package_dirs=[folder],
        )
    except (RuntimeError, ValueError) as exc:  # pragma: no cover - URDF read once already
        from limb.errors import ModelFileError

        raise ModelFileError(f"{model.urdf_path}: cannot load its visuals: {exc}") from None


def knee_sweep(model: LimbModel, duration: float = 3.0, fps: float = 30.0,
               knee_max: float = math.radians(90.0)) -> FloatArray:
    """A knee flexion-extension sweep (N, n) [rad]: every coordinate at its neutral value, the
    knee ``knee_max (1 - cos(2 pi t / T)) / 2`` for ``t`` in [0, T], ``T = duration`` [s],
    sampled at ``fps`` [1/s]."""
    if not (duration > 0 and fps > 0):
        raise InputError(f"duration = {duration!r} [s] and fps = {fps!r} [1/s] must be > 0")
    lo, hi = model.ranges[model.knee_index]
    if not lo <= knee_max <= hi:
        raise InputError(f"knee_max = {knee_max!r} rad must be in [{lo:.6g}, {hi:.6g}]")
    t = np.arange(int(round(duration * fps)) + 1) / fps
    Q = np.tile(model.neutral(), (t.size, 1))
    Q[:, model.knee_index] = knee_max * (1.0 - np.cos(2.0 * math.pi * t / duration)) / 2.0
    return Q


def _rows(name: str, x: ArrayLike | None, N: int, width: int) -> FloatArray | None:
    if x is None:
        return None
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (N, width):
        raise InputError(f"{name} must have shape ({N}, {width}), got {a.shape}")
    return a


def limb_frames(
    model: LimbModel,
    Q: ArrayLike,
    activations: ArrayLike | None = None,
    force: ArrayLike | None = None,
    point: ArrayLike | None = None,
    *,
    fps: float = 30.0,
    max_frames: int = MAX_FRAMES,
    force_scale: float = 1e-3,
    color_max: float = 1.0,
    paths: Any | None = None,
) -> LimbFrames:
    """The drawing data of a motion: ``Q`` (N, n) [rad] in ``model.coordinates`` order,
    ``activations`` (N, m) F/F_max in ``model.muscles`` order (or ``None``), ``force`` (N, 3)
    [N] and ``point`` (N, 3) [m] the foot load in the world frame (or ``None``), ``fps`` [1/s]
    the input sampling rate; ``force_scale`` [m/N] the arrow length per newton;
    ``color_max`` the activation drawn red (the colour value is ``clip(a / color_max, 0, 1)``,
    e.g. 0.5 to spread low activations over the palette); ``paths`` a
    :class:`limb.paths.MusclePaths` of ``model`` (built if ``None``). Every kept row is checked
    against the coordinate ranges."""
    from limb.paths import MusclePaths

    Qa = np.asarray(Q, dtype=np.float64)
    if Qa.ndim == 1:
        Qa = Qa.reshape(1, -1)
    if Qa.ndim != 2 or Qa.shape[1] != model.n or Qa.shape[0] < 1:
        raise InputError(f"Q must have shape (N >= 1, {model.n}) for coordinates "
                         f"{', '.join(model.coordinates)}; got shape {Qa.shape}")
    N = Qa.shape[0]
    mp = paths if paths is not None else MusclePaths(model)
    m = len(mp.names)
    act = _rows("activations", activations, N, m)
    F = _rows("force", force, N, 3)
    P = _rows("point", point, N, 3)
    if not (isinstance(max_frames, int) and max_frames >= 1):
        raise InputError(f"max_frames = {max_frames!r} must be an integer >= 1")
    if not fps > 0:
        raise InputError(f"fps = {fps!r} must be > 0 [1/s]")
    if not (force_scale > 0 and math.isfinite(force_scale)):
        raise InputError(f"force_scale = {force_scale!r} must be > 0 [m/N]")
    if not (0 < color_max <= 1):
        raise InputError(f"color_max = {color_max!r} must be in (0, 1]")
    stride = max(1, math.ceil(N / max_frames))
    rows = np.arange(0, N, stride, dtype=np.int64)
    fb = model.fourbar
    A = np.array([fb.A[0], fb.A[1], 0.0])
    B = np.array([fb.B[0], fb.B[1], 0.0])
    foot = np.asarray(FOOT_POINT)
    names = list(mp.names)
    qf_rows, muscles, links, arrows = [], [], [], []
    for i in rows:
        try:
            cfg = model.configuration(Qa[i])
        except LimbError as exc:
            raise InputError(f"Q row {i}: {exc}") from None
        qf_rows.append(cfg.q_full)
        world = mp.world_paths(cfg)
        # a NaN activation (a flagged sample: no estimate) stays NaN, drawn grey
        vals = np.zeros(m) if act is None else np.nan_to_num(act[i], nan=np.nan, posinf=1.0,
                                                               neginf=0.0)
        vals = np.clip(vals / color_max, 0.0, 1.0)
        muscles.append([Polyline(world[k], float(vals[k]), names[k]) for k in range(m)])
        Mf = cfg.body_placement("femur_r")
        C = np.array([cfg.knee.C[0], cfg.knee.C[1], 0.0])
        D = np.array([cfg.knee.D[0], cfg.knee.D[1], 0.0])
        links.append([[Mf.act(A), Mf.act(C)], [Mf.act(B), Mf.act(D)]])
        arrow: Arrow | None = None
        if F is not None and np.all(np.isfinite(F[i])) and np.linalg.norm(F[i]) > 0:
            at = (P[i] if P is not None and np.all(np.isfinite(P[i]))
                  else cfg.body_placement("calcn_r").act(foot))
            vec = force_scale * F[i]
            arrow = Arrow(at - vec, vec)
        arrows.append(arrow)
    return LimbFrames(rows, Qa[rows], np.array(qf_rows), muscles, np.array(links), arrows,
                      fps / stride)


def _frame_points(frames: LimbFrames, k: int) -> FloatArray:
    pts = [p for pl in frames.muscles[k] for p in pl.points] + list(frames.links[k].reshape(-1, 3))
    a = frames.arrows[k]
    if a is not None:
        pts += [a.origin, a.origin + a.vector]
    return np.array(pts)


def _camera_distance(frames: LimbFrames) -> float:
    """``CAMERA_FIT * R`` [m], ``R`` the largest distance of any drawn point of any frame from
    the centre of the first frame's bounding box (the scene's centre, the camera target): the
    whole motion stays in the picture."""
    p0 = _frame_points(frames, 0)
    centre = (p0.min(axis=0) + p0.max(axis=0)) / 2
    radius = max(
        float(np.linalg.norm(_frame_points(frames, k) - centre, axis=1).max())
        for k in range(len(frames.rows))
    )
    return CAMERA_FIT * max(radius, 0.1)


class _SinglePrecisionWindow(StaticWindow):
    """A :class:`~limb.viz.scene.StaticWindow` that stores the animation's floats as float32
    (msgpack ``float 32``): three.js keeps positions, quaternions, scales and colours in
    float32 anyway, so the picture is the same and the page ~25 % smaller."""

    def send(self, command: Any) -> None:
        data = command.lower()
        if data.get("type") == "set_animation":
            self.animation = packb(data, single=True)
        else:
            super().send(command)


class _AnimationCapture:
    """Stands in for the visualizer in :func:`build_scene` to keep its animation (so that the
    four-bar tracks go into the same clip before it is sent)."""

    def __init__(self, vis: Any) -> None:
        self.vis = vis
        self.animation: Any | None = None

    def __getitem__(self, path: str) -> Any:
        return self.vis[path]

    def set_animation(self, animation: Any, play: bool = True, repetitions: int = 1) -> None:
        self.animation = animation


def build_limb_scene(
    vis: Any,
    model: LimbModel,
    frames: LimbFrames,
    *,
    geometry: Any | None = None,
    play: bool = True,
    repetitions: int = 1,
    camera_direction: Sequence[float] = DEFAULT_CAMERA,
    camera_distance: float | None = None,
    tube_radius: float = 0.004,
    link_radius: float = 0.004,
    arrow_radius: float = 0.006,
) -> None:
    """Build the scene of ``frames`` into ``vis`` (live ``meshcat.Visualizer`` or
    :func:`~limb.viz.scene.static_visualizer`). ``geometry``: the visual ``GeometryModel``
    (default :func:`visual_model`). Radii [m]; camera as in :func:`limb.viz.scene.build_scene`
    (the default distance is :data:`CAMERA_FIT` times the radius that holds every frame).
    """
    mg = require("meshcat.geometry", "viz", "the Meshcat view")
    geom = geometry if geometry is not None else visual_model(model)
    if camera_distance is None:
        camera_distance = _camera_distance(frames)
    capture = _AnimationCapture(vis)
    build_scene(
        capture, model.pin_model, geom, list(frames.q_full), frames.muscles, frames.arrows,
        fps=frames.fps, play=play, repetitions=repetitions, up="y", tube_radius=tube_radius,
        arrow_radius=arrow_radius, camera_direction=camera_direction,
        camera_distance=camera_distance,
    )
    world = vis["limb_scene"]
    names = ("fourbar/acl", "fourbar/pcl")
    for path, color in zip(names, (ACL_COLOR, PCL_COLOR), strict=True):
        material = mg.MeshBasicMaterial(
            color=hex_color(color), transparent=True, opacity=1.0, depthTest=False
        )
        world[path].set_object(mg.Mesh(mg.Cylinder(1.0, link_radius), material))

    def pose(k: int, j: int) -> SegmentPose:
        a, b = frames.links[k, j]
        return segment_pose(a, b)

    for j, path in enumerate(names):
        p0 = pose(0, j)
        world[path].set_transform(p0.matrix())
        world[path].set_property("visible", p0.visible)
    anim = capture.animation
    if anim is None:
        return
    for k in range(len(frames.rows)):
        for j, path in enumerate(names):
            p = pose(k, j)
            fv = anim.at_frame(world, k)[path]
            fv.set_property("position", "vector3", p.position)
            fv.set_property("quaternion", "quaternion", p.quaternion)
            fv.set_property("scale", "vector3", p.scale)
            fv.set_property("visible", "boolean", p.visible)
    _drop_constant_tracks(anim)
    vis.set_animation(anim, play=play, repetitions=repetitions)


def _drop_constant_tracks(anim: Any) -> int:
    """Remove the tracks whose value never changes (and clips left empty); returns how many.

    Every drawn node's frame-0 state (transform, visibility, colour) is set before the clip
    starts, so a constant track only repeats it: a bone that does not move, a muscle that
    stays visible or keeps its colour. This roughly halves the page of a knee sweep."""
    dropped = 0
    for path in list(anim.clips):
        clip = anim.clips[path]
        for name in list(clip.tracks):
            values = clip.tracks[name].values
            if all(v == values[0] for v in values[1:]):
                del clip.tracks[name]
                dropped += 1
        if not clip.tracks:
            del anim.clips[path]
    return dropped


def legend_html(color_max: float = 1.0) -> str:
    """An HTML legend (fixed, bottom left): the muscle colour scale 0 .. ``color_max`` of
    F/F_max, the ACL/PCL link colours and the foot-force arrow colour."""

    def css(rgb: Sequence[float]) -> str:
        return f"#{hex_color(rgb):06x}"

    stops = ", ".join(
        f"{css(c)} {100 * k / (len(PALETTE) - 1):g}%" for k, c in enumerate(PALETTE)
    )

    def swatch(rgb: Sequence[float], label: str) -> str:
        return (f'<span style="display:inline-block;width:18px;height:5px;margin:0 4px 2px 8px;'
                f'background:{css(rgb)}"></span>{label}')

    return (
        '<div id="limb-legend" style="position:fixed;left:10px;bottom:10px;'
        "font:13px sans-serif;color:#222;background:rgba(255,255,255,0.9);"
        'padding:6px 8px;border:1px solid #bbb;border-radius:4px">'
        "<div>muscle F/F<sub>max</sub></div>"
        '<div style="display:flex;align-items:center;margin:3px 0"><span>0</span>'
        f'<div style="width:150px;height:10px;margin:0 6px;background:linear-gradient('
        f'to right, {stops})"></div><span>{"&ge; " if color_max < 1 else ""}{color_max:g}'
        "</span></div>"
        f"<div>{swatch(ACL_COLOR, 'ACL')}{swatch(PCL_COLOR, 'PCL')}"
        f"{swatch(ARROW_COLOR, 'foot force')}{swatch(NO_VALUE_COLOR, 'no estimate')}"
        "</div></div>"
    )


def limb_animation_html(
    model: LimbModel,
    Q: ArrayLike,
    activations: ArrayLike | None = None,
    force: ArrayLike | None = None,
    point: ArrayLike | None = None,
    *,
    fps: float = 30.0,
    max_frames: int = MAX_FRAMES,
    force_scale: float = 1e-3,
    color_max: float = 1.0,
    show_controls: bool = True,
    legend: bool = True,
    paths: Any | None = None,
    **options: Any,
) -> str:
    """Standalone HTML page (Meshcat viewer, no server) of the limb through ``Q``; arguments
    as :func:`limb_frames`, ``options`` as :func:`build_limb_scene` (``play``, camera,
    radii). With one frame the page is a still picture. ``legend`` adds
    :func:`legend_html`; ``show_controls`` Meshcat's control panel (animation player)."""
    frames = limb_frames(model, Q, activations, force, point, fps=fps, max_frames=max_frames,
                         force_scale=force_scale, color_max=color_max, paths=paths)
    meshcat = require("meshcat", "viz", "the Meshcat view")
    vis = meshcat.Visualizer(window=_SinglePrecisionWindow(show_controls=show_controls))
    build_limb_scene(vis, model, frames, **options)
    html: str = vis.static_html()
    if legend:
        head, sep, tail = html.rpartition("</body>")
        html = head + legend_html(color_max) + "\n" + sep + tail
    return html


def write_limb_html(
    path: str | os.PathLike[str],
    model: LimbModel,
    Q: ArrayLike,
    activations: ArrayLike | None = None,
    force: ArrayLike | None = None,
    point: ArrayLike | None = None,
    **options: Any,
) -> Path:
    """Write :func:`limb_animation_html` to ``path`` atomically; returns the path."""
    html = limb_animation_html(model, Q, activations, force, point, **options)
    out = Path(path)
    atomic_write(out, html)
    return out


def wait_for_browser(vis: Any, timeout_s: float) -> bool:
    """Block until a browser is connected to ``vis``'s Meshcat server, at most ``timeout_s``
    [s]; ``False`` on timeout (the client socket is then unusable: leave the
    :func:`~limb.viz.scene.live_visualizer` block)."""
    zmq = require("zmq", "viz", "the live Meshcat view")
    sock = vis.window.zmq_socket
    sock.setsockopt(zmq.RCVTIMEO, max(1, int(timeout_s * 1000)))
    try:
        sock.send(b"wait")
        sock.recv()
    except zmq.Again:
        return False
    finally:
        sock.setsockopt(zmq.RCVTIMEO, -1)
    return True


def show_live(
    model: LimbModel,
    frames: LimbFrames,
    *,
    zmq_url: str | None = None,
    connect_timeout_s: float = 60.0,
    report: Callable[[str], None] = print,
    **options: Any,
) -> bool:
    """Show ``frames`` through a Meshcat server and play them once.

    Starts a server (or uses ``zmq_url``), builds the scene (:func:`build_limb_scene`, the
    animation kept on the server), reports the URL through ``report``, waits up to
    ``connect_timeout_s`` [s] for a browser (which receives the scene and plays it), waits for
    the clip's duration ``k / fps`` plus 1 s, then stops the server it started. Returns whether
    a browser connected."""
    import time

    from limb.viz.scene import live_visualizer

    if not connect_timeout_s > 0:
        raise InputError(f"connect_timeout_s = {connect_timeout_s!r} must be > 0 [s]")
    with live_visualizer(zmq_url) as vis:
        build_limb_scene(vis, model, frames, **options)
        report(f"Meshcat: open {vis.url()} (waiting up to {connect_timeout_s:g} s for a browser)")
        if not wait_for_browser(vis, connect_timeout_s):
            return False
        time.sleep(len(frames.rows) / frames.fps + 1.0)
    return True
