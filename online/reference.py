"""The tick in Python on Pinocchio: the direct path and the tests' oracle.

:class:`ReferenceTick` computes, for one sample, what the compiled tick
(:func:`online.tick.tick`) computes before its solve, with the reference implementations
instead of the compiled kernels:

- the checks and the four-bar (:func:`online.kernel.pre`), Pinocchio's configuration;
- the generalized forces ``tau_full = J_foot^T w_ext - g(q_full)`` from Pinocchio's joint
  Jacobians and generalized gravity (or the caller's ``tau_full``; with velocities and
  accelerations minus the inertial forces ``rnea(q, v_full, a_full) - g``, ``v_full = G v``,
  ``a_full = G a + p''(theta) v_knee^2``), mapped ``tau = -G^T tau_full``;
- the coefficients ``C``, ``C_txy``, ``L`` from the table (:meth:`CoefficientTable.lookup`) or,
  out of its band or without one, from :meth:`limb.paths.MusclePaths.compute` (Pinocchio and
  :mod:`limb.wrapping`).

It writes into the same :class:`online.tick.TickBuffers` as the compiled tick, so the solve and
the knee split that follow are shared. About 100 us per sample (several hundred with
wrapping); the compiled tick is tested against it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from limb.conventions import (
    FLAG_IMPLAUSIBLE,
    FLAG_OUT_OF_BAND,
    FLAG_OUT_OF_RANGE,
)
from limb.model import Configuration, LimbModel
from limb.paths import MusclePaths
from limb.trial import implausible_load
from online import kernel
from online.table import CoefficientTable
from online.tick import TickBuffers

__all__ = ["ReferenceTick"]

FloatArray = NDArray[np.float64]


class ReferenceTick:
    """The Python tick (see the module documentation).

    Parameters
    ----------
    model : the limb.
    paths : its muscle paths.
    table : the coefficient table, or ``None``.
    foot_joint : the Pinocchio joint id of the body the external load acts on.
    knee_vector : the kernel's knee vector (:func:`online.kernel.knee_vector`).
    buffers : where the results go (shared with the compiled tick).
    """

    def __init__(self, model: LimbModel, paths: MusclePaths, table: CoefficientTable | None,
                 foot_joint: int, knee_vector: FloatArray, buffers: TickBuffers):
        self.model = model
        self.paths = paths
        self.table = table
        self.foot_joint = foot_joint
        self.fb = knee_vector
        self.buffers = buffers
        self.index = model.index()
        pm = model.pin_model
        self._data = pm.createData()
        self._data_dyn = pm.createData()  # the dynamic path's RNEA (no allocation per tick)

    def prepare(self, q: FloatArray, F: FloatArray, P: FloatArray, M: FloatArray,
                v: FloatArray | None = None, a: FloatArray | None = None,
                tau_full: FloatArray | None = None) -> int:
        """Fill the buffers' ``C``, ``T``, ``L``, ``tau``, ``tf``, ``pose``, ``q_full`` for one
        sample (float64 arrays: ``q`` (n,) [rad], ``F``, ``P``, ``M`` (3,) [N, m, N m];
        ``v``, ``a`` (n,) for the full dynamic model; or ``tau_full`` (nv,)).

        Returns
        -------
        The flags; with ``FLAG_NONFINITE``, ``FLAG_IMPLAUSIBLE`` or ``FLAG_KNEE`` nothing else
        was computed.
        """
        b, ix, model = self.buffers, self.index, self.model
        b.q_full[:] = ix.q_locked
        flags = kernel.pre(q, F, P, M, ix.lo, ix.hi, ix.knee_index, self.fb, ix.q_cols,
                           ix.iq_tx, ix.iq_ty, b.q_full, b.pose)
        if flags & kernel.SKIP:
            return int(flags)
        pm, data = model.pin_model, self._data
        q_full, tau, tf, pose = b.q_full, b.tau, b.tf, b.pose
        dyn = v is not None and a is not None
        if tau_full is None:
            pin.computeJointJacobians(pm, data, q_full)
            if implausible_load(F, P, M, data.oMi[self.foot_joint].translation):
                return int(flags) | FLAG_IMPLAUSIBLE
            g = pin.computeGeneralizedGravity(pm, data, q_full)
            J = pin.getJointJacobian(pm, data, self.foot_joint, pin.ReferenceFrame.WORLD)
        use_table = False
        if self.table is not None and not flags & FLAG_OUT_OF_RANGE:
            use_table = self.table.lookup(q, b.C, b.L, b.T)
            if not use_table:
                flags |= FLAG_OUT_OF_BAND
        cfg = None
        if not use_table or dyn:
            cfg = Configuration(model, q, check=False, data=data)
        if not use_table:
            geo = self.paths.compute(cfg)  # type: ignore[arg-type]
            b.C[:] = geo.C
            b.L[:] = geo.lengths
            b.T[:] = geo.C_knee_translation
        if tau_full is not None:
            tf[:] = tau_full
            np.negative(tf[ix.v_cols], out=tau)
            tau[ix.knee_index] -= pose[2] * tf[ix.iv_tx] + pose[3] * tf[ix.iv_ty]
        else:
            kernel.generalized(g, J, F, P, M, ix.v_cols, ix.iv_tx, ix.iv_ty, ix.knee_index,
                               pose, tf, tau)
        if dyn:
            assert cfg is not None and v is not None and a is not None
            tf -= self.inertial_full(cfg, v, a)
            np.dot(tf, cfg.G, out=tau)
            np.negative(tau, out=tau)
        return int(flags)

    def inertial_full(self, cfg: Configuration, v: FloatArray, a: FloatArray) -> FloatArray:
        """The open-chain inertial forces ``rnea(q_full, G v, G a + p'' v_knee^2) - g``
        (nv,) [N m, N] at ``cfg`` (Pinocchio)."""
        ix = self.index
        vf = cfg.G @ v
        af = cfg.G @ a
        k = ix.knee_index
        af[ix.iv_tx] += cfg.knee.ddp[0] * v[k] ** 2
        af[ix.iv_ty] += cfg.knee.ddp[1] * v[k] ** 2
        pm = self.model.pin_model
        data = self._data_dyn
        return np.asarray(pin.rnea(pm, data, cfg.q_full, vf, af)
                          - pin.computeGeneralizedGravity(pm, data, cfg.q_full))
