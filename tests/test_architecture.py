"""The architecture of src/ as tests: the import graph is a DAG and follows the stated layers.

The detector is plain functions over a root folder (``import_graph``, ``find_cycles``,
``layer_violations``), so the same code that checks ``src/cc_motiongen`` is first checked on small
fake packages built in ``tmp_path``. Every import counts: at module level, inside functions and
under ``if TYPE_CHECKING:`` (a cycle dodged with a typing-only import is still a cycle).

Files are cut by concept, not by a line count: there is no length limit. What is enforced instead
is the layering docs/architecture.md states, package by package (``LAYERS``, which must be the
document's table row for row), that the document names every module in its package's paragraph,
and that no two functions of the package have the same body (``duplicate_bodies``: an ast hash of
each body, so a copy-pasted sibling is found whatever its name, docstring, comments or
formatting).
"""

from __future__ import annotations

import ast
import hashlib
import re
from collections import defaultdict
from pathlib import Path
from textwrap import dedent

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "cc_motiongen"
DOCUMENT = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"

# What each top-level package or module of cc_motiongen may import (besides itself), as
# docs/architecture.md states it, from the bottom up (None: the top, which may import anything).
# A unit missing here is an error: a new package takes its place in the layers, here and in the
# document, when it is made.
_FLOOR = {"errors", "types", "contract", "results", "atomic", "manifest", "paths", "storage"}
LAYERS: dict[str, set[str] | None] = {
    "errors": set(),
    "types": {"errors"},
    "contract": {"errors", "types"},
    "results": {"errors", "types"},
    "atomic": {"errors", "types"},
    "manifest": {"errors", "atomic"},
    "paths": {"errors"},
    "storage": {"errors"},
    "config": {"errors", "types", "paths"},
    "device_probe": {"atomic", "errors"},
    "device": {"config", "errors", "types", "device_probe"},
    "distributed": {"config", "errors"},
    "data": _FLOOR | {"config"},
    "model": _FLOOR | {"config", "device", "data"},
    "validation": _FLOOR | {"config", "data"},
    "checkpoint": _FLOOR | {"config", "data", "model"},
    "training": _FLOOR
    | {"config", "device", "distributed", "data", "model", "validation", "checkpoint"},
    "output": _FLOOR,
    "render": _FLOOR | {"data", "output"},
    "report": _FLOOR | {"config", "validation", "render", "output"},
    "inference": _FLOOR
    | {"config", "device", "data", "model", "validation", "checkpoint", "output", "render"},
    "evaluation": _FLOOR
    | {"config", "device", "distributed", "data", "model", "validation", "checkpoint"}
    | {"output", "render", "report", "inference", "training"},
    "quick_exit": set(),  # the console entry's end of the process
    "commands": None,  # the command layer: above every package but cli
    "cli": None,  # the top: it may import anything
    "__main__": {"cli"},
    "cc_motiongen": set(),  # the package's __init__ imports nothing of it
}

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


