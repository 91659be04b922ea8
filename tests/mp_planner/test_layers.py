"""Layers without circles: the import graph of mp_planner, envs and policies has no cycle.

The graph is read from the source (ast), not by importing, so that no import order hides an
edge: every ``import`` and ``from`` statement counts — at module level, inside functions,
under ``if TYPE_CHECKING:`` and ``if __name__ == "__main__":`` alike — relative ones resolved,
and a package's ``__init__`` is a module of its own. ``import a.b.c`` and ``from a.b.c import x``
import ``a``, ``a.b`` and ``a.b.c``; ``from a.b import c`` imports ``a.b.c`` too where ``c`` is a
module. One thing is no edge: reaching, as such a prefix, a package that encloses the importing
module (Python has imported it before the module runs, whatever the module imports). Naming
it is one: ``from mp_planner.rollout import episode`` inside ``mp_planner.rollout.runner`` reads
the package, as ``from mp_planner.rollout.episode import run_episode`` does not.

ruff has no rule for import cycles (``ruff analyze graph`` lists the edges, but without the
packages' ``__init__`` reached as prefixes), hence this test.
"""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("mp_planner", "envs", "policies")

Graph = dict[str, dict[str, tuple[Path, int]]]
"""module -> {module it imports: (file, line of the first statement that does)}."""


def project_modules(root: Path, packages: tuple[str, ...]) -> dict[str, tuple[Path, bool]]:
    """Every module under ``packages``: dotted name -> (file, whether it is a package)."""
    modules = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            is_package = parts[-1] == "__init__"
            modules[".".join(parts[:-1] if is_package else parts)] = (path, is_package)
    return modules


def _imported(name: str, importer: str, modules) -> list[str]:
    """The project modules that importing ``name`` from ``importer`` runs: ``name`` and its
    prefixes, less the packages enclosing ``importer``, unless ``name`` is one of them."""
    parts = name.split(".")
    prefixes = (".".join(parts[:i]) for i in range(1, len(parts) + 1))
    return [m for m in prefixes if m in modules and (m == name or not importer.startswith(m + "."))]


def import_graph(modules: dict[str, tuple[Path, bool]]) -> Graph:
    graph: Graph = {}
    for module, (path, is_package) in modules.items():
        package = module if is_package else module.rpartition(".")[0]
        edges: dict[str, tuple[Path, int]] = {}

        def add(target: str, line: int, module=module, path=path, edges=edges) -> None:
            if target != module:
                edges.setdefault(target, (path, line))

        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    for target in _imported(alias.name, module, modules):
                        add(target, node.lineno)
            elif isinstance(node, ast.ImportFrom):
                if node.level:  # relative: from the importer's package, up level - 1
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    name = ".".join(base + ([node.module] if node.module else []))
                else:
                    name = node.module
                for target in _imported(name, module, modules):
                    add(target, node.lineno)
                for alias in node.names:
                    if f"{name}.{alias.name}" in modules:
                        add(f"{name}.{alias.name}", node.lineno)
        graph[module] = edges
    return graph


def find_cycle(graph: Graph) -> list[str] | None:
    """One cycle of ``graph`` as [m0, m1, ..., m0], or None; depth first, in sorted order."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    for start in sorted(graph):
        if start in state:
            continue
        path, todo = [start], [iter(sorted(graph[start]))]
        state[start] = 1
        while todo:
            target = next(todo[-1], None)
            if target is None:
                state[path.pop()] = 2
                todo.pop()
            elif state.get(target) == 1:
                return [*path[path.index(target) :], target]
            elif target not in state and target in graph:
                state[target] = 1
                path.append(target)
                todo.append(iter(sorted(graph[target])))
    return None


def describe(cycle: list[str], graph: Graph) -> str:
    lines = [f"import circle of {len(cycle) - 1} modules:"]
    for a, b in itertools.pairwise(cycle):
        path, line = graph[a][b]
        lines.append(f"  {a} -> {b}  ({path.relative_to(ROOT)}:{line})")
    return "\n".join(lines)


def test_the_import_graph_has_no_circle():
    graph = import_graph(project_modules(ROOT, PACKAGES))
    # the graph sees what it should: imports at module level, in functions, under
    # TYPE_CHECKING, and packages reached as prefixes from outside them
    assert "mp_planner.anchors" in graph["mp_planner.data.loader"]
    assert "mp_planner.data.loader" in graph["mp_planner.anchors.cli"]  # inside main()
    assert "mp_planner.rollout.store" in graph["mp_planner.rollout.runner"]  # TYPE_CHECKING
    assert "policies" in graph["mp_planner.rollout.runner"]
    assert "mp_planner.rollout" not in graph["mp_planner.rollout.runner"]
    cycle = find_cycle(graph)
    assert cycle is None, describe(cycle, graph)


@pytest.mark.parametrize(
    ("files", "cycle"),
    [
        # module level, through a package's __init__ that imports its submodule
        (
            {"p/__init__.py": "from p.a import x\n", "p/a.py": "from p import y\n"},
            ["p", "p.a", "p"],
        ),
        # inside a function, relative
        (
            {
                "p/__init__.py": "",
                "p/a.py": "from .b import f\n",
                "p/b.py": "def f():\n    from . import a\n",
            },
            ["p.a", "p.b", "p.a"],
        ),
        # under TYPE_CHECKING, and `import q.c` reaching q's __init__
        (
            {
                "p/__init__.py": "",
                "p/a.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import q.c\n",
                "q/__init__.py": "from p.a import z\n",
                "q/c.py": "",
            },
            ["p.a", "q", "p.a"],
        ),
    ],
)
def test_a_planted_circle_is_found(tmp_path, files, cycle):
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    graph = import_graph(project_modules(tmp_path, ("p", "q")))
    assert find_cycle(graph) == cycle


def test_siblings_of_a_package_that_imports_them_are_no_circle(tmp_path):
    # the registries' pattern (policies, predictors): the package imports its submodules,
    # which import one another by absolute name
    for name, text in {
        "p/__init__.py": "from p import a\nfrom p.base import REGISTRY\n",
        "p/base.py": "REGISTRY = {}\n",
        "p/a.py": "from p.base import REGISTRY\n",
    }.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    assert find_cycle(import_graph(project_modules(tmp_path, ("p",)))) is None
