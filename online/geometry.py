"""Compiled muscle geometry: lengths ``L`` and coefficients ``C = -(dL/dq)^T`` without Pinocchio.

The same quantities as :meth:`limb.paths.MusclePaths.compute` (the reference, tested to round-off),
for paths of fixed, conditional and moving path points whose moving functions are piecewise
cubics of one coordinate (OpenSim's ``SimmSpline``, natural splines, piecewise-linear, linear and
constant functions, and their multiples in scaled subject models:
:func:`limb.functions.as_piecewise_cubic`), wrapping over cylinders and spheres included
(:mod:`online.wrap_kernels`, the compiled :mod:`limb.wrapping`: ellipsoids as spheres of their
mean radius, tori ignored). The joint frames come from :func:`online.chain.forward`; a path
segment from ``P_a`` to ``P_b`` with unit vector ``u`` changes its length with open-chain joint
``k`` (world axis ``s_k``, origin ``o_k``) by

    revolute:   dl/dq_k = [k moves b] s_k . ((P_b - o_k) x u) - [k moves a] s_k . ((P_a - o_k) x u)
    prismatic:  dl/dq_k = [k moves b] s_k . u - [k moves a] s_k . u

plus, for a moving point, ``u . R_body dx/dq_c`` along its coordinate ``c``; a muscle with
PathWraps is the polyline through its path points and the tangent points, those held fixed on
their wrap bodies (envelope theorem, :func:`online.wrap_kernels.wrapped_muscle`). Then
``dL/dq = dL/dq_full G`` with ``G`` the four-bar velocity map (the knee column gains
``dtx/dtheta`` and ``dty/dtheta`` times the knee-translation columns), ``C = -(dL/dq)^T`` and the
knee-translation coefficients ``-(dL/d(tx, ty))^T``.

:class:`GeometryArrays` packs a :class:`~limb.paths.MusclePaths` for :func:`muscle_geometry`;
``GeometryArrays.supported(paths)`` says whether the compiled form applies (moving functions
piecewise cubic). The online tick uses it when the table cannot serve a sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from limb.errors import InputError
from limb.layout import Bundle, array_field, scalar_field
from limb.paths import COND_TOL
from online.chain import ChainArrays, forward
from online.jit import kernel_jit
from online.kernel import KNEE, NONFINITE, SKIP, fourbar_vector, pre
from online.wrap_kernels import wrap_frames, wrapped_muscle

if TYPE_CHECKING:  # pragma: no cover
    from limb.model import LimbModel
    from limb.paths import MusclePaths

FloatArray = NDArray[np.float64]

_jit = kernel_jit()
_jit_alloc = kernel_jit(alloc=True)

@dataclass(frozen=True, eq=False)
class GeometryArrays(Bundle):
    """The constants of :func:`muscle_geometry` for a :class:`limb.paths.MusclePaths`
    (:meth:`from_paths`; :meth:`placeholders` for kernels run without it).

    Points (in path order, muscle by muscle): ``pt_joint`` (chain joint index, -1 for the
    base), ``pt_x0`` (location in that joint's frame at coordinate 0 [m]), ``mus_start``
    (m+1,). Conditional points: ``cond_point``, ``cond_col`` (coordinate or -1), ``cond_val``
    (sign, lo, hi, fixed). Moving functions: ``mv_point``, ``mv_col``, ``mv_par`` (sign, fixed,
    f(0), knot count), ``mv_axis`` (joint frame), knots ``mv_x`` and coefficients ``mv_y``,
    ``mv_b``, ``mv_c``, ``mv_d`` (padded); ``mv_vcol`` the open-chain column of their
    coordinate. Wrapping (:meth:`limb.paths.MusclePaths.wrap_arrays`; one unused row when
    nothing wraps): surfaces ``wr_int`` (ns, 4) ``(kind, quadrant axis, quadrant sign, chain
    joint)`` (:data:`limb.wrapping.KIND_CYLINDER` / ``KIND_SPHERE``, axis -1 for ``"all"``,
    joint -1 for the base), ``wr_par`` (ns, 2) ``(radius, length)`` [m], ``wr_frame``
    (ns, 3, 4) ``[R | t]`` the wrap frame in its joint's frame [m]; PathWraps ``pw_start``
    (m+1,) (muscle ``k``'s are rows ``pw_start[k]:pw_start[k+1]``) of ``pw_int`` (npw, 3)
    ``(surface, first, last point of the range in the muscle's point list)``; ``wr_nodes``
    the most nodes a wrapped path has (points plus two per PathWrap)."""

    name = "geometry"
    pt_joint: NDArray[np.int64] = array_field("int64", 1)
    pt_x0: FloatArray = array_field("float64", 2)
    mus_start: NDArray[np.int64] = array_field("int64", 1)
    cond_point: NDArray[np.int64] = array_field("int64", 1)
    cond_col: NDArray[np.int64] = array_field("int64", 1)
    cond_val: FloatArray = array_field("float64", 2)
    mv_point: NDArray[np.int64] = array_field("int64", 1)
    mv_col: NDArray[np.int64] = array_field("int64", 1)
    mv_axis: FloatArray = array_field("float64", 2)
    mv_par: FloatArray = array_field("float64", 2)
    mv_x: FloatArray = array_field("float64", 2)
    mv_y: FloatArray = array_field("float64", 2)
    mv_b: FloatArray = array_field("float64", 2)
    mv_c: FloatArray = array_field("float64", 2)
    mv_d: FloatArray = array_field("float64", 2)
    mv_vcol: int = scalar_field("int64")
    wr_int: NDArray[np.int64] = array_field("int64", 2)
    wr_par: FloatArray = array_field("float64", 2)
    wr_frame: FloatArray = array_field("float64", 3)
    pw_start: NDArray[np.int64] = array_field("int64", 1)
    pw_int: NDArray[np.int64] = array_field("int64", 2)
    wr_nodes: int = scalar_field("int64")

    @staticmethod
    def supported(paths: MusclePaths) -> bool:
        """Whether :func:`muscle_geometry` can compute these paths: every moving function is
        a piecewise cubic (:func:`limb.functions.as_piecewise_cubic`); wrapping over
        cylinders, spheres and ellipsoids (as spheres) is compiled."""
        from limb.functions import as_piecewise_cubic

        pa = paths.arrays()
        return all(as_piecewise_cubic(f) is not None for f in pa.moving)

    @classmethod
    def from_paths(cls, paths: MusclePaths) -> GeometryArrays:
        """The compiled form of ``paths``; raises :class:`~limb.errors.InputError` when
        :meth:`supported` is False (moving points not piecewise cubic)."""
        if not cls.supported(paths):
            raise InputError("the compiled geometry needs moving path points whose functions "
                             "are piecewise cubic (limb.functions.as_piecewise_cubic); use "
                             "ForceEstimator(..., compiled=False) for these paths")
        from limb.functions import as_piecewise_cubic

        pa = paths.arrays()
        m = paths.m
        # pinocchio joint id -> chain index (joint j is chain j - 1; 0 is the fixed base)
        jslot = np.array([j - 1 for j in pa.joints], dtype=np.int64)
        mus_start = np.searchsorted(pa.muscle_of_point, np.arange(m + 1)).astype(np.int64)
        cond_val = np.ascontiguousarray(np.column_stack(
            [pa.cond_sign, pa.cond_lo, pa.cond_hi, pa.cond_fixed]).reshape(-1, 4), dtype=float)
        funcs = [f for f in (as_piecewise_cubic(g) for g in pa.moving) if f is not None]
        nf = len(funcs)
        K = max([len(f.x) for f in funcs], default=2)
        par, xs, ys, bs, cs, ds = (np.zeros((max(nf, 1), w)) for w in (4, K, K, K, K, K))
        for i, f in enumerate(funcs):
            assert f is not None
            k = len(f.x)
            par[i] = (pa.mv_sign[i], pa.mv_fixed[i], pa.mv_f0[i], k)
            xs[i, :k], ys[i, :k] = f.x, f.y
            bs[i, :k], cs[i, :k], ds[i, :k] = f.b, f.c, f.d
        wa = paths.wrap_arrays()
        ns = max(len(wa.surfaces), 1)
        wr_int = np.zeros((ns, 4), dtype=np.int64)
        wr_int[:, 3] = -1
        wr_par = np.zeros((ns, 2))
        wr_frame = np.zeros((ns, 3, 4))
        wr_frame[:, :, :3] = np.eye(3)
        for i in range(len(wa.surfaces)):
            wr_int[i] = (wa.kind[i], wa.quadrant_axis[i], wa.quadrant_sign[i], wa.joint[i] - 1)
            wr_par[i] = (wa.radius[i], wa.length[i])
            wr_frame[i, :, :3] = wa.rotation[i]
            wr_frame[i, :, 3] = wa.translation[i]
        npw = wa.wrap_surface.shape[0]
        pw_int = np.zeros((max(npw, 1), 3), dtype=np.int64)
        pw_int[:npw] = np.column_stack([wa.wrap_surface, wa.wrap_first, wa.wrap_last])
        nodes = max([int(mus_start[k + 1] - mus_start[k]) + 2 * int(wa.wrap_start[k + 1]
                                                                    - wa.wrap_start[k])
                     for k in range(m) if wa.wrap_start[k + 1] > wa.wrap_start[k]], default=1)
        return cls(np.ascontiguousarray(jslot[pa.slot]),
                   np.ascontiguousarray(pa.x0, dtype=float), mus_start,
                   np.asarray(pa.cond_idx, dtype=np.int64),
                   np.asarray(pa.cond_col, dtype=np.int64), cond_val,
                   np.asarray(pa.mv_point, dtype=np.int64), np.asarray(pa.mv_col, dtype=np.int64),
                   np.ascontiguousarray(pa.mv_axis, dtype=float).reshape(-1, 3),
                   par, xs, ys, bs, cs, ds, int(pa.mv_vcol), wr_int, wr_par, wr_frame,
                   np.asarray(wa.wrap_start, dtype=np.int64), pw_int, nodes)

    @classmethod
    def placeholders(cls) -> GeometryArrays:
        """Arrays of the right types and dimensions (not a usable geometry) for kernels that
        take the geometry's arguments when the paths need the Python path."""
        def i1() -> NDArray[np.int64]:
            return np.zeros(1, dtype=np.int64)

        def f2() -> FloatArray:
            return np.zeros((1, 1))

        return cls(i1(), f2(), i1(), i1(), i1(), f2(), i1(), i1(), f2(), f2(), f2(), f2(), f2(),
                   f2(), f2(), 0, np.zeros((1, 4), dtype=np.int64), f2(), np.zeros((1, 1, 1)),
                   i1(), np.zeros((1, 3), dtype=np.int64), 1)


@dataclass(frozen=True, eq=False)
class GeometryScratch(Bundle):
    """Scratch arrays of :func:`muscle_geometry`: ``P`` (points, 3) and ``dP`` (points, 3)
    world positions and their derivatives along the moving coordinate, ``active`` (points,),
    ``g`` (nj,) one muscle's ``dL/dq_full``, ``s`` (nj, 3) the joints' world axes; for the
    wrapped paths (:func:`online.wrap_kernels.wrapped_muscle`) ``wf`` (ns, 3, 4) the wrap
    frames in the world, the path nodes ``nd_pos`` (K, 3), ``nd_int`` (K, 2), ``nd_arc`` (K,)
    and the tangent points ``wT`` (4, 3)."""

    name = "geometry scratch"
    P: FloatArray = array_field("float64", 2)
    dP: FloatArray = array_field("float64", 2)
    active: NDArray[np.bool_] = array_field("bool", 1)
    g: FloatArray = array_field("float64", 1)
    s: FloatArray = array_field("float64", 2)
    wf: FloatArray = array_field("float64", 3)
    nd_pos: FloatArray = array_field("float64", 2)
    nd_int: NDArray[np.int64] = array_field("int64", 2)
    nd_arc: FloatArray = array_field("float64", 1)
    wT: FloatArray = array_field("float64", 2)

    @classmethod
    def for_geometry(cls, geo: GeometryArrays, nj: int) -> GeometryScratch:
        """Scratch for ``geo`` on a chain of ``nj`` joints."""
        npt = geo.pt_x0.shape[0]
        K = max(int(geo.wr_nodes), 1)
        return cls(np.zeros((npt, 3)), np.zeros((npt, 3)), np.ones(npt, dtype=np.bool_),
                   np.zeros(max(nj, 1)), np.zeros((max(nj, 1), 3)),
                   np.zeros((geo.wr_int.shape[0], 3, 4)), np.zeros((K, 3)),
                   np.zeros((K, 2), dtype=np.int64), np.zeros(K), np.zeros((4, 3)))


@_jit
def _cubic(i, x, mv_par, mv_x, mv_y, mv_b, mv_c, mv_d):  # type: ignore[no-untyped-def]
    """Value - value at 0, and derivative, of moving function ``i`` at ``x``."""
    K = int(mv_par[i, 3])
    if x < mv_x[i, 0]:
        return mv_y[i, 0] + mv_b[i, 0] * (x - mv_x[i, 0]) - mv_par[i, 2], mv_b[i, 0]
    if x > mv_x[i, K - 1]:
        return (mv_y[i, K - 1] + mv_b[i, K - 1] * (x - mv_x[i, K - 1]) - mv_par[i, 2],
                mv_b[i, K - 1])
    lo, hi = 0, K
    while lo < hi:
        mid = (lo + hi) // 2
        if mv_x[i, mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    k = min(max(lo - 1, 0), K - 2)
    t = x - mv_x[i, k]
    b, c, d = mv_b[i, k], mv_c[i, k], mv_d[i, k]
    return mv_y[i, k] + t * (b + t * (c + t * d)) - mv_par[i, 2], b + t * (2.0 * c + 3.0 * t * d)


@_jit
def muscle_geometry(q, q_full, pose, v_cols, knee_index, iv_tx, iv_ty, parent, R0, p0, axis,  # type: ignore[no-untyped-def]  # noqa: E501
                    revolute, supports, Rw, ow, pt_joint, pt_x0, mus_start, cond_point,
                    cond_col, cond_val, mv_point, mv_col, mv_axis, mv_par, mv_x, mv_y, mv_b,
                    mv_c, mv_d, mv_vcol, wr_int, wr_par, wr_frame, pw_start, pw_int, wr_nodes,
                    P, dP, active, g, s, wf, nd_pos, nd_int, nd_arc, wT, C, T, L,
                    frames_ready=False):
    """``L`` (m,) [m], ``C`` (n, m) [m] and ``T`` = ``C_txy`` (2, m) [-] at ``q`` (n,) with
    ``q_full`` and the four-bar ``pose`` from :func:`online.kernel.pre` (see the module
    documentation; the muscles with PathWraps by :func:`online.wrap_kernels.wrapped_muscle`).
    ``frames_ready``: ``Rw``/``ow`` already hold :func:`online.chain.forward` at this
    ``q_full`` (the tick's chain computed them)."""
    if not frames_ready:
        forward(q_full, parent, R0, p0, axis, revolute, Rw, ow)
    nj = q_full.shape[0]
    for k in range(nj):
        for r in range(3):
            s[k, r] = Rw[k, r, 0] * axis[k, 0] + Rw[k, r, 1] * axis[k, 1] + \
                Rw[k, r, 2] * axis[k, 2]
    npt = pt_x0.shape[0]
    # point locations in their joint frames (moving points shifted), then in the world
    for p in range(npt):
        for r in range(3):
            P[p, r] = pt_x0[p, r]
            dP[p, r] = 0.0
    for i in range(mv_point.shape[0]):
        c = mv_col[i]
        x = mv_par[i, 0] * q[c] if c >= 0 else mv_par[i, 1]
        v, dv = _cubic(i, x, mv_par, mv_x, mv_y, mv_b, mv_c, mv_d)
        p = mv_point[i]
        for r in range(3):
            P[p, r] += mv_axis[i, r] * v
            dP[p, r] += mv_axis[i, r] * dv * mv_par[i, 0]
    for p in range(npt):
        j = pt_joint[p]
        if j < 0:
            continue
        x0, x1, x2 = P[p, 0], P[p, 1], P[p, 2]
        d0, d1, d2 = dP[p, 0], dP[p, 1], dP[p, 2]
        for r in range(3):
            P[p, r] = ow[j, r] + Rw[j, r, 0] * x0 + Rw[j, r, 1] * x1 + Rw[j, r, 2] * x2
            dP[p, r] = Rw[j, r, 0] * d0 + Rw[j, r, 1] * d1 + Rw[j, r, 2] * d2
    for p in range(npt):
        active[p] = True
    for z in range(cond_point.shape[0]):
        c = cond_col[z]
        v = cond_val[z, 0] * q[c] if c >= 0 else cond_val[z, 3]
        active[cond_point[z]] = (cond_val[z, 1] - COND_TOL <= v) and \
            (v <= cond_val[z, 2] + COND_TOL)
    m = L.shape[0]
    n = q.shape[0]
    kv = v_cols[knee_index]
    if pw_start[m] > 0:
        wrap_frames(wr_int, wr_frame, Rw, ow, wf)
    for mu in range(m):
        if pw_start[mu + 1] > pw_start[mu]:
            L[mu] = wrapped_muscle(mu, P, dP, active, mus_start, pt_joint, supports, revolute,
                                   s, ow, mv_vcol, wr_int, wr_par, wf, pw_start, pw_int,
                                   nd_pos, nd_int, nd_arc, wT, g)
        else:
            for k in range(nj):
                g[k] = 0.0
            length = 0.0
            prev = -1
            for b in range(mus_start[mu], mus_start[mu + 1]):
                if not active[b]:
                    continue
                a = prev
                prev = b
                if a < 0:
                    continue
                e0, e1, e2 = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2]
                ln = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                length += ln
                u0, u1, u2 = e0 / ln, e1 / ln, e2 / ln
                ja, jb = pt_joint[a], pt_joint[b]
                for k in range(nj):
                    ma = ja >= 0 and supports[k, ja]
                    mb = jb >= 0 and supports[k, jb]
                    if ma == mb:
                        continue  # both ends or neither move with joint k: no change
                    sg = 1.0 if mb else -1.0
                    pt = b if mb else a
                    if revolute[k]:
                        x0 = P[pt, 0] - ow[k, 0]
                        x1 = P[pt, 1] - ow[k, 1]
                        x2 = P[pt, 2] - ow[k, 2]
                        g[k] += sg * (s[k, 0] * (x1 * u2 - x2 * u1) + s[k, 1] * (x2 * u0 - x0 * u2)
                                      + s[k, 2] * (x0 * u1 - x1 * u0))
                    else:
                        g[k] += sg * (s[k, 0] * u0 + s[k, 1] * u1 + s[k, 2] * u2)
                g[mv_vcol] += (u0 * (dP[b, 0] - dP[a, 0]) + u1 * (dP[b, 1] - dP[a, 1])
                               + u2 * (dP[b, 2] - dP[a, 2]))
            L[mu] = length
        for i in range(n):
            C[i, mu] = -g[v_cols[i]]
        C[knee_index, mu] = -(g[kv] + pose[2] * g[iv_tx] + pose[3] * g[iv_ty])
        T[0, mu] = -g[iv_tx]
        T[1, mu] = -g[iv_ty]


@_jit_alloc
def geometry_at(q, lo, hi, knee_index, fb, q_cols, iq_tx, iq_ty, q_locked, q_full, pose,  # type: ignore[no-untyped-def]  # noqa: E501
                v_cols, parent, R0, p0, axis, revolute, supports, Rw, ow, pt_joint, pt_x0,
                mus_start, cond_point, cond_col, cond_val, mv_point, mv_col, mv_axis, mv_par,
                mv_x, mv_y, mv_b, mv_c, mv_d, mv_vcol, wr_int, wr_par, wr_frame, pw_start,
                pw_int, wr_nodes, P, dP, active, g, s, wf, nd_pos, nd_int, nd_arc, wT, C, T,
                L):
    """:func:`online.kernel.pre` (checks, four-bar, ``q_full``) then :func:`muscle_geometry`;
    returns pre's flags (``KNEE``/``NONFINITE``/``IMPLAUSIBLE``: nothing computed)."""
    for k in range(q_locked.shape[0]):
        q_full[k] = q_locked[k]
    z = np.zeros(3)
    fl = pre(q, z, z, z, lo, hi, knee_index, fb, q_cols, iq_tx, iq_ty, q_full, pose)
    if fl & SKIP:
        return fl
    muscle_geometry(q, q_full, pose, v_cols, knee_index, iq_tx, iq_ty, parent, R0, p0, axis,
                    revolute, supports, Rw, ow, pt_joint, pt_x0, mus_start, cond_point,
                    cond_col, cond_val, mv_point, mv_col, mv_axis, mv_par, mv_x, mv_y, mv_b,
                    mv_c, mv_d, mv_vcol, wr_int, wr_par, wr_frame, pw_start, pw_int, wr_nodes,
                    P, dP, active, g, s, wf, nd_pos, nd_int, nd_arc, wT, C, T, L)
    return fl


class CompiledGeometry:
    """``L`` (m,) [m], ``C`` (n, m) [m], ``C_txy`` (2, m) [-] at ``q`` by one compiled call on
    preallocated buffers (:func:`geometry_at`): the compiled counterpart of
    :meth:`limb.paths.MusclePaths.at` (wrapping included). Not thread-safe (one set of
    buffers); the returned arrays are overwritten by the next call."""

    def __init__(self, paths: MusclePaths):
        model = paths.model
        self.model = model
        ix = model.index()
        geo = GeometryArrays.from_paths(paths)
        ch = ChainArrays.from_model(model.pin_model, model.pin_model.njoints - 1)
        n, m = model.n, paths.m
        self.C, self.T, self.L = np.zeros((n, m)), np.zeros((2, m)), np.zeros(m)
        self._args = (
            ix.lo, ix.hi, ix.knee_index, fourbar_vector(model.fourbar), ix.q_cols, ix.iq_tx,
            ix.iq_ty, ix.q_locked, ix.q_locked.copy(), np.zeros(8), ix.v_cols, ch.parent,
            ch.R0, ch.p0, ch.axis, ch.revolute, ch.supports, np.empty((ch.nj, 3, 3)),
            np.empty((ch.nj, 3)), *geo.args(), *GeometryScratch.for_geometry(geo, ch.nj).args(),
            self.C, self.T, self.L)

    def at(self, q: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """``(L, C, C_txy)`` at ``q`` (n,) [rad] (float64); raises :class:`InputError` when
        ``q`` is not finite or the four-bar cannot close."""
        qa = np.ascontiguousarray(q, dtype=float)
        if qa.shape != (self.model.n,):
            raise InputError(f"q must have shape ({self.model.n},), got {qa.shape}")
        fl = geometry_at(qa, *self._args)  # type: ignore[call-arg]
        if fl & NONFINITE:
            raise InputError("q is not finite")
        if fl & KNEE:
            raise InputError("the four-bar cannot close at this knee angle")
        return self.L, self.C, self.T


def geometry_py(paths: MusclePaths, q: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """Convenience (tests): copies of ``L``, ``C``, ``C_txy`` at ``q``."""
    L, C, T = CompiledGeometry(paths).at(q)
    return L.copy(), C.copy(), T.copy()


def trial_lengths(paths: MusclePaths, Q: NDArray[np.float64],
                  V: NDArray[np.float64] | None = None,
                  muscles: list[int] | None = None, rows: list[int] | None = None
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64],
                             NDArray[np.float64] | None]:
    """Musculotendon lengths ``L`` (N, k) [m], lengthening speeds ``-(C^T v)`` (N, k) [m/s]
    (zero without ``V``) and, with ``rows`` (coordinate indices), the coefficients ``R``
    (N, k, len(rows)) [m] (``C[rows, muscles]^T``) of the muscles ``muscles`` (indices;
    default all) along a trial ``Q`` (N, n) [rad], ``V`` (N, n) [rad/s]: compiled
    (:class:`CompiledGeometry`) where the paths allow, else :meth:`limb.paths.MusclePaths.at`.
    Rows whose ``Q`` or ``V`` is not finite, or whose four-bar cannot close, are NaN."""
    idx = list(range(paths.m)) if muscles is None else list(muscles)
    N = Q.shape[0]
    L = np.full((N, len(idx)), np.nan)
    S = np.full((N, len(idx)), np.nan)
    R = None if rows is None else np.full((N, len(idx), len(rows)), np.nan)
    geo = CompiledGeometry(paths) if GeometryArrays.supported(paths) else None
    for t in range(N):
        if not (np.all(np.isfinite(Q[t])) and (V is None or np.all(np.isfinite(V[t])))):
            continue
        try:
            if geo is not None:
                Lt, Ct, _ = geo.at(Q[t])
            else:
                g = paths.at(Q[t], check=False)
                Lt, Ct = g.lengths, g.C
        except InputError:
            continue
        L[t] = Lt[idx]
        S[t] = 0.0 if V is None else -(Ct[:, idx].T @ V[t])
        if R is not None:
            R[t] = Ct[rows][:, idx].T
    return L, S, R


def lengths_function(model: LimbModel
                     ) -> Callable[[NDArray[np.float64], list[int]], NDArray[np.float64]]:
    """``(Q, muscles) -> L``: the musculotendon lengths (N, k) [m] of ``model``'s muscle
    indices ``muscles`` at the rows of ``Q`` (N, n) by :func:`trial_lengths` (compiled where
    the paths allow), for :func:`limb.ankle.geometry.limb_geometry`'s ``lengths``."""
    from limb.paths import MusclePaths

    paths = MusclePaths(model)

    def lengths(Q: NDArray[np.float64], muscles: list[int]) -> NDArray[np.float64]:
        return trial_lengths(paths, np.ascontiguousarray(Q, dtype=float), muscles=muscles)[0]

    return lengths
