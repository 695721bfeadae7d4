import numpy as np
import pytest
from online_problems import HEAVY, LIGHT, foot_load

from limb.paths import MusclePaths
from online.qp_base import Status
from online.solvers import ClosedForm, ProxQP, QpsolversBackend, make_solver


def problem(model, q_deg, fy):
    q = np.radians(q_deg)
    cfg = model.configuration(q)
    from limb.dynamics import external_torque, gravity_torque

    F, P, M = foot_load(model, q, fy)
    tau_mus = -(gravity_torque(cfg) + external_torque(cfg, F, P, M))
    return MusclePaths(model).compute(cfg).C, tau_mus


def solvers(model):
    ms = model.muscles
    return {name: make_solver(name, model.n, ms.max_isometric_force, ms.areas,
                              ms.specific_tension)
            for name in ("closed-form", "qp", "daqp", "qp:daqp", "qp:quadprog")}


def subset_problem(model, q_deg, seed):
    """Real moment arms, a muscle subset and a torque for which the closed form is strictly
    inside the bounds: tau = C W C^T lam with W C^T lam > 0 on the kept muscles."""
    C, _ = problem(model, q_deg, 0.0)
    rng = np.random.default_rng(seed)
    w = model.muscles.areas ** 2
    fm = model.muscles.max_isometric_force
    while True:
        lam = rng.normal(size=C.shape[0])
        F0 = w * (C.T @ lam)
        keep = F0 > 0
        if keep.sum() >= 10:
            break
    scale = 0.3 * np.min(fm[keep] / F0[keep])
    Cs = C[:, keep]
    tau = Cs @ (F0[keep] * scale)
    return Cs, tau, keep


@pytest.mark.parametrize("case", LIGHT, ids=[c[0] for c in LIGHT])
def test_qp_equals_closed_form_when_no_bound_is_active(limb_model, case):
    C, tau, keep = subset_problem(limb_model, case[1], 7)
    ms = limb_model.muscles
    fmax, areas = ms.max_isometric_force[keep], ms.areas[keep]
    ss = {name: make_solver(name, limb_model.n, fmax, areas, ms.specific_tension)
          for name in ("closed-form", "qp", "daqp", "qp:daqp", "qp:quadprog")}
    out = {k: np.zeros(C.shape[1]) for k in ss}
    for k, s in ss.items():
        assert (s.solve(C, tau, out[k]) != Status.FAILED)
    F = out["closed-form"]
    assert F.min() > 0.0 and np.all(F < fmax)  # no bound active: the premise of the test
    for k in ("qp", "daqp", "qp:daqp", "qp:quadprog"):
        assert np.abs(out[k] - F).max() < 1e-6, k  # N
    assert np.abs(C @ F - tau).max() < 1e-9


def test_bounded_qp_kkt_and_backends_agree(limb_model):
    # a heavier load: the unbounded solution pushes some muscles negative
    C, tau = problem(limb_model, [40, 0, 0, 70, 10, 0], 800.0)
    ss = solvers(limb_model)
    fm = limb_model.muscles.max_isometric_force
    F = {k: np.zeros(C.shape[1]) for k in ss}
    for k, s in ss.items():
        assert (s.solve(C, tau, F[k]) != Status.FAILED)
    assert F["closed-form"].min() < 0  # bounds matter here
    a = F["qp:daqp"] / fm
    for k in ("qp", "daqp", "qp:quadprog"):
        assert np.abs(F[k] / fm - a).max() < 1e-6, k  # activation
    # KKT at the exact solution: with c = 1, stationarity 2 a_i = (Fmax_i C_i)^T lam + mu_i
    qp = ss["qp:daqp"]
    assert (qp.status == Status.SOLVED)
    Ab = C * fm
    free = (a > 1e-7) & (a < 1 - 1e-7)
    lam, *_ = np.linalg.lstsq(Ab[:, free].T, 2 * a[free], rcond=None)
    assert np.abs(Ab[:, free].T @ lam - 2 * a[free]).max() < 1e-6
    g = Ab.T @ lam - 2 * a  # = -mu_i: >= 0 at the lower bound, <= 0 at the upper
    assert np.all(g[a <= 1e-7] <= 1e-6)
    assert np.all(g[a >= 1 - 1e-7] >= -1e-6)
    assert np.abs(C @ F["qp"] - tau).max() < 1e-6  # torque residual


