#!/usr/bin/env python3
"""Derive the built-in gait envelope (``offline_tables.band.GENERIC_GAIT``) from the bundled
level-walking trials.

Usage::

    python tools/make_gait_band.py [--step 5] [--window 5] [--margin 5] [--knee-margin 5]

Reads OpenSim subject01 walk1 (``tests/fixtures/subject01/subject01_walk1_ik.mot``) and
CEINMS-RT subject 06 walk36 at 19-39 s (``limb/data/ceinmsrt_subj06/walk36_knee/ik.sto``),
fits :func:`offline_tables.band.fit_envelope` (angles in degrees on the command line) and
prints the ``GENERIC_GAIT`` literal, rounded outwards to 0.1 deg (``lo`` down, ``hi`` up), to
paste into ``offline_tables/band.py``. ``tests/test_band.py`` checks that the literal contains
the envelope this script computes.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TRIALS = ("tests/fixtures/subject01/subject01_walk1_ik.mot",
          "limb/data/ceinmsrt_subj06/walk36_knee/ik.sto")


def envelope(step: float, window: float, margin: float, knee_margin: float):  # type: ignore[no-untyped-def]
    """The envelope of :data:`TRIALS` (settings in degrees)."""
    from offline_tables.band import envelope_from_trials

    return envelope_from_trials([ROOT / t for t in TRIALS], step=math.radians(step),
                                window=math.radians(window), margin=math.radians(margin),
                                knee_margin=math.radians(knee_margin),
                                source=" + ".join(Path(t).name for t in TRIALS))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step", type=float, default=5.0)
    ap.add_argument("--window", type=float, default=5.0)
    ap.add_argument("--margin", type=float, default=5.0)
    ap.add_argument("--knee-margin", type=float, default=5.0)
    a = ap.parse_args()
    env = envelope(a.step, a.window, a.margin, a.knee_margin)
    coords = [j for j in range(env.n) if j != env.knee_index]
    lo = np.floor(np.degrees(env.lo[:, coords]) * 10.0 - 1e-6) / 10.0
    hi = np.ceil(np.degrees(env.hi[:, coords]) * 10.0 + 1e-6) / 10.0
    knee = np.round(np.degrees(env.theta), 6)
    knee[0] = math.floor(knee[0] * 100.0) / 100.0  # the knee range rounded outwards too
    knee[-1] = math.ceil(knee[-1] * 100.0) / 100.0

    def rows(x: np.ndarray) -> str:
        return ",\n".join("        [" + ", ".join(f"{v:.1f}" for v in r) + "]" for r in x)

    print("GENERIC_GAIT: dict[str, Any] = {")
    print("    \"knee_deg\": [" + ", ".join(f"{v:g}" for v in knee) + "],")
    print("    \"lo_deg\": [\n" + rows(lo) + ",\n    ],")
    print("    \"hi_deg\": [\n" + rows(hi) + ",\n    ],")
    print(f"    \"settings\": {{\"step_deg\": {a.step:g}, \"window_deg\": {a.window:g}, "
          f"\"margin_deg\": {a.margin:g}, \"knee_margin_deg\": {a.knee_margin:g},")
    print("                 \"trials\": [" + ",\n                            ".join(
        f"\"{t}\"" for t in TRIALS) + "],")
    print("                 \"tool\": \"tools/make_gait_band.py\"},")
    print("}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
