"""``limb scale`` (subject calibration from marker trials), ``limb ik`` (marker IK to .mot) and
``limb markers template`` (a marker set for any marker set)."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

from limb.app.commands.args import hold_argument, measurement_argument
from limb.conventions import check_body_mass
from limb.errors import DataFileError, InputError


def read_markers(path: str | Path, lab_axes: object = None, body_map: object = None
                 ) -> object:
    """:class:`limb.io.trc.MarkerData` of a ``.trc`` or ``.c3d`` file (units from the file),
    turned into OpenSim axes by ``lab_axes`` (``"auto"``, a :class:`limb.lab.axes.LabAxes`;
    None: as in the file), printing what was decided."""
    p = Path(path)
    ext = p.suffix.lower()
    corners: list[Any] = []
    if ext == ".trc":
        from limb.io.trc import read_trc

        data = read_trc(p)
    elif ext == ".c3d":
        from limb.io.c3d import read_c3d

        c3d = read_c3d(p)
        data, corners = c3d.markers, [fp.corners for fp in c3d.force_plates]
    else:
        raise DataFileError(f"{p}: unknown marker file type '{ext}'; valid types are: .trc, "
                            ".c3d")
    from limb.io.trc import check_marker_units

    check_marker_units(data)  # type: ignore[arg-type]
    if lab_axes is None:
        return data
    from limb.lab.trial import resolve_axes

    axes = resolve_axes(lab_axes, data, corners, body_map)  # type: ignore[arg-type]
    print(f"{p.name}: lab axes ({axes.how}): {axes.describe()}")
    for r in axes.reasons:
        print(f"  {r}")
    return axes.markers(data)


def _axes_for(args: argparse.Namespace, path: str) -> object:
    """``--lab-axes`` of a command whose outputs are in body frames: given, else ``auto`` for
    a .c3d file and none (the file's axes) for a .trc file."""
    if args.lab_axes is not None:
        return args.lab_axes
    return "auto" if Path(path).suffix.lower() == ".c3d" else None


def _lab_axes(text: str) -> object:
    from limb.lab.axes import lab_axes_argument

    return lab_axes_argument(text)


def _time_range(v: list[float] | None) -> tuple[float, float] | None:
    if v is None:
        return None
    if not (v[0] < v[1]):
        raise InputError(f"--time-range {v[0]:g} {v[1]:g}: start must be < end [s]")
    return (float(v[0]), float(v[1]))


def _manual(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for it in items:
        name, sep, val = it.partition("=")
        try:
            f = float(val)
        except ValueError:
            f = math.nan
        if not sep or not (f > 0):
            raise InputError(f"--manual-scale {it!r} must be body=factor with factor > 0")
        out[name.strip()] = f
    return out


def _scale(args: argparse.Namespace) -> int:
    from limb.markers import (
        default_marker_set,
        load_marker_set,
        marker_set_from_osim,
        read_opensim_marker_set,
    )
    from limb.osim import load_osim
    from offline_tables.calibration import calibrate, default_generic_osim

    osim_path = default_generic_osim() if args.model in (None, "default") else Path(args.model)
    if osim_path.suffix.lower() != ".osim":
        raise InputError(f"--model {args.model!r} must be 'default' or an OpenSim .osim file "
                         "(scaling starts from a generic OpenSim model)")
    generic = load_osim(osim_path)
    if args.marker_set:
        ms_path = Path(args.marker_set)
        ms = load_marker_set(ms_path) if ms_path.suffix.lower() == ".json" else \
            read_opensim_marker_set(ms_path)
    elif args.model in (None, "default"):
        ms = default_marker_set()
    elif generic.markers:
        ms = marker_set_from_osim(generic)
    else:
        raise InputError(f"{osim_path}: the model has no <MarkerSet>; give --marker-set")
    from limb.markers import limb_coordinate_tasks, read_scale_setup
    from offline_tables.calibration import GAIT2392_MEASUREMENTS

    setup = read_scale_setup(args.scale_setup) if args.scale_setup else None
    base = list(setup.measured if setup is not None and setup.measured
                else GAIT2392_MEASUREMENTS)
    for m in args.measurement or []:
        base = [b for b in base if b.name != m.name] + [m]
    manual: dict[str, Any] = dict(setup.manual_scales) if setup is not None else {}
    manual.update(_manual(args.manual_scale or []))
    mass = args.mass if args.mass is not None else (setup.mass if setup is not None else None)
    if mass is not None:
        check_body_mass(mass, "--mass" if args.mass is not None else
                        f"{args.scale_setup}: <mass>")
    time_range = _time_range(args.time_range) or (setup.time_range if setup else None)
    weights = setup.placement_weights if setup is not None and setup.placement_weights \
        else None
    tasks = limb_coordinate_tasks(setup.coordinate_tasks) if setup is not None and \
        setup.coordinate_tasks else None
    static = read_markers(args.static, _axes_for(args, args.static))
    hip = read_markers(args.hip_trial, _axes_for(args, args.hip_trial)) if args.hip_trial \
        else None
    knee = read_markers(args.knee_trial, _axes_for(args, args.knee_trial)) if args.knee_trial \
        else None
    rep = calibrate(generic, ms, static, args.output, mass=mass,  # type: ignore[arg-type]
                    hip_trial=hip, knee_trial=knee,  # type: ignore[arg-type]
                    static_time_range=time_range, measurements=base, manual_factors=manual,
                    placement_weights=weights, coordinate_tasks=tasks,
                    holds=dict(args.hold or []),
                    place=setup.place if setup is not None else True)
    print(rep.text(), end="")
    from limb.model import LimbModel

    bm = LimbModel(args.output).body_mass
    if bm is not None:
        print(f"body mass {bm:.4g} kg" + (" (--mass)" if args.mass is not None else
              " (the setup's <mass>)" if mass is not None else
              " (the generic model's masses scaled by the segments' sizes; give the subject's "
              "with --mass: it sets the _BW columns of limb estimate)"))
    print(f"subject model written to {args.output} (report: calibration_report.txt)")
    return 0


def _ik(args: argparse.Namespace) -> int:
    import numpy as np

    from limb.markers import model_marker_set, read_ik_setup
    from limb.model import LimbModel
    from online.ik import IKFlags, MarkerIK

    folder = None if args.model in (None, "default") else args.model
    lock = {"subtalar_inversion": 0.0} if args.lock_subtalar else None
    model = LimbModel(folder, floating_base=not args.fixed_base, lock=lock)
    ms = model_marker_set(folder)
    data = read_markers(args.markers, args.lab_axes)
    time_range = _time_range(args.time_range)
    if args.setup:
        setup = read_ik_setup(args.setup)
        ik = MarkerIK.from_setup(model, ms, setup)
        if time_range is None:
            time_range = setup.time_range
    else:
        ik = MarkerIK(model, ms)
    t0 = time.perf_counter()
    res = ik.solve(data, allow_missing=args.allow_missing, time_range=time_range)  # type: ignore[arg-type]
    dt = time.perf_counter() - t0
    n = res.time.size
    few = int(np.count_nonzero(res.flags & IKFlags.TOO_FEW_MARKERS))
    if n and few == n:  # nothing solved: an all-NaN file is no result (it exited 0)
        names: tuple[str, ...] = tuple(getattr(data, "names", ()))
        have = set(names)
        shown = ", ".join(names[:8]) + (", ..." if len(names) > 8 else "")
        used = [m for m in ik.marker_names if m in have]
        raise DataFileError(
            f"{args.markers}: no frame solved: every one of the {n} frames has too few of the "
            f"marker set's markers ({len(used)} of its {len(ik.marker_names)} are in the file; "
            f"the file's: {shown}): rename them to the set's, or make a marker set for them "
            "(limb markers template)")
    from limb.trial import IK_WARNING, ik_model_hash

    miss = int(np.count_nonzero(res.flags & IKFlags.MISSING_MARKERS))
    nc = int(np.count_nonzero(res.flags & IKFlags.NOT_CONVERGED))
    lim = int(np.count_nonzero(res.flags & IKFlags.AT_LIMIT))
    me = res.marker_errors
    rms = float(np.sqrt(np.nanmean(me ** 2))) * 1e3 if np.isfinite(me).any() else math.nan
    mx = float(np.nanmax(me)) * 1e3 if np.isfinite(me).any() else math.nan
    print(f"IK of {n} frames with {len(ik.marker_names)} markers in {dt * 1e3:.1f} ms "
          f"({dt / max(n, 1) * 1e6:.0f} us/frame)")
    print(f"marker errors: RMS {rms:.1f} mm, max {mx:.1f} mm")
    print(f"frames with missing markers: {miss}; not solved (too few markers): {few}; "
          f"not converged: {nc}; at a joint limit: {lim}")
    warns: list[str] = []  # printed, and kept in the file's header for limb estimate
    up = res.pelvis_up_angle()
    if up > 25.0:
        print(f"WARNING: the pelvis's up axis is {up:.0f} deg from Y (median): is the lab's "
              "vertical OpenSim's Y? (limb estimate applies gravity along -Y; --lab-axes)")
        warns.append(f"the pelvis's up axis is {up:.0f} deg from Y (median): the lab's "
                     "vertical is probably not OpenSim's Y (--lab-axes)")
    worst = np.nanmax(np.where(np.isfinite(me), me, -np.inf), axis=1) if me.size else me
    worst = np.where(np.isfinite(worst), worst, np.nan)
    if np.isfinite(worst).any():
        med = float(np.nanmedian(worst))
        bad = np.flatnonzero(worst > max(BAD_FRAME_M, 3.0 * med))
        if bad.size:
            warns.append(f"{bad.size} frames have a marker {BAD_FRAME_M * 1e3:.0f} mm or more "
                         f"off the model, over 3 times the trial's median worst "
                         f"({med * 1e3:.0f} mm), the first at t = {res.time[bad[0]]:.6g} s: a "
                         "mislabelled or glitched marker there; those frames' angles are "
                         "suspect (check the markers; leave the frames out with --time-range)")
            print(f"warning: {warns[-1]}")
    if nc > n // 10:
        warns.append(f"{nc} of {n} frames did not converge: their angles are suspect")
        print(f"warning: {warns[-1]}")
    if rms > 20.0:
        warns.append(f"marker errors of {rms:.0f} mm RMS mean the model does not fit this "
                     "subject: scale it first (limb scale --static ...) and give --model "
                     "subject/")
        print(f"warning: {warns[-1]}")
    res.write_mot(args.output, comments=[f"markers: {Path(args.markers).name}; model: "
                                         f"{Path(model.description.folder).resolve()}",
                                         ik_model_hash(model),
                                         *(f"{IK_WARNING}{w}" for w in warns)])
    print(f"written {args.output} (OpenSim names and signs, degrees)")
    return 0


BAD_FRAME_M = 0.05
"""A frame whose worst marker lies this far [m] off the model (and over 3 times the trial's
median worst) is warned about by ``limb ik``."""


def _template(args: argparse.Namespace) -> int:
    from limb.lab.names import read_body_map
    from limb.lab.template import marker_set_template

    out = Path(args.output)
    if out.suffix.lower() != ".json":
        raise InputError(f"-o {out}: the marker set is written as .json")
    bodies = read_body_map(args.bodies)
    static = read_markers(args.static, _axes_for(args, args.static), bodies)
    ms, rep = marker_set_template(static, bodies,  # type: ignore[arg-type]
                                  time_range=_time_range(args.time_range),
                                  holds=dict(args.hold or []))
    ms.save(out)
    print("\n".join(rep.lines()))
    print(f"written {out}; next: limb scale --marker-set {out} --static {args.static} ...")
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("scale", help="scale the limb to a subject from marker trials",
                       description="Scale a generic OpenSim model (default: gait2392) to the "
                       "subject of a static trial, place the markers, optionally fit the "
                       "functional hip centre and the four-bar knee; write a model folder.")
    p.add_argument("--model", default="default",
                   help="'default' (gait2392) or a generic OpenSim .osim model")
    p.add_argument("--marker-set", default=None,
                   help="marker set (.json limb marker set or OpenSim MarkerSet .xml); default: "
                   "the model's")
    p.add_argument("--static", required=True, help="static trial (.trc or .c3d)")
    p.add_argument("--hip-trial", default=None, help="hip star-arc trial (.trc or .c3d)")
    p.add_argument("--knee-trial", default=None, help="knee flexion trial (.trc or .c3d)")
    p.add_argument("--mass", type=float, default=None, help="subject mass [kg]")
    p.add_argument("--time-range", type=float, nargs=2, default=None, metavar=("T0", "T1"),
                   help="static-trial frames to average [s]")
    p.add_argument("--manual-scale", action="append", default=None, metavar="BODY=FACTOR",
                   help="override a body's measured scale factor (repeatable)")
    p.add_argument("--measurement", action="append", type=measurement_argument, default=None,
                   metavar="NAME=A-B[,C-D]:BODY[,BODY]",
                   help="a scale measurement from marker pairs (repeatable; replaces the "
                   "default or setup measurement of that name), e.g. "
                   "foot=RCAL-RMT1:calcn_r,toes_r")
    p.add_argument("--scale-setup", default=None, metavar="XML",
                   help="OpenSim Scale setup: its MeasurementSet, ScaleSet, mass, time range "
                   "and MarkerPlacer weights (options given here override it)")
    p.add_argument("--hold", action="append", type=hold_argument, default=None,
                   metavar="NAME=VALUE", help="hold a coordinate in the static pose "
                   "[deg; m for pelvis_tx/ty/tz] (repeatable), e.g. knee_flexion=5")
    p.add_argument("--lab-axes", type=_lab_axes, default=None,
                   help="lab -> OpenSim axes of the trials: 'auto', 'none' or e.g. "
                   "'X=-y,Y=z,Z=-x' (default: auto for .c3d, none for .trc)")
    p.add_argument("-o", "--output", required=True, help="subject model folder to write")
    p.set_defaults(func=_scale)

    q = sub.add_parser("ik", help="marker inverse kinematics to an OpenSim .mot",
                       description="Per-frame marker IK of the limb (floating pelvis) on a "
                       ".trc/.c3d trial; writes an OpenSim-compatible .mot (degrees).")
    q.add_argument("--model", default="default", help="model folder with markers.json")
    q.add_argument("--markers", required=True, help="marker trial (.trc or .c3d)")
    q.add_argument("--setup", default=None,
                   help="OpenSim IK setup .xml: marker weights, coordinate tasks, time range")
    q.add_argument("--time-range", type=float, nargs=2, default=None, metavar=("T0", "T1"))
    q.add_argument("--allow-missing", action="store_true",
                   help="markers of the set absent from the file count as missing, not an error")
    q.add_argument("--lock-subtalar", action="store_true", help="hold subtalar_inversion at 0")
    q.add_argument("--fixed-base", action="store_true",
                   help="markers are in the pelvis frame (robot set-ups): no pelvis coordinates")
    q.add_argument("--lab-axes", type=_lab_axes, default=None,
                   help="turn the markers into OpenSim's axes: 'auto' or e.g. 'X=-y,Y=z,Z=-x' "
                   "(default: as in the file; the loads must then be in the same axes)")
    q.add_argument("-o", "--output", required=True, help=".mot file to write")
    q.set_defaults(func=_ik)

    t = sub.add_parser("markers", help="marker sets: a template for any marker set",
                       description="Marker sets for the limb.")
    ts = t.add_subparsers(dest="markers_command", metavar="COMMAND")
    tt = ts.add_parser("template", help="a marker set from a static trial and a name -> body "
                       "map", description="Make a marker set (markers.json) for any marker set "
                       "from a static trial and a marker name -> body map; refine it with "
                       "'limb scale --marker-set markers.json'.")
    tt.add_argument("--static", required=True, help="static trial (.c3d or .trc)")
    tt.add_argument("--bodies", required=True, metavar="MAP",
                    help="marker name -> body map (.json): a body name, or {body, landmark "
                    "(a gait2392 marker it stands for), location, weight}")
    tt.add_argument("-o", "--output", required=True, help="marker set .json to write")
    tt.add_argument("--time-range", type=float, nargs=2, default=None, metavar=("T0", "T1"),
                    help="static-trial frames to average [s]")
    tt.add_argument("--hold", action="append", type=hold_argument, default=None,
                    metavar="NAME=DEG", help="the static pose's coordinates other than 0 "
                    "(repeatable), e.g. knee_flexion=5")
    tt.add_argument("--lab-axes", type=_lab_axes, default=None,
                    help="'auto', 'none' or e.g. 'X=-y,Y=z,Z=-x' (default: auto for .c3d, none "
                    "for .trc)")
    tt.set_defaults(func=_template)

    def _help(_args: argparse.Namespace) -> int:
        t.print_help()
        return 1

    t.set_defaults(func=_help)
