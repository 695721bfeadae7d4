"""limb.viz.limb_scene and ``limb view``: scene content (no browser) and the rendered page.

The rendering tests need Chromium (``apt-get install chromium``; ``.ci/run`` installs it) and
skip with that reason elsewhere; everything else runs without a browser and without a Meshcat
server (checked: no child process is left).
"""

from __future__ import annotations

import base64
import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import umsgpack
from PIL import Image

from limb.cli import main
from limb.errors import InputError
from limb.model import LimbModel
from limb.paths import MusclePaths
from limb.viz import browser, limb_scene, scene

CHROMIUM = browser.find_chromium()
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="no Chromium on PATH (apt-get install chromium); render not checked"
)
W, H = 640, 640
EXTENSORS = ("vas_med_r", "vas_int_r", "vas_lat_r", "rect_fem_r")


@pytest.fixture(scope="module")
def model() -> LimbModel:
    return LimbModel()


@pytest.fixture(scope="module")
def mpaths(model: LimbModel) -> MusclePaths:
    return MusclePaths(model)


def _child_pids() -> set[int]:
    pids: set[int] = set()
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        pids.update(int(p) for p in (task / "children").read_text().split())
    return pids


def _commands(html: str) -> list[dict[str, Any]]:
    m = re.search(r"var limbCommands = (\[.*?\]);", html, re.S)
    assert m is not None
    return [umsgpack.unpackb(base64.b64decode(s)) for s in json.loads(m.group(1))]


def _sweep(model: LimbModel, degrees: list[float]) -> np.ndarray:
    Q = np.tile(model.neutral(), (len(degrees), 1))
    Q[:, model.knee_index] = np.radians(degrees)
    return Q


def _extensor_activations(model: LimbModel, n: int, level: float = 1.0) -> np.ndarray:
    act = np.zeros((n, len(model.muscles.names)))
    for name in EXTENSORS:
        act[:, model.muscles.names.index(name)] = level
    return act


# --------------------------------------------------------------------------- frames
def test_frames_links_are_the_fourbar_in_world(model: LimbModel, mpaths: MusclePaths) -> None:
    Q = _sweep(model, [0.0, 30.0, 60.0, 90.0])
    fr = limb_scene.limb_frames(model, Q, paths=mpaths)
    assert fr.links.shape == (4, 2, 2, 3)
    fb = model.fourbar
    for k, q in enumerate(Q):
        cfg = model.configuration(q)
        femur, tibia = cfg.body_placement("femur_r"), cfg.body_placement("tibia_r")
        pose = model.fourbar.pose(float(q[model.knee_index]))
        np.testing.assert_allclose(fr.links[k, 0, 0], femur.act(np.array([*fb.A, 0.0])))
        np.testing.assert_allclose(fr.links[k, 1, 0], femur.act(np.array([*fb.B, 0.0])))
        np.testing.assert_allclose(fr.links[k, 0, 1], femur.act(np.array([*pose.C, 0.0])))
        np.testing.assert_allclose(fr.links[k, 1, 1], femur.act(np.array([*pose.D, 0.0])))
        # Independently: C and D are the tibial attachments c, d carried by the tibia.
        np.testing.assert_allclose(fr.links[k, 0, 1], tibia.act(np.array([*fb.c, 0.0])),
                                   atol=1e-12)
        np.testing.assert_allclose(fr.links[k, 1, 1], tibia.act(np.array([*fb.d, 0.0])),
                                   atol=1e-12)
        assert np.linalg.norm(fr.links[k, 0, 1] - fr.links[k, 0, 0]) == pytest.approx(fb.l_a)
        assert np.linalg.norm(fr.links[k, 1, 1] - fr.links[k, 1, 0]) == pytest.approx(fb.l_p)
        np.testing.assert_array_equal(fr.q_full[k], model.full_q(q))
    # The tibia swings: the tibial ends move, the femoral ends stay.
    assert np.ptp(fr.links[:, 0, 1, 0]) > 0.005
    assert np.ptp(fr.links[:, 0, 0], axis=0).max() < 1e-12


