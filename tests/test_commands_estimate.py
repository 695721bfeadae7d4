from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURES

from limb.cli import main
from limb.conventions import COORDINATES
from limb.io.coordinates import coordinates_from_storage
from limb.io.csvio import write_csv
from limb.io.loads import loads_from_columns
from limb.io.storage import read_storage, read_table, write_storage
from online.knee import KNEE_COLUMNS
from online.trial import estimate_trial

SQUAT = Path(str(resources.files("limb"))) / "data" / "squat"
IK = SQUAT / "squat_6kg_ik.mot"
LOADS = SQUAT / "squat_6kg_loads.mot"
S01 = FIXTURES / "subject01"


def _run(capsys, *args):
    rc = main(["estimate", *map(str, args)])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_squat_to_sto_opens_and_matches_the_library(tmp_path, capsys):
    out = tmp_path / "f.sto"
    rc, text, _ = _run(capsys, "--kinematics", IK, "--external-loads", LOADS, "--solver", "qp",
                       "-o", out)
    assert rc == 0
    kin = read_storage(IK)
    assert f"limb estimate: {kin.n_rows} samples, quasi-static, fixed base, solver qp" in text
    assert f"flags: ok {kin.n_rows}" in text
    assert re.search(rf"time: [0-9.]+ ms for {kin.n_rows} samples \([0-9.]+ us per sample, "
                     rf"{kin.n_rows} computed\), after [0-9.]+ s to load the compiled kernels",
                     text)
    st = read_storage(out)
    assert st.n_rows == kin.n_rows and np.array_equal(st.time, kin.time)
    for c in (*KNEE_COLUMNS, "vas_lat_r_force_N", "residual_knee_flexion_Nm",
              "tau_knee_flexion_Nm", "flags"):
        assert st.has(c)
    assert any("force the tibia receives" in c for c in st.comments)
    assert any("linearly interpolated" in c for c in st.comments)
    ref = estimate_trial(kin, loads_from_columns(read_storage(LOADS)), solver="qp")
    labels, data = ref.columns()
    assert list(st.labels) == labels
    # %.10g in the file; ProxSuite solves to ~1e-7 relative, run to run
    assert np.allclose(st.data, data, rtol=1e-6, atol=1e-3)


def test_csv_in_and_out_give_the_sto_results(tmp_path, capsys):
    kin = read_storage(IK)
    Q = coordinates_from_storage(kin)
    csv_in = tmp_path / "ik.csv"
    write_csv(csv_in, list(COORDINATES), kin.time, Q)  # limb names, radians
    a, b = tmp_path / "a.csv", tmp_path / "b.sto"
    assert _run(capsys, "--kinematics", csv_in, "--external-loads", LOADS, "-o", a)[0] == 0
    assert _run(capsys, "--kinematics", IK, "--external-loads", LOADS, "-o", b)[0] == 0
    ta, tb = read_table(a), read_storage(b)
    assert ta.labels == tb.labels
    assert np.allclose(ta.data, tb.data, rtol=1e-8, atol=1e-6, equal_nan=True)


def test_gait_with_loads_xml_ignores_the_left_foot_and_keeps_every_row(tmp_path, capsys):
    out = tmp_path / "walk.sto"
    rc, text, _ = _run(capsys, "--kinematics", S01 / "subject01_walk1_ik.mot",
                       "--external-loads", S01 / "subject01_walk1_grf.mot", "--loads-xml",
                       S01 / "subject01_walk1_grf.xml", "--dynamic", "-o", out)
    assert rc == 0
    assert "ignored external forces not on calcn_r: ExternalForce_2 on calcn_l" in text
    assert "full dynamic model, floating base" in text and "at 6 Hz" in text
    st = read_storage(out)
    kin = read_storage(S01 / "subject01_walk1_ik.mot")
    assert st.n_rows == kin.n_rows
    late = kin.time > 2.5  # after the force-plate data end
    assert late.any() and np.all(st.column("flags")[late].astype(int) & 1)
    assert np.all(np.isnan(st.column("vas_lat_r_force_N")[late]))
    assert np.all(np.isfinite(st.column("vas_lat_r_force_N")[~late]))
    assert st.has("pelvis_ty_load_N") and st.has("pelvis_tilt_load_Nm")


