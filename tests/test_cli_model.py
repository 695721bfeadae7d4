import csv
import json
import re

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


def test_a_knee_fit_beyond_the_knee_or_a_four_bar_of_another_knee_is_refused(capsys, tmp_path):
    """ux11: fit-knee --range 0:200 fitted extrapolated knee functions (ACL 45.5 mm against
    24.6), build-model --fourbar took it, and the squat's knee contact came out 30 % low with
    every sample ok."""
    osim = "urdf/source/gait2392_thelen2003muscle.osim"
    assert main(["fit-knee", "--range", "0:200", "-o", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert "--range 0:200: flexion 0..200 deg is outside the knee's range in" in err
    assert "[-10, 120] deg" in err and not (tmp_path / "x.json").exists()
    # a four-bar whose tibia path is off by 3 mm RMS: its links are another knee's
    import numpy as np

    from limb.fourbar import FourBar
    from limb.osim import load_osim
    from offline_tables.knee_fit import fit_fourbar
    from offline_tables.model_build import knee_reference

    th = np.radians(np.arange(0.0, 121.0))
    ref = knee_reference(load_osim(osim), th)
    bent = fit_fourbar(th, ref + np.column_stack([0.004 * np.sin(th), 0.0 * th])).fourbar
    fb = tmp_path / "bent.json"
    fb.write_text(json.dumps({"fourbar": bent.to_dict()}))
    assert isinstance(bent, FourBar)
    assert main(["build-model", "--osim", osim, "--fourbar", str(fb), "-o",
                 str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err
    assert re.search(r"its tibia path departs from .* by RMS \d\.\d\d mm \(max \d\.\d\d mm; "
                     r"limit RMS 2 mm", err), err
    assert not (tmp_path / "m").exists()


def test_the_knee_functions_are_not_read_beyond_their_knots():
    """The Python path of the same fit (fit_knee_to_osim over 0-200 deg) extrapolated the
    knee's splines past their last knot (-120 deg of knee_angle_r) without a word."""
    from limb.errors import InputError
    from limb.osim import load_osim
    from offline_tables.model_build import fit_knee_to_osim

    osim = load_osim("urdf/source/gait2392_thelen2003muscle.osim")
    with pytest.raises(InputError, match=r"^flexion 0\.\.200 deg is outside the knee's functions "
                       r"in .*: their knots span flexion -120\.\.120 deg"):
        fit_knee_to_osim(osim, 0.0, 200.0)
    assert fit_knee_to_osim(osim, -10.0, 120.0).rms_error < 2e-3
