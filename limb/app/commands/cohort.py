"""``limb cohort run``: every trial of a cohort on Dask (``pip install "limb[cohort]"``).

    limb cohort run manifest.csv -o results/ [--scheduler local|processes|tcp://HOST:PORT]
        [--workers N] [--table default|quick|none|FILE] [--solver S] [--dynamic]

The manifest and the results are described in :mod:`limb.app.cohort`; its ``emg_model`` column
takes an ankle parameter file (``limb ankle identify``: the fusion solver) or an
``emg_model.json`` (``limb emg calibrate``, ``limb emg from-ankle``: the EMG-informed modes of
``limb estimate --emg --emg-model``, with the optional ``mode`` and ``emg_weight`` columns).
"""

from __future__ import annotations

import argparse
from typing import Any

from limb.errors import InputError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("cohort", help="cohort runs on Dask (many subjects and trials)",
                              description="Cohort runs: subjects' models and tables built "
                                          "once, trials fanned out as Dask tasks.")
    sub = p.add_subparsers(dest="cohort_command", metavar="COMMAND")
    r = sub.add_parser("run", help="run every trial of a manifest",
                       description="Run every trial of a manifest (subject, trial, kinematics, "
                                   "loads, emg, emg_model, mode, emg_weight, model, static, "
                                   "mass_kg; emg_model: an ankle parameter file, the fusion "
                                   "solver, or an emg_model.json, the EMG-informed modes as "
                                   "limb estimate --emg-model); write one "
                                   "Parquet dataset of per-sample forces, a summary table and "
                                   "a plot per subject. A re-run skips finished trials.")
    r.add_argument("manifest", help="the manifest (.csv)")
    r.add_argument("-o", "--output", required=True, metavar="DIR", help="results folder")
    r.add_argument("--scheduler", default="local",
                   help="local (a LocalCluster on this machine, default), processes (dask's "
                        "multiprocessing scheduler) or tcp://HOST:PORT (a running "
                        "dask.distributed scheduler)")
    r.add_argument("--workers", type=int, default=None,
                   help="worker processes for local/processes (default: the cores)")
    r.add_argument("--table", default="default",
                   help="default (each subject's cached default table, built once: minutes "
                        "per new model), quick (a coarse table, seconds), none (coefficients "
                        "computed directly) or a table file")
    r.add_argument("--solver", default="closed-form",
                   help="as limb estimate (an emg_model.json's trials: dual for the default "
                        "closed-form)")
    r.add_argument("--dynamic", action="store_true", help="as limb estimate")
    r.add_argument("--cutoff-hz", type=float, default=6.0, help="as limb estimate")
    r.add_argument("--no-plots", action="store_true", help="no plot per subject")
    r.set_defaults(func=_run)
    p.set_defaults(func=lambda args: (p.print_help(), 1)[1])


def _run(args: argparse.Namespace) -> int:
    import math

    from limb.app.cohort import CohortOptions, run_cohort

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers {args.workers} must be >= 1")
    if not math.isfinite(args.cutoff_hz):
        raise InputError(f"--cutoff-hz {args.cutoff_hz} must be a finite frequency [Hz]")
    opts = CohortOptions(args.table, args.solver, args.dynamic, args.cutoff_hz)
    rep = run_cohort(args.manifest, args.output, scheduler=args.scheduler,
                     workers=args.workers, options=opts, plots=not args.no_plots,
                     say=lambda line: print(line, flush=True))
    ok = rep.ran + rep.skipped - len(rep.failed)
    print(f"limb cohort: {ok} trials ok, {len(rep.failed)} failed, {rep.skipped} skipped "
          f"(finished before), in {rep.seconds:.1f} s; results in {args.output} "
          "(forces/ Parquet dataset, summary.csv, plots/)", flush=True)
    for name, err in rep.failed:
        print(f"  failed {name}: {err}")
    if rep.interrupted:
        print(f"limb cohort: interrupted: {rep.interrupted} trials not run; the same command "
              "resumes", flush=True)
        return 130
    return 0 if not rep.failed else 1
