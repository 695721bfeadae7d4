"""Any marker set: a template from a static trial and a name -> body map, robust placement,
held coordinates, measurements through landmarks or an OpenSim Scale setup, the upright IK."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURES
from lab_synthetic import Z_UP, walk

from limb.cli import main
from limb.errors import DataFileError, InputError, ModelFileError
from limb.io.trc import MarkerData, read_trc, write_trc
from limb.lab.names import BodyMap
from limb.lab.template import marker_set_template
from limb.markers import default_marker_set, load_marker_set, read_scale_setup
from limb.model import LimbModel
from limb.osim import load_osim
from offline_tables.calibration import (
    GAIT2392_MEASUREMENTS,
    calibrate,
    default_generic_osim,
    measurements_for,
    place_markers,
)
from online.ik import MarkerIK

S01 = FIXTURES / "subject01"
#: another lab's names for gait2392's markers
RENAME = {"R.ASIS": "RASI", "L.ASIS": "LASI", "V.Sacral": "SACR", "R.Thigh.Upper": "RTH1",
          "R.Thigh.Front": "RTH2", "R.Thigh.Rear": "RTH3", "R.Knee.Lat": "RKNE",
          "R.Knee.Med": "RKNM", "R.Shank.Upper": "RTB1", "R.Shank.Front": "RTB2",
          "R.Shank.Rear": "RTB3", "R.Ankle.Lat": "RANK", "R.Ankle.Med": "RMED", "R.Heel": "RHEE",
          "R.Midfoot.Sup": "RMF1", "R.Midfoot.Lat": "RMF2", "R.Toe.Lat": "RMT5",
          "R.Toe.Med": "RMT1", "R.Toe.Tip": "RTOE"}
BONY = ("R.ASIS", "L.ASIS", "V.Sacral", "R.Knee.Lat", "R.Knee.Med", "R.Ankle.Lat",
        "R.Ankle.Med", "R.Heel", "R.Toe.Tip")
Q_STATIC = {"pelvis_tilt": -4.0, "pelvis_list": 2.0, "pelvis_rotation": 3.0, "hip_flexion": 6.0,
            "hip_adduction": 2.0, "hip_rotation": -3.0, "knee_flexion": 12.0,
            "ankle_dorsiflexion": 4.0}


def _static(bony: tuple[str, ...] = BONY) -> tuple[MarkerData, BodyMap, np.ndarray]:
    """A static trial of the default limb at Q_STATIC with another lab's names, and its map
    (``bony`` markers as landmarks, the others by body only)."""
    model = LimbModel(floating_base=True)
    ms = default_marker_set()
    q = model.neutral()
    for c, v in Q_STATIC.items():
        q[model.coordinate_index(c)] = math.radians(v)
    q[model.coordinate_index("pelvis_tx")] = 0.4
    q[model.coordinate_index("pelvis_ty")] = 0.95
    q[model.coordinate_index("pelvis_tz")] = -0.2
    ik = MarkerIK(model, ms)
    X = ik.marker_positions(q)
    names = tuple(RENAME[n] for n in ik.marker_names)
    data = MarkerData(names, np.arange(20) / 100, np.repeat(X[None], 20, axis=0), "m", 100.0,
                      "static.trc")
    roles = {RENAME[m.name]: ({"body": m.body, "landmark": m.name} if m.name in bony else m.body)
             for m in ms.markers}
    roles["LCAL"] = "calcn_l"  # a left-foot marker: not a limb body, left out
    return data, BodyMap.from_mapping(roles, "map.json"), q


def test_template_places_known_markers_and_roughs_the_others() -> None:
    static, bmap, _ = _static()
    ms, rep = marker_set_template(static, bmap)
    gen = default_marker_set()
    assert len(ms) == 19 and rep.anatomical == tuple(RENAME[n] for n in BONY if n in RENAME)
    assert rep.left_out == ("1 markers on bodies outside the limb (calcn_l)",)
    for n, g in RENAME.items():
        m = ms.marker(g)
        err = np.linalg.norm(np.subtract(m.location, gen.marker(n).location))
        if n in BONY:
            assert err == 0.0 and m.weight == 1000.0 and m.landmark == n
        else:
            assert err < 0.06, (n, err)  # rough: the static pose is not q = 0
            assert m.weight == 1.0 and m.landmark == ""
    assert 0.95 < rep.scale < 1.05
    d = ms.to_dict()  # the template is a limb marker-set file
    assert d["markers"][0] == {"name": "RASI", "body": "pelvis",
                               "location": list(gen.marker("R.ASIS").location),
                               "weight": 1000.0, "landmark": "R.ASIS"}


def test_template_errors() -> None:
    static, bmap, _ = _static()
    bad = BodyMap.from_mapping({"RASI": {"body": "femur_r", "landmark": "R.ASIS"},
                                "RKNE": "femur_r"}, "map.json")
    with pytest.raises(ModelFileError) as e:
        marker_set_template(static, bad)
    assert str(e.value) == ("map.json: marker 'RASI' is mapped to 'femur_r' but its landmark "
                            "'R.ASIS' is on 'pelvis'")
    with pytest.raises(ModelFileError) as e:
        BodyMap.from_mapping({"RASI": {"body": "pelvis", "like": "R.ASIS"}}, "map.json")
    assert str(e.value) == ("map.json: marker 'RASI': unknown keys like; valid keys are: body, "
                            "landmark, location, weight")
    lying = MarkerData(static.names, static.time, static.positions @ Z_UP, "m", 100.0,
                       "zup.trc")  # Y is now horizontal
    with pytest.raises(DataFileError, match=r"^zup.trc: the generic model"):
        marker_set_template(lying, bmap)


def test_robust_placement_from_a_rough_template_recovers_the_static_pose(tmp_path) -> None:
    static, bmap, q = _static()
    ms, _ = marker_set_template(static, bmap)
    # one cluster marker far off (150 mm): the 100 mm IK limit no longer stops the placement
    far = ms.replace_locations({"RTB2": tuple(np.add(ms.marker("RTB2").location,
                                                     [0.15, 0.0, 0.0]))})
    model = LimbModel(floating_base=True)
    placed, pr = place_markers(model, far, static, weights=far.placement_weights(),
                               coordinate_tasks={"subtalar_inversion": (0.0, 1000.0)})
    d = np.degrees(pr.q - q)
    rot = [i for i, c in enumerate(model.coordinates) if not c.endswith(("_tx", "_ty", "_tz"))]
    assert np.max(np.abs(d[rot])) < 0.3, dict(zip(model.coordinates, d.round(3), strict=True))
    assert pr.errors["RTB2"] > 0.1
    gen = default_marker_set()
    for n, g in RENAME.items():  # placed where the markers really are
        err = np.linalg.norm(np.subtract(placed.marker(g).location, gen.marker(n).location))
        assert err < 0.004, (n, err)


def test_hold_fixes_an_ambiguous_knee() -> None:
    # only pelvis and foot markers bony: the knee is decided by rough cluster locations
    static, bmap, q = _static(bony=("R.ASIS", "L.ASIS", "V.Sacral", "R.Heel", "R.Toe.Tip"))
    ms, _ = marker_set_template(static, bmap)
    model = LimbModel(floating_base=True)
    k = model.coordinate_index("knee_flexion")
    _, pr = place_markers(model, ms, static, weights=ms.placement_weights(),
                          holds={"knee_flexion": math.radians(12.0)})
    assert abs(math.degrees(pr.q[k]) - 12.0) <= 0.01
    assert pr.holds == {"knee_flexion": math.radians(12.0)}
    assert len(pr.minima) >= 1 and pr.minima[0][0] <= min(c for c, _ in pr.minima)


def test_measurements_through_landmarks_and_manual_factors() -> None:
    static, bmap, _ = _static()
    ms, _ = marker_set_template(static, bmap)
    meas, notes = measurements_for(ms, GAIT2392_MEASUREMENTS)
    assert [m.pairs for m in meas] == [(("RASI", "LASI"),), (("RASI", "RKNE"),),
                                      (("RKNE", "RANK"),), (("RHEE", "RTOE"),)]
    assert notes == ()
    # clusters only: gait2392's pairs cannot be made ...
    plain = BodyMap.from_mapping({n: r.body for n, r in bmap.roles}, "plain.json")
    ms2, _ = marker_set_template(static, plain)
    with pytest.raises(InputError) as e:
        measurements_for(ms2, GAIT2392_MEASUREMENTS)
    assert str(e.value) == (
        f"measurement 'pelvis' (R.ASIS-L.ASIS -> pelvis) cannot be made: marker set "
        f"{ms2.name!r} has no marker named or standing for (landmark) R.ASIS, L.ASIS; give "
        "--measurement pelvis=A-B:pelvis with two of its markers, or --manual-scale "
        "BODY=FACTOR for pelvis")
    # ... but with every factor given by hand nothing is measured (the complaint)
    given = ["pelvis", "femur_r", "tibia_r", "talus_r", "calcn_r", "toes_r"]
    meas, notes = measurements_for(ms2, GAIT2392_MEASUREMENTS, given=given)
    assert meas == () and len(notes) == 4


def test_scale_setup_reproduces_opensim_subject01(tmp_path) -> None:
    setup = tmp_path / "subject01_Setup_Scale.xml"
    setup.write_text(SETUP)
    s = read_scale_setup(setup)
    assert s.mass == 72.6 and s.time_range == (1.0, 2.0)
    assert [m.name for m in s.measurements] == ["torso", "pelvis", "thigh", "shank", "foot"]
    assert s.measurements[2].pairs == (("R.ASIS", "R.Knee.Lat"), ("L.ASIS", "L.Knee.Lat"))
    assert s.manual_scales == {"femur_r": (1.14724,) * 3, "tibia_r": (0.988523,) * 3}
    assert s.placement_weights == {"R.ASIS": 1000.0, "R.Thigh.Upper": 1.0}
    assert s.coordinate_tasks == {"subtalar_angle_r": ("manual_value", 0.0, 1000.0)}
    out = tmp_path / "subject"
    assert main(["scale", "--static", str(S01 / "subject01_static.trc"), "--scale-setup",
                 str(setup), "-o", str(out)]) == 0
    import json

    rep = json.loads((out / "calibration_report.json").read_text())
    f = rep["scaling"]["factors"]
    assert f["pelvis"][0] == pytest.approx(1.0245771, abs=1e-4)  # OpenSim's
    assert f["femur_r"] == [1.14724] * 3 and f["tibia_r"] == [0.988523] * 3
    assert rep["scaling"]["mass_factor"] == pytest.approx(72.6 / 75.16, rel=1e-3)
    assert any("measurement 'torso' left out" in n for n in rep["notes"])
    assert "measurement 'thigh' not made: its bodies (femur_r) have manual factors" in \
        rep["notes"]
    meas, notes = measurements_for(default_marker_set(), s.measurements,
                                   bodies=["pelvis", "femur_r", "tibia_r", "talus_r"])
    assert [m.name for m in meas] == ["pelvis", "thigh", "shank"]
    assert "measurement 'thigh': pairs with L.Knee.Lat left out (not in the marker " \
        "set)" in notes


def test_cli_template_scale_ik_on_another_marker_set(tmp_path, capsys) -> None:
    import json

    static, bmap, q = _static()
    trc = tmp_path / "static.trc"
    write_trc(trc, static.names, static.time, static.positions)
    mp = tmp_path / "map.json"
    mp.write_text(json.dumps({n: {"body": r.body, "landmark": r.landmark} if r.landmark
                              else r.body for n, r in bmap.roles}))
    mj = tmp_path / "markers.json"
    assert main(["markers", "template", "--static", str(trc), "--bodies", str(mp), "-o",
                 str(mj)]) == 0
    out = capsys.readouterr().out
    assert "marker-set template: 19 markers (9 at known locations, 10 from the static trial)" \
        in out
    sub = tmp_path / "subject"
    assert main(["scale", "--marker-set", str(mj), "--static", str(trc), "--hold",
                 "knee_flexion=12", "--measurement", "foot=RHEE-RMT1:calcn_r,toes_r", "-o",
                 str(sub)]) == 0
    out = capsys.readouterr().out
    assert "foot    factor" in out and "(RHEE-RMT1: measured" in out
    assert "knee_flexion 12.0 deg" in out and "held: knee_flexion = 12" in out
    placed = load_marker_set(sub / "markers.json")
    assert placed.names == load_marker_set(mj).names
    mot = tmp_path / "ik.mot"
    assert main(["ik", "--model", str(sub), "--markers", str(trc), "-o", str(mot)]) == 0
    assert "marker errors: RMS 0.0 mm" in capsys.readouterr().out


def test_ik_refuses_a_z_up_trial_and_lab_axes_fix_it(tmp_path, capsys) -> None:
    syn = walk()
    ms = default_marker_set()
    k = len(ms.names)
    trc = tmp_path / "zup.trc"
    write_trc(trc, syn.names[:k], syn.time, syn.markers[:, :k] @ Z_UP)  # lab axes, z up
    with pytest.raises(DataFileError) as e:
        MarkerIK(LimbModel(floating_base=True), ms).solve(read_trc(trc))
    assert str(e.value) == (
        f"{trc}: the pelvis lies on its side (its up axis is 89 deg from Y; median pelvis_tilt "
        "51.9 deg, pelvis_list 88.6 deg; at most 45 deg allowed): the markers are not in "
        "OpenSim's axes (Y up, gravity along -Y); convert them with 'limb lab import' or give "
        "--lab-axes auto (or the axes, e.g. 'X=-y,Y=z,Z=-x')")
    mot = tmp_path / "ik.mot"
    assert main(["ik", "--markers", str(trc), "-o", str(mot)]) == 2
    assert "the pelvis lies on its side" in capsys.readouterr().err
    assert main(["ik", "--markers", str(trc), "--lab-axes", "X=-y,Y=z,Z=-x", "-o",
                 str(mot)]) == 0
    assert main(["ik", "--markers", str(trc), "--lab-axes", "auto", "-o", str(mot)]) == 0
    assert "lab axes (auto): X=-y,Y=z,Z=-x" in capsys.readouterr().out


def test_template_weights_are_the_placement_weights() -> None:
    static, bmap, _ = _static()
    ms, _ = marker_set_template(static, bmap)
    assert ms.placement_weights() == {m.name: m.weight for m in ms.markers}


def test_calibrate_with_manual_factors_and_a_template(tmp_path) -> None:
    static, bmap, q = _static()
    plain = BodyMap.from_mapping({n: r.body for n, r in bmap.roles}, "plain.json")
    ms, _ = marker_set_template(static, plain)
    given = {b: 1.0 for b in ("pelvis", "femur_r", "tibia_r", "talus_r", "calcn_r", "toes_r")}
    rep = calibrate(load_osim(default_generic_osim()), ms, static, tmp_path / "s",
                    manual_factors=given, holds={"knee_flexion": math.radians(12.0)})
    pose = rep.steps["marker_placement"]["static_pose"]  # type: ignore[index]
    assert abs(math.degrees(pose["knee_flexion"]) - 12.0) <= 0.01
    assert rep.steps["scaling"]["measurements"] == []  # type: ignore[index]


SETUP = """<?xml version="1.0" encoding="UTF-8"?>
<OpenSimDocument Version="20302">
  <ScaleTool name="subject01">
    <mass> 72.6 </mass>
    <GenericModelMaker name=""><model_file> gait2392_simbody.osim </model_file></GenericModelMaker>
    <ModelScaler name="">
      <apply> true </apply>
      <scaling_order> measurements manualScale </scaling_order>
      <MeasurementSet name="gait2392"><objects>
        <Measurement name="torso"><apply> true </apply>
          <MarkerPairSet name=""><objects><MarkerPair name="">
            <markers> V.Sacral Top.Head </markers></MarkerPair></objects></MarkerPairSet>
          <BodyScaleSet name=""><objects><BodyScale name="torso"><axes> X Y Z </axes>
          </BodyScale></objects></BodyScaleSet></Measurement>
        <Measurement name="pelvis"><apply> true </apply>
          <MarkerPairSet name=""><objects><MarkerPair name="">
            <markers> R.ASIS L.ASIS </markers></MarkerPair></objects></MarkerPairSet>
          <BodyScaleSet name=""><objects><BodyScale name="pelvis"><axes> X Y Z </axes>
          </BodyScale></objects></BodyScaleSet></Measurement>
        <Measurement name="thigh"><apply> true </apply>
          <MarkerPairSet name=""><objects>
            <MarkerPair name=""><markers> R.ASIS R.Knee.Lat </markers></MarkerPair>
            <MarkerPair name=""><markers> L.ASIS L.Knee.Lat </markers></MarkerPair>
          </objects></MarkerPairSet>
          <BodyScaleSet name=""><objects>
            <BodyScale name="femur_r"><axes> X Y Z </axes></BodyScale>
            <BodyScale name="femur_l"><axes> X Y Z </axes></BodyScale>
          </objects></BodyScaleSet></Measurement>
        <Measurement name="shank"><apply> true </apply>
          <MarkerPairSet name=""><objects>
            <MarkerPair name=""><markers> R.Knee.Lat R.Ankle.Lat </markers></MarkerPair>
          </objects></MarkerPairSet>
          <BodyScaleSet name=""><objects>
            <BodyScale name="tibia_r"><axes> X Y Z </axes></BodyScale>
            <BodyScale name="talus_r"><axes> X Y Z </axes></BodyScale>
          </objects></BodyScaleSet></Measurement>
        <Measurement name="foot"><apply> true </apply>
          <MarkerPairSet name=""><objects>
            <MarkerPair name=""><markers> R.Heel R.Toe.Tip </markers></MarkerPair>
          </objects></MarkerPairSet>
          <BodyScaleSet name=""><objects>
            <BodyScale name="calcn_r"><axes> X Y Z </axes></BodyScale>
            <BodyScale name="toes_r"><axes> X Y Z </axes></BodyScale>
          </objects></BodyScaleSet></Measurement>
        <Measurement name="arms"><apply> false </apply>
          <MarkerPairSet name=""><objects/></MarkerPairSet></Measurement>
      </objects></MeasurementSet>
      <ScaleSet name="gait2392_Scale"><objects>
        <Scale name=""><scales> 1.14724 1.14724 1.14724 </scales><segment> femur_r </segment>
          <apply> true </apply></Scale>
        <Scale name=""><scales> 0.988523 0.988523 0.988523 </scales><segment> tibia_r </segment>
          <apply> true </apply></Scale>
        <Scale name=""><scales> 2 2 2 </scales><segment> tibia_l </segment>
          <apply> false </apply></Scale>
      </objects></ScaleSet>
      <marker_file> subject01_static.trc </marker_file>
      <time_range> 1 2 </time_range>
      <preserve_mass_distribution> true </preserve_mass_distribution>
    </ModelScaler>
    <MarkerPlacer name="">
      <apply> true </apply>
      <IKTaskSet name="gait2392_Scale"><objects>
        <IKMarkerTask name="R.ASIS"><apply> true </apply><weight> 1000 </weight></IKMarkerTask>
        <IKMarkerTask name="R.Thigh.Upper"><apply> true </apply><weight> 1 </weight>
        </IKMarkerTask>
        <IKMarkerTask name="Sternum"><apply> false </apply><weight> 1 </weight></IKMarkerTask>
        <IKCoordinateTask name="subtalar_angle_r"><apply> true </apply><weight> 1000 </weight>
          <value_type> manual_value </value_type><value> 0 </value></IKCoordinateTask>
      </objects></IKTaskSet>
    </MarkerPlacer>
  </ScaleTool>
