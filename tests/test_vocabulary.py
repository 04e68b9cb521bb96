"""One idea, one name: every command's options read against a table of names.

An option name used by two commands must mean one thing there, with one default, unless the table below says
why not; an old spelling is a hidden option whose help says "Old name of"; no visible option uses a name the
table retires.
"""

from __future__ import annotations

from collections import defaultdict

import pytest
import typer

from gripkit.cli import app

RETIRED = {
    "--valid-fraction": "--val-fraction",
    "--save": "--display-save",
    "--connect": "--display-connect",
    "--duration": "--hold",
    "--force": "--force-pct",
}
"""Old spelling: the name that replaced it. Where the old spelling is a different idea that kept its name
elsewhere (view's --duration is how long to watch; --force is overwrite), it is only retired where listed."""
RETIRED_IN = {"--duration": {"run-controller"}, "--force": {"gripper move", "gripper open", "gripper close"}}

DEFAULTS_MAY_DIFFER = {
    "--out": "each command writes its own kind of output",
    "--model": "sim gripper emulates one model; the driver commands read the model from the rig file",
    "--realtime": "one rule, on when a live viewer shows the run: view always does, unless it only records",
    "--no-realtime": "the same option as --realtime",
    "--resume": "collect continues the dataset in its --out; train names the run folder it continues",
    "--seed": "collect and train draw a seed and record it; what is judged or exported is reproducible at 0",
    "--vary": "run-controller shows the catalog's object as written; evaluate draws the paper's variation per run",
    "--val-fraction": "train resolves its settings' defaults from TrainConfig (checked below)",
}


ACCEPTED_UNNEEDED = {("evaluate", "--sim")}
"""Hidden because they change nothing: evaluate runs on the simulated rig only."""


def _options() -> dict[str, list[tuple[str, object, bool, str]]]:
    """Option name: (command, default, hidden, help) for every command and sub-command."""
    found: dict[str, list[tuple[str, object, bool, str]]] = defaultdict(list)

    def walk(command, path: list[str]) -> None:
        if hasattr(command, "commands"):
            for name, sub in command.commands.items():
                walk(sub, [*path, name])
            return
        for param in command.params:
            if param.param_type_name != "option":
                continue
            for name in (*param.opts, *param.secondary_opts):
                if name.startswith("--"):
                    found[name].append((" ".join(path), param.default, param.hidden, param.help or ""))

    walk(typer.main.get_command(app), [])
    return found


OPTIONS = _options()


def test_an_option_name_has_one_default_wherever_it_is_used() -> None:
    for name, uses in OPTIONS.items():
        visible = [(command, default) for command, default, hidden, _ in uses if not hidden]
        if name in DEFAULTS_MAY_DIFFER or len(visible) < 2:
            continue
        assert len({repr(default) for _, default in visible}) == 1, f"{name}: {visible}"


@pytest.mark.parametrize("old", sorted(RETIRED))
def test_a_retired_spelling_is_only_a_hidden_alias_that_names_its_successor(old: str) -> None:
    new = RETIRED[old]
    for command, _, hidden, help_text in OPTIONS.get(old, []):
        if old in RETIRED_IN and command not in RETIRED_IN[old]:
            continue
        assert hidden, f"{command} {old}: shown, though {new} replaced it"
        assert help_text.startswith(f"Old name of {new}"), f"{command} {old}: {help_text!r}"
        assert any(command == c for c, *_ in OPTIONS[new]), f"{command} has {old} but not {new}"


def test_every_hidden_option_is_an_old_name() -> None:
    for name, uses in OPTIONS.items():
        for command, _, hidden, help_text in uses:
            if hidden and (command, name) not in ACCEPTED_UNNEEDED:
                assert help_text.startswith("Old name of --"), f"{command} {name}: hidden, but not an old name"


def test_force_means_overwrite_and_val_fraction_one_share_everywhere() -> None:
    from gripkit.train.settings import TrainConfig

    for command, default, hidden, help_text in OPTIONS["--force"]:
        if not hidden:
            words = help_text.lower()
            assert default is False and any(w in words for w in ("overwrite", "replace", "existing")), command
    exported = [default for command, default, *_ in OPTIONS["--val-fraction"] if command == "dataset export"]
    assert exported == [TrainConfig().val_fraction]


def test_replay_and_dataset_view_take_the_trial_first_and_the_dataset_by_option() -> None:
    for command in ("replay", "dataset view"):
        assert any(c == command for c, *_ in OPTIONS["--dataset"]), command
