import numpy as np
import pytest
from online_problems import HEAVY, foot_load, under_foot

from limb.errors import InputError
from online.estimator import (
    FLAG_BOUNDS,
    FLAG_INFEASIBLE,
    FLAG_NONFINITE,
    FLAG_OUT_OF_RANGE,
    ForceEstimator,
    describe_flags,
)


def test_nan_sample_is_flagged_and_the_loop_goes_on(limb_model):
    est = ForceEstimator(limb_model, solver="qp")
    q = np.radians([30, 0, 0, 60, 10, 0])
    F, P, M = foot_load(limb_model, q, 200.0)
    Q = np.tile(q, (5, 1))
    Q[1, 2] = np.nan
    Fs = np.tile(F, (5, 1))
    Fs[3, 1] = np.inf
    out = est.run(Q, Fs, np.tile(P, (5, 1)), np.tile(M, (5, 1)))
    assert out.forces.shape == (5, 43)
    assert [bool(f & FLAG_NONFINITE) for f in out.flags] == [False, True, False, True, False]
    assert np.all(np.isnan(out.forces[[1, 3]]))
    assert np.all(np.isfinite(out.forces[[0, 2, 4]]))
    assert np.allclose(out.forces[0], out.forces[4])


def test_out_of_range_is_flagged_and_computed_directly(limb_model):
    est = ForceEstimator(limb_model)
    q = np.radians([30, 0, 0, 60, 45, 0])  # ankle 45 deg > 40 deg
    r = est.step(q, [0, 100, 0], under_foot(limb_model, q))
    assert r.flags & FLAG_OUT_OF_RANGE
    assert np.all(np.isfinite(r.forces))
    assert "out_of_range" in describe_flags(r.flags)


def test_quasi_static_balance_and_flags(limb_model):
    q = np.radians([30, 0, 0, 60, 10, 0])
    F, P, M = foot_load(limb_model, q, 200.0)
    cf = ForceEstimator(limb_model).step(q, F, P, M).copy()
    assert np.abs(cf.residual).max() < 1e-9  # C F = tau_Mus exactly
    assert cf.flags & FLAG_BOUNDS  # the unbounded closed form pushes with some muscles
    qp = ForceEstimator(limb_model, solver="qp").step(q, F, P, M).copy()
    assert qp.flags == 0
    assert qp.forces.min() >= -1e-9 and np.abs(qp.residual).max() < 1e-6
    Fh, Ph, Mh = foot_load(limb_model, np.radians(HEAVY[1]), HEAVY[2])
    bad = ForceEstimator(limb_model, solver="qp").step(np.radians(HEAVY[1]), Fh, Ph, Mh)
    assert bad.flags & FLAG_INFEASIBLE and np.abs(bad.residual).max() > 1.0


def test_dynamic_model_adds_inertia(limb_model):
    est = ForceEstimator(limb_model)
    q = np.radians([30, 0, 0, 60, 10, 0])
    v = np.array([0.0, 0, 0, 2.0, 0, 0])
    a = np.array([0.0, 0, 0, 20.0, 0, 0])
    static = est.step(q).tau.copy()
    dyn = est.step(q, v=v, a=a).tau.copy()
    assert not np.allclose(static, dyn)
    still = est.step(q, v=np.zeros(6), a=np.zeros(6)).tau.copy()
    assert still == pytest.approx(static, abs=1e-9)
    # tau_Mus = -(tau_I + tau_G + tau_Ext): the difference is limb.dynamics' tau_I, and the
    # estimator's reused Pinocchio data give the same answer call after call
    from limb.dynamics import inertial_torque

    tau_i = inertial_torque(limb_model.configuration(q), v, a)
    assert dyn - static == pytest.approx(-tau_i, abs=1e-9)
    assert est.step(q, v=v, a=a).tau == pytest.approx(dyn, abs=1e-12)


