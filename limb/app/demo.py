"""``limb demo``: the whole pipeline on the embedded default data, written to a report folder.

On the shipped generic limb (6 coordinates, 43 gait2392 muscles) it

1. **online loop** on the bundled synthetic slow squat at 0 kg (``limb/data/squat/``, 40 Hz,
   with the robot's force on the foot): :meth:`online.estimator.ForceEstimator.step` sample
   by sample, with the default coefficient table, once with the bounded QP (ProxSuite) and
   once with the closed form ``F = W C^T (C W C^T)^-1 tau``; per-sample wall times (median,
   p99; the first sample, which warms caches, is left out);
2. **ankle identification**: the EMG-driven Hill ankle model (:mod:`limb.ankle`, Qiu 2024) on
   the bundled CEINMS-RT walk36 trial, 16 parameters by CMA-ES on 19-24 s (0.5 s warm-up),
   eq. 24 polynomials fitted to the limb model's own lengths
   (:func:`limb.ankle.geometry.limb_geometry`); the whole 61 s trial is predicted and scored
   against the inverse-dynamics moment low-passed at 10 Hz (RMSE, R^2, Pearson r; stance =
   GRF > 20 N), as :mod:`limb.ankle.trial` does;
3. **fusion** on a walk36 window (``limb/data/ceinmsrt_subj06/walk36_knee/``: pelvis and
   right-leg IK, right-foot GRF with point and torque): generalized forces by the
   floating-base inverse dynamics (:func:`limb.trial.floating_inverse_dynamics`, 6 Hz
   low-pass + spline derivatives, full RNEA through the four-bar), then the EMG-informed QP
   (:class:`online.solvers.FusionQP`)

       min sum_i (F_i / A_i)^2 + w sum_EMG ((F_i - F_i^Hill) / F_max,i)^2
       s.t. C F = tau, 0 <= F <= F_max       (in activations a = F / F_max)

   with the Hill forces of TA, soleus, GM and GL (step 2's predictor) as soft targets, for a
   few weights ``w``; the mean EMG-muscle forces and the knee forces are tabulated per ``w``;
4. **EMG-informed estimation** (:mod:`online.emg`, CEINMS's hybrid and assisted modes) on
   walk36 with all nine EMG channels (soleus, gastrocnemii, tibialis anterior,
   semimembranosus, biceps femoris, vastus lateralis and medialis, rectus femoris; twelve
   muscle lines of :data:`limb.emgmodel.DEFAULT_CHANNELS`): the EMG-driven Hill model is
   calibrated on 19-24 s against limb's inverse dynamics of hip, knee and ankle
   (:func:`offline_tables.emg_calibration.calibrate`, as ``limb emg calibrate``), its open-loop
   ankle moment is scored on the rest of the trial, and the fusion window is estimated with
   ``dual`` (no EMG), ``--mode hybrid`` and ``--mode assisted`` (the activation objective
   with physiology, as ``limb estimate --emg``): knee contact in body weights, the distance
   of the driven muscles' activations to their EMG's, the joint residual;
5. **report folder** (default ``./limb-demo/``): ``squat_forces.sto`` (the ``limb estimate``
   columns of the ProxSuite run, body weights of the squat's 60 kg), PNG plots,
   ``fusion_effect.csv``, ``emg_model.json`` (step 4's calibrated
   model, for ``limb estimate --emg-model``), ``limb_squat.html`` (Meshcat, muscles coloured
   by activation F/F_max), ``limb_squat.png`` (headless Chromium, if found),
   ``summary.json`` and ``summary.txt``.

The default table is built on first use (about 60 s) and cached
(:func:`offline_tables.cache.load_default_table`); ``quick=True`` uses a coarse table of its own
(:func:`offline_tables.cache.quick_table`: knee span limited to the squat's, built in about a
second, cached next to it) and smaller budgets, for tests and CI.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import math
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from limb.errors import DependencyError, InputError
from limb.io.atomic import atomic_write

FloatArray = NDArray[np.float64]
Report = Callable[[str], None]

EMG_MUSCLES: tuple[str, ...] = ("tib_ant_r", "soleus_r", "med_gas_r", "lat_gas_r")
"""The muscles with EMG in walk36, in the order of the Hill predictor's forces."""
EMG_SHORT: dict[str, str] = {"tib_ant_r": "TA", "soleus_r": "SOL", "med_gas_r": "GM",
                             "lat_gas_r": "GL"}
SQUAT_LOAD_KG = 0
WALK36_MASS_KG = 58.0
"""The walk36 subject's mass (``limb/data/ceinmsrt_subj06/PROVENANCE.md``)."""
IDENTIFICATION_WINDOW_S = (19.0, 24.0)
WARMUP_S = 0.5
FREE_ANKLE_WEIGHT = 10.0
"""Weight of the Hill targets in the run where the ankle torque is not measured."""


@dataclass(frozen=True)
class DemoSettings:
    """Budgets of one run.

    ankle_evaluations : CMA-ES budget (model evaluations) of the ankle identification.
    fusion_window_s : walk36 span of the fusion [s] (inside 19-29 s, the bundled window).
    fusion_weights : the weights ``w`` of the Hill targets [-].
    emg_evaluations : CMA-ES budget of the EMG-driven Hill model's calibration (step 4).
    html_frames : at most this many animation frames in the Meshcat page.
    browser : try a headless-Chromium screenshot of the page.
    quick : coarse table and small budgets (tests, CI).
    """

    ankle_evaluations: int = 5000
    fusion_window_s: tuple[float, float] = (24.0, 29.0)
    fusion_weights: tuple[float, ...] = (0.0, 1.0, 10.0, 100.0)
    emg_evaluations: int = 4000
    html_frames: int = 200
    browser: bool = True
    quick: bool = False

    @classmethod
    def make(cls, quick: bool = False, browser: bool = True) -> DemoSettings:
        if quick:
            return cls(ankle_evaluations=1500, fusion_window_s=(24.0, 25.5),
                       fusion_weights=(0.0, 10.0), emg_evaluations=800, html_frames=30,
                       browser=browser,
                       quick=True)
        return cls(browser=browser)


@dataclass(frozen=True)
class DemoResult:
    """What :func:`run_demo` produced: the report folder, the summary (JSON data), its text
    (as printed), the files written and the total wall time [s]."""

    out_dir: Path
    summary: dict[str, Any]
    text: str
    files: tuple[Path, ...]
    seconds: float
    notes: tuple[str, ...] = field(default=())


# ---------------------------------------------------------------------------------- helpers
def _data_dir(*parts: str) -> Path:
    return Path(str(resources.files("limb").joinpath("data", *parts)))


