"""Build the offline coefficient table over a band (``limb tables build``).

What is tabled and how it is interpolated is documented in :mod:`online.table` (the reader,
format 3). In short: nodes in knee flexion at most ``h`` apart (default 3 % of the knee span;
the paper uses 1 %) with extra nodes on both sides of every geometric breakpoint; the value
columns (entries of ``C``, ``C_txy`` and ``L``) are split into *blocks* of muscles that depend
on the same coordinates; at each node each block's box (its own coordinates only) is cut into
cells and each cell holds the second-order Taylor expansion of the block's columns in the
block's coordinates about its middle.

Blocks
    A muscle's *support* is the set of coordinates ``j`` with ``C[j, k]`` not structurally zero
    (``|C| > 1e-10 m`` at any of 16 random configurations of the model's range; the knee also
    when its ``C_txy`` entries are not zero). ``L_k`` and every column of muscle ``k`` depend
    on its support only (``d C_jk / d q_i = d C_ik / d q_j = 0`` when ``C_ik`` vanishes
    identically), so the muscles with the same support form one block and need no cell cuts
    along other coordinates. For the shipped gait2392 limb: hip-only (20 muscles), hip and knee
    (7), knee-only (4), knee and ankle (2), ankle-only (10). A block without the knee in its
    support is *knee-independent*: one cell grid serves every knee node (the same rows).

Bands
    The table covers the union of the band's members (:mod:`offline_tables.band`): a member's
    box at node ``i`` is its box at ``theta_i`` (clamped into its knee range, for the nodes next
    to it), clipped to the model's ranges and widened so that the linear interpolation of the
    node boxes contains the member's box at every knee angle between the nodes (checked at 32
    angles per interval and at the member's kinks; zero for a linear band like the generic
    squat). Node ``i``'s grid of a block covers the hull of the members' boxes at nodes
    ``i - 1, i, i + 1`` on the block's coordinates; only the cells that meet one of them are
    tabled (the others are marked -1: out of band).

Cells
    At node ``i`` a block's box is cut at the other coordinates' breakpoints inside it and into
    ``S_j`` (odd) equal slices along each of its coordinates ``j``: per member box,
    ``S_j = (e_j / axis_tolerance)^(1/3)`` from the error ``e_j`` of one expansion about the
    member box's middle at its edges along ``j`` (the error of a second-order expansion grows
    with the cube of the distance), turned into a cell width and divided into the grid's
    width. Then every tabled cell is checked against direct computation at one random corner
    (every corner in a block of at most ``corner_dims`` coordinates; with the knee half a knee
    step away: the edge of the nearest node's domain, and the largest offset of the two-node
    blend's error) and at ``probes`` random
    points; while the worst error exceeds ``node_tolerance``, the
    coordinate whose offset contributes most to it gets more slices (``refinements`` times).

Derivatives
    By finite differences of the direct ``C``, with step ``h_fd`` (default 1e-3 rad), never
    across a breakpoint: central 3-point stencils ``f_j = (f(+h) - f(-h)) / 2h``,
    ``f_jj = (f(+h) - 2 f(0) + f(-h)) / h^2``, one-sided ``f_j = (-3 f(0) + 4 f(h) - f(2h)) / 2h``,
    ``f_jj = (f(0) - 2 f(h) + f(2h)) / h^2`` next to a breakpoint (``h`` shrunk to a third of the
    piece when the piece is shorter than ``2 h``), and mixed ``f_jk`` as the tensor product of
    the two first-derivative stencils. ``L`` uses the exact relations ``dL/dq = -C`` and
    ``d2L/dq_j dq_k = -(dC_j/dq_k + dC_k/dq_j) / 2``. The direct ``C`` is the compiled geometry
    (:class:`online.geometry.CompiledGeometry`, ~7 us) when the paths have no wrapping, else
    :meth:`limb.paths.MusclePaths.at` (Pinocchio, ~100 us).

Parallel build
    Each (block, knee node) grid, and each knee-independent block's one grid, is a job. With
    ``jobs > 1`` they run in that many worker processes (``python -m offline_tables.table``,
    fed over pipes with JSON and ``numpy.lib.format`` arrays, no pickle; each rebuilds the
    model from its folder and checks its identity); the result does not depend on ``jobs``
    (each job seeds its own generator from ``seed`` and its place; results are assembled in
    job order), so a parallel build equals the serial one bit for bit. Progress: one line per
    10 % of the jobs with the elapsed and the estimated remaining time, flushed, so that it
    shows in a log.

Accuracy check
    After the build, ``check_points`` configurations drawn uniformly in the band (seeded) are
    looked up and compared with :meth:`limb.paths.MusclePaths.at` (Pinocchio); the maximum and
    RMS moment-arm (entries of ``C``) and length errors [mm] are stored in the table's
    ``meta["interpolation_error"]``.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from limb import __version__ as LIMB_VERSION
from limb.artefact import check_artefact_path, save_artefact
from limb.conventions import FROM_OPENSIM, MAIN_COORDINATE
from limb.errors import InputError
from limb.model import LimbModel
from limb.paths import COND_TOL, MusclePaths
from offline_tables.band import Band, BandUnion, band_members, default_band
from online.table import (
    KNEE_INTERPOLATIONS,
    KNEE_TRANSLATION_SCALE,
    TABLE_FORMAT_VERSION,
    TABLE_KIND,
    CoefficientTable,
    block_pairs,
    model_identity,
)

__all__ = ["BuildReport", "BuildSettings", "breakpoints", "build_table", "measure_error",
           "structural_blocks"]

FloatArray = NDArray[np.float64]
Direct = Callable[[FloatArray], tuple[FloatArray, FloatArray]]
Progress = Callable[[str], None]
_NODE_EPS = 1e-7
"""Offset [rad] of a breakpoint node's expansion centre into its own piece."""
_CELL_EPS = 1e-6
"""Distance [rad] kept from a switch when probing the error of an expansion."""
_ZERO_C = 1e-10
"""An entry of C below this everywhere [m] is structurally zero and not stored."""
_AUTO_PARALLEL = 128
"""With ``jobs=None`` a build of at least this many grids runs in ``os.cpu_count()`` worker
processes, a smaller one in this process."""
_CHORD_SAMPLES = 32
"""Knee angles per node interval at which a member's box is compared with the chord."""


