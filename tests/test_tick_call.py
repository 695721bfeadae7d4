"""online.tick_call: the compiled tick as a built-in of no arguments."""

from __future__ import annotations

import types

import numpy as np
from online_problems import under_foot

from online.estimator import ForceEstimator
from online.tick_call import tick_call


def _inputs(est: ForceEstimator, q: np.ndarray) -> None:
    ins = est.inputs
    ins["q"][:], ins["Fe"][:] = q, (0.0, 300.0, 0.0)
    ins["Pe"][:], ins["Me"][:] = under_foot(est.model, q), 0.0


def test_the_built_in_is_the_compiled_tick(limb_model) -> None:  # type: ignore[no-untyped-def]
    """Called with nothing, it runs the estimator's compiled tick on the pack's own inputs:
    the same flags and forces as the entry point; a table it cannot take (not int64 (k, 4))
    gets the entry point instead, with the same result."""
    est = ForceEstimator(limb_model)
    table, code = est.fast_tick  # type: ignore[misc]
    call = tick_call(code, table)
    assert isinstance(call, types.BuiltinFunctionType)
    rng = np.random.default_rng(0)
    lo, hi = limb_model.ranges[:, 0], limb_model.ranges[:, 1]
    for _ in range(5):
        q = rng.uniform(0.8 * lo + 0.2 * hi, 0.2 * lo + 0.8 * hi)
        _inputs(est, q)
        fl = call()
        forces = est.result.forces.copy()
        _inputs(est, q)
        ref = est.step_inputs()
        assert fl == ref.flags and np.isfinite(forces).all()
        assert np.array_equal(forces, ref.forces, equal_nan=True)
    _inputs(est, q)
    fl = call()
    # no C API (monkeypatched): the entry point, the same flags
    import online.tick_call as tc

    def _no_api(value: int) -> None:
        raise AttributeError("no PyCFunction_NewEx")

    real = tc._make
    tc._make = _no_api  # type: ignore[assignment]
    try:
        fallback = tick_call(code, table)
    finally:
        tc._make = real
    assert not isinstance(fallback, types.BuiltinFunctionType)
    _inputs(est, q)
    assert fallback() == fl == ref.flags


def test_the_built_in_releases_the_gil(limb_model) -> None:  # type: ignore[no-untyped-def]
    """The built-in's body releases the GIL around the tick (as numba's entry point of the
    nogil kernel does: sessions in separate threads tick in parallel), and two sessions'
    built-ins called from two threads at once give the flags of a lone call."""
    import threading

    import online.tick_call as tc

    ests = [ForceEstimator(limb_model) for _ in range(2)]
    calls = [tick_call(e.fast_tick[1], e.fast_tick[0]) for e in ests]  # type: ignore[index]
    q = 0.5 * (limb_model.ranges[:, 0] + limb_model.ranges[:, 1])
    for e in ests:
        _inputs(e, q)
    lone = calls[0]()
    got: list[int] = []

    def work(c) -> None:  # type: ignore[no-untyped-def]
        for _ in range(2000):
            f = c()
        got.append(f)

    th = [threading.Thread(target=work, args=(c,)) for c in calls]
    for t in th:
        t.start()
    for t in th:
        t.join()
    assert got == [lone, lone]
    # (the body compiled again, uncached: numba cannot show cached code's IR)
    import numba
    from numba import types as nt

    fresh = numba.cfunc(nt.voidptr(nt.voidptr, nt.voidptr), cache=False)(tc._tick_noargs)
    ir = fresh.inspect_llvm()
    assert "PyEval_SaveThread" in ir and "PyEval_RestoreThread" in ir


def test_an_exception_in_the_tick_reaches_the_caller(limb_model) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """A tick that raises (a muscle maximum of 0: numba's division by zero) returns FAILED
    from the built-in, with the GIL taken back, and the session's tick raises the exception
    itself through the estimator's step (before: a NULL return without the GIL)."""
    import pytest

    from online.session import Session
    from online.tick_call import FAILED

    session = Session(limb_model)
    sample = session.sample()
    q = 0.5 * (limb_model.ranges[:, 0] + limb_model.ranges[:, 1])
    sample.q[:], sample.force[:], sample.point[:] = q, (0.0, 300.0, 0.0), under_foot(
        limb_model, q)
    assert session.tick(sample).flags >= 0  # (binds the built-in)
    est = session.estimator
    est.engine.pack.array("fo")[:] = 0.0
    table, code = est.fast_tick  # type: ignore[misc]
    assert tick_call(code, table)() == FAILED
    with pytest.raises(ZeroDivisionError):
        session.tick(sample)
