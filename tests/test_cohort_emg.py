"""The cohort's ``emg_model`` column takes both kinds of EMG model file, told apart by the
artefact's own kind: an ankle parameter file (the fusion solver, as before) and an
``emg_model.json`` (the EMG-informed modes, the trial run as ``limb estimate --emg
--emg-model``: equal to that command's rows); any other kind is refused in one line (dask's
processes scheduler, one worker, the shipped limb, no table: the bundled squat with walk36's
EMG envelopes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from limb.errors import DataFileError

ROOT = Path(__file__).resolve().parents[1]
SQUAT = ROOT / "limb" / "data" / "squat"
EMG = ROOT / "limb" / "data" / "ceinmsrt_subj06" / "walk36" / "emgFilt.sto"
KIN, LOADS = SQUAT / "squat_6kg_ik.mot", SQUAT / "squat_6kg_loads.mot"


@pytest.fixture(scope="module")
def files(tmp_path_factory):  # type: ignore[no-untyped-def]
    """The three files of each kind, and a foreign artefact."""
    from limb.ankle.geometry import limb_geometry
    from limb.ankle.paramfile import save_params
    from limb.ankle.params import named_set
    from limb.artefact import save_artefact
    from limb.cli import main
    from limb.emgmodel import EmgModel
    from limb.io.storage import read_table
    from limb.model import LimbModel

    tmp = tmp_path_factory.mktemp("emgfiles")
    params = named_set("table1")
    save_params(tmp / "ankle.json", params, limb_geometry(muscles=params.muscle_names))
    # an emg_model.json of walk36's nine channels (uncalibrated: gains 1, the muscle set's
    # lengths), as 'limb emg calibrate' writes them
    EmgModel.default(LimbModel().muscles, read_table(EMG).labels).save(tmp / "emg_model.json")
    assert main(["emg", "from-ankle", "--set", "table1", "-o", str(tmp / "qiu.json")]) == 0
    save_artefact(tmp / "table.json", "coefficient-table", {"note": "not an EMG model"},
                  {"x": np.zeros(2)})
    return tmp


@pytest.fixture(scope="module")
def cohort(files):  # type: ignore[no-untyped-def]
    pytest.importorskip("dask")
    pytest.importorskip("pyarrow")
    from limb.app.cohort import CohortOptions, run_cohort

    tmp = files
    (tmp / "m.csv").write_text(
        "subject,trial,kinematics,loads,emg,emg_model,mode,emg_weight\n"
        f"p1,plain,{KIN},{LOADS},,,,\n"
        f"p1,ankle,{KIN},{LOADS},{EMG},ankle.json,,\n"
        f"p1,hybrid,{KIN},{LOADS},{EMG},emg_model.json,,\n"
        f"p1,assisted,{KIN},{LOADS},{EMG},emg_model.json,assisted,\n"
        f"p1,heavy,{KIN},{LOADS},{EMG},emg_model.json,hybrid,20\n"
        f"p1,qiu,{KIN},{LOADS},{EMG},qiu.json,,\n"
        f"p1,foreign,{KIN},{LOADS},{EMG},table.json,,\n"
        f"p1,fusionmode,{KIN},{LOADS},{EMG},ankle.json,assisted,\n")
    rep = run_cohort(tmp / "m.csv", tmp / "out", scheduler="processes", workers=1,
                     options=CohortOptions(table="none"), plots=False,
                     say=lambda line: None)
    return tmp, rep


def _parquet(tmp: Path, trial: str) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    d = pq.read_table(tmp / "out" / "forces" / f"p1__{trial}.parquet").to_pydict()
    return {k: np.asarray(v) for k, v in d.items()}


def test_both_kinds_run_and_a_foreign_kind_is_refused_in_one_line(cohort) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    tmp, rep = cohort
    status = {s["trial"]: s for s in rep.statuses}
    assert rep.ran == 8
    assert sorted(t for t, s in status.items() if s["status"] == "ok") == [
        "ankle", "assisted", "heavy", "hybrid", "plain", "qiu"]
    assert status["foreign"]["error"] == (
        f"manifest column emg_model '{tmp / 'table.json'}' holds a 'coefficient-table' "
        "artefact; it takes an ankle parameter file ('ankle-params', written by 'limb ankle "
        "identify') or an emg_model.json ('emg-model', written by 'limb emg calibrate' or "
        "'limb emg from-ankle')")
    assert status["fusionmode"]["error"] == (
        f"mode of trial 'fusionmode': its emg_model '{tmp / 'ankle.json'}' is an ankle "
        "parameter file ('ankle-params'), whose Hill forces are the fusion solver's targets "
        "(no EMG-informed mode); leave them empty, or give an emg_model.json (limb emg "
        "calibrate or limb emg from-ankle)")
    # the EMG-informed rows carry the EMG model's activations; the fusion row does not
    hyb, ank = _parquet(tmp, "hybrid"), _parquet(tmp, "ankle")
    assert "soleus_r_emg_activation" in hyb and "vas_int_r_emg_activation" in hyb
    assert not any(k.endswith("_emg_activation") for k in ank)
    assert "soleus_r_emg_force_N" in _parquet(tmp, "qiu")
    plain = _parquet(tmp, "plain")
    for a, b in ((hyb, plain), (hyb, ank), (hyb, _parquet(tmp, "heavy")),
                 (hyb, _parquet(tmp, "assisted"))):
        assert np.nanmax(np.abs(a["soleus_r_force_N"] - b["soleus_r_force_N"])) > 1.0
    # summary.csv says what ran: the solver (an emg_model.json row runs dual where the
    # cohort's default is the closed form) and the EMG-informed mode; "mode" stays the
    # dynamic model and base
    import csv

    with open(tmp / "out" / "summary.csv", newline="") as fh:
        rows = {r["trial"]: r for r in csv.DictReader(fh)}
    assert [(rows[t]["solver"], rows[t]["emg_mode"]) for t in
            ("plain", "ankle", "hybrid", "assisted", "heavy", "qiu")] == [
        ("closed-form", ""), ("fusion", ""), ("dual", "hybrid"), ("dual", "assisted"),
        ("dual", "hybrid"), ("dual", "hybrid")]
    assert {rows[t]["mode"] for t in ("plain", "hybrid")} == {"quasi-static, fixed base"}


def test_an_ankle_parameter_file_runs_the_fusion_solver_as_before(cohort) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """The ankle row equals the fusion path as it was written before the file kinds (the
    parameter file's AnkleHill, the envelopes clamped onto the kinematics, Session.run)."""
    from limb.ankle.paramfile import load_params
    from limb.ankle.predictor import AnklePredictor
    from limb.io.loads import select_foot_loads
    from limb.io.storage import read_table
    from limb.model import LimbModel
    from limb.trial import prepare_trial
    from online.session import AnkleHill, Session

    tmp, _ = cohort
    leg = LimbModel()
    loads, _ = select_foot_loads(str(LOADS), None, "calcn_r")
    prep = prepare_trial(read_table(KIN), loads, leg, cutoff_hz=6.0)
    params, geometry, _ = load_params(tmp / "ankle.json")
    hill = AnkleHill(AnklePredictor(params, geometry, 1.0 / float(np.median(np.diff(
        prep.time)))))
    e = read_table(EMG)
    E = np.column_stack([np.interp(prep.time, e.time, e.column(m)) for m in hill.muscles])
    ref = Session(leg, None, hill=hill).run(prep, emg=E)
    got = _parquet(tmp, "ankle")
    # (ProxSuite's fusion QP, eps_abs 1e-9, is not bit for bit across processes: the same
    # script run four times in fresh processes gave two answers, 5.4e-5 N apart at most, from
    # sample 600 on; a different path or input would move them by newtons. 1 mN bounds it.)
    for k, name in enumerate(leg.muscles.names):
        assert np.allclose(got[f"{name}_force_N"], ref.forces[:, k], rtol=0.0, atol=1e-3,
                           equal_nan=True), name
    assert np.array_equal(got["flags"], ref.flags)


@pytest.mark.parametrize("trial,options", [
    ("hybrid", []), ("assisted", ["--mode", "assisted"]), ("heavy", ["--emg-weight", "20"]),
    ("qiu", [])])
def test_an_emg_model_row_equals_limb_estimate(cohort, tmp_path, capsys, trial: str,
                                               options: list[str]) -> None:
    """Every column of an emg_model.json row equals ``limb estimate --emg --emg-model
    [--mode] [--emg-weight]`` on the same files (its default solver, dual)."""
    from limb.cli import main
    from limb.io.storage import read_table

    tmp, _ = cohort
    model = tmp / ("qiu.json" if trial == "qiu" else "emg_model.json")
    out = tmp_path / "alone.sto"
    assert main(["estimate", "--kinematics", str(KIN), "--external-loads", str(LOADS),
                 "--emg", str(EMG), "--emg-model", str(model), *options, "-o",
                 str(out)]) == 0
    assert "solver dual" in capsys.readouterr().out
    ref = read_table(out)
    got = _parquet(tmp, trial)
    assert np.allclose(got["time"], ref.time, rtol=0, atol=1e-12)
    assert set(ref.labels) <= set(got)
    for lab in ref.labels:
        assert np.allclose(got[lab].astype(float), ref.column(lab), rtol=1e-8, atol=1e-7,
                           equal_nan=True), (trial, lab)
    assert np.any(np.isfinite(ref.column("soleus_r_emg_activation")))


@pytest.mark.parametrize("row,words", [
    ("t,a.mot,e.sto,m.json,fast,", "mode 'fast' must be hybrid or assisted"),
    ("t,a.mot,e.sto,m.json,,-1", "emg_weight '-1' must be a number >= 0"),
    ("t,a.mot,e.sto,m.json,,heavy", "emg_weight 'heavy' must be a number >= 0"),
    ("t,a.mot,,,assisted,", "mode without emg_model"),
    ("t,a.mot,,,,2", "emg_weight without emg_model"),
])
def test_bad_emg_columns_are_one_line(tmp_path, row: str, words: str) -> None:
    from limb.app.cohort import read_manifest

    m = tmp_path / "m.csv"
    m.write_text(f"subject,trial,kinematics,emg,emg_model,mode,emg_weight\ns1,{row}\n")
    with pytest.raises(DataFileError) as err:
        read_manifest(m)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_the_emg_options_enter_the_trial_key_only_when_given(tmp_path) -> None:
    """A re-run skips a finished trial only with the same mode and weight; rows without them
    keep the keys they had."""
    import hashlib
    from dataclasses import asdict, replace

    from limb import __version__
    from limb.app.cohort import CohortOptions, SubjectSpec, TrialSpec, trial_key
    from limb.artefact import canonical_hash, file_sha256

    sub, opts = SubjectSpec("s"), CohortOptions()
    base = TrialSpec("s", "t", str(KIN), None, str(EMG), str(tmp_path / "m.json"))
    keys = [trial_key(replace(base, mode=m, emg_weight=w), sub, opts)
            for m, w in ((None, None), ("hybrid", None), ("assisted", None), (None, 2.0))]
    assert len(set(keys)) == 4
    before = hashlib.sha256(canonical_hash({
        "files": {"kinematics": file_sha256(KIN), "loads": "", "emg": file_sha256(EMG),
                  "emg_model": "missing"},
        "model": None, "model_files": "", "static": "", "mass_kg": None,
        "options": asdict(opts), "limb": __version__,
        "results": 2}).encode()).hexdigest()  # (revision 2: the mass, signed peaks)
    assert keys[0] == before


def test_read_forces_keeps_the_columns_only_some_trials_have(cohort) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """A mixed cohort: the EMG-informed trials' activation columns are in read_forces'
    table (null in the other trials' rows), where the first file's schema would drop them."""
    import pyarrow.dataset as ds

    from limb.app.cohort import read_forces
    from limb.errors import DataFileError

    tmp, rep = cohort
    ok = sorted(s["trial"] for s in rep.statuses if s["status"] == "ok")
    t = read_forces(tmp / "out")
    col = "soleus_r_emg_activation"
    assert col in t.column_names
    rows = {tr: n for tr, n in zip(*np.unique(np.asarray(t.column("trial")), return_counts=True),
                                   strict=True)}
    assert sorted(rows) == ok
    act = t.column(col).to_pylist()
    trial = np.asarray(t.column("trial"))
    emg_trials = {"hybrid", "assisted", "heavy", "qiu"}
    for tr in ok:
        v = [a for a, x in zip(act, trial, strict=True) if x == tr]
        if tr in emg_trials:
            assert all(a is not None and np.isfinite(a) for a in v), tr
        else:
            assert all(a is None for a in v), tr
    # what a plain dataset read loses: its first file (p1__ankle, a fusion trial) has no
    # activation columns, so the dataset has none
    import pyarrow.parquet as pq

    forces = tmp / "out" / "forces"
    assert sorted(forces.glob("*.parquet"))[0].name == "p1__ankle.parquet"
    assert col not in pq.read_schema(forces / "p1__ankle.parquet").names
    assert col not in ds.dataset(str(forces)).schema.names
    sub = read_forces(tmp / "out" / "forces", columns=["trial", col])
    assert sub.column_names == ["trial", col] and sub.num_rows == t.num_rows
    with pytest.raises(DataFileError, match="no file has the column"):
        read_forces(tmp / "out", columns=["nope"])
    with pytest.raises(DataFileError, match="no Parquet files"):
        read_forces(tmp)
