from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURES
from lab_synthetic import Z_UP, walk, write

from limb.cli import main
from limb.errors import DataFileError
from limb.io.c3d import read_c3d
from limb.io.loads import read_external_loads, select_foot_loads
from limb.io.storage import read_storage
from limb.io.trc import read_trc
from limb.lab.trial import import_c3d
from limb.markers import default_marker_set
from limb.model import LimbModel
from online.ik import MarkerIK

REAL = FIXTURES / "opensim_c3d" / "test_walking.c3d"


@pytest.fixture(scope="module")
def syn():
    return walk()


@pytest.fixture(scope="module")
def files(syn, tmp_path_factory):
    d = tmp_path_factory.mktemp("lab")
    out = {"zup": d / "walk_zup.c3d", "yup": d / "walk_yup.c3d"}
    write(out["zup"], syn, Z_UP)
    write(out["yup"], syn, np.eye(3))
    return out


def test_z_up_trial_gives_the_opensim_frame_ik_and_loads(syn, files, tmp_path) -> None:
    a = import_c3d(files["zup"])            # lab axes found: X=-y,Y=z,Z=-x
    b = import_c3d(files["yup"], lab_axes="none")
    assert np.array_equal(a.axes.rotation, Z_UP) and a.axes.how == "auto"
    assert np.array_equal(b.axes.rotation, np.eye(3))
    pa = a.write(tmp_path / "a", plots=False)
    pb = b.write(tmp_path / "b", plots=False)
    ma, mb = read_trc(pa["markers"]), read_trc(pb["markers"])
    model = LimbModel(floating_base=True)
    ik = MarkerIK(model, default_marker_set())
    qa = ik.solve(ma).q
    qb = ik.solve(mb).q
    names = default_marker_set().names
    exact = ma.select(names)
    exact = type(exact)(names, syn.time, syn.markers[:, :len(names)], "m", 100.0, "exact")
    q0 = ik.solve(exact).q
    ok = np.isfinite(q0).all(axis=1)
    assert ok.sum() == syn.time.size
    rot = [i for i, c in enumerate(model.coordinates) if not c.endswith(("_tx", "_ty", "_tz"))]
    assert np.max(np.abs(np.degrees(qa - qb)[:, rot])) <= 0.01
    assert np.max(np.abs(np.degrees(qa - q0)[:, rot])) <= 0.01
    assert np.max(np.abs(np.degrees(qa[:, rot] - syn.q[:, rot]))) < 0.01  # the generating pose
    # the loads files: equal, and read back through the ExternalLoads XML as limb estimate does
    la, _ = select_foot_loads(None, pa["loads_xml"], "calcn_r")
    lb, _ = select_foot_loads(pb["loads"], pb["loads_xml"], "calcn_r")
    assert la is not None and lb is not None
    assert np.max(np.abs(la.force - lb.force)) <= 1e-6
    assert np.max(np.abs(la.moment_about_origin() - lb.moment_about_origin())) <= 1e-6
    F, cop, T = syn.loads["right"]
    on = F[:, 1] > 20.0
    assert np.max(np.abs(la.force[on] - F[on])) < 2e-3
    spec = read_external_loads(pa["loads_xml"])
    assert spec.bodies == ("calcn_r", "calcn_l") and spec.datafile == "walk_zup_loads.mot"
    left, _ = select_foot_loads(None, pa["loads_xml"], "calcn_l")
    assert left is not None and left.columns[0] == "1_ground_force_vx"


