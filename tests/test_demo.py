"""``limb demo``: end to end in --quick mode (isolated LIMB_CACHE), and its bad-input paths."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from limb.cli import main


@pytest.fixture(scope="session")
def demo_cache(tmp_path_factory):
    path = tmp_path_factory.mktemp("limb-cache")
    old = os.environ.get("LIMB_CACHE")
    os.environ["LIMB_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("LIMB_CACHE", None)
    else:
        os.environ["LIMB_CACHE"] = old


@pytest.fixture(scope="session")
def quick_run(demo_cache, tmp_path_factory):
    import contextlib
    import io

    out = tmp_path_factory.mktemp("demo") / "report"
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = main(["demo", "--quick", "--no-browser", "--out", str(out)])
    return rc, out, so.getvalue(), se.getvalue()


def test_quick_demo_writes_the_report(quick_run, demo_cache):
    rc, out, stdout, stderr = quick_run
    assert rc == 0, stderr
    for name in ("squat_forces.sto", "squat_muscle_forces.png", "squat_knee_forces.png",
                 "ankle_torque.png", "fusion_effect.png", "fusion_effect.csv", "emg_model.json",
                 "limb_squat.html", "summary.json", "summary.txt"):
        p = out / name
        assert p.is_file() and p.stat().st_size > 0, name
    assert not (out / "limb_squat.png").exists()  # --no-browser
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the table was built into the isolated cache, and the screen said so
    assert list(demo_cache.glob("demo-quick-table-*.npz"))
    assert "building the quick demo table" in stderr
    text = (out / "summary.txt").read_text()
    assert text.strip() in stdout
    assert str(out.resolve()) in stdout and "total" in stdout


def test_quick_demo_numbers_are_plausible(quick_run):
    _, out, _, _ = quick_run
    S = json.loads((out / "summary.json").read_text())
    sq = S["squat"]
    assert sq["samples"] == 1001
    assert sq["max_abs_residual_Nm"] < 1e-4
    assert all(v > 0 for v in sq["vasti_peak_N"].values())
    assert 0 < sq["knee_contact_peak_N"] < 2e4
    assert sq["pcl_peak_N"] < 2000.0  # through the patellar links (online.patella)
    for solver in ("qp", "dual", "closed-form"):
        t = sq[solver]["timing"]
        assert 0 < t["median_us"] <= t["p99_us"] < 1e6 and t["n"] == 1000
    assert sq["closed-form"]["flags"]["nonfinite"] == 0
    # two exact solvers of the same QP: the same forces (1e-6 of F_max ~ 5 mN)
    assert sq["dual"]["max_abs_force_difference_to_qp_N"] < 0.05
    # Table 3 on the paper's protocol, and the leg press's larger inertia beside it
    g = S["fdm_vs_sgm"]
    assert g["closed_chain"]["icc"] > 0.9999 and g["closed_chain"]["sem_percent"] < 0.1
    assert g["leg_press"]["sem_percent"] > g["closed_chain"]["sem_percent"]
    assert "FDM vs SGM" in (out / "summary.txt").read_text()
    an = S["ankle"]
    assert an["evaluations"] <= 1500
    assert an["scores"]["all"]["r"] > 0.5 and an["scores"]["all"]["n"] == 6097
    assert math.isfinite(an["scores"]["all"]["rmse"])
    idc = S["fusion"]["id_check"]
    assert idc["knee_flexion"]["r"] > 0.5 and idc["ankle_dorsiflexion"]["r"] > 0.9
    rows = S["fusion"]["rows"]
    assert [(r["w"], r["ankle"]) for r in rows] == [(0.0, "measured"), (10.0, "measured"),
                                                    (10.0, "free (EMG)")]
    assert S["fusion"]["free_ankle"]["r"] > 0.5
    for r in rows:
        assert r["max_abs_residual_Nm"] < 1e-3 and r["infeasible_samples"] < r["samples"]
        assert all(math.isfinite(v) for v in r.values() if not isinstance(v, str))
    # the Hill targets pull the EMG muscles towards them
    assert rows[1]["emg_rms_distance_N"] < rows[0]["emg_rms_distance_N"]
    import csv as csv_

    with open(out / "fusion_effect.csv", newline="") as fh:
        table = list(csv_.reader(fh))
    assert table[0][0] == "w" and len(table) == 1 + len(rows)
    assert {len(r) for r in table} == {len(table[0])}  # every row parses to the header's width
    # the EMG-informed modes on walk36's nine channels
    e = S["emg_informed"]
    assert len(e["channels"]) == 9 and len(e["muscles"]) == 12 and e["evaluations"] <= 800
    ea = e["ankle"]
    assert ea["calibrated"]["window_Nm"] < ea["uncalibrated"]["window_Nm"]
    assert ea["calibrated"]["held_out_Nm"] < ea["uncalibrated"]["held_out_Nm"]
    modes = {r["mode"]: r for r in e["rows"]}
    assert set(modes) == {"dual (no EMG)", "hybrid", "assisted"}
    assert modes["hybrid"]["max_abs_residual_Nm"] < 1e-3  # torques met
    assert (modes["assisted"]["emg_rms_distance"] < modes["hybrid"]["emg_rms_distance"]
            < modes["dual (no EMG)"]["emg_rms_distance"])
    for r in e["rows"]:
        assert 0.5 < r["knee_contact_peak_BW"] < 8.0
    from limb.emgmodel import load_emg_model

    assert load_emg_model(out / "emg_model.json").muscles == tuple(e["muscles"])


def test_squat_forces_file_has_the_estimate_columns(quick_run):
    from limb.io.storage import read_storage

    _, out, _, _ = quick_run
    st = read_storage(out / "squat_forces.sto")
    assert st.n_rows == 1001
    for c in ("vas_int_r_force_N", "knee_contact_normal_N", "acl_force_N", "pcl_force_N",
              "tau_knee_flexion_Nm", "residual_knee_flexion_Nm", "flags",
              "knee_contact_normal_BW", "knee_resultant_angle_deg"):
        assert st.has(c), c
    # (the squat's subject is 60 kg: the _BW column is the contact over 60 g)
    np.testing.assert_allclose(st.column("knee_contact_normal_BW"),
                               st.column("knee_contact_normal_N") / (60.0 * 9.80665),
                               rtol=1e-9, equal_nan=True)
    assert np.nanmax(st.column("vas_int_r_force_N")) > 0
    assert np.nanmax(np.abs(st.column("residual_knee_flexion_Nm"))) < 1e-4


def test_out_not_writable_is_a_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    rc = main(["demo", "--quick", "--out", str(blocker / "report")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert err == [f"limb: error: --out '{blocker / 'report'}' is not a writable folder "
                   "(Not a directory); choose another folder with --out DIR"]


def test_corrupted_cached_table_is_rebuilt_with_a_message(tmp_path, monkeypatch, limb_model):
    from limb.app import demo
    from offline_tables.cache import quick_table_path

    monkeypatch.setenv("LIMB_CACHE", str(tmp_path))
    path = quick_table_path(limb_model)
    assert path.parent == tmp_path
    path.write_bytes(b"not a table at all")
    said: list[str] = []
    table, info = demo.demo_table(limb_model, True, said.append)
    assert len(said) == 1 and said[0].startswith(
        f"limb: note: the cached quick demo table (coarse, knee -2..102 deg) {path} was "
        "damaged (corrupted: ") and said[0].endswith("; rebuilding it")
    assert info["status"] == "rebuilt (the cached file was corrupted)"
    assert table.in_band(np.radians([40.0, 0.0, 0.0, 50.0, 15.0, 0.0]))
    # now cached: loaded without a message
    said.clear()
    _, info2 = demo.demo_table(limb_model, True, said.append)
    assert said == [] and info2["status"] == "cached"


def test_browserless_machine_still_writes_the_html(tmp_path, monkeypatch, limb_model):
    from limb.app import demo
    from limb.viz import browser

    monkeypatch.setattr(browser, "find_chromium", lambda: None)
    m = len(limb_model.muscles.names)
    Q = np.zeros((3, limb_model.n))
    Q[:, limb_model.knee_index] = np.radians([10.0, 40.0, 70.0])
    from online.estimator import BatchResult

    b = BatchResult.empty(3, m, limb_model.n, limb_model.muscles.names)
    b.activations[:] = 0.2
    sq = {"Q": Q, "force": np.tile([0.0, 300.0, 0.0], (3, 1)),
          "point": np.tile([0.0, -0.9, 0.1], (3, 1)), "qp": {"batch": b}}
    notes: list[str] = []
    settings = demo.DemoSettings.make(True)
    png, seconds = demo._screenshot(tmp_path, limb_model, sq, settings, notes)
    html = demo._html(tmp_path, limb_model, sq, settings)
    assert png is None and seconds >= 0.0 and not (tmp_path / "limb_squat.png").exists()
    assert html == tmp_path / "limb_squat.html" and html.stat().st_size > 1000
    assert len(notes) == 1 and notes[0].startswith("no screenshot: ")
    assert notes[0].endswith(f"; the HTML page is {html}")


def test_demo_is_registered():
    from limb.cli import COMMAND_MODULES, build_parser

    assert "limb.app.commands.demo" in COMMAND_MODULES
    args = build_parser().parse_args(["demo"])
    assert args.out == "limb-demo" and not args.quick and not args.no_browser
    assert Path(args.out).name == "limb-demo"


def test_a_previous_report_is_said_to_be_replaced(tmp_path, capsys):
    from limb.app.demo import prepare_out_dir

    prepare_out_dir(tmp_path / "r")
    assert "replacing" not in capsys.readouterr().err
    (tmp_path / "r" / "summary.txt").write_text("x")
    prepare_out_dir(tmp_path / "r")
    assert capsys.readouterr().err == (f"limb demo: note: replacing the previous report in "
                                       f"{tmp_path / 'r'}\n")
