"""The compiled dual Newton QP (online.dual_qp.DualQP) against DAQP, the closed form and the
least-residual fallback."""

import numpy as np
import pytest
from online_problems import HEAVY, LIGHT, foot_load
from test_solvers import problem, subset_problem

from limb.dynamics import external_torque, gravity_torque
from limb.errors import InputError, SolverError
from limb.paths import MusclePaths
from online.dual_qp import CONVERGED, INFEASIBLE, NONFINITE, DualQP
from online.qp_base import Status
from online.solvers import DaqpQP, least_residual, make_solver

TOL_ACT = 1e-6  # activation agreement with DAQP


def solve_pair(C, tau, f_max, c):
    """Forces from a fresh DualQP and DaqpQP, and the two solvers."""
    n, m = C.shape
    dual, daqp = DualQP(n, f_max, c), DaqpQP(n, f_max, c)
    Fd, Fa = np.zeros(m), np.zeros(m)
    assert (dual.solve(C, tau, Fd) != Status.FAILED) and (daqp.solve(C, tau, Fa) != Status.FAILED)
    return Fd, Fa, dual, daqp


def random_problem(rng, m, *, zero_frac=0.0):
    """Moment arms [m], F_max [N], weights, and a torque that a box activation meets."""
    n = 6
    C = rng.normal(size=(n, m)) * rng.uniform(0.005, 0.08, size=(n, 1))
    if zero_frac:
        C[:, rng.random(m) < zero_frac] = 0.0  # muscles that do not cross a coordinate
    f_max = rng.uniform(100.0, 3000.0, m)
    c = rng.uniform(0.2, 5.0, m)
    a_true = np.clip(rng.uniform(-0.4, 1.4, m), 0.0, 1.0)  # some at each bound
    return C, C @ (a_true * f_max), f_max, c


@pytest.mark.parametrize("seed", range(40))
def test_random_feasible_problems_match_daqp(seed):
    rng = np.random.default_rng(seed)
    C, tau, f_max, c = random_problem(rng, int(rng.integers(8, 60)),
                                      zero_frac=0.4 if seed % 3 == 0 else 0.0)
    Fd, Fa, dual, daqp = solve_pair(C, tau, f_max, c)
    assert dual.kernel_status == CONVERGED
    assert (dual.status == Status.SOLVED)
    assert (daqp.status == Status.SOLVED)
    a = Fd / f_max
    assert a.min() >= 0.0 and a.max() <= 1.0  # the bounds hold exactly, not to a tolerance
    assert np.abs(a - Fa / f_max).max() < TOL_ACT
    rn = np.linalg.norm(C * f_max, axis=1)
    assert np.all(np.abs(C @ Fd - tau) <= 1e-10 * rn)  # the documented residual test
    assert not np.any(dual.reserve)


def test_random_problems_hit_both_bounds_somewhere():
    """The premise of the random test: the bounds are active, so it is not the closed form."""
    lo = hi = 0
    for seed in range(40):
        rng = np.random.default_rng(seed)
        C, tau, f_max, c = random_problem(rng, int(rng.integers(8, 60)))
        Fd, *_ = solve_pair(C, tau, f_max, c)
        lo += int(np.sum(Fd == 0.0))
        hi += int(np.sum(Fd == f_max))
    assert lo > 20 and hi > 5


REAL = [(name, q, fy) for name, q, fy in LIGHT] + [
    ("bounded_70", [40, 0, 0, 70, 10, 0], 800.0), ("bounded_45", [25, 3, -2, 45, 5, 1], 600.0)]


@pytest.mark.parametrize("case", REAL, ids=[c[0] for c in REAL])
def test_real_limb_problems_match_daqp(limb_model, case):
    C, tau = problem(limb_model, case[1], case[2])
    ms = limb_model.muscles
    for c in (np.ones(C.shape[1]), np.linspace(0.3, 3.0, C.shape[1])):  # uniform and not
        Fd, Fa, dual, daqp = solve_pair(C, tau, ms.max_isometric_force, c)
        assert (dual.status == Status.SOLVED) and (daqp.status == Status.SOLVED), case[0]
        assert np.abs((Fd - Fa) / ms.max_isometric_force).max() < TOL_ACT, case[0]


