"""``limb tables build`` and ``limb tables info``: the offline coefficient table.

    limb tables build [--calibration TRIAL [--calibration TRIAL2 ...]] [--envelope]
        [--model DIR] [--lock subtalar_inversion=0] [--knee-step-deg D] [--band-k 3]
        [--band-floor-deg 1] [--band-ceiling-deg 5] [--knots 5] [--envelope-margin-deg 5]
        [--envelope-window-deg 5] [--check N] [--seed S] [--jobs N] [--no-progress]
        -o TABLE.npz
    limb tables info TABLE.npz [--model DIR] [--lock ...]

Without ``--calibration`` the band is the default table's: the generic slow squat united with
the generic gait envelope (:func:`offline_tables.band.default_band`). Each ``--calibration``
trial gives one band (its fDOF fit, or with ``--envelope`` the envelope of its samples) and
the table covers their union. Angles on the command line are in degrees (``--lock`` values
too). Progress goes to stderr, one line per 10 % (also in a log).
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

import numpy as np

from limb.app.commands.args import lock_argument
from limb.errors import InputError


def _model(args: argparse.Namespace) -> Any:
    from limb.model import LimbModel

    return LimbModel(args.model, lock=dict(args.lock or []))


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", metavar="DIR", help="model folder (default: the shipped limb)")
    p.add_argument("--lock", metavar="NAME=DEG", type=lock_argument, action="append",
                   help="lock a coordinate at a value [deg] (repeatable)")


def register(subparsers: Any) -> None:
    tab = subparsers.add_parser("tables", help="offline muscle-coefficient tables (fDOF band)")
    sub = tab.add_subparsers(dest="tables_command", metavar="ACTION")
    b = sub.add_parser("build", help="fit the fDOF band and build the coefficient table")
    b.add_argument("--calibration", metavar="TRIAL", action="append",
                   help="calibration trial (.mot/.sto/.csv coordinates), repeatable: the table "
                        "covers the union of the trials' bands; default: the built-in generic "
                        "squat and gait band")
    b.add_argument("--envelope", action="store_true",
                   help="each trial's band is the envelope of its samples per knee window "
                        "(for loops in the coordinates such as gait) instead of its fDOF fit "
                        "(mean +- k SD, for a squat or a leg press)")
    _common(b)
    b.add_argument("--knee-step-deg", type=float, default=None,
                   help="largest knee step [deg] (default: 3%% of the knee span)")
    b.add_argument("--knots", type=int, default=5, help="natural-spline knots (default 5)")
    b.add_argument("--band-rule", choices=("sd", "quantile"), default="sd")
    b.add_argument("--band-k", type=float, default=3.0,
                   help="half-width = k * residual SD (or k * quantile) (default 3)")
    b.add_argument("--band-quantile", type=float, default=0.99)
    b.add_argument("--band-floor-deg", type=float, default=1.0)
    b.add_argument("--band-ceiling-deg", type=float, default=5.0)
    b.add_argument("--margin-deg", type=float, default=5.0,
                   help="knee margin beyond the trial's range [deg] (default 5)")
    b.add_argument("--envelope-margin-deg", type=float, default=5.0,
                   help="--envelope: margin added around the samples [deg] (default 5)")
    b.add_argument("--envelope-window-deg", type=float, default=5.0,
                   help="--envelope: knee window of a knot's samples [deg] (default 5)")
    b.add_argument("--envelope-step-deg", type=float, default=5.0,
                   help="--envelope: knee knot spacing [deg] (default 5)")
    b.add_argument("--check", type=int, default=2000,
                   help="random in-band configurations for the accuracy check (default 2000)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--float64", action="store_true", help="store coefficients as float64")
    b.add_argument("--knee-interpolation", choices=("nearest", "blend"), default="nearest",
                   help="the lookup uses the nearest knee node's expansion (default, the "
                        "quicker) or blends the two nodes' (continuous in the knee angle)")
    b.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes (default: the number of CPUs; 1: this process); "
                        "the table does not depend on it")
    b.add_argument("--no-progress", action="store_true")
    b.add_argument("-o", "--output", required=True, metavar="TABLE", help="output .npz")
    b.set_defaults(func=_build)
    i = sub.add_parser("info", help="describe a coefficient table and check it for a model")
    i.add_argument("table", metavar="TABLE", help="a table file, or default (the model's cached "
                   "default table)")
    _common(i)
    i.set_defaults(func=_info)


def _build(args: argparse.Namespace) -> int:
    from offline_tables.band import BandUnion, envelope_from_trials
    from offline_tables.fdof import fdof_from_trial
    from offline_tables.table import BuildSettings, build_table

    if args.knots < 2:
        raise InputError(f"--knots {args.knots} must be an integer >= 2 (natural-spline knots "
                         "of the --calibration fDOF fit; default 5)")
    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs {args.jobs} must be >= 1 (worker processes; default: the "
                         "number of CPUs)")
    for name in ("envelope_margin_deg", "envelope_window_deg", "margin_deg"):
        if not getattr(args, name) >= 0:
            raise InputError(f"--{name.replace('_', '-')} {getattr(args, name)} must be >= 0")
    if not args.envelope_step_deg > 0:
        raise InputError(f"--envelope-step-deg {args.envelope_step_deg} must be > 0")
    model = _model(args)
    band: Any = None
    if args.calibration:
        members = []
        for trial in args.calibration:
            if args.envelope:
                mb: Any = envelope_from_trials(
                    [trial], model.coordinates, step=math.radians(args.envelope_step_deg),
                    window=math.radians(args.envelope_window_deg),
                    margin=math.radians(args.envelope_margin_deg),
                    knee_margin=math.radians(args.margin_deg))
            else:
                mb = fdof_from_trial(
                    trial, model.coordinates, knots=args.knots, rule=args.band_rule,
                    k=args.band_k, quantile=args.band_quantile,
                    floor=math.radians(args.band_floor_deg),
                    ceiling=math.radians(args.band_ceiling_deg),
                    margin=math.radians(args.margin_deg),
                )
            print(mb.summary())
            members.append(mb)
        band = members[0] if len(members) == 1 else BandUnion(tuple(members))
    if args.knee_step_deg is not None and not args.knee_step_deg > 0:
        raise InputError(f"--knee-step-deg {args.knee_step_deg} must be > 0")
    settings = BuildSettings(
        knee_step=None if args.knee_step_deg is None else math.radians(args.knee_step_deg),
        check_points=args.check, seed=args.seed,
        dtype="float64" if args.float64 else "float32",
        knee_interpolation=args.knee_interpolation,
    )
    t0 = time.perf_counter()
    rep = build_table(model, band, args.output, settings=settings,
                      progress=not args.no_progress, jobs=args.jobs)
    print(f"wrote {rep.path}: {rep.n_nodes} knee nodes, {rep.n_expansions} expansions, "
          f"{rep.file_bytes / 1e6:.1f} MB, {time.perf_counter() - t0:.1f} s on {rep.jobs} "
          f"process{'es' if rep.jobs > 1 else ''}")
    e = rep.error
    if e:
        print(f"interpolation error at {e['n']} random in-band configurations (seed "
              f"{e['seed']}): moment arm max {e['C_max_mm']:.4f} mm, RMS {e['C_rms_mm']:.5f} mm, "
              f"p99 {e['C_p99_mm']:.4f} mm; length max {e['L_max_mm']:.4f} mm, RMS "
              f"{e['L_rms_mm']:.5f} mm")
    for line in _coverage(args, model, rep.path):
        print(line)
    return 0


def _coverage(args: argparse.Namespace, model: Any, path: Any) -> list[str]:
    """How many samples of each calibration trial the built table serves (in its band), and,
    when a fDOF band leaves more than a tenth out, the option that covers them."""
    if not args.calibration:
        return []
    from limb.io.storage import read_table
    from limb.trial import trial_coordinates
    from online.table import CoefficientTable

    table = CoefficientTable.load(path, model)
    out = []
    for trial in args.calibration:
        Q = trial_coordinates(read_table(trial), model.coordinates)
        fin = np.all(np.isfinite(Q), axis=1)
        n_in = int(table.in_band_batch(Q[fin]).sum()) if fin.any() else 0
        frac = n_in / max(int(fin.sum()), 1)
        hint = ("" if args.envelope or frac >= 0.9 else
                "; a fDOF band holds the samples near its fitted coupling: --envelope bands "
                "the trial's own samples")
        out.append(f"calibration trial {trial}: {n_in} of {int(fin.sum())} samples "
                   f"({100 * frac:.1f} %) in the table's band{hint}")
    return out


def _info(args: argparse.Namespace) -> int:
    from online.table import CoefficientTable

    model = _model(args)
    if args.table == "default":  # (as estimate's --table default: the model's cached table)
        from offline_tables.cache import load_default_table

        table = load_default_table(model).value
    else:
        table = CoefficientTable.load(args.table, model)
    print(table.info())
    return 0
