"""OpenSim 4.6 baselines for limb's benchmarks (moment arms, static optimisation, IK).

Importable without OpenSim: nothing imports ``opensim`` at module level; call
:func:`opensim_available` first and skip the OpenSim column when it returns False
(``pip install opensim`` to enable it; it is not a dependency of limb).

Benchmarks must not read the shared data folder, so every function takes the model or data
paths as arguments; the committed copies are ``tests/fixtures/subject01/`` (subject01 walk, scaled
model) and the gait2392 model given to ``tools/opensim_reference.py``.

All timings are wall-clock ``time.perf_counter`` in milliseconds per frame. Run with
``OPENBLAS_NUM_THREADS=1`` like every other benchmark. OpenSim's console logging is set to
``error`` while timing (``log_level``), so that printing is not what is measured and a
benchmark's ``--json`` output stays JSON (at ``warn`` OpenSim prints a line per missing
``.vtp`` mesh to standard output).

Example::

    from benchmarks.opensim_baseline import opensim_available, compute_moment_arm_ms_per_frame
    if opensim_available():
        print(compute_moment_arm_ms_per_frame("gait2392_thelen2003muscle.osim"))
"""

from __future__ import annotations

import importlib.util
import math
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from limb.errors import DataFileError, DependencyError, InputError, SolverError

__all__ = [
    "RIGHT_LEG_COORDINATES",
    "compute_moment_arm_ms_per_frame",
    "compute_moment_arm_times_ms",
    "inverse_kinematics_ms_per_frame",
    "opensim_available",
    "static_optimization_ms_per_frame",
]

RIGHT_LEG_COORDINATES: tuple[tuple[str, float, float], ...] = (
    # OpenSim name, lower, upper [rad] of the random configurations (limb sweep ranges)
    ("hip_flexion_r", math.radians(-30.0), math.radians(90.0)),
    ("hip_adduction_r", math.radians(-30.0), math.radians(20.0)),
    ("hip_rotation_r", math.radians(-30.0), math.radians(30.0)),
    ("knee_angle_r", math.radians(-120.0) + 1e-8, 0.0),
    ("ankle_angle_r", math.radians(-30.0), math.radians(30.0)),
    ("subtalar_angle_r", math.radians(-20.0), math.radians(20.0)),
)


def opensim_available() -> bool:
    """True if ``import opensim`` works in this interpreter."""
    if importlib.util.find_spec("opensim") is None:
        return False
    try:
        import opensim  # noqa: F401, PLC0415
    except ImportError:
        return False
    return True


def _opensim(log_level: str) -> Any:
    try:
        import opensim  # noqa: PLC0415  (optional dependency)
    except ImportError as exc:
        raise DependencyError("the OpenSim baseline needs OpenSim: pip install opensim") from exc
    opensim.Logger.removeFileSink()  # no opensim.log in the working directory
    opensim.Logger.setLevelString(log_level)
    return opensim


def compute_moment_arm_times_ms(
    osim_path: str | Path, n_frames: int = 20, seed: int = 0, log_level: str = "error"
) -> list[float]:
    """Per-frame times [ms] of OpenSim's full right-leg moment-arm matrix.

    One frame = set the six right-leg coordinates (hip flexion/adduction/rotation, knee, ankle,
    subtalar) to a random configuration (``numpy.random.default_rng(seed)``, uniform in the limb
    sweep ranges), ``realizePosition``, then ``getLength`` of every muscle whose name ends in
    ``_r`` and ``computeMomentArm(state, coordinate)`` for every such muscle and each of the six
    coordinates (46 x 6 for gait2392). Model loading and one warm-up frame are not timed.
    """
    if n_frames < 1:
        raise InputError(f"n_frames = {n_frames} must be >= 1")
    osim = _opensim(log_level)
    model = osim.Model(str(osim_path))
    state = model.initSystem()
    cs = model.getCoordinateSet()
    coords = [cs.get(name) for name, _, _ in RIGHT_LEG_COORDINATES]
    all_muscles = model.getMuscles()
    muscles = [all_muscles.get(i) for i in range(all_muscles.getSize())]
    muscles = [m for m in muscles if m.getName().endswith("_r")]
    rng = np.random.default_rng(seed)
    lows = np.array([lo for _, lo, _ in RIGHT_LEG_COORDINATES])
    highs = np.array([hi for _, _, hi in RIGHT_LEG_COORDINATES])
    q = rng.uniform(lows, highs, size=(n_frames + 1, len(coords)))
    times = []
    sink = 0.0
    for k in range(n_frames + 1):
        start = time.perf_counter()
        for c, v in zip(coords, q[k], strict=True):
            c.setValue(state, float(v), False)
        model.realizePosition(state)
        for m in muscles:
            sink += m.getLength(state)
            for c in coords:
                sink += m.computeMomentArm(state, c)
        elapsed = time.perf_counter() - start
        if k > 0:  # frame 0 is the warm-up
            times.append(1e3 * elapsed)
    if not math.isfinite(sink):
        raise SolverError("OpenSim returned a non-finite length or moment arm")
    return times


