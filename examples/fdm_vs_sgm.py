"""FDM vs SGM on the synthetic slow squats (the 2022 paper's Table 3), per load condition.

    python examples/fdm_vs_sgm.py [--data DIR] [--cutoff-hz 3]

Two squats of ``limb/data/squat/`` (``examples/make_squat.py``), each at 0, 6 and 12 kg:

- ``closed``: ``squat_closed_<L>kg_*.mot``, the paper's protocol: the foot on a force plate,
  the pelvis moving (floating base). The leg's segments move little, and the inertia is
  small (the paper: SEM 0.042 % of the range).
- ``press``: ``squat_<L>kg_*.mot``, the robot leg press: the pelvis fixed, the robot moving
  the foot by about half a metre every 5 s. The shank and foot carry the robot's motion, so
  their inertia is about ten times larger.

For each trial: the knee's generalized muscle force by the full dynamic model
(FDM: inertia from the low-passed coordinates' spline derivatives, gravity, external load), the
static geometric model (SGM: gravity and external load) and the purely geometric model (PGM:
external load only), on the same filtered coordinates; agreement with the FDM by ICC(A,1) and
SEM as % of the pooled range (:func:`limb.stats.agreement`). The default cutoff is 3 Hz: the
squat's motion lies below 1 Hz (0.2 Hz repetitions), and at 6 Hz (OpenSim's gait setting) the
0.2 deg measurement noise, differentiated twice, triples the apparent inertia; both are printed.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

from limb.io.loads import loads_from_columns
from limb.io.storage import read_storage
from limb.squat import LOADS_KG
from online.trial import fdm_vs_sgm

DATA = Path(__file__).resolve().parents[1] / "limb" / "data" / "squat"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--cutoff-hz", type=float, nargs="+", default=[3.0, 6.0])
    args = ap.parse_args()
    print(f"{'squat':7s} {'trial':8s} {'cutoff':>7s} {'n':>5s} {'range Nm':>9s} {'ICC SGM':>9s} "
          f"{'SEM% SGM':>9s} {'ICC PGM':>9s} {'SEM% PGM':>9s} {'max|FDM-SGM| Nm':>16s}")
    squats = (("closed", "squat_closed_"), ("press", "squat_"))
    for (kind, prefix), load in itertools.product(squats, LOADS_KG):
        tag = f"{load:g}kg"
        kin = read_storage(args.data / f"{prefix}{tag}_ik.mot")
        loads = loads_from_columns(read_storage(args.data / f"{prefix}{tag}_loads.mot"))
        for fc in args.cutoff_hz:
            r = fdm_vs_sgm(kin, loads, cutoff_hz=fc)
            s, p = r.sgm_agreement, r.pgm_agreement
            print(f"{kind:7s} {tag:8s} {fc:6.1f}  {s.n:5d} {s.value_range:9.1f} {s.icc:9.6f} "
                  f"{s.sem_percent:9.3f} {p.icc:9.5f} {p.sem_percent:9.3f} "
                  f"{abs(r.fdm - r.sgm).max():16.2f}")
    print("ICC(A,1); SEM = SD_pooled sqrt(1 - ICC), % of the range of the FDM and the other "
          "model pooled")


if __name__ == "__main__":
    main()
