"""gripkit's modules and what each imports, read from the source with `ast`: every import counts, also one inside
a function (it only defers the dependency, it does not remove it). For the layering and module-shape tests."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "gripkit"


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules(package: Path = PACKAGE) -> dict[str, Path]:
    """Every module below `package`, by dotted name."""
    return {module_name(path, package.parent): path for path in package.rglob("*.py")}


def imports(path: Path, name: str | None = None) -> set[str]:
    """Every module `path` imports, as absolute names (`from ..sim import rig` gives gripkit.sim and
    gripkit.sim.rig); `name` is the module's own (default: from its place under the repository)."""
    name = name or module_name(path)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            found.add(module)
            found.update(f"{module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return found
