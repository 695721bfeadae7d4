"""Build a limb model folder from an OpenSim model (offline).

``build_model(osim, out)`` writes into ``out``:

- ``limb_right.urdf`` (fixed pelvis) and ``limb_right_floating.urdf`` (OpenSim's six pelvis
  coordinates), from :mod:`limb.urdfgen`;
- ``muscles.json``, the muscle-set file (:mod:`limb.muscleset`);
- ``limb_right.json``, the model description: coordinate ranges, the four-bar, the knee-fit
  report, source file and hashes.

The four-bar is fitted to the model's knee ``CustomJoint`` translation functions over
0-120 deg of flexion (:func:`offline_tables.knee_fit.fit_fourbar`), unless one is given.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from limb.conventions import FROM_OPENSIM, MAX_MODEL_OFFSET
from limb.errors import InputError, ModelFileError
from limb.fourbar import FourBar, SplineKnee
from limb.io.atomic import atomic_write
from limb.markers import MARKER_SET_FILE, MarkerSet, marker_set_from_osim
from limb.model import DEFAULT_MODEL_FILE, MODEL_FORMAT, MODEL_FORMAT_VERSION
from limb.muscleset import LIMB_BODY_SET, TRUNK_MUSCLES, MuscleSet, from_osim
from limb.osim import OsimModel, load_osim
from limb.urdfgen import DEFAULT_RANGES, limb_urdf
from offline_tables.knee_fit import KneeFit, fit_fourbar


def _knot_domain(fn: object) -> tuple[float, float] | None:
    """The span of a spline's knots (through a multiplier), or ``None`` for a function defined
    everywhere (constant, linear, polynomial)."""
    x = getattr(fn, "x", None)
    if x is not None and len(x) >= 2:
        return float(x[0]), float(x[-1])
    inner = getattr(fn, "inner", None)
    return _knot_domain(inner) if inner is not None else None


def flexion_outside(theta: np.ndarray, lo_deg: float, hi_deg: float) -> tuple[float, float] | None:
    """``(min, max)`` of the flexions ``theta`` [rad] in degrees when they leave
    ``[lo_deg, hi_deg]`` (1e-6 deg of slack), else ``None`` (also for no flexion)."""
    deg = np.degrees(np.atleast_1d(np.asarray(theta, dtype=float)))
    if deg.size and (deg.min() < lo_deg - 1e-6 or deg.max() > hi_deg + 1e-6):
        return float(deg.min()), float(deg.max())
    return None


def knee_reference(osim: OsimModel, theta: np.ndarray, derivative: bool = False) -> np.ndarray:
    """Tibia origin in the femur frame [m] from the knee ``CustomJoint`` at flexion ``theta``
    [rad] (``knee_angle_r = -theta``), shape (n, 2); with ``derivative``, its derivative with
    respect to flexion [m/rad]. Raises :class:`InputError` for a flexion beyond the knee
    functions' knots (extrapolated there: a four-bar fitted over 0-200 deg had an ACL of
    45.5 mm against 24.6 mm)."""
    knee = osim.joint_of_body("tibia_r")
    ax = {a.name: a for a in knee.axes}
    if "translation1" not in ax or "translation2" not in ax:
        raise ModelFileError(f"joint {knee.name}: the knee needs translation1 and "
                             f"translation2 axes, it has {', '.join(ax) or 'none'}"
                             + ("; a PinJoint knee is the CustomJoint of a knee_angle_r "
                                "rotation about z with constant translation1 and "
                                "translation2 (build it with --knee osim)"
                                if knee.kind == "PinJoint" else ""))
    t1, t2 = ax["translation1"], ax["translation2"]
    th = np.atleast_1d(np.asarray(theta, dtype=float))
    dom = [d for d in (_knot_domain(t1.function), _knot_domain(t2.function)) if d is not None]
    if dom and th.size:
        # the knots' span in knee_angle_r = -flexion: beyond it the splines are extrapolated
        lo = -math.degrees(min(d[1] for d in dom))
        hi = -math.degrees(max(d[0] for d in dom))
        out = flexion_outside(th, lo, hi)
        if out is not None:
            raise InputError(
                f"flexion {out[0]:g}..{out[1]:g} deg is outside the knee's functions in "
                f"{osim.path}: their knots span flexion {lo:g}..{hi:g} deg (knee_angle_r "
                "negative in flexion), beyond which they are extrapolated; fit within it "
                "(default 0:120:1)")
    if t1.axis != (1.0, 0.0, 0.0) or t2.axis != (0.0, 1.0, 0.0):
        raise ModelFileError(f"joint {knee.name}: translations must be along x (1, 0, 0) "
                             "and y (0, 1, 0), got "
                         f"{t1.axis}, {t2.axis}")
    if derivative:
        return -np.stack([np.asarray(t1.function.d1(-theta)),
                          np.asarray(t2.function.d1(-theta))], axis=1)
    return np.stack([np.asarray(t1.function.value(-theta)),
                     np.asarray(t2.function.value(-theta))], axis=1)


def fit_knee_to_osim(osim: OsimModel, lo_deg: float = 0.0, hi_deg: float = 120.0,
                     step_deg: float = 1.0) -> KneeFit:
    th = np.radians(np.arange(lo_deg, hi_deg + 0.5 * step_deg, step_deg))
    # Positions only: matching dp/dtheta too (fit_fourbar's dp_ref) brings the knee moment arms
    # closer to gait2392 (to ~1 mm RMS) but drives the links to near-vertical, 45 mm
    # solutions whose cruciate forces are ill-conditioned; the anatomical fit is the default.
    return fit_fourbar(th, knee_reference(osim, th))


FOURBAR_MAX_RMS_MM = 2.0
"""The largest RMS departure [mm] of a given four-bar's tibia path from the .osim's knee over
0-120 deg that ``limb build-model --fourbar`` accepts (the shipped gait2392 fit: 0.95 mm; a fit over
0-200 deg, beyond the knee's functions: 3.3 mm, its ACL 45.5 mm against 24.6 mm, the squat's
knee contact 30 % lower)."""


def check_fourbar_fits(osim: OsimModel, fourbar: FourBar) -> None:
    """Refuse a four-bar whose tibia path departs from ``osim``'s knee translations over
    0-120 deg by more than :data:`FOURBAR_MAX_RMS_MM` RMS (or cannot close there): a four-bar
    fitted to another knee or range, whose cruciates are not this knee's. (Not inside
    :func:`build_model`: a subject's functionally calibrated four-bar,
    :func:`offline_tables.calibration.calibrate`, departs from the scaled .osim's knee by
    design.)"""
    th = np.radians(np.arange(0.0, 120.5, 1.0))
    err = np.linalg.norm(fourbar.positions(th) - knee_reference(osim, th), axis=1) * 1e3
    rms = float(np.sqrt(np.mean(err ** 2))) if np.all(np.isfinite(err)) else math.inf
    if rms > FOURBAR_MAX_RMS_MM:
        raise InputError(
            f"the four-bar given: its tibia path departs from {osim.path}'s knee over 0-120 deg "
            f"by RMS {rms:.2f} mm (max {float(np.nanmax(err)):.2f} mm; limit RMS "
            f"{FOURBAR_MAX_RMS_MM:g} mm; a fit to the model's own knee: about 1 mm): a four-bar "
            "fitted to another knee or range, whose cruciates are not this knee's; fit it to "
            "this model (limb fit-knee --osim ...), or leave it out (fitted here)")


KNEE_KINEMATICS = ("fourbar", "osim")
"""``build_model``'s knee kinematics: the fitted four-bar's closed form, or the source model's
own knee functions (:class:`limb.fourbar.SplineKnee`, the four-bar kept for the cruciates)."""


def locked_joint(osim: OsimModel, child: str) -> dict[str, object]:
    """The record of a joint the limb welds (``mtp``: toes on the calcaneus) for the
    equilibrium row of the muscles that cross it (:meth:`limb.model.LimbModel.locked_rows`):
    its coordinate, parent and child bodies, origin [m] and unit rotation axis in the parent's
    frame at zero angle.

    Parameters
    ----------
    osim : the source model.
    child : the welded body, e.g. ``toes_r``.

    Returns
    -------
    dict : ``name``, ``coordinate``, ``parent``, ``child``, ``origin`` [m] and
        ``orientation`` [rad, body-fixed XYZ] of the child's frame in the parent's, ``axis``.

    Raises
    ------
    ModelFileError : the joint has no rotation axis with a coordinate.
    """
    import pinocchio as pin

    j = osim.joint_of_body(child)
    rot = [a for a in j.axes if a.name.startswith("rotation") and a.coordinates
           and any(v != 0 for v in a.axis)]
    if not rot:
        raise ModelFileError(f"joint {j.name}: no rotation axis with a coordinate to lock")
    o = j.parent.orientation
    R = pin.utils.rotate("x", o[0]) @ pin.utils.rotate("y", o[1]) @ pin.utils.rotate("z", o[2])
    axis = R @ np.asarray(rot[0].axis, dtype=float)
    return {"name": j.name, "coordinate": rot[0].coordinates[0], "parent": j.parent.body,
            "child": child, "origin": list(j.parent.translation),
            "orientation": list(o), "axis": list(axis / np.linalg.norm(axis))}



def check_osim_geometry(osim: OsimModel, muscles: MuscleSet) -> None:
    """Refuse a leg that limb cannot take, before anything is written: no right-leg muscle
    (:func:`limb.muscleset.from_osim` takes muscles named ``*_r`` whose whole path lies on the
    limb's bodies), or geometry in other units than metres (a path point, joint offset, mass
    centre or wrap surface of the limb's bodies farther than
    :data:`~limb.conventions.MAX_MODEL_OFFSET` from its body's origin, or an optimal fibre or
    tendon slack length above it: millimetres give lengths of hundreds of metres, with the
    moment arms' signs flipped, and no later check sees it).

    Raises
    ------
    ModelFileError : one line naming the element, its value, the bound and the fix.
    """
    src = osim.path
    if not muscles.muscles:
        named = sorted(osim.muscles)
        shown = ", ".join(named[:6]) + (", ..." if len(named) > 6 else "")
        raise ModelFileError(
            f"{src}: no muscle of the right leg: limb takes muscles named '*_r' whose whole "
            f"path lies on {', '.join(sorted(LIMB_BODY_SET))} (the model has {len(named)} "
            f"muscle{'s' if len(named) != 1 else ''}{': ' + shown if named else ''}); rename "
            "the right leg's muscles and bodies to gait2392's names")
    lim = MAX_MODEL_OFFSET
    fix = (f"limb takes metres (a leg's geometry lies within {lim:g} m of each body's "
           "origin): is the .osim in millimetres? Rescale it to metres")

    def far(what: str, xyz: tuple[float, float, float]) -> None:
        d = math.sqrt(sum(x * x for x in xyz))
        if not d <= lim:
            raise ModelFileError(f"{src}: {what} is {d:.4g} m from its body's origin; {fix}")

    for name, b in osim.bodies.items():
        if name in LIMB_BODY_SET:
            far(f"the mass centre of body {name!r}", b.mass_center)
            for w in b.wrap_objects:
                far(f"wrap surface {w.name!r} on {name!r}", w.translation)
    for j in osim.joints.values():
        if j.child.body in LIMB_BODY_SET:
            far(f"the frame of joint {j.name!r} in its parent {j.parent.body!r}",
                j.parent.translation)
            far(f"the frame of joint {j.name!r} in its child {j.child.body!r}", j.child.translation)
    for m in muscles.muscles:
        for pt in m.points:
            far(f"path point {pt.name!r} of muscle {m.name!r} (on {pt.body!r})", pt.location)
        for what, v in (("optimal fibre length", m.optimal_fiber_length),
                        ("tendon slack length", m.tendon_slack_length)):
            if not 0.0 <= v <= lim:
                raise ModelFileError(f"{src}: muscle {m.name!r}'s {what} is {v:.4g} m, outside "
                                     f"[0, {lim:g}] m; {fix}")


_LIMB_JOINTS: dict[str, tuple[str, ...]] = {
    "femur_r": ("hip_flexion_r", "hip_adduction_r", "hip_rotation_r"),
    "tibia_r": ("knee_angle_r",),
    "talus_r": ("ankle_angle_r",),
    "calcn_r": ("subtalar_angle_r",),
    "toes_r": ("mtp_angle_r",),
}
"""The limb's joints by child body, and the coordinates of their ``rotation1``, ``rotation2``,
... axes in gait2392's order (limb reads each axis's vector, by position)."""


def _span(osim: OsimModel, coords: tuple[str, ...]) -> np.ndarray:
    """Points across the range of an axis's coordinate (0 for a constant axis)."""
    if not coords or coords[0] not in osim.coordinates:
        return np.zeros(1)
    lo, hi = osim.coordinates[coords[0]].range
    return np.linspace(lo, hi, 25)


