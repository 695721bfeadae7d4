"""online.monitor: the patient profile, the latch (property tests), the hazards of
docs/safety.md, Session(monitor=...), and ``limb monitor`` on a recorded trial."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from limb.conventions import (
    ALARM_FLAGGED,
    ALARM_KNEE_CONTACT,
    ALARM_MUSCLE,
    ALARM_NONFINITE,
    ALARM_OVERRUN,
    ALARM_RATE,
    ALARM_TORQUE,
    ALARM_UNATTACHED,
    ALARMS,
    FLAG_CAPPED,
    FLAG_OUT_OF_BAND,
    FLAGS,
    describe_alarms,
)
from limb.errors import ArtefactError, DataFileError, UnknownNameError
from online.monitor import (
    Limit,
    Monitor,
    PatientProfile,
    example_profile,
    load_profile,
    profile_from_dict,
    save_profile,
)
from online.results import StepResult

MUSCLES = ("a_r", "b_r", "c_r")
SQUAT = "limb/data/squat/squat_6kg"


@pytest.fixture(scope="module")
def squat(limb_model):  # type: ignore[no-untyped-def]
    """The bundled 6 kg squat, prepared; no table (the compiled geometry serves every tick)."""
    from pathlib import Path

    from limb.io.loads import loads_from_columns
    from limb.io.storage import read_storage
    from limb.trial import prepare_trial

    root = Path(__file__).resolve().parents[1]
    kin = read_storage(root / f"{SQUAT}_ik.mot")
    loads = loads_from_columns(read_storage(root / f"{SQUAT}_loads.mot"), body="calcn_r")
    return kin, None, prepare_trial(kin, loads, limb_model)
COORDS = ("hip_flexion", "knee_flexion")


def _step(m: int = 3, n: int = 2) -> StepResult:
    return StepResult(np.zeros(m), np.zeros(m), np.zeros(n), np.zeros(n), np.zeros(4), 0, 1.0)


def _knee_monitor(warning: float, stop: float, hold: float, hyst: float, **kw) -> Monitor:
    prof = PatientProfile((Limit("knee_contact_normal", "N", warning=warning, stop=stop, **kw),),
                          hold_s=hold, hysteresis=hyst)
    return Monitor(prof, muscles=MUSCLES, coordinates=COORDS)


def _run(mon: Monitor, t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    step = _step()
    levels, reasons = np.zeros(t.size, int), np.zeros(t.size, int)
    for k in range(t.size):
        step.knee[0] = x[k]
        reasons[k] = mon.check_step(step, float(t[k]))
        levels[k] = mon.level
    return levels, reasons


def _oracle(t: np.ndarray, x: np.ndarray, level: float, release: float, hold: float
            ) -> np.ndarray:
    """The latch written from its definition, not incrementally: on at k iff some crossing
    j <= k was never released since, where a release at m is |x_m| <= R with the last tick
    above R in [j, m] at least ``hold`` before t_m."""
    ax = np.abs(x)
    on = np.zeros(t.size, bool)
    for k in range(t.size):
        for j in range(k, -1, -1):
            if not ax[j] > level:
                continue
            released = False
            last = t[j]
            for m in range(j + 1, k + 1):
                if ax[m] > release:
                    last = t[m]
                elif t[m] - last >= hold:
                    released = True
                    break
            if not released:
                on[k] = True
            break  # the latest crossing decides (an earlier one was released before it)
    return on


# --------------------------------------------------------------------------- property tests
values = st.lists(st.floats(0.0, 200.0, allow_nan=False), min_size=1, max_size=60)
steps = st.lists(st.floats(0.00001, 0.02), min_size=60, max_size=60)


@settings(max_examples=300, deadline=None)
@given(x=values, dts=steps, hold=st.sampled_from([0.0, 0.001, 0.01, 0.05]),
       hyst=st.sampled_from([0.0, 0.05, 0.3]), level=st.floats(20.0, 180.0))
def test_every_crossing_raises_the_alarm_within_the_hold_time_and_never_otherwise(
        x, dts, hold, hyst, level) -> None:
    xa = np.array(x)
    t = np.cumsum(dts[:xa.size])
    mon = _knee_monitor(level, math.inf, hold, hyst)
    levels, reasons = _run(mon, t, xa)
    on = levels > 0
    release = level * (1 - hyst)
    assert np.array_equal(on, reasons == ALARM_KNEE_CONTACT) or not on.any()
    for k in range(t.size):
        if xa[k] > level:  # a crossing raises the alarm on its own tick (delay 0 <= hold) ...
            assert on[k]
            held = (t >= t[k]) & (t - t[k] < hold)
            assert on[held].all()  # ... and it lasts at least the hold time
        if on[k]:  # never otherwise: a crossing before, not released since
            assert (xa[:k + 1] > level).any()
            recent = (xa[:k + 1] > release) & ((t[k] - t[:k + 1] < hold)
                                               | (np.arange(k + 1) == k))
            assert recent.any()
    assert np.array_equal(on, _oracle(t, xa, level, release, hold))


@settings(max_examples=150, deadline=None)
@given(x=values, dts=steps, hold=st.sampled_from([0.0, 0.01, 0.05]),
       warn=st.floats(20.0, 100.0), gap=st.floats(1.0, 80.0))
def test_warning_and_stop_levels_latch_separately(x, dts, hold, warn, gap) -> None:
    xa = np.array(x)
    t = np.cumsum(dts[:xa.size])
    stop = warn + gap
    mon = _knee_monitor(warn, stop, hold, 0.05)
    levels, _ = _run(mon, t, xa)
    assert np.array_equal(levels == 2, _oracle(t, xa, stop, stop * 0.95, hold))
    assert np.array_equal(levels >= 1, _oracle(t, xa, warn, warn * 0.95, hold)
                          | _oracle(t, xa, stop, stop * 0.95, hold))


@settings(max_examples=150, deadline=None)
@given(x=values, dts=steps, hold=st.sampled_from([0.0, 0.01]), rate=st.floats(100.0, 1e4))
def test_rate_limits_latch_on_the_rate_of_change(x, dts, hold, rate) -> None:
    xa = np.array(x)
    t = np.cumsum(dts[:xa.size])
    mon = Monitor(PatientProfile((Limit("knee_contact_normal", "N", rate_stop=rate),),
                                 hold_s=hold, hysteresis=0.0),
                  muscles=MUSCLES, coordinates=COORDS)
    levels, reasons = _run(mon, t, xa)
    r = np.full(t.size, np.nan)
    dt = np.diff(t)
    # a step under half the profile's period (1 ms) is bunched delivery: the period is used
    r[1:] = np.abs(np.diff(xa)) / np.where(dt >= 0.5e-3, dt, 1e-3)
    expect = _oracle(t[1:], r[1:], rate, rate, hold) if t.size > 1 else np.zeros(0, bool)
    assert not levels[0]
    assert np.array_equal(levels[1:] == 2, expect)
    assert np.array_equal(reasons[1:] == ALARM_RATE, expect)


@settings(max_examples=100, deadline=None)
@given(x=st.lists(st.one_of(st.floats(0.0, 200.0), st.just(math.nan)), min_size=2, max_size=40))
def test_a_value_that_is_not_a_number_is_a_stop(x) -> None:
    xa = np.array(x)
    t = np.arange(xa.size) * 1e-3
    mon = _knee_monitor(150.0, 190.0, 0.0, 0.0)
    levels, reasons = _run(mon, t, xa)
    nan = np.isnan(xa)
    assert np.all(levels[nan] == 2) and np.all(reasons[nan] & ALARM_NONFINITE)
    assert not np.any(reasons[~nan] & ALARM_NONFINITE)  # hold 0: released on the next tick
    assert np.all((levels[~nan] == 2) == (xa[~nan] > 190.0))


# --------------------------------------------------------------------------- the profile
def test_profile_round_trip_and_units(tmp_path) -> None:
    p = example_profile()
    path = tmp_path / "patient.json"
    save_profile(path, p)
    q = load_profile(path)
    assert q == p and q.sha256() == p.sha256()
    d = json.loads(path.read_text())
    assert d["format"] == "limb-patient-profile" and d["format_version"] == 1
    assert set(d["on_flag"]) == set(FLAGS)
    mon = Monitor(q, muscles=MUSCLES, coordinates=("knee_flexion",))
    assert mon.names[:4] == ("knee_contact_normal", "knee_contact_tangential", "acl", "pcl")
    assert "b_r_activation" in mon.names and "knee_flexion_torque" in mon.names
    assert mon.levels()[0, 1] == 3.0  # BW levels stay in BW; the value is scaled


@pytest.mark.parametrize("change,words", [
    ({"format_version": 2}, "format_version 2 is not supported"),
    ({"format": "x"}, "is not a patient profile"),
    ({"hysteresis": 1.5}, "hysteresis 1.5 must be a fraction in [0, 1)"),
    ({"hold_s": -1}, "hold_s -1.0 must be a time in [0, 10] s"),
    ({"on_overrun": "panic"}, "on_overrun 'panic' must be one of: ignore, warning, stop"),
    ({"on_flag": {"nope": "stop"}}, "on_flag names unknown flag 'nope'"),
    ({"limits": [{"quantity": "knee", "unit": "N", "stop": 1}]}, "quantity 'knee' is unknown"),
    ({"limits": [{"quantity": "acl", "unit": "kg", "stop": 1}]}, "unit 'kg' of acl must be"),
    ({"limits": [{"quantity": "acl", "unit": "N"}]}, "acl has no level"),
    ({"limits": [{"quantity": "acl", "unit": "N", "warning": 5, "stop": 1}]},
     "must not exceed the stop levels"),
    ({"limits": [{"quantity": "acl", "unit": "N", "stop": -1}]}, "must be > 0"),
    ({"limits": [{"quantity": "muscle", "unit": "N", "stop": 1}]}, "needs 'muscle'"),
    ({"limits": [{"quantity": "acl", "unit": "N", "stop": 1, "stpo": 2}]}, "unknown key 'stpo'"),
    ({"body_mass_kg": None}, "a limit in BW needs 'body_mass_kg'"),
])
def test_profile_errors_are_one_line(change, words) -> None:
    d = example_profile().to_dict()
    d.update(change)
    if d.get("body_mass_kg", 1) is None:
        del d["body_mass_kg"]
    with pytest.raises((DataFileError, ArtefactError)) as err:
        profile_from_dict(d, "p.json")
    msg = str(err.value)
    assert words in msg and "\n" not in msg and msg.startswith("p.json")


def test_unknown_names_and_an_unattached_monitor() -> None:
    prof = PatientProfile((Limit("muscle", "N", "zz_r", stop=10.0),))
    with pytest.raises(UnknownNameError, match="unknown muscle 'zz_r'"):
        Monitor(prof, muscles=MUSCLES, coordinates=COORDS)
    mon = Monitor(prof)  # never attached: every tick is a stop, never silent
    assert mon.check_step(_step(), 0.0) == ALARM_UNATTACHED and mon.level == 2


def test_named_muscle_overrides_the_star_limit() -> None:
    prof = PatientProfile((Limit("muscle", "N", "*", stop=100.0),
                           Limit("muscle", "N", "b_r", stop=10.0)))
    mon = Monitor(prof, muscles=MUSCLES, coordinates=COORDS)
    assert mon.names == ("a_r_force", "c_r_force", "b_r_force")
    s = _step()
    s.forces[:] = (50.0, 20.0, 50.0)
    assert mon.check_step(s, 0.0) == ALARM_MUSCLE
    assert np.allclose(mon.state.margins, [50.0, 50.0, -10.0])


# --------------------------------------------------------------------------- the hazards
def _flag_profile(**on_flag: str) -> PatientProfile:
    return PatientProfile((Limit("acl", "N", stop=1e6),), hold_s=0.0, on_flag=on_flag,
                          tick_budget_us=100.0)


@pytest.mark.parametrize("on,level", [(None, 2), ("warning", 1), ("ignore", 0)])
def test_hazard_flagged_sample_default_stop_configurable(on, level) -> None:
    prof = _flag_profile(**({} if on is None else {"out_of_band": on}))
    mon = Monitor(prof, muscles=MUSCLES, coordinates=COORDS)
    s = _step()
    s.flags = FLAG_OUT_OF_BAND
    r = mon.check_step(s, 0.0)
    assert mon.level == level and bool(r & ALARM_FLAGGED) == (level > 0)
    s.flags = 0
    assert mon.check_step(s, 1e-3) == 0 and mon.level == 0


def test_hazard_clock_overrun() -> None:
    mon = Monitor(_flag_profile(), muscles=MUSCLES, coordinates=COORDS)
    s = _step()
    s.time_us = 250.0
    assert mon.check_step(s, 0.0) == ALARM_OVERRUN and mon.level == 1  # default: warning
    s.time_us = 5.0
    assert mon.check_step(s, 1e-3) == 0


def test_hazard_bad_input_through_the_session(limb_model, squat) -> None:
    from dataclasses import replace

    from online.session import Session

    _, _, trial = squat
    # (a budget no tick reaches: on a loaded machine the example's 1 ms was overrun, and this
    # test is about the input's alarms; the overrun has tests of its own)
    mon = Monitor(replace(example_profile(), tick_budget_us=1e6))
    session = Session(limb_model, monitor=mon)
    sample = session.sample()
    sample.q[:] = trial.Q[10]
    session.tick(sample)  # the first tick loads the compiled code
    sample.q[3] = np.nan
    sample.time = 1.0
    out = session.tick(sample)
    assert out.alarm_level == 2 and out.safety is mon.state
    assert out.alarms & ALARM_FLAGGED and out.alarms & ALARM_NONFINITE
    assert describe_alarms(out.alarms) == ["flagged", "nonfinite"]


def test_hazard_solver_cap_reached(limb_model, squat) -> None:
    from online.session import Session

    _, table, trial = squat
    session = Session(limb_model, table, solver="dual", max_iter=1,
                      monitor=Monitor(example_profile()))
    sample = session.sample()
    flagged = 0
    for i in range(0, trial.time.size, 25):
        sample.q[:], sample.force[:], sample.point[:] = trial.Q[i], trial.force[i], \
            trial.point[i]
        sample.time = float(trial.time[i])
        out = session.tick(sample)
        if out.flags & FLAG_CAPPED:
            flagged += 1
            assert out.alarm_level == 2 and out.alarms & ALARM_FLAGGED
    assert flagged > 0


def test_hazard_infeasible_torque(limb_model, squat) -> None:
    from limb.conventions import FLAG_INFEASIBLE
    from online.session import Session

    _, table, trial = squat
    session = Session(limb_model, table, solver="dual", monitor=Monitor(example_profile()))
    sample = session.sample()
    sample.q[:], sample.point[:] = trial.Q[200], trial.point[200]
    # 12 kN on the foot (below MAX_FOOT_FORCE, 15 kN: a plausible input) - no muscle forces
    # can hold it
    sample.force[:] = (0.0, 1.2e4, 0.0)
    out = session.tick(sample)
    assert out.flags & FLAG_INFEASIBLE
    assert out.alarm_level == 2 and out.alarms & ALARM_FLAGGED


@pytest.mark.parametrize("scale", [3.0, 5.0])
def test_hazard_closed_form_overload(limb_model, squat, scale: float) -> None:
    """The closed form's muscles beyond their maximum force (a load the model's muscles
    cannot carry, ux12 finding 12: vas_lat at 1.3-3.7 F_max flagged only `bounds`, counted
    ok) carry `overload`, which counts against ok and stops the example profile; the
    squat's own load does not."""
    from limb.conventions import FLAG_BOUNDS, FLAG_OVERLOAD
    from online.session import Session
    from online.trial import flag_counts

    _, table, trial = squat
    session = Session(limb_model, table, monitor=Monitor(example_profile()))
    sample = session.sample()
    k = int(np.argmax(trial.Q[:, limb_model.coordinate_index("knee_flexion")]))
    sample.q[:], sample.point[:], sample.moment[:] = trial.Q[k], trial.point[k], trial.moment[k]
    sample.force[:] = trial.force[k]
    out = session.tick(sample)
    assert not out.flags & FLAG_OVERLOAD and out.step.activations.max() <= 1.0
    sample.force[:] = scale * trial.force[k]
    out = session.tick(sample)
    assert out.step.activations.max() > 1.0
    assert out.flags & FLAG_OVERLOAD and out.flags & FLAG_BOUNDS
    assert out.alarm_level == 2 and out.alarms & ALARM_FLAGGED
    counts = flag_counts(np.array([out.flags, FLAG_BOUNDS]))
    assert counts["ok"] == 1 and counts["overload"] == 1 and counts["bounds"] == 2
    # the flag alone raises the stop: every other flag ignored, a limit far above the load;
    # then it too
    others = {n: "ignore" for n in FLAGS if n != "overload"}
    for on_flag, stopped in ((others, True), ({**others, "overload": "ignore"}, False)):
        s2 = Session(limb_model, table, monitor=Monitor(PatientProfile(
            (Limit("knee_contact_normal", "N", warning=9e4, stop=1e5),), on_flag=on_flag)))
        smp = s2.sample()
        smp.q[:], smp.point[:], smp.moment[:] = trial.Q[k], trial.point[k], trial.moment[k]
        smp.force[:] = scale * trial.force[k]
        o2 = s2.tick(smp)
        assert o2.flags == out.flags
        assert bool(o2.alarms & ALARM_FLAGGED) == stopped
        assert o2.alarm_level == (2 if stopped else 0)


