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
                "step_closed_form_p50_us", "infeasible_p50_us", "infeasible_p99_us",
                "batch_dual_samples_per_s", "monitor_check_p99_us",
                "session_tick_monitor_p99_us", "direct_wrap_p50_us", "direct_wrap_p99_us",
                "direct_wrap_reference_p50_us"):
        assert d[key] > 0, key
    assert 0.5 < d["in_band_fraction"] <= 1.0  # the squat is mostly in the default band
    assert d["infeasible_fraction_flagged"] == 1.0  # x25 the foot force: every tick flagged
    assert "monitor_overhead_p99_us" in d and "monitor_overhead_p50_us" in d


def test_online_step_benchmark_walk_trial() -> None:
    d = _run("online_step.py", "--trial", "walk", "--samples", "200", "--batch-samples",
             "1000", "--no-opensim")
    assert d["trial"] == "walk" and 0.0 <= d["in_band_fraction"] <= 1.0
    for key in ("closed_form_p50_us", "dual_p50_us", "batch_samples_per_s", "direct_p50_us"):
        assert d[key] > 0, key


def test_muscle_geometry_benchmark_keys() -> None:
    d = _run("muscle_geometry.py", "--frames", "300", "--opensim-frames", "2")
    assert 0 < d["limb_p50_us"] <= d["limb_p99_us"]
    assert 0 < d["compiled_p50_us"] <= d["compiled_p99_us"]
    assert d["wrap_muscles"] == 3 and d["wrap_active_fraction"] > 0.2
    assert 0 < d["limb_wrap_p50_us"] and 0 < d["compiled_wrap_p50_us"] <= d["compiled_wrap_p99_us"]


def test_replay_benchmark_runs() -> None:
    d = _run("replay.py", "--hours", "0.002", "--no-realtime")
    assert d["ticks"] == 7200 and d["max_tick_us"] >= d["p99_us"] >= d["p50_us"] > 0
    flags = {int(k): v for k, v in d["flags"].items()}
    assert sum(flags.values()) == d["ticks"]
    assert any(k & 8 for k in flags) and any(k & 1 for k in flags)  # the heavy and NaN ticks
    # the per-window accounting of the loop's core: 7200 ticks are 71 whole windows of 100
    assert d["windows"] == 71 and 0 <= d["windows_with_irq"] <= d["windows"]
    assert 0 <= d["windows_with_steal"] <= d["windows"]
    assert 0 <= d["slow_ticks_with_irq"] <= d["ticks_over_1ms"]
    assert 0 <= d["slow_ticks_with_steal"] <= d["ticks_over_1ms"]


def test_replay_paced_accounts_for_its_waits() -> None:
    # 2 s paced at 1 kHz: the time spent spinning before the due times and ticking is
    # accounted for, so a stall can be told from the tick's own work
    d = _run("replay.py", "--hours", str(2 / 3600), "--paced", "--no-realtime")
    assert d["ticks"] == 2000 and d["paced"] and d["wall_s"] >= 1.99
    assert isinstance(d["latency_qos"], bool)
    assert 0 < d["tick_s"] < d["wall_s"] and 0 < d["spin_s"] < d["wall_s"]
    assert 0 <= d["spin_gaps_over_1ms"] and 0 <= d["late_wakes_over_1ms"] <= d["ticks"]
    assert d["stalls_per_tick_s"] == d["ticks_over_1ms"] / d["tick_s"]
    assert d["max_wake_late_us"] >= 0


def test_replay_alternates_the_latency_request() -> None:
    d = _run("replay.py", "--hours", str(2 / 3600), "--paced", "--no-realtime", "--qos-ab",
             "0.5")
    if not d["latency_qos"]:  # (no /dev/cpu_dma_latency, or not writable here)
        assert "qos_on" not in d
        return
    on, off = d["qos_on"], d["qos_off"]
    assert on["ticks"] + off["ticks"] == d["ticks"] == 2000 and on["ticks"] == 1000
    assert max(on["max_tick_us"], off["max_tick_us"]) == d["max_tick_us"]
    assert on["ticks_over_1ms"] + off["ticks_over_1ms"] == d["ticks_over_1ms"]


def test_inverse_dynamics_benchmark_runs() -> None:
    d = _run("inverse_dynamics.py", "--frames", "500")
    assert d["frames"] == 500 and d["compiled_us_per_frame"] > 0
    assert d["pinocchio_python_us_per_frame"] > d["compiled_one_thread_us_per_frame"]
    if d["biorbd"] is not None:  # the bioMod of the same chain gives Pinocchio's RNEA
        assert d["biorbd_max_abs_difference"] < 1e-8


def test_lsl_latency_benchmark_keys() -> None:
    import pytest

    pytest.importorskip("pylsl")
    d = _run("lsl_latency.py", "--seconds", "1", "--rates", "200", "--table", "none")
    assert d["lsl_200hz_answered"] == d["lsl_200hz_samples"] == 200
    assert d["lsl_200hz_in_order"] == 1.0
    assert 0 < d["lsl_200hz_latency_p50_ms"] <= d["lsl_200hz_latency_p99_ms"]


def test_tick_kernel_benchmark_keys() -> None:
    """The compiled tick alone and through Session.tick (both solvers)."""
    d = _run("tick_kernel.py", "--samples", "200")
    assert d["samples"] == 200
    for key in ("closed_form", "dual"):
        assert 0 < d[f"{key}_kernel_mean_us"] and 0 < d[f"{key}_session_p50_us"] \
            <= d[f"{key}_session_p99_us"], key


def test_tick_parts_benchmark_keys() -> None:
    """A part left out of the tick's source is found and timed (the edits still match)."""
    d = _run("tick_parts.py", "--samples", "100", "--parts", "no_checks")
    assert d["samples"] > 50 and d["full_us"] > 0 and d["no_checks_us"] > 0
    assert d["no_checks_cost_us"] == d["full_us"] - d["no_checks_us"]


def test_tick_parts_edits_all_match(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """Every part's edit still finds its text in the package's source (a renamed line would
    make the benchmark stop with a message, not time the wrong thing)."""
    import inspect

    monkeypatch.syspath_prepend(str(ROOT))
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", os.environ.get("OPENBLAS_NUM_THREADS", "1"))
    from benchmarks.tick_parts import PARTS

    for part, (module, name, edits) in PARTS.items():
        src = inspect.getsource(getattr(module, name).py_func)
        for old, _ in edits:
            assert old in src, (part, old[:40])