def check_osim_representable(osim: OsimModel, muscles: MuscleSet) -> list[str]:
    """Refuse what limb would read wrongly and return the departures it states.

    limb takes gait2392's leg: the hip's three rotations of ``hip_flexion_r``,
    ``hip_adduction_r``, ``hip_rotation_r`` in that order, the ankle, subtalar and mtp one
    rotation each, every one the identity function of its coordinate about the axis given,
    with no translation in the joints (the offsets sit in the joint frames); a planar knee
    (flexion about z, the tibia's x and y translations functions of it); muscles only (every
    ``*_r`` muscle on the limb's bodies, applying force); moving path points of one
    coordinate; independent coordinates. Refused: a missing coordinate, another rotation
    order, a function other than the identity, a translation, a knee rotation about another
    axis than z or a knee translation along z, a right-leg muscle with a point on another
    body (a patella, the torso), a disabled muscle, moving points of two coordinates, a
    coupler between the limb's coordinates.

    Returns
    -------
    list of str : the departures stated (a coordinate the model locks, which limb leaves
        free; a ``PathActuator`` limb leaves out; a wrap ellipsoid taken as a sphere, a wrap
        torus ignored, with the muscles that use them).

    Raises
    ------
    ModelFileError : one line naming what and why, with the fix.
    """
    src = osim.path
    need = [c for cs in _LIMB_JOINTS.values() for c in cs[:] if c != "mtp_angle_r"]
    lack = [c for c in need if c not in osim.coordinates]
    if lack:
        raise ModelFileError(
            f"{src}: no coordinate {', '.join(lack)}: limb takes gait2392's leg coordinates "
            f"({', '.join(need)}); rename the model's coordinates to these")
    for child, order in _LIMB_JOINTS.items():
        if child not in osim.bodies:
            continue
        j = osim.joint_of_body(child)
        if j.kind != "CustomJoint":
            continue
        knee = child == "tibia_r"
        for a in j.axes:
            x = _span(osim, a.coordinates)
            v = np.asarray(a.function.value(x), dtype=float) * np.ones_like(x)
            rot = a.name.startswith("rotation")
            k = int(a.name[-1]) - 1 if a.name[-1:].isdigit() else -1
            if rot and 0 <= k < len(order):
                if a.coordinates != (order[k],):
                    raise ModelFileError(
                        f"{src}: joint {j.name}'s {a.name} turns with "
                        f"{' '.join(a.coordinates) or 'no coordinate'}; limb takes its "
                        f"rotations in gait2392's order ({', '.join(order)}): reorder the "
                        "joint's TransformAxis elements (and their axes) to that order")
                if np.abs(v - x).max() > 1e-9:
                    raise ModelFileError(
                        f"{src}: joint {j.name}'s {a.name} is not the identity of "
                        f"{order[k]} ({type(a.function).__name__}: {v[-1]:.4g} at "
                        f"{x[-1]:.4g}); limb takes the rotation angle equal to its "
                        "coordinate: make the function LinearFunction 1 0")
                if knee and np.abs(np.asarray(a.axis) - (0.0, 0.0, 1.0)).max() > 1e-9:
                    raise ModelFileError(
                        f"{src}: the knee {j.name} flexes about {a.axis}; limb's knee is "
                        "planar (flexion about the femur frame's z): rotate the joint's "
                        "frames so that the flexion axis is z")
                continue
            if knee and a.name in ("translation1", "translation2"):
                continue
            if np.abs(v).max() > 1e-9:
                what = ("a knee rotation about another axis (screw home, valgus) or a "
                        "translation along z" if knee else "a translation")
                fix = ("limb's knee is planar: flexion about z with x and y translations"
                       if knee else "move a constant offset into the joint's parent frame "
                       "(the translation of its PhysicalOffsetFrame)")
                raise ModelFileError(
                    f"{src}: joint {j.name}'s {a.name} is not zero (up to "
                    f"{np.abs(v).max():.4g}): {what}, which limb does not model; {fix}")
    kept = {m.name for m in muscles.muscles}
    dropped = {n: sorted({p.body for p in m.points} - LIMB_BODY_SET)
               for n, m in osim.muscles.items()
               if n.endswith("_r") and n not in kept and n not in TRUNK_MUSCLES}
    if dropped:
        shown = "; ".join(f"{n} (on {', '.join(b)})" for n, b in sorted(dropped.items())[:6])
        raise ModelFileError(
            f"{src}: {len(dropped)} right-leg muscle{'s' if len(dropped) > 1 else ''} "
            f"{'have' if len(dropped) > 1 else 'has'} path points off the limb's bodies "
            f"({', '.join(sorted(LIMB_BODY_SET))}): {shown}; limb would drop them. Put "
            "their paths on these bodies (a patella's points on the tibia, as gait2392's "
            "quadriceps), or remove the muscles from the model")
    off = sorted(set(osim.disabled) & kept)
    if off:
        raise ModelFileError(
            f"{src}: muscle{'s' if len(off) > 1 else ''} {', '.join(off)} "
            f"{'have' if len(off) > 1 else 'has'} appliesForce false (OpenSim leaves "
            "them out); remove them from the model, or set appliesForce true")
    movers = sorted({c for m in muscles.muscles for p in m.points
                     for c in p.moving_coordinates if c})
    if len(movers) > 1:
        raise ModelFileError(
            f"{src}: moving path points depend on {len(movers)} coordinates "
            f"({', '.join(movers)}); limb's muscle paths take moving points of one coordinate "
            "(gait2392's knee): replace the others by fixed or conditional path points")
    limb_coords = {c for cs in _LIMB_JOINTS.values() for c in cs}
    for dep, ind in osim.couplers:
        if dep in limb_coords or limb_coords & set(ind):
            raise ModelFileError(
                f"{src}: a CoordinateCouplerConstraint makes {dep} a function of "
                f"{', '.join(ind)}; limb's coordinates are independent: remove the "
                "constraint (or set its isEnforced false)")
    notes = []
    for c in sorted(limb_coords - {"mtp_angle_r"}):
        co = osim.coordinates.get(c)
        if co is not None and co.locked:
            name, sign = FROM_OPENSIM[c]
            deg = sign * math.degrees(co.default) + 0.0
            notes.append(
                f"coordinate {c} is locked in the .osim (at {math.degrees(co.default):.4g} "
                f"deg): limb leaves it free; pass --lock {name}={deg:.4g} to limb estimate "
                "to lock it too (OpenSim's static optimisation leaves locked coordinates out)")
    mtp = osim.coordinates.get("mtp_angle_r")
    if mtp is not None and abs(mtp.default) > 1e-9:
        notes.append(f"the mtp is welded at 0 deg (the .osim's mtp_angle_r default is "
                     f"{math.degrees(mtp.default):.4g} deg)")
    for act in osim.path_actuators:
        notes.append(f"PathActuator {act!r} is left out: limb's actuators are the muscles")
    for w in muscles.wrap_objects:
        users = ", ".join(m.name for m in muscles.muscles
                          if any(pw.wrap_object == w.name for pw in m.wraps))
        if w.kind == "ellipsoid":
            notes.append(f"wrap ellipsoid {w.name!r} on {w.body} (radii "
                         f"{', '.join(f'{x:.4g}' for x in w.dimensions)} m) is taken as a "
                         f"sphere of their mean radius {float(np.mean(w.dimensions)):.4g} m, "
                         f"for {users}")
        elif w.kind == "torus":
            notes.append(f"wrap torus {w.name!r} on {w.body} is ignored: {users} follow their "
                         "path points")
    return notes


