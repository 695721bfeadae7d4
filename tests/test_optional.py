"""limb.optional: the extras of pyproject.toml, and one line naming the fix when one is missing.

A missing package is simulated by ``sys.modules[name] = None`` (``import name`` then raises
``ModuleNotFoundError`` with ``exc.name == name``, as for a package that is not installed), or in
a subprocess by a meta-path finder that refuses every module of the extras.
"""

from __future__ import annotations

import ast
import importlib.metadata
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from limb import optional
from limb.errors import DependencyError, InputError, UnknownNameError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
USER_EXTRAS = ("viz", "c3d", "plots", "qp", "ankle", "stream", "cohort")
#: files another engineer is rewriting (#15); they still import these directly, lazily
PENDING: dict[str, set[str]] = {}


def _dist(requirement: str) -> str:
    return re.split(r"[\s<>=!~;\[]", requirement, maxsplit=1)[0].lower()


def _block(monkeypatch: pytest.MonkeyPatch, *tops: str) -> None:
    """Make ``import top`` (and its submodules) fail as if the package were not installed."""
    for name in list(sys.modules):
        if name.partition(".")[0] in tops:
            monkeypatch.delitem(sys.modules, name)
    for top in tops:
        monkeypatch.setitem(sys.modules, top, None)


def test_the_extras_are_those_of_pyproject() -> None:
    extras = PYPROJECT["optional-dependencies"]
    assert set(USER_EXTRAS) | {"all", "test"} == set(extras)
    assert set(optional.EXTRAS) == set(USER_EXTRAS) | {"test"}
    for e in USER_EXTRAS:
        listed = {_dist(r) for r in extras[e]}
        modules = {optional.DISTRIBUTIONS.get(m, m) for m in optional.EXTRAS[e]}
        assert listed <= modules, e
        for d in modules - listed:  # a module that comes with a listed package (meshcat's)
            needs = {_dist(r) for p in listed for r in importlib.metadata.requires(p) or []}
            assert d.lower() in needs, (e, d)
    assert extras["all"] == [f"limb[{','.join(USER_EXTRAS)}]"]
    test = {_dist(r) for r in extras["test"]}
    assert {"limb", "example-robot-data", "pytest", "hypothesis", "ruff", "mypy"} <= test
    assert "limb[all]" in extras["test"]
    # nothing of an extra is in the base install
    base = {_dist(r) for r in PYPROJECT["dependencies"]}
    every = {optional.DISTRIBUTIONS.get(m, m) for ms in optional.EXTRAS.values() for m in ms}
    assert base & every == set()
    assert {"numpy", "scipy", "pin", "proxsuite", "numba"} <= base


@pytest.mark.parametrize("extra,module", [(e, m) for e in USER_EXTRAS
                                          for m in optional.EXTRAS[e]])
def test_a_missing_extra_names_the_pip_command(monkeypatch: pytest.MonkeyPatch, extra: str,
                                               module: str) -> None:
    _block(monkeypatch, module)
    with pytest.raises(DependencyError) as err:
        optional.require(module, extra, "the feature")
    msg = str(err.value)
    dist = optional.DISTRIBUTIONS.get(module, module)
    assert msg == f'the feature needs {dist}: pip install "limb[{extra}]"'
    with pytest.raises(DependencyError, match=re.escape(f'pip install "limb[{extra}]"')):
        optional.require(f"{module}.sub", extra, "the feature")  # a submodule


def test_require_returns_the_module_when_installed() -> None:
    assert optional.require("matplotlib", "plots", "plots").__name__ == "matplotlib"
    assert optional.require("meshcat.geometry", "viz", "view").__name__ == "meshcat.geometry"


