"""subject01 walk through the full dynamic model on the floating base, against OpenSim's
inverse dynamics and static optimisation (fixtures in tests/fixtures/subject01 and
tests/fixtures/opensim, see their PROVENANCE.md)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FIXTURES

from limb.conventions import COORDINATES, OPENSIM_COORDINATES
from limb.dynamics import external_torque, gravity_torque, inertial_torque
from limb.io.loads import external_loads_on, read_external_loads
from limb.io.storage import read_storage
from limb.model import LimbModel
from limb.trial import (
    floating_inverse_dynamics,
    resample_loads,
    smooth_derivatives,
    trial_coordinates,
)
from online.estimator import (
    FLAG_INFEASIBLE,
    FLAG_KNEE,
    FLAG_NONFINITE,
    FLAG_SOLVER,
    ForceEstimator,
)
from online.trial import compare_forces, estimate_trial

S01 = FIXTURES / "subject01"
MAIN = ("glut_med1_r", "glut_med2_r", "glut_med3_r", "glut_max1_r", "glut_max2_r",
        "glut_max3_r", "iliacus_r", "psoas_r", "rect_fem_r", "vas_med_r", "vas_int_r",
        "vas_lat_r", "semimem_r", "semiten_r", "bifemlh_r", "bifemsh_r", "med_gas_r",
        "lat_gas_r", "soleus_r", "tib_ant_r", "tib_post_r")


@pytest.fixture(scope="module")
def scaled(tmp_path_factory):
    from offline_tables.model_build import build_model

    out = tmp_path_factory.mktemp("subject01_model")
    build_model(S01 / "subject01_simbody.osim", out)
    return out


@pytest.fixture(scope="module")
def walk():
    kin = read_storage(S01 / "subject01_walk1_ik.mot")
    spec = read_external_loads(S01 / "subject01_walk1_grf.xml")
    loads = external_loads_on(read_storage(S01 / "subject01_walk1_grf.mot"), spec, "calcn_r")
    return kin, loads


def _id(model_dir, kin, loads):
    fl, leg = LimbModel(model_dir, floating_base=True), LimbModel(model_dir)
    d = smooth_derivatives(kin.time, trial_coordinates(kin, fl.coordinates), 6.0)
    L = resample_loads(loads, kin.time)
    return fl, leg, d, L, floating_inverse_dynamics(fl, leg, d.q, d.v, d.a, L.force, L.point,
                                                   L.moment)


def _id_errors(model_dir, kin, loads):
    *_, fd = _id(model_dir, kin, loads)
    ref = read_storage(S01 / "InverseDynamicsOutput.sto")
    # OpenSim's setup asks for 0.4-1.6 s of kinematics that start at 0.5 s: its first 0.1 s
    # and ours come from each tool's end extension (OpenSim: odd reflection; limb: a predictor),
    # so the comparison starts 0.1 s into the data
    ok = ((kin.time >= kin.time[0] + 0.1) & (kin.time <= ref.time[-1])
          & np.all(np.isfinite(fd.tau_muscle), axis=1))
    out = {}
    for j, c in enumerate(COORDINATES):
        os_name, s = OPENSIM_COORDINATES[c]
        y = s * np.interp(kin.time[ok], ref.time, ref.column(os_name + "_moment"))
        x = fd.tau_muscle[ok, j]
        out[c] = (np.corrcoef(x, y)[0, 1], np.sqrt(np.mean((x - y) ** 2)) / np.ptp(y))
    return out


def test_floating_inverse_dynamics_matches_opensim_id_on_the_scaled_model(scaled, walk):
    errs = _id_errors(scaled, *walk)
    for c, (r, rel) in errs.items():
        assert r > 0.99, (c, r)
        assert rel < 0.03, (c, rel)  # RMSE below 3 % of OpenSim's range
    generic = _id_errors(None, *walk)
    # the generic limb's segment lengths and masses differ from the subject's: worse
    assert np.mean([g[1] for g in generic.values()]) > np.mean([e[1] for e in errs.values()])


def test_leg_rows_equal_limb_dynamics_on_the_floating_model(walk):
    kin, loads = walk
    fl, leg, d, L, fd = _id(None, kin, loads)
    for i in (5, 40, 80):
        cfg = fl.configuration(d.q[i], check=False)
        tau = -(inertial_torque(cfg, d.v[i], d.a[i]) + gravity_torque(cfg)
                + external_torque(cfg, L.force[i], L.point[i], L.moment[i]))
        assert np.abs(tau[6:] - fd.tau_muscle[i]).max() < 1e-9
        assert np.abs(tau[:6] - fd.pelvis_load[i]).max() < 1e-9


def test_tau_full_path_equals_the_fixed_base_step_when_the_pelvis_is_still(limb_model):
    fl = LimbModel(floating_base=True)
    q = np.radians([30, 5, -5, 60, 10, 3])
    F, P, M = np.array([10.0, 300.0, -5.0]), np.array([0.1, -0.85, 0.1]), np.array([0, 0, 1.0])
    q12 = np.r_[np.zeros(6), q][None]
    z = np.zeros((1, 12))
    fd = floating_inverse_dynamics(fl, limb_model, q12, z, z, F[None], P[None], M[None])
    est = ForceEstimator(limb_model, solver="qp")
    a = est.step(q, F, P, M).copy()
    b = est.step(q, tau_full=fd.tau_full[0]).copy()
    assert np.abs(a.forces - b.forces).max() < 1e-6
    assert np.abs(a.knee - b.knee).max() < 1e-6
    assert a.flags == b.flags


def test_qp_against_opensim_static_optimisation(scaled, walk):
    kin, loads = walk
    res = estimate_trial(kin, loads, model_dir=scaled, solver="qp", dynamic=True)
    assert res.batch.forces.shape == (kin.n_rows, 43)
    so = read_storage(FIXTURES / "opensim" / "subject01_so_nophys_forces.sto")
    # every SO frame is solved without reserves, within the bounds (a few frames may carry
    # the knee flag: the reaction cannot be split into compression and cruciate tension)
    rows = np.searchsorted(res.time, so.time - 1e-3)
    assert np.all(res.batch.flags[rows] & (FLAG_NONFINITE | FLAG_INFEASIBLE | FLAG_SOLVER) == 0)
    assert np.count_nonzero(res.batch.flags[rows] & FLAG_KNEE) <= 0.1 * rows.size
    f = res.batch.forces[rows]
    assert f.min() >= 0.0 and np.all(f <= LimbModel(scaled).muscles.max_isometric_force + 1e-6)
    medians = {}
    for fn, floor in (("subject01_so_nophys_forces.sto", 0.95),
                      ("subject01_so_forces.sto", 0.90)):
        cmp = compare_forces(res.time, res.batch.names, res.batch.forces,
                             read_storage(FIXTURES / "opensim" / fn))
        assert len(cmp) == 43 and all(c.n == so.n_rows for c in cmp)
        medians[fn] = np.median([c.r for c in cmp if c.name in MAIN])
        assert medians[fn] > floor, (fn, medians[fn])
    # the muscle-physiology run differs more from the ideal-force QP than the ideal-force run
    assert medians["subject01_so_forces.sto"] < medians["subject01_so_nophys_forces.sto"]


def test_compiled_floating_inverse_dynamics_equals_pinocchio(walk):  # type: ignore[no-untyped-def]
    """online.dynamics.FloatingDynamicsKernel == limb.trial.floating_inverse_dynamics (the
    Pinocchio reference) on subject01's walk, with velocities and accelerations, every row
    (NaN rows where the loads are missing, in both)."""
    from limb.io.storage import read_storage
    from limb.model import LimbModel
    from limb.trial import (
        floating_inverse_dynamics,
        has_pelvis,
        resample_loads,
        smooth_derivatives,
        trial_coordinates,
    )
    from online.dynamics import FloatingDynamicsKernel

    kin = read_storage(S01 / "subject01_walk1_ik.mot")
    assert has_pelvis(kin)
    leg = LimbModel()
    fl = LimbModel(floating_base=True)
    d = smooth_derivatives(kin.time, trial_coordinates(kin, fl.coordinates), 6.0)
    from limb.io.loads import select_foot_loads

    loads, _ = select_foot_loads(S01 / "subject01_walk1_grf.mot", S01 / "subject01_walk1_grf.xml")
    rl = resample_loads(loads, kin.time)
    ref = floating_inverse_dynamics(fl, leg, d.q, d.v, d.a, rl.force, rl.point, rl.moment)
    got = FloatingDynamicsKernel(fl, leg)(fl, leg, d.q, d.v, d.a, rl.force, rl.point,
                                          rl.moment)
    for a, b in ((got.tau_full, ref.tau_full), (got.tau_muscle, ref.tau_muscle),
                 (got.pelvis_load, ref.pelvis_load)):
        assert np.array_equal(np.isnan(a), np.isnan(b))
        ok = ~np.isnan(b)
        assert ok.sum() > 100
        assert np.abs(a[ok] - b[ok]).max() < 1e-9 * max(1.0, np.abs(b[ok]).max())


def test_scaled_subject_model_gets_the_compiled_geometry(scaled):  # type: ignore[no-untyped-def]
    """A scaled subject model (its moving points are Multiplier(SimmSpline) functions) now
    takes the compiled geometry: equal to limb.paths at random configurations, and the
    estimator without a table runs its compiled tick."""
    from limb.functions import Multiplier
    from limb.paths import MusclePaths
    from online.estimator import ForceEstimator
    from online.geometry import CompiledGeometry, GeometryArrays

    model = LimbModel(scaled)
    paths = MusclePaths(model)
    assert any(isinstance(f, Multiplier) for f in paths.arrays().moving)  # the premise
    assert GeometryArrays.supported(paths)
    geo = CompiledGeometry(paths)
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(model.ranges[:, 0], model.ranges[:, 1])
        ref = paths.at(q, check=False)
        L, C, T = geo.at(q)
        assert np.abs(C - ref.C).max() < 1e-12 and np.abs(L - ref.lengths).max() < 1e-12
        assert np.abs(T - ref.C_knee_translation).max() < 1e-12
    est = ForceEstimator(model)
    assert est.engine.available and est.fast_tick is not None
