"""Benchmark: what each part of the compiled tick costs, by leaving it out.

    OPENBLAS_NUM_THREADS=1 python benchmarks/tick_parts.py [--json] [--samples 2000]
        [--parts full,no_lookup,...]

The closed-form tick (:func:`online.tick.tick` in :func:`online.tick_packed.tick_self`) is
compiled again from its source with one part replaced, and each copy is timed by a numba
loop over the bundled squat's in-band samples (the pack's inputs filled in place, no Python
in between; the best of five passes). The part's cost is ``full`` minus its copy:

- ``no_lookup``: the table lookup (:func:`online.table.lookup_kernel`) skipped (the last
  coefficients stand);
- ``no_lookup_sums``: the lookup's monomial sums (:func:`online.table._accumulate`) skipped,
  its cells, box test and scatter kept;
- ``no_chain_gravity``: the chain's generalized forces (:func:`online.chain.tau_full`)
  reduced to its forward kinematics (gravity and load terms skipped);
- ``no_closed_form``: the closed-form solve skipped (the last forces stand);
- ``no_knee_split``: the activations, residual and knee split (:func:`online.kernel.finish`)
  skipped;
- ``no_checks``: the input checks and the four-bar (:func:`online.kernel.pre`) skipped.

A skipped part leaves stale values that the parts after it read, and the flags can then
differ, so the differences are estimates (they need not add up to ``full``). Each copy
compiles for ~20 s (not cached), with the shipped kernels' numba options (the loop
around it is this script's). Keys: ``<part>_us`` and ``<part>_cost_us`` (``full_us``
minus it), ``samples``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import inspect  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import types  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import online.chain as ochain  # noqa: E402
import online.table as otable  # noqa: E402
import online.tick as otick  # noqa: E402
import online.tick_packed as opacked  # noqa: E402
from benchmarks.common import report  # noqa: E402
from benchmarks.online_step import squat  # noqa: E402
from limb.model import LimbModel  # noqa: E402
from offline_tables.cache import default_table  # noqa: E402
from online.estimator import ForceEstimator  # noqa: E402
from online.jit import FASTMATH  # noqa: E402
from online.table import CoefficientTable  # noqa: E402

# part: (module whose function is edited, function, [(text, replacement)])
PARTS: dict[str, tuple[Any, str, list[tuple[str, str]]]] = {
    "full": (otick, "tick", []),
    "no_lookup": (otick, "tick", [("served = lookup_kernel(", "served = True or lookup_kernel(")]),
    "no_lookup_sums": (otable, "lookup_kernel", [
        ("_accumulate(ca, cb, r, rb, w, buf, Mg, grp, gmono, fresh)", "buf[0] += w[0]")]),
    "no_chain_gravity": (ochain, "tau_full", [("    nj = q.shape[0]\n", "    return\n")]),
    "no_closed_form": (otick, "tick", [(
        "        if not kernel.closed_form_rows(C, o_E, wc if custom else w, tau, forces, work):",
        "        if False:")]),
    "no_knee_split": (otick, "tick", [(
        "        fl |= kernel.finish(C, T, forces, fo, tau, tf, iv_tx, iv_ty, q[knee_index], "
        "pose,\n                            fb, act, res, knee, True, knee_index)",
        "        pass")]),
    "no_checks": (otick, "tick", [(
        "    fl = kernel.pre(q, Fe, Pe, Me, lo, hi, knee_index, fb, q_cols, iq_tx, iq_ty, q_full,"
        " pose)", "    fl = 0")]),
}


def _edited(module: Any, name: str, edits: list[tuple[str, str]], **over: Any) -> Any:
    """``module.name`` compiled again (inlined, not cached) from its source with ``edits``,
    in a copy of the module's namespace with ``over`` replacing some of its names."""
    src = inspect.getsource(getattr(module, name).py_func).split("\n", 1)[1]  # (decorator)
    for old, new in edits:
        if old not in src:
            raise SystemExit(f"tick_parts: {module.__name__}.{name} no longer contains "
                             f"{old[:60]!r}: update PARTS")
        src = src.replace(old, new)
    ns = dict(vars(module))
    ns.update(over)
    exec(src, ns)  # noqa: S102 - the package's own source, edited here
    # the options of the shipped kernel (online.jit.kernel_jit): no reference counting,
    # inlined; fast-math for the lookup and the chain, not for the tick's own lines
    fast: Any = False if module is otick else set(FASTMATH)
    return numba.njit(forceinline=True, nogil=True, _nrt=False, fastmath=fast)(ns[name])


def _tick_copy(part: str) -> Any:
    module, name, edits = PARTS[part]
    over: dict[str, Any] = {}
    if module is otable:
        over["lookup_kernel"] = _edited(otable, "lookup_kernel", edits)
    elif module is ochain:
        fake = types.ModuleType("chain_copy")
        fake.__dict__.update({k: v for k, v in vars(ochain).items() if not k.startswith("__")})
        fake.tau_full = _edited(ochain, "tau_full", edits)  # type: ignore[attr-defined]
        over["chain"] = fake
    tick = _edited(otick, "tick", edits if module is otick else [], **over)
    ns = dict(vars(opacked))
    ns["tick"] = tick
    exec(inspect.getsource(opacked.tick_self.py_func).split("\n", 1)[1], ns)  # noqa: S102
    return numba.njit(nogil=True)(ns["tick_self"])


def _loop(ts: Any) -> Any:
    @numba.njit(nogil=True)
    def run(Q, F, P, M, qb, Fb, Pb, Mb, mode, table, reps):  # type: ignore[no-untyped-def]
        s = 0
        for _ in range(reps):
            for i in range(Q.shape[0]):
                qb[:] = Q[i]
                Fb[:] = F[i]
                Pb[:] = P[i]
                Mb[:] = M[i]
                s += ts(mode, table) & 0xFFFF
        return s

    return run


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--parts", default=",".join(PARTS), help="comma-separated, of: "
                    + ", ".join(PARTS))
    args = ap.parse_args(argv)
    parts = [p for p in args.parts.split(",") if p]
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        raise SystemExit(f"tick_parts: unknown part {unknown[0]!r}; valid: {', '.join(PARTS)}")
    if "full" not in parts:
        parts.insert(0, "full")
    model = LimbModel()
    table = CoefficientTable.load(default_table(model), model)
    Q, F, P, M = squat(model, args.samples)
    keep = np.array([table.in_band(q) for q in Q])
    Q, F, P, M = (x[keep] for x in (Q, F, P, M))
    est = ForceEstimator(model, table)
    assert est.fast_tick is not None
    pack_table, mode = est.fast_tick
    ins = [est.inputs[k] for k in ("q", "Fe", "Pe", "Me")]
    out: dict[str, Any] = {"samples": int(Q.shape[0])}
    for part in parts:
        run = _loop(_tick_copy(part))
        run(Q[:2], F[:2], P[:2], M[:2], *ins, mode, pack_table, 1)
        best = np.inf
        for _ in range(5):
            t0 = time.perf_counter()
            run(Q, F, P, M, *ins, mode, pack_table, 5)
            best = min(best, (time.perf_counter() - t0) / (5 * Q.shape[0]) * 1e6)
        out[f"{part}_us"] = best
    for part in parts:
        if part != "full":
            out[f"{part}_cost_us"] = out["full_us"] - out[f"{part}_us"]
    report(out, args.json)


if __name__ == "__main__":
    main()
