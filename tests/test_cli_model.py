import csv
import json

import numpy as np
import pytest

from limb.cli import main


def test_moment_arms_csv(tmp_path, paths):
    out = tmp_path / "out.csv"
    assert main(["moment-arms", "--coordinate", "knee_flexion", "--range", "0:120:5",
                 "--at", "hip_flexion=30", "-o", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    assert [float(r["angle_deg"]) for r in rows] == list(np.arange(0.0, 121.0, 5.0))
    assert "vas_lat_r_length_m" in rows[0] and "tib_ant_r_moment_arm_m" in rows[0]
    q = np.radians([30, 0, 0, 45, 0, 0])
    g = paths.at(q)
    k = paths.names.index("vas_lat_r")
    assert float(rows[9]["vas_lat_r_moment_arm_m"]) == pytest.approx(g.C[3, k], abs=1e-9)
    assert float(rows[9]["vas_lat_r_length_m"]) == pytest.approx(g.lengths[k], abs=1e-9)


def test_bad_coordinate_is_a_one_line_error(capsys, tmp_path):
    assert main(["moment-arms", "--coordinate", "knee", "-o", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("limb: error: unknown coordinate 'knee'; valid coordinates are: hip_flexion, "
                   "hip_adduction, hip_rotation, knee_flexion, ankle_dorsiflexion, "
                   "subtalar_inversion")
    assert main(["moment-arms", "--coordinate", "knee_flexion", "--range", "0:130:5",
                 "-o", str(tmp_path / "x.csv")]) == 2
    assert "(125 deg; range [-10, 120] deg)" in capsys.readouterr().err


def test_info_and_fit_knee(capsys, tmp_path):
    assert main(["info"]) == 0
    text = capsys.readouterr().out
    assert "knee_flexion" in text and "ACL femur A" in text and "tib_ant_r" in text
    out = tmp_path / "fb.json"
    assert main(["fit-knee", "--range", "0:120:1", "-o", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["rms_error_mm"] < 1.0
    assert 0.02 < d["fourbar"]["l_a"] < 0.05


def test_build_model_says_its_knee_fit_in_words(capsys, tmp_path):
    """It printed the fit as a raw Python dict ({'range_deg': [0.0, 119.99999999999999],
    ...})."""
    import re

    from limb.model import LimbModel, default_model_dir

    out = tmp_path / "m"
    assert main(["build-model", "--osim",
                 str(default_model_dir() / "source" / "gait2392_thelen2003muscle.osim"), "-o",
                 str(out)]) == 0
    line = capsys.readouterr().out.strip()
    assert re.fullmatch(
        rf"wrote model folder {re.escape(str(out))} \(knee kinematics: fourbar; four-bar "
        r"fitted to the knee's translations over 0-120 deg: RMS \d\.\d\d mm, max \d\.\d\d mm; "
        r"ACL \d\d\.\d mm, PCL \d\d\.\d mm\)", line), line
    assert LimbModel(out).n == 6
