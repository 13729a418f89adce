"""The package's layout rules, measured from the code: imports point down (no cycle, lazy imports included),
no private name is imported from another module, no module is over 400 lines."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("fmaps_core", "fmaps_addon")
MAX_LINES = 400


def _modules():
    """{dotted module name: path} of both packages."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


def _imports(name, path, modules):
    """(imported module, imported names) of every import statement in the module, at any depth."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                if sub in modules:  # "from . import module": the module itself
                    yield sub, []
                elif target in modules:
                    yield target, [alias.name]
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in modules:
                    yield alias.name, []


@pytest.fixture(scope="module")
def graph():
    modules = _modules()
    edges = {name: {} for name in modules}
    for name, path in modules.items():
        for target, names in _imports(name, path, modules):
            if target != name:
                edges[name].setdefault(target, set()).update(names)
    return modules, edges


def test_no_import_cycle(graph):
    _, edges = graph
    # A package's __init__ re-exports its modules' names: it sits above them, so its own edges to them
    # are not a cycle; an import of the package itself by one of its modules would be.
    state, stack, cycles = {}, [], []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in edges[node]:
            if nxt.startswith(node + "."):  # a package importing its own modules
                continue
            if state.get(nxt) == "open":
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for node in edges:
        if node not in state:
            visit(node)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_no_private_name_imported_from_another_module(graph):
    _, edges = graph
    private = sorted(f"{src} imports {name} from {dst}" for src, targets in edges.items()
                     for dst, names in targets.items() for name in names
                     if name.startswith("_") and not name.startswith("__"))
    assert not private, private


def test_no_module_over_400_lines(graph):
    modules, _ = graph
    long = {name: n for name, path in modules.items() if (n := len(path.read_text().splitlines())) > MAX_LINES}
    assert not long, long


def test_the_core_does_not_import_blender_or_the_addon(graph):
    modules, edges = graph
    for name, path in modules.items():
        if name.startswith("fmaps_core"):
            assert not any(dst.startswith("fmaps_addon") for dst in edges[name]), name
            tree = ast.parse(path.read_text())
            imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
            imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
            assert "bpy" not in imported, name