@dataclass(frozen=True)
class BuildSettings:
    """Table build settings.

    Attributes
    ----------
    knee_step : largest knee step ``h`` [rad], in (0, 1); ``None``: ``knee_step_fraction`` of
        the tabled knee span (the band's knee range clipped to the model's).
    knee_step_fraction : step as a fraction of the knee span, in (0, 0.5] (default 0.03; the
        paper uses 1 %, but the expansions are second order in the knee too).
    fd_step : finite-difference step ``h_fd`` [rad], in [1e-6, 1e-2].
    check_points : random in-band configurations for the accuracy check (0: skip), >= 0.
    seed : seed of the accuracy check's and the probes' generators.
    axis_tolerance : per-axis moment-arm error budget [m] that sets the first subdivision
        ``S_j`` (see the module docstring), >= 0. 0: no first subdivision (the cuts at the
        breakpoints and the probes' refinements remain).
    max_subdivisions : bound of ``S_j`` per grid and coordinate, >= 1; ``S_j`` is odd, so an
        even bound is reached as the next odd number (97 for the default 96).
    node_tolerance : the largest error [m] a grid's probes may show before the coordinate that
        contributes most gets more slices (at most ``refinements`` times).
    probes : random probe points per grid, besides the corners of every tabled cell (all of
        them or one, ``corner_dims``), >= 0 (with ``refinements`` also 0 nothing is probed).
    corner_dims : in a block of at most this many band coordinates every corner of every
        tabled cell is probed (``2^s`` of them), in larger ones one random corner, >= 0
        (default 4: every block of gait2392's limb. With one random corner per cell the
        ankle-only block's worst corner went unprobed: 0.103 mm at 100,000 random in-band
        configurations against the 0.08 mm tolerance; with every corner, at most 0.074 mm).
    refinements : how many times a grid's slices may be increased after its probes, >= 0.
    dtype : storage type of the expansion coefficients, ``"float32"`` (default: half the size
        and memory traffic; its rounding, ~1e-8 m, is far below the interpolation error) or
        ``"float64"``.
    blocks : split the columns into blocks by their support (default); ``False``: one block
        over every coordinate (each cell cut along every band coordinate, as format 2).
    knee_interpolation : how the lookup uses the knee nodes (stored in the table's meta,
        :data:`online.table.KNEE_INTERPOLATIONS`): ``"nearest"`` (default) the nearest
        node's expansion alone, ``"blend"`` the two-node blend ``(1 - t) T_i + t T_{i+1}``
        (continuous in the knee angle inside a breakpoint piece, ~0.4 us slower per tick on
        the shipped limb). The expansions are the same: every cell is probed up to half a
        knee step from its node, the nearest node's domain, so both meet ``node_tolerance``
        at the probes; the accuracy check measures the chosen one.

    Raises
    ------
    InputError : a setting outside the range given above, or another ``dtype``.
    """

    knee_step: float | None = None
    knee_step_fraction: float = 0.03
    fd_step: float = 1e-3
    check_points: int = 2000
    seed: int = 0
    axis_tolerance: float = 1e-4
    max_subdivisions: int = 96
    node_tolerance: float = 8e-5
    probes: int = 24
    corner_dims: int = 4
    refinements: int = 3
    dtype: str = "float32"
    blocks: bool = True
    knee_interpolation: str = "nearest"

    def __post_init__(self) -> None:
        if self.knee_step is not None and not (0 < self.knee_step < 1.0):
            raise InputError(f"knee_step = {self.knee_step} rad must be in (0, 1)")
        if not (0 < self.knee_step_fraction <= 0.5):
            raise InputError(
                f"knee_step_fraction = {self.knee_step_fraction} must be in (0, 0.5]"
            )
        if not (1e-6 <= self.fd_step <= 1e-2):
            raise InputError(f"fd_step = {self.fd_step} rad must be in [1e-6, 1e-2]")
        if not (self.axis_tolerance >= 0 and self.max_subdivisions >= 1):
            raise InputError(
                f"axis_tolerance = {self.axis_tolerance} m must be >= 0 and max_subdivisions = "
                f"{self.max_subdivisions} >= 1"
            )
        if self.knee_interpolation not in KNEE_INTERPOLATIONS:
            raise InputError(f"knee_interpolation '{self.knee_interpolation}' is not allowed; "
                             f"valid: {', '.join(KNEE_INTERPOLATIONS)}")
        if self.dtype not in ("float32", "float64"):
            raise InputError(f"dtype '{self.dtype}' is not allowed; valid: float32, float64")
        if self.check_points < 0:
            raise InputError(f"check_points = {self.check_points} must be >= 0")
        if self.corner_dims < 0:
            raise InputError(f"corner_dims = {self.corner_dims} must be >= 0")
        if self.probes < 0 or self.refinements < 0:
            raise InputError(f"probes = {self.probes} and refinements = {self.refinements} "
                             "must be >= 0")


@dataclass(frozen=True)
class BuildReport:
    """What a build wrote: path, sizes, time, the measured interpolation error and the number
    of processes used."""

    path: Path
    n_nodes: int
    n_expansions: int
    file_bytes: int
    build_seconds: float
    error: dict[str, Any]
    jobs: int = 1


def breakpoints(model: LimbModel) -> dict[int, list[float]]:
    """Geometric breakpoints [rad] per coordinate index, inside the open coordinate ranges,
    sorted and de-duplicated (closer than 1e-9 rad): every ``ConditionalPathPoint`` switch
    (``v = lo - tol`` and ``v = hi + tol`` with ``v = s q``, ``tol = limb.paths.COND_TOL``;
    ``C`` jumps there) and every knot of the ``MovingPathPoint`` splines (a derivative of ``C``
    jumps there), also inside a scaled model's ``MultiplierFunction`` (missed before: a scaled
    subject's table had 0.98 mm moment-arm errors at vas_lat's knot at full extension)."""
    col = {c: i for i, c in enumerate(model.coordinates)}
    raw: dict[int, list[float]] = {}

    def add(os_name: str, values: Sequence[float]) -> None:
        name, sign = FROM_OPENSIM.get(os_name, (os_name, 1.0))
        if name not in col:
            return  # locked or not a coordinate of the limb
        j = col[name]
        lo, hi = model.ranges[j]
        for v in values:
            x = float(v) / sign
            if lo < x < hi:
                raw.setdefault(j, []).append(x)

    for mus in model.muscles.muscles:
        for p in mus.points:
            if p.kind == "conditional":
                add(p.coordinate, (p.range[0] - COND_TOL, p.range[1] + COND_TOL))
            elif p.kind == "moving" and p.moving is not None:
                for f, c in zip(p.moving, p.moving_coordinates, strict=True):
                    while hasattr(f, "inner"):  # a scaled model's Multiplier(s, spline)
                        f = f.inner
                    knots = getattr(f, "x", None)
                    if c and knots is not None and len(knots) > 2:
                        add(c, [float(k) for k in knots])
    out: dict[int, list[float]] = {}
    for j, vals in raw.items():
        vs = sorted(vals)
        keep: list[float] = []
        for v in vs:
            if not keep or v - keep[-1] > 1e-9:
                keep.append(v)
        out[j] = keep
    return out


