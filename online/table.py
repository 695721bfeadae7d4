"""Online lookup of muscle coefficients ``C`` (n x m) and lengths ``L`` (m,) from an offline table.

The table (built by ``limb tables build``, :mod:`offline_tables.table`) covers the functional-DOF
band: knee flexion ``theta`` in ``[theta_lo, theta_hi]`` and every other coordinate within
``w_j`` of its mean function ``mu_j(theta)``, intersected with the model's ranges. This module
only reads it; it never imports the offline code. The default table is found or built by
:func:`offline_tables.cache.default_table`.

Interpolation
    The knee span is cut at the *breakpoints* of the muscle geometry in knee flexion (where a
    ``ConditionalPathPoint`` switches, so ``C`` jumps, and at the knots of the moving path
    points' splines, where a derivative jumps) and each piece is divided into equal steps of at
    most ``h`` (default 3 % of the knee span). A breakpoint carries two nodes, one for each side.
    At node ``i`` the band box (see below, widened to its neighbours' boxes) is cut into a
    grid of *cells*: at the breakpoints of the other coordinates that fall inside it (e.g. the
    hip-flexion switch of iliacus/psoas at 45 deg) and into ``S_ij`` (odd) equal slices along
    coordinate ``j`` where the curvature needs it (chosen at build time against direct
    computation, see :mod:`offline_tables.table`). Cell ``c`` holds the second-order Taylor
    expansion about its middle ``x_ic``::

        T_ic(q) = f(x) + sum_j f_j(x) d_j + 1/2 sum_j f_jj(x) d_j^2 + sum_{j<k} f_jk(x) d_j d_k,
        d = q - x_ic,   f = [C (n*m values); L (m values)]

    with all ``n`` coordinates (knee included). For ``theta_i <= theta < theta_{i+1}`` (same
    breakpoint piece) and ``t = (theta - theta_i) / (theta_{i+1} - theta_i)``::

        f(q) ~= (1 - t) T_ic(q) + t T_{i+1,c}(q)

    so the lookup is continuous in ``q`` inside a breakpoint piece and a cell (it jumps by
    about the interpolation error across a cell boundary; the mean curve lies inside a cell).
    The cell of ``q`` at node ``i`` is ``row_base[i] + sum_z cut_stride[z] [q_j(z) >= cut_z]``
    over the node's cuts. ``L`` uses ``dL/dq = -C`` and
    ``d2L/dq_j dq_k = -(dC_j/dq_k + dC_k/dq_j)/2`` (exact expansion coefficients). In the
    monomial form used here, row ``r`` of ``M[row]`` (K x P) multiplies ``w_r(d)``::

        w(d) = (1, d_1, ..., d_n, d_a d_b for (a, b) in pairs, a <= b),  K = 1 + n + n(n+1)/2

    (the 1/2 of the diagonal terms is folded into ``M``).

Cost
    One lookup: a bisection in the knee nodes, the box test, the cells, and one (2K) x P
    matrix-vector product (K = 28, P = 187 stored values for the 6-coordinate, 43-muscle limb:
    structurally zero entries of C are not stored). At load the columns are regrouped by the
    monomials they use (:func:`group_columns`): a hip-only muscle has no ankle terms, a
    cross term of a hip and an ankle coordinate is zero for every muscle. An entry is dropped
    when its largest value times the largest its monomial can be in the band is at most
    ``PRUNE_TOL`` = 1e-9 m (1e-5 of the 0.1 mm accuracy target); for the default table 1775 of
    the 5236 products remain.

Band membership
    ``q`` is in the band when ``theta_lo <= theta <= theta_hi`` and, with the node boxes
    ``lo_i = max(mu(theta_i) - w, q_min)``, ``hi_i = min(mu(theta_i) + w, q_max)`` linearly
    interpolated in ``theta``, ``lo(theta) <= q <= hi(theta)`` for every non-knee coordinate
    (and ``q`` is finite). Out of band, :meth:`CoefficientTable.lookup`
    returns ``False`` and the caller computes ``C`` directly (and flags the sample).
"""

from __future__ import annotations

import bisect
import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.artefact import Artefact, canonical_hash, load_artefact
from limb.errors import InputError
from limb.layout import Bundle, array_field, scalar_field

if TYPE_CHECKING:  # pragma: no cover
    from limb.model import LimbModel

__all__ = [
    "KNEE_TRANSLATION_SCALE",
    "TABLE_FORMAT_VERSION",
    "TABLE_KIND",
    "CoefficientTable",
    "TableArrays",
    "model_identity",
    "monomial_pairs",
    "rebuild_hint",
]

