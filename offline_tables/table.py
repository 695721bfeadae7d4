"""Build the offline coefficient table over the functional-DOF band (``limb tables build``).

What is tabled and how it is interpolated is documented in :mod:`online.table` (the reader).
In short: nodes in knee flexion at most ``h`` apart (default 3 % of the knee span; the paper
uses 1 %) with extra nodes on both sides of every geometric breakpoint; at each node the band
box is cut into cells (at the other coordinates' breakpoints, and into equal slices where the
curvature needs it) and each cell holds the second-order Taylor expansion of ``f = [C; L]`` in
all ``n`` coordinates about its middle.

Breakpoints
    For each coordinate, the values where the muscle geometry is not smooth: every
    ``ConditionalPathPoint`` switch (``v = lo - tol`` and ``v = hi + tol`` with
    ``v = s q``, ``tol = limb.paths.COND_TOL``; ``C`` jumps there) and every knot of the
    ``MovingPathPoint`` splines (a derivative of ``C`` jumps there; outside its knots a SimmSpline
    is linear). Knee breakpoints split the knee nodes; the other coordinates' breakpoints that
    fall inside the band split it into cells, each with its own expansions.

Derivatives
    By finite differences of the analytic ``C`` (:meth:`limb.paths.MusclePaths.at`) with step
    ``h_fd`` (default 1e-3 rad), never across a breakpoint: central 3-point stencils
    ``f_j = (f(+h) - f(-h)) / 2h``, ``f_jj = (f(+h) - 2 f(0) + f(-h)) / h^2``, one-sided
    ``f_j = (-3 f(0) + 4 f(h) - f(2h)) / 2h``, ``f_jj = (f(0) - 2 f(h) + f(2h)) / h^2`` next to a
    breakpoint (``h`` shrunk to a third of the piece when the piece is shorter than ``2 h``), and
    mixed ``f_jk`` as the tensor product of the two first-derivative stencils. ``L`` uses the
    exact relations ``dL/dq = -C`` and ``d2L/dq_j dq_k = -(dC_j/dq_k + dC_k/dq_j) / 2``.

Accuracy check
    After the build, ``check_points`` configurations drawn uniformly in the band (seeded) are
    looked up and compared with direct computation; the maximum and RMS moment-arm (entries of
    ``C``) and length errors [mm] are stored in the table's ``meta["interpolation_error"]``.
"""

from __future__ import annotations

import itertools
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from limb import __version__ as LIMB_VERSION
from limb.artefact import save_artefact
from limb.conventions import FROM_OPENSIM, MAIN_COORDINATE
from limb.errors import InputError
from limb.model import LimbModel
from limb.paths import COND_TOL, MusclePaths
from offline_tables.fdof import FunctionalDOF, generic_squat
from online.table import (
    KNEE_TRANSLATION_SCALE,
    TABLE_FORMAT_VERSION,
    TABLE_KIND,
    CoefficientTable,
    model_identity,
    monomial_pairs,
)

__all__ = ["BuildReport", "BuildSettings", "breakpoints", "build_table", "measure_error"]

FloatArray = NDArray[np.float64]
_NODE_EPS = 1e-7
"""Offset [rad] of a breakpoint node's expansion centre into its own piece."""
_CELL_EPS = 1e-6
"""Distance [rad] kept from a switch when probing the error of an expansion."""
_ZERO_C = 1e-10
"""An entry of C below this everywhere [m] is structurally zero and not stored."""