def test_frames_muscles_colours_and_arrow(model: LimbModel, mpaths: MusclePaths) -> None:
    Q = _sweep(model, [10.0, 50.0])
    m = len(model.muscles.names)
    act = np.full((2, m), 0.2)
    act[0, 0], act[0, 1], act[0, 2] = 1.7, np.nan, -0.1
    force = np.array([[0.0, 300.0, 0.0], [0.0, 0.0, 0.0]])
    point = np.array([[0.1, -0.9, 0.05], [0.1, -0.9, 0.05]])
    fr = limb_scene.limb_frames(model, Q, act, force, point, paths=mpaths, color_max=0.4)
    assert [len(f) for f in fr.muscles] == [m, m]
    assert [p.name for p in fr.muscles[0]] == list(model.muscles.names)
    vals = [p.value for p in fr.muscles[0][:4]]
    assert vals[0] == 1.0 and np.isnan(vals[1]) and vals[2:] == [0.0, pytest.approx(0.5)]
    cfg = model.configuration(Q[1])
    for k, pts in enumerate(mpaths.world_paths(cfg)):
        np.testing.assert_array_equal(fr.muscles[1][k].points, pts)
    a0 = fr.arrows[0]
    assert a0 is not None and fr.arrows[1] is None  # zero force: no arrow
    np.testing.assert_allclose(a0.origin + a0.vector, point[0])  # the head touches the foot
    np.testing.assert_allclose(a0.vector, [0.0, 0.3, 0.0])  # 1 mm/N
    # Without a point: the arrow ends on the sole of calcn_r.
    fr2 = limb_scene.limb_frames(model, Q[:1], force=force[:1], paths=mpaths)
    a = fr2.arrows[0]
    assert a is not None
    sole = model.configuration(Q[0]).body_placement("calcn_r").act(
        np.asarray(limb_scene.FOOT_POINT))
    np.testing.assert_allclose(a.origin + a.vector, sole)


def test_subsampling_keeps_real_time(model: LimbModel, mpaths: MusclePaths) -> None:
    Q = limb_scene.knee_sweep(model, duration=15.0, fps=30.0)  # 451 rows
    fr = limb_scene.limb_frames(model, Q, fps=30.0, max_frames=200, paths=mpaths)
    assert fr.rows.tolist() == list(range(0, 451, 3))
    assert fr.fps == pytest.approx(10.0)
    assert len(fr.rows) / fr.fps == pytest.approx(451 / 30.0, abs=0.1)
    np.testing.assert_array_equal(fr.q, Q[::3])


def test_bad_inputs(model: LimbModel, mpaths: MusclePaths) -> None:
    Q = _sweep(model, [0.0, 30.0])
    with pytest.raises(InputError) as e:
        limb_scene.limb_frames(model, Q[:, :5], paths=mpaths)
    assert str(e.value) == (
        "Q must have shape (N >= 1, 6) for coordinates hip_flexion, hip_adduction, "
        "hip_rotation, knee_flexion, ankle_dorsiflexion, subtalar_inversion; got shape (2, 5)")
    with pytest.raises(InputError, match=r"^activations must have shape \(2, 43\), got \(2, 4\)$"):
        limb_scene.limb_frames(model, Q, np.zeros((2, 4)), paths=mpaths)
    with pytest.raises(InputError, match=r"^force must have shape \(2, 3\), got \(3,\)$"):
        limb_scene.limb_frames(model, Q, force=np.zeros(3), paths=mpaths)
    bad = Q.copy()
    bad[1, model.knee_index] = math.radians(150.0)
    with pytest.raises(InputError, match=r"^Q row 1: coordinate 'knee_flexion' = 2\.61799 rad "
                                         r"is outside its range"):
        limb_scene.limb_frames(model, bad, paths=mpaths)
    with pytest.raises(InputError, match=r"^color_max = 0 must be in \(0, 1\]$"):
        limb_scene.limb_frames(model, Q, paths=mpaths, color_max=0)
    with pytest.raises(InputError, match=r"^max_frames = 0 must be an integer >= 1$"):
        limb_scene.limb_frames(model, Q, paths=mpaths, max_frames=0)


