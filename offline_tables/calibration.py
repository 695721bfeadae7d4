"""Subject calibration from marker trials (offline): scaling, functional hip centre, four-bar.

The 2022 paper's offline calibration (its section 2.1): a static trial scales the generic
gait2392 limb; a hip-motion trial gives the functional hip-joint centre; a knee-motion trial
gives the four-bar. :func:`calibrate` runs the steps and writes a model folder that
``LimbModel("subject/")`` loads, with ``calibration_report.txt`` / ``.json``.

Scaling (as OpenSim's Scale tool, ``measurements`` method)
    For a measurement with marker pairs ``(a_j, b_j)``, the scale factor is
    ``s = mean_j( d_exp(a_j, b_j) / d_model(a_j, b_j) )``, where ``d_exp`` is the distance of the
    two markers averaged over the static trial's frames (in its time range) and ``d_model`` the
    distance of the generic model's markers with every coordinate at 0 (OpenSim's default
    pose). The measurement's bodies are scaled uniformly by ``s`` (``X Y Z``). The pairs are
    those of gait2392's Scale setup (``subject01_Setup_Scale.xml``, Gait2392 pipeline of
    opensim-models) restricted to the limb: pelvis ``R.ASIS-L.ASIS``; thigh ``R.ASIS-R.Knee.Lat``
    (femur); shank ``R.Knee.Lat-R.Ankle.Lat`` (tibia, talus); foot ``R.Heel-R.Toe.Tip`` (calcaneus,
    toes). OpenSim's setup also averages the left-leg pairs; the limb has no left leg.

    Applied to a body with factors ``s = (s_x, s_y, s_z)``: joint offsets in it (``p' = s * p``),
    the translation functions of the joints whose parent it is (``f' = s_a f``,
    :class:`limb.functions.Multiplier`: gait2392's knee splines scale with the femur), muscle path
    points (and ``MovingPathPoint`` functions), wrap-object placements and sizes, marker
    locations, the centre of mass. Masses: with a subject mass ``M``, every body's mass is
    multiplied by ``M / M_generic`` (OpenSim's ``preserve_mass_distribution``), else by the
    volume ratio ``s_x s_y s_z``; inertias by the mass ratio times ``s^2`` (uniform ``s``):
    ``I' = I (m'/m) s^2``.

Marker placement (as OpenSim's MarkerPlacer)
    IK of the scaled model (with the functional hip centre, if any) on the static trial's mean
    marker positions, gait2392's MarkerPlacer weights (bony landmarks 1000, clusters 1, subtalar
    held at 0); each marker is then moved, in its body frame, onto the measured position:
    ``p_i = R_b^T (y_i - o_b)``.

Functional hip-joint centre
    Pelvis pose per frame from the pelvis markers (Kabsch/Horn fit of their scaled model
    locations, before marker placement, so that the centre does not depend on the hip the
    static-pose IK starts from); thigh markers expressed in the pelvis frame ``u_ik`` all lie
    on spheres about the hip centre ``c``. Closed-form least squares (the algebraic sphere fit
    of Gamage & Lasenby 2002, one centre and one radius per marker)::

        |u_ik|^2 - mean_k |u_ik|^2 = 2 (u_ik - mean_k u_ik) . c     for every marker i, frame k

    The protocol follows Camomilla et al. 2006 (An optimized protocol for hip joint centre
    determination using the functional method, J Biomech 39:1096-1106), cited by the 2022 paper:
    star-arc thigh movements of sufficient amplitude. Here a trial whose thigh range is below
    30 deg, or whose motion is nearly planar (``s_min / s_max < 0.2`` of the centred marker
    displacements, e.g. walking: the centre is then free along the flexion axis), is reported
    and rejected.
    The residuals are ``|u_ik - c| - r_i``. The hip joint's offset in the pelvis becomes ``c``.

Four-bar from a knee trial
    Femur and tibia poses per frame from their markers (Kabsch on the placed model markers);
    tibia-in-femur ``T = T_f^-1 T_t`` gives the flexion ``theta = -atan2(R_10, R_00)`` and the
    tibia origin ``p`` (x, y) in the femur frame. The samples are binned by flexion (2 deg, the
    median per bin, bins with at least 3 frames) and fitted by
    :func:`offline_tables.knee_fit.fit_fourbar`. A fit with an RMS residual above 5 mm or over
    less than 30 deg of flexion is rejected (the scaled generic four-bar is kept) and the report
    says so.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from limb import functions as fn
from limb.conventions import MASS_RATIO_MAX
from limb.errors import (
    CoordinateRangeError,
    InputError,
    ModelFileError,
    SolverError,
    UnknownNameError,
)
from limb.io.atomic import atomic_write
from limb.io.trc import MarkerData
from limb.markers import (
    LIMB_BODIES,
    SCALE_MISSING_FIX,
    MarkerSet,
    Measurement,
    check_marker_names,
    check_marker_scale,
)
from limb.model import LimbModel, default_model_dir
from limb.osim import Body, Joint, Muscle, OsimModel, TransformAxis
from offline_tables.knee_fit import KneeFit, fit_fourbar
from online.ik import IKFlags, IKOptions, MarkerIK, check_upright, kabsch

FloatArray = NDArray[np.float64]
Scale3 = tuple[float, float, float]

__all__ = [
    "GAIT2392_MEASUREMENTS", "GAIT2392_PLACEMENT_WEIGHTS", "HOLD_WEIGHT", "CalibrationReport",
    "HipCentreFit", "KneeTrialFit", "Measurement",
    "calibrate", "default_generic_osim", "fit_knee_trial", "functional_hip_centre",
    "measurement_scale_factors", "measurements_for", "place_markers", "scale_osim",
    "sphere_fit",
]


GAIT2392_MEASUREMENTS: tuple[Measurement, ...] = (
    Measurement("pelvis", (("R.ASIS", "L.ASIS"),), ("pelvis",)),
    Measurement("thigh", (("R.ASIS", "R.Knee.Lat"),), ("femur_r",)),
    Measurement("shank", (("R.Knee.Lat", "R.Ankle.Lat"),), ("tibia_r", "talus_r")),
    Measurement("foot", (("R.Heel", "R.Toe.Tip"),), ("calcn_r", "toes_r")),
)
"""gait2392's Scale-setup marker pairs on the limb (right leg and pelvis)."""

