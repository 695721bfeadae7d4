"""``limb ankle identify`` and ``limb ankle predict``: the EMG-driven Hill ankle model.

    limb ankle identify --emg emgFilt.sto --kinematics ik.sto --moments id.sto --window 19:24
        [--method ga|cmaes|de] [--seed N] [--extended] [--grf XLD.mot] [--plot fit.png]
        -o ankle_params.json
    limb ankle predict --params ankle_params.json --emg emgFilt.sto --kinematics ik.sto
        [--moments id.sto] [--grf XLD.mot] [--plot out.png] -o torque.sto

``--walk36`` uses the bundled CEINMS-RT walk36 trial for any input file not given.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from limb.errors import InputError, OptionError


def _window(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        raise OptionError(f"window {text!r} must be START:STOP in seconds, e.g. 19:24") from None
    if not (math.isfinite(a) and math.isfinite(b) and b > a):
        raise OptionError(f"window {text!r}: START and STOP must be finite with STOP > START "
                          "[s], e.g. 19:24")
    return a, b


def _inputs(p: argparse.ArgumentParser, moments_required: bool) -> None:
    p.add_argument("--emg", help="EMG storage file (.sto), columns named as the muscles")
    p.add_argument("--kinematics", help="IK coordinates (.sto/.mot), OpenSim names")
    p.add_argument("--moments", required=False,
                   help="ID generalized forces (.sto) with ankle_angle_r_moment"
                   + (" (required)" if moments_required else ""))
    p.add_argument("--grf", help="GRF .mot (ground_force_vy) for the stance/swing split")
    p.add_argument("--walk36", action="store_true",
                   help="use the bundled CEINMS-RT subject-06 walk36 files for inputs not given")
    p.add_argument("--emg-max", type=float, default=1.0,
                   help="EMG value that normalises to 1 (default 1: envelopes already 0..1)")
    p.add_argument("--plot", metavar="PNG", help="write a PNG of predicted vs measured moment")
    p.add_argument("--strict", action="store_true",
                   help="refuse the trial at its first invalid sample (EMG above its maximum, "
                        "an angle outside the geometry's fitted range, NaN) instead of "
                        "substituting and flagging it")
    p.add_argument("--no-unit-check", dest="unit_check", action="store_false",
                   help="do not refuse kinematics whose angles look like the other unit than their "
                   "header's inDegrees says")


def register(subparsers: Any) -> None:
    ank = subparsers.add_parser("ankle", help="EMG-driven Hill ankle torque model (Qiu 2024)")
    sub = ank.add_subparsers(dest="ankle_command", metavar="ACTION")
    ident = sub.add_parser("identify", help="identify the 16 (or 22) Hill parameters")
    _inputs(ident, True)
    ident.add_argument("--window", type=_window, default=(19.0, 24.0),
                       help="identification window START:STOP [s] (default 19:24)")
    ident.add_argument("--warmup", type=float, default=0.5,
                       help="simulated span before the window, not scored [s] (default 0.5)")
    ident.add_argument("--method", choices=("ga", "cmaes", "de"), default="ga")
    ident.add_argument("--seed", type=int, default=0)
    ident.add_argument("--extended", action="store_true",
                       help="also identify delay, activation poles, A and two strength scales")
    ident.add_argument("--base", default="table1", help="base parameter set: table1 or table3")
    ident.add_argument("--tendon", choices=("elastic", "rigid"), default="elastic")
    ident.add_argument("--population", type=int, default=100)
    ident.add_argument("--generations", type=int, default=150)
    ident.add_argument("--max-evaluations", type=int, default=15000,
                       help="budget of cmaes/de (default 15000 = the GA's)")
    ident.add_argument("--no-subtalar", action="store_true",
                       help="geometry without the subtalar term (no inversion moment)")
    ident.add_argument("--geometry", metavar="limb|gait2392|CSV", default=None,
                       help="musculotendon lengths the eq. 24 polynomials are fitted to: the "
                       "limb model's (limb, default), OpenSim gait2392's bundled curves "
                       "(gait2392), or a table (columns knee_flexion_deg, ankle_angle_deg, "
                       "<muscle>_length_m)")
    ident.add_argument("-o", "--output", required=True, help="parameter file (.json)")
    ident.set_defaults(func=_identify)
    pred = sub.add_parser("predict", help="predict the ankle moment from EMG and kinematics")
    pred.add_argument("--params", required=True, help="parameter file from 'identify'")
    _inputs(pred, False)
    pred.add_argument("-o", "--output", required=True, help="output .sto")
    pred.set_defaults(func=_predict)
    ank.set_defaults(func=lambda a: (ank.print_help(), 1)[1])


def _files(args: argparse.Namespace, need_moments: bool) -> dict[str, Any]:
    from limb.ankle.trial import bundled_walk36

    files: dict[str, Any] = {"emg": args.emg, "kinematics": args.kinematics,
                             "moments": args.moments, "grf": args.grf}
    if args.walk36:
        for k, v in bundled_walk36().items():
            if files[k] is None:
                files[k] = v
    for k in ("emg", "kinematics") + (("moments",) if need_moments else ()):
        if files[k] is None:
            raise InputError(f"--{k} is required (or --walk36 for the bundled trial)")
    return files


def _scores_text(sc: dict[str, Any]) -> str:
    return "; ".join(f"{k}: RMSE {v.rmse:.3f} N m, R^2 {v.r2:.3f}, r {v.r:.3f} (n={v.n})"
                     for k, v in sc.items())


def _plot_ready(args: argparse.Namespace) -> None:
    """With ``--plot``, fail on a missing ``limb[plots]`` before the long work, not after."""
    if args.plot:
        from limb.optional import require

        require("matplotlib", "plots", "--plot")


def _flags_text(flags: Any) -> str:
    """``"ok 4990 of 5000, emg_above_max 7, angle_out_of_range 3"`` for the ankle flags."""
    import numpy as np

    from limb.ankle.predictor import FLAG_NAMES

    parts = [f"ok {int(np.count_nonzero(flags == 0))} of {flags.shape[0]}"]
    parts += [f"{n} {int(np.count_nonzero(flags & b))}" for b, n in FLAG_NAMES.items()
              if np.any(flags & b)]
    text = ", ".join(parts)
    if np.any(flags):
        text += (" (substituted: EMG saturated at 1 or held, angles clamped or held; "
                 "--strict refuses)")
    return text


def _identify(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from limb.ankle.geometry import gait2392_geometry
    from limb.ankle.identify import Problem, identify
    from limb.ankle.paramfile import save_params
    from limb.ankle.params import HillConstants, extended_space, named_set, standard_space
    from limb.ankle.predictor import AnklePredictor
    from limb.ankle.trial import SCORE_CUTOFF_HZ, load_trial, lowpass, phase_scores

    _plot_ready(args)
    f = _files(args, True)
    base = named_set(args.base)
    if args.tendon != base.hill.tendon:
        from dataclasses import replace

        base = replace(base, hill=HillConstants(tendon=args.tendon))
    if args.geometry in (None, "limb"):
        from limb.ankle.geometry import limb_geometry
        from limb.model import LimbModel
        from online.geometry import lengths_function

        limb = LimbModel()
        geo = limb_geometry(limb, subtalar=not args.no_subtalar, muscles=base.muscle_names,
                            lengths=lengths_function(limb))  # (compiled)
    elif args.geometry == "gait2392":
        geo = gait2392_geometry(subtalar=not args.no_subtalar, muscles=base.muscle_names)
    else:
        from limb.ankle.geometry import geometry_from_csv

        geo = geometry_from_csv(args.geometry, base.muscle_names)
    trial = load_trial(f["emg"], f["kinematics"], geo.coordinates, base.muscle_names,
                       f["moments"], f["grf"], unit_check=args.unit_check)
    for n in trial.notes:
        print(f"note: {n}")
    assert trial.moment is not None
    pred = AnklePredictor(base, geo, trial.rate_hz, args.emg_max)
    if args.strict:
        pred.check(trial.emg, trial.q, trial.muscles, trial.q_labels, trial.time)
    emg_all, q_all, flags = pred.sanitise(trial.emg, trial.q)
    print("inputs: " + _flags_text(flags))
    t0, t1 = args.window
    if t0 < trial.time[0] - 1e-9 or t1 > trial.time[-1] + 1e-9:
        raise InputError(f"window {t0:g}:{t1:g} s is outside the trial "
                         f"{trial.time[0]:g}..{trial.time[-1]:g} s")
    span = trial.window(max(trial.time[0], t0 - args.warmup), t1)
    weight = trial.window(t0, t1)[span].astype(float)
    emg = emg_all[span] / pred.emg_max
    target = lowpass(trial.moment[span], trial.rate_hz)
    space = (extended_space if args.extended else standard_space)(base)
    problem = Problem.build(space, geo, trial.rate_hz, emg, q_all[span], target, weight)
    total = args.generations if args.method == "ga" else None
    bar = tqdm(total=total, desc=f"ankle {args.method}", unit="gen", file=sys.stderr,
               disable=None)

    def progress(g: int, n: int, best: float) -> None:
        bar.total = n
        bar.n = g
        bar.set_postfix_str(f"RMSE {best:.3f} N m")
        bar.refresh()

    opts: dict[str, Any] = {}
    if args.method == "ga":
        opts = {"population": args.population, "generations": args.generations}
    else:
        opts = {"max_evaluations": args.max_evaluations}
    res = identify(problem, args.method, seed=args.seed, progress=progress, **opts)
    bar.close()
    full = pred.__class__(res.params, geo, trial.rate_hz, args.emg_max)
    out = full.predict(emg_all, q_all, trial.time, emg_labels=trial.muscles,
                       q_labels=trial.q_labels)
    measured = lowpass(trial.moment, trial.rate_hz)
    win = trial.window(t0, t1)
    sc_win = phase_scores(measured, out.moment[:, 0], trial.stance, win)
    info = {
        "method": res.method, "seed": res.seed, "window_s": [t0, t1], "warmup_s": args.warmup,
        "parameter_space": "extended" if args.extended else "standard",
        "base_set": base.name, "evaluations": res.evaluations, "seconds": res.seconds,
        "fit_sse_N2m2": res.sse, "fit_rmse_Nm": res.rmse,
        "score_filter": f"Butterworth order 4, {SCORE_CUTOFF_HZ:g} Hz, zero phase",
        "rate_hz": trial.rate_hz, "emg_max": float(args.emg_max),
        "inputs": {k: str(v) if v is not None else None for k, v in f.items()},
        "window_scores": {k: {n: None if isinstance(x, float) and math.isnan(x) else x
                              for n, x in vars(v).items()}  # (JSON: an undefined r)
                          for k, v in sc_win.items()},
        "names": list(res.names),
    }
    save_params(args.output, res.params, geo, info,
                {"x": res.x, "lower": space.lower, "upper": space.upper,
                 "history": res.history})
    print(f"{res.method}: fit RMSE {res.rmse:.3f} N m on {t0:g}-{t1:g} s "
          f"({res.evaluations} evaluations, {res.seconds:.1f} s); wrote {args.output}")
    print("window " + _scores_text(sc_win))
    fit = sc_win.get("all")
    if fit is not None and fit.n >= 3 and not fit.r >= 0.0:  # (ux18 4: negated, r -0.85)
        how = ("is constant (no moment fits it)" if math.isnan(fit.r) else
               f"anti-correlates with it (r {fit.r:.3f})")
        print(f"warning: the fitted moment {how} in the window: a Hill model of these muscles "
              "cannot follow the ID moment; its sign convention may be the opposite of "
              "OpenSim's (+ dorsiflexion, so walking's push-off is negative): negate the "
              "moments column")
    print(json.dumps({m.name: {"F0_N": round(m.max_isometric_force, 3),
                               "l0_m": round(m.optimal_fiber_length, 4),
                               "ls_m": round(m.tendon_slack_length, 4),
                               "phi0_deg": round(math.degrees(m.pennation_at_optimal), 3),
                               "strength": round(m.strength, 3)}
                      for m in res.params.muscles}))
    if args.plot:
        from limb.ankle.plot import plot_moment

        plot_moment(args.plot, trial.time, out.moment[:, 0], measured, trial.stance, (t0, t1),
                    f"{res.method} ({info['parameter_space']} set), window RMSE "
                    f"{sc_win['all'].rmse:.2f} N m")
    return 0


def _predict(args: argparse.Namespace) -> int:
    import numpy as np

    from limb.ankle.geometry import limb_to_opensim
    from limb.ankle.paramfile import load_params
    from limb.ankle.predictor import FLAG_NAMES, AnklePredictor
    from limb.ankle.trial import load_trial, lowpass, phase_scores
    from limb.io.storage import write_storage

    _plot_ready(args)
    params, geo, info = load_params(args.params)
    f = _files(args, False)
    trial = load_trial(f["emg"], f["kinematics"], geo.coordinates, params.muscle_names,
                       f["moments"], f["grf"], unit_check=args.unit_check)
    for n in trial.notes:
        print(f"note: {n}")
    pred = AnklePredictor(params, geo, trial.rate_hz, args.emg_max)
    out = pred.predict(trial.emg, trial.q, trial.time, emg_labels=trial.muscles,
                       q_labels=trial.q_labels, strict=args.strict)
    labels = [f"{limb_to_opensim(c)[0]}_moment" for c in out.coordinates]
    signs = [limb_to_opensim(c)[1] for c in out.coordinates]
    data = np.column_stack([out.moment * np.array(signs)[None, :], out.force,
                            out.flags.astype(float)])
    labels += [f"{m}_force" for m in out.muscles] + ["flags"]
    summary = _flags_text(out.flags)
    lo, hi = geo.range()
    ranges = ", ".join(f"{c} {math.degrees(a):.0f}..{math.degrees(b):.0f} deg"
                       for c, a, b in zip(geo.coordinates, lo, hi, strict=True))
    write_storage(args.output, labels, trial.time, data, name="limb ankle predict",
                  comments=[f"Hill ankle model ({info.get('method', params.name)}, "
                            f"{info.get('parameter_space', 'standard')} set); moments N m "
                            f"(+ dorsiflexion, + inversion), forces N",
                            "flags bit mask: " + ", ".join(f"{b} {n}" for b, n in
                                                           FLAG_NAMES.items()) + " (0: ok)",
                            f"flag counts: {summary}",
                            f"geometry fitted over: {ranges} (angles beyond are clamped, "
                            "flagged angle_out_of_range)", *trial.notes])
    print(f"inputs: {summary}")
    print(f"wrote {args.output} ({trial.time.size} rows, columns {', '.join(labels)})")
    if trial.moment is not None:
        measured = lowpass(trial.moment, trial.rate_hz)
        sc = phase_scores(measured, out.moment[:, 0], trial.stance)
        print("vs ID moment low-passed at 10 Hz: " + _scores_text(sc))
        if args.plot:
            from limb.ankle.plot import plot_moment

            w = info.get("window_s")
            plot_moment(args.plot, trial.time, out.moment[:, 0], measured, trial.stance,
                        tuple(w) if w else None, f"RMSE {sc['all'].rmse:.2f} N m")
    elif args.plot:
        from limb.ankle.plot import plot_moment

        plot_moment(args.plot, trial.time, out.moment[:, 0])
    return 0
