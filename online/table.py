"""Online lookup of muscle coefficients ``C`` (n x m) and lengths ``L`` (m,) from an offline table.

The table (built by ``limb tables build``, :mod:`offline_tables.table`) covers a band: knee
flexion ``theta`` in ``[theta_lo, theta_hi]`` and every other coordinate in a box that depends
on ``theta`` (a functional-DOF band ``mu(theta) +- w``, an envelope of calibration trials, or a
union of such bands; :mod:`offline_tables.band`). This module only reads it; it never imports
the offline code. The default table is found or built by :func:`offline_tables.cache.default_table`.

Values and blocks
    The tabled values are the entries of ``f = [C (n*m); s C_txy (2*m); L (m)]`` (``C_txy``,
    the knee-translation coefficients, times the lever ``s`` = :data:`KNEE_TRANSLATION_SCALE`;
    structurally zero entries are not stored). They come in *blocks*: the columns of the
    muscles that depend on the same coordinates (for the shipped limb: hip-only, hip and knee,
    knee-only, knee and ankle, ankle-only muscles), each block with its own coordinates
    ``c_b`` (sorted; the knee among them when its muscles cross it), its own cells and its own
    monomials. A block whose coordinates exclude the knee is *knee-independent*: one grid of
    cells serves every knee node.

Interpolation
    The knee span is cut at the *breakpoints* of the muscle geometry in knee flexion (where a
    ``ConditionalPathPoint`` switches, so ``C`` jumps, and at the knots of the moving path
    points' splines, where a derivative jumps) and each piece is divided into equal steps of at
    most ``h`` (default 3 % of the knee span). A breakpoint carries two nodes, one for each
    side. At node ``i`` block ``b``'s box (its own coordinates) is cut into a grid of *cells*:
    at the breakpoints of its coordinates that fall inside it (e.g. the hip-flexion switch of
    iliacus/psoas at 45 deg) and into equal slices where the curvature needs it (chosen at build
    time against direct computation, see :mod:`offline_tables.table`); only the cells that meet
    the band are tabled. Cell ``c`` holds the second-order Taylor expansion of the block's
    columns about its middle ``x_ic`` in the block's coordinates::

        T_ic(q) = f(x) + sum_j f_j(x) d_j + 1/2 sum_j f_jj(x) d_j^2 + sum_{j<k} f_jk(x) d_j d_k,
        d = q - x_ic,   j, k in c_b

    For ``theta_i <= theta < theta_{i+1}`` (same breakpoint piece) and
    ``t = (theta - theta_i) / (theta_{i+1} - theta_i)`` the table's
    :attr:`~CoefficientTable.knee_interpolation` (chosen at build, in its meta) is::

        nearest (default):  f(q) ~= T_ic(q) if t < 1/2 else T_{i+1,c'}(q)
        blend:              f(q) ~= (1 - t) T_ic(q) + t T_{i+1,c'}(q)

    (a knee-independent block has the same cell at every node: ``T_ic(q)``). The build probes
    every expansion up to half a knee step from its node, the nearest node's domain, so both
    meet its tolerance there; on the default table at 20,000 random in-band configurations
    the largest moment-arm error is 0.0637 mm with either, the 99th percentile 0.0284 against
    0.0266 mm. The nearest node evaluates one cell and one product per block instead of two
    (~0.4 us of a ~2.9 us compiled closed-form tick). The lookup is continuous in ``q``
    inside a cell and, with the blend, inside a breakpoint piece; it jumps by about the
    interpolation error across a cell boundary and, with the nearest node, at the middle
    between two nodes (``t = 1/2``). ``L`` uses ``dL/dq = -C`` and
    ``d2L/dq_j dq_k = -(dC_j/dq_k + dC_k/dq_j)/2`` (exact expansion coefficients). In the
    monomial form used here, row ``r`` of the block's ``M[row]`` (K_b x P_b) multiplies
    ``w_r(d)``::

        w(d) = (1, d_c for c in c_b, d_a d_b for (a, b) in pairs(c_b), a <= b),
        K_b = 1 + s + s(s+1)/2,   s = |c_b|

    (the 1/2 of the diagonal terms is folded into ``M``; :func:`block_pairs` gives the pairs).

Cells
    Block ``b`` at node ``i`` uses grid ``g = node_grid[b, i]`` (-1: the band does not reach
    the node). The grid's lattice index of ``q`` is ``sum_z cut_stride[z] [q[cut_coord[z]] >=
    cut_value[z]]`` over its cuts ``z``, and its row ``cell_row[grid_cell_start[g] + index]``
    (-1: the cell was not tabled, ``q`` is out of band).

Cost
    One lookup: a bisection in the knee nodes, the box test, per block its cell and one
    (K_b) x P_b product (the blend: two of each for a block with the knee). At load the columns of a
    block are regrouped by the monomials they use (:func:`group_blocks`); an entry is dropped
    when its largest value times the largest its monomial can be in the band is at most
    ``PRUNE_TOL`` = 1e-9 m (1e-5 of the 0.1 mm accuracy target).

Band membership
    ``q`` is in the band when ``theta_lo <= theta <= theta_hi``, every non-knee coordinate lies
    in the node boxes ``box[i]`` (the hull of the band members' boxes) linearly interpolated in
    ``theta``, and every block's cell is tabled at the node(s) the lookup uses (the nearest;
    both with the blend) (and ``q`` is finite). Out of
    band, :meth:`CoefficientTable.lookup` returns ``False`` and the caller computes ``C``
    directly (and flags the sample).

Formats
    3 (written): the blocks above. 2 (the single-block tables of limb before the blocks, every
    cell cut along every band coordinate) is still read: it is converted at load into one
    block over all coordinates with every cell tabled. Every index array is checked at load
    (:class:`~limb.errors.ArtefactError` ``corrupted``), so no table reaches a kernel with an
    index out of range.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from limb.artefact import Artefact, canonical_hash, load_artefact
from limb.errors import ArtefactError, InputError
from limb.layout import Bundle, array_field, scalar_field
from online.jit import kernel_jit

if TYPE_CHECKING:  # pragma: no cover
    from limb.model import LimbModel

__all__ = [
    "KNEE_INTERPOLATIONS",
    "KNEE_TRANSLATION_SCALE",
    "READABLE_FORMATS",
    "TABLE_FORMAT_VERSION",
    "TABLE_KIND",
    "CoefficientTable",
    "TableArrays",
    "block_pairs",
    "group_blocks",
    "model_identity",
    "monomial_pairs",
    "rebuild_hint",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
TABLE_KIND: Final[str] = "coefficient-table"
TABLE_FORMAT_VERSION: Final[int] = 3
"""3: blocks of columns with their own coordinates, cells and monomials (2: one block; the
coefficient rows include the knee translations ``knee_tx``, ``knee_ty`` since 2)."""
READABLE_FORMATS: Final[tuple[int, ...]] = (2, 3)
"""The table formats :meth:`CoefficientTable.load` reads (2 is converted to one block)."""
KNEE_TRANSLATION_SCALE: Final[float] = 0.05
"""[m]: the knee-translation coefficient rows (dimensionless) are stored times this lever, so
the build tolerance [m] means a comparable accuracy for them; :meth:`lookup` undoes it."""
KNEE_INTERPOLATIONS: Final[tuple[str, ...]] = ("nearest", "blend")
"""How a lookup uses the knee nodes (the table's ``meta["knee_interpolation"]``, chosen at
build): the nearest node's expansion, or the two-node blend (see the module docstring)."""
PRUNE_TOL: Final[float] = 1e-9
"""[m] the largest contribution of a dropped (column, monomial) entry, see :func:`group_blocks`."""
_V3: Final[dict[str, tuple[str, int]]] = {
    "theta_nodes": ("f", 1), "knee_range": ("f", 1), "ranges": ("f", 2), "box": ("f", 3),
    "block_coord_start": ("i", 1), "block_coords": ("i", 1), "block_col_start": ("i", 1),
    "columns": ("i", 1), "block_row_start": ("i", 1), "block_M_start": ("i", 1),
    "M": ("f", 1), "centres": ("f", 2), "node_grid": ("i", 2), "grid_cut_start": ("i", 1),
    "grid_cell_start": ("i", 1), "cut_coord": ("i", 1), "cut_value": ("f", 1),
    "cut_stride": ("i", 1), "cell_row": ("i", 1),
}
_V2: Final[tuple[str, ...]] = (
    "theta_nodes", "box", "ranges", "knee_range", "centres", "M", "row_base", "cut_start",
    "cut_coord", "cut_value", "cut_stride", "pairs", "columns",
)


