from __future__ import annotations

import dataclasses
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from online_problems import under_foot

from limb.artefact import load_artefact, save_artefact
from limb.errors import ArtefactError, InputError
from limb.model import LimbModel, default_model_dir
from limb.paths import COND_TOL, MusclePaths
from offline_tables.fdof import generic_squat
from offline_tables.table import BuildSettings, breakpoints, build_table
from online.table import TABLE_KIND, CoefficientTable, rebuild_hint

# a small, fast table: knee 30..70 deg (it holds knee breakpoints and the iliacus/psoas
# hip-flexion switch at 45 deg, crossed by the generic hip band near knee 56 deg), 4 deg steps
SMALL = BuildSettings(knee_step=math.radians(4.0), check_points=200, refinements=1)
TOL_MM = 0.1  # the table's target: max moment-arm error 0.1 mm


def _small_fdof(model):
    fd = generic_squat(model.coordinates)
    return dataclasses.replace(fd, knee_range=(math.radians(30.0), math.radians(70.0)))


@pytest.fixture(scope="module")
def built(tmp_path_factory, limb_model):
    path = tmp_path_factory.mktemp("table") / "small.npz"
    report = build_table(limb_model, _small_fdof(limb_model), path, settings=SMALL,
                         progress=False)
    return path, report


@pytest.fixture(scope="module")
def table(built, limb_model):
    return CoefficientTable.load(built[0], limb_model)


def test_breakpoints_from_the_muscle_set(limb_model):
    brk = breakpoints(limb_model)
    hip = limb_model.coordinate_index("hip_flexion")
    knee = limb_model.knee_index
    # iliacus/psoas: ConditionalPathPoint on hip_flexion_r in [-1.5708, 0.785398]
    assert brk[hip] == pytest.approx([0.785398 + COND_TOL])
    # vas_lat_r: knee_angle_r in [-2.61799, -1.92004], active while -knee <= -1.92004 + tol:
    # the knee flexion switch is at 1.92004 - tol
    assert any(abs(b - (1.92004 - COND_TOL)) < 1e-12 for b in brk[knee])
    assert brk[knee] == sorted(brk[knee])


def test_report_and_meta(built, table, limb_model):
    path, rep = built
    assert rep.file_bytes == path.stat().st_size
    meta = table.meta
    assert meta["urdf_sha256"] == limb_model.urdf_sha256
    assert meta["muscle_set_sha256"] == limb_model.muscle_set_sha256
    assert meta["coordinates"] == list(limb_model.coordinates)
    assert meta["muscles"] == list(limb_model.muscles.names)
    assert meta["interpolation_error"]["n"] == 200
    assert meta["interpolation_error"]["C_max_mm"] == rep.error["C_max_mm"]
    assert meta["fdof"]["source"] == "generic-squat"
    assert "knee_breakpoints" in meta["grid"]
    assert table.n_expansions == rep.n_expansions
    assert "moment arm max" in table.info()


def test_table_matches_direct_computation(table, limb_model):
    paths = MusclePaths(limb_model)
    Q = table.sample_in_band(np.random.default_rng(123), 150)
    C, L, ok = table.lookup_batch(Q)
    assert ok.all()
    errC = max(np.abs(C[s] - paths.at(Q[s]).C).max() for s in range(len(Q)))
    errL = max(np.abs(L[s] - paths.at(Q[s]).lengths).max() for s in range(len(Q)))
    assert errC * 1e3 <= TOL_MM
    assert errL * 1e3 <= TOL_MM
    # and the table is not trivially right: the coefficients vary over the band
    assert np.ptp(C[:, limb_model.knee_index], axis=0).max() > 0.01


def test_streaming_equals_batch_and_fills_in_place(table):
    Q = table.sample_in_band(np.random.default_rng(7), 40)
    C, L, _ = table.lookup_batch(Q)
    oc = np.full((table.n, table.m), -1.0)
    ol = np.full(table.m, -1.0)
    ids = (id(oc), id(ol))
    for s in range(len(Q)):
        assert table.lookup(Q[s], oc, ol)
        np.testing.assert_allclose(oc, C[s], atol=1e-12)
        np.testing.assert_allclose(ol, L[s], atol=1e-12)
        assert table.in_band(Q[s])
    assert (id(oc), id(ol)) == ids


