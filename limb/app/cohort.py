"""Cohort runs on Dask (``limb cohort run``; ``pip install "limb[cohort]"``).

A manifest (CSV, one row per trial) lists subjects and trials; each subject's model and table
are built once, through the artefact cache and its file lock (:mod:`offline_tables.cache`), and
its trials fan out as Dask tasks. A trial runs exactly what ``limb estimate`` runs
(:func:`online.trial.estimate_trial`), so its rows equal that command's on the same files
(with an ``emg_model.json``: ``limb estimate --emg --emg-model [--mode] [--emg-weight]``).

Manifest columns (header row; paths relative to the manifest's folder)

=============  ==========================================================================
column         meaning
=============  ==========================================================================
``subject``    subject id (letters, digits, ``_ . -``); rows of one subject share a model
``trial``      trial id, unique within the subject
``kinematics`` the coordinates (``.mot``/``.sto``/``.csv``), as ``limb estimate``
``loads``      the foot loads (optional)
``emg``        EMG envelopes on any time base (optional; needs ``emg_model``)
``emg_model``  the EMG model file, either kind, told apart by the file's own artefact kind
               (:mod:`limb.app.emgfile`): an ankle parameter file (``limb ankle identify``:
               its Hill forces the fusion solver's targets) or an ``emg_model.json``
               (``limb emg calibrate``, ``limb emg from-ankle``: the EMG-informed modes,
               the trial run as ``limb estimate --emg --emg-model``; the solver ``dual``
               when ``--solver`` is the default closed form)
``mode``       ``hybrid`` (empty: the default) or ``assisted``: an ``emg_model.json``'s
               EMG-informed mode (as ``limb estimate --mode``; optional)
``emg_weight`` the hybrid targets' weight (empty: 1; as ``limb estimate --emg-weight``)
``model``      the subject's model folder, or empty / ``default`` (the shipped limb)
``static``     a static marker trial (``.trc``/``.c3d``) to scale gait2392 to the subject
               (instead of ``model``; the scaled model is cached, built once)
``mass_kg``    the subject's mass [kg]: the body weight of every trial's ``_BW`` columns
               and load checks, and the scaling's (optional; without it the model's own
               mass, a scaled model's estimated from its segments' volumes: warned)
=============  ==========================================================================

Results (``-o results/``)

- ``forces/<subject>__<trial>.parquet``: one Parquet dataset (read it with
  :func:`read_forces`): per sample ``subject``, ``trial``, ``time``
  and the columns of ``limb estimate`` (``<muscle>_force_N``, the knee columns,
  ``tau_*``, ``residual_*``, the pelvis loads (floating base only), ``flags``); a trial with
  an ``emg_model.json`` adds that command's ``<muscle>_emg_activation`` (and, ``qiu2024``,
  ``<muscle>_emg_force_N``) columns. :func:`read_forces` reads every file's columns (the
  union of their schemas; a column a file lacks is null in its rows), where a plain
  ``pyarrow.dataset.dataset("results/forces")`` takes the columns of its first file only and
  drops the others' extra columns;
- ``status/<subject>__<trial>.json``: per trial ``ok`` or ``failed`` with the error line,
  the ``warnings`` ``limb estimate`` would print (loads in kN, implausible samples, a mass
  estimated by the scaling; also said on the console), the inputs' hash, the time; a re-run
  skips trials whose status is ``ok`` with the same inputs;
- ``summary.csv``: per trial the status, the ``warnings`` (`` | ``-separated), samples,
  ``mode`` (the dynamic model and base), the ``solver`` and ``emg_mode`` (the EMG-informed
  mode, empty without) that ran, peaks (the largest value, signed: a tension or a pushing
  muscle is negative, never a peak) and means of every force, the knee contact's also in
  body weights (``mass_kg``, ``peak_knee_contact_normal_BW``,
  ``mean_knee_contact_normal_BW``; the knee's over the rows without flag ``tension``, which
  are not a contact force), flag counts;
- ``plots/<subject>.png``: knee contact and cruciate forces of the subject's trials.

Schedulers: ``local`` (a :class:`distributed.LocalCluster` of ``workers`` processes on this
machine, one thread each), ``processes`` (dask's multiprocessing scheduler, no
``distributed``), ``tcp://HOST:PORT`` (an existing ``distributed`` scheduler; its workers must
see the same files and cache folder). A failure is recorded per trial and never stops the
others.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import re
import socket
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import numpy as np

from limb.conventions import check_body_mass
from limb.errors import ArtefactError, DataFileError, InputError, LimbError

__all__ = ["COLUMNS", "CohortOptions", "CohortReport", "SubjectSpec", "TrialSpec",
           "read_forces", "read_manifest", "run_cohort", "run_subject", "run_trial",
           "trial_key"]

COLUMNS: Final[tuple[str, ...]] = ("subject", "trial", "kinematics", "loads", "emg",
                                   "emg_model", "mode", "emg_weight", "model", "static",
                                   "mass_kg")
_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
SUBJECT_MODEL_REVISION: Final[int] = 1
"""Bumped when the scaling of a static trial changes (cached subject models are rebuilt)."""


# ----------------------------------------------------------------------------- the manifest
@dataclass(frozen=True)
class SubjectSpec:
    """One subject: ``model`` folder (``None``: the shipped limb) or ``static`` trial to scale
    (with ``mass_kg``)."""

    subject: str
    model: str | None = None
    static: str | None = None
    mass_kg: float | None = None


@dataclass(frozen=True)
class TrialSpec:
    """One trial of the manifest (absolute paths; ``None`` where absent). ``mode``,
    ``emg_weight``: an ``emg_model.json``'s EMG-informed mode and weight as given (``None``:
    the defaults, ``hybrid`` and 1)."""

    subject: str
    trial: str
    kinematics: str
    loads: str | None = None
    emg: str | None = None
    emg_model: str | None = None
    mode: str | None = None
    emg_weight: float | None = None

    @property
    def stem(self) -> str:
        """``<subject>__<trial>``, the trial's file name in the results."""
        return f"{self.subject}__{self.trial}"


