"""online.session: the per-sample chain, and the solver protocol it types its solver with."""

from __future__ import annotations

import numpy as np
import pytest
from online_problems import under_foot

from limb.errors import InputError, SolverError
from limb.io.loads import loads_from_columns
from limb.io.storage import read_storage
from limb.trial import prepare_trial
from online.estimator import ForceEstimator
from online.qp_base import SolveInfo, Solver, Status
from online.session import AnkleHill, HillModel, Monitor, Session, Sink
from online.solvers import make_solver
from online.trial import estimate_trial

SQUAT = "limb/data/squat/squat_6kg"


@pytest.fixture(scope="module")
def squat(limb_model):  # type: ignore[no-untyped-def]
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    kin = read_storage(root / f"{SQUAT}_ik.mot")
    loads = loads_from_columns(read_storage(root / f"{SQUAT}_loads.mot"), body="calcn_r")
    return kin, loads, prepare_trial(kin, loads, limb_model)


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
def test_tick_equals_the_estimator_step(limb_model, squat, solver: str) -> None:
    _, _, trial = squat
    session = Session(limb_model, solver=solver)
    est = ForceEstimator(limb_model, solver=solver)
    sample = session.sample()
    for i in range(0, trial.time.size, 97):
        sample.q[:], sample.force[:] = trial.Q[i], trial.force[i]
        sample.point[:], sample.moment[:] = trial.point[i], trial.moment[i]
        sample.time = float(trial.time[i])
        got = session.tick(sample)
        ref = est.step(trial.Q[i], trial.force[i], trial.point[i], trial.moment[i])
        assert got.flags == ref.flags and got.time == trial.time[i]
        assert np.array_equal(got.step.forces, ref.forces)
        assert np.array_equal(got.step.knee, ref.knee)
        assert got.time_us >= got.step.time_us > 0


def test_tick_carries_the_knee_options(limb_model, squat) -> None:
    """Session(ligaments=..., tibial_slope=...) streams the same knee split as the estimator,
    the muscle forces those of the default split."""
    import math

    _, _, trial = squat
    a = math.radians(5.7)
    session = Session(limb_model, solver="dual", ligaments="pcl", tibial_slope=a)
    est = ForceEstimator(limb_model, solver="dual", ligaments="pcl", tibial_slope=a)
    flat = ForceEstimator(limb_model, solver="dual")
    sample = session.sample()
    moved = 0
    for i in range(0, trial.time.size, 97):
        sample.q[:], sample.force[:] = trial.Q[i], trial.force[i]
        sample.point[:], sample.moment[:] = trial.point[i], trial.moment[i]
        got = session.tick(sample)
        ref = est.step(trial.Q[i], trial.force[i], trial.point[i], trial.moment[i])
        assert np.array_equal(got.step.knee, ref.knee)
        f0 = flat.step(trial.Q[i], trial.force[i], trial.point[i], trial.moment[i])
        assert np.array_equal(got.step.forces, f0.forces)
        moved += int(abs(got.step.knee[0] - f0.knee[0]) > 1.0)
    assert moved > 0


def test_run_equals_estimate_trial(limb_model, squat) -> None:
    kin, loads, trial = squat
    a = Session(limb_model).run(trial)
    b = estimate_trial(kin, loads).batch
    assert np.array_equal(a.forces, b.forces) and np.array_equal(a.flags, b.flags)
    half = trial.rows(np.arange(trial.time.size) % 2 == 0)
    c = Session(limb_model).run(half)
    assert np.array_equal(c.forces, a.forces[::2])


class _Counting:
    """A monitor and a sink: counts ticks, alarms when the knee contact exceeds a limit."""

    def __init__(self, limit: float):
        self.limit = limit
        self.seen: list[float] = []

    def check(self, result) -> int:  # type: ignore[no-untyped-def]
        return 1 if result.step.knee[0] > self.limit else 0

    def write(self, result) -> None:  # type: ignore[no-untyped-def]
        self.seen.append(float(result.step.knee[0]))


def test_monitors_and_sinks_see_every_tick(limb_model, squat) -> None:
    _, _, trial = squat
    part = _Counting(limit=600.0)
    assert isinstance(part, Monitor) and isinstance(part, Sink)
    session = Session(limb_model, monitors=[part], sinks=[part])
    sample = session.sample()
    alarms = []
    for i in range(0, trial.time.size, 50):
        sample.q[:], sample.force[:], sample.point[:] = trial.Q[i], trial.force[i], trial.point[i]
        alarms.append(session.tick(sample).alarms)
    assert len(part.seen) == len(alarms)
    assert alarms == [int(k > 600.0) for k in part.seen]
    assert 0 < sum(alarms) < len(alarms)  # the limit is crossed, not always


