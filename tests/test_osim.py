from pathlib import Path

import pytest

from limb.errors import ModelFileError
from limb.model import default_model_dir
from limb.osim import load_osim

GAIT = default_model_dir() / "source" / "gait2392_thelen2003muscle.osim"


def test_gait2392_contents():
    m = load_osim(GAIT)
    assert len(m.muscles) == 92
    assert m.bodies["femur_r"].mass == pytest.approx(9.3014)
    knee = m.joints["knee_r"]
    assert knee.coordinates == ("knee_angle_r",)
    assert [a.name for a in knee.axes][3] == "translation1"
    kinds = {p.kind for p in m.muscles["vas_lat_r"].points}
    assert kinds == {"fixed", "conditional", "moving"}
    semimem = m.muscles["semimem_r"].points[1]
    assert semimem.kind == "conditional" and semimem.coordinate == "knee_angle_r"
    assert semimem.range == pytest.approx((-0.558505, 0.174533))
    assert m.muscles["soleus_r"].max_isometric_force == pytest.approx(3549.0)


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.osim"
    p.write_text(text)
    return p


def test_malformed_xml_names_line(tmp_path):
    p = _write(tmp_path, '<OpenSimDocument Version="40000">\n<Model name="x">\n<BodySet>\n'
                         '</Model>\n')
    with pytest.raises(ModelFileError, match=r"malformed XML at line 4"):
        load_osim(p)


def test_bad_element_names_element_and_line(tmp_path):
    text = GAIT.read_text().replace(
        "<max_isometric_force>3549</max_isometric_force>",
        "<max_isometric_force>lots</max_isometric_force>", 1)
    p = _write(tmp_path, text)
    line = next(i for i, s in enumerate(text.splitlines(), 1) if ">lots<" in s)
    with pytest.raises(ModelFileError) as exc:
        load_osim(p)
    msg = str(exc.value)
    assert msg.endswith(f"bad.osim: <max_isometric_force> at line {line}: <max_isometric_force> "
                        "must hold numbers, got 'lots' (in muscle 'soleus_r')")


def test_missing_file():
    with pytest.raises(ModelFileError, match="no such model file"):
        load_osim("/nonexistent/model.osim")


def _gait2392():  # type: ignore[no-untyped-def]
    return load_osim(default_model_dir() / "source" / "gait2392_thelen2003muscle.osim")


def test_build_model_refuses_geometry_in_millimetres(tmp_path):
    """An .osim in millimetres (or one muscle's path points in mm) gave lengths of 100+ m and
    flipped moment arms, built and estimated without a word: build-model now refuses it in one
    line, before writing anything."""
    from dataclasses import replace

    from offline_tables.model_build import build_model

    osim = _gait2392()
    m = osim.muscles["rect_fem_r"]
    pts = tuple(replace(p, location=tuple(1000.0 * x for x in p.location)) for p in m.points)
    mm_one = replace(osim, muscles={**osim.muscles, "rect_fem_r": replace(m, points=pts)})
    out = tmp_path / "mm_one"
    with pytest.raises(ModelFileError, match=r"path point 'rect_fem_r-P1' of muscle 'rect_fem_r' "
                       r"\(on 'pelvis'\) is 10\d\.\d m from its body's origin; limb takes "
                       r"metres .*is the \.osim in millimetres\? Rescale it to metres$"):
        build_model(mm_one, out)
    assert not out.exists()
    hip = osim.joint_of_body("femur_r")
    par = replace(hip.parent, translation=tuple(1000.0 * x for x in hip.parent.translation))
    mm_joint = replace(osim, joints={**osim.joints, hip.name: replace(hip, parent=par)})
    with pytest.raises(ModelFileError, match=r"the frame of joint 'hip_r' in its parent "
                       r"'pelvis' is 127\.8 m from its body's origin"):
        build_model(mm_joint, out)
    lopt = replace(osim, muscles={**osim.muscles, "rect_fem_r": replace(
        m, optimal_fiber_length=1000.0 * m.optimal_fiber_length)})
    with pytest.raises(ModelFileError, match=r"muscle 'rect_fem_r''s optimal fibre length is "
                       r"114 m, outside \[0, 1\.5\] m"):
        build_model(lopt, out)
    assert not out.exists()


def test_build_model_refuses_a_leg_without_muscles(tmp_path):
    """Muscles not named *_r gave a model folder with 0 muscles, whose estimate ended in a
    numpy traceback; build-model refuses it, and a muscle set without muscles is refused at
    load."""
    import json
    from dataclasses import replace

    from limb.muscleset import load_muscle_set
    from offline_tables.model_build import build_model

    osim = _gait2392()
    renamed = {n[:-2] + "_x" if n.endswith("_r") else n: replace(m, name=n[:-2] + "_x")
               if n.endswith("_r") else m for n, m in osim.muscles.items()}
    with pytest.raises(ModelFileError, match=r"no muscle of the right leg: limb takes muscles "
                       r"named '\*_r' whose whole path lies on calcn_r, .*\(the model has 92 "
                       r"muscles: add_brev_l, .*rename the right leg's muscles"):
        build_model(replace(osim, muscles=renamed), tmp_path / "none")
    assert not (tmp_path / "none").exists()
    f = tmp_path / "muscles.json"
    d = json.loads((default_model_dir() / "muscles.json").read_text())
    d["muscles"] = []
    f.write_text(json.dumps(d))
    with pytest.raises(ModelFileError, match=r"muscles.json: the muscle set has no muscle; "
                       r"rebuild the model folder"):
        load_muscle_set(f)