def test_nan_row_is_flagged_and_kept(tmp_path, capsys):
    kin = read_storage(IK)
    data = np.array(kin.data)
    data[10, kin.index("knee_angle_r")] = np.nan
    bad = tmp_path / "nan.mot"
    write_storage(bad, kin.labels, kin.time, data, in_degrees=True)
    out = tmp_path / "o.sto"
    rc, text, _ = _run(capsys, "--kinematics", bad, "--external-loads", LOADS, "--dynamic",
                       "--cutoff-hz", "3", "-o", out)
    assert rc == 0 and "nonfinite 1" in text
    st = read_storage(out)
    assert st.n_rows == kin.n_rows
    assert int(st.column("flags")[10]) & 1 and np.isnan(st.column("soleus_r_force_N")[10])
    assert np.all(np.isfinite(np.delete(st.column("soleus_r_force_N"), 10)))


def test_missing_column_is_a_one_line_error(tmp_path, capsys):
    kin = read_storage(IK)
    keep = [c for c in kin.labels if c != "knee_angle_r"]
    p = tmp_path / "noknee.mot"
    write_storage(p, keep, kin.time, kin.select(keep).data, in_degrees=True)
    rc, _, err = _run(capsys, "--kinematics", p, "--external-loads", LOADS, "-o",
                      tmp_path / "o.sto")
    assert rc == 2
    assert err.startswith(f"limb: error: {p}: missing coordinate columns: knee_angle_r (or "
                          "knee_flexion)")
    assert err.count("\n") == 1


def test_time_bases_without_overlap_are_refused(tmp_path, capsys):
    ld = read_storage(LOADS)
    p = tmp_path / "late.mot"
    write_storage(p, ld.labels, ld.time + 100.0, ld.data)
    rc, _, err = _run(capsys, "--kinematics", IK, "--external-loads", p, "-o",
                      tmp_path / "o.sto")
    assert rc == 2
    assert err == ("limb: error: kinematics time [0, 25] s and external loads time [100, 125] "
                   "s do not overlap\n")


def test_bad_output_extension_and_missing_table(tmp_path, capsys):
    rc, _, err = _run(capsys, "--kinematics", IK, "-o", tmp_path / "o.txt")
    assert rc == 2 and "unsupported output extension '.txt'" in err
    assert not (tmp_path / "o.txt").exists()
    rc, _, err = _run(capsys, "--kinematics", IK, "--table", tmp_path / "none.npz", "-o",
                      tmp_path / "o.sto")
    assert rc == 2 and err.startswith("limb: error: ") and err.count("\n") == 1


@pytest.mark.parametrize("solver", ["bogus"])
def test_unknown_solver_is_named(tmp_path, capsys, solver):
    rc, _, err = _run(capsys, "--kinematics", IK, "--solver", solver, "-o", tmp_path / "o.sto")
    assert rc == 2 and "unknown solver 'bogus'" in err


def test_no_patella_changes_only_the_knee_forces(tmp_path, capsys):
    a, b = tmp_path / "a.sto", tmp_path / "b.sto"
    assert _run(capsys, "--kinematics", IK, "--external-loads", LOADS, "-o", a)[0] == 0
    assert _run(capsys, "--kinematics", IK, "--external-loads", LOADS, "--no-patella",
                "-o", b)[0] == 0
    sa, sb = read_storage(a), read_storage(b)
    assert any("patellar links" in c for c in sa.comments)
    assert any("--no-patella" in c for c in sb.comments)
    from online.knee import KNEE_LOAD_COLUMNS

    # the knee forces, with their body-weight and angle columns
    knee = [sa.labels.index(c) for c in (*KNEE_COLUMNS, *KNEE_LOAD_COLUMNS)]
    rest = [j for j in range(len(sa.labels)) if j not in knee]
    assert np.array_equal(sa.data[:, rest], sb.data[:, rest])
    shear = sa.labels.index("knee_contact_tangential_N")
    assert np.abs(sb.data[:, shear]).max() > 5 * np.abs(sa.data[:, shear]).max()


