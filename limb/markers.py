"""Marker sets: named skin markers fixed in the limb's body frames, and OpenSim IK setups.

A marker set binds each marker name to a body (``pelvis``, ``femur_r``, ``tibia_r``,
``talus_r``, ``calcn_r``, ``toes_r``) and a location ``p`` [m] in that body's frame (OpenSim
gait2392 frames, :mod:`limb.conventions`). Its world position in a configuration is
``x = R_b p + o_b`` with the body placement ``(R_b, o_b)``.

File format (JSON, versioned)::

    {"format": "limb-marker-set", "format_version": 1, "name": "...", "source": "...",
     "units": {"length": "m"}, "notes": ["..."],
     "markers": [{"name": "R.ASIS", "body": "pelvis", "location": [0.02, 0.03, 0.128]}, ...]}

A marker may also carry ``"weight"`` (its placement weight) and ``"landmark"`` (the generic
marker it stands for, e.g. ``"RASI"`` -> ``"R.ASIS"``), as the templates of
:mod:`limb.lab.template` do; files without them read as before.

Sources
    :func:`marker_set_from_osim` (an ``.osim`` model's ``<MarkerSet>``, e.g.
    ``subject01_simbody.osim``), :func:`read_opensim_marker_set` (a stand-alone OpenSim
    ``MarkerSet`` XML such as ``gait2392_Scale_MarkerSet.xml``), :func:`model_marker_set` (the
    ``markers.json`` of a model folder; the shipped default limb uses
    ``limb/markersets/gait2392_scale.json``). Markers on bodies outside the limb (torso, left
    leg) are dropped and the drop is recorded in ``notes``.

IK and Scale setups
    :func:`read_ik_setup` reads an OpenSim ``InverseKinematicsTool`` setup: the marker weights
    (``IKMarkerTask``), the coordinate tasks (``IKCoordinateTask``), the time range.
    :func:`read_scale_setup` reads a ``ScaleTool`` setup: its measurements, manual scales,
    mass, time range and MarkerPlacer tasks.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from limb.conventions import FROM_OPENSIM
from limb.errors import DataFileError, InputError, ModelFileError, UnknownNameError
from limb.io.atomic import atomic_write
from limb.io.trc import MarkerData

__all__ = [
    "LIMB_BODIES", "MARKER_SET_FILE", "MARKER_SET_FORMAT", "MARKER_SET_FORMAT_VERSION",
    "MISSING_FIX",
    "SCALE_MISSING_FIX",
    "SCALE_RANGE", "IKSetup", "Marker", "MarkerSet", "Measurement", "ScaleSetup",
    "check_marker_names", "check_marker_scale", "default_marker_set", "marker_distance_ratio",
    "limb_coordinate_tasks", "load_marker_set", "marker_set_from_osim", "model_marker_set",
    "read_ik_setup", "read_opensim_marker_set", "read_scale_setup",
]

MARKER_SET_FORMAT = "limb-marker-set"
MARKER_SET_FORMAT_VERSION = 1
MARKER_SET_FILE = "markers.json"
"""File name of the marker set inside a model folder."""

LIMB_BODIES: tuple[str, ...] = ("pelvis", "femur_r", "tibia_r", "talus_r", "calcn_r", "toes_r")
"""Bodies of the right-leg limb a marker may be attached to."""

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Marker:
    """A model marker: ``location`` [m] in the frame of ``body``; optionally its placement
    ``weight`` (for :func:`offline_tables.calibration.place_markers`, None: the default) and
    the generic marker it stands for (``landmark``, e.g. ``"R.ASIS"``: its measurements and
    location come from that marker; "" if none)."""

    name: str
    body: str
    location: tuple[float, float, float]
    weight: float | None = None
    landmark: str = ""

    def to_dict(self) -> dict[str, object]:
        d: dict[str, object] = {"name": self.name, "body": self.body,
                                "location": list(self.location)}
        if self.weight is not None:
            d["weight"] = self.weight
        if self.landmark:
            d["landmark"] = self.landmark
        return d


@dataclass(frozen=True)
class MarkerSet:
    """An ordered set of model markers on the limb's bodies.

    ``notes`` record what an import left out (markers on other bodies) or changed (scaling).
    """

    name: str
    markers: tuple[Marker, ...]
    source: str = ""
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        names = [m.name for m in self.markers]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ModelFileError(f"marker set {self.name!r}: repeated marker names: "
                                 f"{', '.join(dup)}")
        for m in self.markers:
            if m.body not in LIMB_BODIES:
                raise ModelFileError(f"marker set {self.name!r}: marker {m.name!r} is on body "
                                     f"{m.body!r}; valid bodies are: {', '.join(LIMB_BODIES)}")
            if len(m.location) != 3 or not all(math.isfinite(v) for v in m.location):
                raise ModelFileError(f"marker set {self.name!r}: marker {m.name!r} location "
                                     f"{m.location!r} must be 3 finite numbers [m]")
            if m.weight is not None and not (m.weight >= 0 and math.isfinite(m.weight)):
                raise ModelFileError(f"marker set {self.name!r}: marker {m.name!r} weight "
                                     f"{m.weight!r} must be a finite number >= 0")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.markers)

    @property
    def bodies(self) -> tuple[str, ...]:
        """Body of each marker, in marker order."""
        return tuple(m.body for m in self.markers)

    @property
    def locations(self) -> FloatArray:
        """(k, 3) locations [m] in the body frames."""
        return np.array([m.location for m in self.markers], dtype=float).reshape(-1, 3)

    def __len__(self) -> int:
        return len(self.markers)

    def marker(self, name: str) -> Marker:
        for m in self.markers:
            if m.name == name:
                return m
        raise UnknownNameError("marker", name, self.names)

    def placement_weights(self) -> dict[str, float] | None:
        """Marker -> placement weight when any marker has one (the others 1), else None."""
        if all(m.weight is None for m in self.markers):
            return None
        return {m.name: 1.0 if m.weight is None else m.weight for m in self.markers}

    def landmark_names(self) -> dict[str, str]:
        """Generic name -> marker name: each marker's own name, and its ``landmark``."""
        out = {m.name: m.name for m in self.markers}
        out.update({m.landmark: m.name for m in self.markers if m.landmark})
        return out

    def select(self, names: Iterable[str]) -> MarkerSet:
        """The markers ``names`` (in that order); :class:`UnknownNameError` for an unknown one."""
        return MarkerSet(self.name, tuple(self.marker(n) for n in names), self.source,
                         self.notes)

    def on_bodies(self, bodies: Iterable[str]) -> MarkerSet:
        """The markers attached to one of ``bodies``."""
        keep = set(bodies)
        return MarkerSet(self.name, tuple(m for m in self.markers if m.body in keep),
                         self.source, self.notes)

    def scaled(self, factors: Mapping[str, tuple[float, float, float]], note: str = ""
               ) -> MarkerSet:
        """Locations multiplied per axis by the scale factors of their body
        (``p' = diag(s_b) p``; bodies absent from ``factors`` are unscaled)."""
        out = []
        for m in self.markers:
            s = factors.get(m.body, (1.0, 1.0, 1.0))
            out.append(dataclasses.replace(m, location=(
                m.location[0] * s[0], m.location[1] * s[1], m.location[2] * s[2])))
        notes = self.notes + ((note,) if note else ())
        return MarkerSet(self.name, tuple(out), self.source, notes)

    def replace_locations(self, locations: Mapping[str, tuple[float, float, float]],
                          note: str = "") -> MarkerSet:
        """A copy with some locations [m] replaced (e.g. markers placed on a static trial)."""
        for n in locations:
            self.marker(n)
        out = tuple(dataclasses.replace(m, location=tuple(  # type: ignore[arg-type]
            float(v) for v in locations[m.name])) if m.name in locations else m
            for m in self.markers)
        return MarkerSet(self.name, out, self.source, self.notes + ((note,) if note else ()))

    def to_dict(self) -> dict[str, object]:
        return {"format": MARKER_SET_FORMAT, "format_version": MARKER_SET_FORMAT_VERSION,
                "name": self.name, "source": self.source, "units": {"length": "m"},
                "notes": list(self.notes), "markers": [m.to_dict() for m in self.markers]}

    def hash(self) -> str:
        """SHA-256 of the canonical JSON."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def save(self, path: str | Path) -> None:
        """Write the marker-set JSON atomically."""
        atomic_write(Path(path), json.dumps(self.to_dict(), indent=1) + "\n")


def _from_dict(d: object, where: str) -> MarkerSet:
    if not isinstance(d, dict):
        raise ModelFileError(f"{where}: a marker set must be a JSON object")
    if d.get("format") != MARKER_SET_FORMAT or d.get("format_version") != \
            MARKER_SET_FORMAT_VERSION:
        raise ModelFileError(f"{where}: not a marker set of format {MARKER_SET_FORMAT!r} version "
                             f"{MARKER_SET_FORMAT_VERSION} (format={d.get('format')!r}, "
                             f"format_version={d.get('format_version')!r})")
    units = d.get("units", {"length": "m"})
    if not isinstance(units, dict) or units.get("length") != "m":
        raise ModelFileError(f"{where}: marker locations must be in metres "
                             f"(units.length = 'm'), got {units!r}")
    raw = d.get("markers")
    if not isinstance(raw, list):
        raise ModelFileError(f"{where}: 'markers' must be a list")
    ms = []
    for k, m in enumerate(raw):
        try:
            loc = tuple(float(v) for v in m["location"])
            w = m.get("weight")
            ms.append(Marker(str(m["name"]), str(m["body"]), loc,  # type: ignore[arg-type]
                             None if w is None else float(w), str(m.get("landmark", ""))))
        except (KeyError, TypeError, ValueError, AttributeError):
            raise ModelFileError(f"{where}: marker #{k} needs 'name', 'body' and 'location' "
                                 f"(3 numbers [m]), and optionally 'weight' (a number) and "
                                 f"'landmark' (a name), got {m!r}") from None
    try:
        return MarkerSet(str(d.get("name", "")), tuple(ms), str(d.get("source", "")),
                         tuple(str(n) for n in d.get("notes", [])))
    except ModelFileError as exc:
        raise ModelFileError(f"{where}: {exc}") from None


def load_marker_set(path: str | Path) -> MarkerSet:
    """Read a marker-set JSON file (:class:`ModelFileError` if absent or malformed)."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        raise ModelFileError(f"{p}: no marker set file") from None
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{p}: malformed JSON at line {exc.lineno}: {exc.msg}") from None
    return _from_dict(d, str(p))


