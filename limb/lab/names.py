"""Which markers are which: a name -> body map file, and name patterns for files without one.

Body map (JSON): marker name -> body, or -> an object with the body and what else is known::

    {"RASI":  {"body": "pelvis", "landmark": "R.ASIS"},
     "RPSI":  {"body": "pelvis", "location": [-0.16, 0.04, 0.045], "weight": 1000},
     "RTH1":  "femur_r",
     "LCAL":  "calcn_l"}

``body`` is any body name: those of the limb (:data:`limb.markers.LIMB_BODIES`) go into a
marker-set template (:func:`limb.lab.template.marker_set_template`); the others (``calcn_l``,
``torso``, ...) only tell :mod:`limb.lab.plates` where the feet are. ``landmark`` names a marker
of the generic marker set (gait2392's: ``R.ASIS``, ``R.Knee.Lat``, ``R.Ankle.Lat``, ``R.Heel``,
...) that this one stands for: it takes that marker's location and its role in scaling;
``location`` [m] gives the location in the body frame directly; ``weight`` is the placement
weight (default 1000 for a landmark or a given location, 1 otherwise). An object may hold only
``markers`` (the map) and free keys such as ``notes``.

Name patterns (without a map), for a side prefix (``R``/``L`` then a separator or an upper-case
letter, ``Right``/``Left``) or suffix (``_R``, ``.L``, ...): foot markers are heel (``HEE``,
``HEEL``, ``CAL``), toe and metatarsal (``TOE``, ``MT``, ``MET``, ``MH``, ``FM``), midfoot and
ankle markers (``MIDFOOT``, ``FOOT``, ``ANK``, ``MAL``, ``LMAL``, ``MMAL``); pelvis markers are
``ASI``, ``ASIS``, ``PSI``, ``PSIS`` and sacral markers (``SACR``, ``SAC``, ``V.Sacral``).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from limb.conventions import MAX_MODEL_OFFSET
from limb.errors import ModelFileError

__all__ = ["BodyMap", "MarkerRole", "foot_markers", "pelvis_markers", "read_body_map",
           "marker_side"]

FEET: dict[str, tuple[str, ...]] = {"right": ("calcn_r", "toes_r", "talus_r"),
                                    "left": ("calcn_l", "toes_l", "talus_l")}
"""Bodies that make up each foot (for the plate -> foot assignment)."""

LANDMARK_WEIGHT = 1000.0
"""Default placement weight of a landmark (gait2392's MarkerPlacer weight of bony markers)."""


@dataclass(frozen=True)
class MarkerRole:
    """What a body map says about one marker: its ``body``; the generic marker it stands for
    (``landmark``, "" if none) or its ``location`` [m] in the body frame (None if unknown);
    its placement ``weight`` (None: the default)."""

    body: str
    landmark: str = ""
    location: tuple[float, float, float] | None = None
    weight: float | None = None

    @property
    def anatomical(self) -> bool:
        """Whether the location is known (a landmark or a given location), not measured."""
        return bool(self.landmark) or self.location is not None

    @property
    def placement_weight(self) -> float:
        if self.weight is not None:
            return self.weight
        return LANDMARK_WEIGHT if self.anatomical else 1.0


@dataclass(frozen=True)
class BodyMap:
    """Marker name -> :class:`MarkerRole`, in file order; ``source`` is the file."""

    roles: tuple[tuple[str, MarkerRole], ...]
    source: str = ""

    def __len__(self) -> int:
        return len(self.roles)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.roles)

    def as_dict(self) -> dict[str, MarkerRole]:
        return dict(self.roles)

    def on(self, bodies: Iterable[str]) -> tuple[str, ...]:
        """The markers attached to one of ``bodies``, in file order."""
        keep = set(bodies)
        return tuple(n for n, r in self.roles if r.body in keep)

    @classmethod
    def from_mapping(cls, d: Mapping[str, object], source: str = "body map") -> BodyMap:
        """From a mapping name -> body or name -> ``{"body", "landmark", "location",
        "weight"}`` (:class:`ModelFileError` naming the entry otherwise)."""
        roles: list[tuple[str, MarkerRole]] = []
        for name, v in d.items():
            where = f"{source}: marker {name!r}"
            if isinstance(v, str):
                if not v.strip():
                    raise ModelFileError(f"{where}: the body name is empty")
                _check_body(v.strip(), where)
                roles.append((str(name), MarkerRole(v.strip())))
                continue
            if not isinstance(v, dict) or not isinstance(v.get("body"), str) or \
                    not v["body"].strip():
                raise ModelFileError(f"{where}: must be a body name or an object with 'body' "
                                     f"(and optionally 'landmark', 'location', 'weight'), got "
                                     f"{v!r}")
            _check_body(v["body"].strip(), where)
            unknown = sorted(set(v) - {"body", "landmark", "location", "weight"})
            if unknown:
                raise ModelFileError(f"{where}: unknown keys {', '.join(unknown)}; valid keys "
                                     "are: body, landmark, location, weight")
            loc = v.get("location")
            location: tuple[float, float, float] | None = None
            if loc is not None:
                try:
                    vals = tuple(float(x) for x in loc)
                except (TypeError, ValueError):
                    vals = ()
                if len(vals) != 3 or not all(math.isfinite(x) for x in vals):
                    raise ModelFileError(f"{where}: location {loc!r} must be 3 finite numbers "
                                         "[m] in the body frame")
                far = math.sqrt(sum(x * x for x in vals))
                if far > MAX_MODEL_OFFSET:
                    raise ModelFileError(f"{where}: location {loc!r} is {far:.4g} m from the "
                                         f"body's origin (a marker lies within "
                                         f"{MAX_MODEL_OFFSET:g} m of it): give metres, not mm")
                location = (vals[0], vals[1], vals[2])
            landmark = v.get("landmark", "")
            if not isinstance(landmark, str):
                raise ModelFileError(f"{where}: landmark {landmark!r} must be a marker name")
            if landmark and location is not None:
                raise ModelFileError(f"{where}: give either 'landmark' or 'location', not both")
            w = v.get("weight")
            weight: float | None = None
            if w is not None:
                try:
                    weight = float(w)
                except (TypeError, ValueError):
                    weight = math.nan
                if not (weight >= 0.0 and math.isfinite(weight)):
                    raise ModelFileError(f"{where}: weight {w!r} must be a finite number >= 0")
            roles.append((str(name), MarkerRole(v["body"].strip(), landmark.strip(), location,
                                                weight)))
        if not roles:
            raise ModelFileError(f"{source}: the body map has no markers")
        return cls(tuple(roles), source)


