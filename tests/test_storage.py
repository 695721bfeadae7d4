from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from limb.errors import DataFileError, InputError, UnknownNameError
from limb.io.storage import Storage, read_storage, read_table, write_storage

FIX = Path(__file__).parent / "fixtures" / "subject01"


def _write(tmp_path: Path, text: str, name: str = "t.sto") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# ---------------------------------------------------------------- real subject01 files


def test_read_subject01_ik_mot() -> None:
    st = read_storage(FIX / "subject01_walk1_ik.mot")
    assert st.name == "Coordinates"
    assert st.data.shape == (211, 23)
    assert st.labels[0] == "pelvis_tilt" and st.labels[-1] == "lumbar_rotation"
    assert st.in_degrees is True
    assert st.header["nRows"] == "211"
    assert "Angles are in degrees." in st.comments
    # first row, read from the text: 0.50000000 ... hip_flexion_r 19.18693645,
    # knee_angle_r -19.85408256
    assert st.time[0] == 0.5
    assert st.column("hip_flexion_r")[0] == 19.18693645
    assert st.column("knee_angle_r")[0] == -19.85408256
    assert st.time[-1] == 4.0
    assert np.all(np.diff(st.time) > 0)


def test_read_subject01_grf_mot_with_trailing_tabs() -> None:
    st = read_storage(FIX / "subject01_walk1_grf.mot")
    assert st.name == "subject01_walk1_grf.mot"
    assert st.data.shape == (1501, 18)
    assert "1_ground_torque_z" in st.labels
    # first row: 0  101.5119767  745.4661142 ... last entry 6.88030347
    assert st.column("ground_force_vy")[0] == 745.4661142
    assert st.column("1_ground_torque_z")[0] == 6.88030347
    assert st.column("ground_force_py")[0] == -0.0075
    assert st.time[-1] == 2.5


def test_read_subject01_inverse_dynamics_sto() -> None:
    st = read_storage(FIX / "InverseDynamicsOutput.sto")
    assert st.name == "Inverse Dynamics"
    assert st.data.shape == (73, 23)
    assert st.in_degrees is False
    assert st.time[0] == 0.39999934
    assert st.column("knee_angle_r_moment")[0] == 21.14172236
    assert st.column("hip_flexion_r_moment")[0] == 35.67454489


# ---------------------------------------------------------------- formats


def test_write_read_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    t = np.arange(50) / 100.0
    d = rng.normal(size=(50, 3)) * [1.0, 1e-6, 1e5]
    d[3, 1] = np.nan
    p = tmp_path / "out.sto"
    write_storage(p, ["a", "b", "c"], t, d, name="test", in_degrees=True, comments=["hello x"])
    text = p.read_text().splitlines()
    assert text[:7] == [
        "test",
        "version=1",
        "nRows=50",
        "nColumns=4",
        "inDegrees=yes",
        "hello x",
        "endheader",
    ]
    assert text[7] == "time\ta\tb\tc"
    st = read_storage(p)
    assert st.labels == ("a", "b", "c") and st.in_degrees and st.comments == ("hello x",)
    np.testing.assert_allclose(st.time, t, rtol=1e-10, atol=0)
    assert math.isnan(st.data[3, 1])
    np.testing.assert_allclose(st.data, d, rtol=1e-9, atol=0)
    # values with at most 10 significant digits come back bit for bit
    q = np.round(d, 4)
    write_storage(p, ["a", "b", "c"], t, q)
    back = read_storage(p)
    assert np.array_equal(back.data, q, equal_nan=True)
    assert back.in_degrees is False


def test_old_opensim_header_without_version(tmp_path: Path) -> None:
    p = _write(
        tmp_path,
        "name walk_ik\ndatacolumns 3\ndatarows 2\nrange 0.0 0.1\nendheader\n"
        "time knee_angle_r hip_flexion_r\n0.0 -10.0 5.0\n0.1 -12.5 6.0\n",
        "old.mot",
    )
    st = read_storage(p)
    assert st.name == "walk_ik"
    assert st.labels == ("knee_angle_r", "hip_flexion_r")
    assert st.in_degrees is True  # SIMM motion files are in degrees
    assert st.header["range"] == "0.0 0.1"
    assert st.column("knee_angle_r").tolist() == [-10.0, -12.5]