def read_manifest(path: str | Path) -> tuple[list[SubjectSpec], list[TrialSpec]]:
    """Subjects and trials of a manifest (see the module documentation).

    Raises
    ------
    DataFileError : no such file, a missing ``subject``/``trial``/``kinematics`` column or
        value, a bad id, a repeated trial, a subject whose rows disagree on its model.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise DataFileError(f"{p}: cannot read the manifest ({exc.strerror or exc}); give a "
                            "CSV with columns " + ", ".join(COLUMNS)) from None
    rows = list(csv.DictReader(line for line in text.splitlines()
                               if line.strip() and not line.lstrip().startswith("#")))
    if not rows:
        raise DataFileError(f"{p}: no trials; the manifest is a CSV with a header row ("
                            f"{', '.join(COLUMNS)}) and one row per trial")
    head = [h.strip() for h in rows[0]]
    unknown = [h for h in head if h not in COLUMNS]
    if unknown:
        raise DataFileError(f"{p}: unknown column {unknown[0]!r}; valid columns are: "
                            f"{', '.join(COLUMNS)}")
    for need in ("subject", "trial", "kinematics"):
        if need not in head:
            raise DataFileError(f"{p}: no {need!r} column; the manifest needs subject, "
                                "trial, kinematics (and optionally loads, emg, emg_model, "
                                "mode, emg_weight, model, static, mass_kg)")
    base = p.resolve().parent

    def path_of(v: str | None) -> str | None:
        v = (v or "").strip()
        return str((base / v).resolve()) if v else None

    subjects: dict[str, SubjectSpec] = {}
    trials: list[TrialSpec] = []
    seen: set[tuple[str, str]] = set()
    for i, raw in enumerate(rows, start=2):
        r = {k.strip(): (v or "").strip() for k, v in raw.items() if k is not None}
        where = f"{p}: row {i}"
        for key in ("subject", "trial"):
            if not _ID.fullmatch(r.get(key, "")):
                raise DataFileError(f"{where}: {key} {r.get(key, '')!r} must be letters, "
                                    "digits, '_', '.', '-' (starting with a letter or digit)")
        if not r.get("kinematics"):
            raise DataFileError(f"{where}: no kinematics file")
        sid, tid = r["subject"], r["trial"]
        if (sid, tid) in seen:
            raise DataFileError(f"{where}: trial {tid!r} of subject {sid!r} is listed twice")
        seen.add((sid, tid))
        model = r.get("model", "")
        mass = r.get("mass_kg", "")
        try:
            mass_kg = float(mass) if mass else None
        except ValueError:
            mass_kg = math.nan
        if mass_kg is not None:
            try:
                check_body_mass(mass_kg, "mass_kg")
            except InputError as e:
                raise DataFileError(f"{where}: {e}") from None
        if model not in ("", "default") and r.get("static"):
            raise DataFileError(f"{where}: give either model or static for subject {sid!r}, "
                                "not both")
        spec = SubjectSpec(sid, None if model in ("", "default") else path_of(model),
                           path_of(r.get("static")), mass_kg)
        if sid in subjects and subjects[sid] != spec:
            raise DataFileError(f"{where}: subject {sid!r} has another model, static trial or "
                                "mass than in its earlier rows; one subject, one model")
        subjects[sid] = spec
        emg, emg_model = path_of(r.get("emg")), path_of(r.get("emg_model"))
        if bool(emg) != bool(emg_model):
            raise DataFileError(f"{where}: emg and emg_model go together (EMG envelopes and "
                                "the EMG model file that reads them: an ankle parameter file "
                                "or an emg_model.json)")
        mode, weight = _emg_options(r, where, emg_model)
        t = TrialSpec(sid, tid, path_of(r["kinematics"]) or "", path_of(r.get("loads")), emg,
                      emg_model, mode, weight)
        same = next((o for o in trials if replace(o, trial=tid) == t), None)
        if same is not None:
            raise DataFileError(f"{where}: trial {tid!r} of subject {sid!r} repeats trial "
                                f"{same.trial!r} (the same files and options): it would count "
                                "twice in the subject's means and plots; drop one of the rows")
        trials.append(t)
    return list(subjects.values()), trials


def _emg_options(r: Mapping[str, str], where: str, emg_model: str | None
                 ) -> tuple[str | None, float | None]:
    """A row's ``mode`` and ``emg_weight`` (``None`` where empty), checked."""
    from limb.app.commands.args import EMG_MODES

    mode = r.get("mode", "") or None
    text = r.get("emg_weight", "")
    weight = None
    if text:
        try:
            weight = float(text)
        except ValueError:
            weight = math.nan
        if not (math.isfinite(weight) and weight >= 0):
            raise DataFileError(f"{where}: emg_weight {text!r} must be a number >= 0 (the "
                                "hybrid targets' weight, as limb estimate --emg-weight; empty: "
                                "1)")
    if mode is not None and mode not in EMG_MODES:
        raise DataFileError(f"{where}: mode {mode!r} must be {' or '.join(EMG_MODES)} (an "
                            "emg_model.json's EMG-informed mode, as limb estimate --mode; "
                            "empty: hybrid)")
    if (mode is not None or weight is not None) and emg_model is None:
        given = " and ".join(k for k, v in (("mode", mode), ("emg_weight", weight))
                             if v is not None)
        raise DataFileError(f"{where}: {given} without emg_model; the EMG-informed modes need "
                            "emg and an emg_model.json (limb emg calibrate or limb emg "
                            f"from-ankle): give them, or leave {given} empty")
    return mode, weight


# ----------------------------------------------------------------------------- options
@dataclass(frozen=True)
class CohortOptions:
    """What every trial runs with: ``table`` (``default``, ``quick``, ``none`` or a file),
    ``solver``, ``dynamic``, ``cutoff_hz`` [Hz] (as ``limb estimate``)."""

    table: str = "default"
    solver: str = "closed-form"
    dynamic: bool = False
    cutoff_hz: float = 6.0