def unit_of(module: str) -> str:
    """The layer a module belongs to: its top-level package or module under the root package."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def layer_violations(graph: Graph, layers: dict[str, set[str] | None]) -> list[str]:
    """Every import that crosses layers where ``layers`` does not allow it, and unknown units."""
    found = []
    for module, imports in sorted(graph.items()):
        here = unit_of(module)
        if here not in layers:
            found.append(f"{module}: its unit {here!r} has no place in the layers")
            continue
        allowed = layers[here]
        for target, line in sorted(imports.items()):
            there = unit_of(target)
            if allowed is not None and there != here and there not in allowed:
                found.append(f"{module}:{line} imports {target} ({here} may not import {there})")
    return found


# Bodies smaller than this many ast nodes are idioms, not logic (``...`` of a protocol,
# ``return self`` of ``__enter__``, ``return self._x``); from ``return a - b`` on they count.
MIN_BODY_NODES = 6


def body_hash(node: ast.FunctionDef | ast.AsyncFunctionDef) -> str | None:
    """SHA-256 of the function's body (its docstring left out) as ast, or None below
    :data:`MIN_BODY_NODES`; the function's name, arguments, decorators, docstring, comments
    and formatting do not count (its local names do)."""
    body = node.body
    first = body[0] if body else None
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
        body = body[1:] if isinstance(first.value.value, str) else body
    module = ast.Module(body=body, type_ignores=[])
    if sum(1 for _ in ast.walk(module)) < MIN_BODY_NODES:
        return None
    return hashlib.sha256(ast.dump(module, annotate_fields=False).encode()).hexdigest()


def duplicate_bodies(root: Path) -> list[list[str]]:
    """Groups of ``file:line name`` of the functions under ``root`` that share a body."""
    found: dict[str, list[str]] = defaultdict(list)
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                digest = body_hash(node)
                if digest is not None:
                    where = path.relative_to(root.parent).as_posix()
                    found[digest].append(f"{where}:{node.lineno} {node.name}")
    return sorted(group for group in found.values() if len(group) > 1)


def document_layers(text: str, floor: set[str]) -> dict[str, set[str] | None]:
    """The table of the document's last section: ``| `unit` | may import |`` rows, where a cell
    names units in backticks, "the floor" (``floor``), "nothing" or "anything" (None)."""
    layers: dict[str, set[str] | None] = {}
    for row in re.findall(r"^\| `([\w.]+)` \| (.+) \|$", text, flags=re.MULTILINE):
        unit, cell = row
        names = set(re.findall(r"`([\w.]+)`", cell)) | (floor if "the floor" in cell else set())
        layers[unit] = None if cell.strip() == "anything" else names
    return layers


def unnamed_modules(text: str, root: Path) -> list[str]:
    """Modules of the package ``root`` the document does not name: a module of a subpackage in
    backticks (``name`` or ``name.py``) in the paragraph that opens with ``**`package/`**``, a
    top-level module as ``name.py`` in backticks anywhere."""
    paragraphs = {
        match.group(1): paragraph
        for paragraph in text.split("\n\n")
        if (match := re.match(r"\*\*`(\w+)/`\*\*", paragraph))
    }
    named = set(re.findall(r"`([\w.]+)`", text))
    missing = []
    for name, path in sorted(module_names(root).items()):
        parts = name.split(".")[1:]
        if not parts or (path.name == "__init__.py" and len(parts) == 1):
            continue  # the root package; a subpackage is its paragraph
        if len(parts) == 1:
            if f"{parts[0]}.py" not in named:
                missing.append(name)
            continue
        tokens = set(re.findall(r"`([\w.]+)`", paragraphs.get(parts[0], "")))
        if parts[-1] not in tokens and f"{parts[-1]}.py" not in tokens:
            missing.append(name)
    return missing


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


def test_layer_violations_name_the_import_and_the_unknown_unit(tmp_path) -> None:
    pkg = write_package(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/low/__init__.py": "",
            "pkg/low/a.py": "from pkg.high import b\n",
            "pkg/high/__init__.py": "",
            "pkg/high/b.py": "import pkg.low.a\n",
            "pkg/stray.py": "import pkg.low\n",
        },
    )
    layers = {"low": {"errors"}, "high": {"low"}, "pkg": set()}
    assert layer_violations(import_graph(pkg), layers) == [
        "pkg.low.a:1 imports pkg.high.b (low may not import high)",
        "pkg.stray: its unit 'stray' has no place in the layers",
    ]
    assert layer_violations(import_graph(pkg), {**layers, "low": {"high"}, "stray": {"low"}}) == []


def test_duplicate_bodies_are_found_whatever_their_names_docstrings_and_layout(tmp_path) -> None:
    pkg = write_package(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/a.py": """
                def speed(v, fps):
                    \"\"\"One docstring.\"\"\"
                    return (v[1:] - v[:-1]) * fps  # a comment


                class Thing:
                    def __enter__(self):
                        return self

                    def stub(self): ...
            """,
            "pkg/sub/__init__.py": "",
            "pkg/sub/b.py": """
                def rate(v, fps):
                    \"\"\"Another docstring.\"\"\"
                    return (v[1:] - v[:-1]) * (
                        fps
                    )


                def other(v, fps):
                    return (v[1:] - v[:-1]) / fps


                class Other:
                    def __enter__(self):
                        return self

                    def stub(self): ...
            """,
        },
    )
    assert duplicate_bodies(pkg) == [["pkg/a.py:2 speed", "pkg/sub/b.py:2 rate"]]


# --- the package ----------------------------------------------------------------------------


def test_the_package_import_graph_has_no_cycle() -> None:
    graph = import_graph(PACKAGE)
    assert len(graph) > 20 and sum(map(len, graph.values())) > 20, "the walk found the package"
    cycles = [describe_cycle(PACKAGE, graph, cycle) for cycle in find_cycles(graph)]
    assert not cycles, "import cycles (a module two others need belongs below both):\n" + "\n".join(
        cycles
    )


def test_the_package_follows_the_layers_of_docs_architecture() -> None:
    violations = layer_violations(import_graph(PACKAGE), LAYERS)
    assert not violations, "imports against the layers of docs/architecture.md:\n" + "\n".join(
        violations
    )


# The storage clients: only cc_motiongen.storage imports them; every other module reaches a
# bucket (or a local folder) through it.
STORAGE_CLIENTS = ("fsspec", "gcsfs", "google.cloud", "google.auth", "google.api_core", "s3fs")
STORAGE_MODULE = "cc_motiongen.storage"


def client_imports(root: Path, clients: tuple[str, ...]) -> dict[str, set[str]]:
    """Module -> the ``clients`` (or their submodules) it imports, at any level of the file."""
    found: dict[str, set[str]] = defaultdict(set)
    for name, path in module_names(root).items():
        is_package = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            for imported in _imported(name, is_package, node):
                hits = [c for c in clients if imported == c or imported.startswith(c + ".")]
                found[name].update(hits)
    return {name: hits for name, hits in found.items() if hits}


def test_client_imports_find_dotted_from_and_function_level_imports(tmp_path) -> None:
    pkg = write_package(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/a.py": "def f():\n    from google.cloud import storage\n",
            "pkg/b.py": "import fsspec.core\nimport google.protobuf\nimport gcsfsx\n",
            "pkg/c.py": "from gcsfs.retry import HttpError\nimport os\n",
        },
    )
    assert client_imports(pkg, STORAGE_CLIENTS) == {
        "pkg.a": {"google.cloud"},
        "pkg.b": {"fsspec"},
        "pkg.c": {"gcsfs"},
    }


def test_one_storage_client_serves_checkpoints_data_and_the_catalogue() -> None:
    importers = client_imports(PACKAGE, STORAGE_CLIENTS)
    assert set(importers) == {STORAGE_MODULE}, importers
    assert importers[STORAGE_MODULE] >= {"fsspec", "gcsfs"}
    graph = import_graph(PACKAGE)
    users = {"cc_motiongen.training.cloud", "cc_motiongen.data.loader"}
    users |= {"cc_motiongen.commands.catalogue_store", "cc_motiongen.data.synth_real"}
    assert all(STORAGE_MODULE in graph[user] for user in users)


def test_the_formatter_formats_every_line_of_the_package() -> None:
    """No ``fmt: skip`` / ``fmt: off`` in src: the layout is the formatter's, one for all."""
    marks = [
        f"{path.relative_to(PACKAGE)}:{n}"
        for path in sorted(PACKAGE.rglob("*.py"))
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if "# fmt: skip" in line or "# fmt: off" in line
    ]
    assert not marks, "lines kept from the formatter: " + ", ".join(marks)


