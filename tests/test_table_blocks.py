"""Format-3 coefficient tables: blocks from the structural zeros, band unions, the parallel
build, format 2 read as one block, and the load-time checks of every index array."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from limb.artefact import load_artefact, save_artefact
from limb.errors import ArtefactError
from limb.io.coordinates import coordinates_from_storage, write_coordinates_mot
from limb.io.storage import read_table
from limb.paths import MusclePaths
from offline_tables.band import BandUnion, EnvelopeBand, default_band
from offline_tables.fdof import generic_squat
from offline_tables.table import BuildSettings, build_table, structural_blocks
from online.table import TABLE_KIND, CoefficientTable, monomial_pairs

ROOT = Path(__file__).resolve().parents[1]
SMALL = BuildSettings(knee_step=math.radians(5.0), check_points=150, refinements=1)
TOL_MM = 0.1


def _union(model) -> BandUnion:
    """The generic squat on knee 30..60 deg united with a small hand-made gait-like envelope
    on knee 20..50 deg (hip -10..15 deg: away from the squat's hip band)."""
    sq = dataclasses.replace(generic_squat(model.coordinates),
                             knee_range=(math.radians(30.0), math.radians(60.0)))
    th = np.radians([20.0, 35.0, 50.0])
    c = list(model.coordinates)
    lo = np.zeros((3, model.n))
    hi = np.zeros((3, model.n))
    for name, a, b in (("hip_flexion", -10.0, 15.0), ("hip_adduction", -4.0, 4.0),
                       ("hip_rotation", -4.0, 3.0), ("ankle_dorsiflexion", -8.0, 12.0),
                       ("subtalar_inversion", -5.0, 5.0)):
        lo[:, c.index(name)], hi[:, c.index(name)] = math.radians(a), math.radians(b)
    lo[:, model.knee_index] = hi[:, model.knee_index] = th
    env = EnvelopeBand(model.coordinates, model.knee_index, th, lo, hi, "gait-like", {})
    return BandUnion((sq, env))


@pytest.fixture(scope="module")
def union_table(tmp_path_factory, limb_model):
    path = tmp_path_factory.mktemp("blocks") / "union.npz"
    rep = build_table(limb_model, _union(limb_model), path, settings=SMALL, progress=False,
                      jobs=1)
    return path, rep, CoefficientTable.load(path, limb_model)


def test_blocks_follow_the_structural_zeros(union_table, limb_model):
    _, _, t = union_table
    names = limb_model.coordinates
    got = {tuple(names[j] for j in c) for c in t.block_coordinates}
    hip = ("hip_flexion", "hip_adduction", "hip_rotation")
    assert got == {hip, hip + ("knee_flexion",), ("knee_flexion",),
                   ("knee_flexion", "ankle_dorsiflexion", "subtalar_inversion"),
                   ("ankle_dorsiflexion", "subtalar_inversion")}
    n, m = t.n, t.m
    nr = n + 2
    lengths = np.concatenate([c[c >= nr * m] for c in t.block_columns]) - nr * m
    assert sorted(lengths.tolist()) == list(range(m))  # every muscle in one block
    # from the zeros only, for any model: a made-up pattern of 3 coordinates and 4 muscles
    nz = np.zeros((3 + 2) * 4, dtype=bool).reshape(5, 4)
    nz[0, 0] = nz[2, 0] = True  # muscle 0: coordinates 0 and 2
    nz[1, 1] = nz[3, 1] = True  # muscle 1: coordinate 1 and the knee translations: knee = 1
    nz[0, 2] = nz[2, 2] = True  # muscle 2: like muscle 0
    nz[2, 3] = True
    blocks = structural_blocks(nz.reshape(-1), 3, 4, kn=1)
    assert [b[0] for b in blocks] == [(0, 2), (1,), (2,)]
    np.testing.assert_array_equal(blocks[0][1], [0, 2, 8, 10, 5 * 4 + 0, 5 * 4 + 2])
    assert len(structural_blocks(nz.reshape(-1), 3, 4, kn=1, dense=True)) == 1


def test_union_table_matches_direct_computation(union_table, limb_model):
    _, rep, t = union_table
    assert rep.error["C_max_mm"] <= TOL_MM and rep.error["L_max_mm"] <= TOL_MM
    paths = MusclePaths(limb_model)
    Q = t.sample_in_band(np.random.default_rng(21), 150)
    C, L, T, ok = t.lookup_batch(Q, with_knee_translation=True)
    assert ok.all()
    for s in range(len(Q)):
        g = paths.at(Q[s])
        assert np.abs(C[s] - g.C).max() * 1e3 <= TOL_MM
        assert np.abs(L[s] - g.lengths).max() * 1e3 <= TOL_MM
        assert np.abs(T[s] - g.C_knee_translation).max() < 5e-3


def test_union_contains_each_member_band(union_table, limb_model):
    _, _, t = union_table
    rng = np.random.default_rng(4)
    r = np.asarray(limb_model.ranges)
    for member in _union(limb_model).members:
        lo, hi = member.knee_range
        th = rng.uniform(lo, hi, 400)
        b = member.boxes(th)
        b[:, 0] = np.maximum(b[:, 0], r[:, 0])
        b[:, 1] = np.minimum(b[:, 1], r[:, 1])
        q = rng.uniform(b[:, 0], b[:, 1])
        # its box's corners (1e-9 rad inside: the node boxes' interpolation rounds)
        corners = np.where(rng.random(q.shape) < 0.5, b[:, 0] + 1e-9, b[:, 1] - 1e-9)
        for Q in (q, corners):
            Q[:, limb_model.knee_index] = th
            assert t.in_band_batch(Q).all(), member.source
    outside = np.radians([[-30.0, 0, 0, 40.0, 0, 0], [40.0, 0, 0, 15.0, 0, 0]])
    assert not t.in_band_batch(outside).any()  # hip between the members; knee below both


def test_parallel_build_equals_the_serial_build(union_table, tmp_path, limb_model):
    path, _, _ = union_table
    par = tmp_path / "parallel.npz"
    rep = build_table(limb_model, _union(limb_model), par, settings=SMALL, progress=False,
                      jobs=2)
    assert rep.jobs == 2
    a, b = load_artefact(path, TABLE_KIND), load_artefact(par, TABLE_KIND)
    assert set(a.arrays) == set(b.arrays)
    for k in a.arrays:
        assert a.arrays[k].dtype == b.arrays[k].dtype
        assert a.arrays[k].tobytes() == b.arrays[k].tobytes(), k
    assert a.meta["interpolation_error"] == b.meta["interpolation_error"]


def _as_format_2(arrays: dict, n: int) -> dict:
    """A one-block, every-cell-tabled format-3 table in the format-2 layout."""
    N = arrays["theta_nodes"].size
    K = 1 + n + n * (n + 1) // 2
    P = arrays["columns"].size
    row_base = -np.ones(N, dtype=np.int64)
    cut_start = np.zeros(N + 1, dtype=np.int64)
    cc, cv, cs = [], [], []
    for i in range(N):
        cut_start[i] = len(cc)
        g = arrays["node_grid"][0, i]
        if g < 0:
            continue
        rows = arrays["cell_row"][arrays["grid_cell_start"][g]:arrays["grid_cell_start"][g + 1]]
        assert np.all(np.diff(rows) == 1)  # every cell tabled, in order
        row_base[i] = rows[0]
        z = slice(arrays["grid_cut_start"][g], arrays["grid_cut_start"][g + 1])
        cc += arrays["cut_coord"][z].tolist()
        cv += arrays["cut_value"][z].tolist()
        cs += arrays["cut_stride"][z].tolist()
    cut_start[N] = len(cc)
    return {"theta_nodes": arrays["theta_nodes"], "box": arrays["box"],
            "ranges": arrays["ranges"], "knee_range": arrays["knee_range"],
            "centres": arrays["centres"], "M": arrays["M"].reshape(-1, K, P),
            "row_base": row_base, "cut_start": cut_start,
            "cut_coord": np.array(cc, np.int64), "cut_value": np.array(cv),
            "cut_stride": np.array(cs, np.int64), "pairs": monomial_pairs(n).astype(np.int64),
            "columns": arrays["columns"],
            "mean_nodes": np.zeros((N, n)), "half_width": np.zeros(n)}


def test_dense_table_and_format_2(tmp_path, limb_model, union_table):
    """BuildSettings(blocks=False) is one block over every coordinate; written in the format-2
    layout it loads as format 2 and looks up exactly the same; blocked and dense agree."""
    fd = dataclasses.replace(generic_squat(limb_model.coordinates),
                             knee_range=(math.radians(30.0), math.radians(45.0)))
    st = dataclasses.replace(SMALL, blocks=False, check_points=60)
    p3 = tmp_path / "dense.npz"
    rep = build_table(limb_model, fd, p3, settings=st, progress=False, jobs=1)
    assert rep.error["C_max_mm"] <= TOL_MM
    art = load_artefact(p3, TABLE_KIND)
    t3 = CoefficientTable.from_artefact(art)
    assert t3.n_blocks == 1 and t3.block_coordinates == (tuple(range(limb_model.n)),)
    p2 = tmp_path / "format2.npz"
    save_artefact(p2, TABLE_KIND, {**art.meta, "table_format_version": 2},
                  _as_format_2(dict(art.arrays), limb_model.n))
    t2 = CoefficientTable.load(p2, limb_model)
    assert t2.format_version == 2 and "format 2" in t2.info()
    Q = t3.sample_in_band(np.random.default_rng(2), 100)
    np.testing.assert_array_equal(t2.lookup_batch(Q)[0], t3.lookup_batch(Q)[0])
    Cb, _, okb = union_table[2].lookup_batch(Q)
    assert okb.all() and np.abs(Cb - t3.lookup_batch(Q)[0]).max() * 1e3 <= 2 * TOL_MM


def _bad(arrays: dict, name: str) -> dict:
    a = {k: v.copy() for k, v in arrays.items()}
    if name == "cell_row":
        a["cell_row"][-1] = 10**6  # the last index
    elif name == "node_grid":
        a["node_grid"][-1, -1] = a["grid_cut_start"].size  # one past the last grid
    elif name == "theta_nodes":
        a["theta_nodes"][[3, 4]] = a["theta_nodes"][[4, 3]]
    elif name == "M":
        a["M"][-1] = np.nan
    elif name == "M_size":
        a["M"] = a["M"][:-1]
    elif name == "cut_coord":
        g = int(a["node_grid"][0, 0])  # block 0 is hip-only: give its grid an ankle cut
        a["cut_coord"][a["grid_cut_start"][g + 1] - 1] = 4  # its last cut
    elif name == "cut_value":
        z = int(np.flatnonzero(np.diff(a["cut_coord"]) == 0)[0])
        a["cut_value"][[z, z + 1]] = a["cut_value"][[z + 1, z]]
    elif name == "columns":
        a["columns"][0] = a["columns"][1]
    elif name == "missing":
        del a["cell_row"]
    return a


@pytest.mark.parametrize("name, words", [
    ("cell_row", "holds rows outside"), ("node_grid", "node_grid"),
    ("theta_nodes", "non-decreasing"), ("M", "non-finite"), ("M_size", "block_M_start"),
    ("cut_coord", "cuts coordinates outside block"), ("cut_value", "increasing values"),
    ("columns", "distinct value indices"), ("missing", "arrays lacking: cell_row")])
def test_an_inconsistent_table_is_refused_at_load(union_table, tmp_path, limb_model, name,
                                                  words):
    path = union_table[0]
    art = load_artefact(path, TABLE_KIND)
    bad = tmp_path / f"bad-{name}.npz"
    save_artefact(bad, TABLE_KIND, art.meta, _bad(dict(art.arrays), name))  # a valid hash
    with pytest.raises(ArtefactError) as exc:
        CoefficientTable.load(bad, limb_model)
    assert exc.value.reason == "corrupted"
    msg = str(exc.value)
    assert msg.startswith(f"{TABLE_KIND} artefact '{bad}' is corrupted (") and words in msg
    assert msg.endswith(f"-o {bad}'") and "\n" not in msg


def test_unknown_table_format_is_refused(union_table, tmp_path, limb_model):
    art = load_artefact(union_table[0], TABLE_KIND)
    p = tmp_path / "v9.npz"
    save_artefact(p, TABLE_KIND, {**art.meta, "table_format_version": 9}, art.arrays)
    with pytest.raises(ArtefactError, match="has table format 9; this limb reads formats 2, 3"):
        CoefficientTable.load(p, limb_model)


def test_default_band_covers_the_bundled_walks(tmp_path, limb_model):
    """A coarse table over the default band (the band is what decides membership): >= 95 %
    of subject01 walk1 and walk36 in band, the squats mostly too."""
    coarse = BuildSettings(knee_step_fraction=0.1, check_points=0, axis_tolerance=1e-3,
                           refinements=0, probes=0, max_subdivisions=5)
    p = tmp_path / "coarse.npz"
    build_table(limb_model, default_band(limb_model.coordinates), p, settings=coarse,
                progress=False, jobs=1)
    t = CoefficientTable.load(p, limb_model)
    for f in ("tests/fixtures/subject01/subject01_walk1_ik.mot",
              "limb/data/ceinmsrt_subj06/walk36_knee/ik.sto",
              "limb/data/ceinmsrt_subj06/walk36/ik.sto"):  # (its hip columns are missing: 0)
        Q = coordinates_from_storage(read_table(ROOT / f), missing="zero")
        assert t.in_band_batch(Q).mean() >= 0.95, f
    Q = coordinates_from_storage(read_table(ROOT / "limb/data/squat/squat_6kg_ik.mot"))
    assert t.in_band_batch(Q).mean() >= 0.9


def test_progress_lines_reach_a_log(tmp_path):
    """With stdout and stderr redirected to files the build still reports its progress, one
    line per 10 % with the elapsed and remaining time."""
    t = np.linspace(0.0, 4.0, 400)
    q = np.zeros((400, 6))
    q[:, 3] = math.radians(20.0) * (1.0 - np.cos(math.pi * t)) + math.radians(30.0)
    q[:, 0] = 0.8 * q[:, 3]
    trial = tmp_path / "trial.mot"
    write_coordinates_mot(trial, t, q)
    out, err = tmp_path / "out.log", tmp_path / "err.log"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with open(out, "w") as fo, open(err, "w") as fe:
        rc = subprocess.run([sys.executable, "-m", "limb.cli", "tables", "build",
                             "--calibration", str(trial), "--knee-step-deg", "8", "--check",
                             "0", "--jobs", "1", "-o", str(tmp_path / "t.npz")],
                            stdout=fo, stderr=fe, env=env, cwd=tmp_path, check=False).returncode
    assert rc == 0, err.read_text()
    lines = [x for x in err.read_text().splitlines() if "% (" in x]
    assert len(lines) >= 5 and lines[-1].startswith("coefficient table: 100 % (")
    assert all("s elapsed" in x for x in lines)
    # the first line's time includes the workers' start-up: no estimate from it; the others
    # estimate from the rate since
    assert "left" not in lines[0] and all("s elapsed, about" in x for x in lines[1:-1])
    assert "wrote" in out.read_text()


def test_the_default_table_is_within_0_1_mm_at_40000_configurations(limb_model):
    """#11 item 1's bound over many more configurations than the build's own check: at most
    0.1 mm in every moment arm and length at 40,000 random in-band configurations (seed 1).
    With one random corner probed per cell, the ankle-only block's worst corner (ankle at its
    40 deg limit, ext_dig_r) was missed there: 0.102 mm; every corner of every cell is probed
    now (``BuildSettings.corner_dims``): 0.073 mm."""
    from offline_tables.cache import default_table
    from offline_tables.table import measure_error

    assert BuildSettings().corner_dims == 4
    t = CoefficientTable.load(default_table(limb_model), limb_model)
    err = measure_error(t, MusclePaths(limb_model), 40000, 1)
    assert err["C_max_mm"] <= TOL_MM and err["L_max_mm"] <= TOL_MM, err