</OpenSimDocument>
"""


@pytest.mark.parametrize("entry, words", [
    ({"RTH1": "thigh_r"}, "marker 'RTH1': body 'thigh_r' is not a body of gait2392; valid "
                          "bodies are: pelvis, femur_r,"),
    ({"RPSI": {"body": "pelvis", "location": [-160, 40, 55]}},
     "marker 'RPSI': location [-160, 40, 55] is 173.9 m from the body's origin (a marker "
     "lies within 1.5 m of it): give metres, not mm"),
])
def test_a_body_map_refuses_unknown_bodies_and_locations_in_mm(tmp_path, entry, words):
    """A misspelt body was left out of the template as "outside the limb" (exit 0); a location
    in mm was blamed on the lab axes (a fitted scale of 0.00125)."""
    import json

    from limb.lab.names import read_body_map

    f = tmp_path / "map.json"
    f.write_text(json.dumps({"RASI": "pelvis", **entry}))
    with pytest.raises(ModelFileError) as exc:
        read_body_map(f)
    assert str(exc.value).startswith(f"{f}: {words}")


def test_markers_occluded_in_the_frames_chosen_are_not_called_absent(capsys) -> None:
    """ux11: 'none of the body map's markers ... is present in the trial' when all 17 were in
    the file, occluded in the frames of --time-range."""
    from limb.cli import main

    root = Path(__file__).resolve().parents[1]
    rc = main(["markers", "template", "--static",
               str(root / "tests" / "fixtures" / "opensim_c3d" / "test_walking.c3d"), "--bodies",
               str(root / "examples" / "lab" / "opensim_c3d_bodies.json"), "--time-range", "0",
               "0.05", "-o", "m.json"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "the body map's markers on the limb's bodies are in the file but never seen" in err
    assert "choose frames where they are seen (--time-range)" in err
