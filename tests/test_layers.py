"""The package's layers: every import of a tgo module, lazy or type-only included, points to its own layer
or one below it; no import cycles; no private names reached across modules; small folders and modules.

The checks read the source (the AST), not ``sys.modules``, so an import inside a function or under
``TYPE_CHECKING`` counts like any other.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "tgo"

# Bottom to top: a module may import from its own layer and the layers before it. The root package
# ``tgo`` is the public facade above every layer; no module inside tgo imports it.
LAYERS = ("core", "linalg", "robot", "scene", "demos", "optim", "timing", "tuning", "viz", "inputs", "cli", "experiments")

MAX_MODULES_PER_FOLDER = 12
MAX_LINES_PER_MODULE = 420  # about 400


@dataclass(frozen=True)
class Import:
    module: str  # the importing module
    target: str  # the tgo module it imports (a submodule where ``from pkg import sub`` names one)
    names: tuple[str, ...]  # the names taken from the target (empty for ``import x``)
    line: int


def module_names(root: Path) -> dict[str, Path]:
    """Every module of the package under ``root``, by dotted name."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def imports(root: Path) -> list[Import]:
    """Every import of a module of the package, with relative imports resolved."""
    mods = module_names(root)
    top = root.name
    found = []
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.split(".")[0] == top:
                        found.append(Import(name, alias.name, (), node.lineno))
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if target.split(".")[0] != top:
                    continue
                taken = []
                for alias in node.names:
                    if f"{target}.{alias.name}" in mods:
                        found.append(Import(name, f"{target}.{alias.name}", (), node.lineno))
                    else:
                        taken.append(alias.name)
                if taken:
                    found.append(Import(name, target, tuple(taken), node.lineno))
    return found


def layer_of(name: str) -> int | None:
    """The layer index of a module, None for the root facade."""
    parts = name.split(".")
    if len(parts) == 1:
        return None
    return LAYERS.index(parts[1])


def upward_imports(root: Path) -> list[str]:
    out = []
    for imp in imports(root):
        own, other = layer_of(imp.module), layer_of(imp.target)
        if own is None:
            continue  # the facade re-exports every layer
        if other is None:
            out.append(f"{imp.module}:{imp.line} imports the root package {imp.target} (the facade above every layer)")
        elif other > own:
            out.append(f"{imp.module}:{imp.line} ({LAYERS[own]}) imports {imp.target} ({LAYERS[other]}, a layer above)")
    return out


def private_imports(root: Path) -> list[str]:
    return [
        f"{imp.module}:{imp.line} imports {n} from {imp.target}"
        for imp in imports(root)
        for n in imp.names
        if n.startswith("_") and not (n.startswith("__") and n.endswith("__")) and imp.target != imp.module
    ]