def default_marker_set() -> MarkerSet:
    """The generic gait2392 marker set of the default limb (pelvis and right leg, 19 markers)."""
    return load_marker_set(Path(str(resources.files("limb.markersets"))) / "gait2392_scale.json")


def model_marker_set(folder: str | Path | None = None) -> MarkerSet:
    """The marker set of a model folder: its ``markers.json``; the shipped default limb (folder
    ``None`` or the package ``urdf`` folder without one) gets :func:`default_marker_set`."""
    from limb.model import default_model_dir

    f = Path(folder) if folder is not None else default_model_dir()
    if f.is_file():
        f = f.parent
    p = f / MARKER_SET_FILE
    if p.is_file():
        return load_marker_set(p)
    if f.resolve() == default_model_dir().resolve():
        return default_marker_set()
    raise ModelFileError(f"{f}: the model folder has no {MARKER_SET_FILE}; build it from an "
                         "OpenSim model with a <MarkerSet> or with 'limb scale'")


def _limb_only(name: str, source: str, markers: Iterable[Marker],
               bodies: Iterable[str] = LIMB_BODIES) -> MarkerSet:
    keep = set(bodies)
    kept: list[Marker] = []
    dropped: list[str] = []
    for m in markers:
        if m.body in keep:
            kept.append(m)
        else:
            dropped.append(f"{m.name} ({m.body})")
    notes: tuple[str, ...] = ()
    if dropped:
        notes = (f"{len(dropped)} markers on bodies outside the limb were dropped: "
                 f"{', '.join(dropped)}",)
    return MarkerSet(name, tuple(kept), source, notes)