FloatArray = NDArray[np.float64]
TABLE_KIND: Final[str] = "coefficient-table"
TABLE_FORMAT_VERSION: Final[int] = 2
"""2: the coefficient rows include the knee translations (``knee_tx``, ``knee_ty``)."""
KNEE_TRANSLATION_SCALE: Final[float] = 0.05
"""[m]: the knee-translation coefficient rows (dimensionless) are stored times this lever, so
the build tolerance [m] means a comparable accuracy for them; :meth:`lookup` undoes it."""
PRUNE_TOL: Final[float] = 1e-9
"""[m] the largest contribution of a dropped (column, monomial) entry, see :func:`group_columns`."""
_ARRAYS: Final[tuple[str, ...]] = (
    "theta_nodes", "mean_nodes", "box", "half_width", "ranges", "knee_range", "centres", "M",
    "row_base", "cut_start", "cut_coord", "cut_value", "cut_stride", "pairs", "columns",
)


def monomial_pairs(n: int) -> NDArray[np.intp]:
    """The ``(a, b)`` index pairs ``a <= b`` of the quadratic monomials, row-major (P2 x 2)."""
    return np.array([(a, b) for a in range(n) for b in range(a, n)], dtype=np.intp).reshape(-1, 2)


def model_identity(model: LimbModel) -> dict[str, Any]:
    """What a table must match to be used with ``model``: URDF and muscle-set hashes, a hash of
    the four-bar parameters, the coordinate and muscle orders and the locked coordinates."""
    return {
        "urdf_sha256": model.urdf_sha256,
        "muscle_set_sha256": model.muscle_set_sha256,
        "fourbar_sha256": canonical_hash(model.fourbar.to_dict()),
        "coordinates": list(model.coordinates),
        "muscles": list(model.muscles.names),
        "locked": {k: float(v) for k, v in sorted(model.locked.items())},
    }


def rebuild_hint(path: str | os.PathLike[str] = "TABLE") -> str:
    """The command that rebuilds a table (ends every :class:`ArtefactError` message)."""
    return f"rebuild it with 'limb tables build [--calibration TRIAL] [--model DIR] -o {path}'"


@dataclass(frozen=True, eq=False)
class _Arrays:
    theta_nodes: FloatArray
    mean_nodes: FloatArray
    box: FloatArray
    half_width: FloatArray
    ranges: FloatArray
    knee_range: FloatArray
    centres: FloatArray
    M: FloatArray
    row_base: NDArray[np.int64]
    cut_start: NDArray[np.int64]
    cut_coord: NDArray[np.int64]
    cut_value: FloatArray
    cut_stride: NDArray[np.int64]
    pairs: NDArray[np.int64]
    columns: NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class TableArrays(Bundle):
    """The constants of the compiled lookup (:func:`lookup_kernel`), from
    :meth:`CoefficientTable.arrays` (or :meth:`placeholders` for kernels run without a table).

    ``kn`` the knee's coordinate index, ``klo``/``khi`` [rad] the tabled knee span; ``nodes``
    (N,) [rad] the knee nodes and ``inv`` (N,) their inverse spacings [1/rad] (0 across a
    breakpoint); ``band`` (nb,) the band coordinates, ``B``/``dB`` (N, 2 nb) the node boxes as
    slacks ``(hi, -lo)`` and their change to the next node; the cells: ``row_base`` (N,),
    ``cut_start`` (N+1,), ``cut_coord``, ``cut_value`` [rad], ``cut_stride``; ``centres``
    (rows, n) [rad] the expansion centres; ``pa``/``pb`` the quadratic monomials' index pairs;
    the grouped coefficients (:func:`group_columns`): ``Mg`` (float32), ``gcols``, ``gstart``,
    ``gmono``, ``gnmono``, ``goff``, ``gcoef``, and ``ccols`` the coefficient columns' places in
    ``[C (n*m); C_txy (2*m)]``; ``scale`` [m] the knee-translation rows' lever
    (:data:`KNEE_TRANSLATION_SCALE`). Plain: ``K`` monomials, ``P`` stored columns, ``n``
    coordinates, ``m`` muscles."""

    name = "table"
    kn: int = scalar_field("int64")
    klo: float = scalar_field("float64")
    khi: float = scalar_field("float64")
    nodes: FloatArray = array_field("float64", 1)
    inv: FloatArray = array_field("float64", 1)
    band: NDArray[np.int64] = array_field("int64", 1)
    B: FloatArray = array_field("float64", 2)
    dB: FloatArray = array_field("float64", 2)
    row_base: NDArray[np.int64] = array_field("int64", 1)
    cut_start: NDArray[np.int64] = array_field("int64", 1)
    cut_coord: NDArray[np.int64] = array_field("int64", 1)
    cut_value: FloatArray = array_field("float64", 1)
    cut_stride: NDArray[np.int64] = array_field("int64", 1)
    centres: FloatArray = array_field("float64", 2)
    pa: NDArray[np.int64] = array_field("int64", 1)
    pb: NDArray[np.int64] = array_field("int64", 1)
    Mg: NDArray[np.float32] = array_field("float32", 1)
    gcols: NDArray[np.int64] = array_field("int64", 1)
    gstart: NDArray[np.int64] = array_field("int64", 1)
    gmono: NDArray[np.int64] = array_field("int64", 2)
    gnmono: NDArray[np.int64] = array_field("int64", 1)
    goff: NDArray[np.int64] = array_field("int64", 1)
    gcoef: int = scalar_field("int64")
    ccols: NDArray[np.int64] = array_field("int64", 1)
    scale: float = scalar_field("float64")
    K: int = 0
    P: int = 0
    n: int = 0
    m: int = 0

    @classmethod
    def placeholders(cls, n: int, knee_index: int) -> TableArrays:
        """Arrays of the right types for a kernel run without a table (the lookup then never
        serves: ``klo > khi``)."""
        i1, f2 = np.zeros(2, dtype=np.int64), np.zeros((2, 2))
        return cls(knee_index, 1.0, 0.0, np.zeros(2), np.zeros(2), np.zeros(0, np.int64), f2,
                   f2.copy(), i1, np.zeros(3, np.int64), np.zeros(0, np.int64), np.zeros(0),
                   np.zeros(0, np.int64), np.zeros((1, n)), np.zeros(0, np.int64),
                   np.zeros(0, np.int64), np.zeros(1, np.float32), np.zeros(1, np.int64),
                   np.zeros(1, np.int64), np.zeros((0, 1), np.int64), np.zeros(0, np.int64),
                   np.zeros(0, np.int64), 0, np.zeros(0, np.int64), KNEE_TRANSLATION_SCALE,
                   1, 1, n, 0)


