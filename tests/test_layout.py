"""The package is laid out by layer (README "Layout"): no module imports a layer above its own, no
import cycle, and a function-local import only where it keeps a heavy or optional dependency out
of the modules that do not need it, each saying so (``# lazy: …``) — so no function-local import
can hide a cycle. Read from the source with ``ast`` (nothing is imported)."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "walker"

#: the floors, lowest first: a module may import its own package and the floors below it only
#: (sensors and muscles, spinal and supraspinal stand side by side and import neither of each other)
RANK = {"model": 0, "body": 1, "sensors": 2, "muscles": 2, "spinal": 3, "supraspinal": 3, "diagrams": 4, "fused": 5,
        "studies": 6, "tuning": 7, "cli": 8}


def _modules() -> dict:
    out = {}
    for p in sorted(PACKAGE.rglob("*.py")):
        parts = ["walker", *p.relative_to(PACKAGE).with_suffix("").parts]
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (p, is_pkg)
    return out


MODULES = _modules()


def _targets(module: str, is_pkg: bool, node) -> list:
    """The walker modules an import statement names (``from .x import y``: module ``x.y`` if it is one, else ``x``)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            pkg = module.split(".") if is_pkg else module.split(".")[:-1]
            pkg = pkg[:len(pkg) - (node.level - 1)]
            base = ".".join(pkg + ([node.module] if node.module else []))
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
    return [n for n in names if n == "walker" or n.startswith("walker.")]


def _imports():
    """(module, line, target, at module level?, source line, line above) for every import of a walker module."""
    for module, (path, is_pkg) in MODULES.items():
        src = path.read_text().splitlines()
        tree = ast.parse("\n".join(src))
        top = {id(n) for n in tree.body} | {id(n) for s in tree.body if isinstance(s, (ast.If, ast.Try))
                                            for n in ast.walk(s)}
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                line = src[node.lineno - 1]
                above = src[node.lineno - 2] if node.lineno > 1 else ""
                for target in _targets(module, is_pkg, node) or [None]:
                    yield module, node.lineno, target, id(node) in top, line, above


def _floor(module: str) -> str:
    return module.split(".")[1] if module.count(".") else module


def test_the_layer_list_covers_every_package():
    assert {_floor(m) for m in MODULES if m != "walker"} == set(RANK)


def test_no_module_imports_a_layer_above_or_beside_its_own():
    up = [f"{m}:{ln} imports {t}" for m, ln, t, _, _, _ in _imports()
          if t and m != "walker" and _floor(t) != _floor(m) and t != "walker" and RANK[_floor(t)] >= RANK[_floor(m)]]
    assert not up, "\n".join(up)


def test_no_import_cycle_among_the_modules():
    graph = {m: set() for m in MODULES}
    for m, _, t, _, _, _ in _imports():  # function-local imports count too: they must not hide a cycle
        if t and t != m and t in graph and not m.startswith(t + "."):  # a module's own package __init__ is not a cycle
            graph[m].add(t)
    state, cycles = {}, []

    def visit(m, path):
        state[m] = "open"
        for t in sorted(graph[m]):
            if state.get(t) == "open":
                cycles.append(" -> ".join(path[path.index(t):] + [t]))
            elif t not in state:
                visit(t, path + [t])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, "\n".join(cycles)


def test_every_function_local_import_says_why_it_is_lazy():
    # any import (walker's or a library's) inside a function must carry a "# lazy: reason" comment
    unexplained = []
    for module, (path, _) in MODULES.items():
        src = path.read_text().splitlines()
        for fn in ast.walk(ast.parse("\n".join(src))):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if isinstance(node, (ast.Import, ast.ImportFrom)):
                        here, above = src[node.lineno - 1], src[node.lineno - 2]
                        if "# lazy:" not in here and "# lazy:" not in above:
                            unexplained.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: {here.strip()}")
    assert not unexplained, "\n".join(unexplained)
