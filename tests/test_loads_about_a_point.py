"""A foot load given with its torque about another point than its centre of pressure (a plate's
centre, the lab's origin) is the same load: :func:`limb.trial.reexpress_far_loads` moves it
onto its line of action nearest the foot, so the estimate equals that of the centre of pressure
with the free moment (ux15 6: subject01's loads about the lab's origin had 41 of 121 loaded
samples refused as implausible and a false out-of-sync warning). A load the foot cannot carry
this way (a point in mm, a zeroed centre of pressure, a centre of pressure with the moment
about the origin) is not re-expressed: it is flagged or warned about as before."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import FIXTURES

from limb.conventions import FLAG_IMPLAUSIBLE
from limb.io.loads import FootLoads, select_foot_loads
from limb.io.storage import read_storage
from limb.model import LimbModel
from limb.trial import prepare_trial, reexpress_far_loads

S01 = FIXTURES / "subject01"
UP = np.array([0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def walk() -> tuple[object, FootLoads, LimbModel]:
    kin = read_storage(S01 / "subject01_walk1_ik.mot")
    loads, _ = select_foot_loads(S01 / "subject01_walk1_grf.mot", S01 / "subject01_walk1_grf.xml")
    assert loads is not None
    return kin, loads, LimbModel()


def _about_origin(loads: FootLoads) -> FootLoads:
    """The same wrench as its force at the origin with the moment about the origin."""
    return replace(loads, point=np.zeros_like(loads.point),
                   moment=loads.moment_about_origin())


def test_the_line_of_action_point_keeps_the_wrench() -> None:
    """P* lies on the line of action at the heel's height, the moment about every point is
    kept, and the torque about P* is parallel to the force (the free moment). A centre of
    pressure with its free moment, or with the torque about another point (its line then
    passes beside the foot), is not moved."""
    rng = np.random.default_rng(7)
    n = 200
    F = np.column_stack([rng.normal(0, 80, n), rng.uniform(300, 900, n), rng.normal(0, 40, n)])
    cop = np.column_stack([rng.uniform(-1, 2, n), np.zeros(n), rng.uniform(-0.5, 0.5, n)])
    T = np.column_stack([np.zeros(n), rng.normal(0, 5, n), np.zeros(n)])
    heel = cop + np.column_stack([np.full(n, -0.1), np.full(n, 0.05), np.zeros(n)])
    toe = heel + [0.18, 0.0, 0.0]
    t = np.arange(n) * 0.01
    given = FootLoads(t, F, np.zeros((n, 3)), np.cross(cop, F) + T)
    got, note = reexpress_far_loads(given, t, heel, toe, UP)
    far = np.hypot(cop[:, 0], cop[:, 2]) > 0.15  # (the origin itself not under the foot)
    assert note is not None and note.startswith(f"{far.sum()} loaded samples of the loads hold")
    assert np.array_equal(got.point[~far], given.point[~far])
    assert np.allclose(got.moment_about_origin(), given.moment_about_origin(), atol=1e-9)
    assert np.array_equal(got.force, F)
    assert np.allclose(np.cross(got.moment[far], F[far]), 0.0, atol=1e-6)
    # at the heel's height on the central axis, the line through cop + F x T / |F|^2 along F
    assert np.allclose(got.point[far, 1], heel[far, 1], atol=1e-12)
    axis = cop + np.cross(F, T) / np.einsum("ij,ij->i", F, F)[:, None]
    assert np.allclose(np.cross(got.point[far] - axis[far], F[far]), 0.0, atol=1e-8)
    # a load at its centre of pressure, with its free moment or the torque about the origin
    for M in (T, np.cross(cop, F) + T):
        same, none = reexpress_far_loads(FootLoads(t, F, cop, M), t, heel, toe, UP)
        assert none is None and same.point is cop


def test_loads_about_the_origin_estimate_as_at_the_centre_of_pressure(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    kin, loads, leg = walk
    ref = prepare_trial(kin, loads, leg)
    got = prepare_trial(kin, _about_origin(loads), leg)
    assert np.array_equal(got.flags, ref.flags)
    assert not np.any(ref.flags & FLAG_IMPLAUSIBLE)
    ok = np.isfinite(ref.tau_full).all(axis=1)
    assert ok.sum() == 121
    # (the loads are resampled onto the kinematics' times: point and torque interpolated
    # linearly in either form, so the two differ by 7e-4 N m at most, against 10-740 N m)
    assert np.allclose(got.tau_full[ok], ref.tau_full[ok], rtol=0, atol=1e-2)
    said = [n for n in got.notes if "hold their torque about another point" in n]
    assert len(said) == 1 and said[0].startswith("836 loaded samples of the loads hold")
    # where the origin itself lies under the foot, a centre of pressure with the torque about
    # another point reads the same: left as given, and warned about (2 samples)
    (warned,) = [n for n in got.notes if n.startswith("warning")]
    assert warned.startswith("warning: the foot torque has a horizontal component above 20 N "
                             "m in 2 loaded samples")
    assert not any("hold their torque about another point" in n for n in ref.notes)


@pytest.mark.parametrize("mistake", ["point in mm", "point zeroed", "cop with origin moment"])
def test_loads_the_foot_cannot_carry_are_not_moved(walk, mistake: str) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    kin, loads, leg = walk
    if mistake == "point in mm":
        bad = replace(loads, point=loads.point * 1000.0)
    elif mistake == "point zeroed":
        bad = replace(loads, point=np.zeros_like(loads.point))
    else:
        bad = replace(loads, moment=loads.moment_about_origin())
    got = prepare_trial(kin, bad, leg)
    if mistake == "cop with origin moment":
        assert any(n.startswith("warning: the foot torque has a horizontal component")
                   for n in got.notes)
    else:
        assert np.count_nonzero(got.flags & FLAG_IMPLAUSIBLE) >= 40


def test_a_gap_in_the_loads_is_not_said_to_lie_outside_their_span(walk) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """ux16 9: a NaN inside the loads' time span was said to lie outside it."""
    kin, loads, leg = walk
    F = loads.force.copy()
    k = np.flatnonzero((loads.time > 1.0) & (loads.time < 1.05))
    F[k] = np.nan
    got = prepare_trial(kin, replace(loads, force=F), leg)
    gap = [n for n in got.notes if "where the loads hold NaN or inf" in n]
    assert len(gap) == 1 and gap[0].startswith("2 kinematics samples fall where the loads ")
    assert "(the first at t = 1.01667 s; flagged nonfinite): a gap in the loads file" in gap[0]
    # the 90 samples after the loads' end are still said to lie outside their span
    assert "90 kinematics samples lie outside the loads' time span [0, 2.5] s (flagged " \
        "nonfinite)" in got.notes