def test_hill_model_drives_the_fusion_targets(limb_model) -> None:
    from limb.ankle.geometry import limb_geometry
    from limb.ankle.params import named_set
    from limb.ankle.predictor import AnklePredictor

    params = named_set("table1")
    pred = AnklePredictor(params, limb_geometry(muscles=params.muscle_names), 100.0)
    hill = AnkleHill(pred)
    assert isinstance(hill, HillModel)
    session = Session(limb_model, hill=hill, fusion_weight=1.0)
    assert session.estimator.solver_name == "fusion"
    sample = session.sample()
    sample.q[:] = np.radians([30.0, 0, 0, 40.0, 10.0, 0])
    sample.force[:], sample.point[:] = (10.0, 250.0, 0.0), under_foot(limb_model, sample.q)
    sample.emg = np.array([0.1, 0.6, 0.5, 0.4])
    for _ in range(5):
        out = session.tick(sample)
    hf = out.hill_forces.copy()
    assert np.all(hf >= 0) and hf[1] > 100.0 and out.envelope is sample.emg  # soleus active
    est = ForceEstimator(limb_model, solver="fusion", emg_muscles=hill.muscles,
                         fusion_weight=1.0)
    ref = est.step(sample.q, sample.force, sample.point, hill_forces=hf)
    assert np.allclose(out.step.forces, ref.forces, atol=1e-6)
    sample.emg = None
    assert np.all(np.isnan(session.tick(sample).hill_forces))  # no EMG this tick: no targets


def test_a_hill_model_needs_the_fusion_solver(limb_model) -> None:
    class Fake:
        muscles = ("soleus_r",)
        coordinates = ("ankle_dorsiflexion",)

        def step(self, envelope, q):  # type: ignore[no-untyped-def]
            return np.zeros(1)

        def predict(self, envelope, Q):  # type: ignore[no-untyped-def]
            return np.zeros((len(Q), 1))

    with pytest.raises(InputError) as err:
        Session(limb_model, hill=Fake(), solver="dual")
    assert str(err.value) == ("a Hill model's forces are targets of the 'fusion' solver; got "
                              "solver 'dual' (use solver='fusion', or drop hill=)")


def test_every_solver_follows_the_protocol_and_reports_info(limb_model, squat) -> None:
    _, _, trial = squat
    ms = limb_model.muscles
    est = ForceEstimator(limb_model)
    r = est.step(trial.Q[500], trial.force[500], trial.point[500])
    C, tau = est.C.copy(), r.tau.copy()
    for kind in ("closed-form", "dual", "qp", "daqp"):
        s = make_solver(kind, limb_model.n, ms.max_isometric_force, ms.areas,
                        ms.specific_tension)
        assert isinstance(s, Solver)
        F = np.zeros(len(ms.names))
        assert s.solve(C, tau, F) == Status.SOLVED
        info = s.info()
        assert isinstance(info, SolveInfo) and info.solved and info.solver == kind
        assert np.abs(info.residual).max() < 1e-6
        if s.bounded:
            assert info.active_lower.size > 0  # some muscles are off at the optimum
            assert np.all(F[info.active_lower] <= 1e-6)
        else:
            assert info.active_lower.size == 0 and F.min() < 0  # the closed form pulls < 0
    dual = make_solver("dual", limb_model.n, ms.max_isometric_force, ms.areas,
                       ms.specific_tension)
    dual.solve(C, tau, F)
    y = dual.info().multipliers
    assert y is not None and y.shape == (limb_model.n,) and np.any(y != 0)