def test_tibial_slope_changes_only_the_knee_split(tmp_path, capsys):
    """--tibial-slope turns the plateau: the muscle forces stay, the contact normal, the shear
    and the cruciate tension are the sloped plateau's (the resultant closer to its normal in
    the squat's deep flexion, where the PCL is tensed), and the header says so."""
    a, b = tmp_path / "a.sto", tmp_path / "b.sto"
    args = ("--table", "default", "--kinematics", IK, "--external-loads", LOADS,
            "--solver", "dual", "--contributions")
    assert _run(capsys, *args, "-o", a)[0] == 0
    assert _run(capsys, *args, "--tibial-slope", "5.7", "-o", b)[0] == 0
    sa, sb = read_storage(a), read_storage(b)
    assert not any("slopes posteriorly" in c for c in sa.comments)
    assert any("the plateau slopes posteriorly by 5.7 deg (--tibial-slope)" in c
               for c in sb.comments)
    forces = [j for j, c in enumerate(sa.labels) if c.endswith("_force_N")
              and not c.startswith(("acl", "pcl"))]
    assert np.array_equal(sa.data[:, forces], sb.data[:, forces])
    col = {c: j for j, c in enumerate(sa.labels)}
    i = int(np.nanargmax(sa.data[:, col["knee_contact_normal_N"]]))
    assert sa.data[i, col["pcl_force_N"]] > 0
    assert sb.data[i, col["pcl_force_N"]] < sa.data[i, col["pcl_force_N"]]
    assert (sb.data[i, col["knee_resultant_angle_deg"]]
            < sa.data[i, col["knee_resultant_angle_deg"]])
    # the contributions still sum to the (sloped) contact force
    parts = [j for c, j in col.items() if c.startswith("knee_contact_") and c.endswith("_N")
             and c not in ("knee_contact_normal_N", "knee_contact_tangential_N",
                           "knee_contact_ligament_axial_N")]
    tot = sb.data[:, parts].sum(axis=1)
    ok = np.isfinite(tot)
    assert np.allclose(tot[ok], sb.data[ok, col["knee_contact_normal_N"]], atol=1e-6)


def test_kinematics_solved_on_another_model_are_warned_about(tmp_path, capsys):
    """``limb ik`` writes the model folder (absolute) and the model's URDF and muscle-set
    hashes into the header; an estimate on another model (the default limb here) says so and
    names the --model to give; on the same model, or kinematics without those lines, nothing
    is said. ux13 3, 7: two subjects with their models in ``model/`` passed (the folder was
    resolved against the estimate's working directory), and the right model from another
    directory was warned about; now the hashes decide, and a relative folder of an older
    header is not judged."""
    from dataclasses import replace

    from limb.model import LimbModel
    from limb.trial import ik_model_hash, ik_model_note

    leg = LimbModel()
    kin = read_storage(IK)
    other = replace(kin, comments=(*kin.comments, "markers: walk.trc; model: /data/s01"))
    mine = replace(kin, comments=(f"markers: walk.trc; model: {leg.description.folder}",))
    hashed = replace(kin, comments=("markers: walk.trc; model: /elsewhere/model",
                                    ik_model_hash(leg)))
    relative = replace(kin, comments=("markers: walk.trc; model: model",))
    # ux15 5: 'limb ik' solves on the folder's floating-base model, the estimate runs its
    # fixed-base leg: the same model (every lab trial was warned about); an older header's
    # floating-base URDF hash is the same model too
    floating = LimbModel(floating_base=True)
    by_ik = replace(kin, comments=("markers: walk.trc; model: /elsewhere/model",
                                   ik_model_hash(floating)))
    older = replace(kin, comments=("markers: walk.trc; model: /elsewhere/model",
                                   f"model sha256: urdf {floating.urdf_sha256[:16]} muscles "
                                   f"{floating.muscle_set_sha256[:16]}"))
    assert ik_model_hash(floating) == ik_model_hash(leg)
    assert floating.urdf_sha256 != leg.urdf_sha256
    for k in (kin, mine, hashed, relative, by_ik, older):
        assert ik_model_note(k, leg) is None
    assert ik_model_note(other, leg) == (
        "warning: the kinematics were solved by 'limb ik' on the model /data/s01 (their "
        "header), this estimate runs the default limb: give --model /data/s01 for its geometry")
    bad_hash = replace(kin, comments=("markers: walk.trc; model: /data/s02",
                                      "model sha256: urdf 0123456789abcdef muscles "
                                      "0123456789abcdef"))
    assert ik_model_note(bad_hash, leg, "subjB/model") == (
        "warning: the kinematics were solved by 'limb ik' on another model (/data/s02: its "
        "URDF or muscle set differs from that of the model this estimate runs, subjB/model): "
        "give --model /data/s02 (the model the IK solved on) for its geometry")
    write_storage(tmp_path / "k.mot", kin.labels, kin.time, kin.data, in_degrees=True,
                  comments=other.comments)
    rc, out, _ = _run(capsys, "--kinematics", tmp_path / "k.mot", "--external-loads", LOADS,
                      "-o", tmp_path / "o.sto")
    assert rc == 0 and "  warning: the kinematics were solved by 'limb ik' on the model " \
        "/data/s01" in out