def test_emg_envelopes_peak_and_mvc(files, tmp_path) -> None:
    emg_map = {"EMG1": "tib_ant_r", "EMG2": "soleus_r"}
    t = import_c3d(files["zup"], emg_map=emg_map)
    e = t.emg
    assert e is not None and e.muscles == ("tib_ant_r", "soleus_r")
    assert e.values.shape == (t.markers.time.size, 2)
    assert np.allclose(e.values.max(axis=0), 1.0, atol=0.02)  # the trial's peak (sampled)
    assert e.normalisation == "the trial's own peak per channel (no MVC trial given)"
    mvc = import_c3d(files["yup"], emg_map=emg_map, mvc=files["zup"])
    assert mvc.emg is not None
    assert mvc.emg.normalisation.startswith("the MVC trial walk_zup.c3d")
    np.testing.assert_allclose(mvc.emg.values, e.values, atol=1e-12)  # same channels
    paths = t.write(tmp_path, plots=False)
    st = read_storage(paths["emg"])
    assert st.labels == ("tib_ant_r", "soleus_r")
    np.testing.assert_allclose(st.time, t.markers.time)
    with pytest.raises(DataFileError) as err:
        import_c3d(files["zup"], emg_map={"EMG9": "x"})
    assert str(err.value) == (f"{files['zup']}: EMG channels EMG9 are not in the file; its "
                              "analog channels are: Fx1, Fy1, Fz1, Mx1, My1, Mz1, Fx2, Fy2, Fz2, "
                              "Mx2, My2, Mz2, Fx3, Fy3, Fz3, Mx3, My3, Mz3, EMG1, EMG2")


