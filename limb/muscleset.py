"""The project's muscle-set file: muscle paths and parameters as readable, versioned JSON.

A muscle set is written once from an ``.osim`` file (:func:`from_osim`) and read by the limb
model. It holds, per muscle, ``max_isometric_force`` [N], ``optimal_fiber_length`` [m],
``tendon_slack_length`` [m], ``pennation_angle`` [rad] (at the optimal fibre length), the
curve parameters of the muscle's model (``properties``, optional: OpenSim's names, e.g.
Thelen 2003's ``KshapeActive``, ``Af``, ``Flen``, ``max_contraction_velocity``), the path
points (fixed, conditional, moving; body-frame locations [m], OpenSim coordinate names and
ranges [rad]) and the wrap references; and the wrap objects.

Cross-sectional area
    ``A_i = F_max,i / sigma`` [m^2] with the specific tension ``sigma`` of
    :data:`limb.conventions.SPECIFIC_TENSION` (61 N/cm^2) unless the file states another.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from limb import functions as fn
from limb.conventions import SPECIFIC_TENSION
from limb.errors import InputError, ModelFileError, UnknownNameError
from limb.osim import Muscle, OsimModel, PathPoint, PathWrap, WrapObject

FORMAT = "limb-muscle-set"
FORMAT_VERSION = 1

# Right-leg gait2392 muscles that do not cross the hip, knee or ankle (trunk muscles).
_TRUNK = ("ercspn_r", "intobl_r", "extobl_r")
TRUNK_MUSCLES: tuple[str, ...] = _TRUNK
"""gait2392's right-side trunk muscles (pelvis to torso), which the limb leaves out."""