GAIT2392_PLACEMENT_WEIGHTS: dict[str, float] = {
    "R.ASIS": 1000.0, "L.ASIS": 1000.0, "V.Sacral": 1000.0, "R.Knee.Lat": 1000.0,
    "R.Knee.Med": 1000.0, "R.Ankle.Lat": 1000.0, "R.Ankle.Med": 1000.0, "R.Heel": 1000.0,
    "R.Toe.Tip": 1000.0, "R.Thigh.Upper": 1.0, "R.Thigh.Front": 1.0, "R.Thigh.Rear": 1.0,
    "R.Shank.Upper": 1.0, "R.Shank.Front": 1.0, "R.Shank.Rear": 1.0, "R.Midfoot.Sup": 1.0,
    "R.Midfoot.Lat": 1.0, "R.Toe.Lat": 1.0, "R.Toe.Med": 1.0}
"""Static-pose IK weights of gait2392's MarkerPlacer (``subject01_Setup_Scale.xml``): bony
landmarks 1000, cluster markers 1; the subtalar angle is held at 0 (weight 1000)."""


def default_generic_osim() -> Path:
    """The generic gait2392 model the default limb was built from (``urdf/source``)."""
    p = default_model_dir() / "source" / "gait2392_thelen2003muscle.osim"
    if not p.is_file():
        raise ModelFileError(f"{p}: the generic gait2392 model is not installed with the package; "
                             "give --model path/to/gait2392.osim")
    return p


# ----------------------------------------------------------------------------- scaling
def _model_marker_positions(model: LimbModel, ms: MarkerSet, q: FloatArray | None = None
                            ) -> dict[str, FloatArray]:
    cfg = model.configuration(model.neutral() if q is None else q)
    out = {}
    for m in ms.markers:
        M = cfg.body_placement(m.body)
        out[m.name] = M.act(np.asarray(m.location, dtype=float))
    return out


def _time_mask(data: MarkerData, time_range: tuple[float, float] | None) -> NDArray[np.bool_]:
    if time_range is None:
        return np.ones(data.time.shape, bool)
    sel = (data.time >= time_range[0] - 1e-9) & (data.time <= time_range[1] + 1e-9)
    if not sel.any():
        raise InputError(f"time_range {time_range} s selects no frame of {data.where} "
                         f"(time {data.time[0]:.6g} to {data.time[-1]:.6g} s)")
    return sel


@dataclass(frozen=True)
class MeasurementResult:
    """One measurement: per pair the measured and model distances [m], the factor."""

    name: str
    pairs: tuple[tuple[str, str], ...]
    measured: tuple[float, ...]
    model: tuple[float, ...]
    factor: float
    bodies: tuple[str, ...]


def measurements_for(marker_set: MarkerSet,
                     measurements: Sequence[Measurement] = GAIT2392_MEASUREMENTS, *,
                     given: Sequence[str] = (), bodies: Sequence[str] | None = None
                     ) -> tuple[tuple[Measurement, ...], tuple[str, ...]]:
    """The measurements that ``marker_set`` can make, with notes on what was left out.

    Pair names are the generic ones (gait2392's ``R.ASIS``) or the set's own: each is looked
    up among the set's names and its markers' ``landmark`` names (``RASI`` standing for
    ``R.ASIS`` makes ``R.ASIS-L.ASIS`` the pair ``RASI-LASI``). Pairs whose markers the set
    lacks are left out (noted: OpenSim's setups also name the left leg), bodies outside
    ``bodies`` (the limb's) are left out, and measurements whose bodies are all ``given``
    (manual factors) are not needed. A needed measurement with no pair left raises
    :class:`InputError` naming the missing markers and the fixes."""
    names = marker_set.landmark_names()
    out: list[Measurement] = []
    notes: list[str] = []
    for m in measurements:
        mb = tuple(b for b in m.bodies if bodies is None or b in bodies)
        if not mb:
            notes.append(f"measurement {m.name!r} left out: it scales no body of the limb "
                         f"({', '.join(m.bodies)})")
            continue
        if all(b in given for b in mb):
            notes.append(f"measurement {m.name!r} not made: its bodies ({', '.join(mb)}) have "
                         "manual factors")
            continue
        pairs, lacking = [], []
        for a, b in m.pairs:
            if a in names and b in names:
                pairs.append((names[a], names[b]))
            else:
                lacking += [x for x in (a, b) if x not in names]
        if not pairs:
            want = " and ".join(f"{a}-{b}" for a, b in m.pairs)
            raise InputError(
                f"measurement {m.name!r} ({want} -> {', '.join(mb)}) cannot be made: marker set "
                f"{marker_set.name!r} has no marker named or standing for (landmark) "
                f"{', '.join(dict.fromkeys(lacking))}; give --measurement "
                f"{m.name}=A-B:{','.join(mb)} with two of its markers, or --manual-scale "
                f"BODY=FACTOR for {', '.join(mb)}")
        if lacking:
            notes.append(f"measurement {m.name!r}: pairs with {', '.join(dict.fromkeys(lacking))} "
                         "left out (not in the marker set)")
        out.append(Measurement(m.name, tuple(pairs), mb))
    return tuple(out), tuple(notes)


def measurement_scale_factors(model: LimbModel, marker_set: MarkerSet, static: MarkerData,
                              measurements: Sequence[Measurement] = GAIT2392_MEASUREMENTS,
                              time_range: tuple[float, float] | None = None
                              ) -> tuple[MeasurementResult, ...]:
    """Scale factors ``s = mean_j(d_exp / d_model)`` per measurement (see the module doc)."""
    needed = sorted({n for m in measurements for p in m.pairs for n in p})
    check_marker_names(needed, static.names, static.where, SCALE_MISSING_FIX)
    check_marker_names(needed, marker_set.names, f"marker set {marker_set.name!r}")
    sel = _time_mask(static, time_range)
    X = _model_marker_positions(model, marker_set.select(needed))
    out = []
    for m in measurements:
        meas, mod = [], []
        for a, b in m.pairs:
            d = np.linalg.norm(static.marker(a)[sel] - static.marker(b)[sel], axis=1)
            d = d[np.isfinite(d)]
            if d.size == 0:
                raise InputError(f"{static.where}: markers {a} and {b} are never both present in "
                                 f"the time range; measurement {m.name!r} cannot be made")
            meas.append(float(np.mean(d)))
            mod.append(float(np.linalg.norm(X[a] - X[b])))
        s = float(np.mean(np.array(meas) / np.array(mod)))
        out.append(MeasurementResult(m.name, m.pairs, tuple(meas), tuple(mod), s, m.bodies))
    return tuple(out)


