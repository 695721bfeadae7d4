"""Tests of limb.app.commands.ankle: identify and predict end to end on the bundled walk36."""

from __future__ import annotations

import numpy as np
import pytest

from limb.ankle.paramfile import load_params
from limb.cli import main
from limb.io.storage import read_storage


def test_identify_then_predict(tmp_path, capsys):
    params = tmp_path / "ankle_params.json"
    png = tmp_path / "fit.png"
    rc = main(["ankle", "identify", "--walk36", "--window", "20:21.5", "--method", "cmaes",
               "--max-evaluations", "300", "--seed", "2", "-o", str(params), "--plot", str(png)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "cmaes: fit RMSE" in out and "300 evaluations" in out
    p, geo, info = load_params(params)
    assert info["window_s"] == [20.0, 21.5] and info["parameter_space"] == "standard"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    torque = tmp_path / "torque.sto"
    rc = main(["ankle", "predict", "--params", str(params), "--walk36", "-o", str(torque)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "vs ID moment low-passed at 10 Hz: all: RMSE" in out and "stance:" in out
    s = read_storage(torque)
    assert s.labels == ("ankle_angle_r_moment", "subtalar_angle_r_moment", "tib_ant_r_force",
                        "soleus_r_force", "med_gas_r_force", "lat_gas_r_force", "flags")
    assert np.all(s.column("flags") == 0) and "inputs: ok 6097 of 6097" in out
    assert any(c.startswith("geometry fitted over: ankle_dorsiflexion -50..40 deg")
               for c in s.comments)
    assert s.time.size == 6097 and np.all(np.isfinite(s.data))
    assert np.all(s.data[:, 2:6] >= 0)
    assert p.name == "cmaes"


def test_bad_input_is_processed_flagged_or_with_strict_a_typed_error(tmp_path, capsys):
    """A NaN and an envelope above 1 (a running trial's 1.0039) in the EMG, and an ankle
    angle beyond the geometry's range: predict processes the trial, flags and counts those
    samples (summary line, header, flags column); --strict refuses it naming the value."""
    from limb.ankle.trial import bundled_walk36
    from limb.io.storage import write_storage

    files = bundled_walk36()
    src = read_storage(files["emg"])
    data = np.array(src.data)
    data[50, src.labels.index("soleus_r")] = np.nan
    data[60, src.labels.index("tib_ant_r")] = 1.0039
    bad = tmp_path / "emg.sto"
    write_storage(bad, src.labels, src.time, data, name="emg")
    kin = read_storage(files["kinematics"])
    kd = np.array(kin.data)
    kd[70, kin.labels.index("ankle_angle_r")] = 45.0  # beyond the model's 40 deg
    badk = tmp_path / "ik.mot"
    write_storage(badk, kin.labels, kin.time, kd, name="ik", in_degrees=kin.in_degrees)
    params = tmp_path / "p.json"
    rc = main(["ankle", "identify", "--walk36", "--window", "20:21", "--method", "cmaes",
               "--max-evaluations", "60", "--emg", str(bad), "--kinematics", str(badk),
               "-o", str(params)])
    out = capsys.readouterr().out
    assert rc == 0
    assert ("inputs: ok 6094 of 6097, emg_nan 1, emg_above_max 1, angle_out_of_range 1"
            in out)
    torque = tmp_path / "t.sto"
    rc = main(["ankle", "predict", "--params", str(params), "--walk36", "--emg", str(bad),
               "--kinematics", str(badk), "-o", str(torque)])
    out = capsys.readouterr().out
    assert rc == 0 and "inputs: ok 6094 of 6097" in out
    s = read_storage(torque)
    fl = s.column("flags")
    assert fl[50] == 1 and fl[60] == 4 and fl[70] == 8 and np.count_nonzero(fl) == 3
    assert np.all(np.isfinite(s.data))
    assert any(c.startswith("flag counts: ok 6094 of 6097") for c in s.comments)
    rc = main(["ankle", "predict", "--params", str(params), "--walk36", "--emg", str(bad),
               "--strict", "-o", str(tmp_path / "t2.sto")])
    assert rc == 2
    err = capsys.readouterr().err
    assert err == ("limb: error: EMG column 'tib_ant_r' = 1.0039 at t = 0.6 s is above the "
                   "maximum 1 (allowed range [0, 1]; 1 samples)\n")
    with pytest.raises(SystemExit):
        main(["ankle", "identify", "--walk36", "--window", "5:2", "-o", "x.json"])


def test_identify_with_another_geometry_table(tmp_path, capsys):
    from pathlib import Path

    table = Path(__file__).parent / "fixtures" / "opensim" / "ankle_muscle_lengths.csv"
    params = tmp_path / "p.json"
    rc = main(["ankle", "identify", "--walk36", "--geometry", str(table), "--method", "ga",
               "--population", "10", "--generations", "2", "--window", "20:21",
               "-o", str(params)])
    assert rc == 0
    assert "ga: fit RMSE" in capsys.readouterr().out
    _, geo, info = load_params(params)
    assert geo.coordinates == ("ankle_dorsiflexion", "knee_flexion")  # no subtalar sweep
    assert info["evaluations"] == 20
    torque = tmp_path / "t.sto"
    assert main(["ankle", "predict", "--params", str(params), "--walk36", "-o",
                 str(torque)]) == 0
    assert read_storage(torque).labels[0] == "ankle_angle_r_moment"
    assert "subtalar_angle_r_moment" not in read_storage(torque).labels


def test_a_negated_moment_is_fitted_with_a_warning_on_its_sign(tmp_path, capsys):
    """ux18 4: a negated inverse-dynamics moment fitted at r -0.85 without a word."""
    from limb.ankle.trial import bundled_walk36
    from limb.io.storage import read_storage, write_storage

    p = bundled_walk36()
    m = read_storage(p["moments"])
    neg = tmp_path / "id_neg.sto"
    write_storage(neg, m.labels, m.time, -m.data, name="id")
    rc = main(["ankle", "identify", "--emg", str(p["emg"]), "--kinematics",
               str(p["kinematics"]), "--moments", str(neg), "--grf", str(p["grf"]),
               "--window", "20:21.5", "--method", "cmaes", "--max-evaluations", "200",
               "--seed", "2", "-o", str(tmp_path / "neg.json")])
    out = capsys.readouterr().out
    assert rc == 0
    said = [ln for ln in out.splitlines() if ln.startswith("warning: the fitted moment ")]
    assert len(said) == 1 and "negate the moments column" in said[0], out
    assert ("is constant" in said[0]) or ("anti-correlates" in said[0])
    rc = main(["ankle", "identify", "--walk36", "--window", "20:21.5", "--method", "cmaes",
               "--max-evaluations", "200", "--seed", "2", "-o", str(tmp_path / "ok.json")])
    assert rc == 0 and "warning: the fitted moment" not in capsys.readouterr().out
