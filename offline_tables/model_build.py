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

from limb.conventions import MAX_MODEL_OFFSET
from limb.errors import ModelFileError
from limb.fourbar import FourBar, SplineKnee
from limb.io.atomic import atomic_write
from limb.markers import MARKER_SET_FILE, MarkerSet, marker_set_from_osim
from limb.model import DEFAULT_MODEL_FILE, MODEL_FORMAT, MODEL_FORMAT_VERSION
from limb.muscleset import LIMB_BODY_SET, MuscleSet, from_osim
from limb.osim import OsimModel, load_osim
from limb.urdfgen import DEFAULT_RANGES, limb_urdf
from offline_tables.knee_fit import KneeFit, fit_fourbar


def knee_reference(osim: OsimModel, theta: np.ndarray, derivative: bool = False) -> np.ndarray:
    """Tibia origin in the femur frame [m] from the knee ``CustomJoint`` at flexion ``theta``
    [rad] (``knee_angle_r = -theta``), shape (n, 2); with ``derivative``, its derivative with
    respect to flexion [m/rad]."""
    knee = osim.joint_of_body("tibia_r")
    ax = {a.name: a for a in knee.axes}
    if "translation1" not in ax or "translation2" not in ax:
        raise ModelFileError(f"joint {knee.name}: the knee needs translation1 and "
                             f"translation2 axes, it has {', '.join(ax) or 'none'}")
    t1, t2 = ax["translation1"], ax["translation2"]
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
        "licence": "Geometry and parameters from OpenSim gait2392 (CC BY 3.0): Delp et al. "
                   "1990, Anderson & Pandy 1999, Thelen 2003.",
    }
    atomic_write(out / DEFAULT_MODEL_FILE, json.dumps(desc, indent=1) + "\n")
    return desc
