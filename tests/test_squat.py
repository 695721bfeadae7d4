"""The synthetic slow squats (limb.squat, examples/make_squat.py, limb/data/squat/): the robot
leg press (fixed pelvis, the foot moved) and the closed-chain squat of the 2022 paper's protocol
(the foot on a force plate, the pelvis moving), and FDM vs SGM on them (the paper's Table 3,
online.trial.fdm_vs_sgm)."""

from __future__ import annotations

import importlib.util
import math
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from limb.conventions import COORDINATES
from limb.errors import InputError
from limb.io.coordinates import coordinates_to_opensim
from limb.io.loads import FootLoads, loads_from_columns
from limb.io.storage import Storage, read_storage
from limb.model import FLOATING_COORDINATES, LimbModel
from limb.squat import LOADS_KG, closed_chain_squat, synthetic_squat
from limb.stats import r2_score
from online.trial import estimate_trial, fdm_vs_sgm

DATA = Path(str(resources.files("limb"))) / "data" / "squat"
K = COORDINATES.index("knee_flexion")


def _trial(load, kind=""):
    tag = f"{kind}{load:g}kg"
    kin = read_storage(DATA / f"squat_{tag}_ik.mot")
    loads = loads_from_columns(read_storage(DATA / f"squat_{tag}_loads.mot"))
    return kin, loads


