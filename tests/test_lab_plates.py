from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from lab_synthetic import Z_UP, walk, write

from limb.errors import DataFileError, InputError
from limb.io.c3d import ForcePlate, read_c3d
from limb.io.trc import MarkerData
from limb.lab.axes import LabAxes
from limb.lab.plates import ground_loads


@pytest.fixture(scope="module")
def syn():
    return walk()


@pytest.fixture(scope="module")
def files(syn, tmp_path_factory):
    d = tmp_path_factory.mktemp("plates")
    out = {}
    for key, R, sign in (("zup", Z_UP, 1.0), ("yup", np.eye(3), 1.0), ("zup_load", Z_UP, -1.0)):
        out[key] = d / f"{key}.c3d"
        write(out[key], syn, R, sign=sign)
    return out


def _loads(path: Path, R: np.ndarray, **kw):
    c3d = read_c3d(path)
    axes = LabAxes(R)
    return ground_loads(c3d.force_plates, axes, axes.markers(c3d.markers), **kw)


def test_foot_loads_equal_in_any_lab_axes_and_recover_the_truth(syn, files) -> None:
    a = _loads(files["zup"], Z_UP)
    b = _loads(files["yup"], np.eye(3))
    c = _loads(files["zup_load"], Z_UP)  # the channels hold the load on the plate
    for foot in ("right", "left"):
        fa, fb, fc = a.feet[foot], b.feet[foot], c.feet[foot]
        for x, y in ((fa.force, fb.force), (fa.moment, fb.moment), (fa.point, fb.point),
                     (fa.force, fc.force), (fa.moment, fc.moment), (fa.point, fc.point)):
            assert np.max(np.abs(x - y)) <= 1e-6
        F, cop, T = syn.loads[foot]
        on = a.loaded[foot]
        assert on.sum() > 0.3 * on.size
        np.testing.assert_array_equal(on, F[:, 1] > 20.0)  # the threshold, exactly
        assert np.max(np.abs(fa.force[on] - F[on])) < 2e-3  # float32 channels in the C3D
        assert np.max(np.abs(fa.moment[on] - T[on])) < 1e-3
        assert np.max(np.abs(fa.point[on] - cop[on])) < 1e-6
        assert np.all(fa.force[~on] == 0.0) and np.all(fa.moment[~on] == 0.0)
        # the CoP is held where it is undefined: last value, the first before the contact
        first, last = np.flatnonzero(on)[[0, -1]]
        np.testing.assert_array_equal(fa.point[:first], np.repeat(fa.point[first:first + 1],
                                                                  first, axis=0))
        np.testing.assert_array_equal(fa.point[last:], np.repeat(fa.point[last:last + 1],
                                                                 fa.point.shape[0] - last, axis=0))
        assert fa.body == {"right": "calcn_r", "left": "calcn_l"}[foot]
    assert [p.sign for p in a.plates] == [1.0, 1.0, 1.0]
    assert [p.sign for p in c.plates] == [-1.0, -1.0, 1.0]
    assert c.plates[0].sign_reason == ("its force points down while loaded: ezc3d's values are "
                                       "the load on the plate (negated to the reaction on the "
                                       "foot)")
    (c1,), (c2,), () = (p.contacts for p in a.plates)
    assert (c1.plate, c1.foot, c2.plate, c2.foot) == (1, "right", 2, "left")
    assert c1.share == 1.0 and not c1.partial and not c1.reason
    assert a.plates[2].loaded_fraction == 0.0
    assert a.plates[2].sign_reason == "never loaded (|vertical force| <= 0 N)"
    assert a.loaded_fraction("right") == pytest.approx(on.mean())


def _plate(n: int, F: np.ndarray, M: np.ndarray, corners: np.ndarray, rate: float = 1000.0):
    return ForcePlate(0, 2, np.arange(n) / rate, F, M, np.full((n, 3), np.nan), np.zeros((n, 3)),
                      corners, corners.mean(axis=0), np.zeros(3), rate)


def test_contact_of_both_feet_goes_to_no_foot_and_offsets_are_zeroed() -> None:
    n, rate = 2000, 1000.0
    corners = np.array([[0.6, 0.0, -0.2], [0.0, 0.0, -0.2], [0.0, 0.0, 0.2], [0.6, 0.0, 0.2]])
    t = np.arange(n) / rate
    on = (t > 0.5) & (t < 1.5)
    F = np.zeros((n, 3))
    F[:, 1] = -15.0 + 600.0 * on  # a -15 N offset
    M = np.zeros((n, 3))
    # the feet: right heel on the plate's centre line at x = 0.1, the left at x = 0.5; both
    # far away (x = 3) before 0.3 s and after 1.7 s
    tm = np.arange(0, n, 10) / rate
    near = (tm > 0.3) & (tm < 1.7)
    pos = np.zeros((tm.size, 2, 3))
    pos[:, 0] = np.where(near[:, None], [0.1, 0.03, 0.0], [3.0, 0.03, 0.0])
    pos[:, 1] = np.where(near[:, None], [0.5, 0.03, 0.0], [3.0, 0.03, 0.5])
    # the CoP (at the centre, x = 0.3) moves from the right heel to the left heel
    M[:, 2] = 0.0
    moving = np.clip((t - 0.5), 0.0, 1.0)
    x_cop = 0.15 + 0.3 * moving
    M[:, 2] = -(x_cop - 0.3) * F[:, 1] * on  # about the centre: M_z = -(x - c_x) F_y
    mk = MarkerData(("RHEE", "LHEE"), tm, pos, "m", 100.0, "feet.trc")
    L = ground_loads([_plate(n, F, M, corners)], LabAxes(np.eye(3)), mk)
    p = L.plates[0]
    assert p.zero_reason.startswith("offset -15.0 N vertical (15.0 N in all) subtracted")
    (c,) = p.contacts
    assert c.foot == ""
    assert c.reason.startswith("both feet on the plate (the ")
    assert L.loaded_fraction("right") == 0.0 and L.loaded_fraction("left") == 0.0
    assert "went to no foot" in L.notes[-1]
    # without zeroing the offset stays: 585 N while loaded
    L2 = ground_loads([_plate(n, F, M, corners)], LabAxes(np.eye(3)), mk, zero="none")
    assert L2.plates[0].zero_reason == "none (as recorded)"


