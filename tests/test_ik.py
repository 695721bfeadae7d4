from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import FIXTURES

from limb.errors import DataFileError, InputError
from limb.io.coordinates import coordinates_from_storage
from limb.io.storage import read_storage
from limb.io.trc import MarkerData, read_trc
from limb.markers import default_marker_set, model_marker_set, read_ik_setup
from limb.model import LimbModel
from online.ik import IKFlags, IKOptions, MarkerIK, _zxy_angles, kabsch

S01 = FIXTURES / "subject01"


@pytest.fixture(scope="module")
def floating():
    return LimbModel(floating_base=True)


@pytest.fixture(scope="module")
def subject01(tmp_path_factory):
    from offline_tables.model_build import build_model

    d = tmp_path_factory.mktemp("s01")
    build_model(S01 / "subject01_simbody.osim", d)
    return d


def _trajectory(model: LimbModel, n: int = 40) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    q = np.zeros((n, model.n))
    amp = {"pelvis_tilt": 0.1, "pelvis_list": 0.05, "pelvis_rotation": 0.1, "pelvis_tx": 0.5,
           "hip_flexion": 0.5, "hip_adduction": 0.1, "hip_rotation": 0.15, "knee_flexion": 0.5,
           "ankle_dorsiflexion": 0.2, "subtalar_inversion": 0.1}
    for c, a in amp.items():
        q[:, model.coordinate_index(c)] = a * np.sin(2 * np.pi * t[:, 0] + len(c))
    q[:, model.coordinate_index("pelvis_ty")] = 0.95
    q[:, model.knee_index] += 0.7
    return q


def test_kabsch_and_angles():
    rng = np.random.default_rng(0)
    a, b, c = 0.3, -0.2, 0.5
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
    Ry = np.array([[math.cos(c), 0, math.sin(c)], [0, 1, 0], [-math.sin(c), 0, math.cos(c)]])
    R = Rz @ Rx @ Ry
    assert _zxy_angles(R) == pytest.approx((a, b, c))
    p = rng.normal(size=(5, 3))
    y = p @ R.T + np.array([1.0, 2.0, 3.0])
    R2, t2 = kabsch(p, y)
    assert np.allclose(R2, R) and np.allclose(t2, [1, 2, 3])


def test_synthetic_exact_recovery(floating):
    ik = MarkerIK(floating, default_marker_set())
    Q = _trajectory(floating)
    Y = np.array([ik.marker_positions(q) for q in Q])
    for f in range(Q.shape[0]):
        fr = ik.solve_frame(Y[f])
        assert fr.flags == IKFlags.OK
        assert np.max(np.abs(fr.q - Q[f])) < 1e-4
        assert fr.rms_error < 1e-5


def test_synthetic_noise_and_dropouts(floating):
    ms = default_marker_set()
    ik = MarkerIK(floating, ms)
    Q = _trajectory(floating, 60)
    rng = np.random.default_rng(1)
    Y = np.array([ik.marker_positions(q) for q in Q]) + rng.normal(0, 0.001, (60, len(ms), 3))
    drop = rng.random((60, len(ms))) < 0.1
    Y[drop] = np.nan
    data = MarkerData(ik.marker_names, np.arange(60) / 60, Y, "m", 60.0, "synthetic")
    res = ik.solve(data)
    ok = (res.flags & IKFlags.TOO_FEW_MARKERS) == 0
    assert ok.sum() >= 55
    assert np.all((res.flags[drop.any(axis=1)] & IKFlags.MISSING_MARKERS) != 0)
    assert np.all(np.isnan(res.q[~ok]))
    err = np.degrees(np.abs(res.q[ok] - Q[ok]))
    for c in ("hip_flexion", "hip_adduction", "knee_flexion", "ankle_dorsiflexion"):
        j = floating.coordinate_index(c)
        assert np.sqrt(np.mean(err[:, j] ** 2)) < 1.0, c
    j = floating.coordinate_index("pelvis_tx")
    assert np.max(np.abs(res.q[ok, j] - Q[ok, j])) < 0.003
    assert np.nanmax(res.rms_error) < 0.003