def test_committed_files_are_what_make_squat_writes(tmp_path):
    spec = importlib.util.spec_from_file_location(
        "make_squat", Path(__file__).parents[1] / "examples" / "make_squat.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    written = mod.write_trials(tmp_path, seed=0)
    assert len(written) == 12
    for p in written:
        same = p.read_bytes() == (DATA / p.name).read_bytes()
        # (a bool, not the bytes: pytest's diff of two 50 kB strings takes minutes)
        assert same, f"{p.name} differs from the committed file: rerun examples/make_squat.py"
        assert p.stat().st_size < 100_000


def test_squat_shape_five_repetitions_and_coupling(limb_model):
    tr = synthetic_squat(0.0, seed=3, model=limb_model)
    knee = np.degrees(tr.q[:, K])
    assert knee.min() == pytest.approx(0.0, abs=1.0) and knee.max() == pytest.approx(100, abs=1)
    deep = knee > 50.0
    assert np.count_nonzero(np.diff(deep.astype(int)) == 1) == 5  # five descents
    hip = np.degrees(tr.q[:, COORDINATES.index("hip_flexion")])
    fit = np.polyval(np.polyfit(knee, hip, 2), knee)
    assert 0.98 < r2_score(hip, fit) < 1.0  # coupled to the knee, with noise
    assert np.all(np.isfinite(tr.force)) and np.all(tr.force[:, 1] > 0)  # pushes the foot up


def test_every_condition_is_solved_and_load_raises_knee_demand():
    peaks = []
    for load in LOADS_KG:
        kin, loads = _trial(load)
        res = estimate_trial(kin, loads, solver="qp")
        assert res.batch.forces.shape[0] == kin.n_rows
        assert np.all(res.batch.flags == 0)
        peaks.append(-np.percentile(res.batch.tau[:, K], 1))  # knee extensor demand [N m]
    assert peaks[0] < peaks[1] < peaks[2]


@pytest.mark.parametrize("load", LOADS_KG)
def test_fdm_vs_sgm_agreement_per_load(load):
    kin, loads = _trial(load)
    r = fdm_vs_sgm(kin, loads, cutoff_hz=3.0)
    assert r.sgm_agreement.n == kin.n_rows
    assert r.sgm_agreement.icc > 0.99
    assert r.sgm_agreement.sem_percent < 1.0
    # inertia is not zero (the comparison is not trivially equal) and gravity matters more
    assert np.abs(r.fdm - r.sgm).max() > 0.05
    assert r.pgm_agreement.sem_percent > r.sgm_agreement.sem_percent


def test_filter_choice_3hz_keeps_inertia_above_the_noise_6hz_does_not(limb_model):
    """Why the squat uses 3 Hz, not OpenSim's 6 Hz gait cutoff: on the same motion with and
    without the 0.2 deg marker noise, the noise's share of FDM - SGM (the inertia) stays below
    the inertia itself at 3 Hz and exceeds it at 6 Hz."""

    def diff(noise, cutoff):
        tr = synthetic_squat(6.0, seed=1, noise_deg=noise, force_noise_n=0.0, model=limb_model)
        labs, deg = coordinates_to_opensim(tr.q)
        st = Storage("k", labs, tr.time, deg, True, {})
        r = fdm_vs_sgm(st, FootLoads(tr.time, tr.force, tr.point, tr.moment), cutoff_hz=cutoff)
        return r.fdm - r.sgm

    for cutoff, below in ((3.0, True), (6.0, False)):
        clean, noisy = diff(0.0, cutoff), diff(0.2, cutoff)
        rms = math.sqrt(np.mean(clean**2))
        assert rms > 0.1
        assert (math.sqrt(np.mean((noisy - clean) ** 2)) < rms) is below


@pytest.mark.parametrize("load", LOADS_KG)
def test_fdm_vs_sgm_closed_chain_squat_meets_table_3(load):
    """The paper's Table 3 (SGM: ICC 1.000, SEM 0.042 % of the range) on its own protocol: a
    slow squat with the foot on a force plate. Computed from the committed files (0.2 deg
    joint noise, drift, 2 N force noise), not by construction: the FDM adds the inertia of
    every segment of the moving chain."""
    kin, loads = _trial(load, "closed_")
    r = fdm_vs_sgm(kin, loads, cutoff_hz=3.0)
    assert r.sgm_agreement.n == kin.n_rows
    assert r.sgm_agreement.icc > 0.9999
    assert r.sgm_agreement.sem_percent < 0.1
    d = np.abs(r.fdm - r.sgm)
    assert d.max() > 0.02  # the inertia is there, just small
    assert r.pgm_agreement.sem_percent > 10 * r.sgm_agreement.sem_percent  # gravity is not


def test_closed_chain_squat_keeps_the_foot_on_the_plate():
    kin, loads = _trial(6.0, "closed_")
    fl = LimbModel(floating_base=True)
    from limb.trial import trial_coordinates

    Q = trial_coordinates(kin, fl.coordinates)
    feet = np.array([fl.configuration(Q[i]).body_placement("calcn_r").translation
                     for i in range(0, kin.n_rows, 10)])
    sole = np.array([fl.configuration(Q[i]).body_placement("calcn_r").act(
        np.array([0.10, -0.03, 0.0])) for i in range(0, kin.n_rows, 10)])
    assert np.ptp(feet, axis=0).max() < 1e-4  # file rounding only (1e-3 deg, 1e-6 m)
    assert np.abs(sole[:, 1]).max() < 1e-4  # the sole point stays at height 0
    pelvis_y = kin.column("pelvis_ty")
    assert 0.25 < np.ptp(pelvis_y) < 0.45  # the body goes down and up
    fy = loads.force[:, 1]
    assert np.median(fy) == pytest.approx(0.5 * 66.0 * 9.80665, rel=0.02)
    assert np.allclose(loads.point, loads.point[0], atol=1e-9)  # a fixed point on the plate


def test_closed_chain_squat_checks_its_arguments(limb_model):
    with pytest.raises(InputError, match="closed_chain_squat needs reps >= 1"):
        closed_chain_squat(0.0, reps=0, model=limb_model)
    with pytest.raises(InputError, match="needs the fixed-base limb model"):
        closed_chain_squat(0.0, model=LimbModel(floating_base=True))


def test_fdm_vs_sgm_floating_base_equals_fixed_base_when_the_pelvis_stands_still(limb_model):
    """The floating-base path of fdm_vs_sgm (pelvis columns present, all zero: the ground is
    the pelvis frame) gives the fixed-base path's numbers on the same leg-press trial."""
    tr = synthetic_squat(6.0, seed=2, reps=2, model=limb_model)
    labs, deg = coordinates_to_opensim(tr.q)
    loads = FootLoads(tr.time, tr.force, tr.point, tr.moment)
    fixed = fdm_vs_sgm(Storage("k", labs, tr.time, deg, True, {}), loads, cutoff_hz=3.0)
    pel = np.zeros((tr.time.size, 6))
    st = Storage("k", list(FLOATING_COORDINATES) + list(labs), tr.time,
                 np.hstack([pel, deg]), True, {})
    floating = fdm_vs_sgm(st, loads, cutoff_hz=3.0)
    for a, b in ((fixed.fdm, floating.fdm), (fixed.sgm, floating.sgm),
                 (fixed.pgm, floating.pgm)):
        assert np.abs(a - b).max() < 1e-8 * np.abs(a).max()
    assert floating.sgm_agreement.sem_percent == pytest.approx(
        fixed.sgm_agreement.sem_percent, rel=1e-6)
