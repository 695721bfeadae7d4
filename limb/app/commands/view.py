"""``limb view``: the limb in Meshcat (static HTML with the animation, PNG, or live).

    limb view [--model DIR] [--kinematics ik.mot] [--forces forces.sto] [--loads loads.mot]
              [--knee DEG] [--html out.html] [--png out.png] [--live] [--max-frames N]
              [--color-max A] [--force-scale M_PER_N]

Inputs
    ``--kinematics``: an OpenSim ``.mot``/``.sto`` of joint angles (gait2392 names such as
    ``knee_angle_r``, or limb's names; e.g. from ``limb ik``). Without it: a 3 s knee sweep
    0 -> 90 -> 0 deg (or, with ``--knee DEG``, one still pose at that knee flexion).
    ``--forces``: a storage file with ``<muscle>_force_N`` columns (the estimator's results
    columns, :meth:`online.estimator.BatchResult.columns`); muscles are coloured by
    ``F / F_max``, absent muscles are drawn at 0. ``--loads``: a storage file with a
    ``<prefix>force_vx/vy/vz`` (and ``force_px/py/pz``) column set: the foot-force arrow.
    Both are put on the kinematics' time base by linear interpolation.

Outputs
    The static HTML page (default ``limb_view.html``) always; ``--png``: a headless-Chromium
    screenshot of the frame of maximal knee flexion (without Chromium the HTML is still written
    and the command says so). ``--live``: through a Meshcat server (URL printed; plays the
    motion once in the first browser that connects within ``--timeout`` s, then exits).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from limb.errors import DataFileError, InputError

SWEEP_S = 3.0
SWEEP_FPS = 30.0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "view", help="show the limb in Meshcat (static HTML, PNG, or live)",
        description="Draw the limb (bones, four-bar links, muscles coloured by F/F_max, foot "
                    "force) through a motion, as a standalone Meshcat HTML page with the "
                    "animation, optionally a PNG screenshot (headless Chromium), or live "
                    "through a Meshcat server.")
    p.add_argument("--model", default=None, help="model folder (default: the shipped limb)")
    p.add_argument("--kinematics", help="joint angles .mot/.sto (OpenSim names or limb names)")
    p.add_argument("--no-unit-check", dest="unit_check", action="store_false",
                   help="do not refuse kinematics whose angles look like the other unit than their "
                   "header's inDegrees says")
    p.add_argument("--forces", help="muscle forces .sto with <muscle>_force_N columns")
    p.add_argument("--loads", help="foot load .mot/.sto with <prefix>force_vx/vy/vz columns")
    p.add_argument("--knee", type=float, default=None, metavar="DEG",
                   help="without --kinematics: a still pose at this knee flexion [deg]")
    p.add_argument("--html", default="limb_view.html", help="HTML file to write "
                   "(default: limb_view.html)")
    p.add_argument("--png", default=None, help="also write a screenshot (needs Chromium)")
    p.add_argument("--live", action="store_true",
                   help="show through a Meshcat server instead of writing HTML")
    p.add_argument("--timeout", type=float, default=60.0,
                   help="--live: seconds to wait for a browser (default 60)")
    p.add_argument("--max-frames", type=int, default=200,
                   help="at most this many animation frames (default 200)")
    p.add_argument("--color-max", type=float, default=1.0,
                   help="F/F_max drawn red (default 1)")
    p.add_argument("--force-scale", type=float, default=1e-3,
                   help="foot-force arrow length per newton [m/N] (default 0.001)")
    p.set_defaults(func=run)


def _read(path: str, what: str, fix: str) -> Any:
    from limb.io.storage import read_table

    try:
        return read_table(path)  # .sto, .mot or .csv (limb estimate writes either)
    except DataFileError as exc:
        raise DataFileError(f"{what}: {exc}; {fix}") from None


def _fps(time: np.ndarray, where: str) -> float:
    if time.size < 2:
        return SWEEP_FPS
    dt = np.diff(time)
    if not np.all(dt > 0):
        raise DataFileError(f"{where}: time is not strictly increasing; fix the time column")
    return float(1.0 / np.median(dt))


def _on_time(st: Any, values: np.ndarray, time: np.ndarray | None, what: str) -> np.ndarray:
    """``values`` (rows of ``st``) on the kinematics time base (NaN outside ``st``'s span)."""
    if time is None:
        if st.n_rows != 1 and values.shape[0] != 1:
            raise InputError(f"{what} needs --kinematics (its {st.n_rows} rows must be put on "
                             "the motion's time base)")
        return values[:1]
    if st.n_rows == time.size and np.allclose(st.time, time, atol=1e-9):
        return values
    if st.time[-1] < time[0] or st.time[0] > time[-1]:
        raise DataFileError(f"{what} {st.where}: its time span [{st.time[0]:g}, "
                            f"{st.time[-1]:g}] s does not overlap the kinematics' "
                            f"[{time[0]:g}, {time[-1]:g}] s")
    out = np.empty((time.size, values.shape[1]))
    for j in range(values.shape[1]):
        out[:, j] = np.interp(time, st.time, values[:, j], left=np.nan, right=np.nan)
    return out


def _activations(path: str, model: Any, time: np.ndarray | None, model_arg: str | None = None,
                 kinematics: str | None = None) -> np.ndarray:
    st = _read(path, "--forces", "give the estimator's results file (<muscle>_force_N columns)")
    from limb.app.commands.args import check_forces_model, estimate_header_value

    # forces of another model: F / F_max off by the strengths' ratio (refused, as the monitor)
    check_forces_model(st.comments, model_arg, path, "limb view")
    theirs = estimate_header_value(st.comments, "kinematics: ")
    if kinematics and theirs:
        try:
            same = (Path(theirs).resolve() == Path(kinematics).resolve()
                    or Path(theirs).name == Path(kinematics).name)
        except OSError:
            same = True
        if not same:
            print(f"limb view: warning: {st.where} was estimated from {theirs} (its header), "
                  f"not {kinematics}: the colours are another trial's, on this one's time",
                  file=sys.stderr)
    names = model.muscles.names
    cols = [f"{n}_force_N" for n in names]
    found = [k for k, c in enumerate(cols) if st.has(c)]
    if not found:
        raise DataFileError(
            f"--forces {st.where}: no muscle force columns (expected <muscle>_force_N, e.g. "
            f"{cols[0]}, {cols[1]}); the file has: {', '.join(st.labels[:8])}"
            f"{', ...' if len(st.labels) > 8 else ''}")
    F = np.zeros((st.n_rows, len(names)))
    for k in found:
        F[:, k] = st.column(cols[k])
    act = F / np.asarray(model.muscles.max_isometric_force)[None, :]
    if len(found) < len(names):
        print(f"limb view: {len(names) - len(found)} of {len(names)} muscles are not in "
              f"{st.where}; they are drawn at F/F_max = 0", file=sys.stderr)
    return _on_time(st, act, time, "--forces")


def _loads(path: str, time: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    from limb.io.loads import find_load_columns, loads_from_columns

    st = _read(path, "--loads", "give a .mot/.sto with <prefix>force_vx/vy/vz columns")
    fl = loads_from_columns(st)
    force = _on_time(st, fl.force, time, "--loads")
    has_point = bool(find_load_columns(st)[0].point_identifier)
    point = _on_time(st, fl.point, time, "--loads") if has_point else None
    return force, point


def run(args: argparse.Namespace) -> int:
    from limb.model import LimbModel
    from limb.viz import limb_scene

    model = LimbModel(args.model)
    time: np.ndarray | None = None
    if args.kinematics:
        from limb.conventions import COORDINATES
        from limb.io.coordinates import check_angle_units, coordinates_from_storage

        fix = "give an OpenSim .mot/.sto of joint angles (e.g. from 'limb ik')"
        st = _read(args.kinematics, "--kinematics", fix)
        if args.unit_check:
            check_angle_units(st)
        try:
            leg = coordinates_from_storage(st, missing="error")
        except DataFileError as exc:
            raise DataFileError(f"--kinematics: {exc}; {fix}") from None
        Q = leg[:, [COORDINATES.index(c) for c in model.coordinates]]
        time = np.asarray(st.time, dtype=float)
        fps = _fps(time, st.where)
        what = f"{st.where} ({Q.shape[0]} rows)"
    elif args.knee is not None:
        Q = model.neutral()[None, :].copy()
        Q[0, model.knee_index] = math.radians(args.knee)
        model.check(Q[0])
        fps, what = SWEEP_FPS, f"the default pose at knee flexion {args.knee:g} deg"
    else:
        Q = limb_scene.knee_sweep(model, SWEEP_S, SWEEP_FPS)
        fps, what = SWEEP_FPS, f"a {SWEEP_S:g} s knee sweep 0 -> 90 -> 0 deg"
    act = (_activations(args.forces, model, time, args.model, args.kinematics)
           if args.forces else None)
    force, point = _loads(args.loads, time) if args.loads else (None, None)
    opts: dict[str, Any] = dict(fps=fps, max_frames=args.max_frames,
                                force_scale=args.force_scale, color_max=args.color_max)

    if args.live:
        frames = limb_scene.limb_frames(model, Q, act, force, point, **opts)
        shown = limb_scene.show_live(model, frames, connect_timeout_s=args.timeout)
        if not shown:
            print(f"limb view: no browser connected within {args.timeout:g} s; nothing shown "
                  "(write a static page with --html instead)", file=sys.stderr)
            return 1
        print(f"limb view: played {len(frames.rows)} frames of {what}")
        return 0

    html = limb_scene.write_limb_html(args.html, model, Q, act, force, point, **opts)
    size = html.stat().st_size
    print(f"limb view: wrote {html} ({size / 1e6:.1f} MB, {what}); open it in a browser")
    if args.png:
        _screenshot(args.png, model, Q, act, force, point, opts)
    return 0


def still_frame(knee: np.ndarray, act: np.ndarray | None) -> int:
    """The PNG's frame: maximal knee flexion, among the frames with an estimate when there
    are some (a flagged sample's NaN forces were pictured as relaxed muscles)."""
    k = np.asarray(knee, dtype=float)
    if act is not None and np.isfinite(act).all(axis=1).any():
        k = np.where(np.isfinite(act).all(axis=1), k, -np.inf)
    return int(np.argmax(k))


def _screenshot(png: str, model: Any, Q: np.ndarray, act: np.ndarray | None,
                force: np.ndarray | None, point: np.ndarray | None,
                opts: dict[str, Any]) -> None:
    from limb.viz import browser, limb_scene

    if browser.find_chromium() is None:
        why = browser.NO_CHROMIUM_MESSAGE.format(names=", ".join(browser.CHROMIUM_NAMES))
        print(f"limb view: no PNG written ({why}); the HTML page above has the scene",
              file=sys.stderr)
        return
    k = still_frame(Q[:, model.knee_index], act)

    def row(x: np.ndarray | None) -> np.ndarray | None:
        return None if x is None else x[k:k + 1]

    still = dict(opts, max_frames=1)
    with tempfile.TemporaryDirectory(prefix="limb-view-") as tmp:
        page = limb_scene.write_limb_html(Path(tmp) / "still.html", model, Q[k:k + 1], row(act),
                                          row(force), row(point), show_controls=False, **still)
        out = browser.screenshot_html(page, png, width=1024, height=768)
    print(f"limb view: wrote {out} (frame {k}, knee flexion "
          f"{math.degrees(Q[k, model.knee_index]):.0f} deg)")
