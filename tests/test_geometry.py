"""online.geometry: the compiled muscle geometry equals limb.paths (the Pinocchio reference)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from limb.model import LimbModel
from limb.paths import COND_TOL, MusclePaths
from online.geometry import COND_TOL as KERNEL_COND_TOL
from online.geometry import GeometryArrays, geometry_py


def _random_q(model: LimbModel, rng: np.random.Generator, N: int) -> np.ndarray:
    lo, hi = model.ranges[:, 0], model.ranges[:, 1]
    return lo + (hi - lo) * rng.uniform(0.02, 0.98, (N, model.n))


def test_compiled_geometry_equals_the_reference_over_the_range(limb_model, paths):
    assert GeometryArrays.supported(paths)
    worst_C = worst_L = worst_T = 0.0
    for q in _random_q(limb_model, np.random.default_rng(0), 60):
        ref = paths.at(q)
        L, C, T = geometry_py(paths, q)
        worst_L = max(worst_L, float(np.abs(L - ref.lengths).max()))
        worst_C = max(worst_C, float(np.abs(C - ref.C).max()))
        worst_T = max(worst_T, float(np.abs(T - ref.C_knee_translation).max()))
    assert worst_L < 1e-12 and worst_C < 1e-12 and worst_T < 1e-12


def test_conditional_points_switch_where_the_reference_does(limb_model, paths):
    """Either side of each conditional point's range ends (within COND_TOL)."""
    assert KERNEL_COND_TOL == COND_TOL
    assert paths._cond_idx.size > 0
    base = np.radians([30.0, 0.0, 0.0, 50.0, 10.0, 0.0])
    n_checked = 0
    for col, sign, lo, hi in zip(paths._cond_col, paths._cond_sign, paths._cond_lo,
                                 paths._cond_hi, strict=True):
        if col < 0:
            continue
        for edge in (lo, hi):
            for off in (-3 * COND_TOL, 3 * COND_TOL):
                q = base.copy()
                q[col] = (edge + off) / sign
                if not limb_model.in_range(q):
                    continue
                ref = paths.at(q)
                L, C, _ = geometry_py(paths, q)
                assert np.abs(L - ref.lengths).max() < 1e-12
                assert np.abs(C - ref.C).max() < 1e-12
                n_checked += 1
    assert n_checked >= 4


def test_moving_points_derivative_matches_finite_differences(limb_model, paths):
    """dL/dtheta through the moving points (patella-like knee points) by central differences."""
    k = limb_model.knee_index
    q = np.radians([20.0, 3.0, -2.0, 40.0, 5.0, 1.0])
    h = 1e-6
    qp, qm = q.copy(), q.copy()
    qp[k] += h
    qm[k] -= h
    Lp, _, _ = geometry_py(paths, qp)
    Lm, _, _ = geometry_py(paths, qm)
    _, C, _ = geometry_py(paths, q)
    assert np.abs(-(Lp - Lm) / (2 * h) - C[k]).max() < 1e-7


def test_unsupported_paths_are_refused(limb_model, monkeypatch):
    import limb.functions

    paths = MusclePaths(limb_model)
    # as if a moving point's function were not a piecewise cubic
    monkeypatch.setattr(limb.functions, "as_piecewise_cubic", lambda f: None)
    assert not GeometryArrays.supported(paths)
    with pytest.raises(ValueError, match="^the compiled geometry needs moving path points whose "
                       "functions are piecewise cubic"):
        GeometryArrays.from_paths(paths)
    assert math.isfinite(COND_TOL)


def test_compiled_geometry_object_reuses_buffers_and_checks_input(limb_model, paths):
    from online.geometry import CompiledGeometry

    cg = CompiledGeometry(paths)
    q1 = np.radians([20.0, 0.0, 0.0, 40.0, 5.0, 0.0])
    L1, C1, _ = cg.at(q1)
    first = C1.copy()
    L2, C2, _ = cg.at(np.radians([50.0, 5.0, 5.0, 90.0, 15.0, 2.0]))
    assert C2 is C1 and L2 is L1  # the same preallocated buffers
    assert np.abs(C2 - first).max() > 1e-4
    assert np.abs(cg.at(q1)[1] - paths.at(q1).C).max() < 1e-12
    with pytest.raises(ValueError, match="^q is not finite$"):
        cg.at(np.array([np.nan, 0, 0, 0.5, 0, 0]))
    with pytest.raises(ValueError, match=r"^q must have shape \(6,\), got \(5,\)$"):
        cg.at(np.zeros(5))
