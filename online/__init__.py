"""online: what runs every control tick (and over whole trials).

It stands on :mod:`limb` and never imports :mod:`offline_tables` (it only loads their
artefacts). The names below are loaded on first use::

    from online import ForceEstimator, Session, CoefficientTable

- :class:`ForceEstimator` — one tick: coefficients, generalized forces, muscle forces, knee;
- :class:`Session` — the per-sample chain (EMG envelope, Hill model, solver, knee, monitors,
  sinks) on preallocated buffers; :class:`Sample`, :class:`SessionResult`;
- :class:`CoefficientTable` — a loaded offline table;
- :func:`make_solver`, :class:`Solver`, :class:`SolveInfo`, :class:`Status` — the solvers;
- :func:`estimate_trial`, :class:`TrialResult` — a whole trial, as ``limb estimate``;
- :class:`Monitor`, :func:`load_profile` — the safety monitor of a patient profile
  (:mod:`online.monitor`); :class:`TickMonitor` — the protocol any monitor follows.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from limb.errors import NoAttributeError

_LAZY: dict[str, str] = {
    "ForceEstimator": "online.estimator", "StepResult": "online.results",
    "BatchResult": "online.results", "Session": "online.session", "Sample": "online.session",
    "SessionResult": "online.session", "AnkleHill": "online.session",
    "HillModel": "online.session", "Sink": "online.session",
    # the safety monitor (a patient profile's limits); the tick-judging protocol that any
    # monitor follows is online.session.Monitor, exported here as TickMonitor
    "Monitor": "online.monitor", "load_profile": "online.monitor",
    "CoefficientTable": "online.table", "make_solver": "online.solvers",
    "Solver": "online.qp_base", "SolveInfo": "online.qp_base", "Status": "online.qp_base",
    "estimate_trial": "online.trial", "TrialResult": "online.trial",
    "flag_counts": "online.trial", "fdm_vs_sgm": "online.trial", "MarkerIK": "online.ik",
}
_ALIASES: dict[str, tuple[str, str]] = {"TickMonitor": ("online.session", "Monitor")}

__all__ = [
    "AnkleHill",
    "BatchResult",
    "CoefficientTable",
    "ForceEstimator",
    "HillModel",
    "MarkerIK",
    "Monitor",
    "Sample",
    "Session",
    "SessionResult",
    "Sink",
    "SolveInfo",
    "Solver",
    "Status",
    "StepResult",
    "TickMonitor",
    "TrialResult",
    "estimate_trial",
    "fdm_vs_sgm",
    "flag_counts",
    "load_profile",
    "make_solver",
]

if TYPE_CHECKING:  # pragma: no cover
    from online.estimator import ForceEstimator
    from online.ik import MarkerIK
    from online.monitor import Monitor, load_profile
    from online.qp_base import SolveInfo, Solver, Status
    from online.results import BatchResult, StepResult
    from online.session import (
        AnkleHill,
        HillModel,
        Sample,
        Session,
        SessionResult,
        Sink,
    )
    from online.session import Monitor as TickMonitor
    from online.solvers import make_solver
    from online.table import CoefficientTable
    from online.trial import TrialResult, estimate_trial, fdm_vs_sgm, flag_counts


def __getattr__(name: str) -> Any:
    alias = _ALIASES.get(name)
    if alias is not None:
        return getattr(importlib.import_module(alias[0]), alias[1])
    module = _LAZY.get(name)
    if module is None:
        raise NoAttributeError(f"module 'online' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
