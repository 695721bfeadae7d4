from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from limb.conventions import COORDINATES
from limb.errors import DataFileError, InputError
from limb.io.coordinates import (
    coordinates_from_storage,
    coordinates_to_opensim,
    write_coordinates_mot,
)
from limb.io.storage import Storage, read_storage

FIX = Path(__file__).parent / "fixtures" / "subject01"


def test_subject01_ik_first_row() -> None:
    st = read_storage(FIX / "subject01_walk1_ik.mot")
    q = coordinates_from_storage(st)
    assert q.shape == (211, 6)
    d = math.pi / 180.0
    # first row of the text: hip_flexion_r 19.18693645, hip_adduction_r -4.91109893,
    # hip_rotation_r -13.07686087, knee_angle_r -19.85408256, ankle_angle_r 1.70327087,
    # subtalar_angle_r 5.04338320 (degrees)
    expected = np.array(
        [19.18693645, -4.91109893, -13.07686087, 19.85408256, 1.70327087, 5.04338320]
    )
    np.testing.assert_allclose(q[0], expected * d, rtol=1e-15)
    assert q[0, COORDINATES.index("knee_flexion")] > 0  # flexed knee is positive in limb


def test_limb_names_in_radians_and_missing_zero() -> None:
    t = np.array([0.0, 0.1])
    st = Storage("x", ("knee_flexion", "hip_flexion"), t, [[0.5, 0.1], [0.6, np.nan]], False, {})
    q = coordinates_from_storage(st, missing="zero")
    assert q[:, 3].tolist() == [0.5, 0.6]
    assert q[0, 0] == 0.1 and math.isnan(q[1, 0])
    assert np.all(q[:, [1, 2, 4, 5]] == 0.0)


def test_missing_error_lists_expected_and_present() -> None:
    st = Storage("f", ("knee_angle_r", "pelvis_tx"), [0.0], [[1.0, 2.0]], True, {}, source="a.mot")
    with pytest.raises(DataFileError) as e:
        coordinates_from_storage(st)
    msg = str(e.value)
    assert msg.startswith(
        "a.mot: missing coordinate columns: hip_flexion_r (or hip_flexion), hip_adduction_r "
        "(or hip_adduction), hip_rotation_r (or hip_rotation), ankle_angle_r (or "
        "ankle_dorsiflexion), subtalar_angle_r (or subtalar_inversion); expected: hip_flexion_r"
    )
    assert msg.endswith("; the file has: knee_angle_r, pelvis_tx")


def test_both_names_refused() -> None:
    st = Storage("f", ("knee_angle_r", "knee_flexion"), [0.0], [[-1.0, 1.0]], False, {})
    with pytest.raises(DataFileError, match="has both 'knee_angle_r' \\(OpenSim\\) and"):
        coordinates_from_storage(st, missing="zero")


def test_round_trip_through_mot(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform(-1.0, 1.0, size=(20, 6))
    t = np.arange(20) * 0.01
    labels, deg = coordinates_to_opensim(q)
    assert labels == (
        "hip_flexion_r",
        "hip_adduction_r",
        "hip_rotation_r",
        "knee_angle_r",
        "ankle_angle_r",
        "subtalar_angle_r",
    )
    np.testing.assert_allclose(deg[:, 3], -np.degrees(q[:, 3]), rtol=1e-15)
    p = tmp_path / "q.mot"
    write_coordinates_mot(p, t, q)
    st = read_storage(p)
    assert st.in_degrees and st.labels == labels
    np.testing.assert_allclose(coordinates_from_storage(st), q, rtol=1e-9, atol=1e-12)
    _, one = coordinates_to_opensim(q[0])
    assert one.shape == (1, 6)
    with pytest.raises(InputError, match=r"got shape \(3,\)$"):
        coordinates_to_opensim(np.zeros(3))


def test_a_knee_angle_of_the_other_sign_is_refused() -> None:
    # knee_angle_r positive in flexion: most samples out of range under other reasons, 30
    # left unflagged up to 218 N off (ux10 8); now the trial is refused, naming the sign
    from limb.errors import DataFileError
    from limb.io.coordinates import check_angle_units
    from limb.io.storage import Storage

    t = np.arange(100) / 100.0
    knee = 60.0 * np.sin(np.pi * t) ** 2  # 0..60 deg, flexion positive
    st = Storage("x", ("knee_angle_r",), t, knee[:, None], True, {}, source="ik.mot")
    with pytest.raises(DataFileError, match=r"^ik\.mot: knee_angle_r is hyperextended beyond 10 "
                       r"deg in \d+ % of the samples \(peak \+60 deg\): knee_angle_r is negative "
                       r"in flexion \(OpenSim's sign\); negate the column"):
        check_angle_units(st)
    assert check_angle_units(Storage("x", ("knee_angle_r",), t, -knee[:, None], True, {})) is None
    limb_sign = Storage("x", ("knee_flexion",), t, -np.radians(knee)[:, None], False, {})
    with pytest.raises(DataFileError, match=r"knee_flexion is hyperextended .* positive in "
                       "flexion"):
        check_angle_units(limb_sign)


def test_a_file_of_mixed_units_is_refused() -> None:
    """ux18 13: every angle in radians but pelvis_tilt in degrees, under inDegrees=yes,
    defeated the all-angles rule (the knee contact came out at 6 BW). walk36 (degrees) and
    quiet standing in degrees pass."""
    from limb.errors import DataFileError
    from limb.io.coordinates import check_angle_units
    from limb.io.storage import Storage, read_storage

    w36 = read_storage(Path(__file__).resolve().parents[1] / "limb" / "data"
                       / "ceinmsrt_subj06" / "walk36" / "ik.sto")
    assert check_angle_units(w36) is None
    d = w36.data.copy()
    for j, c in enumerate(w36.labels):
        if c.endswith(("_angle_r", "_flexion_r", "_adduction_r", "_rotation_r")):
            d[:, j] = np.radians(d[:, j])
    mixed = Storage("x", w36.labels, w36.time, d, True, {}, source="ik.sto")
    knee = d[:, w36.labels.index("knee_angle_r")]
    tilt = w36.column("pelvis_tilt")
    peak = tilt.max() if tilt.max() > -tilt.min() else tilt.min()
    with pytest.raises(DataFileError) as e:
        check_angle_units(mixed)
    msg = str(e.value)
    assert msg.startswith("ik.sto: inDegrees=yes but the leg's angles lie within +-3.20 (")
    assert f"pelvis_tilt reaches {peak:.4g} (degrees): a file of mixed units?" in msg
    assert abs(knee).max() < 3.2
    # quiet standing in degrees: leg angles within a degree or two, the pelvis beyond
    t = np.arange(200) / 100.0
    cols = ("pelvis_tilt", "hip_flexion_r", "knee_angle_r", "ankle_angle_r")
    quiet = np.column_stack([-8.0 + 0.2 * np.sin(t), 2.0 + 0.4 * np.sin(t),
                             -1.0 - 0.4 * np.sin(t), 1.5 + 0.3 * np.sin(t)])
    assert check_angle_units(Storage("x", cols, t, quiet, True, {})) is None
