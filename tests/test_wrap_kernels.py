"""online.wrap_kernels: the compiled wrapping equals limb.wrapping (through limb.paths), and
wrapping models run the compiled tick with the Python reference's forces."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import FIXTURES
from online_problems import under_foot
from test_wrapping import GAIT2392, _apply_spec

from limb.conventions import FLAG_INFEASIBLE
from limb.model import LimbModel
from limb.muscleset import MuscleSet
from limb.osim import Muscle, PathPoint, PathWrap, WrapObject, load_osim
from limb.paths import MusclePaths
from limb.wrapping import WrapWarning, wrap_cylinder, wrap_sphere
from online import wrap_kernels as wk
from online.estimator import ForceEstimator
from online.geometry import CompiledGeometry, GeometryArrays
from online.tick import NEED_DIRECT
from online.tick_packed import tick_self

TOL = 1e-12
FD_STEP = 1e-6
FD_TOL = 1e-7
QUADRANTS = ["all", "+x", "-x", "+y", "-y", "+z", "-z"]
STATUS = {None: wk.NO_WRAP, "mandatory": wk.MANDATORY, "wrapped": wk.WRAPPED}


# ----------------------------------------------------------------------------- one segment
def _segments(rng: np.random.Generator, r: float, n: int) -> np.ndarray:
    """(n, 2, 3) segment ends near a surface of radius r: mostly outside, some inside, some
    on opposite sides (cuts), some aligned with the centre."""
    d = rng.normal(size=(n, 2, 3))
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    rad = r * rng.uniform(0.9, 3.0, (n, 2, 1))
    X = d * rad
    X[::7, 1] = -X[::7, 0] * rng.uniform(0.8, 1.5)  # through the centre (sphere: aligned)
    X[::5, :, 2] *= 0.1  # near the cylinder's mid-plane
    return X


@pytest.mark.parametrize("quadrant", QUADRANTS)
def test_cylinder_kernel_equals_reference(quadrant):
    from limb.wrapping import parse_quadrant

    axis, sign = parse_quadrant(quadrant)
    r, length = 0.03, 0.12
    T = np.zeros((2, 3))
    kinds = set()
    for a, b in _segments(np.random.default_rng(1), r, 400):
        ref = wrap_cylinder(a, b, r, length, quadrant)
        st, surf, L = wk.wrap_cylinder(*a, *b, r, length, axis, sign, T)
        assert st == STATUS[None if ref is None else ref.status]
        kinds.add(st)
        if ref is None:
            continue
        assert abs(L - ref.length) < TOL and abs(surf - ref.surface_length) < TOL
        assert np.abs(T[0] - ref.t1).max() < TOL and np.abs(T[1] - ref.t2).max() < TOL
    assert wk.NO_WRAP in kinds and wk.MANDATORY in kinds
    if quadrant != "all" and "z" not in quadrant:
        assert wk.WRAPPED in kinds


@pytest.mark.parametrize("quadrant", QUADRANTS)
def test_sphere_kernel_equals_reference(quadrant):
    from limb.wrapping import parse_quadrant

    axis, sign = parse_quadrant(quadrant)
    r = 0.02
    T = np.zeros((2, 3))
    n_wrapped = 0
    segs = list(_segments(np.random.default_rng(2), r, 400))
    segs.append(np.array([[0.05, 0.0, 0.0], [-0.04, 0.0, 0.0]]))  # aligned with the centre
    segs.append(np.array([[0.0, 0.05, 0.0], [0.0, -0.04, 0.0]]))
    for a, b in segs:
        ref = wrap_sphere(a, b, r, quadrant)
        st, surf, L = wk.wrap_sphere(*a, *b, r, axis, sign, T)
        assert st == STATUS[None if ref is None else ref.status]
        if ref is None:
            continue
        n_wrapped += 1
        assert abs(L - ref.length) < TOL and abs(surf - ref.surface_length) < TOL
        assert np.abs(T[0] - ref.t1).max() < TOL and np.abs(T[1] - ref.t2).max() < TOL
    assert n_wrapped > 50


# ----------------------------------------------------------------------------- synthetic muscles
ORIGIN = PathPoint("o", "fixed", "femur_r", (0.03, -0.20, 0.03))
VIA = PathPoint("v", "fixed", "femur_r", (0.04, -0.33, 0.02))
INSERTION = PathPoint("i", "fixed", "tibia_r", (0.055, 0.025, 0.002))
DISTAL = PathPoint("d", "fixed", "tibia_r", (0.03, -0.10, 0.0))
CALF = (PathPoint("go", "fixed", "femur_r", (-0.02, -0.39, -0.02)),
        PathPoint("gi", "fixed", "calcn_r", (0.0, 0.031, -0.005)))


def _obj(name, kind="cylinder", **kw):  # type: ignore[no-untyped-def]
    d = dict(name=name, kind=kind, body="femur_r", translation=(-0.005, -0.405, 0.0),
             xyz_body_rotation=(0.1, -0.2, 0.05), radius=0.035, length=0.1,
             dimensions=(0.0, 0.0, 0.0), quadrant="+x", active=True)
    d.update(kw)
    return WrapObject(**d)


def _muscle(name, points, wraps):  # type: ignore[no-untyped-def]
    return Muscle(name, "Thelen2003Muscle", 1000.0, 0.1, 0.2, 0.0, points, wraps)


def _wrapping_set() -> MuscleSet:
    """Muscles over every case: each quadrant, a sphere, an ellipsoid (a sphere), two wraps on
    one muscle (re-applied passes), a range over part of the path, an inactive object and a
    torus (ignored), a muscle without wraps."""
    objs = [_obj(f"cyl{q}", quadrant=q) for q in ("+x", "all", "-x", "+y", "-y")]
    objs += [_obj("sph", "sphere", translation=(-0.01, -0.40, 0.0), radius=0.03,
                  quadrant="all"),
             _obj("sphq", "sphere", translation=(-0.01, -0.40, 0.0), radius=0.03,
                  quadrant="+x"),
             _obj("ell", "ellipsoid", translation=(-0.04, -0.42, -0.02),
                  dimensions=(0.012, 0.015, 0.018), quadrant="all"),
             _obj("off", quadrant="all", active=False),
             _obj("tor", "torus", quadrant="all")]
    two = (PathWrap("cyl+x", "hybrid", (-1, -1)), PathWrap("sph", "hybrid", (-1, -1)))
    mus = [_muscle(f"ext{o.quadrant}", (ORIGIN, INSERTION), (PathWrap(o.name, "hybrid",
                                                                      (-1, -1)),))
           for o in objs[:5]]
    mus += [_muscle("ext_sph", (ORIGIN, INSERTION), (PathWrap("sph", "hybrid", (-1, -1)),)),
            _muscle("ext_sphq", (ORIGIN, INSERTION), (PathWrap("sphq", "hybrid", (-1, -1)),)),
            _muscle("calf_ell", CALF, (PathWrap("ell", "hybrid", (-1, -1)),)),
            _muscle("ext_two", (ORIGIN, VIA, INSERTION), two),
            _muscle("ext_two_rev", (ORIGIN, VIA, INSERTION), two[::-1]),
            _muscle("ext_range", (ORIGIN, VIA, INSERTION),
                    (PathWrap("cyl+x", "hybrid", (2, 3)),)),
            _muscle("ext_range_first", (ORIGIN, INSERTION, DISTAL),
                    (PathWrap("cylall", "hybrid", (1, 2)),)),
            _muscle("ext_off", (ORIGIN, INSERTION), (PathWrap("off", "hybrid", (-1, -1)),
                                                     PathWrap("tor", "hybrid", (-1, -1)))),
            _muscle("plain", (ORIGIN, VIA, INSERTION), ())]
    return MuscleSet(tuple(mus), tuple(objs))


@pytest.fixture(scope="module")
def synth(limb_model):  # type: ignore[no-untyped-def]
    with pytest.warns(WrapWarning):
        paths = MusclePaths(limb_model, _wrapping_set())
    bare = MuscleSet(tuple(_muscle(m.name, m.points, ()) for m in paths.muscles.muscles), ())
    return paths, MusclePaths(limb_model, bare), CompiledGeometry(paths)


def _random_q(model: LimbModel, rng: np.random.Generator, N: int) -> np.ndarray:
    lo, hi = model.ranges[:, 0], model.ranges[:, 1]
    Q = lo + (hi - lo) * rng.uniform(0.02, 0.98, (N, model.n))
    Q[: N // 2, model.knee_index] = rng.uniform(math.radians(70), hi[model.knee_index] - 0.02,
                                                N // 2)  # deep flexion: the wraps engage
    return Q


def test_wrapping_is_compiled(synth):
    paths, _, _ = synth
    assert GeometryArrays.supported(paths)
    geo = GeometryArrays.from_paths(paths)
    wa = paths.wrap_arrays()
    assert len(wa.surfaces) == 8  # the inactive object and the torus are left out
    assert geo.pw_start[-1] == 14 and geo.wr_nodes == 3 + 2 * 2
    k = paths.names.index("ext_off")
    assert geo.pw_start[k] == geo.pw_start[k + 1]  # nothing active: its polyline


def test_compiled_wrapping_equals_the_reference(limb_model, synth):
    """Every synthetic muscle, compiled == limb.paths to 1e-12, in and out of its wrap."""
    paths, bare, cg = synth
    worst_L = worst_C = worst_T = 0.0
    on = np.zeros(paths.m, dtype=int)
    for q in _random_q(limb_model, np.random.default_rng(4), 160):
        ref = paths.at(q)
        L, C, T = cg.at(q)
        worst_L = max(worst_L, float(np.abs(L - ref.lengths).max()))
        worst_C = max(worst_C, float(np.abs(C - ref.C).max()))
        worst_T = max(worst_T, float(np.abs(T - ref.C_knee_translation).max()))
        on += ref.lengths > bare.at(q).lengths + 1e-6
    assert worst_L < TOL and worst_C < TOL and worst_T < TOL
    seen = dict(zip(paths.names, on, strict=True))
    wraps = [k for k, nm in enumerate(paths.names) if nm not in ("plain", "ext_off")]
    assert np.all(on[wraps] >= 5), seen  # wrapped ...
    free = [k for k in wraps if paths.names[k] != "ext-x"]  # (-x: always round the back)
    assert np.all(on[free] <= 155), seen  # ... and not
    assert on[paths.names.index("plain")] == 0 and on[paths.names.index("ext_off")] == 0


def test_compiled_wrapped_coefficients_are_the_length_derivative(limb_model, synth):
    """C = -dL/dq by central differences of the compiled lengths, where the wraps are on."""
    paths, bare, cg = synth
    n = limb_model.n
    checked = 0
    for q in _random_q(limb_model, np.random.default_rng(6), 12)[:6]:
        on = paths.at(q).lengths > bare.at(q).lengths + 1e-4
        _, C, _ = cg.at(q)
        C = C.copy()
        fd = np.empty((n, paths.m))
        for i in range(n):
            e = np.zeros(n)
            e[i] = FD_STEP
            Lp = cg.at(q + e)[0].copy()
            Lm = cg.at(q - e)[0].copy()
            fd[i] = -(Lp - Lm) / (2 * FD_STEP)
        assert np.abs(fd[:, on] - C[:, on]).max() < FD_TOL
        checked += int(on.sum())
    assert checked >= 20


def test_end_point_inside_never_wraps(limb_model):
    """A cylinder around the origin point: the path is the straight line, as the reference."""
    ms = MuscleSet((_muscle("m", (ORIGIN, INSERTION),
                            (PathWrap("c", "hybrid", (-1, -1)),)),),
                   (_obj("c", translation=ORIGIN.location, quadrant="all"),))
    paths = MusclePaths(limb_model, ms)
    bare = MusclePaths(limb_model, MuscleSet((_muscle("m", (ORIGIN, INSERTION), ()),), ()))
    cg = CompiledGeometry(paths)
    for q in _random_q(limb_model, np.random.default_rng(9), 10):
        L, C, _ = cg.at(q)
        assert L[0] == pytest.approx(bare.at(q).lengths[0], abs=1e-15)
        assert np.abs(C - paths.at(q).C).max() < TOL


# ----------------------------------------------------------------------------- a real model
@pytest.fixture(scope="module")
def wrap_model(tmp_path_factory, limb_model) -> LimbModel:
    """gait2392 with the OpenSim-checked wraps of tests/fixtures/wrapping (a cylinder for
    vas_int_r and rect_fem_r, a sphere for med_gas_r), built as a model folder (the default
    four-bar, no fit)."""
    from offline_tables.model_build import build_model

    d = tmp_path_factory.mktemp("wrapmodel")
    spec = json.loads((FIXTURES / "wrapping" / "wrap_spec.json").read_text())
    _apply_spec(GAIT2392, d / "model.osim", spec)
    build_model(load_osim(d / "model.osim"), d / "model", fourbar=limb_model.fourbar)
    return LimbModel(d / "model")


def test_model_folder_keeps_the_wraps(wrap_model, limb_model):
    ms = wrap_model.muscles
    assert ms.names == limb_model.muscles.names
    assert {m.name for m in ms.muscles if m.wraps} == {"vas_int_r", "rect_fem_r", "med_gas_r"}
    assert {w.name for w in ms.wrap_objects} == {"KnExt_cyl_r", "Cond_sph_r"}


def test_compiled_geometry_equals_the_reference_on_a_wrapping_model(wrap_model):
    paths = MusclePaths(wrap_model)
    assert GeometryArrays.supported(paths)
    bare = MusclePaths(wrap_model, MuscleSet(tuple(_muscle(m.name, m.points, ())
                                                   for m in paths.muscles.muscles), ()))
    wrapped = [paths.names.index(nm) for nm in ("vas_int_r", "rect_fem_r", "med_gas_r")]
    cg = CompiledGeometry(paths)
    worst = 0.0
    on = np.zeros(3, dtype=int)
    Q = _random_q(wrap_model, np.random.default_rng(11), 120)
    for q in Q:
        ref = paths.at(q)
        L, C, T = cg.at(q)
        worst = max(worst, float(np.abs(L - ref.lengths).max()),
                    float(np.abs(C - ref.C).max()),
                    float(np.abs(T - ref.C_knee_translation).max()))
        on += (ref.lengths > bare.at(q).lengths + 1e-6)[wrapped]
    assert worst < TOL
    assert np.all(on >= 5) and np.all(on <= 115), on  # in and out of the wraps
    # C = -dL/dq of the compiled lengths, at configurations where a wrap is on
    n = wrap_model.n
    checked = 0
    for q in Q[:10]:
        on = [k for k in wrapped if paths.at(q).lengths[k] > bare.at(q).lengths[k] + 1e-4]
        _, C, _ = cg.at(q)
        C = C.copy()
        for i in range(n):
            e = np.zeros(n)
            e[i] = FD_STEP
            Lp = cg.at(q + e)[0].copy()
            Lm = cg.at(q - e)[0].copy()
            assert np.abs(-(Lp - Lm)[on] / (2 * FD_STEP) - C[i, on]).max(initial=0.0) < FD_TOL
        checked += len(on)
    assert checked >= 5


@pytest.mark.parametrize("solver", ["closed-form", "dual"])
def test_wrapping_model_runs_the_compiled_tick(wrap_model, solver):
    """No table: every tick compiled (no NEED_DIRECT), forces equal to the Python reference;
    the batch too."""
    fast = ForceEstimator(wrap_model, solver=solver)
    slow = ForceEstimator(wrap_model, solver=solver, compiled=False)
    assert fast.engine.has_geo and fast.fast_tick is not None
    table, mode = fast.fast_tick
    rng = np.random.default_rng(13)
    Q = _random_q(wrap_model, rng, 24)
    F = np.column_stack([rng.uniform(-30, 30, 24), rng.uniform(100, 300, 24),
                         rng.uniform(-20, 20, 24)])
    P = under_foot(wrap_model, Q)  # (a point away from the foot is an implausible load)
    M = np.zeros((24, 3))
    ins = fast.inputs
    for i in range(Q.shape[0]):
        ins["q"][:], ins["Fe"][:], ins["Pe"][:], ins["Me"][:] = Q[i], F[i], P[i], M[i]
        fl = tick_self(mode, table)
        assert not fl & NEED_DIRECT
        a = fast.step(Q[i], F[i], P[i], M[i]).copy()
        b = slow.step(Q[i], F[i], P[i], M[i]).copy()
        assert a.flags == b.flags
        assert np.abs(fast.C - slow.C).max() < 1e-12
        # (the least-residual forces of an infeasible sample agree to the dual's tolerance:
        # the two estimators' warm starts differ, the fast one solved this sample in tick_self)
        rel = 1e-5 if b.flags & FLAG_INFEASIBLE else 1e-8
        scale = max(1.0, float(np.abs(b.forces).max()))
        assert np.abs(a.forces - b.forces).max() < rel * scale
        assert np.abs(a.knee - b.knee).max() < rel * max(1.0, float(np.abs(b.knee).max()))
    out, ref = fast.run(Q, F, P, M), slow.run(Q, F, P, M)
    assert np.array_equal(out.flags, ref.flags)
    # (the dual: infeasible samples agree to its tolerance, warm starts differ)
    assert np.abs(out.forces - ref.forces).max() < 1e-5 * max(1.0, np.abs(ref.forces).max())


def test_wrapping_model_with_a_table_in_and_out_of_band(wrap_model, tmp_path):
    """With a (small) table: in band the lookup, out of the band and the model's range the
    compiled wrapping, every tick compiled; flags and forces as the Python reference; the
    floating-base (tau_full) and full dynamic steps too."""
    import dataclasses

    from limb.conventions import FLAG_OUT_OF_BAND, FLAG_OUT_OF_RANGE
    from offline_tables.fdof import generic_squat
    from offline_tables.table import BuildSettings, build_table
    from online.table import CoefficientTable

    fd = dataclasses.replace(generic_squat(wrap_model.coordinates),
                             knee_range=(math.radians(80.0), math.radians(100.0)))
    build_table(wrap_model, fd, tmp_path / "t.npz", progress=False,
                settings=BuildSettings(knee_step=math.radians(10.0), check_points=0,
                                       refinements=0, axis_tolerance=0.0))
    table = CoefficientTable.load(tmp_path / "t.npz", wrap_model)
    fast = ForceEstimator(wrap_model, table)
    slow = ForceEstimator(wrap_model, table, compiled=False)
    assert fast.fast_tick is not None
    tbl, mode = fast.fast_tick
    Q = np.vstack([table.sample_in_band(np.random.default_rng(1), 4),
                   np.radians([[40.0, 0, 0, 110.0, 20.0, 0],    # knee 110: out of the band
                               [10.0, 5, -5, 40.0, 0.0, 3],     # knee 40: out of the band
                               [40.0, 0, 0, 95.0, 60.0, 0]])])  # ankle 60: out of range
    F, P, M = np.array([15.0, 240.0, -5.0]), np.array([0.1, -0.85, 0.1]), np.zeros(3)
    v, a = np.full(wrap_model.n, 0.3), np.full(wrap_model.n, -1.0)
    tf = np.linspace(-20.0, 20.0, wrap_model.nv)
    seen = 0
    for i, q in enumerate(Q):
        ins = fast.inputs
        ins["q"][:], ins["Fe"][:], ins["Pe"][:], ins["Me"][:] = q, F, P, M
        assert not tick_self(mode, tbl) & NEED_DIRECT
        for kw in ({}, {"v": v, "a": a}, {"tau_full": tf}):
            args = () if "tau_full" in kw else (F, P, M)
            r1 = fast.step(q, *args, **kw).copy()
            r2 = slow.step(q, *args, **kw).copy()
            assert r1.flags == r2.flags, (i, kw)
            assert np.abs(fast.C - slow.C).max() < 1e-9  # (the table: float32 products)
            scale = max(1.0, float(np.abs(r2.forces).max()))
            assert np.abs(r1.forces - r2.forces).max() < 1e-8 * scale, (i, kw)
            assert np.abs(r1.knee - r2.knee).max() < 1e-8 * max(1.0, np.abs(r2.knee).max())
        seen |= r1.flags
        assert bool(r1.flags & (FLAG_OUT_OF_BAND | FLAG_OUT_OF_RANGE)) == (i >= 4)
    assert seen & FLAG_OUT_OF_BAND and seen & FLAG_OUT_OF_RANGE
