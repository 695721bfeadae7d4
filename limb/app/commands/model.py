"""``limb info``, ``limb moment-arms``, ``limb fit-knee``, ``limb build-model``."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from limb.errors import DataFileError, InputError, OptionError, UnknownNameError

#: most angles a ``--range`` may give (``limb moment-arms`` costs ~0.1 ms per angle)
MAX_RANGE_ANGLES = 100_000


def parse_range(text: str) -> list[float]:
    """``start:stop:step`` in degrees, stop included: ``0:120:5`` -> 0, 5, ..., 120.

    ``start:stop`` means step 1. :class:`InputError` (one line naming the value and the fix)
    for a non-number or non-finite value, ``step <= 0``, ``stop < start`` or more than
    :data:`MAX_RANGE_ANGLES` angles (checked before any list is made)."""
    parts = text.split(":")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"--range {text!r} must be start:stop:step in degrees, e.g. "
                         "0:120:5") from None
    if len(vals) == 2:
        vals.append(1.0)
    if len(vals) != 3:
        raise InputError(f"--range {text!r} must be start:stop[:step] in degrees (2 or 3 "
                         f"numbers, got {len(vals)}), e.g. 0:120:5")
    start, stop, step = vals
    bad = [f"{name} {v!r}" for name, v in zip(("start", "stop", "step"), vals, strict=True)
           if not math.isfinite(v)]
    if bad:
        raise InputError(f"--range {text!r}: {' and '.join(bad)} must be finite degrees; "
                         "give start:stop:step, e.g. 0:120:5")
    if step <= 0 or stop < start:
        raise InputError(f"--range {text!r} must have step > 0 and stop >= start (got start "
                         f"{start:g}, stop {stop:g}, step {step:g}), e.g. 0:120:5")
    span = (stop - start) / step
    if not span + 1 <= MAX_RANGE_ANGLES:  # also catches an overflow to inf
        raise InputError(
            f"--range {text!r} gives {span + 1:.3g} angles; at most {MAX_RANGE_ANGLES} are "
            f"allowed: use a step of at least {(stop - start) / (MAX_RANGE_ANGLES - 1):.3g} deg")
    n = int(math.floor(span + 1e-9)) + 1
    return [start + k * step for k in range(n)]


def parse_assignments(items: list[str], valid: tuple[str, ...], what: str) -> dict[str, float]:
    """``name=value`` pairs (degrees for angles)."""
    out: dict[str, float] = {}
    for it in items:
        if "=" not in it:
            raise InputError(f"{what} {it!r} must be name=value")
        name, val = it.split("=", 1)
        name = name.strip()
        if name not in valid:
            raise UnknownNameError("coordinate", name, valid)
        try:
            out[name] = float(val)
        except ValueError:
            raise InputError(f"{what} {it!r}: {val!r} is not a number") from None
    return out


def add_model_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", default=None, metavar="DIR",
                   help="model folder (default: the shipped gait2392-based limb; 'default' too)")


def model_dir(arg: str | None) -> str | None:
    return None if arg in (None, "default") else arg


def _info(args: argparse.Namespace) -> int:
    from limb.model import LimbModel

    m = LimbModel(model_dir(args.model))
    d = m.description
    print(f"limb model: {d.meta.get('name', '')} from {d.meta.get('source', '')}")
    print(f"  folder: {d.folder}")
    print("coordinates (deg):")
    for c, (lo, hi) in zip(m.coordinates, m.ranges, strict=True):
        print(f"  {c:<22s} [{math.degrees(lo):7.1f}, {math.degrees(hi):7.1f}]")
    fb = m.fourbar
    print("four-bar knee (femur frame, m):")
    print(f"  ACL femur A = ({fb.A[0]:.5f}, {fb.A[1]:.5f}), tibia c = ({fb.c[0]:.5f}, "
          f"{fb.c[1]:.5f}), length {fb.l_a * 1e3:.1f} mm")
    print(f"  PCL femur B = ({fb.B[0]:.5f}, {fb.B[1]:.5f}), tibia d = ({fb.d[0]:.5f}, "
          f"{fb.d[1]:.5f}), length {fb.l_p * 1e3:.1f} mm")
    kf = d.meta.get("knee_fit")
    if isinstance(kf, dict):
        print(f"  fit to the reference knee: RMS {kf['rms_error_mm']:.3f} mm, max "
              f"{kf['max_error_mm']:.3f} mm over {kf['range_deg'][0]:.0f}-"
              f"{kf['range_deg'][1]:.0f} deg")
    print("segments (mass kg, centre of mass m in the joint frame):")
    pm = m.pin_model
    import pinocchio as pin

    for j in range(pm.njoints):
        if pm.inertias[j].mass > 0:
            bodies = [f.name for f in pm.frames
                      if f.parentJoint == j and f.type == pin.FrameType.BODY
                      and not f.name.endswith("_link")]
            c = pm.inertias[j].lever
            print(f"  {' + '.join(bodies):<22s} {pm.inertias[j].mass:8.4f}  "
                  f"({c[0]:.4f}, {c[1]:.4f}, {c[2]:.4f})")
    ms = m.muscles
    print(f"muscles ({len(ms.names)}; specific tension {ms.specific_tension / 1e4:.0f} N/cm^2):")
    for mu, a in zip(ms.muscles, ms.areas, strict=True):
        print(f"  {mu.name:<12s} F_max {mu.max_isometric_force:7.0f} N  A {a * 1e4:6.2f} cm^2  "
              f"l_opt {mu.optimal_fiber_length:.4f} m  l_ts {mu.tendon_slack_length:.4f} m")
    return 0


def _moment_arms(args: argparse.Namespace) -> int:
    import numpy as np

    from limb.io.atomic import atomic_open
    from limb.model import LimbModel
    from limb.paths import MusclePaths

    m = LimbModel(model_dir(args.model))
    k = m.coordinate_index(args.coordinate)
    at = parse_assignments(args.at or [], m.coordinates, "--at")
    q0 = np.zeros(m.n)
    for name, v in at.items():
        q0[m.coordinate_index(name)] = math.radians(v)
    angles = parse_range(args.range)
    paths = MusclePaths(m)
    names = paths.names
    if args.muscles:
        sel = [paths.muscles.index(n) for n in args.muscles.split(",")]
    else:
        sel = list(range(len(names)))
    header = ["angle_deg"]
    for i in sel:
        header += [f"{names[i]}_length_m", f"{names[i]}_moment_arm_m"]
    rows = []
    for a in angles:
        q = q0.copy()
        q[k] = math.radians(a)
        g = paths.at(q)
        row = [f"{a:g}"]
        for i in sel:
            row += [f"{g.lengths[i]:.10g}", f"{g.C[k, i]:.10g}"]
        rows.append(",".join(row))
    text = ",".join(header) + "\n" + "\n".join(rows) + "\n"
    if args.output == "-":
        print(text, end="")
    else:
        with atomic_open(Path(args.output), "w") as f:
            f.write(text)
        print(f"wrote {args.output}: {len(angles)} angles x {len(sel)} muscles "
              f"({args.coordinate}, moment arm r = -dL/dq [m])")
    return 0


def _fit_knee(args: argparse.Namespace) -> int:
    import numpy as np

    from limb.io.atomic import atomic_write
    from limb.model import default_model_dir
    from limb.osim import load_osim
    from offline_tables.knee_fit import fit_fourbar
    from offline_tables.model_build import flexion_outside, knee_reference

    th = np.radians(parse_range(args.range))
    if args.trial:
        import csv

        try:
            with open(args.trial, newline="", encoding="utf-8-sig") as f:
                rows = list(csv.DictReader(f))
        except OSError as exc:
            raise DataFileError(f"{args.trial}: cannot read: {exc.strerror}") from None
        except (UnicodeDecodeError, csv.Error) as exc:
            raise DataFileError(f"{args.trial}: not a CSV text file ({exc}); give a CSV with "
                                "columns knee_flexion_deg, x_m, y_m") from None
        if not rows:
            raise DataFileError(f"{args.trial}: no data rows; give a CSV with columns "
                                "knee_flexion_deg, x_m, y_m")
        need = ("knee_flexion_deg", "x_m", "y_m")
        have = tuple(rows[0].keys()) if rows else ()
        for c in need:
            if c not in have:
                raise UnknownNameError("column", c, have)
        try:
            arr = np.array([[float(r[c]) for c in need] for r in rows])
        except ValueError as exc:
            raise DataFileError(f"{args.trial}: non-numeric value: {exc}") from None
        th = np.radians(arr[:, 0])
        p_ref = arr[:, 1:]
        src = args.trial
    else:
        osim_path = args.osim or str(default_model_dir() / "source" /
                                     "gait2392_thelen2003muscle.osim")
        om = load_osim(osim_path)
        knee_c = om.coordinates.get("knee_angle_r")
        if knee_c is not None:  # the four-bar serves the knee coordinate's range
            lo, hi = -math.degrees(knee_c.range[1]), -math.degrees(knee_c.range[0])
            out = flexion_outside(th, lo, hi)
            if out is not None:
                raise OptionError(
                    f"--range {args.range}: flexion {out[0]:g}..{out[1]:g} deg is outside "
                    f"the knee's range in {osim_path} [{lo:g}, {hi:g}] deg (knee_angle_r "
                    "negative in flexion): the model's knee moves only within it; fit within it "
                    "(default 0:120:1)")
        try:
            p_ref = knee_reference(om, th)
        except InputError as exc:  # (a flexion beyond the knee functions' knots)
            raise OptionError(f"--range {args.range}: {exc}") from None
        src = osim_path
    fit = fit_fourbar(th, p_ref)
    print(f"{src}: {fit.report()}")
    if args.output:
        atomic_write(Path(args.output), json.dumps({
            "fourbar": fit.fourbar.to_dict(), "rms_error_mm": fit.rms_error * 1e3,
            "max_error_mm": fit.max_error * 1e3, "source": str(src)}, indent=1) + "\n")
        print(f"wrote {args.output}")
    return 0


def _build_model(args: argparse.Namespace) -> int:
    from limb.fourbar import FourBar
    from offline_tables.model_build import build_model

    fb = None
    if args.fourbar:
        hint = "give the JSON written by 'limb fit-knee -o FILE.json'"
        try:
            d = json.loads(Path(args.fourbar).read_text(encoding="utf-8"))
        except OSError as exc:
            raise DataFileError(f"--fourbar {args.fourbar}: cannot read ({exc.strerror}); "
                                f"{hint}") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DataFileError(f"--fourbar {args.fourbar}: not JSON ({exc}); {hint}") from None
        if not isinstance(d, dict) or not isinstance(d.get("fourbar"), dict):
            raise DataFileError(f"--fourbar {args.fourbar}: no 'fourbar' object; {hint}")
        fb = FourBar.from_dict(d["fourbar"])
        from limb.osim import load_osim
        from offline_tables.model_build import check_fourbar_fits

        check_fourbar_fits(load_osim(args.osim), fb)
    desc = build_model(args.osim, args.output, fourbar=fb, knee=args.knee)
    fit = desc.get("knee_fit")
    if isinstance(fit, dict):
        lo, hi = fit["range_deg"]
        how = (f"four-bar fitted to the knee's translations over {lo:.0f}-{hi:.0f} deg: RMS "
               f"{fit['rms_error_mm']:.2f} mm, max {fit['max_error_mm']:.2f} mm; ACL "
               f"{fit['acl_length_mm']:.1f} mm, PCL {fit['pcl_length_mm']:.1f} mm")
    else:
        how = f"four-bar from {args.fourbar}"
    print(f"wrote model folder {args.output} (knee kinematics: {args.knee}; {how})")
    departures = desc.get("departures")
    for d in departures if isinstance(departures, list) else ():
        print(f"  note: {d}")
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("info", help="coordinates, muscles, four-bar, masses of a limb model")
    add_model_argument(p)
    p.set_defaults(func=_info)

    p = sub.add_parser("moment-arms", help="muscle lengths and moment arms over a sweep")
    p.add_argument("--coordinate", required=True, help="coordinate to sweep, e.g. knee_flexion")
    p.add_argument("--range", default="0:120:5",
                   help="start:stop:step [deg], stop included (negative start: --range=-30:30:5)")
    p.add_argument("--at", action="append", metavar="NAME=DEG",
                   help="hold another coordinate at a value [deg] (repeatable)")
    p.add_argument("--muscles", default=None, help="comma-separated subset (default: all)")
    add_model_argument(p)
    p.add_argument("-o", "--output", required=True, help="CSV file, or - for stdout")
    p.set_defaults(func=_moment_arms)

    p = sub.add_parser("fit-knee", help="fit the four-bar knee to a reference knee motion")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--osim", help="OpenSim model whose knee translations are fitted "
                                    "(default: the shipped gait2392)")
    src.add_argument("--trial", help="CSV with knee_flexion_deg, x_m, y_m (tibia origin in "
                                     "the femur frame)")
    p.add_argument("--range", default="0:120:1", help="flexion range [deg] for --osim, "
                   "START:STOP[:STEP], within the knee's range (a negative start: "
                   "--range=-10:120)")
    p.add_argument("-o", "--output", help="write the four-bar as JSON")
    p.set_defaults(func=_fit_knee)

    p = sub.add_parser("build-model", help="build a limb model folder from an .osim file")
    p.add_argument("--osim", required=True)
    p.add_argument("--fourbar", help="four-bar JSON from 'limb fit-knee -o' (default: fit it)")
    p.add_argument("--knee", choices=("fourbar", "osim"), default="fourbar",
                   help="tibia kinematics: the fitted four-bar's (default) or the .osim's own "
                        "knee functions (the four-bar kept for the cruciates; muscle moment "
                        "arms then equal OpenSim's)")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.set_defaults(func=_build_model)
