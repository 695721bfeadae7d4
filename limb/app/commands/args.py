"""Argument types the command modules share."""

from __future__ import annotations

import math

from limb.errors import OptionError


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