@dataclass(frozen=True)
class BuildSettings:
    """Table build settings.

    Attributes
    ----------
    knee_step : largest knee step ``h`` [rad], in (0, 1); ``None``: ``knee_step_fraction`` of
        the span.
    knee_step_fraction : step as a fraction of the knee span (default 0.03; the paper uses 1 %,
        but the expansions are second order in the knee too: on the generic band 1 %, 2 % and
        5 % gave a max moment-arm error of 0.050, 0.047 and 0.074 mm with 80, 58 and 39 MB).
    fd_step : finite-difference step ``h_fd`` [rad], in [1e-6, 1e-2].
    check_points : random in-band configurations for the accuracy check (0: skip).
    seed : seed of the accuracy check's generator (``numpy.random.default_rng``).
    axis_tolerance : per-axis moment-arm error budget [m]: at each node the band is cut into
        ``S_j = ceil((e_j / axis_tolerance)^(1/3))`` equal cells along coordinate ``j``, with
        ``e_j`` the error of the single expansion at the box edge along ``j`` (the error of a
        second-order expansion scales with the cube of the distance), rounded up to an odd
        count so that the mean curve is inside a cell. 0: no subdivision.
    max_subdivisions : upper bound of ``S_j``.
    node_tolerance : after subdividing, the node's cells are checked against direct
        computation at ``probes`` random points of the box and its corners; while the error
        exceeds ``node_tolerance`` [m], the coordinate whose offset contributes most to the
        worst probe's error (the error drop when it is moved back to its cell centre) gets two
        more cells (at most ``refinements`` times).
    probes : random points per node for that check.
    refinements : the most refinement rounds per node (0: no check).
    dtype : storage type of the expansion coefficients, ``"float32"`` (default: half the size
        and memory traffic; its rounding, ~1e-8 m, is far below the interpolation error) or
        ``"float64"``.

    Raises
    ------
    InputError : a setting outside its range (as above; ``knee_step_fraction`` in (0, 0.5],
        ``axis_tolerance >= 0``, ``max_subdivisions >= 1``, ``check_points >= 0``).
    """

    knee_step: float | None = None
    knee_step_fraction: float = 0.03
    fd_step: float = 1e-3
    check_points: int = 2000
    seed: int = 0
    axis_tolerance: float = 1e-4
    max_subdivisions: int = 7
    node_tolerance: float = 8e-5
    probes: int = 24
    refinements: int = 3
    dtype: str = "float32"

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
        if self.dtype not in ("float32", "float64"):
            raise InputError(f"dtype '{self.dtype}' is not allowed; valid: float32, float64")
        if self.check_points < 0:
            raise InputError(f"check_points = {self.check_points} must be >= 0")


@dataclass(frozen=True)
class BuildReport:
    """What a build wrote: path, sizes, time and the measured interpolation error."""

    path: Path
    n_nodes: int
    n_expansions: int
    file_bytes: int
    build_seconds: float
    error: dict[str, Any]


def breakpoints(model: LimbModel) -> dict[int, list[float]]:
    """Geometric breakpoints [rad] per coordinate index (see the module docstring), inside the
    open coordinate ranges, sorted and de-duplicated (closer than 1e-9 rad)."""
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


def _expansion(
    f: Callable[[FloatArray], tuple[FloatArray, FloatArray]],
    x: FloatArray,
    pieces: Sequence[tuple[float, float]],
    h: float,
    pairs: NDArray[np.intp],
) -> FloatArray:
    """Monomial-coefficient matrix M (K, P) of the second-order expansion of [C; L] at x."""
    n = x.size
    kinds = [_stencil(float(x[j]), pieces[j][0], pieces[j][1], h) for j in range(n)]
    cache: dict[tuple[tuple[int, int], ...], FloatArray] = {}
    L0: FloatArray | None = None

    def zero(j: int) -> int:
        return 1 if kinds[j][0] == "c" else 0

    def val(key: tuple[tuple[int, int], ...]) -> FloatArray:
        nonlocal L0
        kk = tuple(sorted((j, u) for j, u in key if u != zero(j)))
        if kk not in cache:
            q = x.copy()
            for j, u in kk:
                q[j] += _OFF[kinds[j][0]][u] * kinds[j][1]
            C, L = f(q)
            cache[kk] = C.reshape(-1)
            if not kk:
                L0 = L
        return cache[kk]

    C0 = val(())
    nm = C0.size
    assert L0 is not None
    m = L0.size
    nr = nm // m  # coefficient rows: n coordinates (+ the knee translations)
    d1 = np.zeros((n, nm))
    d2 = np.zeros((n, n, nm))
    for j in range(n):
        kind, hj = kinds[j]
        w1 = _W1[kind] / hj
        w2 = _W2 / hj**2
        for u in range(3):
            fv = val(((j, u),))
            d1[j] += w1[u] * fv
            d2[j, j] += w2[u] * fv
    for j, k in itertools.combinations(range(n), 2):
        wj = _W1[kinds[j][0]] / kinds[j][1]
        wk = _W1[kinds[k][0]] / kinds[k][1]
        acc = np.zeros(nm)
        for u in range(3):
            for v in range(3):
                w = wj[u] * wk[v]
                if w != 0.0:
                    acc += w * val(((j, u), (k, v)))
        d2[j, k] = d2[k, j] = acc
    K = 1 + n + pairs.shape[0]
    M = np.zeros((K, nm + m))
    M[0, :nm] = C0
    M[0, nm:] = L0
    C0m = C0.reshape(nr, m)
    for j in range(n):
        M[1 + j, :nm] = d1[j]
        M[1 + j, nm:] = -C0m[j]
    dC = d1.reshape(n, nr, m)  # dC[k, j, :] = d C_j / d q_k
    for r, (a, b) in enumerate(pairs):
        fac = 0.5 if a == b else 1.0
        M[1 + n + r, :nm] = fac * d2[a, b]
        hess_L = -0.5 * (dC[b, a] + dC[a, b])
        M[1 + n + r, nm:] = fac * hess_L
    return M