def test_bounded_real_problem_has_active_bounds(limb_model):
    C, tau = problem(limb_model, [40, 0, 0, 70, 10, 0], 800.0)
    ms = limb_model.muscles
    Fd, *_ = solve_pair(C, tau, ms.max_isometric_force, np.ones(C.shape[1]))
    closed = make_solver("closed-form", limb_model.n, ms.max_isometric_force, ms.areas,
                         ms.specific_tension)
    F0 = np.zeros(C.shape[1])
    closed.solve(C, tau, F0)
    assert F0.min() < 0 and np.sum(Fd == 0.0) >= 5  # the bounds matter and are met exactly


def squat_sequence(model, k=60):
    """Slowly changing real problems: a squat from 20 to 80 deg knee flexion under a growing
    heel load (MusclePaths.at(q).C, tau = -(tau_G + tau_Ext))."""
    paths = MusclePaths(model)
    out = []
    for s in np.linspace(0.0, 1.0, k):
        q = np.radians([15 + 35 * s, 1.0, 0.0, 20 + 60 * s, 5 + 15 * s, 1.0])
        F, P, M = foot_load(model, q, 100.0 + 500.0 * s)
        cfg = model.configuration(q)
        tau = -(gravity_torque(cfg) + external_torque(cfg, F, P, M))
        out.append((paths.at(q).C.copy(), tau))
    return out


def test_warm_started_sequence_equals_cold_solves_and_daqp(limb_model):
    seq = squat_sequence(limb_model)
    ms = limb_model.muscles
    fm, m = ms.max_isometric_force, len(ms.names)
    c = np.ones(m)
    warm, daqp = DualQP(limb_model.n, fm, c), DaqpQP(limb_model.n, fm, c)
    Fw, Fc, Fa = np.zeros(m), np.zeros(m), np.zeros(m)
    it_warm = it_cold = 0
    active = 0
    for C, tau in seq:
        cold = DualQP(limb_model.n, fm, c)
        assert (warm.solve(C, tau, Fw) != Status.FAILED)
        assert (cold.solve(C, tau, Fc) != Status.FAILED)
        assert (daqp.solve(C, tau, Fa) != Status.FAILED)
        assert warm.kernel_status == cold.kernel_status == CONVERGED
        assert np.abs(Fw - Fc).max() / fm.max() < 1e-9
        assert np.abs((Fw - Fa) / fm).max() < TOL_ACT
        it_warm += warm.iterations
        it_cold += cold.iterations
        active += int(np.sum(Fw == 0.0))
    assert active > 0  # bounds active along the way
    assert np.any(warm.y != 0.0)  # the multiplier is carried between calls
    assert it_warm < it_cold  # and the warm start saves iterations


@pytest.mark.parametrize("case", LIGHT, ids=[c[0] for c in LIGHT])
def test_equals_closed_form_when_no_bound_is_active(limb_model, case):
    C, tau, keep = subset_problem(limb_model, case[1], 11)
    ms = limb_model.muscles
    fmax, areas = ms.max_isometric_force[keep], ms.areas[keep]
    F, ss = {}, {}
    for kind in ("closed-form", "dual"):
        F[kind] = np.zeros(C.shape[1])
        ss[kind] = make_solver(kind, limb_model.n, fmax, areas, ms.specific_tension)
        assert (ss[kind].solve(C, tau, F[kind]) != Status.FAILED)
    assert F["closed-form"].min() > 0.0 and np.all(F["closed-form"] < fmax)  # the premise
    assert np.abs(F["dual"] - F["closed-form"]).max() < 1e-6  # N
    # from y = 0 every muscle is at a kink and counted free: the first Newton step is the
    # closed form's multiplier, so one step solves it
    assert ss["dual"].iterations <= 2  # (a second one polishes the round-off)


