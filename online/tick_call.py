"""The compiled tick as a CPython built-in function of no arguments.

A session's tick calls :func:`online.tick_packed.tick_self` with the same two objects every
time: its solve code and its pack's table. Through numba's entry point
(:func:`online.jit.bound_entry`) that call cost about 0.3 us on the development VM before the
tick started: the argument tuple, unboxing an int and an array, boxing the flags. Here the two
are folded into one Python int (the table's address, 8-byte aligned, with the code in its low
three bits), bound as ``self`` of a built-in function of CPython's ``METH_NOARGS`` convention
whose C body is the compiled :func:`_tick_noargs`: the call is then a plain C call, and the
result the same flags. Like numba's entry point of a ``nogil`` kernel, the body releases the
GIL for the tick (``PyEval_SaveThread`` / ``PyEval_RestoreThread``): sessions in separate
threads tick in parallel.

The built-in is made with CPython's stable C API (``PyCFunction_NewEx``, one static
``PyMethodDef`` kept for the process) through :mod:`ctypes`; where that is missing
:func:`tick_call` falls back to the entry point. An exception inside the compiled tick (the
kernels flag bad values instead of raising, but numba's Python error model raises on a float
division by zero, e.g. a muscle maximum of 0) is caught in the body and returned as
:data:`FAILED`; the session then runs the estimator's step, which raises it: never swallowed.

The caller keeps the table alive: the int does not reference it (the session holds its pack's
table, and its tick closure the session).
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Callable
from functools import partial

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

from online.jit import bound_entry
from online.packing import table_at
from online.tick_packed import tick_self

__all__ = ["FAILED", "tick_call"]

FAILED = -1
"""The built-in's result when the compiled tick raised: every bit set, so the caller's test
for a tick the compiled call could not finish (``NEED_DIRECT | PRE_FAILED``) holds and it runs
the estimator's step, whose entry point raises the exception itself."""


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


@intrinsic
def _release_gil(typingctx):  # type: ignore[no-untyped-def]
    """``PyEval_SaveThread()``: the GIL released, the thread state returned."""
    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return context.get_python_api(builder).save_thread()

    return types.voidptr(), codegen


@intrinsic
def _take_gil(typingctx, state):  # type: ignore[no-untyped-def]
    """``PyEval_RestoreThread(state)``: the GIL taken back."""
    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        context.get_python_api(builder).restore_thread(args[0])
        return context.get_dummy_value()

    return types.none(types.voidptr), codegen


def _tick_noargs(self, _unused):  # type: ignore[no-untyped-def]
    """``METH_NOARGS`` body: ``self`` is ``table address | solve code``. Compiled on first
    use (:func:`_make`: numba compiles a ``cfunc`` when it is decorated, so not at import).
    An exception of the tick is caught here, with the GIL released (leaving the body by it
    would return to CPython without the GIL): the result is then :data:`FAILED`."""
    v = _long_value(self)  # type: ignore[call-arg,var-annotated]
    state = _release_gil()  # type: ignore[call-arg]
    try:
        fl = tick_self(v & 7, table_at(v & ~7))
    except Exception:  # noqa: BLE001
        fl = FAILED
    _take_gil(state)
    return _long_new(fl)  # type: ignore[call-arg]


class _PyMethodDef(ctypes.Structure):
    _fields_ = [("ml_name", ctypes.c_char_p), ("ml_meth", ctypes.c_void_p),
                ("ml_flags", ctypes.c_int), ("ml_doc", ctypes.c_char_p)]


_METH_NOARGS = 0x0004
_LOCK = threading.Lock()
_STATE: dict[str, object] = {}  # the compiled "body", its "def" (PyMethodDef), "new" (kept)


def _make(value: int) -> Callable[[], int]:
    """A built-in of :func:`_tick_noargs` with ``self`` = ``value`` (the definition and the
    compiled body made once per process, under a lock: a definition freed while a built-in
    points at it would be read after free)."""
    with _LOCK:
        if "def" not in _STATE:
            body = numba.cfunc(types.voidptr(types.voidptr, types.voidptr),
                               cache=True)(_tick_noargs)
            proto = ctypes.PYFUNCTYPE(ctypes.py_object, ctypes.POINTER(_PyMethodDef),
                                      ctypes.py_object, ctypes.c_void_p)
            _STATE["body"] = body
            _STATE["new"] = proto(("PyCFunction_NewEx", ctypes.pythonapi))
            _STATE["def"] = _PyMethodDef(b"tick", body.address, _METH_NOARGS,
                                         b"The session's compiled tick (online.tick_call).")
    new = _STATE["new"]
    return new(ctypes.byref(_STATE["def"]), value, None)  # type: ignore[operator,arg-type,no-any-return]  # noqa: E501


def tick_call(code: int, table: np.ndarray) -> Callable[[], int]:
    """The compiled tick of ``code`` on ``table`` as a call of no arguments.

    Parameters
    ----------
    code : the solve code (:data:`online.tick.SOLVE_CLOSED_FORM`, ...; 0-7).
    table : a pack's table (:attr:`online.packing.Pack.table`: C-contiguous int64 ``(k, 4)``),
        kept alive by the caller as long as the call.

    Returns
    -------
    ``f`` with ``f() == tick_self(code, table)`` (the flags): a CPython built-in; for another
    ``code`` or ``table`` layout, or without CPython's C API, the numba entry point bound to
    the two (:func:`online.jit.bound_entry`).
    """
    addr = int(table.ctypes.data)
    if (0 <= code < 8 and addr % 8 == 0 and table.dtype == np.int64 and table.ndim == 2
            and table.shape[1] == 4 and table.flags["C_CONTIGUOUS"]):
        try:
            return _make(addr | code)
        except (AttributeError, OSError, ctypes.ArgumentError):  # pragma: no cover
            pass
    return partial(bound_entry(tick_self, code, table), code, table)
