"""The numba options of the online kernels, in one place.

The kernels of the tick are plain functions of preallocated arrays: they allocate nothing and
return no array. numba's reference counting (NRT) is then pure overhead: with it every array
argument of every compiled call is counted on entry and released on exit, two out-of-line
calls per array (the tick's hundred arrays, the table lookup's two dozen, the chain's dozen:
about 0.5 us of a 3.4 us tick on the development VM). :func:`kernel_jit` compiles without it
(numba's ``_nrt=False``); a kernel that allocates scratch says so (``alloc=True``: e.g.
:func:`online.dual_kernels.residual_solve`) and keeps it.

A kernel compiled without NRT must not return an array (or a view, or a tuple holding one):
its caller would release a reference it was never given. Allocating in it fails to compile.

Both options are set explicitly on every kernel: numba lets a callee that does not set
``nrt`` or ``forceinline`` inherit them from the function that first compiles it, so a kernel
would otherwise take whichever setting its first caller had. ``inline=True`` marks a kernel
``alwaysinline`` for LLVM (numba's ``forceinline``): its arguments are then not passed at all
(:func:`online.tick.tick` in its packed wrappers: ~150 arguments, 0.15 us a call; the
tick's small hot kernels, the four-bar and checks, the chain, the lookup and its cells and
sums, the closed form and the knee split, into the tick: another 0.2 us).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba

__all__ = ["FASTMATH", "bound_entry", "kernel_jit"]

FASTMATH = frozenset({"reassoc", "contract"})
"""The fast-math flags of the arithmetic kernels: reassociation and fused multiply-adds only
(no ``nnan``/``ninf``: the kernels' NaN and finiteness checks stay exact)."""


def kernel_jit(*, fastmath: bool = True, alloc: bool = False,
           inline: bool = False) -> Callable[[Callable[..., Any]], Any]:
    """The ``numba.njit`` decorator of an online kernel: cached, ``nogil``, with
    :data:`FASTMATH` (``fastmath``), without reference counting unless ``alloc``, inlined
    into its callers by LLVM with ``inline``."""
    opts: dict[str, Any] = {"cache": True, "nogil": True, "_nrt": alloc,
                            "forceinline": inline}
    if fastmath:
        opts["fastmath"] = set(FASTMATH)
    return numba.njit(**opts)  # type: ignore[no-any-return]


def bound_entry(dispatcher: Any, *args: Any) -> Callable[..., Any]:
    """The compiled entry point of ``dispatcher`` for the types of ``args``, to call with
    those very objects only (a caller's fixed arguments, e.g. the tick's pack).

    A numba dispatcher types every argument on every call before it picks the compiled
    function (its ``typeof`` of the tick's int64 (k, 3) pack and its solve code: ~0.2 us of a
    2.6 us tick on the development VM). The entry point of the signature skips that: it
    unboxes the arguments as that signature's types without checking them, so it is only
    safe for arguments of exactly these types, which is why this takes the arguments
    themselves and the caller keeps passing the same objects. The signature is compiled (or
    loaded from the cache) here if it is not yet. Where numba does not expose the entry point
    (a version without ``overloads[...].entry_point``), the dispatcher itself is returned.
    """
    try:
        sig = tuple(numba.typeof(a) for a in args)
        cres = dispatcher.overloads.get(sig)
        if cres is None:
            dispatcher.compile(sig)
            cres = dispatcher.overloads[sig]
        entry = cres.entry_point
    except (AttributeError, KeyError, TypeError):  # pragma: no cover - numba internals moved
        return dispatcher  # type: ignore[no-any-return]
    return entry  # type: ignore[no-any-return]
