"""Packed kernel arguments: many arrays passed to a compiled call as two int64 arrays.

Each array argument of a numba call is unboxed on every call (~80 ns each on this VM): an
80-argument tick would spend about half of its time there. A :class:`Pack` holds the arrays of
an ordered argument list (:data:`online.tick.TICK_SPEC`, made of the rooms' bundles,
:mod:`limb.layout`) as their addresses ``addr`` (k,) and shapes ``shape`` (k, 3), and the
scalars as one float64 vector ``scalars``; the compiled wrapper views the arrays in place with
``numba.carray`` (:func:`view1`, :func:`view2`, :func:`view3`) and passes everything on.

The wrapper is *generated* from the same list (:func:`render_packed`) into a committed module
(``online/tick_packed.py``; ``python -m online.packing`` rewrites it, a test checks that it is
current), so the argument order has one source: the list.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from limb.errors import InputError
from limb.layout import Layout

__all__ = ["Pack", "render_packed", "table_at", "view1", "view2", "view3"]

ArgSpec = Sequence[tuple[str, Layout]]


class Pack:
    """The arguments of a generated packed kernel for the ordered list ``spec``: ``addr``
    (k,) and ``shape`` (k, 3) int64 for its arrays (in list order), ``scalars`` (float64) for
    its scalars (in list order; integers and booleans stored exactly).

    Every array is checked once here against its layout (C-contiguous, dtype, ndim) and
    referenced by the pack, so the addresses stay valid while the pack lives. The compiled
    kernel reads and writes the arrays themselves: the caller's output buffers are updated in
    place (do not rebind them). :meth:`slot` gives a scalar's position in ``scalars``, for
    switches set per call.

    ``table`` (k + 1 + len(inputs), 4) holds the same addresses and shapes in one array, then
    the scalars vector's, then those of ``inputs`` (float64 arrays the caller fills before
    each call, e.g. ``q``, ``Fe``, ``Pe``, ``Me``): the self-contained wrapper takes only it,
    one array to unbox per call."""

    def __init__(self, spec: ArgSpec, values: Mapping[str, Any],
                 inputs: Mapping[str, np.ndarray] | None = None):
        missing = [nm for nm, _ in spec if nm not in values]
        if missing:
            raise InputError(f"Pack: missing {', '.join(missing)}")
        arrays = [(nm, lay) for nm, lay in spec if lay.ndim > 0]
        scalars = [nm for nm, lay in spec if lay.ndim == 0]
        self.spec = tuple(spec)
        self.arrays: list[np.ndarray] = []
        self.addr = np.zeros(len(arrays), dtype=np.int64)
        self.shape = np.zeros((len(arrays), 3), dtype=np.int64)
        for j, (nm, lay) in enumerate(arrays):
            a = values[nm]
            if (not isinstance(a, np.ndarray) or a.dtype != np.dtype(lay.dtype)
                    or a.ndim != lay.ndim or not a.flags["C_CONTIGUOUS"]):
                raise InputError(f"Pack: {nm} must be {lay.describe()}")
            self.arrays.append(a)
            self.addr[j] = a.ctypes.data
            self.shape[j, :lay.ndim] = a.shape
        self.scalars = np.array([float(values[nm]) for nm in scalars])
        self._slots = {nm: k for k, nm in enumerate(scalars)}
        self._arrays = {nm: a for (nm, _), a in zip(arrays, self.arrays, strict=True)}
        # one (k + 1 + inputs, 4) int64 table for the self-contained wrapper: the arrays'
        # addresses and shapes, then the scalars vector, then the per-call inputs
        ins = list(inputs or {})
        self.inputs = {nm: np.ascontiguousarray(inputs[nm], dtype=np.float64)
                       for nm in ins} if inputs else {}
        rows = self.arrays + [self.scalars] + [self.inputs[nm] for nm in ins]
        self.table = np.zeros((len(rows), 4), dtype=np.int64)
        for j, a in enumerate(rows):
            self.table[j, 0] = a.ctypes.data
            self.table[j, 1:1 + a.ndim] = a.shape

    def table_with(self, inputs: Mapping[str, np.ndarray]) -> np.ndarray:
        """A copy of :attr:`table` whose per-call inputs are the arrays ``inputs`` instead
        (the same names, C-contiguous float64 arrays of the same shapes, kept alive by the
        caller): a second caller of the self-contained wrapper with buffers of its own.

        Raises
        ------
        InputError : another name, shape or layout.
        """
        if list(inputs) != list(self.inputs):
            raise InputError(f"Pack.table_with: inputs {', '.join(inputs)}, expected "
                             f"{', '.join(self.inputs)}")
        table = self.table.copy()
        first = table.shape[0] - len(self.inputs)
        for j, (nm, a) in enumerate(inputs.items()):
            own = self.inputs[nm]
            if (not isinstance(a, np.ndarray) or a.dtype != np.float64
                    or a.shape != own.shape or not a.flags["C_CONTIGUOUS"]):
                raise InputError(f"Pack.table_with: {nm} must be a C-contiguous float64 "
                                 f"array of shape {own.shape}")
            table[first + j, 0] = a.ctypes.data
        return table

    def slot(self, name: str) -> int:
        """The position of scalar ``name`` in :attr:`scalars`."""
        return self._slots[name]

    def array(self, name: str) -> np.ndarray:
        """The array ``name`` of the pack (the caller's own object)."""
        return self._arrays[name]


@intrinsic
def _ptr(typingctx, addr):  # type: ignore[no-untyped-def]
    """An int64 address as a ``void*`` (for ``numba.carray``)."""
    if not isinstance(addr, types.Integer):
        return None

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(addr), codegen


@numba.njit(cache=True, nogil=True, inline="always")
def view1(a, s, j, dt):  # type: ignore[no-untyped-def]
    """Array ``j`` of a pack as a 1-d array of ``dt``."""
    return numba.carray(_ptr(a[j]), (s[j, 0],), dt)  # type: ignore[call-arg]


@numba.njit(cache=True, nogil=True, inline="always")
def view2(a, s, j, dt):  # type: ignore[no-untyped-def]
    """Array ``j`` of a pack as a 2-d array of ``dt``."""
    return numba.carray(_ptr(a[j]), (s[j, 0], s[j, 1]), dt)  # type: ignore[call-arg]


@numba.njit(cache=True, nogil=True, inline="always")
def tview1(p, j, dt):  # type: ignore[no-untyped-def]
    """Row ``j`` of a pack's ``table`` as a 1-d array of ``dt``."""
    return numba.carray(_ptr(p[j, 0]), (p[j, 1],), dt)  # type: ignore[call-arg]


@numba.njit(cache=True, nogil=True, inline="always")
def tview2(p, j, dt):  # type: ignore[no-untyped-def]
    """Row ``j`` of a pack's ``table`` as a 2-d array of ``dt``."""
    return numba.carray(_ptr(p[j, 0]), (p[j, 1], p[j, 2]), dt)  # type: ignore[call-arg]


@numba.njit(cache=True, nogil=True, inline="always")
def tview3(p, j, dt):  # type: ignore[no-untyped-def]
    """Row ``j`` of a pack's ``table`` as a 3-d array of ``dt``."""
    return numba.carray(_ptr(p[j, 0]), (p[j, 1], p[j, 2], p[j, 3]),  # type: ignore[call-arg]
                        dt)


@numba.njit(cache=True, nogil=True, inline="always")
def table_at(addr):  # type: ignore[no-untyped-def]
    """A pack's ``table`` (int64, 4 columns) from its address (:mod:`online.tick_call`); its
    rows are indexed, never bounded, so the row count is nominal."""
    return numba.carray(_ptr(addr), (1 << 16, 4), np.int64)  # type: ignore[call-arg]


@numba.njit(cache=True, nogil=True, inline="always")
def view3(a, s, j, dt):  # type: ignore[no-untyped-def]
    """Array ``j`` of a pack as a 3-d array of ``dt``."""
    return numba.carray(_ptr(a[j]), (s[j, 0], s[j, 1], s[j, 2]), dt)  # type: ignore[call-arg]


_NUMPY = {"float64": "np.float64", "float32": "np.float32", "int64": "np.int64",
          "bool": "np.bool_"}


def render_packed(name: str, target_module: str, target: str, leading: Sequence[str],
                  spec: ArgSpec, generator: str, *, self_name: str | None = None,
                  inputs: Sequence[str] = ()) -> str:
    """The source of ``name(<leading>, a, s, sc)``: a compiled wrapper that calls
    ``target_module.target(<leading>, <spec arguments in order>)`` with the arrays viewed from
    the pack (``a`` = :attr:`Pack.addr`, ``s`` = :attr:`Pack.shape`) and the scalars read from
    ``sc`` = :attr:`Pack.scalars`; with ``self_name``, also ``self_name(<leading not in
    inputs>, p)`` reading everything, the ``inputs`` among the leading arguments included,
    from ``p`` = :attr:`Pack.table`."""
    lines = [f'"""Generated by {generator} from the ordered argument list of '
             f':func:`{target_module}.{target}` — do not edit; regenerate with '
             f'``python -m online.packing``."""',
             "",
             "# ruff: noqa: E501",
             "import numba",
             "import numpy as np",
             "",
             "from online.packing import tview1, tview2, tview3, view1, view2, view3",
             f"from {target_module} import {target}",
             "",
             "",
             "@numba.njit(cache=True, nogil=True)",
             f"def {name}({', '.join(leading)}, a, s, sc):  # type: ignore[no-untyped-def]",
             f'    """:func:`{target_module}.{target}` with its arrays and scalars in a '
             f':class:`online.packing.Pack`."""',
             f"    return {target}(",
             ]
    lines += [f"        {x}," for x in leading]
    body: list[str] = []
    tbody: list[str] = []
    ja = js = 0
    n_arrays = sum(1 for _, lay in spec if lay.ndim > 0)
    for nm, lay in spec:
        if lay.ndim == 0:
            expr = {"int64": f"int(sc[{js}])", "float64": f"sc[{js}]",
                    "bool": f"sc[{js}] != 0.0"}[lay.dtype]
            texpr = expr
            js += 1
        else:
            expr = f"view{lay.ndim}(a, s, {ja}, {_NUMPY[lay.dtype]})"
            texpr = f"tview{lay.ndim}(p, {ja}, {_NUMPY[lay.dtype]})"
            ja += 1
        body.append(f"        {expr},  # {nm}")
        tbody.append(f"        {texpr},  # {nm}")
    lines += body
    lines.append("    )")
    if self_name:
        own = [x for x in leading if x not in inputs]
        lines += ["", "", "@numba.njit(cache=True, nogil=True)",
                  f"def {self_name}({', '.join(own + ['p'])}):  # type: ignore[no-untyped-def]",
                  f'    """:func:`{target_module}.{target}` with everything, its per-call inputs '
                  f'({", ".join(inputs)}) included, in one :attr:`online.packing.Pack.table`."""',
                  f"    sc = tview1(p, {n_arrays}, np.float64)",
                  f"    return {target}("]
        k = 0
        for x in leading:
            if x in inputs:
                lines.append(f"        tview1(p, {n_arrays + 1 + k}, np.float64),  # {x}")
                k += 1
            else:
                lines.append(f"        {x},")
        lines += tbody
        lines.append("    )")
    return "\n".join(lines) + "\n"


def _tick_source() -> str:
    from online.tick import TICK_INPUTS, TICK_LEADING, TICK_SPEC

    return render_packed("tick_packed", "online.tick", "tick", TICK_LEADING, TICK_SPEC,
                         "online.packing", self_name="tick_self", inputs=TICK_INPUTS)


TICK_PACKED_PATH = Path(__file__).with_name("tick_packed.py")


def main(argv: Sequence[str] | None = None) -> int:  # pragma: no cover - a developer tool
    """Rewrite ``online/tick_packed.py`` from :data:`online.tick.TICK_SPEC`."""
    TICK_PACKED_PATH.write_text(_tick_source())
    print(f"wrote {TICK_PACKED_PATH}", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