def test_session_monitor_equals_the_record_and_monitors_still_work(limb_model, squat) -> None:
    from online.monitor import monitor_record
    from online.session import Session

    _, table, trial = squat
    prof = PatientProfile((Limit("knee_contact_normal", "N", warning=900.0, stop=1200.0),
                           Limit("torque", "N m", "knee_flexion", stop=40.0),
                           Limit("muscle", "F/F_max", "*", warning=0.3)),
                          hold_s=0.1, on_flag={"out_of_band": "ignore", "bounds": "ignore"})
    mon = Monitor(prof)
    session = Session(limb_model, table, monitor=mon)
    assert session.monitors == (mon,)
    sample = session.sample()
    rows = []
    for i in range(trial.time.size):
        sample.q[:], sample.force[:], sample.point[:] = trial.Q[i], trial.force[i], \
            trial.point[i]
        sample.time = float(trial.time[i])
        out = session.tick(sample)
        rows.append((out.alarm_level, out.alarms, out.step.copy()))
    levels = np.array([r[0] for r in rows])
    assert {0, 1, 2} <= set(levels.tolist())
    both = np.bitwise_or.reduce([r[1] for r in rows])
    assert both & ALARM_KNEE_CONTACT and both & ALARM_TORQUE and both & ALARM_MUSCLE
    st_ = [r[2] for r in rows]
    rec = monitor_record(mon, trial.time, np.array([s.forces for s in st_]),
                         np.array([s.activations for s in st_]), np.array([s.knee for s in st_]),
                         np.array([s.tau for s in st_]), np.array([s.flags for s in st_]))
    assert np.array_equal(rec.level, levels)
    assert np.array_equal(rec.reasons, [r[1] for r in rows])


