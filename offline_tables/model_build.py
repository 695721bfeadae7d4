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

from limb.errors import ModelFileError
from limb.fourbar import FourBar, SplineKnee
from limb.io.atomic import atomic_write
from limb.markers import MARKER_SET_FILE, MarkerSet, marker_set_from_osim
from limb.model import DEFAULT_MODEL_FILE, MODEL_FORMAT, MODEL_FORMAT_VERSION
from limb.muscleset import from_osim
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
    out.mkdir(parents=True, exist_ok=True)
    if fourbar is None:
        knee_fit = fit_knee_to_osim(osim)
        fourbar = knee_fit.fourbar
    if knee == "osim":
        kj = osim.joint_of_body("tibia_r")
        ax = {a.name: a for a in kj.axes}
        knee_reference(osim, np.zeros(1))  # checks the translation axes
        fourbar = SplineKnee.from_functions(fourbar, ax["translation1"].function,
                                            ax["translation2"].function)
    urdf = limb_urdf(osim)
    urdf_f = limb_urdf(osim, floating=True)
    atomic_write(out / "limb_right.urdf", urdf)
    atomic_write(out / "limb_right_floating.urdf", urdf_f)
    ms = from_osim(osim)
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
