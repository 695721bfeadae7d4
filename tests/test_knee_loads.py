"""Knee loads for comparison with implants (:mod:`online.knee`): body weights, the resultant's
angle, the contact force's contributions, the cruciate-free knee, the tension flag."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import FIXTURES

from limb.conventions import FLAG_KNEE, FLAG_TENSION, GRAVITY
from limb.io.loads import select_foot_loads
from limb.io.storage import read_storage, read_table
from limb.model import LimbModel
from online.estimator import ForceEstimator
from online.knee import knee_loads
from online.trial import estimate_trial

SQUAT = FIXTURES.parents[1] / "limb" / "data" / "squat"


@pytest.fixture(scope="module")
def squat():  # type: ignore[no-untyped-def]
    kin = read_table(SQUAT / "squat_6kg_ik.mot")
    loads, _ = select_foot_loads(SQUAT / "squat_6kg_loads.mot", None, "calcn_r")
    return kin.slice_time(0.0, 10.0), loads  # two squats


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
def test_contributions_sum_to_the_contact_force(squat, solver):  # type: ignore[no-untyped-def]
    kin, loads = squat
    res = estimate_trial(kin, loads, solver=solver, mass=60.0, contributions=True)
    bd, N = res.breakdown, res.batch.knee[:, 0]
    assert bd is not None
    total = np.nansum(bd.muscles, axis=1) + bd.gravity + bd.external + bd.inertial
    assert np.allclose(total, N, atol=1e-6 * np.abs(N).max())
    assert np.abs(bd.inertial).max() < 1e-6 * np.abs(N).max()  # quasi-static: no inertia
    quad = bd.group(("rect_fem_r", "vas_med_r", "vas_int_r", "vas_lat_r"))
    assert np.all(quad[N > 0.5 * N.max()] > 0)  # the quadriceps load the knee at depth
    # muscles that do not cross the knee contribute nothing
    names = bd.names
    assert np.all(bd.muscles[:, names.index("soleus_r")] == 0.0)
    assert np.allclose(res.loads.normal_bw, N / (60.0 * GRAVITY))
    labels, data = res.columns()
    assert "knee_contact_vas_lat_r_N" in labels and "knee_contact_external_N" in labels
    assert "knee_contact_normal_BW" in labels and "knee_resultant_angle_deg" in labels
    assert any("m = 60 kg" in h for h in res.header())


def test_cruciate_free_knee_takes_the_axial_component(squat):  # type: ignore[no-untyped-def]
    """Without cruciates the contact normal force is the reaction's axial component, the
    cruciates are 0, and it equals the cruciate model's axial load (the muscles are the
    same: only the split changes); with a tensed cruciate the contact exceeds it by the
    cruciate's pull along the normal."""
    kin, loads = squat
    a = estimate_trial(kin, loads, solver="dual", mass=60.0, contributions=True)
    b = estimate_trial(kin, loads, solver="dual", mass=60.0, ligaments="none")
    assert np.array_equal(a.batch.forces, b.batch.forces)
    assert np.all(b.batch.knee[:, 2:] == 0.0)
    assert np.allclose(b.batch.knee[:, 0], a.loads.axial, rtol=1e-9, atol=1e-6)
    assert np.allclose(a.batch.knee[:, 0] - a.loads.axial, a.breakdown.ligament_axial,
                       atol=1e-6)
    deep = np.argmax(a.batch.knee[:, 0])
    assert a.batch.knee[deep, 3] > 0 and b.batch.knee[deep, 0] < a.batch.knee[deep, 0]


def test_resultant_angle() -> None:
    """Along the plateau normal (compressive) the angle is 0; a pure shear gives 90 deg."""
    m = LimbModel()
    th = np.radians([10.0, 10.0])
    kn = np.array([[1000.0, 0.0, 0.0, 0.0], [0.0, 500.0, 0.0, 0.0]])
    kl = knee_loads(m.fourbar, th, kn, 70.0)
    assert kl.resultant_angle_deg[0] == pytest.approx(0.0)
    assert kl.resultant_angle_deg[1] == pytest.approx(90.0)
    assert kl.normal_bw[0] == pytest.approx(1000.0 / (70.0 * GRAVITY))


