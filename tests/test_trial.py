from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import FIXTURES

from limb.conventions import COORDINATES
from limb.errors import DataFileError, InputError
from limb.io.loads import FootLoads
from limb.io.storage import Storage
from limb.model import FLOATING_COORDINATES
from limb.trial import (
    has_pelvis,
    resample,
    resample_loads,
    smooth_derivatives,
    trial_coordinates,
)


def test_derivatives_of_a_slow_sine_match_the_analytic_ones():
    t = np.arange(0, 4.0, 0.01)
    w = 2 * math.pi * 0.5
    Q = np.column_stack([np.sin(w * t), 0.3 * np.cos(w * t)])
    d = smooth_derivatives(t, Q, 6.0)
    inner = slice(50, -50)  # away from the filter's edge transients
    assert np.abs(d.v[inner, 0] - w * np.cos(w * t[inner])).max() < 0.01 * w
    assert np.abs(d.a[inner, 1] + 0.3 * w**2 * np.cos(w * t[inner])).max() < 0.01 * 0.3 * w**2
    assert "Butterworth" in d.description and "6 Hz" in d.description


def test_nan_rows_stay_nan_and_neighbours_are_finite():
    t = np.arange(0, 2.0, 0.01)
    Q = np.column_stack([np.sin(t), np.cos(t)])
    Q[40, 1] = np.nan
    d = smooth_derivatives(t, Q, 6.0)
    assert np.all(np.isnan(d.q[40])) and np.all(np.isnan(d.a[40]))
    assert np.all(np.isfinite(np.delete(d.a, 40, axis=0)))


def test_non_uniform_sampling_is_refused():
    t = np.cumsum(np.r_[0.0, np.full(20, 0.01), 0.05, np.full(20, 0.01)])
    with pytest.raises(InputError, match=r"sampling must be near-uniform"):
        smooth_derivatives(t, np.zeros((t.size, 1)))


def test_derivatives_of_kinematics_timed_in_milliseconds_are_refused():
    # time in ms read as s: the derivatives were x1e-3 and x1e-6, the inertial forces vanished
    t = np.arange(0, 2000.0, 10.0)
    with pytest.raises(InputError, match=r"^the kinematics are sampled every 10 s \(0\.1 Hz\): "
                       r"velocities and accelerations need at least 5 Hz; .*give the time in "
                       "seconds$"):
        smooth_derivatives(t, np.zeros((t.size, 2)), 6.0)


def test_resample_is_linear_and_nan_outside():
    ts = np.array([0.0, 1.0, 2.0])
    v = np.array([[0.0], [10.0], [0.0]])
    out = resample(ts, v, [0.25, 1.5, 2.5])
    assert out[0, 0] == pytest.approx(2.5) and out[1, 0] == pytest.approx(5.0)
    assert math.isnan(out[2, 0])


def test_resample_loads_refuses_disjoint_time_spans():
    t = np.linspace(0, 1, 11)
    z = np.zeros((11, 3))
    loads = FootLoads(t, z, z, z)
    with pytest.raises(InputError) as e:
        resample_loads(loads, np.linspace(2, 3, 5))
    assert str(e.value) == ("kinematics time [2, 3] s and external loads time [0, 1] s do not "
                            "overlap")


def test_pelvis_columns_rotations_in_degrees_translations_in_metres():
    labels = ("pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty",
              "pelvis_tz", "hip_flexion_r", "hip_adduction_r", "hip_rotation_r",
              "knee_angle_r", "ankle_angle_r", "subtalar_angle_r")
    row = [10.0, -5.0, 2.0, 0.5, 0.9, -0.1, 30.0, 1.0, 2.0, -45.0, 5.0, 0.0]
    st = Storage("k", labels, [0.0], [row], True, {})
    assert has_pelvis(st)
    q = trial_coordinates(st, FLOATING_COORDINATES + ("knee_flexion",))
    assert q[0, :3] == pytest.approx(np.radians([10.0, -5.0, 2.0]))
    assert q[0, 3:6] == pytest.approx([0.5, 0.9, -0.1])
    assert q[0, 6] == pytest.approx(math.radians(45.0))
    leg_only = st.select(labels[6:])
    assert not has_pelvis(leg_only)
    with pytest.raises(DataFileError, match=r"missing pelvis columns pelvis_tilt"):
        trial_coordinates(leg_only, FLOATING_COORDINATES)


@pytest.mark.parametrize("rate_hz", [60.0, 1000.0])
def test_derivatives_are_right_at_the_ends(rate_hz):
    """A 1 Hz sine (0.5 rad, several phases) low-passed at 6 Hz: the accelerations in the
    first and last 50 ms within 1 rad/s^2 of the truth (with filtfilt's default padding they
    were 36-40 rad/s^2 off at 1 kHz, against a peak of 19.7)."""
    from limb.trial import smooth_derivatives

    t = np.arange(0.0, 4.0, 1.0 / rate_hz)
    edge = int(0.05 * rate_hz) + 1
    for phase in np.linspace(0.0, 2 * np.pi, 7)[:-1]:
        q = 0.5 * np.sin(2 * np.pi * t + phase)
        truth_v = 0.5 * 2 * np.pi * np.cos(2 * np.pi * t + phase)
        truth_a = -0.5 * (2 * np.pi) ** 2 * np.sin(2 * np.pi * t + phase)
        d = smooth_derivatives(t, q[:, None], 6.0)
        err = np.abs(d.a[:, 0] - truth_a)
        assert max(err[:edge].max(), err[-edge:].max()) < 1.0, phase
        assert err.max() < 1.0  # and inside
        assert np.abs(d.v[:, 0] - truth_v).max() < 0.05
        assert np.abs(d.q[:, 0] - q).max() < 1e-3