def test_infeasible_sample_uses_reserves_and_least_residual(limb_model):
    C, tau = problem(limb_model, HEAVY[1], HEAVY[2])
    ms = limb_model.muscles
    qp = ProxQP(limb_model.n, ms.max_isometric_force, np.ones(len(ms.names)))
    exact = QpsolversBackend("daqp", limb_model.n, ms.max_isometric_force,
                             np.ones(len(ms.names)))
    F1, F2 = np.zeros(C.shape[1]), np.zeros(C.shape[1])
    assert (qp.solve(C, tau, F1) != Status.FAILED) and (exact.solve(C, tau, F2) != Status.FAILED)
    assert not (qp.status == Status.SOLVED) and not (exact.status == Status.SOLVED)
    assert np.abs(F1 - F2).max() / ms.max_isometric_force.max() < 1e-6
    # the muscles saturate where they help, and the reserve makes up the rest exactly
    assert np.abs(C @ F1 + qp.reserve - tau).max() < 1e-6


def test_closed_form_scale_invariance_and_errors(limb_model):
    C, tau = problem(limb_model, LIGHT[0][1], LIGHT[0][2])
    w = limb_model.muscles.areas ** 2
    a, b = np.zeros(C.shape[1]), np.zeros(C.shape[1])
    ClosedForm(w).solve(C, tau, a)
    ClosedForm(1e6 * w).solve(C, tau, b)
    assert np.abs(a - b).max() < 1e-9
    with pytest.raises(Exception, match="unknown solver 'lbfgs'"):
        make_solver("lbfgs", 6, np.ones(3), np.ones(3), 1.0)
    with pytest.raises(Exception, match="QP solver 'nosuch' is not one qpsolvers knows; the "
                       "installed ones are: "):
        make_solver("qp:nosuch", 6, np.ones(3), np.ones(3), 1.0)


def test_warm_started_proxsuite_follows_an_exact_solver_over_a_squat(limb_model):
    """A whole warm-started sequence (the bundled squat), not only single solves."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from online_step import squat

    from online.estimator import ForceEstimator

    Q, F, P, M = squat(limb_model, 1001)
    prox = ForceEstimator(limb_model, None, solver="qp")
    exact = ForceEstimator(limb_model, None, solver="daqp")
    worst = 0.0
    for i in range(0, 1001, 2):
        a = prox.step(Q[i], F[i], P[i], M[i]).copy()
        b = exact.step(Q[i], F[i], P[i], M[i]).copy()
        assert a.flags == b.flags
        worst = max(worst, float(np.abs(a.activations - b.activations).max()))
    assert worst < 1e-6


def test_proxsuite_warm_start_cap_restarts_cold(limb_model):
    """A warm start that does not converge within warm_max_iter is solved again cold (with the
    full max_iter): same answer as DAQP, counted in ``resolves``."""
    ms = limb_model.muscles
    fm, c = ms.max_isometric_force, np.ones(len(ms.names))
    capped = ProxQP(limb_model.n, fm, c, warm_max_iter=1)
    exact = QpsolversBackend("daqp", limb_model.n, fm, c)
    F1, F2 = np.zeros(len(ms.names)), np.zeros(len(ms.names))
    for _, q, load in LIGHT:
        C, tau = problem(limb_model, q, load)
        assert (capped.solve(C, tau, F1) != Status.FAILED)
        assert (exact.solve(C, tau, F2) != Status.FAILED)
        assert (capped.status == Status.SOLVED)
        assert np.abs(F1 - F2).max() / fm.max() < 1e-6
    assert capped.resolves >= 1
    assert capped.qp.settings.max_iter == 1  # the cap is restored after the cold solve
