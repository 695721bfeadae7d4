from __future__ import annotations

import re
from pathlib import Path

import ezc3d
import numpy as np
import pytest
from conftest import FIXTURES

from limb.cli import main
from limb.io.coordinates import coordinates_from_storage
from limb.io.storage import read_storage
from limb.io.trc import read_trc

S01 = FIXTURES / "subject01"


def _walk_c3d(path: Path) -> None:
    """subject01_walk1 markers (mm) written as a C3D file."""
    d = read_trc(S01 / "subject01_walk1.trc")
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [60]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(d.names)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    pts = np.ones((4, len(d.names), d.time.size))
    pts[:3] = np.transpose(d.positions * 1e3, (2, 1, 0))
    c["data"]["points"] = pts
    c.write(str(path))


@pytest.fixture(scope="module")
def subject(tmp_path_factory):
    out = tmp_path_factory.mktemp("subject")
    rc = main(["scale", "--model", "default", "--static", str(S01 / "subject01_static.trc"),
               "--mass", "72.6", "--time-range", "1", "2", "-o", str(out)])
    assert rc == 0
    return out


def test_scale_writes_a_loadable_subject(subject, capsys):
    from limb.model import LimbModel

    assert (subject / "calibration_report.txt").is_file()
    assert (subject / "markers.json").is_file()
    m = LimbModel(subject)
    assert m.n == 6