def prepare_out_dir(out: str | os.PathLike[str]) -> Path:
    """Create ``out`` and check that a file can be written there; :class:`InputError` naming
    the folder otherwise."""
    p = Path(out)
    if (p / "summary.txt").is_file():
        print(f"limb demo: note: replacing the previous report in {p}", file=sys.stderr,
              flush=True)
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = p / f".limb-demo-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise InputError(f"--out '{p}' is not a writable folder ({why}); choose another "
                         f"folder with --out DIR") from None
    return p.resolve()


def _stats_us(t: FloatArray) -> dict[str, float]:
    x = t[np.isfinite(t)]
    return {"median_us": float(np.median(x)), "p99_us": float(np.percentile(x, 99)),
            "n": int(x.size)}


class _LineProgress:
    """Progress as plain lines (for a log: stderr is not a terminal): one at the start and
    one at each quarter, with the elapsed time; the tqdm-like ``update``/``close``."""

    def __init__(self, total: int, desc: str, unit: str):
        self.total, self.desc, self.unit, self.n = max(int(total), 1), desc, unit, 0
        self.postfix = ""
        self.t0 = time.perf_counter()
        self._next = 0.25
        print(f"limb demo: {desc}: 0/{self.total} {unit}s", file=sys.stderr, flush=True)

    def update(self, k: int = 1) -> None:
        self.n += k
        self.total = max(int(self.total), 1)
        while self.n / self.total >= self._next and self._next <= 1.0:
            post = f" ({self.postfix})" if self.postfix else ""
            print(f"limb demo: {self.desc}: {min(self.n, self.total)}/{self.total} "
                  f"{self.unit}s, {time.perf_counter() - self.t0:.1f} s{post}",
                  file=sys.stderr, flush=True)
            self._next += 0.25

    def set_postfix_str(self, text: str) -> None:
        self.postfix = text

    def refresh(self) -> None:
        """Print a line when the count (set directly, as tqdm's ``n``) crossed a quarter."""
        self.update(0)

    def close(self) -> None:
        """A last line: the count reached and the time (the quarters' lines may stop short
        of it when the loop updates in chunks)."""
        print(f"limb demo: {self.desc}: done, {min(self.n, self.total)}/{self.total} "
              f"{self.unit}s, {time.perf_counter() - self.t0:.1f} s", file=sys.stderr,
              flush=True)


def _bar(total: int, desc: str, unit: str) -> Any:
    """A progress bar on a terminal, line-buffered progress lines otherwise."""
    if not sys.stderr.isatty():
        return _LineProgress(total, desc, unit)
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False)


# ---------------------------------------------------------------------------------- table
def _status(got: Any) -> str:
    if got.status == "rebuilt":
        return f"rebuilt (the cached file was {got.damaged})"
    if got.status == "built":
        return "built (first use)"
    if got.waited_s > 0:
        return f"built by another process (waited {got.waited_s:.1f} s)"
    return "cached"


def demo_table(model: Any, quick: bool, report: Report) -> tuple[Any, dict[str, Any]]:
    """The coefficient table of the demo from the artefact cache (:mod:`offline_tables.cache`:
    built when missing, rebuilt with a one-line note when the cached file cannot be used; the
    cache's messages go to ``report``). Returns the table and a description."""
    from offline_tables.cache import load_default_table, quick_table

    kind = "quick demo table (coarse, knee -2..102 deg)" if quick else "default table"
    t0 = time.perf_counter()
    got = quick_table(model, report=report) if quick else load_default_table(model,
                                                                             report=report)
    table, path = got.value, got.path
    info = {"path": str(path), "kind": kind, "status": _status(got),
            "seconds": time.perf_counter() - t0,
            "size_MB": path.stat().st_size / 1e6,
            "knee_span_deg": [math.degrees(float(x)) for x in table.knee_range]}
    return table, info


# ---------------------------------------------------------------------------------- steps
def squat_online(model: Any, table: Any) -> dict[str, Any]:
    """Step 1: the streaming loop on the 0 kg squat (a :class:`online.session.Session`, one
    preallocated sample filled in place per tick), QP, dual QP and closed form."""
    from limb.io.loads import loads_from_columns
    from limb.io.storage import read_storage
    from limb.trial import prepare_trial
    from online.results import BatchResult
    from online.session import Session
    from online.trial import flag_counts

    d = _data_dir("squat")
    kin = read_storage(d / f"squat_{SQUAT_LOAD_KG}kg_ik.mot")
    lst = read_storage(d / f"squat_{SQUAT_LOAD_KG}kg_loads.mot")
    trial = prepare_trial(kin, loads_from_columns(lst, body="calcn_r"), model)
    Q = trial.Q
    N = Q.shape[0]
    out: dict[str, Any] = {"time": kin.time, "Q": Q, "force": trial.force,
                           "point": trial.point,
                           "files": [str(d / f"squat_{SQUAT_LOAD_KG}kg_ik.mot"),
                                     str(d / f"squat_{SQUAT_LOAD_KG}kg_loads.mot")]}
    for solver in ("qp", "dual", "closed-form"):
        session = Session(model, table, solver=solver)
        sample = session.sample()
        b = BatchResult.empty(N, len(session.names), model.n, session.names)
        bar = _bar(N, f"online loop ({solver})", "sample")
        gc_was = gc.isenabled()
        gc.disable()  # as a control loop would: no collector pauses inside the timed steps
        for i in range(N):
            sample.q[:] = Q[i]
            sample.force[:] = trial.force[i]
            sample.point[:] = trial.point[i]
            sample.moment[:] = trial.moment[i]
            b.store(i, session.tick(sample).step)
            if i % 50 == 49:
                bar.update(50)
        if gc_was:
            gc.enable()
        bar.close()
        out[solver] = {"batch": b, "timing": _stats_us(b.time_us[1:]),
                       "flags": flag_counts(b.flags)}
    return out


def model_agreement(cutoff_hz: float = 3.0) -> dict[str, Any]:
    """Step 1b: FDM vs SGM, the 2022 paper's Table 3 (knee generalized force) on the 0 kg
    closed-chain squat (the paper's protocol) and the 0 kg robot leg press."""
    from limb.io.loads import loads_from_columns
    from limb.io.storage import read_storage
    from online.trial import fdm_vs_sgm

    d = _data_dir("squat")
    out: dict[str, Any] = {"cutoff_hz": cutoff_hz, "coordinate": "knee_flexion",
                           "paper": {"icc": 1.000, "sem_percent": 0.042}}
    for key, prefix in (("closed_chain", "squat_closed_"), ("leg_press", "squat_")):
        tag = f"{prefix}{SQUAT_LOAD_KG}kg"
        r = fdm_vs_sgm(read_storage(d / f"{tag}_ik.mot"),
                       loads_from_columns(read_storage(d / f"{tag}_loads.mot")),
                       cutoff_hz=cutoff_hz)
        a = r.sgm_agreement
        out[key] = {"file": f"{tag}_ik.mot", "icc": a.icc, "sem_percent": a.sem_percent,
                    "range_Nm": a.value_range,
                    "max_abs_inertia_Nm": float(np.nanmax(np.abs(r.fdm - r.sgm))),
                    "pgm_sem_percent": r.pgm_agreement.sem_percent}
    return out


