"""The layout of ARCHITECTURE.md holds: imports run api -> scenarios -> planner -> energy_model,
no import cycles, no private name imported from another module."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("energy_model", "planner", "scenarios", "api")
# What each package may import from the project (besides itself).
ALLOWED = {
    "energy_model": set(),
    "planner": {"energy_model"},
    "scenarios": {"planner", "energy_model"},
    "api": {"scenarios", "planner", "energy_model"},
}


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            if "examples" in path.relative_to(ROOT).parts:
                continue  # example scripts, run as files
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path):
    """(imported module, imported names or None, line) for every import, nested ones too."""
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, None, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                if not is_package:
                    base = base[:-1]
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            yield module, [alias.name for alias in node.names], node.lineno


def _project_target(module: str, names) -> list[str]:
    """Project modules an import statement loads (a ``from pkg import submodule`` included)."""
    targets = []
    if module in MODULES:
        targets.append(module)
    for name in names or ():
        if f"{module}.{name}" in MODULES:
            targets.append(f"{module}.{name}")
    return targets


def _graph() -> dict[str, set[str]]:
    graph = {name: set() for name in MODULES}
    for name, path in MODULES.items():
        for module, names, _line in _imports(name, path):
            for target in _project_target(module, names):
                if target != name:
                    graph[name].add(target)
    return graph


def test_modules_found():
    assert {"energy_model.vehicle", "planner.search", "scenarios.sweep", "api.app"} <= set(MODULES)


@pytest.mark.parametrize("package", PACKAGES)
def test_import_direction(package):
    bad = []
    for name, path in MODULES.items():
        if name.split(".")[0] != package:
            continue
        for module, _names, line in _imports(name, path):
            top = module.split(".")[0]
            if top in PACKAGES and top != package and top not in ALLOWED[package]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    assert not bad, "\n".join(bad)


def find_cycles(graph: dict[str, set[str]]) -> list[str]:
    """Every back edge of a depth-first search, as ``a -> b -> a``."""
    state: dict[str, int] = {}
    cycles = []

    def visit(node, stack):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt) :] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    return cycles


def test_no_import_cycles():
    cycles = find_cycles(_graph())
    assert not cycles, "\n".join(cycles)


@pytest.mark.parametrize(
    "graph, expected",
    [
        ({"a": {"b"}, "b": {"a"}}, ["a -> b -> a"]),
        ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, ["a -> b -> c -> a"]),
        ({"a": {"b", "c"}, "b": {"c"}, "c": set()}, []),
    ],
)
def test_cycle_finder(graph, expected):
    assert find_cycles(graph) == expected


def test_no_private_names_imported_across_modules():
    bad = []
    for name, path in MODULES.items():
        for module, names, line in _imports(name, path):
            if module.split(".")[0] not in PACKAGES:
                continue
            for imported in names or ():
                if not imported.startswith("_"):
                    continue
                # a private submodule of the importer's own package is part of that package
                own_package = name.rsplit(".", 1)[0] if path.name != "__init__.py" else name
                if f"{module}.{imported}" in MODULES and module == own_package:
                    continue
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {imported} from {module}")
    assert not bad, "\n".join(bad)