class CoefficientTable:
    """A loaded coefficient table (see the module docstring for the interpolation).

    Use :meth:`load`; :meth:`lookup` fills preallocated ``C`` (n, m) [m] and ``L`` (m,) [m]
    without allocating per call; :meth:`lookup_batch` is the vectorised form.

    Parameters
    ----------
    arrays : the table's arrays by name (those an artefact of :mod:`offline_tables.table`
        holds: ``theta_nodes``, ``box``, ``M``, ``columns``, ...).
    meta : its metadata (``coordinates`` and ``muscles`` orders, the build's records).

    Raises
    ------
    InputError : missing arrays, or arrays whose shapes or dtype do not fit together.
    """

    def __init__(self, arrays: dict[str, NDArray[Any]], meta: dict[str, Any]):
        missing = [a for a in _ARRAYS if a not in arrays]
        if missing:
            raise InputError(f"coefficient table lacks arrays: {', '.join(missing)}")
        self.meta = meta
        self.coordinates: tuple[str, ...] = tuple(meta["coordinates"])
        self.muscles: tuple[str, ...] = tuple(meta["muscles"])
        self.n = len(self.coordinates)
        self.m = len(self.muscles)
        self.knee_index = self.coordinates.index("knee_flexion")
        a = _Arrays(**{k: np.ascontiguousarray(arrays[k]) for k in _ARRAYS})
        self._a = a
        n, m = self.n, self.m
        nr = n + 2  # coefficient rows: the coordinates, then knee_tx, knee_ty
        self.nr = nr
        self.K = 1 + n + n * (n + 1) // 2
        self.P = nr * m + m
        cols = a.columns.astype(np.intp)
        nc = cols.size - m
        if (nc < 0 or a.M.shape[1:] != (self.K, cols.size)
                or np.any(cols[nc:] != nr * m + np.arange(m)) or np.any(cols[:nc] >= nr * m)):
            raise InputError(
                f"coefficient table M has shape {a.M.shape} and {cols.size} columns, expected "
                f"(rows, {self.K}, columns) with the {m} length columns last"
            )
        self._ccols = np.ascontiguousarray(cols[:nc])
        self._nc = nc
        self._cols = cols
        self.theta_nodes = a.theta_nodes
        self.knee_range = (float(a.knee_range[0]), float(a.knee_range[1]))
        self.half_width = a.half_width
        self.ranges = a.ranges
        self._nodes_list: list[float] = a.theta_nodes.tolist()
        self._N = len(self._nodes_list)
        dth = np.diff(a.theta_nodes)
        self._inv_dth = np.where(dth > 0, 1.0 / np.where(dth > 0, dth, 1.0), 0.0).tolist()
        # band boxes as slack vectors: s = B_i + t dB_i - (q, -q) >= 0 on the band coordinates
        self._band = np.array([j for j in range(n) if j != self.knee_index], dtype=np.intp)
        nb = self._band.size
        B = np.concatenate([a.box[:, 1, self._band], -a.box[:, 0, self._band]], axis=1)
        self._B = np.ascontiguousarray(B)
        self._dB = np.ascontiguousarray(np.diff(B, axis=0, append=B[-1:]))
        self._nb = nb
        self._band_list: list[int] = self._band.tolist()
        self._B_list: list[list[float]] = self._B.tolist()
        self._dB_list: list[list[float]] = self._dB.tolist()
        # cells: at node i, the band box is cut at cut_value[z] along coordinate cut_coord[z]
        # (z in cut_start[i]:cut_start[i+1]); the cell of q has row
        #   row_base[i] + sum_z cut_stride[z] * (q[cut_coord[z]] >= cut_value[z])
        cs = a.cut_start.astype(np.intp)
        if cs.shape != (self._N + 1,):
            raise InputError(
                f"coefficient table cut_start has shape {cs.shape}, expected ({self._N + 1},)"
            )
        self._cut_start = cs
        self._node_cuts: list[list[tuple[int, float, int]]] = [
            [(int(a.cut_coord[z]), float(a.cut_value[z]), int(a.cut_stride[z]))
             for z in range(cs[i], cs[i + 1])]
            for i in range(self._N)
        ]
        self._row_base: list[int] = a.row_base.tolist()
        self.n_expansions = int(a.M.shape[0])
        self._centres = a.centres
        if a.M.dtype not in (np.float32, np.float64):
            raise InputError(
                f"coefficient table M has dtype {a.M.dtype}; expected float32 or float64")
        self._M = a.M  # float32 or float64 as stored; the kernels accumulate in float64
        pairs = a.pairs.astype(np.intp)
        self._pa = np.ascontiguousarray(pairs[:, 0])
        self._pb = np.ascontiguousarray(pairs[:, 1])
        self._nm = n * m
        # the compiled lookup reads the coefficients grouped by the monomials they use, in
        # float32 (a float64 table is rounded once here: < 1e-8 m); its arrays are the
        # table's own copies (writeable: numba compiles read-only arrays separately)
        bound = self._monomial_bound()
        g = group_columns(a.M, bound, nc, PRUNE_TOL)
        self._kernel = TableArrays(
            self.knee_index, self.knee_range[0], self.knee_range[1],
            np.array(a.theta_nodes, dtype=np.float64),
            np.asarray(self._inv_dth, dtype=np.float64), self._band.astype(np.int64),
            self._B, self._dB, a.row_base.astype(np.int64), a.cut_start.astype(np.int64),
            a.cut_coord.astype(np.int64), np.array(a.cut_value, dtype=np.float64),
            a.cut_stride.astype(np.int64), np.array(a.centres, dtype=np.float64),
            self._pa.astype(np.int64), self._pb.astype(np.int64), g[5], g[0], g[1], g[2], g[3],
            g[4], int(g[6]), self._ccols.astype(np.int64), KNEE_TRANSLATION_SCALE,
            self.K, int(cols.size), n, m)
        self._k_w = np.empty(self.K)
        self._k_d = np.empty(n)
        self._k_buf = np.empty(cols.size)
        self._k_T = np.empty((2, m))

    def arrays(self) -> TableArrays:
        """The compiled lookup's constants.

        Returns
        -------
        :class:`TableArrays` : shared (do not write).
        """
        return self._kernel

    def _monomial_bound(self) -> FloatArray:
        """(K,) an upper bound of each monomial ``|w_k(d)|`` in the band: ``|d_j|`` at most
        the widest node box along ``j`` (the knee: the widest node spacing)."""
        a = self._a
        dmax = np.max(a.box[:, 1, :] - a.box[:, 0, :], axis=0).astype(float)
        dmax[self.knee_index] = float(np.max(np.diff(a.theta_nodes))) if self._N > 1 else 0.0
        dmax = np.maximum(dmax, 0.0)
        return np.concatenate([[1.0], dmax, dmax[self._pa] * dmax[self._pb]])

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, path: str | os.PathLike[str], model: LimbModel) -> CoefficientTable:
        """Load and check a table for ``model`` once.

        Parameters
        ----------
        path : the table file (``.npz`` or ``.json`` artefact).
        model : the limb it must have been built for (:func:`model_identity`).

        Returns
        -------
        :class:`CoefficientTable`.

        Raises
        ------
        ArtefactError : ``missing``, ``truncated``, ``corrupted``, ``version``, ``mismatch``
            (another kind or table format), ``stale`` (built for another URDF, muscle set,
            four-bar, coordinate/muscle order or locked coordinates), each with a rebuild hint.
        """
        hint = rebuild_hint(path)
        expect: dict[str, object] = {"table_format_version": TABLE_FORMAT_VERSION}
        expect.update(model_identity(model))
        art = load_artefact(path, TABLE_KIND, expect=expect, rebuild_hint=hint)
        return cls.from_artefact(art)

    @classmethod
    def from_artefact(cls, art: Artefact) -> CoefficientTable:
        """A table from an already loaded and checked artefact.

        Parameters
        ----------
        art : the artefact (:func:`limb.artefact.load_artefact`; its arrays and meta are used,
            not checked against a model).

        Returns
        -------
        :class:`CoefficientTable`.
        """
        return cls(dict(art.arrays), dict(art.meta))

    # ------------------------------------------------------------------ streaming
    def _locate(self, theta: float) -> tuple[int, float]:
        i = bisect.bisect_right(self._nodes_list, theta) - 1
        if i > self._N - 2:
            i = self._N - 2
        elif i < 0:
            i = 0
        return i, (theta - self._nodes_list[i]) * self._inv_dth[i]

    def _row(self, q: list[float], i: int) -> int:
        r = self._row_base[i]
        if r < 0:
            return -1
        for j, v, st in self._node_cuts[i]:
            if q[j] >= v:
                r += st
        return r

    def _inside(self, ql: list[float], i: int, t: float) -> bool:
        hi, mlo = self._B_list[i], self._dB_list[i]
        nb = self._nb
        for k, j in enumerate(self._band_list):
            v = ql[j]
            # written so that NaN is outside
            if not (-(hi[nb + k] + t * mlo[nb + k]) <= v <= hi[k] + t * mlo[k]):
                return False
        return True

    def in_band(self, q: ArrayLike) -> bool:
        """Whether ``q`` is inside the tabled band (and its cell was tabled).

        Parameters
        ----------
        q : (n,) coordinates [rad], in :attr:`coordinates` order.

        Returns
        -------
        bool : ``False`` also for a non-finite ``q``.

        Raises
        ------
        InputError : ``q`` does not have shape (n,).
        """
        qa = np.asarray(q, dtype=float)
        if qa.shape != (self.n,):
            raise InputError(f"q must have shape ({self.n},) for coordinates "
                             f"{', '.join(self.coordinates)}; got shape {qa.shape}")
        ql: list[float] = qa.tolist()
        theta = ql[self.knee_index]
        if not (self.knee_range[0] <= theta <= self.knee_range[1]):
            return False
        i, t = self._locate(theta)
        if not self._inside(ql, i, t):
            return False
        return self._row(ql, i) >= 0 and self._row(ql, i + 1) >= 0

    def lookup(self, q: FloatArray, out_C: FloatArray, out_L: FloatArray,
               out_T: FloatArray | None = None) -> bool:
        """Fill ``out_C`` (n, m) [m], ``out_L`` (m,) [m] and, if given, ``out_T`` (2, m) [-]
        (the knee-translation coefficients ``C_txy``) at ``q`` (n,) [rad] in place (compiled,
        no allocation).

        Parameters
        ----------
        q : (n,) float64 coordinates [rad] (not checked).
        out_C : (n, m) C-contiguous float64, the coefficients [m].
        out_L : (m,) float64, the lengths [m].
        out_T : (2, m) C-contiguous float64, the knee-translation coefficients [-], or
            ``None`` (computed into a scratch buffer).

        Returns
        -------
        bool : ``False`` (outputs untouched) when ``q`` is out of band or not finite: the
            caller then computes them directly.
        """
        T = self._k_T if out_T is None else out_T
        return bool(lookup_kernel(  # type: ignore[call-arg]
            q, *self._kernel.args(), self._nm, out_C.reshape(-1), T.reshape(-1), out_L,
            self._k_w, self._k_d, self._k_buf))

    # ------------------------------------------------------------------ batch
    def in_band_batch(self, Q: ArrayLike) -> NDArray[np.bool_]:
        """Vectorised :meth:`in_band`.

        Parameters
        ----------
        Q : (N, n) coordinates [rad].

        Returns
        -------
        (N,) bool.

        Raises
        ------
        InputError : ``Q`` does not have shape (N, n).
        """
        return self._batch_locate(self._check_batch(Q))[0]

    def _check_batch(self, Q: ArrayLike) -> FloatArray:
        Qa = np.asarray(Q, dtype=float)
        if Qa.ndim != 2 or Qa.shape[1] != self.n:
            raise InputError(
                f"Q must have shape (N, {self.n}) for coordinates {', '.join(self.coordinates)}; "
                f"got shape {Qa.shape}"
            )
        return Qa

    def _batch_locate(
        self, Q: FloatArray
    ) -> tuple[NDArray[np.bool_], NDArray[np.intp], FloatArray, NDArray[np.intp],
               NDArray[np.intp]]:
        a = self._a
        theta = Q[:, self.knee_index]
        with np.errstate(invalid="ignore"):
            ok = (theta >= self.knee_range[0]) & (theta <= self.knee_range[1])
            ok &= np.all(np.isfinite(Q), axis=1)
        th = np.where(ok, theta, self.knee_range[0])
        i = np.clip(np.searchsorted(a.theta_nodes, th, side="right") - 1, 0, self._N - 2)
        t = (th - a.theta_nodes[i]) * np.asarray(self._inv_dth)[i]
        band = self._band
        qb = np.where(ok[:, None], Q[:, band], 0.0)
        nb = band.size
        s = self._B[i] + t[:, None] * self._dB[i]
        ok &= np.all(s[:, :nb] >= qb, axis=1) & np.all(s[:, nb:] >= -qb, axis=1)
        r0 = self._rows_batch(Q, i, ok)
        r1 = self._rows_batch(Q, i + 1, ok)
        ok &= (r0 >= 0) & (r1 >= 0)
        return ok, i, t, r0, r1

    def _rows_batch(self, Q: FloatArray, i: NDArray[np.intp], ok: NDArray[np.bool_]
                    ) -> NDArray[np.intp]:
        a = self._a
        r = a.row_base[i].astype(np.intp)
        cs = self._cut_start
        start, count = cs[i], cs[i + 1] - cs[i]
        ar = np.arange(Q.shape[0])
        for o in range(int(count.max()) if count.size else 0):
            has = o < count
            z = np.where(has, start + o, 0)
            hit = has & (Q[ar, a.cut_coord[z]] >= a.cut_value[z])
            r = r + np.where(hit, a.cut_stride[z], 0)
        return np.where(ok & (a.row_base[i] >= 0), r, -1)

    def lookup_batch(
        self,
        Q: ArrayLike,
        out_C: FloatArray | None = None,
        out_L: FloatArray | None = None,
        *,
        chunk: int = 32768,
        with_knee_translation: bool = False,
        with_lengths: bool = True,
    ) -> Any:
        """Vectorised lookup (compiled, parallel over samples).

        Parameters
        ----------
        Q : (N, n) coordinates [rad].
        out_C : (N, n, m) C-contiguous float64 filled instead of allocating, or ``None``.
        out_L : (N, m) C-contiguous float64 filled instead of allocating, or ``None``.
        chunk : kept for compatibility (unused).
        with_knee_translation : also return ``C_txy``.
        with_lengths : ``False``: the lengths are not evaluated (``L`` is left unset in the
            rows in band): the force estimation does not need them.

        Returns
        -------
        (C, L, in_band) or (C, L, C_txy, in_band) : ``C`` (N, n, m) [m], ``L`` (N, m) [m],
            ``C_txy`` (N, 2, m) [-] (with ``with_knee_translation``), ``in_band`` (N,) bool;
            rows out of band are NaN (compute them directly).

        Raises
        ------
        InputError : ``Q`` not (N, n), or ``out_C``/``out_L`` of other shapes.
        """
        Q = self._check_batch(Q)
        N = Q.shape[0]
        n, m = self.n, self.m
        C = np.empty((N, n, m)) if out_C is None else out_C
        L = np.empty((N, m)) if out_L is None else out_L
        if C.shape != (N, n, m) or L.shape != (N, m):
            raise InputError(
                f"out_C/out_L must have shapes ({N}, {n}, {m}) and ({N}, {m}); got "
                f"{C.shape} and {L.shape}"
            )
        T = np.empty((N, 2, m))
        ok = np.empty(N, dtype=np.bool_)
        _lookup_batch_kernel(  # type: ignore[call-arg]
            np.ascontiguousarray(Q), *self._kernel.args(), self._nm, C.reshape(N, n * m),
            T.reshape(N, 2 * m), L, ok, with_lengths)
        if with_knee_translation:
            return C, L, T, ok
        return C, L, ok

    # ------------------------------------------------------------------ sampling
    def sample_in_band(self, rng: np.random.Generator, size: int) -> FloatArray:
        """Random configurations inside the band: knee uniform over the knee span, each other
        coordinate uniform in its interpolated box, rejected if its cell was not tabled at
        both nodes (rare, next to a cell edge).

        Parameters
        ----------
        rng : the generator drawn from.
        size : how many configurations.

        Returns
        -------
        (size, n) coordinates [rad].
        """
        out = np.empty((0, self.n))
        lo, hi = self.knee_range
        a = self._a
        band = self._band
        nb = band.size
        while out.shape[0] < size:
            k = max(2 * (size - out.shape[0]), 16)
            th = rng.uniform(lo, hi, k)
            i = np.clip(np.searchsorted(a.theta_nodes, th, side="right") - 1, 0, self._N - 2)
            t = (th - a.theta_nodes[i]) * np.asarray(self._inv_dth)[i]
            s = self._B[i] + t[:, None] * self._dB[i]
            Q = np.empty((k, self.n))
            Q[:, self.knee_index] = th
            Q[:, band] = rng.uniform(-s[:, nb:], s[:, :nb])
            out = np.concatenate([out, Q[self.in_band_batch(Q)]])
        return out[:size]

    def info(self) -> str:
        """A human-readable summary of the table (orders, band, grid, hashes, errors).

        Returns
        -------
        str : several lines.
        """
        meta = self.meta
        lo, hi = self.knee_range
        lines = [
            f"coefficient table, format {meta.get('table_format_version')}, limb "
            f"{meta.get('limb_version', '?')}",
            f"coordinates ({self.n}): {', '.join(self.coordinates)}",
            f"muscles ({self.m}): {', '.join(self.muscles)}",
            f"knee span [{math.degrees(lo):.2f}, {math.degrees(hi):.2f}] deg, "
            f"{self._N} nodes, {self._M.shape[0]} expansions, "
            f"K={self.K} monomials x P={self.P} values",
            "band half-widths [deg]: " + ", ".join(
                f"{c}={math.degrees(self.half_width[j]):.2f}"
                for j, c in enumerate(self.coordinates) if j != self.knee_index),
            f"fDOF source: {meta.get('fdof', {}).get('source', '?')}",
            f"URDF sha256 {meta.get('urdf_sha256', '?')[:16]}..., muscle set sha256 "
            f"{meta.get('muscle_set_sha256', '?')[:16]}...",
        ]
        err = meta.get("interpolation_error")
        if err:
            lines.append(
                f"measured at {err['n']} random in-band configurations (seed {err['seed']}): "
                f"moment arm max {err['C_max_mm']:.4f} mm, RMS {err['C_rms_mm']:.4f} mm; "
                f"length max {err['L_max_mm']:.4f} mm, RMS {err['L_rms_mm']:.4f} mm"
            )
        bs = meta.get("build_seconds")
        if bs is not None:
            lines.append(f"build time {bs:.1f} s, settings {meta.get('settings')}")
        return "\n".join(lines)


