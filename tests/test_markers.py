from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import FIXTURES

from limb.errors import DataFileError, ModelFileError, UnknownNameError
from limb.io.trc import MarkerData
from limb.markers import (
    LIMB_BODIES,
    Marker,
    MarkerSet,
    check_marker_names,
    check_marker_scale,
    default_marker_set,
    load_marker_set,
    marker_distance_ratio,
    marker_set_from_osim,
    model_marker_set,
    read_ik_setup,
    read_opensim_marker_set,
)

S01 = FIXTURES / "subject01"


def test_from_osim_keeps_limb_markers_and_notes_the_rest():
    ms = marker_set_from_osim(S01 / "subject01_simbody.osim")
    assert len(ms) == 19
    assert set(ms.bodies) <= set(LIMB_BODIES)
    assert ms.marker("R.Knee.Lat").body == "femur_r"
    assert ms.marker("R.ASIS").location == pytest.approx((0.02342148, 0.03628304, 0.13084011))
    assert len(ms.notes) == 1
    assert ms.notes[0].startswith("20 markers on bodies outside the limb were dropped: ")
    assert "Sternum (torso)" in ms.notes[0] and "L.Heel (calcn_l)" in ms.notes[0]


def test_default_marker_set_is_gait2392_scale():
    ms = default_marker_set()
    assert len(ms) == 19
    assert ms.marker("R.Toe.Tip").location == (0.26, 0.005, 0.0)
    assert model_marker_set().names == ms.names


def test_roundtrip_and_hash(tmp_path):
    ms = default_marker_set()
    ms.save(tmp_path / "m.json")
    back = load_marker_set(tmp_path / "m.json")
    assert back == ms
    assert back.hash() == ms.hash()
    scaled = ms.scaled({"femur_r": (2.0, 2.0, 2.0)}, "x2")
    assert scaled.marker("R.Knee.Lat").location == (0.0, -0.808, 0.1)
    assert scaled.marker("R.ASIS").location == ms.marker("R.ASIS").location
    assert scaled.hash() != ms.hash()
    assert scaled.notes[-1] == "x2"


def test_bad_files(tmp_path):
    p = tmp_path / "m.json"
    p.write_text(json.dumps({"format": "limb-marker-set", "format_version": 9, "markers": []}))
    with pytest.raises(ModelFileError) as e:
        load_marker_set(p)
    assert str(e.value) == (f"{p}: not a marker set of format 'limb-marker-set' version 1 "
                            "(format='limb-marker-set', format_version=9)")
    p.write_text(json.dumps({"format": "limb-marker-set", "format_version": 1, "markers": [
        {"name": "X", "body": "humerus", "location": [0, 0, 0]}]}))
    with pytest.raises(ModelFileError, match="marker 'X' is on body 'humerus'; valid bodies are: "
                                             "pelvis, femur_r"):
        load_marker_set(p)
    with pytest.raises(ModelFileError, match="no marker set file"):
        load_marker_set(tmp_path / "absent.json")
    with pytest.raises(UnknownNameError, match="unknown marker 'R.Nose'"):
        default_marker_set().marker("R.Nose")
    with pytest.raises(ModelFileError, match="repeated marker names: A"):
        MarkerSet("x", (Marker("A", "pelvis", (0, 0, 0)), Marker("A", "pelvis", (0, 0, 1))))


def test_opensim_marker_set_xml(tmp_path):
    p = tmp_path / "ms.xml"
    p.write_text("""<?xml version="1.0"?><OpenSimDocument Version="20302"><MarkerSet name="s">
      <objects>
        <Marker name="R.Heel"><body> calcn_r </body><location> -0.02 0.02 0 </location></Marker>
        <Marker name="L.Heel"><body> calcn_l </body><location> -0.02 0.02 0 </location></Marker>
        <Marker name="R.ASIS"><socket_parent_frame>/bodyset/pelvis</socket_parent_frame>
          <location>0.02 0.03 0.128</location></Marker>
      </objects></MarkerSet></OpenSimDocument>""")
    ms = read_opensim_marker_set(p)
    assert ms.names == ("R.Heel", "R.ASIS")
    assert ms.marker("R.ASIS").body == "pelvis"
    assert ms.notes == ("1 markers on bodies outside the limb were dropped: L.Heel (calcn_l)",)


def test_ik_setup():
    s = read_ik_setup(S01 / "subject01_Setup_IK.xml")
    assert s.marker_weights["R.ASIS"] == 10.0
    assert s.marker_weights["R.Thigh.Upper"] == 1.0
    assert s.marker_weights["Top.Head"] == 0.1
    assert len(s.marker_weights) == 31
    assert s.coordinate_tasks["subtalar_angle_r"] == ("default_value", 0.0, 1000.0)
    assert s.time_range == (0.5, 2.5)
    assert s.model_file == "subject01_simbody.osim"


def test_missing_markers_message():
    with pytest.raises(DataFileError) as e:
        check_marker_names(["A", "B", "C"], ["A", "C2", "B"], "walk.trc")
    assert str(e.value) == ("walk.trc: missing markers: C; the marker set expects: A, B, C; the "
                            "file has: A, C2, B; fix: solve without them, flagged (allow_missing;"
                            " limb ik --allow-missing), or use a marker set that names this "
                            "file's markers (limb markers template; docs/markers.md)")


def _data(scale: float, units: str) -> MarkerData:
    ms = default_marker_set()
    pos = np.repeat(ms.locations[None], 3, axis=0) * scale
    return MarkerData(ms.names, np.arange(3) * 0.01, pos, units, 100.0, "static.trc")


def test_unit_mixup_detected():
    ms = default_marker_set()
    assert marker_distance_ratio(ms, ms.names, _data(1.0, "m").positions) == pytest.approx(1.0)
    assert check_marker_scale(ms, _data(1.1, "m")) == pytest.approx(1.1)
    with pytest.raises(DataFileError) as e:
        check_marker_scale(ms, _data(1000.0, "m"))
    assert str(e.value) == ("static.trc: distances between markers of one segment are 1000 times "
                            "the marker set's (allowed 0.4 to 2.5) with the file's declared units "
                            "'m': the file's unit field is likely wrong (mm vs m)")
    with pytest.raises(DataFileError, match="are 0.001 times"):
        check_marker_scale(ms, _data(1e-3, "mm"))


def test_build_model_writes_markers(tmp_path):
    from limb.model import LimbModel
    from offline_tables.model_build import build_model

    build_model(S01 / "subject01_simbody.osim", tmp_path)
    ms = model_marker_set(tmp_path)
    assert ms == marker_set_from_osim(S01 / "subject01_simbody.osim")
    LimbModel(tmp_path, floating_base=True)
    with pytest.raises(ModelFileError, match="has no markers.json"):
        model_marker_set(tmp_path / "nothing")
