"""``limb warmup``: compile (or load from numba's on-disk cache) every kernel a session uses,
as a visible step, so that no later call pays for it.

The first run after an install compiles the kernels (minutes on 2 cores); numba caches them
next to the package's sources, so every later process loads them in about a second. The step
times reported are measured, and say which it was.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from limb.model import LimbModel

__all__ = ["WarmupReport", "warmup"]

Report = Callable[[str], None]

FIRST_RUN_S = 3.0
"""A step slower than this [s] compiled its kernels (a load from the cache takes ~1 s)."""
HEARTBEAT_S = 30.0
"""While a step runs longer, a line every this many seconds says it is still compiling."""


@dataclass(frozen=True)
class WarmupReport:
    """The steps of :func:`warmup`.

    Attributes
    ----------
    steps : step name -> wall time [s].
    compiled : the steps that compiled (slower than :data:`FIRST_RUN_S`) rather than loaded.
    seconds : the total [s].
    """

    steps: dict[str, float] = field(default_factory=dict)
    compiled: tuple[str, ...] = ()
    seconds: float = 0.0


def warmup(model: LimbModel | None = None, table: Any | None = None, *,
           report: Report = print) -> WarmupReport:
    """Run every kernel path of the online loop, the trial batch, the floating-base inverse
    dynamics of gait trials and the ankle model once.

    Parameters
    ----------
    model : the limb (default: the shipped one).
    table : a coefficient table (optional: the kernels are the same with or without one).
    report : where the one-line messages go.

    Returns
    -------
    :class:`WarmupReport`.
    """
    import numpy as np

    from limb.ankle.geometry import gait2392_geometry
    from limb.ankle.params import named_set
    from limb.ankle.predictor import AnklePredictor
    from online.session import Session

    t_all = time.perf_counter()
    model = model or LimbModel()
    steps: dict[str, float] = {}

    def step(name: str, fn: Callable[[], object]) -> None:
        t0 = time.perf_counter()
        done = threading.Event()

        def beat() -> None:  # a line every HEARTBEAT_S while a step compiles (for a log)
            while not done.wait(HEARTBEAT_S):
                report(f"limb warmup: {name}: compiling, {time.perf_counter() - t0:.0f} s so "
                       "far")

        th = threading.Thread(target=beat, daemon=True)
        th.start()
        try:
            fn()
        finally:
            done.set()
            th.join()
        dt = time.perf_counter() - t0
        steps[name] = dt
        how = "compiled (first run; cached for the next ones)" if dt > FIRST_RUN_S \
            else "ready (loaded from the cache, or compiled by a step above)"
        report(f"limb warmup: {name}: {dt:.1f} s, {how}")

    step("closed-form tick and batch", lambda: Session(model, table).warmup())
    step("dual QP tick and batch", lambda: Session(model, table, solver="dual").warmup())

    def ankle() -> None:
        params = named_set("table1")
        # (the shipped gait2392 fits: the kernels' types are those of any geometry, and
        # fitting the limb's own lengths, limb_geometry, takes a second or two)
        pred = AnklePredictor(params, gait2392_geometry(muscles=params.muscle_names), 100.0)
        q = np.zeros((20, len(pred.coordinates)))
        emg = np.full((20, len(params.muscles)), 0.2)
        pred.predict(emg, q)
        pred.stream(emg, q)

    def floating() -> None:  # limb estimate's and the EMG calibration's gait trials
        from limb.trial import floating_model
        from online.dynamics import FloatingDynamicsKernel

        fl = floating_model(model)
        k = FloatingDynamicsKernel(fl, model)
        Q = np.zeros((4, fl.n))
        Q[:, fl.knee_index] = 0.5
        z = np.zeros((4, 3))
        k(fl, model, Q, np.zeros_like(Q), np.zeros_like(Q), z, z, z)

    step("floating-base inverse dynamics", floating)

    def lengths() -> None:  # muscle lengths along a trial (EMG models, the ankle geometry)
        from limb.paths import MusclePaths
        from online.geometry import trial_lengths

        Q = np.zeros((2, model.n))
        Q[:, model.knee_index] = 0.5
        trial_lengths(MusclePaths(model), Q, np.zeros_like(Q), rows=[model.knee_index])

    step("compiled muscle geometry along a trial", lengths)
    step("EMG-driven ankle model", ankle)
    total = time.perf_counter() - t_all
    compiled = tuple(k for k, v in steps.items() if v > FIRST_RUN_S)
    report(f"limb warmup: done in {total:.1f} s")
    return WarmupReport(steps, compiled, total)
