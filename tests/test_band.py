"""Bands (``offline_tables.band``): envelopes of calibration trials, unions, the built-in gait
envelope and its provenance."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from limb.conventions import COORDINATES
from limb.errors import InputError
from offline_tables.band import (
    GENERIC_GAIT,
    BandUnion,
    EnvelopeBand,
    band_from_dict,
    default_band,
    fit_envelope,
    generic_gait,
    read_trial_coordinates,
)
from offline_tables.fdof import FunctionalDOF, generic_squat

ROOT = Path(__file__).resolve().parents[1]
KN = COORDINATES.index("knee_flexion")
HIP = COORDINATES.index("hip_flexion")
GAIT_TRIALS = (ROOT / "tests/fixtures/subject01/subject01_walk1_ik.mot",
               ROOT / "limb/data/ceinmsrt_subj06/walk36_knee/ik.sto")


def _loop(n: int = 800, seed: int = 2) -> np.ndarray:
    """A gait-like loop: at the same knee angle the hip takes two values."""
    rng = np.random.default_rng(seed)
    ph = np.linspace(0.0, 4 * math.pi, n)
    q = np.zeros((n, 6))
    q[:, KN] = math.radians(35.0) * (1.0 - np.cos(ph))
    q[:, HIP] = math.radians(20.0) * np.sin(ph) + rng.normal(0, 0.005, n)
    return q


def test_envelope_contains_its_samples_with_the_margin():
    q = _loop()
    margin = math.radians(2.0)
    env = fit_envelope([q], step=math.radians(5.0), window=math.radians(5.0), margin=margin,
                       knee_margin=math.radians(3.0), source="loop")
    assert env.contains(q).all()
    lo, hi = env.knee_range
    assert lo == pytest.approx(q[:, KN].min() - math.radians(3.0))
    assert hi == pytest.approx(q[:, KN].max() + math.radians(3.0))
    inner = env.theta[1:-1]
    steps = np.degrees(inner) / 5.0
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)  # knots on the step
    # the margin is there, and not more: a sample moved out by twice the margin leaves it
    b = env.boxes(q[:, KN])
    assert np.all(b[:, 0, HIP] <= q[:, HIP] - margin + 1e-12)
    out = q.copy()
    out[:, HIP] = b[:, 1, HIP] + 1e-6
    assert not env.contains(out).any()
    # the loop's two branches are both inside at one knee angle (a mean curve would miss one)
    mid = np.radians([[15.0, 0, 0, 35.0, 0, 0], [-15.0, 0, 0, 35.0, 0, 0]])
    assert env.contains(mid).all()
    again = band_from_dict(env.to_dict())
    assert isinstance(again, EnvelopeBand)
    np.testing.assert_array_equal(again.lo, env.lo)
    assert again.kinks() == env.kinks()


def test_envelope_rejects_bad_input():
    with pytest.raises(InputError, match="calibration trials 'x' have 1 valid samples"):
        fit_envelope([np.zeros((1, 6))], source="x")
    with pytest.raises(InputError, match=r"shape \(N, 6\)"):
        fit_envelope([np.zeros((10, 5))])
    with pytest.raises(InputError, match="envelope settings step=0"):
        fit_envelope([_loop()], step=0.0)


def test_union_is_flat_and_spans_its_members():
    sq = generic_squat()
    env = fit_envelope([_loop()], source="loop")
    u = BandUnion((sq, BandUnion((env,))))
    assert u.members == (sq, env)
    assert u.knee_range == (min(sq.knee_range[0], env.knee_range[0]),
                            max(sq.knee_range[1], env.knee_range[1]))
    assert u.source == "generic-squat + loop"
    back = band_from_dict(u.to_dict())
    assert isinstance(back, BandUnion) and len(back.members) == 2
    assert isinstance(back.members[0], FunctionalDOF)
    with pytest.raises(InputError, match="give every band the same"):
        BandUnion((sq, generic_squat(COORDINATES[:5])))


def test_functional_dof_boxes_are_mean_plus_minus_width():
    fd = generic_squat()
    th = np.radians([0.0, 50.0])
    b = fd.boxes(th)
    np.testing.assert_allclose(b[:, 0], fd.mean(th) - fd.half_width)
    np.testing.assert_allclose(b[:, 1], fd.mean(th) + fd.half_width)
    assert fd.kinks() == ()


def test_generic_gait_is_the_tools_envelope_of_the_bundled_walks():
    """GENERIC_GAIT was written by tools/make_gait_band.py: it contains that envelope, rounded
    outwards by at most 0.1 deg (so every sample of the two walks lies in it)."""
    spec = importlib.util.spec_from_file_location("make_gait_band",
                                                  ROOT / "tools/make_gait_band.py")
    assert spec is not None and spec.loader is not None
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    s = GENERIC_GAIT["settings"]
    env = tool.envelope(s["step_deg"], s["window_deg"], s["margin_deg"], s["knee_margin_deg"])
    gait = generic_gait()
    assert gait.theta.size == env.theta.size
    assert np.all(gait.theta[[0, -1]] * [1, -1] <= env.theta[[0, -1]] * [1, -1] + 1e-12)
    np.testing.assert_allclose(gait.theta[1:-1], env.theta[1:-1], atol=1e-12)
    band = [j for j in range(6) if j != KN]
    dlo = np.degrees(env.lo[:, band] - gait.lo[:, band])
    dhi = np.degrees(gait.hi[:, band] - env.hi[:, band])
    assert dlo.min() >= -1e-9 and dhi.min() >= -1e-9
    assert dlo.max() <= 0.1 + 1e-9 and dhi.max() <= 0.1 + 1e-9
    for path in GAIT_TRIALS:
        assert gait.contains(read_trial_coordinates(path)).all(), path


def test_default_band_and_locks():
    band = default_band()
    assert [m.source for m in band.members] == ["generic-squat", "generic-gait"]
    five = tuple(c for c in COORDINATES if c != "subtalar_inversion")
    g5 = generic_gait(five)
    assert g5.coordinates == five and g5.lo.shape == (generic_gait().theta.size, 5)
