import numpy as np
import pytest
from test_solvers import problem

from limb.errors import InputError
from online.qp_base import Status
from online.solvers import FusionQP, ProxQP, QpsolversBackend

EMG = ("tib_ant_r", "soleus_r", "med_gas_r", "lat_gas_r")


def _setup(model, w, free=()):
    ms = model.muscles
    idx = [ms.index(n) for n in EMG]
    return idx, FusionQP(model.n, ms.max_isometric_force, np.ones(len(ms.names)), idx, w,
                         free_rows=free)


def test_zero_weight_is_the_plain_qp(limb_model):
    C, tau = problem(limb_model, [30, 0, 0, 40, 10, 0], 300.0)
    idx, fq = _setup(limb_model, 0.0)
    ms = limb_model.muscles
    F1, F2 = np.zeros(43), np.zeros(43)
    fq.solve_with_targets(C, tau, np.array([500.0, 100.0, 50.0, 50.0]), F1)
    exact = QpsolversBackend("daqp", limb_model.n, ms.max_isometric_force, np.ones(43))
    exact.solve(C, tau, F2)
    assert np.abs(F1 - F2).max() / ms.max_isometric_force.max() < 1e-6


def test_targets_pull_forces_and_keep_the_torques(limb_model):
    C, tau = problem(limb_model, [30, 0, 0, 40, 10, 0], 300.0)
    ms = limb_model.muscles
    plain = np.zeros(43)
    ProxQP(limb_model.n, ms.max_isometric_force, np.ones(43)).solve(C, tau, plain)
    idx, _ = _setup(limb_model, 0.0)
    target = plain[idx] + np.array([80.0, 300.0, 120.0, 60.0])
    dist = []
    for w in (0.1, 1.0, 10.0, 100.0):
        _, fq = _setup(limb_model, w)
        F = np.zeros(43)
        assert (fq.solve_with_targets(C, tau, target, F) != Status.FAILED)
        assert (fq.status == Status.SOLVED)
        assert np.abs(C @ F - tau).max() < 1e-6  # the measured torques are still met
        dist.append(np.abs(F[idx] - target).sum())
    assert all(b < a for a, b in zip(dist[:-1], dist[1:], strict=True))  # closer with w


def test_free_ankle_row_is_predicted_from_emg(limb_model):
    C, tau = problem(limb_model, [30, 0, 0, 40, 10, 0], 300.0)
    k = limb_model.coordinate_index("ankle_dorsiflexion")
    s = limb_model.coordinate_index("subtalar_inversion")
    idx, fq = _setup(limb_model, 10.0, free=(k, s))
    target = np.array([50.0, 900.0, 300.0, 150.0])
    F = np.zeros(43)
    assert (fq.solve_with_targets(C, tau, target, F) != Status.FAILED)
    keep = [i for i in range(6) if i not in (k, s)]
    assert np.abs((C @ F - tau)[keep]).max() < 1e-6
    # the ankle torque now follows the EMG muscles (plantarflexion: negative)
    assert (C @ F)[k] < 0
    assert np.abs(F[idx] - target).max() < 0.1 * target.max()
    with pytest.raises(InputError, match="fusion weight w = -1"):
        _setup(limb_model, -1.0)


def test_estimator_fusion_mode(limb_model):
    from online_problems import foot_load

    from online.estimator import ForceEstimator

    q = np.radians([30, 0, 0, 40, 10, 0])
    F, P, M = foot_load(limb_model, q, 300.0)
    plain = ForceEstimator(limb_model, solver="qp").step(q, F, P, M).copy()
    est = ForceEstimator(limb_model, solver="fusion", emg_muscles=EMG, fusion_weight=10.0)
    idx = est.emg_index
    target = plain.forces[idx] + np.array([100.0, 400.0, 150.0, 80.0])
    fused = est.step(q, F, P, M, hill_forces=target).copy()
    assert fused.flags == 0 and np.abs(fused.residual).max() < 1e-6
    assert np.abs(fused.forces[idx] - target).sum() < np.abs(plain.forces[idx] - target).sum()
    # the gastrocnemii cross the knee: EMG changes the knee solution and its forces too
    assert np.abs(fused.knee - plain.knee).max() > 1.0
    with pytest.raises(InputError, match=r"needs the muscles of its Hill forces: "
                       r"emg_muscles=\(\.\.\.\) in Python"):
        ForceEstimator(limb_model, solver="fusion")


def test_an_unknown_qpsolvers_backend_is_not_offered_for_install(limb_model) -> None:
    """``qp:bogus`` said "pip install bogus": a typo has no package; a known backend that is
    not installed is still offered."""
    pytest.importorskip("qpsolvers")
    from limb.errors import DependencyError
    from online.estimator import ForceEstimator

    with pytest.raises(DependencyError, match=r"^QP solver 'bogus' is not one qpsolvers knows; "
                       r"the installed ones are: "):
        ForceEstimator(limb_model, solver="qp:bogus")
    import qpsolvers

    from online.solvers import QPSOLVERS_KNOWN

    missing = [n for n in QPSOLVERS_KNOWN if n not in qpsolvers.available_solvers]
    if missing:  # (on this machine: gurobi, mosek, ...)
        with pytest.raises(DependencyError, match=rf"pip install {missing[0]} "):
            ForceEstimator(limb_model, solver=f"qp:{missing[0]}")