def _odd(s: int) -> int:
    """``s`` rounded up to an odd count, so that the mean curve lies inside the middle cell
    (no cell boundary, hence no small jump of the lookup, on the most visited line)."""
    return s if s % 2 else s + 1


def _pieces(
    n: int, kn: int, knee_piece: tuple[float, float], x: FloatArray, brk: dict[int, list[float]]
) -> list[tuple[float, float]]:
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


def _taylor_error(
    M: FloatArray, x: FloatArray, q: FloatArray,
    f: Callable[[FloatArray], tuple[FloatArray, FloatArray]] | None, pairs: NDArray[np.intp],
    C_ref: FloatArray | None = None,
) -> float:
    """max |C_expansion(q) - C(q)| [m] of the expansion M about x (C(q) = C_ref if given)."""
    d = q - x
    w = np.concatenate([[1.0], d, d[pairs[:, 0]] * d[pairs[:, 1]]])
    if C_ref is None:
        assert f is not None
        C_ref = f(q)[0].reshape(-1)
    return float(np.abs(w @ M[:, :C_ref.size] - C_ref).max())


def _probes(
    dlo: FloatArray, dhi: FloatArray, x0: FloatArray, band: Sequence[int], kn: int,
    knee_piece: tuple[float, float], k: int, rng: np.random.Generator,
) -> list[FloatArray]:
    """Verification points of a node: ``k`` random points of its box (knee within its piece,
    at most one knee step away) and the box corners of the band coordinates."""
    out: list[FloatArray] = []
    a, b = knee_piece
    for _ in range(k):
        q = x0.copy()
        for j in band:
            q[j] = rng.uniform(dlo[j], dhi[j])
        q[kn] = rng.uniform(max(a, dlo[kn]) + _CELL_EPS, min(b, dhi[kn]) - _CELL_EPS)
        out.append(q)
    for corner in itertools.product((0, 1), repeat=len(band)):
        q = x0.copy()
        for j, c in zip(band, corner, strict=True):
            q[j] = dhi[j] if c else dlo[j]
        out.append(q)
    return out


def _cells(
    f: Callable[[FloatArray], tuple[FloatArray, FloatArray]],
    x0: FloatArray, dlo: FloatArray, dhi: FloatArray, S: NDArray[np.int64],
    geo: dict[int, list[float]], band: Sequence[int], n: int, kn: int,
    kpc: tuple[float, float], brk: dict[int, list[float]], h: float,
    pairs: NDArray[np.intp], M0: FloatArray,
) -> tuple[dict[int, list[float]], dict[int, int], list[tuple[FloatArray, FloatArray]]]:
    """Cuts per coordinate, strides and the (centre, expansion) of each cell, in row order."""
    cuts: dict[int, list[float]] = {}
    for j in band:
        uni = [float(v) for v in np.linspace(dlo[j], dhi[j], int(S[j]) + 1)[1:-1]]
        cj = sorted(set(uni) | set(geo[j]))
        if cj:
            cuts[j] = cj
    strides: dict[int, int] = {}
    stride = 1
    for j in sorted(cuts):
        strides[j] = stride
        stride *= len(cuts[j]) + 1
    coords = sorted(cuts)
    if not coords:
        return cuts, strides, [(x0, M0)]
    edges = {j: [float(dlo[j]), *cuts[j], float(dhi[j])] for j in coords}
    block: list[tuple[int, FloatArray]] = []
    for combo in itertools.product(*[range(len(cuts[j]) + 1) for j in coords]):
        x = x0.copy()
        idx = 0
        for j, u in zip(coords, combo, strict=True):
            x[j] = 0.5 * (edges[j][u] + edges[j][u + 1])
            idx += u * strides[j]
        block.append((idx, x))
    block.sort(key=lambda t: t[0])
    return cuts, strides, [(x, _expansion(f, x, _pieces(n, kn, kpc, x, brk), h, pairs))
                           for _, x in block]