# --------------------------------------------------------------------------- html content
def test_html_scene_content(model: LimbModel, mpaths: MusclePaths) -> None:
    before = _child_pids()
    Q = _sweep(model, [0.0, 45.0, 90.0])
    act = _extensor_activations(model, 3)
    act[:, model.muscles.names.index("vas_lat_r")] = [0.0, 0.5, 1.0]
    force = np.tile([0.0, 200.0, 0.0], (3, 1))
    html = limb_scene.limb_animation_html(model, Q, act, force, paths=mpaths)
    assert _child_pids() == before  # no meshcat-server was started
    cmds = _commands(html)
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    muscles = {p.split("/")[4] for p in objects if p.startswith("/meshcat/limb_scene/muscles/")}
    assert len(muscles) == len(model.muscles.names) == 43
    assert {f"{k:03d}_{n}" for k, n in enumerate(model.muscles.names)} == muscles
    bones = {p for p in objects if p.startswith("/meshcat/limb_scene/model/visuals/")}
    assert len(bones) == len(limb_scene.visual_model(model).geometryObjects) == 6
    assert {"/meshcat/limb_scene/arrow/shaft", "/meshcat/limb_scene/arrow/head"} <= objects
    links = {c["path"]: c for c in cmds if c["path"].startswith("/meshcat/limb_scene/fourbar/")
             and c["type"] == "set_object"}
    assert sorted(links) == ["/meshcat/limb_scene/fourbar/acl", "/meshcat/limb_scene/fourbar/pcl"]
    for path, color in (("acl", limb_scene.ACL_COLOR), ("pcl", limb_scene.PCL_COLOR)):
        mat = links[f"/meshcat/limb_scene/fourbar/{path}"]["object"]["materials"][0]
        assert mat["color"] == scene.hex_color(color)
        assert mat["depthTest"] is False and mat["transparent"] is True
    # The animation (last command) moves the ACL link to the midpoint of A and C per frame.
    anim = cmds[-1]
    assert anim["type"] == "set_animation"
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    tracks = {t["name"]: t for t in clips["/meshcat/limb_scene/fourbar/acl"]["tracks"]}
    fr = limb_scene.limb_frames(model, Q, paths=mpaths)
    positions = [k["value"] for k in tracks[".position"]["keys"]]
    np.testing.assert_allclose(positions, fr.links[:, 0].mean(axis=1), rtol=0, atol=1e-6)
    scales = [k["value"][1] for k in tracks[".scale"]["keys"]]
    np.testing.assert_allclose(scales, model.fourbar.l_a, rtol=0, atol=1e-6)
    # Colours: the extensors are red in every frame (a constant track is dropped: the colour
    # is the material's), vastus lateralis goes blue -> yellow -> red, the others stay blue.
    red, blue = scene.colormap(1.0), scene.colormap(0.0)

    def material(k: int) -> int:
        name = model.muscles.names[k]
        obj = next(c for c in cmds if c["type"] == "set_object"
                   and c["path"] == f"/meshcat/limb_scene/muscles/{k:03d}_{name}/s00")
        return int(obj["object"]["materials"][0]["color"])

    def colour_track(k: int) -> list[list[float]] | None:
        name = model.muscles.names[k]
        clip = clips.get(f"/meshcat/limb_scene/muscles/{k:03d}_{name}/s00/<object>")
        return None if clip is None else [v["value"] for v in clip["tracks"][0]["keys"]]

    k_vm, k_vl = model.muscles.names.index("vas_med_r"), model.muscles.names.index("vas_lat_r")
    assert material(k_vm) == scene.hex_color(red) and colour_track(k_vm) is None
    assert material(0) == scene.hex_color(blue) and colour_track(0) is None
    # (the page stores float32: compare to 1e-6)
    np.testing.assert_allclose(colour_track(k_vl), [blue, scene.colormap(0.5), red], atol=1e-6)
    # The pelvis never moves (fixed base): no clip; the tibia's clip moves it.
    assert "/meshcat/limb_scene/model/visuals/pelvis_0" not in clips
    tib = {t["name"] for t in clips["/meshcat/limb_scene/model/visuals/tibia_r_0"]["tracks"]}
    assert tib == {".position", ".quaternion"}
    assert 'id="limb-legend"' in html
    assert 'id="limb-legend"' not in limb_scene.limb_animation_html(
        model, Q[:1], paths=mpaths, legend=False)


