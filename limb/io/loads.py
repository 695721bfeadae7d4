"""External loads: OpenSim ``ExternalLoads`` XML files and the force/point/torque columns they name.

An OpenSim ``ExternalForce`` applies to ``applied_to_body`` the force ``F`` (columns
``<force_identifier>x|y|z``) at the point ``P`` (``<point_identifier>x|y|z``) plus the torque
``T`` (``<torque_identifier>x|y|z``), read from the storage file ``<datafile>``. With everything
expressed in ground, the load about the ground origin is ``(F, P x F + T)``.

Only ground-expressed forces and points are supported (the usual force-plate case); others raise
:class:`~limb.errors.DataFileError`. Without an XML, :func:`find_load_columns` finds the usual
triplets (``ground_force_vx``, ``ground_force_px``, ``ground_torque_x``, and prefixed copies such
as ``1_ground_force_vx`` for a second plate) and :func:`loads_from_columns` reads one of them.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from limb.errors import DataFileError, InputError
from limb.io.storage import Storage, read_table

__all__ = [
    "LOADS_WARNING",
    "select_foot_loads",
    "ExternalForceSpec",
    "ExternalLoadsSpec",
    "FootLoads",
    "LoadColumns",
    "external_loads_on",
    "find_load_columns",
    "load_external_loads",
    "loads_from_columns",
    "read_external_loads",
    "write_external_loads",
]

_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class ExternalForceSpec:
    """One ``ExternalForce`` element (identifiers as written, stripped)."""

    name: str
    applied_to_body: str
    force_expressed_in_body: str
    point_expressed_in_body: str
    force_identifier: str
    point_identifier: str
    torque_identifier: str
    data_source_name: str
    is_disabled: bool = False


@dataclass(frozen=True)
class ExternalLoadsSpec:
    """An ``ExternalLoads`` file: its ``forces``, ``datafile`` (as written) and ``source`` (the
    XML path); ``datafile_path`` resolves the data file relative to the XML's folder."""

    name: str
    forces: tuple[ExternalForceSpec, ...]
    datafile: str
    source: str = ""
    external_loads_model_kinematics_file: str = ""
    lowpass_cutoff_frequency_for_load_kinematics: float | None = None

    @property
    def datafile_path(self) -> Path:
        p = Path(self.datafile)
        if not p.is_absolute() and self.source:
            p = Path(self.source).parent / p
        return p

    @property
    def bodies(self) -> tuple[str, ...]:
        """Bodies that receive an enabled force, in file order."""
        return tuple(f.applied_to_body for f in self.forces if not f.is_disabled)

    def force_on(self, body: str) -> ExternalForceSpec:
        """The enabled ``ExternalForce`` applied to ``body``; :class:`InputError` lists the
        loaded bodies if there is none, :class:`DataFileError` if there are several."""
        found = [f for f in self.forces if f.applied_to_body == body and not f.is_disabled]
        if not found:
            raise InputError(
                f"no ExternalForce in '{self.source or self.name}' is applied to body '{body}'; "
                f"the loaded bodies are: {', '.join(self.bodies) or 'none'}"
            )
        if len(found) > 1:
            raise DataFileError(
                f"{self.source or self.name}: {len(found)} ExternalForces are applied to body "
                f"'{body}' ({', '.join(f.name for f in found)}); limb expects one per body: "
                "sum them into one force with its centre of pressure (one set of columns, and "
                "one ExternalForce), or import the trial's C3D with `limb lab import`, which "
                "combines a foot's plates"
            )
        return found[0]


@dataclass(frozen=True, eq=False)
class FootLoads:
    """An external load in the ground frame. The moment about the ground origin is
    ``point x force + moment`` (:meth:`moment_about_origin`).

    Attributes
    ----------
    time : (n,) sample times [s].
    force : (n, 3) the force [N].
    point : (n, 3) its point of application [m].
    moment : (n, 3) the free moment (the torque columns) [N m].
    body : the body it applies to (``""`` if unknown).
    columns : the 9 storage columns used (empty names for absent point/torque).
    description : says which columns they were.
    """

    time: NDArray[np.float64]
    force: NDArray[np.float64]
    point: NDArray[np.float64]
    moment: NDArray[np.float64]
    body: str = ""
    columns: tuple[str, ...] = ()
    description: str = ""

    def moment_about_origin(self) -> NDArray[np.float64]:
        """The load's moment about the ground origin.

        Returns
        -------
        (n, 3) ``point x force + moment`` [N m].
        """
        return np.cross(self.point, self.force) + self.moment


# --------------------------------------------------------------------------------------------
# XML


def _text(el: ET.Element, tag: str, default: str = "") -> str:
    child = el.find(tag)
    if child is None or child.text is None:
        return default
    return child.text.strip()


