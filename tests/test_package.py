"""The package as shipped: package data declared for every data file of ``src/vsasfm`` (so a
wheel runs the scenarios and the URDF robots), no stale pattern, no backend switch.

The full check (``python -m build``, the wheel in a fresh venv, ``vsasfm paper --sensing
ideal``) is ``.ci/wheel_check`` (downloads the dependencies: opt-in in ``.ci/run``).
"""

from __future__ import annotations

import ast
import fnmatch
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "vsasfm"


def _patterns() -> list[str]:
    py = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return py["tool"]["setuptools"]["package-data"]["vsasfm"]


def _data_files() -> list[str]:
    return sorted(p.relative_to(PKG).as_posix() for p in PKG.rglob("*")
                  if p.is_file() and p.suffix not in (".py", ".pyc")
                  and "__pycache__" not in p.parts)


def test_every_data_file_is_package_data() -> None:
    pats = _patterns()
    missing = [f for f in _data_files() if not any(fnmatch.fnmatch(f, p) for p in pats)]
    assert not missing, f"not in [tool.setuptools.package-data] of pyproject.toml: {missing}"


def test_no_stale_package_data_pattern() -> None:
    files = _data_files()
    stale = [p for p in _patterns() if not any(fnmatch.fnmatch(f, p) for f in files)]
    assert not stale, f"package-data patterns matching nothing: {stale}"


def test_the_scenarios_and_urdfs_ship() -> None:
    files = _data_files()
    for f in ("configs/default.toml", "configs/panda.toml", "robots/urdf/panda.urdf",
              "robots/urdf/ur5e.urdf", "robots/urdf/afma6.urdf", "py.typed"):
        assert f in files


def test_no_matplotlib_use_in_the_library() -> None:
    """A notebook user's backend stays theirs: nothing in src calls matplotlib.use or imports
    pyplot (figures are matplotlib.figure.Figure objects saved directly)."""
    bad = []
    for p in PKG.rglob("*.py"):
        tree = ast.parse(p.read_text())
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr == "use"
                    and isinstance(node.value, ast.Name) and node.value.id == "matplotlib"):
                bad.append(f"{p.relative_to(ROOT)}:{node.lineno} matplotlib.use")
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names]
                mod = getattr(node, "module", None) or ""
                if "matplotlib.pyplot" in names or mod == "matplotlib.pyplot" or (
                        mod == "matplotlib" and "pyplot" in names):
                    bad.append(f"{p.relative_to(ROOT)}:{node.lineno} pyplot")
    assert not bad, bad
