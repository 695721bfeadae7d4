"""The compiled tick as a CPython built-in function of no arguments.

A session's tick calls :func:`online.tick_packed.tick_self` with the same two objects every
time: its solve code and its pack's table. Through numba's entry point
(:func:`online.jit.bound_entry`) that call costs about 0.3 us on the development VM before the
tick starts: the argument tuple, unboxing an int and an array, boxing the flags. Here the two
are folded into one Python int (the table's address, 8-byte aligned, with the code in its low
three bits), bound as ``self`` of a built-in function of CPython's ``METH_NOARGS`` convention
whose C body is the compiled :func:`_tick_noargs`: the call is then a plain C call (about
0.07 us), and the result the same flags.

The built-in is made with CPython's stable C API (``PyCFunction_NewEx``, one static
``PyMethodDef``) through :mod:`ctypes`; where that is missing :func:`tick_call` falls back to the
entry point. An error inside the compiled tick (none is expected: the kernels flag bad values
instead of raising) is printed by numba and raised as ``SystemError``, never swallowed.

The caller keeps the table alive: the int does not reference it (the session's tick closure
holds both).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

from online.jit import bound_entry
from online.packing import table_at
from online.tick_packed import tick_self

__all__ = ["tick_call"]

@intrinsic
def _long_value(typingctx, obj):  # type: ignore[no-untyped-def]
    """``PyLong_AsLongLong(obj)`` for a borrowed ``PyObject*``."""
    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return context.get_python_api(builder).long_as_longlong(args[0])

    return types.int64(types.voidptr), codegen


@intrinsic
def _long_new(typingctx, value):  # type: ignore[no-untyped-def]
    """``PyLong_FromLongLong(value)``: a new reference."""
    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return context.get_python_api(builder).long_from_longlong(args[0])

    return types.voidptr(types.int64), codegen


def _tick_noargs(self, _unused):  # type: ignore[no-untyped-def]
    """``METH_NOARGS`` body: ``self`` is ``table address | solve code``. Compiled on first
    use (:func:`_address`: numba compiles a ``cfunc`` when it is decorated, so not at import)."""
    v = _long_value(self)  # type: ignore[call-arg,var-annotated]
    return _long_new(tick_self(v & 7, table_at(v & ~7)))  # type: ignore[call-arg]


_COMPILED: list[Any] = []


def _address() -> int:
    """The address of the compiled :func:`_tick_noargs` (compiled, or loaded from numba's
    cache, at the first call; ``limb warmup`` makes that call)."""
    if not _COMPILED:
        _COMPILED.append(numba.cfunc(types.voidptr(types.voidptr, types.voidptr),
                                     cache=True)(_tick_noargs))
    return int(_COMPILED[0].address)


class _PyMethodDef(ctypes.Structure):
    _fields_ = [("ml_name", ctypes.c_char_p), ("ml_meth", ctypes.c_void_p),
                ("ml_flags", ctypes.c_int), ("ml_doc", ctypes.c_char_p)]


_METH_NOARGS = 0x0004
_DEF: _PyMethodDef | None = None  # one static definition for every session (kept for good)


def _new_function(value: int) -> Callable[[], int]:
    global _DEF
    if _DEF is None:
        _DEF = _PyMethodDef(b"tick", _address(), _METH_NOARGS,
                            b"The session's compiled tick (online.tick_call).")
    new = ctypes.pythonapi.PyCFunction_NewEx
    new.restype = ctypes.py_object
    new.argtypes = [ctypes.POINTER(_PyMethodDef), ctypes.py_object, ctypes.c_void_p]
    return new(ctypes.byref(_DEF), value, None)  # type: ignore[no-any-return]


def tick_call(code: int, table: np.ndarray) -> Callable[[], Any]:
    """``f()`` equal to ``tick_self(code, table)`` (the flags), for the caller to keep with
    ``table``. ``code`` is a solve code (0-7) and ``table`` a pack's C-contiguous int64
    ``(k, 4)`` table; otherwise, or without CPython's C API, the numba entry point is bound
    to the two instead (:func:`online.jit.bound_entry`)."""
    addr = int(table.ctypes.data)
    if (0 <= code < 8 and addr % 8 == 0 and table.dtype == np.int64 and table.ndim == 2
            and table.shape[1] == 4 and table.flags["C_CONTIGUOUS"]):
        try:
            return _new_function(addr | code)
        except (AttributeError, OSError, ctypes.ArgumentError):  # pragma: no cover
            pass
    entry = bound_entry(tick_self, code, table)
    return lambda: entry(code, table)