def group_columns(M: NDArray[Any], bound: FloatArray, nc: int, tol: float
                  ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64],
                             NDArray[np.int64], NDArray[np.int64], NDArray[np.float32], int]:
    """The expansion coefficients ``M`` (rows, K, P) regrouped for the compiled lookup.

    Entry ``(k, c)`` is kept when ``max_rows |M[:, k, c]| * bound[k] > tol`` [m]; columns with
    the same kept monomials form a group (coefficient columns ``c < nc`` before length
    columns). Returns ``gcols`` (P,) the original column of each grouped position, ``gstart``
    (G+1,) the groups' position ranges, ``gmono`` (G, K) their monomials (first ``gnmono[g]``
    valid), ``gnmono`` (G,), ``goff`` (G,) the offset of group ``g``'s block (rows, K_g, P_g)
    in ``Mg`` (flat float32), and the number of coefficient groups."""
    R, K, P = M.shape
    peak = np.abs(M).max(axis=0) if R else np.zeros((K, P))
    keep = (peak * bound[:, None]) > tol
    keep[0, :] = True  # the constant term always
    groups: dict[tuple[bool, tuple[int, ...]], list[int]] = {}
    for c in range(P):
        groups.setdefault((c >= nc, tuple(np.flatnonzero(keep[:, c]).tolist())), []).append(c)
    order = sorted(groups, key=lambda kv: (kv[0], -len(groups[kv])))
    G = len(order)
    gcols = np.empty(P, dtype=np.int64)
    gstart = np.zeros(G + 1, dtype=np.int64)
    gmono = np.full((G, K), -1, dtype=np.int64)
    gnmono = np.zeros(G, dtype=np.int64)
    goff = np.zeros(G, dtype=np.int64)
    blocks = []
    pos = off = 0
    for g, key in enumerate(order):
        cols = groups[key]
        mono = list(key[1])
        gcols[pos:pos + len(cols)] = cols
        pos += len(cols)
        gstart[g + 1] = pos
        gmono[g, :len(mono)] = mono
        gnmono[g] = len(mono)
        goff[g] = off
        blk = np.ascontiguousarray(M[:, mono][:, :, cols], dtype=np.float32)
        blocks.append(blk.ravel())
        off += blk.size
    Mg = np.concatenate(blocks) if blocks else np.zeros(1, dtype=np.float32)
    ncoef = sum(1 for key in order if not key[0])
    return gcols, gstart, gmono, gnmono, goff, Mg.astype(np.float32, copy=False), ncoef