def test_infeasible_sample_uses_reserves_and_least_residual(limb_model):
    C, tau = problem(limb_model, HEAVY[1], HEAVY[2])
    fm = limb_model.muscles.max_isometric_force
    m = C.shape[1]
    c = np.ones(m)
    dual = DualQP(limb_model.n, fm, c)
    F = np.zeros(m)
    assert (dual.solve(C, tau, F) != Status.FAILED)
    assert dual.kernel_status == INFEASIBLE  # the weak-duality certificate, not the iteration cap
    assert not (dual.status == Status.SOLVED)
    assert np.abs(dual.reserve).max() > 1.0  # N m: far beyond the muscles
    from online.qp_base import least_residual_bvls

    a_ref, r_ref = least_residual_bvls(C * fm, tau, c, dual.r_opt)  # the scipy reference
    assert np.abs(dual.reserve - r_ref).max() < 1e-6 * np.abs(r_ref).max()
    obj = np.sum((dual.reserve / dual.r_opt) ** 2) + c @ (F / fm) ** 2
    obj_ref = np.sum((r_ref / dual.r_opt) ** 2) + c @ a_ref**2
    assert obj <= obj_ref * (1 + 1e-9)  # the optimum (activations are round-off-determined)
    assert np.abs(C @ F + dual.reserve - tau).max() < 1e-6
    assert np.all(np.isfinite(F))
    assert not np.any(dual.y)  # the diverging multiplier is not kept as the next warm start
    # the next, feasible sample is solved exactly again (the warm start was reset)
    C2, tau2 = problem(limb_model, LIGHT[0][1], LIGHT[0][2])
    Fd, Fa, *_ = solve_pair(C2, tau2, fm, c)
    assert (dual.solve(C2, tau2, F) != Status.FAILED)
    assert (dual.status == Status.SOLVED)
    assert dual.kernel_status == CONVERGED
    assert not np.any(dual.reserve)
    assert np.abs((F - Fa) / fm).max() < TOL_ACT


def test_slightly_infeasible_sample_is_detected(limb_model):
    """Just beyond what the muscles can do: found infeasible as DAQP does, not capped."""
    C, tau = problem(limb_model, [40, 0, 0, 70, 10, 0], 800.0)
    fm = limb_model.muscles.max_isometric_force
    c = np.ones(C.shape[1])
    daqp, F = DaqpQP(6, fm, c), np.zeros(C.shape[1])
    lo, hi = 1.0, 50.0  # bisect the load factor at which the sample becomes infeasible
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        daqp.solve(C, mid * tau, F)
        lo, hi = (mid, hi) if (daqp.status == Status.SOLVED) else (lo, mid)
    assert lo > 1.0
    for f, feasible in ((0.999, True), (1.001, False)):
        Fd, Fa, dual, daqp = solve_pair(C, f * lo * tau, fm, c)
        assert (dual.status == Status.SOLVED) is (daqp.status == Status.SOLVED) is feasible
        assert dual.kernel_status == (CONVERGED if feasible else INFEASIBLE)
        assert np.abs((Fd - Fa) / fm).max() < TOL_ACT


