import numpy as np
import pytest

from online import kernel
from online.solvers import ClosedForm


def test_fourbar_kernel_matches_reference(limb_model):
    fb = limb_model.fourbar
    vec = kernel.fourbar_vector(fb)
    pose = np.zeros(8)
    for th in np.radians(np.linspace(-10, 120, 27)):
        assert kernel.fourbar_pose(th, vec, pose)
        ref = fb.pose(th)
        assert pose == pytest.approx([*ref.p, *ref.dp, *ref.C, *ref.D], abs=1e-15)


def test_closed_form_kernel_matches_numpy(limb_model, paths):
    rng = np.random.default_rng(0)
    w = limb_model.muscles.areas ** 2
    w = w / w.max()
    work = np.zeros((6, 7))
    F1, F2 = np.zeros(43), np.zeros(43)
    for _ in range(5):
        q = rng.uniform(limb_model.ranges[:, 0], limb_model.ranges[:, 1])
        C = paths.at(q).C
        tau = rng.normal(0, 30, 6)
        assert kernel.closed_form(C, w, tau, F1, work)
        ClosedForm(w).solve(C, tau, F2)
        assert np.abs(F1 - F2).max() < 1e-8 * max(1.0, np.abs(F2).max())
    assert not kernel.closed_form(np.zeros((6, 43)), w, tau, F1, work)  # singular


def test_pre_flags(limb_model):
    vec = kernel.fourbar_vector(limb_model.fourbar)
    lo, hi = limb_model.ranges[:, 0].copy(), limb_model.ranges[:, 1].copy()
    qf, pose = np.zeros(8), np.zeros(8)
    args = (lo, hi, 3, vec, limb_model._q_cols.astype(np.int64), limb_model._iq_tx,
            limb_model._iq_ty, qf, pose)
    z = np.zeros(3)
    q = np.radians([10, 0, 0, 30, 0, 0])
    assert kernel.pre(q, z, z, z, *args) == 0
    assert qf[limb_model._iq_tx] == pytest.approx(limb_model.fourbar.pose(q[3]).p[0])
    assert kernel.pre(q, np.array([np.nan, 0, 0]), z, z, *args) == kernel.NONFINITE
    q2 = q.copy()
    q2[4] = 1.0  # ankle 57 deg: out of range
    assert kernel.pre(q2, z, z, z, *args) == kernel.OUT_OF_RANGE


def test_kkt_ok_rejects_a_barely_active_muscle_put_at_zero():
    """The exact optimum of ``min sum a^2, A a = b, 0 <= a <= 1`` built from a dual point
    (a = clip(A^T y / 2, 0, 1)) with one muscle barely active (a_k = 5e-6): the optimum passes;
    the same point with a_k set to 0 (a warm start seen to stop there) fails."""
    from online.kernel import kkt_ok

    rng = np.random.default_rng(4)
    n, m = 6, 43
    A = rng.normal(size=(n, m))
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    y = rng.normal(size=n)
    s = A.T @ y
    k = int(np.argmin(np.where(s > 0, s, np.inf)))
    A[:, k] += (1e-5 - s[k]) * y / (y @ y)  # (A^T y)_k = 1e-5
    a = np.clip(A.T @ y / 2.0, 0.0, 1.0)
    assert abs(a[k] - 5e-6) < 1e-12 and np.sum((a > 0) & (a < 1)) >= n
    c, work = np.ones(m), np.zeros((n, n + 1))
    assert kkt_ok(A, a, c, 1e-6, work)
    bad = a.copy()
    bad[k] = 0.0
    assert not kkt_ok(A, bad, c, 1e-6, work)
