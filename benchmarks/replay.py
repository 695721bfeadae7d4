"""Benchmark: the longest tick of a long replay (no tick over 1 ms).

    OPENBLAS_NUM_THREADS=1 python benchmarks/replay.py [--json] [--hours 1] [--rate-hz 1000]
        [--solver dual] [--paced]

Replays ``hours`` of samples at ``rate_hz`` (3.6 million ticks for the default hour at 1 kHz)
through :meth:`online.session.Session.tick`, as a control loop runs it: the session's own sample
filled in place, the garbage collector frozen after set-up (``gc.freeze()``, then disabled),
the thread pinned to one core and, where permitted, given the SCHED_FIFO real-time policy (as
a robot controller's loop; ``--no-realtime``: the default scheduler, which on a shared machine
hands the core to other processes for ~4 ms slices). The workload cycles through the
bundled squats (0, 6, 12 kg), with a heavy-load stretch every 10 s (the foot force x25:
ticks no muscle forces can meet, the least-residual fallback) and a non-finite sample every
5 s (the flagged path).

By default the ticks run back to back (``--paced`` waits for each sample's due time, sleeping
until 0.2 ms before it, as a controller's loop does; it takes the replayed wall-clock time;
the environment variable ``LIMB_REPLAY_SPIN_S`` sets that spin margin [s]).
Back to back, a SCHED_FIFO loop is busy 100 % of the time and Linux's real-time throttling
(``sched_rt_runtime_us``: 95 % of each second) stops it for ~50 ms once a second: the paced
run is the one that measures what a 1 kHz controller sees. Reported: ``ticks``,
``max_tick_us`` (the longest), ``p50``/``p99``/``p99_99`` [us], ``ticks_over_1ms``, the flag
counts, and the wall time.

Where a long tick's time went: around every tick the thread's own CPU time is read too
(``time.thread_time``, outside the timed window). ``max_tick_cpu_us`` is the longest CPU time
of a tick and ``ticks_over_1ms_cpu`` the ticks whose CPU time exceeded 1 ms: a tick whose
wall time is long but whose CPU time is short was not running (the kernel gave the core to
something else, or the hypervisor took the virtual CPU: the machine's ``steal`` time, read
from ``/proc/stat`` before and after, ``steal_s``). A kernel without
``CONFIG_IRQ_TIME_ACCOUNTING`` charges interrupt handling to the interrupted thread, so there
a long CPU time does not rule out interrupts. ``slowest_ticks`` lists ``[tick, wall us, flags,
cpu us]`` of the first 20 ticks over 1 ms.

And per window of ``WINDOW_TICKS`` (100) ticks, the loop's core's own ``/proc/stat`` line
(``cpuN``: its ``irq``, ``softirq`` and ``steal`` jiffies, ``USER_HZ``; read between ticks,
once a window, outside the timed window): ``windows`` and, of them, ``windows_with_irq`` (any
``irq`` or ``softirq`` jiffy) and ``windows_with_steal``; of the ticks over 1 ms,
``slow_ticks_with_irq`` and ``slow_ticks_with_steal`` (their window had such a jiffy). A
jiffy is 10 ms, so a window shows the time only when it spans a timer tick charged to it:
the base rates (the windows' fractions) say how often that happens by chance.

Paced, the waits are watched too: during each spin before a due time, a gap of over 1 ms
between two clock reads is a stall of the thread with no tick running
(``spin_gaps_over_1ms``, ``spin_gap_s``, over ``spin_s`` of spinning; ``tick_s`` the ticks'
own time). ``stalls_per_tick_s`` and ``stalls_per_spin_s`` are the two rates: equal rates say
the stalls strike the thread wherever it is (the machine's), a higher rate inside the ticks
says the ticks cause them. ``late_wakes_over_1ms`` and ``max_wake_late_us``: ticks that began
over 1 ms after their due time (the sleep's wake-up came late; a controller sees it as
jitter, not as a long tick). By default the run holds ``/dev/cpu_dma_latency`` at 0 (the PM
QoS request ``cyclictest`` makes: an idle core polls instead of halting, so a virtual CPU
keeps its physical one; ``--no-latency-qos``: not), where permitted (``latency_qos``).
``--qos-ab S`` alternates every S seconds between holding it and releasing it (an A/B in
one run, under the same load): ``qos_on`` and ``qos_off`` each count their ``ticks``,
``ticks_over_1ms`` and ``max_tick_us``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import gc  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.common import report  # noqa: E402


def workload(model):  # type: ignore[no-untyped-def]
    """The squats (0, 6, 12 kg) one after the other: Q (N, n), F, P, M (N, 3)."""
    from limb.io.loads import loads_from_columns
    from limb.io.storage import read_storage
    from limb.trial import prepare_trial

    d = ROOT / "limb" / "data" / "squat"
    parts = []
    for load in (0, 6, 12):
        tr = prepare_trial(read_storage(d / f"squat_{load}kg_ik.mot"),
                           loads_from_columns(read_storage(d / f"squat_{load}kg_loads.mot")),
                           model)
        parts.append((tr.Q, tr.force, tr.point, tr.moment))
    return tuple(np.ascontiguousarray(np.vstack([p[k] for p in parts])) for k in range(4))


SPIN_S = float(os.environ.get("LIMB_REPLAY_SPIN_S", "2e-4"))


def _stat_line(name: str) -> list[int] | None:
    """The jiffies of ``/proc/stat``'s line ``name`` (``cpu``: the machine, ``cpuN``: one
    core): user, nice, system, idle, iowait, irq, softirq, steal, ...; ``None`` where it
    cannot be read."""
    try:
        with open("/proc/stat") as fh:
            for line in fh:
                f = line.split()
                if f and f[0] == name:
                    return [int(x) for x in f[1:]]
    except (OSError, ValueError):  # pragma: no cover - not Linux
        pass
    return None


def steal_seconds() -> float:
    """The machine's steal time so far [s] (``/proc/stat``'s ``cpu`` line, 8th value, in
    ``USER_HZ`` ticks); -1 where it cannot be read."""
    f = _stat_line("cpu")
    return f[7] / os.sysconf("SC_CLK_TCK") if f is not None and len(f) > 7 else -1.0


WINDOW_TICKS = 100


def core_jiffies(cpu: int) -> tuple[int, int]:
    """``(irq + softirq, steal)`` jiffies of core ``cpu`` so far (``/proc/stat``'s ``cpuN``
    line); ``(-1, -1)`` where it cannot be read."""
    f = _stat_line(f"cpu{cpu}")
    return (f[5] + f[6], f[7]) if f is not None and len(f) > 7 else (-1, -1)


def latency_qos() -> int | None:
    """Hold the CPU's wake-up latency at 0 through ``/dev/cpu_dma_latency`` (the kernel's PM
    QoS request, as ``cyclictest`` makes by default: while the file stays open, an idle core
    polls instead of entering a sleep state, and a virtual CPU does not halt and hand its
    time back to the host). The open file descriptor, to close at the end; ``None`` where the
    file is missing or not writable (the run goes on without it)."""
    try:
        fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
    except OSError:
        return None
    try:
        os.write(fd, (0).to_bytes(4, sys.byteorder))
    except OSError:  # pragma: no cover - a kernel refusing the request
        os.close(fd)
        return None
    return fd


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--hours", type=float, default=1.0, help="replayed duration [h]")
    ap.add_argument("--rate-hz", type=float, default=1000.0, help="tick rate [Hz]")
    ap.add_argument("--solver", default="dual", help="closed-form or dual (default)")
    ap.add_argument("--paced", action="store_true", help="wait for each tick's due time")
    ap.add_argument("--no-realtime", dest="realtime", action="store_false",
                    help="do not ask for the SCHED_FIFO real-time policy (a control loop's "
                         "setting; needs the privilege, else the run goes on without it)")
    ap.add_argument("--no-latency-qos", dest="latency_qos", action="store_false",
                    help="do not hold /dev/cpu_dma_latency at 0 (cyclictest's default: the "
                         "idle core polls instead of halting; needs the privilege, else the "
                         "run goes on without it)")
    ap.add_argument("--qos-ab", type=float, default=0.0, metavar="S",
                    help="alternate every S seconds between holding the latency request and "
                         "not (an A/B in one run: the keys qos_on / qos_off)")
    args = ap.parse_args()

    from limb.model import LimbModel
    from offline_tables.cache import default_table
    from online.session import Session
    from online.table import CoefficientTable

    model = LimbModel()
    table = CoefficientTable.load(default_table(model), model)
    Q, F, P, M = workload(model)
    session = Session(model, table, solver=args.solver)
    sample = session.sample()
    n_ticks = int(round(args.hours * 3600.0 * args.rate_hz))
    heavy_every = int(10.0 * args.rate_hz)  # a heavy-load stretch every 10 s ...
    heavy_len = int(0.2 * args.rate_hz)  # ... 0.2 s long
    nan_every = int(5.0 * args.rate_hz)
    N = Q.shape[0]
    warm_s = session.warmup()  # every kernel path once
    for i in range(200):  # and the workload's caches
        sample.q[:] = Q[i % N]
        sample.force[:] = (25.0 if i % 2 else 1.0) * F[i % N]
        sample.point[:] = P[i % N]
        sample.moment[:] = M[i % N]
        session.tick(sample)
    core = min(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 0
    try:
        os.sched_setaffinity(0, {core})
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        pass
    realtime = False
    if args.realtime:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
            realtime = True
        except (AttributeError, OSError, PermissionError):  # pragma: no cover
            realtime = False
    qos = latency_qos() if args.latency_qos or args.qos_ab > 0 else None
    ab_every = int(round(args.qos_ab * args.rate_hz)) if qos is not None else 0
    ab = {True: [0, 0, 0.0], False: [0, 0, 0.0]}  # ticks, over 1 ms, longest [us]
    qos_on = True
    gc.collect()
    gc.freeze()
    gc.disable()
    hist = np.zeros(100_001, dtype=np.int64)  # 0.1 us bins up to 10 ms (and the last: more)
    worst = 0.0
    slow: list[tuple[int, int, int, int]] = []
    flag_count: dict[int, int] = {}
    period = 1.0 / args.rate_hz
    q_buf, f_buf, p_buf, m_buf = sample.q, sample.force, sample.point, sample.moment
    cpu_clock = time.thread_time
    worst_cpu = 0.0
    over_cpu = 0
    steal0 = steal_seconds()
    j_irq, j_steal = core_jiffies(core)
    windows = win_irq = win_steal = slow_irq = slow_steal = 0
    slow_in_window = 0
    spin_gaps, spin_gap_s, spin_s, late_worst, late_wakes = 0, 0.0, 0.0, 0.0, 0
    due = wait0 = 0.0
    start = time.perf_counter()
    for k in range(n_ticks):
        if k % WINDOW_TICKS == 0 and k and j_irq >= 0:
            # the window just ended: did its core handle interrupts, or lose time to the host?
            n_irq, n_steal = core_jiffies(core)
            windows += 1
            had_irq, had_steal = n_irq > j_irq, n_steal > j_steal
            win_irq += had_irq
            win_steal += had_steal
            slow_irq += slow_in_window * had_irq
            slow_steal += slow_in_window * had_steal
            slow_in_window = 0
            j_irq, j_steal = n_irq, n_steal
        if ab_every and k % ab_every == 0 and k and qos is not None:  # (not timed)
            qos_on = not qos_on
            os.write(qos, (0 if qos_on else 2_000_000_000).to_bytes(4, sys.byteorder,
                                                                   signed=True))
        i = k % N
        q_buf[:] = Q[i]
        scale = 25.0 if (k % heavy_every) < heavy_len else 1.0
        f_buf[:] = F[i]
        if scale != 1.0:
            f_buf *= scale
        p_buf[:] = P[i]
        m_buf[:] = M[i]
        if k % nan_every == nan_every - 1:
            q_buf[0] = np.nan
        if args.paced:  # sleep until just before the sample is due, then spin
            due = start + k * period
            wait0 = time.perf_counter()
            rest = due - time.perf_counter() - SPIN_S
            if rest > 0:
                time.sleep(rest)
            prev = time.perf_counter()
            while prev < due:
                now = time.perf_counter()
                if now - prev > 1e-3:  # the thread stood still while waiting
                    spin_gaps += 1
                    spin_gap_s += now - prev
                prev = now
        c0 = cpu_clock()
        t0 = time.perf_counter()
        if args.paced:
            spin_s += t0 - max(due - SPIN_S, wait0)
            late = t0 - due
            if late > late_worst:
                late_worst = late
            if late > 1e-3:
                late_wakes += 1
        r = session.tick(sample)
        t1 = time.perf_counter()
        dc = (cpu_clock() - c0) * 1e6
        dt = (t1 - t0) * 1e6
        if dt > worst:
            worst = dt
        if dc > worst_cpu:
            worst_cpu = dc
        if dc > 1000.0:
            over_cpu += 1
        if dt > 1000.0:
            slow_in_window += 1
            if len(slow) < 20:
                slow.append((k, round(dt), int(r.step.flags), round(dc)))
        hist[min(int(dt * 10.0), 100_000)] += 1
        if ab_every:
            cell = ab[qos_on]
            cell[0] += 1
            cell[1] += dt > 1000.0
            if dt > cell[2]:
                cell[2] = dt
        fl = r.step.flags
        flag_count[fl] = flag_count.get(fl, 0) + 1
    wall = time.perf_counter() - start
    steal1 = steal_seconds()
    if qos is not None:
        os.close(qos)
    if realtime:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    gc.enable()
    gc.unfreeze()
    cum = np.cumsum(hist)

    def pct(p: float) -> float:
        return float(np.searchsorted(cum, p / 100.0 * cum[-1]) / 10.0)

    out = {"solver": args.solver, "rate_hz": args.rate_hz, "hours": args.hours,
           "warmup_s": warm_s, "realtime": realtime,
           "paced": args.paced, "ticks": n_ticks, "wall_s": wall, "max_tick_us": worst,
           "p50_us": pct(50), "p99_us": pct(99), "p99_99_us": pct(99.99),
           "ticks_over_1ms": int(hist[10_000:].sum()),
           "max_tick_cpu_us": worst_cpu, "ticks_over_1ms_cpu": over_cpu,
           "steal_s": (steal1 - steal0) if steal0 >= 0 and steal1 >= 0 else None,
           "core": core, "windows": windows, "windows_with_irq": win_irq,
           "windows_with_steal": win_steal, "slow_ticks_with_irq": slow_irq,
           "slow_ticks_with_steal": slow_steal,
           "latency_qos": qos is not None,
           **({f"qos_{'on' if on else 'off'}": {"ticks": c[0], "ticks_over_1ms": c[1],
                                                 "max_tick_us": c[2]}
               for on, c in ab.items()} if ab_every else {}),
           "slowest_ticks": slow[:20],
           "flags": {str(k): v for k, v in sorted(flag_count.items())}}
    if args.paced:
        tick_s = float(np.dot(np.arange(hist.size) / 10.0, hist)) * 1e-6
        out.update({
            "spin_s": spin_s, "spin_gaps_over_1ms": spin_gaps, "spin_gap_s": spin_gap_s,
            "tick_s": tick_s,
            "stalls_per_tick_s": int(hist[10_000:].sum()) / tick_s if tick_s > 0 else None,
            "stalls_per_spin_s": spin_gaps / spin_s if spin_s > 0 else None,
            "late_wakes_over_1ms": late_wakes, "max_wake_late_us": late_worst * 1e6})
    report(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