def test_make_solver_names_an_unknown_option(limb_model) -> None:
    ms = limb_model.muscles
    with pytest.raises(SolverError) as err:
        make_solver("dual", 6, ms.max_isometric_force, ms.areas, ms.specific_tension, tolx=1)
    assert str(err.value) == ("solver 'dual' has no option 'tolx'; its options are: r_opt, "
                              "reserve_tolerance, tol, max_iter, min_activation, locked")
    with pytest.raises(SolverError, match="^solver 'closed-form' has no option 'tol'; its "
                       "options are: none$"):
        make_solver("closed-form", 6, ms.max_isometric_force, ms.areas, ms.specific_tension,
                    tol=1e-9)


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
def test_sample_kinds_run_the_fast_tick(limb_model, squat, solver: str) -> None:
    """The session's own samples of every kind (loads, tau_full, dynamic) are the tick's
    buffers and give what ForceEstimator.step gives; a sample of another kind is refused."""
    _, _, trial = squat
    session = Session(limb_model, solver=solver)
    est = ForceEstimator(limb_model, solver=solver)
    rng = np.random.default_rng(3)
    tf = session.sample("tau_full")
    dy = session.sample("dynamic")
    assert tf.tau_full is session.estimator.buffers.tf and dy.v is not None
    for i in range(0, trial.time.size, 211):
        TF = rng.normal(0.0, 20.0, limb_model.nv)
        tf.q[:] = trial.Q[i]
        tf.tau_full[:] = TF
        a = session.tick(tf).step.copy()
        b = est.step(trial.Q[i], tau_full=TF)
        assert a.flags == b.flags and np.array_equal(a.forces, b.forces)
        v, acc = rng.normal(0, 2.0, 6), rng.normal(0, 20.0, 6)
        dy.q[:], dy.force[:], dy.point[:] = trial.Q[i], trial.force[i], trial.point[i]
        dy.v[:], dy.a[:] = v, acc
        a = session.tick(dy).step.copy()
        b = est.step(trial.Q[i], trial.force[i], trial.point[i], (0.0, 0.0, 0.0), v, acc)
        assert a.flags == b.flags and np.array_equal(a.forces, b.forces)
    sc = session.estimator.engine.pack.scalars
    assert not sc[session.estimator.engine.tf_slot] and not sc[session.estimator.engine.dyn_slot]
    from limb.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match="sample kind"):
        session.sample("markers")


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
def test_bad_dynamic_and_tau_full_inputs_are_flagged_alike_on_every_path(limb_model, squat,
                                                                         solver: str) -> None:
    """A NaN in tau_full, v or a gives ``nonfinite`` and an acceleration or speed beyond a
    leg's (1e7 rad/s^2, 100 rad/s) ``implausible``, nothing computed, on the session's own
    samples (the compiled tick: NaN tau_full was ``solver`` there), on a user's Sample and in
    ForceEstimator.step and run; the limits themselves pass."""
    from limb.conventions import (
        FLAG_IMPLAUSIBLE,
        FLAG_NONFINITE,
        MAX_JOINT_ACCELERATION,
        MAX_JOINT_SPEED,
    )
    from online.session import Sample

    _, _, trial = squat
    session = Session(limb_model, solver=solver)
    est = ForceEstimator(limb_model, solver=solver)
    q, F, P = trial.Q[300], trial.force[300], trial.point[300]
    tf = session.sample("tau_full")
    tf.q[:] = q
    tf.tau_full[:] = 1.0
    tf.tau_full[1] = np.nan
    assert session.tick(tf).flags == FLAG_NONFINITE
    assert np.all(np.isnan(session.result.step.forces))
    bad_tf = np.ones(limb_model.nv)
    bad_tf[1] = np.nan
    assert est.step(q, tau_full=bad_tf).flags == FLAG_NONFINITE
    dy = session.sample("dynamic")
    dy.q[:], dy.force[:], dy.point[:] = q, F, P
    cases = {"nan v": (np.nan, 0.0, FLAG_NONFINITE), "nan a": (0.0, np.nan, FLAG_NONFINITE),
             "huge a": (0.0, 1e7, FLAG_IMPLAUSIBLE), "fast v": (100.0, 0.0, FLAG_IMPLAUSIBLE),
             "limits": (MAX_JOINT_SPEED, MAX_JOINT_ACCELERATION, 0)}
    V, A = [], []
    for name, (v3, a3, flag) in cases.items():
        v, a = np.zeros(6), np.zeros(6)
        v[3], a[3] = v3, a3
        V.append(v)
        A.append(a)
        dy.v[:], dy.a[:] = v, a
        got = session.tick(dy).flags
        own = Sample(q.copy(), F.copy(), P.copy(), v=v.copy(), a=a.copy())
        for fl in (got, session.tick(own).flags, est.step(q, F, P, (0, 0, 0), v, a).flags):
            assert fl & (FLAG_NONFINITE | FLAG_IMPLAUSIBLE) == flag, (name, fl)
        if flag:
            assert np.all(np.isnan(session.result.step.forces)), name
    out = est.run(np.tile(q, (5, 1)), np.tile(F, (5, 1)), np.tile(P, (5, 1)),
                  np.zeros((5, 3)), np.array(V), np.array(A))
    assert [int(f) & (FLAG_NONFINITE | FLAG_IMPLAUSIBLE) for f in out.flags] == \
        [c[2] for c in cases.values()]


