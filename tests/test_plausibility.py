"""No silent wrong force (#13 item 4): implausible inputs carry their own flag or a one-line
error, never a quiet result; a NaN output always carries a flag; ``bounds`` hides nothing."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from conftest import FIXTURES
from online_problems import under_foot

from limb.cli import main
from limb.conventions import (
    FLAG_BOUNDS,
    FLAG_IMPLAUSIBLE,
    FLAG_NONFINITE,
    FLAG_SOLVER,
    MAX_FOOT_FORCE,
    MAX_FOOT_TORQUE,
    MAX_POINT_DISTANCE,
)
from limb.errors import DataFileError
from limb.io.coordinates import check_angle_units
from limb.io.loads import external_loads_on, read_external_loads
from limb.io.storage import Storage, read_storage, write_storage
from limb.io.trc import MarkerData, check_marker_units, read_trc
from limb.model import LimbModel
from limb.trial import (
    floating_inverse_dynamics,
    implausible_load,
    prepare_trial,
    trial_coordinates,
)
from online import kernel
from online.dynamics import FloatingDynamicsKernel
from online.estimator import ForceEstimator
from online.session import Session
from online.trial import flag_counts, summarise_flags

Q = np.radians([30.0, 0, 0, 60.0, 10.0, 0])
SQUAT = Path(str(resources.files("limb"))) / "data" / "squat"
S01 = FIXTURES / "subject01"


def _cases(model: LimbModel):
    o = model.configuration(Q).body_placement("calcn_r").translation
    F, P, M = np.array([10.0, 300.0, 0.0]), under_foot(model, Q), np.zeros(3)
    bad = {
        "1e12 N": (np.array([0.0, 1e12, 0.0]), P, M),
        "1e306 N": (np.array([0.0, 1e306, 0.0]), P, M),  # finite: was NaN forces, flags 0
        "just above the force limit": (np.array([0.0, MAX_FOOT_FORCE * 1.001, 0.0]), P, M),
        "points in mm": (F, 1000.0 * P, M),
        "point beyond the distance": (F, o + [MAX_POINT_DISTANCE + 0.01, 0, 0], M),
        "torque": (F, P, np.array([0.0, 0.0, MAX_FOOT_TORQUE * 1.01])),
    }
    good = {
        "under the foot": (F, P, M),
        "point just inside": (F, o + [MAX_POINT_DISTANCE - 0.01, 0, 0], M),
        "unloaded foot, any point": (np.array([0.0, 5.0, 0.0]), 1000.0 * P, M),
        "heavy but possible": (np.array([0.0, 0.9 * MAX_FOOT_FORCE, 0.0]), P, M),
    }
    return good, bad, o


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("solver", ["closed-form", "dual", "qp"])
def test_implausible_loads_are_flagged_and_skipped(limb_model, solver, compiled):
    est = ForceEstimator(limb_model, solver=solver, compiled=compiled)
    good, bad, o = _cases(limb_model)
    for name, (F, P, M) in bad.items():
        assert implausible_load(F, P, M, o), name
        r = est.step(Q, F, P, M)
        assert r.flags == FLAG_IMPLAUSIBLE, (name, r.flags)
        assert np.all(np.isnan(r.forces)) and np.all(np.isnan(r.knee)), name
    for name, (F, P, M) in good.items():
        assert not implausible_load(F, P, M, o), name
        r = est.step(Q, F, P, M)
        assert not r.flags & FLAG_IMPLAUSIBLE, name
        assert np.all(np.isfinite(r.forces)), name


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
def test_the_compiled_batch_flags_what_the_step_flags(limb_model, solver):
    est = ForceEstimator(limb_model, solver=solver)
    good, bad, _ = _cases(limb_model)
    rows = list(good.values()) + list(bad.values())
    F, P, M = (np.array([r[k] for r in rows], dtype=float) for k in range(3))
    out = est.run(np.tile(Q, (len(rows), 1)), F, P, M)
    for i in range(len(rows)):
        r = est.step(Q, F[i], P[i], M[i])
        assert out.flags[i] == r.flags, i
        assert bool(out.flags[i] & FLAG_IMPLAUSIBLE) == (i >= len(good))
        assert np.all(np.isnan(out.forces[i])) == (i >= len(good))


@pytest.fixture(scope="module")
def walk_mm():
    kin = read_storage(S01 / "subject01_walk1_ik.mot")
    spec = read_external_loads(S01 / "subject01_walk1_grf.xml")
    grf = read_storage(S01 / "subject01_walk1_grf.mot")
    data = grf.data.copy()
    data[:, [j for j, c in enumerate(grf.labels) if c.endswith(("_px", "_py", "_pz"))]] *= 1e3
    mm = Storage(grf.name, grf.labels, grf.time, data, grf.in_degrees, dict(grf.header))
    return kin, external_loads_on(grf, spec, "calcn_r"), external_loads_on(mm, spec, "calcn_r")


def test_a_floating_trial_with_points_in_mm_is_flagged_implausible(walk_mm):
    """subject01's walk with the centres of pressure in mm: the loaded rows are flagged
    implausible (not nonfinite), by the compiled and the Pinocchio inverse dynamics alike,
    noted by the preparation and counted in the summary; in metres none is."""
    kin, loads, loads_mm = walk_mm
    leg, fl = LimbModel(), LimbModel(floating_base=True)
    idyn = FloatingDynamicsKernel(fl, leg)
    ok = prepare_trial(kin, loads, leg, floating=fl, inverse_dynamics=idyn)
    bad = prepare_trial(kin, loads_mm, leg, floating=fl, inverse_dynamics=idyn)
    assert ok.flags is not None and not ok.flags.any()
    assert bad.flags is not None
    loaded = np.linalg.norm(np.nan_to_num(bad.force), axis=1) >= 10.0
    assert loaded.sum() > 50
    assert np.array_equal(bad.flags != 0, loaded)
    assert any("implausible foot load" in n for n in bad.notes)
    Qf = trial_coordinates(kin, fl.coordinates)
    Z = np.zeros_like(Qf)
    ref = floating_inverse_dynamics(fl, leg, Qf, Z, Z, bad.force, bad.point, bad.moment)
    assert ref.flags is not None and np.array_equal(ref.flags, bad.flags)
    res = Session(leg).run(bad)
    assert np.all(res.flags[loaded] & FLAG_IMPLAUSIBLE)
    assert not np.any(res.flags[loaded] & FLAG_NONFINITE)
    assert np.all(np.isnan(res.forces[loaded]))
    # and the few rows under 10 N whose mm points give generalized forces no foot load can
    # (10 N at 1000 m: kN m), precomputed for the tick: implausible too, nothing else
    extra = np.flatnonzero((res.flags & FLAG_IMPLAUSIBLE != 0) & ~loaded)
    assert flag_counts(res.flags)["implausible"] == loaded.sum() + extra.size
    assert np.all(np.abs(bad.tau_full[extra]).max(axis=1) > 1000.0)


def test_a_nan_output_always_carries_a_flag(limb_model):
    """The last check of every computed sample (online.kernel.finish): a non-finite force,
    activation, residual or knee force is a solver failure, whatever produced it."""
    est = ForceEstimator(limb_model)
    F, P = np.array([10.0, 300.0, 0.0]), under_foot(limb_model, Q)
    assert est.step(Q, F, P).flags == FLAG_BOUNDS or est.step(Q, F, P).flags == 0
    b, ix = est.buffers, limb_model.index()
    fb = kernel.fourbar_vector(limb_model.fourbar)

    def finish() -> int:
        return int(kernel.finish(b.C, b.T, b.forces, limb_model.muscles.max_isometric_force,
                                 b.tau, b.tf, ix.iv_tx, ix.iv_ty, Q[ix.knee_index], b.pose, fb,
                                 b.act, b.res, b.knee, True, ix.knee_index))

    assert not finish() & FLAG_SOLVER
    b.forces[7] = np.nan
    assert finish() & FLAG_SOLVER
    b.forces[7] = 0.0
    b.tau[2] = np.inf
    assert finish() & FLAG_SOLVER


def test_bounds_hides_no_other_flag():
    flags = np.array([0, FLAG_BOUNDS, FLAG_BOUNDS | FLAG_IMPLAUSIBLE, FLAG_NONFINITE])
    counts = flag_counts(flags)
    assert counts["ok"] == 2 and counts["bounds"] == 2 and counts["implausible"] == 1
    text = summarise_flags(flags)
    assert text.startswith("ok 2 of 4, nonfinite 1, implausible 1, bounds 2 (informational")


def _squat(tmp_path: Path, factor: float, in_degrees: bool) -> Path:
    k = read_storage(SQUAT / "squat_6kg_ik.mot")
    out = tmp_path / f"squat_{factor:g}_{in_degrees}.mot"
    write_storage(out, k.labels, k.time, factor * k.data, in_degrees=in_degrees)
    return out


def test_angles_in_the_other_unit_than_the_header_are_refused(tmp_path):
    rad_in_deg = read_storage(_squat(tmp_path, np.pi / 180.0, True))
    with pytest.raises(DataFileError, match=r"inDegrees=yes but every angle lies within "
                       r"\+-3\.20 \(knee_angle_r spans -1\.75\.\.0\.00476\): these look like "
                       r"radians; set inDegrees=no in the header, or pass --no-unit-check "
                       r"if they really are degrees$"):
        check_angle_units(rad_in_deg)
    deg_in_rad = read_storage(_squat(tmp_path, 1.0, False))
    with pytest.raises(DataFileError, match=r"inDegrees=no but knee_angle_r reaches -100\.2, "
                       r"beyond \+-6\.48 rad \(a full turn\): these look like degrees"):
        check_angle_units(deg_in_rad)
    # the right headers, a real walk and quiet standing in degrees pass
    check_angle_units(read_storage(SQUAT / "squat_6kg_ik.mot"))
    check_angle_units(read_storage(_squat(tmp_path, np.pi / 180.0, False)))
    check_angle_units(read_storage(S01 / "subject01_walk1_ik.mot"))
    check_angle_units(read_storage(_squat(tmp_path, 0.003, True)))  # moves < 0.35 deg


def test_limb_estimate_refuses_radians_in_a_degree_file(tmp_path, capsys):
    ik = _squat(tmp_path, np.pi / 180.0, True)
    out = tmp_path / "out.sto"
    rc = main(["estimate", "--kinematics", str(ik), "--external-loads",
               str(SQUAT / "squat_6kg_loads.mot"), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists()
    assert err.count("\n") == 1 and "these look like radians" in err
    rc = main(["estimate", "--kinematics", str(ik), "--external-loads",
               str(SQUAT / "squat_6kg_loads.mot"), "--no-unit-check", "-o", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and out.exists()
    # the limb then stands straight while the plate's points stay where the squatting foot
    # was: those samples are implausible loads, said so
    assert "implausible" in text and "warning:" in text


def test_limb_estimate_counts_implausible_samples_in_the_summary_and_the_header(tmp_path,
                                                                                capsys):
    L = read_storage(SQUAT / "squat_6kg_loads.mot")
    data = L.data.copy()
    data[:, [j for j, c in enumerate(L.labels) if "_p" in c]] *= 1000.0  # points in mm
    loads = tmp_path / "loads_mm.mot"
    write_storage(loads, L.labels, L.time, data)
    out = tmp_path / "out.sto"
    rc = main(["estimate", "--kinematics", str(SQUAT / "squat_6kg_ik.mot"),
               "--external-loads", str(loads), "-o", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert f"flags: ok 0 of {L.n_rows}, implausible {L.n_rows}" in text
    assert "check the loads' units" in text
    res = read_storage(out)
    assert np.all(res.column("flags") == FLAG_IMPLAUSIBLE)
    assert any(line.startswith(f"flag counts: ok 0 of {L.n_rows}, implausible")
               for line in res.comments)


def test_markers_in_the_wrong_unit_are_refused():
    walk = read_trc(S01 / "subject01_walk1.trc")
    assert 1.5 < check_marker_units(walk) < 2.5
    wrong = MarkerData(walk.names, walk.time, 1000.0 * walk.positions, "m", walk.rate,
                       "walk.trc")
    with pytest.raises(DataFileError, match=r"^walk\.trc: the markers span 1984 m in a frame "
                       r"\(units 'm'\), a person spans 0\.25-4 m: the values look like mm; "
                       r"fix the units field"):
        check_marker_units(wrong)
    tiny = MarkerData(walk.names, walk.time, walk.positions / 1000.0, "mm", walk.rate, "w.trc")
    with pytest.raises(DataFileError, match=r"look like m;"):
        check_marker_units(tiny)


def test_substituted_emg_is_flagged_in_the_fused_estimate(limb_model):
    """An EMG envelope above its maximum is saturated by the Hill model (processed, not
    refused); the fused sample carries FLAG_EMG, in the tick and over a record."""
    from limb.ankle.geometry import limb_geometry
    from limb.ankle.params import named_set
    from limb.ankle.predictor import AnklePredictor
    from limb.conventions import FLAG_EMG
    from online.session import AnkleHill

    params = named_set("table1")
    hill = AnkleHill(AnklePredictor(params, limb_geometry(muscles=params.muscle_names), 100.0))
    session = Session(limb_model, hill=hill, fusion_weight=1.0)
    sample = session.sample()
    sample.q[:] = Q
    sample.force[:], sample.point[:] = (10.0, 250.0, 0.0), under_foot(limb_model, Q)
    sample.emg = np.array([0.1, 0.6, 0.5, 0.4])
    assert not session.tick(sample).flags & FLAG_EMG
    sample.emg = np.array([0.1, 1.2, 0.5, 0.4])
    out = session.tick(sample)
    assert out.flags & FLAG_EMG and np.all(np.isfinite(out.step.forces))
    leg = LimbModel()
    trial = prepare_trial(read_storage(SQUAT / "squat_6kg_ik.mot"), None, leg)
    emg = np.full((trial.time.size, 4), 0.3)
    emg[10, 1] = 1.0039
    res = session.run(trial, emg=emg)
    assert res.flags[10] & FLAG_EMG
    assert np.count_nonzero(res.flags & FLAG_EMG) == 1


def test_a_table_build_checks_its_output_extension_before_any_work(limb_model, tmp_path):
    from limb.errors import InputError
    from offline_tables.table import build_table

    said: list[object] = []
    out = tmp_path / "t.txt"
    with pytest.raises(InputError, match=r"^artefact file '.*t\.txt' has extension '\.txt'; "
                       r"supported extensions are: \.npz, \.json$"):
        build_table(limb_model, None, out, progress=lambda *a: said.append(a))
    assert said == [] and not out.exists()


def test_limb_estimate_strict_refuses_a_flagged_trial(tmp_path, capsys):
    L = read_storage(SQUAT / "squat_6kg_loads.mot")
    data = L.data.copy()
    data[5, L.labels.index("ground_force_vy")] = 1e12  # one implausible sample
    loads = tmp_path / "loads.mot"
    write_storage(loads, L.labels, L.time, data)
    out = tmp_path / "out.sto"
    args = ["estimate", "--kinematics", str(SQUAT / "squat_6kg_ik.mot"), "--external-loads",
            str(loads), "-o", str(out)]
    rc = main([*args, "--strict"])
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists()
    assert err.startswith(f"limb: error: --strict: 1 of {L.n_rows} samples are flagged, the "
                          f"first at t = {L.time[5]:.6g} s: implausible (all: ok 1000 of 1001")
    assert main(args) == 0 and out.exists()  # without: written, flagged
    assert main(["estimate", "--kinematics", str(SQUAT / "squat_6kg_ik.mot"),
                 "--external-loads", str(SQUAT / "squat_6kg_loads.mot"), "--strict", "-o",
                 str(tmp_path / "ok.sto")]) == 0  # bounds alone is not a flag for --strict


def _scaled_walk(walk_mm, factor: float):  # type: ignore[no-untyped-def]
    kin, loads, _ = walk_mm
    from dataclasses import replace

    return kin, replace(loads, force=loads.force * factor, moment=loads.moment * factor)


@pytest.mark.parametrize("factor", [10.0, 1000.0])
def test_a_walk_whose_loads_are_scaled_beyond_a_human_is_refused_whole(walk_mm, factor):
    """subject01's walk with its ground reaction x10 or x1000 (a unit read wrong): its 90th
    percentile is far above 4 body weights, so every sample is flagged implausible and
    skipped, said in one note; the heel-strike samples below the absolute 15 kN limit
    (x1000: 43 kN of knee contact before) are refused too; in N (x1) none is."""
    from limb.trial import check_load_scale

    kin, loads = _scaled_walk(walk_mm, factor)
    leg, fl = LimbModel(), LimbModel(floating_base=True)
    idyn = FloatingDynamicsKernel(fl, leg)
    prep = prepare_trial(kin, loads, leg, floating=fl, inverse_dynamics=idyn)
    ok = prepare_trial(kin, walk_mm[1], leg, floating=fl, inverse_dynamics=idyn)
    assert ok.flags is not None and not ok.flags.any()
    span = np.isfinite(ok.force).all(axis=1)  # the kinematics outlast the loads: NaN there
    assert span.sum() >= 120
    assert prep.flags is not None and np.all(prep.flags[span] == FLAG_IMPLAUSIBLE)
    assert sum("every sample flagged implausible" in n for n in prep.notes) == 1
    res = Session(leg).run(prep)
    assert np.all(res.flags[span] == FLAG_IMPLAUSIBLE)
    assert np.all(res.flags[~span] == FLAG_NONFINITE)
    assert np.all(np.isnan(res.forces))
    bad, notes = check_load_scale(ok.force, leg.body_mass, ground=True)
    assert not bad.any() and notes == []


def test_single_samples_above_ten_body_weights_are_flagged_and_kn_loads_warned(walk_mm):
    """A glitch above 10 body weights (but under 15 kN) flags that sample only; the same walk
    in kN (the foot force never above 1 N) is computed but warned about in a note: the loads
    alone cannot tell it from a foot never on a plate. Without a mass nothing is checked."""
    from limb.trial import check_load_scale

    _, loads, _ = walk_mm
    F = loads.force.copy()
    m = 60.0
    F[5] = [0.0, 11.0 * m * 9.80665, 0.0]
    bad, notes = check_load_scale(F, m, ground=False)
    assert np.flatnonzero(bad).tolist() == [5]
    assert len(notes) == 1 and notes[0].startswith("1 samples have a foot force above 10 body")
    bad, notes = check_load_scale(loads.force / 1000.0, 72.6, ground=True)
    assert not bad.any() and len(notes) == 1 and notes[0].startswith("warning: the foot force")
    # a fixed base (a robot's footplate): kN warned too, below 0.01 body weights (a relaxed
    # leg presses with its weight); a robot's light loads above it are not
    bad, notes = check_load_scale(loads.force / 1000.0, 72.6, ground=False)
    assert not bad.any() and len(notes) == 1 and notes[0].startswith(
        "warning: the foot force never exceeds 0.812 N = 0.0011 body weights (of 72.6 kg): a "
        "leg on a footplate presses with more")
    assert check_load_scale(loads.force / 100.0, 72.6, ground=False)[1] == []
    assert check_load_scale(F * 1000.0, None, ground=True)[1] == []


def test_ground_reactions_that_pull_the_foot_down_or_lie_flat_are_refused_or_warned(walk_mm):
    """subject01's walk with its forces negated (the load on the plate, not its reaction on
    the foot: 19 samples pulled the foot down by up to 803 N, unflagged, with a dorsiflexion
    ankle moment in stance) is refused whole; a single downward sample is flagged alone; the
    loads with y and z swapped (a Z-up lab) are warned about; a fixed base (a robot's plate
    can pull) is not checked; the walk as recorded passes."""
    from limb.trial import check_load_scale

    _, loads, _ = walk_mm
    F = loads.force
    bad, notes = check_load_scale(-F, 72.6, ground=True)
    ok = np.isfinite(F).all(axis=1)
    assert np.array_equal(bad, ok) and len(notes) == 1
    assert notes[0].startswith("the vertical foot force points down (the ground pulling the "
                               "foot) in 922 of the 924 loaded samples: every sample flagged "
                               "implausible; the file holds the load on the plate")
    one = F.copy()
    i = int(np.nanargmax(F[:, 1]))
    one[i, 1] = -one[i, 1]
    bad, notes = check_load_scale(one, 72.6, ground=True)
    assert np.flatnonzero(bad).tolist() == [i] and notes[0].startswith(
        "1 samples have a vertical foot force pulling the foot down by more than 0.1 body")
    bad, notes = check_load_scale(F[:, [0, 2, 1]], 72.6, ground=True)
    assert not bad.any() and len(notes) == 1 and notes[0].startswith(
        "warning: the foot force is mostly horizontal under load")
    bad, notes = check_load_scale(-F, 72.6, ground=False)
    assert not bad.any() and notes == []
    assert check_load_scale(F, 72.6, ground=True)[1] == []


@pytest.mark.parametrize("mass", ["72600", "0.0726", "nan"])
def test_a_mass_outside_human_masses_is_refused_in_one_line(tmp_path, capsys, mass):
    rc = main(["estimate", "--kinematics", str(SQUAT / "squat_6kg_ik.mot"), "--external-loads",
               str(SQUAT / "squat_6kg_loads.mot"), "--mass", mass, "-o",
               str(tmp_path / "o.sto")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err
    assert err == (f"limb: error: --mass {float(mass):g} is not a body mass in 10-500 kg: give "
                   "the subject's mass in kilograms (not grams, pounds or tonnes)")
    assert not (tmp_path / "o.sto").exists()


def test_emg_mode_options_without_an_emg_model_are_refused(tmp_path, capsys):
    rc = main(["estimate", "--kinematics", str(SQUAT / "squat_6kg_ik.mot"), "--external-loads",
               str(SQUAT / "squat_6kg_loads.mot"), "--mode", "assisted", "--emg-weight", "2",
               "-o", str(tmp_path / "o.sto")])
    assert rc == 2
    assert capsys.readouterr().err.strip() == (
        "limb: error: --mode, --emg-weight without --emg-model: they set the EMG-informed "
        "mode, which needs --emg emg.sto --emg-model emg_model.json; give those, or drop them")


@pytest.mark.parametrize("q", ["abc", np.full(6, 0.1 + 1j), [0.1, 0.2, "x", 0.4, 0.5, 0.6]])
def test_a_coordinate_that_is_no_real_number_is_one_typed_line(limb_model, q):
    """A string or a complex number as q: an InputError naming q (was a bare ValueError, or
    a ComplexWarning and the imaginary part dropped)."""
    from limb.errors import InputError

    est = ForceEstimator(limb_model)
    with pytest.raises(InputError) as err:
        est.step(q, (0.0, 300.0, 0.0), (0.1, -0.8, 0.1))
    assert str(err.value).startswith("q must be real numbers, got ")
    assert str(err.value).endswith("pass a float array (SI units, radians)")


_K = ["--kinematics", str(SQUAT / "squat_6kg_ik.mot"), "--external-loads",
      str(SQUAT / "squat_6kg_loads.mot")]


@pytest.mark.parametrize("extra, expected", [
    (["--min-activation", "0.05"],
     "min_activation 0.05 with the closed form: it is unbounded (its forces leave [0, F_max], "
     "flagged bounds), so a lower activation bound cannot hold; give solver dual, qp or daqp "
     "(--solver dual), or drop it"),
    (["--physiology"],
     "physiology with the closed form and the stress objective changes nothing: the closed "
     "form's weights are the areas' (its maxima bound nothing); give the activation objective "
     "(--objective activation), or a bounded solver (--solver dual), or drop it"),
    (["--cutoff-hz", "2"],
     "--cutoff-hz 2 without --dynamic: it filters the coordinates for the velocities and "
     "accelerations of the full dynamic model; a quasi-static run takes them as given; give "
     "--dynamic, or drop it"),
    (["--solver", "dual", "--min-activation", "-0.1"],
     "min_activation (--min-activation) = -0.1 must lie in [0, 1) (OpenSim uses 0.01)"),
])
def test_options_that_would_change_nothing_are_refused(tmp_path, capsys, extra, expected):
    """Each was accepted, changed the output by 0.0 N, and (the first two) was claimed in the
    results file's header."""
    rc = main(["estimate", *_K, *extra, "-o", str(tmp_path / "o.sto")])
    assert rc == 2 and not (tmp_path / "o.sto").exists()
    assert capsys.readouterr().err == f"limb: error: {expected}\n"


