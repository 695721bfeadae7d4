"""A motion-lab C3D trial in OpenSim's terms: markers, foot loads, EMG envelopes, a report.

:func:`import_c3d` reads the file (:func:`limb.io.c3d.read_c3d`), decides the lab axes
(:mod:`limb.lab.axes`), turns the force plates into the ground reaction on each foot
(:mod:`limb.lab.plates`) and the mapped EMG channels into envelopes (:mod:`limb.lab.emg`).
:meth:`LabTrial.write` writes, for a trial ``walk.c3d``::

    walk.trc              markers in OpenSim axes (mm), gaps as NaN
    walk_loads.mot        ground_force_v*, ground_force_p*, ground_torque_* (right foot) and
                          1_ground_* (left foot), at the analog rate, OpenSim axes
    walk_loads.xml        OpenSim ExternalLoads: right on calcn_r, left on calcn_l
    walk_emg.sto          normalised envelopes per muscle at the marker frames (with an EMG map)
    walk_report.txt/json  what was decided and why
    walk_report.png       one page: plate forces per foot, marker gaps, EMG envelopes
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from limb.errors import InputError
from limb.io.atomic import atomic_write
from limb.io.c3d import C3DData, read_c3d
from limb.io.loads import LOADS_WARNING, ExternalForceSpec, write_external_loads
from limb.io.storage import write_storage
from limb.io.trc import MarkerData, check_marker_units, write_trc
from limb.lab.axes import LabAxes, detect_lab_axes, parse_lab_axes
from limb.lab.emg import EmgEnvelopes, emg_envelopes
from limb.lab.names import BodyMap
from limb.lab.plates import FOOT_BODIES, MOT_PREFIX, GroundLoads, ground_loads

__all__ = ["LabTrial", "import_c3d", "resolve_axes"]


def resolve_axes(axes: str | LabAxes, markers: MarkerData, plate_corners: list[np.ndarray],
                 body_map: BodyMap | None = None) -> LabAxes:
    """``"auto"`` -> :func:`detect_lab_axes`; ``"none"``/``"opensim"`` -> identity; a spec
    string -> :func:`parse_lab_axes`; a :class:`LabAxes` as it is."""
    if isinstance(axes, LabAxes):
        return axes
    if axes.strip().lower() == "auto":
        return detect_lab_axes(markers, plate_corners, body_map=body_map)
    return parse_lab_axes(axes)


@dataclass(frozen=True, eq=False)
class LabTrial:
    """An imported trial: ``markers`` in OpenSim axes, ``axes`` (lab -> OpenSim), the foot
    ``loads`` (None without plates), the ``emg`` envelopes (None without an EMG map), notes."""

    source: str
    axes: LabAxes
    markers: MarkerData
    loads: GroundLoads | None
    emg: EmgEnvelopes | None
    analog_unused: tuple[str, ...] = ()
    notes: tuple[str, ...] = field(default=())

    @property
    def stem(self) -> str:
        return Path(self.source).stem

    def marker_gaps(self) -> dict[str, float]:
        """Marker -> fraction of frames missing."""
        miss = ~np.all(np.isfinite(self.markers.positions), axis=2)
        return {n: float(miss[:, j].mean()) if miss.shape[0] else 0.0
                for j, n in enumerate(self.markers.names)}

    def summary(self) -> dict[str, object]:
        """The report as JSON-serialisable values."""
        m = self.markers
        gaps = self.marker_gaps()
        d: dict[str, object] = {
            "source": self.source,
            "frames": int(m.time.size), "rate_hz": m.rate,
            "time_s": [float(m.time[0]), float(m.time[-1])] if m.time.size else [],
            "axes": {"how": self.axes.how, "opensim_from_lab": self.axes.rotation.tolist(),
                     "spec": self.axes.spec, "reasons": list(self.axes.reasons)},
            "markers": {"count": len(m.names), "gaps": gaps},
            "analog_unused": list(self.analog_unused),
            "notes": list(self.notes),
        }
        if self.loads is not None:
            L = self.loads
            d["plates"] = [{
                "plate": p.index, "sign": p.sign, "sign_reason": p.sign_reason,
                "zero": p.zero_reason, "offset_n": p.offset.tolist(),
                "loaded_fraction": p.loaded_fraction, "normal_angle_deg": p.normal_angle,
                "contacts": [{"start_s": c.start, "stop_s": c.stop, "foot": c.foot,
                              "share": c.share, "distance_m": c.distance, "peak_n": c.peak,
                              "partial": c.partial, "reason": c.reason} for c in p.contacts],
            } for p in L.plates]
            d["feet"] = {f: {"body": FOOT_BODIES[f], "loaded_fraction": L.loaded_fraction(f),
                             "peak_vertical_n": float(L.feet[f].force[:, 1].max())
                             if L.feet[f].force.size else 0.0,
                             "columns_prefix": MOT_PREFIX[f]} for f in ("right", "left")}
            d["threshold_n"] = L.threshold
            d["load_notes"] = list(L.notes)
        if self.emg is not None:
            d["emg"] = {"channels": dict(zip(self.emg.channels, self.emg.muscles, strict=True)),
                        "normalisation": self.emg.normalisation,
                        "maxima": self.emg.maxima.tolist()}
        return d

    def text(self) -> str:
        """The report as text (the first page of the PNG, too)."""
        m = self.markers
        lines = [f"limb lab import: {self.source}",
                 f"markers: {len(m.names)} at {m.rate:g} Hz, {m.time.size} frames"
                 + (f" ({m.time[0]:.3f}-{m.time[-1]:.3f} s)" if m.time.size else ""),
                 f"lab axes ({self.axes.how}): {self.axes.describe()}"]
        lines += [f"  {r}" for r in self.axes.reasons]
        gaps = self.marker_gaps()
        worst = sorted(gaps.items(), key=lambda kv: -kv[1])[:8]
        full = sum(1 for v in gaps.values() if v == 0.0)
        lines.append(f"marker gaps: {full} of {len(gaps)} markers complete; most missing: "
                     + ", ".join(f"{k} {100 * v:.0f} %" for k, v in worst if v > 0)
                     if worst and worst[0][1] > 0 else "marker gaps: none")
        if self.loads is not None:
            lines += self.loads.lines()
        else:
            lines.append("force plates: none")
        if self.emg is not None:
            lines += self.emg.lines()
        else:
            lines.append("EMG: none written (no EMG map given)")
        if self.analog_unused:
            lines.append("analog channels not used: " + ", ".join(self.analog_unused))
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines) + "\n"

    def write(self, out_dir: str | Path, *, plots: bool = True) -> dict[str, Path]:
        """Write the files of the module doc into ``out_dir``; returns kind -> path."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        stem = self.stem
        paths: dict[str, Path] = {}
        m = self.markers
        p = out / f"{stem}.trc"
        write_trc(p, m.names, m.time, m.positions, units="mm", rate=m.rate or None)
        paths["markers"] = p
        src = Path(self.source).name
        if self.loads is not None:
            labels, data = self.loads.columns()
            p = out / f"{stem}_loads.mot"
            # a partial contact in the header, for limb estimate to repeat (ux15 4: the
            # report said it, the loads file and the estimate did not: knee peak -36 %)
            partial = [f"{LOADS_WARNING}{FOOT_BODIES[c.foot]}: the {c.foot} foot is only "
                       f"partly on plate {c.plate} at {c.start:.3f}-{c.stop:.3f} s "
                       f"({c.partial}): its load there is the plate's share only (limb lab "
                       "import)"
                       for pl in self.loads.plates for c in pl.contacts
                       if c.partial and c.foot in FOOT_BODIES]
            write_storage(p, labels, self.loads.time, data, name=f"{stem}_loads",
                          comments=[f"limb lab import of {src}: ground reaction on each foot, "
                                    f"OpenSim axes ({self.axes.describe()}), N, m, N m",
                                    "right foot: ground_*, left foot: 1_ground_*", *partial])
            paths["loads"] = p
            x = out / f"{stem}_loads.xml"
            forces = [ExternalForceSpec(f"{foot}_foot", FOOT_BODIES[foot], "ground", "ground",
                                        f"{MOT_PREFIX[foot]}ground_force_v",
                                        f"{MOT_PREFIX[foot]}ground_force_p",
                                        f"{MOT_PREFIX[foot]}ground_torque_", "")
                      for foot in ("right", "left")]
            write_external_loads(x, forces, p.name, name=f"{stem}_loads")
            paths["loads_xml"] = x
        if self.emg is not None:
            p = out / f"{stem}_emg.sto"
            write_storage(p, self.emg.muscles, self.emg.time, self.emg.values,
                          name=f"{stem}_emg", comments=[
                              f"limb lab import of {src}: EMG envelopes normalised to "
                              f"{self.emg.normalisation}"])
            paths["emg"] = p
        p = out / f"{stem}_report.txt"
        atomic_write(p, self.text())
        paths["report"] = p
        p = out / f"{stem}_report.json"
        atomic_write(p, json.dumps(self.summary(), indent=1, default=_json_default) + "\n")
        paths["report_json"] = p
        if plots:
            from limb.lab.report import plot_report

            p = out / f"{stem}_report.png"
            plot_report(self, p)
            paths["report_png"] = p
        return paths


