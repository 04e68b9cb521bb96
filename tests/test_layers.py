"""The layers of design.md, read from the source: the drivers import nothing above them, collection and control
never import the simulation, and rigs are assembled in one place.

Every import counts, also one inside a function: it only defers the dependency, it does not remove it.
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

import pytest

from tests.import_graph import PACKAGE, imports, module_name


def _sources(folder: str) -> list[Path]:
    return sorted((PACKAGE / folder).rglob("*.py"))


def _within(module: str, *roots: str) -> bool:
    return any(module == root or module.startswith(root + ".") for root in roots)


def test_the_drivers_import_nothing_above_them() -> None:
    allowed = ("gripkit.drivers", "gripkit.clock", "gripkit.closing", "gripkit.errors", "gripkit.files.safe_read",
               "gripkit.files.atomic")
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


KERNEL = {"gripkit", "gripkit.__main__", "gripkit.cli", "gripkit.errors", "gripkit.clock", "gripkit.closing",
          "gripkit.interrupts", "gripkit.console", "gripkit.guard", "gripkit.params"}
"""design.md's layout: the package root keeps the kernel (errors, clock, `with` closing, interrupts, console, guard,
the parameter specs everything declares its settings with) and the CLI entry; everything else lives in a room."""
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


LONG_OPTION = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
COMMAND = "`gripkit "


@cache
def _gripkit_flags() -> frozenset[str]:
    """Every long option the gripkit command line declares (both of a --x/--no-x pair), read from the CLI."""
    import typer.main

    from gripkit.cli import app

    flags: set[str] = set()
    commands = [typer.main.get_command(app)]
    while commands:
        command = commands.pop()
        for param in command.params:
            flags.update(o for o in (*getattr(param, "opts", ()), *getattr(param, "secondary_opts", ()))
                         if o.startswith("--"))
        commands.extend(getattr(command, "commands", {}).values())
    return frozenset(flags)


def names_the_command_line(text: str) -> bool:
    """Whether a text speaks the gripkit command line's words: one of its own `--flag`s, or a `gripkit COMMAND` in
    backquotes. Another program's flags (udevadm's --reload-rules) are not gripkit's, and what builds the options
    from the specs (params.option's "--x/--no-x" declarations) names no flag of its own."""
    return COMMAND in text or any(option in _gripkit_flags() for option in LONG_OPTION.findall(text))


@pytest.mark.parametrize(("text", "counted"), [
    ("its checkpoint is kept: continue with --resume DIR", True),
    ("--no-limits: nothing limits its fingers", True),
    ("choose another --out FILE", True),
    ("--target-margin-counts", True),
    ("a port from `gripkit devices`", True),
    ("sudo udevadm control --reload-rules && sudo udevadm trigger", False),
    ("/--no-", False),
    ("---|", False),
    ("continue it by resuming", False),
    ("--resumed", False),
])
def test_the_command_lines_words_are_gripkits_own_flags_and_commands(text: str, counted: bool) -> None:
    assert len(_gripkit_flags()) > 50 and {"--resume", "--no-limits", "--out", "--sim"} <= _gripkit_flags()
    assert names_the_command_line(text) is counted


UNCONVERTED: dict[str, int] = {
    # Each entry: a library module and how many of its string literals still name a flag or command, with why.
    # It may only shrink: convert a message (name the setting, pass `settings=`, map it in commands/_flags.py)
    # and lower its count; a count above what the module has left fails too, so the list never goes stale.
    # Empty: every library message names settings (a log line's too, `extra={"settings": ...}`), and a file's
    # text names the command that made it only as that command says (`written_by`, `drafted_by`, `repeat_with`).
}


def _docstrings(tree: ast.AST) -> set[int]:
    """A module's, class's or function's docstring, and every other string standing alone as a statement."""
    return {id(node.value) for node in ast.walk(tree)
            if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
            and isinstance(node.value.value, str)}


def _flag_literals(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = _docstrings(tree)
    return [f"{path.relative_to(PACKAGE).as_posix()}:{node.lineno}: {node.value!r}" for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip
            and names_the_command_line(node.value)]


def test_library_messages_name_settings_not_flags() -> None:
    """design.md: only cli.py and commands/ word messages in flags. The library names the setting (and lists it in
    the error's `settings`); `commands/_flags.py` adds the flag on the command line."""
    found: dict[str, list[str]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        if _within(module_name(path), *CLI):
            continue
        literals = _flag_literals(path)
        if literals:
            found[path.relative_to(PACKAGE).as_posix()] = literals
    over = [line for module, lines in found.items() if len(lines) > UNCONVERTED.get(module, 0) for line in lines]
    assert not over, over
    stale = {module: (allowed, len(found.get(module, []))) for module, allowed in UNCONVERTED.items()
             if len(found.get(module, [])) < allowed}
    assert not stale, f"lower these allowances to what is left (allowed, found): {stale}"


def test_the_cli_adds_the_flag_of_each_setting_an_error_names() -> None:
    from gripkit.commands._flags import FLAGS, with_flags
    from gripkit.errors import UsageError

    error = UsageError("out: already a dataset; continue it by resuming or choose another output folder",
                       settings=("resuming", "another output folder"))
    assert with_flags(error) == ("out: already a dataset; continue it by resuming (--resume) or choose another "
                                 "output folder (--out)")
    assert with_flags(UsageError("a setting no flag sets", settings=("no such setting",))) == "a setting no flag sets"
    from gripkit.commands._flags import add_flags, command_line

    assert add_flags("start over without resuming, or keep it by resuming", ("resuming", "without resuming")) == (
        "start over without resuming (no --resume), or keep it by resuming (--resume)")  # the longer one first
    assert add_flags("resuming continues it; resuming again", ("resuming", "resuming")) == (
        "resuming (--resume) continues it; resuming again")  # a setting named twice gets its flag once
    assert add_flags("preresuming is no mention", ("resuming",)) == "preresuming is no mention"  # whole words
    assert command_line("the device listing", (("the given serial port", "/dev/my port"),)) == (
        "gripkit devices --port '/dev/my port'")
    assert all(flag.startswith(("--", "no --", "without --", "`gripkit ")) for flag in FLAGS.values())


def _named_settings(path: Path) -> set[str]:
    """The settings a module's errors and log lines name: `settings=(...)`, `..._SETTINGS = (...)` and a log
    record's `extra={"settings": (...)}`, as string constants."""
    tuples = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.keyword) and node.arg in ("settings", "note_settings"):
            tuples.append(node.value)
        elif isinstance(node, ast.Dict):
            tuples += [value for key, value in zip(node.keys, node.values, strict=True)
                       if isinstance(key, ast.Constant) and key.value == "settings"]
        elif isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id.endswith("_SETTINGS")
                                                  for t in node.targets):
            tuples.append(node.value)
    return {item.value for value in tuples if isinstance(value, ast.Tuple)
            for item in value.elts if isinstance(item, ast.Constant) and isinstance(item.value, str)}


def _text(node: ast.expr) -> str | None:
    """A message's literal text, each f-string placeholder as "{}"."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        return "".join(part.value if isinstance(part, ast.Constant) else "{}" for part in node.values)
    return None


def test_each_error_names_its_settings_word_for_word() -> None:
    """The CLI adds a flag beside the setting's mention: an error naming a setting its message lacks gets none.
    An error's message (or a log line's) is its first argument; a report line (a doctor `Check`) names them in any
    of its texts."""
    unmentioned = []
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.Call) or not node.args:
                continue
            texts = [_text(arg) for arg in node.args]
            text = "\n".join(t for t in texts if t is not None) if texts[0] is not None else None
            for keyword in node.keywords:
                named = keyword.value if keyword.arg == "settings" else None
                if keyword.arg == "extra" and isinstance(keyword.value, ast.Dict):  # a log record's
                    named = next((value for key, value in zip(keyword.value.keys, keyword.value.values, strict=True)
                                  if isinstance(key, ast.Constant) and key.value == "settings"), None)
                if isinstance(named, ast.Tuple) and text is not None:
                    unmentioned += [f"{module_name(path)}:{node.lineno}: {item.value!r}" for item in named.elts
                                    if isinstance(item, ast.Constant) and item.value not in text]
    assert not unmentioned, unmentioned


def test_every_setting_a_library_error_names_has_its_flag() -> None:
    """A setting with no flag in commands/_flags.py would leave the user's line without what to type."""
    from gripkit.commands._flags import FLAGS

    named = {setting for path in PACKAGE.rglob("*.py") if not _within(module_name(path), *CLI)
             for setting in _named_settings(path)}
    assert len(named) > 20, "the scan found the settings the library names"
    assert named <= FLAGS.keys(), sorted(named - FLAGS.keys())
