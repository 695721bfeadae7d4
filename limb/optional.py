"""Optional dependencies: the extras of ``pip install "limb[EXTRA]"`` and the one way to import
their packages.

The base install (numpy, scipy, Pinocchio, ProxSuite, numba, tqdm, cmaes) runs the online loop,
``limb estimate``, the table build and the ankle identification. Everything else is an extra
(``pyproject.toml``), imported lazily through :func:`require`, which turns a missing package into
one line naming the fix; without meshcat, ``require("meshcat", "viz", "the Meshcat view")``
raises ``DependencyError: the Meshcat view needs meshcat: pip install "limb[viz]"``.

``[all]`` is every extra below; ``[test]`` is ``[all]`` plus the test tools and
example-robot-data (the mesh-based human that the generic scene tests draw).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from limb.errors import DependencyError, InputError, UnknownNameError

__all__ = ["DISTRIBUTIONS", "EXTRAS", "install_hint", "require"]

#: extra -> the top-level modules it provides (kept equal to ``pyproject.toml`` by a test)
EXTRAS: dict[str, tuple[str, ...]] = {
    "viz": ("meshcat", "msgpack", "umsgpack", "zmq"),  # the last two come with meshcat
    "c3d": ("ezc3d",),
    "plots": ("matplotlib",),
    "qp": ("qpsolvers", "daqp", "quadprog"),
    "ankle": ("h5py",),
    "stream": ("pylsl",),
    "cohort": ("dask", "distributed", "pyarrow"),
    "test": ("example_robot_data",),
}

#: top-level module -> the distribution that pip installs, where the names differ
DISTRIBUTIONS: dict[str, str] = {
    "example_robot_data": "example-robot-data",
    "umsgpack": "u-msgpack-python",
    "zmq": "pyzmq",
}


def install_hint(extra: str) -> str:
    """``pip install "limb[extra]"`` (:class:`~limb.errors.UnknownNameError` for an extra that
    does not exist)."""
    if extra not in EXTRAS:
        raise UnknownNameError("extra", extra, tuple(EXTRAS))
    return f'pip install "limb[{extra}]"'


def require(module: str, extra: str, what: str) -> ModuleType:
    """Import ``module`` (dotted names too) of the optional package of ``extra``.

    ``what`` names the feature that needs it, e.g. ``"the Meshcat view"``. Raises
    :class:`~limb.errors.DependencyError` with one line: ``{what} needs {package}: pip install
    "limb[{extra}]"`` when the package is not installed, or says to reinstall it when the package
    is there but its import fails (one of its own dependencies is missing or broken).
    """
    top = module.partition(".")[0]
    if extra not in EXTRAS or top not in EXTRAS[extra]:
        valid = ", ".join(f"{e} ({', '.join(m)})" for e, m in EXTRAS.items())
        raise InputError(f"module {module!r} is not provided by extra {extra!r}; the "
                              f"extras and their modules are: {valid}")
    dist = DISTRIBUTIONS.get(top, top)
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        missing = exc.name if isinstance(exc, ModuleNotFoundError) else None
        if missing is not None and (missing == module or module.startswith(missing + ".")):
            raise DependencyError(f"{what} needs {dist}: {install_hint(extra)}") from exc
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DependencyError(
            f"{what} needs {dist}, which is installed but cannot be imported ({why}): "
            f'pip install --force-reinstall "limb[{extra}]"') from exc
