"""online.patella: the quadriceps pull the tibia through the patellar ligament."""

import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from limb.errors import InputError
from limb.io.loads import loads_from_columns
from limb.io.storage import read_storage
from limb.paths import MusclePaths
from online import kernel
from online.estimator import ForceEstimator
from online.knee import knee_forces
from online.patella import no_links, patellar_links


@pytest.fixture(scope="module")
def links(limb_model):
    return patellar_links(limb_model)


def test_default_model_has_the_four_quadriceps(links):
    assert links.names == ("rect_fem_r", "vas_med_r", "vas_int_r", "vas_lat_r")
    assert np.all(links.residual < 1e-3)  # the patella points move on circles
    assert np.all((0.08 < links.length) & (links.length < 0.16))
    # the insertions lie anterior to and below the knee centre (tibial tuberosity)
    assert np.all(links.insertion[:, 0] > 0.02) and np.all(links.insertion[:, 1] < -0.05)


def test_no_muscle_fits_a_tighter_circle_than_its_residual(limb_model, links):
    tight = patellar_links(limb_model, max_residual=0.5 * float(links.residual.min()))
    assert len(tight.muscles) == 0
    assert kernel.knee_vector(limb_model.fourbar, tight).shape == (kernel.FOURBAR_LEN,)


def test_grid_weights_match_the_exact_link(links):
    rng = np.random.default_rng(0)
    g0, gs = links.theta0, links.step
    for theta in rng.uniform(math.radians(-10), math.radians(120), 50):
        x = (theta - g0) / gs
        i = int(math.floor(x))
        f = x - i
        for j in range(len(links.muscles)):
            w = (1 - f) * links.weights[j, i] + f * links.weights[j, i + 1]
            exact = links.weight(j, theta)
            assert np.abs(w - exact).max() < 1e-6 * np.abs(exact).max()


def test_patellar_tendon_angle_and_force_ratio_follow_the_knee(limb_model, links):
    """The link pulls the tibia anteriorly near extension and posteriorly in deep flexion
    (the patellar tendon's known reversal), and carries less than the quadriceps' force in
    deep flexion (the patella's lever)."""
    paths = MusclePaths(limb_model)
    vl = links.names.index("vas_lat_r")

    def angle(theta):
        u, _ = links.direction(vl, theta)
        c, s = math.cos(theta), math.sin(theta)
        return math.degrees(math.atan2(u @ [c, -s], u @ [s, c]))

    assert angle(0.0) > 10.0 and angle(math.radians(100)) < -2.0
    q = np.zeros(6)
    q[3] = math.radians(100)
    C = paths.at(q).C
    ratio = links.tendon_ratio(vl, q[3], C[3, links.muscles[vl]])
    assert 0.5 < ratio < 0.9


def test_kernel_split_equals_the_python_reference(limb_model, links):
    """kernel.finish with the links in the knee vector == online.knee.knee_forces on the
    reaction computed with PatellarLinks.corrected."""
    fb = limb_model.fourbar
    paths = MusclePaths(limb_model)
    rng = np.random.default_rng(1)
    m = len(limb_model.muscles.names)
    vec = kernel.knee_vector(fb, links)
    for _ in range(10):
        q = np.radians([30, 0, 0, 0, 5, 0]) + rng.normal(0, 0.05, 6)
        q[3] = rng.uniform(0.1, 2.0)
        geo = paths.at(q)
        C, T = geo.C, geo.C_knee_translation
        F = rng.uniform(0, 500, m)
        tf = rng.normal(0, 50, limb_model.nv)
        iv_tx, iv_ty = int(limb_model._iv_tx), int(limb_model._iv_ty)
        pose = np.zeros(8)
        kernel.fourbar_pose(q[3], vec, pose)
        knee, act, res = np.zeros(4), np.zeros(m), np.zeros(6)
        kernel.finish(C, T, F, limb_model.muscles.max_isometric_force, np.zeros(6), tf, iv_tx,
                      iv_ty, q[3], pose, vec, act, res, knee, False, 3)
        Tc = links.corrected(C[3], T, q[3])
        Rx, Ry = -tf[iv_tx] - Tc[0] @ F, -tf[iv_ty] - Tc[1] @ F
        ref = knee_forces(Rx, Ry, fb.pose(q[3]), fb.A, fb.B)[:4]
        assert knee == pytest.approx(ref, rel=1e-6, abs=1e-6)


def test_squat_knee_forces_come_down_to_the_papers_order(limb_model):
    """On the bundled 6 kg squat the raw gait2392 segments put the patellofemoral force on the
    tibia (shear of kilonewtons); through the patellar links the shear is a few hundred
    newtons, as the paper reports for squats (tangential max 350 N, normal max 1974 N)."""
    from limb.trial import resample_loads, trial_coordinates

    d = Path(str(resources.files("limb"))) / "data" / "squat"
    kin = read_storage(d / "squat_6kg_ik.mot")
    rl = resample_loads(loads_from_columns(read_storage(d / "squat_6kg_loads.mot")), kin.time)
    Q = trial_coordinates(kin, limb_model.coordinates)
    out = {}
    for patella in (True, False):
        est = ForceEstimator(limb_model, patella=patella)
        b = est.run(Q, rl.force, rl.point, rl.moment)
        out[patella] = np.nanpercentile(np.abs(b.knee), 99, axis=0)
    normal, shear, _, pcl = out[True]  # p99 of |.| [N], closed form
    assert shear < 500.0 and pcl < 500.0 and normal < 2500.0
    assert out[False][1] > 5 * shear and out[False][3] > 5 * pcl


def test_no_links_leaves_the_four_bar_vector(limb_model):
    nl = no_links(limb_model)
    assert len(nl.muscles) == 0
    assert np.array_equal(kernel.knee_vector(limb_model.fourbar, nl),
                          kernel.fourbar_vector(limb_model.fourbar))


def test_a_link_that_cannot_carry_its_moment_is_a_clear_error(limb_model, links,
                                                              monkeypatch):
    """A four-bar whose tibia would move the first link's insertion only along the link
    (lever m = 0) cannot transmit that muscle's knee moment: construction names the muscle,
    the angle and the bound."""
    import dataclasses

    T = links.insertion[0]
    fb = limb_model.fourbar
    real_pose = fb.pose

    def pose(theta):
        c, s = math.cos(theta), math.sin(theta)
        dR_T = np.array([-s * T[0] + c * T[1], -c * T[0] - s * T[1]])
        return dataclasses.replace(real_pose(theta), dp=tuple(-dR_T))

    monkeypatch.setattr(type(fb), "pose", lambda self, theta: pose(theta))
    with pytest.raises(InputError, match=r"^patellar link of rect_fem_r: lever m = \S+ m at "
                       r"-?\d+\.\d\d deg flexion; it must stay beyond 0\.001 m over the "
                       r"knee's range$"):
        patellar_links(limb_model)
