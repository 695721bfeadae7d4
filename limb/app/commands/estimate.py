"""``limb estimate``: muscle, ligament and knee-contact forces for a whole trial.

    limb estimate --kinematics ik.mot --external-loads grf.mot [--loads-xml grf.xml]
        [--table TABLE|default] [--solver closed-form|qp|daqp|dual|qp:<backend>] [--model DIR]
        [--lock NAME=DEG] [--dynamic] [--cutoff-hz 6] [--body calcn_r]
        [--objective stress|activation] [--exponent 2] [--physiology] [--min-activation A]
        [--locked-joints] [--mass KG] [--contributions] [--knee-ligaments cruciates|none|pcl]
        [--tibial-slope DEG]
        [--emg emg.sto --emg-model emg_model.json [--mode hybrid|assisted] [--emg-weight W]
        [--emg-band B]] -o forces.sto

EMG-informed (CEINMS's hybrid and EMG-assisted modes, :mod:`online.emg`): the calibrated model's
muscles (``limb emg calibrate``) get their activations from the EMG, as soft targets
(``hybrid``, weight ``W``) or bounds (``assisted``, within ``B`` of the EMG's); the others are
solved for; joint torques met or the least residual reported. A ``qiu2024`` model (the 2024
paper's ankle model, :meth:`limb.emgmodel.EmgModel.from_ankle`) gives forces along the limb's
own musculotendon lengths (``<muscle>_emg_force_N``), turned into the activations of the
solver's muscle model that give them (``<muscle>_emg_activation``).

Knee loads for comparison with instrumented implants: ``knee_contact_normal_BW`` (with the
subject's ``--mass``, default the model's body mass), ``knee_resultant_angle_deg``, and with
``--contributions`` each muscle's, the gravity's, the foot load's and the inertial forces' share
of the contact force (``knee_contact_<muscle>_N``, ...; they sum to it).

OpenSim's static optimisation on the same inputs: ``--solver dual --objective activation
--physiology --min-activation 0.01 --locked-joints --dynamic --cutoff-hz 0`` on a model built
with ``limb build-model --knee osim`` (:mod:`online.objective`).

Inputs: ``.mot``/``.sto`` (OpenSim) or ``.csv`` tables. The kinematics hold the leg coordinates
(OpenSim gait2392 names and signs, or limb names; degrees when the file says so) and, for a
floating-base trial such as gait, the six ``ground_pelvis`` columns. The loads are the foot load
(force, point, torque in the ground frame): with ``--loads-xml`` the ``ExternalForce`` applied to
``--body`` (default ``calcn_r``; forces on other bodies are ignored, with a note), without it the
first ``<prefix>force_v[xyz]`` column set (``ground_force_v*`` first). The loads are resampled
onto the kinematics times by linear interpolation.

Output by extension: ``.sto`` (OpenSim storage) or ``.csv``; one row per kinematics sample
(rows that cannot be computed are NaN with their flags). OpenSim 4's ``TimeSeriesTable``
reads every row; its legacy ``Storage`` (the GUI's plots, ``opensim.Storage`` in scripts)
stops at the first NaN row and reads that row as zeros, so a run with NaN rows says so.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
from typing import Any, Final

import numpy as np

from limb.app.commands.args import (
    EMG_MODE_DEFAULT,
    EMG_WEIGHT_DEFAULT,
    emg_mode_arguments,
    lock_argument,
)
from limb.conventions import (
    FLAGS,
    FLAGS_INFORMATIONAL,
    FLAGS_SKIPPED,
    MAX_FOOT_FORCE,
    MAX_FOOT_LOAD_BW,
    MAX_FOOT_TORQUE,
    MAX_JOINT_ACCELERATION,
    MAX_JOINT_SPEED,
    MAX_POINT_DISTANCE,
    MAX_RANGE_EXCESS,
    TRIAL_LOAD_SCALE_BW,
    check_body_mass,
    describe_flags,
)
from limb.errors import DataFileError, InputError

EMG_BAND_DEFAULT = 0.25
"""``--emg-band``'s default (the assisted mode's band around the EMG's activations) [-]."""
OBJECTIVES = ("stress", "activation")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "estimate", help="muscle and knee forces for a trial (kinematics + foot loads)",
        description="Estimate muscle forces, knee contact and cruciate forces for every sample "
                    "of a trial.")
    p.add_argument("--kinematics", required=True, metavar="IK",
                   help="coordinates (.mot/.sto/.csv; OpenSim or limb names)")
    p.add_argument("--external-loads", metavar="LOADS",
                   help="foot loads (.mot/.sto/.csv: force, point, torque columns in ground); "
                        "default: the <datafile> of --loads-xml, or no load")
    p.add_argument("--loads-xml", metavar="XML", help="OpenSim ExternalLoads file")
    p.add_argument("--table", metavar="TABLE",
                   help="coefficient table (.npz from 'limb tables build'), or 'default' for "
                        "the cached default table (built on first use: 10-20 s); omitted: "
                        "coefficients computed directly")
    p.add_argument("--solver", default=None,
                   help="closed-form (default; dual with --emg-model), qp (ProxSuite), daqp "
                   "(exact, faster), dual (exact, compiled dual Newton: fastest bounded "
                   "solver) or qp:<backend> (qpsolvers)")
    p.add_argument("--model", metavar="DIR", help="model folder (default: the shipped limb)")
    p.add_argument("--lock", metavar="NAME=DEG", type=lock_argument, action="append",
                   help="lock a coordinate at a value [deg] (repeatable)")
    p.add_argument("--dynamic", action="store_true",
                   help="full dynamic model: velocities and accelerations from the kinematics "
                        "(low-pass + spline derivatives)")
    p.add_argument("--cutoff-hz", type=float, default=None,
                   help="low-pass cutoff for --dynamic [Hz] (default 6, as OpenSim's ID "
                        "setup; <= 0: no filter; refused without --dynamic, whose "
                        "derivatives it filters)")
    p.add_argument("--body", default="calcn_r", help="body the foot load acts on")
    p.add_argument("--no-patella", dest="patella", action="store_false",
                   help="apply the quadriceps' last path segments to the tibia as they are "
                        "(default: through their patellar links, online.patella)")
    p.add_argument("--strict", action="store_true",
                   help="refuse the trial (exit 2, no output) if any sample carries a flag "
                        "other than the informational bounds and out_of_band (computed from "
                        "the exact geometry) (default: flag and count them)")
    p.add_argument("--no-unit-check", dest="unit_check", action="store_false",
                   help="do not refuse kinematics whose angles look like the other unit than "
                        "their header's inDegrees says")
    p.add_argument("--objective", choices=OBJECTIVES, default="stress",
                   help="stress: sum (F/A)^2 (default, the 2022 paper); activation: sum a^p "
                        "(OpenSim's static optimisation)")
    p.add_argument("--exponent", type=float, default=2.0, metavar="P",
                   help="the exponent p of sum a^p (2 only: a quadratic programme)")
    p.add_argument("--physiology", action="store_true",
                   help="maximum forces from the muscles' force-length-velocity curves "
                        "(Thelen 2003; OpenSim's use_muscle_physiology; speeds need --dynamic)")
    p.add_argument("--min-activation", type=float, default=0.0, metavar="A",
                   help="lower activation bound of the bounded solvers (OpenSim: 0.01)")
    p.add_argument("--locked-joints", action="store_true",
                   help="balance the welded joints that muscles cross (the mtp) as OpenSim "
                        "does with its mtp coordinate")
    p.add_argument("--mass", type=float, metavar="KG",
                   help="the subject's mass for knee_contact_normal_BW [kg] (default: the "
                        "model's body mass)")
    p.add_argument("--contributions", action="store_true",
                   help="each muscle's, gravity's, the foot load's and the inertial forces' "
                        "share of the knee contact force (knee_contact_<muscle>_N, ...)")
    p.add_argument("--knee-ligaments", choices=("cruciates", "none", "pcl"),
                   default="cruciates",
                   help="cruciates (default): the tensed cruciate takes the shear; none: a "
                        "knee replacement without cruciates, the insert carries the shear; "
                        "pcl: a cruciate-retaining replacement, the PCL takes posterior "
                        "tibial shear, the insert the anterior")
    p.add_argument("--tibial-slope", type=float, default=0.0, metavar="DEG",
                   help="posterior slope of the tibial plateau [deg] for the knee split "
                        "(default 0: normal along the tibia's long axis; native plateaus "
                        "about 5.7, Haddad et al. 2012; muscle forces unchanged)")
    p.add_argument("--emg", metavar="EMG", help="normalised EMG envelopes (.sto/.csv), the "
                                                 "--emg-model's channels")
    p.add_argument("--emg-model", metavar="JSON",
                   help="from 'limb emg calibrate', or a qiu2024 model "
                        "(EmgModel.from_ankle(...).save)")
    emg_mode_arguments(p, unset=True)  # None when not given: refused without --emg-model
    p.add_argument("--emg-band", type=float, default=None, metavar="B",
                   help=f"assisted: the activations kept within B of the EMG's (default "
                        f"{EMG_BAND_DEFAULT:g})")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output .sto or .csv")
    p.set_defaults(func=_run)


