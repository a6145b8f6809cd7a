"""The layers, read from the imports: no cycle, nothing imports to its right, ropa stands alone.

The order, left to right (a module may import its own layer and those to its left):

    ropa -> peac core -> peac.baselines -> peac.report -> peac.experiment
         -> peac.follow -> peac.experiment.reproduce -> peac.cli

- ``ropa``: the estimator; numpy, scipy and the standard library only (numba and threadpoolctl
  optional).
- peac core: every other ``peac`` module and subpackage (data, layout, index, features,
  cache, check, fetch, importers, synth, ...).
- ``peac.baselines`` (folder ``baselines/``): the method interface, registry and methods.
- ``peac.report``: metrics, tables, figures and the report page, from scores and CSVs.
- ``peac.experiment``: the stages around the methods (protocol, train, evaluation, sweep),
  which write reports.
- ``peac.follow``: the closed loop; it reads a trained run (``peac.experiment.runs``) and
  shares the report's names and page.
- ``peac.experiment.reproduce``: runs every stage in order, following included.
- ``peac.cli`` (folder ``cli/``): the command line.

Imports go at the top of a module; only genuinely optional dependencies are imported inside
functions, never a project module, except in the command modules (``cli/commands/``),
which import what a command uses when it runs so that the command line starts at once
(tests/test_import_startup.py). docs/architecture.md draws the same layers.
"""

from __future__ import annotations

import ast
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: source folder -> the installed package name (pyproject's [tool.setuptools.package-dir])
FOLDERS = {"ropa": "ropa", "peac": "peac", "baselines": "peac.baselines", "cli": "peac.cli", "configs": "peac.configs"}
#: the layers, left to right: (name, module prefixes); the longest matching prefix decides
LAYERS = [
    ("ropa", ("ropa",)),
    ("peac core", ("peac",)),
    ("peac.baselines", ("peac.baselines",)),
    ("peac.report", ("peac.report",)),
    ("peac.experiment", ("peac.experiment",)),
    ("peac.follow", ("peac.follow",)),
    ("peac.experiment.reproduce", ("peac.experiment.reproduce",)),
    ("peac.cli", ("peac.cli",)),
]
#: what ropa may import besides itself (numba: the optional scoring kernel; threadpoolctl: the
#: optional one-thread limit on small BLAS products, a no-op without it)
ROPA_ALLOWED = {"numpy", "scipy", "numba", "threadpoolctl"}
#: third-party packages that may be imported inside a function, because they are optional
#: (an extra, or only a test or figure needs them)
OPTIONAL = {"torch", "rosbags", "isal", "numba", "dask", "distributed", "onnx", "onnxruntime",
            "skimage", "cvxpy", "matplotlib"}

#: Known violations in modules still being reorganized, as (file, line, imported module).
#: Empty this list as they are fixed; a fixed entry left here fails the test too.
KNOWN: set[tuple[str, int, str]] = set()


@dataclass(frozen=True)
class Import:
    source: str      # importing module
    file: str        # its path, relative to the repository
    line: int
    target: str      # imported module (resolved, installed name)
    in_function: bool
    type_checking: bool

    def where(self) -> str:
        return f"{self.file}:{self.line}: imports {self.target}"


def discover_modules() -> dict[str, Path]:
    """Installed module name -> file, for every module of the project's packages."""
    modules = {}
    for folder, name in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join([name, *parts])] = path
    return modules


MODULES = discover_modules()