def marker_set_from_osim(osim: object, bodies: Iterable[str] = LIMB_BODIES) -> MarkerSet:
    """The ``<MarkerSet>`` of an OpenSim model (an :class:`limb.osim.OsimModel` or a path),
    keeping the markers on ``bodies``; the dropped ones are listed in ``notes``."""
    from limb.osim import OsimModel, load_osim

    om = osim if isinstance(osim, OsimModel) else load_osim(osim)  # type: ignore[arg-type]
    ms = [Marker(m.name, m.body, m.location) for m in om.markers.values()]
    return _limb_only(f"{om.name} markers", Path(om.path).name, ms, bodies)


def read_opensim_marker_set(path: str | Path, bodies: Iterable[str] = LIMB_BODIES) -> MarkerSet:
    """A stand-alone OpenSim ``<MarkerSet>`` XML (OpenSim 3 ``<body>`` or OpenSim 4
    ``<socket_parent_frame>``), keeping the markers on ``bodies``."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except FileNotFoundError:
        raise ModelFileError(f"{p}: no such marker set file") from None
    except ET.ParseError as exc:
        raise ModelFileError(f"{p}: malformed XML: {exc}") from None
    ms_node = root if root.tag == "MarkerSet" else root.find(".//MarkerSet")
    if ms_node is None:
        raise ModelFileError(f"{p}: no <MarkerSet> element")
    out = []
    for mk in ms_node.iter("Marker"):
        name = mk.get("name", "")
        body_el = mk.find("socket_parent_frame")
        if body_el is None:
            body_el = mk.find("body")
        loc_el = mk.find("location")
        if body_el is None or loc_el is None or not (body_el.text and loc_el.text):
            raise ModelFileError(f"{p}: <Marker name={name!r}> needs a body and a location")
        try:
            loc = tuple(float(v) for v in loc_el.text.split())
        except ValueError:
            raise ModelFileError(f"{p}: <Marker name={name!r}> location {loc_el.text!r} is not "
                                 "3 numbers") from None
        if len(loc) != 3:
            raise ModelFileError(f"{p}: <Marker name={name!r}> location must hold 3 numbers")
        body = body_el.text.strip().rstrip("/").split("/")[-1]
        out.append(Marker(name, body, loc))  # type: ignore[arg-type]
    return _limb_only(ms_node.get("name", p.stem), p.name, out, bodies)


MISSING_FIX = ("fix: solve without them, flagged (allow_missing; limb ik --allow-missing), or "
               "use a marker set that names this file's markers (limb markers template; "
               "docs/markers.md)")
"""The fix that :func:`check_marker_names`' message ends with."""

