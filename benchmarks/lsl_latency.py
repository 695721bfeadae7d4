"""Benchmark: end-to-end latency of ``limb stream`` over Lab Streaming Layer on this machine.

    OPENBLAS_NUM_THREADS=1 python benchmarks/lsl_latency.py [--json] [--seconds S]
        [--rates 1000,100] [--table default|none]

Three processes on localhost (LSL ``--local``: discovery on 127.0.0.1): ``limb stream --replay``
plays the bundled 6 kg squat resampled to each rate (1 kHz, 100 Hz); ``limb stream --in ...
--out ...`` answers it (closed form, the default table unless ``--table none``, the example
patient profile's monitor); this script's inlet reads the answers. Per rate:

- ``lsl_<rate>hz_latency_p50_ms``, ``_p99_ms``: the answer's LSL time stamp (the stream
  process's clock when it pushed) minus the input sample's time stamp (the replay's clock when
  it pushed, as the stream process's inlet mapped it with LSL's clock offsets): input
  timestamp to output timestamp;
- ``lsl_<rate>hz_arrival_p50_ms``, ``_p99_ms``: this inlet's clock on receipt minus the input
  time stamp (one more LSL hop);
- ``lsl_<rate>hz_samples``, ``_answered``, ``_in_order``: every sample once and in order.

The machine is shared (2 cores, three Python processes here): the numbers include its load.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import uuid  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import p50_p99, report  # noqa: E402


def one_rate(rate: float, seconds: float, table: str, folder: Path) -> dict[str, float]:
    from limb.app.stream import lsl, output_channels
    from limb.model import LimbModel
    from online.monitor import example_profile, save_profile

    squat = ROOT / "limb" / "data" / "squat"
    n = int(rate * seconds)
    tag = uuid.uuid4().hex[:8]
    src, dst = f"limb-bench-in-{tag}", f"limb-bench-out-{tag}"
    profile = folder / "profile.json"
    save_profile(profile, example_profile())
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    base = [sys.executable, "-m", "limb.cli", "stream", "--local", "--wait", "120"]
    stream_args = ["--in", src, "--out", dst, "--samples", str(n), "--profile", str(profile)]
    if table != "none":
        stream_args += ["--table", table]
    logs = [open(folder / f"{k}-{int(rate)}.log", "wb") for k in ("replay", "stream")]
    procs = [subprocess.Popen(base + ["--replay", str(squat / "squat_6kg_ik.mot"),
                                      "--external-loads", str(squat / "squat_6kg_loads.mot"),
                                      "--out", src, "--rate", str(rate), "--samples", str(n),
                                      "--repeat"], stdout=logs[0], stderr=subprocess.STDOUT,
                              env=env),
             subprocess.Popen(base + stream_args, stdout=logs[1], stderr=subprocess.STDOUT,
                              env=env)]
    try:
        pylsl = lsl(local=True)
        found = pylsl.resolve_byprop("name", dst, 1, 120.0)
        if not found:
            raise RuntimeError("the stream process did not start: "
                               + (folder / f"stream-{int(rate)}.log").read_text())
        inlet = pylsl.StreamInlet(found[0], processing_flags=pylsl.proc_clocksync,
                                  as_numpy=True, max_buflen=60)
        inlet.time_correction(timeout=30.0)
        inlet.open_stream(timeout=30.0)
        col = [c[0] for c in output_channels(LimbModel().muscles.names)].index(
            "input_timestamp_s")
        t_in, t_out, t_arr = [], [], []
        clock = pylsl.local_clock
        deadline = time.monotonic() + seconds * 3 + 60
        while len(t_in) < n and time.monotonic() < deadline:
            x, ts = inlet.pull_sample(timeout=1.0)
            if ts is not None:
                t_arr.append(clock())
                t_out.append(ts)
                t_in.append(x[col])
    finally:
        for p in procs:
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
        for f in logs:
            f.close()
    a_in, a_out, a_arr = np.array(t_in), np.array(t_out), np.array(t_arr)
    key = f"lsl_{int(rate)}hz"
    out: dict[str, float] = {f"{key}_samples": float(n), f"{key}_answered": float(a_in.size),
                             f"{key}_in_order": float(bool(np.all(np.diff(a_in) > 0)))}
    if a_in.size:
        out[f"{key}_latency_p50_ms"], out[f"{key}_latency_p99_ms"] = p50_p99(
            (a_out - a_in) * 1e3)
        out[f"{key}_arrival_p50_ms"], out[f"{key}_arrival_p99_ms"] = p50_p99(
            (a_arr - a_in) * 1e3)
        out[f"{key}_latency_max_ms"] = float(np.max(a_out - a_in) * 1e3)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seconds", type=float, default=10.0, help="per rate [s]")
    ap.add_argument("--rates", default="1000,100", help="comma-separated rates [Hz]")
    ap.add_argument("--table", default="default", help="'default', a table file or 'none'")
    args = ap.parse_args()
    out: dict[str, object] = {"seconds_per_rate": args.seconds, "table": args.table}
    with tempfile.TemporaryDirectory() as tmp:
        for r in args.rates.split(","):
            out.update(one_rate(float(r), args.seconds, args.table, Path(tmp)))
    report(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