def test_a_sto_with_nan_rows_says_how_opensim_reads_it(tmp_path, capsys):
    """ux14 1: OpenSim's legacy Storage stops at the first NaN row (it read 89 of subject01
    walk1's 211 rows, the NaN one as zeros): a .sto written with NaN rows says so."""
    rc, out, _ = _run(capsys, "--table", "default", "--kinematics",
                      S01 / "subject01_walk1_ik.mot", "--external-loads",
                      S01 / "subject01_walk1_grf.mot", "--loads-xml",
                      S01 / "subject01_walk1_grf.xml", "-o", tmp_path / "w.sto")
    assert rc == 0
    assert ("  warning: 90 rows of w.sto hold NaN (flagged, first at t = 2.51667 s): OpenSim's "
            "TimeSeriesTable reads them, its legacy Storage (the GUI's plots, opensim.Storage) "
            "stops at the first and reads it as zeros; read it with TimeSeriesTable, or write "
            ".csv") in out.splitlines()
    rc, out, _ = _run(capsys, "--table", "default", "--kinematics", IK, "--external-loads",
                      LOADS, "-o", tmp_path / "s.sto")
    assert rc == 0 and "hold NaN" not in out


def test_the_ik_warnings_in_the_kinematics_header_reach_the_estimate(tmp_path, capsys):
    """ux13 6: limb ik warned of 137 of 151 frames not converged, then the estimate said "ok
    151 of 151"; the IK's warnings are in its output's header and the estimate repeats them."""
    from dataclasses import replace

    from limb.trial import IK_WARNING

    kin = read_storage(IK)
    warned = replace(kin, comments=(*kin.comments, f"{IK_WARNING}137 of 151 frames did not "
                                    "converge: their angles are suspect"))
    write_storage(tmp_path / "k.mot", kin.labels, kin.time, kin.data, in_degrees=True,
                  comments=warned.comments)
    rc, out, _ = _run(capsys, "--table", "default", "--kinematics", tmp_path / "k.mot",
                      "--external-loads", LOADS, "-o", tmp_path / "o.sto")
    assert rc == 0
    assert (f"  warning: limb ik said of {tmp_path / 'k.mot'}: 137 of 151 frames did not "
            "converge: their angles are suspect") in out.splitlines()


@pytest.mark.parametrize("mass,said", [(132.3, "warning"), (60.0, "note"), (75.0, None),
                                       (40.0, "warning")])
def test_a_mass_far_from_the_models_is_said(tmp_path, capsys, mass, said):
    """ux16 1, 5: a squat's 60 kg given in lb (132.3) put the knee peak in the in vivo band
    (2.54 instead of 5.61 body weights) and nothing was said; and --mass scales the _BW
    columns only, the model's segments (75.16 kg) giving the gravity and inertial terms."""
    rc, out, _ = _run(capsys, "--kinematics", IK, "--external-loads", LOADS, "--mass", mass,
                      "-o", tmp_path / "o.sto")
    assert rc == 0
    warn = (f"  warning: the subject's mass {mass:.4g} kg is {mass / 75.16:.2f} times the "
            f"model's body mass (75.16 kg): a mass in lb ({mass:.4g} lb = "
            f"{mass * 0.45359237:.4g} kg)? The model's segments give the forces' gravity and "
            "inertial terms, the subject's mass only the _BW columns; give the mass in kg, or "
            "a model of this subject (limb scale ... --mass KG, then --model)")
    note = ("  note: the model's segments (75.16 kg body mass) give the forces' gravity and "
            f"inertial terms; the subject's {mass:.4g} kg scales the _BW columns only (limb "
            "scale makes a model of the subject)")
    assert (warn in out) == (said == "warning")
    assert (note in out) == (said == "note")