def ankle_identification(settings: DemoSettings, progress: bool = True) -> dict[str, Any]:
    """Step 2: identify the Hill ankle model on walk36 19-24 s and predict the whole trial."""
    from limb.ankle.geometry import limb_geometry
    from limb.ankle.identify import Problem, identify
    from limb.ankle.params import named_set, standard_space
    from limb.ankle.predictor import AnklePredictor
    from limb.ankle.trial import bundled_walk36, load_trial, lowpass, phase_scores
    from limb.model import LimbModel
    from online.geometry import lengths_function

    base = named_set("table1")
    limb = LimbModel()
    geo = limb_geometry(limb, muscles=base.muscle_names,
                        lengths=lengths_function(limb))  # (compiled)
    f = bundled_walk36()
    trial = load_trial(f["emg"], f["kinematics"], geo.coordinates, base.muscle_names,
                       f["moments"], f["grf"])
    assert trial.moment is not None
    t0, t1 = IDENTIFICATION_WINDOW_S
    span = trial.window(t0 - WARMUP_S, t1)
    weight = trial.window(t0, t1)[span].astype(float)
    emg = np.maximum(trial.emg[span], 0.0)
    target = lowpass(trial.moment[span], trial.rate_hz)
    problem = Problem.build(standard_space(base), geo, trial.rate_hz, emg, trial.q[span],
                            target, weight)
    bar = _bar(1, "ankle CMA-ES", "gen") if progress else None

    def prog(g: int, n: int, best: float) -> None:
        if bar is not None:
            bar.total = n
            bar.n = g
            bar.set_postfix_str(f"RMSE {best:.2f} N m")
            bar.refresh()

    res = identify(problem, "cmaes", seed=0, progress=prog,
                   max_evaluations=settings.ankle_evaluations)
    if bar is not None:
        bar.close()
    pred = AnklePredictor(res.params, geo, trial.rate_hz)
    p = pred.predict(np.maximum(trial.emg, 0.0), trial.q, trial.time,
                     emg_labels=trial.muscles, q_labels=trial.q_labels)
    measured = lowpass(trial.moment, trial.rate_hz)
    whole = phase_scores(measured, p.moment[:, 0], trial.stance)
    window = phase_scores(measured, p.moment[:, 0], trial.stance, trial.window(t0, t1))
    order = [p.muscles.index(m) for m in EMG_MUSCLES]
    return {"time": trial.time, "predicted": p.moment[:, 0], "measured": measured,
            "stance": trial.stance, "forces": p.force[:, order], "result": res,
            "scores": whole, "window_scores": window,
            "files": {k: str(v) for k, v in f.items()}}


def fusion(model: Any, table: Any, ankle: dict[str, Any], settings: DemoSettings
           ) -> dict[str, Any]:
    """Step 3: floating-base dynamics of walk36 and the fusion QP for each weight."""
    from limb.io.loads import loads_from_columns
    from limb.io.storage import read_storage
    from limb.trial import prepare_trial
    from online.estimator import FLAGS
    from online.session import Session

    d = _data_dir("ceinmsrt_subj06", "walk36_knee")
    kin = read_storage(d / "ik.sto")
    grf = read_storage(d / "XLD.mot")
    t = np.asarray(kin.time, float)
    a, b = settings.fusion_window_s
    keep = (t >= a - 1e-9) & (t <= b + 1e-9)
    trial = prepare_trial(kin, loads_from_columns(grf, body="calcn_r"), model, dynamic=True,
                          cutoff_hz=6.0).rows(keep)
    tw = trial.time
    plain = Session(model, table).run(trial)  # the generalized forces of the window
    id_check = _id_check(model, read_storage(d / "id.sto"), t, keep, plain.tau)
    at = ankle["time"]
    idx = np.clip(np.rint((tw - at[0]) / (at[1] - at[0])).astype(int), 0, at.size - 1)
    if np.abs(at[idx] - tw).max() > 1e-6:
        raise InputError("walk36 EMG and kinematics time bases differ in the fusion window")
    HF = ankle["forces"][idx]
    ms = model.muscles
    emg_idx = [ms.index(m) for m in EMG_MUSCLES]
    vasti = [ms.index(m) for m in ("vas_med_r", "vas_int_r", "vas_lat_r")]
    rows: list[dict[str, Any]] = []
    runs: list[Any] = []
    ka = model.coordinate_index("ankle_dorsiflexion")
    configs = [(w, False) for w in settings.fusion_weights] + [(FREE_ANKLE_WEIGHT, True)]
    bar = _bar(len(configs) * tw.size, "fusion", "sample")
    free_ankle: dict[str, float] = {}
    for w, free in configs:
        session = Session(model, table, solver="fusion", emg_muscles=EMG_MUSCLES,
                          fusion_weight=w,
                          free_coordinates=("ankle_dorsiflexion",) if free else ())
        res = session.run(trial, hill_forces=HF)
        bar.update(tw.size)
        ok = (res.flags & (FLAGS["nonfinite"] | FLAGS["solver"])) == 0
        F = res.forces[ok]
        knee = res.knee[ok]
        row: dict[str, Any] = {"w": w, "ankle": "free (EMG)" if free else "measured"}
        for k, m in enumerate(EMG_MUSCLES):
            row[f"{m}_mean_N"] = float(F[:, emg_idx[k]].mean())
            row[f"{m}_hill_mean_N"] = float(HF[ok, k].mean())
        row["emg_rms_distance_N"] = float(np.sqrt(np.mean((F[:, emg_idx] - HF[ok]) ** 2)))
        row["vasti_mean_N"] = float(F[:, vasti].sum(axis=1).mean())
        row["knee_contact_mean_N"] = float(knee[:, 0].mean())
        row["knee_contact_peak_N"] = float(knee[:, 0].max())
        row["acl_peak_N"] = float(knee[:, 2].max())
        row["pcl_peak_N"] = float(knee[:, 3].max())
        resid = res.residual[ok]
        if free:
            # C F on the free ankle row is the EMG-predicted ankle torque
            pred_t = res.tau[ok, ka] + resid[:, ka]
            meas_t = res.tau[ok, ka]
            free_ankle = {"w": w, "r": float(np.corrcoef(pred_t, meas_t)[0, 1]),
                          "rmse_Nm": float(np.sqrt(np.mean((pred_t - meas_t) ** 2))),
                          "measured_range_Nm": float(np.ptp(meas_t))}
            resid = np.delete(resid, ka, axis=1)
        row["max_abs_residual_Nm"] = float(np.nanmax(np.abs(resid)))
        row["infeasible_samples"] = int(np.count_nonzero(res.flags & FLAGS["infeasible"]))
        row["samples"] = int(tw.size)
        tu = res.time_us[ok]
        row["median_us"] = float(np.median(tu))
        rows.append(row)
        runs.append(res)
    bar.close()
    return {"time": tw, "rows": rows, "runs": runs, "hill": HF, "emg_index": emg_idx,
            "id_check": id_check, "free_ankle": free_ankle,
            "tau": plain.tau, "window_s": [a, b],
            "files": [str(d / "ik.sto"), str(d / "XLD.mot")]}