def compute_moment_arm_ms_per_frame(osim_path: str | Path, n_frames: int = 20) -> float:
    """Median time [ms] per frame of :func:`compute_moment_arm_times_ms`."""
    return statistics.median(compute_moment_arm_times_ms(osim_path, n_frames))


def _so_tool() -> ModuleType:
    """``tools/opensim_static_optimization.py`` loaded from this checkout."""
    path = Path(__file__).resolve().parents[1] / "tools" / "opensim_static_optimization.py"
    spec = importlib.util.spec_from_file_location("limb_tools_opensim_so", path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _copy_inputs(data_dir: Path, work: Path, inputs: tuple[str, ...]) -> None:
    for name in inputs:
        src = data_dir / name
        if not src.is_file():
            raise DataFileError(f"{src} is missing; data_dir must hold {', '.join(inputs)}")
        shutil.copy(src, work / name)


def static_optimization_ms_per_frame(
    data_dir: str | Path,
    t0: float = 0.5,
    t1: float = 1.6,
    use_muscle_physiology: bool = True,
    log_level: str = "error",
) -> float:
    """Time [ms] per frame of OpenSim's AnalyzeTool + StaticOptimization on subject01 walk1.

    ``data_dir`` holds OpenSim's subject01 example (e.g. ``tests/fixtures/subject01``). The
    setup is the one of ``tools/opensim_static_optimization.py`` (reserve CoordinateActuators
    on every coordinate, IK coordinates low-pass 6 Hz, GRF external loads, activation exponent
    2, ``use_muscle_physiology`` as given). Measured: wall time of ``AnalyzeTool.run()``
    (which includes the tool's own set-up: model initialisation, loading the loads, filtering)
    divided by the number of frames solved.
    """
    _opensim(log_level)
    so = _so_tool()
    with tempfile.TemporaryDirectory(prefix="limb_bench_so_") as tmp:
        work = Path(tmp)
        _copy_inputs(Path(data_dir), work, so.INPUTS)
        _, _, elapsed, n = so.run_static_optimization(
            work, t0, t1, use_muscle_physiology, "bench"
        )
    return 1e3 * float(elapsed) / int(n)


def inverse_kinematics_ms_per_frame(data_dir: str | Path, log_level: str = "error") -> float:
    """Time [ms] per frame of OpenSim's InverseKinematicsTool with ``subject01_Setup_IK.xml`` on
    ``subject01_walk1.trc`` (time range of the setup, 0.5-2.5 s, 121 frames) from ``data_dir``.
    Measured: wall time of ``InverseKinematicsTool.run()`` divided by the frames written."""
    _opensim(log_level)
    so = _so_tool()
    with tempfile.TemporaryDirectory(prefix="limb_bench_ik_") as tmp:
        work = Path(tmp)
        _copy_inputs(Path(data_dir), work, so.INPUTS)
        _, elapsed, n = so.run_inverse_kinematics(work)
    return 1e3 * float(elapsed) / int(n)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="OpenSim baselines [ms/frame]")
    ap.add_argument("osim", type=Path, help="gait2392_thelen2003muscle.osim")
    ap.add_argument("data", type=Path, help="subject01 folder, e.g. tests/fixtures/subject01")
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args()
    if not opensim_available():
        raise SystemExit("opensim is not installed: pip install opensim")
    t = compute_moment_arm_times_ms(args.osim, args.frames)
    print(f"moment arms + lengths (46 x 6): median {statistics.median(t):.3f} ms, "
          f"p99 {float(np.percentile(t, 99)):.3f} ms over {len(t)} frames")
    print(f"static optimisation: {static_optimization_ms_per_frame(args.data):.2f} ms/frame")
    print("static optimisation, no muscle physiology: "
          f"{static_optimization_ms_per_frame(args.data, use_muscle_physiology=False):.2f} "
          "ms/frame")
    print(f"inverse kinematics: {inverse_kinematics_ms_per_frame(args.data):.2f} ms/frame")
