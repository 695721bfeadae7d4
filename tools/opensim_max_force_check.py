#!/usr/bin/env python3
"""Check :func:`online.objective.thelen_max_force` against OpenSim's
``Muscle::calcInextensibleTendonActiveFiberForce(s, 1)`` (the maximum force OpenSim's static
optimisation uses with ``use_muscle_physiology``) on random states of a model.

Needs ``pip install opensim`` (tool only). Usage::

    python tools/opensim_max_force_check.py MODEL.osim [--states 40] [--seed 3]

Prints the largest relative difference over the right-leg muscles (43 in gait2392) and the
states (coordinates uniform in their ranges, speeds normal with 4 rad/s standard deviation:
shortening and lengthening, the extrapolated ends of Thelen's curve included), for muscles whose
force exceeds 1e-3 of their ``F_iso``.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from limb.errors import DependencyError
from limb.osim import load_osim
from online.objective import thelen_max_force

LEG = ("hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r", "ankle_angle_r",
       "subtalar_angle_r")


def main() -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", help="an .osim with Thelen2003Muscle muscles")
    ap.add_argument("--states", type=int, default=40)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    try:
        import opensim as osim  # noqa: PLC0415  (tool-only dependency)
    except ImportError as exc:
        raise DependencyError("this tool needs OpenSim: pip install opensim") from exc
    osim.Logger.setLevelString("error")
    m = osim.Model(args.model)
    s = m.initSystem()
    cs = m.getCoordinateSet()
    lm = load_osim(args.model)
    names = [n for n in lm.muscles if n.endswith("_r") and n not in ("ercspn_r", "intobl_r",
                                                                       "extobl_r")]
    rng = np.random.default_rng(args.seed)
    worst = 0.0
    for _ in range(args.states):
        for c in LEG:
            co = cs.get(c)
            co.setValue(s, rng.uniform(co.getRangeMin(), co.getRangeMax()), False)
            co.setSpeedValue(s, rng.normal(0.0, 4.0))
        m.assemble(s)
        m.realizeVelocity(s)
        for n in names:
            mu = m.getMuscles().get(n)
            me = lm.muscles[n]
            ref = mu.calcInextensibleTendonActiveFiberForce(s, 1.0)
            l0 = me.optimal_fiber_length
            h = l0 * math.sin(me.pennation_angle)
            got = thelen_max_force(
                mu.getLength(s), mu.getLengtheningSpeed(s), me.max_isometric_force, l0,
                me.tendon_slack_length, h, me.property("max_contraction_velocity", 10.0),
                me.property("KshapeActive", 0.45), me.property("Af", 0.25),
                me.property("Flen", 1.8), me.property("fv_linear_extrap_threshold", 0.95),
                max(0.01 * l0, h / math.sin(math.acos(0.1))))
            if ref > 1e-3 * me.max_isometric_force:
                worst = max(worst, abs(got / ref - 1.0))
    print(f"{len(names)} muscles x {args.states} states: largest relative difference "
          f"{worst:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