@pytest.mark.parametrize("extra, expected", [
    (["--emg-band", "0.05"], "--emg-band 0.05 with --mode hybrid: it sets the assisted mode's "
                             "bounds' band; give --mode assisted, or drop it"),
    (["--mode", "assisted", "--emg-weight", "5"],
     "--emg-weight 5 with --mode assisted: it sets the hybrid mode's targets' weight; give "
     "--mode hybrid, or drop it"),
])
def test_the_other_emg_modes_option_is_refused(tmp_path, capsys, extra, expected):
    rc = main(["estimate", *_K, "--emg", "e.sto", "--emg-model", "m.json", *extra, "-o",
               str(tmp_path / "o.sto")])
    assert rc == 2 and capsys.readouterr().err == f"limb: error: {expected}\n"


def test_a_lock_is_recorded_and_a_moving_locked_column_warned(tmp_path, capsys):
    """--lock replaced a moving kinematics column with nothing said, and the file did not
    record it; --strict no longer refuses out_of_band samples (computed from the exact
    geometry), and a quasi-static run's physiology is said to be force-length's."""
    from limb.io.storage import read_table

    out = tmp_path / "l.sto"
    assert main(["estimate", *_K, "--lock", "subtalar_inversion=5", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert ("  warning: --lock subtalar_inversion=5 replaces the kinematics' subtalar_angle_r, "
            "which moves over 5.55 deg: its motion is not in these forces") in text
    head = read_table(out).comments
    assert "locked: subtalar_inversion = 5 deg (the kinematics' column is not used)" in head
    assert main(["estimate", *_K, "--table", "default", "--strict", "-o",
                 str(tmp_path / "s.sto")]) == 0
    assert "out_of_band" in capsys.readouterr().out  # (there are such samples, passed)
    assert main(["estimate", *_K, "--solver", "dual", "--physiology", "-o",
                 str(tmp_path / "p.sto")]) == 0
    head = read_table(tmp_path / "p.sto").comments
    assert any("maximum forces from force-length (quasi-static: at zero fibre speed)" in c
               for c in head)
    # the contributions' inertial share is said to be the remainder (0.03 N quasi-static)
    assert main(["estimate", *_K, "--table", "default", "--contributions", "-o",
                 str(tmp_path / "c.sto")]) == 0
    c = read_table(tmp_path / "c.sto")
    assert any("the inertial share is the remainder" in x for x in c.comments)
    assert 0.0 < np.nanmax(np.abs(c.column("knee_contact_inertial_N"))) < 0.1
