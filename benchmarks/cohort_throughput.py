"""Benchmark: cohort trials per second on Dask against the worker count and the single-process
loop, and what a subject costs (for the 1,000-subject estimate).

    OPENBLAS_NUM_THREADS=1 python benchmarks/cohort_throughput.py [--json] [--subjects 3]
        [--copies 6] [--table quick]

Workload: :func:`limb.app.cohort.synthetic_cohort` (scaled copies of subject01's static
trial, the three bundled squats, each listed ``--copies`` times: 1001 samples per trial, closed
form, the subject's ``--table``). The subjects' models and tables are built first, one after
the other (``subject_build_s``: scaling + table, the mean per subject), so the timed runs
measure the trials:

- ``loop_trials_per_s``: :func:`limb.app.cohort.run_trial` over every trial in this process
  (numba's threads as they are), after one warm-up trial;
- ``dask_<k>w_trials_per_s``: the same trials as dask tasks (``run_subject`` then
  ``run_trial``, as ``limb cohort run``) on a ``distributed.LocalCluster`` of ``k`` worker
  processes (1 thread each, ``NUMBA_NUM_THREADS=1``), after one warm-up trial per worker: the
  subject tasks (finding the cached model and table) are timed apart
  (``dask_<k>w_subjects_s``), the trials from their submission to the last result;
  ``dask_<k>w_with_subjects_trials_per_s`` counts both; ``dask_<k>w_startup_s``: the
  cluster's start and the warm-up;
  ``dask_<k>w_worker_rss_mb``: the workers' resident memory after the run (mean);
- ``trial_s_mean``: the trials' own time (mean, from their status).

The machine is shared (2 cores): the numbers include its load (``load_average_start``,
``load_average_end``: the 1-minute load average).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import report  # noqa: E402


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--subjects", type=int, default=3)
    ap.add_argument("--copies", type=int, default=6, help="listings of each squat trial")
    ap.add_argument("--table", default="quick", help="quick, default, none")
    ap.add_argument("--workers", default="1,2", help="worker counts to time")
    args = ap.parse_args()

    import distributed

    from limb.app.cohort import (
        CohortOptions,
        read_manifest,
        run_subject,
        run_trial,
        synthetic_cohort,
        trial_key,
    )

    out: dict[str, object] = {"subjects": args.subjects, "table": args.table,
                              "load_average_start": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        os.environ.setdefault("LIMB_CACHE", str(base / "cache"))
        factors = np.linspace(0.92, 1.08, args.subjects)
        manifest = synthetic_cohort(base / "in", tuple(float(f) for f in factors),
                                    copies=args.copies)
        subjects, trials = read_manifest(manifest)
        opts = CohortOptions(table=args.table)
        out["trials"] = len(trials)
        t0 = time.perf_counter()
        prepared = {s.subject: run_subject(s, opts) for s in subjects}
        out["subject_build_s"] = (time.perf_counter() - t0) / len(subjects)
        errors = [p.error for p in prepared.values() if p.error]
        if errors:
            raise RuntimeError(errors[0])
        by_id = {s.subject: s for s in subjects}
        keys = [trial_key(t, by_id[t.subject], opts) for t in trials]

        # the single-process loop
        loop_dir = base / "loop"
        run_trial(trials[0], prepared[trials[0].subject], opts, keys[0], str(loop_dir))
        rss0 = _rss_mb()
        t0 = time.perf_counter()
        stats = [run_trial(t, prepared[t.subject], opts, k, str(loop_dir))
                 for t, k in zip(trials, keys, strict=True)]
        dt = time.perf_counter() - t0
        out["loop_trials_per_s"] = len(trials) / dt
        out["trial_s_mean"] = float(np.mean([s["seconds"] for s in stats]))
        out["loop_rss_mb"] = _rss_mb()
        out["loop_rss_growth_mb"] = _rss_mb() - rss0
        if any(s["status"] != "ok" for s in stats):
            raise RuntimeError(next(s["error"] for s in stats if s["status"] != "ok"))

        env = {"OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1",
               "LIMB_CACHE": os.environ["LIMB_CACHE"],
               "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
        for k in (int(w) for w in args.workers.split(",")):
            t_start = time.perf_counter()
            cluster = distributed.LocalCluster(n_workers=k, threads_per_worker=1,
                                               processes=True, host="127.0.0.1",
                                               dashboard_address=None, env=env,
                                               silence_logs=40)
            client = distributed.Client(cluster)
            try:
                wdir = base / f"dask{k}"
                workers = list(client.scheduler_info()["workers"])
                warm = [client.submit(run_trial, trials[0], prepared[trials[0].subject], opts,
                                      keys[0], str(wdir / "warm"), workers=[w], pure=False)
                        for w in workers]
                distributed.wait(warm, timeout=600)
                out[f"dask_{k}w_startup_s"] = time.perf_counter() - t_start
                t0 = time.perf_counter()
                subj = {s.subject: client.submit(run_subject, s, opts, pure=False)
                        for s in subjects}
                distributed.wait(list(subj.values()), timeout=600)
                t1 = time.perf_counter()
                futs = [client.submit(run_trial, t, subj[t.subject], opts, key, str(wdir),
                                      pure=False) for t, key in zip(trials, keys, strict=True)]
                res = client.gather(futs)
                t2 = time.perf_counter()
                out[f"dask_{k}w_subjects_s"] = t1 - t0
                out[f"dask_{k}w_trials_per_s"] = len(trials) / (t2 - t1)
                out[f"dask_{k}w_with_subjects_trials_per_s"] = len(trials) / (t2 - t0)
                out[f"dask_{k}w_ok"] = sum(r["status"] == "ok" for r in res)
                rss = client.run(_rss_mb)
                out[f"dask_{k}w_worker_rss_mb"] = float(np.mean(list(rss.values())))
            finally:
                client.close()
                cluster.close()
    out["load_average_end"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(out))
    else:
        report(out, False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
