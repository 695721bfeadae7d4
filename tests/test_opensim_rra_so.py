"""limb's OpenSim-compatible objective against OpenSim 4.6 static optimisation on subject01
walk1 with the RRA-adjusted model and kinematics, physiology on (the tutorial
``Estimating_Joint_Reaction_Loads`` setup; fixtures and their generation in
``tests/fixtures/opensim_rra/PROVENANCE.md``)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FIXTURES

from limb.io.loads import select_foot_loads
from limb.io.storage import read_storage
from limb.model import LimbModel
from online.objective import Objective
from online.trial import compare_forces, estimate_trial

RRA = FIXTURES / "opensim_rra"
S01 = FIXTURES / "subject01"
MAIN = ("glut_med1_r", "glut_med2_r", "glut_med3_r", "glut_max1_r", "glut_max2_r",
        "glut_max3_r", "iliacus_r", "psoas_r", "rect_fem_r", "vas_med_r", "vas_int_r",
        "vas_lat_r", "semimem_r", "semiten_r", "bifemlh_r", "bifemsh_r", "med_gas_r",
        "lat_gas_r", "soleus_r", "tib_ant_r", "tib_post_r")
"""The main muscles of gait (examples/compare_opensim_so.py's list, 21: every choice of 16 of
them is covered by the per-muscle bound below)."""

OPENSIM = Objective("activation", 2.0, physiology=True, min_activation=0.01,
                    locked_joints=True)


@pytest.fixture(scope="module")
def models(tmp_path_factory):  # type: ignore[no-untyped-def]
    from offline_tables.model_build import build_model

    out = {}
    for knee in ("osim", "fourbar"):
        d = tmp_path_factory.mktemp(f"rra_{knee}")
        build_model(RRA / "subject01_rra_adjusted.osim", d, knee=knee)
        out[knee] = d
    return out


@pytest.fixture(scope="module")
def trial():  # type: ignore[no-untyped-def]
    kin = read_storage(RRA / "subject01_walk1_rra_q.mot")
    loads, _ = select_foot_loads(S01 / "subject01_walk1_grf.mot",
                                 S01 / "subject01_walk1_grf.xml", "calcn_r")
    return kin, loads


def _run(model_dir, trial, solver, objective=OPENSIM):  # type: ignore[no-untyped-def]
    kin, loads = trial
    # OpenSim's static optimisation differentiates the unfiltered RRA kinematics (its setup's
    # low-pass is -1): the full dynamic model on the same, unfiltered
    return estimate_trial(kin, loads, model_dir=model_dir, solver=solver, dynamic=True,
                          cutoff_hz=None, objective=objective)


@pytest.mark.parametrize("solver", ["dual", "qp"])
def test_agrees_with_opensim_static_optimisation(models, trial, solver):  # type: ignore[no-untyped-def]  # noqa: E501
    so = read_storage(RRA / "subject01_rra_so_forces.sto")
    res = _run(models["osim"], trial, solver)
    cmp = {c.name: c for c in compare_forces(res.time, res.batch.names, res.batch.forces, so)}
    assert len(cmp) == 43 and all(c.n == so.n_rows for c in cmp.values())
    r = np.array([cmp[n].r for n in MAIN])
    e = np.array([cmp[n].rmse for n in MAIN])
    assert np.median(r) >= 0.99 and np.median(e) <= 10.0, (np.median(r), np.median(e))
    assert e.max() <= 10.0, dict(zip(MAIN, e.round(1), strict=True))  # every main muscle
    # measured (dual): median r 1.0000, median RMSE 0.53 N, worst tib_ant_r 9.1 N
    assert np.median(e) < 1.0
    rows = np.searchsorted(res.time, so.time - 1e-6)
    assert np.all(res.batch.flags[rows] & ~(64 | 4) == 0)  # solved (knee split may flag)
    act = res.batch.activations[rows]
    assert act.min() >= 0.01 - 1e-9 and act.max() <= 1.0 + 1e-9  # OpenSim's bounds


def test_maximum_forces_are_opensims(models, trial):  # type: ignore[no-untyped-def]
    """F / a (the force-length-velocity maximum, :func:`online.objective.thelen_max_force`)
    equals OpenSim's force / activation at its frames: the speeds come from limb's spline of
    the same kinematics, so they agree to a few tenths of a per cent."""
    so = read_storage(RRA / "subject01_rra_so_forces.sto")
    sa = read_storage(RRA / "subject01_rra_so_activations.sto")
    res = _run(models["osim"], trial, "dual")
    rows = np.searchsorted(res.time, so.time - 1e-6)
    names = res.batch.names
    for n in MAIN:
        k = names.index(n)
        mine = res.batch.forces[rows, k] / res.batch.activations[rows, k]
        theirs = so.column(n) / sa.column(n)
        assert np.median(np.abs(mine / theirs - 1.0)) < 5e-3, n


def test_the_fitted_four_bar_and_the_free_toes_are_why_agreement_needs_the_options(
        models, trial):  # type: ignore[no-untyped-def]
    """Without the model's own knee kinematics (the fitted four-bar's moment arms differ by
    2-3 mm) and without the mtp row, the main muscles' RMSE grows: measured median 8.0 N and
    tib_ant_r 51 N (four-bar, no mtp row) against 0.5 N and 9 N."""
    so = read_storage(RRA / "subject01_rra_so_forces.sto")
    worst = {}
    for label, knee, locked in (("both", "osim", True), ("no mtp", "osim", False),
                                ("four-bar", "fourbar", False)):
        ob = Objective("activation", 2.0, True, 0.01, locked)
        res = _run(models[knee], trial, "dual", ob)
        cmp = {c.name: c for c in compare_forces(res.time, res.batch.names, res.batch.forces,
                                                 so)}
        worst[label] = (np.median([cmp[n].rmse for n in MAIN]), cmp["tib_ant_r"].rmse)
    assert worst["both"][0] < worst["no mtp"][0] < worst["four-bar"][0]
    assert worst["both"][1] < 10.0 < worst["no mtp"][1]


def test_locked_mtp_row_is_opensims_moment_arms():  # type: ignore[no-untyped-def]
    """The toe muscles' moment arms about the welded mtp equal OpenSim's ``computeMomentArm``
    about ``mtp_angle_r`` (values printed by OpenSim 4.6 for this model at the default pose;
    they do not depend on the other coordinates, checked there at knee -1 rad, ankle 0.3)."""
    import tempfile

    from offline_tables.model_build import build_model

    with tempfile.TemporaryDirectory() as tmp:
        build_model(RRA / "subject01_rra_adjusted.osim", tmp)
        m = LimbModel(tmp)
        names, R = m.locked_rows()
    assert names == ("mtp_angle_r",)
    ref = {"flex_dig_r": -0.006645106441632974, "flex_hal_r": -0.005944497267546661,
           "ext_dig_r": 0.005792175839835559, "ext_hal_r": 0.006771911323138554}
    for k, n in enumerate(m.muscles.names):
        assert R[0, k] == pytest.approx(ref.get(n, 0.0), abs=1e-12), n


def test_exponent_other_than_two_is_refused_in_one_line() -> None:
    from limb.errors import OptionError

    with pytest.raises(OptionError) as err:
        Objective("activation", 3.0)
    msg = str(err.value)
    assert "\n" not in msg and "3" in msg and "supported exponents are 2" in msg
