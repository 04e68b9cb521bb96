"""The layers of design.md, read from the source: the drivers import nothing above them, collection and control
never import the simulation, and rigs are assembled in one place.

Every import counts, also one inside a function: it only defers the dependency, it does not remove it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.import_graph import PACKAGE, imports, module_name


def _sources(folder: str) -> list[Path]:
    return sorted((PACKAGE / folder).rglob("*.py"))


def _within(module: str, *roots: str) -> bool:
    return any(module == root or module.startswith(root + ".") for root in roots)


def test_the_drivers_import_nothing_above_them() -> None:
    allowed = ("gripkit.drivers", "gripkit.clock", "gripkit.errors", "gripkit.files.safe_read", "gripkit.files.atomic")
    above = {
        f"{module_name(path)} imports {module}"
        for path in _sources("drivers")
        for module in imports(path)
        if _within(module, "gripkit") and not _within(module, *allowed)
    }
    assert not above, sorted(above)


@pytest.mark.parametrize("layer", ["collect", "control"])
def test_collection_and_control_never_import_the_simulation(layer: str) -> None:
    """They receive a `Rig`; what only the simulated rig has (the world's truth, putting the object back) is
    handed to them by the commands."""
    simulation = {
        f"{module_name(path)} imports {module}"
        for path in _sources(layer)
        for module in imports(path)
        if _within(module, "gripkit.sim")
    }
    assert not simulation, sorted(simulation)


def _calls(path: Path, names: set[str]) -> set[str]:
    called = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else None
            if name in names:
                called.add(name)
    return called


def test_rigs_are_assembled_in_one_place() -> None:
    """`Rig` and `SimulatedRig` are built only by gripkit/rig/assembly.py (the real rig) and gripkit/sim/rig.py
    (the simulated one); the simulated rig is built through gripkit/rig/assembly.py, except by the evaluation, whose
    runs each draw their own simulated variation."""
    builders = {"rig.assembly": {"Rig"}, "sim.rig": {"SimulatedRig"}}
    sim_builders = {"rig.assembly", "evaluate.runs"}
    misplaced = []
    for path in PACKAGE.rglob("*.py"):
        name = module_name(path).removeprefix("gripkit.")
        for call in _calls(path, {"Rig", "SimulatedRig"}) - builders.get(name, set()):
            misplaced.append(f"{name} builds a {call}")
        if name not in sim_builders and _calls(path, {"build_sim_rig"}):
            misplaced.append(f"{name} calls build_sim_rig")
    assert not misplaced, sorted(misplaced)


def test_no_library_module_imports_the_cli() -> None:
    """The CLI depends on the library, never the reverse: only cli.py and commands/ import gripkit.commands."""
    upward = {
        f"{module_name(path)} imports {module}"
        for path in PACKAGE.rglob("*.py")
        if not _within(module_name(path), "gripkit.commands", "gripkit.cli")
        for module in imports(path)
        if _within(module, "gripkit.commands")
    }
    assert not upward, sorted(upward)


KERNEL = {"gripkit", "gripkit.__main__", "gripkit.cli", "gripkit.errors", "gripkit.clock", "gripkit.interrupts",
          "gripkit.console", "gripkit.guard", "gripkit.params"}
"""design.md's layout: the package root keeps the kernel (errors, clock, interrupts, console, guard, the parameter
specs everything declares its settings with) and the CLI entry; everything else lives in a room."""
CLI = ("gripkit.cli", "gripkit.__main__", "gripkit.commands")
"""The command line: the top floor."""


def test_the_package_root_keeps_only_the_kernel() -> None:
    root = {module_name(path) for path in PACKAGE.glob("*.py")}
    assert root <= KERNEL, sorted(root - KERNEL)


def test_the_dataset_imports_nothing_that_reads_or_writes_it() -> None:
    """The format is the hub: collection, control, training and every consumer import it, never the reverse."""
    above = ("gripkit.collect", "gripkit.control", "gripkit.sim", "gripkit.train", "gripkit.evaluate",
             "gripkit.replay", "gripkit.view", "gripkit.export", "gripkit.figures", *CLI)
    found = {
        f"{module_name(path)} imports {module}"
        for path in _sources("dataset")
        for module in imports(path)
        if _within(module, *above)
    }
    assert not found, sorted(found)