@dataclass(frozen=True)
class SubjectResult:
    """A subject's prepared artefacts: ``model_dir`` (``None``: the shipped limb),
    ``table_path`` (``None``: no table), the build time [s], or the ``error`` line."""

    subject: str
    model_dir: str | None
    table_path: str | None
    seconds: float = 0.0
    error: str = ""
    mass_kg: float | None = None
    """The manifest's ``mass_kg`` (``None``: the model's own mass is the body weight)."""
    warning: str = ""
    """Said of every trial of the subject (a mass estimated by the scaling)."""


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if isinstance(exc, LimbError):
        return text or type(exc).__name__
    where = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
    at = f" at {Path(where.filename).name}:{where.lineno}" if where else ""
    return f"{type(exc).__name__}{at}: {text}"


def _sha(path: str | None) -> str:
    if path is None:
        return ""
    from limb.artefact import file_sha256

    try:
        return file_sha256(path)
    except (OSError, LimbError):  # missing: the trial's own run records the error
        return "missing"


def _subject_model(spec: SubjectSpec) -> str | None:
    """The subject's model folder: given, the shipped limb, or scaled from its static trial
    (cached, built once under the cache's lock)."""
    if spec.static is None:
        return spec.model
    from limb import __version__
    from limb.artefact import canonical_hash
    from offline_tables.cache import artefact

    key = hashlib.sha256(canonical_hash({
        "static": _sha(spec.static), "mass_kg": spec.mass_kg, "limb": __version__,
        "revision": SUBJECT_MODEL_REVISION}).encode()).hexdigest()[:16]

    def build(path: Path) -> None:
        import shutil

        from limb.app.commands.markers import read_markers
        from limb.markers import default_marker_set
        from limb.osim import load_osim
        from offline_tables.calibration import calibrate, default_generic_osim

        tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        calibrate(load_osim(default_generic_osim()), default_marker_set(),
                  read_markers(spec.static), tmp, mass=spec.mass_kg)  # type: ignore[arg-type]
        shutil.rmtree(path, ignore_errors=True)  # a damaged earlier build
        os.replace(tmp, path)

    def load(path: Path) -> Path:
        if not (path / "limb_right.json").is_file():
            raise ArtefactError(f"subject model '{path}' is incomplete; it is rebuilt",
                                "truncated")
        return path

    got = artefact(f"subject-model-{key}", build, load,
                   what=f"scaled model of subject {spec.subject}",
                   note=f"from {Path(spec.static).name}")
    return str(got.value)


def run_subject(spec: SubjectSpec, options: CohortOptions) -> SubjectResult:
    """Build (or find) a subject's model and table, once (the artefact cache and its lock);
    never raises (the error line is in the result)."""
    t0 = time.perf_counter()
    try:
        from limb.model import LimbModel

        model_dir = _subject_model(spec)
        table_path = None
        warning = ""
        if spec.mass_kg is None and spec.static:
            m = LimbModel(model_dir).body_mass
            warning = (f"warning: subject {spec.subject} has no mass_kg: its body weight is "
                       f"the scaled model's mass, {m:.1f} kg, estimated from the segments' "
                       "volumes (give the measured mass_kg)")
        if options.table != "none":
            model = LimbModel(model_dir)
            if options.table == "default":
                from offline_tables.cache import load_default_table

                table_path = str(load_default_table(model).path)
            elif options.table == "quick":
                from offline_tables.cache import quick_table

                table_path = str(quick_table(model).path)
            else:
                table_path = str(Path(options.table).resolve())
        return SubjectResult(spec.subject, model_dir, table_path, time.perf_counter() - t0,
                             mass_kg=spec.mass_kg, warning=warning)
    except Exception as exc:  # recorded: never stops the other subjects
        return SubjectResult(spec.subject, None, None, time.perf_counter() - t0,
                             _one_line(exc))


# ----------------------------------------------------------------------------- one trial
_LOADED: dict[tuple[str | None, str], Any] = {}
_LOADED_MAX = 4  # tables kept per worker process (a default one is 60-110 MB in memory)


def _table(model_dir: str | None, path: str | None) -> Any:
    if path is None:
        return None
    key = (model_dir, path)
    if key not in _LOADED:
        from limb.model import LimbModel
        from online.table import CoefficientTable

        while len(_LOADED) >= _LOADED_MAX:
            _LOADED.pop(next(iter(_LOADED)))
        _LOADED[key] = CoefficientTable.load(path, LimbModel(model_dir))
    return _LOADED[key]


_RESULTS_REVISION = 2


def trial_key(trial: TrialSpec, subject: SubjectSpec, options: CohortOptions) -> str:
    """The hash of everything a trial's result depends on: its files' contents, the
    subject's model or static trial, the options, the limb version."""
    from limb import __version__
    from limb.artefact import canonical_hash

    files = {k: _sha(getattr(trial, k)) for k in ("kinematics", "loads", "emg", "emg_model")}
    if options.table not in ("default", "quick", "none"):
        # the table file's contents, not its path (ux17 3: a table rebuilt in place with
        # other settings left every trial "finished before")
        files["table"] = _sha(options.table)
    what: dict[str, Any] = {
        "files": files, "model": subject.model, "model_files": _model_hash(subject.model),
        "static": _sha(subject.static), "mass_kg": subject.mass_kg,
        "options": asdict(options), "limb": __version__,
        # the results' revision: 2, the manifest's mass_kg reaches the estimate of a subject
        # with a model folder and the peaks are signed (the results of 1 are re-run)
        "results": _RESULTS_REVISION}
    if trial.mode is not None or trial.emg_weight is not None:
        # (only when given: the keys of rows without them stay what they were)
        what["emg_options"] = {"mode": trial.mode, "emg_weight": trial.emg_weight}
    return hashlib.sha256(canonical_hash(what).encode()).hexdigest()


def _model_hash(folder: str | None) -> str:
    if folder is None:
        return ""
    h = hashlib.sha256()
    for f in sorted(Path(folder).glob("*.json")) + sorted(Path(folder).glob("*.urdf")):
        h.update(f.name.encode())
        h.update(_sha(str(f)).encode())
    return h.hexdigest()


