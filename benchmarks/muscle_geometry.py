"""Benchmark: all muscles' lengths and coefficients C = -(dL/dq)^T at one configuration.

    OPENBLAS_NUM_THREADS=1 python benchmarks/muscle_geometry.py [--json] [--frames N]
        [--model DIR]

Times ``MusclePaths.at(q)`` (kinematics + four-bar + all 43 muscles' lengths and the 6 x 43
coefficient matrix) at random configurations; median and p99 [us]. Side by side, when
``opensim`` is installed, OpenSim 4.6's ``computeMomentArm`` + ``getLength`` for the same matrix
on gait2392 (46 right-leg muscles x 6 coordinates), and the ratio. Target: p99 <= 100 us.
``compiled_*``: the same quantities by :class:`online.geometry.CompiledGeometry` (one compiled
call, no Pinocchio; the online tick's direct path).

Wrapping (``*_wrap_*``): the same two timings on a model whose paths wrap, ``--model DIR`` (a
model folder) or by default gait2392 with the OpenSim-checked wraps of
``tests/fixtures/wrapping`` (a cylinder for ``vas_int_r`` and ``rect_fem_r``, a sphere for
``med_gas_r``): ``limb_wrap_*`` by ``MusclePaths.at`` (``limb.wrapping`` on Pinocchio),
``compiled_wrap_*`` by the compiled geometry (``online.wrap_kernels``); ``wrap_active_fraction``
is the fraction of the configurations where at least one wrap is on. Target: compiled p99 <= 25
us.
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


def _times(f, rows: list[np.ndarray]) -> list[float]:  # type: ignore[no-untyped-def]
    """Per-call wall times [us] of ``f(q)`` over ``rows`` (after 200 warm-up calls)."""
    for q in rows[:200]:
        f(q)
    ts = []
    for q in rows:
        t0 = time.perf_counter()
        f(q)
        ts.append((time.perf_counter() - t0) * 1e6)
    return ts


def wrap_timings(folder: str | None, frames: int) -> dict[str, object]:
    """The ``*_wrap_*`` keys (module documentation)."""
    import tempfile

    from benchmarks.common import wrapping_model
    from limb.model import LimbModel
    from limb.muscleset import MuscleSet
    from limb.osim import Muscle
    from limb.paths import MusclePaths
    from online.geometry import CompiledGeometry, GeometryArrays

    with tempfile.TemporaryDirectory() as tmp:
        model = LimbModel(folder) if folder else wrapping_model(tmp)
    paths = MusclePaths(model)
    wrapped = [k for k, m in enumerate(paths.muscles.muscles) if m.wraps]
    out: dict[str, object] = {"wrap_model": folder or "gait2392 + tests/fixtures/wrapping",
                              "wrap_muscles": len(wrapped)}
    if not wrapped:
        return out
    bare = MusclePaths(model, MuscleSet(tuple(Muscle(*[getattr(m, f) for f in (
        "name", "kind", "max_isometric_force", "optimal_fiber_length", "tendon_slack_length",
        "pennation_angle", "points")], ()) for m in paths.muscles.muscles), ()))
    rng = np.random.default_rng(1)
    Q = rng.uniform(model.ranges[:, 0], model.ranges[:, 1], size=(frames, model.n))
    rows = [np.ascontiguousarray(q) for q in Q]
    on = [bool(np.any(paths.at(q).lengths[wrapped] > bare.at(q).lengths[wrapped] + 1e-6))
          for q in rows[:500]]
    out["wrap_active_fraction"] = float(np.mean(on))
    ts = _times(paths.at, rows)
    out["limb_wrap_p50_us"], out["limb_wrap_p99_us"] = statistics.median(ts), percentile(ts, 99)
    if GeometryArrays.supported(paths):
        cg = CompiledGeometry(paths)
        ct = _times(cg.at, rows)
        out["compiled_wrap_p50_us"] = statistics.median(ct)
        out["compiled_wrap_p99_us"] = percentile(ct, 99)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--frames", type=int, default=5000)
    ap.add_argument("--opensim-frames", type=int, default=30)
    ap.add_argument("--model", default=None,
                    help="model folder for the *_wrap_* keys (default: gait2392 with the wraps "
                    "of tests/fixtures/wrapping)")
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
    out.update(wrap_timings(args.model, args.frames))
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