def monomial_pairs(n: int) -> NDArray[np.intp]:
    """The ``(a, b)`` index pairs ``a <= b`` of the quadratic monomials, row-major (P2 x 2)."""
    return np.array([(a, b) for a in range(n) for b in range(a, n)], dtype=np.intp).reshape(-1, 2)


def block_pairs(s: int) -> tuple[IntArray, IntArray]:
    """The quadratic monomials of a block with ``s`` coordinates: local index pairs
    ``(pa, pb)`` with ``pa <= pb``, row-major (the order of the block's ``M`` rows after
    ``1`` and the ``s`` linear terms)."""
    p = monomial_pairs(s).astype(np.int64)
    return np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1])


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


def _another_model(path: str | os.PathLike[str], model: LimbModel) -> None:
    """A stale table built for another model (another URDF or muscle set: a subject's table
    given without its ``--model``, or the default table with a subject's) is said as such,
    with the fix; the generic "rebuild it with -o PATH" would overwrite, for the default
    table's cache file, the shipped limb's table with the subject's. Returns otherwise."""
    try:
        meta = load_artefact(path, TABLE_KIND).meta
    except ArtefactError:
        return
    if (meta.get("urdf_sha256") == model.urdf_sha256
            and meta.get("muscle_set_sha256") == model.muscle_set_sha256):
        return  # (the same model, another four-bar or order: the generic message)
    theirs = meta.get("model_folder")
    mine = model.description.folder
    raise ArtefactError(
        f"{TABLE_KIND} artefact '{path}' was built for another model"
        + (f" ({theirs})" if theirs else " (its URDF and muscle set differ)")
        + f" than {mine}: give --model {theirs or 'DIR'} with it (its own model), or --table "
        "default (this model's own table, built on first use); or build one for this model: "
        "'limb tables build --model DIR -o NEW.npz'", "stale")


class _Bad(ArtefactError):
    """An inconsistent table (``corrupted``); :meth:`CoefficientTable.load` adds the path."""

    def __init__(self, detail: str):
        self.detail = detail
        super().__init__(f"coefficient table is corrupted ({detail}); {rebuild_hint()}",
                         "corrupted")


@dataclass(frozen=True, eq=False)
class TableArrays(Bundle):
    """The constants of the compiled lookup (:func:`lookup_kernel`), from
    :meth:`CoefficientTable.arrays` (or :meth:`placeholders` for kernels run without a table).
    The index arrays are few and packed in columns: every array argument of a compiled call
    costs its unboxing or reference count.

    ``kn`` the knee's coordinate index, ``klo``/``khi`` [rad] the tabled knee span; ``nodes``
    (N,) [rad] the knee nodes and ``inv`` (N,) their inverse spacings [1/rad] (0 across a
    breakpoint); ``band`` (nb,) the band coordinates, ``B``/``dB`` (N, 2 nb) the node boxes as
    slacks ``(hi, -lo)`` and their change to the next node. The blocks: ``blk`` (nblk, 9)
    ``[coordinate start, count, pair start, count, first row, coefficient groups start, end,
    length groups start, end]`` into ``b_coords`` (their coordinates) and ``b_pairs`` (np, 2)
    (their quadratic monomials, local coordinate indices). The cells: ``node_grid`` (nblk, N)
    each block's grid at each node (-1: none), ``grid`` (ng+1, 2) ``[first cut, first cell]``
    of each grid, ``cuts`` (nc, 3) ``[coordinate, stride, end of its run]`` with ``cut_value``
    (nc,) [rad], ``cell_row`` the lattice's rows (-1: not tabled); ``centres`` (rows, n) [rad]
    the expansion centres. The grouped coefficients (:func:`group_blocks`): ``Mg`` (float32),
    ``gdest`` each position's value index in ``[C (n*m); C_txy (2*m); L (m)]``, ``grp``
    (G+1, 3) ``[first position, monomials, offset in Mg]``, ``gmono`` (G, K) the monomials;
    ``scale`` [m] the knee-translation rows' lever (:data:`KNEE_TRANSLATION_SCALE`);
    ``blend`` 1 for the two-node blend, 0 for the nearest node
    (:attr:`CoefficientTable.knee_interpolation`). Plain:
    ``K`` the largest block's monomials, ``P`` stored positions, ``n`` coordinates, ``m``
    muscles."""

    name = "table"
    kn: int = scalar_field("int64")
    klo: float = scalar_field("float64")
    khi: float = scalar_field("float64")
    nodes: FloatArray = array_field("float64", 1)
    inv: FloatArray = array_field("float64", 1)
    band: IntArray = array_field("int64", 1)
    B: FloatArray = array_field("float64", 2)
    dB: FloatArray = array_field("float64", 2)
    blk: IntArray = array_field("int64", 2)
    b_coords: IntArray = array_field("int64", 1)
    b_pairs: IntArray = array_field("int64", 2)
    node_grid: IntArray = array_field("int64", 2)
    grid: IntArray = array_field("int64", 2)
    cuts: IntArray = array_field("int64", 2)
    cut_value: FloatArray = array_field("float64", 1)
    cell_row: IntArray = array_field("int64", 1)
    centres: FloatArray = array_field("float64", 2)
    Mg: NDArray[np.float32] = array_field("float32", 1)
    gdest: IntArray = array_field("int64", 1)
    grp: IntArray = array_field("int64", 2)
    gmono: IntArray = array_field("int64", 2)
    scale: float = scalar_field("float64")
    blend: int = scalar_field("int64")
    K: int = 0
    P: int = 0
    n: int = 0
    m: int = 0

    @classmethod
    def placeholders(cls, n: int, knee_index: int) -> TableArrays:
        """Arrays of the right types for a kernel run without a table (the lookup then never
        serves: ``klo > khi``)."""
        i0 = np.zeros(0, np.int64)
        f2 = np.zeros((2, 2))
        return cls(knee_index, 1.0, 0.0, np.zeros(2), np.zeros(2), i0.copy(), f2, f2.copy(),
                   np.zeros((0, 9), np.int64), i0.copy(), np.zeros((0, 2), np.int64),
                   -np.ones((0, 2), np.int64), np.zeros((1, 2), np.int64),
                   np.zeros((0, 3), np.int64), np.zeros(0), i0.copy(), np.zeros((1, n)),
                   np.zeros(1, np.float32), i0.copy(), np.zeros((1, 3), np.int64),
                   np.zeros((0, 1), np.int64), KNEE_TRANSLATION_SCALE, 0, 1, 1, n, 0)


