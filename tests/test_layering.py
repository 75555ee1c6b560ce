"""The import layering of vsasfm: the architecture contract, checked on the source tree.

Every module under ``src/vsasfm`` is parsed (``ast``, nothing is imported) and all its
``import`` / ``from ... import`` statements are collected, relative ones resolved, those in
function bodies included. Two rules:

1. *No import cycles* between modules, counting only imports executed at import time
   (module and class bodies, outside ``if TYPE_CHECKING:``): a function-level, lazy import
   cannot create an import-time cycle.
2. *Layering*, counting every import (lazy ones too: a lazy import is still a dependency):
   a module may import only modules of its own layer or of a lower one (:data:`CONTRACT`).

The implicit import of parent packages (``import vsasfm.sim.config`` runs
``vsasfm/sim/__init__.py``) is not an edge: a package ``__init__`` that re-exports its
submodules is in its package's layer (the top sub-layer when the package is sub-ordered).
``importlib.import_module`` with a computed name is not seen.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = "vsasfm"

#: The layers, lowest first: ``(layer name, module prefixes)``. A prefix ``p`` holds ``p``
#: and its submodules ``p.*``; a prefix ending in ``*`` holds every name starting with it
#: (``vsasfm.sim.plants*``: ``plants``, ``plants_x``, ``plants.x``). The longest matching
#: prefix decides. Sub-layers (``L7.2``) order the modules inside a package.
CONTRACT: list[tuple[str, tuple[str, ...]]] = [
    # L0 leaves. `vsasfm` (the package __init__) is exempt from the check (ROOT_EXEMPT);
    # vsasfm.outdir: the output folders of every command (imports only vsasfm.errors);
    # vsasfm.core.* are the compiled kernels.
    ("L0 leaves", ("vsasfm", "vsasfm._lazy", "vsasfm.errors", "vsasfm.geometry", "vsasfm.core",
                   "vsasfm.outdir")),
    ("L1 features", ("vsasfm.features",)),
    ("L2 estimation", ("vsasfm.estimation",)),
    ("L3 robots", ("vsasfm.robots",)),
    ("L4 control", ("vsasfm.control",)),
    ("L5 loop", ("vsasfm.loop",)),
    # vision renders and tracks images; it must not import sim, experiments or campaign.
    ("L6 vision", ("vsasfm.vision",)),
    # sim: types < config < scene < sensing < plants < engines < the dispatcher; a sim
    # module not listed is at the dispatcher's sub-layer.
    ("L7.0 sim.types", ("vsasfm.sim.types", "vsasfm.sim.profiles", "vsasfm.sim.target_defaults")),
    ("L7.1 sim.config", ("vsasfm.sim.config", "vsasfm.sim.reference")),
    ("L7.2 sim.scene", ("vsasfm.sim.scene",)),
    ("L7.3 sim.sensing", ("vsasfm.sim.sensing", "vsasfm.sim.sensors*")),
    ("L7.4 sim.plants", ("vsasfm.sim.plant", "vsasfm.sim.plants*")),
    ("L7.5 sim.engines", ("vsasfm.sim.engines*",)),
    ("L7.6 sim.simulator", ("vsasfm.sim", "vsasfm.sim.simulator")),
    ("L8 experiments", ("vsasfm.experiments",)),
    # campaign: the sweep file < the plan < a Dask task < the output directory < the
    # report < the driver (and the package __init__, which re-exports the public names).
    ("L9.0 campaign.schema", ("vsasfm.campaign.schema",)),
    ("L9.1 campaign.plan", ("vsasfm.campaign.plan",)),
    ("L9.2 campaign.worker", ("vsasfm.campaign.worker",)),
    ("L9.3 campaign.store", ("vsasfm.campaign.store",)),
    ("L9.4 campaign.report", ("vsasfm.campaign.report",)),
    ("L9.5 campaign.driver", ("vsasfm.campaign", "vsasfm.campaign.driver")),
    # study (`vsasfm study`, runs sweeps of starts as the campaign plans them): the study file
    # < the analyses (rows -> numbers, tables, figures) < the runner < the data on disk and
    # the page < the driver (and the package __init__).
    ("L9.6 study.spec", ("vsasfm.study.spec",)),
    ("L9.7 study.analysis", ("vsasfm.study.analysis",)),
    ("L9.8 study.runner", ("vsasfm.study.runner",)),
    ("L9.9 study.report", ("vsasfm.study.report",)),
    ("L9.10 study.driver", ("vsasfm.study", "vsasfm.study.driver")),
    # bags (ROS bags in and out) and viewer (a run as MCAP for Foxglove): over experiments.
    ("L9.11 bags", ("vsasfm.bags",)),
    ("L9.12 viewer", ("vsasfm.viewer",)),
    # ROS 2 (`vsasfm node`, `vsasfm sim-node`): messages, DDS, the node and the simulated
    # robot, built on the loop, the simulator's setup and the vision trackers.
    ("L9.13 ros2", ("vsasfm.ros2",)),
    # Entry points.
    ("L10 entry points", ("vsasfm.bench", "vsasfm.cli")),
]

#: Modules whose own imports are not checked (the top-level package __init__).
ROOT_EXEMPT = frozenset({PACKAGE})


@dataclass(frozen=True)
class Import:
    importer: str
    imported: str
    line: int
    import_time: bool  # executed when the importer is imported (not lazy, not TYPE_CHECKING)


# ----------------------------------------------------------------------------- collection
def module_files(src: Path, package: str) -> dict[str, Path]:
    """``module name -> file`` of every module of ``package`` under ``src``."""
    out = {}
    for p in sorted((src / package).rglob("*.py")):
        parts = list(p.relative_to(src).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = p
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _walk(node: ast.AST, import_time: bool):
    """``(import node, import_time)`` for every import statement under ``node``."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, (ast.Import, ast.ImportFrom)):
            yield child, import_time
        elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            yield from _walk(child, False)
        elif isinstance(child, ast.If) and _is_type_checking(child.test):
            for stmt in child.body:
                yield from _walk(ast.Module(body=[stmt], type_ignores=[]), False)
            for stmt in child.orelse:
                yield from _walk(ast.Module(body=[stmt], type_ignores=[]), import_time)
        else:
            yield from _walk(child, import_time)


