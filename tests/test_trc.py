from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from limb.errors import DataFileError, InputError, UnknownNameError
from limb.io.trc import MarkerData, read_trc, write_trc

FIX = Path(__file__).parent / "fixtures" / "subject01"


def test_read_subject01_walk() -> None:
    m = read_trc(FIX / "subject01_walk1.trc")
    assert m.positions.shape == (151, 41, 3)
    assert m.units == "mm" and m.rate == 60.0
    assert m.names[:3] == ("R.ASIS", "L.ASIS", "V.Sacral") and m.names[-1] == "Top.Head"
    # first data row of the text: 1  0.000000  617.247620  1055.275020  170.781980 ...
    np.testing.assert_allclose(
        m.marker("R.ASIS")[0], [0.61724762, 1.05527502, 0.17078198], rtol=1e-15
    )
    assert m.time[0] == 0.0 and m.time[1] == 0.017
    assert not np.any(np.isnan(m.positions))


def test_read_subject01_static() -> None:
    m = read_trc(FIX / "subject01_static.trc")
    assert m.positions.shape == (300, 49, 3)
    assert "R.Knee.Lat" in m.names
    # first row: 1  0.000000  608.664310  1072.713130  157.442150
    np.testing.assert_allclose(
        m.marker("R.ASIS")[0], [0.60866431, 1.07271313, 0.15744215], rtol=1e-15
    )


@pytest.mark.parametrize("units", ["mm", "cm", "m"])
def test_write_read_round_trip_with_missing(tmp_path: Path, units: str) -> None:
    rng = np.random.default_rng(0)
    pos = rng.uniform(-1.0, 1.0, size=(10, 3, 3))
    pos[4, 1, :] = np.nan
    t = np.arange(10) / 100.0
    p = tmp_path / "m.trc"
    write_trc(p, ["A", "B", "C"], t, pos, units=units)
    m = read_trc(p)
    assert m.names == ("A", "B", "C") and m.units == units
    assert m.rate == pytest.approx(100.0)
    np.testing.assert_allclose(m.positions, pos, rtol=1e-9, atol=1e-12)
    assert np.isnan(m.positions[4, 1]).all() and not np.isnan(m.positions[4, 0]).any()


def _trc(
    tmp_path: Path,
    units: str = "mm",
    rows: str = "1\t0\t1\t2\t3\n2\t0.1\t4\t5\t6\n",
    n_frames: int = 2,
) -> Path:
    p = tmp_path / "x.trc"
    p.write_text(
        "PathFileType\t4\t(X/Y/Z)\tx.trc\n"
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n"
        f"10\t10\t{n_frames}\t1\t{units}\n"
        "Frame#\tTime\tM\n\t\tX1\tY1\tZ1\n\n" + rows
    )
    return p


def test_units_and_short_rows(tmp_path: Path) -> None:
    m = read_trc(_trc(tmp_path, "cm", rows="1\t0\t1\t2\t3\n2\t0.1\t4\n"))
    assert m.marker("M")[0].tolist() == [0.01, 0.02, 0.03]
    assert m.marker("M")[1, 0] == 0.04 and math.isnan(m.marker("M")[1, 2])
    p = _trc(tmp_path, "inch")
    with pytest.raises(DataFileError) as e:
        read_trc(p)
    assert str(e.value) == f"{p}:3: unknown length unit 'inch'; valid units are: mm, cm, m"


def test_errors(tmp_path: Path) -> None:
    p = _trc(tmp_path, rows="1\t0\t1\tx\t3\n2\t0.1\t4\t5\t6\n")
    with pytest.raises(DataFileError) as e:
        read_trc(p)
    assert str(e.value) == f"{p}:7: value 'x' (M Y) is not a number"
    p = _trc(tmp_path, n_frames=3)
    with pytest.raises(DataFileError) as e:
        read_trc(p)
    assert str(e.value) == f"{p}: header says NumFrames=3 but the file has 2 frames (truncated?)"
    p = _trc(tmp_path, rows="1\t0.1\t1\t2\t3\n2\t0.1\t4\t5\t6\n")
    with pytest.raises(DataFileError, match=r"x\.trc:8: time 0\.1 s does not increase"):
        read_trc(p)
    p.write_text("hello\n")
    with pytest.raises(DataFileError, match=r"x\.trc:1: not a \.trc file"):
        read_trc(p)


def test_marker_and_require_messages() -> None:
    m = MarkerData(("A", "B"), [0.0], np.zeros((1, 2, 3)), "m", 100.0, source="s.trc")
    with pytest.raises(UnknownNameError) as e:
        m.marker("C")
    assert str(e.value) == "unknown marker 'C'; valid markers are: A, B"
    m.require(["B", "A"])
    with pytest.raises(DataFileError) as e2:
        m.require(["A", "C", "D"])
    assert str(e2.value) == ("s.trc: missing markers: C, D; expected: A, C, D; the file has: A, B")
    assert m.select(["B"]).names == ("B",)
    with pytest.raises(InputError, match="does not match"):
        MarkerData(("A",), [0.0, 1.0], np.zeros((2, 2, 3)), "m", 1.0)


def test_a_marker_at_the_origin_is_missing_and_the_time_must_match_the_data_rate(tmp_path) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    # (0, 0, 0) is how exporters write a lost marker: it was read as a position at the lab's
    # origin (IK angles up to 23 deg off, unflagged); a Time in ms was read as seconds
    names = ["A", "B"]
    t = np.arange(5) / 100.0
    P = np.ones((5, 2, 3))
    P[2, 1] = 0.0
    p = tmp_path / "m.trc"
    write_trc(p, names, t, P)
    got = read_trc(p)
    assert np.isnan(got.positions[2, 1]).all() and np.isfinite(got.positions[2, 0]).all()
    assert np.isfinite(np.delete(got.positions, 2, axis=0)).all()
    text = p.read_text().splitlines()
    for i in range(5, len(text)):
        f = text[i].split("\t")
        if len(f) > 2:
            f[1] = f"{float(f[1]) * 1000:g}"
            text[i] = "\t".join(f)
    p.write_text("\n".join(text) + "\n")
    with pytest.raises(DataFileError, match=r"m\.trc: the Time column steps 10 s but DataRate = "
                       r"100 Hz steps 0\.01 s: .*give the Time in seconds and DataRate in Hz$"):
        read_trc(p)
