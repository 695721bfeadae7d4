"""The command line never prints a traceback: every sub-command of ``limb`` (read from
``limb.cli.build_parser()``, nested ones included) given a bad argument exits non-zero with one
line, ``limb: error: ...`` (a LimbError) or argparse's ``usage: ...`` + ``limb X: error: ...``.

The bad arguments are chosen to fail before any long work starts (no table build, no
identification), so the whole file runs in seconds.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import pytest

from limb.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
SQUAT_IK = str(ROOT / "limb" / "data" / "squat" / "squat_6kg_ik.mot")
MISSING = "/nonexistent-limb-input"

#: sub-command -> (argv after it, a piece of the one-line message: the bad value or the fix)
CASES: dict[str, list[tuple[list[str], str]]] = {
    "info": [(["--model", MISSING], MISSING)],
    "moment-arms": [
        (["--coordinate", "knee_flexion", "--range=nan:10:1", "-o", "-"],
         "--range 'nan:10:1': start nan must be finite degrees"),
        (["--coordinate", "knee_flexion", "--range=0:120:0.000001", "-o", "-"],
         "at most 100000 are allowed: use a step of at least 0.0012 deg"),
        (["--coordinate", "knee_flexion", "--range=0:120:1e-300", "-o", "-"], "at most 100000"),
        (["--coordinate", "knee_flexion", "--range=10:0:1", "-o", "-"], "stop >= start"),
        (["--coordinate", "knee_flexion", "--muscles", "nope", "-o", "-"],
         "unknown muscle 'nope'; valid muscles are: glut_med1_r"),
        (["--coordinate", "kne", "-o", "-"], "unknown coordinate 'kne'"),
        (["--coordinate", "knee_flexion", "--range=0:500:5", "-o", "-"],
         "coordinate 'knee_flexion'"),
    ],
    "fit-knee": [(["--trial", MISSING + ".csv"], MISSING),
                 (["--range=0:inf:1"], "stop inf must be finite")],
    "build-model": [(["--osim", MISSING + ".osim", "-o", "out"], MISSING),
                    (["--osim", MISSING + ".osim", "--fourbar", "GARBAGE", "-o", "out"],
                     "--fourbar")],
    "ankle identify": [(["--emg", MISSING + ".sto", "--kinematics", MISSING + ".sto",
                         "--moments", MISSING + ".sto", "-o", "p.json"], MISSING),
                       (["--walk36", "--window", "24:19", "-o", "p.json"], "STOP > START")],
    "ankle predict": [(["--params", MISSING + ".json", "--walk36", "-o", "t.sto"], MISSING)],
    "emg from-ankle": [(["--params", MISSING + ".json", "-o", "m.json"], MISSING),
                       (["--set", "table9", "-o", "m.json"], "unknown parameter set 'table9'"),
                       (["--set", "table1", "--emg-max", "nan", "-o", "m.json"],
                        "must be a positive number")],
    "emg calibrate": [(["--emg", MISSING + ".sto", "--kinematics", MISSING + ".sto",
                        "-o", "m.json"], MISSING),
                      (["--emg", MISSING + ".sto", "--kinematics", MISSING + ".sto",
                        "--window", "24:19", "-o", "m.json"], "STOP > START"),
                      (["--emg", MISSING + ".sto", "--kinematics", MISSING + ".sto",
                        "--dof-weights", "knee", "-o", "m.json"], "--dof-weights"),
                      (["--emg", MISSING + ".sto", "--kinematics", MISSING + ".sto",
                        "--prior-weight", "-1", "-o", "m.json"], "--prior-weight -1.0")],
    "tables build": [(["--calibration", MISSING + ".mot", "-o", "t.npz"], MISSING),
                     (["--knots", "0", "-o", "t.npz"], "--knots 0 must be an integer >= 2"),
                     (["--knee-step-deg", "-1", "-o", "t.npz"], "--knee-step-deg -1.0")],
    "tables info": [([MISSING + ".npz"], MISSING)],
    "estimate": [(["--kinematics", MISSING + ".mot", "-o", "f.sto"], MISSING),
                 (["--kinematics", SQUAT_IK, "--cutoff-hz", "nan", "-o", "f.sto"],
                  "--cutoff-hz nan must be a finite frequency"),
                 (["--kinematics", SQUAT_IK, "--lock", "subtalar", "-o", "f.sto"],
                  "lock 'subtalar' must be COORDINATE=VALUE_DEG")],
    "scale": [(["--static", MISSING + ".trc", "-o", "subject"], MISSING),
              (["--static", MISSING + ".trc", "--hold", "knee=5", "-o", "subject"],
               "hold 'knee=5' must be COORDINATE=VALUE"),
              (["--static", MISSING + ".trc", "--measurement", "foot", "-o", "subject"],
               "measurement 'foot' must be NAME=A-B[,C-D]:BODY[,BODY]")],
    "lab import": [([MISSING + ".c3d", "-o", "out"], MISSING),
                   (["t.trc", "-o", "out"], "'limb lab import' reads .c3d files"),
                   (["t.c3d", "-o", "out", "--lab-axes", "X=x,Y=x"],
                    "lab axis x is used twice")],
    "markers template": [(["--static", MISSING + ".trc", "--bodies", MISSING + ".json", "-o",
                           "m.json"], MISSING)],
    "ik": [(["--markers", MISSING + ".trc", "-o", "ik.mot"], MISSING)],
    "view": [(["--kinematics", MISSING + ".mot", "--html", "v.html"], MISSING),
             (["--max-frames", "0", "--html", "v.html"], "max_frames = 0")],
    "demo": [(["--out", "GARBAGE"], "is not a writable folder")],
    "warmup": [(["--model", MISSING], "no limb model description here")],
    "monitor": [(["--profile", MISSING + ".json", "--forces", SQUAT_IK, "-o", "a.csv"],
                 MISSING),
                (["--forces", SQUAT_IK], "needs --profile, -o")],
    "stream": [(["--out", "x"], "needs either --in NAME"),
               (["--in", "a", "--out", "b", "--wait", "-1"], "--wait -1.0 must be")],
    "cohort run": [([MISSING + ".csv", "-o", "out"], MISSING),
                   ([MISSING + ".csv", "-o", "out", "--workers", "0"], "--workers 0 must be")],
}


def leaf_commands(parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()
                  ) -> list[tuple[str, ...]]:
    """Every runnable sub-command path, e.g. ``("tables", "build")``."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [prefix]
    out: list[tuple[str, ...]] = []
    for s in subs:
        for name, p in s.choices.items():
            out += leaf_commands(p, (*prefix, name))
    return out


