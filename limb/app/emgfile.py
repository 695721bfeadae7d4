"""The EMG model file of ``limb stream --emg-model`` and of the cohort manifest's ``emg_model``
column: one of two artefact kinds, told apart by the file's own header (its ``kind``,
:mod:`limb.artefact`; never by its name), read once.

=====================  =============================  ==========================================
kind                   written by                     what it runs
=====================  =============================  ==========================================
``ankle-params``       ``limb ankle identify``        the 2024 paper's ankle model
                                                      (:class:`online.session.AnkleHill`): its
                                                      Hill forces are the ``fusion`` solver's
                                                      targets
``emg-model``          ``limb emg calibrate``,        the EMG-informed modes
(``emg_model.json``)   ``limb emg from-ankle``        (:class:`limb.emgmodel.EmgModel`,
                                                      ``hybrid`` or ``assisted``, a bounded
                                                      solver), as ``limb estimate --emg
                                                      --emg-model``
=====================  =============================  ==========================================

Any other kind is refused in one line naming the file, the kind found, the two kinds accepted
and the command that writes each.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from limb.ankle import paramfile
from limb.emgmodel import KIND as _EMG_KIND
from limb.errors import ArtefactError

if TYPE_CHECKING:  # pragma: no cover
    from limb.ankle.geometry import AnkleGeometry
    from limb.ankle.params import AnkleParams
    from limb.emgmodel import EmgModel

__all__ = ["ACCEPTED", "ANKLE_PARAMS", "EMG_MODEL", "EmgFile", "load_emg_file"]

ANKLE_PARAMS: Final[str] = paramfile.KIND
"""The ankle parameter file's kind (:data:`limb.ankle.paramfile.KIND`)."""
EMG_MODEL: Final[str] = _EMG_KIND
"""The ``emg_model.json``'s kind (:data:`limb.emgmodel.KIND`)."""

ACCEPTED: Final[dict[str, str]] = {
    ANKLE_PARAMS: f"an ankle parameter file ({ANKLE_PARAMS!r}, written by 'limb ankle "
                  "identify')",
    EMG_MODEL: f"an emg_model.json ({EMG_MODEL!r}, written by 'limb emg calibrate' or 'limb "
               "emg from-ankle')",
}
"""The kinds accepted and what writes each (the refusal's words)."""

_HINT = f"give {ACCEPTED[ANKLE_PARAMS]} or {ACCEPTED[EMG_MODEL]}"


@dataclass(frozen=True, eq=False)
class EmgFile:
    """An EMG model file as read: its ``path``, its ``kind`` (:data:`ANKLE_PARAMS` or
    :data:`EMG_MODEL`) and the contents of that kind: ``params`` and ``geometry`` (an ankle
    parameter file) or ``emg_model`` (an ``emg_model.json``)."""

    path: str
    kind: str
    params: AnkleParams | None = None
    geometry: AnkleGeometry | None = None
    info: dict[str, Any] | None = None
    emg_model: EmgModel | None = None

    @property
    def fusion(self) -> bool:
        """An ankle parameter file: the ``fusion`` solver with :class:`online.session.AnkleHill`."""
        return self.kind == ANKLE_PARAMS


def load_emg_file(path: str | Path, what: str = "--emg-model") -> EmgFile:
    """Read an EMG model file of either kind (module documentation), the artefact once.

    Parameters
    ----------
    path : the file.
    what : how the caller names it in a refusal (``--emg-model``, ``manifest column
        emg_model``).

    Returns
    -------
    :class:`EmgFile` : the kind and its contents.

    Raises
    ------
    ArtefactError : a missing, damaged or foreign file (another kind: one line naming the
        file, the kind found, the two kinds accepted and the commands that write them).
    """
    from limb.artefact import load_artefact

    art = load_artefact(path, None, rebuild_hint=_HINT)
    if art.kind == ANKLE_PARAMS:
        params, geometry, info = paramfile.params_from_artefact(art, path)
        return EmgFile(str(path), art.kind, params=params, geometry=geometry, info=info)
    if art.kind == EMG_MODEL:
        from limb.emgmodel import emg_model_from_artefact

        return EmgFile(str(path), art.kind, emg_model=emg_model_from_artefact(art, path))
    raise ArtefactError(f"{what} '{path}' holds a {art.kind!r} artefact; it takes "
                        f"{ACCEPTED[ANKLE_PARAMS]} or {ACCEPTED[EMG_MODEL]}", "mismatch")