def test_ik_trc_and_c3d_agree_and_match_opensim(subject, tmp_path, capsys):
    mot = tmp_path / "ik.mot"
    rc = main(["ik", "--model", str(subject), "--markers", str(S01 / "subject01_walk1.trc"),
               "--setup", str(S01 / "subject01_Setup_IK.xml"), "-o", str(mot)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "IK of 121 frames with 15 markers" in out
    assert "not solved (too few markers): 0" in out
    st = read_storage(mot)
    assert st.in_degrees and st.labels[:3] == ("pelvis_tilt", "pelvis_list", "pelvis_rotation")
    q = coordinates_from_storage(st)
    ref = coordinates_from_storage(read_storage(FIXTURES / "opensim" /
                                                "subject01_walk1_ik_opensim46.mot"))
    rms = np.degrees(np.sqrt(np.mean((q - ref) ** 2, axis=0)))
    assert rms[3] < 1.5, rms  # knee
    # the estimate on the model the IK solved on is not told it is another (ux15 5: the IK's
    # floating-base URDF was compared with the estimate's fixed-base one), another model is
    from limb.model import LimbModel
    from limb.trial import ik_model_note

    assert ik_model_note(st, LimbModel(subject), str(subject)) is None
    assert ik_model_note(st, LimbModel()).startswith(
        "warning: the kinematics were solved by 'limb ik' on another model")
    c3d = tmp_path / "walk.c3d"
    _walk_c3d(c3d)
    mot2 = tmp_path / "ik2.mot"
    assert main(["ik", "--model", str(subject), "--markers", str(c3d), "--setup",
                 str(S01 / "subject01_Setup_IK.xml"), "-o", str(mot2)]) == 0
    q2 = coordinates_from_storage(read_storage(mot2))
    assert np.allclose(q2, q, atol=1e-6)


def test_ik_bad_input(subject, tmp_path, capsys):
    rc = main(["ik", "--model", str(subject), "--markers", str(S01 / "subject01_static.trc"),
               "-o", str(tmp_path / "x.mot")])
    assert rc == 0  # the static trial has every marker
    bad = tmp_path / "walk.txt"
    bad.write_text("x")
    assert main(["ik", "--model", str(subject), "--markers", str(bad), "-o",
                 str(tmp_path / "y.mot")]) == 2
    err = capsys.readouterr().err
    assert "unknown marker file type '.txt'; valid types are: .trc, .c3d" in err
    assert main(["ik", "--model", str(subject), "--markers", str(S01 / "subject01_walk1.trc"),
                 "-o", str(tmp_path / "z.mot")]) == 2
    err = capsys.readouterr().err
    assert "missing markers: R.Knee.Lat, R.Knee.Med, R.Ankle.Lat, R.Ankle.Med; the marker set " \
           "expects:" in err
    assert main(["ik", "--model", str(subject), "--markers", str(S01 / "subject01_walk1.trc"),
                 "--allow-missing", "-o", str(tmp_path / "z.mot")]) == 0
    assert main(["scale", "--model", "x.txt", "--static", "s.trc", "-o",
                 str(tmp_path / "s")]) == 2
    assert "must be 'default' or an OpenSim .osim file" in capsys.readouterr().err


def test_ik_that_solves_no_frame_is_refused(subject, tmp_path, capsys):
    """Markers named otherwise than the set's (a Vicon-style export): with --allow-missing
    every frame has too few markers; this wrote 121 all-NaN rows and exited 0 (and the
    estimate on them said "ok 0 of 151", exit 0). Now one line, nothing written."""
    from limb.io.trc import write_trc

    d = read_trc(S01 / "subject01_walk1.trc")
    renamed = tmp_path / "renamed.trc"
    write_trc(renamed, [f"V_{n.replace('.', '_')}" for n in d.names], d.time,
              d.positions)
    out = tmp_path / "ren.mot"
    capsys.readouterr()
    assert main(["ik", "--model", str(subject), "--markers", str(renamed), "--allow-missing",
                 "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"limb: error: {renamed}: no frame solved: every one of the "
                          f"{d.time.size} frames has too few of the marker set's markers (0 of "
                          "its ") and err.count("\n") == 1
    assert "(limb markers template)" in err and not out.exists()


def test_a_scaled_subjects_table_breakpoints_include_its_spline_knots(subject):
    """A scaled model wraps its moving path points' splines in OpenSim's MultiplierFunction;
    the table's knee nodes missed their knots (a subject table's vas_lat moment arm was off
    by 0.98 mm at full extension, 16 times the default table's worst). The knots are the
    shipped limb's."""
    from limb.functions import Multiplier
    from limb.model import LimbModel
    from offline_tables.table import breakpoints

    sub, base = LimbModel(subject), LimbModel()
    moving = [f for m in sub.muscles.muscles for p in m.points if p.kind == "moving"
              for f in (p.moving or ())]
    assert moving and any(isinstance(f, Multiplier) for f in moving)
    k = sub.knee_index
    got, want = breakpoints(sub)[k], breakpoints(base)[k]
    assert len(got) == len(want) >= 20
    assert np.allclose(got, want, atol=1e-12)


def test_ik_warns_of_frames_with_a_glitched_marker(subject, tmp_path, capsys):
    """A marker 0.3 m off in 10 frames (a mislabelled marker) gave angles written as good
    (ux10 5: knee off by up to 23 deg with one IK message about scaling)."""
    from limb.io.trc import write_trc

    d = read_trc(S01 / "subject01_walk1.trc")
    P = d.positions.copy()
    P[40:50, d.names.index("R.Heel")] += [0.3, 0.0, 0.0]
    write_trc(tmp_path / "g.trc", d.names, d.time, P)
    capsys.readouterr()
    assert main(["ik", "--model", str(subject), "--markers", str(tmp_path / "g.trc"),
                 "--allow-missing", "-o", str(tmp_path / "g.mot")]) == 0
    out = capsys.readouterr().out
    assert ("warning: 10 frames have a marker 50 mm or more off the model, over 3 times the "
            "trial's median worst") in out and f"the first at t = {d.time[40]:.6g} s" in out
    assert main(["ik", "--model", str(subject), "--markers", str(S01 / "subject01_walk1.trc"),
                 "--allow-missing", "-o", str(tmp_path / "ok.mot")]) == 0
    assert "frames have a marker" not in capsys.readouterr().out


def test_scale_says_the_body_mass_it_wrote(tmp_path, capsys):
    """ux11: without --mass the subject's body mass (79.9 kg for subject01's 72.6) was only
    in the files; it sets every _BW column downstream."""
    rc = main(["scale", "--model", "default", "--static", str(S01 / "subject01_static.trc"),
               "--time-range", "1", "2", "-o", str(tmp_path / "s")])
    assert rc == 0
    out = capsys.readouterr().out
    assert re.search(r"^body mass \d+\.?\d* kg \(the generic model's masses scaled by the "
                     r"segments' sizes; give the subject's with --mass", out, re.M), out
