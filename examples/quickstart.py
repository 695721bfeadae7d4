"""The README's quick start: one control tick of the online estimator.

    python examples/quickstart.py

Builds the default coefficient table on first use (10-20 s; cached afterwards).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from limb import LimbModel, describe_flags  # noqa: E402
from offline_tables import default_table  # noqa: E402
from online import CoefficientTable, ForceEstimator  # noqa: E402


def main() -> None:
    model = LimbModel()  # gait2392-based right leg
    table = CoefficientTable.load(default_table(model), model)
    est = ForceEstimator(model, table, solver="qp")  # or "closed-form", "fusion"
    q = np.radians([48.0, 0, 0, 60.0, 18.0, 0])  # hip, knee, ankle ... [rad]
    force = np.array([20.0, 300.0, 0.0])  # robot force on the foot [N], world frame
    point = np.array([0.08, -0.84, 0.10])  # where it acts [m]
    for _ in range(3):  # the first tick compiles the kernels
        r = est.step(q, force, point)
    forces = dict(zip(est.names, r.forces, strict=True))
    print(f"vas_lat_r {forces['vas_lat_r']:.1f} N, soleus_r {forces['soleus_r']:.1f} N")
    print("knee contact normal {:.0f} N, tangential {:.0f} N, ACL {:.0f} N, PCL {:.0f} N"
          .format(*r.knee))
    print(f"max |residual| {np.abs(r.residual).max():.2e} N m, flags {describe_flags(r.flags)}, "
          f"{r.time_us:.0f} us")


if __name__ == "__main__":
    main()