def _s(factors: Mapping[str, Scale3], body: str) -> FloatArray:
    return np.asarray(factors.get(body, (1.0, 1.0, 1.0)), dtype=float)


def _t3(a: FloatArray) -> Scale3:
    return (float(a[0]), float(a[1]), float(a[2]))


def _scale_fn(f: fn.Function, k: float) -> fn.Function:
    if k == 1.0:
        return f
    if isinstance(f, fn.Constant):
        return fn.Constant(f.c * k)
    return fn.Multiplier(k, f)


def scale_osim(osim: OsimModel, factors: Mapping[str, Scale3], mass: float | None = None,
               name_suffix: str = "_scaled") -> OsimModel:
    """A copy of ``osim`` with bodies scaled by ``factors`` (body -> (s_x, s_y, s_z)) and masses
    set for the subject ``mass`` [kg] (see the module doc for the rules)."""
    for bn, sv in factors.items():
        if bn not in osim.bodies:
            raise InputError(f"cannot scale unknown body {bn!r}; the model's bodies are: "
                             f"{', '.join(osim.bodies)}")
        if len(sv) != 3 or not all(v > 0 and math.isfinite(v) for v in sv):
            raise InputError(f"scale factors of {bn!r} must be 3 positive numbers, got {sv!r}")
    total = sum(b.mass for b in osim.bodies.values())
    if mass is not None and not (mass > 0 and math.isfinite(mass)):
        raise InputError(f"subject mass = {mass!r} kg must be > 0")
    bodies: dict[str, Body] = {}
    for name, body in osim.bodies.items():
        sb = _s(factors, name)
        ratio = (mass / total) if mass is not None else float(np.prod(sb))
        sm = float(np.mean(sb))
        wraps = tuple(dataclasses.replace(
            w, translation=_t3(np.asarray(w.translation) * sb), radius=w.radius * sm,
            length=w.length * sm, dimensions=_t3(np.asarray(w.dimensions) * sb))
            for w in body.wrap_objects)
        bodies[name] = Body(name, body.mass * ratio, _t3(np.asarray(body.mass_center) * sb),
                            tuple(v * ratio * sm * sm for v in body.inertia),  # type: ignore[arg-type]
                            wraps)
    joints: dict[str, Joint] = {}
    for jn, j in osim.joints.items():
        sp, sc = _s(factors, j.parent.body), _s(factors, j.child.body)
        axes = []
        for ax in j.axes:
            if ax.name.startswith("translation"):
                k = float(np.abs(np.asarray(ax.axis)) @ sp)
                axes.append(TransformAxis(ax.name, ax.coordinates, ax.axis,
                                          _scale_fn(ax.function, k)))
            else:
                axes.append(ax)
        joints[jn] = dataclasses.replace(
            j, parent=dataclasses.replace(j.parent, translation=_t3(np.asarray(
                j.parent.translation) * sp)),
            child=dataclasses.replace(j.child, translation=_t3(np.asarray(j.child.translation)
                                                               * sc)),
            axes=tuple(axes))
    muscles: dict[str, Muscle] = {}
    for mn, mu in osim.muscles.items():
        pts = []
        for p in mu.points:
            spt = _s(factors, p.body)
            moving = None
            if p.moving is not None:
                moving = (_scale_fn(p.moving[0], float(spt[0])),
                          _scale_fn(p.moving[1], float(spt[1])),
                          _scale_fn(p.moving[2], float(spt[2])))
            pts.append(dataclasses.replace(p, location=_t3(np.asarray(p.location) * spt),
                                           moving=moving))
        muscles[mn] = dataclasses.replace(mu, points=tuple(pts))
    markers = {n: dataclasses.replace(m, location=_t3(np.asarray(m.location) * _s(factors, m.body)))
               for n, m in osim.markers.items()}
    return OsimModel(osim.name + name_suffix, osim.path, osim.gravity, bodies, joints,
                     dict(osim.coordinates), muscles, markers, osim.disabled,
                     osim.path_actuators, osim.couplers)


# ----------------------------------------------------------------------------- placement
HOLD_WEIGHT = 1e8
"""Weight [1/rad^2 or 1/m^2] of a held coordinate in the static-pose IK (markers weigh 1 to
1000 per m^2): a held coordinate moves by well under 0.01 deg."""

PLACEMENT_STARTS: tuple[tuple[float, float], ...] = ((0.0, 0.0), (30.0, 30.0), (-10.0, 60.0))
"""Extra (hip flexion, knee flexion) starts [deg] of the static-pose IK besides the cold start
(pelvis from its markers, the leg at 0): rough marker locations can leave more than one
minimum (a knee bent forward or back)."""


@dataclass(frozen=True)
class PlacementResult:
    """Static-pose IK and marker placement: the pose ``q`` [rad, m] (floating base), marker
    errors before placement [m] per marker, how far each marker moved [m]; ``minima`` the
    distinct minima the starts reached, as ``(cost, q)`` sorted by cost (the first is ``q``),
    ``holds`` the held coordinates [rad, m]."""

    q: FloatArray
    coordinates: tuple[str, ...]
    errors: dict[str, float]
    moved: dict[str, float]
    minima: tuple[tuple[float, FloatArray], ...] = ()
    holds: dict[str, float] = field(default_factory=dict)


