"""The compiled tick wired once: the rooms' bundles, the tick's buffers and the pack.

:class:`TickEngine` gathers what :func:`online.tick.tick` needs from the rooms that own it,
each through its public bundle (:meth:`limb.model.LimbModel.index`,
:meth:`online.chain.ChainArrays.from_model`, :meth:`online.table.CoefficientTable.arrays`,
:meth:`online.geometry.GeometryArrays.from_paths`), allocates the buffers
(:class:`online.tick.TickBuffers`) and packs it all in the order of
:data:`online.tick.TICK_SPEC` (:class:`online.packing.Pack`). The estimator calls the
generated :func:`online.tick_packed.tick_packed` with ``engine.pack``; the batch kernels take
the same bundles (``*bundle.args()``).

The compiled path is available when the table or the compiled geometry can serve a sample
(:attr:`TickEngine.available`; the compiled geometry covers paths that wrap); samples that
neither can (moving points whose functions are not piecewise cubic, out of the band) come back
with :data:`online.tick.NEED_DIRECT` for the Python reference (:mod:`online.reference`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from limb.model import LimbModel
from limb.paths import MusclePaths
from online.chain import ChainArrays
from online.dual_qp import DualArrays, DualQP
from online.emg import EmgArrays
from online.geometry import GeometryArrays, GeometryScratch
from online.objective import ObjectiveArrays
from online.packing import Pack
from online.solvers import ClosedForm
from online.table import CoefficientTable, TableArrays
from online.tick import (
    SOLVE_CLOSED_FORM,
    SOLVE_DUAL,
    SOLVE_NONE,
    TICK_GROUPS,
    TICK_SPEC,
    TickBuffers,
    TickConstants,
    TickSwitches,
)

__all__ = ["TickEngine"]

FloatArray = NDArray[np.float64]


class TickEngine:
    """The compiled tick's data for one model, table and solve (see the module documentation).

    Parameters
    ----------
    model : the limb.
    paths : its muscle paths.
    table : a coefficient table, or ``None``.
    foot_joint : the Pinocchio joint id of the body the external load acts on.
    weights : (m,) closed-form weights ``A_i^2`` scaled to at most 1 [-].
    f_max : (m,) maximum isometric forces [N].
    knee_vector : :func:`online.kernel.knee_vector` of the model's four-bar and patellar links.
    solver : the estimator's solver: the closed form and the dual QP run inside the tick
        (:attr:`solve_mode`); others after it, in Python.
    objective : the objective's arrays (:class:`online.objective.ObjectiveArrays`; default:
        the stress objective, no physiology).
    emg : the EMG model's arrays (:class:`online.emg.EmgArrays`; default: none).

    Attributes
    ----------
    index, chain, table, constants, geometry, scratch, buffers, dual, objective, emg,
        switches : the bundles, in :data:`online.tick.TICK_GROUPS` order.
    solve_mode : the tick's ``solve`` argument for this solver.
    inputs : ``{"q": (n,), "Fe": (3,), "Pe": (3,), "Me": (3,)}``, the input buffers the
        self-contained tick (:func:`online.tick_packed.tick_self`) reads (the pack's own
        arrays: fill them in place).
    pack : the :class:`~online.packing.Pack` of them.
    available : whether the compiled tick can serve samples (a table or compiled geometry).
    """

    def __init__(self, model: LimbModel, paths: MusclePaths, table: CoefficientTable | None,
                 foot_joint: int, weights: FloatArray, f_max: FloatArray,
                 knee_vector: FloatArray, solver: object | None = None,
                 objective: ObjectiveArrays | None = None, emg: EmgArrays | None = None):
        pm = model.pin_model
        self.index = model.index()
        self.chain = ChainArrays.from_model(pm, foot_joint)
        self.table = (table.arrays() if table is not None
                      else TableArrays.placeholders(model.n, model.knee_index))
        self.constants = TickConstants(np.ascontiguousarray(weights, dtype=float),
                                       np.ascontiguousarray(f_max, dtype=float),
                                       np.ascontiguousarray(knee_vector, dtype=float))
        has_geo = GeometryArrays.supported(paths)
        self.geometry = (GeometryArrays.from_paths(paths) if has_geo
                         else GeometryArrays.placeholders())
        self.scratch = GeometryScratch.for_geometry(self.geometry, self.chain.nj)
        self.objective = (objective if objective is not None
                          else ObjectiveArrays.placeholders(paths.m))
        self.emg = emg if emg is not None else EmgArrays.placeholders()
        self.buffers = TickBuffers.allocate(self.index, paths.m, self.table, f_max,
                                            self.objective.E.shape[0])
        # the dual QP solves inside the tick in its own buffers (shared with the solver object)
        self.dual = solver.arrays() if isinstance(solver, DualQP) else DualArrays.placeholders()
        self.solve_mode = (SOLVE_DUAL if isinstance(solver, DualQP)
                           else SOLVE_CLOSED_FORM if isinstance(solver, ClosedForm)
                           else SOLVE_NONE)
        self.switches = TickSwitches(table is not None, has_geo, False, False)
        self.has_table = table is not None
        self.has_geo = has_geo
        self.available = self.has_table or has_geo
        values: dict[str, Any] = {}
        for (prefix, _cls), bundle in zip(TICK_GROUPS, self.bundles(), strict=True):
            values.update(bundle.as_dict(prefix))
        n = self.index.lo.shape[0]
        # the per-call inputs, filled in place by the caller of tick_self (Session.sample)
        self.inputs = {"q": np.zeros(n), "Fe": np.zeros(3), "Pe": np.zeros(3),
                       "Me": np.zeros(3)}
        self.pack = Pack(TICK_SPEC, values, inputs=self.inputs)
        self.tf_slot = self.pack.slot("tf_given")
        self.dyn_slot = self.pack.slot("dyn_given")
        self.vel_slot = self.pack.slot("o_vel_given")
        self.emg_slot = self.pack.slot("e_given")

    def bundles(self) -> tuple[Any, ...]:
        """The bundles in :data:`online.tick.TICK_GROUPS` order."""
        return (self.table, self.index, self.chain, self.constants, self.geometry,
                self.scratch, self.buffers, self.dual, self.objective, self.emg,
                self.switches)