def test_no_two_functions_of_the_package_have_the_same_body() -> None:
    groups = duplicate_bodies(PACKAGE)
    assert not groups, "functions with the same body (make one serve):\n" + "\n".join(
        ", ".join(group) for group in groups
    )


def test_the_layers_are_the_table_of_docs_architecture() -> None:
    stated = document_layers(DOCUMENT.read_text(), _FLOOR)
    assert stated == LAYERS, {
        unit: (stated.get(unit), LAYERS.get(unit))
        for unit in sorted(set(stated) | set(LAYERS))
        if stated.get(unit) != LAYERS.get(unit)
    }


def test_docs_architecture_names_every_module_in_its_package() -> None:
    missing = unnamed_modules(DOCUMENT.read_text(), PACKAGE)
    assert not missing, "modules docs/architecture.md does not name:\n" + "\n".join(missing)


def test_the_document_readers_on_a_small_document(tmp_path) -> None:
    pkg = write_package(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/low.py": "",
            "pkg/high/__init__.py": "",
            "pkg/high/a.py": "",
            "pkg/high/b.py": "",
        },
    )
    text = dedent(
        """\
        **`high/`** owns `a`.

        Elsewhere `b` and `low.py`.

        | `low` | nothing |
        | `high` | the floor, `low` |
        | `top` | anything |
        """
    )
    assert document_layers(text, {"errors"}) == {
        "low": set(),
        "high": {"errors", "low"},
        "top": None,
    }
    assert unnamed_modules(text, pkg) == ["pkg.high.b"]  # named, but not in its paragraph


