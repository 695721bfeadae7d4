"""limb cohort run on a real dask.distributed LocalCluster of 2 workers over a synthetic cohort
(three scaled copies of subject01's static trial, the bundled squats): every trial equals
``limb estimate`` on that trial alone; a failure is recorded and stops nothing; a re-run (the
CLI, dask's processes scheduler) skips the finished trials; the subjects' models and tables
are built once in the artefact cache."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from limb.errors import DataFileError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):  # type: ignore[no-untyped-def]
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    from limb.app.cohort import CohortOptions, run_cohort, synthetic_cohort

    tmp = tmp_path_factory.mktemp("cohort")
    cache = tmp / "cache"
    old = os.environ.get("LIMB_CACHE")
    os.environ["LIMB_CACHE"] = str(cache)
    try:
        manifest = synthetic_cohort(tmp / "in", (0.94, 1.0, 1.06),
                                    trials=("squat_0kg", "squat_6kg"), bad_trial=True)
        lines: list[str] = []
        rep = run_cohort(manifest, tmp / "out", scheduler="local", workers=2,
                         options=CohortOptions(table="quick"), timeout_s=600,
                         say=lines.append)
    finally:
        if old is None:
            os.environ.pop("LIMB_CACHE", None)
        else:
            os.environ["LIMB_CACHE"] = old
    return tmp, manifest, rep, lines


def test_cohort_on_a_local_cluster_equals_limb_estimate(cohort, capsys) -> None:
    import pyarrow.dataset as ds

    from limb.cli import main
    from limb.io.storage import read_table

    tmp, _, rep, lines = cohort
    out = tmp / "out"
    assert rep.ran == 7 and rep.skipped == 0
    assert rep.failed == [("s001/missing", f"{tmp / 'in' / 's001' / 'missing_ik.mot'}: file "
                                           "not found")]
    pids = {s["worker_pid"] for s in rep.statuses if "worker_pid" in s}
    assert len(pids) == 2  # both workers ran trials
    table = ds.dataset(out / "forces").to_table()
    assert set(table.column("subject").to_pylist()) == {"s001", "s002", "s003"}
    assert table.num_rows == 6 * 1001
    for st in rep.statuses:
        if st["status"] != "ok":
            continue
        sub, tri = st["subject"], st["trial"]
        alone = tmp / f"{sub}_{tri}.sto"
        assert main(["estimate", "--model", st["model"], "--table", st["table"],
                     "--kinematics", st["kinematics"], "--external-loads",
                     st["kinematics"].replace("_ik.mot", "_loads.mot"), "-o", str(alone)]) == 0
        ref = read_table(alone)
        rows = _rows(table, sub, tri)
        assert np.allclose(rows["time"], ref.time, rtol=0, atol=1e-12)
        for lab in ref.labels:
            a, b = np.asarray(rows[lab], dtype=float), ref.column(lab)
            assert np.allclose(a, b, rtol=1e-8, atol=1e-7, equal_nan=True), (sub, tri, lab)
        assert st["summary"]["samples"] == ref.n_rows
        assert np.isclose(st["summary"]["peak_knee_contact_normal_N"],
                          np.nanmax(ref.column("knee_contact_normal_N")), rtol=1e-8)
        # the peak in body weights, of the mass the trial ran with (its own forces' column)
        bw = np.asarray(rows["knee_contact_normal_BW"], dtype=float)
        assert np.isclose(st["summary"]["peak_knee_contact_normal_BW"],
                          np.nanmax(bw), rtol=1e-8)
        assert np.isclose(st["summary"]["peak_knee_contact_normal_BW"]
                          * st["summary"]["mass_kg"] * 9.80665,
                          st["summary"]["peak_knee_contact_normal_N"], rtol=1e-6)
    capsys.readouterr()
    summary = (out / "summary.csv").read_text().splitlines()
    assert summary[0].startswith(
        "subject,trial,status,error,warnings,seconds,samples,mode,solver,emg_mode,peak_")
    assert len(summary) == 8 and "flags_ok" in summary[0]
    # and it parses as CSV: "mode" ("quasi-static, fixed base") and the error lines hold
    # commas, which used to split their rows into one column too many
    import csv

    with open(out / "summary.csv", newline="") as fh:
        parsed = list(csv.reader(fh))
    assert {len(r) for r in parsed} == {len(parsed[0])}
    by = {(r["subject"], r["trial"]): r for r in (dict(zip(parsed[0], r, strict=True))
                                                  for r in parsed[1:])}
    for st in rep.statuses:
        row = by[(st["subject"], st["trial"])]
        assert row["status"] == st["status"] and row["error"] == st.get("error", "")
        if st["status"] == "ok":
            assert row["mode"] == "quasi-static, fixed base" and row["solver"] == "closed-form"
            assert int(row["samples"]) == st["summary"]["samples"]
            assert float(row["peak_knee_contact_normal_N"]) == pytest.approx(
                st["summary"]["peak_knee_contact_normal_N"], rel=1e-5)
    assert sorted(p.name for p in (out / "plots").iterdir()) == ["s001.png", "s002.png",
                                                                 "s003.png"]
    # each subject's model and table built once, in the cache
    cache = tmp / "cache"
    models = [p for p in cache.iterdir() if p.name.startswith("subject-model-")
              and p.is_dir()]
    tables = list(cache.glob("demo-quick-table-*.npz"))
    assert len(models) == 3 and len(tables) == 3
    assert sum("building the scaled model" in ln for ln in lines) <= 3


def _rows(table, sub: str, tri: str) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    d = table.to_pydict()
    keep = np.array([(s == sub and t == tri) for s, t in zip(d["subject"], d["trial"],
                                                             strict=True)])
    return {k: np.asarray(v, dtype=object)[keep] for k, v in d.items()}


def test_a_rerun_skips_the_finished_trials(cohort) -> None:
    tmp, manifest, _, _ = cohort
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", LIMB_CACHE=str(tmp / "cache"),
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    before = {p.name: p.stat().st_mtime_ns for p in (tmp / "out" / "forces").iterdir()}
    run = subprocess.run([sys.executable, "-m", "limb.cli", "cohort", "run", str(manifest),
                          "-o", str(tmp / "out"), "--scheduler", "processes", "--workers", "1",
                          "--table", "quick", "--no-plots"], capture_output=True, text=True,
                         env=env, timeout=600)
    assert run.returncode == 1, run.stderr  # the missing trial fails again
    assert "6 finished before, 1 to run on processes" in run.stdout
    assert "6 trials ok, 1 failed, 6 skipped" in run.stdout
    after = {p.name: p.stat().st_mtime_ns for p in (tmp / "out" / "forces").iterdir()}
    assert after == before  # nothing rewritten
    st = json.loads((tmp / "out" / "status" / "s001__missing.json").read_text())
    assert st["status"] == "failed" and "file not found" in st["error"]


@pytest.mark.parametrize("text,words", [
    ("subject,kinematics\ns1,a.mot\n", "no 'trial' column"),
    ("subject,trial,kinematics,colour\ns1,t,a.mot,red\n", "unknown column 'colour'"),
    ("subject,trial,kinematics\ns 1,t,a.mot\n", "subject 's 1' must be letters"),
    ("subject,trial,kinematics\ns1,t,a.mot\ns1,t,b.mot\n", "listed twice"),
    ("subject,trial,kinematics\ns1,t,a.mot\ns1,u,a.mot\n", "trial 'u' of subject 's1' "
     "repeats trial 't' (the same files and options): it would count twice"),  # ux13 5
    ("subject,trial,kinematics,model\ns1,t,a.mot,\ns1,u,b.mot,folder\n", "one subject, one "
     "model"),
    ("subject,trial,kinematics,mass_kg,static\ns1,t,a.mot,-3,s.trc\n",
     "mass_kg -3 is not a body mass in 10-500 kg"),
    ("subject,trial,kinematics,emg\ns1,t,a.mot,e.sto\n", "emg and emg_model go together"),
])
def test_manifest_errors_are_one_line(tmp_path, text: str, words: str) -> None:
    from limb.app.cohort import read_manifest

    m = tmp_path / "m.csv"
    m.write_text(text)
    with pytest.raises(DataFileError) as err:
        read_manifest(m)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_a_trial_with_emg_runs_the_fusion_solver(tmp_path) -> None:
    """EMG envelopes and an ankle parameter file: the Hill forces are the fusion solver's
    targets (dask's processes scheduler, the shipped limb, no table)."""
    pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    from limb.ankle.geometry import limb_geometry
    from limb.ankle.paramfile import save_params
    from limb.ankle.params import named_set
    from limb.app.cohort import CohortOptions, run_cohort
    from limb.io.storage import read_storage, write_storage

    params = named_set("table1")
    save_params(tmp_path / "ankle.json", params, limb_geometry(muscles=params.muscle_names))
    squat = ROOT / "limb" / "data" / "squat"
    emg = ROOT / "limb" / "data" / "ceinmsrt_subj06" / "walk36" / "emgFilt.sto"
    # the squat with the ankle 15 deg more dorsiflexed: beyond the ankle model's geometry
    # (the limb's whole range, to 40 deg) in part, which the EMG model clamps and flags
    kin = read_storage(squat / "squat_6kg_ik.mot")
    data = np.column_stack([kin.column(c) for c in kin.labels])
    j = kin.labels.index("ankle_angle_r")
    data[:, j] = np.minimum(data[:, j] + 15.0, 45.0)
    write_storage(tmp_path / "ik.mot", kin.labels, kin.time, data, in_degrees=True)
    loads = squat / "squat_6kg_loads.mot"
    (tmp_path / "m.csv").write_text(
        "subject,trial,kinematics,loads,emg,emg_model\n"
        f"p1,emg,{squat / 'squat_6kg_ik.mot'},{loads},{emg},ankle.json\n"
        f"p1,plain,{squat / 'squat_6kg_ik.mot'},{loads},,\n"
        f"p1,range,ik.mot,{loads},{emg},ankle.json\n")
    rep = run_cohort(tmp_path / "m.csv", tmp_path / "out", scheduler="processes", workers=1,
                     options=CohortOptions(table="none", solver="dual"), plots=False,
                     say=lambda line: None)
    assert rep.ran == 3 and not rep.failed  # processed, not refused
    summary = {s["trial"]: s["summary"] for s in rep.statuses}
    beyond = int(np.count_nonzero(data[:, j] > 40.0))
    assert beyond > 0 and summary["range"]["flags_emg"] == beyond
    assert summary["emg"]["flags_emg"] == 0 and summary["plain"]["flags_emg"] == 0
    with_emg = pq.read_table(tmp_path / "out" / "forces" / "p1__emg.parquet").to_pydict()
    plain = pq.read_table(tmp_path / "out" / "forces" / "p1__plain.parquet").to_pydict()
    sol_e, sol_p = np.array(with_emg["soleus_r_force_N"]), np.array(plain["soleus_r_force_N"])
    assert np.isfinite(sol_e).all() and not np.allclose(sol_e, sol_p)


def test_the_manifest_mass_unit_warnings_and_signed_peaks_reach_the_summary(tmp_path) -> None:
    """A subject with a model (the shipped limb) and ``mass_kg`` 58: the body weights are of
    58 kg, not the model's 75.2 kg (they were); a trial whose loads are in kN carries
    ``limb estimate``'s warning in its status, the summary and the console (it was "ok" with
    nothing said); a peak is the largest value, signed (it was the largest |value|: a
    pushing closed-form muscle's or a contact's tension)."""
    pytest.importorskip("pyarrow")
    import csv

    import pyarrow.parquet as pq

    from limb.app.cohort import CohortOptions, run_cohort
    from limb.io.storage import read_storage, write_storage

    w36 = ROOT / "limb" / "data" / "ceinmsrt_subj06" / "walk36"
    loads = read_storage(w36 / "XLD.mot")
    kn = loads.data.copy()
    for j, lab in enumerate(loads.labels):
        if "_force_v" in lab:
            kn[:, j] /= 1000.0
    write_storage(tmp_path / "XLD_kN.mot", loads.labels, loads.time, kn, name="kN")
    (tmp_path / "m.csv").write_text(
        "subject,trial,kinematics,loads,model,mass_kg\n"
        f"w36,walk,{w36 / 'ik.sto'},{w36 / 'XLD.mot'},default,58\n"
        f"w36,walk_kN,{w36 / 'ik.sto'},{tmp_path / 'XLD_kN.mot'},default,58\n")
    said: list[str] = []
    rep = run_cohort(tmp_path / "m.csv", tmp_path / "out", scheduler="processes", workers=1,
                     options=CohortOptions(table="none"), plots=False, say=said.append)
    assert rep.failed == []
    st = {s["trial"]: s for s in rep.statuses}
    walk, kn_st = st["walk"]["summary"], st["walk_kN"]
    assert walk["mass_kg"] == 58.0
    assert walk["peak_knee_contact_normal_BW"] == pytest.approx(
        walk["peak_knee_contact_normal_N"] / (58.0 * 9.80665), rel=1e-9)
    # walk36's 38 swing samples under a plate's crosstalk, as limb estimate warns, then what
    # the closed form's outputs say (pushing muscles): the inputs' warnings first
    ws = st["walk"]["warnings"]
    assert len(ws) == 2, ws
    assert ws[0].startswith("warning: 38 samples have an implausible foot load or motion: ")
    assert ws[1].startswith("warning: muscles push in ")
    assert len(kn_st["warnings"]) == 2 and kn_st["warnings"][0].startswith(
        "warning: the foot force never exceeds")
    assert kn_st["warnings"][1].startswith("warning: muscles push in ")
    assert "kN" in kn_st["warnings"][0]
    assert any(ln.startswith("  w36/walk_kN: warning: the foot force never exceeds")
               for ln in said)
    with open(tmp_path / "out" / "summary.csv", newline="") as fh:
        rows = {r["trial"]: r for r in csv.DictReader(fh)}
    assert rows["walk"]["warnings"].startswith("38 samples have an implausible")
    assert rows["walk_kN"]["warnings"].startswith("the foot force never exceeds")
    # the peaks: the largest signed value of the trial's own columns
    t = pq.read_table(tmp_path / "out" / "forces" / "w36__walk.parquet").to_pydict()
    pushed = 0
    for name in ("knee_contact_normal_N", "add_long_r_force_N", "glut_med1_r_force_N",
                 "tib_ant_r_force_N", "soleus_r_force_N"):
        col = np.asarray(t[name], dtype=float)
        key = f"peak_{name}" if name.startswith("knee") else f"peak_{name.removesuffix('_N')}_N"
        assert walk[key] == pytest.approx(np.nanmax(col), rel=1e-12), name
        pushed += bool(np.nanmax(-col) > np.nanmax(col))
    assert pushed >= 1  # (the closed form pushes: a |value| peak would differ there)
    meta = pq.read_schema(tmp_path / "out" / "forces" / "w36__walk.parquet").metadata
    assert meta[b"limb.solver"] == b"closed-form" and meta[b"limb.emg_mode"] == b""
    # a smaller manifest run into the same folder: read_forces reads the trials of its
    # summary (it returned the earlier run's too, whatever they ran with), and says so
    from limb.app.cohort import read_forces

    (tmp_path / "m2.csv").write_text("\n".join(
        (tmp_path / "m.csv").read_text().splitlines()[:2]) + "\n")
    rep = run_cohort(tmp_path / "m2.csv", tmp_path / "out", scheduler="processes", workers=1,
                     options=CohortOptions(table="none"), plots=False, say=said.append)
    assert rep.skipped == 1 and rep.ran == 0
    with pytest.warns(UserWarning, match=r"1 Parquet file\(s\) of trials the last run's "
                      r"summary.csv does not list left out \(e\.g\. w36__walk_kN\.parquet"):
        got = read_forces(tmp_path / "out", columns=["trial"])
    assert set(got.column("trial").to_pylist()) == {"walk"}
    every = read_forces(tmp_path / "out", columns=["trial"], every_file=True)
    assert set(every.column("trial").to_pylist()) == {"walk", "walk_kN"}


def test_an_interrupted_run_writes_the_finished_trials_summary(tmp_path, monkeypatch) -> None:
    """Ctrl-C during a run printed 7 tracebacks and wrote no summary.csv: now the finished
    trials are summarised, the report counts the rest (the CLI exits 130) and the same
    command resumes; an unreachable tcp scheduler is one line (it was a traceback)."""
    pytest.importorskip("pyarrow")
    import limb.app.cohort as C
    from limb.errors import InputError

    sq = ROOT / "limb" / "data" / "squat"
    (tmp_path / "m.csv").write_text(
        "subject,trial,kinematics,loads\n"
        f"a,one,{sq / 'squat_0kg_ik.mot'},{sq / 'squat_0kg_loads.mot'}\n"
        f"a,two,{sq / 'squat_6kg_ik.mot'},{sq / 'squat_6kg_loads.mot'}\n")
    real = C._compute

    def stopped(dask, tasks, scheduler, workers, say, timeout_s, results):  # type: ignore[no-untyped-def]
        real(dask, tasks[:1], scheduler, workers, say, timeout_s, results)
        raise KeyboardInterrupt

    monkeypatch.setattr(C, "_compute", stopped)
    said: list[str] = []
    rep = C.run_cohort(tmp_path / "m.csv", tmp_path / "out", scheduler="processes", workers=1,
                       options=C.CohortOptions(table="none"), plots=False, say=said.append)
    assert rep.interrupted == 1 and rep.ran == 1 and rep.failed == []
    assert said[-1] == ("limb cohort: interrupted after 1 of 2 trials; the summary lists the "
                        "finished ones; run the same command again to resume")
    lines = (tmp_path / "out" / "summary.csv").read_text().splitlines()
    assert len(lines) == 2 and lines[1].startswith("a,one,ok,")
    monkeypatch.setattr(C, "_compute", real)
    rep = C.run_cohort(tmp_path / "m.csv", tmp_path / "out", scheduler="processes", workers=1,
                       options=C.CohortOptions(table="none"), plots=False, say=said.append)
    assert rep.skipped == 1 and rep.ran == 1 and rep.interrupted == 0
    pytest.importorskip("distributed")
    monkeypatch.setattr(C, "_CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(InputError, match=r"^--scheduler tcp://127\.0\.0\.1:9: no dask "
                       r"scheduler answered within 1 s \(.*\); start one \('dask scheduler' "
                       r"and its workers\) or use --scheduler local$"):
        C.run_cohort(tmp_path / "m.csv", tmp_path / "out2", scheduler="tcp://127.0.0.1:9",
                     options=C.CohortOptions(table="none"), plots=False, say=said.append)


def test_a_cohort_trial_refused_for_its_units_names_the_cohorts_fix(tmp_path) -> None:
    """A trial whose radians are labelled degrees was refused with "... or pass
    --no-unit-check", an option limb cohort does not have; the fix now names what the cohort
    can do."""
    pytest.importorskip("pyarrow")
    from limb.app.cohort import CohortOptions, SubjectResult, TrialSpec, run_trial
    from limb.io.storage import read_storage, write_storage

    sq = ROOT / "limb" / "data" / "squat"
    kin = read_storage(sq / "squat_0kg_ik.mot")
    rad = tmp_path / "rad.mot"
    write_storage(rad, kin.labels, kin.time, np.radians(kin.data), in_degrees=True)
    st = run_trial(TrialSpec("a", "rad", str(rad), str(sq / "squat_0kg_loads.mot")),
                   SubjectResult("a", None, None), CohortOptions(table="none"), "k",
                   str(tmp_path / "out"))
    assert st["status"] == "failed"
    assert "these look like radians; set inDegrees=no in the header; limb cohort checks " \
           "every trial's units: fix the file's header, or run this trial alone with 'limb " \
           "estimate --no-unit-check'" in st["error"]
    assert "or pass --no-unit-check" not in st["error"]


def test_a_body_the_leg_lacks_lists_the_valid_ones(tmp_path, capsys) -> None:
    from limb.cli import main

    sq = ROOT / "limb" / "data" / "squat"
    assert main(["estimate", "--kinematics", str(sq / "squat_6kg_ik.mot"), "--external-loads",
                 str(sq / "squat_6kg_loads.mot"), "--body", "calcn_l", "-o",
                 str(tmp_path / "x.sto")]) == 2
    assert capsys.readouterr().err == (
        "limb: error: foot_body 'calcn_l' is not a body of the model; valid bodies are: "
        "pelvis, femur_r, tibia_r, talus_r, calcn_r, toes_r (the limb is a right leg: mirror "
        "a left leg's trial onto it and give its foot's load as calcn_r's; README, "
        "Conventions)\n")


def test_summary_knee_means_leave_out_the_rows_that_are_not_a_contact_force() -> None:
    """ux14 3: the summary's mean knee contact included the closed form's tension rows (flag
    1024, a negative "contact"): 37-46 % low on the bundled walks."""
    from types import SimpleNamespace

    from limb.app.cohort import TrialSpec, _summary
    from limb.conventions import FLAG_TENSION
    from online.results import BatchResult

    b = BatchResult.empty(4, 1, 6, ("m",), nan=False)
    b.forces[:] = 1.0
    b.knee[:] = np.array([[1000.0, 0, 0, 0], [2000.0, 0, 0, 0], [-900.0, 0, 0, 0],
                          [1500.0, 0, 0, 0]])
    b.flags[2] = FLAG_TENSION
    kl = SimpleNamespace(mass=60.0, normal_bw=b.knee[:, 0] / (60.0 * 9.80665))
    res = SimpleNamespace(batch=b, mode="quasi-static, fixed base", solver="closed-form",
                          emg_mode="", loads=kl)
    out = _summary(TrialSpec("s", "t", "k.mot"), res)
    assert out["mean_knee_contact_normal_N"] == pytest.approx(1500.0)
    assert out["peak_knee_contact_normal_N"] == 2000.0
    assert out["mean_knee_contact_normal_BW"] == pytest.approx(1500.0 / (60.0 * 9.80665))
    assert out["flags_tension"] == 1