def _table(args: argparse.Namespace) -> tuple[Any, str]:
    if not args.table:
        return None, "none (coefficients computed directly each sample)"
    return table_for(args.table, args.model, dict(args.lock or []))


def table_for(table: str, model_dir: str | None = None,
              lock: dict[str, float] | None = None) -> tuple[Any, str]:
    """The coefficient table of ``--table`` (a file, or ``default``: the cached default table
    of the model, built on first use) loaded for the model, and how to name it."""
    from limb.model import LimbModel
    from online.table import CoefficientTable

    model = LimbModel(model_dir, lock=lock)
    if table == "default":
        from offline_tables.cache import load_default_table

        got = load_default_table(model)
        return got.value, str(got.path)
    path = Path(table)
    return CoefficientTable.load(path, model), str(path)


def _lock_notes(kin: Any, lock: list[tuple[str, float]]) -> list[str]:
    """What ``--lock`` did, for the header (a results file names its settings), and a warning
    when the kinematics' own column of a locked coordinate moves (it is ignored: subtalar
    locked at 5 deg in a squat whose subtalar moved over 5.5 deg changed forces by 119 N)."""
    from limb.conventions import OPENSIM_COORDINATES

    out = []
    for name, value in lock:
        deg = math.degrees(value)
        out.append(f"locked: {name} = {deg:g} deg (the kinematics' column is not used)")
        os_name = OPENSIM_COORDINATES.get(name, ("", 1.0))[0]
        col = name if kin.has(name) else os_name if os_name and kin.has(os_name) else None
        if col is None:
            continue
        x = kin.column(col)
        x = x[np.isfinite(x)]
        span = float(np.ptp(x)) if x.size else 0.0
        if not kin.in_degrees:
            span = math.degrees(span)
        if span > 0.5:
            out.append(f"warning: --lock {name}={deg:g} replaces the kinematics' {col}, which "
                       f"moves over {span:.3g} deg: its motion is not in these forces")
    return out