def place_markers(model: LimbModel, marker_set: MarkerSet, static: MarkerData,
                  time_range: tuple[float, float] | None = None,
                  weights: Mapping[str, float] | None = None,
                  coordinate_tasks: Mapping[str, tuple[float, float]] | None = None,
                  holds: Mapping[str, float] | None = None
                  ) -> tuple[MarkerSet, PlacementResult]:
    """Move the markers onto the static trial (OpenSim's MarkerPlacer): IK of the mean static
    pose, then ``p_i = R_b^T (y_i - o_b)`` for every marker present in the trial.

    Robust to rough starting locations (a template's): the IK has no marker-error limit (a
    rough marker may be far off; only a failed convergence stops it), it starts from the cold
    start and from :data:`PLACEMENT_STARTS` and keeps the least weighted cost, and ``holds``
    (coordinate -> value [rad, m]) fix coordinates (weight :data:`HOLD_WEIGHT`) where the
    markers leave them free or ambiguous (e.g. ``knee_flexion`` when only pelvis and foot
    markers are bony)."""
    if not model.floating_base:
        raise InputError("place_markers needs a floating-base LimbModel (the static trial is in "
                         "the lab frame)")
    present = [n for n in marker_set.names if n in static.names]
    ms = marker_set.select(present)
    sel = _time_mask(static, time_range)
    Y = np.nanmean(static.select(present).positions[sel], axis=0)
    if weights is not None:
        weights = {n: weights.get(n, 1.0) for n in present}
    tasks = dict(coordinate_tasks or {})
    for name, v in (holds or {}).items():
        if name not in model.coordinates:
            raise UnknownNameError("coordinate", name, model.coordinates)
        lo, hi = model.ranges[model.coordinate_index(name)]
        if not (lo <= v <= hi):
            raise CoordinateRangeError(name, v, lo, hi)
        tasks[name] = (float(v), HOLD_WEIGHT)
    ik = MarkerIK(model, ms, weights=weights, coordinate_tasks=tasks,
                  options=IKOptions(max_marker_error=math.inf, cold_iterations=500))
    order = [present.index(n) for n in ik.marker_names]
    y = Y[order]
    w = ik.weights
    idx = {c: i for i, c in enumerate(model.coordinates)}

    def cost(q: FloatArray) -> float:
        e = y - ik.marker_positions(q)
        ok = np.all(np.isfinite(e), axis=1)
        c = float(np.sum(w[ok] * np.einsum("ij,ij->i", e[ok], e[ok])))
        return c + sum(wt * (q[idx[n]] - t) ** 2 for n, (t, wt) in tasks.items() if n in idx)

    ik.reset()
    first = ik.solve_frame(y)
    if first.flags & IKFlags.TOO_FEW_MARKERS:
        raise SolverError(f"{static.where}: the static pose IK failed: the markers present "
                          f"({', '.join(ik.marker_names)}) do not determine every coordinate; "
                          "hold the free ones (--hold NAME=VALUE)")
    found = [(cost(first.q), first)]
    for hip, knee in PLACEMENT_STARTS if "hip_flexion" in idx and "knee_flexion" in idx else ():
        q0 = first.q.copy()
        q0[idx["hip_flexion"]], q0[idx["knee_flexion"]] = math.radians(hip), math.radians(knee)
        for n, (t, wt) in tasks.items():
            if wt >= HOLD_WEIGHT and n in idx:
                q0[idx[n]] = t
        ik.reset()
        fr = ik.solve_frame(y, q0=np.clip(q0, model.ranges[:, 0], model.ranges[:, 1]))
        found.append((cost(fr.q), fr))
    found.sort(key=lambda cf: cf[0])
    c_best, fr = found[0]
    if fr.flags & IKFlags.NOT_CONVERGED:
        raise SolverError(f"{static.where}: the static pose IK did not converge (flags "
                          f"{fr.flags!r}, largest marker error {fr.max_error * 1e3:.1f} mm)")
    check_upright(fr.q[idx["pelvis_tilt"]], fr.q[idx["pelvis_list"]], static.where)
    minima: list[tuple[float, FloatArray]] = []
    for c, f in found:
        if not any(np.max(np.abs(f.q[6:] - m[1][6:])) < math.radians(1.0) for m in minima):
            minima.append((c, f.q.copy()))
    cfg = model.configuration(fr.q)
    new: dict[str, Scale3] = {}
    errors: dict[str, float] = {}
    moved: dict[str, float] = {}
    for k, n in enumerate(ik.marker_names):
        m = ms.marker(n)
        M = cfg.body_placement(m.body)
        yk = y[k]
        loc = M.rotation.T @ (yk - M.translation)
        errors[n] = float(np.linalg.norm(M.act(np.asarray(m.location)) - yk))
        moved[n] = float(np.linalg.norm(loc - np.asarray(m.location)))
        new[n] = _t3(loc)
    placed = marker_set.replace_locations(
        new, f"{len(new)} markers placed on the static trial {Path(static.where).name}")
    return placed, PlacementResult(fr.q, model.coordinates, errors, moved, tuple(minima),
                                   dict(holds or {}))


