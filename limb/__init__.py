"""limb: real-time lower-limb musculoskeletal force estimation for rehabilitation robots.

The ground floor of the house (``docs/ARCHITECTURE.md``): the model, its muscle paths and
dynamics, file formats, conventions and errors. The online loop is :mod:`online`, the offline
tables :mod:`offline_tables`, the command line and the demo :mod:`limb.app`.

The names below are loaded on first use (``limb --help`` stays fast)::

    from limb import LimbModel, MusclePaths, read_table, prepare_trial
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from limb import kernel_cache as _kernel_cache
from limb.errors import (
    ArtefactError,
    CoordinateRangeError,
    DataFileError,
    DependencyError,
    InputError,
    LimbError,
    ModelFileError,
    NoAttributeError,
    SolverError,
    UnknownNameError,
)

__version__ = "0.1.0"

_kernel_cache.configure()  # before any kernel is compiled: numba's cache per source state

_LAZY: dict[str, str] = {
    "LimbModel": "limb.model", "Configuration": "limb.model", "ModelIndex": "limb.model",
    "MusclePaths": "limb.paths", "MuscleGeometry": "limb.paths",
    "Storage": "limb.io.storage", "read_table": "limb.io.storage",
    "write_table": "limb.io.storage",
    "FootLoads": "limb.io.loads", "select_foot_loads": "limb.io.loads",
    "PreparedTrial": "limb.trial", "prepare_trial": "limb.trial",
    "FLAGS": "limb.conventions", "describe_flags": "limb.conventions",
}

__all__ = [
    "ArtefactError", "Configuration", "CoordinateRangeError", "DataFileError",
    "DependencyError", "FLAGS", "FootLoads", "InputError", "LimbError", "LimbModel",
    "ModelFileError", "ModelIndex", "MuscleGeometry", "MusclePaths", "PreparedTrial",
    "SolverError", "Storage", "UnknownNameError", "__version__", "describe_flags",
    "prepare_trial", "read_table", "select_foot_loads", "write_table",
]

if TYPE_CHECKING:  # pragma: no cover
    from limb.conventions import FLAGS, describe_flags
    from limb.io.loads import FootLoads, select_foot_loads
    from limb.io.storage import Storage, read_table, write_table
    from limb.model import Configuration, LimbModel, ModelIndex
    from limb.paths import MuscleGeometry, MusclePaths
    from limb.trial import PreparedTrial, prepare_trial


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise NoAttributeError(f"module 'limb' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
