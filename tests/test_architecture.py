"""The architecture of src/ as tests (issue 15): the import graph is a DAG and files stay short.

The detector is plain functions over a root folder (``import_graph``, ``find_cycles``,
``long_files``), so the same code that checks ``src/cc_motiongen`` is first checked on small fake
packages built in ``tmp_path``. Every import counts: at module level, inside functions and under
``if TYPE_CHECKING:`` (a cycle dodged with a typing-only import is still a cycle, STYLE.md).
"""

from __future__ import annotations

import ast
from pathlib import Path
from textwrap import dedent

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "cc_motiongen"
MAX_LINES = 400  # STYLE.md: files under ~400 lines

# module -> {imported module: line of the first import of it}
Graph = dict[str, dict[str, int]]


def module_names(root: Path) -> dict[str, Path]:
    """Dotted name -> file of every module under the package folder ``root``."""
    names = {}
    for path in sorted(root.rglob("*.py")):
        parts = (root.name, *path.relative_to(root).with_suffix("").parts)
        names[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return names


def _resolve_base(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module ``from <base> import ...`` names, relative levels resolved."""
    if node.level == 0:
        return node.module or ""
    package = module.split(".") if is_package else module.split(".")[:-1]
    base = package[: len(package) - node.level + 1]
    return ".".join([*base, node.module] if node.module else base)


def _imported(module: str, is_package: bool, node: ast.AST) -> list[str]:
    """Candidate module names one import statement brings in (``import a.b`` counts as a.b)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if isinstance(node, ast.ImportFrom):
        base = _resolve_base(module, is_package, node)
        return [f"{base}.{alias.name}" if alias.name != "*" else base for alias in node.names]
    return []


def _known(name: str, modules: dict[str, Path]) -> str | None:
    """The longest prefix of ``name`` that is a module of the package (``a.b.Name`` -> ``a.b``)."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        if ".".join(parts[:end]) in modules:
            return ".".join(parts[:end])
    return None


def import_graph(root: Path) -> Graph:
    """Edges between the modules of the package ``root``; imports of other packages are left out."""
    modules = module_names(root)
    graph: Graph = {name: {} for name in modules}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            for candidate in _imported(name, is_package, node):
                target = _known(candidate, modules)
                if target is not None and target != name:
                    line = min(node.lineno, graph[name].get(target, node.lineno))
                    graph[name][target] = line  # ast.walk is breadth-first, not in line order
    return graph


def _components(graph: Graph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iteration order fixed)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for nxt in sorted(graph[node]):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = stack[stack.index(node) :]
            del stack[stack.index(node) :]
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(found)


def _cycle_through(graph: Graph, members: list[str]) -> list[str]:
    """A shortest import path from the component's first module back to itself, inside it."""
    start, inside = members[0], set(members)
    paths = {nxt: [start, nxt] for nxt in sorted(graph[start]) if nxt in inside}
    queue = list(paths)
    while start not in paths:
        node = queue.pop(0)
        for nxt in sorted(graph[node]):
            if nxt in inside and nxt not in paths:
                paths[nxt] = [*paths[node], nxt]
                queue.append(nxt)
    return paths[start]


def find_cycles(graph: Graph) -> list[list[str]]:
    """One import cycle per tangle of modules importing each other (first module at both ends)."""
    return [_cycle_through(graph, members) for members in _components(graph)]


def describe_cycle(root: Path, graph: Graph, cycle: list[str]) -> str:
    """The cycle, then every import among its tangle's modules with the file and line it is on."""
    modules, tangle = module_names(root), next(c for c in _components(graph) if cycle[0] in c)
    edges = [
        f"  {modules[here].relative_to(root.parent)}:{line} imports {there}"
        for here in tangle
        for there, line in sorted(graph[here].items(), key=lambda edge: edge[1])
        if there in tangle
    ]
    return "\n".join([" -> ".join(cycle), *edges])


def long_files(root: Path, limit: int = MAX_LINES) -> dict[str, int]:
    """Files under ``root`` (relative path -> line count) with more than ``limit`` lines."""
    counts = {
        str(path.relative_to(root)): len(path.read_text().splitlines())
        for path in sorted(root.rglob("*.py"))
    }
    return {name: lines for name, lines in counts.items() if lines > limit}


def write_package(root: Path, files: dict[str, str]) -> Path:
    """A fake package under ``root``: relative file name -> source; returns the package folder."""
    for name, source in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(dedent(source))
    return root / next(iter(files)).split("/")[0]


# --- the detector itself, on fake packages --------------------------------------------------


def test_graph_resolves_relative_absolute_dotted_and_function_level_imports(tmp_path) -> None:
    pkg = write_package(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/base.py": "import os\nimport numpy as np\n",
            "pkg/sub/__init__.py": "from . import leaf\n",
            "pkg/sub/leaf.py": "from ..base import thing\n",
            "pkg/sub/other.py": "import pkg.sub.leaf\nfrom .leaf import name\n",
            "pkg/top.py": "def f():\n    from pkg import base\n    from .sub import other\n"
            "import pkg.base\n",
            "pkg/star.py": "from .sub.leaf import *\nfrom . import missing_name\n",
        },
    )
    assert import_graph(pkg) == {
        "pkg": {},
        "pkg.base": {},
        "pkg.sub": {"pkg.sub.leaf": 1},
        "pkg.sub.leaf": {"pkg.base": 1},
        "pkg.sub.other": {"pkg.sub.leaf": 1},
        "pkg.top": {"pkg.base": 2, "pkg.sub.other": 3},
        "pkg.star": {"pkg.sub.leaf": 1, "pkg": 2},
    }
    assert find_cycles(import_graph(pkg)) == []


def test_cycle_through_a_function_level_import_is_found_and_named(tmp_path) -> None:
    pkg = write_package(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/a.py": "from pkg.b import x\n",
            "pkg/b.py": "import os\n\n\ndef late():\n    from . import c\n",
            "pkg/c.py": "from .a import y\n",
            "pkg/d.py": "from .a import y\n",
            "pkg/m/__init__.py": "",
            "pkg/m/p.py": "import typing\nif typing.TYPE_CHECKING:\n    import pkg.m.q\n",
            "pkg/m/q.py": "from .p import z\n",
        },
    )
    graph = import_graph(pkg)
    cycles = find_cycles(graph)
    assert cycles == [["pkg.a", "pkg.b", "pkg.c", "pkg.a"], ["pkg.m.p", "pkg.m.q", "pkg.m.p"]]
    assert describe_cycle(pkg, graph, cycles[0]).splitlines() == [
        "pkg.a -> pkg.b -> pkg.c -> pkg.a",
        "  pkg/a.py:1 imports pkg.b",
        "  pkg/b.py:5 imports pkg.c",
        "  pkg/c.py:1 imports pkg.a",
    ]


def test_long_files_names_files_over_the_limit_only(tmp_path) -> None:
    pkg = write_package(
        tmp_path,
        {"pkg/__init__.py": "", "pkg/ok.py": "x = 1\n" * 400, "pkg/sub/long.py": "x = 1\n" * 401},
    )
    assert long_files(pkg) == {"sub/long.py": 401}
    assert long_files(pkg, limit=0) == {"ok.py": 400, "sub/long.py": 401}


# --- the package ----------------------------------------------------------------------------


def test_the_package_import_graph_has_no_cycle() -> None:
    graph = import_graph(PACKAGE)
    assert len(graph) > 20 and sum(map(len, graph.values())) > 20, "the walk found the package"
    cycles = [describe_cycle(PACKAGE, graph, cycle) for cycle in find_cycles(graph)]
    assert not cycles, "import cycles (a module two others need belongs below both):\n" + "\n".join(
        cycles
    )


def test_no_source_file_is_over_400_lines() -> None:
    offenders = long_files(PACKAGE)
    assert not offenders, f"files over {MAX_LINES} lines (split along a concept): " + ", ".join(
        f"{name} ({lines})" for name, lines in sorted(offenders.items(), key=lambda kv: -kv[1])
    )