def test_write_limb_html_still_page(model: LimbModel, mpaths: MusclePaths, tmp_path: Path
                                    ) -> None:
    out = limb_scene.write_limb_html(tmp_path / "a.html", model, _sweep(model, [60.0]),
                                     paths=mpaths)
    html = out.read_text()
    assert html.startswith("<!DOCTYPE html>")
    assert not any(c["type"] == "set_animation" for c in _commands(html))
    assert list(tmp_path.iterdir()) == [out]  # atomic: no temporary left


# --------------------------------------------------------------------------- browser
def _masks(png: Path) -> dict[str, np.ndarray]:
    a = np.asarray(Image.open(png).convert("RGB")).astype(int)
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    return {
        "red": (r > 200) & (g < 60) & (b < 60),  # colormap(1) = (255, 0, 0)
        "blue": (r < 60) & (g > 40) & (g < 120) & (b > 200),  # colormap(0) = (0, 76, 255)
        "acl": (r > 180) & (g < 60) & (b > 180),  # (217, 0, 217)
        "pcl": (r > 80) & (r < 150) & (g < 40) & (b > 130) & (b < 200),  # (115, 0, 166)
        "green": (r < 60) & (g > 110) & (g < 200) & (b < 60),  # arrow (0, 153, 0)
        # lit bone grey MODEL_COLOR: warm grey, r >= g >= b
        "bone": (r >= g) & (g >= b) & (r - b >= 4) & (r - b <= 30) & (r > 90) & (r < 250),
    }


def _centroid(mask: np.ndarray) -> tuple[float, float]:
    ys, xs = np.nonzero(mask)
    return float(xs.mean()), float(ys.mean())


@needs_chromium
def test_rendered_sweep_shows_limb_links_and_muscle_colours(
        model: LimbModel, mpaths: MusclePaths, tmp_path: Path) -> None:
    before = _child_pids()
    Q = _sweep(model, [0.0, 30.0, 60.0])
    act = _extensor_activations(model, 3)
    cfg = model.configuration(Q[-1])
    sole = cfg.body_placement("calcn_r").act(np.asarray(limb_scene.FOOT_POINT))
    hip = cfg.body_placement("femur_r").translation
    force = np.tile(300.0 * (hip - sole) / np.linalg.norm(hip - sole), (3, 1))
    html = limb_scene.write_limb_html(tmp_path / "sweep.html", model, Q, act, force,
                                      paths=mpaths, show_controls=False, legend=False)
    png = browser.screenshot_html(html, tmp_path / "sweep.png", width=W, height=H)
    assert _child_pids() == before
    m = _masks(png)
    counts = {k: int(v.sum()) for k, v in m.items()}
    # Played once, it stays on the last frame (60 deg): 4 red extensors, 39 blue muscles,
    # the bones, both links and the arrow are all visible.
    assert counts["red"] > 400, counts
    assert counts["blue"] > 3 * counts["red"], counts
    assert counts["bone"] > 5000, counts
    assert counts["acl"] > 20 and counts["pcl"] > 20, counts
    assert counts["green"] > 200, counts
    # Where they are: the bones span most of the picture's height; the knee links lie inside
    # it, below the red quadriceps (on the thigh) and above the foot-force arrow.
    rows = np.nonzero(m["bone"].any(axis=1))[0]
    assert rows.max() - rows.min() > 0.45 * H
    knee = _centroid(m["acl"] | m["pcl"])
    assert rows.min() < knee[1] < rows.max()
    assert _centroid(m["red"])[1] < knee[1] < _centroid(m["green"])[1]
    # Frame 0 of the same page, not played: straight knee; with no activation nothing is red.
    still = limb_scene.write_limb_html(tmp_path / "rest.html", model, Q[:1],
                                       paths=mpaths, show_controls=False, legend=False)
    m0 = _masks(browser.screenshot_html(still, tmp_path / "rest.png", width=W, height=H))
    assert int(m0["red"].sum()) == 0 and int(m0["green"].sum()) == 0
    assert int(m0["blue"].sum()) > counts["blue"] // 2
    # The animation ran: the same page not played shows frame 0 (straight knee), where the
    # bones are narrower (at 60 deg the shank points backwards) and the foot (arrow) lower.
    paused = limb_scene.write_limb_html(tmp_path / "paused.html", model, Q, act, force,
                                        paths=mpaths, show_controls=False, legend=False,
                                        play=False)
    mp = _masks(browser.screenshot_html(paused, tmp_path / "paused.png", width=W, height=H))
    cols = np.nonzero(m["bone"].any(axis=0))[0]
    cols0 = np.nonzero(mp["bone"].any(axis=0))[0]
    assert cols.max() - cols.min() > 1.3 * (cols0.max() - cols0.min()), (cols, cols0)
    assert _centroid(mp["green"])[1] > _centroid(m["green"])[1] + 20


