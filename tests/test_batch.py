"""online.tick / online.packing / online.batch: the packed one-call tick and the batch."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from online_problems import under_foot

from limb.errors import InputError
from offline_tables.fdof import generic_squat
from offline_tables.table import BuildSettings, build_table
from online import batch, packing
from online.estimator import ForceEstimator
from online.packing import Pack
from online.table import CoefficientTable
from online.tick import TICK_GROUPS, TICK_LEADING, TICK_SPEC, tick
from online.tick_packed import tick_packed


@pytest.fixture(scope="module")
def small_table_estimator(tmp_path_factory, limb_model) -> ForceEstimator:  # type: ignore[no-untyped-def]
    fd = dataclasses.replace(generic_squat(limb_model.coordinates),
                             knee_range=(math.radians(30.0), math.radians(70.0)))
    path = tmp_path_factory.mktemp("table") / "tiny.npz"
    build_table(limb_model, fd, path, progress=False,
                settings=BuildSettings(knee_step=math.radians(4.0), check_points=50,
                                       refinements=1))
    return ForceEstimator(limb_model, CoefficientTable.load(path, limb_model))


def _pack_inputs(est: ForceEstimator) -> dict[str, object]:
    """The tick's packed arguments by name, from the engine's bundles."""
    values: dict[str, object] = {}
    for (prefix, _), bundle in zip(TICK_GROUPS, est.engine.bundles(), strict=True):
        values.update(bundle.as_dict(prefix))
    return values


def test_tick_signature_is_the_spec() -> None:
    """The one ordered list: tick's parameters after the leading ones are TICK_SPEC's names,
    and the batch kernel's constants are BATCH_GROUPS' fields, in order."""
    code = tick.py_func.__code__
    params = code.co_varnames[:code.co_argcount]
    assert params[:len(TICK_LEADING)] == TICK_LEADING
    assert params[len(TICK_LEADING):] == tuple(nm for nm, _ in TICK_SPEC)
    bcode = batch.trial_batch.py_func.__code__
    bparams = bcode.co_varnames[:bcode.co_argcount]
    names = tuple(nm for prefix, g in batch.BATCH_GROUPS for nm, _ in g.spec(prefix))
    assert bparams[12:12 + len(names)] == names
    assert bparams[:12] == ("Q", "Fe", "Pe", "Me", "TF", "V", "A", "fb_index", "Cfb", "Tfb",
                            "Lfb", "TG")


def test_generated_packed_tick_is_current() -> None:
    """online/tick_packed.py is what online.packing generates from TICK_SPEC (regenerate with
    ``python -m online.packing``)."""
    assert packing.TICK_PACKED_PATH.read_text() == packing._tick_source()


def test_pack_addresses_are_the_estimators_buffers(small_table_estimator: ForceEstimator) -> None:
    est = small_table_estimator
    pk = est.engine.pack
    assert pk.array("C") is est.C and pk.array("forces") is est.buffers.forces
    assert pk.array("tau") is est.result.tau
    j = [nm for nm, lay in TICK_SPEC if lay.ndim > 0].index("C")
    assert pk.addr[j] == est.C.ctypes.data
    assert tuple(pk.shape[j, :2]) == est.C.shape


def test_packed_tick_equals_unpacked(small_table_estimator: ForceEstimator) -> None:
    est = small_table_estimator
    values = _pack_inputs(est)
    q = est.table.sample_in_band(np.random.default_rng(3), 1)[0]
    F, P, M = np.array([5.0, -300.0, 10.0]), under_foot(est.model, q), np.zeros(3)
    pk = est.engine.pack
    fl = tick_packed(q, F, P, M, True, pk.addr, pk.shape, pk.scalars)
    b = est.buffers
    packed = (b.C.copy(), b.forces.copy(), b.knee.copy())
    b.C.fill(0.0)
    b.forces.fill(0.0)
    fl2 = tick(q, F, P, M, True, *(values[nm] for nm, _ in TICK_SPEC))
    assert fl == fl2
    assert np.array_equal(packed[0], b.C) and np.array_equal(packed[1], b.forces)
    assert np.array_equal(packed[2], b.knee)
    assert np.all(np.isfinite(packed[1]))


def test_pack_rejects_wrong_arrays(small_table_estimator: ForceEstimator) -> None:
    values = _pack_inputs(small_table_estimator)
    bad = dict(values, C=np.asfortranarray(np.zeros((6, 43)))[:, ::2])
    with pytest.raises(InputError, match=r"^Pack: C must be a C-contiguous "
                       r"float64 array with 2 dimension\(s\)$"):
        Pack(TICK_SPEC, bad)
    with pytest.raises(InputError, match="^Pack: t_Mg must be a C-contiguous "
                       "float32 array with 1 dimension"):
        Pack(TICK_SPEC, dict(values, t_Mg=values["t_Mg"].astype(np.float64)))  # type: ignore[attr-defined]
    del values["knee"]
    del values["foot"]
    with pytest.raises(InputError, match="^Pack: missing foot, knee$"):
        Pack(TICK_SPEC, values)


def test_bundles_check_their_layout(limb_model) -> None:
    """A bundle refuses an array of another layout in its constructor, naming the field."""
    from online.tick import TickConstants

    ok = np.ones(43)
    with pytest.raises(InputError, match=r"^TickConstants.w must be a C-contiguous float64 "
                       r"array with 1 dimension\(s\) \(writeable\), got int64 1-d$"):
        TickConstants(np.ones(43, dtype=np.int64), ok, ok)
    ro = np.ones(43)
    ro.flags.writeable = False
    with pytest.raises(InputError, match="got float64 1-d read-only$"):
        TickConstants(ok, ro, ok)


def test_singular_closed_form_gives_nan_forces_and_the_solver_flag(
        small_table_estimator: ForceEstimator) -> None:
    """``C W C^T`` singular (all weights zero, in place: the pack sees the same array): the tick
    and the batch return NaN forces and FLAG_SOLVER, not stale or scratch values."""
    from online.estimator import FLAG_SOLVER

    est = small_table_estimator
    q = est.table.sample_in_band(np.random.default_rng(9), 1)[0]
    F, P, M = np.array([5.0, 200.0, 0.0]), under_foot(est.model, q), np.zeros(3)
    good = est.step(q, F, P, M).copy()
    assert np.all(np.isfinite(good.forces)) and not good.flags & FLAG_SOLVER
    weights = est.engine.constants.w
    w = weights.copy()
    try:
        weights[:] = 0.0
        r = est.step(q, F, P, M)
        assert r.flags & FLAG_SOLVER and np.all(np.isnan(r.forces))
        b = est.run(q[None, :], F[None, :], P[None, :], M[None, :])
        assert b.flags[0] & FLAG_SOLVER and np.all(np.isnan(b.forces[0]))
    finally:
        weights[:] = w
    again = est.step(q, F, P, M)
    assert np.abs(again.forces - good.forces).max() < 1e-9


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
def test_tau_full_tick_equals_the_python_path(small_table_estimator: ForceEstimator,
                                              limb_model, solver: str) -> None:
    """step(q, tau_full=...) runs the compiled tick (tf given, no chain) and agrees with the
    estimator's Python path (the same table, looked up in Python; Pinocchio out of the band)
    in every output, in and out of the band."""
    est = ForceEstimator(limb_model, small_table_estimator.table, solver=solver)
    ref = ForceEstimator(limb_model, small_table_estimator.table, solver=solver,
                         compiled=False)  # the Python reference
    rng = np.random.default_rng(5)
    qs = list(est.table.sample_in_band(rng, 4)) + [np.radians([20, 3, 2, 95, 5, 1])]
    split_flagged = 0
    for q in qs:
        tf = rng.normal(0.0, 30.0, limb_model.nv)
        tf[limb_model.index().v_cols[3]] -= 60.0  # an extensor demand at the knee
        a = est.step(q, tau_full=tf).copy()
        b = ref.step(q, tau_full=tf).copy()
        assert a.flags == b.flags
        assert bool(a.flags & 4) == (not est.table.in_band(q))
        split_flagged += bool(a.flags & 64)
        for x, y in ((a.tau, b.tau), (a.forces, b.forces), (a.knee, b.knee),
                     (a.residual, b.residual)):
            # the compiled lookup reads float32 coefficients (< 1e-8 m from the float64 ones)
            assert np.allclose(x, y, rtol=1e-6, atol=1e-4), (x, y)
    # random tau_full often leaves no valid knee split (flag 64): the sample's outputs stand,
    # as in the Python path (they were NaN'ed by the compiled closed-form tick before)
    assert split_flagged > 0 or solver != "closed-form"
    assert est.engine.pack.scalars[est.engine.tf_slot] == 0.0  # reset after each call
    # and a NaN in tau_full is a flagged sample, the loop goes on
    bad = np.full(limb_model.nv, np.nan)
    assert est.step(qs[0], tau_full=bad).flags & 1


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
def test_dynamic_tick_equals_the_python_path(small_table_estimator: ForceEstimator,
                                             limb_model, solver: str) -> None:
    """step(q, F, P, M, v, a) runs the compiled tick with the compiled RNEA
    (online.chain.inertial through the four-bar) and agrees with the Python path (the same
    table; Pinocchio's RNEA), in and out of the band."""
    est = ForceEstimator(limb_model, small_table_estimator.table, solver=solver)
    ref = ForceEstimator(limb_model, small_table_estimator.table, solver=solver,
                         compiled=False)
    rng = np.random.default_rng(7)
    qs = list(est.table.sample_in_band(rng, 4)) + [np.radians([20, 3, 2, 95, 5, 1])]
    F, M = np.array([5.0, 250.0, 10.0]), np.zeros(3)
    for q in qs:
        # under the foot (a point 0.5 m away is an implausible load: flagged, skipped)
        P = limb_model.configuration(q).body_placement("calcn_r").translation + [0.05, -0.05, 0]
        v, a = rng.normal(0, 2.0, 6), rng.normal(0, 20.0, 6)
        x = est.step(q, F, P, M, v, a).copy()
        y = ref.step(q, F, P, M, v, a).copy()
        still = est.step(q, F, P, M).tau.copy()
        assert x.flags == y.flags
        assert not np.allclose(x.tau, still)  # the inertia is there
        for u, w in ((x.tau, y.tau), (x.forces, y.forces), (x.knee, y.knee)):
            assert np.allclose(u, w, rtol=1e-6, atol=1e-4), (u, w)
    assert est.engine.pack.scalars[est.engine.dyn_slot] == 0.0
    assert est.step(qs[0], F, P, M, np.full(6, np.nan), np.zeros(6)).flags & 1


def test_compiled_rnea_equals_pinocchio(limb_model) -> None:
    import pinocchio as pin

    from online.chain import ChainArrays, forward, inertial

    pm = limb_model.pin_model
    data = pm.createData()
    ch = ChainArrays.from_model(pm, pm.frames[pm.getFrameId("calcn_r")].parentJoint)
    nj = ch.nj
    Rw, ow, W, out = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((nj, 18)), np.empty(nj)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, v, a = rng.normal(0, 0.5, nj), rng.normal(0, 2, nj), rng.normal(0, 5, nj)
        forward(q, ch.parent, ch.R0, ch.p0, ch.axis, ch.revolute, Rw, ow)
        inertial(v, a, ch.parent, ch.axis, ch.revolute, ch.mass, ch.com, ch.inertia, Rw, ow,
                 W, out)
        ref = pin.rnea(pm, data, q, v, a) - pin.computeGeneralizedGravity(pm, data, q)
        assert np.abs(out - ref).max() < 1e-12 * max(1.0, np.abs(ref).max())


def test_fourbar_ddp_equals_the_python_four_bar(limb_model) -> None:
    from online import kernel

    fb = limb_model.fourbar
    vec = kernel.fourbar_vector(fb)
    pose = np.zeros(8)
    for th in np.radians(np.linspace(-10, 120, 27)):
        assert kernel.fourbar_pose(th, vec, pose)
        assert kernel.fourbar_ddp(th, vec, pose) == pytest.approx(fb.pose(th).ddp, abs=1e-12)


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
def test_self_contained_tick_equals_the_step(small_table_estimator: ForceEstimator,
                                             limb_model, solver: str) -> None:
    """step_inputs (the generated tick_self: inputs and scalars read from the pack's one
    table) gives what step gives, in and out of the band, for the closed form and the dual
    QP solved inside the tick; and the inputs are the pack's own arrays."""
    est = ForceEstimator(limb_model, small_table_estimator.table, solver=solver)
    ref = ForceEstimator(limb_model, small_table_estimator.table, solver=solver)
    pk = est.engine.pack
    k = len([1 for _, lay in TICK_SPEC if lay.ndim > 0])
    assert pk.table[k + 1, 0] == est.inputs["q"].ctypes.data  # the inputs follow the scalars
    assert pk.table[k, 0] == pk.scalars.ctypes.data
    rng = np.random.default_rng(12)
    qs = list(est.table.sample_in_band(rng, 5)) + [np.radians([20, 3, 2, 95, 5, 1])]
    F, M = np.array([5.0, 250.0, 10.0]), np.zeros(3)
    for q in qs:
        P = under_foot(limb_model, q)
        est.inputs["q"][:], est.inputs["Fe"][:] = q, F
        est.inputs["Pe"][:], est.inputs["Me"][:] = P, M
        a = est.step_inputs().copy()
        b = ref.step(q, F, P, M).copy()
        assert a.flags == b.flags
        for x, y in ((a.forces, b.forces), (a.knee, b.knee), (a.tau, b.tau)):
            assert np.array_equal(x, y)
    est.inputs["q"][0] = np.nan  # a bad input: flagged, the loop goes on
    assert est.step_inputs().flags & 1


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
@pytest.mark.parametrize("kind", ["loads", "tau_full", "dynamic"])
def test_compiled_batch_equals_the_steps(small_table_estimator: ForceEstimator, limb_model,
                                         solver: str, kind: str) -> None:
    """run() (the compiled, parallel trial batch) == step() sample by sample, for the closed
    form and the dual QP, with foot loads, precomputed tau_full and the full dynamic model,
    in and out of the band, with a non-finite row."""
    est = ForceEstimator(limb_model, small_table_estimator.table, solver=solver)
    ref = ForceEstimator(limb_model, small_table_estimator.table, solver=solver)
    rng = np.random.default_rng(21)
    Q = np.vstack([est.table.sample_in_band(rng, 30), np.radians([[20, 3, 2, 95, 5, 1]]),
                   np.radians([[40.0, 0, 0, 50.0, 60.0, 0]])])
    N = Q.shape[0]
    F = np.tile([5.0, 250.0, 10.0], (N, 1))
    P = under_foot(limb_model, Q)
    M = np.zeros((N, 3))
    F[3] = np.nan
    kw: dict[str, object] = {}
    if kind == "tau_full":
        TF = rng.normal(0.0, 20.0, (N, limb_model.nv))
        TF[3] = np.nan
        kw = {"tau_full": TF}
        b = est.run(Q, **kw)  # type: ignore[arg-type]
    elif kind == "dynamic":
        V, A = rng.normal(0, 2.0, Q.shape), rng.normal(0, 20.0, Q.shape)
        b = est.run(Q, F, P, M, V, A)
    else:
        b = est.run(Q, F, P, M)
    for i in range(N):
        if kind == "tau_full":
            r = ref.step(Q[i], tau_full=TF[i])
        elif kind == "dynamic":
            r = ref.step(Q[i], F[i], P[i], M[i], V[i], A[i])
        else:
            r = ref.step(Q[i], F[i], P[i], M[i])
        assert b.flags[i] == r.flags, i
        for x, y in ((b.forces[i], r.forces), (b.knee[i], r.knee), (b.tau[i], r.tau)):
            # the dual: warm starts differ (chunks vs one sequence): the QP's tolerance
            assert np.allclose(x, y, rtol=1e-7, atol=1e-6, equal_nan=True), (i, x, y)
    assert b.flags[3] & 1 and np.all(np.isnan(b.forces[3]))