SCALE_MISSING_FIX = ("fix: scale from a static trial that has them, or leave their "
                     "measurements out (--measurement NAME=A-B[,C-D]:BODY[,BODY] or a "
                     "scale setup with --scale-setup naming only this file's markers; "
                     "docs/markers.md), or use a marker set that names this file's markers "
                     "(limb markers template)")
"""The fix of a scaling's missing markers (a scaling does not solve without them)."""


def check_marker_names(expected: Iterable[str], present: Iterable[str], where: str,
                       fix: str = MISSING_FIX) -> None:
    """Raise :class:`DataFileError` if any ``expected`` marker is absent from ``present``;
    the message lists the missing, the expected and the present names and ends with
    :data:`MISSING_FIX`."""
    exp = list(expected)
    pres = list(present)
    s = set(pres)
    lacking = [n for n in exp if n not in s]
    if lacking:
        raise DataFileError(
            f"{where}: missing markers: {', '.join(lacking)}; the marker set expects: "
            f"{', '.join(exp)}; the file has: {', '.join(pres) or 'no markers'}; {fix}")


# ----------------------------------------------------------------------------- IK setup
@dataclass(frozen=True)
class IKSetup:
    """An OpenSim ``InverseKinematicsTool`` setup.

    ``marker_weights``: marker -> weight (tasks with ``apply`` false are left out);
    ``coordinate_tasks``: OpenSim coordinate -> ``(value_type, value, weight)`` with
    ``value_type`` in ``default_value``, ``manual_value``, ``from_file``; ``value`` [rad or m]
    (the file's ``<value>`` is in degrees for rotational coordinates, converted here);
    ``time_range`` [s] or None; ``marker_file`` / ``model_file`` as written.
    """

    marker_weights: dict[str, float]
    coordinate_tasks: dict[str, tuple[str, float, float]]
    time_range: tuple[float, float] | None
    marker_file: str
    model_file: str
    source: str


