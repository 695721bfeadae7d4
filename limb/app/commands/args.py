"""Argument types the command modules share."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Final

from limb.errors import OptionError

if TYPE_CHECKING:
    from limb.markers import Measurement

EMG_MODES: Final[tuple[str, ...]] = ("hybrid", "assisted")
"""The EMG-informed modes (:data:`online.emg.MODES`, spelled here so that building the parser
imports no kernels; a test checks they agree)."""
EMG_MODE_DEFAULT: Final[str] = "hybrid"
EMG_WEIGHT_DEFAULT: Final[float] = 1.0


def emg_mode_arguments(parser: Any, *, unset: bool = False) -> None:
    """``--mode hybrid|assisted`` and ``--emg-weight W``, as ``limb estimate`` has them (the
    same names, help and defaults: :data:`EMG_MODE_DEFAULT`, :data:`EMG_WEIGHT_DEFAULT`).
    ``unset``: the parsed value is ``None`` when the option is not given (a command that
    refuses them where they do not apply resolves ``None`` to the defaults itself)."""
    parser.add_argument("--mode", choices=EMG_MODES, default=None if unset else EMG_MODE_DEFAULT,
                        help=f"EMG-informed mode (default {EMG_MODE_DEFAULT})")
    parser.add_argument("--emg-weight", type=float,
                        default=None if unset else EMG_WEIGHT_DEFAULT, metavar="W",
                        help="hybrid: the targets' weight relative to each muscle's own "
                             f"(default {EMG_WEIGHT_DEFAULT:g})")


def lock_argument(text: str) -> tuple[str, float]:
    """``COORDINATE=VALUE_DEG`` (``--lock``) -> ``(name, value [rad])``."""
    name, sep, value = text.partition("=")
    try:
        v = float(value)
    except ValueError:
        v = math.nan
    if not sep or not name or not math.isfinite(v):
        raise OptionError(
            f"lock {text!r} must be COORDINATE=VALUE_DEG, e.g. subtalar_inversion=0")
    return name, math.radians(v)


def hold_argument(text: str) -> tuple[str, float]:
    """``COORDINATE=VALUE`` (``--hold``) -> ``(limb name, value [rad or m])``: a limb name
    (``knee_flexion=5``) or an OpenSim gait2392 name with its sign (``knee_angle_r=-5``);
    degrees, metres for ``pelvis_tx/ty/tz``."""
    from limb.conventions import COORDINATES, FROM_OPENSIM
    from limb.model import FLOATING_COORDINATES

    name, sep, value = text.partition("=")
    name = name.strip()
    try:
        v = float(value)
    except ValueError:
        v = math.nan
    valid = (*COORDINATES, *FLOATING_COORDINATES, *FROM_OPENSIM)
    if not sep or not math.isfinite(v) or name not in valid:
        raise OptionError(
            f"hold {text!r} must be COORDINATE=VALUE (degrees; metres for pelvis_tx/ty/tz), "
            f"e.g. knee_flexion=5; valid coordinates: {', '.join(valid)}")
    if name in FROM_OPENSIM:
        name, sign = FROM_OPENSIM[name]
        v *= sign
    return name, v if name.endswith(("_tx", "_ty", "_tz")) else math.radians(v)


def measurement_argument(text: str) -> Measurement:
    """``NAME=A-B[,C-D...]:BODY[,BODY...]`` (``--measurement``) ->
    :class:`limb.markers.Measurement`, e.g. ``foot=RCAL-RMT1:calcn_r,toes_r``."""
    from limb.markers import Measurement

    example = "e.g. foot=RCAL-RMT1:calcn_r,toes_r"
    name, sep, rest = text.partition("=")
    pairs_t, sep2, bodies_t = rest.rpartition(":")
    if not sep or not sep2 or not name.strip() or not bodies_t.strip() or not pairs_t.strip():
        raise OptionError(f"measurement {text!r} must be NAME=A-B[,C-D]:BODY[,BODY], {example}")
    pairs = []
    for p in pairs_t.split(","):
        ab = [s.strip() for s in p.split("-")]
        if len(ab) != 2 or not all(ab):
            raise OptionError(f"measurement {text!r}: marker pair {p.strip()!r} must be two "
                              f"marker names joined by one '-' ({example}; for names with '-' "
                              "use --scale-setup)")
        pairs.append((ab[0], ab[1]))
    bodies = tuple(b.strip() for b in bodies_t.split(",") if b.strip())
    return Measurement(name.strip(), tuple(pairs), bodies)


def window_argument(text: str) -> tuple[float, float]:
    """``START:STOP`` [s] (``--window``) -> ``(start, stop)`` with ``stop > start``."""
    a, sep, b = text.partition(":")
    try:
        t0, t1 = float(a), float(b)
    except ValueError:
        raise OptionError(f"window {text!r} must be START:STOP in seconds, e.g. 19:24") \
            from None
    if not sep or not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise OptionError(f"window {text!r}: START and STOP must be finite with STOP > START "
                          "(seconds, e.g. 19:24)")
    return t0, t1


def estimate_header_value(comments: Sequence[str], key: str) -> str | None:
    """The value after ``key`` in the header line ``limb estimate`` writes (``mode: ...;
    solver: ...; model: ...; table: ...``, or ``... m = 75.2 kg; ...``), or ``None``."""
    for c in comments:
        head, sep, rest = c.partition(key)
        if sep and (not head or head.endswith((" ", "; "))):
            return rest.split(";")[0].strip()
    return None


def check_forces_model(comments: Sequence[str], model: str | None, forces: str,
                 reader: str = "the monitor") -> None:
    """The forces' model (their header's ``model:``) against the monitor's: ``F / F_max`` of
    another model's muscles is off by the ratio of their strengths (a soleus of twice the
    strength read at twice its share), so a mismatch is refused; a header without the line
    (another tool's forces) is not checked."""
    from pathlib import Path

    from limb.errors import InputError
    from limb.model import default_model_dir

    theirs = estimate_header_value(comments, "model: ")
    if theirs is None:
        return
    try:
        t = default_model_dir().resolve() if theirs == "default limb" else Path(theirs).resolve()
        mine = Path(model).resolve() if model else default_model_dir().resolve()
    except OSError:
        return
    if t != mine:
        raise InputError(f"{forces} was estimated on the model {theirs} (its header), "
                         f"{reader} reads F_max from {model or 'the default limb'}: "
                         + (f"give --model {theirs}" if theirs != "default limb" else
                            "drop --model (the default limb)")
                         + " (F/F_max of another model's muscles is off by their strengths' "
                         "ratio)")