def emg_informed(model: Any, settings: DemoSettings) -> dict[str, Any]:
    """Step 4: calibrate the EMG-driven Hill model of the nine walk36 channels on 19-24 s,
    score its open-loop ankle moment outside that window, and estimate the fusion window
    with the EMG-informed modes (module documentation)."""
    from limb.ankle.trial import lowpass
    from limb.emgmodel import EmgModel
    from limb.io.loads import select_foot_loads
    from limb.io.storage import read_table
    from offline_tables.emg_calibration import calibrate, predict_torques, trial_data
    from online.estimator import FLAGS
    from online.objective import Objective
    from online.trial import estimate_trial

    d = _data_dir("ceinmsrt_subj06", "walk36")
    emg, kin = read_table(d / "emgFilt.sto"), read_table(d / "ik.sto")
    loads, _ = select_foot_loads(d / "XLD.mot", None, "calcn_r")
    m0 = EmgModel.default(model.muscles, emg.labels)
    res = calibrate(m0, trial_data(m0, model, emg, kin, loads, window=IDENTIFICATION_WINDOW_S),
                    max_evaluations=settings.emg_evaluations)
    em = res.model
    full = trial_data(em, model, emg, kin, loads)
    ja = full.coordinates.index("ankle_dorsiflexion")
    ref = lowpass(full.torques[:, ja], full.rate_hz)
    t = full.time
    a0, b0 = IDENTIFICATION_WINDOW_S
    inside = (t >= a0) & (t <= b0)
    held = (t < a0 - WARMUP_S) | (t > b0 + WARMUP_S)

    def rmse(tau: FloatArray, k: NDArray[np.bool_]) -> float:
        return float(np.sqrt(np.mean((tau[k, ja] - ref[k]) ** 2)))

    tau1 = predict_torques(em, full)
    tau0 = predict_torques(m0, trial_data(m0, model, emg, kin, loads))
    ankle = {"calibrated": {"window_Nm": rmse(tau1, inside), "held_out_Nm": rmse(tau1, held)},
             "uncalibrated": {"window_Nm": rmse(tau0, inside), "held_out_Nm": rmse(tau0, held)}}
    a, b = settings.fusion_window_s
    win = kin.slice_time(a, b)
    ob = Objective("activation", 2.0, True, 0.01)
    rows: list[dict[str, Any]] = []
    emg_act: FloatArray | None = None
    idx = [model.muscles.index(m) for m in em.muscles]
    for label, kw in (("dual (no EMG)", {}), ("hybrid", {"emg_mode": "hybrid"}),
                      ("assisted", {"emg_mode": "assisted"})):
        extra: dict[str, Any] = dict(kw)
        if kw:
            extra.update(emg=emg, emg_model=em)
        # (coefficients by the compiled geometry: the quick table's band is the squat's)
        r = estimate_trial(win, loads, table=None, solver="dual", dynamic=True,
                           mass=WALK36_MASS_KG, objective=ob, **extra)
        if kw:
            emg_act = r.emg_activations
        flags = r.batch.flags
        ok = (flags & (FLAGS["nonfinite"] | FLAGS["solver"])) == 0
        assert r.loads is not None
        N = r.loads.normal_bw
        rows.append({"mode": label, "samples": int(r.time.size),
                     "knee_contact_peak_BW": float(np.nanmax(N[ok])),
                     "knee_contact_mean_BW": float(np.nanmean(N[ok])),
                     "max_abs_residual_Nm": float(np.nanmax(np.abs(r.batch.residual[ok]))),
                     "infeasible_samples": int(np.count_nonzero(flags & FLAGS["infeasible"])),
                     "median_us": float(np.median(r.batch.time_us[ok])),
                     "_activations": r.batch.activations[:, idx], "_ok": ok})
    assert emg_act is not None
    for row in rows:
        A, ok = row.pop("_activations"), row.pop("_ok")
        row["emg_rms_distance"] = float(np.sqrt(np.mean((A[ok] - emg_act[ok]) ** 2)))
    return {"model": em, "evaluations": int(res.evaluations), "seconds": float(res.seconds),
            "fit_rmse_Nm": res.rmse, "uncalibrated_rmse_Nm": res.rmse_start,
            "channels": list(em.channels), "muscles": list(em.muscles), "ankle": ankle,
            "rows": rows, "window_s": [a, b], "objective": ob.describe()}


def _id_check(model: Any, ids: Any, t: FloatArray, keep: NDArray[np.bool_],
              tau: FloatArray) -> dict[str, dict[str, float]]:
    """limb's floating-base generalized muscle forces against OpenSim's ID (``id.sto``,
    low-passed at 10 Hz like the ankle scoring) on the fusion window: Pearson r, RMSE [N m]."""
    from limb.ankle.trial import lowpass
    from limb.conventions import OPENSIM_COORDINATES

    out: dict[str, dict[str, float]] = {}
    if ids.n_rows != t.size or not np.allclose(ids.time, t, atol=1e-6):
        return out
    rate = 1.0 / float(np.median(np.diff(t)))
    for c in ("hip_flexion", "knee_flexion", "ankle_dorsiflexion"):
        os_name, sign = OPENSIM_COORDINATES[c]
        label = f"{os_name}_moment"
        if not ids.has(label) or c not in model.coordinates:
            continue
        y = sign * lowpass(ids.column(label), rate)[keep]
        x = tau[:, model.coordinate_index(c)]
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() > 3:
            out[c] = {"r": float(np.corrcoef(x[ok], y[ok])[0, 1]),
                      "rmse_Nm": float(np.sqrt(np.mean((x[ok] - y[ok]) ** 2))),
                      "id_range_Nm": float(np.ptp(y[ok]))}
    return out