_jit = numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})


@_jit
def lookup_kernel(q, kn, klo, khi, nodes, inv, band, B, dB, row_base, cut_start,  # type: ignore[no-untyped-def]  # noqa: E501
                  cut_coord, cut_value, cut_stride, centres, pa, pb, Mg, gcols, gstart, gmono,
                  gnmono, goff, gcoef, ccols, scale, nm, outC, outT, outL, w, d, buf,
                  lengths=True):
    """One lookup (see the module documentation); False if out of band or not finite.
    Without ``lengths`` only the coefficient columns are evaluated (``outL`` untouched).
    The coefficients are grouped as :func:`group_columns` returns them."""
    theta = q[kn]
    if not (klo <= theta <= khi):  # also NaN
        return False
    N = nodes.shape[0]
    lo, hi = 0, N
    while lo < hi:
        mid = (lo + hi) // 2
        if nodes[mid] <= theta:
            lo = mid + 1
        else:
            hi = mid
    i = min(max(lo - 1, 0), N - 2)
    t = (theta - nodes[i]) * inv[i]
    nb = band.shape[0]
    for k in range(nb):
        v = q[band[k]]
        if not (-(B[i, nb + k] + t * dB[i, nb + k]) <= v <= B[i, k] + t * dB[i, k]):
            return False
    r0 = row_base[i]
    r1 = row_base[i + 1]
    if r0 < 0 or r1 < 0:
        return False
    for z in range(cut_start[i], cut_start[i + 1]):
        if q[cut_coord[z]] >= cut_value[z]:
            r0 += cut_stride[z]
    for z in range(cut_start[i + 1], cut_start[i + 2]):
        if q[cut_coord[z]] >= cut_value[z]:
            r1 += cut_stride[z]
    n = q.shape[0]
    nc = ccols.shape[0]
    G = gstart.shape[0] - 1 if lengths else gcoef
    P = gstart[G]
    for c in range(P):
        buf[c] = 0.0
    npair = pa.shape[0]
    for side in range(2):
        r = r0 if side == 0 else r1
        wt = 1.0 - t if side == 0 else t
        if wt == 0.0:
            continue
        for j in range(n):
            d[j] = q[j] - centres[r, j]
        w[0] = wt
        for j in range(n):
            w[1 + j] = wt * d[j]
        for p in range(npair):
            w[1 + n + p] = wt * d[pa[p]] * d[pb[p]]
        for g in range(G):
            c0 = gstart[g]
            Pg = gstart[g + 1] - c0
            Kg = gnmono[g]
            base = goff[g] + r * Kg * Pg
            bg = buf[c0:c0 + Pg]
            for kk in range(Kg):
                wk = w[gmono[g, kk]]
                o = base + kk * Pg
                Mk = Mg[o:o + Pg]
                for c in range(Pg):
                    bg[c] += wk * Mk[c]
    for c in range(outC.shape[0]):
        outC[c] = 0.0
    for c in range(outT.shape[0]):
        outT[c] = 0.0
    for pos in range(P):
        col = gcols[pos]
        if col < nc:
            idx = ccols[col]
            if idx < nm:
                outC[idx] = buf[pos]
            else:
                outT[idx - nm] = buf[pos] / scale
        else:
            outL[col - nc] = buf[pos]
    return True


@numba.njit(cache=True, nogil=True, parallel=True)
def _lookup_batch_kernel(Q, kn, klo, khi, nodes, inv, band, B, dB, row_base, cut_start,  # type: ignore[no-untyped-def]  # noqa: E501
                         cut_coord, cut_value, cut_stride, centres, pa, pb, Mg, gcols, gstart,
                         gmono, gnmono, goff, gcoef, ccols, scale, nm, C, T, L, ok, lengths):
    N, n = Q.shape
    K = gmono.shape[1]
    P = gcols.shape[0]
    for s in numba.prange(N):
        w = np.empty(K)
        d = np.empty(n)
        buf = np.empty(P)
        good = lookup_kernel(Q[s], kn, klo, khi, nodes, inv, band, B, dB, row_base,
                             cut_start, cut_coord, cut_value, cut_stride, centres, pa, pb, Mg,
                             gcols, gstart, gmono, gnmono, goff, gcoef, ccols, scale, nm, C[s],
                             T[s], L[s], w, d, buf, lengths)
        ok[s] = good
        if not good:
            for c in range(C.shape[1]):
                C[s, c] = np.nan
            for c in range(T.shape[1]):
                T[s, c] = np.nan
            for c in range(L.shape[1]):
                L[s, c] = np.nan
