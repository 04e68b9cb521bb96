"""The shape issue 12 asked for in the controller runtime, replay and the validator: no import cycle (an import
inside a function counts: it only hides a cycle), and no module of them much over a few hundred lines."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.import_graph import PACKAGE, imports, modules

CHECKED = ("gripkit.control", "gripkit.replay", "gripkit.dataset.validate")
"""The modules split for issue 12: gripkit.control (not its loop), the replay package and the validator's modules."""
MAX_LINES = 350
PACKAGE_MAX_LINES = 500
"""Issue 12: no module in gripkit/ over about 500 lines."""


def _modules() -> dict[str, Path]:
    return modules(PACKAGE)


def _imports(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The gripkit modules `path` imports anywhere in its body."""
    return {t for t in imports(path, name) if t in known and t != name}


def _in_scope(name: str) -> bool:
    if name.startswith("gripkit.control.loop"):
        return False
    return any(name == c or name.startswith(c + ".") or name.startswith(c + "_") for c in CHECKED)


def _cycle_through(start: str, graph: dict[str, set[str]]) -> list[str] | None:
    """A path start → … → start in `graph`, or None."""
    stack = [(start, [start])]
    seen: set[str] = set()
    while stack:
        node, path = stack.pop()
        for nxt in graph.get(node, ()):
            if nxt == start:
                return [*path, start]
            if nxt not in seen:
                seen.add(nxt)
                stack.append((nxt, [*path, nxt]))
    return None


def test_the_module_graph_finds_a_planted_cycle(tmp_path: Path) -> None:
    """The checker itself: two modules that import each other, one from inside a function, are a cycle."""
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "a.py").write_text("from .b import thing\n")
    (tmp_path / "pkg" / "b.py").write_text("def thing():\n    from .a import other\n")
    modules = {"pkg": tmp_path / "pkg/__init__.py", "pkg.a": tmp_path / "pkg/a.py", "pkg.b": tmp_path / "pkg/b.py"}
    graph = {name: _imports(name, path, modules) for name, path in modules.items()}
    assert _cycle_through("pkg.a", graph) == ["pkg.a", "pkg.b", "pkg.a"]


def test_no_import_cycle_in_the_split_modules() -> None:
    modules = _modules()
    graph = {name: _imports(name, path, modules) for name, path in modules.items()}
    checked = sorted(name for name in modules if _in_scope(name))
    assert "gripkit.control.bundle.weights" in checked and "gripkit.control.encoder" in checked
    cycles = [cycle for name in checked if (cycle := _cycle_through(name, graph))]
    assert not cycles, " ; ".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize("name", sorted(n for n in _modules() if _in_scope(n)))
def test_each_split_module_stays_small(name: str) -> None:
    lines = len(_modules()[name].read_text(encoding="utf-8").splitlines())
    assert lines <= MAX_LINES, f"{name} has {lines} lines (issue 12: one job per module, a few hundred lines)"


@pytest.mark.parametrize("name", sorted(_modules()))
def test_no_module_in_the_package_is_a_god_module(name: str) -> None:
    lines = len(_modules()[name].read_text(encoding="utf-8").splitlines())
    assert lines <= PACKAGE_MAX_LINES, f"{name} has {lines} lines (issue 12: no module over about 500)"


def _needs(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The gripkit modules `name` needs loaded: `from P import m` of a submodule needs P.m (Python loads P's face
    first whatever the face holds, so that edge is not a dependency of ours), any other name from P needs P."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            found.update(f"{module}.{a.name}" if f"{module}.{a.name}" in known else module for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return {module for module in found if module in known and module != name}


def test_no_import_cycle_in_the_package() -> None:
    """Issue 21: not one cycle in the whole package, an import inside a function or under TYPE_CHECKING
    included."""
    known = _modules()
    graph = {name: _needs(name, path, known) for name, path in known.items()}
    cycles = {tuple(sorted(cycle[:-1])): cycle for name in sorted(known) if (cycle := _cycle_through(name, graph))}
    assert not cycles, " ; ".join(" -> ".join(c) for c in cycles.values())
