from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import FIXTURES

from limb.errors import DataFileError, InputError
from limb.io.coordinates import coordinates_from_storage
from limb.io.storage import read_storage
from limb.io.trc import MarkerData, read_trc
from limb.markers import (
    default_marker_set,
    marker_set_from_osim,
    model_marker_set,
    read_ik_setup,
)
from limb.model import LimbModel
from limb.osim import load_osim
from offline_tables.calibration import (
    calibrate,
    default_generic_osim,
    fit_knee_trial,
    functional_hip_centre,
    measurement_scale_factors,
    scale_osim,
    sphere_fit,
)
from online.ik import MarkerIK

S01 = FIXTURES / "subject01"
# OpenSim's factors for subject01_simbody.osim, read off its joint offsets against gait2392
OPENSIM_FACTORS = {"pelvis": 1.0245771, "femur_r": 1.14724, "tibia_r": 0.988523,
                   "talus_r": 1.1139785, "calcn_r": 1.0270849, "toes_r": 1.0270849}


@pytest.fixture(scope="module")
def generic():
    return load_osim(default_generic_osim())


@pytest.fixture(scope="module")
def static():
    return read_trc(S01 / "subject01_static.trc")


def test_scale_osim_reproduces_opensim_subject01(generic):
    f3 = {b: (s, s, s) for b, s in OPENSIM_FACTORS.items()}
    ours = scale_osim(generic, f3, mass=72.6)
    ref = load_osim(S01 / "subject01_simbody.osim")
    for j in ("hip_r", "ankle_r", "subtalar_r", "mtp_r"):
        assert np.allclose(ours.joints[j].parent.translation, ref.joints[j].parent.translation,
                           rtol=2e-6, atol=1e-9), j
    th = np.radians(np.linspace(-120, 0, 25))
    for k in (3, 4):
        assert np.allclose(ours.joints["knee_r"].axes[k].function.value(th),
                           ref.joints["knee_r"].axes[k].function.value(th), atol=1e-9)
    for b in ("pelvis", "femur_r", "tibia_r", "calcn_r"):
        assert ours.bodies[b].mass == pytest.approx(ref.bodies[b].mass, rel=1e-6)
        assert np.allclose(ours.bodies[b].inertia, ref.bodies[b].inertia, rtol=1e-5)
        assert np.allclose(ours.bodies[b].mass_center, ref.bodies[b].mass_center, rtol=1e-5)
    for mu in ("rect_fem_r", "soleus_r", "glut_med1_r"):
        for p, q in zip(ours.muscles[mu].points, ref.muscles[mu].points, strict=True):
            assert np.allclose(p.location, q.location, rtol=1e-5, atol=1e-9), (mu, p.name)
    assert sum(b.mass for b in ours.bodies.values()) == pytest.approx(72.6)
    with pytest.raises(InputError, match="cannot scale unknown body 'arm'"):
        scale_osim(generic, {"arm": (1.0, 1.0, 1.0)})


def test_measured_factors_against_opensim(static):
    ms = default_marker_set()
    res = {m.name: m for m in measurement_scale_factors(LimbModel(), ms, static,
                                                        time_range=(1.0, 2.0))}
    assert res["pelvis"].factor == pytest.approx(OPENSIM_FACTORS["pelvis"], abs=1e-4)
    # OpenSim averages the right and left pairs; gait2392 is symmetric, so the left model
    # distance equals the right one
    sel = (static.time >= 1.0) & (static.time <= 2.0)
    for meas, (a, b), body in (("shank", ("L.Knee.Lat", "L.Ankle.Lat"), "talus_r"),
                               ("foot", ("L.Heel", "L.Toe.Tip"), "calcn_r")):
        d_left = np.mean(np.linalg.norm(static.marker(a)[sel] - static.marker(b)[sel], axis=1))
        both = 0.5 * (res[meas].measured[0] + d_left) / res[meas].model[0]
        assert both == pytest.approx(OPENSIM_FACTORS[body], abs=2e-4), meas
    with pytest.raises(DataFileError, match="missing markers: R.Ankle.Lat, R.Knee.Lat; the "
                                            "marker set expects: L.ASIS, R.ASIS"):
        measurement_scale_factors(LimbModel(), ms, read_trc(S01 / "subject01_walk1.trc"))