def _v2_to_v3(a: dict[str, NDArray[Any]], n: int, m: int) -> dict[str, NDArray[Any]]:
    """A format-2 table's arrays as one format-3 block over all coordinates (every cell of a
    node tabled, rows ``row_base[i] + index``)."""
    missing = [k for k in _V2 if k not in a]
    if missing:
        raise _Bad(f"format 2 arrays lacking: {', '.join(missing)}")
    M = np.asarray(a["M"])
    N = int(np.asarray(a["theta_nodes"]).size)
    K = 1 + n + n * (n + 1) // 2
    cols = np.asarray(a["columns"]).astype(np.int64)
    rb = np.asarray(a["row_base"]).astype(np.int64)
    cs = np.asarray(a["cut_start"]).astype(np.int64)
    stride = np.asarray(a["cut_stride"]).astype(np.int64)
    if M.ndim != 3 or M.shape[1:] != (K, cols.size):
        raise _Bad(f"format 2 M has shape {M.shape}, expected (rows, {K}, {cols.size})")
    if not np.array_equal(np.asarray(a["pairs"]).reshape(-1, 2), monomial_pairs(n)):
        raise _Bad("format 2 monomial pairs differ from the row-major pairs a <= b")
    if rb.shape != (N,) or cs.shape != (N + 1,) or np.any(np.diff(cs) < 0) or cs[0] != 0 \
            or cs[-1] != stride.size:
        raise _Bad(f"format 2 row_base {rb.shape} / cut_start {cs.shape} do not fit {N} nodes "
                   f"and {stride.size} cuts")
    node_grid = -np.ones((1, N), dtype=np.int64)
    grid_cut, grid_cell = [0], [0]
    cut_coord, cut_value, cut_stride, cell_row = [], [], [], []
    for i in range(N):
        if rb[i] < 0:
            continue
        z = slice(int(cs[i]), int(cs[i + 1]))
        size = 1 + int(stride[z].sum())
        node_grid[0, i] = len(grid_cut) - 1
        cut_coord.append(np.asarray(a["cut_coord"])[z])
        cut_value.append(np.asarray(a["cut_value"])[z])
        cut_stride.append(stride[z])
        cell_row.append(rb[i] + np.arange(size, dtype=np.int64))
        grid_cut.append(grid_cut[-1] + (z.stop - z.start))
        grid_cell.append(grid_cell[-1] + size)

    def cat(parts: list[NDArray[Any]], dt: Any) -> NDArray[Any]:
        return np.concatenate(parts).astype(dt) if parts else np.zeros(0, dt)

    return {
        "theta_nodes": np.asarray(a["theta_nodes"], float),
        "knee_range": np.asarray(a["knee_range"], float),
        "ranges": np.asarray(a["ranges"], float), "box": np.asarray(a["box"], float),
        "block_coord_start": np.array([0, n], np.int64),
        "block_coords": np.arange(n, dtype=np.int64),
        "block_col_start": np.array([0, cols.size], np.int64), "columns": cols,
        "block_row_start": np.array([0, M.shape[0]], np.int64),
        "block_M_start": np.array([0, M.size], np.int64), "M": M.reshape(-1),
        "centres": np.asarray(a["centres"], float), "node_grid": node_grid,
        "grid_cut_start": np.array(grid_cut, np.int64),
        "grid_cell_start": np.array(grid_cell, np.int64),
        "cut_coord": cat(cut_coord, np.int64), "cut_value": cat(cut_value, float),
        "cut_stride": cat(cut_stride, np.int64), "cell_row": cat(cell_row, np.int64),
    }


def _ranges_ok(start: IntArray, total: int) -> bool:
    """``start`` (k+1,) starts at 0, does not decrease and ends at ``total``."""
    return bool(start.size >= 1 and start[0] == 0 and start[-1] == total
                and np.all(np.diff(start) >= 0))


def _check_v3(a: dict[str, NDArray[Any]], n: int, m: int) -> None:
    """Every array of a format-3 table checked to its last index (raises :class:`_Bad`)."""
    missing = [k for k in _V3 if k not in a]
    if missing:
        raise _Bad(f"arrays lacking: {', '.join(missing)}")
    for k, (kind, nd) in _V3.items():
        x = a[k]
        if x.ndim != nd or x.dtype.kind not in (("f",) if kind == "f" else ("i", "u")):
            raise _Bad(f"array '{k}' is {x.dtype}{list(x.shape)}, expected "
                       f"{'float' if kind == 'f' else 'integer'} with {nd} dimension(s)")
        if kind == "f" and not np.all(np.isfinite(x)):
            raise _Bad(f"array '{k}' holds non-finite values")
    nodes = a["theta_nodes"]
    N = nodes.size
    kr = a["knee_range"]
    if N < 2 or np.any(np.diff(nodes) < 0):
        raise _Bad(f"theta_nodes ({N}) must be >= 2 non-decreasing knee angles")
    if kr.shape != (2,) or not (kr[0] < kr[1]) or nodes[0] != kr[0] or nodes[-1] != kr[1]:
        raise _Bad(f"knee_range {kr.tolist()} must be (theta_nodes[0], theta_nodes[-1])")
    if a["ranges"].shape != (n, 2) or a["box"].shape != (N, 2, n):
        raise _Bad(f"ranges {a['ranges'].shape} / box {a['box'].shape} do not fit {n} "
                   f"coordinates and {N} nodes")
    cst, crd = a["block_coord_start"], a["block_coords"]
    nblk = cst.size - 1
    if nblk < 1 or not _ranges_ok(cst, crd.size) or np.any((crd < 0) | (crd >= n)):
        raise _Bad("block_coord_start/block_coords are not ranges of coordinate indices")
    for b in range(nblk):
        if np.any(np.diff(crd[cst[b]:cst[b + 1]]) <= 0):
            raise _Bad(f"block {b}'s coordinates are not increasing")
    nval = (n + 2) * m + m
    cols, ccs = a["columns"], a["block_col_start"]
    if ccs.size != nblk + 1 or not _ranges_ok(ccs, cols.size) or np.any(
            (cols < 0) | (cols >= nval)) or np.unique(cols).size != cols.size:
        raise _Bad(f"columns are not {nblk} ranges of distinct value indices < {nval}")
    cen = a["centres"]
    R = cen.shape[0]
    rs, ms, M = a["block_row_start"], a["block_M_start"], a["M"]
    if cen.shape != (R, n) or rs.size != nblk + 1 or not _ranges_ok(rs, R):
        raise _Bad(f"block_row_start/centres {cen.shape} do not cover {nblk} blocks")
    if ms.size != nblk + 1 or not _ranges_ok(ms, M.size):
        raise _Bad(f"block_M_start does not split M ({M.size}) into {nblk} blocks")
    for b in range(nblk):
        s = int(cst[b + 1] - cst[b])
        Kb = 1 + s + s * (s + 1) // 2
        want = int(rs[b + 1] - rs[b]) * Kb * int(ccs[b + 1] - ccs[b])
        if int(ms[b + 1] - ms[b]) != want:
            raise _Bad(f"block {b}'s coefficients have {int(ms[b + 1] - ms[b])} values, "
                       f"expected rows x {Kb} x {int(ccs[b + 1] - ccs[b])} = {want}")
    ng_arr = a["node_grid"]
    gcs, gcl = a["grid_cut_start"], a["grid_cell_start"]
    ng = gcs.size - 1
    cc, cv, cstr, crow = a["cut_coord"], a["cut_value"], a["cut_stride"], a["cell_row"]
    if ng_arr.shape != (nblk, N) or np.any((ng_arr < -1) | (ng_arr >= ng)):
        raise _Bad(f"node_grid {ng_arr.shape} must be ({nblk}, {N}) grid indices in [-1, {ng})")
    if gcl.size != ng + 1 or not _ranges_ok(gcs, cc.size) or not _ranges_ok(gcl, crow.size) \
            or cv.size != cc.size or cstr.size != cc.size:
        raise _Bad("grid_cut_start/grid_cell_start do not cover the cuts and cells")
    if np.any(cstr < 1):
        raise _Bad("cut strides must be >= 1")
    owner = -np.ones(ng, dtype=np.int64)
    for b in range(nblk):
        for g in np.unique(ng_arr[b][ng_arr[b] >= 0]):
            if owner[g] not in (-1, b):
                raise _Bad(f"grid {g} is used by blocks {owner[g]} and {b}")
            owner[g] = b
    for g in range(ng):
        z = slice(int(gcs[g]), int(gcs[g + 1]))
        size = int(gcl[g + 1] - gcl[g])
        if 1 + int(cstr[z].sum()) > size:
            raise _Bad(f"grid {g}'s lattice ({1 + int(cstr[z].sum())} cells) exceeds its "
                       f"{size} entries")
        zc, zv, zs = cc[z], cv[z], cstr[z]
        same = zc[1:] == zc[:-1]
        if np.any(np.diff(zc) < 0) or np.any(same & ((np.diff(zv) < 0) | (zs[1:] != zs[:-1]))):
            raise _Bad(f"grid {g}'s cuts are not grouped by coordinate with increasing values "
                       "and one stride per coordinate")
        b = int(owner[g])
        rows = crow[gcl[g]:gcl[g + 1]]
        if b >= 0:
            if not np.all(np.isin(cc[z], crd[cst[b]:cst[b + 1]])):
                raise _Bad(f"grid {g} cuts coordinates outside block {b}")
            lo, hi = rs[b], rs[b + 1]
            if np.any((rows != -1) & ((rows < lo) | (rows >= hi))):
                raise _Bad(f"grid {g} (block {b}) holds rows outside [{lo}, {hi})")
        elif np.any((rows < -1) | (rows >= R)):
            raise _Bad(f"grid {g} holds rows outside [-1, {R})")


