"""A cohort's results folder stays true to its summary (ux17): one run writes it at a time; a
run stopped outright leaves no summary calling a file ok that it does not describe; a table
file rebuilt in place re-runs its trials; a damaged Parquet file is run again, and
``read_forces`` names it (the bundled squats at 0 and 6 kg, no table, one process)."""

from __future__ import annotations

from pathlib import Path

import pytest

from limb.errors import DataFileError, InputError

ROOT = Path(__file__).resolve().parents[1]
SQ = ROOT / "limb" / "data" / "squat"


def _manifest(tmp: Path) -> Path:
    m = tmp / "m.csv"
    m.write_text("subject,trial,kinematics,loads\n"
                 f"a,one,{SQ / 'squat_0kg_ik.mot'},{SQ / 'squat_0kg_loads.mot'}\n"
                 f"a,two,{SQ / 'squat_6kg_ik.mot'},{SQ / 'squat_6kg_loads.mot'}\n")
    return m


def _run(tmp: Path, **kw):  # type: ignore[no-untyped-def]
    import limb.app.cohort as C

    return C.run_cohort(_manifest(tmp), tmp / "out", scheduler="processes", workers=1,
                        options=kw.pop("options", C.CohortOptions(table="none")), plots=False,
                        say=lambda line: None, **kw)


def test_a_second_run_into_a_folder_being_written_is_refused(tmp_path) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """ux17 1: two runs into one folder (closed form and dual) both said "108 trials ok";
    48 files held the other's forces."""
    pytest.importorskip("pyarrow")
    import fcntl

    import limb.app.cohort as C

    out = tmp_path / "out"
    out.mkdir()
    with open(out / C.LOCK_NAME, "a+") as held:
        held.write("pid 12345 on lab, started 2026-12-18 12:00:00\n")
        held.flush()
        fcntl.flock(held.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(InputError, match=rf"^{out}: another limb cohort run \(pid 12345 on "
                           r"lab, started 2026-12-18 12:00:00\) is writing this results "
                           r"folder; wait for it to end, or give another -o$"):
            _run(tmp_path)
    rep = _run(tmp_path)  # (released: the run goes ahead)
    assert rep.ran == 2 and rep.failed == []


def test_a_run_stopped_outright_leaves_its_trials_pending(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """ux17 2: after a kill -9 of a re-run with other options, the old summary listed every
    trial ok with the old forces while files held the new ones: the trials to run are
    'pending' in the summary before any file is rewritten, and read_forces leaves them out."""
    pytest.importorskip("pyarrow")
    import limb.app.cohort as C

    assert _run(tmp_path).ran == 2
    real = C._compute

    def killed(dask, tasks, scheduler, workers, say, timeout_s, results):  # type: ignore[no-untyped-def]  # noqa: E501
        real(dask, tasks[:1], scheduler, workers, say, timeout_s, results)
        raise SystemExit(137)  # (as kill -9: no handler runs, no summary is written after)

    monkeypatch.setattr(C, "_compute", killed)
    with pytest.raises(SystemExit):
        _run(tmp_path, options=C.CohortOptions(table="none", solver="dual"))
    rows = (tmp_path / "out" / "summary.csv").read_text().splitlines()[1:]
    assert [r.split(",")[2] for r in rows] == ["pending", "pending"]
    with pytest.warns(UserWarning, match="2 Parquet file"):
        with pytest.raises(DataFileError, match="none of the Parquet files is a trial of"):
            C.read_forces(tmp_path / "out")
    monkeypatch.setattr(C, "_compute", real)
    rep = _run(tmp_path, options=C.CohortOptions(table="none", solver="dual"))
    assert rep.ran == 1 and rep.skipped == 1  # (the killed run finished one: its status)
    assert C.read_forces(tmp_path / "out").num_rows == 2002


def test_a_table_rebuilt_in_place_reruns_its_trials(tmp_path) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """ux17 3: the re-run key hashed the table's path, not its contents."""
    import limb.app.cohort as C

    subjects, trials = C.read_manifest(_manifest(tmp_path))
    table = tmp_path / "t.npz"
    table.write_bytes(b"one")
    opts = C.CohortOptions(table=str(table))
    k1 = C.trial_key(trials[0], subjects[0], opts)
    table.write_bytes(b"two")
    assert C.trial_key(trials[0], subjects[0], opts) != k1


def test_a_damaged_parquet_file_is_run_again_and_named(tmp_path) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """ux17 4: a truncated file was counted as finished (its existence alone was checked),
    crashed the plots, and read_forces raised a raw ArrowInvalid."""
    pytest.importorskip("pyarrow")
    import limb.app.cohort as C

    assert _run(tmp_path).ran == 2
    f = tmp_path / "out" / "forces" / "a__two.parquet"
    f.write_bytes(f.read_bytes()[:1000])
    with pytest.raises(DataFileError, match=rf"^{f}: not a whole Parquet file \(.*\); run the "
                       r"cohort's command again: it runs such a trial again$"):
        C.read_forces(tmp_path / "out")
    rep = _run(tmp_path)
    assert rep.skipped == 1 and rep.ran == 1
    assert C.read_forces(tmp_path / "out").num_rows == 2002