def test_alarm_bits_are_distinct_and_separate_from_flags() -> None:
    bits = list(ALARMS.values())
    assert len(set(bits)) == len(bits) and all(b & (b - 1) == 0 for b in bits)


# --------------------------------------------------------------------------- limb monitor
def test_limb_monitor_on_a_recorded_trial(tmp_path, capsys) -> None:
    from importlib import resources

    from limb.cli import main
    from limb.io.storage import read_table

    base = resources.files("limb") / "data" / "squat"
    forces = tmp_path / "k.sto"
    assert main(["estimate", "--kinematics", str(base / "squat_6kg_ik.mot"),
                 "--external-loads", str(base / "squat_6kg_loads.mot"), "--solver", "dual",
                 "-o", str(forces)]) == 0
    prof = tmp_path / "p.json"
    assert main(["monitor", "--example-profile", str(prof)]) == 0
    out = tmp_path / "alarms.csv"
    assert main(["monitor", "--profile", str(prof), "--forces", str(forces), "-o",
                 str(out)]) == 0
    text = capsys.readouterr().out
    assert "first stop at t =" in text and (tmp_path / "alarms.png").stat().st_size > 10_000
    a = read_table(out)
    assert a.has("alarm_level") and a.has("margin_knee_contact_normal_BW")
    assert a.has("rate_margin_knee_contact_normal_BW_per_s") and a.has("margin_pcl_N")
    lv = a.column("alarm_level")
    assert set(np.unique(lv)) <= {0.0, 1.0, 2.0} and (lv == 2).any() and (lv == 0).any()
    k = read_table(forces)
    bw = 70.0 * 9.80665
    m = 3.0 - np.abs(k.column("knee_contact_normal_N")) / bw
    assert np.allclose(a.column("margin_knee_contact_normal_BW"), m, equal_nan=True)