def _cut_runs(a: dict[str, NDArray[Any]]) -> IntArray:
    """(cuts,) for each cut the end of its run: the following cuts of its grid along the same
    coordinate (the lookup bisects a run)."""
    cc, gcs = a["cut_coord"], a["grid_cut_start"]
    run = np.zeros(cc.size, dtype=np.int64)
    for g in range(gcs.size - 1):
        end = int(gcs[g + 1])
        for z in range(int(gcs[g + 1]) - 1, int(gcs[g]) - 1, -1):
            if z + 1 < int(gcs[g + 1]) and cc[z + 1] != cc[z]:
                end = z + 1
            run[z] = end
    return run


class CoefficientTable:
    """A loaded coefficient table (see the module docstring for the interpolation).

    Use :meth:`load`; :meth:`lookup` fills preallocated ``C`` (n, m) [m] and ``L`` (m,) [m]
    without allocating per call; :meth:`lookup_batch` is the vectorised form.

    Parameters
    ----------
    arrays : the table's arrays by name: format 3 (the names of the module docstring's
        blocks and cells: ``theta_nodes``, ``box``, ``block_coords``, ``M``, ``node_grid``,
        ``cell_row``, ...) or, with ``meta["table_format_version"] == 2``, format 2 (converted
        here into one block). Every index array is checked to its last index.
    meta : the table's JSON metadata; ``coordinates`` (``knee_flexion`` among them) and
        ``muscles`` give the orders, ``table_format_version`` the format; the rest (bands,
        build settings, measured error) is kept for :meth:`info`.

    Attributes
    ----------
    meta : the metadata as given.
    coordinates, muscles : the ``n`` coordinate and ``m`` muscle names in table order.
    n, m : number of coordinates and muscles.
    knee_index : index of ``knee_flexion`` in :attr:`coordinates`.
    format_version : ``meta["table_format_version"]`` (2 or 3 for a table from :meth:`load`;
        0 when the metadata gives no integer).
    nr : coefficient rows, ``n + 2`` (the coordinates, then ``knee_tx``, ``knee_ty``).
    K : monomials of a block over every coordinate, ``1 + n + n (n + 1) / 2``.
    P : values per configuration, ``(n + 2) m + m`` (``[C; C_txy; L]``).
    theta_nodes : (N,) the knee nodes [rad] (a breakpoint appears twice).
    knee_range : ``(theta_lo, theta_hi)`` [rad], the tabled knee span.
    ranges : (n, 2) the model's coordinate ranges ``[lo, hi]`` [rad] at build time.
    n_blocks : number of blocks.
    block_coordinates : each block's coordinate indices (sorted).
    block_columns : each block's value indices in ``[C (n*m); s C_txy (2*m); L (m)]``.
    columns : every block's value indices, block after block (the stored values).
    n_expansions : number of tabled cells (expansion centres) over all blocks and nodes.

    Raises
    ------
    ArtefactError : ``reason="corrupted"`` (the message without the file's path, which
        :meth:`load` adds): format-2 or format-3 arrays missing, of the wrong type or shape,
        non-finite, with an index out of range or inconsistent ranges; or ``M`` neither
        float32 nor float64.
    KeyError, ValueError : ``meta`` lacks ``coordinates`` or ``muscles``, or ``knee_flexion``
        is not among the coordinates (a table from :meth:`load` has matched the model's).
    """

    def __init__(self, arrays: dict[str, NDArray[Any]], meta: dict[str, Any]):
        self.meta = meta
        self.coordinates: tuple[str, ...] = tuple(meta["coordinates"])
        self.muscles: tuple[str, ...] = tuple(meta["muscles"])
        self.n = len(self.coordinates)
        self.m = len(self.muscles)
        self.knee_index = self.coordinates.index("knee_flexion")
        n, m = self.n, self.m
        version = meta.get("table_format_version")
        self.format_version = int(version) if isinstance(version, int) else 0
        mode = meta.get("knee_interpolation", "blend")
        if mode not in KNEE_INTERPOLATIONS:
            raise _Bad(f"knee_interpolation {mode!r} is not one of "
                       f"{', '.join(KNEE_INTERPOLATIONS)}")
        self.knee_interpolation: str = mode
        """``"nearest"`` or ``"blend"`` (:data:`KNEE_INTERPOLATIONS`; a table written without
        the key, before limb had the nearest node, is ``"blend"``)."""
        raw = {k: np.asarray(v) for k, v in arrays.items()}
        a = _v2_to_v3(raw, n, m) if version == 2 else raw
        _check_v3(a, n, m)
        a = {k: np.ascontiguousarray(v) for k, v in a.items()}
        self._a = a
        nr = n + 2  # coefficient rows: the coordinates, then knee_tx, knee_ty
        self.nr = nr
        self.K = 1 + n + n * (n + 1) // 2
        """Monomials of a block over every coordinate (each block uses its own subset)."""
        self.P = nr * m + m
        """Values per configuration: ``[C; C_txy; L]`` (the stored ones: :attr:`columns`)."""
        self.theta_nodes = a["theta_nodes"]
        self.knee_range = (float(a["knee_range"][0]), float(a["knee_range"][1]))
        self.ranges = a["ranges"]
        self._N = int(self.theta_nodes.size)
        dth = np.diff(self.theta_nodes)
        inv = np.where(dth > 0, 1.0 / np.where(dth > 0, dth, 1.0), 0.0)
        self._inv = np.concatenate([inv, [0.0]])
        # band boxes as slack vectors: s = B_i + t dB_i - (q, -q) >= 0 on the band coordinates
        self._band = np.array([j for j in range(n) if j != self.knee_index], dtype=np.int64)
        box = a["box"]
        B = np.concatenate([box[:, 1, self._band], -box[:, 0, self._band]], axis=1)
        self._B = np.ascontiguousarray(B)
        self._dB = np.ascontiguousarray(np.diff(B, axis=0, append=B[-1:]))
        cst, crd = a["block_coord_start"], a["block_coords"]
        self.n_blocks = int(cst.size - 1)
        self.block_coordinates: tuple[tuple[int, ...], ...] = tuple(
            tuple(int(j) for j in crd[cst[b]:cst[b + 1]]) for b in range(self.n_blocks))
        """Each block's coordinate indices."""
        cs = a["block_col_start"]
        self.block_columns: tuple[IntArray, ...] = tuple(
            a["columns"][cs[b]:cs[b + 1]] for b in range(self.n_blocks))
        """Each block's value indices in ``[C (n*m); s C_txy (2*m); L (m)]``."""
        self.columns = a["columns"]
        self.n_expansions = int(a["centres"].shape[0])
        if a["M"].dtype not in (np.float32, np.float64):
            raise _Bad(f"M has dtype {a['M'].dtype}; expected float32 or float64")
        self._Mb = [self._block_M(b) for b in range(self.n_blocks)]
        g = group_blocks(self._Mb, [self._monomial_bound(c) for c in self.block_coordinates],
                         list(self.block_columns), nr * m, PRUNE_TOL)
        Kmax = max(1 + len(c) + len(c) * (len(c) + 1) // 2 for c in self.block_coordinates)
        i64 = np.int64
        nblk = self.n_blocks
        blk = np.zeros((nblk, 9), dtype=i64)
        pairs: list[IntArray] = []
        npair = 0
        for b, coords in enumerate(self.block_coordinates):
            pa, pb = block_pairs(len(coords))
            pairs.append(np.stack([pa, pb], axis=1))
            blk[b] = (cst[b], len(coords), npair, pa.size, a["block_row_start"][b],
                      g["b_cg"][b], g["b_cg"][b + 1], g["b_lg"][b], g["b_lg"][b + 1])
            npair += pa.size
        cuts = np.stack([a["cut_coord"], a["cut_stride"], _cut_runs(a)], axis=1).astype(i64)
        grid = np.stack([a["grid_cut_start"], a["grid_cell_start"]], axis=1).astype(i64)
        # the compiled lookup's arrays are the table's own copies (writeable: numba compiles
        # read-only arrays separately)
        self._kernel = TableArrays(
            self.knee_index, self.knee_range[0], self.knee_range[1],
            np.array(self.theta_nodes, dtype=np.float64), np.array(self._inv),
            self._band.copy(), self._B, self._dB, blk, crd.astype(i64),
            np.ascontiguousarray(np.concatenate(pairs).astype(i64).reshape(-1, 2)),
            a["node_grid"].astype(i64), np.ascontiguousarray(grid),
            np.ascontiguousarray(cuts.reshape(-1, 3)),
            np.array(a["cut_value"], dtype=np.float64), a["cell_row"].astype(i64),
            np.array(a["centres"], dtype=np.float64), g["Mg"], g["gdest"], g["grp"],
            g["gmono"], KNEE_TRANSLATION_SCALE, int(self.knee_interpolation == "blend"), Kmax,
            int(g["gdest"].size), n, m)
        self._k_w = np.empty(max(Kmax, 1))
        self._k_d = np.empty(n)
        self._k_buf = np.empty(max(int(g["gdest"].size), 1))
        self._k_C = np.empty((n, m))
        self._k_L = np.empty(m)
        self._k_T = np.empty((2, m))

    def _block_M(self, b: int) -> NDArray[Any]:
        """Block ``b``'s stored coefficients (rows, K_b, P_b) (a view)."""
        a = self._a
        s = len(self.block_coordinates[b])
        Kb = 1 + s + s * (s + 1) // 2
        R = int(a["block_row_start"][b + 1] - a["block_row_start"][b])
        lo, hi = int(a["block_M_start"][b]), int(a["block_M_start"][b + 1])
        return a["M"][lo:hi].reshape(R, Kb, self.block_columns[b].size)

    def arrays(self) -> TableArrays:
        """The compiled lookup's constants.

        Returns
        -------
        :class:`TableArrays` : the arrays :func:`lookup_kernel` takes after ``q`` (shared with
            this table, built once at load: do not write to them).
        """
        return self._kernel

    def _monomial_bound(self, coords: tuple[int, ...]) -> FloatArray:
        """(K_b,) an upper bound of each of a block's monomials ``|w_k(d)|`` in the band:
        ``|d_j|`` at most the widest node box along ``j`` (the knee: the widest node
        spacing)."""
        box = self._a["box"]
        dmax = np.max(box[:, 1, :] - box[:, 0, :], axis=0).astype(float)
        dmax[self.knee_index] = float(np.max(np.diff(self.theta_nodes)))
        dmax = np.maximum(dmax, 0.0)[list(coords)]
        pa, pb = block_pairs(len(coords))
        return np.concatenate([[1.0], dmax, dmax[pa] * dmax[pb]])

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, path: str | os.PathLike[str], model: LimbModel) -> CoefficientTable:
        """Load and check a table for ``model`` once (formats :data:`READABLE_FORMATS`).

        Parameters
        ----------
        path : the table file (``.npz`` or ``.json`` artefact of kind :data:`TABLE_KIND`).
        model : the limb the table must match (:func:`model_identity`: URDF, muscle set,
            four-bar, coordinate and muscle orders, locked coordinates).

        Returns
        -------
        :class:`CoefficientTable` : the loaded table, its index arrays checked.

        Raises
        ------
        ArtefactError : with ``reason`` ``missing``, ``truncated``, ``corrupted`` (also an
            unreadable file, an inconsistent index array or arrays the reader cannot use),
            ``version`` (an artefact format or a table format this limb does not read),
            ``mismatch`` (another kind of artefact) or ``stale`` (built for another URDF,
            muscle set, four-bar, coordinate/muscle order or locked coordinates); each message
            names the file and ends with a rebuild hint (:func:`rebuild_hint`).
        """
        hint = rebuild_hint(path)
        try:
            art = load_artefact(path, TABLE_KIND, expect=model_identity(model),
                                rebuild_hint=hint)
        except ArtefactError as exc:
            if exc.reason == "stale":
                _another_model(path, model)
            raise
        where = f"{TABLE_KIND} artefact '{path}'"
        version = art.meta.get("table_format_version")
        if version not in READABLE_FORMATS:
            raise ArtefactError(
                f"{where} has table format {version!r}; this limb reads formats "
                f"{', '.join(str(v) for v in READABLE_FORMATS)}; {hint}", "version")
        try:
            return cls.from_artefact(art)
        except _Bad as exc:
            raise ArtefactError(f"{where} is corrupted ({exc.detail}); {hint}",
                                "corrupted") from None
        except (KeyError, ValueError, TypeError, IndexError) as exc:
            raise ArtefactError(f"{where} is corrupted ({type(exc).__name__}: {exc}); {hint}",
                                "corrupted") from None

    @classmethod
    def from_artefact(cls, art: Artefact) -> CoefficientTable:
        """A table from an already loaded and checked artefact.

        Parameters
        ----------
        art : a coefficient-table :class:`~limb.artefact.Artefact` whose identity and format
            the caller has checked (:meth:`load` does).

        Returns
        -------
        :class:`CoefficientTable` : the table.

        Raises
        ------
        ArtefactError : ``reason="corrupted"``, from the constructor: inconsistent arrays (the
            message does not name the file; :meth:`load` adds it).
        """
        return cls(dict(art.arrays), dict(art.meta))

    # ------------------------------------------------------------------ streaming
    def _check_q(self, q: ArrayLike) -> FloatArray:
        qa = np.ascontiguousarray(q, dtype=float)
        if qa.shape != (self.n,):
            raise InputError(f"q must have shape ({self.n},) for coordinates "
                             f"{', '.join(self.coordinates)}; got shape {qa.shape}")
        return qa

    def in_band(self, q: ArrayLike) -> bool:
        """Whether ``q`` is inside the tabled band (the box test and every block's cell
        tabled at the knee node(s) the lookup uses; see the module docstring's band
        membership).

        Parameters
        ----------
        q : (n,) coordinates [rad] in :attr:`coordinates` order.

        Returns
        -------
        bool : ``True`` when :meth:`lookup` serves ``q``; ``False`` out of band or with a
            non-finite entry.

        Raises
        ------
        InputError : ``q`` is not of shape (n,).
        """
        return bool(lookup_kernel(  # type: ignore[call-arg]
            self._check_q(q), *self._kernel.args(), self.n * self.m, self._k_C.reshape(-1),
            self._k_T.reshape(-1), self._k_L, self._k_w, self._k_d, self._k_buf, False))

    def lookup(self, q: FloatArray, out_C: FloatArray, out_L: FloatArray,
               out_T: FloatArray | None = None) -> bool:
        """Fill ``out_C`` (n, m) [m], ``out_L`` (m,) [m] and, if given, ``out_T`` (2, m) [-]
        (the knee-translation coefficients ``C_txy``) at ``q`` (n,) [rad] in place (compiled,
        no allocation).

        Nothing is checked (the streaming path): ``q`` must be a float64 (n,) array, the
        outputs C-contiguous float64 arrays (a strided ``out_C`` or ``out_T`` is reshaped
        into a copy, which is filled instead of the caller's array).

        Parameters
        ----------
        q : (n,) coordinates [rad] in :attr:`coordinates` order.
        out_C : (n, m) filled with the moment-arm coefficients ``C`` [m].
        out_L : (m,) filled with the muscle-tendon lengths ``L`` [m].
        out_T : (2, m) filled with ``C_txy`` [-] (rows ``knee_tx``, ``knee_ty``); ``None``:
            computed into an internal buffer and not returned.

        Returns
        -------
        bool : ``True`` when the outputs were filled; ``False`` (outputs untouched) when ``q``
            is out of band or not finite: the caller then computes them directly.
        """
        T = self._k_T if out_T is None else out_T
        return bool(lookup_kernel(  # type: ignore[call-arg]
            q, *self._kernel.args(), self.n * self.m, out_C.reshape(-1), T.reshape(-1), out_L,
            self._k_w, self._k_d, self._k_buf))

    def lookup_reference(self, q: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray] | None:
        """The module docstring's formula in numpy on the stored (ungrouped, unpruned)
        expansions. Slow; the oracle of the compiled lookup's tests.

        Parameters
        ----------
        q : (n,) coordinates [rad] in :attr:`coordinates` order.

        Returns
        -------
        tuple or None : ``(C, L, C_txy)``: ``C`` (n, m) [m], ``L`` (m,) [m], ``C_txy``
            (2, m) [-] at ``q``; ``None`` when ``q`` is out of band or not finite.

        Raises
        ------
        InputError : ``q`` is not of shape (n,).
        """
        qa = self._check_q(q)
        a = self._a
        kn = self.knee_index
        th = qa[kn]
        lo, hi = self.knee_range
        if not (np.all(np.isfinite(qa)) and lo <= th <= hi):
            return None
        i = int(np.clip(np.searchsorted(self.theta_nodes, th, side="right") - 1, 0,
                        self._N - 2))
        t = (th - self.theta_nodes[i]) * self._inv[i]
        blend = self.knee_interpolation == "blend"
        nodes = (i, i + 1) if blend else ((i,) if t < 0.5 else (i + 1,))
        s = self._B[i] + t * self._dB[i]
        qb = qa[self._band]
        nb = self._band.size
        if not (np.all(s[:nb] >= qb) and np.all(s[nb:] >= -qb)):
            return None
        n, m = self.n, self.m
        vals = np.zeros(self.P)
        for b, coords in enumerate(self.block_coordinates):
            rows = []
            for k in nodes:
                g = int(a["node_grid"][b, k])
                if g < 0:
                    return None
                idx = 0
                for z in range(int(a["grid_cut_start"][g]), int(a["grid_cut_start"][g + 1])):
                    if qa[a["cut_coord"][z]] >= a["cut_value"][z]:
                        idx += int(a["cut_stride"][z])
                r = int(a["cell_row"][a["grid_cell_start"][g] + idx])
                if r < 0:
                    return None
                rows.append(r)
            pa, pb = block_pairs(len(coords))
            r0 = int(a["block_row_start"][b])
            acc = np.zeros(self.block_columns[b].size)
            for r, wt in ((rows[0], 1.0 - t), (rows[1], t)) if rows[0] != rows[-1] else (
                    (rows[0], 1.0),):
                d = (qa - a["centres"][r])[list(coords)]
                w = np.concatenate([[1.0], d, d[pa] * d[pb]])
                acc += wt * (w @ self._Mb[b][r - r0].astype(float))
            vals[self.block_columns[b]] = acc
        nm = n * m
        return (vals[:nm].reshape(n, m), vals[nm + 2 * m:],
                vals[nm:nm + 2 * m].reshape(2, m) / KNEE_TRANSLATION_SCALE)

    # ------------------------------------------------------------------ batch
    def in_band_batch(self, Q: ArrayLike) -> NDArray[np.bool_]:
        """Vectorised :meth:`in_band` (compiled, parallel over samples).

        Parameters
        ----------
        Q : (N, n) configurations [rad], one per row, in :attr:`coordinates` order.

        Returns
        -------
        (N,) bool array : whether each row is in band (``False`` for a non-finite row).

        Raises
        ------
        InputError : ``Q`` is not of shape (N, n).
        """
        Qa = self._check_batch(Q)
        N = Qa.shape[0]
        C = np.empty((N, self.n * self.m))
        T = np.empty((N, 2 * self.m))
        L = np.empty((N, self.m))
        ok = np.empty(N, dtype=np.bool_)
        _lookup_batch_kernel(  # type: ignore[call-arg]
            np.ascontiguousarray(Qa), *self._kernel.args(), self.n * self.m, C, T, L, ok, False)
        return ok

    def _check_batch(self, Q: ArrayLike) -> FloatArray:
        Qa = np.asarray(Q, dtype=float)
        if Qa.ndim != 2 or Qa.shape[1] != self.n:
            raise InputError(
                f"Q must have shape (N, {self.n}) for coordinates {', '.join(self.coordinates)}; "
                f"got shape {Qa.shape}"
            )
        return Qa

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
        """Vectorised lookup over ``Q`` (N, n) [rad] (compiled, parallel over samples).

        Rows out of band (or not finite) are NaN in every output: compute them directly.

        Parameters
        ----------
        Q : (N, n) configurations [rad], one per row, in :attr:`coordinates` order.
        out_C : (N, n, m) C-contiguous float64, filled with ``C`` [m] instead of allocating.
        out_L : (N, m) C-contiguous float64, filled with ``L`` [m] instead of allocating.
        chunk : kept for compatibility (unused).
        with_knee_translation : also return ``C_txy``.
        with_lengths : ``False``: the lengths are not evaluated (the force estimation does not
            need them); ``L``'s in-band rows are then left unset (its out-of-band rows are
            still NaN).

        Returns
        -------
        tuple : ``(C, L, in_band)``: ``C`` (N, n, m) [m], ``L`` (N, m) [m] and ``in_band``
            (N,) bool; with ``with_knee_translation`` ``(C, L, C_txy, in_band)`` with
            ``C_txy`` (N, 2, m) [-]. ``C`` and ``L`` are ``out_C`` and ``out_L`` when given.

        Raises
        ------
        InputError : ``Q`` is not of shape (N, n), or ``out_C``/``out_L`` are not of shapes
            (N, n, m) and (N, m).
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
            np.ascontiguousarray(Q), *self._kernel.args(), self.n * self.m, C.reshape(N, n * m),
            T.reshape(N, 2 * m), L, ok, with_lengths)
        if with_knee_translation:
            return C, L, T, ok
        return C, L, ok

    # ------------------------------------------------------------------ sampling
    def sample_in_band(self, rng: np.random.Generator, size: int) -> FloatArray:
        """Random configurations inside the band: knee uniform over the knee span, each
        other coordinate uniform in its interpolated node box, rejected unless in band (its
        cells tabled; the box of a band union is the hull of its members).

        Parameters
        ----------
        rng : the generator the configurations are drawn from.
        size : number of configurations.

        Returns
        -------
        (size, n) array : the configurations [rad], each :meth:`in_band`.

        Raises
        ------
        InputError : ``internal``: more than 1000 rounds of rejection sampling did not gather
            ``size`` in-band configurations (a band whose tabled cells fill almost none of its
            box).
        """
        out = np.empty((0, self.n))
        lo, hi = self.knee_range
        band = self._band
        nb = band.size
        tries = 0
        while out.shape[0] < size:
            k = max(4 * (size - out.shape[0]), 64)
            th = rng.uniform(lo, hi, k)
            i = np.clip(np.searchsorted(self.theta_nodes, th, side="right") - 1, 0, self._N - 2)
            t = (th - self.theta_nodes[i]) * self._inv[i]
            s = self._B[i] + t[:, None] * self._dB[i]
            Q = np.empty((k, self.n))
            Q[:, self.knee_index] = th
            with np.errstate(invalid="ignore"):
                Q[:, band] = rng.uniform(-s[:, nb:], np.maximum(s[:, :nb], -s[:, nb:]))
            out = np.concatenate([out, Q[self.in_band_batch(Q)]])
            tries += 1
            if tries > 1000:
                raise InputError("internal: the band is too sparse to sample")
        return out[:size]

    def info(self) -> str:
        """A human-readable summary of the table (orders, band, blocks, hashes, errors).

        Returns
        -------
        str : lines: format and limb version; coordinates and muscles; knee span [deg],
            nodes, expansions, stored values and coefficient size; the knee interpolation
            (:attr:`knee_interpolation`); one line per block; one per
            band member (or the fDOF source); the URDF and muscle-set hashes; the measured
            interpolation error [mm] and the build time, when the metadata has them.
        """
        meta = self.meta
        lo, hi = self.knee_range
        a = self._a
        lines = [
            f"coefficient table, format {meta.get('table_format_version')}, limb "
            f"{meta.get('limb_version', '?')}",
            f"coordinates ({self.n}): {', '.join(self.coordinates)}",
            f"muscles ({self.m}): {', '.join(self.muscles)}",
            f"knee span [{math.degrees(lo):.2f}, {math.degrees(hi):.2f}] deg, "
            f"{self._N} nodes, {self.n_expansions} expansions in {self.n_blocks} block"
            f"{'s' if self.n_blocks > 1 else ''}, {self.columns.size} of {self.P} values "
            f"stored, {a['M'].nbytes / 1e6:.1f} MB of {a['M'].dtype} coefficients",
            "knee interpolation: " + ("the two-node blend (1 - t) T_i + t T_i+1"
                                      if self.knee_interpolation == "blend"
                                      else "the nearest node's expansion"),
        ]
        bstats = meta.get("grid", {}).get("blocks", {})
        for b, coords in enumerate(self.block_coordinates):
            s = len(coords)
            R = int(a["block_row_start"][b + 1] - a["block_row_start"][b])
            mus = bstats.get(str(b), {}).get("muscles")
            shared = bool(np.unique(a["node_grid"][b][a["node_grid"][b] >= 0]).size <= 1)
            lines.append(
                f"  block {b}: {', '.join(self.coordinates[j] for j in coords) or '-'}"
                f"{' (knee-independent: one grid)' if shared and self.knee_index not in coords else ''}"  # noqa: E501
                f"; {len(mus) if mus else '?'} muscles, {self.block_columns[b].size} values, "
                f"K={1 + s + s * (s + 1) // 2} monomials, {R} expansions")
        band = meta.get("bands")
        if band:
            for d in band:
                src = d.get("source", "?")
                if d.get("format") == "limb-fdof":
                    hw = d.get("half_width", [])
                    lines.append(f"band {src} (mean +- half-width): half-widths [deg] " + ", ".join(
                        f"{c}={math.degrees(hw[j] or 0.0):.2f}"
                        for j, c in enumerate(self.coordinates) if j != self.knee_index
                        and j < len(hw)))
                else:
                    kr = d.get("knee_range", [math.nan, math.nan])
                    lines.append(f"band {src} ({d.get('format', '?')}), knee "
                                 f"[{math.degrees(kr[0]):.1f}, {math.degrees(kr[1]):.1f}] deg")
        else:
            lines.append(f"fDOF source: {meta.get('fdof', {}).get('source', '?')}")
        lines.append(f"URDF sha256 {meta.get('urdf_sha256', '?')[:16]}..., muscle set sha256 "
                     f"{meta.get('muscle_set_sha256', '?')[:16]}...")
        err = meta.get("interpolation_error")
        if err:
            lines.append(
                f"measured at {err['n']} random in-band configurations (seed {err['seed']}): "
                f"moment arm max {err['C_max_mm']:.4f} mm, RMS {err['C_rms_mm']:.4f} mm; "
                f"length max {err['L_max_mm']:.4f} mm, RMS {err['L_rms_mm']:.4f} mm"
            )
        bs = meta.get("build_seconds")
        if bs is not None:
            procs = meta.get("build_processes")
            lines.append(f"build time {bs:.1f} s"
                         f"{f' on {procs} processes' if procs else ''}, settings "
                         f"{meta.get('settings')}")
        return "\n".join(lines)


def group_blocks(Ms: list[NDArray[Any]], bounds: list[FloatArray], columns: list[IntArray],
                 nvc: int, tol: float) -> dict[str, Any]:
    """The blocks' expansion coefficients regrouped for the compiled lookup.

    Block ``b``'s ``Ms[b]`` (rows, K_b, P_b) for its value indices ``columns[b]``: entry
    ``(k, c)`` is kept when ``max_rows |M[:, k, c]| * bounds[b][k] > tol`` [m] (the constant
    term always); the columns with the same kept monomials form a group. The groups come in
    the order: every block's coefficient groups (value index ``< nvc``), then every block's
    length groups. Returns ``Mg`` (flat float32: group ``g``'s (rows_b, K_g, P_g) at
    ``goff[g]``), ``gdest`` (P,) each position's value index, ``gstart`` (G+1,) the groups'
    position ranges, ``gmono`` (G, K) their monomials (first ``gnmono[g]`` valid), ``gnmono``,
    ``goff``, the last three as ``grp`` (G+1, 3) ``[gstart, gnmono, goff]``, and
    ``b_cg``/``b_lg`` (nblk+1,) the ranges of block ``b``'s coefficient and length groups."""
    nblk = len(Ms)
    Kmax = max((M.shape[1] for M in Ms), default=1)
    per: list[tuple[list[list[int]], list[list[int]], list[list[int]], list[list[int]]]] = []
    for M, bound, cols in zip(Ms, bounds, columns, strict=True):
        R, K, P = M.shape
        peak = np.abs(M).max(axis=0) if R else np.zeros((K, P))
        keep = (peak * bound[:, None]) > tol
        keep[0, :] = True
        groups: dict[tuple[bool, tuple[int, ...]], list[int]] = {}
        for c in range(P):
            groups.setdefault((bool(cols[c] >= nvc), tuple(np.flatnonzero(keep[:, c]).tolist())),
                              []).append(c)
        coef = sorted((k for k in groups if not k[0]), key=lambda k: -len(groups[k]))
        leng = sorted((k for k in groups if k[0]), key=lambda k: -len(groups[k]))
        per.append(([groups[k] for k in coef], [list(k[1]) for k in coef],
                    [groups[k] for k in leng], [list(k[1]) for k in leng]))
    gdest: list[int] = []
    gstart = [0]
    gmono: list[list[int]] = []
    goff: list[int] = []
    parts: list[NDArray[np.float32]] = []
    off = 0
    b_cg: list[int] = [0]
    b_lg: list[int] = []
    for phase in (0, 1):
        for b in range(nblk):
            cl, ml = (per[b][0], per[b][1]) if phase == 0 else (per[b][2], per[b][3])
            for cols_g, mono in zip(cl, ml, strict=True):
                gdest.extend(int(columns[b][c]) for c in cols_g)
                gstart.append(len(gdest))
                gmono.append(mono)
                goff.append(off)
                blk = np.ascontiguousarray(Ms[b][:, mono][:, :, cols_g], dtype=np.float32)
                parts.append(blk.ravel())
                off += blk.size
            (b_cg if phase == 0 else b_lg).append(len(gmono))
        if phase == 0:
            b_lg.append(len(gmono))
    G = len(gmono)
    gm = np.full((G, Kmax), -1, dtype=np.int64)
    for g, mono in enumerate(gmono):
        gm[g, :len(mono)] = mono
    grp = np.zeros((G + 1, 3), dtype=np.int64)
    grp[:, 0] = gstart
    grp[:G, 1] = [len(x) for x in gmono]
    grp[:G, 2] = goff
    return {
        "Mg": np.concatenate(parts).astype(np.float32) if parts else np.zeros(1, np.float32),
        "grp": grp,
        "gdest": np.array(gdest, dtype=np.int64),
        "gstart": np.array(gstart, dtype=np.int64),
        "gmono": gm,
        "gnmono": np.array([len(x) for x in gmono], dtype=np.int64),
        "goff": np.array(goff, dtype=np.int64),
        "b_cg": np.array(b_cg, dtype=np.int64),
        "b_lg": np.array(b_lg, dtype=np.int64),
    }


