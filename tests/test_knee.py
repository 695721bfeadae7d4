import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from online_problems import foot_load

from limb.paths import COND_TOL
from online.estimator import ForceEstimator
from online.knee import knee_forces

DISTAL = {"tibia_r", "talus_r", "calcn_r", "toes_r"}


def free_body_reaction(model, paths, q, F, Fext, Pext, links=None, C_knee=None):
    """Force on the shank+foot from the femur, by summing every other force on that body.
    With ``links`` (online.patella), each patellar muscle pulls the tibia along its link
    instead of its last segment, with the tension that gives its knee moment ``C_knee[k]``
    (lever by central differences of the insertion's world position along the four-bar)."""
    cfg = model.configuration(q)
    total = Fext.copy()
    pm = model.pin_model
    for j in range(pm.njoints):
        names = {f.name for f in pm.frames if f.parentJoint == j}
        if names & DISTAL:
            total += pm.inertias[j].mass * model.gravity
    world = paths.world_paths(cfg)
    active = np.ones(paths._n_points, dtype=bool)
    for c in range(paths._cond_idx.size):
        v = paths._cond_sign[c] * q[paths._cond_col[c]]
        active[paths._cond_idx[c]] = (paths._cond_lo[c] - COND_TOL <= v
                                      <= paths._cond_hi[c] + COND_TOL)
    patellar = {} if links is None else {int(k): j for j, k in enumerate(links.muscles)}

    def insertion(qq, j, z):
        T = links.insertion[j]
        return model.configuration(qq).body_placement("tibia_r").act(np.array([T[0], T[1], z]))

    for k, mus in enumerate(model.muscles.muscles):
        idx = np.flatnonzero(paths._muscle_of_point == k)
        if k in patellar:
            j = patellar[k]
            P = world[k][-1]
            z = float(mus.points[-1].moving[2].value(-q[3]))
            Tw = insertion(q, j, z)
            u = (P - Tw) / np.linalg.norm(P - Tw)
            h = 1e-6
            qp, qm = q.copy(), q.copy()
            qp[3] += h
            qm[3] -= h
            lever = u @ (insertion(qp, j, z) - insertion(qm, j, z)) / (2 * h)
            total += C_knee[k] * F[k] / lever * u
            continue
        bodies = [mus.points[i].body for i, g in enumerate(idx) if active[g]]
        W = world[k]
        for s in range(len(bodies) - 1):
            a, b = bodies[s] in DISTAL, bodies[s + 1] in DISTAL
            if a != b:
                d = (W[s] - W[s + 1]) if b else (W[s + 1] - W[s])
                total += F[k] * d / np.linalg.norm(d)
    R = -total
    return cfg.body_placement("femur_r").rotation.T @ R


@pytest.mark.parametrize("patella", [True, False])
@pytest.mark.parametrize("q_deg", [[30, 0, 0, 60, 10, 0], [10, 5, -5, 20, -10, 3],
                                   [70, 0, 0, 100, 20, 0]])
def test_knee_reaction_matches_the_tibia_free_body(limb_model, q_deg, patella):
    est = ForceEstimator(limb_model, solver="qp", patella=patella)
    q = np.radians(q_deg)
    Fe, Pe, Me = foot_load(limb_model, q, 250.0, 40.0)
    r = est.step(q, Fe, Pe, Me).copy()
    assert len(est.patella.muscles) == (4 if patella else 0)
    R = free_body_reaction(limb_model, est.paths, q, r.forces, Fe, Pe,
                           est.patella if patella else None, est.C[3].copy())
    pose = limb_model.fourbar.pose(q[3])
    N, T, acl, pcl, ok = knee_forces(R[0], R[1], pose, limb_model.fourbar.A,
                                     limb_model.fourbar.B)
    assert r.knee == pytest.approx([N, T, acl, pcl], abs=1e-6 if not patella else 1e-3)
    # shear is the tibia-frame x component of the reaction
    c, s = math.cos(q[3]), math.sin(q[3])
    assert T == pytest.approx(R[0] * c - R[1] * s, abs=1e-9)


