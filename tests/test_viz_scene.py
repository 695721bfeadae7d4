"""limb.viz.scene: Meshcat scene building and static HTML export (no browser needed)."""

from __future__ import annotations

import base64
import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
import umsgpack
from scipy.spatial.transform import Rotation

from limb.errors import InputError
from limb.viz import scene


@pytest.fixture(scope="module")
def human() -> tuple[Any, Any]:
    urdf, pkg = scene.example_human_urdf()
    model, _, visual = pin.buildModelsFromUrdf(str(urdf), package_dirs=[str(pkg)])
    return model, visual


def _child_pids() -> set[int]:
    pids: set[int] = set()
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        text = (task / "children").read_text().split()
        pids.update(int(p) for p in text)
    return pids


def _commands(html: str) -> list[dict[str, Any]]:
    m = re.search(r"var limbCommands = (\[.*?\]);", html, re.S)
    assert m is not None
    return [umsgpack.unpackb(base64.b64decode(s)) for s in json.loads(m.group(1))]


def _knee_frames(model: Any, n: int) -> list[np.ndarray]:
    qs = []
    idx = model.joints[model.getJointId("left_knee_Z")].idx_q
    for k in range(n):
        q = pin.neutral(model)
        q[idx] = -1.2 * k / (n - 1)
        qs.append(q)
    return qs


def _muscles(model: Any, qs: list[np.ndarray]) -> list[list[scene.Polyline]]:
    data = model.createData()
    frames = []
    for k, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        hip, knee, ankle = (
            data.oMi[model.getJointId(j)].translation
            for j in ("left_hip_Z", "left_knee_Z", "left_ankle_Z")
        )
        v = k / (len(qs) - 1)
        off = np.array([0.06, 0.0, 0.0])
        # the second muscle loses its middle point after frame 0
        pts = [hip - off, knee - off, ankle - off] if k == 0 else [hip - off, ankle - off]
        frames.append(
            [
                scene.Polyline(np.array([hip + off, knee + off, ankle + off]), v, "vastus"),
                scene.Polyline(np.array(pts), 1.0 - v, "ham/string"),
            ]
        )
    return frames


def test_colormap_palette_and_hex() -> None:
    assert scene.colormap(0.0) == scene.PALETTE[0]
    assert scene.colormap(1.0) == scene.PALETTE[-1]
    assert scene.colormap(0.5) == scene.PALETTE[2]
    mid = scene.colormap(0.125)
    expected = tuple((a + b) / 2 for a, b in zip(scene.PALETTE[0], scene.PALETTE[1], strict=True))
    assert mid == pytest.approx(expected)
    assert scene.hex_color((1.0, 0.0, 0.0)) == 0xFF0000
    assert scene.hex_color(scene.colormap(0.0)) == 0x004CFF  # round(76.5) = 76
    with pytest.raises(InputError, match=r"^colormap value = 1.5 must be in \[0, 1\]$"):
        scene.colormap(1.5)
    # NaN: no value (a flagged sample's muscle: grey, not the relaxed blue of 0)
    assert scene.colormap(float("nan")) == scene.NO_VALUE_COLOR
    assert scene.NO_VALUE_COLOR not in scene.PALETTE
    assert math.isnan(scene.Polyline(np.zeros((2, 3)), float("nan"), "vm").value)


_COMMAND = {"type": "set_object", "path": "/meshcat/a", "n": [0, 1, -1, 127, 128, 65536, -40000],
            "x": [0.1, -2.5e-7, 1e30, 3.0], "flag": True, "none": None,
            "blob": b"\x00\x01", "nested": {"deep": [[1.5, "s" * 40], ("t", 2)]}}


@pytest.mark.parametrize("single", [False, True])
def test_packb_writes_umsgpacks_bytes(single: bool) -> None:
    """The C msgpack path writes the bytes Meshcat's umsgpack writes: ints, floats (double,
    or all float 32), bools, None, bytes, strings of every length, maps, arrays and a typed
    array (``umsgpack.Ext``, as meshcat packs numpy arrays)."""
    pytest.importorskip("msgpack")
    data = dict(_COMMAND, arr=umsgpack.Ext(0x17, np.arange(5, dtype=np.float32).tobytes()),
                long="x" * 300)
    opts = {"force_float_precision": "single"} if single else {}
    assert scene.packb(data, single=single) == umsgpack.packb(data, **opts)
    # a value neither packs is refused by name
    with pytest.raises(InputError, match=r"^cannot pack a 'object' into a Meshcat command "
                       r"\(numbers, strings, bytes, lists, dicts and meshcat's typed arrays "
                       r"pack\)$"):
        scene.packb({"bad": object()})