@pytest.mark.parametrize("rate_hz", [60.0, 1000.0])
def test_end_accelerations_of_a_real_walk_beat_odd_reflection(rate_hz):
    """subject01's walk (60 Hz, and its cubic spline at 1 kHz) cut short by 0.3-0.85 s at each
    end: the accelerations of the rotations in the first and last 50 ms against the uncut
    trial's there. The predicted ends are closer than filtfilt's odd reflection (median 12.7 vs
    19.0 rad/s^2 at 60 Hz, 11.4 vs 29.3 at 1 kHz; worst 22 vs 50 and 22 vs 76)."""
    from scipy.interpolate import make_interp_spline
    from scipy.signal import butter, filtfilt

    from limb.io.storage import read_storage
    from limb.trial import smooth_derivatives, trial_coordinates

    kin = read_storage(FIXTURES / "subject01" / "subject01_walk1_ik.mot")
    coords = FLOATING_COORDINATES + COORDINATES
    Q = trial_coordinates(kin, coords)
    t = kin.time
    if rate_hz != 60.0:
        t = np.arange(kin.time[0], kin.time[-1], 1.0 / rate_hz)
        Q = make_interp_spline(kin.time, Q, k=3)(t)
    rot = [j for j, c in enumerate(coords) if c not in ("pelvis_tx", "pelvis_ty", "pelvis_tz")]

    def odd(tt, X):
        b, a = butter(2, 6.0 / (0.5 * rate_hz))
        return make_interp_spline(tt, filtfilt(b, a, X, axis=0), k=5).derivative(2)(tt)

    full_new, full_odd = smooth_derivatives(t, Q, 6.0).a, odd(t, Q)
    edge = int(0.05 * rate_hz) + 1
    errs_new, errs_odd = [], []
    for cut in np.arange(0.3, 0.9, 0.05):
        i0 = int(round(cut * rate_hz))
        i1 = t.size - i0
        for errs, a, full in ((errs_new, smooth_derivatives(t[i0:i1], Q[i0:i1], 6.0).a,
                               full_new), (errs_odd, odd(t[i0:i1], Q[i0:i1]), full_odd)):
            errs.append(max(np.abs(a[:edge, rot] - full[i0:i0 + edge, rot]).max(),
                            np.abs(a[-edge:, rot] - full[i1 - edge:i1, rot]).max()))
    assert np.median(errs_new) < 0.75 * np.median(errs_odd), (errs_new, errs_odd)
    assert max(errs_new) < 0.6 * max(errs_odd)


def _two_stances(side: float = 0.0) -> tuple[np.ndarray, float, np.ndarray, np.ndarray,
                                             np.ndarray, np.ndarray]:
    """``t, bw, F, H, T, up``: two walking stances of 0.6 s along +x (a 700 N body weight):
    the vertical force, the fore-aft force braking then propelling, and ``side`` body weights
    of a side-to-side force along +z (the right foot's outside) at mid-stance."""
    t = np.arange(0, 3.0, 0.01)
    bw = 700.0
    F = np.zeros((t.size, 3))
    for t0 in (0.2, 1.4):
        s = (t >= t0) & (t < t0 + 0.6)
        ph = (t[s] - t0) / 0.6
        F[s, 1] = 1.1 * bw * np.sin(np.pi * ph)
        F[s, 0] = -0.2 * bw * np.sin(2 * np.pi * ph)  # brakes, then propels
        F[s, 2] = side * bw * np.sin(np.pi * ph)
    H = np.zeros((t.size, 3))
    T = np.tile([0.2, 0.0, 0.0], (t.size, 1))
    return t, bw, F, H, T, np.array([0.0, 1.0, 0.0])