def test_degenerate_problems_converge_or_fall_back_without_nan():
    rng = np.random.default_rng(3)
    C, tau, fm, c = random_problem(rng, 43)
    a_true = rng.uniform(0.1, 0.6, 43)
    # a zero row with zero torque: feasible, H singular in that direction
    Cz = C.copy()
    Cz[2] = 0.0
    Fd, Fa, dual, _ = solve_pair(Cz, Cz @ (a_true * fm), fm, c)
    assert dual.kernel_status == CONVERGED and np.abs((Fd - Fa) / fm).max() < TOL_ACT
    # the same row with a torque: no muscle can make it
    t = Cz @ (a_true * fm)
    t[2] = 5.0
    Fd, _, dual, daqp = solve_pair(Cz, t, fm, c)
    assert not (dual.status == Status.SOLVED)
    assert not (daqp.status == Status.SOLVED)
    assert np.isfinite(Fd).all()
    assert dual.reserve[2] == pytest.approx(5.0, abs=1e-9)
    # fewer muscles than rows: at most 4 free muscles, the Levenberg shift is what keeps the
    # Newton system solvable
    C4, fm4, c4 = C[:, :4], fm[:4], c[:4]
    Fd, Fa, dual, _ = solve_pair(C4, C4 @ (fm4 * [0.3, 1.0, 0.0, 0.7]), fm4, c4)
    assert dual.kernel_status == CONVERGED and np.abs((Fd - Fa) / fm4).max() < TOL_ACT
    Fd, _, dual, daqp = solve_pair(C4, C4 @ (fm4 * 0.5) + 1.0, fm4, c4)
    assert dual.kernel_status == INFEASIBLE
    assert not (dual.status == Status.SOLVED)
    assert not (daqp.status == Status.SOLVED)
    assert np.isfinite(Fd).all()
    # two equal rows with different torques: inconsistent, caught at once
    Cd = C.copy()
    Cd[3] = Cd[2]
    t = Cd @ (a_true * fm)
    t[3] += 1.0
    Fd, _, dual, _ = solve_pair(Cd, t, fm, c)
    assert dual.kernel_status == INFEASIBLE
    assert not (dual.status == Status.SOLVED)
    assert np.isfinite(Fd).all()
    # a non-finite torque: a failed solve, no exception, and the next solve is clean
    dual = DualQP(6, fm, c)
    F = np.zeros(43)
    bad = tau.copy()
    bad[0] = np.nan
    assert not (dual.solve(C, bad, F) != Status.FAILED)
    assert dual.kernel_status == NONFINITE
    assert not (dual.status == Status.SOLVED)
    assert (dual.solve(C, tau, F) != Status.FAILED)
    assert (dual.status == Status.SOLVED)
    assert np.isfinite(F).all()


def test_iteration_cap_falls_back(limb_model):
    """One Newton step allowed and a cold start on a bounded sample: not converged, so the
    least-residual answer (feasible: reserves within tolerance is what decides)."""
    C, tau = problem(limb_model, [40, 0, 0, 70, 10, 0], 800.0)
    fm = limb_model.muscles.max_isometric_force
    c = np.ones(C.shape[1])
    dual = DualQP(6, fm, c, max_iter=1)
    F = np.zeros(C.shape[1])
    assert (dual.solve(C, tau, F) != Status.FAILED)
    assert dual.kernel_status != CONVERGED
    assert dual.iterations >= 2  # the capped Newton step, then the least-residual ones
    from online.qp_base import least_residual_bvls

    a_ref, r_ref = least_residual_bvls(C * fm, tau, c, dual.r_opt)
    assert np.abs(F - a_ref * fm).max() < 1e-6 * fm.max()
    assert np.abs(dual.reserve - r_ref).max() < 1e-7


def test_make_solver_and_its_error_message(limb_model):
    ms = limb_model.muscles
    s = make_solver("dual", limb_model.n, ms.max_isometric_force, ms.areas,
                    ms.specific_tension, tol=1e-11, max_iter=50)
    assert isinstance(s, DualQP) and s.name == "dual" and s.tol == 1e-11 and s.max_iter == 50
    C, tau = problem(limb_model, LIGHT[1][1], LIGHT[1][2])
    F = np.zeros(C.shape[1])
    assert (s.solve(C, tau, F) != Status.FAILED)
    assert (s.status == Status.SOLVED)
    assert s.iterations >= 1
    ref = make_solver("daqp", limb_model.n, ms.max_isometric_force, ms.areas,
                      ms.specific_tension)
    Fa = np.zeros(C.shape[1])
    ref.solve(C, tau, Fa)
    assert np.abs((F - Fa) / ms.max_isometric_force).max() < TOL_ACT
    with pytest.raises(SolverError) as err:
        make_solver("lbfgs", 6, np.ones(3), np.ones(3), 1.0)
    assert str(err.value) == ("unknown solver 'lbfgs'; choose closed-form, qp, daqp, dual, "
                              "or qp:<backend> (e.g. qp:daqp, qp:quadprog); in Python also "
                              "fusion (with the Hill model's emg_muscles)")
    with pytest.raises(InputError):
        DualQP(6, np.ones(3), np.array([1.0, 0.0, 1.0]))


