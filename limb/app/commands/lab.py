"""``limb lab import``: a motion-lab C3D trial into OpenSim's terms.

    limb lab import TRIAL.c3d -o DIR [--lab-axes auto|"X=-y,Y=z,Z=-x"|none] [--bodies map.json]
        [--threshold 20] [--plate-sign auto|reaction|load] [--plate-zero auto|none]
        [--emg-map emg.json [--mvc mvc.c3d]] [--no-plots]

Writes ``DIR/TRIAL.trc`` (markers, OpenSim axes), ``DIR/TRIAL_loads.mot`` and
``DIR/TRIAL_loads.xml`` (ground reaction per foot, OpenSim ExternalLoads), ``DIR/TRIAL_emg.sto``
(with an EMG map) and the report ``DIR/TRIAL_report.txt/.json/.png`` (:mod:`limb.lab.trial`).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from limb.errors import InputError


def _positive(text: str) -> float:
    from limb.errors import OptionError

    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not v > 0 or v == float("inf"):
        raise OptionError(f"threshold {text!r} must be a force > 0 [N], e.g. 20")
    return v


def _lab_axes(text: str) -> object:
    from limb.lab.axes import lab_axes_argument

    return lab_axes_argument(text)


def _import(args: argparse.Namespace) -> int:
    from limb.lab.emg import read_emg_map
    from limb.lab.names import read_body_map
    from limb.lab.trial import import_c3d

    src = Path(args.trial)
    if src.suffix.lower() != ".c3d":
        raise InputError(f"{src}: 'limb lab import' reads .c3d files; got '{src.suffix}'")
    if args.mvc and not args.emg_map:
        raise InputError("--mvc normalises EMG channels: give --emg-map too")
    if not args.no_plots:
        from limb.lab.report import require_plots

        require_plots()
    bodies = read_body_map(args.bodies) if args.bodies else None
    emg_map = read_emg_map(args.emg_map) if args.emg_map else None
    trial = import_c3d(src, lab_axes=args.lab_axes, body_map=bodies, threshold=args.threshold,
                       plate_sign=args.plate_sign, plate_zero=args.plate_zero, emg_map=emg_map,
                       mvc=args.mvc)
    paths = trial.write(args.output, plots=not args.no_plots)
    print(trial.text(), end="")
    print("written: " + ", ".join(str(p) for p in paths.values()))
    if trial.loads is not None:
        print(f"next: limb ik --markers {paths['markers']} ...; limb estimate --loads-xml "
              f"{paths['loads_xml']} ...")
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("lab", help="motion-lab data: C3D trials into OpenSim's terms",
                       description="Motion-lab data into OpenSim's terms.")
    lab = p.add_subparsers(dest="lab_command", metavar="COMMAND")
    q = lab.add_parser(
        "import", help="markers, foot loads, EMG envelopes and a report from a C3D trial",
        description="Import a C3D trial: markers in OpenSim axes (.trc), the ground reaction on "
        "each foot from the force plates (.mot + ExternalLoads .xml), EMG envelopes (.sto) and "
        "a one-page report of what was decided.")
    q.add_argument("trial", metavar="TRIAL.c3d", help="the C3D file")
    q.add_argument("-o", "--output", required=True, metavar="DIR", help="folder to write")
    q.add_argument("--lab-axes", type=_lab_axes, default="auto",
                   help="'auto' (default: up from the plates or the markers, forward from the "
                   "pelvis motion), 'none' (the file is in OpenSim's axes) or the axes, e.g. "
                   "'X=-y,Y=z,Z=-x' (OpenSim's X forward, Y up, Z right as signed lab axes)")
    q.add_argument("--bodies", metavar="MAP", help="marker name -> body map (.json): which "
                   "markers are the feet (default: by name)")
    q.add_argument("--threshold", type=_positive, default=20.0, metavar="N",
                   help="vertical force below which a plate is unloaded [N] (default 20)")
    q.add_argument("--plate-sign", choices=("auto", "reaction", "load"), default="auto",
                   help="what the plate values are: decided from the data (auto, default), the "
                   "reaction on the foot, or the load on the plate (negated)")
    q.add_argument("--plate-zero", choices=("auto", "none"), default="auto",
                   help="subtract each plate's offset, measured while both feet are away (auto, "
                   "default), or keep it (none)")
    q.add_argument("--emg-map", metavar="MAP", help="EMG channel -> muscle map (.json)")
    q.add_argument("--mvc", metavar="MVC.c3d",
                   help="MVC trial with the same EMG channels (default: normalise to the "
                   "trial's own peak)")
    q.add_argument("--no-plots", action="store_true", help="no report PNG (no matplotlib)")
    q.set_defaults(func=_import)

    def _help(_args: argparse.Namespace) -> int:
        p.print_help()
        return 1

    p.set_defaults(func=_help)