def test_a_pulled_apart_knee_is_flagged_tension(limb_model) -> None:  # type: ignore[no-untyped-def]
    """A load that pulls the shank off the femur (the foot pulled distally, no muscle help in
    the closed form's solution) gives a negative contact normal force: flag 256 and 64."""
    est = ForceEstimator(limb_model, solver="closed-form")
    q = np.radians([0.0, 0.0, 0.0, 5.0, 0.0, 0.0])
    r = est.step(q, np.array([0.0, -2000.0, 0.0]), np.array([0.05, -0.85, 0.0]))
    assert r.knee[0] < 0 and r.flags & FLAG_TENSION and r.flags & FLAG_KNEE
    r = est.step(q, np.array([0.0, 400.0, 0.0]), np.array([0.05, -0.85, 0.0]))
    assert r.knee[0] > 0 and not r.flags & FLAG_TENSION


def test_cli_writes_the_knee_load_columns(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    from limb.cli import main

    out = tmp_path / "k.sto"
    rc = main(["estimate", "--kinematics", str(SQUAT / "squat_6kg_ik.mot"), "--external-loads",
               str(SQUAT / "squat_6kg_loads.mot"), "--solver", "dual", "--mass", "60",
               "--contributions", "--knee-ligaments", "none", "-o", str(out)])
    assert rc == 0
    st = read_storage(out)
    N = st.column("knee_contact_normal_N")
    assert np.allclose(st.column("knee_contact_normal_BW"), N / (60 * GRAVITY), rtol=1e-8)
    parts = [c for c in st.labels if c.startswith("knee_contact_") and c.endswith("_r_N")]
    total = sum(st.column(c) for c in parts) + sum(
        st.column(f"knee_contact_{k}_N") for k in ("gravity", "external", "inertial"))
    assert np.allclose(total, N, atol=1e-6 * np.abs(N).max() + 1e-6)
    assert np.all(st.column("acl_force_N") == 0) and np.all(st.column("pcl_force_N") == 0)
    assert any("no cruciates" in c for c in st.comments)
    assert any("a contact cannot pull" in c.lower() for c in st.comments)
    rc = main(["estimate", "--kinematics", str(SQUAT / "squat_6kg_ik.mot"), "--mass", "-3",
               "-o", str(out)])
    assert rc == 2 and "--mass -3" in capsys.readouterr().err
    assert math.isfinite(float(st.column("knee_resultant_angle_deg").mean()))


@pytest.mark.parametrize("spline", [False, True])
def test_the_vectorised_axial_load_equals_the_per_sample_reaction(spline) -> None:  # type: ignore[no-untyped-def]
    """knee_loads' arrays (the links' points from the knee's positions) give each sample's
    -R . n of the scalar _reaction (a pose per sample), with the PCL, the ACL or no
    cruciate tensed, with and without a plateau slope; non-finite rows stay NaN."""
    from online.knee import _reaction

    fb = LimbModel().fourbar
    if spline:  # subject01's own knee functions (limb build-model --knee osim)
        from limb.fourbar import SplineKnee
        from limb.osim import load_osim

        kj = load_osim(FIXTURES / "subject01" / "subject01_simbody.osim").joint_of_body("tibia_r")
        ax = {a.name: a for a in kj.axes}
        fb = SplineKnee.from_functions(fb, ax["translation1"].function,
                                       ax["translation2"].function)
    rng = np.random.default_rng(3)
    N = 300
    th = rng.uniform(np.radians(-5.0), np.radians(115.0), N)
    kn = np.column_stack([rng.uniform(-500, 3000, N), rng.uniform(-600, 600, N),
                          np.zeros(N), np.zeros(N)])
    kn[0::3, 2] = rng.uniform(0, 900, N)[0::3]  # ACL
    kn[1::3, 3] = rng.uniform(0, 900, N)[1::3]  # PCL
    kn[5, 0] = np.nan
    th[7] = np.nan
    for slope in (0.0, np.radians(5.7)):
        kl = knee_loads(fb, th, kn, 70.0, slope)
        for i in range(N):
            if i in (5, 7):
                assert np.isnan(kl.axial[i])
                continue
            Rx, Ry, _ = _reaction(fb, float(th[i]), kn[i], slope)
            tp = th[i] - slope
            ref = -(Rx * np.sin(tp) + Ry * np.cos(tp))
            assert kl.axial[i] == pytest.approx(ref, rel=1e-12, abs=1e-9)
