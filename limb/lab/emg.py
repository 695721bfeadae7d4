"""Raw EMG channels of a C3D file -> normalised envelopes per muscle, on the marker frames.

The channels named in a channel -> muscle map (JSON ``{"EMG1": "tib_ant_r", ...}``, or
``{"channels": {...}}``) go through the ankle front end :func:`limb.ankle.emg.envelope`
(remove the mean, band-pass 20-450 Hz, full-wave rectify, low-pass 6 Hz, all zero-phase
Butterworth of order 4) and are normalised:

    e = envelope / max        max = the peak envelope of an MVC trial's same channel
                              (``mvc``: :func:`limb.ankle.emg.mvc_maximum`), else the trial's
                              own peak (then every channel peaks at 1; the report says which)

The envelope (band-limited to a few hertz) is sampled at the marker frames' times by linear
interpolation, so the ``.sto`` shares the time column of the markers and the IK.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from limb.ankle.emg import BAND_HZ, ENVELOPE_HZ, envelope, mvc_maximum
from limb.errors import DataFileError, InputError, ModelFileError
from limb.io.c3d import C3DData

__all__ = ["EmgEnvelopes", "emg_envelopes", "read_emg_map"]

FloatArray = NDArray[np.float64]


def read_emg_map(path: str | Path) -> dict[str, str]:
    """Channel -> muscle map from JSON (:class:`ModelFileError` if absent or malformed)."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except FileNotFoundError:
        raise ModelFileError(f"{p}: no EMG map file") from None
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{p}: malformed JSON at line {exc.lineno}: {exc.msg}") from None
    if isinstance(d, dict) and isinstance(d.get("channels"), dict):
        d = d["channels"]
    if not isinstance(d, dict) or not d or not all(
            isinstance(k, str) and isinstance(v, str) and v.strip() for k, v in d.items()):
        raise ModelFileError(f"{p}: an EMG map must be a non-empty JSON object channel -> "
                             "muscle name, e.g. {\"EMG1\": \"tib_ant_r\"}")
    muscles = list(d.values())
    dup = sorted({m for m in muscles if muscles.count(m) > 1})
    if dup:
        raise ModelFileError(f"{p}: muscles mapped from more than one channel: {', '.join(dup)}")
    return {k: v.strip() for k, v in d.items()}


@dataclass(frozen=True, eq=False)
class EmgEnvelopes:
    """Normalised envelopes ``values`` (n, m) [-] of the ``muscles`` at ``time`` (n,) [s],
    from the analog ``channels``; ``maxima`` (m,) [channel unit] divided by; ``normalisation``
    says to what; ``rate`` [Hz] of the analog channels."""

    time: FloatArray
    muscles: tuple[str, ...]
    channels: tuple[str, ...]
    values: FloatArray
    maxima: FloatArray
    normalisation: str
    rate: float

    def lines(self) -> list[str]:
        out = [f"EMG: {len(self.muscles)} channels at {self.rate:g} Hz, band-pass "
               f"{BAND_HZ[0]:g}-{BAND_HZ[1]:g} Hz, rectified, low-pass {ENVELOPE_HZ:g} Hz, "
               f"normalised to {self.normalisation}"]
        out += [f"  {c} -> {m}: max {mx:.4g}" for c, m, mx in
                zip(self.channels, self.muscles, self.maxima, strict=True)]
        return out


def emg_envelopes(c3d: C3DData, channel_map: Mapping[str, str], times: FloatArray, *,
                  mvc: C3DData | None = None) -> EmgEnvelopes:
    """Envelopes of the mapped channels of ``c3d`` at ``times`` [s] (module doc).

    Raises :class:`DataFileError` naming the missing channels (and the file's), or when the
    file has no analog rate."""
    chans = list(channel_map)
    missing = [ch for ch in chans if ch not in c3d.analogs]
    if missing:
        raise DataFileError(f"{c3d.source}: EMG channels {', '.join(missing)} are not in the "
                            f"file; its analog channels are: {', '.join(c3d.analogs) or 'none'}")
    rate = c3d.analog_rate
    if not rate > 0:
        raise DataFileError(f"{c3d.source}: ANALOG:RATE = {rate!r} Hz must be > 0 for EMG")
    raw = np.column_stack([c3d.analogs[ch] for ch in chans])
    env = envelope(raw, rate)
    if mvc is not None:
        lacking = [ch for ch in chans if ch not in mvc.analogs]
        if lacking:
            raise DataFileError(f"{mvc.source}: the MVC trial lacks EMG channels "
                                f"{', '.join(lacking)}; it has: {', '.join(mvc.analogs)}")
        mx = np.atleast_1d(np.asarray(mvc_maximum(
            np.column_stack([mvc.analogs[ch] for ch in chans]), mvc.analog_rate), dtype=float))
        how = f"the MVC trial {Path(mvc.source).name} (its peak envelope per channel)"
    else:
        mx = np.max(env, axis=0)
        how = "the trial's own peak per channel (no MVC trial given)"
    if not np.all(mx > 0):
        bad = [ch for ch, m in zip(chans, mx, strict=True) if not m > 0]
        raise InputError(f"EMG channels {', '.join(bad)} have a zero envelope: nothing to "
                         "normalise by")
    t0 = float(c3d.markers.time[0]) if c3d.markers.time.size else 0.0
    t_a = t0 + np.arange(raw.shape[0]) / rate  # as read_c3d's analog time
    vals = np.column_stack([np.interp(times, t_a, np.maximum(env[:, j], 0.0) / mx[j])
                            for j in range(len(chans))])
    return EmgEnvelopes(np.asarray(times, dtype=float), tuple(channel_map[c] for c in chans),
                        tuple(chans), vals, mx, how, rate)