def _own_private_names(tree: ast.AST) -> set[str]:
    """The private names a module defines: functions, classes, attributes set on ``self`` or ``cls``,
    variables and fields."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and isinstance(node.value, ast.Name) \
                and node.value.id in ("self", "cls"):
            names.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.startswith("_"):
            names.add(node.value)  # setattr(obj, "_name", ...) and __slots__
    return names


def private_attribute_reads(root: Path) -> list[str]:
    """``obj._name`` where ``_name`` is not defined in the reading module: a reach into another module's
    internals. Attributes of imported third-party modules (``torch._dynamo``) are left to those packages."""
    out = []
    for name, path in module_names(root).items():
        tree = ast.parse(path.read_text(), str(path))
        own = _own_private_names(tree)
        modules = {a.asname or a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        for node in ast.walk(tree):
            if not (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")):
                continue
            if isinstance(node.value, ast.Name) and node.value.id in modules | {"self", "cls"}:
                continue
            if node.attr not in own:
                out.append(f"{name}:{node.lineno} reaches into {ast.unparse(node)}")
    return out


def cycles(root: Path) -> list[list[str]]:
    """Strongly connected components of more than one module in the import graph (Tarjan)."""
    graph: dict[str, set[str]] = {m: set() for m in module_names(root)}
    for imp in imports(root):
        if imp.target in graph and imp.target != imp.module:
            graph[imp.module].add(imp.target)
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_every_module_sits_in_a_layer():
    for name in module_names(ROOT):
        parts = name.split(".")
        assert len(parts) == 1 or parts[1] in LAYERS, f"{name} is in no layer; LAYERS = {LAYERS}"


def test_imports_run_downwards_only():
    assert upward_imports(ROOT) == []


def test_no_import_cycles():
    assert cycles(ROOT) == []


def test_no_private_name_is_imported_across_modules():
    assert private_imports(ROOT) == []


def test_no_private_attribute_is_read_across_modules():
    assert private_attribute_reads(ROOT) == []


def test_folders_and_modules_stay_small():
    mods = module_names(ROOT)
    folders: dict[Path, int] = {}
    for path in mods.values():
        if path.name != "__init__.py":
            folders[path.parent] = folders.get(path.parent, 0) + 1
    assert {str(f): n for f, n in folders.items() if n > MAX_MODULES_PER_FOLDER} == {}
    long = {str(p.relative_to(ROOT.parent)): n for p in mods.values() if (n := len(p.read_text().splitlines())) > MAX_LINES_PER_MODULE}
    assert long == {}


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "tgo"
    for rel, src in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(src)
    return root


PLANTED = {
    "__init__.py": "",
    "core/__init__.py": "",
    "robot/__init__.py": "",
    "robot/model.py": "from tgo.core.base import helper\n",
    "optim/__init__.py": "",
    "optim/planner.py": "def plan():\n    pass\n",
}


@pytest.mark.parametrize(
    "source, check, expected",
    [
        # an upward import hidden in a function body
        ("def helper():\n    from tgo.optim.planner import plan\n", upward_imports, "imports tgo.optim.planner (optim, a layer above)"),
        # an upward import only for a type
        ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..optim import planner\n", upward_imports, "imports tgo.optim.planner"),
        # the facade, imported from inside
        ("import tgo\n", upward_imports, "imports the root package tgo"),
        # a cycle through a lazy import
        ("def helper():\n    from tgo.robot import model\n", cycles, "tgo.core.base"),
        # a private name
        ("from tgo.robot.model import _hidden\n", private_imports, "imports _hidden from tgo.robot.model"),
        # a private attribute of another module's object
        ("def helper(robot):\n    return robot._consts()\n", private_attribute_reads, "reaches into robot._consts"),
        # a private attribute of another module's object, written
        ("def helper(planner):\n    planner._eager = True\n", private_attribute_reads, "reaches into planner._eager"),
    ],
)
def test_the_checks_find_what_is_planted(tmp_path, source, check, expected):
    root = _package(tmp_path, {**PLANTED, "core/base.py": source})
    found = check(root)
    assert any(expected in str(f) for f in found), found
    clean = _package(tmp_path / "clean", {**PLANTED, "core/base.py": "def helper():\n    return 1\n"})
    assert check(clean) == []


def test_the_readme_lists_the_layers_in_their_order_with_every_module():
    import re

    text = (ROOT.parent / "README.md").read_text()
    section = text[text.index("## Layout\n") : text.index("\n## ", text.index("## Layout\n") + 1)]
    rows = re.findall(r"^\| (\d+) \| `tgo/(\w+)/` \| (.*) \|$", section, re.M)
    assert [folder for _, folder, _ in rows] == list(LAYERS)
    assert [int(k) for k, _, _ in rows] == list(range(len(LAYERS)))
    for _, folder, cell in rows:
        listed = set(re.findall(r"`(\w+)`", cell))
        modules = {p.stem for p in (ROOT / folder).rglob("*.py") if not p.name.startswith("__")}
        assert modules <= listed, f"tgo/{folder}/: not in the README's Layout table: {sorted(modules - listed)}"