def test_decomposition_reassembles_the_reaction(limb_model):
    fb = limb_model.fourbar
    for th in np.radians([0.0, 45.0, 90.0]):
        pose = fb.pose(th)
        for Rx, Ry in [(100.0, -900.0), (-300.0, -500.0), (50.0, -50.0)]:
            N, T, acl, pcl, ok = knee_forces(Rx, Ry, pose, fb.A, fb.B)
            n = np.array([math.sin(th), math.cos(th)])
            ua = np.subtract(fb.A, pose.C)
            up = np.subtract(fb.B, pose.D)
            rec = -N * n + acl * ua / np.linalg.norm(ua) + pcl * up / np.linalg.norm(up)
            assert rec == pytest.approx([Rx, Ry], abs=1e-9)
            assert min(acl, pcl) == 0.0
            if ok:
                assert N >= 0 and acl >= 0 and pcl >= 0


@pytest.mark.parametrize("slope_deg", [0.0, 5.7, 12.0])
def test_sloped_decomposition_reassembles_the_reaction(limb_model, slope_deg):
    """With a posterior tibial slope the contact is normal to the sloped plateau, n = the
    tibia's (-sin a, cos a), and the shear is along it: R = -N n + T u still holds."""
    fb = limb_model.fourbar
    a = math.radians(slope_deg)
    for th in np.radians([0.0, 45.0, 100.0]):
        pose = fb.pose(th)
        # the sloped normal in the femur frame (R = Rz(-theta) maps the tibia's x-y)
        Rt = np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
        n = Rt @ np.array([-math.sin(a), math.cos(a)])
        t = Rt @ np.array([math.cos(a), math.sin(a)])
        for Rx, Ry in [(100.0, -900.0), (-300.0, -500.0), (50.0, -50.0)]:
            N, T, acl, pcl, ok = knee_forces(Rx, Ry, pose, fb.A, fb.B, a)
            ua = np.subtract(fb.A, pose.C)
            up = np.subtract(fb.B, pose.D)
            rec = -N * n + acl * ua / np.linalg.norm(ua) + pcl * up / np.linalg.norm(up)
            assert rec == pytest.approx([Rx, Ry], abs=1e-9)
            assert T == pytest.approx(Rx * t[0] + Ry * t[1], abs=1e-9)


@pytest.mark.parametrize("ligaments", ["cruciates", "none"])
def test_compiled_knee_split_takes_the_tibial_slope(limb_model, ligaments):
    """The compiled split (online.kernel.finish) with a sloped plateau equals knee_forces with
    the same slope on the same reaction; the muscle forces do not change with the slope."""
    q = np.radians([70, 0, 0, 100, 20, 0])
    Fe, Pe, Me = foot_load(limb_model, q, 250.0, 40.0)
    flat = ForceEstimator(limb_model, solver="dual", ligaments=ligaments)
    r0 = flat.step(q, Fe, Pe, Me).copy()
    a = math.radians(5.7)
    est = ForceEstimator(limb_model, solver="dual", ligaments=ligaments, tibial_slope=a)
    r = est.step(q, Fe, Pe, Me).copy()
    assert np.array_equal(r.forces, r0.forces)
    R = free_body_reaction(limb_model, est.paths, q, r.forces, Fe, Pe, est.patella,
                           est.C[3].copy())
    pose = limb_model.fourbar.pose(q[3])
    N, T, acl, pcl, ok = knee_forces(R[0], R[1], pose, limb_model.fourbar.A,
                                     limb_model.fourbar.B, a)
    if ligaments == "none":
        tp = q[3] - a
        N, acl, pcl = -(R[0] * math.sin(tp) + R[1] * math.cos(tp)), 0.0, 0.0
    assert r.knee == pytest.approx([N, T, acl, pcl], abs=1e-3)
    assert r.knee[0] != pytest.approx(r0.knee[0], abs=1.0)


