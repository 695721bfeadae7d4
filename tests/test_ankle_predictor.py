"""Tests of limb.ankle.predictor: batch vs streaming, activation, flags, input errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from limb.ankle.geometry import gait2392_geometry
from limb.ankle.params import TABLE1, TABLE3, ActivationParams
from limb.ankle.predictor import (
    FLAG_ANGLE_NAN,
    FLAG_ANGLE_OUT_OF_RANGE,
    FLAG_EMG_ABOVE_MAX,
    FLAG_EMG_NAN,
    FLAG_EMG_NEGATIVE,
    AnklePredictor,
    activation,
    describe_flags,
    neural_activation,
)
from limb.errors import CoordinateRangeError, InputError

GEO = gait2392_geometry()


def _record(n=400, fs=100.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    emg = np.clip(0.2 + 0.15 * np.sin(2 * np.pi * t[:, None] * [1.0, 0.8, 0.9, 1.2]
                                      + rng.random(4)), 0, 1)
    q = np.stack([0.2 * np.sin(2 * np.pi * 0.9 * t), 0.5 + 0.3 * np.sin(2 * np.pi * t),
                  0.05 * np.sin(2 * np.pi * 0.7 * t)], axis=1)
    return t, emg, q


@pytest.mark.parametrize("tendon", ["elastic", "rigid"])
def test_streaming_equals_batch(tendon):
    from dataclasses import replace

    from limb.ankle.params import HillConstants

    params = replace(TABLE3, hill=HillConstants(tendon=tendon))
    t, emg, q = _record()
    pred = AnklePredictor(params, GEO, 100.0)
    batch = pred.predict(emg, q, t)
    stream = pred.stream(emg, q, t)
    np.testing.assert_allclose(stream.moment, batch.moment, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(stream.force, batch.force, rtol=1e-9, atol=1e-9)
    assert np.all(stream.flags == 0)
    assert batch.coordinates == ("ankle_dorsiflexion", "subtalar_inversion")
    # the moment is the sum of r F about the ankle
    r = GEO.subset(params.muscle_names).moment_arms(q)[:, :, 0]
    np.testing.assert_allclose(batch.moment[:, 0], np.sum(r * batch.force, axis=1))


def test_neural_activation_recursion_and_steady_state():
    p = TABLE1
    e = np.zeros((30, 1))
    e[10:] = 0.5
    u = neural_activation(e, 100.0, p)
    d = 4  # 40 ms at 100 Hz
    assert np.all(u[: 10 + d] == 0)
    assert u[10 + d, 0] == pytest.approx(p.activation.alpha * 0.5)
    # unit static gain: u -> alpha e / (1 + beta1 + beta2)
    g = p.activation.alpha / (1 + p.activation.beta1 + p.activation.beta2)
    assert u[-1, 0] == pytest.approx(0.5 * g, rel=1e-9)
    a = activation(e, 100.0, p)
    A = p.activation.shape_factor
    assert a[-1, 0] == pytest.approx(math.expm1(A * 0.5 * g) / math.expm1(A))


def test_activation_coefficients_carry_to_another_rate():
    act = ActivationParams.from_poles(-0.5, -0.5)  # CEINMS default, poles 0.5 at 100 Hz
    alpha, b1, b2, d = act.at_rate(1000.0)
    z = 0.5 ** (100.0 / 1000.0)
    assert (b1, b2) == (pytest.approx(-2 * z), pytest.approx(z * z))
    assert alpha == pytest.approx(1 + b1 + b2)
    assert d == 40
    # same continuous step response at both rates
    from dataclasses import replace

    p100 = replace(TABLE1, activation=act)
    t1 = np.arange(0, 0.5, 0.01)
    t2 = np.arange(0, 0.5, 0.001)
    u1 = neural_activation((t1 >= 0.1)[:, None] * 1.0, 100.0, p100)[:, 0]
    u2 = neural_activation((t2 >= 0.1)[:, None] * 1.0, 1000.0, p100)[:, 0]
    np.testing.assert_allclose(u1[20:], u2[::10][20:], atol=0.06)
    assert act.at_rate(100.0) == (act.alpha, act.beta1, act.beta2, 4)


def test_streaming_flags_and_substitutions():
    t, emg, q = _record(50)
    pred = AnklePredictor(TABLE1, GEO, 100.0)
    pred.reset()
    for k in range(10):
        pred.step(emg[k], q[k])
    assert pred.flags == 0
    m_ok = pred.step(emg[10], q[10])
    assert math.isfinite(m_ok)
    bad = emg[11].copy()
    bad[0] = np.nan
    bad[1] = -0.5
    bad[2] = 1.7
    qb = q[11].copy()
    qb[0] = math.radians(60)  # beyond the fitted 30 deg
    qb[2] = np.nan
    m = pred.step(bad, qb)
    assert math.isfinite(m) and np.all(np.isfinite(pred.forces))
    assert pred.flags == (FLAG_EMG_NAN | FLAG_EMG_NEGATIVE | FLAG_EMG_ABOVE_MAX
                          | FLAG_ANGLE_OUT_OF_RANGE | FLAG_ANGLE_NAN)
    assert describe_flags(pred.flags) == ("emg_nan", "emg_negative", "emg_above_max",
                                          "angle_out_of_range", "angle_nan")
    pred.step(emg[12], q[12])
    assert pred.flags == 0
    with pytest.raises(InputError, match=r"step expects EMG of shape \(4,\) and angles of shape "
                       r"\(3,\) \(ankle_dorsiflexion, knee_flexion, subtalar_inversion\)"):
        pred.step(emg[12, :3], q[12])
    # tiny undershoot of a low-pass envelope is accepted silently
    small = emg[13].copy()
    small[0] = -0.001
    pred.step(small, q[13])
    assert pred.flags == 0


def test_strict_batch_errors_name_column_and_value():
    t, emg, q = _record(50)
    pred = AnklePredictor(TABLE1, GEO, 100.0)
    e = emg.copy()
    e[7, 2] = np.nan
    with pytest.raises(InputError) as ei:
        pred.predict(e, q, t, emg_labels=["tib_ant_r", "soleus_r", "med_gas_r", "lat_gas_r"],
                     strict=True)
    assert str(ei.value) == ("EMG column 'med_gas_r' = nan at t = 0.07 s is not finite "
                             "(allowed range [0, 1]; 1 samples)")
    e = emg.copy()
    e[3, 0] = 1.5
    with pytest.raises(InputError, match=r"'tib_ant_r' = 1.5 at t = 0.03 s is above the max"):
        pred.predict(e, q, t, strict=True)
    e = emg.copy()
    e[4, 1] = -0.2
    with pytest.raises(InputError, match=r"'soleus_r' = -0.2 at t = 0.04 s is negative beyond"):
        pred.predict(e, q, t, strict=True)
    qq = q.copy()
    qq[5, 0] = math.radians(-45)
    with pytest.raises(CoordinateRangeError) as ce:
        pred.predict(emg, qq, t, q_labels=["ankle_angle_r", "knee_angle_r", "subtalar_angle_r"],
                     strict=True)
    assert str(ce.value) == ("coordinate 'ankle_angle_r' = -45 deg is outside its range "
                             "[-40, 30] deg")
    with pytest.raises(InputError, match=r"EMG has shape \(50, 3\); expected \(T, 4\)"):
        pred.predict(emg[:, :3], q, t)


def test_bad_samples_are_processed_flagged_and_equal_the_stream():
    """Without strict, a record with NaN EMG, an envelope above 1 (a running trial's 1.0039),
    EMG below the tolerance, an angle beyond the fitted range and a NaN angle is processed:
    those samples substituted and flagged as the streaming tick does, the outputs equal."""
    t, emg, q = _record(80)
    pred = AnklePredictor(TABLE1, GEO, 100.0)
    e, qq = emg.copy(), q.copy()
    e[7, 2] = np.nan
    e[9, 0] = 1.0039
    e[11, 1] = -0.2
    qq[20, 0] = math.radians(30.5)  # the fitted range ends at 30 deg
    qq[30, 2] = np.nan
    batch = pred.predict(e, qq, t)
    stream = pred.stream(e, qq, t)
    assert batch.flags[7] == FLAG_EMG_NAN and batch.flags[9] == FLAG_EMG_ABOVE_MAX
    assert batch.flags[11] == FLAG_EMG_NEGATIVE and batch.flags[20] == FLAG_ANGLE_OUT_OF_RANGE
    assert batch.flags[30] == FLAG_ANGLE_NAN
    assert np.count_nonzero(batch.flags) == 5
    np.testing.assert_array_equal(batch.flags, stream.flags)
    np.testing.assert_allclose(batch.moment, stream.moment, rtol=1e-9, atol=1e-9)
    assert np.all(np.isfinite(batch.moment))
    # the saturated sample is the same as an envelope of exactly 1
    e1 = e.copy()
    e1[9, 0] = 1.0
    np.testing.assert_allclose(pred.predict(e1, qq, t).moment, batch.moment, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    emg=st.lists(st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4), min_size=5,
                 max_size=25),
    frac=st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3),
    which=st.sampled_from(["table1", "table3"]),
)
def test_never_nan_for_valid_inputs(emg, frac, which):
    params = TABLE1 if which == "table1" else TABLE3
    pred = AnklePredictor(params, GEO, 100.0)
    lo, hi = GEO.range()
    e = np.array(emg)
    q = np.tile(lo + (hi - lo) * np.array(frac), (e.shape[0], 1))
    q[:, 0] = np.linspace(lo[0], hi[0], e.shape[0])  # sweep the whole ankle range
    out = pred.predict(e, q)
    assert np.all(np.isfinite(out.moment)) and np.all(np.isfinite(out.force))
    assert np.all(out.force >= 0)
    s = pred.stream(e, q)
    assert np.all(np.isfinite(s.moment))