_jit = kernel_jit()
_jit_inline = kernel_jit(inline=True)


@_jit_inline
def _cell(q, g, grid, cuts, cut_value, cell_row):  # type: ignore[no-untyped-def]
    """The row of ``q``'s cell in grid ``g`` (-1: not tabled): per coordinate the number of
    its cuts at or below ``q`` (bisected), times its stride."""
    idx = 0
    z = grid[g, 0]
    end = grid[g + 1, 0]
    while z < end:
        e = cuts[z, 2]
        v = q[cuts[z, 0]]
        lo, hi = z, e
        while lo < hi:  # first cut of the run above v
            mid = (lo + hi) // 2
            if cut_value[mid] <= v:
                lo = mid + 1
            else:
                hi = mid
        idx += (lo - z) * cuts[z, 1]
        z = e
    return cell_row[grid[g, 1] + idx]


@_jit_inline
def _accumulate(ga, gb, r, rb, w, buf, Mg, grp, gmono, fresh):  # type: ignore[no-untyped-def]
    """``buf[group positions] += w[monomials] @ M_g[row]`` for the groups ``ga:gb`` (with
    ``fresh``: ``=``, the first side of a block, so ``buf`` needs no zeroing), four monomials
    per pass over the positions (``(w_a M_a + w_b M_b) + (w_c M_c + w_d M_d)``: a quarter of
    the loads and stores of ``buf``; the sum's order changes its last bit only). The four
    products and their sum are float32, as ``M_g`` is (8 lanes per AVX2 instruction instead
    of 4, no conversion per coefficient: ~0.25 us of a 2.9 us closed-form tick on the
    development VM), added to ``buf`` in float64: a pass rounds at about 1e-6 of its largest
    term at worst (the weight's conversion, four products, three sums at 6e-8 each), so under
    1e-7 m on a moment arm (<= 0.1 m) and under 5e-7 m on a length (<= 0.5 m; its float32
    coefficient alone is 3e-8 m off), against the table's 0.1 mm."""
    for g in range(ga, gb):
        c0 = grp[g, 0]
        Pg = grp[g + 1, 0] - c0
        Kg = grp[g, 1]
        base = grp[g, 2] + (r - rb) * Kg * Pg
        bg = buf[c0:c0 + Pg]
        kk = 0
        if fresh:  # the first pass writes (every group keeps its constant term: Kg >= 1)
            if Kg >= 4:
                wa, wb = np.float32(w[gmono[g, 0]]), np.float32(w[gmono[g, 1]])
                wc, wd = np.float32(w[gmono[g, 2]]), np.float32(w[gmono[g, 3]])
                Ma = Mg[base:base + Pg]
                Mb = Mg[base + Pg:base + 2 * Pg]
                Mc = Mg[base + 2 * Pg:base + 3 * Pg]
                Md = Mg[base + 3 * Pg:base + 4 * Pg]
                for c in range(Pg):
                    bg[c] = np.float64((wa * Ma[c] + wb * Mb[c]) + (wc * Mc[c] + wd * Md[c]))
                kk = 4
            else:
                wk = w[gmono[g, 0]]
                Mk = Mg[base:base + Pg]
                for c in range(Pg):
                    bg[c] = wk * Mk[c]
                kk = 1
        while kk + 3 < Kg:
            wa, wb = np.float32(w[gmono[g, kk]]), np.float32(w[gmono[g, kk + 1]])
            wc, wd = np.float32(w[gmono[g, kk + 2]]), np.float32(w[gmono[g, kk + 3]])
            o = base + kk * Pg
            Ma = Mg[o:o + Pg]
            Mb = Mg[o + Pg:o + 2 * Pg]
            Mc = Mg[o + 2 * Pg:o + 3 * Pg]
            Md = Mg[o + 3 * Pg:o + 4 * Pg]
            for c in range(Pg):
                bg[c] += np.float64((wa * Ma[c] + wb * Mb[c]) + (wc * Mc[c] + wd * Md[c]))
            kk += 4
        while kk < Kg:
            wk = w[gmono[g, kk]]
            o = base + kk * Pg
            Mk = Mg[o:o + Pg]
            for c in range(Pg):
                bg[c] += wk * Mk[c]
            kk += 1