def test_limb_monitor_refuses_another_models_forces_and_says_its_mass(tmp_path,
                                                                      capsys) -> None:
    """Forces estimated on another model folder (a soleus of twice the strength) were read
    against the shipped limb's F_max, unsaid (F/F_max x2): refused without ``--model`` of
    that folder, run with it; the body weight of the profile's BW limits is said, and a
    warning when the forces' own BW column used another mass; a hold time of 50 s
    (milliseconds typed as seconds) is refused."""
    import shutil
    from importlib import resources

    from limb.cli import main
    from limb.model import default_model_dir

    base = resources.files("limb") / "data" / "squat"
    folder = tmp_path / "subject"
    shutil.copytree(default_model_dir(), folder)
    forces = tmp_path / "k.sto"
    assert main(["estimate", "--model", str(folder), "--kinematics",
                 str(base / "squat_6kg_ik.mot"), "--external-loads",
                 str(base / "squat_6kg_loads.mot"), "--mass", "80", "-o", str(forces)]) == 0
    prof = tmp_path / "p.json"
    save_profile(prof, example_profile())
    capsys.readouterr()
    args = ["monitor", "--profile", str(prof), "--forces", str(forces), "-o",
            str(tmp_path / "a.csv"), "--no-plot"]
    assert main(args) == 2
    assert capsys.readouterr().err == (
        f"limb: error: {forces} was estimated on the model {folder} (its header), the monitor "
        f"reads F_max from the default limb: give --model {folder} (F/F_max of another "
        "model's muscles is off by their strengths' ratio)\n")
    assert main([*args, "--model", str(folder)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1:3] == [
        "  note: BW limits use the profile's body_mass_kg, 70 kg",
        "  warning: the forces' knee_contact_normal_BW used 80 kg (limb estimate --mass), "
        "the profile 70 kg: one of them is not the patient's"]
    d = json.loads(prof.read_text())
    typo = {**d, "limits": [*d["limits"], {"quantity": "torque", "coordinate": "knee_angle_r",
                                           "unit": "N m", "stop": 200}]}
    prof.write_text(json.dumps(typo))
    assert main([*args, "--model", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"limb: error: {prof}: limits[{len(d['limits'])}]: unknown coordinate "
                          "'knee_angle_r'; valid coordinates are: hip_flexion,")
    assert err.endswith("('knee_angle_r' is OpenSim's name: limb's is 'knee_flexion', of the "
                        "opposite sign)\n")
    d["hold_s"] = 50
    prof.write_text(json.dumps(d))
    assert main([*args, "--model", str(folder)]) == 2
    assert capsys.readouterr().err == (
        f"limb: error: {prof}: hold_s 50.0 must be a time in [0, 10] s (e.g. 0.05; a time in "
        "milliseconds? give seconds)\n")


def test_limb_monitor_errors(tmp_path, capsys) -> None:
    from limb.cli import main

    prof = tmp_path / "p.json"
    save_profile(prof, example_profile())
    bad = tmp_path / "bad.csv"
    bad.write_text("time,acl_force_N\n0,1\n0.01,2\n")
    assert main(["monitor", "--profile", str(prof), "--forces", str(bad), "-o",
                 str(tmp_path / "a.csv")]) == 2
    err = capsys.readouterr().err
    assert "no column 'knee_contact_normal_N'" in err and err.count("\n") == 1
    assert main(["monitor", "--forces", str(bad)]) == 2
    assert "needs --profile, -o" in capsys.readouterr().err


def test_the_hazard_table_names_tests_that_exist() -> None:
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    text = (root / "docs" / "safety.md").read_text()
    rows = [ln for ln in text.splitlines() if ln.startswith("| ") and "::" in ln]
    assert len(rows) >= 8
    for row in rows:
        file = "tests/test_monitor.py"
        for m in re.finditer(r"`(tests/[\w/]+\.py)?::(test_\w+)`", row):
            file = m.group(1) or file
            assert f"def {m.group(2)}(" in (root / file).read_text(), (file, m.group(2))


def test_stamps_bunched_after_a_stall_do_not_raise_a_rate_alarm() -> None:
    """ux11: an LSL replay stalled 5.7 ms, then delivered its samples 3.8 us apart; the live
    monitor divided the load's change by those microseconds (470 BW/s against ~14) and stopped
    372 of 5000 samples. A step under half the period now counts as the period."""
    t = np.arange(60) * 1e-3
    t[31:34] = t[30] + np.array([5e-5, 1e-4, 1.5e-4])  # the burst
    x = 100.0 + 50.0 * t / t[-1]  # 50 N over the trial: ~840 N/s at most
    mon = Monitor(PatientProfile((Limit("knee_contact_normal", "N", rate_stop=2000.0),),
                                 hold_s=0.0, hysteresis=0.0), muscles=MUSCLES, coordinates=COORDS)
    levels, reasons = _run(mon, t, x)
    assert not levels.any() and not reasons.any()
    fast = x.copy()
    fast[40] += 10.0  # a real jump: 10 N in 1 ms, 10 kN/s
    levels, reasons = _run(Monitor(mon.profile, muscles=MUSCLES, coordinates=COORDS), t, fast)
    assert levels[40] == 2 and reasons[40] == ALARM_RATE


# ---------------------------------------------------------------- ux12 (session 13)
def test_a_profile_refuses_misspelt_keys_and_levels_in_the_wrong_unit() -> None:
    """ux12 7, 8, 5, 14: a misspelt top-level key (tick_budget_ms turned the overrun check
    off), a BW level meant in N, an F/F_max meant in percent, a period in milliseconds and a
    version written as a string were taken; each is one line naming the fix now."""
    d = example_profile().to_dict()
    with pytest.raises(DataFileError, match=r"^profile: unknown key 'tick_budget_ms' \(did you "
                       r"mean 'tick_budget_us'\?\); valid keys are: body_mass_kg, format, "):
        profile_from_dict(dict(d, tick_budget_ms=100))
    knee = dict(d["limits"][0], warning=2000.0, stop=2100.0)
    with pytest.raises(DataFileError, match=r"^profile: limits\[0\]: knee_contact_normal level "
                       r"2100 BW is above the 20 BW a BW limit takes \(a level in N\? give "
                       r"\"unit\": \"N\"\)$"):
        profile_from_dict(dict(d, limits=[knee]))
    mus = {"quantity": "muscle", "muscle": "*", "unit": "F/F_max", "warning": 80, "stop": 100}
    with pytest.raises(DataFileError, match=r"level 100 F/F_max is above the 5 F/F_max a "
                       r"F/F_max limit takes \(a percentage\? give the fraction, e.g. 0.8\)$"):
        profile_from_dict(dict(d, limits=[mus]))
    with pytest.raises(DataFileError, match=r"^profile: sample_period_s 1000.0 must be in "
                       r"\(0, 1\] s \(e.g. 0.001 for 1 kHz; a period in milliseconds\? give "
                       r"seconds\)$"):
        profile_from_dict(dict(d, sample_period_s=1000))
    with pytest.raises(DataFileError, match=r"^profile: format_version '1' is a string; write "
                       r"the number: \"format_version\": 1$"):
        profile_from_dict(dict(d, format_version="1"))
    assert profile_from_dict(dict(d, note="patient P01, week 3")).limits  # notes are fine


def test_alarm_level_is_the_highest_of_every_safety_monitor() -> None:
    """review: with monitors=[ok, stop] alarm_level read the first monitor's level alone."""
    from limb.model import LimbModel
    from online.session import Session

    d = example_profile().to_dict()
    calm = Monitor(profile_from_dict(d))
    knee = {"quantity": "knee_contact_normal", "unit": "N", "stop": 20.0}
    strict = Monitor(profile_from_dict(dict(d, limits=[knee])))
    s = Session(LimbModel(), monitors=[calm, strict])
    smp = s.sample()
    smp.q[:] = np.radians([30, 0, 0, 60, 10, 0])
    smp.force[:] = [0.0, 200.0, 0.0]
    smp.point[:] = [0.05, -0.85, 0.0]
    r = s.tick(smp)
    assert calm.level < 2 and strict.level == 2 and r.alarm_level == 2  # the highest


@pytest.mark.parametrize("how", ["monitor", "monitors"])
def test_a_session_reports_overruns_and_the_alarm_level_on_its_compiled_tick(how: str) -> None:
    """ux12 6, 11: on the session's one-call tick the monitor read a tick time of 0 (no
    overrun was ever raised), and a monitor given in monitors=[...] left alarm_level 0 during
    a stop."""
    from limb.model import LimbModel
    from online.session import Session

    d = example_profile().to_dict()
    d.update(tick_budget_us=1.0, on_overrun="stop")
    mon = Monitor(profile_from_dict(d))
    s = (Session(LimbModel(), monitor=mon) if how == "monitor"
         else Session(LimbModel(), monitors=[mon]))
    smp = s.sample()
    smp.q[:] = np.radians([30, 0, 0, 60, 10, 0])
    smp.force[:] = [0.0, 200.0, 0.0]
    smp.point[:] = [0.05, -0.85, 0.0]
    for i in range(5):
        smp.time = i * 0.001
        r = s.tick(smp)
        assert r.step.time_us > 1.0 and r.alarms & ALARM_OVERRUN
        assert r.alarm_level == 2 == mon.level


def test_time_stamps_in_milliseconds_raise_the_clock_alarm() -> None:
    """ux12 5: Sample.time in ms (a 40 Hz squat's stamps 25 apart against a period of 0.025 s)
    turned every rate limit off (89 rate alarms in s, 0 in ms). Now three ticks in a row over
    100 periods apart raise a stop (clock); one gap (a stall) does not."""
    from limb.conventions import ALARM_CLOCK
    from limb.model import LimbModel
    from online.session import Session

    d = example_profile().to_dict()
    d["sample_period_s"] = 0.025
    for scale, expect in ((1.0, False), (1000.0, True)):
        mon = Monitor(profile_from_dict(d))
        s = Session(LimbModel(), monitor=mon)
        smp = s.sample()
        smp.q[:] = np.radians([30, 0, 0, 60, 10, 0])
        clock = []
        for i in range(6):
            smp.time = i * 0.025 * scale + (5.0 if i == 4 and not expect else 0.0)
            r = s.tick(smp)
            clock.append(bool(r.alarms & ALARM_CLOCK))
        if expect:
            assert clock == [False, False, True, True, True, True] and r.alarm_level == 2
        else:
            assert not any(clock)  # a 5 s gap at tick 4: one gap, no alarm