# ---------------------------------------------------------------- typed package boundaries

# The packages whose public functions meet the packages around them through typed records
# (results.py, output/record.py, evaluation/document.py), never a string-keyed dict of anything.
TYPED_BOUNDARY = ("report", "evaluation", "commands", "inference")
LOOSE = re.compile(r"^(?:dict|Dict|Mapping|MutableMapping)\[str, Any\]$|^(?:dict|Dict)$")
# Genuinely free-form, each with its reason: "module.function" (a method: "module.Class.method").
FREE_FORM = {
    # a manifest's header: the JSON fields its caller adds (kind, step, ...), written as given
    "cc_motiongen.manifest.manifest_doc": "**header",
}
# Not typed yet, and said so ("module.function": part), each until its typed record lands.
NOT_YET_TYPED: dict[str, str] = {}


def _annotation(node: ast.expr | None) -> str:
    return "" if node is None else ast.unparse(node)


def loose_signatures(root: Path, packages: tuple[str, ...]) -> list[str]:
    """``name: part`` of every public function (and public method) under ``packages`` of
    ``root`` that takes or returns ``dict[str, Any]`` (or a bare dict), and of every public
    function anywhere under ``root`` that takes ``**kwargs: Any``."""
    found = []
    for name, path in module_names(root).items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        in_boundary = name.split(".")[1] in packages if "." in name else False
        for qualified, fn in _public_functions(name, tree):
            args = fn.args
            if args.kwarg is not None and _annotation(args.kwarg.annotation) == "Any":
                found.append(f"{qualified}: **{args.kwarg.arg}")
            if not in_boundary:
                continue
            for arg in (*args.posonlyargs, *args.args, *args.kwonlyargs):
                if LOOSE.match(_annotation(arg.annotation)):
                    found.append(f"{qualified}: {arg.arg}")
            if LOOSE.match(_annotation(fn.returns)):
                found.append(f"{qualified}: return")
    return found


def _public_functions(
    module: str, tree: ast.Module
) -> list[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]]:
    """Module-level functions and methods of module-level classes, without a leading _."""
    functions = (ast.FunctionDef, ast.AsyncFunctionDef)
    found = []
    for node in tree.body:
        if isinstance(node, functions) and not node.name.startswith("_"):
            found.append((f"{module}.{node.name}", node))
        if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            found += [(f"{module}.{node.name}.{m.name}", m) for m in node.body
                      if isinstance(m, functions) and not m.name.startswith("_")]  # fmt: skip
    return found


def test_package_boundaries_take_and_return_typed_records() -> None:
    allowed = {f"{name}: {part}" for name, part in (FREE_FORM | NOT_YET_TYPED).items()}
    found = set(loose_signatures(PACKAGE, TYPED_BOUNDARY))
    assert found <= allowed, "dict[str, Any] or **kwargs: Any at a package boundary:\n" + (
        "\n".join(sorted(found - allowed))
    )
    assert allowed <= found, f"allowed but gone (remove from the list): {sorted(allowed - found)}"


def test_the_boundary_check_finds_loose_signatures(tmp_path) -> None:
    pkg = write_package(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/report/__init__.py": "",
            "pkg/report/a.py": (
                "from typing import Any\n"
                "def page(doc: dict[str, Any]) -> str: ...\n"
                "def words(doc: Record) -> dict: ...\n"
                "def _inner(doc: dict[str, Any]) -> None: ...\n"
                "class Reader:\n"
                "    def read(self) -> Mapping[str, Any]: ...\n"
                "    def _raw(self) -> dict[str, Any]: ...\n"
            ),
            "pkg/low.py": (
                "def settings(**overrides: Any) -> None: ...\n"
                "def table(doc: dict[str, Any]) -> None: ...\n"  # outside the boundary
            ),
        },
    )
    assert sorted(loose_signatures(pkg, ("report",))) == [
        "pkg.low.settings: **overrides",
        "pkg.report.a.Reader.read: return",
        "pkg.report.a.page: doc",
        "pkg.report.a.words: return",
    ]