_TRANSLATIONS = ("pelvis_tx", "pelvis_ty", "pelvis_tz")


def read_ik_setup(path: str | Path) -> IKSetup:
    """Read an OpenSim IK setup XML (e.g. ``subject01_Setup_IK.xml``)."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except FileNotFoundError:
        raise DataFileError(f"{p}: no such IK setup file") from None
    except ET.ParseError as exc:
        raise DataFileError(f"{p}: malformed XML: {exc}") from None
    tool = root if root.tag == "InverseKinematicsTool" else root.find("InverseKinematicsTool")
    if tool is None:
        raise DataFileError(f"{p}: no <InverseKinematicsTool> element")

    def text(el: ET.Element, tag: str, default: str = "") -> str:
        c = el.find(tag)
        return (c.text or "").strip() if c is not None else default

    def num(el: ET.Element, tag: str, default: str, what: str) -> float:
        raw = text(el, tag, default) or default
        try:
            return float(raw)
        except ValueError:
            raise DataFileError(f"{p}: {what} <{tag}> = {raw!r} is not a number") from None

    weights: dict[str, float] = {}
    ctasks: dict[str, tuple[str, float, float]] = {}
    for t in tool.iter("IKMarkerTask"):
        name = t.get("name", "")
        if text(t, "apply", "true").lower() != "true":
            continue
        w = num(t, "weight", "1", f"IKMarkerTask {name!r}")
        if not (w >= 0 and math.isfinite(w)):
            raise DataFileError(f"{p}: IKMarkerTask {name!r} weight {w} must be >= 0")
        weights[name] = w
    for t in tool.iter("IKCoordinateTask"):
        name = t.get("name", "")
        if text(t, "apply", "true").lower() != "true":
            continue
        vt = text(t, "value_type", "default_value") or "default_value"
        if vt not in ("default_value", "manual_value", "from_file"):
            raise DataFileError(f"{p}: IKCoordinateTask {name!r} value_type {vt!r}; valid are: "
                                "default_value, manual_value, from_file")
        v = num(t, "value", "0", f"IKCoordinateTask {name!r}")
        if name not in _TRANSLATIONS:
            v = math.radians(v)
        ctasks[name] = (vt, v, num(t, "weight", "1", f"IKCoordinateTask {name!r}"))
    tr = text(tool, "time_range")
    time_range: tuple[float, float] | None = None
    if tr:
        try:
            a, b = (float(x) for x in tr.split())
        except ValueError:
            raise DataFileError(f"{p}: <time_range> {tr!r} must be two numbers [s]") from None
        time_range = (a, b)
    if not weights:
        raise InputError(f"{p}: the IK setup has no applied IKMarkerTask")
    return IKSetup(weights, ctasks, time_range, text(tool, "marker_file"),
                   text(tool, "model_file"), str(p))


def limb_coordinate_tasks(tasks: Mapping[str, tuple[str, float, float]]
                          ) -> dict[str, tuple[float, float]]:
    """OpenSim coordinate tasks (name -> ``(value_type, value, weight)``, as
    :class:`IKSetup` and :class:`ScaleSetup` hold them) -> limb coordinate -> ``(target [rad
    or m], weight)``: names and signs through :data:`limb.conventions.FROM_OPENSIM` (the
    ``ground_pelvis`` names as they are); ``default_value`` targets are 0 (the gait2392
    defaults); tasks on coordinates the limb lacks (mtp, left leg) and ``from_file`` tasks
    (not supported) are left out."""
    out: dict[str, tuple[float, float]] = {}
    for os_name, (vt, v, w) in tasks.items():
        if os_name in FROM_OPENSIM:
            name, sign = FROM_OPENSIM[os_name]
        elif os_name in _TRANSLATIONS or os_name in ("pelvis_tilt", "pelvis_list",
                                                     "pelvis_rotation"):
            name, sign = os_name, 1.0
        else:
            continue
        if vt == "from_file":
            continue
        out[name] = (sign * v if vt == "manual_value" else 0.0, w)
    return out


SCALE_RANGE: tuple[float, float] = (0.4, 2.5)
"""Allowed ratio of measured to model same-body marker distances (subject sizes from a small
child to a very tall adult); outside it the file's length unit is taken to be wrong."""