def test_bad_shapes_raise(limb_model):
    est = ForceEstimator(limb_model)
    with pytest.raises(InputError, match=r"step needs q \(6,\)"):
        est.step(np.zeros(5))
    with pytest.raises(InputError, match=r"Q must have shape \(N, 6\)"):
        est.run(np.zeros((4, 5)))


def test_compiled_batch_equals_streaming_steps(limb_model):
    est = ForceEstimator(limb_model)
    rng = np.random.default_rng(0)
    N = 30
    Q = np.radians(np.column_stack([rng.uniform(0, 60, N), rng.uniform(-5, 5, N),
                                    rng.uniform(-5, 5, N), rng.uniform(0, 100, N),
                                    rng.uniform(-10, 20, N), np.zeros(N)]))
    F = np.tile([0, 200.0, 10], (N, 1))
    Q[5, 4] = 1.2  # ankle out of range
    P = under_foot(limb_model, Q)
    M = np.tile([0.0, 0.0, 1.0], (N, 1))
    Q[3, 2] = np.nan  # non-finite
    out = est.run(Q, F, P, M)
    for i in range(N):
        r = est.step(Q[i], F[i], P[i], M[i])
        assert out.flags[i] == r.flags
        if i == 3:
            assert np.all(np.isnan(out.forces[i]))
            continue
        assert np.abs(out.forces[i] - r.forces).max() < 1e-8
        assert np.abs(out.knee[i] - r.knee).max() < 1e-8
        assert np.abs(out.residual[i] - r.residual).max() < 1e-8


def test_step_serves_every_layout_with_one_signature_and_its_own_buffers(limb_model):
    """step copies the caller's arrays into its own C buffers: read-only rows, strided
    columns, float32 and lists give the same forces, compile no new signature of the tick and
    leave the inputs a Session fills (the engine's) as they were."""
    from online.tick_packed import tick_packed, tick_self

    est = ForceEstimator(limb_model)
    q = np.radians([30, 0, 0, 60, 10, 0])
    F, P, M = foot_load(limb_model, q, 200.0)
    ref = est.step(q, F, P, M).forces.copy()
    ins = est.inputs
    ins["q"][:] = 0.25
    signatures = (len(tick_self.overloads), len(tick_packed.overloads))
    ro = [np.array(x) for x in (q, F, P, M)]
    for x in ro:
        x.flags.writeable = False
    strided = [np.repeat(x, 2)[::2] for x in (q, F, P, M)]
    for args in (ro, strided, [x.astype(np.float32) for x in (q, F, P, M)],
                 [list(x) for x in (q, F, P, M)]):
        r = est.step(*args)
        tol = 1e-3 if isinstance(args[0], np.ndarray) and args[0].dtype == np.float32 else 0.0
        assert np.abs(r.forces - ref).max() <= tol * np.abs(ref).max()
    assert (len(tick_self.overloads), len(tick_packed.overloads)) == signatures
    assert np.all(ins["q"] == 0.25)
    with pytest.raises(InputError, match=r"step needs q \(6,\)"):
        est.step(np.zeros(1), F, P, M)  # no broadcast of a (1,) array into the buffer


def test_pack_table_with_checks_its_inputs(limb_model):
    pk = ForceEstimator(limb_model).engine.pack
    own = {nm: np.zeros_like(a) for nm, a in pk.inputs.items()}
    table = pk.table_with(own)
    assert table[-4, 0] == own["q"].ctypes.data and table[-1, 0] == own["Me"].ctypes.data
    assert np.array_equal(table[:-4], pk.table[:-4])
    with pytest.raises(InputError, match=r"^Pack.table_with: q must be a C-contiguous float64 "
                       r"array of shape \(6,\)$"):
        pk.table_with(dict(own, q=np.zeros(7)))
    with pytest.raises(InputError, match="^Pack.table_with: inputs q, Fe, Pe, expected "):
        pk.table_with({k: own[k] for k in ("q", "Fe", "Pe")})