def _json_default(o: object) -> object:
    if isinstance(o, (np.floating, np.integer)):
        v = float(o)
        return None if math.isnan(v) else v
    return str(o)


def import_c3d(path: str | Path | C3DData, *, lab_axes: str | LabAxes = "auto",
               body_map: BodyMap | None = None, threshold: float = 20.0,
               plate_sign: str = "auto", plate_zero: str = "auto",
               emg_map: Mapping[str, str] | None = None, mvc: str | Path | C3DData | None = None,
               point_units: str | None = None) -> LabTrial:
    """Import a C3D trial (module doc). ``lab_axes``: ``"auto"``, ``"none"`` or a spec such
    as ``"X=-y,Y=z,Z=-x"`` (or a :class:`LabAxes`); ``body_map`` tells which markers are the
    feet (else their names); ``threshold`` [N], ``plate_sign``, ``plate_zero``: see
    :func:`limb.lab.plates.ground_loads`; ``emg_map`` channel -> muscle and ``mvc`` (a C3D
    file with the same channels) for :func:`limb.lab.emg.emg_envelopes`."""
    c3d = path if isinstance(path, C3DData) else read_c3d(path, point_units=point_units)
    if c3d.markers.time.size == 0:
        raise InputError(f"{c3d.source}: the file has no frames")
    check_marker_units(c3d.markers)
    corners = [fp.corners for fp in c3d.force_plates]
    axes = resolve_axes(lab_axes, c3d.markers, corners, body_map)
    markers = axes.markers(c3d.markers)
    loads = None
    if c3d.force_plates:
        loads = ground_loads(c3d.force_plates, axes, markers, body_map=body_map,
                             threshold=threshold, sign=plate_sign, zero=plate_zero)
    emg = None
    if emg_map:
        m = mvc if (mvc is None or isinstance(mvc, C3DData)) else read_c3d(mvc)
        emg = emg_envelopes(c3d, emg_map, markers.time, mvc=m)
    used = set(emg_map or ()) | {ch for fp in c3d.force_plates for ch in fp.channels}
    unused = tuple(ch for ch in c3d.analogs if ch not in used)
    notes: list[str] = []
    if unused and not emg_map:
        notes.append(f"{len(unused)} analog channels besides the plates' were not used; give an "
                     "EMG map (--emg-map map.json, channel -> muscle) to write their envelopes")
    if c3d.n_plates_declared > len(c3d.force_plates):
        notes.append(f"FORCE_PLATFORM:USED = {c3d.n_plates_declared} but "
                     f"{len(c3d.force_plates)} plates were read")
    return LabTrial(c3d.source, axes, markers, loads, emg, unused, tuple(notes))
