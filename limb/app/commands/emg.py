"""``limb emg calibrate``: the EMG-driven Hill model of the muscles with an EMG channel,
calibrated on a trial (:mod:`offline_tables.emg_calibration`); ``limb emg from-ankle``: the
2024 paper's ankle model (an ``limb ankle identify`` parameter file or a named set) as an
EMG model of the ``qiu2024`` configuration (:meth:`limb.emgmodel.EmgModel.from_ankle`).

    limb emg calibrate --emg emg.sto --kinematics ik.mot --external-loads grf.mot
        [--loads-xml grf.xml] [--window A:B] [--model DIR] [--channels C1,C2,...]
        [--dof-weights NAME=W,...] [--evaluations 4000] [--seed 0] [--prior-weight 0.01]
        -o emg_model.json
    limb emg from-ankle (--params params.json | --set table1|table3) [--channels C1,...]
        [--emg-max E] -o emg_model.json

The EMG file holds normalised envelopes (0-1), one column per channel (CEINMS ``emgFilt.sto``:
muscle names). Each channel drives the muscle lines of :data:`limb.emgmodel.DEFAULT_CHANNELS`
(a channel of another name drives the muscle of that name). The result is used by ``limb
estimate ... --emg emg.sto --emg-model emg_model.json [--mode hybrid|assisted]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from limb.app.commands.args import window_argument
from limb.errors import OptionError


def _weights(text: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for part in text.split(","):
        name, sep, val = part.partition("=")
        try:
            w = float(val)
        except ValueError:
            w = -1.0
        if not sep or not name or not (w >= 0):
            raise OptionError(f"--dof-weights {text!r} must be NAME=WEIGHT,... with weights "
                              ">= 0, e.g. ankle_dorsiflexion=1,knee_flexion=1,hip_flexion=0.25")
        out[name.strip()] = w
    return out


def register(subparsers: Any) -> None:
    emg = subparsers.add_parser("emg", help="EMG-driven Hill model of the muscles with EMG")
    sub = emg.add_subparsers(dest="emg_command", metavar="COMMAND")
    p = sub.add_parser("calibrate", help="calibrate the EMG-driven Hill model on a trial")
    p.add_argument("--emg", required=True, help="normalised EMG envelopes (.sto/.mot/.csv)")
    p.add_argument("--kinematics", required=True, help="coordinates (.mot/.sto/.csv)")
    p.add_argument("--external-loads", help="foot loads (default: the --loads-xml datafile)")
    p.add_argument("--loads-xml", help="OpenSim ExternalLoads file")
    p.add_argument("--window", type=window_argument, help="calibration window START:STOP [s] "
                                                  "(default: the whole trial)")
    p.add_argument("--model", metavar="DIR", help="model folder (default: the shipped limb)")
    p.add_argument("--channels", help="EMG columns to use, comma-separated (default: those "
                                      "naming a channel of the default map or a muscle)")
    p.add_argument("--dof-weights", type=_weights,
                   help="fitted coordinates and weights (default ankle_dorsiflexion=1,"
                        "knee_flexion=1,hip_flexion=0.25)")
    p.add_argument("--evaluations", type=int, default=4000, help="CMA-ES evaluations")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--prior-weight", type=float, default=0.01, metavar="K",
                   help="weight of the parameters' physiological prior (default 0.01; 0: none, "
                        "as CEINMS)")
    p.add_argument("--body", default="calcn_r", help="body the foot load acts on")
    p.add_argument("-o", "--output", required=True, help="emg_model.json")
    p.set_defaults(func=_calibrate)
    a = sub.add_parser("from-ankle", help="the 2024 paper's ankle model as an EMG model "
                                          "(qiu2024: its curves, elastic tendon)")
    src = a.add_mutually_exclusive_group(required=True)
    src.add_argument("--params", help="a parameter file of 'limb ankle identify'")
    src.add_argument("--set", help="a named parameter set of the paper (table1, table3)")
    a.add_argument("--channels", help="the EMG column of each of the four muscles (TA, soleus, "
                                      "GM, GL), comma-separated (default: the muscle names)")
    a.add_argument("--emg-max", type=float, default=1.0, metavar="E",
                   help="the envelopes' maximum (default 1: already normalised)")
    a.add_argument("-o", "--output", required=True, help="emg_model.json")
    a.set_defaults(func=_from_ankle)
    emg.set_defaults(func=lambda a: (emg.print_help(), 1)[1])


def _calibrate(args: argparse.Namespace) -> int:
    from limb.emgmodel import DEFAULT_CHANNELS, EmgModel, limb_identity
    from limb.io.loads import select_foot_loads
    from limb.io.storage import read_table
    from limb.model import LimbModel
    from offline_tables.emg_calibration import calibrate, trial_data

    if args.evaluations < 10:
        raise OptionError(f"--evaluations {args.evaluations} must be at least 10")
    if not (args.prior_weight >= 0.0 and args.prior_weight < float("inf")):
        raise OptionError(f"--prior-weight {args.prior_weight} must be a number >= 0; use 0 "
                          "for no prior or 0.01 (the default)")
    leg = LimbModel(args.model)
    emg = read_table(args.emg)
    kin = read_table(args.kinematics)
    loads, notes = select_foot_loads(args.external_loads, args.loads_xml, args.body)
    if args.channels:
        channels = [c.strip() for c in args.channels.split(",") if c.strip()]
    else:
        channels = [c for c in emg.labels if c in DEFAULT_CHANNELS or c in leg.muscles.names]
        if not channels:
            raise OptionError(f"{args.emg}: no column names a channel of the default map or a "
                              f"muscle ({', '.join(emg.labels[:6])}, ...); give --channels")
    model = EmgModel.default(leg.muscles, channels)
    model.channel_columns(emg.labels)  # every channel present
    data = trial_data(model, leg, emg, kin, loads, window=args.window,
                      dof_weights=args.dof_weights)
    import numpy as np

    from limb.emgmodel import emg_timing_note
    from offline_tables.emg_calibration import calibration_timing

    # an EMG out of sync with the kinematics would be fitted all the same (to other torques)
    sync = emg_timing_note(calibration_timing(data, model.channel_of), str(args.emg))
    if sync:
        print(f"limb emg calibrate: {sync}")
    if args.window is not None and data.time.size:
        a, b = args.window  # (ux18 15: 58:65 on a trial ending at 60.96 s, cut unsaid)
        t0, t1 = float(kin.time[0]), float(kin.time[-1])
        if a < t0 - 1e-9 or b > t1 + 1e-9:
            print(f"limb emg calibrate: note: --window {a:g}:{b:g} runs past the kinematics "
                  f"({t0:g}-{t1:g} s): calibrated on {max(a, t0):g}-{min(b, t1):g} s")

    res = calibrate(model, data, max_evaluations=args.evaluations, seed=args.seed,
                    kappa=args.prior_weight,
                    info={"emg": str(args.emg), "kinematics": str(args.kinematics),
                          "window_s": list(args.window) if args.window else None,
                          "limb_model": limb_identity(leg),
                          "emg_p95": {c: float(np.percentile(data.envelope[:, j], 95))
                                      for j, c in enumerate(model.channels)}})
    res.model.save(Path(args.output))
    print(f"limb emg calibrate: {len(model.channels)} channels -> {len(model.muscles)} muscle "
          f"lines, {data.time.size} samples, {res.evaluations} evaluations in "
          f"{res.seconds:.1f} s")
    print(f"  inputs: {data.time.size} samples used, {data.dropped} dropped (a non-finite "
          f"EMG, coordinate or torque), {data.substituted} with an envelope saturated at 1 or "
          "clipped at 0")
    held = _held_out(res.model, leg, emg, kin, loads, args.window, args.dof_weights)
    for j, n in enumerate(data.coordinates):
        extra = "" if held is None else f"; held out {held[1][n]:.1f}"
        # (ux18 11: a 2x worse fit, of swapped channels, read like a good one) the share of
        # the window's torque variance the fit explains, an absolute scale
        sd = float(np.nanstd(data.torques[:, j]))
        r2 = f", R^2 {1.0 - (res.rmse[n] / sd) ** 2:.2f} of its {sd:.1f} N m SD" if sd > 0 else ""
        print(f"  {n}: RMSE {res.rmse[n]:.1f} N m (uncalibrated {res.rmse_start[n]:.1f}"
              f"{extra}){r2}")
    if held is not None:
        a, b = held[0]
        print(f"  held out: the trial's {a:g}-{b:g} s outside the window, open loop (EMG -> "
              "torques)")
        worse = [n for n in data.coordinates if held[1][n] > 2.0 * max(res.rmse[n], 1.0)]
        if worse:
            print(f"  warning: held out, the RMSE of {', '.join(worse)} is over twice the "
                  "window's: the fit does not generalise (a window too short or unlike the "
                  "trial; raise --prior-weight, or widen the window)")
    print(f"wrote {args.output}")
    return 0


def _held_out(model: Any, leg: Any, emg: Any, kin: Any, loads: Any,
              window: tuple[float, float] | None, dof_weights: Any
              ) -> tuple[tuple[float, float], dict[str, float]] | None:
    """The open-loop torque RMSE [N m] of the calibrated ``model`` on the longer part of the
    trial outside ``window`` (at least 1 s, at most 30 s), or ``None`` (no window, too short a
    rest, or data there it cannot use)."""
    from limb.errors import LimbError
    from offline_tables.emg_calibration import predict_torques, torque_rmse, trial_data

    if window is None:
        return None
    t0, t1 = float(kin.time[0]), float(kin.time[-1])
    a, b = window
    parts = [(b, min(t1, b + 30.0)), (max(t0, a - 30.0), a)]
    span = max(parts, key=lambda p: p[1] - p[0])
    if span[1] - span[0] < 1.0:
        return None
    try:
        d = trial_data(model, leg, emg, kin, loads, window=span, dof_weights=dof_weights)
    except LimbError:
        return None
    return span, torque_rmse(predict_torques(model, d), d.torques, d.coordinates)


def _from_ankle(args: argparse.Namespace) -> int:
    from limb.ankle.paramfile import load_params
    from limb.ankle.params import named_set
    from limb.emgmodel import EmgModel
    from limb.model import LimbModel

    if not (args.emg_max > 0.0 and args.emg_max < float("inf")):
        raise OptionError(f"--emg-max {args.emg_max} must be a positive number (the "
                          "envelopes' maximum; 1 for normalised envelopes)")
    params = load_params(args.params)[0] if args.params else named_set(args.set)
    channels = ([c.strip() for c in args.channels.split(",") if c.strip()]
                if args.channels else None)
    model = EmgModel.from_ankle(params, channels, args.emg_max, LimbModel().muscles)
    model.save(Path(args.output))
    print(f"limb emg from-ankle: {params.name or 'parameters'} -> {len(model.muscles)} muscle "
          f"lines ({', '.join(model.muscles)}), channels {', '.join(model.channels)}, "
          f"hill {model.hill}")
    print(f"wrote {args.output}")
    return 0