# ----------------------------------------------------------------------------- hip centre
def sphere_fit(points: Sequence[FloatArray]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Common centre ``c`` (3,) [m] of several point clouds each on its own sphere, closed-form
    least squares (Gamage & Lasenby 2002); returns ``(c, radii, residuals)`` with the residuals
    ``|u - c| - r_i`` of every point [m]."""
    A_rows, b_rows = [], []
    for u in points:
        u = u[np.all(np.isfinite(u), axis=1)]
        if u.shape[0] < 4:
            continue
        um = u.mean(axis=0)
        sq = np.einsum("ij,ij->i", u, u)
        A_rows.append(2.0 * (u - um))
        b_rows.append(sq - sq.mean())
    if not A_rows:
        raise InputError("sphere_fit needs at least one marker with 4 or more frames")
    A, b = np.vstack(A_rows), np.concatenate(b_rows)
    sv = np.linalg.svd(A, compute_uv=False)
    if sv.size < 3 or sv[-1] <= 1e-9 * sv[0]:
        raise SolverError("sphere_fit: the markers do not move enough (rank-deficient); the hip "
                          "trial needs flexion and abduction")
    c = np.linalg.lstsq(A, b, rcond=None)[0]
    radii, res = [], []
    for u in points:
        u = u[np.all(np.isfinite(u), axis=1)]
        d = np.linalg.norm(u - c, axis=1)
        r = float(d.mean()) if d.size else math.nan
        radii.append(r)
        res.append(d - r)
    return c, np.array(radii), np.concatenate(res) if res else np.zeros(0)


@dataclass(frozen=True)
class HipCentreFit:
    """Functional hip centre ``centre`` (3,) [m] in the pelvis frame; previous (scaled)
    ``model_centre``; residual RMS / max [m]; ``radii`` [m] per thigh marker; frames used;
    thigh range of motion [deg] (largest angle between thigh-marker directions seen from c)."""

    centre: FloatArray
    model_centre: FloatArray
    rms: float
    max: float
    radii: dict[str, float]
    frames: int
    range_deg: float
    conditioning: float
    """``s_min / s_max`` of the centred marker displacements: near 0 when the thigh moved in
    one plane only (walking), which leaves the centre undetermined along that plane's normal."""

    @property
    def accepted(self) -> bool:
        """Range of motion >= 30 deg and conditioning >= 0.2 (a star-arc / circumduction)."""
        return self.range_deg >= 30.0 and self.conditioning >= 0.2


def functional_hip_centre(marker_set: MarkerSet, trial: MarkerData,
                          model_centre: FloatArray,
                          pelvis_markers: Sequence[str] = ("R.ASIS", "L.ASIS", "V.Sacral"),
                          thigh_markers: Sequence[str] | None = None,
                          time_range: tuple[float, float] | None = None) -> HipCentreFit:
    """Sphere fit of the thigh markers in the pelvis frame (module doc)."""
    if thigh_markers is None:
        thigh_markers = [m.name for m in marker_set.markers
                         if m.body == "femur_r" and m.name in trial.names]
    check_marker_names(list(pelvis_markers) + list(thigh_markers), trial.names, trial.where,
                       SCALE_MISSING_FIX)
    if len(thigh_markers) < 1 or len(pelvis_markers) < 3:
        raise InputError("functional_hip_centre needs 3 pelvis markers and at least one thigh "
                         "marker")
    sel = _time_mask(trial, time_range)
    P_loc = np.array([marker_set.marker(n).location for n in pelvis_markers])
    P = trial.select(pelvis_markers).positions[sel]
    T = trial.select(thigh_markers).positions[sel]
    clouds: list[list[FloatArray]] = [[] for _ in thigh_markers]
    frames = 0
    for k in range(P.shape[0]):
        if not np.all(np.isfinite(P[k])):
            continue
        R, t = kabsch(P_loc, P[k])
        frames += 1
        for i in range(len(thigh_markers)):
            clouds[i].append(R.T @ (T[k, i] - t))
    pts = [np.array(c).reshape(-1, 3) for c in clouds]
    c, radii, res = sphere_fit(pts)
    cen = np.vstack([p - p.mean(axis=0) for p in pts if p.shape[0] >= 4])
    sv = np.linalg.svd(cen, compute_uv=False)
    cond = float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0
    dirs = [(p - c) / np.linalg.norm(p - c, axis=1, keepdims=True) for p in pts if p.size]
    rng = 0.0
    for d in dirs:
        cosmin = float(np.min(d @ d.mean(axis=0) / np.linalg.norm(d.mean(axis=0))))
        rng = max(rng, 2.0 * math.degrees(math.acos(max(-1.0, min(1.0, cosmin)))))
    return HipCentreFit(c, np.asarray(model_centre, float), float(np.sqrt(np.mean(res ** 2))),
                        float(np.max(np.abs(res))), dict(zip(thigh_markers, radii.tolist(),
                                                             strict=True)), frames, rng, cond)


# ----------------------------------------------------------------------------- knee
@dataclass(frozen=True)
class KneeTrialFit:
    """Four-bar from a knee trial: the binned samples ``theta`` [rad], ``p`` [m], the fit
    (or None if rejected, with ``reason``), out-of-plane motion RMS (z translation [m],
    non-flexion rotation [deg])."""

    theta: FloatArray
    p: FloatArray
    fit: KneeFit | None
    accepted: bool
    reason: str
    out_of_plane_mm: float
    out_of_plane_deg: float
    frames: int


def _cluster_pose(ms: MarkerSet, names: Sequence[str], Y: FloatArray
                  ) -> tuple[FloatArray, FloatArray] | None:
    ok = np.all(np.isfinite(Y), axis=1)
    if ok.sum() < 3:
        return None
    loc = np.array([ms.marker(n).location for n in names])[ok]
    return kabsch(loc, Y[ok])


def fit_knee_trial(marker_set: MarkerSet, trial: MarkerData, knee_offset: FloatArray,
                   time_range: tuple[float, float] | None = None, bin_deg: float = 2.0,
                   max_rms: float = 0.005, min_range_deg: float = 30.0) -> KneeTrialFit:
    """Tibia-in-femur motion from the femur and tibia markers, binned, fitted by
    :func:`offline_tables.knee_fit.fit_fourbar` (module doc). ``knee_offset`` (3,) [m]: the knee
    joint's origin in the femur frame (the four-bar's ``p`` is relative to it)."""
    fem = [m.name for m in marker_set.markers if m.body == "femur_r" and m.name in trial.names]
    tib = [m.name for m in marker_set.markers if m.body == "tibia_r" and m.name in trial.names]
    if len(fem) < 3 or len(tib) < 3:
        raise InputError(f"{trial.where}: the knee trial needs 3 femur and 3 tibia markers of the "
                         f"marker set; it has femur: {', '.join(fem) or 'none'}; tibia: "
                         f"{', '.join(tib) or 'none'}")
    sel = _time_mask(trial, time_range)
    F = trial.select(fem).positions[sel]
    Tb = trial.select(tib).positions[sel]
    th, pp, zz, oo = [], [], [], []
    for k in range(F.shape[0]):
        pf, pt = _cluster_pose(marker_set, fem, F[k]), _cluster_pose(marker_set, tib, Tb[k])
        if pf is None or pt is None:
            continue
        Rf, of = pf
        Rt, ot = pt
        R = Rf.T @ Rt
        p = Rf.T @ (ot - of) - knee_offset
        th.append(-math.atan2(R[1, 0], R[0, 0]))
        pp.append(p[:2])
        zz.append(p[2])
        oo.append(math.degrees(math.acos(max(-1.0, min(1.0, float(R[2, 2]))))))
    frames = len(th)
    if frames < 5:
        raise InputError(f"{trial.where}: only {frames} frames with 3 femur and 3 tibia markers")
    tha, ppa = np.array(th), np.array(pp)
    edges = np.arange(tha.min(), tha.max() + math.radians(bin_deg), math.radians(bin_deg))
    bt, bp = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = (tha >= a) & (tha < b)
        if m.sum() >= 3:
            bt.append(float(np.median(tha[m])))
            bp.append(np.median(ppa[m], axis=0))
    btheta, bpp = np.array(bt), np.array(bp).reshape(-1, 2)
    zrms = float(np.sqrt(np.mean((np.array(zz) - np.mean(zz)) ** 2))) * 1e3
    orms = float(np.sqrt(np.mean(np.array(oo) ** 2)))
    span = math.degrees(float(btheta.max() - btheta.min())) if btheta.size else 0.0
    if btheta.size < 5 or span < min_range_deg:
        return KneeTrialFit(btheta, bpp, None, False, f"flexion range {span:.0f} deg in "
                            f"{btheta.size} bins is below {min_range_deg:g} deg / 5 bins",
                            zrms, orms, frames)
    try:
        fit = fit_fourbar(btheta, bpp, theta0=float(btheta.min()))
    except (InputError, SolverError, ModelFileError) as exc:
        return KneeTrialFit(btheta, bpp, None, False, f"fit failed: {exc}", zrms, orms, frames)
    if fit.rms_error > max_rms:
        return KneeTrialFit(btheta, bpp, fit, False, f"RMS residual {fit.rms_error * 1e3:.1f} mm "
                            f"exceeds {max_rms * 1e3:g} mm", zrms, orms, frames)
    return KneeTrialFit(btheta, bpp, fit, True, "", zrms, orms, frames)


# ----------------------------------------------------------------------------- pipeline
@dataclass(frozen=True)
class CalibrationReport:
    """What :func:`calibrate` did: a dict per step (JSON-serialisable) and the text report."""

    steps: dict[str, object] = field(default_factory=dict)

    def text(self) -> str:
        lines: list[str] = ["limb subject calibration report", ""]
        sc = self.steps.get("scaling")
        if isinstance(sc, dict):
            lines.append(f"Scaling (static trial {sc['trial']}, {sc['frames']} frames):")
            for m in sc["measurements"]:
                pairs = "; ".join(f"{a}-{b}: measured {d1:.1f} mm, model {d2:.1f} mm"
                                  for (a, b), d1, d2 in zip(m["pairs"], m["measured_mm"],
                                                            m["model_mm"], strict=True))
                lines.append(f"  {m['name']:7s} factor {m['factor']:.4f} -> "
                             f"{', '.join(m['bodies'])} ({pairs})")
            mf = sc["mass_factor"]
            if sc.get("manual_factors"):
                lines.append("  manual factors (override): " + ", ".join(
                    f"{b} {f:.4f}" if isinstance(f, (int, float)) else
                    f"{b} ({' '.join(f'{v:.4f}' for v in f)})"
                    for b, f in sc["manual_factors"].items()))
            lines.append(f"  masses x {mf:.4f} ({sc['mass_rule']}); limb mass "
                         f"{sc['limb_mass_kg']:.2f} kg" if mf is not None else
                         f"  masses scaled by each body's volume ratio; limb mass "
                         f"{sc['limb_mass_kg']:.2f} kg")
        pl = self.steps.get("marker_placement")
        if isinstance(pl, dict):
            lines.append(f"Marker placement: static-pose marker errors RMS {pl['rms_mm']:.1f} mm, "
                         f"max {pl['max_mm']:.1f} mm ({pl['worst']}); markers moved up to "
                         f"{pl['moved_max_mm']:.1f} mm")
            pose = pl.get("static_pose", {})
            if pose:
                lines.append("  static pose: " + ", ".join(
                    f"{n} {math.degrees(pose[n]):.1f} deg" for n in
                    ("hip_flexion", "hip_adduction", "hip_rotation", "knee_flexion",
                     "ankle_dorsiflexion", "subtalar_inversion") if n in pose))
            if pl.get("holds"):
                lines.append("  held: " + ", ".join(
                    f"{n} = {math.degrees(v) if not n.endswith(('_tx', '_ty', '_tz')) else v:g}"
                    for n, v in pl["holds"].items()))
            mins = pl.get("minima", [])
            if len(mins) > 1:
                lines.append(f"  the IK starts reached {len(mins)} minima: " + "; ".join(
                    f"cost {m['cost']:.4g}: knee {m['knee_flexion']:.1f} deg, hip "
                    f"{m['hip_flexion']:.1f} deg" for m in mins) + " (the first is used)")
                if mins[1]["cost"] < 1.5 * mins[0]["cost"]:
                    lines.append("  warning: another pose fits almost as well; hold the knee "
                                 "(--hold knee_flexion=DEG) if the static knee angle is known")
        hp = self.steps.get("hip_centre")
        if isinstance(hp, dict):
            lines.append(f"Functional hip centre ({hp['trial']}, {hp['frames']} frames, thigh "
                         f"range {hp['range_deg']:.0f} deg, conditioning "
                         f"{hp['conditioning']:.2f}): residuals RMS {hp['rms_mm']:.1f} mm,"
                         f" max {hp['max_mm']:.1f} mm; centre {_mm(hp['centre_m'])} mm in the "
                         f"pelvis frame, {hp['moved_mm']:.1f} mm from the scaled model's "
                         f"{_mm(hp['model_centre_m'])} mm")
            lines.append("  applied" if hp["accepted"] else
                         "  rejected (needs >= 30 deg range and conditioning >= 0.2, i.e. a "
                         "star-arc or circumduction trial): the scaled model's centre is kept")
        kn = self.steps.get("knee")
        if isinstance(kn, dict):
            if kn["accepted"]:
                lines.append(f"Four-bar from {kn['trial']} ({kn['frames']} frames, "
                             f"{kn['bins']} bins, {kn['range_deg'][0]:.0f}-{kn['range_deg'][1]:.0f}"
                             f" deg): residuals RMS {kn['rms_mm']:.2f} mm, max {kn['max_mm']:.2f}"
                             f" mm; ACL {kn['acl_mm']:.1f} mm, PCL {kn['pcl_mm']:.1f} mm")
            else:
                lines.append(f"Four-bar from {kn['trial']}: rejected ({kn['reason']}); the "
                             "scaled generic four-bar is kept")
            lines.append(f"  out-of-plane tibia motion: {kn['out_of_plane_mm']:.1f} mm RMS "
                         f"(z), {kn['out_of_plane_deg']:.1f} deg RMS (ab/adduction + rotation)")
        kf = self.steps.get("knee_model")
        if isinstance(kf, dict):
            lines.append(f"Four-bar of the model folder: fit to the scaled knee splines RMS "
                         f"{kf['rms_error_mm']:.2f} mm, ACL {kf['acl_length_mm']:.1f} mm, PCL "
                         f"{kf['pcl_length_mm']:.1f} mm" if kf.get("rms_error_mm") is not None
                         else "Four-bar of the model folder: from the knee trial")
        notes = self.steps.get("notes", [])
        for n in notes if isinstance(notes, list) else []:
            lines.append(n[0].upper() + n[1:] if n.startswith("warning: ") else f"Note: {n}")
        return "\n".join(lines) + "\n"


def _mm(v: Sequence[float]) -> str:
    return "(" + ", ".join(f"{1e3 * float(x):.1f}" for x in v) + ")"


def calibrate(generic: OsimModel, marker_set: MarkerSet, static: MarkerData, out: str | Path, *,
              mass: float | None = None, hip_trial: MarkerData | None = None,
              knee_trial: MarkerData | None = None,
              measurements: Sequence[Measurement] = GAIT2392_MEASUREMENTS,
              static_time_range: tuple[float, float] | None = None,
              place: bool = True,
              manual_factors: Mapping[str, float | Scale3] | None = None,
              placement_weights: Mapping[str, float] | None = None,
              coordinate_tasks: Mapping[str, tuple[float, float]] | None = None,
              holds: Mapping[str, float] | None = None) -> CalibrationReport:
    """Scale ``generic`` to the subject of ``static``, place the markers, optionally fit the
    functional hip centre and the four-bar, and write the model folder ``out`` with
    ``calibration_report.txt`` and ``calibration_report.json``.

    ``measurements`` name generic (gait2392) or the set's own markers
    (:func:`measurements_for`: a marker set of another lab uses them through its markers'
    ``landmark`` names; measurements whose bodies all have manual factors are not made);
    ``manual_factors`` (body -> uniform factor or (s_x, s_y, s_z)) override the measured ones
    (OpenSim's ``manualScale`` after ``measurements``); ``placement_weights`` default to the
    marker set's own weights, else :data:`GAIT2392_PLACEMENT_WEIGHTS` (other markers 1);
    ``coordinate_tasks`` of the static-pose IK default to subtalar at 0 (weight 1000);
    ``holds`` (coordinate -> value [rad, m]) fix coordinates there (:func:`place_markers`).

    Parameters
    ----------
    generic : the generic OpenSim model (gait2392).
    marker_set : its markers.
    static : the static marker trial.
    out : the model folder to write.
    mass : the subject's mass [kg] (``None``: masses scale with the volume ratio).
    hip_trial : a hip-motion marker trial for the functional hip centre (optional).
    knee_trial : a knee-motion marker trial for the four-bar (optional; without it, or if
        its fit is rejected, the four-bar is fitted to the scaled knee splines).
    measurements : the scale measurements (marker pairs -> bodies).
    static_time_range : ``(t0, t1)`` [s] of ``static`` used (default: every frame).
    place : move the markers onto the static trial (marker placement).
    manual_factors : body -> uniform scale factor, or (s_x, s_y, s_z) [-].
    placement_weights : marker -> weight for the placement IK.
    coordinate_tasks : the static-pose IK's coordinate tasks (default: subtalar at 0).
    holds : coordinate -> value [rad, m] held during placement.

    Returns
    -------
    :class:`CalibrationReport` : each step's record (also written to ``out`` as text and
        JSON).

    Raises
    ------
    InputError : a manual factor for a body the model lacks; a static time range with no
        frame, or a measurement whose markers are never both present.
    DataFileError : ``static`` in another length unit than it declares; ``static`` or
        ``marker_set`` lacking a measurement's markers.
    """
    import tempfile

    from offline_tables.model_build import build_model

    out = Path(out)
    steps: dict[str, object] = {"notes": list(marker_set.notes)}
    check_marker_scale(marker_set, static)
    for b in (manual_factors or {}):
        if b not in generic.bodies:
            raise InputError(f"manual scale factor for unknown body {b!r}; the model's bodies "
                             f"are: {', '.join(generic.bodies)}")
    meas_spec, meas_notes = measurements_for(marker_set, measurements,
                                             given=list(manual_factors or {}),
                                             bodies=[b for b in LIMB_BODIES
                                                     if b in generic.bodies])
    steps["notes"] = list(marker_set.notes) + list(meas_notes)
    try:
        is_default = Path(generic.path).resolve() == default_generic_osim().resolve()
    except ModelFileError:
        is_default = False
    meas: tuple[MeasurementResult, ...] = ()
    if not meas_spec:
        pass
    elif is_default:  # the shipped limb is gait2392 itself: no rebuild needed
        meas = measurement_scale_factors(LimbModel(), marker_set, static, meas_spec,
                                         static_time_range)
    else:
        with tempfile.TemporaryDirectory(prefix="limb_cal_") as tmp:
            build_model(generic, tmp, marker_set=marker_set)
            meas = measurement_scale_factors(LimbModel(tmp), marker_set, static, meas_spec,
                                             static_time_range)
    factors: dict[str, Scale3] = {}
    for m in meas:
        for b in m.bodies:
            if b in generic.bodies:
                factors[b] = (m.factor, m.factor, m.factor)
    for b, f in (manual_factors or {}).items():
        fv = (float(f), float(f), float(f)) if isinstance(f, (int, float)) else \
            (float(f[0]), float(f[1]), float(f[2]))
        factors[b] = fv
    unscaled = [b for b in ("pelvis", "femur_r", "tibia_r", "talus_r", "calcn_r", "toes_r")
                if b in generic.bodies and b not in factors]
    if unscaled:
        steps["notes"].append(  # type: ignore[attr-defined]
            f"bodies left at the generic size (no measurement or manual factor): "
            f"{', '.join(unscaled)}")
    total = sum(b.mass for b in generic.bodies.values())
    scaled = scale_osim(generic, factors, mass)
    volume_mass = sum(b.mass for b in scale_osim(generic, factors, None).bodies.values())
    if mass is not None and not (1.0 / MASS_RATIO_MAX <= mass / volume_mass <= MASS_RATIO_MAX):
        steps["notes"].append(  # type: ignore[attr-defined]
            f"warning: the subject mass {mass:g} kg is {mass / volume_mass:.2f} times the "
            f"{volume_mass:.1f} kg the scaled segments give (the generic model's masses times "
            "each body's volume ratio): a mass in lb (1 kg = 2.205 lb) or of another "
            "subject? give the subject's mass in kg")
    limb_mass = sum(scaled.bodies[b].mass for b in ("pelvis", "femur_r", "tibia_r", "talus_r",
                                                     "calcn_r", "toes_r") if b in scaled.bodies)
    steps["scaling"] = {
        "trial": Path(static.where).name,
        "frames": int(_time_mask(static, static_time_range).sum()),
        "measurements": [{"name": m.name, "pairs": [list(p) for p in m.pairs],
                          "measured_mm": [1e3 * d for d in m.measured],
                          "model_mm": [1e3 * d for d in m.model], "factor": m.factor,
                          "bodies": list(m.bodies)} for m in meas],
        "factors": {b: list(s) for b, s in factors.items()},
        "manual_factors": {b: (f if isinstance(f, (int, float)) else list(f))
                           for b, f in (manual_factors or {}).items()},
        "mass_factor": (mass / total) if mass is not None else None,
        "mass_rule": (f"subject mass {mass:g} kg / generic {total:.2f} kg" if mass is not None
                      else "volume ratio per body"),
        "limb_mass_kg": limb_mass,
        "volume_mass_kg": volume_mass,
    }
    ms = marker_set.scaled(factors, "scaled with the segments")
    if hip_trial is not None:
        # pelvis frame: the scaled model's pelvis markers fitted (Kabsch) to the measured ones,
        # so that the centre does not depend on the hip the static-pose IK starts from
        hip = scaled.joint_of_body("femur_r")
        fit = functional_hip_centre(ms, hip_trial, np.asarray(hip.parent.translation))
        steps["hip_centre"] = {
            "trial": Path(hip_trial.where).name, "frames": fit.frames,
            "range_deg": fit.range_deg, "conditioning": fit.conditioning,
            "accepted": fit.accepted, "rms_mm": fit.rms * 1e3, "max_mm": fit.max * 1e3,
            "centre_m": fit.centre.tolist(), "model_centre_m": fit.model_centre.tolist(),
            "moved_mm": float(np.linalg.norm(fit.centre - fit.model_centre)) * 1e3,
            "radii_mm": {k: 1e3 * v for k, v in fit.radii.items()}}
        if fit.accepted:
            joints = dict(scaled.joints)
            joints[hip.name] = dataclasses.replace(hip, parent=dataclasses.replace(
                hip.parent, translation=_t3(fit.centre)))
            scaled = dataclasses.replace(scaled, joints=joints)
    out.mkdir(parents=True, exist_ok=True)
    build_model(scaled, out, marker_set=ms)
    if place:
        pw = placement_weights if placement_weights is not None else (
            marker_set.placement_weights() or GAIT2392_PLACEMENT_WEIGHTS)
        tasks = {"subtalar_inversion": (0.0, 1000.0)} if coordinate_tasks is None else \
            dict(coordinate_tasks)
        ms, pr = place_markers(LimbModel(out, floating_base=True), ms, static,
                               static_time_range, weights=pw, coordinate_tasks=tasks,
                               holds=holds)
        ms.save(out / "markers.json")
        worst = max(pr.errors, key=lambda k: pr.errors[k])
        ev = np.array(list(pr.errors.values()))
        ci = {c: i for i, c in enumerate(pr.coordinates)}
        steps["marker_placement"] = {
            "rms_mm": float(np.sqrt(np.mean(ev ** 2))) * 1e3, "max_mm": float(ev.max()) * 1e3,
            "worst": worst, "moved_max_mm": max(pr.moved.values()) * 1e3,
            "errors_mm": {k: 1e3 * v for k, v in pr.errors.items()},
            "static_pose": dict(zip(pr.coordinates, pr.q.tolist(), strict=True)),
            "holds": dict(pr.holds),
            "minima": [{"cost": c, **{n: math.degrees(float(q[ci[n]])) for n in
                                       ("hip_flexion", "knee_flexion", "ankle_dorsiflexion")}}
                       for c, q in pr.minima]}
    if knee_trial is not None:
        knee = scaled.joint_of_body("tibia_r")
        kt = fit_knee_trial(ms, knee_trial, np.asarray(knee.parent.translation))
        d: dict[str, object] = {
            "trial": Path(knee_trial.where).name, "frames": kt.frames, "bins": int(kt.theta.size),
            "range_deg": [math.degrees(float(kt.theta.min())), math.degrees(float(kt.theta.max()))]
            if kt.theta.size else [math.nan, math.nan],
            "accepted": kt.accepted, "reason": kt.reason,
            "out_of_plane_mm": kt.out_of_plane_mm, "out_of_plane_deg": kt.out_of_plane_deg}
        if kt.fit is not None:
            kfit = kt.fit
            d.update({"rms_mm": kfit.rms_error * 1e3, "max_mm": kfit.max_error * 1e3,
                      "acl_mm": kfit.fourbar.l_a * 1e3, "pcl_mm": kfit.fourbar.l_p * 1e3})
        steps["knee"] = d
        if kt.accepted and kt.fit is not None:
            build_model(scaled, out, fourbar=kt.fit.fourbar, knee_fit=kt.fit, marker_set=ms)
    desc = json.loads((out / "limb_right.json").read_text())
    steps["knee_model"] = desc.get("knee_fit") or {}
    desc["calibration"] = {"generic_model": Path(generic.path).name,
                           "scale_factors": steps["scaling"]["factors"],  # type: ignore[index]
                           "subject_mass_kg": mass, "report": "calibration_report.json"}
    atomic_write(out / "limb_right.json", json.dumps(desc, indent=1) + "\n")
    report = CalibrationReport(steps)
    atomic_write(out / "calibration_report.json",
                 json.dumps(steps, indent=1, default=float) + "\n")
    atomic_write(out / "calibration_report.txt", report.text())
    return report