# --------------------------------------------------------------------------- live
def test_live_without_browser_times_out_and_stops_its_server(
        model: LimbModel, mpaths: MusclePaths) -> None:
    before = _child_pids()
    fr = limb_scene.limb_frames(model, _sweep(model, [0.0, 20.0]), paths=mpaths)
    said: list[str] = []
    assert limb_scene.show_live(model, fr, connect_timeout_s=0.5, report=said.append) is False
    assert len(said) == 1 and re.match(r"^Meshcat: open http://127\.0\.0\.1:\d+/static/ "
                                       r"\(waiting up to 0\.5 s for a browser\)$", said[0])
    assert _child_pids() == before  # the meshcat-server was killed and reaped


@needs_chromium
def test_live_view_plays_in_a_connecting_browser(model: LimbModel, mpaths: MusclePaths,
                                                 tmp_path: Path) -> None:
    import subprocess

    assert CHROMIUM is not None
    before = _child_pids()
    fr = limb_scene.limb_frames(model, _sweep(model, [0.0, 30.0, 60.0]),
                                _extensor_activations(model, 3), fps=10.0, paths=mpaths)
    shot = tmp_path / "live.png"
    procs: list[subprocess.Popen[bytes]] = []

    def open_browser(message: str) -> None:  # what a user does with the printed URL
        url = re.search(r"(http://\S+)", message)
        assert url is not None
        cmd = [CHROMIUM, *browser.CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}",
               f"--window-size={W},{H}", f"--screenshot={shot}", "--virtual-time-budget=3000",
               url.group(1)]
        procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL, start_new_session=True))

    try:
        assert limb_scene.show_live(model, fr, connect_timeout_s=30.0, report=open_browser)
        procs[0].wait(timeout=60)
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, 9)
                p.wait()
    assert _child_pids() == before  # server and browser gone
    m = _masks(shot)
    assert int(m["bone"].sum()) > 3000 and int(m["red"].sum()) > 200
    # both cruciate links drawn in their colours (34 and 72 px on a quiet machine; the ACL
    # came out at 9 px once on a loaded one, where the shown frame depends on timing)
    assert int(m["acl"].sum()) > 3 and int(m["pcl"].sum()) > 3