@pytest.mark.parametrize("deg", [-10.0, 25.0, float("nan")])
def test_tibial_slope_outside_its_range_is_refused(limb_model, deg):
    from limb.errors import InputError

    with pytest.raises(InputError, match=r"^tibial slope .* deg is outside \[-5, 20\] deg: "
                                         r"pass the plateau's posterior slope in radians "
                                         r"\(tibial_slope=0\.0995 for 5\.7 deg; "
                                         r"--tibial-slope takes degrees\)$"):
        ForceEstimator(limb_model, tibial_slope=math.radians(deg))


@pytest.mark.parametrize("deg", [0.0995, -0.1, 0.3])
def test_a_tibial_slope_in_radians_on_the_command_line_is_refused(tmp_path, capsys, deg):
    """ux16 2: --tibial-slope 0.0995 (5.7 deg in radians) ran as 0.0995 deg (the ACL's 614 N
    became 120 N): under half a degree is refused, naming the degrees to give."""
    from limb.cli import main

    rc = main(["estimate", "--kinematics", "k.mot", "--tibial-slope", str(deg), "-o",
               str(tmp_path / "o.sto")])
    err = capsys.readouterr().err
    assert rc != 0
    assert (f"--tibial-slope {deg:g}: a plateau sloping by under half a degree is a slope in "
            f"radians ({deg:g} rad = {math.degrees(deg):.3g} deg); give it in degrees, e.g. "
            f"--tibial-slope {math.degrees(deg):.3g} (0: no slope)") in err


def test_pcl_mode_is_the_cruciates_without_the_acl(limb_model):
    """--knee-ligaments pcl (a cruciate-retaining replacement): where the PCL carries the shear
    (deep flexion) it equals the cruciates mode; where the shear would tense the ACL (near
    extension, a sloped plateau under load) the insert carries it, as without cruciates."""
    a = math.radians(5.7)
    modes = ("cruciates", "pcl", "none")
    est = {lig: ForceEstimator(limb_model, solver="dual", ligaments=lig, tibial_slope=a)
           for lig in modes}
    for q_deg, tensed in (([70, 0, 0, 100, 20, 0], "pcl"), ([20, 0, 0, 5, 0, 0], "acl")):
        q = np.radians(q_deg)
        Fe, Pe, Me = foot_load(limb_model, q, 700.0, 40.0)
        k = {lig: est[lig].step(q, Fe, Pe, Me).knee.copy() for lig in modes}
        if tensed == "pcl":
            assert k["cruciates"][3] > 100.0 and k["cruciates"][2] == 0.0
            assert np.array_equal(k["pcl"], k["cruciates"])
        else:
            assert k["cruciates"][2] > 100.0 and k["cruciates"][3] == 0.0
            assert np.array_equal(k["pcl"], k["none"])
            assert k["pcl"][0] < k["cruciates"][0]  # the ACL's axial pull is gone


@settings(max_examples=200, deadline=None)
@given(th=st.floats(-0.1, 2.1), a=st.floats(-0.08, 0.34),
       Rx=st.floats(-3000.0, 3000.0), Ry=st.floats(-5000.0, 1000.0))
def test_split_invariants_for_any_slope(limb_model, th, a, Rx, Ry):
    """For any flexion, slope and reaction: the split reassembles R, at most one cruciate is
    tensed, and the shear is R's component along the sloped plateau."""
    fb = limb_model.fourbar
    pose = fb.pose(th)
    N, T, acl, pcl, ok = knee_forces(Rx, Ry, pose, fb.A, fb.B, a)
    n = np.array([math.sin(th - a), math.cos(th - a)])
    t = np.array([math.cos(th - a), -math.sin(th - a)])
    ua = np.subtract(fb.A, pose.C)
    up = np.subtract(fb.B, pose.D)
    rec = -N * n + acl * ua / np.linalg.norm(ua) + pcl * up / np.linalg.norm(up)
    assert rec == pytest.approx([Rx, Ry], abs=1e-6)
    assert acl == 0.0 or pcl == 0.0
    assert T == pytest.approx(Rx * t[0] + Ry * t[1], abs=1e-6)
    if ok:
        assert N >= 0.0 and acl >= 0.0 and pcl >= 0.0
