"""Benchmark: marker IK per frame for the right leg (online.ik.MarkerIK).

    OPENBLAS_NUM_THREADS=1 python benchmarks/marker_ik.py [--json] [--repeats N] [--data DIR]

Builds the subject01 limb (``subject01_simbody.osim`` of ``--data``, default
``tests/fixtures/subject01``) with its marker set, floating base, subtalar held at 0 by the IK
setup's coordinate task, marker weights from ``subject01_Setup_IK.xml``, and times
``MarkerIK.solve_frame`` on every frame of ``subject01_walk1.trc`` in the setup's time range
(0.5-2.5 s, 121 frames at 60 Hz), warm-started from the previous frame, ``--repeats`` passes.
Reported: median, p90 and p99 [us] of the warm-started frames, the cold first frame,
iterations, and the machine's 1-minute load average (other processes on the 2 cores inflate
the p99).
Side by side, when ``opensim`` is installed: OpenSim 4.6's InverseKinematicsTool on the same
trial and setup (``benchmarks.opensim_baseline.inverse_kinematics_ms_per_frame``: wall time of
``run()`` / frames, which includes file reading and writing; OpenSim's model has 23
coordinates and 31 markers). Target: median <= 200 us per frame.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import report  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[1])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--data", type=Path, default=ROOT / "tests" / "fixtures" / "subject01")
    args = ap.parse_args()

    from limb.io.trc import read_trc
    from limb.markers import model_marker_set, read_ik_setup
    from limb.model import LimbModel
    from offline_tables.model_build import build_model
    from online.ik import IKFlags, MarkerIK

    setup = read_ik_setup(args.data / "subject01_Setup_IK.xml")
    data = read_trc(args.data / "subject01_walk1.trc")
    with tempfile.TemporaryDirectory(prefix="limb_bench_ik_") as tmp:
        build_model(args.data / "subject01_simbody.osim", tmp)
        model = LimbModel(tmp, floating_base=True)
        ik = MarkerIK.from_setup(model, model_marker_set(tmp), setup)
    t = data.time
    sel = (t >= setup.time_range[0] - 1e-9) & (t <= setup.time_range[1] + 1e-9) \
        if setup.time_range else np.ones(t.shape, bool)
    idx = [data.names.index(n) for n in ik.marker_names]
    Y = data.positions[sel][:, idx]
    warm: list[float] = []
    cold: list[float] = []
    iters: list[int] = []
    bad = 0
    for _ in range(max(1, args.repeats)):
        ik.reset()
        for f in range(Y.shape[0]):
            t0 = time.perf_counter()
            fr = ik.solve_frame(Y[f])
            dt = (time.perf_counter() - t0) * 1e6
            (cold if f == 0 else warm).append(dt)
            iters.append(fr.iterations)
            bad += int(fr.flags & (IKFlags.NOT_CONVERGED | IKFlags.TOO_FEW_MARKERS) != 0)
    out: dict[str, object] = {
        "coordinates": model.n,
        "markers": len(ik.marker_names),
        "frames": int(Y.shape[0]),
        "repeats": args.repeats,
        "limb_p50_us": statistics.median(warm),
        "limb_p90_us": float(np.percentile(warm, 90)),
        "limb_p99_us": float(np.percentile(warm, 99)),
        "limb_cold_first_frame_us": statistics.median(cold),
        "iterations_p50": float(np.median(iters)),
        "iterations_max": int(max(iters)),
        "frames_flagged": bad,
        "load_average_1min": os.getloadavg()[0],
    }
    try:
        from benchmarks.opensim_baseline import inverse_kinematics_ms_per_frame, opensim_available
    except ImportError:  # pragma: no cover
        opensim_available = None  # type: ignore[assignment]
    if opensim_available is not None and opensim_available():
        ms = inverse_kinematics_ms_per_frame(args.data)
        out["opensim_ik_tool_us_per_frame"] = ms * 1e3
        out["opensim_over_limb_p50"] = ms * 1e3 / out["limb_p50_us"]  # type: ignore[operator]
    else:
        out["opensim"] = "not installed (pip install opensim to add the baseline)"
    report(out, args.json, 30, ".1f")
    return 0


if __name__ == "__main__":
    sys.exit(main())