def _estimate(trial: TrialSpec, subject: SubjectResult, options: CohortOptions) -> Any:
    from limb.io.loads import select_foot_loads
    from limb.io.storage import read_table
    from online.trial import estimate_trial

    table = _table(subject.model_dir, subject.table_path)
    kin = read_table(trial.kinematics)
    if kin.n_rows == 0:
        raise DataFileError(f"{trial.kinematics}: no data rows")
    loads, _ = select_foot_loads(trial.loads, None, "calcn_r")
    cutoff = options.cutoff_hz if options.cutoff_hz > 0 else None
    if trial.emg is None:
        return estimate_trial(kin, loads, model_dir=subject.model_dir, table=table,
                              solver=options.solver, dynamic=options.dynamic,
                              cutoff_hz=cutoff, table_text=subject.table_path,
                              source=trial.kinematics, mass=subject.mass_kg)
    from limb.app.emgfile import load_emg_file

    f = load_emg_file(trial.emg_model, "manifest column emg_model")  # type: ignore[arg-type]
    if f.emg_model is not None:
        # an emg_model.json: what 'limb estimate --emg --emg-model [--mode] [--emg-weight]'
        # runs, through the same function
        from limb.app.commands.args import EMG_MODE_DEFAULT, EMG_WEIGHT_DEFAULT
        from online.trial import emg_solver

        return estimate_trial(kin, loads, model_dir=subject.model_dir, table=table,
                              solver=emg_solver(options.solver), dynamic=options.dynamic,
                              cutoff_hz=cutoff, table_text=subject.table_path,
                              source=trial.kinematics, emg=read_table(trial.emg),
                              mass=subject.mass_kg,
                              emg_model=f.emg_model,
                              emg_mode=trial.mode if trial.mode is not None
                              else EMG_MODE_DEFAULT,
                              emg_weight=trial.emg_weight if trial.emg_weight is not None
                              else EMG_WEIGHT_DEFAULT)
    if trial.mode is not None or trial.emg_weight is not None:
        given = " and ".join(k for k, v in (("mode", trial.mode),
                                            ("emg_weight", trial.emg_weight)) if v is not None)
        raise DataFileError(f"{given} of trial {trial.trial!r}: its emg_model "
                            f"'{trial.emg_model}' is an ankle parameter file ({f.kind!r}), "
                            "whose Hill forces are the fusion solver's targets (no "
                            "EMG-informed mode); leave them empty, or give an emg_model.json "
                            "(limb emg calibrate or limb emg from-ankle)")
    # an ankle parameter file: the ankle model's Hill forces (its envelopes resampled onto the
    # kinematics) as the fusion solver's targets
    from limb.ankle.predictor import AnklePredictor
    from limb.model import LimbModel
    from limb.trial import prepare_trial
    from online.session import AnkleHill, Session
    from online.trial import TrialResult

    leg = LimbModel(subject.model_dir)
    prep = prepare_trial(kin, loads, leg, dynamic=options.dynamic, cutoff_hz=cutoff,
                         mass=subject.mass_kg)
    rate = 1.0 / float(np.median(np.diff(prep.time)))
    hill = AnkleHill(AnklePredictor(f.params, f.geometry, rate))  # type: ignore[arg-type]
    e = read_table(trial.emg)
    missing = [mu for mu in hill.muscles if not e.has(mu)]
    if missing:
        raise DataFileError(f"{trial.emg}: no EMG column {missing[0]!r} for the EMG model's "
                            f"muscles {', '.join(hill.muscles)}")
    E = np.column_stack([np.interp(prep.time, e.time, e.column(mu)) for mu in hill.muscles])
    out = Session(leg, table, hill=hill).run(prep, emg=E)
    return TrialResult(prep.time, out, leg.coordinates, prep.pelvis_load, prep.notes,
                       prep.mode, "fusion", subject.model_dir or "default limb",
                       str(subject.table_path), True, trial.kinematics)


def _frame(trial: TrialSpec, res: Any) -> Any:
    """A pyarrow table of the trial's rows: subject, trial, time, the result's columns (the
    pelvis loads for a floating base only: a fixed-base trial has none, and
    :func:`read_forces` gives its rows null there, not an unflagged NaN)."""
    from limb.optional import require

    pa = require("pyarrow", "cohort", "limb cohort")

    labels, data = res.columns()
    cols: dict[str, Any] = {"subject": pa.array([trial.subject] * data.shape[0]),
                            "trial": pa.array([trial.trial] * data.shape[0]),
                            "time": pa.array(res.time)}
    for j, lab in enumerate(labels):
        cols[lab] = pa.array(data[:, j])
    if "flags" in cols:
        cols["flags"] = pa.array(data[:, labels.index("flags")].astype(np.int64))
    # what ran, in the file's own metadata (a folder's files from runs with other options
    # can be told apart: pyarrow.parquet.read_schema(f).metadata)
    return pa.table(cols).replace_schema_metadata({
        "limb.solver": str(res.solver), "limb.emg_mode": str(res.emg_mode),
        "limb.mode": str(res.mode), "limb.model": str(res.model)})