def test_a_walks_ground_force_that_no_walk_gives_is_warned_about() -> None:
    """ux10: a reversed fore-aft shear raised the knee contact peak 51 % (106 of 121 samples
    ok, no warning); plates at twice their gain doubled it. Stances of 0.6 s along +x."""
    from limb.trial import gait_load_notes

    t, bw, F, H, T, up = _two_stances()
    assert gait_load_notes(t, H, T, F, bw, up) == []
    rev = F * np.array([-1.0, 1.0, 1.0])
    assert gait_load_notes(t, H, T, rev, bw, up) == [
        "warning: the fore-aft ground force pushes forward in early stance and back in late "
        "stance in 2 of 2 walking stances: a walk brakes, then propels; its sign along the "
        "walking direction is probably reversed (negate the loads' x force, e.g. "
        "ground_force_vx, or check the plate's x channel)"]
    assert gait_load_notes(t, -H, -T, rev, bw, up) == []  # walking the other way: fine
    (note,) = gait_load_notes(t, H, T, 2 * F, bw, up)
    assert note.startswith("warning: the vertical ground force peaks at 2.20 body weights "
                           "(median over 2 walking stances): walking gives 1.0-1.5")
    # ux13 1: a mass in lb (x2.2): the walk's stances peak at half a body weight
    (note,) = gait_load_notes(t, H, T, F, bw * 2.205, up)
    assert note == ("warning: the vertical ground force peaks at only 0.50 body weights of "
                    "157.4 kg (median over 2 walking stances): walking gives 1.0-1.5; the body "
                    "mass is too high (in lb? give kg with --mass; without --mass the model's) "
                    "or the plates' gain too low")
    long = F.copy()
    long[:, 1] = 0.5 * bw  # one loaded run of 3 s (standing, a squat): not judged
    assert gait_load_notes(t, H, T, long * np.array([-1.0, 1.0, 1.0]), bw, up) == []


def test_a_walks_side_to_side_force_pushing_the_foot_outward_is_warned_about() -> None:
    """ux15 2: a reversed mediolateral force (ground_force_vz negated) moved subject01's hip
    adduction moment by up to 89 N m, no warning. A walking right foot is pushed inward (-z
    walking along +x, +z walking along -x); every stance of the bundled walks is."""
    from limb.trial import gait_load_notes

    t, bw, F, H, T, up = _two_stances(side=-0.05)
    loaded = F[:, 1] > 0
    F[loaded, 2] += 0.01 * bw  # inward, outward at the ends
    warning = ("warning: the side-to-side ground force pushes the right foot outward "
               "(laterally) over 2 of 2 walking stances: a walking foot's is mostly inward, "
               "toward the body's midline (every stance of the bundled walks); its sign is "
               "probably reversed (negate the loads' z force, e.g. ground_force_vz, or check "
               "the plate's channel), or the loads are the left foot's")
    assert gait_load_notes(t, H, T, F, bw, up) == []
    out = F * np.array([1.0, 1.0, -1.0])
    assert gait_load_notes(t, H, T, out, bw, up) == [warning]
    # walking along -x (the fore-aft force turned with the walk): inward is +z
    back = F * np.array([-1.0, 1.0, 1.0])
    assert gait_load_notes(t, -H, -T, back * np.array([1.0, 1.0, -1.0]), bw, up) == []
    assert gait_load_notes(t, -H, -T, back, bw, up) == [warning]


def test_a_foot_standing_without_a_load_is_warned_about() -> None:
    """ux15 1: walking2's right foot stands beside the plates at 1.8-2.2 s, its load 0 N and
    every row ok. Synthetic: a stance on a plate (loaded, the foot still), a swing (1-4 m/s),
    a stance beside it (still at the ground, no load), a swing; on a treadmill (the stance
    foot moving with the belt) nothing is said."""
    from limb.trial import unloaded_stance_note

    t = np.arange(0, 2.4, 0.01)
    up = np.array([0.0, 1.0, 0.0])
    bw = 700.0
    x = np.zeros(t.size)
    h = np.full(t.size, 0.05)
    F = np.zeros((t.size, 3))
    on_plate = t < 0.6
    F[on_plate, 1] = 1.1 * bw * np.sin(np.pi * t[on_plate] / 0.6)
    for t0 in (0.6, 1.8):  # swings: forward 1.4 m in 0.6 s, lifted
        s = (t >= t0) & (t < t0 + 0.6)
        ph = (t[s] - t0) / 0.6
        x[s] = 1.4 * (ph - np.sin(2 * np.pi * ph) / (2 * np.pi))
        h[s] = 0.05 + 0.1 * np.sin(np.pi * ph)
    x = np.maximum.accumulate(x + 1.4 * (t >= 1.2) + 1.4 * (t >= 2.4))
    H = np.column_stack([x, h, np.zeros(t.size)])
    T = H + [0.2, 0.0, 0.0]
    note = unloaded_stance_note(t, H, T, F, bw, up)
    assert note is not None and note.startswith(
        "warning: the right foot stands still on the ground at 1.2")
    assert "-1.79 s (its heel or toe at their loaded stances' height, moving under 0.2 m/s) " \
        "but carries no load: a step beside the plates?" in note
    loaded = F.copy()
    still = (t >= 1.2) & (t < 1.8)
    loaded[still, 1] = 1.1 * bw * np.sin(np.pi * (t[still] - 1.2) / 0.6)
    assert unloaded_stance_note(t, H, T, loaded, bw, up) is None
    # a treadmill: the stance foot goes back with the belt at 1.2 m/s
    belt = H.copy()
    belt[:, 0] = np.where(h == 0.05, -1.2 * t, 0.0)
    assert unloaded_stance_note(t, belt, belt + [0.2, 0.0, 0.0], F, bw, up) is None