def read_body_map(path: str | Path) -> BodyMap:
    """Read a body map JSON file (module doc); :class:`ModelFileError` if absent or malformed."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        raise ModelFileError(f"{p}: no body map file") from None
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{p}: malformed JSON at line {exc.lineno}: {exc.msg}") from None
    if isinstance(d, dict) and isinstance(d.get("markers"), dict):
        d = d["markers"]
    if not isinstance(d, dict):
        raise ModelFileError(f"{p}: a body map must be a JSON object marker -> body")
    return BodyMap.from_mapping(d, str(p))


GAIT2392_BODIES: tuple[str, ...] = (
    "pelvis", "femur_r", "tibia_r", "talus_r", "calcn_r", "toes_r", "femur_l", "tibia_l",
    "talus_l", "calcn_l", "toes_l", "torso")
"""The bodies a body map may name (gait2392's; the limb's are the right leg's and the
pelvis)."""


def _check_body(body: str, where: str) -> None:
    """A misspelt body (``thigh_r``) was left out of the template as "outside the limb",
    exit 0: it is refused, naming the valid bodies."""
    if body not in GAIT2392_BODIES:
        raise ModelFileError(f"{where}: body {body!r} is not a body of gait2392; valid bodies "
                             f"are: {', '.join(GAIT2392_BODIES)}")


# ----------------------------------------------------------------------------- name patterns
_PREFIX = re.compile(r"^(?:(?P<w>right|left)[._\- ]?|(?P<s>[RL])(?:[._\- ]+|(?=[A-Z])))(?P<r>.+)$",
                     re.IGNORECASE)
_SUFFIX = re.compile(r"^(?P<r>.+?)[._\- ](?P<s>[RL]|right|left)$", re.IGNORECASE)
_FOOT = re.compile(r"^(HEE|HEEL|CAL|TOE|MT|MET|MH|FM|MIDFOOT|FOOT|ANK|LMAL|MMAL|MAL)",
                   re.IGNORECASE)
_PELVIS = re.compile(r"^(ASIS?|PSIS?|SACR?)", re.IGNORECASE)
_PELVIS_MID = re.compile(r"^(V[._ ]?SACRAL|SACR(UM|AL)?|SACR)$", re.IGNORECASE)
_ANTERIOR = re.compile(r"^ASIS?", re.IGNORECASE)
_TOES = re.compile(r"^(TOE|MT|MET|MH|FM)", re.IGNORECASE)
_HEEL = re.compile(r"^(HEE|HEEL|CAL)", re.IGNORECASE)


def marker_side(name: str) -> tuple[str, str]:
    """``("right" | "left" | "", rest)``: the side a marker name states and the name without
    it (``"RMT1"`` -> ``("right", "MT1")``, ``"L.Heel"`` -> ``("left", "Heel")``)."""
    m = _PREFIX.match(name)
    if m:
        s = (m.group("w") or m.group("s")).lower()
        return ("right" if s.startswith("r") else "left"), m.group("r")
    m = _SUFFIX.match(name)
    if m:
        return ("right" if m.group("s").lower().startswith("r") else "left"), m.group("r")
    return "", name


def foot_markers(names: Iterable[str], side: str, body_map: BodyMap | None = None
                 ) -> tuple[str, ...]:
    """The markers of the ``side`` ("right"/"left") foot among ``names``: the map's markers on
    that foot's bodies if a map is given, else by name (module doc)."""
    present = list(names)
    if body_map is not None:
        on = set(body_map.on(FEET[side]))
        return tuple(n for n in present if n in on)
    out = []
    for n in present:
        s, rest = marker_side(n)
        if s == side and _FOOT.match(rest):
            out.append(n)
    return tuple(out)