def test_too_few_markers_is_flagged_not_guessed(floating):
    ms = default_marker_set()
    ik = MarkerIK(floating, ms)
    Q = _trajectory(floating, 5)
    Y = np.array([ik.marker_positions(q) for q in Q])
    Y[2, 3:] = np.nan  # only the three pelvis markers left: the leg is undetermined
    Y[3, :3] = np.nan  # no pelvis marker: with the thigh markers the pelvis is undetermined
    Y[3, 4:] = np.nan
    res = ik.solve(MarkerData(ik.marker_names, np.arange(5) * 0.01, Y, "m", 100.0))
    assert res.flags[2] & IKFlags.TOO_FEW_MARKERS and res.flags[3] & IKFlags.TOO_FEW_MARKERS
    assert np.all(np.isnan(res.q[2:4]))
    assert res.flags[4] == IKFlags.OK
    assert np.max(np.abs(res.q[4] - Q[4])) < 1e-4
    assert ik.solve_frame(np.full((len(ms), 3), np.nan)).flags & IKFlags.TOO_FEW_MARKERS
    # a marker set that cannot determine the leg at all: flagged even with every marker present
    pelvis_only = MarkerIK(floating, ms.on_bodies(["pelvis", "femur_r"]))
    fr = pelvis_only.solve_frame(pelvis_only.marker_positions(Q[0]))
    assert fr.flags == IKFlags.TOO_FEW_MARKERS and np.all(np.isnan(fr.q))


def test_missing_and_renamed_markers(floating):
    ms = default_marker_set()
    ik = MarkerIK(floating, ms)
    Y = ik.marker_positions(_trajectory(floating, 1)[0])[None]
    names = list(ik.marker_names)
    names[names.index("R.Heel")] = "RHEE"
    data = MarkerData(tuple(names), [0.0], Y, "m", 100.0, "walk.trc")
    with pytest.raises(DataFileError) as e:
        ik.solve(data)
    assert str(e.value) == (
        "walk.trc: missing markers: R.Heel; the marker set expects: "
        + ", ".join(ik.marker_names) + "; the file has: " + ", ".join(names)
        + "; fix: solve without them, flagged (allow_missing; limb ik --allow-missing), or use a "
        "marker set that names this file's markers (limb markers template; docs/markers.md)")
    res = ik.solve(data, allow_missing=True)
    assert res.flags[0] == IKFlags.MISSING_MARKERS
    with pytest.raises(InputError, match=r"must have shape \(19, 3\)"):
        ik.solve_frame(np.zeros((3, 3)))


def test_unit_mixup_is_refused(floating):
    ik = MarkerIK(floating, default_marker_set())
    Y = ik.marker_positions(_trajectory(floating, 1)[0])[None] * 1000.0  # mm labelled as m
    with pytest.raises(DataFileError, match="declared units 'm'"):
        ik.solve(MarkerData(ik.marker_names, [0.0], Y, "m", 100.0, "walk.trc"))


def test_joint_limits_hold(floating):
    ik = MarkerIK(floating, default_marker_set())
    q = _trajectory(floating, 1)[0]
    k = floating.knee_index
    lo = floating.ranges[k, 0]
    # markers of a hyperextended knee (20 deg beyond the limit), generated without the check
    qx = q.copy()
    qx[k] = lo - math.radians(20.0)
    Y, _ = ik._kin(qx, want_j=False)
    fr = ik.solve_frame(Y, q0=q)
    assert fr.q[k] == pytest.approx(lo)
    assert fr.flags & IKFlags.AT_LIMIT
    assert floating.in_range(fr.q)


def test_fixed_base_markers_in_pelvis_frame(limb_model):
    ik = MarkerIK(limb_model, default_marker_set(), options=IKOptions(tolerance=1e-6))
    q = np.radians([30.0, -5.0, 10.0, 60.0, 10.0, 5.0])
    fr = ik.solve_frame(ik.marker_positions(q))
    assert np.max(np.abs(fr.q - q)) < 1e-5