def test_sphere_fit_star_arc_and_planar():
    rng = np.random.default_rng(0)
    c = np.array([-0.07, -0.07, 0.085])
    locs = np.array([[0.02, -0.2, 0.06], [0.08, -0.25, 0.0], [0.01, -0.3, 0.06]])
    clouds_star, clouds_plane = [[], [], []], [[], [], []]
    for k in range(400):
        a, b = math.radians(40) * math.sin(0.05 * k), math.radians(25) * math.sin(0.031 * k)
        Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
        Rx = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
        for i, p in enumerate(locs):
            clouds_star[i].append(c + Rz @ Rx @ p + rng.normal(0, 0.001, 3))
            clouds_plane[i].append(c + Rz @ p + rng.normal(0, 0.001, 3))
    est, radii, res = sphere_fit([np.array(x) for x in clouds_star])
    assert np.linalg.norm(est - c) < 0.003
    assert radii == pytest.approx(np.linalg.norm(locs, axis=1), abs=0.003)
    assert np.sqrt(np.mean(res ** 2)) < 0.0015
    # a pure flexion trial leaves the centre free along the flexion axis: flagged via pipeline
    names = ("R.ASIS", "L.ASIS", "V.Sacral", "T1", "T2", "T3")
    pel = np.array([default_marker_set().marker(n).location for n in names[:3]])
    for clouds, ok in ((clouds_star, True), (clouds_plane, False)):
        pos = np.concatenate([np.repeat(pel[None], 400, axis=0),
                              np.stack([np.array(x) for x in clouds], axis=1)], axis=1)
        data = MarkerData(names, np.arange(400) / 100, pos, "m", 100.0, "hip.trc")
        fit = functional_hip_centre(default_marker_set(), data, c, thigh_markers=names[3:])
        assert fit.accepted is ok, fit.conditioning
        if ok:
            assert np.linalg.norm(fit.centre - c) < 0.003 and fit.range_deg > 30


def test_knee_trial_recovers_the_model_fourbar(limb_model):
    ms = default_marker_set()
    ik = MarkerIK(limb_model, ms)
    th = np.radians(np.linspace(0.0, 100.0, 200))
    Y = []
    for t in th:
        q = np.zeros(limb_model.n)
        q[limb_model.knee_index] = t
        Y.append(ik.marker_positions(q))
    data = MarkerData(ik.marker_names, np.arange(th.size) / 100, np.array(Y), "m", 100.0,
                      "knee.trc")
    kt = fit_knee_trial(ms, data, np.zeros(3))
    assert kt.accepted, kt.reason
    assert kt.fit is not None and kt.fit.rms_error < 0.0005
    p_model = limb_model.fourbar.positions(kt.theta)
    assert np.max(np.abs(kt.p - p_model)) < 1e-6
    assert kt.out_of_plane_mm < 1e-6
    short = MarkerData(data.names, data.time[:20], data.positions[:20], "m", 100.0, "short.trc")
    assert not fit_knee_trial(ms, short, np.zeros(3)).accepted


def test_calibrate_subject01(generic, static, tmp_path):
    walk = read_trc(S01 / "subject01_walk1.trc")
    rep = calibrate(generic, default_marker_set(), static, tmp_path, mass=72.6,
                    static_time_range=(1.0, 2.0),
                    manual_factors={"femur_r": 1.14724, "tibia_r": 0.988523}, hip_trial=walk)
    text = (tmp_path / "calibration_report.txt").read_text()
    assert text == rep.text()
    assert "pelvis  factor 1.0246" in text
    assert "rejected (needs >= 30 deg range" in text  # walking is not a hip star-arc trial
    js = json.loads((tmp_path / "calibration_report.json").read_text())
    assert js["scaling"]["factors"]["femur_r"] == [1.14724] * 3
    # the segments' own mass (79.9 kg here): 72.6 kg is near it; a mass in lb is warned about
    assert 75.0 < js["scaling"]["volume_mass_kg"] < 85.0 and "Warning:" not in text
    lb = calibrate(generic, default_marker_set(), static, tmp_path / "lb", mass=160.0,
                   static_time_range=(1.0, 2.0),
                   manual_factors={"femur_r": 1.14724, "tibia_r": 0.988523})
    assert [n for n in lb.steps["notes"] if n.startswith("warning: the subject mass 160 kg is "
                                                          "1.98 times the 80.9 kg")]
    assert "Warning: the subject mass 160 kg" in lb.text()
    assert js["marker_placement"]["max_mm"] < 80.0
    model = LimbModel(tmp_path, floating_base=True)
    assert model.description.meta["calibration"]["subject_mass_kg"] == 72.6
    # with OpenSim's factors, the placed markers land where OpenSim's MarkerPlacer put them
    ours, ref = model_marker_set(tmp_path), marker_set_from_osim(S01 / "subject01_simbody.osim")
    d = [np.linalg.norm(np.subtract(m.location, ref.marker(m.name).location)) for m in ours.markers]
    assert len(d) == 19 and np.sqrt(np.mean(np.square(d))) < 0.004 and max(d) < 0.006, d
    setup = read_ik_setup(S01 / "subject01_Setup_IK.xml")
    ik = MarkerIK.from_setup(model, model_marker_set(tmp_path), setup)
    res = ik.solve(walk, time_range=setup.time_range)
    ref = coordinates_from_storage(read_storage(FIXTURES / "opensim" /
                                                "subject01_walk1_ik_opensim46.mot"))
    rms = np.degrees(np.sqrt(np.mean((res.limb_coordinates() - ref) ** 2, axis=0)))
    assert rms[0] < 3.0 and rms[3] < 1.5 and rms[4] < 1.5, rms