def pelvis_markers(names: Iterable[str], body_map: BodyMap | None = None) -> tuple[str, ...]:
    """The pelvis markers among ``names`` (the map's if given, else by name)."""
    present = list(names)
    if body_map is not None:
        on = set(body_map.on(("pelvis",)))
        return tuple(n for n in present if n in on)
    out = []
    for n in present:
        s, rest = marker_side(n)
        if (s and _PELVIS.match(rest)) or _PELVIS_MID.match(n):
            out.append(n)
    return tuple(out)


def pelvis_front_back(names: Iterable[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Anterior (ASIS) and posterior (PSIS, sacral) pelvis markers among ``names`` by name."""
    front, back = [], []
    for n in names:
        s, rest = marker_side(n)
        if s and _ANTERIOR.match(rest):
            front.append(n)
        elif (s and _PELVIS.match(rest)) or _PELVIS_MID.match(n):
            back.append(n)
    return tuple(front), tuple(back)


def toe_heel(names: Iterable[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Toe/metatarsal and heel markers among ``names`` (either side) by name."""
    toes, heels = [], []
    for n in names:
        s, rest = marker_side(n)
        if not s:
            continue
        if _TOES.match(rest):
            toes.append(n)
        elif _HEEL.match(rest):
            heels.append(n)
    return tuple(toes), tuple(heels)