def collect_imports(src: Path, package: str) -> tuple[set[str], list[Import]]:
    """The modules of ``package`` and every import between them (outside imports dropped)."""
    files = module_files(src, package)
    modules = set(files)

    def resolve(name: str) -> str:
        while name not in modules and "." in name:
            name = name.rsplit(".", 1)[0]
        return name

    edges = []
    for mod, path in files.items():
        pkg = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
        tree = ast.parse(path.read_text(), filename=str(path))
        for node, import_time in _walk(tree, True):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                if node.level:
                    base = pkg.split(".")
                    base = base[:len(base) - (node.level - 1)]
                    base_name = ".".join(base + ([node.module] if node.module else []))
                else:
                    base_name = node.module or ""
                targets = [f"{base_name}.{a.name}" if f"{base_name}.{a.name}" in modules
                           else base_name for a in node.names]
            for t in dict.fromkeys(targets):  # once per statement and module
                if t == package or t.startswith(package + "."):
                    edges.append(Import(mod, resolve(t), node.lineno, import_time))
    return modules, edges


# ----------------------------------------------------------------------------- checks
def layer_of(module: str, contract: list[tuple[str, tuple[str, ...]]] = CONTRACT
             ) -> tuple[int, str] | None:
    """``(rank, layer name)`` of ``module`` (the longest matching prefix), else ``None``."""
    best: tuple[int, int, str] | None = None
    for rank, (name, prefixes) in enumerate(contract):
        for p in prefixes:
            hit = (module.startswith(p[:-1]) if p.endswith("*")
                   else module == p or module.startswith(p + "."))
            if hit and (best is None or len(p) > best[0]):
                best = (len(p), rank, name)
    return None if best is None else (best[1], best[2])


def unmapped(modules: set[str], contract: list[tuple[str, tuple[str, ...]]] = CONTRACT
             ) -> list[str]:
    return sorted(m for m in modules if layer_of(m, contract) is None)