def test_assigning_to_a_session_samples_field_fills_its_buffer(limb_model, squat) -> None:
    """``smp.q = q`` on a session's own sample copies into the tick's buffer (it was ignored:
    the next tick read the old values); a wrong shape, or a buffer the kind has not, is one
    line; a user's own Sample keeps plain attributes."""
    from online.session import Sample

    _, _, trial = squat
    session = Session(limb_model)
    smp = session.sample()
    buf = smp.q
    smp.q[:] = trial.Q[100]
    smp.force, smp.point = trial.force[100], trial.point[100]
    a = session.tick(smp).step.forces.copy()
    smp.q = trial.Q[500]  # rebinding: copied in
    assert smp.q is buf and np.array_equal(buf, trial.Q[500])
    smp.force, smp.point = trial.force[500], trial.point[500]
    b = session.tick(smp).step.forces.copy()
    ref = ForceEstimator(limb_model).step(trial.Q[500], trial.force[500], trial.point[500])
    assert np.array_equal(b, ref.forces) and not np.array_equal(a, b)
    with pytest.raises(InputError, match=r"^Sample.q must have shape \(6,\), got \(5,\)$"):
        smp.q = np.zeros(5)
    with pytest.raises(InputError, match="this session sample has no v buffer"):
        smp.v = np.zeros(6)
    mine = Sample(np.zeros(6))
    mine.q = np.ones(6)
    assert np.array_equal(mine.q, np.ones(6))


def test_warmup_leaves_the_session_as_new(limb_model, squat) -> None:
    """warmup() runs every path once and leaves the results as a fresh session gives them."""
    _, _, trial = squat
    a = Session(limb_model, solver="dual")
    b = Session(limb_model, solver="dual")
    assert a.warmup(batch=False) > 0
    sa, sb = a.sample(), b.sample()
    for i in (10, 400, 800):
        for s in (sa, sb):
            s.q[:], s.force[:], s.point[:] = trial.Q[i], trial.force[i], trial.point[i]
        ra, rb = a.tick(sa).step.copy(), b.tick(sb).step.copy()
        assert ra.flags == rb.flags and np.allclose(ra.forces, rb.forces, atol=1e-6)


def test_bound_entry_is_the_compiled_function_of_those_arguments(limb_model, squat) -> None:
    """online.jit.bound_entry: the signature's entry point (no dispatcher in between) gives
    the dispatcher's result; the session binds its tick at the first call and every later
    tick still equals the estimator's step."""
    import numba

    from online.jit import bound_entry

    @numba.njit
    def f(k, x):  # type: ignore[no-untyped-def]
        return k * x[1, 0]

    x = np.arange(6, dtype=np.int64).reshape(3, 2)
    entry = bound_entry(f, 3, x)
    assert entry is not f and entry(3, x) == f(3, x) == 6
    _, _, trial = squat
    session = Session(limb_model, solver="closed-form")
    est = ForceEstimator(limb_model, solver="closed-form")
    sample = session.sample()
    for i in (0, 400, 800):  # the first tick binds, the others use the entry point
        sample.q[:], sample.force[:] = trial.Q[i], trial.force[i]
        sample.point[:], sample.moment[:] = trial.point[i], trial.moment[i]
        got = session.tick(sample).step
        ref = est.step(trial.Q[i], trial.force[i], trial.point[i], trial.moment[i])
        assert got.flags == ref.flags and np.array_equal(got.forces, ref.forces)


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
def test_the_bound_quick_tick_takes_every_other_case_to_the_method(limb_model, squat,
                                                                   solver: str) -> None:
    """After its first compiled tick a session ticks through the
    closure :meth:`Session._quick_tick` binds; a sample of the user's own, a sample the
    compiled call stops at (non-finite ``q``) and a later own sample still give what the
    estimator's step gives, with the time stamp and wall time set; a session with a sink
    binds it too, and its sink sees every tick."""
    from online.session import Sample

    _, _, trial = squat
    session = Session(limb_model, solver=solver)
    est = ForceEstimator(limb_model, solver=solver)
    own = session.sample()
    assert "tick" not in vars(session)
    i = 300
    own.q[:], own.force[:], own.point[:], own.moment[:] = (
        trial.Q[i], trial.force[i], trial.point[i], trial.moment[i])
    session.tick(own)
    est.step(trial.Q[i], trial.force[i], trial.point[i], trial.moment[i])  # (dual: warm start)
    assert callable(vars(session)["tick"])  # bound at the first compiled tick
    cases = []
    for i in (100, 500):
        cases.append(("own", i, trial.Q[i]))
        cases.append(("user", i, trial.Q[i]))
        bad = trial.Q[i].copy()
        bad[2] = np.nan
        cases.append(("own", i, bad))
    for who, i, q in cases:
        if who == "own":
            own.q[:], own.force[:], own.point[:], own.moment[:] = (
                q, trial.force[i], trial.point[i], trial.moment[i])
            own.time = float(i)
            smp = own
        else:
            smp = Sample(q.copy(), trial.force[i].copy(), trial.point[i].copy(),
                         trial.moment[i].copy(), time=float(i))
        got = session.tick(smp)
        ref = est.step(q, trial.force[i], trial.point[i], trial.moment[i])
        assert got.flags == ref.flags, (who, i)
        assert np.array_equal(got.step.forces, ref.forces, equal_nan=True), (who, i)
        assert got.time == float(i) and got.time_us > 0.0
    seen: list[int] = []

    class Count:
        def write(self, r) -> None:  # type: ignore[no-untyped-def]
            seen.append(r.flags)

    sunk = Session(limb_model, solver=solver, sinks=[Count()])
    smp = sunk.sample()
    for i in (100, 200, 300):
        smp.q[:], smp.force[:] = trial.Q[i], trial.force[i]
        smp.point[:], smp.moment[:] = trial.point[i], trial.moment[i]
        got = sunk.tick(smp)
        assert got.time_us > 0.0
    # the quick tick is bound with a sink too, and the sink sees every tick
    assert callable(vars(sunk)["tick"]) and len(seen) == 3