def test_estimator_step_with_the_dual_solver(limb_model):
    from online.estimator import ForceEstimator

    dual = ForceEstimator(limb_model, None, solver="dual")
    exact = ForceEstimator(limb_model, None, solver="daqp")
    for deg, fy in ((30.0, 300.0), (60.0, 500.0), (90.0, 400.0)):
        q = np.radians([0.6 * deg, 0, 0, deg, 0.2 * deg, 0])
        F, P, M = foot_load(limb_model, q, fy)
        a = dual.step(q, F, P, M).copy()
        b = exact.step(q, F, P, M).copy()
        assert a.flags == b.flags
        assert np.abs(a.activations - b.activations).max() < TOL_ACT


def test_cli_accepts_the_dual_solver(tmp_path, capsys):
    from importlib import resources
    from pathlib import Path

    from limb.cli import main
    from limb.io.loads import loads_from_columns
    from limb.io.storage import read_storage
    from online.trial import estimate_trial

    squat = Path(str(resources.files("limb"))) / "data" / "squat"
    ik, loads = squat / "squat_6kg_ik.mot", squat / "squat_6kg_loads.mot"
    out = tmp_path / "f.sto"
    assert main(["estimate", "--kinematics", str(ik), "--external-loads", str(loads),
                 "--solver", "dual", "-o", str(out)]) == 0
    assert "solver dual" in capsys.readouterr().out
    kin = read_storage(ik)
    ref = estimate_trial(kin, loads_from_columns(read_storage(loads)), solver="daqp")
    labels, data = ref.columns()
    st = read_storage(out)
    assert list(st.labels) == labels
    cols = [i for i, lab in enumerate(labels) if lab.endswith("_force_N")]
    assert len(cols) >= 43
    # %.10g in the file; both solvers are exact
    assert np.allclose(st.data[:, cols], data[:, cols], rtol=1e-6, atol=1e-3)


def test_compiled_least_residual_equals_scipy_bvls(limb_model):
    """The compiled least-residual kernel (the reserve-augmented problem's strongly concave
    dual) gives scipy BVLS's solution, on the real infeasible samples and on random ones with
    very different residual sizes; and it stays far below a millisecond."""
    import time

    from online.qp_base import least_residual_bvls

    fm = limb_model.muscles.max_isometric_force
    cases = [(*problem(limb_model, HEAVY[1], HEAVY[2]), fm)]
    rng = np.random.default_rng(4)
    for scale in (1.02, 1.5, 10.0, 1e3):
        C, tau, f_max, _ = random_problem(rng, 43)
        cases.append((C, scale * (C @ f_max), f_max))  # beyond every muscle at full force
    for C, tau, f in cases:
        c = np.linspace(0.5, 2.0, C.shape[1])
        a, r = least_residual(C * f, tau, c, 1e-3)
        a_ref, r_ref = least_residual_bvls(C * f, tau, c, 1e-3)
        obj = np.sum((r / 1e-3) ** 2) + c @ a**2
        obj_ref = np.sum((r_ref / 1e-3) ** 2) + c @ a_ref**2
        assert obj <= obj_ref * (1 + 1e-9) + 1e-9  # as good as BVLS (it is the optimum)
        assert np.abs(r - r_ref).max() < 1e-6 * (1.0 + np.abs(tau).max())  # the kernel's bound
        assert a.min() >= 0.0 and a.max() <= 1.0
        if obj < 1e6:  # the muscles' share of the objective is above round-off: a is unique
            assert np.abs(a - a_ref).max() < 1e-6
        # (with reserves of ~1e3 N m the muscles' c a^2 sits at 1e-12 of the objective: every
        # activation within round-off of the optimum is as good, and BVLS picks one of them)
    C, tau, _ = cases[0]
    least_residual(C * fm, tau, np.ones(43), 1e-3)  # compiled
    t0 = time.perf_counter()
    for _ in range(20):
        least_residual(C * fm, tau, np.ones(43), 1e-3)
    assert (time.perf_counter() - t0) / 20 < 2e-3  # s: not a timing claim, a sanity bound