def layering_violations(edges: list[Import],
                        contract: list[tuple[str, tuple[str, ...]]] = CONTRACT,
                        exempt: frozenset[str] = ROOT_EXEMPT) -> list[tuple[Import, str]]:
    """``(import, message)`` per import of a higher layer (lazy imports included)."""
    out = []
    for e in edges:
        if e.importer in exempt:
            continue
        a, b = layer_of(e.importer, contract), layer_of(e.imported, contract)
        if a is None or b is None or b[0] > a[0]:
            la = a[1] if a else "no layer"
            lb = b[1] if b else "no layer"
            lazy = "" if e.import_time else " (not at import time)"
            out.append((e, f"{e.importer} (layer {la}) imports {e.imported} (layer {lb}) at "
                           f"line {e.line}{lazy}"))
    return out


def import_cycles(edges: list[Import]) -> list[str]:
    """Every import-time cycle, one per strongly connected component, as a readable path."""
    graph: dict[str, dict[str, int]] = {}
    for e in edges:
        if e.import_time:
            graph.setdefault(e.importer, {}).setdefault(e.imported, e.line)
            graph.setdefault(e.imported, {})
    # Tarjan's strongly connected components (iterative)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    sccs: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1 or v in graph[v]:
                    sccs.append(sorted(comp))
    sccs.sort()
    out = []
    for comp in sccs:
        members = set(comp)
        start = comp[0]
        # shortest path start -> ... -> start inside the component (BFS)
        prev: dict[str, str] = {}
        frontier = [start]
        found = None
        while frontier and found is None:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v]):
                    if w not in members:
                        continue
                    if w == start:
                        found = v
                        break
                    if w not in prev:
                        prev[w] = v
                        nxt.append(w)
                if found is not None:
                    break
            frontier = nxt
        path = [start]
        v = found
        while v is not None and v != start:
            path.append(v)
            v = prev[v]
        path = [start] + path[1:][::-1] + [start]
        steps = [path[0]] + [f"{b} (line {graph[a][b]} of {a})"
                             for a, b in zip(path, path[1:], strict=False)]
        out.append(" -> ".join(steps))
    return out


# ----------------------------------------------------------------------------- the tree
MODULES, EDGES = collect_imports(SRC, PACKAGE)
VIOLATIONS = layering_violations(EDGES)


def _touches_campaign(e: Import) -> bool:
    return any(m == "vsasfm.campaign" or m.startswith("vsasfm.campaign.")
               for m in (e.importer, e.imported))




def test_every_module_has_a_layer():
    assert len(MODULES) > 20 and "vsasfm.campaign.driver" in MODULES
    missing = unmapped(MODULES)
    assert not missing, "add these modules to CONTRACT: " + ", ".join(missing)


def test_no_import_cycles():
    cycles = import_cycles(EDGES)
    assert not cycles, "import-time cycles:\n" + "\n".join(cycles)


def test_campaign_respects_the_layering():
    bad = [msg for e, msg in VIOLATIONS if _touches_campaign(e)]
    assert not bad, "layering violations:\n" + "\n".join(bad)


def test_the_whole_tree_respects_the_layering():
    assert not VIOLATIONS, "layering violations:\n" + "\n".join(m for _, m in VIOLATIONS)


# ----------------------------------------------------------------------------- the checker
def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


SYNTHETIC = {
    "pkg/__init__.py": "",
    "pkg/errors.py": "",
    "pkg/features/__init__.py": "from .points import project\n",
    "pkg/features/points.py": ("from .. import errors\n"
                               "\n"
                               "def f():\n"
                               "    from ..sim import simulator\n"
                               "    return simulator\n"
                               "project = 1\n"),
    "pkg/sim/__init__.py": "",
    "pkg/sim/config.py": "from . import simulator\n",
    "pkg/sim/simulator.py": ("import pkg.features.points\n"
                             "from typing import TYPE_CHECKING\n"
                             "from .config import X\n"
                             "if TYPE_CHECKING:\n"
                             "    from pkg.campaign import driver\n"),
    "pkg/campaign/__init__.py": "",
    "pkg/campaign/driver.py": "from ..sim.simulator import run\nfrom ..errors import E\n",
}
SYN_CONTRACT = [
    ("L0", ("pkg", "pkg.errors")),
    ("L1 features", ("pkg.features",)),
    ("L7.1 sim.config", ("pkg.sim.config",)),
    ("L7.6 sim.simulator", ("pkg.sim", "pkg.sim.simulator")),
    ("L9 campaign", ("pkg.campaign",)),
]