def build_model(osim_path: str | Path | OsimModel, out: str | Path, *,
                fourbar: FourBar | None = None, knee_fit: KneeFit | None = None,
                marker_set: MarkerSet | None = None, knee: str = "fourbar"
                ) -> dict[str, object]:
    """Write the model folder ``out`` from an ``.osim`` path or an :class:`OsimModel` (e.g. a
    scaled one, :mod:`offline_tables.calibration`). ``markers.json`` is written from
    ``marker_set`` if given, else from the model's ``<MarkerSet>`` (limb bodies only) if it has
    one.

    Parameters
    ----------
    osim_path : the OpenSim model (a path, or one already loaded).
    out : the folder (created if needed; its files are overwritten).
    fourbar : the knee's four-bar; ``None``: fitted to the model's knee translation functions
        over 0-120 deg (:func:`offline_tables.knee_fit.fit_fourbar`).
    knee_fit : the fit recorded with a given ``fourbar`` (ignored without one: the fit made
        here is recorded).
    marker_set : the markers to write (default: the model's).
    knee : ``"fourbar"`` (the tibia moves as the fitted four-bar's coupler) or ``"osim"``
        (:class:`limb.fourbar.SplineKnee`: the tibia follows the source model's knee
        translation functions, the four-bar kept for the cruciates; muscle lengths and moment
        arms then equal the OpenSim model's).

    Returns
    -------
    dict : the model description written to ``limb_right.json``.

    Raises
    ------
    ModelFileError : an ``.osim`` that cannot be read, or a knee without translations along
        x and y (when fitting the four-bar or taking its functions).
    InputError : another ``knee``.
    """
    if knee not in KNEE_KINEMATICS:
        from limb.errors import InputError

        raise InputError(f"knee kinematics {knee!r}; choose {', '.join(KNEE_KINEMATICS)}")
    osim = osim_path if isinstance(osim_path, OsimModel) else load_osim(osim_path)
    src = Path(osim.path)
    out = Path(out)
    ms = from_osim(osim)
    check_osim_geometry(osim, ms)  # (before anything is fitted or written)
    departures = check_osim_representable(osim, ms)
    if fourbar is None:
        knee_fit = fit_knee_to_osim(osim)
        fourbar = knee_fit.fourbar
    if knee == "osim":
        kj = osim.joint_of_body("tibia_r")
        ax = {a.name: a for a in kj.axes}
        knee_reference(osim, np.zeros(1))  # checks the translation axes
        fourbar = SplineKnee.from_functions(fourbar, ax["translation1"].function,
                                            ax["translation2"].function)
    out.mkdir(parents=True, exist_ok=True)
    urdf = limb_urdf(osim)
    urdf_f = limb_urdf(osim, floating=True)
    atomic_write(out / "limb_right.urdf", urdf)
    atomic_write(out / "limb_right_floating.urdf", urdf_f)
    ms.save(out / "muscles.json")
    if marker_set is None and osim.markers:
        marker_set = marker_set_from_osim(osim)
    if marker_set is not None:
        marker_set.save(out / MARKER_SET_FILE)
    desc: dict[str, object] = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "name": osim.name,
        "source": src.name,
        "source_sha256": hashlib.sha256(src.read_bytes()).hexdigest() if src.is_file() else "",
        "urdf": "limb_right.urdf",
        "urdf_floating": "limb_right_floating.urdf",
        "muscle_set": "muscles.json",
        "units": {"angle": "rad", "length": "m"},
        "coordinates": {k: list(v) for k, v in DEFAULT_RANGES.items()},
        "fourbar": fourbar.to_dict(),
        "knee_fit": None if knee_fit is None else {
            "range_deg": [math.degrees(knee_fit.theta[0]), math.degrees(knee_fit.theta[-1])],
            "rms_error_mm": knee_fit.rms_error * 1e3,
            "max_error_mm": knee_fit.max_error * 1e3,
            "acl_length_mm": fourbar.l_a * 1e3, "pcl_length_mm": fourbar.l_p * 1e3},
        "knee_kinematics": knee,
        "body_mass_kg": float(sum(b.mass for b in osim.bodies.values())),
        "locked_joints": [locked_joint(osim, "toes_r")] if "toes_r" in osim.bodies else [],
        "departures": departures,
        "licence": "Geometry and parameters from OpenSim gait2392 (CC BY 3.0): Delp et al. "
                   "1990, Anderson & Pandy 1999, Thelen 2003.",
    }
    atomic_write(out / DEFAULT_MODEL_FILE, json.dumps(desc, indent=1) + "\n")
    return desc
