from __future__ import annotations

import math

import numpy as np
import pytest

from limb.cli import main
from limb.conventions import COORDINATES
from limb.io.coordinates import write_coordinates_mot
from limb.model import LimbModel
from online.table import CoefficientTable


def _squat(path, n=600):
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 6.0, n)
    th = math.radians(25.0) * (1.0 - np.cos(2.0 * math.pi * t / 2.0)) + math.radians(20.0)
    q = np.zeros((n, 6))
    q[:, COORDINATES.index("knee_flexion")] = th
    q[:, COORDINATES.index("hip_flexion")] = 0.8 * th + rng.normal(0, 0.01, n)
    q[:, COORDINATES.index("ankle_dorsiflexion")] = 0.3 * th + rng.normal(0, 0.01, n)
    write_coordinates_mot(path, t, q)


def test_build_and_info(tmp_path, capsys):
    trial = tmp_path / "squat.mot"
    _squat(trial)
    out = tmp_path / "t.npz"
    rc = main(["tables", "build", "--calibration", str(trial), "--lock",
               "subtalar_inversion=0", "--knee-step-deg", "5", "--check", "30",
               "--knee-interpolation", "blend", "--no-progress", "-o", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "hip_flexion" in text and "R2" in text and f"wrote {out}" in text
    assert "interpolation error at 30 random in-band configurations (seed 0)" in text
    model = LimbModel(lock={"subtalar_inversion": 0.0})
    table = CoefficientTable.load(out, model)
    assert table.meta["fdof"]["source"] == "squat.mot"
    assert table.knee_interpolation == "blend"
    lo, hi = table.knee_range
    assert math.degrees(lo) == pytest.approx(20.0 - 5.0, abs=0.05)
    assert math.degrees(hi) <= 70.0 + 5.0
    assert main(["tables", "info", str(out), "--lock", "subtalar_inversion=0"]) == 0
    assert "coefficient table, format 3" in capsys.readouterr().out
    # the full model does not match the 5-coordinate table: a typed error, exit code 2
    assert main(["tables", "info", str(out)]) == 2
    err = capsys.readouterr().err
    assert "is stale" in err and f"-o {out}" in err



def test_two_calibrations_build_the_union(tmp_path, capsys):
    """--calibration twice: the table covers each trial's band (here two squats over different
    knee ranges and hip couplings); --envelope makes each band the trial's envelope."""
    from limb.io.coordinates import coordinates_from_storage
    from limb.io.storage import read_table

    a, b = tmp_path / "a.mot", tmp_path / "b.mot"
    _squat(a)
    t = np.linspace(0.0, 6.0, 600)
    q = np.zeros((600, 6))
    th = math.radians(15.0) * (1.0 - np.cos(math.pi * t)) + math.radians(75.0)
    q[:, COORDINATES.index("knee_flexion")] = th
    q[:, COORDINATES.index("hip_flexion")] = 0.3 * th
    write_coordinates_mot(b, t, q)
    model = LimbModel(lock={"subtalar_inversion": 0.0})
    for extra in ([], ["--envelope"]):
        out = tmp_path / f"u{len(extra)}.npz"
        rc = main(["tables", "build", "--calibration", str(a), "--calibration", str(b),
                   *extra, "--lock", "subtalar_inversion=0", "--knee-step-deg", "6",
                   "--check", "30", "--no-progress", "-o", str(out)])
        assert rc == 0
        text = capsys.readouterr().out
        assert f"wrote {out}" in text
        table = CoefficientTable.load(out, model)
        assert [d["source"] for d in table.meta["bands"]] == ["a.mot", "b.mot"]
        assert table.meta["fdof"]["source"] == "a.mot + b.mot"
        lo, hi = table.knee_range
        assert math.degrees(lo) == pytest.approx(15.0, abs=0.05)
        assert math.degrees(hi) == pytest.approx(105.0 + 5.0, abs=0.05)
        for trial in (a, b):
            Q = coordinates_from_storage(read_table(trial))[:, :5]
            assert table.in_band_batch(Q).mean() >= 0.97, (extra, trial)
            # the build says how much of each trial its table serves (no hint above 90 %)
            n_in = int(table.in_band_batch(Q).sum())
            assert (f"calibration trial {trial}: {n_in} of {len(Q)} samples "
                    f"({100 * n_in / len(Q):.1f} %) in the table's band\n") in text
    assert main(["tables", "build", "--jobs", "0", "-o", str(tmp_path / "x.npz")]) == 2
    assert "--jobs 0 must be >= 1" in capsys.readouterr().err
