"""A foot load whose line of action misses the foot is warned about (ux12 4, 13): a point
moved off the centre of pressure without its torque, or the other foot's loads."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from limb.io.loads import FootLoads, loads_from_columns
from limb.io.storage import read_storage
from limb.model import LimbModel
from limb.trial import LINE_OFF_FOOT, _line_segment_distance, line_off_foot_note, prepare_trial

SQUAT = Path(str(resources.files("limb"))) / "data" / "squat"
W36 = Path(str(resources.files("limb"))) / "data" / "ceinmsrt_subj06" / "walk36"
BW = 60.0 * 9.80665


def _foot(N: int) -> tuple[np.ndarray, np.ndarray]:
    H = np.tile([0.0, 0.05, 0.0], (N, 1))  # heel
    T = np.tile([0.2, 0.05, 0.0], (N, 1))  # toe
    return H, T


def test_the_distance_is_that_of_the_wrenchs_central_axis_from_the_segment():
    H, T = _foot(4)
    F = np.tile([0.0, 600.0, 0.0], (4, 1))  # vertical
    P = np.array([[0.1, 0.0, 0.0], [0.3, 0.0, 0.0], [0.1, 0.0, 0.1], [-0.05, 0.0, 0.0]])
    M = np.zeros((4, 3))
    assert np.allclose(_line_segment_distance(P, F, M, H, T), [0.0, 0.1, 0.1, 0.05])
    # the same loads about the origin (M = P x F): the same lines
    Mo = np.cross(P, F)
    assert np.allclose(_line_segment_distance(np.zeros((4, 3)), F, Mo, H, T),
                       [0.0, 0.1, 0.1, 0.05])


def test_a_load_through_the_foot_or_about_another_point_says_nothing():
    N = 50
    H, T = _foot(N)
    F = np.tile([10.0, 700.0, -20.0], (N, 1))
    P = np.tile([0.12, 0.0, 0.01], (N, 1))
    M = np.tile([0.0, 3.0, 0.0], (N, 1))  # a free moment
    assert line_off_foot_note(F, P, M, H, T, BW) is None
    far = P + [0.4, 0.0, 0.3]  # the same load about a plate's corner
    assert line_off_foot_note(F, far, M - np.cross(far - P, F), H, T, BW) is None


def test_a_point_moved_without_its_torque_is_warned_about_with_the_distance():
    N = 50
    H, T = _foot(N)
    F = np.tile([0.0, 700.0, 0.0], (N, 1))
    P = np.tile([0.5, 0.0, 0.0], (N, 1))  # 0.3 m beyond the toe
    F[:5] = [0.0, 50.0, 0.0]  # under 0.2 body weights: not judged
    assert line_off_foot_note(F, P, np.zeros((N, 3)), H, T, BW) == (
        "warning: the foot load's line of action passes 0.300 m from the foot (the median "
        "over 45 samples loaded with 0.2 body weights or more, from the heel-toe segment; a "
        "foot's own load passes through its sole, within about 0.02 m): a point of "
        "application off the foot without the torque about it (a plate's centre or origin "
        "given as the point, points in another frame), or another foot's loads (a left foot "
        "on the right leg's model); the knee and hip loads follow that line: check the point "
        "and torque columns")
    assert line_off_foot_note(F[:12], P[:12], np.zeros((12, 3)), H[:12], T[:12], BW) is None


@pytest.mark.parametrize("dx, warned", [(0.0, False), (0.1, False), (0.2, True), (0.3, True)])
def test_a_leg_press_trial_with_its_points_moved_is_warned_about(dx, warned):
    """The bundled 6 kg squat: its line passes 0.001 m from the foot; 0.1 m along the foot is
    still under it, 0.2 and 0.3 m are 0.12 and 0.22 m off."""
    kin = read_storage(SQUAT / "squat_6kg_ik.mot")
    L = loads_from_columns(read_storage(SQUAT / "squat_6kg_loads.mot"))
    L = FootLoads(L.time, L.force, L.point + [dx, 0.0, 0.0], L.moment, L.body, L.columns,
                  L.description)
    notes = prepare_trial(kin, L, LimbModel()).notes
    said = [n for n in notes if "line of action" in n]
    assert len(said) == int(warned)
    if warned:
        med = float(said[0].split("passes ")[1].split(" m")[0])
        assert med > LINE_OFF_FOOT and med == pytest.approx(dx - 0.08, abs=0.005)


def test_a_walk_with_the_other_feet_points_is_warned_about():
    """walk36 (floating base) as it is, and with its points mirrored across the pelvis (z -
    0.24 m: the left foot's side)."""
    from limb.io.loads import select_foot_loads

    kin = read_storage(W36 / "ik.sto")
    L, _ = select_foot_loads(str(W36 / "XLD.mot"), None, "calcn_r")
    leg = LimbModel()
    assert not [n for n in prepare_trial(kin, L, leg).notes if "line of action" in n]
    left = FootLoads(L.time, L.force, L.point + [0.0, 0.0, -0.24], L.moment, L.body,
                     L.columns, L.description)
    said = [n for n in prepare_trial(kin, left, leg).notes if "line of action" in n]
    assert len(said) == 1 and "passes 0.246 m from the foot" in said[0]
