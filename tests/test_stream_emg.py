"""``limb stream --emg-model`` takes both kinds of EMG model file (told apart by the artefact's
own kind): an ``emg_model.json`` runs the EMG-informed modes per tick, the LSL stream's EMG
envelopes into the Session (a real LSL stream on this machine, ``--local``); a ``qiu2024``
model is refused before any stream opens; other kinds and misplaced options in one line."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from limb.errors import DataFileError, OptionError

ROOT = Path(__file__).resolve().parents[1]
SQUAT = ROOT / "limb" / "data" / "squat"
EMG = ROOT / "limb" / "data" / "ceinmsrt_subj06" / "walk36" / "emgFilt.sto"
RATE = 100.0


def _spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with open(log, "wb") as f:
        return subprocess.Popen([sys.executable, "-m", "limb.cli", "stream", "--local", *args],
                                stdout=f, stderr=subprocess.STDOUT, env=env, cwd=ROOT)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)


@pytest.fixture(scope="module")
def files(tmp_path_factory):  # type: ignore[no-untyped-def]
    from limb.ankle.geometry import limb_geometry
    from limb.ankle.paramfile import save_params
    from limb.ankle.params import named_set
    from limb.artefact import save_artefact
    from limb.emgmodel import EmgModel
    from limb.io.storage import read_table
    from limb.model import LimbModel

    tmp = tmp_path_factory.mktemp("stream_emg")
    EmgModel.default(LimbModel().muscles, read_table(EMG).labels).save(tmp / "emg_model.json")
    EmgModel.from_ankle(named_set("table1")).save(tmp / "qiu.json")
    params = named_set("table1")
    save_params(tmp / "ankle.json", params, limb_geometry(muscles=params.muscle_names))
    save_artefact(tmp / "table.json", "coefficient-table", {}, {"x": np.zeros(2)})
    return tmp


@pytest.mark.parametrize("kind", ["emg_model", "ankle"])
def test_both_kinds_stream_their_emg_driven_forces(files, tmp_path, kind: str) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """An outlet of the squat's angles and foot load and walk36's nine EMG envelopes (type
    EMG, one labelled ``emg_<channel>``, one NaN sample) answered by ``limb stream
    --emg-model M``. An emg_model.json (``--emg-weight 5``): the forces of a Session with
    that model fed the same envelopes tick by tick (hybrid, dual). An ankle parameter file:
    the fusion solver's, as before (a Session with its AnkleHill). Neither the forces without
    EMG; the NaN sample flagged ``emg`` (with an emg_model.json, and the ticks it reaches)."""
    pytest.importorskip("pylsl")
    from limb.ankle.paramfile import load_params
    from limb.ankle.predictor import AnklePredictor
    from limb.app.stream import lsl, read_replay, stream_info
    from limb.conventions import FLAG_EMG
    from limb.emgmodel import load_emg_model
    from limb.model import LimbModel
    from online.session import AnkleHill, Session

    pylsl = lsl(local=True)
    model = LimbModel()
    trial = read_replay(SQUAT / "squat_6kg_ik.mot", SQUAT / "squat_6kg_loads.mot", EMG,
                        rate_hz=RATE)
    n = 80
    rows = trial.data[200:200 + n].copy()
    e0 = model.n + 9
    labels = [c[0] for c in trial.channels[e0:]]
    bad = 30
    rows[bad, e0 + labels.index("soleus_r")] = np.nan
    chans = list(trial.channels)
    j = e0 + labels.index("med_gas_r")
    chans[j] = ("emg_med_gas_r", "", "EMG")
    if kind == "emg_model":
        emg_model = load_emg_model(files / "emg_model.json")
        assert tuple(labels) == emg_model.channels
        ref = Session(model, None, emg_model=emg_model, emg_mode="hybrid", emg_weight=5.0,
                      rate_hz=RATE)
        args = ["--emg-model", str(files / "emg_model.json"), "--emg-weight", "5"]
        cols = np.arange(e0, e0 + len(labels))
    else:
        params, geometry, _ = load_params(files / "ankle.json")
        hill = AnkleHill(AnklePredictor(params, geometry, RATE))
        ref = Session(model, None, hill=hill)
        args = ["--emg-model", str(files / "ankle.json")]
        cols = np.array([e0 + labels.index(mu) for mu in hill.muscles])
    tag = uuid.uuid4().hex[:8]
    src, dst = f"limb-test-emg-{tag}", f"limb-test-emgout-{tag}"
    outlet = pylsl.StreamOutlet(stream_info(pylsl, src, "Kinematics", chans, RATE, src, {}))
    proc = _spawn(["--in", src, "--out", dst, *args, "--samples", str(n), "--wait", "90"],
                  tmp_path / "stream.log")
    got = []
    try:
        found = pylsl.resolve_byprop("name", dst, 1, 90.0)
        assert found, (tmp_path / "stream.log").read_text()
        inlet = pylsl.StreamInlet(found[0], as_numpy=True)
        info = inlet.info(timeout=30.0)
        inlet.open_stream(timeout=30.0)
        assert outlet.wait_for_consumers(60.0)
        time.sleep(0.3)
        t0 = pylsl.local_clock()
        for i, row in enumerate(rows):  # (time stamps at the stream's rate, whatever the
            outlet.push_sample(row, t0 + i / RATE)  # machine's load: no gap to flag)
            time.sleep(0.005)
        deadline = time.monotonic() + 60.0
        while len(got) < n and time.monotonic() < deadline:
            x, ts = inlet.pull_sample(timeout=1.0)
            if ts is not None:
                got.append(np.array(x))
    finally:
        _stop(proc)
    log = (tmp_path / "stream.log").read_text()
    assert proc.returncode == 0 and len(got) == n, log
    meta = info.desc().child("limb")
    if kind == "emg_model":
        assert meta.child_value("solver") == "dual"
        assert meta.child_value("emg_mode").startswith("hybrid (emg-weight 5), channels "
                                                       "tib_ant_r, soleus_r, med_gas_r")
    else:
        assert meta.child_value("solver") == "fusion" and meta.child_value("emg_mode") == ""
    out = np.array(got)
    m = len(model.muscles.names)
    fcol = m + 4
    # the same Session offline, as the stream runs it: a warm-up (the EMG state then
    # reset), then the samples; (ProxSuite's fusion QP agrees across processes to ~1e-7 N)
    plain = Session(model, None, solver="dual")
    s, p = ref.sample(), plain.sample()
    ref.warmup(batch=False)
    if kind == "emg_model":
        ref.estimator.emg_arrays.reset()
    env = s.emg if kind == "emg_model" else np.zeros(cols.size)
    assert env is not None
    diff = 0.0
    for i in range(n):
        d = rows[i]
        for smp in (s, p):
            smp.q[:] = np.radians(d[:model.n])
            smp.force[:], smp.point[:], smp.moment[:] = d[6:9], d[9:12], d[12:15]
        env[:] = d[cols]
        s.emg = env
        r = ref.tick(s)
        assert np.allclose(out[i, :m], r.step.forces, rtol=1e-7, atol=1e-5, equal_nan=True), i
        assert np.allclose(out[i, m:m + 4], r.step.knee, rtol=1e-7, atol=1e-5, equal_nan=True)
        assert out[i, fcol] == r.step.flags
        rp = plain.tick(p)
        diff = max(diff, float(np.nanmax(np.abs(r.step.forces - rp.step.forces))))
    assert diff > 10.0  # the EMG moves the forces [N]
    flagged = np.flatnonzero(out[:, fcol].astype(np.int64) & FLAG_EMG)
    if kind == "emg_model":  # the NaN sample and the ticks its delay and settling reach
        span = emg_model.activation.flag_span(RATE)
        assert flagged.tolist() == list(range(bad, min(n, bad + span + 1)))
    else:
        assert flagged.tolist() == [bad]


def test_a_qiu2024_model_is_refused_before_the_stream_opens(files, monkeypatch,
                                                            capsys) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    """The Session's refusal of a qiu2024 model's per-tick envelopes, at start-up: before LSL
    is asked for any stream (no such input stream exists; the wait is 60 s)."""
    pytest.importorskip("pylsl")
    from limb.app import stream
    from limb.cli import main
    from online.emg import NOT_PER_TICK

    qiu = files / "qiu.json"
    t0 = time.monotonic()
    rc = main(["stream", "--local", "--in", f"limb-test-none-{uuid.uuid4().hex[:8]}", "--out",
               "limb-test-none-out", "--emg-model", str(qiu), "--wait", "60"])
    assert rc == 2 and time.monotonic() - t0 < 20.0
    assert capsys.readouterr().err == (
        f"limb: error: --emg-model '{qiu}': {NOT_PER_TICK.format('qiu2024')}; limb stream "
        "runs per tick: give it the ankle parameter file of 'limb ankle identify' (the "
        "fusion solver) or an emg_model.json of 'limb emg calibrate'\n")

    def no_lsl(*args: object, **kw: object) -> None:
        raise AssertionError("LSL was asked for a stream")

    monkeypatch.setattr(stream, "lsl", no_lsl)
    with pytest.raises(OptionError, match="integrates its fibre states over whole trials"):
        stream.run_stream("in", "out", emg_model=str(qiu), local=True)


def test_an_unbounded_solver_with_an_emg_model_is_refused_before_the_stream_opens(
        files, monkeypatch, capsys) -> None:  # type: ignore[no-untyped-def]
    """--solver closed-form with an emg_model.json: the estimator's one-line refusal, at
    start-up (it came only once the input stream was found)."""
    pytest.importorskip("pylsl")
    from limb.app import stream
    from limb.cli import main

    t0 = time.monotonic()
    rc = main(["stream", "--local", "--in", f"limb-test-none-{uuid.uuid4().hex[:8]}", "--out",
               "limb-test-none-out", "--emg-model", str(files / "emg_model.json"), "--solver",
               "closed-form", "--wait", "60"])
    assert rc == 2 and time.monotonic() - t0 < 20.0
    assert capsys.readouterr().err == ("limb: error: EMG-informed modes need a bounded solver "
                                       "(dual, qp, daqp); got solver 'closed-form'\n")

    def no_lsl(*args: object, **kw: object) -> None:
        raise AssertionError("LSL was asked for a stream")

    monkeypatch.setattr(stream, "lsl", no_lsl)
    with pytest.raises(OptionError, match="need a bounded solver"):
        stream.run_stream("in", "out", emg_model=str(files / "emg_model.json"),
                          solver="closed-form", local=True)


def test_a_foreign_kind_and_misplaced_options_are_one_line(files, capsys) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    pytest.importorskip("pylsl")
    from limb.cli import main

    base = ["stream", "--local", "--in", "a", "--out", "b", "--wait", "0.1"]
    assert main([*base, "--emg-model", str(files / "table.json")]) == 2
    assert capsys.readouterr().err == (
        f"limb: error: --emg-model '{files / 'table.json'}' holds a 'coefficient-table' "
        "artefact; it takes an ankle parameter file ('ankle-params', written by 'limb ankle "
        "identify') or an emg_model.json ('emg-model', written by 'limb emg calibrate' or "
        "'limb emg from-ankle')\n")
    assert main([*base, "--emg-model", str(files / "ankle.json"), "--mode", "assisted"]) == 2
    assert capsys.readouterr().err == (
        f"limb: error: --mode assisted: --emg-model '{files / 'ankle.json'}' is an ankle "
        "parameter file ('ankle-params'), whose Hill forces are the fusion solver's targets "
        "(no EMG-informed mode); give --emg-model an emg_model.json ('limb emg calibrate' or "
        "'limb emg from-ankle'), or drop --mode assisted\n")
    assert main([*base, "--emg-weight", "2"]) == 2
    assert capsys.readouterr().err == (
        "limb: error: --emg-weight 2: the EMG-informed modes need an emg_model.json; give "
        "--emg-model an emg_model.json ('limb emg calibrate' or 'limb emg from-ankle'), or "
        "drop --emg-weight 2\n")
    assert main([*base, "--emg-model", str(files / "emg_model.json"), "--emg-weight",
                 "-1"]) == 2
    assert capsys.readouterr().err == ("limb: error: --emg-weight -1.0 must be a finite number "
                                       ">= 0 (default 1; 0: the targets do nothing)\n")


def test_a_missing_emg_channel_names_it_the_names_and_the_fix(files) -> None:  # type: ignore[no-untyped-def]  # noqa: E501
    from limb.app.stream import input_layout
    from limb.conventions import COORDINATES
    from limb.emgmodel import load_emg_model

    em = load_emg_model(files / "emg_model.json")
    chans = [(c, "deg", "Angle") for c in COORDINATES]
    chans += [(c, "", "EMG") for c in em.channels if c != "med_gas_r"]
    lay = input_layout(chans + [("emg_med_gas_r", "", "EMG")], COORDINATES, (), em.channels)
    assert lay.emg_cols.tolist() == [6, 7, 14, 8, 9, 10, 11, 12, 13]
    with pytest.raises(DataFileError) as e:
        input_layout(chans, COORDINATES, (), em.channels, "input stream 'x'",
                     emg_what="the EMG model 'm.json'")
    labels = ", ".join(c[0] for c in chans)
    assert str(e.value) == (
        "input stream 'x': no EMG channel 'med_gas_r' of the EMG model 'm.json' (label "
        "'med_gas_r' or 'emg_med_gas_r'; it reads tib_ant_r, soleus_r, med_gas_r, lat_gas_r, "
        "semimem_r, bifemlh_r, vas_lat_r, vas_med_r, rect_fem_r); the stream's channels are: "
        f"{labels}; label its EMG channels with those names, or give an EMG model of its "
        "channels")


def test_the_stream_has_limb_estimates_mode_options() -> None:
    from limb.app.commands.args import EMG_MODES
    from limb.cli import build_parser
    from online.emg import MODES

    assert EMG_MODES == MODES
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    est, st = sub.choices["estimate"], sub.choices["stream"]

    def opt(p: argparse.ArgumentParser, name: str) -> argparse.Action:
        return next(a for a in p._actions if name in a.option_strings)

    for name in ("--mode", "--emg-weight"):
        a, b = opt(est, name), opt(st, name)
        assert (a.help, a.choices, a.type, a.metavar, a.dest) == (b.help, b.choices, b.type,
                                                                  b.metavar, b.dest)
    # both unset (None), then the same defaults (refused where they do not apply: the
    # stream's other side, an estimate without --emg-model)
    for p in (est, st):
        assert opt(p, "--mode").default is None and opt(p, "--emg-weight").default is None
    assert "(default hybrid)" in opt(est, "--mode").help
    assert "(default 1)" in opt(est, "--emg-weight").help
