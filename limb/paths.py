"""Musculotendon lengths L(q) and muscle coefficients C = -(dL/dq)^T, all muscles at once.

A muscle's path is the polyline through its active path points ``P_k`` (world positions [m]):

    L = sum_k |P_{k+1} - P_k|,
    dL/dq = sum_k u_k^T (J_{k+1} - J_k),   u_k = (P_{k+1} - P_k) / |P_{k+1} - P_k|

with ``J_k`` (3 x n) the Jacobian of point ``k`` in the independent coordinates. For a point
fixed at ``x`` in a body whose parent joint has world placement ``(R, t)`` and world-frame
spatial Jacobian ``[J_v; J_w]`` (Pinocchio ``WORLD``), ``P = R x + t`` and
``J = (J_v + [J_w] x P) G``; through the four-bar, ``G`` carries ``dp/dtheta`` (chain rule through
the coupler). A ``MovingPathPoint`` adds ``R dx/dq_c`` in its coordinate's column; a
``ConditionalPathPoint`` is part of the path only while its coordinate is inside its range (as
OpenSim, lengths jump when it switches). Moment arms follow OpenSim: ``r = -dL/dq``; the paper's
coefficients are ``C = -(dL/dq)^T``, shape (coordinates, muscles), so ``tau_Mus = C F``.

Wrapping: a path segment with a ``WrapCylinder`` or ``WrapSphere`` is replaced by the shortest
path over the surface (tangent lines and a geodesic arc, see :mod:`limb.wrapping`) when the
straight segment would cross it on the wrapping side; ellipsoids are treated as spheres of their
mean radius and tori are ignored (documented approximations). Because the wrapped path is a
geodesic, the tangent points can be held fixed on the wrap body for the first derivative.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from limb.conventions import FROM_OPENSIM
from limb.errors import ModelFileError
from limb.model import Configuration, LimbModel
from limb.muscleset import MuscleSet

if TYPE_CHECKING:  # pragma: no cover
    from limb.wrapping import WrapArrays

FloatArray = NDArray[np.float64]

COND_TOL = 1e-5
"""A ConditionalPathPoint is active for ``lo - COND_TOL <= q <= hi + COND_TOL`` [rad], as OpenSim
4.6 does (measured, see tests/fixtures/opensim/PROVENANCE.md)."""


@dataclass(frozen=True)
class MuscleGeometry:
    """Lengths and coefficients of every muscle at one configuration; the property
    ``moment_arms`` is ``C`` (r = -dL/dq).

    Attributes
    ----------
    lengths : (m,) musculotendon lengths ``L`` [m].
    C : (n, m) coefficients ``C = -(dL/dq)^T`` [m] (rotational coordinates; [-] for the
        floating base's translations).
    C_knee_translation : (2, m) [-] ``-(dL/d knee_tx, dL/d knee_ty)^T``: how a unit muscle
        tension pushes the tibia along the femur's x and y axes (the open chain's knee
        translations). The knee joint reaction is computed from it (see :mod:`online.knee`).
    """

    lengths: FloatArray
    C: FloatArray
    C_knee_translation: FloatArray

    @property
    def moment_arms(self) -> FloatArray:
        return self.C


@dataclass(frozen=True, eq=False)
class PathArrays:
    """The paths of a :class:`MusclePaths` as arrays (:meth:`MusclePaths.arrays`), for the
    rooms that evaluate them in their own way (:mod:`online.geometry`, :mod:`limb.wrapping`).

    Points, muscle by muscle in path order (``n_points`` of them): ``slot`` (index into
    ``joints``, the Pinocchio joint ids that carry points), ``x0`` (n_points, 3) [m] the
    location in that joint's frame (moving points: at the function offsets ``f0``),
    ``muscle_of_point``. Conditional points: ``cond_idx`` (point), ``cond_col`` (coordinate
    column, -1 when locked), ``cond_sign``, ``cond_lo``/``cond_hi`` [rad] (OpenSim's range),
    ``cond_fixed`` (the locked value). Moving functions, one per (point, axis) with a
    coordinate: ``moving`` (the functions), ``mv_point``, ``mv_sign``, ``mv_col``, ``mv_axis``
    (k, 3) (the axis in the joint frame), ``mv_fixed``, ``mv_f0`` (f at 0 [m]), ``mv_vcol``
    (the open-chain velocity column of their one coordinate), ``mv_eval`` (all of them at
    once: ``mv_eval(x) -> (values, derivatives)``), ``mvu_point`` (the moving points, unique)
    and ``mvu_map`` (3 len(mvu_point), k) from function values to offsets. ``wrapped``: the
    muscles whose paths wrap."""

    joints: tuple[int, ...]
    slot: NDArray[np.intp]
    x0: FloatArray
    muscle_of_point: NDArray[np.intp]
    n_points: int
    cond_idx: NDArray[np.intp]
    cond_col: NDArray[np.intp]
    cond_sign: FloatArray
    cond_lo: FloatArray
    cond_hi: FloatArray
    cond_fixed: FloatArray
    moving: tuple[Any, ...]
    mv_point: NDArray[np.intp]
    mv_sign: FloatArray
    mv_col: NDArray[np.intp]
    mv_axis: FloatArray
    mv_fixed: FloatArray
    mv_f0: FloatArray
    mv_vcol: int
    mv_eval: Any
    mvu_point: NDArray[np.intp]
    mvu_map: FloatArray
    wrapped: tuple[int, ...]


class MusclePaths:
    """Precompiled muscle paths on a :class:`LimbModel`.

    Call :meth:`compute` on a :class:`Configuration` (or :meth:`at` with ``q``).

    Parameters
    ----------
    model : the limb.
    muscles : the muscle set (default: the model's, ``model.muscles``).

    Raises
    ------
    ModelFileError : a path point on a body the model lacks, a path coordinate that is not a
        coordinate of the limb (nor locked), or moving path points of more than one coordinate.
    """

    def __init__(self, model: LimbModel, muscles: MuscleSet | None = None):
        self.model = model
        self.muscles = muscles if muscles is not None else model.muscles
        pm = model.pin_model
        self.names = self.muscles.names
        self.m = len(self.names)
        # the joints that carry path points, and each point's joint slot and joint-frame location
        joints: list[int] = []
        pts_slot: list[int] = []
        pts_x: list[FloatArray] = []
        pts_muscle: list[int] = []
        # conditional points: (point, coordinate column or -1, sign, lo, hi, value if locked)
        cond: list[tuple[int, int, float, float, float, float]] = []
        moving: list[tuple[int, Any, float, int, FloatArray, float]] = []
        coord_col = {c: i for i, c in enumerate(model.coordinates)}
        for k, mus in enumerate(self.muscles.muscles):
            for p in mus.points:
                if not pm.existFrame(p.body):
                    import pinocchio as pin

                    bodies = sorted({f.name for f in pm.frames
                                     if f.type == pin.FrameType.BODY})
                    raise ModelFileError(
                        f"muscle {mus.name}: path point {p.name!r} is on body {p.body!r}, "
                        f"which the model does not have; its bodies are: {', '.join(bodies)} "
                        "(use the muscle set built with this model)")
                fr = pm.frames[pm.getFrameId(p.body)]
                j = fr.parentJoint
                if j not in joints:
                    joints.append(j)
                idx = len(pts_x)
                pts_slot.append(joints.index(j))
                pts_x.append(fr.placement.act(np.asarray(p.location, dtype=float)))
                pts_muscle.append(k)
                if p.kind == "conditional":
                    col, sign, fixed = self._coord(p.coordinate, coord_col)
                    cond.append((idx, col, sign, p.range[0], p.range[1], fixed))
                elif p.kind == "moving":
                    assert p.moving is not None
                    for a in range(3):
                        c = p.moving_coordinates[a]
                        col, sign, fixed = self._coord(c, coord_col) if c else (-1, 0.0, 0.0)
                        moving.append((idx, p.moving[a], sign, col,
                                       fr.placement.rotation[:, a].copy(), fixed))
        self._joints = joints
        self._slot = np.array(pts_slot)
        self._x0 = np.array(pts_x)
        self._muscle_of_point = np.array(pts_muscle)
        self._cond = cond
        self._moving = moving
        self._active_all = np.ones(len(pts_x), dtype=bool)
        ci = np.array(cond, dtype=float).reshape(-1, 6)
        self._cond_idx = ci[:, 0].astype(np.intp)
        self._cond_col = ci[:, 1].astype(np.intp)
        self._cond_sign, self._cond_lo = ci[:, 2], ci[:, 3]
        self._cond_hi, self._cond_fixed = ci[:, 4], ci[:, 5]
        # joint support masks: column k of data.J moves the points of joint j iff k supports j
        nv = pm.nv
        sup = np.zeros((len(joints), nv))
        for s_, j in enumerate(joints):
            for jj in pm.supports[j]:
                if jj == 0:
                    continue
                iv, nvj = pm.joints[jj].idx_v, pm.joints[jj].nv
                sup[s_, iv:iv + nvj] = 1.0
        self._support = sup
        # moving points: one function per (point, axis) with a coordinate
        mv = [(i, f, sg, c, ax, fx) for (i, f, sg, c, ax, fx) in moving
              if not _is_constant(f)]
        self._mv_point = np.array([m[0] for m in mv], dtype=np.intp)
        self._mv_sign = np.array([m[2] for m in mv], dtype=float)
        self._mv_col = np.array([m[3] for m in mv], dtype=np.intp)
        self._mv_axis = np.array([m[4] for m in mv], dtype=float).reshape(-1, 3)
        self._mv_fixed = np.array([m[5] for m in mv], dtype=float)
        self._mv_f0 = np.array([float(m[1].value(0.0)) for m in mv])
        self._mv_eval = _StackedFunctions([m[1] for m in mv], self._mv_f0)
        self._mv_n = len(mv)
        # unique moving points and the map from function values to their 3-D offsets
        upts = sorted({m[0] for m in mv})
        self._mvu_point = np.array(upts, dtype=np.intp)
        mvu = np.zeros((3 * len(upts), len(mv)))
        for k, m in enumerate(mv):
            r = upts.index(m[0])
            mvu[3 * r:3 * r + 3, k] = m[4]
        self._mvu_map = mvu
        cols = {m[3] for m in mv if m[3] >= 0}
        if len(cols) > 1:
            names = sorted(model.coordinates[c] for c in cols)
            raise ModelFileError(
                f"moving path points depend on {len(cols)} coordinates ({', '.join(names)}); "
                "the muscle paths support moving points of one coordinate only")
        index = model.index()
        self._mv_vcol = index.v_index[model.coordinates[cols.pop()]] if cols else 0
        self._moving = mv
        self._n_points = len(pts_x)
        self._seg_cache: dict[bytes, tuple[NDArray[np.intp], FloatArray, NDArray[np.intp],
                                           int]] = {}
        self._arange_pts = np.arange(len(pts_x))
        self._data = pm.createData()
        self._txy = [index.iv_tx, index.iv_ty]
        self._wrapped = [k for k, mus in enumerate(self.muscles.muscles) if mus.wraps]
        if self._wrapped:
            from limb.wrapping import PathWrapper

            self._wrapper = PathWrapper(self)

    def arrays(self) -> PathArrays:
        """The paths as arrays.

        Returns
        -------
        :class:`PathArrays` : shared, not copied (do not write).
        """
        return PathArrays(
            tuple(self._joints), self._slot, self._x0, self._muscle_of_point, self._n_points,
            self._cond_idx, self._cond_col, self._cond_sign, self._cond_lo, self._cond_hi,
            self._cond_fixed, tuple(m[1] for m in self._moving), self._mv_point, self._mv_sign,
            self._mv_col, self._mv_axis, self._mv_fixed, self._mv_f0, int(self._mv_vcol),
            self._mv_eval, self._mvu_point, self._mvu_map, tuple(self._wrapped))

    def wrap_arrays(self) -> WrapArrays:
        """The wrapping surfaces and the muscles' PathWraps as arrays (for
        :mod:`online.geometry`).

        Returns
        -------
        :class:`limb.wrapping.WrapArrays` : empty (no surfaces, no PathWraps) when no muscle
            wraps.
        """
        from limb.wrapping import WrapArrays

        if self._wrapped:
            return self._wrapper.arrays()
        return WrapArrays.empty(self.m)

    def _coord(self, os_name: str, coord_col: dict[str, int]) -> tuple[int, float, float]:
        """Map an OpenSim coordinate to (independent column or -1 if locked, sign, value)."""
        limb_name, sign = FROM_OPENSIM.get(os_name, (os_name, 1.0))
        if limb_name in coord_col:
            return coord_col[limb_name], sign, 0.0
        if limb_name in self.model.locked:
            return -1, sign, sign * self.model.locked[limb_name]
        raise ModelFileError(
            f"path coordinate {os_name!r} is not a coordinate of the limb; its coordinates are: "
            f"{', '.join(coord_col)}; locked: {', '.join(self.model.locked) or 'none'} (use the "
            "muscle set built with this model)")

    def at(self, q: FloatArray, *, check: bool = True) -> MuscleGeometry:
        """Lengths and coefficients at independent coordinates ``q`` (reuses one Pinocchio
        data object: not thread-safe).

        Parameters
        ----------
        q : (n,) independent coordinates [rad or m].
        check : check ``q`` (:meth:`LimbModel.check`) first.

        Returns
        -------
        :class:`MuscleGeometry`.

        Raises
        ------
        InputError, CoordinateRangeError : from the check (with ``check``), or the four-bar
            cannot close (see :class:`~limb.model.Configuration`).
        """
        return self.compute(Configuration(self.model, q, check=check, data=self._data))

    def _segments(self, active: NDArray[np.bool_]
                  ) -> tuple[NDArray[np.intp], FloatArray, NDArray[np.intp], int]:
        """Segment end points ``ends = [i1; i0]``, their joint-support masks, the first
        segment of each muscle and the number of segments, cached per active-point pattern."""
        key = active.tobytes()
        seg = self._seg_cache.get(key)
        if seg is None:
            idx = np.flatnonzero(active)
            mus = self._muscle_of_point[idx]
            same = mus[1:] == mus[:-1]
            i0, i1 = idx[:-1][same], idx[1:][same]
            starts = np.searchsorted(mus[:-1][same], np.arange(self.m))
            ends = np.concatenate([i1, i0])
            seg = (ends, self._support[self._slot[ends]], starts, int(i0.size))
            self._seg_cache[key] = seg
        return seg

    def compute(self, cfg: Configuration) -> MuscleGeometry:
        """Lengths and coefficients at a computed configuration.

        Each segment's unit vector ``u`` acts on its end points as the line wrench
        ``[u; P x u]``; for a joint column ``k`` with world twist ``(v_k, w_k)`` (Pinocchio's
        ``data.J``), ``u . (v_k + w_k x P) = [u; P x u] . [v_k; w_k]``, so
        ``dL/dq_full = sum_segments (w_end J s_end - w_start J s_start)`` with ``s`` the support
        mask of each point's joint, then ``dL/dq = dL/dq_full G``.

        Parameters
        ----------
        cfg : a configuration of :attr:`model` (its joint Jacobians computed).

        Returns
        -------
        :class:`MuscleGeometry` : lengths (m,) [m], ``C`` (n, m) [m], ``C_knee_translation``
            (2, m) [-].
        """
        data = cfg.data
        q = cfg.q
        oMi = data.oMi
        H = np.array([oMi[j].homogeneous for j in self._joints])
        slot = self._slot
        X = self._x0
        dmov = None
        if self._mv_n:
            qm = np.where(self._mv_col >= 0, self._mv_sign * q[self._mv_col], self._mv_fixed)
            vals, ders = self._mv_eval(qm)
            X = X.copy()
            X[self._mvu_point] += (self._mvu_map @ vals).reshape(-1, 3)
            dmov = (self._mvu_map @ (ders * self._mv_sign)).reshape(-1, 3)
        nj = H.shape[0]
        Pall = (H[:, :3, :3].reshape(3 * nj, 3) @ X.T).reshape(nj, 3, -1)
        P = Pall[slot, :, self._arange_pts] + H[slot, :3, 3]
        if self._cond_idx.size:
            v = np.where(self._cond_col >= 0, self._cond_sign * q[self._cond_col],
                         self._cond_fixed)
            active = self._active_all.copy()
            active[self._cond_idx] = ((self._cond_lo - COND_TOL <= v)
                                      & (v <= self._cond_hi + COND_TOL))
        else:
            active = self._active_all
        ends, sup, starts, ns = self._segments(active)
        Pe = P[ends]
        d = Pe[:ns] - Pe[ns:]
        ln = np.sqrt((d * d).sum(axis=1))
        u = d / ln[:, None]
        W = np.empty((2 * ns, 6))
        W[:ns, :3] = u
        W[ns:, :3] = -u
        Ue = W[:, :3]
        W[:, 3] = Pe[:, 1] * Ue[:, 2] - Pe[:, 2] * Ue[:, 1]
        W[:, 4] = Pe[:, 2] * Ue[:, 0] - Pe[:, 0] * Ue[:, 2]
        W[:, 5] = Pe[:, 0] * Ue[:, 1] - Pe[:, 1] * Ue[:, 0]
        Gs = (W @ data.J) * sup
        g = Gs[:ns] + Gs[ns:]
        if dmov is not None:
            # a moving point's location also changes with its coordinate: + u . R dx/dq_c
            full = np.zeros((self._n_points, 3))
            mp_ = self._mvu_point
            full[mp_] = np.matmul(H[slot[mp_], :3, :3], dmov[:, :, None])[:, :, 0]
            fe = full[ends]
            e = (u * (fe[:ns] - fe[ns:])).sum(axis=1)
            g[:, self._mv_vcol] += e
        L = np.add.reduceat(ln, starts)
        dLf = np.add.reduceat(g, starts, axis=0)
        if self._wrapped:
            for k in self._wrapped:
                L[k], dLf[k] = self._wrapper.muscle_full(k, cfg, P, active)
        dL = dLf @ cfg.G
        return MuscleGeometry(L, -dL.T, -dLf[:, self._txy].T)

    def world_paths(self, cfg: Configuration) -> list[FloatArray]:
        """Active path-point world positions per muscle (for drawing; the path points only,
        without the wrapping surfaces' tangent points).

        Parameters
        ----------
        cfg : a configuration of :attr:`model`.

        Returns
        -------
        list of (k, 3) arrays [m] : one per muscle, in :attr:`names` order (``k`` its active
            points).
        """
        X = self._x0.copy()
        q = cfg.q
        for idx, f, sign, col, axis, fixed in self._moving:
            qo = sign * q[col] if col >= 0 else fixed
            X[idx] += axis * (float(f.value(qo)) - float(f.value(0.0)))
        R = np.array([cfg.data.oMi[j].rotation for j in self._joints])
        t = np.array([cfg.data.oMi[j].translation for j in self._joints])
        P = np.einsum("nij,nj->ni", R[self._slot], X) + t[self._slot]
        active = np.ones(self._n_points, dtype=bool)
        for idx, col, sign, lo, hi, fixed in self._cond:
            v = sign * q[col] if col >= 0 else fixed
            active[idx] = lo - COND_TOL <= v <= hi + COND_TOL
        return [P[(self._muscle_of_point == k) & active] for k in range(self.m)]


def _is_constant(f: Any) -> bool:
    xs = np.linspace(-3.0, 3.0, 61)
    return bool(np.all(np.asarray(f.d1(xs)) == 0.0))


class _StackedFunctions:
    """Evaluate several 1-D functions (value - value at 0, and derivative) in one call.

    Functions that share the same knots (OpenSim's moving points do) are evaluated with one
    ``searchsorted`` and vectorised Horner steps; others fall back to their own methods."""

    def __init__(self, funcs: list[Any], f0: FloatArray):
        from limb.functions import PiecewiseCubic

        self.funcs = funcs
        self.f0 = f0
        self.n = len(funcs)
        groups: dict[tuple[float, ...], list[int]] = {}
        self.other: list[int] = []
        for i, f in enumerate(funcs):
            if isinstance(f, PiecewiseCubic):
                groups.setdefault(f.x, []).append(i)
            else:
                self.other.append(i)
        self.groups = []
        for xs, idx in groups.items():
            fs = [funcs[i] for i in idx]
            self.groups.append((np.array(idx), np.array(xs), np.array([f.y for f in fs]),
                                np.array([f.b for f in fs]), np.array([f.c for f in fs]),
                                np.array([f.d for f in fs]), list(xs)))

    def __call__(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        vals = np.empty(self.n)
        ders = np.empty(self.n)
        for idx, _xs, y, b, c, d, xl in self.groups:
            x0 = float(x[idx[0]])  # functions of one knot set share their coordinate
            if x0 < xl[0]:
                v = y[:, 0] + b[:, 0] * (x0 - xl[0])
                dv = b[:, 0]
            elif x0 > xl[-1]:
                v = y[:, -1] + b[:, -1] * (x0 - xl[-1])
                dv = b[:, -1]
            else:
                k = min(max(bisect.bisect_right(xl, x0) - 1, 0), len(xl) - 2)
                tt = x0 - xl[k]
                bk, ck, dk = b[:, k], c[:, k], d[:, k]
                v = y[:, k] + tt * (bk + tt * (ck + tt * dk))
                dv = bk + tt * (2.0 * ck + 3.0 * tt * dk)
            vals[idx] = v
            ders[idx] = dv
        for i in self.other:
            vals[i] = float(self.funcs[i].value(x[i]))
            ders[i] = float(self.funcs[i].d1(x[i]))
        return vals - self.f0, ders