def test_headerless_version_with_nrows_and_padded_labels(tmp_path: Path) -> None:
    # the style of OpenSim 3.x / CEINMS output: no version line, labels padded, trailing tab
    p = _write(
        tmp_path,
        "Normalized EMG\nnRows=2\nnColumns=3\n\nendheader\n"
        "time\t  soleus_r\t tib_ant_r\t\n0\t 0.1\t 0.2\t\n0.01\t 0.3\t nan\t\n",
    )
    st = read_storage(p)
    assert st.labels == ("soleus_r", "tib_ant_r")
    assert st.in_degrees is False
    assert st.column("soleus_r").tolist() == [0.1, 0.3]
    assert math.isnan(st.column("tib_ant_r")[1])


def test_empty_tab_field_is_nan(tmp_path: Path) -> None:
    p = _write(tmp_path, "x\nendheader\ntime\ta\tb\n0\t\t2\n1\t3\t4\n")
    st = read_storage(p)
    assert math.isnan(st.data[0, 0]) and st.data[0, 1] == 2.0


# ---------------------------------------------------------------- errors


def test_missing_endheader(tmp_path: Path) -> None:
    p = _write(tmp_path, "x\nversion=1\ntime\ta\n0\t1\n")
    with pytest.raises(DataFileError) as e:
        read_storage(p)
    assert str(e.value) == (
        f"{p}: no 'endheader' line in 4 lines; an OpenSim storage file has a header ending "
        "with a line 'endheader'"
    )


def test_bad_value_names_file_line_and_column(tmp_path: Path) -> None:
    p = _write(tmp_path, "x\nendheader\ntime\ta\tb\n0\t1\t2\n0.1\t1\tabc\n")
    with pytest.raises(DataFileError) as e:
        read_storage(p)
    assert str(e.value) == f"{p}:5: value 'abc' in column 'b' is not a number"


def test_row_length_mismatch(tmp_path: Path) -> None:
    p = _write(tmp_path, "x\nendheader\ntime\ta\tb\n0\t1\t2\n0.1\t1\n")
    with pytest.raises(DataFileError) as e:
        read_storage(p)
    assert str(e.value) == f"{p}:5: row has 2 values but the label row has 3 columns"


def test_non_monotonic_time(tmp_path: Path) -> None:
    p = _write(tmp_path, "x\nendheader\ntime\ta\n0\t1\n0.2\t1\n0.1\t1\n")
    with pytest.raises(DataFileError) as e:
        read_storage(p)
    assert str(e.value) == (
        f"{p}:6: time 0.1 s does not increase (previous row 0.2 s); times must increase strictly"
    )


def test_row_and_column_counts_checked(tmp_path: Path) -> None:
    p = _write(tmp_path, "x\nnRows=3\nnColumns=2\nendheader\ntime\ta\n0\t1\n0.1\t1\n")
    with pytest.raises(DataFileError) as e:
        read_storage(p)
    assert str(e.value) == f"{p}: header says nRows=3 but the file has 2 data rows (truncated?)"
    p = _write(tmp_path, "x\nnColumns=3\nendheader\ntime\ta\n0\t1\n")
    with pytest.raises(DataFileError, match=r"t\.sto:4: header says nColumns=3 but the label"):
        read_storage(p)


def test_missing_file_and_extension(tmp_path: Path) -> None:
    with pytest.raises(DataFileError, match="nope.sto: file not found$"):
        read_storage(tmp_path / "nope.sto")
    with pytest.raises(DataFileError) as e:
        read_table(tmp_path / "a.xlsx")
    assert str(e.value).endswith(
        "unsupported table extension '.xlsx'; supported extensions are: .sto, .mot, .csv"
    )


def test_write_rejects_bad_input(tmp_path: Path) -> None:
    p = tmp_path / "w.sto"
    with pytest.raises(InputError, match=r"^write_storage: data shape \(2, 2\) does not match"):
        write_storage(p, ["a"], [0.0, 1.0], np.zeros((2, 2)))
    with pytest.raises(InputError, match="time must increase strictly"):
        write_storage(p, ["a"], [0.0, 0.0], np.zeros((2, 1)))
    with pytest.raises(InputError, match="'a b' must be non-empty, without whitespace"):
        write_storage(p, ["a b"], [0.0], np.zeros((1, 1)))
    with pytest.raises(InputError, match="starts with the OpenSim header keyword 'nRows'"):
        write_storage(p, ["a"], [0.0], np.zeros((1, 1)), comments=["nRows=3"])
    assert not p.exists()


# ---------------------------------------------------------------- Storage methods