# ---------------------------------------------------------------------------------- outputs
SQUAT_MASS_KG = 60.0
"""The bundled synthetic squat's subject mass [kg] (:func:`limb.squat.synthetic_squat`)."""


def _write_squat_sto(path: Path, model: Any, sq: dict[str, Any], table_info: dict[str, Any]
                     ) -> None:
    from limb.io.storage import write_storage
    from online.knee import knee_loads
    from online.trial import TrialResult

    batch = sq["qp"]["batch"]
    # the synthetic squat's subject: 60 kg (limb.squat), as limb estimate --mass 60
    kl = knee_loads(model.fourbar, sq["Q"][:, model.knee_index], batch.knee, SQUAT_MASS_KG)
    res = TrialResult(sq["time"], batch, model.coordinates, None,
                      ("loads on calcn_r: ground_force_v*/p*, ground_torque_*",
                       f"loads: {sq['files'][1]}"),
                      "quasi-static, fixed base", "qp (ProxSuite), streaming step",
                      "default limb", str(table_info["path"]), True, sq["files"][0],
                      loads=kl)
    labels, data = res.columns()
    write_storage(path, labels, res.time, data, name="limb_demo_squat",
                  comments=res.header("limb demo (limb estimate columns)"))


def _save_fig(fig: Any, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write(path, buf.getvalue())


def _plots(out: Path, model: Any, sq: dict[str, Any], ank: dict[str, Any],
           fu: dict[str, Any]) -> list[Path]:
    from limb.optional import require

    matplotlib = require("matplotlib", "plots", "drawing the demo's plots")
    matplotlib.use("Agg")
    plt = require("matplotlib.pyplot", "plots", "drawing the demo's plots")

    files: list[Path] = []
    t = sq["time"]
    b = sq["qp"]["batch"]
    knee_deg = np.degrees(sq["Q"][:, model.knee_index])
    names = list(model.muscles.names)
    # 1. main muscles over the squat
    peak = np.nanmax(b.forces, axis=0)
    top = [int(i) for i in np.argsort(peak)[::-1][:8]]
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 5.5), dpi=100, sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1]})
    for i in top:
        ax.plot(t, b.forces[:, i], lw=1.2, label=names[i].removesuffix("_r"))
    ax.set_ylabel("muscle force [N]")
    ax.set_title("Synthetic slow squat (0 kg): muscle forces, QP (8 largest)")
    ax.legend(ncol=4, fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    ax2.plot(t, knee_deg, color="k", lw=1.0)
    ax2.set_ylabel("knee [deg]")
    ax2.set_xlabel("time [s]")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    p = out / "squat_muscle_forces.png"
    _save_fig(fig, p)
    plt.close(fig)
    files.append(p)
    # 2. knee contact and cruciate forces against knee flexion
    fig, (ax, axb) = plt.subplots(1, 2, figsize=(9, 3.8), dpi=100)
    ax.plot(t, b.knee[:, 0], color="tab:red", lw=1.2, label="contact, normal (compression)")
    ax.plot(t, b.knee[:, 1], color="tab:orange", lw=1.0, label="contact, tangential")
    ax.plot(t, b.knee[:, 2], color="tab:blue", lw=1.0, label="ACL")
    ax.plot(t, b.knee[:, 3], color="tab:green", lw=1.0, label="PCL")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force on the tibia [N]")
    ax.set_title("Knee forces through the squat (QP)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    axb.scatter(knee_deg, b.knee[:, 0], s=3, color="tab:red", label="contact normal")
    axb.scatter(knee_deg, b.knee[:, 2], s=3, color="tab:blue", label="ACL")
    axb.scatter(knee_deg, b.knee[:, 3], s=3, color="tab:green", label="PCL")
    axb.set_xlabel("knee flexion [deg]")
    axb.set_ylabel("force [N]")
    axb.set_title("against knee flexion")
    axb.legend(fontsize=8, markerscale=3)
    axb.grid(alpha=0.3)
    fig.tight_layout()
    p = out / "squat_knee_forces.png"
    _save_fig(fig, p)
    plt.close(fig)
    files.append(p)
    # 3. ankle torque predicted against measured (15-30 s, the window shaded)
    ta = ank["time"]
    sel = (ta >= 15.0) & (ta <= 30.0)
    fig, ax = plt.subplots(figsize=(9, 3.6), dpi=100)
    if ank["stance"] is not None:
        ax.fill_between(ta[sel], 0, 1, where=ank["stance"][sel],
                        transform=ax.get_xaxis_transform(), color="0.92", step="mid",
                        label="stance (GRF > 20 N)")
    ax.axvspan(*IDENTIFICATION_WINDOW_S, color="tab:orange", alpha=0.12,
               label="identification window")
    ax.plot(ta[sel], ank["measured"][sel], color="k", lw=1.2,
            label="measured (ID, 10 Hz low-pass)")
    ax.plot(ta[sel], ank["predicted"][sel], color="tab:blue", lw=1.0, label="Hill model (EMG)")
    sc = ank["scores"]["all"]
    ax.set_title(f"walk36 ankle moment (whole trial: RMSE {sc.rmse:.1f} N m, "
                 f"R$^2$ {sc.r2:.2f}, r {sc.r:.2f})")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("ankle moment [N m] (+ dorsiflexion)")
    ax.legend(fontsize=8, loc="lower left", ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    p = out / "ankle_torque.png"
    _save_fig(fig, p)
    plt.close(fig)
    files.append(p)
    # 4. fusion effect against w
    rows = [r for r in fu["rows"] if r["ankle"] == "measured"]
    ws = np.array([r["w"] for r in rows])
    x = np.where(ws > 0, ws, ws[ws > 0].min() / 10 if np.any(ws > 0) else 1.0)
    fig, (ax, axk) = plt.subplots(1, 2, figsize=(9, 3.8), dpi=100)
    for m in EMG_MUSCLES:
        line, = ax.plot(x, [r[f"{m}_mean_N"] for r in rows], "o-", label=EMG_SHORT[m])
        ax.axhline(rows[0][f"{m}_hill_mean_N"], color=line.get_color(), ls=":", lw=1)
    ticks = [float(v) for v in x]
    tick_labels = [f"{w:g}" for w in ws]
    ax.set_xscale("log")
    ax.set_xticks(ticks, tick_labels)
    ax.minorticks_off()
    ax.set_xlabel("weight w of the Hill targets")
    ax.set_ylabel("mean force [N]")
    ax.set_title("EMG muscles (dotted: Hill targets)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    axk.plot(x, [r["knee_contact_mean_N"] for r in rows], "o-", color="tab:red",
             label="contact, mean")
    axk.plot(x, [r["knee_contact_peak_N"] for r in rows], "s--", color="tab:red",
             label="contact, peak")
    axk.plot(x, [r["acl_peak_N"] for r in rows], "o-", color="tab:blue", label="ACL peak")
    axk.plot(x, [r["pcl_peak_N"] for r in rows], "o-", color="tab:green", label="PCL peak")
    axk.set_xscale("log")
    axk.set_xticks(ticks, tick_labels)
    axk.minorticks_off()
    axk.set_xlabel("weight w of the Hill targets")
    axk.set_ylabel("knee force [N]")
    axk.set_title(f"knee, walk36 {fu['window_s'][0]:g}-{fu['window_s'][1]:g} s")
    axk.legend(fontsize=8)
    axk.grid(alpha=0.3)
    fig.tight_layout()
    p = out / "fusion_effect.png"
    _save_fig(fig, p)
    plt.close(fig)
    files.append(p)
    return files


def _fusion_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    import csv
    import io

    keys = list(rows[0])
    text = io.StringIO()
    w = csv.writer(text, lineterminator="\n")  # quotes a value holding a comma
    w.writerow(keys)
    for r in rows:
        w.writerow([f"{r[k]:.6g}" if isinstance(r[k], float) else str(r[k]) for k in keys])
    atomic_write(path, text.getvalue())


def _page_inputs(sq: dict[str, Any], settings: DemoSettings
                 ) -> tuple[NDArray[np.float64], dict[str, Any]]:
    """The squat's activations (QP) and the Meshcat page's options."""
    act = np.nan_to_num(sq["qp"]["batch"].activations)
    return act, {"fps": 40.0, "max_frames": settings.html_frames, "color_max": 0.5}


def _html(out: Path, model: Any, sq: dict[str, Any], settings: DemoSettings) -> Path:
    """The Meshcat page of the squat (``limb_squat.html``)."""
    from limb.viz import limb_scene

    act, opts = _page_inputs(sq, settings)
    return limb_scene.write_limb_html(out / "limb_squat.html", model, sq["Q"], act,
                                      sq["force"], sq["point"], **opts)


def _screenshot(out: Path, model: Any, sq: dict[str, Any], settings: DemoSettings,
                notes: list[str]) -> tuple[Path | None, float]:
    """A headless-Chromium picture of the squat's deepest frame (``limb_squat.png``), or
    ``None`` with a note, and its duration [s]. It runs in a thread alongside steps 4-7: the
    browser is another process, so the thread mostly waits."""
    t0 = time.perf_counter()
    if not settings.browser:
        notes.append("no screenshot (--no-browser)")
        return None, time.perf_counter() - t0
    import tempfile

    try:
        from limb.viz import browser, limb_scene

        if browser.find_chromium() is None:
            notes.append("no screenshot: " + browser.NO_CHROMIUM_MESSAGE.format(
                names=", ".join(browser.CHROMIUM_NAMES)) + "; the HTML page is "
                f"{out / 'limb_squat.html'}")
            return None, time.perf_counter() - t0
        act, opts = _page_inputs(sq, settings)
        k = int(np.argmax(sq["Q"][:, model.knee_index]))
        with tempfile.TemporaryDirectory(prefix="limb-demo-") as tmp:
            page = limb_scene.write_limb_html(
                Path(tmp) / "still.html", model, sq["Q"][k:k + 1], act[k:k + 1],
                sq["force"][k:k + 1], sq["point"][k:k + 1], show_controls=False,
                **dict(opts, max_frames=1))
            png = browser.screenshot_html(page, out / "limb_squat.png", width=800, height=800)
    except DependencyError as exc:
        notes.append(f"no screenshot: {exc}; the HTML page is {out / 'limb_squat.html'}")
        png = None
    return png, time.perf_counter() - t0


# ---------------------------------------------------------------------------------- summary
def _fmt_scores(s: Any) -> str:
    return f"RMSE {s.rmse:.1f} N m, R^2 {s.r2:.2f}, r {s.r:.2f}"


def _summary_text(S: dict[str, Any]) -> str:
    L: list[str] = []
    tb = S["table"]
    L.append(f"limb demo{' (--quick)' if S['quick'] else ''}: generic limb "
             f"({S['model']['coordinates']} coordinates, {S['model']['muscles']} muscles)")
    L.append(f"  table: {tb['kind']}, {tb['status']} ({tb['size_MB']:.0f} MB, knee "
             f"{tb['knee_span_deg'][0]:.0f}..{tb['knee_span_deg'][1]:.0f} deg, "
             f"{tb['seconds']:.1f} s): {tb['path']}")
    q = S["squat"]
    L.append(f"1. online loop, synthetic slow squat {SQUAT_LOAD_KG} kg ({q['samples']} samples, "
             f"{q['rate_hz']:.0f} Hz, foot force {q['foot_force_N'][0]:.0f}-"
             f"{q['foot_force_N'][1]:.0f} N, knee 0-{q['knee_max_deg']:.0f} deg)")
    for key, label in (("qp", "QP (ProxSuite)"), ("dual", "QP (dual Newton)"),
                       ("closed-form", "closed form")):
        r = q[key]
        fl = ", ".join(f"{k} {v}" for k, v in r["flags"].items() if v or k == "ok")
        L.append(f"   {label:16s} step(): median {r['timing']['median_us']:.0f} us, p99 "
                 f"{r['timing']['p99_us']:.0f} us per sample; flags: {fl}")
    L.append(f"   (wall time of each step() call, first sample left out; 1-min load average "
             f"of the machine {q['load_average_1min']:.1f})")
    L.append(f"   out of the table's band: {q['out_of_band']} of {q['samples']} samples "
             f"(coefficients computed directly, flagged)")
    pk = ", ".join(f"{k.removesuffix('_r')} {v:.0f}" for k, v in q["peak_forces_N"].items())
    L.append(f"   QP peak forces [N]: {pk}")
    L.append(f"   knee (QP): contact peak {q['knee_contact_peak_N']:.0f} N, ACL peak "
             f"{q['acl_peak_N']:.0f} N, PCL peak {q['pcl_peak_N']:.0f} N; max |C F - tau| "
             f"{q['max_abs_residual_Nm']:.1e} N m")
    g = S["fdm_vs_sgm"]
    L.append(f"   FDM vs SGM (the paper's Table 3; knee, {SQUAT_LOAD_KG} kg, "
             f"{g['cutoff_hz']:g} Hz): closed-chain squat ICC {g['closed_chain']['icc']:.6f}, "
             f"SEM {g['closed_chain']['sem_percent']:.3f} % of the range (paper: 1.000, "
             f"{g['paper']['sem_percent']:.3f} %); robot leg press ICC "
             f"{g['leg_press']['icc']:.5f}, SEM {g['leg_press']['sem_percent']:.3f} %")
    a = S["ankle"]
    L.append(f"2. ankle: Hill model (TA, SOL, GM, GL EMG), walk36; CMA-ES {a['evaluations']} "
             f"evaluations in {a['seconds']:.1f} s on {a['window_s'][0]:g}-"
             f"{a['window_s'][1]:g} s (fit RMSE {a['fit_rmse_Nm']:.1f} N m); limb-model "
             "geometry")
    for ph in ("all", "stance", "swing"):
        if ph in a["scores"]:
            s = a["scores"][ph]
            r2 = (f"R^2 {s['r2']:.2f}" if ph != "swing" else
                  f"R^2 {s['r2']:.3g}: the swing moment is near 0, so R^2 says little")
            L.append(f"   whole trial, {ph:6s}: RMSE {s['rmse']:.1f} N m, r {s['r']:.2f}, "
                     f"{r2} (n={s['n']})")
    f = S["fusion"]
    L.append(f"3. fusion on walk36 {f['window_s'][0]:g}-{f['window_s'][1]:g} s "
             f"({f['rows'][0]['samples']} samples; floating-base full dynamics from ik.sto + "
             "XLD.mot; Hill forces as soft targets)")
    if f.get("id_check"):
        L.append("   leg torques vs OpenSim ID (10 Hz low-pass): " + "; ".join(
            f"{c} r {v['r']:.2f}, RMSE {v['rmse_Nm']:.1f} N m" for c, v in
            f["id_check"].items()))
    L.append("     w   " + "".join(f"{EMG_SHORT[m]:>7s}" for m in EMG_MUSCLES)
             + "  |F-Hill|  vasti  contact  c.peak   ACL    PCL  infeas")
    L.append("   Hill  " + "".join(f"{f['rows'][0][m + '_hill_mean_N']:7.0f}"
                                   for m in EMG_MUSCLES))
    for r in f["rows"]:
        star = "*" if r["ankle"] != "measured" else " "
        L.append(f"  {r['w']:5g}{star} " + "".join(f"{r[m + '_mean_N']:7.0f}" for m in EMG_MUSCLES)
                 + f"  {r['emg_rms_distance_N']:8.0f} {r['vasti_mean_N']:6.0f} "
                 f"{r['knee_contact_mean_N']:8.0f} {r['knee_contact_peak_N']:7.0f} "
                 f"{r['acl_peak_N']:5.0f} {r['pcl_peak_N']:6.0f} "
                 f"{r['infeasible_samples']:6d}")
    L.append("   (mean forces [N] over the window; contact = knee contact normal force, mean "
             "and peak; ACL/PCL peaks)")
    fa = f.get("free_ankle")
    if fa:
        L.append(f"   * ankle torque not measured (its row dropped, EMG alone sets it): "
                 f"predicted ankle torque vs the inverse dynamics r {fa['r']:.2f}, RMSE "
                 f"{fa['rmse_Nm']:.1f} N m (range {fa['measured_range_Nm']:.0f} N m)")
    e = S["emg_informed"]
    L.append(f"4. EMG-informed, walk36 ({len(e['channels'])} EMG channels -> "
             f"{len(e['muscles'])} muscles): calibrated on {e['calibration_window_s'][0]:g}-"
             f"{e['calibration_window_s'][1]:g} s, CMA-ES {e['evaluations']} evaluations in "
             f"{e['seconds']:.1f} s; fit RMSE " + ", ".join(
                 f"{k.split('_')[0]} {v:.1f}" for k, v in e["fit_rmse_Nm"].items()) + " N m")
    ea = e["ankle"]
    L.append(f"   open-loop ankle moment RMSE, window / held out: calibrated "
             f"{ea['calibrated']['window_Nm']:.1f} / {ea['calibrated']['held_out_Nm']:.1f} "
             f"N m, uncalibrated {ea['uncalibrated']['window_Nm']:.1f} / "
             f"{ea['uncalibrated']['held_out_Nm']:.1f} N m")
    L.append(f"   {e['window_s'][0]:g}-{e['window_s'][1]:g} s, {e['objective']}:")
    L.append("   mode            contact peak  mean [BW]  |a-a_EMG|  max|res| N m  infeas")
    for r in e["rows"]:
        L.append(f"   {r['mode']:15s} {r['knee_contact_peak_BW']:12.2f} "
                 f"{r['knee_contact_mean_BW']:10.2f} {r['emg_rms_distance']:10.3f} "
                 f"{r['max_abs_residual_Nm']:13.1e} {r['infeasible_samples']:7d}")
    L.append("   (|a-a_EMG|: RMS distance of the driven muscles' activations to their EMG's; "
             "assisted: infeasible rows take the least residual)")
    for n in S["notes"]:
        L.append(f"   note: {n}")
    L.append(f"5. report in {S['out_dir']}:")
    for p in S["files"]:
        L.append(f"   {p}")
    L.append(f"total {S['seconds']:.1f} s (steps: " + ", ".join(
        f"{k} {v:.1f} s" for k, v in S["step_seconds"].items()) + ")")
    return "\n".join(L)


def run_demo(out_dir: str | os.PathLike[str] = "limb-demo", *, quick: bool = False,
             browser: bool = True, report: Report = print) -> DemoResult:
    """Run the demo (see the module documentation) and write the report into ``out_dir``."""
    t_start = time.perf_counter()
    settings = DemoSettings.make(quick, browser)
    out = prepare_out_dir(out_dir)
    from limb.model import LimbModel

    step_s: dict[str, float] = {}
    notes: list[str] = []
    model = LimbModel()
    t0 = time.perf_counter()
    report("limb demo: step 1/8: the compiled kernels (limb warmup; minutes the first time "
           "after an install, about a second later)")
    from limb.app.warmup import warmup

    warm = warmup(model, report=report)
    step_s["warmup"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    report("limb demo: step 2/8: the coefficient table")
    table, tinfo = demo_table(model, quick, report)
    step_s["table"] = time.perf_counter() - t0
    report(f"limb demo: table {tinfo['status']} in {step_s['table']:.1f} s")
    report("limb demo: step 3/8: the online loop on the squat (qp, dual, closed form)")
    t0 = time.perf_counter()
    sq = squat_online(model, table)
    step_s["online loop"] = time.perf_counter() - t0
    # (the load next to the loop's timings: sampled as it ends)
    load1 = float(os.getloadavg()[0]) if hasattr(os, "getloadavg") else float("nan")
    # the screenshot of the Meshcat page needs only the squat: taken in a thread alongside
    # steps 4-7 (headless Chromium is another process: the thread waits on it)
    html_notes: list[str] = []
    pool = ThreadPoolExecutor(1, thread_name_prefix="limb-demo-screenshot")
    try:
        shot = pool.submit(_screenshot, out, model, sq, settings, html_notes)
        return _run_rest(out, model, table, tinfo, sq, settings, warm, step_s, notes,
                         html_notes, shot, load1, quick, t_start, report)
    finally:
        pool.shutdown(wait=True)


def _run_rest(out: Path, model: Any, table: Any, tinfo: dict[str, Any], sq: dict[str, Any],
              settings: DemoSettings, warm: Any, step_s: dict[str, float], notes: list[str],
              html_notes: list[str], shot: Future[tuple[Path | None, float]],
              load1: float, quick: bool, t_start: float, report: Report) -> DemoResult:
    """Steps 4-8 of :func:`run_demo` (the page's screenshot is taken by ``shot`` meanwhile)."""
    t0 = time.perf_counter()
    report("limb demo: step 4/8: FDM vs SGM (the 2022 paper's Table 3)")
    agree = model_agreement()
    step_s["FDM vs SGM"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    report("limb demo: step 5/8: the EMG-driven ankle identification (CMA-ES)")
    ank = ankle_identification(settings)
    step_s["ankle"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    report("limb demo: step 6/8: the EMG-informed QP on walk36")
    fu = fusion(model, table, ank, settings)
    step_s["fusion"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    report("limb demo: step 7/8: EMG-informed estimation on walk36 (nine channels: calibrate, "
           "hybrid, assisted)")
    ei = emg_informed(model, settings)
    step_s["EMG-informed"] = time.perf_counter() - t0
    report("limb demo: step 8/8: files, plots, the Meshcat page")
    t0 = time.perf_counter()
    files: list[Path] = []
    p = out / "squat_forces.sto"
    _write_squat_sto(p, model, sq, tinfo)
    files.append(p)
    try:
        files += _plots(out, model, sq, ank, fu)
    except DependencyError as exc:  # a base install: the report without its pictures
        notes.append(f"no plots: {exc}")
    p = out / "fusion_effect.csv"
    _fusion_csv(p, fu["rows"])
    files.append(p)
    p = out / "emg_model.json"
    ei["model"].save(p)
    files.append(p)
    step_s["files and plots"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    try:
        files.append(_html(out, model, sq, settings))
    except DependencyError as exc:
        notes.append(f"no Meshcat page: {exc}")
    step_s["html"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    png, step_s["screenshot"] = shot.result()
    # (taken alongside steps 4-7: its own time above, the wait for it here)
    step_s["screenshot wait"] = time.perf_counter() - t0
    notes += html_notes
    if png is not None:
        files.append(png)
    # summary
    b = sq["qp"]["batch"]
    ms = model.muscles
    peak = np.nanmax(b.forces, axis=0)
    top = [int(i) for i in np.argsort(peak)[::-1][:6]]
    fmag = np.linalg.norm(sq["force"], axis=1)
    res = ank["result"]
    S: dict[str, Any] = {
        "quick": quick,
        "model": {"coordinates": model.n, "muscles": len(ms.names)},
        "table": tinfo,
        "squat": {
            "samples": int(sq["time"].size),
            "rate_hz": float(1.0 / np.median(np.diff(sq["time"]))),
            "foot_force_N": [float(fmag.min()), float(fmag.max())],
            "knee_max_deg": float(np.degrees(sq["Q"][:, model.knee_index].max())),
            "qp": {"timing": sq["qp"]["timing"], "flags": sq["qp"]["flags"]},
            "dual": {"timing": sq["dual"]["timing"], "flags": sq["dual"]["flags"],
                     "max_abs_force_difference_to_qp_N": float(np.nanmax(np.abs(
                         sq["dual"]["batch"].forces - sq["qp"]["batch"].forces)))},
            "closed-form": {"timing": sq["closed-form"]["timing"],
                            "flags": sq["closed-form"]["flags"]},
            "timing_note": "per-sample wall time of Session.tick on its own sample (first "
                           "sample left out, garbage collector off), this machine, "
                           "OPENBLAS_NUM_THREADS="
                           + os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
            "load_average_1min": load1,
            "out_of_band": int(sq["qp"]["flags"]["out_of_band"]),
            "peak_forces_N": {ms.names[i]: float(peak[i]) for i in top},
            "vasti_peak_N": {m: float(peak[ms.index(m)])
                             for m in ("vas_med_r", "vas_int_r", "vas_lat_r")},
            "knee_contact_peak_N": float(np.nanmax(b.knee[:, 0])),
            "acl_peak_N": float(np.nanmax(b.knee[:, 2])),
            "pcl_peak_N": float(np.nanmax(b.knee[:, 3])),
            "max_abs_residual_Nm": float(np.nanmax(np.abs(b.residual))),
        },
        "fdm_vs_sgm": agree,
        "ankle": {
            "method": "cmaes", "evaluations": int(res.evaluations), "seconds": res.seconds,
            "window_s": list(IDENTIFICATION_WINDOW_S), "warmup_s": WARMUP_S,
            "fit_rmse_Nm": res.rmse, "geometry": "limb_geometry() (limb model lengths)",
            "score_filter": "ID moment low-passed at 10 Hz (Butterworth 4, zero phase)",
            "scores": {k: dataclasses.asdict(v) for k, v in ank["scores"].items()},
            "window_scores": {k: dataclasses.asdict(v)
                              for k, v in ank["window_scores"].items()},
            "parameters": dict(zip(res.names, [float(x) for x in res.x], strict=True)),
        },
        "fusion": {"window_s": fu["window_s"], "weights": list(settings.fusion_weights),
                   "rows": fu["rows"], "dynamics": "floating base, full RNEA, 6 Hz low-pass",
                   "id_check": fu["id_check"], "free_ankle": fu["free_ankle"],
                   "emg_muscles": list(EMG_MUSCLES)},
        "emg_informed": {k: v for k, v in ei.items() if k != "model"}
        | {"calibration_window_s": list(IDENTIFICATION_WINDOW_S),
           "score_filter": "ID moment low-passed at 10 Hz; held out: outside the window "
                           f"+- {WARMUP_S:g} s", "mass_kg": WALK36_MASS_KG},
        "notes": notes,
        "out_dir": str(out),
        "files": [p.name for p in files] + ["summary.json", "summary.txt"],
        "step_seconds": step_s,
        "warmup": {"steps": warm.steps, "compiled": list(warm.compiled)},
    }
    S["seconds"] = time.perf_counter() - t_start
    text = _summary_text(S)
    atomic_write(out / "summary.json", json.dumps(S, indent=2, allow_nan=True) + "\n")
    atomic_write(out / "summary.txt", text + "\n")
    files += [out / "summary.json", out / "summary.txt"]
    return DemoResult(out, S, text, tuple(files), S["seconds"], tuple(notes))
