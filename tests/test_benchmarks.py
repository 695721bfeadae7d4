"""The benchmark scripts run (smoke tests on a few samples; their numbers are not asserted,
only that they are produced and that the backends agree)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: str) -> dict[str, float]:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), "--json", *args],
                         capture_output=True, text=True, env=env, timeout=900, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_qp_backends_benchmark_runs_and_backends_agree() -> None:
    d = _run("qp_backends.py", "--samples", "150")
    assert d["problems"] > 100
    for key in ("dual", "daqp", "proxqp", "prox_default", "prox_sparse", "prox_equality_only",
                "prox_support_only"):
        assert 0 < d[f"{key}_p50_us"] <= d[f"{key}_p99_us"]
    assert d["max_abs_activation_difference_dual"] < 1e-6
    assert d["max_abs_activation_difference_proxqp"] < 1e-6
    assert d["max_abs_activation_difference_prox_support_only"] < 1e-6
    assert 0 < d["prox_support_only_mean_muscles"] < d["muscles"]
    assert 0 < d["prox_default_inside_solve_p50_us"] <= d["prox_default_p50_us"]


def test_online_step_benchmark_keys() -> None:
    d = _run("online_step.py", "--samples", "300", "--batch-samples", "2000", "--no-opensim")
    for key in ("closed_form_p50_us", "closed_form_p99_us", "qp_p50_us", "qp_p99_us",
                "batch_samples_per_s", "direct_p50_us", "slsqp_p50_us", "dual_p50_us",
                "dual_p99_us", "daqp_p50_us", "dynamic_p50_us", "dynamic_p99_us",
                "monitor_check_p99_us", "session_tick_monitor_p99_us"):
        assert d[key] > 0, key
    assert "monitor_overhead_p99_us" in d and "monitor_overhead_p50_us" in d


def test_muscle_geometry_benchmark_keys() -> None:
    d = _run("muscle_geometry.py", "--frames", "300", "--opensim-frames", "2")
    assert 0 < d["limb_p50_us"] <= d["limb_p99_us"]
    assert 0 < d["compiled_p50_us"] <= d["compiled_p99_us"]


def test_lsl_latency_benchmark_keys() -> None:
    import pytest

    pytest.importorskip("pylsl")
    d = _run("lsl_latency.py", "--seconds", "1", "--rates", "200", "--table", "none")
    assert d["lsl_200hz_answered"] == d["lsl_200hz_samples"] == 200
    assert d["lsl_200hz_in_order"] == 1.0
    assert 0 < d["lsl_200hz_latency_p50_ms"] <= d["lsl_200hz_latency_p99_ms"]