CUTOFF_HZ_DEFAULT: Final[float] = 6.0
"""``--cutoff-hz`` with ``--dynamic`` when not given [Hz] (OpenSim's ID setup)."""


PROGRESS_BYTES: Final[int] = 20_000_000
"""An input file this large [bytes] is announced before it is read (ux17 8: a 1e6-row trial
ran 1:42 with no output before its summary)."""
PROGRESS_ROWS: Final[int] = 100_000
"""A trial of this many samples is announced before its estimate."""
PROGRESS_VALUES: Final[int] = 10_000_000
"""A results table of this many values is announced before it is written (1e6 rows of 70
columns: 780 MB of text, about 30 s)."""


def _reading(path: str | None) -> None:
    """Say that a large input file is being read (a line, flushed: seen in a log too)."""
    if path is None:
        return
    try:
        size = os.path.getsize(path)
    except OSError:
        return  # (the reader names a missing file)
    if size >= PROGRESS_BYTES:
        print(f"limb estimate: reading {path} ({size / 1e6:.0f} MB) ...", flush=True)


def _run(args: argparse.Namespace) -> int:
    from limb.io.loads import select_foot_loads
    from limb.io.storage import read_table, write_table
    from limb.trial import IMPLAUSIBLE_LOAD_NOTE
    from online.objective import Objective
    from online.trial import emg_solver, estimate_trial, summarise_flags

    objective = Objective(args.objective, args.exponent, args.physiology, args.min_activation,
                          args.locked_joints)
    emg = emg_model = None
    if (args.emg is None) != (args.emg_model is None):
        raise InputError("give --emg and --emg-model together (the envelopes and the model "
                         "from 'limb emg calibrate')")
    given = [o for o, v in (("--mode", args.mode), ("--emg-weight", args.emg_weight),
                            ("--emg-band", args.emg_band)) if v is not None]
    if given and args.emg_model is None:
        raise InputError(f"{', '.join(given)} without --emg-model: they set the EMG-informed "
                         "mode, which needs --emg emg.sto --emg-model emg_model.json; give "
                         "those, or drop them")
    mode = args.mode = EMG_MODE_DEFAULT if args.mode is None else args.mode
    for opt, val, its in (("--emg-band", args.emg_band, "assisted"),
                          ("--emg-weight", args.emg_weight, "hybrid")):
        if val is not None and mode != its:  # (the other mode's option: it did nothing)
            what = "bounds' band" if its == "assisted" else "targets' weight"
            raise InputError(f"{opt} {val:g} with --mode {mode}: it sets the {its} mode's "
                             f"{what}; give --mode {its}, or drop it")
    if args.cutoff_hz is not None and not np.isfinite(args.cutoff_hz):
        raise InputError(f"--cutoff-hz {args.cutoff_hz} must be a finite frequency [Hz] (<= 0: "
                         "no filter; default 6)")
    if args.cutoff_hz is not None and not args.dynamic:
        raise InputError(f"--cutoff-hz {args.cutoff_hz:g} without --dynamic: it filters the "
                         "coordinates for the velocities and accelerations of the full "
                         "dynamic model; a quasi-static run takes them as given; give "
                         "--dynamic, or drop it")
    args.cutoff_hz = CUTOFF_HZ_DEFAULT if args.cutoff_hz is None else args.cutoff_hz
    args.emg_weight = EMG_WEIGHT_DEFAULT if args.emg_weight is None else args.emg_weight
    args.emg_band = EMG_BAND_DEFAULT if args.emg_band is None else args.emg_band
    if args.emg_model:
        from limb.emgmodel import load_emg_model

        emg_model = load_emg_model(args.emg_model)
        emg = read_table(args.emg)
        emg_model.channel_columns(emg.labels)
        if args.solver == "closed-form":  # asked for: the EMG modes need a bounded solver
            raise InputError("--solver closed-form with --emg-model: the EMG-informed modes "
                             "need a bounded solver; give --solver dual (the default with "
                             "--emg-model), qp or daqp")
        args.solver = emg_solver(args.solver or "closed-form")
    args.solver = args.solver or "closed-form"

    if args.mass is not None:
        check_body_mass(args.mass, "--mass")
    slope = args.tibial_slope
    if slope != 0.0 and abs(slope) < 0.5:  # (ux16 2: 0.0995 was run as 0.0995 deg)
        raise InputError(f"--tibial-slope {slope:g}: a plateau sloping by under half a degree "
                         f"is a slope in radians ({slope:g} rad = {math.degrees(slope):.3g} "
                         f"deg); give it in degrees, e.g. --tibial-slope "
                         f"{math.degrees(slope):.3g} (0: no slope)")
    out_path = Path(args.output)
    for opt, given in (("--kinematics", args.kinematics), ("--external-loads",
                       args.external_loads), ("--loads-xml", args.loads_xml),
                       ("--emg", args.emg), ("--emg-model", args.emg_model)):
        if given and Path(given).resolve() == out_path.resolve():
            raise InputError(f"-o {args.output} is the {opt} file: writing the forces there "
                             "would overwrite the input; give another -o")
    ext = out_path.suffix.lower()
    if ext not in (".sto", ".mot", ".csv"):
        raise DataFileError(f"{out_path}: unsupported output extension '{ext}'; supported "
                            "extensions are: .sto, .mot, .csv")
    _reading(args.kinematics)
    kin = read_table(args.kinematics)
    if kin.n_rows == 0:
        raise DataFileError(f"{args.kinematics}: no data rows")
    _reading(args.external_loads)
    loads, load_notes = select_foot_loads(args.external_loads, args.loads_xml, args.body)
    if kin.n_rows >= PROGRESS_ROWS:
        print(f"limb estimate: estimating {kin.n_rows} samples ...", flush=True)
    load_notes = (*load_notes, *_lock_notes(kin, args.lock or []))
    table, table_text = _table(args)
    res = estimate_trial(kin, loads, model_dir=args.model, lock=dict(args.lock or []),
                         table=table, solver=args.solver, dynamic=args.dynamic,
                         cutoff_hz=args.cutoff_hz if args.cutoff_hz > 0 else None,
                         body=args.body, patella=args.patella, table_text=table_text,
                         source=args.kinematics, unit_check=args.unit_check,
                         objective=objective, mass=args.mass,
                         contributions=args.contributions, ligaments=args.knee_ligaments,
                         emg=emg, emg_model=emg_model, emg_mode=args.mode,
                         emg_weight=args.emg_weight, emg_band=args.emg_band,
                         tibial_slope=math.radians(args.tibial_slope))
    if args.strict:
        strict_ok = FLAGS_INFORMATIONAL | FLAGS["out_of_band"]
        bad = np.flatnonzero(res.batch.flags & ~strict_ok)
        if bad.size:
            i = int(bad[0])
            raise InputError(
                f"--strict: {bad.size} of {res.time.shape[0]} samples are flagged, the first at "
                f"t = {res.time[i]:.6g} s: "
                f"{', '.join(describe_flags(int(res.batch.flags[i]) & ~strict_ok))}"
                f" (all: {summarise_flags(res.batch.flags)}); drop --strict to write them "
                "flagged")
    labels, data = res.columns()
    if data.size >= PROGRESS_VALUES:
        print(f"limb estimate: writing {out_path} ({data.shape[0]} rows, {data.shape[1] + 1} "
              "columns) ...", flush=True)
    write_table(out_path, labels, res.time, data, name="limb_estimate",
                comments=res.header(extra=load_notes))
    nan_rows = np.flatnonzero(np.isnan(data).any(axis=1))
    if nan_rows.size and ext in (".sto", ".mot"):  # (ux14 1: 122 of 211 rows lost unsaid)
        load_notes = (*load_notes, (
            f"warning: {nan_rows.size} rows of {out_path.name} hold NaN (flagged, first at "
            f"t = {res.time[nan_rows[0]]:.6g} s): OpenSim's TimeSeriesTable reads them, its "
            "legacy Storage (the GUI's plots, opensim.Storage) stops at the first and reads it "
            "as zeros; read it with TimeSeriesTable, or write .csv"))
    # skipped rows (non-finite or implausible inputs) cost ~0
    computed = (res.batch.flags & FLAGS_SKIPPED) == 0
    tu = res.batch.time_us[computed & np.isfinite(res.batch.time_us)]
    print(f"limb estimate: {res.time.shape[0]} samples, {res.mode}, solver {args.solver}, "
          f"table {table_text}")
    n_bad = int(np.count_nonzero(res.batch.flags & FLAGS["implausible"]))
    for n in (*res.notes, *load_notes):
        if n_bad and n.split(" ", 1)[-1].startswith(IMPLAUSIBLE_LOAD_NOTE):
            continue  # (the warning below says it, with every cause: ux16 11)
        print(f"  {n}" if n.startswith("warning: ") else f"  note: {n}")
    print("  flags: " + summarise_flags(res.batch.flags))
    if res.loads is not None:
        print(f"  note: the _BW columns are in body weights of {res.loads.mass:.4g} kg ("
              + ("--mass)" if args.mass is not None else
                 "the model's body mass; give the subject's with --mass)"))
    if n_bad:
        why = (f"a foot force above {MAX_FOOT_FORCE:g} N or {MAX_FOOT_LOAD_BW:g} body weights, "
               f"a torque above {MAX_FOOT_TORQUE:g} N m, the point more than "
               f"{MAX_POINT_DISTANCE:g} m from {args.body}, a trial of loads above "
               f"{TRIAL_LOAD_SCALE_BW:g} body weights, a coordinate more than "
               f"{MAX_RANGE_EXCESS:g} rad outside its range"
               + ("" if "fixed base" in res.mode else ", a ground pulling the foot down")
               + ("" if not args.dynamic else
                  f", a speed above {MAX_JOINT_SPEED:g} rad/s or an acceleration above "
                  f"{MAX_JOINT_ACCELERATION:g} rad/s^2"))
        print(f"  warning: {n_bad} samples have an implausible foot load or motion ({why}): "
              "skipped; check the loads' units (points in m, forces in N), columns (a load "
              "on the other foot's columns, a plate's crosstalk while the foot swings) and "
              "--mass" + ("" if "fixed base" not in res.mode else
                          "; the kinematics have no pelvis coordinates (pelvis_tx, ...), so "
                          "the pelvis is fixed at the origin: loads in a lab's ground frame "
                          "need the trial's pelvis columns"))
    for n in res.output_notes:
        print(f"  {n}")
    if tu.size:
        n_done = int(computed.sum())
        med, slow = float(np.median(tu)), float(np.max(tu))
        print(f"  time: {1e3 * res.run_s:.1f} ms for {res.time.shape[0]} samples "
              f"({1e6 * res.run_s / max(res.time.shape[0], 1):.1f} us per sample, "
              f"{n_done} computed), after {res.startup_s:.2f} s to load the compiled kernels"
              + ("" if not (slow > 1e5 and slow > 50.0 * med) else
                 f"; the median sample took {med:.1f} us, the slowest {1e-3 * slow:.0f} ms "
                 "(code compiled on its first use: 'limb warmup' compiles it ahead)"))
    print(f"wrote {out_path}")
    return 0