LEAVES = [" ".join(c) for c in leaf_commands(build_parser())]
LAST_LINE = re.compile(r"^limb( [a-z0-9-]+)*: error: \S")


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code if isinstance(exc.code, int) else 1
    # any other exception propagates and fails the test: the console would show a traceback
    return rc, capsys.readouterr().err


def test_every_sub_command_has_bad_argument_cases() -> None:
    assert len(LEAVES) >= 13 and "tables build" in LEAVES and "ankle identify" in LEAVES
    assert set(CASES) == set(LEAVES)


@pytest.mark.parametrize("command", LEAVES)
def test_an_unknown_option_is_a_usage_error(command: str, capsys: pytest.CaptureFixture[str],
                                            tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    rc, err = _run([*command.split(), "--no-such-option"], capsys)
    assert rc == 2
    assert err.startswith("usage: limb ")
    last = err.strip().splitlines()[-1]
    assert LAST_LINE.match(last), err
    assert "Traceback" not in err
    assert ("unrecognized arguments: --no-such-option" in last
            or "the following arguments are required" in last), last


@pytest.mark.parametrize("command,argv,expected",
                         [(c, a, e) for c, cases in CASES.items() for a, e in cases],
                         ids=[f"{c}-{i}" for c, cases in CASES.items()
                              for i in range(len(cases))])
def test_a_bad_argument_is_one_line(command: str, argv: list[str], expected: str,
                                    capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "GARBAGE").write_bytes(b"\x00\xff\xfe not a file of any kind \x89")
    rc, err = _run([*command.split(), *argv], capsys)
    assert rc != 0
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert LAST_LINE.match(last), err
    assert expected in last, last
    if last.startswith("limb: error: "):  # a LimbError: the message is that one line
        assert err.count("limb: error:") == 1
    else:  # argparse: usage, then its error line
        assert err.startswith("usage: limb ")


def test_the_console_script_prints_no_traceback() -> None:
    r = subprocess.run([sys.executable, "-m", "limb.cli", "moment-arms", "--coordinate",
                        "knee_flexion", "--range=nan:10:1", "-o", "-"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2
    assert r.stdout == ""
    assert r.stderr == ("limb: error: --range 'nan:10:1': start nan must be finite degrees; "
                        "give start:stop:step, e.g. 0:120:5\n")


def test_python_dash_m_limb_is_the_command() -> None:
    """``python -m limb`` runs the same command as the console script (and its errors)."""
    r = subprocess.run([sys.executable, "-m", "limb", "moment-arms", "--coordinate",
                        "knee_flexion", "--range=nan:10:1", "-o", "-"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.startswith("limb: error: --range 'nan:10:1': start nan must be finite")
    r = subprocess.run([sys.executable, "-m", "limb", "info"], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    assert r.returncode == 0 and "knee_flexion" in r.stdout


@pytest.mark.parametrize("argv", [["info"], ["moment-arms", "--coordinate", "knee_flexion",
                                           "-o", "-"]])
def test_a_closed_stdout_is_no_traceback(argv: list[str]) -> None:
    """``limb info | head -1``: the reader is gone (here before the first write); exit 1,
    nothing on stderr (it was a BrokenPipeError traceback)."""
    p = subprocess.Popen([sys.executable, "-m", "limb.cli", *argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, cwd=ROOT)
    assert p.stdout is not None and p.stderr is not None
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=300) == 1
    assert err == ""


def test_ctrl_c_is_one_line_and_exit_130(monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """ux14 8: Ctrl-C printed a KeyboardInterrupt traceback."""
    import limb.cli as cli

    def parser() -> argparse.ArgumentParser:
        p = argparse.ArgumentParser()
        p.set_defaults(func=lambda args: (_ for _ in ()).throw(KeyboardInterrupt()))
        return p

    monkeypatch.setattr(cli, "build_parser", parser)
    assert cli.main([]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["limb: interrupted; every file limb writes is written whole or not at all "
                   "(an output of this run is either complete or left as it was)"]


def test_sigterm_ends_a_command_as_ctrl_c_does(monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str],
                                              tmp_path: Path) -> None:
    """ux17 6: SIGTERM (kill, a job scheduler's stop) mid-write left a 62-68 MB temporary
    file: it now raises KeyboardInterrupt inside the command, so the write is abandoned and
    its temporary file removed, one line said, exit 130, the previous handler restored."""
    import os
    import signal

    import limb.cli as cli
    from limb.io.atomic import atomic_open

    def killed_mid_write(args: argparse.Namespace) -> int:
        with atomic_open(tmp_path / "out.sto") as fh:
            fh.write("half")
            os.kill(os.getpid(), signal.SIGTERM)
            fh.write(" never")
        return 0

    def parser() -> argparse.ArgumentParser:
        p = argparse.ArgumentParser()
        p.set_defaults(func=killed_mid_write)
        return p

    before = signal.getsignal(signal.SIGTERM)
    monkeypatch.setattr(cli, "build_parser", parser)
    assert cli.main([]) == 130
    assert capsys.readouterr().err.strip().startswith("limb: interrupted; every file limb ")
    assert list(tmp_path.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) is before


def test_estimate_refuses_to_write_over_its_input(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """ux14 7: -o naming the --kinematics file overwrote the trial."""
    import shutil
    from importlib import resources

    kin = tmp_path / "in_ik.mot"
    shutil.copy(str(resources.files("limb") / "data" / "squat" / "squat_0kg_ik.mot"), kin)
    before = kin.read_bytes()
    assert main(["estimate", "--kinematics", str(kin), "-o", str(kin)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"limb: error: -o {kin} is the --kinematics file: writing the forces there would "
        "overwrite the input; give another -o")
    assert kin.read_bytes() == before