def read_external_loads(path: str | os.PathLike[str]) -> ExternalLoadsSpec:
    """Parse an OpenSim ``ExternalLoads`` XML file (OpenSim 3.x and 4.x layouts).

    Raises :class:`DataFileError` for unreadable XML, no ``ExternalLoads`` element, or an
    ``ExternalForce`` without ``applied_to_body`` or ``force_identifier``.
    """
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except FileNotFoundError:
        raise DataFileError(f"{p}: file not found") from None
    except ET.ParseError as exc:
        line = exc.position[0] if exc.position else 0
        raise DataFileError(f"{p}:{line}: not well-formed XML ({exc})") from None
    el = root if root.tag == "ExternalLoads" else root.find(".//ExternalLoads")
    if el is None:
        raise DataFileError(f"{p}: no <ExternalLoads> element (root is <{root.tag}>)")
    forces: list[ExternalForceSpec] = []
    objects = el.find("objects")  # <defaults> templates are not forces
    for ef in (objects if objects is not None else el).findall("ExternalForce"):
        name = ef.get("name", "")
        spec = ExternalForceSpec(
            name=name,
            applied_to_body=_text(ef, "applied_to_body"),
            force_expressed_in_body=_text(ef, "force_expressed_in_body", "ground"),
            point_expressed_in_body=_text(ef, "point_expressed_in_body", "ground"),
            force_identifier=_text(ef, "force_identifier"),
            point_identifier=_text(ef, "point_identifier"),
            torque_identifier=_text(ef, "torque_identifier"),
            data_source_name=_text(ef, "data_source_name"),
            is_disabled=_text(ef, "isDisabled", "false").lower() == "true"
            or _text(ef, "appliesForce", "true").lower() == "false",
        )
        if not spec.applied_to_body or not spec.force_identifier:
            raise DataFileError(
                f"{p}: ExternalForce '{name}' lacks applied_to_body or force_identifier"
            )
        forces.append(spec)
    cutoff_text = _text(el, "lowpass_cutoff_frequency_for_load_kinematics")
    try:
        cutoff = float(cutoff_text) if cutoff_text else None
    except ValueError:
        raise DataFileError(
            f"{p}: lowpass_cutoff_frequency_for_load_kinematics {cutoff_text!r} is not a number"
        ) from None
    return ExternalLoadsSpec(
        name=el.get("name", ""),
        forces=tuple(forces),
        datafile=_text(el, "datafile"),
        source=str(p),
        external_loads_model_kinematics_file=_text(el, "external_loads_model_kinematics_file"),
        lowpass_cutoff_frequency_for_load_kinematics=cutoff,
    )


def write_external_loads(path: str | os.PathLike[str], forces: Sequence[ExternalForceSpec],
                         datafile: str, name: str = "externalloads") -> None:
    """Write an OpenSim 4 ``ExternalLoads`` XML file atomically: one ``ExternalForce`` per
    entry of ``forces`` (ground-expressed forces and points), reading ``datafile`` (written as
    given: relative paths are relative to the XML's folder). :func:`read_external_loads` reads
    it back."""
    from xml.sax.saxutils import escape

    from limb.io.atomic import atomic_write

    if not forces:
        raise InputError("write_external_loads needs at least one ExternalForce")
    lines = ['<?xml version="1.0" encoding="UTF-8" ?>', '<OpenSimDocument Version="40000">',
             f'\t<ExternalLoads name="{escape(name)}">', "\t\t<objects>"]
    for f in forces:
        lines += [f'\t\t\t<ExternalForce name="{escape(f.name)}">',
                  f"\t\t\t\t<appliesForce>{'false' if f.is_disabled else 'true'}</appliesForce>"]
        for tag in ("applied_to_body", "force_expressed_in_body", "point_expressed_in_body",
                    "force_identifier", "point_identifier", "torque_identifier"):
            lines.append(f"\t\t\t\t<{tag}>{escape(getattr(f, tag))}</{tag}>")
        lines += [f"\t\t\t\t<data_source_name>{escape(f.data_source_name or 'Unassigned')}"
                  "</data_source_name>", "\t\t\t</ExternalForce>"]
    lines += ["\t\t</objects>", "\t\t<groups />", f"\t\t<datafile>{escape(datafile)}</datafile>",
              "\t</ExternalLoads>", "</OpenSimDocument>", ""]
    atomic_write(Path(path), "\n".join(lines))


def load_external_loads(path: str | os.PathLike[str]) -> tuple[ExternalLoadsSpec, Storage]:
    """Parse the XML and read its ``datafile`` (relative to the XML's folder)."""
    spec = read_external_loads(path)
    if not spec.datafile:
        raise DataFileError(f"{spec.source}: <datafile> is empty; pass the storage explicitly")
    return spec, read_table(spec.datafile_path)


