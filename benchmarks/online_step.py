"""Benchmark: the online force-estimation step, side by side with its baselines, in one run.

    OPENBLAS_NUM_THREADS=1 python benchmarks/online_step.py [--json] [--samples N]

Workload: the bundled synthetic slow squat (knee 0-100 deg, hip and ankle coupled, a robot
force on the foot; 97 % of its samples in the default table's band, the rest computed directly
and flagged, as in use). Measured per sample (median, p99 [us]):

- ``closed_form``: :meth:`ForceEstimator.step` with the table and the closed form (everything a
  tick does: checks, four-bar, Pinocchio Jacobians and gravity, table lookup, solve, knee);
- ``qp``: the same with the ProxSuite QP;
- ``daqp``: the same QP with DAQP's native interface (exact active set);
- ``dual``: the same QP solved exactly in its 6-dimensional dual (compiled semismooth Newton,
  :class:`online.dual_qp.DualQP`);
- ``dynamic``: the closed-form step with the full dynamic model (``step(q, F, P, M, v, a)``;
  velocities and accelerations by finite differences of the squat at 40 Hz; compiled RNEA,
  :func:`online.chain.inertial`), in-band ticks;
- ``direct``: the closed-form step without a table (coefficients recomputed with Pinocchio);
- ``slsqp``: the QP of the same sample solved by scipy's SLSQP (coefficients from the table);
- ``batch_samples_per_s``: :meth:`ForceEstimator.run` (compiled closed form) over the trial;

The tick keys (``closed_form_*``, ``qp_*``, ``daqp_*``, ``dual_*``, ``batch_samples_per_s``)
are over the samples the table serves (in band); ``*_all_*`` include the out-of-band samples, whose
coefficients the tick computes directly with the compiled geometry (:mod:`online.geometry`);
``direct_*`` is the estimator without a table (coefficients by :mod:`limb.paths` and Pinocchio).
- ``opensim_so_ms_per_frame``: OpenSim 4.6 static optimisation on subject01 (when the
  ``opensim`` package is installed; ``pip install opensim``).
- ``monitor_overhead_p50_us``, ``monitor_overhead_p99_us``: what the safety monitor
  (:class:`online.monitor.Monitor` of :func:`online.monitor.example_profile`: 51 channels, every
  muscle's activation included) adds to a :class:`online.session.Session` tick (closed form,
  the table): two sessions, one with ``monitor=``, tick the same samples interleaved (the order
  alternating per sample), ``--monitor-repeat`` times; per sample the median of each session's
  times, then the percentiles over the samples of (with - without). The raw tick percentiles
  are ``session_tick_*`` and ``session_tick_monitor_*``; ``monitor_overhead_min_*`` takes the
  per-sample minima instead of the medians (the added work without the shared machine's
  preemptions; ``load_average`` is the 1-minute load then); ``monitor_check_*`` times the
  monitor's ``check`` call alone inside the loop (target, issue 12: overhead p99 <= 1 us).

Targets (issue 3): closed form p99 <= 15 us, QP p99 <= 75 us, batch >= 5e5 samples/s, >= 1000x
faster per frame than OpenSim's static optimisation.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import p50_p99, report  # noqa: E402


def squat(model, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """The bundled synthetic slow squat (0 kg; ``limb/data/squat``), repeated to ``n`` samples:
    its kinematics and the robot's foot force."""
    from importlib import resources

    from limb.io.coordinates import coordinates_from_storage
    from limb.io.loads import loads_from_columns
    from limb.io.storage import read_storage

    base = resources.files("limb") / "data" / "squat"
    kin = read_storage(str(base / "squat_0kg_ik.mot"))
    loads = loads_from_columns(read_storage(str(base / "squat_0kg_loads.mot")))
    Q = coordinates_from_storage(kin)
    reps = int(np.ceil(n / Q.shape[0]))
    tile = (lambda x: np.tile(x, (reps, 1))[:n])  # noqa: E731
    return tile(Q), tile(loads.force), tile(loads.point), tile(loads.moment)


def time_steps(est, Q, F, P, M, repeat: int) -> list[float]:  # type: ignore[no-untyped-def]
    for i in range(min(200, Q.shape[0])):
        est.step(Q[i], F[i], P[i], M[i])  # warm up (numba, caches)
    rows = [(Q[i], F[i], P[i], M[i]) for i in range(Q.shape[0])]  # the controller's arrays
    ts = []
    for _ in range(repeat):
        for q, f, p, m in rows:
            t0 = time.perf_counter()
            est.step(q, f, p, m)
            ts.append((time.perf_counter() - t0) * 1e6)
    return ts