def test_implausible_samples_are_said_once(tmp_path, capsys):
    """ux16 11: walk36_knee's 13 implausible samples (a plate's crosstalk in swing) were said
    twice, as a note and as a warning with other causes: the warning alone says it now."""
    w = Path(__file__).resolve().parents[1] / "limb" / "data" / "ceinmsrt_subj06" / "walk36_knee"
    rc, out, _ = _run(capsys, "--kinematics", w / "ik.sto", "--external-loads", w / "XLD.mot",
                      "--mass", 58, "-o", tmp_path / "w.sto")
    assert rc == 0
    said = [ln for ln in out.splitlines() if "samples have an implausible foot load" in ln]
    assert len(said) == 1 and said[0].startswith(
        "  warning: 13 samples have an implausible foot load or motion (")


def test_kinematics_without_numbers_are_named(tmp_path, capsys):
    """ux17 7: an all-NaN kinematics column gave exit 0, a file of NaN and "ok 0 of 1001"
    with no column named: refused, naming the coordinate; a few NaN rows are flagged and the
    note names the coordinate and the first time."""
    kin = read_storage(IK)
    j = kin.labels.index("knee_angle_r")
    for rows, name in ((slice(None), "all"), (slice(100, 103), "some")):
        d = kin.data.copy()
        d[rows, j] = np.nan
        f = tmp_path / f"{name}.mot"
        write_storage(f, kin.labels, kin.time, d, in_degrees=kin.in_degrees)
        rc, out, err = _run(capsys, "--kinematics", f, "--external-loads", LOADS, "-o",
                            tmp_path / f"{name}.sto")
        if name == "all":
            assert rc == 2 and err.strip().endswith(
                "no number in any row for coordinate knee_flexion (NaN or empty): fill the "
                "column, or hold the coordinate with --lock NAME=DEG")
        else:
            assert rc == 0
            assert (f"  note: 3 kinematics rows hold NaN or inf (coordinate knee_flexion; the "
                    f"first at t = {kin.time[100]:.6g} s): flagged nonfinite") in out


def test_a_large_trial_says_what_it_is_doing_before_each_long_step(tmp_path, capsys,
                                                                    monkeypatch):
    """ux17 8: a 1e6-row trial ran 1:42 without a word before its summary. Large inputs,
    trials and results are announced (the thresholds lowered here to the bundled squat)."""
    import limb.app.commands.estimate as estimate

    monkeypatch.setattr(estimate, "PROGRESS_BYTES", 1)
    monkeypatch.setattr(estimate, "PROGRESS_ROWS", 1)
    monkeypatch.setattr(estimate, "PROGRESS_VALUES", 1)
    out = tmp_path / "f.sto"
    rc, text, _ = _run(capsys, "--kinematics", IK, "--external-loads", LOADS, "-o", out)
    assert rc == 0
    n = read_storage(IK).n_rows
    said = [ln for ln in text.splitlines() if ln.endswith(" ...")]
    assert said == [
        f"limb estimate: reading {IK} ({IK.stat().st_size / 1e6:.0f} MB) ...",
        f"limb estimate: reading {LOADS} ({LOADS.stat().st_size / 1e6:.0f} MB) ...",
        f"limb estimate: estimating {n} samples ...",
        f"limb estimate: writing {out} ({n} rows, {len(read_storage(out).labels) + 1} columns) ...",
    ]
    monkeypatch.setattr(estimate, "PROGRESS_BYTES", 10**9)
    monkeypatch.setattr(estimate, "PROGRESS_ROWS", 10**9)
    monkeypatch.setattr(estimate, "PROGRESS_VALUES", 10**9)
    rc, text, _ = _run(capsys, "--kinematics", IK, "--external-loads", LOADS, "-o", out)
    assert rc == 0 and not [ln for ln in text.splitlines() if ln.endswith(" ...")]