# --------------------------------------------------------------------------- command line
def test_cli_default_sweep_writes_html(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    out = tmp_path / "v.html"
    assert main(["view", "--html", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"limb view: wrote {out} (") and "knee sweep" in text
    anim = _commands(out.read_text())[-1]
    assert anim["type"] == "set_animation"


def test_cli_kinematics_and_forces_files(model: LimbModel, tmp_path: Path) -> None:
    from limb.io.coordinates import write_coordinates_mot
    from limb.io.storage import write_storage

    Q = _sweep(model, [0.0, 20.0, 40.0, 60.0])
    t = np.arange(4) * 0.01
    write_coordinates_mot(tmp_path / "ik.mot", t, Q)
    names = model.muscles.names
    act = _extensor_activations(model, 4)
    act[:, names.index("vas_med_r")] = [0.0, 0.25, 0.5, 1.0]
    F = act * model.muscles.max_isometric_force[None, :]
    write_storage(tmp_path / "forces.sto", [f"{n}_force_N" for n in names], t, F)
    out = tmp_path / "v.html"
    assert main(["view", "--kinematics", str(tmp_path / "ik.mot"), "--forces",
                 str(tmp_path / "forces.sto"), "--html", str(out)]) == 0
    clips = {a["path"]: a["clip"] for a in _commands(out.read_text())[-1]["animations"]}
    k = names.index("vas_med_r")
    col = {t_["name"]: t_ for t_ in
           clips[f"/meshcat/limb_scene/muscles/{k:03d}_vas_med_r/s00/<object>"]["tracks"]}
    expected = [scene.colormap(a) for a in (0.0, 0.25, 0.5, 1.0)]
    np.testing.assert_allclose([v["value"] for v in col[".material.color"]["keys"]], expected,
                               atol=1e-6)
    assert clips["/meshcat/limb_scene/fourbar/acl"]["fps"] == pytest.approx(100.0)
    # ux14 6: the .csv limb estimate also writes (it was refused as "not a results file")
    from limb.io.storage import write_csv

    write_csv(tmp_path / "forces.csv", [f"{n}_force_N" for n in names], t, F)
    out2 = tmp_path / "v2.html"
    assert main(["view", "--kinematics", str(tmp_path / "ik.mot"), "--forces",
                 str(tmp_path / "forces.csv"), "--html", str(out2)]) == 0
    clips2 = {a["path"]: a["clip"] for a in _commands(out2.read_text())[-1]["animations"]}
    assert clips2[f"/meshcat/limb_scene/muscles/{k:03d}_vas_med_r/s00/<object>"] == \
        clips[f"/meshcat/limb_scene/muscles/{k:03d}_vas_med_r/s00/<object>"]


def test_cli_forces_of_another_trial_or_model_are_said(model: LimbModel, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    """ux11: forces of another trial were drawn on this one's time, and of another model with
    its F_max, without a word (limb monitor refuses the second)."""
    from limb.io.coordinates import write_coordinates_mot
    from limb.io.storage import write_storage

    Q = _sweep(model, [0.0, 20.0, 40.0, 60.0])
    t = np.arange(4) * 0.01
    write_coordinates_mot(tmp_path / "ik.mot", t, Q)
    names = model.muscles.names
    F = _extensor_activations(model, 4) * model.muscles.max_isometric_force[None, :]
    forces = tmp_path / "forces.sto"
    write_storage(forces, [f"{n}_force_N" for n in names], t, F, comments=(
        "mode: quasi-static, fixed base; solver: dual; model: default limb; table: x",
        "kinematics: other_walk_ik.mot"))
    out = tmp_path / "v.html"
    assert main(["view", "--kinematics", str(tmp_path / "ik.mot"), "--forces", str(forces),
                 "--html", str(out)]) == 0
    err = capsys.readouterr().err
    assert (f"limb view: warning: {forces} was estimated from other_walk_ik.mot (its header), "
            f"not {tmp_path / 'ik.mot'}: the colours are another trial's") in err
    other = tmp_path / "subject"
    import shutil

    from limb.model import default_model_dir

    shutil.copytree(default_model_dir(), other)
    assert main(["view", "--model", str(other), "--kinematics", str(tmp_path / "ik.mot"),
                 "--forces", str(forces), "--html", str(out)]) == 2
    assert "was estimated on the model default limb (its header), limb view reads F_max from" \
        in capsys.readouterr().err


def test_cli_loads_file_draws_the_arrow(model: LimbModel, tmp_path: Path) -> None:
    from limb.io.storage import write_storage

    t = np.arange(3) * 0.5
    labels = [f"ground_force_{k}{a}" for k in ("v", "p") for a in "xyz"]
    data = np.array([[0.0, 250.0, 0.0, 0.1, -0.85, 0.08]] * 3)
    data[1, 1] = 0.0  # no load in the middle frame
    write_storage(tmp_path / "loads.mot", labels, t, data)
    out = tmp_path / "v.html"
    assert main(["view", "--knee", "20", "--loads", str(tmp_path / "loads.mot"),
                 "--html", str(out)]) == 2  # a 3-row load needs a time base
    from limb.io.coordinates import write_coordinates_mot

    write_coordinates_mot(tmp_path / "ik.mot", t, _sweep(model, [0.0, 10.0, 20.0]))
    assert main(["view", "--kinematics", str(tmp_path / "ik.mot"), "--loads",
                 str(tmp_path / "loads.mot"), "--html", str(out)]) == 0
    cmds = _commands(out.read_text())
    head = next(c for c in cmds if c["type"] == "set_transform"
                and c["path"] == "/meshcat/limb_scene/arrow/head")
    shaft = next(c for c in cmds if c["type"] == "set_transform"
                 and c["path"] == "/meshcat/limb_scene/arrow/shaft")
    # Column-major 4x4: the shaft (0.25 m - 0.05 m head) ends where the head starts, below
    # the point of application, along +y.
    ph = np.asarray(head["matrix"], dtype=float).reshape(4, 4).T[:3, 3]
    ps = np.asarray(shaft["matrix"], dtype=float).reshape(4, 4).T[:3, 3]
    np.testing.assert_allclose(ph, [0.1, -0.85 - 0.025, 0.08], atol=1e-9)
    np.testing.assert_allclose(ps, [0.1, -0.85 - 0.05 - 0.1, 0.08], atol=1e-9)
    clips = {a["path"]: a["clip"] for a in cmds[-1]["animations"]}
    vis = {t_["name"]: t_ for t_ in clips["/meshcat/limb_scene/arrow/head"]["tracks"]}
    assert [k["value"] for k in vis[".visible"]["keys"]] == [True, False, True]


def test_cli_bad_files_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                           ) -> None:
    missing = tmp_path / "nope.mot"
    assert main(["view", "--kinematics", str(missing), "--html", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert err == (f"limb: error: --kinematics: {missing}: file not found; give an OpenSim "
                   ".mot/.sto of joint angles (e.g. from 'limb ik')\n")
    bad = tmp_path / "bad.sto"
    bad.write_bytes(b"\x00\xff garbage\n1 2 3\n")
    assert main(["view", "--forces", str(bad), "--knee", "30",
                 "--html", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"limb: error: --forces: {bad}: ") and err.count("\n") == 1
    assert err.endswith("give the estimator's results file (<muscle>_force_N columns)\n")
    assert not (tmp_path / "x.html").exists()


def test_cli_without_browser_still_writes_html(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("LIMB_CHROMIUM", raising=False)
    out, png = tmp_path / "v.html", tmp_path / "v.png"
    assert main(["view", "--knee", "60", "--html", str(out), "--png", str(png)]) == 0
    cap = capsys.readouterr()
    assert out.is_file() and not png.exists()
    assert f"wrote {out}" in cap.out
    assert cap.err.startswith("limb view: no PNG written (no Chromium found")
    assert cap.err.endswith("the HTML page above has the scene\n")


def test_cli_live_without_browser(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = _child_pids()
    assert main(["view", "--knee", "30", "--live", "--timeout", "0.5"]) == 1
    cap = capsys.readouterr()
    assert "Meshcat: open http://127.0.0.1:" in cap.out
    assert cap.err == ("limb view: no browser connected within 0.5 s; nothing shown (write a "
                       "static page with --html instead)\n")
    assert _child_pids() == before


@needs_chromium
def test_cli_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "v.png"
    assert main(["view", "--knee", "60", "--html", str(tmp_path / "v.html"),
                 "--png", str(png)]) == 0
    assert "knee flexion 60 deg" in capsys.readouterr().out
    m = _masks(png)
    assert int(m["bone"].sum()) > 5000 and int(m["blue"].sum()) > 2000
    # The legend (bottom left, ~215 x 70 px) has the colour scale: the only red pixels.
    h = m["red"].shape[0]
    legend = np.zeros_like(m["red"])
    legend[h - 90:, :240] = True
    assert int((m["red"] & legend).sum()) > 50
    assert int((m["red"] & ~legend).sum()) == 0  # no forces given: every muscle at 0


def test_the_png_frame_is_one_with_an_estimate() -> None:
    """limb view --png pictured the deepest frame even when its forces were NaN (a flagged
    sample, drawn as relaxed muscles); it now takes the deepest frame with an estimate."""
    from limb.app.commands.view import still_frame

    knee = np.array([0.1, 1.2, 0.9, 0.4])
    act = np.full((4, 3), 0.2)
    act[1, 0] = np.nan
    assert still_frame(knee, act) == 2
    assert still_frame(knee, None) == 1
    assert still_frame(knee, np.full((4, 3), np.nan)) == 1  # (none has one: the deepest)