def test_continuity_inside_a_knee_piece(table, limb_model):
    # across a node the lookup is continuous (the nearest node is the node itself on both
    # sides; the blend is continuous): lookups 1e-7 rad apart agree closely
    nodes = table.theta_nodes
    fd = _small_fdof(limb_model)
    oc1 = np.empty((table.n, table.m))
    oc2 = np.empty_like(oc1)
    ol = np.empty(table.m)
    interior = [x for x in nodes[1:-1] if np.sum(nodes == x) == 1]
    assert interior
    for x in interior[:5]:
        q1 = fd.mean(x - 1e-7)
        q2 = fd.mean(x + 1e-7)
        assert table.lookup(q1, oc1, ol) and table.lookup(q2, oc2, ol)
        assert np.abs(oc1 - oc2).max() < 1e-6


def _as(built, mode):
    """The built table read with another ``knee_interpolation`` (the expansions are the same)."""
    art = load_artefact(built[0], TABLE_KIND)
    return CoefficientTable(dict(art.arrays), {**art.meta, "knee_interpolation": mode})


def test_knee_interpolation_nearest_and_blend(built, table, limb_model):
    """The default table takes the nearest node's expansion: it jumps at the middle between
    two nodes by at most twice the build's node tolerance, and the blend does not jump there;
    both equal the module docstring's formula (lookup_reference) and the direct geometry."""
    assert table.meta["knee_interpolation"] == "nearest" == table.knee_interpolation
    assert "knee interpolation: the nearest node's expansion" in table.info()
    blend = _as(built, "blend")
    assert blend.knee_interpolation == "blend" and "two-node blend" in blend.info()
    nodes = table.theta_nodes
    fd = _small_fdof(limb_model)
    paths = MusclePaths(limb_model)
    C1, C2, L = np.empty((table.n, table.m)), np.empty((table.n, table.m)), np.empty(table.m)
    jumps = []
    for a, b in zip(nodes[:-1], nodes[1:], strict=True):
        if b - a < 1e-3:
            continue  # (a breakpoint's two nodes)
        mid = 0.5 * (a + b)
        qa, qb = fd.mean(mid - 1e-7), fd.mean(mid + 1e-7)
        assert table.lookup(qa, C1, L) and table.lookup(qb, C2, L)
        jumps.append(float(np.abs(C1 - C2).max()))
        for q, C in ((qa, C1), (qb, C2)):
            ref = table.lookup_reference(q)
            assert ref is not None and np.abs(C - ref[0]).max() < 1e-6
            assert np.abs(C - paths.at(q, check=False).C).max() < TOL_MM * 1e-3
        assert blend.lookup(qa, C1, L) and blend.lookup(qb, C2, L)
        assert np.abs(C1 - C2).max() < 1e-6
        ref = blend.lookup_reference(qa)
        assert ref is not None and np.abs(C1 - ref[0]).max() < 1e-6
    assert len(jumps) >= 5 and max(jumps) > 1e-9  # the nearest node does jump, a little
    assert max(jumps) <= 2 * SMALL.node_tolerance
    # the blend's membership needs both nodes' cells: the nearest node's serves at least as
    # much of the band
    Q = blend.sample_in_band(np.random.default_rng(3), 300)
    assert table.in_band_batch(Q).all()


def test_a_table_of_an_unknown_knee_interpolation_is_refused(built):
    art = load_artefact(built[0], TABLE_KIND)
    with pytest.raises(ArtefactError, match="knee_interpolation 'linear' is not one of "
                                            "nearest, blend"):
        CoefficientTable(dict(art.arrays), {**art.meta, "knee_interpolation": "linear"})
    # a table written before the key (limb <= session 16) is read as the blend it was
    # measured with
    meta = {k: v for k, v in art.meta.items() if k != "knee_interpolation"}
    assert CoefficientTable(dict(art.arrays), meta).knee_interpolation == "blend"


def test_out_of_band(table, limb_model):
    fd = _small_fdof(limb_model)
    hip = limb_model.coordinate_index("hip_flexion")
    q = fd.mean(math.radians(50.0))
    oc = np.full((table.n, table.m), 7.0)
    ol = np.full(table.m, 7.0)
    assert table.lookup(q, oc, ol)
    outside = q.copy()
    outside[hip] += fd.half_width[hip] + 0.01
    knee_out = fd.mean(math.radians(80.0))  # beyond the 30..70 deg span
    nan = q.copy()
    nan[0] = np.nan
    oc[:] = 7.0
    ol[:] = 7.0
    for bad in (outside, knee_out, nan):
        assert not table.in_band(bad)
        assert not table.lookup(bad, oc, ol)
    assert (oc == 7.0).all() and (ol == 7.0).all()  # untouched
    C, L, ok = table.lookup_batch(np.stack([q, outside, knee_out, nan]))
    assert ok.tolist() == [True, False, False, False]
    assert np.isnan(C[1:]).all() and np.isnan(L[1:]).all() and np.isfinite(C[0]).all()
    with pytest.raises(InputError, match=r"Q must have shape \(N, 6\)"):
        table.lookup_batch(np.zeros((3, 5)))