def test_options_are_checked() -> None:
    with pytest.raises(InputError) as e:
        ground_loads([], LabAxes(np.eye(3)), MarkerData((), [], np.zeros((0, 0, 3)), "m", 1.0),
                     threshold=-1.0)
    assert str(e.value) == "plate threshold = -1.0 N must be finite and > 0 (default 20)"
    with pytest.raises(InputError) as e:
        ground_loads([], LabAxes(np.eye(3)), MarkerData((), [], np.zeros((0, 0, 3)), "m", 1.0),
                     sign="up")
    assert str(e.value) == "plate sign 'up'; valid are: auto, reaction, load"


def test_a_plate_sign_the_data_contradict_is_refused(files) -> None:
    """The channels hold the reaction: forcing 'load' would turn every contact into a pull
    (zero loads, exit 0 before); refused in one line naming the plate and the fix. The sign
    the data agree with is taken as given."""
    from limb.errors import DataFileError

    with pytest.raises(DataFileError) as err:
        _loads(files["zup"], Z_UP, sign="load")
    msg = str(err.value)
    assert msg.startswith("force plate 1: plate sign 'load' makes its loaded force point down (")
    assert msg.endswith("drop the plate sign (auto) or give 'reaction'") and "\n" not in msg
    a = _loads(files["zup"], Z_UP, sign="reaction")
    assert a.loaded["right"].any() and a.loaded["left"].any()


@pytest.mark.parametrize("order", [(3, 2, 1, 0), (1, 2, 3, 0), (2, 3, 0, 1)])
def test_a_plate_whose_corners_are_misordered_gives_no_contact(syn, tmp_path, order) -> None:
    # the corners reversed or shifted by one: ezc3d's plate axes are flipped or turned, the
    # centre of pressure mirrored or rotated away from the foot (walking2: knee peak +51 % and
    # +102 %, no warning); now the plate's contacts are left to no foot, said why
    write(tmp_path / "good.c3d", syn)
    good = _loads(tmp_path / "good.c3d", Z_UP)
    assert all(not c.reason for p in good.plates for c in p.contacts)
    path = tmp_path / "bad.c3d"
    write(path, syn, corner_order=order)
    bad = _loads(path, Z_UP)
    (c1,) = bad.plates[0].contacts
    assert c1.foot == ""
    assert re.fullmatch(
        r"the centre of pressure lies 0\.\d{3} m from the nearest foot marker \(median\), "
        r"0\.\d{3} m with the plate's axes (flipped|turned) [a-z0-9 ]+: its FORCE_PLATFORM:CORNERS "
        r"are probably listed in another order, or a channel's polarity is reversed; check the "
        r"plate's parameters", c1.reason), c1.reason
    assert not bad.loaded["right"].any()
    (c2,) = bad.plates[1].contacts  # the other plate is as it was
    assert c2.foot == "left" and not c2.reason


def test_moment_channels_in_another_unit_than_ezc3d_assumes_are_refused(syn, tmp_path) -> None:
    # channels in N m, labelled so, under POINT:UNITS mm: ezc3d read them as N mm and the
    # centre of pressure collapsed to the plate's centre (walking2: knee off by 1612 N)
    path = tmp_path / "nm.c3d"
    write(path, syn, moment_unit="Nm")
    with pytest.raises(DataFileError, match=r"nm\.c3d \(force plate 1\): moment channel 'Mx1' "
                       r"is in 'Nm' \(ANALOG:UNITS\) but ezc3d reads the plate's moments in "
                       r"'Nmm' \(from POINT:UNITS 'mm'\): .*their ANALOG:SCALE x 1000, and "
                       r"ANALOG:UNITS\); else correct POINT:UNITS \(read_c3d's point_units\)$"):
        read_c3d(path)


def test_a_c3d_in_cm_reads_as_the_same_loads(syn, tmp_path) -> None:
    # POINT:UNITS cm (moments in N cm): refused as an "unknown moment unit 'Ncm'" before
    write(tmp_path / "mm.c3d", syn)
    write(tmp_path / "cm.c3d", syn, point_unit="cm")
    a, b = _loads(tmp_path / "mm.c3d", Z_UP), _loads(tmp_path / "cm.c3d", Z_UP)
    for foot in ("right", "left"):
        for x, y in ((a.feet[foot].force, b.feet[foot].force),
                     (a.feet[foot].point, b.feet[foot].point),
                     (a.feet[foot].moment, b.feet[foot].moment)):
            np.testing.assert_allclose(x, y, atol=2e-3)
