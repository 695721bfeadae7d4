"""Benchmark: the Meshcat page of a 30 s squat (``limb view``): size, build and render time.

    OPENBLAS_NUM_THREADS=1 python benchmarks/limb_view.py [--json] [--repeats N] [--frames K]

A synthetic 30 s squat at 100 Hz (three 10 s cycles: knee 0 -> 90 deg, hip flexion 0 -> 70 deg,
ankle dorsiflexion 0 -> 25 deg), muscle activations from the closed-form estimator with a 300 N
foot force along the foot-to-hip line, subsampled to ``--frames`` (default 200) frames.
Measures: the HTML size [MB]; the time to build it
(:func:`limb.viz.limb_scene.write_limb_html`: kinematics, muscle paths, scene, encoding) [s],
median and p99 over ``--repeats``; and, when Chromium is installed, the wall time of one
headless screenshot of that page (:func:`limb.viz.browser.screenshot_html`, 1024 x 768,
3000 ms virtual-time budget) [s]. Baseline side by side: the same frames through the generic
:func:`limb.viz.scene.write_scene_html` (no four-bar links, constant tracks kept).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import report  # noqa: E402


def squat(model: object, duration: float = 30.0, rate: float = 100.0) -> np.ndarray:
    from limb.model import LimbModel

    assert isinstance(model, LimbModel)
    t = np.arange(int(duration * rate) + 1) / rate
    s = (1.0 - np.cos(2.0 * math.pi * t / 10.0)) / 2.0
    Q = np.tile(model.neutral(), (t.size, 1))
    Q[:, model.coordinate_index("hip_flexion")] = math.radians(70.0) * s
    Q[:, model.knee_index] = math.radians(90.0) * s
    Q[:, model.coordinate_index("ankle_dorsiflexion")] = math.radians(25.0) * s
    return Q


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args()

    from limb.model import LimbModel
    from limb.paths import MusclePaths
    from limb.viz import browser, limb_scene, scene
    from online.estimator import ForceEstimator

    model = LimbModel()
    paths = MusclePaths(model)
    Q = squat(model)
    sole, hip = [], []
    for q in Q:
        cfg = model.configuration(q)
        sole.append(cfg.body_placement("calcn_r").act(np.asarray(limb_scene.FOOT_POINT)))
        hip.append(cfg.body_placement("femur_r").translation.copy())
    P = np.array(sole)
    u = np.array(hip) - P
    F = 300.0 * u / np.linalg.norm(u, axis=1, keepdims=True)
    res = ForceEstimator(model).run(Q, F, P)
    act = res.activations
    out: dict[str, object] = {"rows": int(Q.shape[0]), "rate_hz": 100.0, "duration_s": 30.0}
    with tempfile.TemporaryDirectory() as tmp:
        page = Path(tmp) / "squat.html"
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            limb_scene.write_limb_html(page, model, Q, act, F, P, fps=100.0,
                                       max_frames=args.frames, paths=paths)
            times.append(time.perf_counter() - t0)
        fr = limb_scene.limb_frames(model, Q, act, F, P, fps=100.0, max_frames=args.frames,
                                    paths=paths)
        out["frames"] = len(fr.rows)
        out["html_MB"] = page.stat().st_size / 1e6
        out["build_p50_s"] = statistics.median(times)
        out["build_p99_s"] = float(np.percentile(times, 99))
        base = Path(tmp) / "baseline.html"
        bt = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            scene.write_scene_html(base, model.pin_model, limb_scene.visual_model(model),
                                   list(fr.q_full), fr.muscles, fr.arrows, fps=fr.fps)
            bt.append(time.perf_counter() - t0)
        out["baseline_html_MB"] = base.stat().st_size / 1e6
        out["baseline_build_p50_s"] = statistics.median(bt)
        if browser.find_chromium() is not None:
            t0 = time.perf_counter()
            browser.screenshot_html(page, Path(tmp) / "squat.png")
            out["screenshot_s"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            browser.screenshot_html(base, Path(tmp) / "baseline.png")
            out["baseline_screenshot_s"] = time.perf_counter() - t0
        else:
            out["screenshot"] = "no Chromium (apt-get install chromium)"
    report(out, args.json, 24, ".3f")
    return 0


if __name__ == "__main__":
    sys.exit(main())
