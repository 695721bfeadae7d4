"""``limb stream``: live forces over Lab Streaming Layer (``pip install "limb[stream]"``).

    limb stream --in NAME --out NAME [--model DIR] [--table T] [--solver S]
        [--emg-model M [--mode hybrid|assisted] [--emg-weight W]] [--profile P]
        [--samples N] [--duration S] [--idle-timeout S]
    limb stream --replay trial.mot [--external-loads loads.mot] [--emg emg.sto]
        --out NAME [--rate HZ] [--samples N] [--repeat]

The first answers every sample of the LSL stream ``--in`` (joint angles or markers, the foot
load, EMG) on the outlet ``--out`` (muscle forces, knee forces, flags, alarms, the input's
time stamp) at the input's rate; the second plays a recorded trial into an outlet at its own
rate (``--rate``: resampled), for testing without a lab. Channels: :mod:`limb.app.stream`.

``--emg-model M`` takes either kind of EMG model file, told apart by the file's own kind: an
ankle parameter file (``limb ankle identify``: the ``fusion`` solver, its Hill forces as
targets) or an ``emg_model.json`` (``limb emg calibrate``, ``limb emg from-ankle``: the
EMG-informed modes of ``limb estimate --emg --emg-model``, ``--mode`` and ``--emg-weight`` as
there; a ``qiu2024`` model is refused before any stream opens: it runs over whole trials).
``--local`` keeps LSL on this machine (discovery on 127.0.0.1 only).
"""

from __future__ import annotations

import argparse
from typing import Any

