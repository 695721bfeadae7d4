"""The public API documents itself in numpydoc form: every name exported by ``limb``,
``online`` and ``offline_tables`` (and every public method of the exported classes) has a
docstring with a ``Parameters`` section when it takes parameters, ``Returns`` when it returns
something, ``Raises`` when its own body raises, and dataclass results an ``Attributes``
section (or ``Parameters``)."""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import textwrap
from collections.abc import Callable
from typing import Any

import pytest

PACKAGES = ("limb", "online", "offline_tables")


def _section(doc: str, name: str) -> bool:
    lines = doc.splitlines()
    return any(line.strip() == name and i + 1 < len(lines)
               and set(lines[i + 1].strip()) == {"-"} for i, line in enumerate(lines))


def _raises(func: Callable[..., Any]) -> bool:
    try:
        src = textwrap.dedent(inspect.getsource(func))
    except (OSError, TypeError):
        return False
    tree = ast.parse(src)
    fn = tree.body[0]

    def own(node: ast.AST) -> bool:  # raises in this function's body, not nested functions
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef,
                                  ast.Lambda)):
                continue
            if isinstance(child, ast.Raise) and child.exc is not None:
                return True
            if own(child):
                return True
        return False

    return own(fn)


def _problems(qual: str, func: Callable[..., Any], doc: str | None,
              params_doc: str | None = None) -> list[str]:
    out = []
    if not doc:
        return [f"{qual}: no docstring"]
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        return out
    params = [p for p in sig.parameters.values() if p.name not in ("self", "cls")]
    pdoc = params_doc if params_doc is not None else doc
    if params and not (_section(pdoc, "Parameters") or _section(pdoc, "Attributes")):
        out.append(f"{qual}: no Parameters section")
    ret = sig.return_annotation
    if ret not in (inspect.Signature.empty, None, "None") and not _section(doc, "Returns") \
            and not _section(doc, "Yields"):
        out.append(f"{qual}: no Returns section")
    if _raises(func) and not _section(doc, "Raises"):
        out.append(f"{qual}: no Raises section")
    return out


def _public_objects() -> list[tuple[str, Any]]:
    out = []
    for pkg in PACKAGES:
        mod = importlib.import_module(pkg)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if inspect.isfunction(obj) or inspect.isclass(obj):
                out.append((f"{pkg}.{name}", obj))
    return out


def _check(qual: str, obj: Any) -> list[str]:
    if inspect.isfunction(obj):
        return _problems(qual, obj, inspect.getdoc(obj))
    if issubclass(obj, BaseException):
        return [] if inspect.getdoc(obj) else [f"{qual}: no docstring"]
    doc = obj.__doc__
    bad = []
    if not doc:
        return [f"{qual}: no docstring"]
    if dataclasses.is_dataclass(obj):
        if not (_section(doc, "Attributes") or _section(doc, "Parameters")):
            bad.append(f"{qual}: no Attributes section")
    elif "__init__" in vars(obj) and not getattr(obj, "_is_protocol", False):
        bad += _problems(f"{qual}.__init__", obj.__init__, doc, params_doc=doc)
    for mname, member in vars(obj).items():
        # a classmethod object is not callable itself: test it by its type
        if mname.startswith("_") or not (callable(member)
                                          or isinstance(member, (classmethod, staticmethod))):
            continue
        func = member.__func__ if isinstance(member, (classmethod, staticmethod)) else member
        if inspect.isfunction(func):
            bad += _problems(f"{qual}.{mname}", func, inspect.getdoc(func))
    return bad


OBJECTS = _public_objects()


@pytest.mark.parametrize("qual,obj", OBJECTS, ids=[q for q, _ in OBJECTS])
def test_public_api_has_numpydoc_sections(qual: str, obj: Any) -> None:
    assert _check(qual, obj) == []


def test_the_checker_sees_a_missing_section() -> None:
    def f(x: float) -> float:
        """Twice x."""
        if x < 0:
            raise ValueError("x < 0")
        return 2 * x

    assert _problems("f", f, inspect.getdoc(f)) == ["f: no Parameters section",
                                                    "f: no Returns section",
                                                    "f: no Raises section"]


def test_the_checker_sees_classmethods() -> None:
    class K:
        """A class."""

        @classmethod
        def make(cls, x: float) -> K:
            """A K."""
            return cls()

    assert _check("K", K) == ["K.make: no Parameters section", "K.make: no Returns section"]