def test_an_installed_but_broken_package_says_reinstall(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    (tmp_path / "limbfakeviz").mkdir()
    (tmp_path / "limbfakeviz" / "__init__.py").write_text("import limb_no_such_module\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(optional.EXTRAS, "viz", (*optional.EXTRAS["viz"], "limbfakeviz"))
    with pytest.raises(DependencyError) as err:
        optional.require("limbfakeviz", "viz", "the view")
    assert str(err.value) == (
        "the view needs limbfakeviz, which is installed but cannot be imported (No module named "
        "'limb_no_such_module'): pip install --force-reinstall \"limb[viz]\"")


def test_require_refuses_a_module_outside_its_extra() -> None:
    with pytest.raises(InputError, match=r"^module 'scipy' is not provided by extra 'viz'; the "
                                         r"extras and their modules are: viz \(meshcat"):
        optional.require("scipy", "viz", "x")
    with pytest.raises(UnknownNameError, match=r"^unknown extra 'gui'; valid extras are: viz"):
        optional.install_hint("gui")


# ------------------------------------------------------------------ the package's call sites
def test_c3d_without_ezc3d(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from limb.io.c3d import read_c3d

    _block(monkeypatch, "ezc3d")
    with pytest.raises(DependencyError, match=r'^reading \.c3d files needs ezc3d: pip install '
                                              r'"limb\[c3d\]"$'):
        read_c3d(tmp_path / "x.c3d")


def test_plots_without_matplotlib(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from limb.ankle.plot import plot_moment

    _block(monkeypatch, "matplotlib")
    t = np.linspace(0, 1, 5)
    with pytest.raises(DependencyError, match=r'^the ankle moment plot needs matplotlib: pip '
                                              r'install "limb\[plots\]"$'):
        plot_moment(tmp_path / "m.png", t, t)
    assert not (tmp_path / "m.png").exists()


def test_dynamometer_without_h5py(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from limb.ankle.dynamometer import read_channels

    _block(monkeypatch, "h5py")
    with pytest.raises(DependencyError, match=r'needs h5py: pip install "limb\[ankle\]"$'):
        read_channels(tmp_path / "trial.mat")


def test_meshcat_view_without_meshcat(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from limb.model import LimbModel
    from limb.viz import limb_scene, scene

    _block(monkeypatch, "meshcat", "umsgpack")
    with pytest.raises(DependencyError, match=r'^the Meshcat view needs meshcat: pip install '
                                              r'"limb\[viz\]"$'):
        scene.static_visualizer()
    m = LimbModel()
    with pytest.raises(DependencyError, match=r'pip install "limb\[viz\]"$'):
        limb_scene.write_limb_html(tmp_path / "v.html", m, np.zeros((1, m.n)))
    assert not (tmp_path / "v.html").exists()


def test_example_human_without_example_robot_data(monkeypatch: pytest.MonkeyPatch,
                                                  tmp_path: Path) -> None:
    from limb.viz import scene

    monkeypatch.setattr(sys, "path", [str(tmp_path)])
    monkeypatch.setattr(sys, "prefix", str(tmp_path))
    with pytest.raises(DependencyError, match=r'^the example human model needs example-robot-'
                                              r'data .*: pip install "limb\[test\]"$'):
        scene.example_human_urdf()


def test_no_module_imports_an_extra_directly() -> None:
    """Every import of an extra's package goes through ``limb.optional.require``."""
    extra_modules = {m for ms in optional.EXTRAS.values() for m in ms}
    found: dict[str, set[str]] = {}
    for pkg in ("limb", "online", "offline_tables"):
        for p in sorted((ROOT / pkg).rglob("*.py")):
            names = set()
            for node in ast.walk(ast.parse(p.read_text())):
                if isinstance(node, ast.Import):
                    names |= {a.name.partition(".")[0] for a in node.names}
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    names.add(node.module.partition(".")[0])
            hit = names & extra_modules
            if hit:
                found[str(p.relative_to(ROOT))] = hit
    assert found.keys() <= PENDING.keys(), found
    for path, hit in found.items():
        assert hit <= PENDING[path], (path, hit)


BLOCKER = textwrap.dedent("""
    import importlib.abc, sys
    BLOCKED = {blocked!r}
    class Blocker(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.partition(".")[0] in BLOCKED:
                raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
            return None
    sys.meta_path.insert(0, Blocker())
""")


def test_a_base_install_imports_every_module_and_runs_the_cli(tmp_path: Path) -> None:
    """With every extra's package refused: each module of the package imports (their imports
    of extras are lazy), ``limb info`` runs, and ``limb view --html`` fails with one line."""
    blocked = sorted({m for ms in optional.EXTRAS.values() for m in ms})
    code = BLOCKER.format(blocked=blocked) + textwrap.dedent(f"""
        import importlib, pathlib, sys
        root = pathlib.Path({str(ROOT)!r})
        for pkg in ("limb", "online", "offline_tables"):
            for p in sorted((root / pkg).rglob("*.py")):
                parts = list(p.relative_to(root).with_suffix("").parts)
                if parts[-1] == "__init__":
                    parts.pop()
                importlib.import_module(".".join(parts))
        import limb.cli
        assert limb.cli.main(["info"]) == 0
        sys.exit(limb.cli.main(["view", "--html", {str(tmp_path / "v.html")!r}]))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    assert "four-bar knee" in r.stdout
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines()[-1] == (
        'limb: error: the Meshcat view needs meshcat: pip install "limb[viz]"')
    assert not (tmp_path / "v.html").exists()


@pytest.mark.parametrize("command", [["identify", "--walk36", "--method", "cmaes"],
                                     ["predict", "--params", "p.json", "--walk36"]])
def test_ankle_plot_without_matplotlib_fails_before_the_work(
        command: list[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    from limb.cli import main

    monkeypatch.chdir(tmp_path)
    _block(monkeypatch, "matplotlib")
    assert main(["ankle", *command, "--plot", "m.png", "-o", "out"]) == 2
    assert capsys.readouterr().err == (
        'limb: error: --plot needs matplotlib: pip install "limb[plots]"\n')
    assert list(tmp_path.iterdir()) == []  # nothing identified, nothing written