def test_online_monitor_is_the_safety_monitor() -> None:
    """``from online import Monitor`` is the safety monitor of a patient profile (it was the
    protocol, which cannot be instantiated); the protocol is ``TickMonitor``; the example
    profile does not alarm on the closed form's informational ``bounds`` flag."""
    import online
    from online.monitor import example_profile

    mon = online.Monitor(example_profile())
    assert type(mon).__module__ == "online.monitor"
    assert isinstance(mon, online.TickMonitor) and online.load_profile is not None
    assert example_profile().flag_action("bounds") == "ignore"


def test_warmup_says_it_is_compiling_while_a_step_runs(monkeypatch) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """ux11: the first demo printed nothing for 245 s while it compiled (its log showed one
    line). A step now prints a line every HEARTBEAT_S while it runs."""
    import limb.app.warmup as wu

    monkeypatch.setattr(wu, "HEARTBEAT_S", 0.01)
    lines: list[str] = []
    rep = wu.warmup(report=lines.append)
    assert any(x.startswith("limb warmup: closed-form tick and batch: compiling, ") for x in lines)
    assert lines[-1] == f"limb warmup: done in {rep.seconds:.1f} s"
    assert set(rep.steps) >= {"closed-form tick and batch", "dual QP tick and batch",
                              "floating-base inverse dynamics", "EMG-driven ankle model"}


def test_after_warmup_no_kernel_of_a_session_step_or_gait_trial_compiles(limb_model) -> None:
    """After limb warmup, a closed-form and a dual tick, step() with read-only and strided
    arrays, and the floating-base inverse dynamics add no compiled signature (no tick pays a
    compilation: issue 11)."""
    import online.dynamics as od
    import online.tick_packed as tp
    from limb.app.warmup import warmup
    from limb.model import LimbModel
    from online.dynamics import FloatingDynamicsKernel
    from online.estimator import ForceEstimator

    warmup(limb_model, report=lambda s: None)
    def count() -> tuple[int, int, int]:
        return (len(tp.tick_self.overloads), len(tp.tick_packed.overloads),
                len(od.floating_batch.overloads))

    before = count()
    for solver in ("closed-form", "dual"):
        est = ForceEstimator(limb_model, solver=solver)
        q = np.radians([30, 0, 0, 60, 10, 0])
        ro = np.array(q)
        ro.flags.writeable = False
        est.step(ro, [0.0, 200.0, 0.0], [0.05, -0.85, 0.0])
        est.step(np.repeat(q, 2)[::2])
    fl = LimbModel(limb_model.description.folder, floating_base=True)
    Q = np.zeros((3, fl.n))
    Q[:, fl.knee_index] = 0.4
    z = np.zeros((3, 3))
    FloatingDynamicsKernel(fl, limb_model)(fl, limb_model, Q, Q, Q, z, z, z)
    assert count() == before
