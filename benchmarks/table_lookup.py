"""Benchmark: coefficient-table lookup against direct computation of C and L.

    OPENBLAS_NUM_THREADS=1 python benchmarks/table_lookup.py [--table T.npz] [--json]
        [--frames N] [--batch N]

Times ``CoefficientTable.lookup(q, C, L)`` (streaming, preallocated outputs) at random in-band
configurations (``lookup_*``: cold rows, the worst case) and along a slow squat at 1 kHz
(``squat_lookup_*``: consecutive samples reuse the rows), side by side with the baseline
``MusclePaths.at(q)`` (direct computation, what the online step falls back to out of band),
median and p99 [us]; and ``lookup_batch`` over ``--batch`` configurations [samples/s].
Without ``--table`` the cached default table is used (built on first use, 10-20 s).
Target: lookup p50 <= 5 us.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import percentile, report  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--table", help="coefficient table (default: the cached default table)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--frames", type=int, default=5000)
    ap.add_argument("--batch", type=int, default=100000)
    args = ap.parse_args()

    from limb.model import LimbModel
    from limb.paths import MusclePaths
    from offline_tables.cache import default_table
    from online.table import CoefficientTable

    model = LimbModel()
    path = Path(args.table) if args.table else default_table(model)
    t0 = time.perf_counter()
    table = CoefficientTable.load(path, model)
    load_s = time.perf_counter() - t0
    paths = MusclePaths(model)
    rng = np.random.default_rng(0)
    Q = table.sample_in_band(rng, args.frames)
    C = np.empty((table.n, table.m))
    L = np.empty(table.m)
    for q in Q[:200]:
        table.lookup(q, C, L)
        paths.at(q)
    t_tab: list[float] = []
    t_dir: list[float] = []
    for q in Q:
        a = time.perf_counter()
        table.lookup(q, C, L)
        b = time.perf_counter()
        paths.at(q)
        c = time.perf_counter()
        t_tab.append((b - a) * 1e6)
        t_dir.append((c - b) * 1e6)
    # a slow squat through the band (knee 5..100 deg and back, 4 s at 1 kHz, small tremor):
    # consecutive samples use the same table rows, as on a robot
    from offline_tables.fdof import generic_squat

    tt = np.arange(0.0, 4.0, 1e-3)
    th = np.radians(5.0) + np.radians(47.5) * (1.0 - np.cos(np.pi * tt / 2.0))
    QT = generic_squat(table.coordinates).mean(th)  # the generic squat's mean curve
    QT += rng.normal(0.0, np.radians(0.3), QT.shape) * (np.arange(table.n) != table.knee_index)
    t_traj: list[float] = []
    hits = 0
    for q in QT:
        a = time.perf_counter()
        hits += table.lookup(q, C, L)
        t_traj.append((time.perf_counter() - a) * 1e6)
    QB = table.sample_in_band(rng, args.batch)
    a = time.perf_counter()
    table.lookup_batch(QB)
    batch_s = time.perf_counter() - a
    out: dict[str, object] = {
        "table": str(path),
        "file_mb": path.stat().st_size / 1e6,
        "load_s": load_s,
        "expansions": table.n_expansions,
        "lookup_p50_us": statistics.median(t_tab),
        "lookup_p99_us": percentile(t_tab, 99),
        "squat_lookup_p50_us": statistics.median(t_traj),
        "squat_lookup_p99_us": percentile(t_traj, 99),
        "squat_in_band_fraction": hits / len(QT),
        "direct_p50_us": statistics.median(t_dir),
        "direct_p99_us": percentile(t_dir, 99),
        "speedup_p50": statistics.median(t_dir) / statistics.median(t_tab),
        "batch_samples_per_s": args.batch / batch_s,
        "frames": args.frames,
        "batch": args.batch,
        "interpolation_error": table.meta.get("interpolation_error"),
    }
    report(out, args.json, 22, "")
    return 0


if __name__ == "__main__":
    sys.exit(main())
