"""A marker set for any marker set: a template from a static trial and a name -> body map.

Input: a static trial in OpenSim axes (Y up, the subject facing +X; :mod:`limb.lab.axes`), a
body map (:mod:`limb.lab.names`) and the generic limb (gait2392, pelvis at the origin).

1. Every mapped marker on a limb body that the trial has gets its mean position ``y_i`` over
   the time range (markers on other bodies -- the left leg, the trunk -- are left out, noted).
2. Known locations: a ``landmark`` takes the location of that generic marker (gait2392's
   ``R.ASIS``, ``R.Knee.Lat``, ...), a ``location`` is taken as given.
3. The generic model is put in the static pose ``q0`` (every coordinate 0 but the held ones)
   and fitted to the trial by a scale and a translation, ``y ~ s x + t`` (least squares; the
   axes are OpenSim's, so no rotation): over the known-location markers (``x = M_b(q0) p``)
   when at least 3 on 2 bodies are present, else over each body's centre (the midpoint of its
   joint and its child's) against the centroid of its markers.
4. The other markers get ``p_i = R_b(q0)^T ((y_i - t) / s - o_b(q0))``: rough locations, right
   to a few centimetres when the static pose is near ``q0``; the marker placement of
   ``limb scale`` (:func:`offline_tables.calibration.place_markers`) refines them on the
   scaled model, and the known-location markers (weight 1000) decide the static pose there.

Placement weights: 1000 for a known location, 1 otherwise (or the map's ``weight``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from limb.errors import DataFileError, InputError, ModelFileError
from limb.io.trc import MarkerData
from limb.lab.names import BodyMap
from limb.markers import LIMB_BODIES, Marker, MarkerSet, default_marker_set
from limb.model import LimbModel

__all__ = ["TemplateReport", "marker_set_template"]

FloatArray = NDArray[np.float64]

_CHILD = {"pelvis": None, "femur_r": "tibia_r", "tibia_r": "talus_r", "talus_r": "calcn_r",
          "calcn_r": "toes_r", "toes_r": None}
MAX_FIT_RMS_M = 0.2
"""A fit of the generic model to the static trial worse than this means wrong axes."""


@dataclass(frozen=True)
class TemplateReport:
    """How the template was made: the fit ``scale`` and ``offset`` [m], over what
    (``fitted_on``), its RMS residual [m], the known-location and the measured markers, what was
    left out."""

    scale: float
    offset: tuple[float, float, float]
    fitted_on: str
    rms: float
    anatomical: tuple[str, ...]
    measured: tuple[str, ...]
    left_out: tuple[str, ...]
    holds: dict[str, float]

    def lines(self) -> list[str]:
        out = [f"marker-set template: {len(self.anatomical) + len(self.measured)} markers "
               f"({len(self.anatomical)} at known locations, {len(self.measured)} from the "
               "static trial)",
               f"  generic model fitted by scale {self.scale:.4f} and offset "
               f"({', '.join(f'{1e3 * v:.0f}' for v in self.offset)}) mm over {self.fitted_on}, "
               f"RMS {1e3 * self.rms:.0f} mm",
               "  known locations: " + (", ".join(self.anatomical) or "none"),
               "  from the static trial (rough, refined by limb scale): "
               + (", ".join(self.measured) or "none")]
        if self.holds:
            out.append("  static pose assumed: every coordinate 0 but " + ", ".join(
                f"{n} = {math.degrees(v):g} deg" for n, v in self.holds.items()))
        if self.left_out:
            out.append("  left out: " + "; ".join(self.left_out))
        return out


def marker_set_template(static: MarkerData, body_map: BodyMap, *,
                        time_range: tuple[float, float] | None = None,
                        holds: Mapping[str, float] | None = None,
                        generic: MarkerSet | None = None, model: LimbModel | None = None,
                        name: str = "") -> tuple[MarkerSet, TemplateReport]:
    """The template marker set and how it was made (module doc). ``holds``: coordinate ->
    value [rad] of the static pose; ``generic`` the marker set whose names ``landmark`` refers
    to (default gait2392's); ``model`` the fixed-base generic limb (default the shipped one).

    Raises :class:`ModelFileError` for a landmark the generic set lacks or on another body,
    :class:`InputError` for an empty result or a time range without frames,
    :class:`DataFileError` when the trial does not fit the generic model upright and facing
    +X (the axes are not OpenSim's)."""
    gen = generic if generic is not None else default_marker_set()
    mdl = model if model is not None else LimbModel()
    if mdl.floating_base:
        raise InputError("marker_set_template needs the fixed-base generic limb (pelvis frame = "
                         "world)")
    sel = np.ones(static.time.shape, bool)
    if time_range is not None:
        sel = (static.time >= time_range[0] - 1e-9) & (static.time <= time_range[1] + 1e-9)
        if not sel.any():
            raise InputError(f"time_range {time_range} s selects no frame of {static.where} "
                             f"(time {static.time[0]:.6g} to {static.time[-1]:.6g} s)")
    left_out: list[str] = []
    other = [(n, r.body) for n, r in body_map.roles if r.body not in LIMB_BODIES]
    if other:
        left_out.append(f"{len(other)} markers on bodies outside the limb ("
                        + ", ".join(sorted({b for _, b in other})) + ")")
    roles = [(n, r) for n, r in body_map.roles if r.body in LIMB_BODIES]
    absent = [n for n, _ in roles if n not in static.names]
    if absent:
        left_out.append("not in the trial: " + ", ".join(absent))
    Y: dict[str, FloatArray] = {}
    never = []
    for n, _ in roles:
        if n in static.names:
            y = static.marker(n)[sel]
            y = y[np.all(np.isfinite(y), axis=1)]
            if y.size:
                Y[n] = y.mean(axis=0)
            else:
                never.append(n)
    if never:
        left_out.append("never present in the time range: " + ", ".join(never))
    roles = [(n, r) for n, r in roles if n in Y]
    if not roles:
        if never:
            raise InputError(
                f"{static.where}: the body map's markers on the limb's bodies are in the file "
                f"but never seen (occluded or gap-filled as NaN) in the frames selected "
                f"({', '.join(never[:6])}{', ...' if len(never) > 6 else ''}): choose frames "
                "where they are seen (--time-range), or the whole trial")
        raise InputError(f"{static.where}: none of the body map's markers on the limb's bodies "
                         f"({', '.join(LIMB_BODIES)}) is present in the trial")
    q0 = mdl.neutral()
    for c, v in (holds or {}).items():
        q0[mdl.coordinate_index(c)] = v
    cfg = mdl.configuration(mdl.check(q0))
    place = {b: cfg.body_placement(b) for b in LIMB_BODIES}
    known: dict[str, tuple[float, float, float]] = {}
    for n, r in roles:
        if r.landmark:
            if r.landmark not in gen.names:
                raise ModelFileError(f"{body_map.source}: marker {n!r}: landmark "
                                     f"{r.landmark!r} is not in the generic marker set "
                                     f"{gen.name!r}; its markers are: {', '.join(gen.names)}")
            g = gen.marker(r.landmark)
            if g.body != r.body:
                raise ModelFileError(f"{body_map.source}: marker {n!r} is mapped to {r.body!r} "
                                     f"but its landmark {r.landmark!r} is on {g.body!r}")
            known[n] = g.location
        elif r.location is not None:
            known[n] = r.location
    # fit y ~ s x + t
    bodies_known = {r.body for n, r in roles if n in known}
    if len(known) >= 3 and len(bodies_known) >= 2:
        X = np.array([place[r.body].act(np.asarray(known[n])) for n, r in roles if n in known])
        Yk = np.array([Y[n] for n, _ in roles if n in known])
        fitted_on = f"the {len(known)} markers at known locations"
    else:
        by_body: dict[str, list[str]] = {}
        for n, r in roles:
            by_body.setdefault(r.body, []).append(n)
        if len(by_body) < 2:
            raise InputError(f"{static.where}: the template needs markers on at least two "
                             f"bodies (or 3 at known locations); it has "
                             f"{', '.join(by_body)}")
        xs, ys = [], []
        for b, ns in by_body.items():
            o = place[b].translation
            ch = _CHILD[b]
            xs.append(0.5 * (o + place[ch].translation) if ch else o)
            ys.append(np.mean([Y[n] for n in ns], axis=0))
        X, Yk = np.array(xs), np.array(ys)
        fitted_on = f"the centres of {len(by_body)} bodies against their markers' centroids"
    xm, ym = X.mean(axis=0), Yk.mean(axis=0)
    den = float(np.sum((X - xm) ** 2))
    s = float(np.sum((X - xm) * (Yk - ym)) / den) if den > 0 else math.nan
    if not (math.isfinite(s) and 0.4 <= s <= 2.5):
        raise DataFileError(f"{static.where}: the generic model fits the static trial with a "
                            f"scale of {s:.3g} (allowed 0.4 to 2.5): the trial is not in "
                            "OpenSim's axes (Y up, facing +X); give --lab-axes")
    t = ym - s * xm
    rms = float(np.sqrt(np.mean(np.sum((s * X + t - Yk) ** 2, axis=1))))
    if rms > MAX_FIT_RMS_M:
        raise DataFileError(f"{static.where}: the generic model, upright and facing +X, fits the "
                            f"static trial with an RMS error of {1e3 * rms:.0f} mm (at most "
                            f"{1e3 * MAX_FIT_RMS_M:.0f} mm): the trial is not in OpenSim's axes "
                            "(Y up, facing +X) or the body map is wrong; give --lab-axes")
    markers: list[Marker] = []
    anat, meas = [], []
    for n, r in roles:
        M = place[r.body]
        if n in known:
            loc = known[n]
            anat.append(n)
        else:
            p = M.rotation.T @ ((Y[n] - t) / s - M.translation)
            loc = (float(p[0]), float(p[1]), float(p[2]))
            meas.append(n)
        markers.append(Marker(n, r.body, loc, r.placement_weight, r.landmark))
    src = Path(static.where).name
    notes = [f"template from the static trial {src} and the body map "
             f"{Path(body_map.source).name}: {len(anat)} markers at known locations, "
             f"{len(meas)} placed roughly from the trial (refine with limb scale)"]
    notes += left_out
    ms = MarkerSet(name or f"template ({src})", tuple(markers), src, tuple(notes))
    rep = TemplateReport(s, (float(t[0]), float(t[1]), float(t[2])), fitted_on, rms,
                         tuple(anat), tuple(meas), tuple(left_out), dict(holds or {}))
    return ms, rep
