"""offline_tables: what is computed once, before the loop (the artefacts :mod:`online` loads).

It stands on :mod:`limb` and :mod:`online` (to check what it builds) and never imports
:mod:`limb.app`. The names below are loaded on first use::

    from offline_tables import default_table, build_table, BuildSettings

- :func:`default_table`, :func:`load_default_table`, :func:`quick_table` — the one artefact
  cache (built once, behind a file lock);
- :func:`build_table`, :class:`BuildSettings` — a coefficient table over a band;
- :func:`fit_fdof`, :func:`fdof_from_trial`, :func:`generic_squat` — the functional-DOF band;
  :func:`fit_envelope`, :func:`envelope_from_trials`, :func:`generic_gait`, :class:`BandUnion`,
  :func:`default_band` — envelopes of calibration trials and unions of bands;
- :func:`fit_fourbar` — the four-bar knee; :func:`build_model` — a model folder from OpenSim;
- :func:`calibrate` — a subject model from a static trial.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from limb.errors import NoAttributeError

_LAZY: dict[str, str] = {
    "default_table": "offline_tables.cache", "load_default_table": "offline_tables.cache",
    "quick_table": "offline_tables.cache", "default_table_path": "offline_tables.cache",
    "build_table": "offline_tables.table", "BuildSettings": "offline_tables.table",
    "fit_fdof": "offline_tables.fdof", "fdof_from_trial": "offline_tables.fdof",
    "generic_squat": "offline_tables.fdof", "fit_fourbar": "offline_tables.knee_fit",
    "build_model": "offline_tables.model_build", "calibrate": "offline_tables.calibration",
    "BandUnion": "offline_tables.band", "default_band": "offline_tables.band",
    "envelope_from_trials": "offline_tables.band", "fit_envelope": "offline_tables.band",
    "generic_gait": "offline_tables.band",
}

__all__ = [
    "BandUnion",
    "BuildSettings",
    "build_model",
    "build_table",
    "calibrate",
    "default_table",
    "default_band",
    "default_table_path",
    "envelope_from_trials",
    "fdof_from_trial",
    "fit_envelope",
    "fit_fdof",
    "fit_fourbar",
    "generic_gait",
    "generic_squat",
    "load_default_table",
    "quick_table",
]

if TYPE_CHECKING:  # pragma: no cover
    from offline_tables.band import (
        BandUnion,
        default_band,
        envelope_from_trials,
        fit_envelope,
        generic_gait,
    )
    from offline_tables.cache import (
        default_table,
        default_table_path,
        load_default_table,
        quick_table,
    )
    from offline_tables.calibration import calibrate
    from offline_tables.fdof import fdof_from_trial, fit_fdof, generic_squat
    from offline_tables.knee_fit import fit_fourbar
    from offline_tables.model_build import build_model
    from offline_tables.table import BuildSettings, build_table


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise NoAttributeError(f"module 'offline_tables' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