def _direct(paths: MusclePaths) -> Callable[[FloatArray], tuple[FloatArray, FloatArray]]:
    def f(q: FloatArray) -> tuple[FloatArray, FloatArray]:
        g = paths.at(q, check=False)
        # rows: the n coordinates, then the knee translations (knee_tx, knee_ty) that the
        # online knee-force split needs
        # (scaled by KNEE_TRANSLATION_SCALE [m] so that the build's tolerance in metres
        # means the same for them as for the moment arms)
        return np.vstack([g.C, KNEE_TRANSLATION_SCALE * g.C_knee_translation]), g.lengths

    return f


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
        "sampler": "knee uniform on the span, others uniform in the band box",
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


def build_table(
    model: LimbModel,
    fdof: FunctionalDOF | None,
    path: str | os.PathLike[str],
    *,
    settings: BuildSettings | None = None,
    progress: bool = True,
) -> BuildReport:
    """Build the coefficient table of ``model`` over the band of ``fdof`` (default: the
    generic slow squat) and save it atomically at ``path`` (``.npz``; ``.json`` also works).

    Parameters
    ----------
    model : the fixed-base limb.
    fdof : the band (:class:`~offline_tables.fdof.FunctionalDOF` over the model's
        coordinates), or ``None``: :func:`~offline_tables.fdof.generic_squat`.
    path : the artefact file (``.npz`` or ``.json``).
    settings : :class:`BuildSettings` (default: the defaults).
    progress : show a progress bar per knee node (tqdm).

    Returns
    -------
    :class:`BuildReport` : path, nodes, expansions, file size [bytes], build time [s] and the
        measured interpolation error (with ``settings.check_points``).

    Raises
    ------
    InputError : a floating-base model, an fDOF over other coordinates or whose knee range
        does not overlap the model's; another extension than ``.npz``/``.json`` (when saving,
        after the build).
    """
    t_start = time.perf_counter()
    st = settings or BuildSettings()
    if model.floating_base:
        raise InputError("build the coefficient table on the fixed-base model "
                         "(floating_base=False): muscle paths do not depend on the pelvis pose")
    fd = fdof if fdof is not None else generic_squat(model.coordinates)
    if tuple(fd.coordinates) != tuple(model.coordinates):
        raise InputError(
            f"fDOF coordinates ({', '.join(fd.coordinates)}) differ from the model's "
            f"({', '.join(model.coordinates)}); fit it with the model's coordinates (locks)"
        )
    n = model.n
    kn = model.knee_index
    rng_q = model.ranges
    lo = max(fd.knee_range[0], float(rng_q[kn, 0]))
    hi = min(fd.knee_range[1], float(rng_q[kn, 1]))
    if not lo < hi:
        raise InputError(
            f"fDOF knee range [{math.degrees(fd.knee_range[0]):.2f}, "
            f"{math.degrees(fd.knee_range[1]):.2f}] deg does not overlap the model's knee "
            f"range [{math.degrees(rng_q[kn, 0]):.2f}, {math.degrees(rng_q[kn, 1]):.2f}] deg"
        )
    step = st.knee_step if st.knee_step is not None else st.knee_step_fraction * (hi - lo)
    brk = breakpoints(model)
    pos, kc, kpiece = _knee_nodes(lo, hi, brk.get(kn, []), step)
    N = pos.size
    mean = fd.mean(pos)
    mean[:, kn] = pos
    w = fd.half_width.copy()
    box = np.empty((N, 2, n))
    box[:, 0] = np.maximum(mean - w, rng_q[:, 0])
    box[:, 1] = np.minimum(mean + w, rng_q[:, 1])
    box[:, 0, kn] = lo
    box[:, 1, kn] = hi
    nonempty = np.all(box[:, 0] <= box[:, 1], axis=1)
    paths = MusclePaths(model)
    f = _direct(paths)
    pairs = monomial_pairs(n)
    band = [j for j in range(n) if j != kn]
    tol_axis = st.axis_tolerance
    rng_probe = np.random.default_rng(st.seed + 1)
    # structurally zero entries of C (a muscle that does not span a coordinate): |C| < 1e-10 m
    # at 16 random configurations; they are not stored (checked at every centre below)
    m = paths.m
    probe_rng = np.random.default_rng(12345)
    nr = n + 2  # coefficient rows: coordinates, then knee_tx, knee_ty
    cmax = np.zeros(nr * m)
    for _ in range(16):
        cmax = np.maximum(cmax, np.abs(f(probe_rng.uniform(rng_q[:, 0], rng_q[:, 1]))[0]
                                       .reshape(-1)))
    nz = cmax > _ZERO_C
    columns = np.concatenate([np.flatnonzero(nz), nr * m + np.arange(m)]).astype(np.int64)
    dropped = np.flatnonzero(~nz)
    dropped_max = 0.0
    dtype = np.dtype(st.dtype)
    M_list: list[NDArray[Any]] = []
    centres_list: list[FloatArray] = []
    row_base = -np.ones(N, dtype=np.int64)
    cut_start = np.zeros(N + 1, dtype=np.int64)
    cut_coord: list[int] = []
    cut_value: list[float] = []
    cut_stride: list[int] = []
    subdiv = np.ones((N, n), dtype=np.int64)
    it: Any = range(N)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="coefficient table", unit="node")
    for i in it:
        cut_start[i] = len(cut_coord)
        if not nonempty[i]:
            continue
        nb = [k for k in (i - 1, i, i + 1) if 0 <= k < N and nonempty[k]]
        dlo = box[nb, 0].min(axis=0)
        dhi = box[nb, 1].max(axis=0)
        kpc = (float(kpiece[i, 0]), float(kpiece[i, 1]))
        geo = {j: [v for v in brk.get(j, []) if dlo[j] < v < dhi[j]] for j in band}
        # 1. home expansion at the box centre (on the mean's side of any switch); its error at
        #    the box edges along each axis gives the subdivision S_j ~ (e_j / tol)^(1/3)
        x0 = 0.5 * (dlo + dhi)
        x0[kn] = kc[i]
        pieces0 = _pieces(n, kn, kpc, x0, brk)
        M0 = _expansion(f, x0, pieces0, st.fd_step, pairs)
        S = np.ones(n, dtype=np.int64)
        for j in band:
            if tol_axis <= 0 or st.max_subdivisions <= 1:
                break
            e = 0.0
            a_, b_ = pieces0[j]
            for v in (max(dlo[j], a_ + _CELL_EPS), min(dhi[j], b_ - _CELL_EPS)):
                q = x0.copy()
                q[j] = v
                e = max(e, _taylor_error(M0, x0, q, f, pairs))
            S[j] = _odd(min(st.max_subdivisions,
                            max(1, math.ceil((e / tol_axis) ** (1 / 3) - 1e-9))))
        subdiv[i] = S
        # 2. cells: uniform subdivision of the box merged with the geometric switches, one
        #    expansion per cell at its middle; 3. verify at the box corners and random probes,
        #    refining the coordinate with the largest estimated remaining error
        probes = _probes(dlo, dhi, x0, band, kn, kpc, st.probes, rng_probe)
        ref = [f(q)[0].reshape(-1) for q in probes]
        for _attempt in range(st.refinements + 1):
            cuts, strides, block = _cells(f, x0, dlo, dhi, S, geo, band, n, kn, kpc, brk,
                                          st.fd_step, pairs, M0)
            if st.refinements == 0 or tol_axis <= 0:
                break
            worst, wq, wx, wM = 0.0, x0, x0, M0
            for q, cq in zip(probes, ref, strict=True):
                idx = 0
                for j in cuts:
                    idx += int(np.searchsorted(cuts[j], q[j], side="right")) * strides[j]
                xx, Mx = block[idx]
                e = _taylor_error(Mx, xx, q, None, pairs, cq)
                if e > worst:
                    worst, wq, wx, wM = e, q, xx, Mx
            if worst <= st.node_tolerance:
                break
            # refine the coordinate whose offset contributes most at the worst probe: the
            # error drop when that coordinate is moved back to its cell centre
            score: list[tuple[float, int]] = []
            for j in band:
                if S[j] + 2 > st.max_subdivisions:
                    continue
                qj = wq.copy()
                qj[j] = wx[j]
                score.append((worst - _taylor_error(wM, wx, qj, f, pairs), j))
            if not score:
                break
            jb = max(score)[1]
            S[jb] = _odd(int(S[jb]) + 1)
        subdiv[i] = S
        row_base[i] = len(M_list)
        for j in sorted(cuts):
            for v in cuts[j]:
                cut_coord.append(j)
                cut_value.append(v)
                cut_stride.append(strides[j])
        for xx, Mx in block:
            dropped_max = max(dropped_max, float(np.abs(Mx[0, dropped]).max(initial=0.0)))
            M_list.append(Mx[:, columns].astype(dtype))
            centres_list.append(xx)
    cut_start[N] = len(cut_coord)
    if dropped_max > _ZERO_C:
        raise InputError(
            f"internal: an entry of C taken as structurally zero reaches {dropped_max:.3g} m"
        )
    M = np.ascontiguousarray(np.array(M_list, dtype=dtype))
    del M_list
    centres = np.array(centres_list)
    arrays: dict[str, np.ndarray] = {
        "theta_nodes": pos,
        "mean_nodes": mean,
        "box": box,
        "half_width": w,
        "ranges": np.array(rng_q, dtype=float),
        "knee_range": np.array([lo, hi]),
        "centres": centres,
        "M": M,
        "row_base": row_base,
        "cut_start": cut_start,
        "cut_coord": np.array(cut_coord, dtype=np.int64),
        "cut_value": np.array(cut_value, dtype=float),
        "cut_stride": np.array(cut_stride, dtype=np.int64),
        "pairs": pairs.astype(np.int64),
        "columns": columns,
    }
    meta: dict[str, Any] = {
        "table_format_version": TABLE_FORMAT_VERSION,
        **model_identity(model),
        "limb_version": LIMB_VERSION,
        "units": {"C": "m (moment arm, r = -dL/dq; m per rad)", "L": "m", "angles": "rad"},
        "layout": {
            "M": "rows x K monomials x P values; P = columns of [C.ravel() (row-major, "
                 "(n+2)*m: the n coordinates then knee_tx, knee_ty), L (m)] listed in array "
                 "'columns' (structurally zero C entries dropped)",
            "monomials": "1, d_1..d_n, d_a*d_b for pairs a<=b (array 'pairs'), d = q - centre",
            "interpolation": "(1-t) T_i(q) + t T_{i+1}(q), second-order Taylor T per node/cell",
        },
        "fdof": fd.to_dict(),
        "band": {
            "knee_range": [lo, hi],
            "half_width": {c: float(w[j]) for j, c in enumerate(model.coordinates) if j != kn},
        },
        "grid": {
            "knee_step": step,
            "n_nodes": int(N),
            "n_expansions": int(M.shape[0]),
            "knee_breakpoints": [float(b) for b in brk.get(kn, []) if lo < b < hi],
            "breakpoints": {model.coordinates[j]: v for j, v in sorted(brk.items())},
            "max_subdivisions": {c: int(subdiv[:, j].max()) for j, c in
                                 enumerate(model.coordinates) if j != kn},
        },
        "settings": asdict(st),
        "main": MAIN_COORDINATE,
    }
    table = CoefficientTable(arrays, meta)
    if st.check_points:
        meta["interpolation_error"] = measure_error(table, paths, st.check_points, st.seed)
    meta["build_seconds"] = time.perf_counter() - t_start
    p = Path(path)
    save_artefact(p, TABLE_KIND, meta, arrays)
    return BuildReport(
        p, int(N), int(M.shape[0]), p.stat().st_size, float(meta["build_seconds"]),
        dict(meta.get("interpolation_error", {})),
    )
