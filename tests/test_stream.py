"""limb stream over a real Lab Streaming Layer on this machine: a replay outlet
(``limb stream --replay``), the ``limb stream`` process, and this test's inlet; every input
sample answered exactly once, in order, with the forces a Session gives offline.

LSL runs with ``--local`` (discovery on 127.0.0.1 only, IPv4); every wait has a timeout."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from limb.errors import DataFileError

ROOT = Path(__file__).resolve().parents[1]
SQUAT = ROOT / "limb" / "data" / "squat"
RATE, N = 200.0, 300


def _spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with open(log, "wb") as f:
        return subprocess.Popen([sys.executable, "-m", "limb.cli", "stream", "--local", *args],
                                stdout=f, stderr=subprocess.STDOUT, env=env, cwd=ROOT)


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        try:
            p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)


def test_replay_and_stream_answer_every_sample_once_in_order(tmp_path) -> None:
    pytest.importorskip("pylsl")
    from limb.app.stream import lsl, output_channels, read_replay
    from limb.model import LimbModel
    from online.session import Session

    tag = uuid.uuid4().hex[:8]
    src, dst = f"limb-test-in-{tag}", f"limb-test-out-{tag}"
    stamps = tmp_path / "replay.csv"
    procs = [
        _spawn(["--replay", str(SQUAT / "squat_6kg_ik.mot"), "--external-loads",
                str(SQUAT / "squat_6kg_loads.mot"), "--out", src, "--rate", str(RATE),
                "--samples", str(N), "--timestamps", str(stamps), "--wait", "90"],
               tmp_path / "replay.log"),
        _spawn(["--in", src, "--out", dst, "--samples", str(N), "--wait", "90",
                "--idle-timeout", "30"], tmp_path / "stream.log"),
    ]
    try:
        pylsl = lsl(local=True)
        found = pylsl.resolve_byprop("name", dst, 1, 90.0)
        assert found, (tmp_path / "stream.log").read_text()
        inlet = pylsl.StreamInlet(found[0], processing_flags=pylsl.proc_clocksync,
                                  as_numpy=True)
        info = inlet.info(timeout=30.0)
        inlet.time_correction(timeout=30.0)
        inlet.open_stream(timeout=30.0)
        rows, stamps_out = [], []
        deadline = time.monotonic() + 90.0
        while len(rows) < N and time.monotonic() < deadline:
            x, ts = inlet.pull_sample(timeout=1.0)
            if ts is not None:
                rows.append(np.array(x))
                stamps_out.append(ts)
        extra, _ = inlet.pull_sample(timeout=2.0)  # nothing after the last answer
    finally:
        _stop(procs)
    logs = (tmp_path / "replay.log").read_text() + (tmp_path / "stream.log").read_text()
    assert [p.returncode for p in procs] == [0, 0], logs
    assert f"answered {N} samples" in logs and f"pushed {N} samples" in logs
    assert len(rows) == N and extra is None, logs
    out = np.array(rows)
    model = LimbModel()
    chans = output_channels(model.muscles.names)
    ch = info.desc().child("channels").child("channel")
    labels = []
    while not ch.empty():
        labels.append((ch.child_value("label"), ch.child_value("unit"), ch.child_value("type")))
        ch = ch.next_sibling("channel")
    assert labels == chans and info.nominal_srate() == RATE
    col = {c[0]: j for j, c in enumerate(chans)}
    # exactly once, in order: the input time stamps are the replay's, one answer each
    pushed = np.loadtxt(stamps, skiprows=1)
    got = out[:, col["input_timestamp_s"]]
    assert pushed.shape == (N,) and np.all(np.diff(got) > 0)
    assert np.abs(got - pushed).max() < 2e-3  # the clock offset LSL measured (same machine)
    assert np.all(np.array(stamps_out) >= got)
    # the same forces as a Session on the same samples
    trial = read_replay(SQUAT / "squat_6kg_ik.mot", SQUAT / "squat_6kg_loads.mot",
                        rate_hz=RATE)
    session = Session(model)
    s = session.sample()
    m = len(model.muscles.names)
    for i in range(N):
        d = trial.data[i]
        s.q[:] = np.radians(d[:model.n])
        s.force[:], s.point[:], s.moment[:] = d[6:9], d[9:12], d[12:15]
        r = session.tick(s)
        assert np.allclose(out[i, :m], r.step.forces, rtol=1e-9, atol=1e-9, equal_nan=True)
        assert np.allclose(out[i, m:m + 4], r.step.knee, rtol=1e-9, atol=1e-9, equal_nan=True)
        assert out[i, col["flags"]] == r.step.flags


def test_input_layout_reads_labels_and_units() -> None:
    from limb.app.stream import LOAD_CHANNELS, input_layout
    from limb.conventions import COORDINATES

    chans = [("knee_angle_r", "deg", "Angle"), ("hip_flexion", "rad", "Angle")]
    chans += [(c, "deg", "Angle") for c in COORDINATES if c not in ("knee_flexion",
                                                                   "hip_flexion")]
    chans += [(c, "N" if c.startswith("force_v") else "m", "Load") for c in LOAD_CHANNELS[:6]]
    lay = input_layout(chans, COORDINATES)
    k = COORDINATES.index("knee_flexion")
    assert lay.q_cols[k] == 0 and np.isclose(lay.q_scale[k], -np.pi / 180)  # OpenSim sign
    assert lay.q_scale[0] == 1.0 and list(lay.load_cols[6:]) == [-1] * 3  # no moment: zero
    with pytest.raises(DataFileError, match="no channel for coordinate 'knee_flexion'"):
        input_layout(chans[1:], COORDINATES)
    with pytest.raises(DataFileError, match="neither coordinate channels"):
        input_layout([("x", "", "")], COORDINATES)
    # a coordinate channel without a unit: refused, unless the caller says it (--angle-unit)
    bare = [(c, "", "Angle") for c in COORDINATES]
    with pytest.raises(DataFileError) as err:
        input_layout(bare, COORDINATES, where="input stream 'robot'")
    assert str(err.value) == ("input stream 'robot': coordinate channel 'hip_flexion' states no "
                              "unit; set its desc/channels/channel/unit to deg or rad, or give "
                              "--angle-unit deg|rad")
    assert np.allclose(input_layout(bare, COORDINATES, angle_unit="rad").q_scale, 1.0)
    assert np.allclose(input_layout(bare, COORDINATES, angle_unit="deg").q_scale[0],
                       np.pi / 180)
    mk = [("RASI_x", "mm", ""), ("RASI_y", "mm", ""), ("RASI_z", "mm", "")]
    lay = input_layout(mk, COORDINATES, markers=("RASI", "RKNE"))
    assert lay.marker_scale == 1e-3 and lay.marker_cols.tolist() == [[0, 1, 2], [-1, -1, -1]]


def test_input_layout_reads_opensim_load_labels_and_units_and_refuses_other_loads() -> None:
    """ux12 1, 2: load channels labelled as OpenSim's .mot (ground_force_vx, ...) or as an F/T
    sensor's (Fx..Tz) were read as zero load (knee contact -69 %), and a load channel's unit
    (kN, mm, N mm) was ignored."""
    from limb.app.stream import input_layout
    from limb.conventions import COORDINATES

    q = [(c, "rad", "Angle") for c in COORDINATES]
    osim = [*(f"ground_force_v{a}" for a in "xyz"), *(f"ground_force_p{a}" for a in "xyz"),
            *(f"ground_torque_{a}" for a in "xyz")]
    units = ["kN"] * 3 + ["mm"] * 3 + ["N mm"] * 3
    lay = input_layout([*q, *((c, u, "Load") for c, u in zip(osim, units, strict=True))],
                       COORDINATES)
    assert lay.load_cols.tolist() == list(range(6, 15))
    assert lay.load_scale.tolist() == [1e3] * 3 + [1e-3] * 6
    with pytest.raises(DataFileError) as err:
        input_layout([*q, ("Fx", "N", ""), ("Fy", "N", ""), ("Tz", "N m", "")], COORDINATES,
                     where="input stream 'robot'")
    assert str(err.value) == (
        "input stream 'robot': channels 'Fx', 'Fy', 'Tz' look like a foot load but limb reads "
        "the leg's foot load from force_vx, force_vy, force_vz, force_px, force_py, force_pz, "
        "torque_x, torque_y, torque_z (or OpenSim's ground_force_vx, ...), one foot's: label "
        "the leg's so and leave the others out of the stream (a load read as zero would be a "
        "wrong force)")
    with pytest.raises(DataFileError, match=r"^input stream: load channel 'force_vx' has "
                       r"unit 'lbf'; forces must be in N, newton, kN \(or state none: N\)$"):
        input_layout([*q, *((f"force_v{a}", "lbf", "") for a in "xyz")], COORDINATES)
    # review: a force without its point acted at the pelvis origin; a partial triple read 0
    forces = [(f"force_v{a}", "N", "") for a in "xyz"]
    with pytest.raises(DataFileError, match=r"^input stream: the foot force comes without its "
                       r"point of application \(force_px, force_py, force_pz \[m\], world "
                       r"frame\)"):
        input_layout([*q, *forces], COORDINATES)
    with pytest.raises(DataFileError, match=r"^input stream: the foot load's force has "
                       r"force_vx, force_vy but not force_vz: give all three"):
        input_layout([*q, *forces[:2]], COORDINATES)
    # labels that are not a foot load pass: a pose's translations, an actuator's torque
    other = [("tx", "m", ""), ("tz", "m", ""), ("torque_knee", "N m", ""),
             ("force_sensor", "N", ""), ("cop_l", "", "")]
    assert input_layout([*q, *other], COORDINATES).load_cols.tolist() == [-1] * 9
    with pytest.raises(DataFileError, match=r"^input stream: channels 'FP1_Fx', 'tz' look "):
        input_layout([*q, ("FP1_Fx", "N", ""), ("tz", "m", "")], COORDINATES)


def test_limb_stream_without_pylsl_is_one_line(monkeypatch, capsys) -> None:
    from limb.cli import main

    for name in list(sys.modules):
        if name.partition(".")[0] == "pylsl":
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "pylsl", None)
    assert main(["stream", "--in", "a", "--out", "b"]) == 2
    err = capsys.readouterr().err
    assert err == ('limb: error: limb stream (Lab Streaming Layer) needs pylsl: pip install '
                   '"limb[stream]"\n')


def test_options_of_the_other_side_are_refused_not_ignored(capsys) -> None:
    """``--emg-model`` (or ``--table``, ``--solver``...) with ``--replay`` did nothing, and so
    did ``--emg``/``--external-loads`` with ``--in``: both are one line now, before pylsl is
    asked for."""
    from limb.cli import main

    assert main(["stream", "--replay", "t.mot", "--out", "src", "--emg-model", "m.json",
                 "--mode", "assisted", "--duration", "5"]) == 2
    assert capsys.readouterr().err == (
        "limb: error: --emg-model, --mode, --duration with --replay: a replay only plays the "
        "trial into --out; give --emg-model and --mode and --duration to the answering "
        "'limb stream --in src ...', or drop them here\n")
    assert main(["stream", "--in", "a", "--out", "b", "--emg", "e.sto", "--repeat"]) == 2
    assert capsys.readouterr().err == (
        "limb: error: --emg, --repeat with --in: the live input stream brings its own foot "
        "loads and EMG; give --emg and --repeat to 'limb stream --replay TRIAL ...', which "
        "plays them into the input stream, or drop them here\n")


def test_marker_input_is_solved_by_the_marker_ik(tmp_path) -> None:
    """An outlet of marker positions (this process; the pelvis frame of the fixed-base limb,
    in mm) answered by ``limb stream``: the forces of the coordinates the markers came from."""
    pytest.importorskip("pylsl")
    from limb.app.stream import LOAD_CHANNELS, lsl, read_replay, stream_info
    from limb.markers import model_marker_set
    from limb.model import LimbModel
    from online.ik import MarkerIK
    from online.session import Session

    pylsl = lsl(local=True)
    model = LimbModel()
    ik = MarkerIK(model, model_marker_set(None))
    trial = read_replay(SQUAT / "squat_6kg_ik.mot", SQUAT / "squat_6kg_loads.mot")
    n = 60
    Q = np.radians(trial.data[:n, :model.n])
    chans = [(f"{m}_{a}", "mm", "Position") for m in ik.marker_names for a in "xyz"]
    chans += [(c, "", "Load") for c in LOAD_CHANNELS]
    rows = np.hstack([np.array([ik.marker_positions(q).ravel() * 1e3 for q in Q]),
                      trial.data[:n, model.n:model.n + 9]])
    tag = uuid.uuid4().hex[:8]
    src, dst = f"limb-test-mk-{tag}", f"limb-test-mkout-{tag}"
    outlet = pylsl.StreamOutlet(stream_info(pylsl, src, "Markers", chans, 100.0, src, {}))
    proc = _spawn(["--in", src, "--out", dst, "--samples", str(n), "--wait", "90"],
                  tmp_path / "stream.log")
    got = []
    try:
        found = pylsl.resolve_byprop("name", dst, 1, 90.0)
        assert found, (tmp_path / "stream.log").read_text()
        inlet = pylsl.StreamInlet(found[0], as_numpy=True)
        inlet.open_stream(timeout=30.0)
        assert outlet.wait_for_consumers(60.0)
        time.sleep(0.3)
        for row in rows:
            outlet.push_sample(row)
            time.sleep(0.01)
        deadline = time.monotonic() + 60.0
        while len(got) < n and time.monotonic() < deadline:
            x, ts = inlet.pull_sample(timeout=1.0)
            if ts is not None:
                got.append(np.array(x))
    finally:
        _stop([proc])
    assert proc.returncode == 0 and len(got) == n, (tmp_path / "stream.log").read_text()
    session = Session(model)
    s = session.sample()
    m = len(model.muscles.names)
    for i in range(n):
        s.q[:] = Q[i]
        s.force[:], s.point[:], s.moment[:] = rows[i, -9:-6], rows[i, -6:-3], rows[i, -3:]
        r = session.tick(s)
        assert np.allclose(got[i][:m], r.step.forces, rtol=1e-3, atol=0.5)
        assert np.allclose(got[i][m:m + 4], r.step.knee, rtol=1e-3, atol=0.5)


def test_a_replay_without_loads_says_so() -> None:
    """ux11: a replay without --external-loads played zero foot loads without the note
    limb estimate prints."""
    from limb.app.stream import read_replay

    sq = Path(__file__).resolve().parents[1] / "limb" / "data" / "squat"
    assert read_replay(sq / "squat_6kg_ik.mot").notes == ("no external load",)
    assert read_replay(sq / "squat_6kg_ik.mot", sq / "squat_6kg_loads.mot").notes == ()
