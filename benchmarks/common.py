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