def test_the_collector_resolves_relative_lazy_and_type_checking_imports(tmp_path):
    _write(tmp_path, SYNTHETIC)
    modules, edges = collect_imports(tmp_path, "pkg")
    assert "pkg" in modules and "pkg.sim.config" in modules
    got = {(e.importer, e.imported, e.line, e.import_time) for e in edges}
    assert got == {
        ("pkg.features", "pkg.features.points", 1, True),
        ("pkg.features.points", "pkg.errors", 1, True),
        ("pkg.features.points", "pkg.sim.simulator", 4, False),
        ("pkg.sim.config", "pkg.sim.simulator", 1, True),
        ("pkg.sim.simulator", "pkg.features.points", 1, True),
        ("pkg.sim.simulator", "pkg.sim.config", 3, True),
        ("pkg.sim.simulator", "pkg.campaign.driver", 5, False),
        ("pkg.campaign.driver", "pkg.sim.simulator", 1, True),
        ("pkg.campaign.driver", "pkg.errors", 2, True),
    }


def test_the_checker_reports_violations_and_cycles(tmp_path):
    _write(tmp_path, SYNTHETIC)
    modules, edges = collect_imports(tmp_path, "pkg")
    assert unmapped(modules, SYN_CONTRACT) == []
    assert unmapped({"other.mod"}, SYN_CONTRACT) == ["other.mod"]
    bad = [msg for _, msg in layering_violations(edges, SYN_CONTRACT, frozenset({"pkg"}))]
    assert bad == [  # in the collector's order: files sorted, then statements
        "pkg.features.points (layer L1 features) imports pkg.sim.simulator "
        "(layer L7.6 sim.simulator) at line 4 (not at import time)",
        "pkg.sim.config (layer L7.1 sim.config) imports pkg.sim.simulator "
        "(layer L7.6 sim.simulator) at line 1",
        "pkg.sim.simulator (layer L7.6 sim.simulator) imports pkg.campaign.driver "
        "(layer L9 campaign) at line 5 (not at import time)",
    ]
    # config <-> simulator is an import-time cycle; features.points -> sim.simulator is lazy
    # and the TYPE_CHECKING import of campaign.driver is not executed: neither closes one.
    assert import_cycles(edges) == [
        "pkg.sim.config -> pkg.sim.simulator (line 1 of pkg.sim.config) -> "
        "pkg.sim.config (line 3 of pkg.sim.simulator)"]


def test_cycles_are_reported_as_a_path_through_every_member():
    e = [Import("a", "b", 1, True), Import("b", "c", 2, True), Import("c", "a", 3, True),
         Import("c", "d", 4, True), Import("d", "d", 5, True), Import("a", "e", 6, False),
         Import("e", "a", 7, True)]
    assert import_cycles(e) == [
        "a -> b (line 1 of a) -> c (line 2 of b) -> a (line 3 of c)",
        "d -> d (line 5 of d)"]
    assert import_cycles([Import("a", "b", 1, True), Import("b", "a", 2, False)]) == []


def test_production_never_loads_the_tests():
    """The package reaches nothing of ``tests/`` (the oracle is the tests' reference, not a
    dependency): no module builds a path to the tests folder or the oracle's file, or loads a
    module from a file path. The benchmark that times the oracle
    (``benchmarks/bench_oracle.py``) passes it in from outside."""
    offenders = []
    for f in sorted((SRC / PACKAGE).rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and node.value in ("tests", "oracle", "oracle.py"):
                offenders.append(f"{f.relative_to(SRC)}:{node.lineno}: {node.value!r}")
            if isinstance(node, ast.Attribute) and node.attr == "spec_from_file_location":
                offenders.append(f"{f.relative_to(SRC)}:{node.lineno}: {node.attr}")
    assert not offenders, offenders
