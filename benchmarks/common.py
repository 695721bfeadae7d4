"""What the benchmark scripts share: percentiles and the report (one JSON object or a table)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def percentile(xs: Sequence[float] | np.ndarray, p: float) -> float:
    """The ``p``-th percentile of ``xs`` (numpy's linear interpolation)."""
    return float(np.percentile(np.asarray(xs, dtype=float), p))


def p50_p99(xs: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """Median and 99th percentile of ``xs``."""
    a = np.asarray(xs, dtype=float)
    return float(np.median(a)), float(np.percentile(a, 99))


def report(out: Mapping[str, Any], as_json: bool, width: int = 34, fmt: str = ".4g") -> None:
    """Print ``out`` as one JSON object (``as_json``) or as ``key value`` lines (floats with
    ``fmt``)."""
    if as_json:
        print(json.dumps(out))
        return
    for k, v in out.items():
        print(f"{k:{width}s} {v:{fmt}}" if isinstance(v, float) else f"{k:{width}s} {v}")


def wrapping_model(folder: Any) -> Any:
    """gait2392 (``urdf/source``) with the wraps of ``tests/fixtures/wrapping/wrap_spec.json``
    (a ``WrapCylinder`` for ``vas_int_r`` and ``rect_fem_r``, a ``WrapSphere`` for
    ``med_gas_r``; their lengths checked against OpenSim 4.6) written as a model folder in
    ``folder`` with the default model's four-bar (no fit), as ``limb build-model --osim``
    does; returns its :class:`limb.model.LimbModel`."""
    from pathlib import Path

    from limb.model import LimbModel, default_model_dir
    from limb.osim import load_osim
    from offline_tables.model_build import build_model
    from tools.opensim_wrap_reference import apply_wrap_spec

    root = Path(__file__).resolve().parents[1]
    folder = Path(folder)
    spec = json.loads((root / "tests" / "fixtures" / "wrapping" / "wrap_spec.json").read_text())
    osim = folder / "gait2392_wrapped.osim"
    apply_wrap_spec(default_model_dir() / "source" / "gait2392_thelen2003muscle.osim", osim,
                    spec)
    build_model(load_osim(osim), folder / "model", fourbar=LimbModel().fourbar)
    return LimbModel(folder / "model")
