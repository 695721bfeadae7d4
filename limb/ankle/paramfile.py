"""The ankle parameter file: an offline artefact of kind ``"ankle-params"`` (``.json``).

``meta`` holds a Table-3-like parameter table (``muscles``: per muscle ``F0_N``, ``l0_m``,
``ls_m``, ``phi0_deg`` (for reading) and ``phi0_rad`` (exact), ``strength``), the activation
constants, the Hill constants, the muscle geometry polynomials (so that ``predict`` uses the
geometry ``identify`` used), and free ``info`` (method, seed, window, scores...).
``arrays`` holds the identified vector ``x``, the box ``lower``/``upper`` and the optimiser's
``history``. Written atomically, hashed and versioned by :mod:`limb.artefact`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from limb.ankle.geometry import AnkleGeometry
from limb.ankle.params import ActivationParams, AnkleParams, HillConstants, MuscleParams
from limb.artefact import Artefact, load_artefact, save_artefact
from limb.errors import ArtefactError

KIND = "ankle-params"
SCHEMA = 1
REBUILD = "rebuild it with 'limb ankle identify ... -o FILE.json'"


def params_to_meta(params: AnkleParams) -> dict[str, Any]:
    """JSON-ready description of ``params`` (angles in degrees in the table)."""
    return {
        "name": params.name,
        "muscles": [
            {"name": m.name, "F0_N": m.max_isometric_force, "l0_m": m.optimal_fiber_length,
             "ls_m": m.tendon_slack_length, "phi0_deg": math.degrees(m.pennation_at_optimal),
             "phi0_rad": m.pennation_at_optimal, "strength": m.strength}
            for m in params.muscles
        ],
        "activation": asdict(params.activation),
        "hill": asdict(params.hill),
    }


def params_from_meta(meta: Mapping[str, Any]) -> AnkleParams:
    """Inverse of :func:`params_to_meta`."""
    muscles = tuple(
        MuscleParams(str(m["name"]), float(m["F0_N"]), float(m["l0_m"]), float(m["ls_m"]),
                     float(m["phi0_rad"]) if "phi0_rad" in m
                     else math.radians(float(m["phi0_deg"])), float(m.get("strength", 1.0)))
        for m in meta["muscles"]
    )
    return AnkleParams(muscles, ActivationParams(**meta["activation"]),
                       HillConstants(**meta["hill"]), str(meta.get("name", "custom")))


def save_params(path: str | Path, params: AnkleParams, geometry: AnkleGeometry,
                info: Mapping[str, Any] | None = None,
                arrays: Mapping[str, NDArray[np.float64]] | None = None) -> str:
    """Write the parameter artefact; returns its content hash."""
    meta = {"schema": SCHEMA, "params": params_to_meta(params),
            "geometry": geometry.to_dict(), "info": dict(info or {})}
    arr = {k: np.asarray(v, dtype=float) for k, v in (arrays or {}).items()}
    if not arr:
        arr = {"x": np.zeros(0)}
    return save_artefact(path, KIND, meta, arr)


def load_params(path: str | Path) -> tuple[AnkleParams, AnkleGeometry, dict[str, Any]]:
    """``(params, geometry, info)`` from a parameter artefact; raises :class:`ArtefactError`."""
    return params_from_artefact(load_artefact(path, KIND, rebuild_hint=REBUILD), path)


def params_from_artefact(art: Artefact, path: str | Path
                         ) -> tuple[AnkleParams, AnkleGeometry, dict[str, Any]]:
    """:func:`load_params` of an artefact of kind :data:`KIND` already loaded from ``path``
    (:func:`limb.artefact.load_artefact`; e.g. with ``kind=None``, by a caller that accepts
    several kinds from one read of the file).

    Parameters
    ----------
    art : the loaded artefact.
    path : the file it came from (for the messages).

    Returns
    -------
    ``(params, geometry, info)``.

    Raises
    ------
    ArtefactError : another kind, another schema, malformed meta (the message names the fix).
    """
    if art.kind != KIND:
        raise ArtefactError(f"artefact '{path}' holds a {art.kind!r} artefact, not {KIND!r}; "
                            f"{REBUILD}", "mismatch")
    meta = art.meta
    if meta.get("schema") != SCHEMA:
        raise ArtefactError(f"{KIND} artefact '{path}' has schema {meta.get('schema')!r}; this "
                            f"limb reads schema {SCHEMA}; {REBUILD}", "version")
    try:
        params = params_from_meta(meta["params"])
        geometry = AnkleGeometry.from_dict(meta["geometry"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtefactError(f"{KIND} artefact '{path}' has malformed meta ({exc}); {REBUILD}",
                            "corrupted") from None
    return params, geometry, dict(meta.get("info", {}))
