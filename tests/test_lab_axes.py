from __future__ import annotations

import numpy as np
import pytest
from lab_synthetic import Z_UP, walk

from limb.errors import InputError, OptionError
from limb.io.trc import MarkerData
from limb.lab.axes import LabAxes, detect_lab_axes, parse_lab_axes
from limb.lab.names import foot_markers, marker_side, pelvis_markers


@pytest.fixture(scope="module")
def syn():
    return walk()


def test_parse_lab_axes() -> None:
    ax = parse_lab_axes("X=-y, Y=z, Z=-x")
    assert np.array_equal(ax.rotation, Z_UP)
    assert ax.spec == "X=-y,Y=z,Z=-x" and ax.how == "given"
    assert np.array_equal(parse_lab_axes("Y=z,X=-y").rotation, Z_UP)  # Z completed
    assert parse_lab_axes("none").how == "none"
    assert np.array_equal(parse_lab_axes("opensim").rotation, np.eye(3))
    p = np.array([[1.0, 2.0, 3.0]])
    assert np.array_equal(ax.apply(p), [[-2.0, 3.0, -1.0]])


@pytest.mark.parametrize("text, message", [
    ("X=-y,Y=y", "lab axes 'X=-y,Y=y': lab axis y is used twice; each OpenSim axis needs its own "
                 "lab axis, e.g. 'X=-y,Y=z,Z=-x' (OpenSim's X forward, Y up, Z right, each a "
                 "signed lab axis)"),
    ("X=x,Y=z,Z=z", "lab axes 'X=x,Y=z,Z=z': lab axis z is used twice; each OpenSim axis needs "
                    "its own lab axis, e.g. 'X=-y,Y=z,Z=-x' (OpenSim's X forward, Y up, Z right, "
                    "each a signed lab axis)"),
    ("X=x,Y=y,Z=-z", "lab axes 'X=x,Y=y,Z=-z' are left-handed (a mirror image); the right-handed "
                     "axes with this X and Y are 'X=x,Y=y,Z=z'"),
    ("up=z", "lab axes 'up=z': 'up=z' is not AXIS=[-]axis; give 'auto' or e.g. 'X=-y,Y=z,Z=-x' "
             "(OpenSim's X forward, Y up, Z right, each a signed lab axis)"),
    ("Y=z", "lab axes 'Y=z': give at least two of X, Y, Z; e.g. 'X=-y,Y=z,Z=-x' (OpenSim's X "
            "forward, Y up, Z right, each a signed lab axis)"),
])
def test_parse_lab_axes_errors(text: str, message: str) -> None:
    with pytest.raises(OptionError) as e:
        parse_lab_axes(text)
    assert str(e.value) == message


def test_names() -> None:
    assert marker_side("RMT1") == ("right", "MT1")
    assert marker_side("L.Heel") == ("left", "Heel")
    assert marker_side("heel_r") == ("right", "heel")
    assert marker_side("C7") == ("", "C7")
    names = ("RASI", "LASI", "RPSI", "LPSI", "RTH1", "RLFC", "RLMAL", "RCAL", "RMT1", "LCAL",
             "LMT2", "LLMAL", "C7", "V.Sacral", "R.Toe.Tip", "RTB1")
    assert foot_markers(names, "right") == ("RLMAL", "RCAL", "RMT1", "R.Toe.Tip")
    assert foot_markers(names, "left") == ("LCAL", "LMT2", "LLMAL")
    assert pelvis_markers(names) == ("RASI", "LASI", "RPSI", "LPSI", "V.Sacral")


def test_auto_axes_exact_from_plates_and_walk(syn) -> None:
    corners = [c @ Z_UP for c in syn.corners]  # lab axes
    lab = MarkerData(syn.names, syn.time, syn.markers @ Z_UP, "m", 100.0, "syn.c3d")
    ax = detect_lab_axes(lab, corners)
    assert np.array_equal(ax.rotation, Z_UP), ax.rotation
    assert ax.reasons[0].startswith("up: +z (normal of the 3 plates' surfaces, 0.00 deg from +z")
    assert ax.reasons[1].startswith("forward: -y (the pelvis markers R.ASIS, L.ASIS, V.Sacral "
                                    "travel 1.67 m, 0.00 deg from -y)")
    assert ax.reasons[-1] == "OpenSim axes: X=-y,Y=z,Z=-x"
    # without plates: the markers' spread gives the vertical
    ax2 = detect_lab_axes(lab)
    assert np.array_equal(ax2.rotation, Z_UP)
    assert ax2.reasons[0].startswith("up: +z (the markers' largest spread")


def test_auto_axes_static_trial_faces_forward(syn) -> None:
    # a static trial: no travel; the facing direction comes from the ASIS/sacral markers
    R = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # X=y,Y=z,Z=x
    still = np.repeat(syn.markers[:1], 30, axis=0) @ R
    lab = MarkerData(syn.names, np.arange(30) / 100, still, "m", 100.0, "static.trc")
    ax = detect_lab_axes(lab)
    assert np.array_equal(ax.rotation, R)
    assert "facing direction from the posterior to the anterior pelvis markers" in ax.reasons[1]


def test_auto_axes_refuses_when_it_cannot_tell(syn) -> None:
    names = tuple(f"M{i}" for i in range(len(syn.names)))
    lab = MarkerData(names, syn.time, syn.markers @ Z_UP, "m", 100.0, "anon.trc")
    with pytest.raises(InputError) as e:
        detect_lab_axes(lab)
    assert str(e.value) == (
        "anon.trc: without force plates the up direction comes from the foot markers (below the "
        "others), and none was recognised by name; give --bodies map.json or state the axes with "
        "--lab-axes, e.g. 'X=-y,Y=z,Z=-x'")


def test_lab_axes_rejects_a_mirror() -> None:
    with pytest.raises(InputError, match="must be a 3 x 3 rotation matrix"):
        LabAxes(np.diag([1.0, 1.0, -1.0]))
