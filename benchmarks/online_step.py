"""Benchmark: the online force-estimation tick, side by side with its baselines, in one run.

    OPENBLAS_NUM_THREADS=1 python benchmarks/online_step.py [--json] [--trial squat|walk]
        [--samples N] [--no-opensim] [--wrap-model DIR]

Workloads (``--trial``):

- ``squat`` (default): the bundled synthetic slow squat at 0 kg (knee 0-100 deg, hip and ankle
  coupled, a robot force on the foot; fixed pelvis);
- ``walk``: OpenSim's subject01 walk (``tests/fixtures/subject01``: floating-base IK, the
  right foot's ground reaction), each tick given the leg's generalized forces of the
  floating-base inverse dynamics (``Session.sample("tau_full")``), the loaded samples only.

Per tick (median, p99 [us]) through :meth:`online.session.Session.tick` on the session's own
sample, filled in place (the way a control loop runs it: one compiled call for the closed form
and the dual QP):

- ``closed_form``: the table and the closed form (checks, four-bar, generalized forces by the
  compiled chain, table lookup or compiled geometry, solve, knee);
- ``dual``: the bounded QP solved exactly in its 6-dimensional dual, inside the tick;
- ``qp``: ProxSuite; ``daqp``: DAQP's native interface (after the compiled tick, in Python);
- ``dynamic``: the closed form with the full dynamic model (``Session.sample("dynamic")``;
  velocities and accelerations by finite differences), squat only;
- ``step_closed_form``, ``step_dual``: :meth:`ForceEstimator.step` with the caller's arrays;
- ``direct``: the closed form without a table (coefficients by the compiled geometry);
- ``direct_wrap``: the same on a model whose paths wrap (``--wrap-model DIR``, by default
  gait2392 with the OpenSim-checked wraps of ``tests/fixtures/wrapping``: a cylinder for
  ``vas_int_r`` and ``rect_fem_r``, a sphere for ``med_gas_r``), the compiled wrapping
  (``online.wrap_kernels``) inside the tick; ``direct_wrap_reference``: that model through the
  Python reference (``compiled=False``: ``limb.paths``, ``limb.wrapping``, Pinocchio) on at
  most 300 samples;
- ``infeasible``: the dual QP on samples no muscle forces can meet (the squat's foot force x25:
  the compiled least-residual fallback), ``infeasible_qp``/``infeasible_daqp`` the same with
  ProxSuite and DAQP;
- ``slsqp``: the QP of the same sample by scipy's SLSQP (coefficients from the table);
- ``batch_samples_per_s`` / ``batch_dual_samples_per_s``: :meth:`ForceEstimator.run`
  (compiled, parallel) over the trial repeated; ``*_all_*``: every sample, the out-of-band
  ones (coefficients by the compiled geometry) included;
- ``emg_informed``: the EMG-informed tick (``--mode hybrid``, :mod:`online.emg`) on the bundled
  walk with EMG (CEINMS-RT walk36 19-29 s, its nine channels; the leg's generalized forces of
  the floating-base inverse dynamics, ``Session.sample("tau_full")`` with its ``emg`` filled
  in place): the activation dynamics, the targets, physiology's force-length limits and the
  dual QP in one compiled call per tick (every tick: ``emg_informed_p50_us``/``_p99_us``);
- ``in_band_fraction``: the ticks the default table serves;
- ``opensim_so_ms_per_frame``: OpenSim 4.6 static optimisation on subject01 (when the
  ``opensim`` package is installed; ``pip install opensim``), and its ratios to the ticks.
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

The tick keys without ``_all`` are over the samples the table serves (in band); ``*_all_*``
over every tick.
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


def walk(model, n: int) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """OpenSim's subject01 walk: the leg coordinates and the floating-base inverse dynamics'
    generalized forces of its loaded samples, repeated to ``n`` samples."""
    from limb.io.loads import select_foot_loads
    from limb.io.storage import read_table
    from limb.trial import prepare_trial

    d = ROOT / "tests" / "fixtures" / "subject01"
    loads, _ = select_foot_loads(d / "subject01_walk1_grf.mot", d / "subject01_walk1_grf.xml")
    tr = prepare_trial(read_table(d / "subject01_walk1_ik.mot"), loads, model)
    assert tr.tau_full is not None
    ok = np.all(np.isfinite(tr.tau_full), axis=1) & np.all(np.isfinite(tr.Q), axis=1)
    Q, TF = tr.Q[ok], tr.tau_full[ok]
    reps = int(np.ceil(n / Q.shape[0]))
    return np.tile(Q, (reps, 1))[:n], np.tile(TF, (reps, 1))[:n]


def walk36_emg(model, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """CEINMS-RT walk36 19-29 s (``limb/data/ceinmsrt_subj06/walk36``): the leg coordinates,
    the floating-base inverse dynamics' generalized forces and the nine EMG envelopes of its
    loaded samples, repeated to ``n`` samples."""
    from limb.io.loads import select_foot_loads
    from limb.io.storage import read_table
    from limb.trial import prepare_trial

    d = ROOT / "limb" / "data" / "ceinmsrt_subj06" / "walk36"
    loads, _ = select_foot_loads(d / "XLD.mot", None)
    tr = prepare_trial(read_table(d / "ik.sto").slice_time(19.0, 29.0), loads, model)
    emg = read_table(d / "emgFilt.sto")
    E = np.column_stack([np.interp(tr.time, emg.time, emg.data[:, j])
                         for j in range(len(emg.labels))])
    assert tr.tau_full is not None
    ok = np.all(np.isfinite(tr.tau_full), axis=1) & np.all(np.isfinite(tr.Q), axis=1)
    reps = int(np.ceil(n / int(ok.sum())))
    tile = (lambda x: np.tile(x[ok], (reps, 1))[:n])  # noqa: E731
    return tile(tr.Q), tile(tr.tau_full), tile(E)


def time_session(session, fill, N: int, repeat: int = 1) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Per-tick wall times [us] of ``session.tick(sample)`` (``fill(sample, i)`` writes sample
    ``i`` in place before its tick, outside the timing); the garbage collector off, as in a
    control loop."""
    import gc

    sample = fill(None, 0)
    for i in range(min(200, N)):
        fill(sample, i)
        session.tick(sample)  # warm up (kernels, caches)
    ts = np.empty(repeat * N)
    was = gc.isenabled()
    gc.disable()
    try:
        k = 0
        for _ in range(repeat):
            for i in range(N):
                fill(sample, i)
                t0 = time.perf_counter()
                session.tick(sample)
                ts[k] = (time.perf_counter() - t0) * 1e6
                k += 1
    finally:
        if was:
            gc.enable()
    return ts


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
    ap.add_argument("--trial", choices=("squat", "walk"), default="squat",
                    help="workload (default: the bundled squat)")
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--batch-samples", type=int, default=200_000)
    ap.add_argument("--table", default=None, help="table file (default: the cached default)")
    ap.add_argument("--no-opensim", action="store_true", help="skip the OpenSim baseline")
    ap.add_argument("--monitor-repeat", type=int, default=15,
                    help="ticks per sample and session for the monitor overhead")
    ap.add_argument("--wrap-model", default=None,
                    help="model folder whose paths wrap, for the direct_wrap keys (default: "
                    "gait2392 with the wraps of tests/fixtures/wrapping)")
    args = ap.parse_args()

    from limb.model import LimbModel
    from offline_tables.cache import default_table
    from online.estimator import ForceEstimator
    from online.session import Session
    from online.table import CoefficientTable

    model = LimbModel()
    table_path = args.table or default_table(model)
    table = CoefficientTable.load(table_path, model)
    N = args.samples
    out: dict[str, object] = {"trial": args.trial, "samples": N,
                              "muscles": len(model.muscles.names), "coordinates": model.n,
                              "table": str(table_path)}
    if args.trial == "squat":
        Q, F, P, M = squat(model, N)
        TF = None
    else:
        Q, TF = walk(model, N)
        F = P = M = np.zeros((N, 3))
    inband = np.array([table.in_band(q) for q in Q])
    out["in_band_fraction"] = float(inband.mean())
    out["out_of_band_fraction"] = float(1.0 - inband.mean())

    def filler(session, kind: str, QQ, FF, PP, MM, TT=None, VV=None, AA=None):  # type: ignore[no-untyped-def]
        def fill(sample, i):  # type: ignore[no-untyped-def]
            if sample is None:
                return session.sample(kind)
            sample.q[:] = QQ[i]
            if TT is not None:
                sample.tau_full[:] = TT[i]
            else:
                sample.force[:] = FF[i]
                sample.point[:] = PP[i]
                sample.moment[:] = MM[i]
            if VV is not None:
                sample.v[:] = VV[i]
                sample.a[:] = AA[i]
            return sample
        return fill

    kind = "tau_full" if TF is not None else "loads"

    # the EMG-informed tick on the bundled walk with EMG (hybrid mode)
    from limb.emgmodel import EmgModel
    from limb.io.storage import read_table
    from online.objective import Objective

    QE, TE, EE = walk36_emg(model, N)
    emg_labels = read_table(ROOT / "limb" / "data" / "ceinmsrt_subj06" / "walk36"
                            / "emgFilt.sto").labels
    em = EmgModel.default(model.muscles, emg_labels)
    se = Session(model, table, solver="dual", emg_model=em, emg_mode="hybrid",
                 objective=Objective("activation", 2.0, True, 0.01), rate_hz=100.0)

    def fill_emg(sample, i):  # type: ignore[no-untyped-def]
        if sample is None:
            return se.sample("tau_full")
        sample.q[:] = QE[i]
        sample.tau_full[:] = TE[i]
        sample.emg[:] = EE[i]
        return sample

    ts = time_session(se, fill_emg, N, 2)
    out["emg_informed_p50_us"], out["emg_informed_p99_us"] = p50_p99(ts)
    out["emg_informed_max_us"] = float(ts.max())
    sessions: dict[str, Session] = {}
    for key, solver, rep in (("closed_form", "closed-form", 2), ("dual", "dual", 2),
                             ("qp", "qp", 1), ("daqp", "daqp", 1)):
        s = sessions[key] = Session(model, table, solver=solver)
        ts = time_session(s, filler(s, kind, Q, F, P, M, TF), N, rep).reshape(rep, -1)
        if inband.any():  # (else the keys are every tick's: below)
            out[f"{key}_p50_us"], out[f"{key}_p99_us"] = p50_p99(ts[:, inband].ravel())
        out[f"{key}_all_p50_us"], out[f"{key}_all_p99_us"] = p50_p99(ts.ravel())
        out[f"{key}_max_us"] = float(ts.max())

    if TF is None:
        for key, solver in (("step_closed_form", "closed-form"), ("step_dual", "dual")):
            est = ForceEstimator(model, table, solver=solver)
            ts = np.array(time_steps(est, Q, F, P, M, 1))
            out[f"{key}_p50_us"], out[f"{key}_p99_us"] = p50_p99(ts[inband])
        V = np.gradient(Q, 1.0 / 40.0, axis=0)
        A = np.gradient(V, 1.0 / 40.0, axis=0)
        s = Session(model, table)
        ts = time_session(s, filler(s, "dynamic", Q, F, P, M, None, V, A), N)
        out["dynamic_p50_us"], out["dynamic_p99_us"] = p50_p99(ts[inband])
        # infeasible: the foot force x25, beyond what the muscles can balance
        for key, solver in (("infeasible", "dual"), ("infeasible_daqp", "daqp"),
                            ("infeasible_qp", "qp")):
            s = Session(model, table, solver=solver)
            n_inf = min(N, 1000)
            ts = time_session(s, filler(s, "loads", Q, 25.0 * F, P, M), n_inf)
            flags = []
            smp = s.sample()
            for i in range(0, n_inf, 50):
                filler(s, "loads", Q, 25.0 * F, P, M)(smp, i)
                flags.append(s.tick(smp).flags)
            out[f"{key}_fraction_flagged"] = float(np.mean([bool(f & 8) for f in flags]))
            out[f"{key}_p50_us"], out[f"{key}_p99_us"] = p50_p99(ts)
            out[f"{key}_max_us"] = float(ts.max())
        out.update(monitor_overhead(model, table, Q, F, P, M, args.monitor_repeat))
        Fd, Pd, Md = F[:1000], P[:1000], M[:1000]
    else:
        Fd = Pd = Md = None  # type: ignore[assignment]
    direct = Session(model, None)
    ts = time_session(direct, filler(direct, kind, Q, F, P, M, TF), min(N, 1000))
    out["direct_p50_us"], out["direct_p99_us"] = p50_p99(ts)
    import tempfile

    from benchmarks.common import wrapping_model

    with tempfile.TemporaryDirectory() as tmp:
        wmodel = LimbModel(args.wrap_model) if args.wrap_model else wrapping_model(tmp)
    for key, compiled, n_w in (("direct_wrap", True, min(N, 1000)),
                               ("direct_wrap_reference", False, min(N, 300))):
        ws = Session(wmodel, None, compiled=compiled)
        ts = time_session(ws, filler(ws, kind, Q, F, P, M, TF), n_w)
        out[f"{key}_p50_us"], out[f"{key}_p99_us"] = p50_p99(ts)
    del Fd, Pd, Md

    # scipy SLSQP on the same per-frame QP (coefficients and tau from the estimator)
    from scipy.optimize import minimize

    cf = ForceEstimator(model, table, solver="closed-form")
    fm = model.muscles.max_isometric_force
    ts_l = []
    for i in range(0, len(Q), max(1, len(Q) // 100)):
        r = (cf.step(Q[i], F[i], P[i], M[i]) if TF is None else cf.step(Q[i], tau_full=TF[i]))
        C, tau = cf.C.copy(), r.tau.copy()
        Ab = C * fm
        t0 = time.perf_counter()
        minimize(lambda a: a @ a, np.full(fm.size, 0.1), jac=lambda a: 2 * a, method="SLSQP",
                 bounds=[(0.0, 1.0)] * fm.size,
                 constraints=[{"type": "eq", "fun": lambda a, Ab=Ab, tau=tau: Ab @ a - tau,
                               "jac": lambda a, Ab=Ab: Ab}],
                 options={"ftol": 1e-10, "maxiter": 200})
        ts_l.append((time.perf_counter() - t0) * 1e6)
    out["slsqp_p50_us"], out["slsqp_p99_us"] = p50_p99(ts_l)

    # batch (compiled, parallel) over a long trial
    def batch_rate(est, rows: np.ndarray) -> tuple[float, float, int]:  # type: ignore[no-untyped-def]
        reps = max(1, args.batch_samples // max(1, rows.size))
        QB = np.tile(Q[rows], (reps, 1))
        if TF is None:
            FB, PB, MB = (np.tile(x[rows], (reps, 1)) for x in (F, P, M))
            run = lambda QQ, k=None: est.run(QQ, FB[:QQ.shape[0]], PB[:QQ.shape[0]],  # noqa: E731
                                             MB[:QQ.shape[0]])
        else:
            TB = np.tile(TF[rows], (reps, 1))
            run = lambda QQ, k=None: est.run(QQ, tau_full=TB[:QQ.shape[0]])  # noqa: E731
        run(QB[:1000])  # compile / warm up
        rates = []
        for _ in range(4):
            t0 = time.perf_counter()
            run(QB)
            rates.append(QB.shape[0] / (time.perf_counter() - t0))
        # the first run of a new array size pays the VM's first-touch page faults
        return max(rates[1:]), rates[0], QB.shape[0]

    dual = ForceEstimator(model, table, solver="dual")
    out["batch_samples_per_s"], out["batch_first_run_samples_per_s"], out["batch_samples"] = \
        batch_rate(cf, np.flatnonzero(inband) if inband.any() else np.arange(len(Q)))
    out["batch_all_samples_per_s"], _, _ = batch_rate(cf, np.arange(len(Q)))
    out["batch_dual_samples_per_s"], _, _ = batch_rate(
        dual, np.flatnonzero(inband) if inband.any() else np.arange(len(Q)))
    out["batch_dual_all_samples_per_s"], _, _ = batch_rate(dual, np.arange(len(Q)))

    # the tick keys over what the table serves; on a trial with no sample in band, all ticks
    for key in ("closed_form", "dual", "qp", "daqp"):
        if not inband.any():
            out[f"{key}_p50_us"] = out[f"{key}_all_p50_us"]
            out[f"{key}_p99_us"] = out[f"{key}_all_p99_us"]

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
            for key in ("closed_form", "qp", "dual", "emg_informed"):
                out[f"opensim_so_over_{key}"] = so * 1e3 / out[f"{key}_p50_us"]  # type: ignore[operator]
        else:
            out["opensim_so_ms_per_frame"] = None
    out["slsqp_over_qp"] = out["slsqp_p50_us"] / out["qp_p50_us"]  # type: ignore[operator]
    out["direct_over_closed_form"] = out["direct_p50_us"] / out["closed_form_p50_us"]  # type: ignore[operator]
    out["direct_wrap_reference_over_compiled"] = (out["direct_wrap_reference_p50_us"]  # type: ignore[operator]
                                                  / out["direct_wrap_p50_us"])
    report(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