def _knee_nodes(
    lo: float, hi: float, breaks: Sequence[float], step: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Node positions, expansion-centre knee values and each node's piece ``(a, b)``."""
    cuts = [lo, *[b for b in breaks if lo < b < hi], hi]
    pos: list[float] = []
    centre: list[float] = []
    piece: list[tuple[float, float]] = []
    for a, b in itertools.pairwise(cuts):
        k = max(1, math.ceil((b - a) / step - 1e-9))
        xs = np.linspace(a, b, k + 1)
        for idx, x in enumerate(xs):
            c = float(x)
            if idx == 0 and a != lo:
                c = a + _NODE_EPS
            elif idx == k and b != hi:
                c = b - _NODE_EPS
            pos.append(float(x))
            centre.append(c)
            piece.append((a, b))
    return np.array(pos), np.array(centre), np.array(piece)


_W1 = {
    "c": np.array([-0.5, 0.0, 0.5]),
    "f": np.array([-1.5, 2.0, -0.5]),
    "b": np.array([1.5, -2.0, 0.5]),
}
_OFF = {"c": np.array([-1.0, 0.0, 1.0]), "f": np.array([0.0, 1.0, 2.0]),
        "b": np.array([0.0, -1.0, -2.0])}
_W2 = np.array([1.0, -2.0, 1.0])


def _stencil(c: float, a: float, b: float, h: float) -> tuple[str, float]:
    """Stencil kind (central, forward, backward) and step for centre ``c`` in piece (a, b)."""
    if c - h > a and c + h < b:
        return "c", h
    if c + 2 * h < b:
        return "f", h
    if c - 2 * h > a:
        return "b", h
    if b - c >= c - a:
        return "f", (b - c) / 3.0
    return "b", (c - a) / 3.0


@dataclass(frozen=True)
class _Block:
    """A block of value columns: ``coords`` the sorted coordinates its muscles depend on (the
    knee included if they cross it), ``columns`` its value indices in ``[C (n+2)*m; L m]``
    (coefficient entries first, then lengths), ``muscles`` its muscle indices."""

    coords: tuple[int, ...]
    columns: NDArray[np.int64]
    muscles: tuple[int, ...]
    knee: bool
    band: tuple[int, ...]


def structural_blocks(nz: NDArray[np.bool_], n: int, m: int, kn: int,
                      dense: bool = False) -> list[tuple[tuple[int, ...], NDArray[np.int64]]]:
    """The blocks ``(coords, columns)`` from the structural non-zeros ``nz`` ((n+2)*m,) of
    ``[C; C_txy]`` (row-major): the muscles with the same support (the coordinates ``j`` with
    ``nz[j*m + k]``, and the knee when a ``C_txy`` entry is not zero) form one block, in the
    order of their first muscle. ``columns`` lists each block's coefficient entries (sorted)
    then its muscles' lengths (value indices ``(n+2)*m + k``). ``dense``: one block over every
    coordinate with every column."""
    nr = n + 2
    nzm = nz.reshape(nr, m)
    support: list[tuple[int, ...]] = []
    for k in range(m):
        dep = set(np.flatnonzero(nzm[:n, k]).tolist())
        if nzm[n:, k].any():
            dep.add(kn)
        support.append(tuple(sorted(dep)))
    if dense:
        support = [tuple(range(n))] * m
    order: list[tuple[int, ...]] = []
    for s in support:
        if s not in order:
            order.append(s)
    out = []
    for s in order:
        mus = [k for k in range(m) if support[k] == s]
        cc = sorted(r * m + k for k in mus for r in range(nr) if nz[r * m + k])
        out.append((s, np.array(cc + [nr * m + k for k in mus], dtype=np.int64)))
    return out


def _expansion(f: Direct, x: FloatArray, pieces: Sequence[tuple[float, float]], h: float,
               blk: _Block, nr: int, m: int) -> tuple[FloatArray, FloatArray]:
    """Monomial-coefficient matrix M (K_b, P_b) of the second-order expansion of the block's
    columns at x (in the block's coordinates), and the full value vector at x."""
    coords = blk.coords
    s = len(coords)
    nm = nr * m
    kinds = {j: _stencil(float(x[j]), pieces[j][0], pieces[j][1], h) for j in coords}
    cache: dict[tuple[tuple[int, int], ...], FloatArray] = {}

    def zero(j: int) -> int:
        return 1 if kinds[j][0] == "c" else 0

    def val(key: tuple[tuple[int, int], ...]) -> FloatArray:
        kk = tuple(sorted((j, u) for j, u in key if u != zero(j)))
        got = cache.get(kk)
        if got is None:
            q = x.copy()
            for j, u in kk:
                q[j] += _OFF[kinds[j][0]][u] * kinds[j][1]
            C, L = f(q)
            got = np.concatenate([C.reshape(-1), L])
            cache[kk] = got
        return got

    V0 = val(())
    P = V0.size
    d1 = np.zeros((s, P))
    d2 = np.zeros((s, s, P))
    for a, j in enumerate(coords):
        kind, hj = kinds[j]
        w1 = _W1[kind] / hj
        w2 = _W2 / hj**2
        for u in range(3):
            fv = val(((j, u),))
            d1[a] += w1[u] * fv
            d2[a, a] += w2[u] * fv
    for (a, j), (b, k) in itertools.combinations(enumerate(coords), 2):
        wj = _W1[kinds[j][0]] / kinds[j][1]
        wk = _W1[kinds[k][0]] / kinds[k][1]
        acc = np.zeros(P)
        for u in range(3):
            for v in range(3):
                w = wj[u] * wk[v]
                if w != 0.0:
                    acc += w * val(((j, u), (k, v)))
        d2[a, b] = d2[b, a] = acc
    cols = blk.columns
    isC = cols < nm
    cc = cols[isC]
    mus = cols[~isC] - nm  # the length columns' muscles
    K = 1 + s + s * (s + 1) // 2
    M = np.zeros((K, cols.size))
    nC = cc.size
    M[0, :nC] = V0[cc]
    M[0, nC:] = V0[nm + mus]
    for a, j in enumerate(coords):
        M[1 + a, :nC] = d1[a, cc]
        M[1 + a, nC:] = -V0[j * m + mus]
    r = 1 + s
    for a in range(s):
        for b in range(a, s):
            fac = 0.5 if a == b else 1.0
            M[r, :nC] = fac * d2[a, b, cc]
            # d C_ja / d q_b and d C_jb / d q_a at the lengths' muscles
            M[r, nC:] = -fac * 0.5 * (d1[b, coords[a] * m + mus] + d1[a, coords[b] * m + mus])
            r += 1
    return M, V0


def _pieces(n: int, kn: int, knee_piece: tuple[float, float], x: FloatArray,
            brk: dict[int, list[float]]) -> list[tuple[float, float]]:
    """The smooth piece (a, b) of each coordinate around ``x`` (FD stencils stay inside)."""
    out: list[tuple[float, float]] = []
    for j in range(n):
        if j == kn:
            out.append(knee_piece)
            continue
        a, b = -math.inf, math.inf
        for v in brk.get(j, []):
            if v <= x[j]:
                a = v
            elif b == math.inf:
                b = v
        out.append((a, b))
    return out


def _monomials(d: FloatArray, coords: Sequence[int]) -> FloatArray:
    """The block's monomial vector (K_b,) at the offset ``d`` (n,)."""
    dc = d[list(coords)]
    pa, pb = block_pairs(len(coords))
    return np.concatenate([[1.0], dc, dc[pa] * dc[pb]])


@dataclass(frozen=True)
class _GridJob:
    """One grid: block ``b``; for a knee-dependent block the node ``node`` (else -1); the
    grid's box ``dlo``/``dhi`` (n,) [rad] (block coordinates), the member boxes its cells must
    cover ``boxes`` (k, 2, n), the centre ``x0`` (n,) for the other coordinates and the knee,
    the knee piece and the knee probe offset ``dk`` [rad] (0 for knee-independent blocks)."""

    b: int
    node: int
    dlo: FloatArray
    dhi: FloatArray
    boxes: FloatArray
    x0: FloatArray
    knee_piece: tuple[float, float]
    dk: float


@dataclass(frozen=True)
class _Context:
    """What every job needs (plain data; sent once to each worker process)."""

    n: int
    m: int
    kn: int
    blocks: tuple[_Block, ...]
    brk: dict[int, list[float]]
    dropped: NDArray[np.int64]
    settings: BuildSettings


def _cut_lists(blk: _Block, dlo: FloatArray, dhi: FloatArray, S: dict[int, int],
               brk: dict[int, list[float]]) -> dict[int, list[float]]:
    cuts: dict[int, list[float]] = {}
    for j in blk.band:
        uni = [float(v) for v in np.linspace(dlo[j], dhi[j], int(S[j]) + 1)[1:-1]]
        geo = [v for v in brk.get(j, []) if dlo[j] < v < dhi[j]]
        cj = sorted(set(uni) | set(geo))
        if cj:
            cuts[j] = cj
    return cuts


def _lattice(blk: _Block, cuts: dict[int, list[float]], dlo: FloatArray, dhi: FloatArray,
             boxes: FloatArray) -> tuple[dict[int, int], int, list[int], dict[int, list[float]]]:
    """Strides, lattice size, the tabled cells (sorted lattice indices meeting a box) and the
    cell edges per coordinate."""
    strides: dict[int, int] = {}
    size = 1
    dims = []
    for j in blk.band:
        strides[j] = size
        dims.append(len(cuts.get(j, [])) + 1)
        size *= dims[-1]
    edges = {j: [float(dlo[j]), *cuts.get(j, []), float(dhi[j])] for j in blk.band}
    # the lattice as an array with the first band coordinate fastest (Fortran order)
    hit = np.zeros(dims[::-1] if dims else (1,), dtype=bool)
    for bx in boxes:
        sl = []
        for j in blk.band:
            e = edges[j]
            # cells [e_u, e_{u+1}] that meet [lo, hi] (closed)
            u0 = max(0, int(np.searchsorted(e, bx[0, j], side="right")) - 1)
            u1 = min(len(e) - 2, int(np.searchsorted(e, bx[1, j], side="left")) - 1)
            sl.append(slice(u0, max(u1, u0) + 1))
        hit[tuple(sl[::-1])] = True
    return strides, size, np.flatnonzero(hit.reshape(-1)).tolist(), edges


def _cell_of(idx: int, blk: _Block, strides: dict[int, int], cuts: dict[int, list[float]]
             ) -> list[int]:
    return [(idx // strides[j]) % (len(cuts.get(j, [])) + 1) for j in blk.band]


def _run_grid(job: _GridJob, ctx: _Context, f: Direct) -> dict[str, Any]:
    """Choose the grid's subdivisions, table its cells; see the module docstring."""
    t_job = time.perf_counter()
    st = ctx.settings
    n, m, kn = ctx.n, ctx.m, ctx.kn
    nr = n + 2
    nm = nr * m
    blk = ctx.blocks[job.b]
    cols = blk.columns
    ccols = cols[cols < nm]
    nC = ccols.size
    h = st.fd_step
    dlo, dhi = job.dlo, job.dhi
    rng = np.random.default_rng([st.seed, 7, job.b, job.node + 1])
    evals = [0]

    def fc(q: FloatArray) -> tuple[FloatArray, FloatArray]:
        evals[0] += 1
        return f(q)

    def centre_of(xb: FloatArray) -> FloatArray:
        x = job.x0.copy()
        for j in blk.band:
            x[j] = xb[j]
        return x

    def expand(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        return _expansion(fc, x, _pieces(n, kn, job.knee_piece, x, brk), h, blk, nr, m)

    def err(M: FloatArray, x: FloatArray, q: FloatArray, ref: FloatArray) -> float:
        w = _monomials(q - x, blk.coords)
        return float(np.abs(w @ M[:, :nC] - ref[ccols]).max(initial=0.0))

    def value(q: FloatArray) -> FloatArray:
        C, L = fc(q)
        return np.concatenate([C.reshape(-1), L])

    brk = ctx.brk
    # 1. subdivisions from one expansion per member box: S = (e_edge / tol)^(1/3) slices of
    #    the member's width, as a cell width for the grid
    S = {j: 1 for j in blk.band}
    if blk.band and st.axis_tolerance > 0 and st.max_subdivisions > 1:
        width: dict[int, float] = {j: math.inf for j in blk.band}
        for bx in job.boxes:
            xb = centre_of(0.5 * (bx[0] + bx[1]))
            Mb, _ = expand(xb)
            pieces = _pieces(n, kn, job.knee_piece, xb, brk)
            for j in blk.band:
                wj = float(bx[1, j] - bx[0, j])
                if wj <= 0:
                    continue
                e = 0.0
                a_, b_ = pieces[j]
                for v in (max(bx[0, j], a_ + _CELL_EPS), min(bx[1, j], b_ - _CELL_EPS)):
                    q = xb.copy()
                    q[j] = v
                    e = max(e, err(Mb, xb, q, value(q)))
                sj = max(1.0, (e / st.axis_tolerance) ** (1 / 3))
                width[j] = min(width[j], wj / sj)
        for j in blk.band:
            span = float(dhi[j] - dlo[j])
            if math.isfinite(width[j]) and span > 0:
                S[j] = _odd(min(st.max_subdivisions, max(1, math.ceil(span / width[j] - 1e-9))))
    # 2. cells; 3. probes at a corner of every tabled cell and at random points; refine the
    #    coordinate with the largest share of the worst error
    attempts = 0
    while True:
        cuts = _cut_lists(blk, dlo, dhi, S, brk)
        strides, size, tabled, edges = _lattice(blk, cuts, dlo, dhi, job.boxes)
        cells: dict[int, tuple[FloatArray, FloatArray]] = {}
        V0s: list[FloatArray] = []
        for idx in tabled:
            u = _cell_of(idx, blk, strides, cuts)
            xb = job.x0.copy()
            for uj, j in zip(u, blk.band, strict=True):
                xb[j] = 0.5 * (edges[j][uj] + edges[j][uj + 1])
            Mx, V0 = expand(xb)
            cells[idx] = (xb, Mx)
            V0s.append(V0)
        if st.refinements == 0 and st.probes == 0:
            break
        probes: list[tuple[FloatArray, int]] = []
        a_, b_ = job.knee_piece
        # every corner of every cell (2^s of them) up to corner_dims coordinates, else one
        # random corner
        nb_ = len(blk.band)
        every = 0 < nb_ <= st.corner_dims
        ncorner = (1 << nb_) if every else 1
        visits = [(idx, c) for idx in tabled for c in range(ncorner)]
        for k, (idx, cbits) in enumerate(visits + [(tabled[int(rng.integers(len(tabled)))], 0)
                                                   for _ in range(st.probes)]):
            u = _cell_of(idx, blk, strides, cuts)
            xb = cells[idx][0]
            q = xb.copy()
            corner = k < len(visits)
            for bit, (uj, j) in enumerate(zip(u, blk.band, strict=True)):
                e0, e1 = edges[j][uj], edges[j][uj + 1]
                # a switch coordinate stays on the cell's side
                lo_, hi_ = e0 + _CELL_EPS * (e0 in brk.get(j, ())), e1 - _CELL_EPS
                if corner and every:
                    q[j] = hi_ if cbits >> bit & 1 else lo_
                else:
                    q[j] = (hi_ if rng.random() < 0.5 else lo_) if corner \
                        else rng.uniform(lo_, hi_)
            if blk.knee and job.dk > 0:
                dk = job.dk if corner else rng.uniform(0.0, job.dk)
                dk = dk if rng.random() < 0.5 else -dk
                q[kn] = min(max(xb[kn] + dk, a_ + _CELL_EPS), b_ - _CELL_EPS)
            probes.append((q, idx))
        worst, wq, widx = 0.0, job.x0, tabled[0]
        for q, idx in probes:
            xb, Mx = cells[idx]
            e = err(Mx, xb, q, value(q))
            if e > worst:
                worst, wq, widx = e, q, idx
        if worst <= st.node_tolerance or attempts >= st.refinements or not blk.band:
            break
        xb, Mx = cells[widx]
        score: list[tuple[float, int]] = []
        for j in blk.band:
            if S[j] >= st.max_subdivisions:
                continue
            qj = wq.copy()
            qj[j] = xb[j]
            score.append((worst - err(Mx, xb, qj, value(qj)), j))
        if not score:
            break
        drop, jb = max(score)
        if drop <= 0.1 * worst:
            break  # the error does not come from the cells' width (e.g. the knee step)
        grow = max(S[jb] + 2, math.ceil(S[jb] * min(2.0, (worst / st.node_tolerance) ** (1 / 3))))
        S[jb] = _odd(min(st.max_subdivisions, grow))
        attempts += 1
    K = 1 + len(blk.coords) + len(blk.coords) * (len(blk.coords) + 1) // 2
    dropped_max = max((float(np.abs(V[ctx.dropped]).max(initial=0.0)) for V in V0s),
                      default=0.0)
    return {
        "b": job.b, "node": job.node,
        "cuts": [(j, v, strides[j]) for j in blk.band for v in cuts.get(j, [])],
        "size": size,
        "tabled": np.array(tabled, dtype=np.int64),
        "centres": (np.array([cells[i][0] for i in tabled]) if tabled
                    else np.zeros((0, n))),
        "M": (np.array([cells[i][1] for i in tabled]).astype(st.dtype) if tabled
              else np.zeros((0, K, cols.size), dtype=st.dtype)),
        "S": {int(j): int(S[j]) for j in blk.band},
        "attempts": attempts,
        "worst": worst if (st.refinements or st.probes) else None,
        "evals": evals[0],
        "dropped_max": dropped_max,
        "seconds": time.perf_counter() - t_job,
    }


def _odd(s: int) -> int:
    """``s`` rounded up to an odd count, so that the middle of a box lies inside a cell (no
    cell boundary, hence no small jump of the lookup, on the most visited line)."""
    return s if s % 2 else s + 1


# ---------------------------------------------------------------------------- direct C
def _direct(model: LimbModel, paths: MusclePaths) -> Direct:
    """The direct ``([C; s C_txy] (n+2, m), L (m,))`` with ``s`` = KNEE_TRANSLATION_SCALE:
    the compiled geometry when it supports the paths, else Pinocchio."""
    from online.geometry import CompiledGeometry, GeometryArrays

    if GeometryArrays.supported(paths):
        geo = CompiledGeometry(paths)

        def fast(q: FloatArray) -> tuple[FloatArray, FloatArray]:
            L, C, T = geo.at(q)
            return np.vstack([C, KNEE_TRANSLATION_SCALE * T]), L.copy()

        return fast

    def slow(q: FloatArray) -> tuple[FloatArray, FloatArray]:
        g = paths.at(q, check=False)
        # rows: the n coordinates, then the knee translations (knee_tx, knee_ty) that the
        # online knee-force split needs, scaled by KNEE_TRANSLATION_SCALE [m] so that the
        # build's tolerance in metres means the same for them as for the moment arms
        return np.vstack([g.C, KNEE_TRANSLATION_SCALE * g.C_knee_translation]), g.lengths

    return slow


# ---------------------------------------------------------------------------- processes
# The worker processes are ``python -m offline_tables.table`` (not multiprocessing: a user
# script without a ``__main__`` guard that builds the default table would be re-run by
# ``spawn``), talking over their stdin/stdout in messages of a JSON header and raw arrays
# (numpy.lib.format, no pickle): the parent sends the context once, then one job at a time.
def _send(fh: Any, head: dict[str, Any], arrays: dict[str, NDArray[Any]] | None = None) -> None:
    import io

    blobs = []
    for name, a in (arrays or {}).items():
        buf = io.BytesIO()
        np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
        blobs.append((name, buf.getvalue()))
    h = json.dumps({**head, "_arrays": [[nm, len(b)] for nm, b in blobs]}).encode()
    fh.write(len(h).to_bytes(8, "little"))
    fh.write(h)
    for _, b in blobs:
        fh.write(b)
    fh.flush()


class _PipeClosed(InputError):
    """The other end of a worker pipe closed (the worker ended, or the parent is done)."""


def _read_exact(fh: Any, k: int) -> bytes:
    out = bytearray()
    while len(out) < k:
        chunk = fh.read(k - len(out))
        if not chunk:
            raise _PipeClosed("the other end of the worker pipe closed")
        out += chunk
    return bytes(out)


def _recv(fh: Any) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    import io

    k = int.from_bytes(_read_exact(fh, 8), "little")
    head = json.loads(_read_exact(fh, k).decode())
    arrays = {nm: np.load(io.BytesIO(_read_exact(fh, size)), allow_pickle=False)
              for nm, size in head.pop("_arrays")}
    return head, arrays


def _ctx_message(ctx: _Context) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    head = {"n": ctx.n, "m": ctx.m, "kn": ctx.kn,
            "blocks": [[list(b.coords), list(b.muscles), b.knee, list(b.band)]
                       for b in ctx.blocks],
            "brk": {str(j): v for j, v in ctx.brk.items()},
            "settings": asdict(ctx.settings)}
    arrays = {f"columns{k}": b.columns for k, b in enumerate(ctx.blocks)}
    arrays["dropped"] = ctx.dropped
    return head, arrays


def _ctx_from_message(head: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> _Context:
    blocks = tuple(_Block(tuple(c), arrays[f"columns{k}"].astype(np.int64), tuple(mu), bool(kk),
                          tuple(bd)) for k, (c, mu, kk, bd) in enumerate(head["blocks"]))
    return _Context(head["n"], head["m"], head["kn"], blocks,
                    {int(j): [float(x) for x in v] for j, v in head["brk"].items()},
                    arrays["dropped"].astype(np.int64), BuildSettings(**head["settings"]))


def _job_message(k: int, job: _GridJob) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    return ({"k": k, "b": job.b, "node": job.node, "knee_piece": list(job.knee_piece),
             "dk": job.dk},
            {"dlo": job.dlo, "dhi": job.dhi, "boxes": job.boxes, "x0": job.x0})


def _job_from_message(head: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> _GridJob:
    return _GridJob(head["b"], head["node"], arrays["dlo"], arrays["dhi"], arrays["boxes"],
                    arrays["x0"], (float(head["knee_piece"][0]), float(head["knee_piece"][1])),
                    float(head["dk"]))


_RESULT_ARRAYS = ("tabled", "centres", "M")


def _result_message(k: int, r: dict[str, Any]) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    head = {key: v for key, v in r.items() if key not in _RESULT_ARRAYS}
    head["k"] = k
    head["S"] = {str(j): v for j, v in r["S"].items()}
    return head, {key: r[key] for key in _RESULT_ARRAYS}


def _result_from_message(head: dict[str, Any], arrays: dict[str, NDArray[Any]]
                         ) -> dict[str, Any]:
    r = {key: v for key, v in head.items() if key != "k"}
    r["S"] = {int(j): v for j, v in head["S"].items()}
    r["cuts"] = [(int(j), float(v), int(st)) for j, v, st in head["cuts"]]
    r.update(arrays)
    return r


def _worker_main() -> int:  # pragma: no cover - runs in the worker processes
    """A worker: read the model and the context, then answer jobs until the input closes
    (Ctrl-C reaches the parent, which closes the pipes: the worker then ends quietly)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # nothing else may write to the result pipe
    head, _ = _recv(inp)
    model = _model_from_spec(head)
    if model is None:
        print("limb: error: the table build's worker rebuilt a different model", file=sys.stderr)
        return 2
    f = _direct(model, MusclePaths(model))
    ctx = _ctx_from_message(*_recv(inp))
    _send(out, {"ready": True})
    while True:
        try:
            jh, ja = _recv(inp)
            _send(out, *_result_message(jh["k"], _run_grid(_job_from_message(jh, ja), ctx, f)))
        except (_PipeClosed, BrokenPipeError):
            return 0


def _model_spec(model: LimbModel) -> dict[str, Any]:
    return {"folder": str(model.description.folder), "lock": dict(model.locked),
            "gravity": [float(v) for v in model.gravity],
            "muscles": json.dumps(model.muscles.to_dict()),
            "identity": json.dumps(model_identity(model), sort_keys=True)}


def _model_from_spec(spec: dict[str, Any]) -> LimbModel | None:
    from limb.muscleset import from_dict

    model = LimbModel(spec["folder"], lock=spec["lock"], gravity=spec["gravity"],
                      muscle_set=from_dict(json.loads(spec["muscles"])))
    if json.dumps(model_identity(model), sort_keys=True) != spec["identity"]:
        return None
    return model


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


class _Progress:
    """One line per 10 % of the jobs: done, elapsed and estimated remaining time."""

    def __init__(self, total: int, report: Progress | None, what: str):
        self.total, self.report, self.what = total, report, what
        self.t0 = time.perf_counter()
        self.next = 1
        self.lock = threading.Lock()
        self.t_first: float | None = None
        self.n_first = 0

    def __call__(self, done: int) -> None:
        if self.report is None or self.total == 0:
            return
        with self.lock:
            tenth = (10 * done) // self.total
            if tenth < self.next and done != self.total:
                return
            self.next = tenth + 1
            now = time.perf_counter()
            el = now - self.t0
            if self.t_first is None:
                # the first grids also paid the workers' start-up (a first run: their
                # kernels' compilation): the remaining time is estimated from the next ones
                self.t_first, self.n_first = now, done
                eta = ""
            else:
                rate = (done - self.n_first) / max(now - self.t_first, 1e-9)
                eta = f", about {(self.total - done) / max(rate, 1e-9):.0f} s left"
            self.report(f"{self.what}: {100 * done // self.total:3d} % ({done}/{self.total} "
                        f"grids), {el:.1f} s elapsed{eta}")


def _worker_env() -> dict[str, str]:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])  # this very package, not an installed one
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["OPENBLAS_NUM_THREADS"] = "1"
    env["NUMBA_NUM_THREADS"] = "1"
    return env


def _run_jobs(jobs_list: list[_GridJob], ctx: _Context, f: Direct, model: LimbModel,
              n_proc: int, report: Progress | None) -> tuple[list[dict[str, Any]], int]:
    """The jobs' results in job order, in this process or ``n_proc`` worker processes."""
    prog = _Progress(len(jobs_list), report, "coefficient table")
    spec = _model_spec(model) if n_proc > 1 else None
    if spec is not None and _model_from_spec(spec) is None:
        if report is not None:
            report("coefficient table: the model cannot be rebuilt from its folder in another "
                   "process (changed in memory); building in this process")
        spec = None
    if spec is None:
        out = []
        for k, job in enumerate(jobs_list):
            out.append(_run_grid(job, ctx, f))
            prog(k + 1)
        return out, 1
    import subprocess

    # the heavy grids first (more coordinates, the knee-independent ones) balance the workers
    order = sorted(range(len(jobs_list)),
                   key=lambda k: (jobs_list[k].node >= 0,
                                  -len(ctx.blocks[jobs_list[k].b].coords), k))
    results: list[dict[str, Any] | None] = [None] * len(jobs_list)
    lock = threading.Lock()
    pending = list(reversed(order))
    failures: list[str] = []
    done = [0]
    procs = [subprocess.Popen([sys.executable, "-m", "offline_tables.table"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=_worker_env())
             for _ in range(n_proc)]

    def serve(p: subprocess.Popen[bytes]) -> None:
        try:
            _send(p.stdin, spec)
            _send(p.stdin, *_ctx_message(ctx))
            _recv(p.stdout)
            while True:
                with lock:
                    if not pending or failures:
                        return
                    k = pending.pop()
                _send(p.stdin, *_job_message(k, jobs_list[k]))
                head, arrays = _recv(p.stdout)
                results[k] = _result_from_message(head, arrays)
                with lock:
                    done[0] += 1
                    count = done[0]
                prog(count)
        except (_PipeClosed, OSError, ValueError) as exc:
            with lock:
                failures.append(f"{type(exc).__name__}: {exc}")

    threads = [threading.Thread(target=serve, args=(p,), daemon=True) for p in procs]
    finished = False
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        finished = True
    finally:
        for p in procs:
            with contextlib.suppress(OSError):
                if p.stdin is not None:
                    p.stdin.close()
        for p in procs:
            try:  # interrupted (Ctrl-C): the workers' jobs are of no use, end them now
                p.wait(timeout=30 if finished else 0.5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    if failures or any(r is None for r in results):
        codes = ", ".join(str(p.returncode) for p in procs)
        why = failures[0] if failures else "a job without result"
        raise InputError(
            f"a worker process of the table build failed ({why}; exit codes {codes}; its "
            "error is printed above); build with --jobs 1 (jobs=1) to run it in this process")
    return [r for r in results if r is not None], n_proc


# ---------------------------------------------------------------------------- the band
def _member_boxes(members: Sequence[Band], pos: FloatArray, rng_q: FloatArray, kn: int
                  ) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Per member (nb, N, 2, n) boxes at the nodes and (nb, N) whether the member is present
    at the node (its knee range meets the node's neighbouring intervals). The boxes are
    clipped to the model's ranges and widened so that the chord between two nodes contains
    the member's box in between (see the module docstring)."""
    N, n = pos.size, rng_q.shape[0]
    out = np.zeros((len(members), N, 2, n))
    present = np.zeros((len(members), N), dtype=bool)
    for b, mb in enumerate(members):
        klo, khi = mb.knee_range
        th = np.clip(pos, klo, khi)
        bx = np.array(mb.boxes(th), dtype=float).reshape(N, 2, n)
        prev = np.concatenate([[pos[0]], pos[:-1]])
        nxt = np.concatenate([pos[1:], [pos[-1]]])
        present[b] = (nxt >= klo) & (prev <= khi)
        kinks = np.array([k for k in mb.kinks() if klo < k < khi])
        for i in range(N - 1):
            if not (present[b, i] and present[b, i + 1]) or pos[i + 1] <= pos[i]:
                continue
            a, c = max(pos[i], klo), min(pos[i + 1], khi)
            if c < a:
                continue
            ts = np.concatenate([np.linspace(a, c, _CHORD_SAMPLES),
                                 kinks[(kinks > a) & (kinks < c)]])
            mid = np.array(mb.boxes(ts), dtype=float).reshape(ts.size, 2, n)
            t = ((ts - pos[i]) / (pos[i + 1] - pos[i]))[:, None]
            chord_lo = (1 - t) * bx[i, 0] + t * bx[i + 1, 0]
            chord_hi = (1 - t) * bx[i, 1] + t * bx[i + 1, 1]
            dl = np.maximum(chord_lo - mid[:, 0], 0.0).max(axis=0)
            dh = np.maximum(mid[:, 1] - chord_hi, 0.0).max(axis=0)
            for k in (i, i + 1):
                bx[k, 0] -= dl
                bx[k, 1] += dh
        bx[:, 0] = np.maximum(bx[:, 0], rng_q[:, 0])
        bx[:, 1] = np.minimum(bx[:, 1], rng_q[:, 1])
        bx[:, 0, kn] = pos
        bx[:, 1, kn] = pos
        present[b] &= np.all(bx[:, 0] <= bx[:, 1], axis=1)
        out[b] = bx
    return out, present


def measure_error(
    table: CoefficientTable, paths: MusclePaths, n_points: int, seed: int
) -> dict[str, Any]:
    """Interpolation error at ``n_points`` random in-band configurations (seed ``seed``):
    max and RMS over all entries of ``C`` [mm] and of ``L`` [mm], against
    :meth:`MusclePaths.at`."""
    rng = np.random.default_rng(seed)
    Q = table.sample_in_band(rng, n_points)
    Ct, Lt, Tt, ok = table.lookup_batch(Q, with_knee_translation=True)
    if not np.all(ok):
        raise InputError("internal: sampled configurations are not in band")
    eC = np.empty(n_points)
    eL = np.empty(n_points)
    eT = np.empty(n_points)
    sC = 0.0
    sL = 0.0
    worst: tuple[float, int, int, int] = (-1.0, 0, 0, 0)
    for s in range(n_points):
        g = paths.at(Q[s], check=False)
        dC = np.abs(Ct[s] - g.C)
        eT[s] = np.abs(Tt[s] - g.C_knee_translation).max()
        dL = np.abs(Lt[s] - g.lengths)
        eC[s] = dC.max()
        eL[s] = dL.max()
        sC += float((dC**2).sum())
        sL += float((dL**2).sum())
        if eC[s] > worst[0]:
            jj, mm = np.unravel_index(int(dC.argmax()), dC.shape)
            worst = (float(eC[s]), s, int(jj), int(mm))
    n, m = table.n, table.m
    return {
        "n": int(n_points),
        "seed": int(seed),
        "sampler": "knee uniform on the span, others uniform in the band box, kept if in band",
        "reference": "limb.paths.MusclePaths.at (direct computation)",
        "C_max_mm": 1e3 * float(eC.max()),
        "C_rms_mm": 1e3 * math.sqrt(sC / (n_points * n * m)),
        "C_p99_mm": 1e3 * float(np.quantile(eC, 0.99)),
        "L_max_mm": 1e3 * float(eL.max()),
        "L_rms_mm": 1e3 * math.sqrt(sL / (n_points * m)),
        "C_knee_translation_max": float(eT.max()),
        "worst": {
            "coordinate": table.coordinates[worst[2]],
            "muscle": table.muscles[worst[3]],
            "q": [float(v) for v in Q[worst[1]]],
        },
    }


def _band_meta(members: Sequence[Band]) -> dict[str, Any]:
    from offline_tables.fdof import FunctionalDOF

    fd = [mb for mb in members if isinstance(mb, FunctionalDOF)]
    return {
        "fdof": fd[0].to_dict() if len(members) == 1 and fd else {
            "source": " + ".join(mb.source for mb in members)},
        "bands": [mb.to_dict() for mb in members],
    }


def build_table(
    model: LimbModel,
    band: Band | BandUnion | None,
    path: str | os.PathLike[str],
    *,
    settings: BuildSettings | None = None,
    progress: bool | Progress = True,
    jobs: int | None = None,
) -> BuildReport:
    """Build the coefficient table of ``model`` over ``band`` and save it atomically at
    ``path`` (see the module docstring for what is tabled and checked).

    Parameters
    ----------
    model : the fixed-base limb (``floating_base=False``) the table is for; its identity
        (:func:`online.table.model_identity`) is stored and checked at load.
    band : a :class:`~offline_tables.fdof.FunctionalDOF`, an
        :class:`~offline_tables.band.EnvelopeBand` or a :class:`~offline_tables.band.BandUnion`
        over the model's coordinates (in its order); ``None``:
        :func:`offline_tables.band.default_band`, the generic squat and gait.
    path : the artefact file, ``.npz`` (``.json`` also works).
    settings : the build settings; ``None``: ``BuildSettings()``.
    progress : ``True`` prints a first line (blocks, nodes, grids, processes), one line per
        10 % of the grids (elapsed and remaining time) and a last line (file, size, time) to
        stderr, flushed (and a note when a worker could not rebuild the model); a callable
        receives these lines; ``False`` is quiet.
    jobs : worker processes (1: this process; ``None``, the default: ``os.cpu_count()`` for a
        build of at least 128 grids, such as the default table's 221, else this process: a
        worker takes about a second to start), at most one per grid; the table does not
        depend on it.

    Returns
    -------
    :class:`BuildReport` : the path, the numbers of knee nodes and expansions, the file size
        [bytes], the build time [s], the measured interpolation error (``{}`` when
        ``settings.check_points`` is 0) and the number of processes used (1 also when the
        model could not be rebuilt from its folder in a worker).

    Raises
    ------
    InputError : a floating-base model, ``jobs`` not an integer >= 1, a band member over
        other coordinates than the model's, a band whose knee range does not overlap the
        model's; a worker process that failed; a ``path`` extension other than ``.npz`` or
        ``.json`` (:func:`limb.artefact.check_artefact_path`, before the build);
        ``internal``: an entry of ``C`` taken as structurally zero that is not, or
        the accuracy check's sampling failed (:meth:`CoefficientTable.sample_in_band`).
    """
    t_start = time.perf_counter()
    check_artefact_path(path)  # before minutes of work
    st = settings or BuildSettings()
    report: Progress | None = (_say if progress is True else None if progress is False
                               else progress)
    if model.floating_base:
        raise InputError("build the coefficient table on the fixed-base model "
                         "(floating_base=False): muscle paths do not depend on the pelvis pose")
    if jobs is not None and (not isinstance(jobs, int) or jobs < 1):
        raise InputError(f"jobs = {jobs!r} must be an integer >= 1 (worker processes)")
    bd = band if band is not None else default_band(model.coordinates)
    members = band_members(bd)
    for mb in members:
        if tuple(mb.coordinates) != tuple(model.coordinates):
            raise InputError(
                f"band {mb.source!r} coordinates ({', '.join(mb.coordinates)}) differ from the "
                f"model's ({', '.join(model.coordinates)}); fit it with the model's coordinates "
                "(locks)")
    n = model.n
    kn = model.knee_index
    rng_q = np.array(model.ranges, dtype=float)
    klo = min(mb.knee_range[0] for mb in members)
    khi = max(mb.knee_range[1] for mb in members)
    lo = max(klo, float(rng_q[kn, 0]))
    hi = min(khi, float(rng_q[kn, 1]))
    if not lo < hi:
        raise InputError(
            f"band knee range [{math.degrees(klo):.2f}, {math.degrees(khi):.2f}] deg does not "
            f"overlap the model's knee range [{math.degrees(rng_q[kn, 0]):.2f}, "
            f"{math.degrees(rng_q[kn, 1]):.2f}] deg"
        )
    step = st.knee_step if st.knee_step is not None else st.knee_step_fraction * (hi - lo)
    brk = breakpoints(model)
    pos, kc, kpiece = _knee_nodes(lo, hi, brk.get(kn, []), step)
    N = pos.size
    mbox, present = _member_boxes(members, pos, rng_q, kn)
    # the table's box per node: the hull of the members present there (empty: inverted)
    box = np.empty((N, 2, n))
    box[:, 0] = rng_q[:, 1]
    box[:, 1] = rng_q[:, 0]
    for b in range(len(members)):
        sel = present[b]
        box[sel, 0] = np.minimum(box[sel, 0], mbox[b, sel, 0])
        box[sel, 1] = np.maximum(box[sel, 1], mbox[b, sel, 1])
    box[:, 0, kn] = lo
    box[:, 1, kn] = hi
    node_ok: NDArray[np.bool_] = np.asarray(present.any(axis=0), dtype=bool)
    # per member and node the hull over the neighbouring nodes (the cells must cover the
    # interpolated box on both sides of the node)
    nbox = np.empty_like(mbox)
    for b in range(len(members)):
        for i in range(N):
            nb = [k for k in (i - 1, i, i + 1) if 0 <= k < N and present[b, k]]
            if not nb or not present[b, i]:
                nbox[b, i, 0], nbox[b, i, 1] = rng_q[:, 1], rng_q[:, 0]
                continue
            nbox[b, i, 0] = mbox[b, nb, 0].min(axis=0)
            nbox[b, i, 1] = mbox[b, nb, 1].max(axis=0)
    paths = MusclePaths(model)
    f = _direct(model, paths)
    # structurally zero entries of C (a muscle that does not span a coordinate): |C| < 1e-10 m
    # at 16 random configurations; they are not stored (checked at every centre)
    m = paths.m
    probe_rng = np.random.default_rng(12345)
    nr = n + 2  # coefficient rows: coordinates, then knee_tx, knee_ty
    cmax = np.zeros(nr * m)
    for _ in range(16):
        cmax = np.maximum(cmax, np.abs(f(probe_rng.uniform(rng_q[:, 0], rng_q[:, 1]))[0]
                                       .reshape(-1)))
    nz = cmax > _ZERO_C
    dropped = np.flatnonzero(~nz).astype(np.int64)
    raw_blocks = structural_blocks(nz, n, m, kn, dense=not st.blocks)
    blocks = tuple(
        _Block(coords, cols, tuple(sorted({int(c - nr * m) for c in cols if c >= nr * m})),
               kn in coords, tuple(j for j in coords if j != kn))
        for coords, cols in raw_blocks)
    ctx = _Context(n, m, kn, blocks, brk, dropped, st)
    # the jobs: a grid per knee-dependent block and node, one per knee-independent block
    job_list: list[_GridJob] = []
    for b, blk in enumerate(blocks):
        if blk.knee:
            for i in range(N):
                if not node_ok[i]:
                    continue
                boxes = nbox[present[:, i], i]
                # the grid covers the hull boxes of the node and its neighbours, so that every
                # q the box test lets through lies in it (its cells away from the members'
                # boxes are not tabled: out of band)
                near = [k for k in (i - 1, i, i + 1) if 0 <= k < N and node_ok[k]]
                dlo, dhi = box[near, 0].min(axis=0), box[near, 1].max(axis=0)
                x0 = 0.5 * (box[i, 0] + box[i, 1])
                x0[kn] = kc[i]
                gap = [abs(pos[k] - pos[i]) for k in (i - 1, i + 1) if 0 <= k < N]
                job_list.append(_GridJob(b, i, dlo, dhi, boxes, x0,
                                         (float(kpiece[i, 0]), float(kpiece[i, 1])),
                                         0.5 * max(gap)))
        else:
            boxes = np.array([nbox[k, i] for i in range(N) for k in range(len(members))
                              if present[k, i]])
            dlo, dhi = box[node_ok, 0].min(axis=0), box[node_ok, 1].max(axis=0)
            x0 = 0.5 * (dlo + dhi)
            mid = int(np.argmin(np.abs(pos - 0.5 * (lo + hi))))
            x0[kn] = kc[mid]
            job_list.append(_GridJob(b, -1, dlo, dhi, boxes, x0,
                                     (float(kpiece[mid, 0]), float(kpiece[mid, 1])), 0.0))
    if jobs is None:  # a worker costs about a second to start: small builds stay here
        jobs = (os.cpu_count() or 1) if len(job_list) >= _AUTO_PARALLEL else 1
    n_proc = min(jobs, max(len(job_list), 1))
    if report is not None:
        report(f"coefficient table: {len(blocks)} blocks, {N} knee nodes, {len(job_list)} "
               f"grids, {n_proc} process{'es' if n_proc > 1 else ''}")
    results, used = _run_jobs(job_list, ctx, f, model, n_proc, report)
    dropped_max = max((r["dropped_max"] for r in results), default=0.0)
    if dropped_max > _ZERO_C:
        raise InputError(
            f"internal: an entry of C taken as structurally zero reaches {dropped_max:.3g} m"
        )
    # assemble: the rows of each block in job order, one grid per job
    nblk = len(blocks)
    node_grid = -np.ones((nblk, N), dtype=np.int64)
    grid_cut = [0]
    grid_cell = [0]
    cut_coord: list[int] = []
    cut_value: list[float] = []
    cut_stride: list[int] = []
    cell_row: list[NDArray[np.int64]] = []
    centres: list[FloatArray] = []
    M_parts: list[NDArray[Any]] = []
    block_row_start = [0]
    block_M_start = [0]
    rows = 0
    stats: dict[str, dict[str, Any]] = {}
    for b in range(nblk):
        res_b = [r for r in results if r["b"] == b]
        Mb = [r["M"] for r in res_b]
        for r in res_b:
            g = len(grid_cut) - 1
            if r["node"] >= 0:
                node_grid[b, r["node"]] = g
            else:
                node_grid[b, node_ok] = g
            for j, v, s in r["cuts"]:
                cut_coord.append(j)
                cut_value.append(v)
                cut_stride.append(s)
            grid_cut.append(len(cut_coord))
            cr = -np.ones(r["size"], dtype=np.int64)
            cr[r["tabled"]] = rows + np.arange(r["tabled"].size)
            rows += int(r["tabled"].size)
            cell_row.append(cr)
            grid_cell.append(grid_cell[-1] + r["size"])
            centres.append(r["centres"])
        M_b = np.concatenate(Mb) if Mb else np.zeros((0,), dtype=st.dtype)
        M_parts.append(M_b.reshape(-1))
        block_row_start.append(rows)
        block_M_start.append(block_M_start[-1] + M_b.size)
        blk = blocks[b]
        stats[str(b)] = {
            "coordinates": [model.coordinates[j] for j in blk.coords],
            "muscles": [paths.names[k] for k in blk.muscles],
            "columns": int(blk.columns.size),
            "expansions": int(block_row_start[-1] - block_row_start[-2]),
            "grids": len(res_b),
            "max_subdivisions": {model.coordinates[j]: max((r["S"][j] for r in res_b),
                                                           default=1) for j in blk.band},
            "refinements": int(sum(r["attempts"] for r in res_b)),
            "worst_probe_mm": (1e3 * max(w) if (w := [r["worst"] for r in res_b
                                                     if r["worst"] is not None]) else None),
            "seconds": float(sum(r["seconds"] for r in res_b)),
            "longest_grid_seconds": float(max((r["seconds"] for r in res_b), default=0.0)),
        }
    M = np.ascontiguousarray(np.concatenate(M_parts).astype(st.dtype, copy=False))
    del M_parts
    arrays: dict[str, np.ndarray] = {
        "theta_nodes": pos,
        "knee_range": np.array([lo, hi]),
        "ranges": rng_q,
        "box": box,
        "block_coord_start": np.cumsum([0] + [len(b.coords) for b in blocks]).astype(np.int64),
        "block_coords": np.array([j for b in blocks for j in b.coords], dtype=np.int64),
        "block_col_start": np.cumsum([0] + [b.columns.size for b in blocks]).astype(np.int64),
        "columns": np.concatenate([b.columns for b in blocks]).astype(np.int64),
        "block_row_start": np.array(block_row_start, dtype=np.int64),
        "block_M_start": np.array(block_M_start, dtype=np.int64),
        "M": M,
        "centres": np.ascontiguousarray(np.concatenate(centres)) if centres else np.zeros((0, n)),
        "node_grid": node_grid,
        "grid_cut_start": np.array(grid_cut, dtype=np.int64),
        "grid_cell_start": np.array(grid_cell, dtype=np.int64),
        "cut_coord": np.array(cut_coord, dtype=np.int64),
        "cut_value": np.array(cut_value, dtype=float),
        "cut_stride": np.array(cut_stride, dtype=np.int64),
        "cell_row": (np.concatenate(cell_row) if cell_row else np.zeros(0)).astype(np.int64),
    }
    meta: dict[str, Any] = {
        "table_format_version": TABLE_FORMAT_VERSION,
        **model_identity(model),
        "model_folder": str(model.description.folder),
        "limb_version": LIMB_VERSION,
        "units": {"C": "m (moment arm, r = -dL/dq; m per rad)", "L": "m", "angles": "rad"},
        "layout": {
            "values": "value index v: v < (n+2)*m: [C; C_txy * KNEE_TRANSLATION_SCALE] "
                      "row-major ((n+2) x m: the n coordinates then knee_tx, knee_ty); "
                      "v >= (n+2)*m: L of muscle v - (n+2)*m",
            "blocks": "block b: coordinates block_coords[block_coord_start[b]:...+1] "
                      "(sorted), value columns columns[block_col_start[b]:...], rows "
                      "block_row_start[b]:..., M[block_M_start[b]:...] = (rows, K_b, P_b)",
            "monomials": "per block: 1, d_c for its coordinates c, d_a*d_b for its pairs "
                         "a<=b (row-major), d = q - centre",
            "cells": "block b at node i: grid g = node_grid[b, i] (-1: none); lattice index "
                     "sum stride*[q[coord] >= value] over cuts grid_cut_start[g]:...; row = "
                     "cell_row[grid_cell_start[g] + index] (-1: not tabled)",
            "interpolation": ("(1-t) T_i(q) + t T_{i+1}(q)" if st.knee_interpolation == "blend"
                              else "T_i(q) if t < 0.5 else T_{i+1}(q)")
                             + ", second-order Taylor T per block, node and cell",
        },
        "knee_interpolation": st.knee_interpolation,
        **_band_meta(members),
        "band": {
            "knee_range": [lo, hi],
            "source": bd.source,
            "members": len(members),
        },
        "grid": {
            "knee_step": step,
            "n_nodes": int(N),
            "n_expansions": int(rows),
            "knee_breakpoints": [float(b) for b in brk.get(kn, []) if lo < b < hi],
            "breakpoints": {model.coordinates[j]: v for j, v in sorted(brk.items())},
            "blocks": stats,
            "direct_evaluations": int(sum(r["evals"] for r in results)),
        },
        "settings": asdict(st),
        "main": MAIN_COORDINATE,
    }
    table = CoefficientTable(arrays, meta)
    if st.check_points:
        meta["interpolation_error"] = measure_error(table, paths, st.check_points, st.seed)
    meta["build_seconds"] = time.perf_counter() - t_start
    meta["build_processes"] = used
    p = Path(path)
    save_artefact(p, TABLE_KIND, meta, arrays)
    if report is not None:
        report(f"coefficient table: wrote {p} ({p.stat().st_size / 1e6:.1f} MB) in "
               f"{meta['build_seconds']:.1f} s")
    return BuildReport(
        p, int(N), int(rows), p.stat().st_size, float(meta["build_seconds"]),
        dict(meta.get("interpolation_error", {})), used,
    )


if __name__ == "__main__":  # pragma: no cover - the worker processes of a parallel build
    sys.exit(_worker_main())