# --------------------------------------------------------------------------------------------
# columns -> loads


def _triplet(st: Storage, ident: str, what: str, where: str) -> NDArray[np.float64]:
    names = [ident + a for a in _AXES]
    lacking = [n for n in names if not st.has(n)]
    if lacking:
        raise DataFileError(
            f"{st.where}: missing {what} columns {', '.join(lacking)} (identifier '{ident}' of "
            f"{where}); expected: {', '.join(names)}; the file has: {', '.join(st.labels)}"
        )
    return np.column_stack([st.column(n) for n in names])


def _loads(
    st: Storage, force_id: str, point_id: str, torque_id: str, where: str, body: str
) -> FootLoads:
    n = st.n_rows
    force = _triplet(st, force_id, "force", where)
    point = _triplet(st, point_id, "point", where) if point_id else np.zeros((n, 3))
    torque = _triplet(st, torque_id, "torque", where) if torque_id else np.zeros((n, 3))
    cols = tuple(
        [force_id + a for a in _AXES]
        + [point_id + a if point_id else "" for a in _AXES]
        + [torque_id + a if torque_id else "" for a in _AXES]
    )
    desc = LoadColumns(force_id, point_id, torque_id).describe() + f" from {st.where}"
    # an exporter's swing rows: no force, and the centre of pressure (and torque) undefined,
    # NaN; that is no load, not a non-finite one
    unloaded = (force == 0.0).all(axis=1) & ~(np.isfinite(point).all(axis=1)
                                              & np.isfinite(torque).all(axis=1))
    if unloaded.any():
        point = np.where(unloaded[:, None] & ~np.isfinite(point), 0.0, point)
        torque = np.where(unloaded[:, None] & ~np.isfinite(torque), 0.0, torque)
        desc += (f"; {int(unloaded.sum())} rows with zero force and a NaN point or torque read "
                 "as no load")
    for a in (force, point, torque):
        a.setflags(write=False)
    return FootLoads(st.time, force, point, torque, body, cols, desc)


def external_loads_on(st: Storage, spec: ExternalLoadsSpec, body: str) -> FootLoads:
    """The load that ``spec`` applies to ``body``, from the columns of ``st``, in ground.

    Raises :class:`InputError` if no force applies to ``body``, :class:`DataFileError` if the
    force or point is expressed in another body than ground or a column is missing.
    """
    f = spec.force_on(body)
    where = f"ExternalForce '{f.name}' in {spec.source or spec.name}"
    for what, frame in (("force", f.force_expressed_in_body), ("point", f.point_expressed_in_body)):
        if frame != "ground":
            raise DataFileError(
                f"{where}: the {what} is expressed in body '{frame}'; limb supports only "
                "forces and points expressed in 'ground'"
            )
    return _loads(st, f.force_identifier, f.point_identifier, f.torque_identifier, where, body)


@dataclass(frozen=True)
class LoadColumns:
    """A force/point/torque column triplet set found in a table (identifiers without the axis
    letter; ``point_identifier``/``torque_identifier`` are "" when absent)."""

    force_identifier: str
    point_identifier: str
    torque_identifier: str

    def describe(self) -> str:
        """E.g. ``force (ground_force_vx, ground_force_vy, ground_force_vz), point (...),
        torque (...)``; an absent point reads ``point: ground origin (no columns)``, an absent
        torque ``torque: zero (no columns)``."""

        def names(ident: str) -> str:
            return "(" + ", ".join(ident + a for a in _AXES) + ")"

        return ", ".join(
            [
                f"force {names(self.force_identifier)}",
                f"point {names(self.point_identifier)}"
                if self.point_identifier
                else "point: ground origin (no columns)",
                f"torque {names(self.torque_identifier)}"
                if self.torque_identifier
                else "torque: zero (no columns)",
            ]
        )


_FORCE_RE = re.compile(r"^(?P<pre>.*)force_v(?P<ax>[xyz])$")


def find_load_columns(st: Storage) -> tuple[LoadColumns, ...]:
    """The load column sets of ``st``: every ``<pre>force_vx/vy/vz`` triplet, with
    ``<pre>force_px/py/pz`` as point and ``<pre'>torque_x/y/z`` as torque when present, where
    ``pre'`` is ``pre`` (e.g. ``ground_`` -> ``ground_torque_x``, ``1_ground_`` ->
    ``1_ground_torque_x``). Sorted with the unprefixed ``ground_`` set first, then by prefix.
    """
    found: dict[str, set[str]] = {}
    for s in st.labels:
        m = _FORCE_RE.match(s)
        if m:
            found.setdefault(m.group("pre"), set()).add(m.group("ax"))
    out: list[LoadColumns] = []
    for pre, axes in found.items():
        if axes != set(_AXES):
            continue
        point = pre + "force_p"
        torque = pre + "torque_"
        out.append(
            LoadColumns(
                force_identifier=pre + "force_v",
                point_identifier=point if all(st.has(point + a) for a in _AXES) else "",
                torque_identifier=torque if all(st.has(torque + a) for a in _AXES) else "",
            )
        )
    out.sort(key=lambda c: (c.force_identifier != "ground_force_v", c.force_identifier))
    return tuple(out)