def _resolve(module: str, path: Path, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = package[: len(package) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _targets(module: str, path: Path, node: ast.Import | ast.ImportFrom) -> list[str]:
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = _resolve(module, path, node)
    # `from peac import atomic` imports the module peac.atomic; `from peac.x import name` imports peac.x
    subs = [f"{base}.{alias.name}" for alias in node.names if f"{base}.{alias.name}" in MODULES]
    return subs if len(subs) == len(node.names) else [base, *subs]


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports_of(module: str, path: Path) -> list[Import]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    rel = str(path.relative_to(ROOT))
    found: list[Import] = []

    def walk(node: ast.AST, in_function: bool, type_checking: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                for target in _targets(module, path, child):
                    found.append(Import(module, rel, child.lineno, target, in_function, type_checking))
                continue
            walk(child,
                 in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)),
                 type_checking or (isinstance(child, ast.If) and _is_type_checking(child.test)))

    walk(tree, False, False)
    return found


ALL_IMPORTS = [imp for module, path in MODULES.items() for imp in imports_of(module, path)]


def is_project(target: str) -> bool:
    return target.split(".")[0] in ("ropa", "peac")


def project_module(target: str) -> str | None:
    """The project module an import loads (``peac.cache.FeatureSet`` style names included)."""
    while target and target not in MODULES:
        target = target.rpartition(".")[0]
    return target or None


def layer_of(module: str) -> int:
    best, best_len = None, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best_len:
                best, best_len = i, len(prefix)
    assert best is not None, f"{module} is in no layer"
    return best


def unit_of(module: str) -> str:
    """The package a module belongs to, for the package-level cycle check."""
    parts = module.split(".")
    if parts[0] == "ropa":
        return "ropa"
    if module == "peac.experiment.reproduce":
        return module
    # a subpackage of peac is one unit, a top-level module of peac another
    return ".".join(parts[:2])


def _edges(imports) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for imp in imports:
        target = project_module(imp.target) if is_project(imp.target) else None
        if target and target != imp.source and not imp.type_checking:
            graph.setdefault(imp.source, set()).add(target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one node (Tarjan's algorithm)."""
    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(set(graph) | {w for ws in graph.values() for w in ws}):
        if v not in index:
            visit(v)
    return out


def _example_edges(imports, comp: list[str], key) -> list[str]:
    members = set(comp)
    return sorted({imp.where() for imp in imports if is_project(imp.target) and not imp.type_checking
                   and key(imp.source) in members and project_module(imp.target)
                   and key(project_module(imp.target)) in members
                   and key(imp.source) != key(project_module(imp.target))})


def _known(imp: Import) -> bool:
    return (imp.file, imp.line, imp.target) in KNOWN


def _report(problems: list[str], what: str) -> None:
    assert not problems, f"{len(problems)} {what}:\n  " + "\n  ".join(problems)


def test_every_project_module_is_found():
    assert "ropa" in MODULES and "peac.baselines.base" in MODULES and "peac.cli.app" in MODULES
    assert len(ALL_IMPORTS) > 100


def test_no_module_import_cycle():
    imports = [imp for imp in ALL_IMPORTS if not _known(imp)]
    problems = []
    for comp in _cycles(_edges(imports)):
        problems.append(" <-> ".join(comp) + ": " + "; ".join(_example_edges(imports, comp, lambda m: m)))
    _report(problems, "import cycles between modules")


def test_no_package_import_cycle():
    imports = [imp for imp in ALL_IMPORTS if not _known(imp)]
    graph: dict[str, set[str]] = {}
    for source, targets in _edges(imports).items():
        for target in targets:
            if unit_of(source) != unit_of(target):
                graph.setdefault(unit_of(source), set()).add(unit_of(target))
    problems = []
    for comp in _cycles(graph):
        problems.append(" <-> ".join(comp) + ": " + "; ".join(_example_edges(imports, comp, unit_of)))
    _report(problems, "import cycles between packages")


def test_no_import_to_the_right():
    problems = []
    for imp in ALL_IMPORTS:
        if not is_project(imp.target) or _known(imp):
            continue
        target = project_module(imp.target)
        assert target, f"{imp.where()}: no such project module"
        if layer_of(target) > layer_of(imp.source):
            problems.append(f"{imp.where()} ({LAYERS[layer_of(imp.source)][0]} may not import {LAYERS[layer_of(target)][0]})")
    _report(problems, "imports to the right (order: " + " -> ".join(name for name, _ in LAYERS) + ")")


def test_ropa_imports_only_numpy_scipy_and_the_standard_library():
    problems = []
    for imp in ALL_IMPORTS:
        if not imp.source.startswith("ropa") or _known(imp):
            continue
        top = imp.target.split(".")[0]
        if top == "ropa" or top in ROPA_ALLOWED or top in sys.stdlib_module_names or top == "__future__":
            continue
        problems.append(imp.where())
    _report(problems, "imports of ropa outside numpy, scipy (numba, threadpoolctl optional) and the standard library")


def test_no_project_import_inside_a_function():
    problems = [imp.where() for imp in ALL_IMPORTS
                if imp.in_function and is_project(imp.target) and not _known(imp)
                and not imp.source.startswith("peac.cli.commands.")]
    _report(problems, "imports of project modules inside functions (move them to the top)")


def test_known_violations_are_still_there():
    """An allow-listed violation that was fixed must leave the list, so the list only shrinks."""
    present = {(imp.file, imp.line, imp.target) for imp in ALL_IMPORTS}
    stale = sorted(f"{f}:{line}: {t}" for f, line, t in KNOWN if (f, line, t) not in present)
    _report(stale, "entries of KNOWN that no longer occur (remove them)")


def test_pyproject_packages_are_the_folders_with_an_init():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    package_dir = setuptools.get("package-dir", {})
    folders_of = {name: folder for name, folder in package_dir.items()}
    # every folder with an __init__.py, by the name it is installed under
    expected = set()
    for folder, name in FOLDERS.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            parts = init.parent.relative_to(ROOT / folder).parts
            expected.add(".".join([name, *parts]))
    assert sorted(setuptools["packages"]) == sorted(expected), (
        "pyproject.toml [tool.setuptools] packages differs from the folders with an __init__.py: "
        f"missing {sorted(expected - set(setuptools['packages']))}, extra {sorted(set(setuptools['packages']) - expected)}")
    for name, folder in folders_of.items():
        assert FOLDERS.get(folder) == name, f"pyproject.toml package-dir maps {name} to {folder}; the test maps it to {FOLDERS.get(folder)}"
    assert set(FOLDERS.values()) - {"ropa", "peac"} == set(package_dir), "package-dir and the test's FOLDERS disagree"


@pytest.mark.parametrize("module", ["peac.baselines.base", "peac.cli.app", "peac.configs"])
def test_installed_names_are_importable(module):
    __import__(module)