@dataclass(frozen=True)
class MuscleSet:
    """An ordered set of muscles with their wrap objects."""

    muscles: tuple[Muscle, ...]
    wrap_objects: tuple[WrapObject, ...]
    specific_tension: float = SPECIFIC_TENSION
    source: str = ""

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.muscles)

    @property
    def max_isometric_force(self) -> np.ndarray:
        """``F_max`` [N], shape (n_muscles,)."""
        return np.array([m.max_isometric_force for m in self.muscles])

    @property
    def areas(self) -> np.ndarray:
        """Physiological cross-sectional areas ``A = F_max / sigma`` [m^2]."""
        return self.max_isometric_force / self.specific_tension

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise UnknownNameError("muscle", name, self.names) from None

    def subset(self, names: list[str] | tuple[str, ...]) -> MuscleSet:
        idx = [self.index(n) for n in names]
        ms = tuple(self.muscles[i] for i in idx)
        used = {w.wrap_object for m in ms for w in m.wraps}
        return MuscleSet(ms, tuple(w for w in self.wrap_objects if w.name in used),
                         self.specific_tension, self.source)

    def to_dict(self) -> dict[str, object]:
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "source": self.source,
            "units": {"length": "m", "force": "N", "angle": "rad", "specific_tension": "N/m^2"},
            "specific_tension": self.specific_tension,
            "muscles": [_muscle_to_dict(m) for m in self.muscles],
            "wrap_objects": [_wrap_to_dict(w) for w in self.wrap_objects],
        }

    def hash(self) -> str:
        """SHA-256 of the canonical JSON (used to detect stale tables)."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def save(self, path: str | Path) -> None:
        from limb.io.atomic import atomic_write

        atomic_write(Path(path), json.dumps(self.to_dict(), indent=1) + "\n")


def _point_to_dict(p: PathPoint) -> dict[str, object]:
    d: dict[str, object] = {"name": p.name, "kind": p.kind, "body": p.body,
                            "location": list(p.location)}
    if p.kind == "conditional":
        d["coordinate"] = p.coordinate
        d["range"] = list(p.range)
    if p.kind == "moving" and p.moving is not None:
        d["moving"] = [f.to_dict() for f in p.moving]
        d["moving_coordinates"] = list(p.moving_coordinates)
    return d


def _muscle_to_dict(m: Muscle) -> dict[str, object]:
    d: dict[str, object] = {
        "name": m.name, "type": m.kind, "max_isometric_force": m.max_isometric_force,
        "optimal_fiber_length": m.optimal_fiber_length,
        "tendon_slack_length": m.tendon_slack_length, "pennation_angle": m.pennation_angle,
        "points": [_point_to_dict(p) for p in m.points],
        "wraps": [{"wrap_object": w.wrap_object, "method": w.method, "range": list(w.range)}
                  for w in m.wraps]}
    if m.properties:
        d["properties"] = dict(m.properties)
    return d


def _wrap_to_dict(w: WrapObject) -> dict[str, object]:
    return {"name": w.name, "kind": w.kind, "body": w.body, "translation": list(w.translation),
            "xyz_body_rotation": list(w.xyz_body_rotation), "radius": w.radius,
            "length": w.length, "dimensions": list(w.dimensions), "quadrant": w.quadrant,
            "active": w.active}


def _t3(v: object) -> tuple[float, float, float]:
    a = [float(x) for x in v]  # type: ignore[attr-defined]
    if len(a) != 3:
        raise InputError(f"expected 3 numbers, got {len(a)}: {a}")
    return (a[0], a[1], a[2])


def from_dict(d: dict[str, object], where: str = "muscle set") -> MuscleSet:
    if d.get("format") != FORMAT:
        raise ModelFileError(f"{where}: not a limb muscle-set file (format={d.get('format')!r})")
    if d.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(f"{where}: muscle-set format_version {d.get('format_version')!r} "
                             f"is not supported (this limb reads {FORMAT_VERSION})")
    muscles = []
    try:
        for md in d["muscles"]:  # type: ignore[attr-defined]
            pts = []
            for pd in md["points"]:
                moving = None
                if pd["kind"] == "moving":
                    fs = [fn.from_dict(f) for f in pd["moving"]]
                    moving = (fs[0], fs[1], fs[2])
                pts.append(PathPoint(
                    pd["name"], pd["kind"], pd["body"], _t3(pd["location"]),
                    pd.get("coordinate", ""), tuple(pd.get("range", (0.0, 0.0))),  # type: ignore
                    moving, tuple(pd.get("moving_coordinates", ("", "", "")))))  # type: ignore
            wraps = tuple(PathWrap(w["wrap_object"], w["method"], tuple(w["range"]))  # type: ignore
                          for w in md.get("wraps", []))
            muscles.append(Muscle(md["name"], md.get("type", ""), float(md["max_isometric_force"]),
                                  float(md["optimal_fiber_length"]),
                                  float(md["tendon_slack_length"]),
                                  float(md["pennation_angle"]), tuple(pts), wraps,
                                  tuple((str(k), float(v))
                                        for k, v in md.get("properties", {}).items())))
        wraps_o = tuple(WrapObject(
            w["name"], w["kind"], w["body"], _t3(w["translation"]), _t3(w["xyz_body_rotation"]),
            float(w["radius"]), float(w["length"]), _t3(w["dimensions"]), w["quadrant"],
            bool(w["active"])) for w in d.get("wrap_objects", []))  # type: ignore[attr-defined]
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{where}: malformed muscle entry: {exc!r}") from None
    if not muscles:
        raise ModelFileError(f"{where}: the muscle set has no muscle; rebuild the model folder "
                             "from an .osim whose right leg's muscles are named '*_r' "
                             "(limb build-model)")
    sigma = d.get("specific_tension", SPECIFIC_TENSION)
    return MuscleSet(tuple(muscles), wraps_o, float(sigma),  # type: ignore[arg-type]
                     str(d.get("source", "")))


def load_muscle_set(path: str | Path) -> MuscleSet:
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        raise ModelFileError(f"{p}: no such muscle-set file") from None
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{p}: malformed JSON at line {exc.lineno}: {exc.msg}") from None
    return from_dict(d, str(p))


LIMB_BODY_SET = frozenset({"pelvis", "femur_r", "tibia_r", "talus_r", "calcn_r", "toes_r"})


def from_osim(osim: OsimModel, names: list[str] | None = None,
              specific_tension: float = SPECIFIC_TENSION) -> MuscleSet:
    """The right-leg muscles of ``osim`` whose whole path lies on the limb's bodies (every
    gait2392 muscle crossing the hip, knee or ankle), or the named ones."""
    if names is None:
        names = [n for n, m in osim.muscles.items()
                 if n.endswith("_r") and n not in _TRUNK
                 and all(p.body in LIMB_BODY_SET for p in m.points)]
    ms = []
    for n in names:
        if n not in osim.muscles:
            raise UnknownNameError("muscle", n, sorted(osim.muscles))
        m = osim.muscles[n]
        bad = [p.body for p in m.points if p.body not in LIMB_BODY_SET]
        if bad:
            raise ModelFileError(f"muscle {n!r} has points on {bad}, outside the limb's bodies")
        ms.append(m)
    used = {w.wrap_object for m in ms for w in m.wraps}
    wraps = tuple(w for b in osim.bodies.values() for w in b.wrap_objects if w.name in used)
    missing = used - {w.name for w in wraps}
    if missing:
        raise ModelFileError(f"{osim.path}: muscles reference unknown wrap objects {missing}")
    return MuscleSet(tuple(ms), wraps, specific_tension, Path(osim.path).name)