def _small() -> Storage:
    t = np.array([0.0, 0.1, 0.2, 0.3])
    d = np.arange(12.0).reshape(4, 3)
    return Storage("s", ("a", "b", "c"), t, d, False, {})


def test_column_has_select_slice() -> None:
    st = _small()
    assert st.has("b") and not st.has("time")
    assert st.column("c").tolist() == [2.0, 5.0, 8.0, 11.0]
    with pytest.raises(UnknownNameError) as e:
        st.column("z")
    assert str(e.value) == "unknown column 'z'; valid columns are: a, b, c"
    sel = st.select(["c", "a"])
    assert sel.labels == ("c", "a")
    assert sel.data[:, 0].tolist() == st.column("c").tolist()
    sl = st.slice_time(0.05, 0.2)
    assert sl.time.tolist() == [0.1, 0.2]
    assert sl.column("a").tolist() == [3.0, 6.0]
    with pytest.raises(InputError) as e2:
        st.slice_time(1.0, 2.0)
    assert str(e2.value) == "slice_time: no sample in [1, 2] s; the table covers [0, 0.3] s"
    with pytest.raises(InputError, match=r"^slice_time: t0 = 2 s must be <= t1 = 1 s$"):
        st.slice_time(2.0, 1.0)


def test_storage_arrays_are_read_only_and_validated() -> None:
    st = _small()
    with pytest.raises(ValueError):
        st.data[0, 0] = 1.0
    with pytest.raises(InputError, match="does not match"):
        Storage("s", ("a",), np.zeros(3), np.zeros((3, 2)), False, {})
    with pytest.raises(InputError, match="repeated: a"):
        Storage("s", ("a", "a"), np.zeros(3), np.zeros((3, 2)), False, {})


def test_read_table_dispatch(tmp_path: Path) -> None:
    p = tmp_path / "x.mot"
    write_storage(p, ["a"], [0.0, 1.0], [[1.0], [2.0]])
    assert read_table(p).column("a").tolist() == [1.0, 2.0]
    c = tmp_path / "x.csv"
    c.write_text("time,a\n0,1\n1,2\n")
    assert read_table(c).column("a").tolist() == [1.0, 2.0]


@pytest.mark.parametrize("head, words", [
    (b"MATLAB 7.3 MAT-file, Platform: PCWIN64" + b"\0" * 600 + b"\x89HDF\r\n\x1a\n",
     "but a MATLAB .mat file: read a dynamometer recording with "
     "limb.ankle.dynamometer.read_channels"),
    (b"\x02\x50" + b"\0" * 510, "but a C3D file: import it with 'limb lab import'"),
    (b"\x00\x01\x02\x03" * 64, "but a binary file"),
])
def test_a_binary_file_given_as_a_table_says_what_it_is(tmp_path: Path, head: bytes,
                                                        words: str) -> None:
    """A MATLAB v7.3 (HDF5) file read as a storage file said "no 'endheader' line in 7600
    lines"; a binary file is now named for what it is, with where limb reads it."""
    f = tmp_path / "trial.sto"
    f.write_bytes(head)
    with pytest.raises(DataFileError) as exc:
        read_storage(f)
    assert str(exc.value).startswith(f"{f}: not a text table (.sto, .mot, .csv, .trc) {words}")


def test_first_column_must_be_time(tmp_path: Path) -> None:
    # frame numbers (or milliseconds) in a first column named otherwise were read as seconds
    p = _write(tmp_path, "x\nendheader\nframe\ta\n1\t0.1\n2\t0.2\n", "f.mot")
    with pytest.raises(DataFileError, match=r"f\.mot:3: the first column is 'frame', not "
                       r"'time'.*labelled 'time'$"):
        read_storage(p)
    assert read_storage(_write(tmp_path, "x\nendheader\nTime\ta\n0\t1\n1\t2\n")).labels == ("a",)


def test_comma_separated_storage_says_so(tmp_path: Path) -> None:
    p = _write(tmp_path, "x\nnColumns=2\nendheader\ntime,a\n0,1\n", "c.mot")
    with pytest.raises(DataFileError, match=r"c\.mot:4: the column labels are separated by "
                       r"commas .*name it \.csv"):
        read_storage(p)