def marker_distance_ratio(marker_set: MarkerSet, names: Iterable[str],
                          positions: FloatArray) -> float:
    """Median over same-body marker pairs of (measured distance / model distance), the
    measured distance being the median over frames (NaN frames ignored); NaN without a pair.

    ``positions`` (n, k, 3) [m] of the markers ``names``. Distances between markers of one body
    do not depend on the pose, so this compares sizes, not poses."""
    nm = list(names)
    ratios = []
    ms = [m for m in marker_set.markers if m.name in nm]
    for a in range(len(ms)):
        for b in range(a + 1, len(ms)):
            if ms[a].body != ms[b].body:
                continue
            d_model = float(np.linalg.norm(np.subtract(ms[a].location, ms[b].location)))
            if d_model < 0.02:
                continue
            pa, pb = positions[:, nm.index(ms[a].name)], positions[:, nm.index(ms[b].name)]
            d = np.linalg.norm(pa - pb, axis=1)
            d = d[np.isfinite(d)]
            if d.size:
                ratios.append(float(np.median(d)) / d_model)
    return float(np.median(ratios)) if ratios else math.nan


def check_marker_scale(marker_set: MarkerSet, data: MarkerData) -> float:
    """Check that ``data`` (:class:`limb.io.trc.MarkerData`) is in the length unit its file
    declares: the ratio :func:`marker_distance_ratio` must lie in :data:`SCALE_RANGE`.
    Returns the ratio; raises :class:`DataFileError` naming the file's unit otherwise."""
    r = marker_distance_ratio(marker_set, data.names, data.positions)
    if math.isfinite(r) and not (SCALE_RANGE[0] <= r <= SCALE_RANGE[1]):
        units, where = data.units, data.where
        raise DataFileError(
            f"{where}: distances between markers of one segment are {r:.4g} times the marker "
            f"set's (allowed {SCALE_RANGE[0]:g} to {SCALE_RANGE[1]:g}) with the file's declared "
            f"units '{units}': the file's unit field is likely wrong (mm vs m)")
    return r


# ----------------------------------------------------------------------------- Scale setup
@dataclass(frozen=True)
class Measurement:
    """A scale measurement: marker pairs and the bodies their mean distance ratio scales."""

    name: str
    pairs: tuple[tuple[str, str], ...]
    bodies: tuple[str, ...]


@dataclass(frozen=True)
class ScaleSetup:
    """An OpenSim ``ScaleTool`` setup: the applied ``measurements`` (``MeasurementSet``), the
    manual ``scales`` (``ScaleSet``: body -> (s_x, s_y, s_z)), ``scaling_order`` (e.g.
    ``("measurements", "manualScale")``), the subject ``mass`` [kg] (None if absent),
    ``time_range`` [s] of the static trial; the MarkerPlacer's ``placement_weights`` (marker ->
    weight) and ``coordinate_tasks`` (OpenSim coordinate -> ``(value_type, value [rad or m],
    weight)``), and whether the placer is applied."""

    measurements: tuple[Measurement, ...]
    scales: dict[str, tuple[float, float, float]]
    scaling_order: tuple[str, ...]
    mass: float | None
    time_range: tuple[float, float] | None
    placement_weights: dict[str, float]
    coordinate_tasks: dict[str, tuple[str, float, float]]
    place: bool
    source: str

    @property
    def manual_scales(self) -> dict[str, tuple[float, float, float]]:
        """The ``scales`` if the scaling order applies them, else none."""
        return dict(self.scales) if "manualScale" in self.scaling_order else {}

    @property
    def measured(self) -> tuple[Measurement, ...]:
        """The measurements if the scaling order applies them, else none."""
        return self.measurements if "measurements" in self.scaling_order else ()


