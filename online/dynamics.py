"""Compiled floating-base inverse dynamics for whole trials (gait, the closed-chain squat).

The same quantities as :func:`limb.trial.floating_inverse_dynamics` (the Pinocchio reference,
~250 us per frame), by the compiled serial chain of :mod:`online.chain` on the floating limb
(the six ``ground_pelvis`` joints, then the leg): per frame

    tau_full = tau_G + tau_Ext - (rnea(q_full, v_full, a_full) - g(q_full))     [N m, N]

with ``v_full = G v``, ``a_full = G a + p''(theta) theta_dot^2`` in the knee-translation rows
(the four-bar), :func:`online.chain.tau_full` for gravity and the foot load, and
:func:`online.chain.inertial` for the inertial forces; its leg rows are returned in the
fixed-base leg's velocity order (for :meth:`online.estimator.ForceEstimator.run`'s
``tau_full``), its pelvis rows as the load the rest of the body applies on the pelvis
(``pelvis_load = -tau_full[pelvis]``). Frames run in parallel chunks (numba ``prange``), a few
microseconds each. :class:`FloatingDynamicsKernel` is what :func:`online.trial.estimate_trial`
passes to :func:`limb.trial.prepare_trial`.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.errors import InputError
from limb.model import FLOATING_COORDINATES, LimbModel, unknown_body
from limb.trial import FloatingDynamics
from online import chain, kernel
from online.chain import ChainArrays

__all__ = ["FloatingDynamicsKernel", "floating_batch"]

FloatArray = NDArray[np.float64]


@numba.njit(cache=True, parallel=True, nogil=True)
def floating_batch(Q, V, A, F, P, M, q_cols, v_cols, q_locked, lo, hi, knee_index, iq_tx,  # type: ignore[no-untyped-def]  # noqa: E501
                   iq_ty, iv_tx, iv_ty, parent, R0, p0, axis, revolute, mass, com, inertia,
                   supports, foot, gravity, fb, rows_f, rows_l, pelvis_rows, leg_cols,
                   tau_full, tau_mus, pelvis, flags, nchunk):
    """Every frame (see the module documentation); rows with a non-finite input, where the
    four-bar cannot close, or with an implausible load (``flags[i] = IMPLAUSIBLE``, as
    :func:`limb.trial.implausible_load`) stay NaN in the outputs (``tau_full`` (N, nv_leg),
    ``tau_mus`` (N, n_leg), ``pelvis`` (N, 6), NaN-filled by the caller; ``flags`` (N,)
    zeroed by the caller)."""
    N, n = Q.shape
    nj = q_locked.shape[0]
    for ch in numba.prange(nchunk):
        q_full = q_locked.copy()
        pose = np.zeros(8)
        tf = np.zeros(nj)
        Rw = np.empty((nj, 3, 3))
        ow = np.empty((nj, 3))
        vf = np.zeros(nj)
        af = np.zeros(nj)
        ti = np.zeros(nj)
        dW = np.zeros((nj, 18))
        tau = np.zeros(n)
        for i in range(ch * N // nchunk, (ch + 1) * N // nchunk):
            ok = True
            for j in range(n):
                ok = ok and math.isfinite(V[i, j]) and math.isfinite(A[i, j])
            if not ok:
                continue
            for k in range(nj):
                q_full[k] = q_locked[k]
            fl = kernel.pre(Q[i], F[i], P[i], M[i], lo, hi, knee_index, fb, q_cols, iq_tx,
                            iq_ty, q_full, pose)
            if fl & (kernel.NONFINITE | kernel.KNEE):
                continue
            if fl & kernel.IMPLAUSIBLE:
                flags[i] = kernel.IMPLAUSIBLE
                continue
            chain.tau_full(q_full, F[i], P[i], M[i], parent, R0, p0, axis, revolute, mass,
                           com, supports, foot, gravity, Rw, ow, tf)
            if kernel.far_from_foot(F[i], P[i], ow[foot]):
                flags[i] = kernel.IMPLAUSIBLE
                continue
            chain.subtract_inertial(V[i], A[i], Q[i, knee_index], v_cols, knee_index, iv_tx,
                                    iv_ty, fb, pose, parent, axis, revolute, mass, com,
                                    inertia, Rw, ow, dW, vf, af, ti, tf)
            for r in range(rows_f.shape[0]):
                tau_full[i, rows_l[r]] = tf[rows_f[r]]
            for k in range(n):
                tau[k] = -tf[v_cols[k]]
            tau[knee_index] -= pose[2] * tf[iv_tx] + pose[3] * tf[iv_ty]
            for k in range(leg_cols.shape[0]):
                tau_mus[i, k] = tau[leg_cols[k]]
            for k in range(6):
                pelvis[i, k] = -tf[pelvis_rows[k]]


class FloatingDynamicsKernel:
    """The compiled floating-base inverse dynamics of a model folder (see the module
    documentation); a drop-in for :func:`limb.trial.floating_inverse_dynamics`.

    Parameters
    ----------
    floating : the floating-base limb (``LimbModel(..., floating_base=True)``).
    leg : the fixed-base limb of the same folder.
    body : the body the foot load acts on.

    Raises
    ------
    InputError : models of the wrong kind, an unknown body.
    """

    def __init__(self, floating: LimbModel, leg: LimbModel, body: str = "calcn_r"):
        if not floating.floating_base or leg.floating_base:
            raise InputError("FloatingDynamicsKernel needs a floating-base model and the "
                             "fixed-base leg model of the same folder")
        pf, pl = floating.pin_model, leg.pin_model
        if not pf.existFrame(body):
            raise InputError(unknown_body("body", body, pf))
        self.floating, self.leg, self.body = floating, leg, body
        foot = pf.frames[pf.getFrameId(body)].parentJoint
        self.chain = ChainArrays.from_model(pf, foot)
        self.index = floating.index()
        self.fb = kernel.fourbar_vector(floating.fourbar)
        rows_f, rows_l = [], []
        for j in range(1, pl.njoints):
            jf = pf.getJointId(pl.names[j])
            for k in range(pl.joints[j].nv):
                rows_l.append(pl.joints[j].idx_v + k)
                rows_f.append(pf.joints[jf].idx_v + k)
        self.rows_f = np.array(rows_f, dtype=np.int64)
        self.rows_l = np.array(rows_l, dtype=np.int64)
        self.pelvis_rows = np.array([pf.joints[pf.getJointId(c)].idx_v
                                     for c in FLOATING_COORDINATES], dtype=np.int64)
        self.leg_cols = np.array([floating.coordinates.index(c) for c in leg.coordinates],
                                 dtype=np.int64)

    def __call__(self, floating: LimbModel, leg: LimbModel, Q: ArrayLike, V: ArrayLike,
                 A: ArrayLike, force: ArrayLike, point: ArrayLike, moment: ArrayLike,
                 body: str = "calcn_r") -> FloatingDynamics:
        """The inverse dynamics of every row (the signature of
        :func:`limb.trial.floating_inverse_dynamics`; ``floating``, ``leg`` and ``body`` must
        be this kernel's).

        Parameters
        ----------
        floating, leg, body : as the constructor's (checked).
        Q, V, A : (N, n) the floating model's coordinates [rad, m], velocities, accelerations.
        force, point, moment : (N, 3) the foot load in the ground frame [N], [m], [N m].

        Returns
        -------
        :class:`limb.trial.FloatingDynamics`.

        Raises
        ------
        InputError : other models, or shapes that do not match.
        """
        if floating is not self.floating or leg is not self.leg or body != self.body:
            raise InputError("FloatingDynamicsKernel: called for other models or body than "
                             "it was built for")
        n = floating.n
        Qa, Va, Aa = (np.ascontiguousarray(x, dtype=float) for x in (Q, V, A))
        N = Qa.shape[0]
        for name, x in (("Q", Qa), ("V", Va), ("A", Aa)):
            if x.shape != (N, n):
                raise InputError(f"{name} must have shape ({N}, {n}) for coordinates "
                                 f"{', '.join(floating.coordinates)}, got {x.shape}")
        Fa, Pa, Ma = (np.ascontiguousarray(x, dtype=float) for x in (force, point, moment))
        for name, x in (("force", Fa), ("point", Pa), ("moment", Ma)):
            if x.shape != (N, 3):
                raise InputError(f"{name} must have shape ({N}, 3), got {x.shape}")
        tau_full = np.full((N, leg.nv), np.nan)
        tau_mus = np.full((N, leg.n), np.nan)
        pelvis = np.full((N, 6), np.nan)
        flags = np.zeros(N, dtype=np.int64)
        ix, ch = self.index, self.chain
        floating_batch(Qa, Va, Aa, Fa, Pa, Ma, ix.q_cols, ix.v_cols, ix.q_locked, ix.lo, ix.hi,
                       ix.knee_index, ix.iq_tx, ix.iq_ty, ix.iv_tx, ix.iv_ty, ch.parent, ch.R0,
                       ch.p0, ch.axis, ch.revolute, ch.mass, ch.com, ch.inertia, ch.supports,
                       ch.foot, ch.gravity, self.fb, self.rows_f, self.rows_l,
                       self.pelvis_rows, self.leg_cols, tau_full, tau_mus, pelvis, flags,
                       max(1, min(N, 4 * numba.get_num_threads())))
        return FloatingDynamics(tau_full, tau_mus, pelvis, flags)
