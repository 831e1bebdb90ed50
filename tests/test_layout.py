"""The package layout: no import cycle, the library apart from experiments and stages, and a
public surface per package.

The import graph is read from the source (every `import` statement, function-level ones
included), not from what a test run happens to import: importing `a.b.c` runs `a` and `a.b`
first, so those are edges too, and a name taken from a package's lazy public surface
(`from lftools.render import RenderOptions`) is an edge to the module that defines it.
"""
from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("lftools", "pipelines")


def module_files() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = module_files()


def _is_package(name: str) -> bool:
    return MODULES.get(name, Path()).name == "__init__.py"


def _defining_module(package: str, name: str) -> str | None:
    """The project module behind `from package import name`, or None if it is an attribute."""
    if f"{package}.{name}" in MODULES:
        return f"{package}.{name}"
    obj = getattr(importlib.import_module(package), name, None)
    mod = getattr(obj, "__module__", None)
    return mod if mod in MODULES and mod != package else None


def _with_parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1) if ".".join(parts[:i]) in MODULES]


def imports_of(module: str) -> set[str]:
    """Every project module that importing `module` (or calling any of its functions) imports."""
    tree = ast.parse(MODULES[module].read_text())
    base = module if _is_package(module) else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                out.update(_with_parents(alias.name))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base.split(".")[: len(base.split(".")) - (node.level - 1)]
                target = ".".join(anchor + ([node.module] if node.module else []))
            else:
                target = node.module
            if target.split(".")[0] not in PACKAGES:
                continue
            out.update(_with_parents(target))
            if target in MODULES and _is_package(target):
                for alias in node.names:
                    dep = _defining_module(target, alias.name)
                    if dep:
                        out.update(_with_parents(dep))
    out.discard(module)
    return out


GRAPH = {m: imports_of(m) for m in MODULES}


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm: the components with more than one module (a cycle each)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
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

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_planted_cycle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert strongly_connected(graph) == [["a", "b", "c"]]
    assert strongly_connected({"a": {"b"}, "b": set()}) == []


def test_import_graph_sees_function_level_and_lazy_imports():
    # lftools.fields.bake imports its numba kernels inside a function
    assert "lftools.fields.bake_kernels" in GRAPH["lftools.fields.bake"]
    assert "lftools.fields" in GRAPH["lftools.fields.bake"]


def test_no_import_cycle():
    assert strongly_connected(GRAPH) == []


def test_library_imports_no_stage_and_no_experiment():
    # lftools.cli is the console script, the one module above the stages: it finds them by name.
    for module, deps in GRAPH.items():
        if not module.startswith("lftools") or module.startswith("lftools.experiments") or module == "lftools.cli":
            continue
        bad = sorted(d for d in deps if d.startswith("pipelines") or d.startswith("lftools.experiments"))
        assert bad == [], f"{module} imports {bad}"


def test_registry_and_errors_are_leaves():
    for leaf in ("lftools.registry", "lftools.errors", "lftools.atomic", "lftools._exports"):
        allowed = {"lftools", "lftools.errors"} if leaf == "lftools.atomic" else {"lftools"}  # atomic raises OutputError
        assert GRAPH[leaf] <= allowed, f"{leaf} imports {sorted(GRAPH[leaf])}"


@pytest.mark.parametrize("package", sorted(m for m in MODULES if _is_package(m) and m.startswith("lftools.")))
def test_every_package_says_what_it_is_and_exports_what_exists(package):
    mod = importlib.import_module(package)
    assert mod.__doc__ and len(mod.__doc__.split()) >= 8, f"{package} needs a docstring"
    for name in getattr(mod, "__all__", ()):
        assert getattr(mod, name) is not None, f"{package}.{name}"