def time_dynamic_steps(est, Q, F, P, M, V, A) -> list[float]:  # type: ignore[no-untyped-def]
    for i in range(min(200, Q.shape[0])):
        est.step(Q[i], F[i], P[i], M[i], V[i], A[i])
    rows = [(Q[i], F[i], P[i], M[i], V[i], A[i]) for i in range(Q.shape[0])]
    ts = []
    for q, f, p, m, v, a in rows:
        t0 = time.perf_counter()
        est.step(q, f, p, m, v, a)
        ts.append((time.perf_counter() - t0) * 1e6)
    return ts


def monitor_overhead(model, table, Q, F, P, M, repeat: int) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """The safety monitor's added time per session tick (see the module documentation)."""
    from online.monitor import Monitor, example_profile
    from online.session import Session

    plain = Session(model, table)
    mon = Monitor(example_profile())
    watched = Session(model, table, monitor=mon)
    pairs = ((plain, plain.sample()), (watched, watched.sample()))
    N = Q.shape[0]
    t_plain = np.zeros((N, repeat))
    t_watch = np.zeros((N, repeat))
    t_check = np.zeros((N, repeat))
    clock = time.perf_counter
    for i in range(min(200, N)):  # warm up both (numba, caches)
        for ses, smp in pairs:
            smp.q[:], smp.force[:], smp.point[:], smp.moment[:] = Q[i], F[i], P[i], M[i]
            ses.tick(smp)
    for r in range(repeat):
        for i in range(N):
            order = pairs if (i + r) % 2 == 0 else pairs[::-1]
            for ses, smp in order:
                smp.q[:], smp.force[:], smp.point[:], smp.moment[:] = Q[i], F[i], P[i], M[i]
                smp.time = i * 1e-3
                t0 = clock()
                ses.tick(smp)
                dt = (clock() - t0) * 1e6
                if ses is plain:
                    t_plain[i, r] = dt
                else:
                    t_watch[i, r] = dt
            res = watched.result
            t0 = clock()
            mon.check(res)
            t_check[i, r] = (clock() - t0) * 1e6
    added = np.median(t_watch, axis=1) - np.median(t_plain, axis=1)
    out: dict[str, float] = {"monitor_channels": float(len(mon.names)),
                             "monitor_repeat": float(repeat)}
    out["monitor_overhead_p50_us"], out["monitor_overhead_p99_us"] = p50_p99(added)
    # the same with the per-sample minimum (the work itself, without the machine's preemptions)
    out["monitor_overhead_min_p50_us"], out["monitor_overhead_min_p99_us"] = p50_p99(
        t_watch.min(axis=1) - t_plain.min(axis=1))
    out["load_average"] = os.getloadavg()[0]
    out["session_tick_p50_us"], out["session_tick_p99_us"] = p50_p99(t_plain.ravel())
    out["session_tick_monitor_p50_us"], out["session_tick_monitor_p99_us"] = \
        p50_p99(t_watch.ravel())
    out["monitor_check_p50_us"], out["monitor_check_p99_us"] = p50_p99(t_check.ravel())
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--batch-samples", type=int, default=200_000)
    ap.add_argument("--table", default=None, help="table file (default: the cached default)")
    ap.add_argument("--no-opensim", action="store_true", help="skip the OpenSim baseline")
    ap.add_argument("--monitor-repeat", type=int, default=15,
                    help="ticks per sample and session for the monitor overhead")
    args = ap.parse_args()

    from limb.model import LimbModel
    from offline_tables.cache import default_table
    from online.estimator import ForceEstimator
    from online.table import CoefficientTable

    model = LimbModel()
    table_path = args.table or default_table(model)
    table = CoefficientTable.load(table_path, model)
    Q, F, P, M = squat(model, args.samples)
    out: dict[str, object] = {"samples": args.samples, "muscles": len(model.muscles.names),
                              "coordinates": model.n, "table": str(table_path)}

    cf = ForceEstimator(model, table, solver="closed-form")
    inband = np.array([table.in_band(q) for q in Q])
    out["out_of_band_fraction"] = float(1.0 - inband.mean())
    for key, solver, rep in (("closed_form", "closed-form", 2), ("qp", "qp", 1),
                             ("daqp", "daqp", 1), ("dual", "dual", 1)):
        est = cf if solver == "closed-form" else ForceEstimator(model, table, solver=solver)
        ts = np.array(time_steps(est, Q, F, P, M, rep)).reshape(rep, -1)
        # the keys: ticks served by the table (in band); *_all_*: every tick, including the
        # out-of-band ones, their coefficients computed directly (online.geometry)
        out[f"{key}_p50_us"], out[f"{key}_p99_us"] = p50_p99(ts[:, inband].ravel())
        out[f"{key}_all_p50_us"], out[f"{key}_all_p99_us"] = p50_p99(ts.ravel())

    V = np.gradient(Q, 1.0 / 40.0, axis=0)
    A = np.gradient(V, 1.0 / 40.0, axis=0)
    ts_dyn = np.array(time_dynamic_steps(cf, Q, F, P, M, V, A))
    out["dynamic_p50_us"], out["dynamic_p99_us"] = p50_p99(ts_dyn[inband])

    out.update(monitor_overhead(model, table, Q, F, P, M, args.monitor_repeat))

    direct = ForceEstimator(model, None, solver="closed-form")
    out["direct_p50_us"], out["direct_p99_us"] = p50_p99(time_steps(direct, Q[:1000], F[:1000],
                                                                  P[:1000], M[:1000], 1))

    # scipy SLSQP on the same per-frame QP (coefficients and tau from the estimator)
    from scipy.optimize import minimize

    fm = model.muscles.max_isometric_force
    ts = []
    for i in range(0, len(Q), max(1, len(Q) // 100)):
        r = cf.step(Q[i], F[i], P[i], M[i])
        C, tau = cf.C.copy(), r.tau.copy()
        Ab = C * fm
        t0 = time.perf_counter()
        minimize(lambda a: a @ a, np.full(fm.size, 0.1), jac=lambda a: 2 * a, method="SLSQP",
                 bounds=[(0.0, 1.0)] * fm.size,
                 constraints=[{"type": "eq", "fun": lambda a, Ab=Ab, tau=tau: Ab @ a - tau,
                               "jac": lambda a, Ab=Ab: Ab}],
                 options={"ftol": 1e-10, "maxiter": 200})
        ts.append((time.perf_counter() - t0) * 1e6)
    out["slsqp_p50_us"], out["slsqp_p99_us"] = p50_p99(ts)

    # batch (compiled closed form) over a long trial
    def batch_rate(rows: np.ndarray) -> tuple[float, float, int]:
        reps = max(1, args.batch_samples // max(1, rows.size))
        QB, FB, PB, MB = (np.tile(x[rows], (reps, 1)) for x in (Q, F, P, M))
        cf.run(QB[:1000], FB[:1000], PB[:1000], MB[:1000])  # compile / warm up
        rates = []
        for _ in range(4):
            t0 = time.perf_counter()
            cf.run(QB, FB, PB, MB)
            rates.append(QB.shape[0] / (time.perf_counter() - t0))
        # the first run of a new array size pays the VM's first-touch page faults
        return max(rates[1:]), rates[0], QB.shape[0]

    out["batch_samples_per_s"], out["batch_first_run_samples_per_s"], out["batch_samples"] = \
        batch_rate(np.flatnonzero(inband))
    out["batch_all_samples_per_s"], _, _ = batch_rate(np.arange(len(Q)))

    if not args.no_opensim:
        try:
            from benchmarks.opensim_baseline import (
                opensim_available,
                static_optimization_ms_per_frame,
            )
        except ImportError:  # pragma: no cover
            opensim_available = None  # type: ignore[assignment]
        if opensim_available is not None and opensim_available():
            so = static_optimization_ms_per_frame(ROOT / "tests" / "fixtures" / "subject01",
                                                  use_muscle_physiology=False)
            out["opensim_so_ms_per_frame"] = so
            out["opensim_so_over_closed_form"] = so * 1e3 / out["closed_form_p50_us"]  # type: ignore[operator]
            out["opensim_so_over_qp"] = so * 1e3 / out["qp_p50_us"]  # type: ignore[operator]
            out["opensim_so_over_dual"] = so * 1e3 / out["dual_p50_us"]  # type: ignore[operator]
        else:
            out["opensim_so_ms_per_frame"] = None
    out["slsqp_over_qp"] = out["slsqp_p50_us"] / out["qp_p50_us"]  # type: ignore[operator]
    out["direct_over_closed_form"] = out["direct_p50_us"] / out["closed_form_p50_us"]  # type: ignore[operator]
    report(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
