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
    fallback = tick_call(code, np.asfortranarray(table))
    assert not isinstance(fallback, types.BuiltinFunctionType)
    _inputs(est, q)
    assert fallback() == ref.flags
