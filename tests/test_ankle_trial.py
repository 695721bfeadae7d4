"""Tests of limb.ankle.trial: loading, alignment, filter and scores."""

from __future__ import annotations

import numpy as np
import pytest

from limb.ankle.trial import bundled_walk36, load_trial, lowpass, phase_scores, scores
from limb.errors import DataFileError
from limb.io.storage import read_storage, write_storage

COORDS = ("ankle_dorsiflexion", "knee_flexion", "subtalar_inversion")


def test_bundled_walk36_loads_aligned():
    p = bundled_walk36()
    t = load_trial(p["emg"], p["kinematics"], COORDS, moments=p["moments"], grf=p["grf"])
    assert t.rate_hz == pytest.approx(100.0)
    assert t.time.size == 6097 and t.emg.shape == (6097, 4)
    assert t.q_labels == ("ankle_angle_r", "knee_angle_r", "subtalar_angle_r")
    k = read_storage(p["kinematics"]).column("knee_angle_r")
    np.testing.assert_allclose(t.q[:, 1], -np.radians(k))  # knee flexion positive
    assert 0.6 < t.stance.mean() < 0.75
    assert t.window(19, 24).sum() == 501


def test_time_mismatch_and_missing_column(tmp_path):
    p = bundled_walk36()
    s = read_storage(p["emg"])
    short = tmp_path / "emg.sto"
    write_storage(short, s.labels, s.time[:100], s.data[:100], name="emg")
    with pytest.raises(DataFileError, match="time bases differ"):
        load_trial(short, p["kinematics"], COORDS)
    with pytest.raises(DataFileError, match="missing column 'glut_max1_r'"):
        load_trial(p["emg"], p["kinematics"], COORDS, muscles=("glut_max1_r",))


def test_lowpass_and_scores():
    fs = 100.0
    t = np.arange(1000) / fs
    slow = np.sin(2 * np.pi * 1.0 * t)
    fast = 0.5 * np.sin(2 * np.pi * 30.0 * t)
    y = lowpass(slow + fast, fs)
    assert np.max(np.abs(y[100:-100] - slow[100:-100])) < 0.01
    sc = scores(slow, slow + 0.1)
    assert sc.rmse == pytest.approx(0.1) and sc.r == pytest.approx(1.0)
    st = t < 5
    ph = phase_scores(slow, slow, st)
    assert set(ph) == {"all", "stance", "swing"} and ph["swing"].n == 500


def test_emg_in_volts_and_moments_in_n_mm_are_refused(tmp_path):
    """ux18 3, 4: EMG in volts was predicted as "ok 6097 of 6097"; ankle moments in N mm were
    fitted (RMSE 36515 "N m") and a parameter file written."""
    p = bundled_walk36()
    s = read_storage(p["emg"])
    volts = tmp_path / "emg_V.sto"
    write_storage(volts, s.labels, s.time, s.data * 1e-3, name="emg")
    with pytest.raises(DataFileError) as e:
        load_trial(volts, p["kinematics"], COORDS)
    top = float(np.nanmax(np.abs(s.data[:, [s.labels.index(m) for m in
                                            ("tib_ant_r", "soleus_r", "med_gas_r",
                                             "lat_gas_r")]]))) * 1e-3
    assert str(e.value) == (
        f"{volts}: the EMG envelopes peak at {top:.3g} (every channel below 0.01): no signal, "
        "or not normalised (volts?); normalise each channel by its maximum (e.g. an MVC) to "
        "[0, 1]")
    m = read_storage(p["moments"])
    nmm = tmp_path / "id_Nmm.sto"
    write_storage(nmm, m.labels, m.time, m.data * 1e3, name="id")
    peak = float(np.nanmax(np.abs(m.column("ankle_angle_r_moment")))) * 1e3
    with pytest.raises(DataFileError) as e:
        load_trial(p["emg"], p["kinematics"], COORDS, moments=nmm)
    assert str(e.value) == (
        f"{nmm}: ankle_angle_r_moment reaches {peak:.6g} N m, above the 1000 N m a leg's "
        "joint can make: moments in N mm? divide them by 1000")
    # the bundled files themselves pass
    assert load_trial(p["emg"], p["kinematics"], COORDS, moments=p["moments"]).moment.size


def test_an_emg_spanning_the_kinematics_on_another_clock_is_resampled(tmp_path):
    """ux18 8: a 1 kHz EMG was refused ("time bases differ"); one that spans the kinematics
    is interpolated onto their times (the 100 Hz original's values at 100 Hz), said in a
    note. One that does not span them is still refused, naming both; a time in ms is named."""
    p = bundled_walk36()
    s = read_storage(p["emg"])
    t_hi = np.arange(0.0, s.time[-1] + 1e-9, 0.001)
    cols = [np.interp(t_hi, s.time, s.data[:, j]) for j in range(s.data.shape[1])]
    hi = tmp_path / "emg_1k.sto"
    write_storage(hi, s.labels, t_hi, np.column_stack(cols), name="emg")
    base = load_trial(p["emg"], p["kinematics"], COORDS, moments=p["moments"], grf=p["grf"])
    t = load_trial(hi, p["kinematics"], COORDS, moments=p["moments"], grf=p["grf"])
    assert base.notes == ()
    assert np.array_equal(t.time, base.time) and t.rate_hz == pytest.approx(100.0)
    np.testing.assert_allclose(t.emg, base.emg, atol=1e-9)
    assert t.notes == (f"the EMG ({hi}, 1000 Hz, 0..{t_hi[-1]:.6g} s) linearly resampled onto "
                       "the kinematics' times (100 Hz, 0..60.96 s)",)
    part = tmp_path / "emg_part.sto"
    keep = (s.time >= 20.0) & (s.time <= 30.0)
    write_storage(part, s.labels, s.time[keep], s.data[keep], name="emg")
    with pytest.raises(DataFileError, match=r"^time bases differ: .*emg_part\.sto has 1001 "
                       r"rows 20\.\.30 s, .*resample them to one time column"):
        load_trial(part, p["kinematics"], COORDS)
    ms = tmp_path / "emg_ms.sto"
    write_storage(ms, s.labels, s.time * 1000.0, s.data, name="emg")
    with pytest.raises(DataFileError, match=r"emg_ms\.sto's time looks like milliseconds: "
                       r"give it in seconds"):
        load_trial(ms, p["kinematics"], COORDS)
