from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")


def kernel_cache_tool():  # type: ignore[no-untyped-def]
    """``tools/clear_kernel_cache.py`` loaded as a module (the tools are scripts)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "clear_kernel_cache", Path(__file__).resolve().parents[1] / "tools" /
        "clear_kernel_cache.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def pytest_sessionstart(session):  # type: ignore[no-untyped-def]
    """numba's caches of other states of the sources are deleted (limb.kernel_cache keeps
    one folder per state, so a stale inlined kernel never loads; tools/clear_kernel_cache.py
    keeps the disk from filling with the old ones)."""
    kernel_cache_tool().clear_stale()


@pytest.fixture
def clear_kernel_cache_tool():  # type: ignore[no-untyped-def]
    return kernel_cache_tool()

FIXTURES = Path(__file__).parent / "fixtures"


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head, body = rows[0], rows[1:]
    cols: dict[str, np.ndarray] = {}
    for j, h in enumerate(head):
        try:
            cols[h] = np.array([float(r[j]) for r in body])
        except ValueError:
            cols[h] = np.array([r[j] for r in body])
    return cols


@pytest.fixture(scope="session")
def limb_model():
    from limb.model import LimbModel

    return LimbModel()


@pytest.fixture(scope="session")
def paths(limb_model):
    from limb.paths import MusclePaths

    return MusclePaths(limb_model)