def test_packb_without_msgpack_is_umsgpack(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "msgpack", None)  # (import msgpack raises ImportError)
    assert scene.packb(_COMMAND, single=True) == umsgpack.packb(
        _COMMAND, force_float_precision="single")
    assert scene.packb(_COMMAND) == umsgpack.packb(_COMMAND)


def test_segment_pose_turns_the_unit_cylinder_onto_the_segment() -> None:
    """The pose maps the cylinder's ends (0, -1/2, 0) and (0, 1/2, 0) onto a and b; points
    straight down take the 180 deg turn; coincident points are hidden."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        a, b = rng.normal(size=3), rng.normal(size=3)
        if rng.random() < 0.1:
            b = a - np.array([0.0, abs(rng.normal()) + 0.1, 0.0])
        T = scene.segment_pose(a, b).matrix()
        assert np.allclose(T @ [0.0, -0.5, 0.0, 1.0], [*a, 1.0], atol=1e-12)
        assert np.allclose(T @ [0.0, 0.5, 0.0, 1.0], [*b, 1.0], atol=1e-12)
    assert not scene.segment_pose(np.ones(3), np.ones(3)).visible


def test_value_validation() -> None:
    with pytest.raises(InputError) as e:
        scene.Polyline(np.zeros((1, 3)), 0.5, "vm")
    assert str(e.value) == "polyline 'vm' points must have shape (n >= 2, 3), got (1, 3)"
    with pytest.raises(InputError, match=r"^polyline 'vm' value = -0.1 must be in \[0, 1\]$"):
        scene.Polyline(np.zeros((2, 3)), -0.1, "vm")
    with pytest.raises(InputError, match="points contain NaN"):
        scene.Polyline(np.array([[0, 0, 0], [np.nan, 0, 0]]), 0.1, "vm")
    with pytest.raises(InputError, match=r"^arrow vector must be 3 finite numbers \[m\]"):
        scene.Arrow(np.zeros(3), np.zeros(2))


def test_static_window_keeps_the_tree_like_the_server() -> None:
    import meshcat.geometry as mg

    vis = scene.static_visualizer()
    vis["a"].set_object(mg.Box([1, 1, 1]))
    vis["a"].set_property("visible", False)
    vis["a"].set_object(mg.Sphere(1.0))  # replaces the object and drops its properties
    vis["a"].set_transform(np.eye(4))
    vis["b/c"].set_object(mg.Box([1, 2, 3]))
    vis["b"].delete()
    cmds = [umsgpack.unpackb(c) for c in vis.window.commands()]
    assert [c["type"] for c in cmds] == ["set_object", "set_transform"]
    assert cmds[0]["object"]["geometries"][0]["type"] == "SphereGeometry"
    with pytest.raises(InputError, match="a static Meshcat scene has no server"):
        vis.open()
    html = vis.static_html()
    assert "MeshCat.Viewer" in html and 'document.title = "MeshCat (ready)"' in html
    assert [c["type"] for c in _commands(html)] == ["set_object", "set_transform"]


def test_human_scene_animation_matches_the_model(
    human: tuple[Any, Any], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import meshcat.servers.zmqserver as zs
    import meshcat.visualizer as mv

    def no_server(*_: object, **__: object) -> None:
        raise AssertionError("a Meshcat server was started")

    monkeypatch.setattr(zs, "start_zmq_server_as_subprocess", no_server)
    monkeypatch.setattr(mv, "start_zmq_server_as_subprocess", no_server)
    before = _child_pids()

    model, visual = human
    n = 5
    qs = _knee_frames(model, n)
    lines = _muscles(model, qs)
    arrows: list[scene.Arrow | None] = [
        scene.Arrow(np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.4, 0.0]))
    ] * (n - 1) + [None]
    out = scene.write_scene_html(tmp_path / "human.html", model, visual, qs, lines, arrows,
                                 fps=10.0)
    assert _child_pids() == before
    html = out.read_text()
    cmds = _commands(html)
    assert cmds[-1]["type"] == "set_animation"
    objects = [c for c in cmds if c["type"] == "set_object"]
    # 23 visuals + vastus 2 segments + hamstring 2 segments + arrow shaft and head
    assert len(objects) == visual.ngeoms + 2 + 2 + 2
    root = next(c for c in cmds if c["type"] == "set_transform"
                and c["path"] == "/meshcat/limb_scene")
    rot = np.array(root["matrix"]).reshape(4, 4).T[:3, :3]
    assert rot == pytest.approx(Rotation.from_euler("x", 90, degrees=True).as_matrix())

    anim = cmds[-1]
    assert anim["options"] == {"play": True, "repetitions": 1}
    clips = {a["path"]: a["clip"] for a in anim["animations"]}

    def track(path: str, name: str) -> list[Any]:
        clip = clips["/meshcat/limb_scene/" + path]
        assert clip["fps"] == 10.0
        t = next(t for t in clip["tracks"] if t["name"] == name)
        assert [k["time"] for k in t["keys"]] == list(range(n))
        return [k["value"] for k in t["keys"]]

    # geometry placements = Pinocchio's, computed here independently
    data, vdata = model.createData(), visual.createData()
    gid = visual.getGeometryId(visual.geometryObjects[5].name)
    name = visual.geometryObjects[gid].name
    pos = track(f"model/visuals/{name}", ".position")
    quat = track(f"model/visuals/{name}", ".quaternion")
    for k, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, visual, vdata)
        m = vdata.oMg[gid]
        assert pos[k] == pytest.approx(m.translation, abs=1e-12)
        assert Rotation.from_quat(quat[k]).as_matrix() == pytest.approx(m.rotation, abs=1e-9)

    # muscle tubes: midpoint, +y onto the segment, length as y scale, colour = colormap(value)
    seg = "muscles/000_vastus/s01"
    p_, q_, s_ = (track(seg, t) for t in (".position", ".quaternion", ".scale"))
    colors = track(seg + "/<object>", ".material.color")
    for k in range(n):
        a, b = lines[k][0].points[1], lines[k][0].points[2]
        assert p_[k] == pytest.approx((a + b) / 2, abs=1e-12)
        d = (b - a) / np.linalg.norm(b - a)
        assert Rotation.from_quat(q_[k]).apply([0.0, 1.0, 0.0]) == pytest.approx(d, abs=1e-9)
        assert s_[k] == pytest.approx([1.0, np.linalg.norm(b - a), 1.0])
        assert colors[k] == pytest.approx(scene.colormap(k / (n - 1)))
    # the hamstring's second segment exists only in frame 0
    assert track("muscles/001_ham_string/s01", ".visible") == [True] + [False] * (n - 1)
    # the arrow disappears in the last frame; shaft + head = |vector|
    assert track("arrow/head", ".visible") == [True] * (n - 1) + [False]
    shaft = track("arrow/shaft", ".scale")[0][1]
    head = track("arrow/head", ".scale")[0][1]
    assert shaft + head == pytest.approx(0.4)
    assert head == pytest.approx(0.08)


def test_single_frame_has_no_animation(human: tuple[Any, Any]) -> None:
    model, visual = human
    html = scene.scene_html(model, visual, [pin.neutral(model)])
    assert all(c["type"] != "set_animation" for c in _commands(html))


def test_frame_count_errors(human: tuple[Any, Any]) -> None:
    model, visual = human
    q = pin.neutral(model)
    with pytest.raises(InputError) as e:
        scene.scene_html(model, visual, [q[:-1]])
    assert str(e.value) == (
        f"configurations[0] has shape ({model.nq - 1},); the model needs ({model.nq},)"
    )
    with pytest.raises(InputError, match=r"^polylines has 1 frames; configurations has 2$"):
        scene.scene_html(model, visual, [q, q], [[]])
    line = scene.Polyline(np.zeros((2, 3)) + [[0, 0, 0], [0, 1, 0]], 0.5)
    with pytest.raises(InputError, match=r"same number of polylines, got \[0, 1\]"):
        scene.scene_html(model, visual, [q, q], [[line], []])
    with pytest.raises(InputError, match="configurations is empty"):
        scene.scene_html(model, visual, [])


def test_live_visualizer_stops_its_server(human: tuple[Any, Any]) -> None:
    model, visual = human
    before = _child_pids()
    with scene.live_visualizer() as vis:
        proc = vis.window.server_proc
        assert proc.pid in _child_pids()
        qs = _knee_frames(model, 3)
        scene.build_scene(vis, model, visual, qs, _muscles(model, qs))
        assert "MeshCat.Viewer" in vis.static_html()  # the server has the scene
    assert proc.returncode is not None
    with pytest.raises(ProcessLookupError):
        os.kill(proc.pid, 0)
    assert _child_pids() == before
