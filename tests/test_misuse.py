"""Inputs a new user gets wrong that used to give a quiet result (session 11's walkthroughs):
each is now refused in one typed line or flagged per sample."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import FIXTURES
from test_emg import walk  # noqa: F401  (the walk36 EMG fixture, shared)

from limb.conventions import FLAG_EMG, FLAG_IMPLAUSIBLE, FLAG_OUT_OF_RANGE, MAX_RANGE_EXCESS
from limb.errors import DataFileError, InputError
from limb.io.coordinates import check_angle_units
from limb.io.loads import FootLoads, load_external_loads, select_foot_loads
from limb.io.storage import Storage, read_storage
from limb.model import LimbModel
from limb.trial import has_pelvis, prepare_trial, resample_loads
from online.estimator import ForceEstimator
from online.session import EMG_GAP_SAMPLES, Sample, Session

S01 = FIXTURES / "subject01"
W36 = FIXTURES.parents[1] / "limb" / "data" / "ceinmsrt_subj06" / "walk36"
Q0 = np.radians([48.0, 0.0, 0.0, 60.0, 18.0, 0.0])
F0, P0 = np.array([20.0, 300.0, 0.0]), np.array([0.08, -0.84, 0.10])


def test_velocities_without_accelerations_are_refused(limb_model) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    est = ForceEstimator(limb_model)
    with pytest.raises(InputError, match=r"^v was given without a: the full dynamic model "
                       r"needs both"):
        est.step(Q0, F0, P0, np.zeros(3), np.ones(6), None)
    with pytest.raises(InputError, match=r"^a was given without v"):
        est.step(Q0, F0, P0, np.zeros(3), None, np.ones(6))
    with pytest.raises(InputError, match=r"^V was given without A"):
        est.run(Q0[None], F0[None], P0[None], np.zeros((1, 3)), np.ones((1, 6)), None)
    with pytest.raises(InputError, match=r"^v was given without a"):
        Session(limb_model, None).tick(Sample(Q0.copy(), F0.copy(), P0.copy(), v=np.ones(6)))


def test_emg_without_an_emg_model_is_refused(limb_model) -> None:  # type: ignore[no-untyped-def]
    est = ForceEstimator(limb_model)
    # the fix names a loader that exists (ux18 9: it named EmgModel.load, which does not)
    import limb.emgmodel

    with pytest.raises(InputError) as e:
        est.step(Q0, F0, P0, emg=np.ones(9))
    assert "limb.emgmodel.load_emg_model('emg_model.json')" in str(e.value)
    assert callable(limb.emgmodel.load_emg_model)
    with pytest.raises(InputError) as e:
        Session(limb_model, None).tick(Sample(Q0.copy(), F0.copy(), P0.copy(), emg=np.ones(9)))
    assert "limb.emgmodel.load_emg_model('emg_model.json')" in str(e.value)
    with pytest.raises(InputError, match=r"^emg was given to an estimator without an EMG "
                       r"model: it would change nothing"):
        est.step(Q0, F0, P0, emg=np.ones(9))
    with pytest.raises(InputError, match=r"^targets was given to an estimator without"):
        est.run(Q0[None], F0[None], P0[None], targets=np.ones((1, 12)))
    with pytest.raises(InputError, match=r"^Sample.emg was given to a session without an "
                       r"EMG model, Hill model or envelope"):
        Session(limb_model, None).tick(Sample(Q0.copy(), F0.copy(), P0.copy(),
                                              emg=np.ones(9)))


def test_emg_on_the_own_sample_of_a_session_without_emg_is_refused(limb_model) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    own = Session(limb_model, None).sample()
    with pytest.raises(InputError, match=r"^Sample.emg was given to the own sample of a "
                       r"session without an EMG model"):
        own.emg = np.ones(9)
    own.emg = None  # (nothing given: fine)


def test_sample_time_must_be_a_number_and_fields_are_spelt_right() -> None:
    s = Sample(Q0.copy())
    s.time = np.float64(0.25)
    assert type(s.time) is float and s.time == 0.25
    for bad in (None, "0.5", True):
        with pytest.raises(InputError, match=r"^Sample.time must be a number \[s\], got "):
            s.time = bad  # type: ignore[assignment]
    with pytest.raises(InputError, match=r"^Sample has no field 'tim': its fields are a, emg, "):
        s.tim = 0.5  # type: ignore[attr-defined]
    with pytest.raises(InputError, match=r"^Sample.time must be a number"):
        Sample(Q0.copy(), time=None)  # type: ignore[arg-type]


def test_own_sample_refuses_text(limb_model) -> None:  # type: ignore[no-untyped-def]
    own = Session(limb_model, None).sample()
    with pytest.raises(InputError, match=r"^Sample.q must be numbers of shape \(6,\), got "
                       r"'abc'"):
        own.q = "abc"  # type: ignore[assignment]


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
def test_a_coordinate_far_outside_its_range_is_implausible(limb_model, solver) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    s = Session(limb_model, None, solver=solver)
    hi = limb_model.ranges[3, 1]
    q = Q0.copy()
    q[3] = hi + 0.9 * MAX_RANGE_EXCESS  # beyond the range: computed, flagged out of range
    r = s.tick(Sample(q.copy()))  # (no foot load: the foot moved away from P0)
    assert r.flags & FLAG_OUT_OF_RANGE and not r.flags & FLAG_IMPLAUSIBLE
    for bad in (60.0, Q0[3] + 2 * math.pi):  # degrees as radians; a wrapped angle
        q[3] = bad
        r = s.tick(Sample(q.copy(), F0.copy(), P0.copy()))
        assert r.flags & FLAG_IMPLAUSIBLE and np.all(np.isnan(r.step.forces))
    est = ForceEstimator(limb_model, solver=solver)
    Q = np.tile(Q0, (3, 1))
    Q[1, 0] = 40.0  # hip flexion in degrees
    out = est.run(Q, np.tile(F0, (3, 1)), np.tile(P0, (3, 1)))
    assert list(out.flags & FLAG_IMPLAUSIBLE) == [0, FLAG_IMPLAUSIBLE, 0]
    assert np.isnan(out.forces[1]).all() and np.isfinite(out.forces[[0, 2]]).all()


def test_an_own_emg_sample_never_filled_is_missing_not_zero(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501, F811
    leg, prep, model, E, *_ = walk
    s = Session(leg, None, solver="dual", emg_model=model, rate_hz=100.0)
    own = s.sample("tau_full")
    for i in range(3):
        own.q[:], own.tau_full[:] = prep.Q[i], prep.tau_full[i]
        own.time = float(prep.time[i])
        r = s.tick(own)
        assert r.flags & FLAG_EMG, i  # not zero envelopes taken as measured
    # filled from tick 3 on: the missing samples' stand-ins still reach the activations for
    # the flag span (the delay and the activation dynamics' settling), then the flag clears
    span = model.activation.flag_span(100.0)
    got = []
    for i in range(3, 3 + span + 3):
        own.emg[:] = E[i]
        own.q[:], own.tau_full[:] = prep.Q[i], prep.tau_full[i]
        own.time = float(prep.time[i])
        got.append(bool(s.tick(own).flags & FLAG_EMG))
    assert got == [True] * span + [False] * 3  # (ticks 3 .. 2 + span: the last stand-in's)


def test_emg_time_gaps_repeats_and_nan_are_flagged_at_once(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501, F811
    leg, prep, model, E, *_ = walk
    s = Session(leg, None, solver="dual", emg_model=model, rate_hz=100.0)
    own = s.sample("tau_full")

    def tick(i: int, t: float) -> int:
        own.q[:], own.tau_full[:], own.emg[:] = prep.Q[i], prep.tau_full[i], E[i]
        own.time = t
        return s.tick(own).flags & FLAG_EMG

    assert [tick(i, 0.01 * i) for i in range(5)] == [0] * 5
    assert tick(5, 0.04 + 0.01 * (EMG_GAP_SAMPLES + 1))  # a gap: samples lost
    t = 0.04 + 0.01 * (EMG_GAP_SAMPLES + 1)
    assert not tick(6, t + 0.01)
    assert tick(7, t + 0.01)  # the same time again
    assert tick(8, t - 0.5)  # back in time
    assert tick(9, math.nan)
    # a session whose samples carry no time (all 0) is not checked
    s2 = Session(leg, None, solver="dual", emg_model=model, rate_hz=100.0)
    own = s2.sample("tau_full")
    own.emg[:] = E[0]
    own.q[:], own.tau_full[:] = prep.Q[0], prep.tau_full[0]
    assert not any(s2.tick(own).flags & FLAG_EMG for _ in range(4))


def _st(name: str, time: np.ndarray, labels: list[str], data: np.ndarray,
        in_degrees: bool) -> Storage:
    return Storage(name, tuple(labels), time, data, in_degrees, {})


def _storage_like(st: Storage, **cols: np.ndarray) -> Storage:
    data = {c: st.column(c) for c in st.labels}
    data.update(cols)
    return _st("edited", st.time.copy(), list(data), np.column_stack(list(data.values())),
               st.in_degrees)


def test_partial_pelvis_columns_are_refused() -> None:
    st = read_storage(S01 / "subject01_walk1_ik.mot")
    keep = [c for c in st.labels if c not in ("pelvis_tx", "pelvis_ty", "pelvis_tz")]
    part = _st("part.mot", st.time, keep, np.column_stack([st.column(c) for c in keep]), True)
    with pytest.raises(DataFileError, match=r"^part.mot: has the pelvis columns pelvis_tilt, "
                       r"pelvis_list, pelvis_rotation but not pelvis_tx, pelvis_ty, pelvis_tz"):
        has_pelvis(part)
    assert has_pelvis(st)


def _s01_loads() -> FootLoads:
    spec, st = load_external_loads(S01 / "subject01_walk1_grf.xml")
    from limb.io.loads import external_loads_on
    return external_loads_on(st, spec, "calcn_r")


def test_loads_time_in_frames_or_ms_is_refused() -> None:
    loads = _s01_loads()
    t = np.arange(0.5, 2.0, 0.01)  # the kinematics at 100 Hz
    frames = FootLoads(np.round(loads.time * 600.0), loads.force, loads.point, loads.moment,
                       loads.body, loads.columns, "frames")
    with pytest.raises(InputError, match=r"^the external loads are sampled every 1 s, the "
                       r"kinematics every 0.01 s: the loads' time looks like frame numbers"):
        resample_loads(frames, t)
    with pytest.raises(InputError, match=r"do not overlap; the kinematics' span is 596 "
                       r"times the other's: a time column in ms or in frame numbers"):
        resample_loads(loads, t * 1000.0 + 500.0)
    assert np.isfinite(resample_loads(loads, t).force).all()


def test_ground_loads_zero_all_trial_or_with_horizontal_torques_are_warned() -> None:
    kin = read_storage(S01 / "subject01_walk1_ik.mot")
    leg = LimbModel()
    loads = _s01_loads()
    base = prepare_trial(kin, loads, leg)
    assert not [n for n in base.notes if n.startswith("warning")]
    zero = FootLoads(loads.time, np.zeros_like(loads.force), loads.point, loads.moment,
                     loads.body, loads.columns, "zero")
    notes = prepare_trial(kin, zero, leg).notes
    assert any(n.startswith("warning: the load on calcn_r is zero in every sample") for n in notes)
    c = np.array([0.5, 0.0, 0.2])  # the torque about a plate's centre under the CoP's name
    M = np.cross(loads.point - c, loads.force) + loads.moment
    about = FootLoads(loads.time, loads.force, loads.point, M, loads.body, loads.columns, "c")
    notes = prepare_trial(kin, about, leg).notes
    assert any(n.startswith("warning: the foot torque has a horizontal component above 20 N m")
               for n in notes)


def test_a_nan_point_under_zero_force_is_no_load() -> None:
    st = read_storage(S01 / "subject01_walk1_grf.mot")
    F = np.column_stack([st.column(f"ground_force_v{a}") for a in "xyz"])
    swing = (F == 0.0).all(axis=1)
    assert swing.sum() > 100
    nan = np.where(swing, np.nan, 0.0)
    ed = _storage_like(st, **{f"ground_force_p{a}": st.column(f"ground_force_p{a}") + nan
                              for a in "xyz"})
    from limb.io.loads import loads_from_columns
    got = loads_from_columns(ed)
    assert np.isfinite(got.point).all() and f"{int(swing.sum())} rows with zero force and a " \
        "NaN point or torque read as no load" in got.description
    ref = loads_from_columns(st)
    assert np.array_equal(got.point[~swing], ref.point[~swing])


def test_held_pose_in_a_degree_file_is_warned_and_csv_fix_named(tmp_path) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    st = read_storage(FIXTURES.parents[1] / "limb" / "data" / "squat" / "squat_6kg_ik.mot")
    held = _st("hold.mot", st.time, list(st.labels),
               np.column_stack([np.full(st.n_rows, np.radians(st.column(c)[200]))
                                for c in st.labels]), True)
    note = check_angle_units(held)
    assert note is not None and note.startswith("warning: hold.mot: the angles' unit was not "
                                                "checked: inDegrees=yes")
    assert check_angle_units(st) is None
    moving = _st("k.csv", st.time, list(st.labels),
                 np.column_stack([np.radians(st.column(c)) for c in st.labels]), True)
    with pytest.raises(DataFileError, match=r"set inDegrees=no in a '# inDegrees=...' line "
                       r"above the CSV's column names"):
        check_angle_units(moving)


def _edited_osim(tmp_path, edit) -> str:  # type: ignore[no-untyped-def]
    import xml.etree.ElementTree as ET

    t = ET.parse(S01 / "subject01_simbody.osim")
    edit(t.getroot())
    out = tmp_path / "edited.osim"
    t.write(out)
    return str(out)


def _axis(r, joint: str, name: str):  # type: ignore[no-untyped-def]
    return r.find(f".//CustomJoint[@name='{joint}']/SpatialTransform/TransformAxis[@name='{name}']")


def _hip_order(r) -> None:  # type: ignore[no-untyped-def]
    a, b = _axis(r, "hip_r", "rotation1"), _axis(r, "hip_r", "rotation2")
    a.find("coordinates").text, b.find("coordinates").text = "hip_adduction_r", "hip_flexion_r"


def _ankle_slope(r) -> None:  # type: ignore[no-untyped-def]
    _axis(r, "ankle_r", "rotation1").find("LinearFunction/coefficients").text = "0.8 0"


def _screw_home(r) -> None:  # type: ignore[no-untyped-def]
    import xml.etree.ElementTree as ET

    a = _axis(r, "knee_r", "rotation2")
    a.find("coordinates").text = "knee_angle_r"
    for c in list(a):
        if c.get("name") == "function":
            a.remove(c)
    f = ET.SubElement(a, "LinearFunction", name="function")
    ET.SubElement(f, "coefficients").text = "0.1 0"


def _torso_point(r) -> None:  # type: ignore[no-untyped-def]
    r.find(".//Thelen2003Muscle[@name='vas_lat_r']//PathPoint/socket_parent_frame").text = \
        "/bodyset/torso"


def _disabled(r) -> None:  # type: ignore[no-untyped-def]
    r.find(".//Thelen2003Muscle[@name='soleus_r']/appliesForce").text = "false"


def _coupler(r) -> None:  # type: ignore[no-untyped-def]
    import xml.etree.ElementTree as ET

    objs = r.find(".//ConstraintSet/objects")
    c = ET.SubElement(objs, "CoordinateCouplerConstraint", name="sub_ankle")
    ET.SubElement(c, "isEnforced").text = "true"
    ET.SubElement(c, "independent_coordinate_names").text = "ankle_angle_r"
    ET.SubElement(c, "dependent_coordinate_name").text = "subtalar_angle_r"


def _renamed(r) -> None:  # type: ignore[no-untyped-def]
    for el in r.iter():  # every reference too (the conditional points' sockets)
        if el.get("name") == "knee_angle_r":
            el.set("name", "knee_flex_r")
        if el.text and "knee_angle_r" in el.text:
            el.text = el.text.replace("knee_angle_r", "knee_flex_r")


@pytest.mark.parametrize("edit, message", [
    (_hip_order, r"joint hip_r's rotation1 turns with hip_adduction_r; limb takes its "
                 r"rotations in gait2392's order \(hip_flexion_r, hip_adduction_r, "
                 r"hip_rotation_r\): reorder"),
    (_ankle_slope, r"joint ankle_r's rotation1 is not the identity of ankle_angle_r "
                   r"\(Linear: 1.257 at 1.571\)"),
    (_screw_home, r"joint knee_r's rotation2 is not zero \(up to 0.2094\): a knee rotation "
                  r"about another axis \(screw home, valgus\)"),
    (_torso_point, r"1 right-leg muscle has path points off the limb's bodies .*: vas_lat_r "
                   r"\(on torso\); limb would drop them"),
    (_disabled, r"muscle soleus_r has appliesForce false \(OpenSim leaves them out\)"),
    (_coupler, r"a CoordinateCouplerConstraint makes subtalar_angle_r a function of "
               r"ankle_angle_r; limb's coordinates are independent"),
    (_renamed, r"no coordinate knee_angle_r: limb takes gait2392's leg coordinates"),
])
def test_build_model_refuses_what_it_would_read_wrongly(tmp_path, edit, message) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    from limb.errors import ModelFileError
    from offline_tables.model_build import build_model

    with pytest.raises(ModelFileError, match=message):
        build_model(_edited_osim(tmp_path, edit), tmp_path / "out")
    assert not (tmp_path / "out").exists()  # (refused before anything is written)


def test_build_model_states_a_locked_coordinate(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from limb.muscleset import from_osim
    from limb.osim import load_osim
    from offline_tables.model_build import check_osim_representable

    def lock(r) -> None:  # type: ignore[no-untyped-def]
        c = r.find(".//Coordinate[@name='subtalar_angle_r']")
        c.find("locked").text = "true"
        c.find("default_value").text = "0.1"

    osim = load_osim(_edited_osim(tmp_path, lock))
    notes = check_osim_representable(osim, from_osim(osim))
    assert notes == ["coordinate subtalar_angle_r is locked in the .osim (at 5.73 deg): limb "
                     "leaves it free; pass --lock subtalar_inversion=5.73 to limb estimate to "
                     "lock it too (OpenSim's static optimisation leaves locked coordinates out)"]
    plain = load_osim(S01 / "subject01_simbody.osim")
    assert check_osim_representable(plain, from_osim(plain)) == []


def test_a_glitch_in_dynamic_kinematics_flags_the_rows_its_derivatives_reach() -> None:
    sq = FIXTURES.parents[1] / "limb" / "data" / "squat"
    kin = read_storage(sq / "squat_6kg_ik.mot")
    loads = select_foot_loads(sq / "squat_6kg_loads.mot", None, "calcn_r")[0]
    leg = LimbModel()
    clean = prepare_trial(kin, loads, leg, dynamic=True)
    assert clean.flags is None or not np.any(clean.flags & FLAG_IMPLAUSIBLE)
    col = kin.labels.index("knee_angle_r")
    data = kin.data.copy()
    data[500, col] -= 90.0  # one frame of another pose (degrees)
    spiked = Storage(kin.name, kin.labels, kin.time, data, kin.in_degrees, dict(kin.header))
    prep = prepare_trial(spiked, loads, leg, dynamic=True)
    flagged = np.flatnonzero(prep.flags & FLAG_IMPLAUSIBLE)
    h = float(np.median(np.diff(kin.time)))
    span = int(math.ceil(1.0 / (6.0 * h)))
    # the steps into and out of frame 500, and one cutoff period (span frames) either side
    assert list(flagged) == list(range(500 - span, 500 + span + 1))
    assert np.isnan(prep.force[flagged]).all() and np.isfinite(prep.force[:flagged[0]]).all()
    assert any("within" in n and "of a step of the kinematics faster than 50 rad/s" in n
               for n in prep.notes)


def test_precomputed_generalized_forces_beyond_a_foot_load_are_implausible(limb_model) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    kin = read_storage(S01 / "subject01_walk1_ik.mot")
    prep = prepare_trial(kin, _s01_loads(), limb_model)
    i = int(np.nanargmax(np.abs(prep.tau_full).max(axis=1)))
    tf = prep.tau_full[i]
    s = Session(limb_model, None, solver="dual")
    ok = s.tick(Sample(prep.Q[i].copy(), tau_full=tf.copy()))
    assert not ok.flags & FLAG_IMPLAUSIBLE and np.isfinite(ok.step.forces).all()
    bad = s.tick(Sample(prep.Q[i].copy(), tau_full=tf * 1000.0))  # N mm read as N m
    assert bad.flags & FLAG_IMPLAUSIBLE and np.isnan(bad.step.forces).all()
    est = ForceEstimator(limb_model, solver="dual")
    out = est.run(prep.Q[[i, i]], tau_full=np.vstack([tf, tf * 1000.0]))
    assert list(out.flags & FLAG_IMPLAUSIBLE) == [0, FLAG_IMPLAUSIBLE]
    assert est.step(prep.Q[i], tau_full=tf * 1000.0).flags & FLAG_IMPLAUSIBLE


def test_build_model_states_an_ellipsoid_taken_as_a_sphere() -> None:
    import dataclasses

    from limb.muscleset import from_osim
    from limb.osim import PathWrap, WrapObject, load_osim
    from offline_tables.model_build import check_osim_representable

    osim = load_osim(S01 / "subject01_simbody.osim")
    e = WrapObject("Fem_ell", "ellipsoid", "femur_r", (0.0, -0.4, 0.0), (0.0, 0.0, 0.0), 0.0,
                   0.0, (0.03, 0.04, 0.05), "all", True)
    bodies = dict(osim.bodies)
    bodies["femur_r"] = dataclasses.replace(bodies["femur_r"], wrap_objects=(e,))
    muscles = dict(osim.muscles)
    muscles["vas_lat_r"] = dataclasses.replace(
        muscles["vas_lat_r"], wraps=(PathWrap("Fem_ell", "hybrid", (-1, -1)),))
    osim = dataclasses.replace(osim, bodies=bodies, muscles=muscles)
    notes = check_osim_representable(osim, from_osim(osim))
    assert notes == ["wrap ellipsoid 'Fem_ell' on femur_r (radii 0.03, 0.04, 0.05 m) is taken "
                     "as a sphere of their mean radius 0.04 m, for vas_lat_r"]


def test_loads_out_of_sync_with_the_kinematics_are_warned() -> None:
    kin = read_storage(S01 / "subject01_walk1_ik.mot")
    leg = LimbModel()
    loads = _s01_loads()
    assert not any("out of sync" in n for n in prepare_trial(kin, loads, leg).notes)
    late = FootLoads(loads.time + 0.1, loads.force, loads.point, loads.moment, loads.body,
                     loads.columns, "late")  # the analog 0.1 s behind the video
    notes = [n for n in prepare_trial(kin, late, leg).notes if "out of sync" in n]
    assert len(notes) == 1 and notes[0].startswith("warning: under load the centre of "
                                                   "pressure lies 0.")
    assert "with the loads 0.1" in notes[0] and "s earlier it lies 0.02" in notes[0]