def test_round_trip_bit_for_bit(built, table, tmp_path):
    path = built[0]
    art = load_artefact(path, TABLE_KIND)
    copy = tmp_path / "copy.npz"
    digest = save_artefact(copy, TABLE_KIND, art.meta, art.arrays)
    again = load_artefact(copy, TABLE_KIND)
    assert again.content_sha256 == digest  # (the hash covers created_utc, so it may differ
    # from the original's; what must not differ is every array and the meta)
    assert set(again.arrays) == set(art.arrays)
    for k, a in art.arrays.items():
        b = again.arrays[k]
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    assert again.meta == art.meta
    t1 = CoefficientTable.from_artefact(art)
    t2 = CoefficientTable.from_artefact(again)
    Q = t1.sample_in_band(np.random.default_rng(0), 20)
    assert np.array_equal(t1.lookup_batch(Q)[0], t2.lookup_batch(Q)[0])


def _expected_prefix(path: Path) -> str:
    return f"{TABLE_KIND} artefact '{path}' "


def test_tampered_table_is_rejected(built, tmp_path, limb_model):
    raw = bytearray(built[0].read_bytes())
    bad = tmp_path / "tampered.npz"
    raw[len(raw) // 2] ^= 0x01  # inside the coefficient array
    bad.write_bytes(bytes(raw))
    with pytest.raises(ArtefactError) as exc:
        CoefficientTable.load(bad, limb_model)
    assert exc.value.reason == "corrupted"
    msg = str(exc.value)
    assert msg.startswith(_expected_prefix(bad) + "is corrupted (")
    assert msg.endswith("; " + rebuild_hint(bad))


def test_truncated_table_is_rejected(built, tmp_path, limb_model):
    raw = built[0].read_bytes()
    bad = tmp_path / "truncated.npz"
    bad.write_bytes(raw[: len(raw) // 3])
    with pytest.raises(ArtefactError) as exc:
        CoefficientTable.load(bad, limb_model)
    assert exc.value.reason == "truncated"
    assert str(exc.value).startswith(_expected_prefix(bad) + "is truncated (")
    missing = tmp_path / "none.npz"
    with pytest.raises(ArtefactError) as exc:
        CoefficientTable.load(missing, limb_model)
    assert str(exc.value) == f"{_expected_prefix(missing)}is missing; {rebuild_hint(missing)}"


def test_stale_table_is_rejected(built, tmp_path):
    folder = tmp_path / "model"
    shutil.copytree(default_model_dir(), folder,
                    ignore=shutil.ignore_patterns("__pycache__", "__init__.py"))
    urdf = folder / "limb_right.urdf"
    urdf.write_text(urdf.read_text() + "<!-- edited -->\n")
    other = LimbModel(folder)
    with pytest.raises(ArtefactError) as exc:
        CoefficientTable.load(built[0], other)
    assert exc.value.reason == "stale"
    # another model's table (a subject's, or the default table with a subject's model): said
    # as such, with the fix; the generic "rebuild it with -o PATH" would overwrite the cached
    # default table with the other model's
    assert str(exc.value) == (
        f"{_expected_prefix(built[0])}was built for another model ({default_model_dir()}) "
        f"than {folder}: give --model {default_model_dir()} with it (its own model), or "
        "--table default (this model's own table, built on first use); or build one for this "
        "model: 'limb tables build --model DIR -o NEW.npz'")
    locked = LimbModel(lock={"subtalar_inversion": 0.0})
    with pytest.raises(ArtefactError) as exc:
        CoefficientTable.load(built[0], locked)
    assert exc.value.reason == "stale"
    assert "meta['coordinates']" in str(exc.value) and "meta['locked']" in str(exc.value)


def test_wrong_kind_is_rejected(tmp_path, limb_model):
    p = tmp_path / "ankle.npz"
    save_artefact(p, "ankle-params", {"x": 1}, {"a": np.zeros(2)})
    with pytest.raises(ArtefactError) as exc:
        CoefficientTable.load(p, limb_model)
    assert exc.value.reason == "mismatch"
    assert str(exc.value) == (
        f"{_expected_prefix(p)}holds a \"ankle-params\" artefact, not \"coefficient-table\"; "
        f"{rebuild_hint(p)}"
    )


def test_locked_model_table(tmp_path):
    model = LimbModel(lock={"subtalar_inversion": 0.0})
    fd = _small_fdof(model)
    path = tmp_path / "five.npz"
    rep = build_table(model, fd, path, settings=dataclasses.replace(SMALL, check_points=50),
                      progress=False)
    t = CoefficientTable.load(path, model)
    assert t.n == 5 and t.K == 1 + 5 + 15
    assert rep.error["C_max_mm"] <= TOL_MM
    with pytest.raises(InputError, match="band 'generic-squat' coordinates"):
        build_table(model, generic_squat(), tmp_path / "x.npz", settings=SMALL, progress=False)


def test_online_does_not_import_offline_code():
    code = ("import sys, online.table; from online.table import CoefficientTable; "
            "print(any(m.startswith('offline_tables') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_bad_settings():
    with pytest.raises(InputError, match="knee_step_fraction = 0.9"):
        BuildSettings(knee_step_fraction=0.9)
    with pytest.raises(InputError, match="dtype 'float16' is not allowed"):
        BuildSettings(dtype="float16")
    with pytest.raises(InputError, match=r"^corner_dims = -1 must be >= 0$"):
        BuildSettings(corner_dims=-1)
    with pytest.raises(InputError, match=r"^knee_interpolation 'linear' is not allowed; "
                                         r"valid: nearest, blend$"):
        BuildSettings(knee_interpolation="linear")


def test_knee_translation_rows_and_estimator_with_table(table, limb_model):
    from online.estimator import FLAG_OUT_OF_BAND, ForceEstimator

    paths = MusclePaths(limb_model)
    Q = table.sample_in_band(np.random.default_rng(5), 30)
    C, L, T, ok = table.lookup_batch(Q, with_knee_translation=True)
    assert ok.all()
    errT = max(np.abs(T[s] - paths.at(Q[s]).C_knee_translation).max() for s in range(len(Q)))
    assert errT < 5e-3  # dimensionless (stored times a 0.05 m lever, table tolerance in m)
    with_table = ForceEstimator(limb_model, table, solver="qp")
    direct = ForceEstimator(limb_model, None, solver="qp")
    for q in Q[:10]:
        F, P = np.array([10.0, 250.0, 0.0]), under_foot(limb_model, q)
        a = with_table.step(q, F, P).copy()
        b = direct.step(q, F, P).copy()
        assert a.flags == b.flags == 0
        # 0.1 mm moment-arm accuracy -> forces within a few newtons
        assert np.abs(a.forces - b.forces).max() < 0.02 * np.abs(b.forces).max() + 1.0
        assert np.abs(a.knee - b.knee).max() < 0.02 * np.abs(b.knee).max() + 1.0
    out = np.radians([40.0, 0.0, 0.0, 100.0, 0.0, 0.0])  # knee 100 deg: outside this table
    assert with_table.step(out, F, under_foot(limb_model, out)).flags & FLAG_OUT_OF_BAND


@pytest.mark.parametrize("solver", ["closed-form", "qp"])
def test_compiled_tick_equals_the_general_path(table, limb_model, solver):
    from online.estimator import ForceEstimator

    fast = ForceEstimator(limb_model, table, solver=solver)
    slow = ForceEstimator(limb_model, table, solver=solver, compiled=False)  # the reference
    Q = table.sample_in_band(np.random.default_rng(11), 8)
    F, M = np.array([15.0, 240.0, -5.0]), np.zeros(3)
    for q in Q:
        P = under_foot(limb_model, q)
        a = fast.step(q, F, P, M).copy()
        b = slow.step(q, F, P, M).copy()
        assert a.flags == b.flags
        assert np.abs(a.tau - b.tau).max() < 1e-9  # compiled chain == Pinocchio
        # closed form: round-off; QP: two warm-started ProxSuite runs agree to its tolerance
        tol_act = 1e-10 if solver == "closed-form" else 1e-5
        assert np.abs(a.activations - b.activations).max() < tol_act
        assert np.abs(a.knee - b.knee).max() < 1e-3 * max(1.0, np.abs(b.knee).max())
    out = np.radians([40.0, 0.0, 0.0, 100.0, 0.0, 0.0])  # out of this table's band
    P = under_foot(limb_model, out)
    assert fast.step(out, F, P, M).flags == slow.step(out, F, P, M).flags


def test_grouped_lookup_equals_the_stored_expansions(table, limb_model):
    """The load-time regrouping (dropped entries below PRUNE_TOL, float32) changes the lookup
    by less than PRUNE_TOL per dropped monomial against the module docstring's formula on the
    stored expansions (CoefficientTable.lookup_reference), and some entries are dropped."""
    from online.table import PRUNE_TOL

    ar = table.arrays()
    assert ar.Mg.size < sum(table._block_M(b).size for b in range(table.n_blocks))
    assert table.n_blocks >= 3 and ar.blk[-1, 6] >= table.n_blocks  # coefficient groups
    n, m = table.n, table.m
    C, L, T = np.zeros((n, m)), np.zeros(m), np.zeros((2, m))
    worst = 0.0
    for q in table.sample_in_band(np.random.default_rng(5), 200):
        assert table.lookup(q, C, L, T)
        ref = table.lookup_reference(q)
        assert ref is not None
        worst = max(worst, float(np.abs(C - ref[0]).max()), float(np.abs(L - ref[1]).max()),
                    0.05 * float(np.abs(T - ref[2]).max()))
    assert worst < table.K * PRUNE_TOL + 1e-7  # float32 products: ~1e-8 m
    out = np.radians([40.0, 0.0, 0.0, 100.0, 0.0, 0.0])
    assert table.lookup_reference(out) is None and not table.in_band(out)


def test_batch_with_table_equals_streaming_in_every_field(table, limb_model):
    """Two-pass batch (served samples, then NEED_DIRECT ones) == streaming steps, every output
    field and flag, with in-band, out-of-band, out-of-range and non-finite rows mixed."""
    from online.estimator import FLAG_OUT_OF_BAND, FLAG_OUT_OF_RANGE, ForceEstimator

    est = ForceEstimator(limb_model, table)
    Q = table.sample_in_band(np.random.default_rng(8), 12)
    Q = np.vstack([Q, np.radians([[40.0, 0, 0, 100.0, 0, 0],    # knee 100: out of this band
                                  [40.0, 0, 0, 50.0, 60.0, 0],  # ankle 60: out of range
                                  [np.nan, 0, 0, 50.0, 0, 0]])])
    N = Q.shape[0]
    F = np.tile([10.0, 250.0, -5.0], (N, 1))
    P = np.nan_to_num(under_foot(limb_model, Q))  # the NaN row stays the q's
    M = np.tile([0.0, 0.0, 0.5], (N, 1))
    out = est.run(Q, F, P, M)
    assert out.flags[12] & FLAG_OUT_OF_BAND and out.flags[13] & FLAG_OUT_OF_RANGE
    for i in range(N):
        r = est.step(Q[i], F[i], P[i], M[i])
        assert out.flags[i] == r.flags, i
        for name, got, want in (("forces", out.forces[i], r.forces),
                                ("activations", out.activations[i], r.activations),
                                ("tau", out.tau[i], r.tau), ("residual", out.residual[i],
                                                             r.residual),
                                ("knee", out.knee[i], r.knee)):
            if i == N - 1:
                assert np.all(np.isnan(got)), name
            else:
                assert np.all(np.isfinite(got)), (i, name)
                assert np.abs(got - want).max() <= 1e-8 * max(1.0, np.abs(want).max()), (i, name)


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
def test_compiled_tick_computes_out_of_band_samples_directly(table, limb_model, solver):
    """Out of the band or the model's range, the tick computes the coefficients with the
    compiled geometry (online.geometry): same flags and forces as the Pinocchio path."""
    from online.estimator import FLAG_OUT_OF_BAND, FLAG_OUT_OF_RANGE, ForceEstimator

    fast = ForceEstimator(limb_model, table, solver=solver)
    assert fast.engine.has_geo
    slow = ForceEstimator(limb_model, table, solver=solver, compiled=False)
    Q = np.radians([[40.0, 0, 0, 100.0, 20.0, 0],    # knee 100 deg: out of this table's band
                    [10.0, 5, -5, 20.0, 0.0, 3],     # knee 20 deg: out of band
                    [60.0, 0, 0, 50.0, -20.0, 0],    # ankle far from the band
                    [40.0, 0, 0, 50.0, 60.0, 0]])    # ankle 60 deg: out of the model's range
    F, M = np.array([15.0, 240.0, -5.0]), np.zeros(3)
    for q in Q:
        P = under_foot(limb_model, q)
        a = fast.step(q, F, P, M).copy()
        b = slow.step(q, F, P, M).copy()
        assert a.flags == b.flags and a.flags & (FLAG_OUT_OF_BAND | FLAG_OUT_OF_RANGE)
        assert np.abs(fast.C - slow.C).max() < 1e-12
        assert np.abs(a.forces - b.forces).max() < 1e-6
        assert np.abs(a.knee - b.knee).max() < 1e-6