def read_forces(out_dir: str | Path, columns: Sequence[str] | None = None, *,
                every_file: bool = False) -> Any:
    """A cohort's per-sample forces, the trials of its last run, as one ``pyarrow.Table``.

    With the run's ``summary.csv`` beside ``forces/``, the files of its ``ok`` trials are
    read; a file of an earlier run whose trial the last manifest no longer lists (run with
    other options, perhaps) is left out, with a warning (``every_file``: read them all).

    The files' schemas are unified first (``pyarrow.unify_schemas``): a column that only some
    trials have (the EMG-informed trials' ``<muscle>_emg_activation``, a subject model's own
    muscles) is kept, null in the rows of the trials without it. Nothing is dropped, as a
    dataset read with the first file's schema would.

    Parameters
    ----------
    out_dir : the cohort's results folder (``limb cohort run -o``) or its ``forces/``.
    columns : the columns to read (default all).
    every_file : read every Parquet file of ``forces/``, listed in the summary or not.

    Returns
    -------
    ``pyarrow.Table`` : the rows of every finished trial.

    Warns
    -----
    UserWarning : files left out (not trials of the summary).

    Raises
    ------
    DataFileError : no ``forces/`` Parquet files in ``out_dir``; a column of ``columns`` that
        no file has.
    """
    from limb.optional import require

    pa = require("pyarrow", "cohort", "limb cohort")
    ds = require("pyarrow.dataset", "cohort", "limb cohort")
    pq = require("pyarrow.parquet", "cohort", "limb cohort")

    root = Path(out_dir)
    folder = root / "forces" if (root / "forces").is_dir() else root
    files = sorted(str(f) for f in folder.glob("*.parquet"))
    if not files:
        raise DataFileError(f"{folder}: no Parquet files of a cohort's forces; give the "
                            "folder that 'limb cohort run -o' wrote (or its forces/)")
    summary = folder.parent / "summary.csv"
    if not every_file and summary.is_file():
        with open(summary, newline="") as fh:
            listed = {f"{r['subject']}__{r['trial']}.parquet" for r in csv.DictReader(fh)
                      if r.get("status") == "ok"}
        stale = [f for f in files if Path(f).name not in listed]
        if stale:
            import warnings

            warnings.warn(f"{folder}: {len(stale)} Parquet file(s) of trials the last run's "
                          f"summary.csv does not list left out (e.g. {Path(stale[0]).name}: "
                          "an earlier run's, perhaps with other options); read_forces(..., "
                          "every_file=True) reads them", UserWarning, stacklevel=2)
            files = [f for f in files if f not in stale]
            if not files:
                raise DataFileError(f"{folder}: none of the Parquet files is a trial of "
                                    f"{summary}; read_forces(..., every_file=True) reads them")
    schemas = []
    for f in files:
        try:
            schemas.append(pq.read_schema(f))
        except Exception as exc:  # (pyarrow's ArrowInvalid, OSError)
            raise DataFileError(
                f"{f}: not a whole Parquet file ({_one_line(exc)}); run the cohort's command "
                "again: it runs such a trial again") from None
    schema = pa.unify_schemas(schemas)
    if columns is not None:
        lacking = [c for c in columns if c not in schema.names]
        if lacking:
            raise DataFileError(f"{folder}: no file has the column(s) {', '.join(lacking)}; "
                                f"the columns are: {', '.join(schema.names)}")
    try:
        return ds.dataset(files, schema=schema, format="parquet").to_table(
            columns=list(columns) if columns is not None else None)
    except (OSError, ValueError) as exc:  # (ArrowInvalid is a ValueError)
        raise DataFileError(f"{folder}: a Parquet file is not whole ({_one_line(exc)}); run "
                            "the cohort's command again: it runs such a trial again") from None


def _summary(trial: TrialSpec, res: Any) -> dict[str, Any]:
    from online.knee import KNEE_COLUMNS
    from online.trial import flag_counts

    b = res.batch
    # "mode" is the dynamic model and base ("quasi-static, fixed base"); the manifest's own
    # "mode" column (the EMG-informed mode) is reported as "emg_mode", and the solver that
    # ran beside it (an emg_model.json row runs dual where the cohort's default is the closed
    # form)
    out: dict[str, Any] = {"samples": int(b.flags.size), "mode": res.mode,
                           "solver": res.solver, "emg_mode": res.emg_mode}
    from limb.conventions import FLAG_TENSION

    # the knee's peaks and means over the rows with a contact force (flag tension: the
    # closed form's antagonists pull the joint apart, "not a contact force": a mean over
    # them read 37-46 % low)
    pull = (b.flags & FLAG_TENSION) != 0
    for name, col in zip(KNEE_COLUMNS, b.knee.T, strict=True):
        out[f"peak_{name}"], out[f"mean_{name}"] = _peak_mean(np.where(pull, np.nan, col))
    kl = res.loads  # in body weights of the subject's mass (the manifest's, or the model's)
    out["mass_kg"] = kl.mass if kl is not None else math.nan
    out["peak_knee_contact_normal_BW"], out["mean_knee_contact_normal_BW"] = (
        _peak_mean(np.where(pull, np.nan, kl.normal_bw)) if kl is not None
        else (math.nan, math.nan))
    for name, col in zip(b.names, b.forces.T, strict=True):
        out[f"peak_{name}_force_N"], out[f"mean_{name}_force_N"] = _peak_mean(col)
    for name, n in flag_counts(b.flags).items():
        out[f"flags_{name}"] = n
    return out


def _warnings(res: Any, subject: SubjectResult) -> list[str]:
    """What ``limb estimate`` would have printed as warnings for the trial (its notes that
    are warnings, the implausible samples, the subject's mass estimated by the scaling, then
    what the outputs say of themselves: pushing muscles, a knee contact above in vivo)."""
    from limb.conventions import FLAG_IMPLAUSIBLE

    out = [n for n in res.notes if n.startswith("warning: ")]
    n_bad = int(np.count_nonzero(res.batch.flags & FLAG_IMPLAUSIBLE))
    if n_bad:
        out.append(f"warning: {n_bad} samples have an implausible foot load or motion: "
                   "skipped; check the loads' units, columns and the subject's mass_kg")
    if subject.warning:
        out.append(subject.warning)
    elif subject.mass_kg is None and res.loads is not None:  # (ux14 4: BW 23 % low, unsaid)
        out.append(f"warning: no mass_kg for subject {subject.subject}: the _BW columns and "
                   f"peaks are in body weights of the model's {res.loads.mass:.4g} kg; give "
                   "the subject's mass_kg in the manifest")
    return out + list(res.output_notes)


def _peak_mean(x: np.ndarray) -> tuple[float, float]:
    """The largest value (signed: a contact's tension, a closed-form muscle's push, are
    negative and never its peak) and the mean, over the finite samples."""
    ok = np.isfinite(x)
    if not ok.any():
        return math.nan, math.nan
    return float(np.max(x[ok])), float(np.mean(x[ok]))