from limb.app.commands.args import emg_mode_arguments
from limb.errors import InputError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "stream", help="live muscle and knee forces over Lab Streaming Layer (or a replay "
                       "source)",
        description="Answer every sample of an LSL stream of joint angles (or markers), foot "
                    "loads and EMG with muscle forces, knee forces, flags and alarms on an LSL "
                    "outlet; or, with --replay, play a recorded trial into an outlet.")
    p.add_argument("--in", dest="input", metavar="NAME", help="the input LSL stream's name")
    p.add_argument("--out", metavar="NAME", help="the output LSL stream's name")
    p.add_argument("--model", metavar="DIR", help="model folder (default: the shipped limb)")
    p.add_argument("--table", metavar="T",
                   help="coefficient table (.npz) or 'default' (cached); omitted: "
                        "coefficients computed directly (compiled)")
    p.add_argument("--solver", default=None,
                   help="solver (default closed-form; fusion with an ankle parameter file, "
                        "dual with an emg_model.json)")
    p.add_argument("--emg-model", metavar="M",
                   help="ankle parameter file (limb ankle identify): EMG-driven Hill forces as "
                        "the fusion solver's targets; or emg_model.json (limb emg calibrate, "
                        "limb emg from-ankle): the EMG-informed modes as limb estimate "
                        "--emg-model (told apart by the file's own kind)")
    emg_mode_arguments(p, unset=True)
    p.add_argument("--profile", metavar="P", help="patient profile (.json): alarms")
    p.add_argument("--angle-unit", choices=("deg", "rad"), default=None,
                   help="--in: the unit of coordinate channels whose stream metadata state "
                        "none (default: such a channel is refused)")
    p.add_argument("--replay", metavar="TRIAL",
                   help="play this kinematics file (.mot/.sto/.csv) into --out instead")
    p.add_argument("--external-loads", metavar="LOADS", help="--replay: foot loads file")
    p.add_argument("--loads-xml", metavar="XML", help="--replay: OpenSim ExternalLoads file")
    p.add_argument("--emg", metavar="EMG", help="--replay: EMG envelopes (.sto/.csv)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="--replay: resample to this rate [Hz] (default: the file's own)")
    p.add_argument("--repeat", action="store_true", help="--replay: loop the trial")
    p.add_argument("--samples", type=int, default=0, metavar="N",
                   help="stop after N samples (0: no limit)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="stop after S seconds (0: no limit)")
    p.add_argument("--idle-timeout", type=float, default=30.0, metavar="S",
                   help="stop when no input arrived for S seconds (default 30; 0: never)")
    p.add_argument("--wait", type=float, default=30.0, metavar="S",
                   help="wait this long for the input stream and for a consumer (default 30)")
    p.add_argument("--local", action="store_true",
                   help="LSL on this machine only (discovery on 127.0.0.1): replays, tests")
    p.add_argument("--timestamps", metavar="CSV",
                   help="write the time stamps of every sample pushed (replay) or the input "
                        "time stamp, latency and tick time of every answer (stream)")
    # (each side's options with their parser defaults: given = not at its default)
    p.set_defaults(func=_run, side_defaults={d: p.get_default(d)
                                             for d in ANSWER_ONLY + REPLAY_ONLY})


ANSWER_ONLY = ("table", "solver", "emg_model", "mode", "emg_weight", "profile", "duration",
               "idle_timeout", "angle_unit")
"""Options of the answering side (``--in``): a replay only plays a file into an outlet."""
REPLAY_ONLY = ("external_loads", "loads_xml", "emg", "rate", "repeat")
"""Options of the replay side (``--replay``): a live input brings its own loads and EMG."""


def _option(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def check_side(args: argparse.Namespace) -> None:
    """Refuse, in one line, the options that do nothing on the chosen side (``--in`` answers
    a stream, ``--replay`` plays a file into one): an option given there would be silently
    ignored, e.g. ``--emg-model`` with ``--replay``, or ``--emg`` with ``--in``."""
    replay = bool(args.replay)
    names = REPLAY_ONLY if not replay else ANSWER_ONLY
    given = [_option(d) for d in names if getattr(args, d) != args.side_defaults[d]]
    if not given:
        return
    if replay:
        raise InputError(
            f"{', '.join(given)} with --replay: a replay only plays the trial into --out; "
            f"give {' and '.join(given)} to the answering 'limb stream --in {args.out} ...', "
            "or drop them here")
    raise InputError(
        f"{', '.join(given)} with --in: the live input stream brings its own foot loads and "
        f"EMG; give {' and '.join(given)} to 'limb stream --replay TRIAL ...', which plays "
        "them into the input stream, or drop them here")


def _positive(value: float, option: str) -> None:
    import math

    if not (math.isfinite(value) and value >= 0):
        raise InputError(f"{option} {value!r} must be a finite number of seconds >= 0")


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from limb.app import stream

    if not args.out:
        raise InputError("limb stream needs --out NAME (the output LSL stream)")
    if bool(args.replay) == bool(args.input):
        raise InputError("limb stream needs either --in NAME (answer a live stream) or "
                         "--replay TRIAL (play a trial), not both and not neither")
    check_side(args)
    for opt in ("duration", "idle_timeout", "wait"):
        _positive(getattr(args, opt), _option(opt))
    if args.samples < 0:
        raise InputError(f"--samples {args.samples} must be >= 0 (0: no limit)")
    stream.lsl(args.local)  # the one-line error naming limb[stream] before any work
    if args.replay:
        trial = stream.read_replay(args.replay, args.external_loads, args.emg,
                                   rate_hz=args.rate, loads_xml=args.loads_xml,
                                   model_dir=args.model)
        for n in trial.notes:
            print(f"  {n}" if n.startswith("warning") else
                  f"  note: {n} (the foot load channels are zero)", flush=True)
        rep = stream.run_replay(trial, args.out, local=args.local, wait_s=args.wait,
                                samples=args.samples, repeat=args.repeat)
        print(f"limb stream --replay: pushed {rep.samples} samples ({rep.stopped})",
              flush=True)
        if args.timestamps:
            from limb.io.atomic import atomic_write

            atomic_write(args.timestamps, "timestamp_s\n" + "".join(
                f"{t:.9f}\n" for t in rep.timestamps))
        return 0
    # the EMG model file read once, its refusals before any table is loaded or stream opened
    emg_file, _, _ = stream.stream_emg(args.emg_model, args.mode, args.emg_weight)
    table, table_text = None, "none (coefficients computed directly)"
    if args.table:
        from limb.app.commands.estimate import table_for

        table, table_text = table_for(args.table, args.model)
    rep = stream.run_stream(args.input, args.out, model_dir=args.model, table=table,
                            table_text=table_text, solver=args.solver,
                            emg_model=emg_file, emg_mode=args.mode,
                            emg_weight=args.emg_weight, profile=args.profile, local=args.local,
                            wait_s=args.wait, idle_s=args.idle_timeout, samples=args.samples,
                            duration_s=args.duration, angle_unit=args.angle_unit,
                            say=lambda line: print(line, flush=True))
    print(f"limb stream: answered {rep.samples} samples ({rep.stopped}); alarm levels ok "
          f"{rep.levels[0]}, warning {rep.levels[1]}, stop {rep.levels[2]}; flagged "
          f"{rep.flagged}" + (" (the closed form's bounds flag, informational, not counted)"
                              if args.solver in (None, "closed-form") and not args.emg_model
                              else ""), flush=True)
    if rep.samples:
        lat = rep.latency_s * 1e3
        print(f"  tick median {np.median(rep.tick_us):.1f} us, p99 "
              f"{np.percentile(rep.tick_us, 99):.1f} us; input to output latency median "
              f"{np.median(lat):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms", flush=True)
    if args.timestamps:
        from limb.io.atomic import atomic_write

        atomic_write(args.timestamps, "latency_s,tick_us\n" + "".join(
            f"{a:.9f},{b:.3f}\n" for a, b in zip(rep.latency_s, rep.tick_us, strict=True)))
    return 0