def test_subject01_matches_opensim(subject01, tmp_path):
    """Same markers, weights and coordinate tasks as OpenSim's IK: within 0.3 deg (the knee is
    a four-bar fitted to OpenSim's knee splines, 0.1-0.4 mm off, which moves the hip and pelvis
    by up to 0.2 deg); against the
    full OpenSim IK (31 markers incl. torso and left leg) knee and ankle within 2 deg RMS, hip
    flexion within 3.5 deg (the pelvis is also pulled by the left-leg markers there)."""
    model = LimbModel(subject01, floating_base=True)
    setup = read_ik_setup(S01 / "subject01_Setup_IK.xml")
    ik = MarkerIK.from_setup(model, model_marker_set(subject01), setup)
    res = ik.solve(read_trc(S01 / "subject01_walk1.trc"), time_range=setup.time_range)
    assert res.time.size == 121 and np.all(res.flags == 0)
    same = read_storage(FIXTURES / "markers" / "subject01_walk1_ik_limbmarkers_opensim46.mot")
    full = read_storage(FIXTURES / "opensim" / "subject01_walk1_ik_opensim46.mot")
    ql = res.limb_coordinates()
    for ref, tol in ((same, {"hip_flexion": 0.3, "knee_flexion": 0.3, "ankle_dorsiflexion": 0.3}),
                     (full, {"hip_flexion": 3.5, "knee_flexion": 2.0, "ankle_dorsiflexion": 2.0})):
        assert np.allclose(ref.time, res.time)
        qr = coordinates_from_storage(ref)
        for c, t in tol.items():
            j = ("hip_flexion", "hip_adduction", "hip_rotation", "knee_flexion",
                 "ankle_dorsiflexion", "subtalar_inversion").index(c)
            rms = math.degrees(float(np.sqrt(np.mean((ql[:, j] - qr[:, j]) ** 2))))
            assert rms < t, (c, rms)
    tilt = np.degrees(res.column("pelvis_tilt")) - same.column("pelvis_tilt")
    assert np.sqrt(np.mean(tilt ** 2)) < 0.3
    err = np.loadtxt(FIXTURES / "markers" / "subject01_walk1_ik_marker_errors_opensim46.csv",
                     delimiter=",", skiprows=1)
    ours = np.sqrt(np.nanmean(res.marker_errors ** 2))
    theirs = np.sqrt(np.mean(err[:, 3] ** 2))
    assert ours == pytest.approx(theirs, rel=0.01)
    out = tmp_path / "ik.mot"
    res.write_mot(out)
    back = read_storage(out)
    assert back.in_degrees and back.has("knee_angle_r") and back.has("pelvis_ty")
    assert np.allclose(coordinates_from_storage(back), ql, atol=1e-8)
    assert np.allclose(back.column("pelvis_ty"), res.column("pelvis_ty"))


def test_locked_subtalar_and_fixed_base_mot(limb_model, tmp_path):
    locked = LimbModel(lock={"subtalar_inversion": 0.0})
    ik = MarkerIK(locked, default_marker_set())
    q = np.radians([20.0, 5.0, -5.0, 45.0, -10.0])
    Y = ik.marker_positions(q)[None].repeat(3, axis=0)
    res = ik.solve(MarkerData(ik.marker_names, [0.0, 0.01, 0.02], Y, "m", 100.0))
    assert np.allclose(res.q, q, atol=1e-4)
    assert np.all(res.column("subtalar_inversion") == 0.0)
    res.write_mot(tmp_path / "ik.mot")
    st = read_storage(tmp_path / "ik.mot")
    assert st.labels == ("hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r",
                         "ankle_angle_r", "subtalar_angle_r")
    assert np.allclose(st.column("knee_angle_r"), -45.0, atol=1e-3)
