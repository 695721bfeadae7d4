"""Benchmark: the compiled tick alone against ``Session.tick`` called from Python.

    OPENBLAS_NUM_THREADS=1 python benchmarks/tick_kernel.py [--json] [--samples 3000]

Where a tick's time goes: a numba loop fills the session's own sample (the pack's input views)
and calls the compiled tick (:func:`online.tick_packed.tick_self`) for every sample of the
bundled squat, with no Python in between; beside it the same samples through
:meth:`online.session.Session.tick` (the fast path: one compiled call per tick). The difference
is the Python call's cost; the loop's time is the tick's own work (table lookup, chain, solve,
knee split, checks), of which ``lookup_mean_us`` is the table lookup alone (a numba loop of
:func:`online.table.lookup_kernel`, in-band and out-of-band samples alike). Reported per solver
(closed form, dual): ``kernel_mean_us`` (best of five passes over the samples),
``session_p50_us``, ``session_p99_us``, ``python_call_us`` (session p50 minus the kernel's
mean, an estimate).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.online_step import squat  # noqa: E402
from limb.model import LimbModel  # noqa: E402
from offline_tables.cache import default_table  # noqa: E402
from online.session import Session  # noqa: E402
from online.table import CoefficientTable, lookup_kernel  # noqa: E402
from online.tick_packed import tick_self  # noqa: E402


@numba.njit(nogil=True)
def _loop(Q, F, P, M, qv, fv, pv, mv, code, pack, out):  # type: ignore[no-untyped-def]
    for i in range(Q.shape[0]):
        qv[:] = Q[i]
        fv[:] = F[i]
        pv[:] = P[i]
        mv[:] = M[i]
        out[i] = tick_self(code, pack)


@numba.njit(nogil=True)
def _lookups(Q, t, C, T, L, wk, d, buf, lengths):  # type: ignore[no-untyped-def]
    (kn, klo, khi, nodes, inv, band, B, dB, blk, b_coords, b_pairs, node_grid, grid, cuts,
     cut_value, cell_row, centres, Mg, gdest, grp, gmono, scale, blend) = t
    served = 0
    for i in range(Q.shape[0]):
        if lookup_kernel(Q[i], kn, klo, khi, nodes, inv, band, B, dB, blk, b_coords, b_pairs,
                         node_grid, grid, cuts, cut_value, cell_row, centres, Mg, gdest, grp,
                         gmono, scale, blend, C.shape[0] * C.shape[1], C.reshape(-1),
                         T.reshape(-1),
                         L, wk, d, buf, lengths):
            served += 1
    return served


def lookup_us(table: CoefficientTable, Q: np.ndarray) -> float:
    """The table lookup alone (coefficients, no lengths) [us per sample, best of five]."""
    ta = table.arrays()
    t = tuple(ta.args()[:23])
    C, T, L = np.zeros((ta.n, ta.m)), np.zeros((2, ta.m)), np.zeros(ta.m)
    wk, d, buf = np.empty(max(ta.K, 1)), np.empty(ta.n), np.empty(max(ta.P, 1))
    _lookups(Q, t, C, T, L, wk, d, buf, False)
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        _lookups(Q, t, C, T, L, wk, d, buf, False)
        best = min(best, time.perf_counter() - t0)
    return best / Q.shape[0] * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--samples", type=int, default=3000)
    args = ap.parse_args()
    model = LimbModel()
    table = CoefficientTable.load(default_table(model), model)
    Q, F, P, M = squat(model, args.samples)
    out: dict[str, float] = {"samples": float(len(Q)), "lookup_mean_us": lookup_us(table, Q)}
    for key, solver in (("closed_form", "closed-form"), ("dual", "dual")):
        s = Session(model, table, solver=solver)
        smp = s.sample()
        assert s.estimator.fast_tick is not None
        pack, code = s.estimator.fast_tick
        flags = np.zeros(len(Q), dtype=np.int64)
        views = (smp.q, smp.force, smp.point, smp.moment)
        _loop(Q, F, P, M, *views, code, pack, flags)  # compile
        passes = []
        for _ in range(5):
            t0 = time.perf_counter()
            _loop(Q, F, P, M, *views, code, pack, flags)
            passes.append(time.perf_counter() - t0)
        best = min(passes) / len(Q) * 1e6
        ts = np.empty(3 * len(Q))
        k = 0
        for _ in range(3):
            for i in range(len(Q)):
                smp.q[:] = Q[i]
                smp.force[:] = F[i]
                smp.point[:] = P[i]
                smp.moment[:] = M[i]
                t0 = time.perf_counter()
                s.tick(smp)
                ts[k] = (time.perf_counter() - t0) * 1e6
                k += 1
        out[f"{key}_kernel_mean_us"] = best
        out[f"{key}_session_p50_us"] = float(np.median(ts))
        out[f"{key}_session_p99_us"] = float(np.percentile(ts, 99))
        out[f"{key}_python_call_us"] = float(np.median(ts)) - best
    if args.json:
        print(json.dumps(out))
    else:
        for name, v in out.items():
            print(f"{name:32s} {v:10.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
