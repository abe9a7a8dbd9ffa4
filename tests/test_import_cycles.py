"""vsp's modules import each other without cycles, counting the imports inside functions too."""

from __future__ import annotations

import ast
from pathlib import Path

import vsp

ROOT = Path(vsp.__file__).parent


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, name: str, modules: set[str]) -> set[str]:
    """The vsp modules ``path`` imports anywhere in its body (module level, functions, TYPE_CHECKING blocks).

    ``from a.b import c`` counts as importing ``a.b.c`` when that is a module, else ``a.b``. A package's
    ``__init__`` runs when any of its modules is imported, which this graph does not add: the cycles it shows are
    the ones in the code.
    """
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name in modules)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                if sub in modules:
                    found.add(sub)
                elif target in modules:
                    found.add(target)
    found.discard(name)
    return found


def import_graph() -> dict[str, set[str]]:
    """Module -> the vsp modules it imports."""
    paths = {_module_name(p): p for p in ROOT.rglob("*.py")}
    modules = set(paths)
    return {name: _imports(path, name, modules) for name, path in paths.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (its modules in order, the first repeated at the end), or None."""
    WHITE, GREY, BLACK = 0, 1, 2
    colour = dict.fromkeys(graph, WHITE)
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        colour[node] = GREY
        stack.append(node)
        for nxt in sorted(graph[node]):
            if colour[nxt] == GREY:
                return stack[stack.index(nxt):] + [nxt]
            if colour[nxt] == WHITE:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        colour[node] = BLACK
        return None

    for start in sorted(graph):
        if colour[start] == WHITE:
            cycle = visit(start)
            if cycle:
                return cycle
    return None


def test_the_cycle_finder_finds_a_cycle_and_passes_a_tree():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_the_graph_sees_imports_inside_functions(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from vsp.geometry import exp_se3\n    import vsp.camera\n", encoding="utf-8")
    assert _imports(src, "vsp.m", {"vsp.geometry", "vsp.camera"}) == {"vsp.geometry", "vsp.camera"}


def test_vsp_has_no_import_cycle():
    graph = import_graph()
    assert len(graph) > 80 and "vsp.pipeline.step" in graph
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_the_modules_a_spawned_process_starts_from_import_first_in_a_fresh_interpreter() -> None:
    """A process of a run (the world, the recorder) starts by importing its module before anything else: each
    imports cleanly as the first vsp module of an interpreter (a package-level cycle would fail half-way there)."""
    import subprocess
    import sys

    for module in ("vsp.world.process", "vsp.recorder.process", "vsp.world.simulated_world",
                   "vsp.pipeline.processes", "vsp.pipeline.run", "vsp.pipeline"):
        done = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, text=True)
        assert done.returncode == 0, f"import {module} first: {done.stderr.strip().splitlines()[-1:]}"