def loads_from_columns(st: Storage, cols: LoadColumns | None = None, body: str = "") -> FootLoads:
    """The load of one column set (default: the first of :func:`find_load_columns`, i.e. the only
    set or else the unprefixed ``ground_force_v`` set). ``FootLoads.description`` says
    which columns were used. Raises :class:`DataFileError` if there is no usable set."""
    if cols is None:
        sets = find_load_columns(st)
        if not sets:
            raise DataFileError(
                f"{st.where}: no force columns found (looked for <prefix>force_vx/vy/vz); the "
                f"file has: {', '.join(st.labels)}"
            )
        if len(sets) > 1 and sets[0].force_identifier != "ground_force_v":
            raise DataFileError(
                f"{st.where}: {len(sets)} force column sets and none is the unprefixed "
                f"ground_force_v set; choose one of: " + "; ".join(c.describe() for c in sets)
            )
        cols = sets[0]
    return _loads(
        st,
        cols.force_identifier,
        cols.point_identifier,
        cols.torque_identifier,
        f"column set {cols.force_identifier!r}",
        body,
    )


LOADS_WARNING = "loads warning: "
"""A header line of a loads file that states what its values cannot show, for the estimate
to repeat: ``loads warning: <body>: <text>`` (``limb lab import`` writes one per partial
contact: a foot overhanging its plate, whose load there is only the plate's share)."""


def _header_warnings(st: Storage, body: str) -> list[str]:
    """The :data:`LOADS_WARNING` lines of a loads table's header about ``body``, as
    warnings."""
    out = []
    for c in st.comments:
        if c.startswith(LOADS_WARNING):
            who, sep, text = c[len(LOADS_WARNING):].partition(": ")
            if sep and who.strip() == body:
                out.append(f"warning: {text.strip()} (the loads file's header)")
    return out


def select_foot_loads(external_loads: str | os.PathLike[str] | None,
                      loads_xml: str | os.PathLike[str] | None = None, body: str = "calcn_r"
                      ) -> tuple[FootLoads | None, tuple[str, ...]]:
    """The foot load of a trial from its files, and notes on what was left out.

    With ``loads_xml`` (an OpenSim ``ExternalLoads`` file): the ``ExternalForce`` applied to
    ``body``, from ``external_loads`` or else the XML's ``<datafile>``; forces on other bodies
    are named in a note. Without it: the first ``<prefix>force_v[xyz]`` column set of
    ``external_loads`` (``ground_force_v*`` first), the others named in a note. Neither:
    ``(None, ())`` (no external load).

    Parameters
    ----------
    external_loads : a ``.mot``/``.sto``/``.csv`` table of force, point and torque columns
        (ground frame), or ``None``.
    loads_xml : an OpenSim ``ExternalLoads`` XML, or ``None``.
    body : the body the load must act on.

    Returns
    -------
    (loads, notes) : :class:`FootLoads` or ``None``, and one-line notes.

    Raises
    ------
    DataFileError, InputError : unreadable files, no force on ``body``, an empty datafile.
    """
    from limb.io.storage import read_table

    notes: list[str] = []
    if loads_xml:
        spec = read_external_loads(loads_xml)
        if external_loads:
            st = read_table(external_loads)
        elif spec.datafile:
            st = read_table(spec.datafile_path)
        else:
            raise InputError(f"{loads_xml}: <datafile> is empty; pass --external-loads")
        loads = external_loads_on(st, spec, body)
        others = [f"{f.name} on {f.applied_to_body}" for f in spec.forces
                  if not f.is_disabled and f.applied_to_body != body]
        if others:
            notes.append(f"ignored external forces not on {body}: {', '.join(others)}")
        notes += _header_warnings(st, loads.body or body)
        return loads, tuple(notes)
    if not external_loads:
        return None, ()
    st = read_table(external_loads)
    sets = find_load_columns(st)
    loads = loads_from_columns(st, body=body)
    if len(sets) > 1:
        notes.append("ignored load column sets: " + "; ".join(
            c.describe() for c in sets if c.force_identifier != loads.columns[0][:-1]))
    notes += _header_warnings(st, body)
    return loads, tuple(notes)