def test_cli_lab_import_smoke(files, tmp_path, capsys) -> None:
    emg = tmp_path / "emg.json"
    emg.write_text(json.dumps({"EMG1": "tib_ant_r"}))
    rc = main(["lab", "import", str(files["zup"]), "-o", str(tmp_path / "out"), "--emg-map",
               str(emg)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "lab axes (auto): X=-y,Y=z,Z=-x" in out
    assert "plate 1 0.155-0.645 s -> right foot" in out
    for f in ("walk_zup.trc", "walk_zup_loads.mot", "walk_zup_loads.xml", "walk_zup_emg.sto",
              "walk_zup_report.txt", "walk_zup_report.json", "walk_zup_report.png"):
        assert (tmp_path / "out" / f).is_file(), f
    rep = json.loads((tmp_path / "out" / "walk_zup_report.json").read_text())
    assert rep["axes"]["spec"] == "X=-y,Y=z,Z=-x"
    assert rep["plates"][0]["contacts"][0]["foot"] == "right"
    with pytest.raises(SystemExit) as ex:  # argparse: usage line, one error line, exit 2
        main(["lab", "import", str(files["zup"]), "-o", str(tmp_path / "x"), "--lab-axes",
              "X=x,Y=x"])
    assert ex.value.code == 2
    err = capsys.readouterr().err
    assert err.strip().endswith("lab axes 'X=x,Y=x': lab axis x is used twice; each OpenSim "
                                "axis needs its own lab axis, e.g. 'X=-y,Y=z,Z=-x' (OpenSim's X "
                                "forward, Y up, Z right, each a signed lab axis)")


def test_real_vicon_file(tmp_path) -> None:
    bodies = Path(__file__).resolve().parents[1] / "examples" / "lab" / "opensim_c3d_bodies.json"
    from limb.lab.names import read_body_map

    t = import_c3d(REAL, body_map=read_body_map(bodies))
    assert t.axes.spec == "X=-x,Y=z,Z=y"
    assert t.axes.reasons[0].startswith("up: +z (normal of the 2 plates' surfaces")
    assert t.axes.reasons[1].startswith("forward: -x (the pelvis markers")
    assert t.loads is not None
    p1, p2 = t.loads.plates
    assert p1.sign == 1.0 and p2.sign == 1.0  # ezc3d gives the reaction on the foot
    (c1,), (c2,) = p1.contacts, p2.contacts
    assert (c1.foot, c2.foot) == ("left", "right")
    assert c1.partial.startswith("LCAL lies 0.14 m outside plate 1") and not c2.partial
    assert t.loads.loaded_fraction("right") == pytest.approx(0.187, abs=0.001)
    assert t.loads.loaded_fraction("left") == pytest.approx(0.161, abs=0.001)
    assert 900.0 < t.loads.feet["right"].force[:, 1].max() < 1000.0
    # raw ezc3d values during right support point up (the sign note of limb.io.c3d)
    fz = read_c3d(REAL).force_plates[1].force[:, 2]
    assert fz.max() > 900.0 and fz.min() > -30.0
    # ux15 4: the partial contact reaches the loads file's header and the estimate's notes
    from limb.io.loads import select_foot_loads

    paths = t.write(tmp_path / "w", plots=False)
    _, left = select_foot_loads(paths["loads"], paths["loads_xml"], "calcn_l")
    said = [n for n in left if n.startswith("warning: the left foot is only partly on plate 1 ")]
    assert len(said) == 1 and "(LCAL lies 0.14 m outside plate 1" in said[0]
    assert said[0].endswith("its load there is the plate's share only (limb lab import) (the "
                            "loads file's header)")
    _, right = select_foot_loads(paths["loads"], paths["loads_xml"], "calcn_r")
    assert not [n for n in right if n.startswith("warning: ")]


def test_a_centre_of_pressure_off_its_plate_is_said_so(tmp_path) -> None:
    """The real walk with plate 1's My channel shifted by 0.4 m x Fz (a miswired or
    miscalibrated moment): its centre of pressure leaves the plate, and the contact is left
    unassigned for that reason (it was "both feet on the plate")."""
    import ezc3d

    from limb.lab.names import read_body_map

    bodies = Path(__file__).resolve().parents[1] / "examples" / "lab" / "opensim_c3d_bodies.json"
    c = ezc3d.c3d(str(REAL))
    a = c["data"]["analogs"]
    a[0, 4, :] = a[0, 4, :] + 400.0 * a[0, 2, :]  # My [N mm] += 0.4 m x Fz
    c["data"]["analogs"] = a
    bad = tmp_path / "cop_out.c3d"
    c.write(str(bad))
    t = import_c3d(bad, body_map=read_body_map(bodies))
    assert t.loads is not None
    (c1,) = t.loads.plates[0].contacts
    assert c1.foot == "" and "outside plate 1 (median over the contact): no foot can press " \
        "there; check the plate's moment channels" in c1.reason
    (c2,) = t.loads.plates[1].contacts
    assert c2.foot == "right"


def test_real_vicon_walk_through_template_scale_ik_estimate(tmp_path, capsys) -> None:
    """The walk of test_walking.c3d with a marker set built from its own markers."""
    bodies = Path(__file__).resolve().parents[1] / "examples" / "lab" / "opensim_c3d_bodies.json"
    d = tmp_path / "tw"
    assert main(["lab", "import", str(REAL), "--bodies", str(bodies), "-o", str(d),
                 "--no-plots"]) == 0
    trc = str(d / "test_walking.trc")
    window = ["--time-range", "1.89", "1.93"]  # right mid-stance
    assert main(["markers", "template", "--static", trc, *window, "--bodies", str(bodies),
                 "-o", str(d / "markers.json")]) == 0
    assert main(["scale", "--marker-set", str(d / "markers.json"), "--static", trc, *window,
                 "--measurement", "pelvis=RASI-LASI,RASI-RPSI,LASI-LPSI:pelvis",
                 "--measurement", "foot=RCAL-RMT1:calcn_r,toes_r", "--hold", "pelvis_list=0",
                 "-o", str(d / "subject")]) == 0
    assert main(["ik", "--model", str(d / "subject"), "--markers", trc, "-o",
                 str(d / "ik.mot")]) == 0
    out = capsys.readouterr().out
    assert "IK of 806 frames with 17 markers" in out
    assert main(["estimate", "--model", str(d / "subject"), "--kinematics", str(d / "ik.mot"),
                 "--loads-xml", str(d / "test_walking_loads.xml"), "--solver", "dual", "-o",
                 str(d / "forces.sto")]) == 0
    st = read_storage(d / "forces.sto")
    stance = (st.time >= 1.647) & (st.time <= 2.249)  # the right foot on plate 2
    kc = st.column("knee_contact_normal_N")[stance]
    assert np.isfinite(kc).all() and np.all(st.column("flags")[stance] == 0)
    assert 2000.0 < kc.max() < 4000.0, kc.max()  # about 2.9 kN at the loading response
    knee = -read_storage(d / "ik.mot").column("knee_angle_r")
    assert -5.0 < np.nanmin(knee) and np.nanmax(knee) < 85.0  # walking: swing peak 76 deg