def test_comment_row_after_labels_says_so(tmp_path: Path) -> None:
    p = _write(tmp_path, "x\nendheader\ntime\ta\tb\n# note here\n0\t1\t2\n")
    with pytest.raises(DataFileError, match=r"t\.sto:4: a comment line \('#'\) after the column "
                       "labels; a storage file has only numbers there: delete the line$"):
        read_storage(p)


def test_repeated_label_names_the_file(tmp_path: Path) -> None:
    p = _write(tmp_path, "x\nendheader\ntime\ta\ta\n0\t1\t2\n")
    with pytest.raises(InputError, match=r"t\.sto: Storage labels must be unique; repeated: a: "
                       "rename or drop"):
        read_storage(p)


@pytest.mark.parametrize("key", ["indegrees", "InDegrees", "INDEGREES"])
def test_in_degrees_key_any_case(tmp_path: Path, key: str) -> None:
    p = _write(tmp_path, f"x\n{key}=yes\nendheader\ntime\ta\n0\t1\n", "d.sto")
    st = read_storage(p)
    assert st.in_degrees and st.header["inDegrees"] == "yes"
    p = _write(tmp_path, f"x\n{key}=no\nendheader\ntime\ta\n0\t1\n", "d.mot")
    assert not read_storage(p).in_degrees


def test_times_are_written_exactly(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """ux14 2: times written with 10 significant digits collapsed a lab clock's epoch times
    (1001 rows to 26 distinct times) and rounded an LSL clock's to 10 ms."""
    import numpy as np

    from limb.io.storage import read_csv, write_csv, write_storage

    for t in (1.7e9 + np.arange(1001) * 1e-3, 1e7 + np.arange(200) * 1e-3 + 1.234567e-4):
        for w, r, name in ((write_storage, read_storage, "a.sto"), (write_csv, read_csv, "a.csv")):
            p = tmp_path / name
            w(p, ["x"], t, np.zeros((t.size, 1)))
            assert np.array_equal(r(p).time, t)


# ---------------------------------------------------------------- the fast row reader


@pytest.mark.parametrize("body", [
    "0\t1.5\t-2e-3\n0.001\tnan\tinf\n0.002\t-0\t1e300\n",  # tabs, nan, inf, -0
    "0 1.5 -2e-3\n0.001   nan  inf\n0.002 -0 1e300\n",  # whitespace
    " 0 \t 1.5\t-2e-3 \n0.001\t+7\t.5\n",  # padded fields
    "0\t\t2\n0.001\t3\t4\n",  # an empty field: NaN (the loop)
    "0\t1\t2\t\n0.001\t3\t4\t\n",  # trailing tabs (OpenSim's grf files)
    "0\t1_0\t2\n0.001\t3\t4\n",  # a number float reads and numpy does not
    "0\t1\t2\n\n0.001\t3\t4\n",  # a blank line among the rows
    "0 1 2\n0.001\t3\t4\n",  # tabs after a row without
])
def test_the_fast_reader_gives_the_row_loops_table(tmp_path, monkeypatch, body) -> None:  # type: ignore[no-untyped-def]
    """numpy's reader (a million rows: 1.0 against 6.7 s) serves what it reads exactly as
    the row loop; what it cannot read goes to the loop, whose results stand."""
    import limb.io.storage as storage

    p = _write(tmp_path, "x\nendheader\ntime\ta\tb\n" + body)
    fast = read_storage(p)
    monkeypatch.setattr(storage, "_fast_rows", lambda *a: None)
    slow = read_storage(p)
    assert np.array_equal(fast.data, slow.data, equal_nan=True)
    assert np.array_equal(np.signbit(fast.data), np.signbit(slow.data))
    assert fast.labels == slow.labels


def test_the_fast_reader_serves_a_plain_file_and_the_errors_stay_the_loops(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import limb.io.storage as storage

    lines = ["x", "endheader", "time\ta\tb", "0\t1\t2", "0.1\t3\t4"]
    assert storage._fast_rows(lines, 3, 3) is not None
    assert storage._fast_rows(lines, 3, 4) is None  # another row length: the loop says it
    assert storage._fast_rows(lines + ["0.2\t1\tabc"], 3, 3) is None
    # a blank line before a bad time: the loop's line number (7), not the row's index
    p = _write(tmp_path, "x\nendheader\ntime\ta\n0\t1\n\n0.2\t1\n0.1\t1\n")
    with pytest.raises(DataFileError) as e:
        read_storage(p)
    assert str(e.value) == (
        f"{p}:7: time 0.1 s does not increase (previous row 0.2 s); times must increase strictly"
    )