@_jit_inline
def lookup_kernel(q, kn, klo, khi, nodes, inv, band, B, dB, blk, b_coords, b_pairs,  # type: ignore[no-untyped-def]  # noqa: E501
                  node_grid, grid, cuts, cut_value, cell_row, centres, Mg, gdest, grp, gmono,
                  scale, blend, nm, outC, outT, outL, w, d, buf, lengths=True):
    """One lookup (see the module documentation); False if out of band or not finite.
    Without ``lengths`` only the coefficient columns are evaluated (``outL`` untouched).
    The coefficients are grouped as :func:`group_blocks` returns them. ``blend`` 1: the
    two-node blend; 0: the nearest node's expansion alone (one cell and one product per
    block: ~0.4 us less per tick on the shipped limb)."""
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
    nblk = blk.shape[0]
    near = i if t < 0.5 else i + 1
    for b in range(nblk):
        if blend:
            g0 = node_grid[b, i]
            g1 = node_grid[b, i + 1]
        else:  # (a knee-independent block has the same grid at every node)
            g0 = g1 = node_grid[b, near]
        if g0 < 0 or g1 < 0:
            return False
        r0 = _cell(q, g0, grid, cuts, cut_value, cell_row)
        if r0 < 0:
            return False
        r1 = r0 if g1 == g0 else _cell(q, g1, grid, cuts, cut_value, cell_row)
        if r1 < 0:
            return False
        c0, s, p0, npr, rb = blk[b, 0], blk[b, 1], blk[b, 2], blk[b, 3], blk[b, 4]
        ca, cb, la, lb = blk[b, 5], blk[b, 6], blk[b, 7], blk[b, 8]
        same = r0 == r1
        fresh = True  # no side summed yet (a side of weight 0 is skipped)
        for side in range(1 if same else 2):
            if same:
                r, wt = r0, 1.0
            elif side == 0:
                r, wt = r0, 1.0 - t
            else:
                r, wt = r1, t
            if wt == 0.0:
                continue
            for k in range(s):
                j = b_coords[c0 + k]
                d[k] = q[j] - centres[r, j]
            w[0] = wt
            for k in range(s):
                w[1 + k] = wt * d[k]
            for p in range(npr):
                w[1 + s + p] = wt * d[b_pairs[p0 + p, 0]] * d[b_pairs[p0 + p, 1]]
            _accumulate(ca, cb, r, rb, w, buf, Mg, grp, gmono, fresh)
            if lengths:
                _accumulate(la, lb, r, rb, w, buf, Mg, grp, gmono, fresh)
            fresh = False
    for c in range(outC.shape[0]):
        outC[c] = 0.0
    for c in range(outT.shape[0]):
        outT[c] = 0.0
    nT = nm + outT.shape[0]
    pc = grp[blk[nblk - 1, 6], 0] if nblk else 0
    for pos in range(pc):
        v = gdest[pos]
        if v < nm:
            outC[v] = buf[pos]
        else:
            outT[v - nm] = buf[pos] / scale
    if lengths:
        for pos in range(pc, grp[grp.shape[0] - 1, 0]):
            outL[gdest[pos] - nT] = buf[pos]
    return True


@numba.njit(cache=True, nogil=True, parallel=True)
def _lookup_batch_kernel(Q, kn, klo, khi, nodes, inv, band, B, dB, blk, b_coords, b_pairs,  # type: ignore[no-untyped-def]  # noqa: E501
                         node_grid, grid, cuts, cut_value, cell_row, centres, Mg, gdest, grp,
                         gmono, scale, blend, nm, C, T, L, ok, lengths):
    N, n = Q.shape
    K = max(gmono.shape[1], 1)
    P = max(gdest.shape[0], 1)
    for s in numba.prange(N):
        w = np.empty(K)
        d = np.empty(n)
        buf = np.empty(P)
        good = lookup_kernel(Q[s], kn, klo, khi, nodes, inv, band, B, dB, blk, b_coords,
                             b_pairs, node_grid, grid, cuts, cut_value, cell_row, centres, Mg,
                             gdest, grp, gmono, scale, blend, nm, C[s], T[s], L[s], w, d, buf,
                             lengths)
        ok[s] = good
        if not good:
            for c in range(C.shape[1]):
                C[s, c] = np.nan
            for c in range(T.shape[1]):
                T[s, c] = np.nan
            for c in range(L.shape[1]):
                L[s, c] = np.nan