def read_scale_setup(path: str | Path) -> ScaleSetup:
    """Read an OpenSim Scale tool setup XML (e.g. ``subject01_Setup_Scale.xml``):
    ``<ModelScaler>``'s ``<MeasurementSet>`` (``<Measurement>`` with ``<apply>``, its
    ``<MarkerPair><markers>A B</markers>`` and ``<BodyScale name=...>``), ``<ScaleSet>``
    (``<Scale>`` with ``<scales>``, ``<segment>``, ``<apply>``), ``<scaling_order>``,
    ``<time_range>``, the tool's ``<mass>``, and ``<MarkerPlacer>``'s ``<IKTaskSet>``.
    A ``BodyScale`` on fewer than the three axes is refused (the limb scales uniformly)."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except FileNotFoundError:
        raise DataFileError(f"{p}: no such Scale setup file") from None
    except ET.ParseError as exc:
        raise DataFileError(f"{p}: malformed XML: {exc}") from None
    tool = root if root.tag == "ScaleTool" else root.find(".//ScaleTool")
    if tool is None:
        raise DataFileError(f"{p}: no <ScaleTool> element")

    def text(el: ET.Element | None, tag: str, default: str = "") -> str:
        c = el.find(tag) if el is not None else None
        return (c.text or "").strip() if c is not None else default

    def true(el: ET.Element, default: bool = True) -> bool:
        t = text(el, "apply", "true" if default else "false").lower()
        return t == "true"

    def numbers(raw: str, n: int, what: str) -> tuple[float, ...]:
        try:
            v = tuple(float(x) for x in raw.split())
        except ValueError:
            v = ()
        if len(v) != n or not all(math.isfinite(x) for x in v):
            raise DataFileError(f"{p}: {what} {raw!r} must be {n} numbers")
        return v

    scaler = tool.find("ModelScaler")
    placer = tool.find("MarkerPlacer")
    meas: list[Measurement] = []
    if scaler is not None:
        for m in scaler.iter("Measurement"):
            name = m.get("name", "")
            if not true(m):
                continue
            pairs = []
            for mp in m.iter("MarkerPair"):
                names = text(mp, "markers").split()
                if len(names) != 2:
                    raise DataFileError(f"{p}: Measurement {name!r}: <markers> "
                                        f"{text(mp, 'markers')!r} must name two markers")
                pairs.append((names[0], names[1]))
            bodies = []
            for bs in m.iter("BodyScale"):
                axes = text(bs, "axes", "X Y Z").upper().split()
                if sorted(axes) != ["X", "Y", "Z"]:
                    raise DataFileError(f"{p}: Measurement {name!r}: BodyScale "
                                        f"{bs.get('name', '')!r} axes {' '.join(axes)!r}; the "
                                        "limb scales bodies uniformly ('X Y Z' only)")
                bodies.append(bs.get("name", ""))
            if pairs and bodies:
                meas.append(Measurement(name, tuple(pairs), tuple(bodies)))
    scales: dict[str, tuple[float, float, float]] = {}
    if scaler is not None:
        for sc in scaler.iter("Scale"):
            if not true(sc):
                continue
            seg = text(sc, "segment")
            v = numbers(text(sc, "scales"), 3, f"<Scale> of {seg!r} <scales>")
            scales[seg] = (v[0], v[1], v[2])
    order = tuple(text(scaler, "scaling_order", "measurements").split()) if scaler is not None \
        else ()
    mass_t = text(tool, "mass")
    mass = numbers(mass_t, 1, "<mass>")[0] if mass_t else None
    tr = text(scaler, "time_range") if scaler is not None else ""
    time_range = None
    if tr:
        a, b = numbers(tr, 2, "<ModelScaler><time_range>")
        time_range = (a, b)
    weights: dict[str, float] = {}
    ctasks: dict[str, tuple[str, float, float]] = {}
    if placer is not None:
        for t in placer.iter("IKMarkerTask"):
            if true(t):
                weights[t.get("name", "")] = numbers(text(t, "weight", "1"), 1,
                                                     f"IKMarkerTask {t.get('name')!r} weight")[0]
        for t in placer.iter("IKCoordinateTask"):
            if not true(t):
                continue
            name = t.get("name", "")
            vt = text(t, "value_type", "default_value") or "default_value"
            val = numbers(text(t, "value", "0"), 1, f"IKCoordinateTask {name!r} value")[0]
            if name not in _TRANSLATIONS:
                val = math.radians(val)
            ctasks[name] = (vt, val, numbers(text(t, "weight", "1"), 1,
                                             f"IKCoordinateTask {name!r} weight")[0])
    place = placer is not None and true(placer)
    return ScaleSetup(tuple(meas), scales, order, mass, time_range, weights, ctasks, place, str(p))