def test_calibrate_recovers_a_shifted_hip_centre(generic, tmp_path):
    """Synthetic subject: gait2392 with the hip centre moved 15 mm laterally and 10 mm down;
    a static trial, a star-arc hip trial (0.5 mm noise) and a knee-flexion trial (0.2 mm)
    generated from it."""
    import dataclasses

    from offline_tables.model_build import build_model

    hip = generic.joint_of_body("femur_r")
    true_c = np.asarray(hip.parent.translation) + np.array([0.0, -0.010, 0.015])
    joints = dict(generic.joints)
    joints[hip.name] = dataclasses.replace(hip, parent=dataclasses.replace(
        hip.parent, translation=tuple(true_c)))
    truth = dataclasses.replace(generic, joints=joints)
    build_model(truth, tmp_path / "truth", marker_set=default_marker_set())
    model = LimbModel(tmp_path / "truth", floating_base=True)
    ik = MarkerIK(model, default_marker_set())
    rng = np.random.default_rng(3)
    q0 = np.zeros(model.n)
    q0[model.coordinate_index("pelvis_ty")] = 0.95
    n = 300
    k = np.arange(n)
    Q = np.repeat(q0[None], n, axis=0)
    Q[:, model.coordinate_index("hip_flexion")] = np.radians(35) * np.sin(2 * np.pi * k / 100)
    Q[:, model.coordinate_index("hip_adduction")] = np.radians(20) * np.sin(2 * np.pi * k / 37)
    Q[:, model.coordinate_index("pelvis_tilt")] = 0.05 * np.sin(2 * np.pi * k / 150)
    hip_pos = np.array([ik.marker_positions(q) for q in Q]) + rng.normal(0, 5e-4, (n, 19, 3))
    st_pos = np.repeat(ik.marker_positions(q0)[None], 60, axis=0) + rng.normal(0, 5e-4,
                                                                             (60, 19, 3))
    static = MarkerData(ik.marker_names, np.arange(60) / 60, st_pos, "m", 60.0, "static.trc")
    hip_trial = MarkerData(ik.marker_names, np.arange(n) / 100, hip_pos, "m", 100.0, "hip.trc")
    Qk = np.repeat(q0[None], 200, axis=0)
    Qk[:, model.knee_index] = np.radians(np.linspace(0.0, 100.0, 200))
    Qk[:, model.coordinate_index("hip_flexion")] = np.radians(np.linspace(0.0, 40.0, 200))
    knee_pos = np.array([ik.marker_positions(q) for q in Qk]) + rng.normal(0, 2e-4,
                                                                          (200, 19, 3))
    knee_trial = MarkerData(ik.marker_names, np.arange(200) / 100, knee_pos, "m", 100.0,
                            "knee.trc")
    rep = calibrate(generic, default_marker_set(), static, tmp_path / "subject",
                    hip_trial=hip_trial, knee_trial=knee_trial)
    kn = rep.steps["knee"]
    assert kn["accepted"] and kn["rms_mm"] < 1.0, kn
    # the subject model (femur scaled by the thigh factor, four-bar from the trial) tracks the
    # knee trial: knee angles as generated, small marker residuals
    sub = LimbModel(tmp_path / "subject", floating_base=True)
    res = MarkerIK(sub, model_marker_set(tmp_path / "subject")).solve(knee_trial)
    err = np.degrees(res.column("knee_flexion") - Qk[:, model.knee_index])
    assert np.sqrt(np.mean(err ** 2)) < 1.5, err
    assert np.sqrt(np.nanmean(res.marker_errors ** 2)) < 0.003
    h = rep.steps["hip_centre"]
    assert h["accepted"], h
    assert np.linalg.norm(np.array(h["centre_m"]) - true_c) < 0.003, h["centre_m"]
    m = LimbModel(tmp_path / "subject")
    assert np.allclose(m.pin_model.jointPlacements[m.joint_id("hip_flexion")].translation,
                       h["centre_m"])
    assert rep.steps["marker_placement"]["rms_mm"] < 3.0