def run_trial(trial: TrialSpec, subject: SubjectResult, options: CohortOptions, key: str,
              out_dir: str) -> dict[str, Any]:
    """One trial: :func:`online.trial.estimate_trial` (as ``limb estimate``), its Parquet file
    and status written atomically; never raises (a failure is the status, with the error
    line)."""
    from limb.io.atomic import atomic_write

    t0 = time.perf_counter()
    out = Path(out_dir)
    for sub in ("forces", "status"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    status: dict[str, Any] = {"subject": trial.subject, "trial": trial.trial, "key": key,
                              "model": subject.model_dir, "table": subject.table_path,
                              "kinematics": trial.kinematics, "worker_pid": os.getpid()}
    try:
        if subject.error:
            raise InputError(f"subject {trial.subject}: {subject.error}")
        res = _estimate(trial, subject, options)
        from limb.optional import require

        pa = require("pyarrow", "cohort", "limb cohort")
        pq = require("pyarrow.parquet", "cohort", "limb cohort")

        sink = pa.BufferOutputStream()
        pq.write_table(_frame(trial, res), sink, compression="zstd")
        atomic_write(out / "forces" / f"{trial.stem}.parquet", sink.getvalue().to_pybytes())
        status.update(status="ok", error="", summary=_summary(trial, res),
                      warnings=_warnings(res, subject))
    except Exception as exc:  # recorded per trial: never stops the others
        err = _one_line(exc)
        if "--no-unit-check" in err:  # (an option of limb estimate, not of a cohort)
            err = err.split(", or pass --no-unit-check")[0] + (
                "; limb cohort checks every trial's units: fix the file's header, or run "
                "this trial alone with 'limb estimate --no-unit-check'")
        status.update(status="failed", error=err, summary={})
    status["seconds"] = time.perf_counter() - t0
    atomic_write(out / "status" / f"{trial.stem}.json", json.dumps(status, indent=1) + "\n")
    return status


# ----------------------------------------------------------------------------- the run
@dataclass
class CohortReport:
    """What :func:`run_cohort` did: trials ``ran``, ``skipped`` (finished before), ``failed``
    (with their error lines), the wall time [s], the subjects' build times [s]."""

    ran: int = 0
    skipped: int = 0
    failed: list[tuple[str, str]] = field(default_factory=list)
    seconds: float = 0.0
    subject_seconds: dict[str, float] = field(default_factory=dict)
    statuses: list[dict[str, Any]] = field(default_factory=list)
    interrupted: int = 0
    """Trials left unfinished by an interrupt (Ctrl-C): the summary lists the finished ones;
    the same command resumes."""


def _finished(out: Path, trial: TrialSpec, key: str) -> dict[str, Any] | None:
    st = out / "status" / f"{trial.stem}.json"
    try:
        d = json.loads(st.read_text())
    except (OSError, ValueError):
        return None
    if d.get("status") == "ok" and d.get("key") == key and \
            _whole_parquet(out / "forces" / f"{trial.stem}.parquet",
                           d.get("summary", {}).get("samples")):
        return d
    return None


def _whole_parquet(path: Path, rows: Any) -> bool:
    """Whether ``path`` is a readable Parquet file of ``rows`` rows (its footer read; ux17 4:
    a truncated file was counted as finished, then crashed the plots)."""
    if not path.is_file():
        return False
    try:
        from limb.optional import require

        n = require("pyarrow.parquet", "cohort", "limb cohort").read_metadata(path).num_rows
    except Exception:  # (pyarrow's ArrowInvalid, OSError: not a whole file)
        return False
    return rows is None or n == rows


def run_cohort(manifest: str | Path, out_dir: str | Path, *, scheduler: str = "local",
               workers: int | None = None, options: CohortOptions | None = None,
               plots: bool = True, timeout_s: float | None = None,
               say: Callable[[str], None] = print) -> CohortReport:
    """Run every trial of ``manifest`` (see the module documentation).

    Parameters
    ----------
    scheduler : ``local``, ``processes`` or ``tcp://HOST:PORT``.
    workers : worker processes (``local``, ``processes``; default: the machine's cores).
    timeout_s : give up waiting for the distributed tasks after this long [s] (the trials not
        finished are then recorded as failed; ``None``: no limit).

    Raises
    ------
    DependencyError : dask, distributed or pyarrow missing. DataFileError : a bad manifest.
    InputError : an unknown scheduler.
    """
    from limb.optional import require

    dask = require("dask", "cohort", "limb cohort")
    require("pyarrow", "cohort", "limb cohort")
    opts = options or CohortOptions()
    if not (scheduler in ("local", "processes") or scheduler.startswith("tcp://")):
        raise InputError(f"--scheduler {scheduler!r} must be local, processes or "
                         "tcp://HOST:PORT")
    n_workers = workers or os.cpu_count() or 1
    if n_workers < 1:
        raise InputError(f"--workers {workers} must be >= 1")
    subjects, trials = read_manifest(manifest)
    out = Path(out_dir)
    for sub in ("forces", "status", "plots"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    with _run_lock(out):
        return _run_locked(dask, out, subjects, trials, opts, scheduler, n_workers, workers,
                           plots, timeout_s, say)


LOCK_NAME = ".limb-cohort.lock"
"""The results folder's lock file: one run writes a folder at a time (ux17 1: two runs into
one folder, closed form and dual, each said "108 trials ok"; 48 files held the other's
forces)."""


@contextlib.contextmanager
def _run_lock(out: Path) -> Iterator[None]:
    """Hold ``out``'s :data:`LOCK_NAME` (``flock``: released when the process ends, even
    killed) for the run; another run's holding it is an :class:`InputError` naming it."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - no flock (Windows): not locked
        yield
        return
    path = out / LOCK_NAME
    fh = open(path, "a+")  # noqa: SIM115 (held for the run)
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            who = fh.read().strip() or "another process"
            raise InputError(f"{out}: another limb cohort run ({who}) is writing this "
                             "results folder; wait for it to end, or give another -o") from None
        except OSError:  # pragma: no cover - a file system without locks (some NFS): unlocked
            yield
            return
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} on {socket.gethostname()}, started "
                 f"{time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        fh.flush()
        yield
    finally:
        fh.close()


def _run_locked(dask: Any, out: Path, subjects: Sequence[SubjectSpec],
                trials: Sequence[TrialSpec], opts: CohortOptions, scheduler: str,
                n_workers: int, workers: int | None, plots: bool, timeout_s: float | None,
                say: Callable[[str], None]) -> CohortReport:
    """:func:`run_cohort` holding the folder's lock."""
    t0 = time.perf_counter()
    by_id = {s.subject: s for s in subjects}
    report = CohortReport()
    pending: list[tuple[TrialSpec, str]] = []
    for tr in trials:
        key = trial_key(tr, by_id[tr.subject], opts)
        done = _finished(out, tr, key)
        if done is not None:
            report.skipped += 1
            report.statuses.append(done)
        else:
            pending.append((tr, key))
    if pending:
        # the summary lists the trials to run as pending before any of their files is
        # rewritten: a run killed outright (kill -9) leaves no summary calling a file ok that
        # it does not describe (ux17 2); read_forces leaves the pending trials' files out
        _write_summary(out / "summary.csv", report.statuses + [
            {"subject": tr.subject, "trial": tr.trial, "status": "pending",
             "error": "not run yet (a run of this folder was stopped before it)",
             "summary": {}} for tr, _ in pending], trials)
    need = sorted({tr.subject for tr, _ in pending})
    say(f"limb cohort: {len(trials)} trials of {len(subjects)} subjects; {report.skipped} "
        f"finished before, {len(pending)} to run on {scheduler}"
        + (f" ({n_workers} workers)" if not scheduler.startswith("tcp://")
           and (scheduler != "processes" or workers) else ""))
    if pending:
        delayed = dask.delayed
        subj = {sid: delayed(run_subject, pure=False)(by_id[sid], opts, dask_key_name=
                                                      f"subject-{sid}") for sid in need}
        tasks = [delayed(run_trial, pure=False)(tr, subj[tr.subject], opts, key, str(out),
                                                dask_key_name=f"trial-{tr.stem}")
                 for tr, key in pending]
        results: list[dict[str, Any]] = []
        try:
            _compute(dask, tasks, scheduler, n_workers, say, timeout_s, results)
        except KeyboardInterrupt:
            # the finished trials' files are whole (atomic); the summary lists them and the
            # same command resumes with the rest
            report.interrupted = len(pending) - len(results)
            say(f"limb cohort: interrupted after {len(results)} of {len(pending)} trials; "
                "the summary lists the finished ones; run the same command again to resume")
            report.statuses += results
            report.ran = len(results)
            report.failed = [(f"{s['subject']}/{s['trial']}", s["error"])
                             for s in report.statuses if s.get("status") != "ok"]
            _write_summary(out / "summary.csv", report.statuses, trials)
            report.seconds = time.perf_counter() - t0
            return report
        if scheduler == "processes":  # (distributed's results are said as they finish)
            for st in results:
                _say_status(st, say)
        answered = {(r["subject"], r["trial"]) for r in results}
        results += [{"subject": tr.subject, "trial": tr.trial, "status": "failed",
                     "error": f"not finished within {timeout_s:g} s", "summary": {}}
                    for tr, _ in pending if (tr.subject, tr.trial) not in answered]
        report.statuses += results
        report.ran = len(results)
    report.failed = [(f"{s['subject']}/{s['trial']}", s["error"]) for s in report.statuses
                     if s.get("status") != "ok"]
    _write_summary(out / "summary.csv", report.statuses, trials)
    if plots:
        _plots(out, subjects, report.statuses, say)
    report.seconds = time.perf_counter() - t0
    return report


def _compute(dask: Any, tasks: Sequence[Any], scheduler: str, workers: int,
             say: Callable[[str], None], timeout_s: float | None,
             results: list[dict[str, Any]]) -> None:
    """Run the tasks, appending each finished trial's status to ``results`` (kept when an
    interrupt stops the run). The local cluster's worker processes start with SIGINT ignored,
    so a Ctrl-C reaches this process only (they printed a traceback each): it closes them."""
    env = {"OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1",
           "LIMB_CACHE": str(_cache_folder())}
    if scheduler == "processes":
        saved = {k: os.environ.get(k) for k in env}
        os.environ.update(env)  # the spawned processes read them; this one has its numba
        try:
            results += list(dask.compute(*tasks, scheduler="processes", num_workers=workers))
            return
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    from limb.optional import require

    distributed = require("distributed", "cohort", "limb cohort")
    cluster = None
    if scheduler == "local":
        import signal

        was = signal.signal(signal.SIGINT, signal.SIG_IGN)  # (inherited by the workers)
        try:
            cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1,
                                               processes=True, host="127.0.0.1",
                                               dashboard_address=None, env=env,
                                               silence_logs=40)
        finally:
            signal.signal(signal.SIGINT, was)
        client = distributed.Client(cluster)
    else:
        try:
            client = distributed.Client(scheduler, timeout=_CONNECT_TIMEOUT_S)
        except OSError as exc:  # (distributed's connect timeout is an OSError)
            raise InputError(f"--scheduler {scheduler}: no dask scheduler answered within "
                             f"{_CONNECT_TIMEOUT_S:g} s ({str(exc).splitlines()[0]}); start one "
                             "('dask scheduler' and its workers) or use --scheduler local"
                             ) from None
    futures: list[Any] = []
    try:
        futures = client.compute(list(tasks))
        finished = 0
        try:
            for fut in distributed.as_completed(futures, timeout=timeout_s):
                finished += 1
                results.append(_result(fut, say))
                if finished % 50 == 0 or finished == len(futures):
                    say(f"  {finished}/{len(futures)} trials done")
        except TimeoutError:
            say(f"limb: note: {len(futures) - finished} trials not finished within "
                f"{timeout_s:g} s")
    except KeyboardInterrupt:
        if futures:
            client.cancel(futures)
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


_CONNECT_TIMEOUT_S = 15.0


def _result(fut: Any, say: Callable[[str], None]) -> dict[str, Any]:
    """A finished future's status (a worker that died under its task: a failed status)."""
    try:
        st: dict[str, Any] = fut.result()
    except Exception as exc:  # a worker died under the task: recorded, not fatal
        name = str(fut.key).removeprefix("trial-")
        sub, _, tri = name.partition("__")
        st = {"subject": sub, "trial": tri, "status": "failed", "error": _one_line(exc),
              "summary": {}}
    _say_status(st, say)
    return st


def _say_status(st: Mapping[str, Any], say: Callable[[str], None]) -> None:
    if st.get("status") != "ok":
        say(f"  failed {st['subject']}/{st['trial']}: {st['error']}")
    for w in st.get("warnings", ()):
        say(f"  {st['subject']}/{st['trial']}: {w}")


def _cache_folder() -> Path:
    from offline_tables.cache import cache_dir

    return cache_dir()


def _write_summary(path: Path, statuses: Sequence[Mapping[str, Any]],
                   trials: Sequence[TrialSpec]) -> None:
    from limb.io.atomic import atomic_write

    order = {(t.subject, t.trial): i for i, t in enumerate(trials)}
    rows = sorted(statuses, key=lambda s: order.get((s["subject"], s["trial"]), 1 << 30))
    keys: list[str] = []
    for s in rows:
        for k in s.get("summary", {}):
            if k not in keys:
                keys.append(k)
    head = ["subject", "trial", "status", "error", "warnings", "seconds", *keys]
    text = io.StringIO()
    # the csv module quotes what needs it: "mode" is e.g. "quasi-static, fixed base", and an
    # error line may hold commas and quotes (written by hand, the comma split the row)
    w = csv.writer(text, lineterminator="\n")
    w.writerow(head)
    for s in rows:
        summ = s.get("summary", {})
        vals = [s["subject"], s["trial"], s.get("status", ""), str(s.get("error", "")),
                " | ".join(w.removeprefix("warning: ") for w in s.get("warnings", ())),
                f"{s.get('seconds', math.nan):.4g}"]
        for k in keys:
            v = summ.get(k, "")
            vals.append(f"{v:.6g}" if isinstance(v, float) else str(v))
        w.writerow(vals)
    atomic_write(path, text.getvalue())


_LEGEND_MAX = 12


def _plots(out: Path, subjects: Sequence[SubjectSpec], statuses: Sequence[Mapping[str, Any]],
           say: Callable[[str], None]) -> None:
    from limb.errors import DependencyError

    try:
        from limb.optional import require

        matplotlib = require("matplotlib", "plots", "the cohort plots")
        matplotlib.use("Agg")
        plt = require("matplotlib.pyplot", "plots", "the cohort plots")
        pq = require("pyarrow.parquet", "cohort", "limb cohort")
    except DependencyError as exc:
        say(f"limb: note: no plots ({exc})")
        return

    from limb.io.atomic import atomic_write

    for sub in subjects:
        ok = [s for s in statuses if s["subject"] == sub.subject and s.get("status") == "ok"]
        if not ok:
            continue
        fig, axes = plt.subplots(3, 1, figsize=(9, 7), dpi=90, sharex=True)
        for s in ok:
            f = out / "forces" / f"{s['subject']}__{s['trial']}.parquet"
            t = pq.read_table(f, columns=["time", "knee_contact_normal_N", "acl_force_N",
                                          "pcl_force_N"]).to_pydict()
            tt = np.asarray(t["time"])
            x = (tt - tt[0]) / max(tt[-1] - tt[0], 1e-9) * 100.0
            for ax, col in zip(axes, ("knee_contact_normal_N", "acl_force_N", "pcl_force_N"),
                               strict=True):
                ax.plot(x, t[col], lw=0.9, label=s["trial"])
        for ax, lab in zip(axes, ("knee contact normal [N]", "ACL [N]", "PCL [N]"),
                           strict=True):
            ax.set_ylabel(lab)
            ax.grid(alpha=0.3)
        if len(ok) <= _LEGEND_MAX:  # (more: a legend would cover the plot)
            axes[0].legend(fontsize=7, ncol=4, loc="upper right")
        axes[0].set_title(f"subject {sub.subject}: {len(ok)} trials"
                          + (f" (no legend beyond {_LEGEND_MAX})"
                             if len(ok) > _LEGEND_MAX else ""), fontsize=10)
        axes[-1].set_xlabel("trial time [%]")
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        plt.close(fig)
        atomic_write(out / "plots" / f"{sub.subject}.png", buf.getvalue())


# ----------------------------------------------------------------------------- a synthetic one
def synthetic_cohort(folder: str | Path, factors: Sequence[float] = (0.94, 1.0, 1.06), *,
                     trials: Sequence[str] = ("squat_0kg", "squat_6kg", "squat_12kg"),
                     static: str | Path | None = None, bad_trial: bool = False,
                     copies: int = 1) -> Path:
    """Write a synthetic cohort: one subject per factor, scaled copies of a bundled static
    trial (subject01's markers times the factor; from ``tests/fixtures`` or ``static``), each
    with the bundled squat trials (kinematics and foot loads, copied). ``bad_trial`` adds a
    trial whose kinematics file does not exist (a recorded failure); ``copies`` lists each trial
    that many times (ids ``<trial>_c<k>``, the same files: for throughput). Returns the
    manifest.

    Raises
    ------
    DataFileError : no static trial found.
    """
    import shutil
    from importlib import resources

    from limb.io.trc import read_trc, write_trc

    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    src = Path(static) if static else \
        Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "subject01" / \
        "subject01_static.trc"
    if not src.is_file():
        raise DataFileError(f"{src}: no static trial for the synthetic cohort; give static=")
    base = read_trc(src)
    squat = resources.files("limb") / "data" / "squat"
    lines = ["subject,trial,kinematics,loads,static,mass_kg"]
    for k, f in enumerate(factors):
        sid = f"s{k + 1:03d}"
        d = root / sid
        d.mkdir(exist_ok=True)
        write_trc(d / "static.trc", base.names, base.time, base.positions * f)
        for tr in trials:
            for part in ("ik", "loads"):
                with resources.as_file(squat / f"{tr}_{part}.mot") as p:
                    shutil.copyfile(p, d / f"{tr}_{part}.mot")
            for c in range(copies):
                tid = tr if copies == 1 else f"{tr}_c{c + 1}"
                lines.append(f"{sid},{tid},{sid}/{tr}_ik.mot,{sid}/{tr}_loads.mot,"
                             f"{sid}/static.trc,{72.0 * f ** 3:.2f}")
        if bad_trial and k == 0:
            lines.append(f"{sid},missing,{sid}/missing_ik.mot,,{sid}/static.trc,"
                         f"{72.0 * f ** 3:.2f}")
    manifest = root / "manifest.csv"
    manifest.write_text("\n".join(lines) + "\n")
    return manifest
