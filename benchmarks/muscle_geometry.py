"""Benchmark: all muscles' lengths and coefficients C = -(dL/dq)^T at one configuration.

    OPENBLAS_NUM_THREADS=1 python benchmarks/muscle_geometry.py [--json] [--frames N]

Times ``MusclePaths.at(q)`` (kinematics + four-bar + all 43 muscles' lengths and the 6 x 43
coefficient matrix) at random configurations; median and p99 [us]. Side by side, when
``opensim`` is installed, OpenSim 4.6's ``computeMomentArm`` + ``getLength`` for the same matrix
on gait2392 (46 right-leg muscles x 6 coordinates), and the ratio. Target: p99 <= 100 us.
``compiled_*``: the same quantities by :class:`online.geometry.CompiledGeometry` (one compiled
call, no Pinocchio; the online tick's direct path).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import percentile, report  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--frames", type=int, default=5000)
    ap.add_argument("--opensim-frames", type=int, default=30)
    args = ap.parse_args()

    from limb.model import LimbModel, default_model_dir
    from limb.paths import MusclePaths

    model = LimbModel()
    paths = MusclePaths(model)
    rng = np.random.default_rng(0)
    Q = rng.uniform(model.ranges[:, 0], model.ranges[:, 1], size=(args.frames, model.n))
    for q in Q[:200]:
        paths.at(q)  # warm up (segment caches, allocator)
    times = []
    for q in Q:
        t0 = time.perf_counter()
        paths.at(q)
        times.append((time.perf_counter() - t0) * 1e6)
    out: dict[str, object] = {
        "muscles": paths.m,
        "coordinates": model.n,
        "limb_p50_us": statistics.median(times),
        "limb_p99_us": percentile(times, 99),
        "frames": args.frames,
    }
    # the compiled counterpart (online.geometry; what the online tick uses out of the band)
    from online.geometry import CompiledGeometry, GeometryArrays

    if GeometryArrays.supported(paths):
        cg = CompiledGeometry(paths)
        rows = [np.ascontiguousarray(q) for q in Q]
        for q in rows[:200]:
            cg.at(q)
        ct = []
        for q in rows:
            t0 = time.perf_counter()
            cg.at(q)
            ct.append((time.perf_counter() - t0) * 1e6)
        out["compiled_p50_us"] = statistics.median(ct)
        out["compiled_p99_us"] = percentile(ct, 99)
    try:
        from benchmarks.opensim_baseline import compute_moment_arm_times_ms, opensim_available
    except ImportError:  # pragma: no cover
        opensim_available = None  # type: ignore[assignment]
    if opensim_available is not None and opensim_available():
        osim = default_model_dir() / "source" / "gait2392_thelen2003muscle.osim"
        ot = compute_moment_arm_times_ms(osim, args.opensim_frames)
        out["opensim_p50_us"] = statistics.median(ot) * 1e3
        out["opensim_p99_us"] = percentile(ot, 99) * 1e3
        out["opensim_over_limb_p50"] = out["opensim_p50_us"] / out["limb_p50_us"]  # type: ignore[operator]
        if "compiled_p50_us" in out:
            out["opensim_over_compiled_p50"] = (out["opensim_p50_us"]  # type: ignore[operator]
                                                / out["compiled_p50_us"])
    else:
        out["opensim"] = "not installed (pip install opensim to add the baseline)"
    report(out, args.json, 24, ".1f")
    return 0


if __name__ == "__main__":
    sys.exit(main())
