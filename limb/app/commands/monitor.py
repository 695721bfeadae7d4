"""``limb monitor``: the safety monitor on a recorded trial.

    limb monitor --profile patient.json --forces forces.sto -o alarms.csv [--model DIR]
        [--plot alarms.png | --no-plot]
    limb monitor --example-profile patient.json

``--forces`` is a results file of ``limb estimate`` (``<muscle>_force_N``, the knee columns,
``tau_<coordinate>_Nm``, ``flags``); activations are ``F / F_max`` of the model's muscle set.
The monitor (:class:`online.monitor.Monitor`) runs tick by tick as in the control loop, the
time stamps of the file giving the hold times and rates. ``alarms.csv`` has one row per sample:
``time``, ``alarm_level`` (0 ok, 1 warning, 2 stop), ``alarm_reasons`` (bits, legend in the
header), ``flags``, and the margin of every limit to its stop level (negative: crossed).
The plot shows each limited quantity against its levels, the alarm periods shaded.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from limb.app.commands.args import check_forces_model, estimate_header_value
from limb.errors import DataFileError, InputError, UnknownNameError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "monitor", help="the safety monitor on a recorded trial (alarms against a patient "
                        "profile)",
        description="Judge every sample of a results file against a patient profile's limits "
                    "(warning and stop levels, rates, hysteresis, hold time) as the control "
                    "loop's monitor does; write the alarms and a plot.")
    p.add_argument("--profile", metavar="PROFILE", help="patient profile (.json)")
    p.add_argument("--forces", metavar="FORCES",
                   help="results of 'limb estimate' (.sto/.csv)")
    p.add_argument("--model", metavar="DIR",
                   help="model folder (for F_max; default: the shipped limb)")
    p.add_argument("-o", "--output", metavar="ALARMS", help="alarms .csv (or .sto)")
    p.add_argument("--plot", metavar="PNG",
                   help="plot of the forces against the limits (default: beside the output, "
                        "<output>.png)")
    p.add_argument("--no-plot", action="store_true", help="no plot")
    p.add_argument("--example-profile", metavar="FILE",
                   help="write an example patient profile to FILE and exit (edit its levels: "
                        "they are illustrative, not clinical)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from online.monitor import example_profile, save_profile

    if args.example_profile:
        save_profile(args.example_profile, example_profile())
        print(f"wrote {args.example_profile} (an example: set the patient's own levels)")
        return 0
    missing = [o for o, v in (("--profile", args.profile), ("--forces", args.forces),
                              ("-o", args.output)) if not v]
    if missing:
        raise InputError(f"limb monitor needs {', '.join(missing)} (or --example-profile FILE "
                         "to start a profile)")
    out = Path(args.output)
    if out.suffix.lower() not in (".csv", ".sto", ".mot"):
        raise DataFileError(f"{out}: unsupported output extension '{out.suffix}'; supported "
                            "extensions are: .csv, .sto")
    import numpy as np

    from limb.conventions import ALARM_LEVELS, alarm_legend, describe_alarms, flag_legend
    from limb.io.storage import read_table, write_table
    from limb.model import LimbModel
    from online.knee import KNEE_COLUMNS
    from online.monitor import Monitor, load_profile, monitor_record

    profile = load_profile(args.profile)
    table = read_table(args.forces)
    if table.n_rows == 0:
        raise DataFileError(f"{args.forces}: no data rows")
    check_forces_model(table.comments, args.model, args.forces)
    model = LimbModel(args.model)
    try:
        monitor = Monitor(profile, muscles=model.muscles.names, coordinates=model.coordinates)
    except UnknownNameError as exc:
        raise _in_profile(exc, profile, args.profile) from None
    needed = _needed_columns(monitor.names, model)
    absent = [c for c in needed if not table.has(c)]
    if absent:
        raise DataFileError(f"{args.forces}: no column {absent[0]!r}, which the profile's "
                            f"limits need ({len(absent)} missing); give the results of 'limb "
                            "estimate' for this model, or remove that limit")
    N = table.n_rows

    def cols(labels: list[str]) -> np.ndarray:
        return np.column_stack([table.column(c) if table.has(c) else np.full(N, np.nan)
                                for c in labels])

    forces = cols([f"{n}_force_N" for n in model.muscles.names])
    knee = cols(list(KNEE_COLUMNS))
    tau = cols([f"tau_{c}_Nm" for c in model.coordinates])
    flags = (table.column("flags").astype(np.int64) if table.has("flags")
             else np.zeros(N, dtype=np.int64))
    act = forces / model.muscles.max_isometric_force
    rec = monitor_record(monitor, table.time, forces, act, knee, tau, flags)
    labels, data = rec.columns()
    units = ", ".join(f"{n} [{u}]" for n, u in zip(rec.names, rec.units, strict=True))
    write_table(out, labels, rec.time, data, name="limb_monitor", comments=[
        f"limb monitor: profile {args.profile} (patient {profile.patient or '-'}, sha256 "
        f"{profile.sha256()[:16]}); forces {args.forces}",
        "alarm_level: 0 ok, 1 warning, 2 stop; alarm_reasons bit mask: " + alarm_legend(),
        "flags (estimator) bit mask: " + flag_legend(),
        "margin_<limit>: stop level (else warning level) - |value|, in the limit's unit "
        "(negative: crossed); rate_margin_<limit>: the same for |d value/dt| per s",
        f"hold {profile.hold_s:g} s, hysteresis {profile.hysteresis:g}; limits: {units}",
        "BW = m g with m the profile's body_mass_kg = "
        + (f"{profile.body_mass_kg:g} kg" if profile.body_mass_kg is not None else "-")])
    counts = {name: int(np.count_nonzero(rec.level == v)) for name, v in ALARM_LEVELS.items()}
    print(f"limb monitor: {N} samples; " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    for line in _mass_notes(profile.body_mass_kg, [
            *table.comments, *(f"{k} = {v}" for k, v in table.header.items())]):
        print(f"  {line}")
    all_reasons = int(np.bitwise_or.reduce(rec.reasons)) if N else 0
    if all_reasons:
        print("  reasons: " + ", ".join(describe_alarms(all_reasons)))
    stops = np.flatnonzero(rec.level == 2)
    if stops.size:
        i = int(stops[0])
        print(f"  first stop at t = {rec.time[i]:.4g} s ("
              f"{', '.join(describe_alarms(int(rec.reasons[i])))})")
    if np.isfinite(rec.margins).any(axis=0).any():
        j = int(np.nanargmin(np.nanmin(rec.margins, axis=0)))
        print(f"  smallest margin: {rec.names[j]} {np.nanmin(rec.margins[:, j]):.4g} "
              f"{rec.units[j]}")
    print(f"wrote {out}")
    if not args.no_plot:
        png = Path(args.plot) if args.plot else out.with_suffix(".png")
        from limb.optional import require

        require("matplotlib", "plots", "the monitor plot")
        plot_limits(png, rec, monitor, forces, act, knee, tau, model.muscles.names,
                    model.coordinates, title=f"{Path(args.forces).name} against "
                    f"{Path(args.profile).name}")
        print(f"wrote {png}")
    return 0


def _in_profile(exc: UnknownNameError, profile: Any, path: str) -> UnknownNameError:
    """An unknown muscle or coordinate of a profile's limit, with the file and the limit's
    index; an OpenSim coordinate name gets limb's (``knee_angle_r`` is ``knee_flexion``, of
    the opposite sign)."""
    from limb.conventions import OPENSIM_COORDINATES

    at = next((f"limits[{i}]: " for i, lim in enumerate(profile.limits)
               if lim.target == exc.name), "")
    limb_name = {os_name: (name, s) for name, (os_name, s) in OPENSIM_COORDINATES.items()}
    hint = ""
    if exc.name in limb_name:
        name, sign = limb_name[exc.name]
        hint = (f" ({exc.name!r} is OpenSim's name: limb's is {name!r}"
                + (", of the opposite sign" if sign < 0 else "") + ")")
    return UnknownNameError(exc.kind, exc.name, exc.valid, message=f"{path}: {at}{exc}{hint}")


def _mass_notes(mass: float | None, comments: Sequence[str]) -> list[str]:
    """The body weight the profile's BW limits use, and a warning when the forces' own
    ``knee_contact_normal_BW`` used another mass."""
    if mass is None:
        return []
    out = [f"note: BW limits use the profile's body_mass_kg, {mass:g} kg"]
    theirs = estimate_header_value([c for c in comments if c.startswith("knee_contact_normal_BW")],
                            "m = ")
    if theirs is not None and theirs.endswith(" kg"):
        try:
            m = float(theirs.removesuffix(" kg"))
        except ValueError:
            return out
        if abs(m - mass) > 0.01 * mass:
            out.append(f"warning: the forces' knee_contact_normal_BW used {m:g} kg (limb "
                       f"estimate --mass), the profile {mass:g} kg: one of them is not the "
                       "patient's")
    return out


def _needed_columns(channels: tuple[str, ...], model: Any) -> list[str]:
    from online.knee import KNEE_COLUMNS

    knee = dict(zip(("knee_contact_normal", "knee_contact_tangential", "acl", "pcl"),
                    KNEE_COLUMNS, strict=True))
    out: list[str] = []
    for ch in channels:
        if ch in knee:
            out.append(knee[ch])
        elif ch.endswith("_torque"):
            out.append(f"tau_{ch[:-len('_torque')]}_Nm")
        else:
            out.append(f"{ch.rsplit('_', 1)[0]}_force_N")
    return list(dict.fromkeys(out))


def plot_limits(path: Path, rec: Any, monitor: Any, forces: Any, act: Any, knee: Any, tau: Any,
                muscles: tuple[str, ...], coordinates: tuple[str, ...], title: str = "",
                most: int = 4) -> None:
    """PNG: each limited quantity against its warning and stop levels (muscles: the ``most``
    closest to their limits), stop periods shaded red, warnings yellow."""
    import io

    import numpy as np

    from limb.io.atomic import atomic_write
    from limb.optional import require

    matplotlib = require("matplotlib", "plots", "the monitor plot")
    matplotlib.use("Agg")
    plt = require("matplotlib.pyplot", "plots", "the monitor plot")

    bw = monitor.profile.body_weight_N
    levels = monitor.levels()
    knee_i = {"knee_contact_normal": 0, "knee_contact_tangential": 1, "acl": 2, "pcl": 3}

    def series(ch: str, unit: str) -> Any:
        if ch in knee_i:
            y = knee[:, knee_i[ch]]
            return y / bw if unit == "BW" and bw else y
        if ch.endswith("_torque"):
            return tau[:, coordinates.index(ch[:-len("_torque")])]
        name, kind = ch.rsplit("_", 1)
        j = muscles.index(name)
        return forces[:, j] if kind == "force" else act[:, j]

    muscle_ch = [k for k, n in enumerate(rec.names) if n.endswith(("_force", "_activation"))]
    other = [k for k in range(len(rec.names)) if k not in muscle_ch]
    if muscle_ch:
        closest = np.argsort([np.nanmin(rec.margins[:, k]) if np.isfinite(rec.margins[:, k])
                              .any() else np.inf for k in muscle_ch])[:most]
        muscle_ch = [muscle_ch[int(i)] for i in closest]
    panels = [[k] for k in other] + ([muscle_ch] if muscle_ch else [])
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 2.2 * len(panels) + 0.6),
                             dpi=100, sharex=True, squeeze=False)
    t = rec.time
    for ax, chans in zip(axes[:, 0], panels, strict=True):
        for k in chans:
            ax.plot(t, np.abs(series(rec.names[k], rec.units[k])), lw=1.0, label=rec.names[k])
        w, s = levels[chans[0], 0], levels[chans[0], 1]
        if np.isfinite(w):
            ax.axhline(w, color="orange", ls="--", lw=1.0, label="warning")
        if np.isfinite(s):
            ax.axhline(s, color="red", ls="--", lw=1.0, label="stop")
        ax.fill_between(t, 0, 1, where=rec.level == 2, transform=ax.get_xaxis_transform(),
                        color="red", alpha=0.08, step="mid", lw=0)
        ax.fill_between(t, 0, 1, where=rec.level == 1, transform=ax.get_xaxis_transform(),
                        color="gold", alpha=0.12, step="mid", lw=0)
        ax.set_ylabel(f"|value| [{rec.units[chans[0]]}]")
        ax.legend(loc="upper right", fontsize=7, ncol=3)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]  (shaded: red stop, yellow warning)")
    if title:
        axes[0, 0].set_title(title, fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write(path, buf.getvalue())
