"""The package's import graph, read from the source with `ast`: no cycle among python/hiroc's
modules, counting the imports inside functions too (a cycle they hide is still a cycle)."""

import ast
from pathlib import Path

from conftest import ROOT

PACKAGE = ROOT / "python"


def modules() -> dict[str, Path | None]:
    """Module name -> source file; the compiled core is a leaf with no source."""
    out: dict[str, Path | None] = {"hiroc._core": None}
    for path in (PACKAGE / "hiroc").rglob("*.py"):
        parts = path.relative_to(PACKAGE).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imports(name: str, path: Path, known: dict) -> set[str]:
    """The hiroc modules `name` imports anywhere in its file (`from pkg import mod` names mod)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([node.module] if node.module else []))
            targets = [
                f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names
            ]
        else:
            continue
        for t in targets:
            while t and t not in known:  # `import hiroc.x.y` as attribute access: its module
                t = t.rpartition(".")[0]
            if t and t != name and t.startswith("hiroc"):
                found.add(t)
    return found


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while (w := stack.pop()) != v:
                comp.append(w)
            if comp:
                out.append(sorted([v, *comp]))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle():
    known = modules()
    graph = {m: imports(m, p, known) if p else set() for m, p in known.items()}
    assert len(graph) > 40 and graph["hiroc.rl.trainer"]  # the walk saw the package
    assert cycles(graph) == []


def test_the_walk_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_cli_parser_loads_no_torch():
    """`hiroc --help` and argument errors answer in about a second: the parser (its defaults
    read from hiroc.config and hiroc.rl.config) must not import torch."""
    import subprocess
    import sys

    code = (
        "import sys; from hiroc.cli import build_parser; build_parser(); "
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
