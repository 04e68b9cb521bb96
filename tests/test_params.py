"""The parameter specs (`gripkit.params`): what each accepts, the one wording of every refusal, TOML tables and
command-line values checked by the same spec, and the typer options built from it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import pytest
import typer

from gripkit.errors import ConfigError, UsageError
from gripkit.params import REQUIRED, Param, check_flag, check_group, option, param, read_table, specs
from gripkit.rig.lift import LiftConfig, parse_lift


class Colour(StrEnum):
    RED = "red"
    BLUE = "blue"


@dataclass(frozen=True)
class Pump:
    """A small group with every kind of parameter."""

    rate_hz: float = param(help="Pump rate.", unit="Hz", low=0, high=60, low_open=True)
    strokes: int = param(10, "Strokes per run.", low=1, high=1000)
    pairs: int = param(2, "Paired strokes.", low=2, high=20, even=True)
    colour: Colour = param(Colour.RED, "Hose colour.", choices=tuple(c.value for c in Colour))
    label: str | None = param(None, "A name for the log.", optional=True)
    primed: bool = param(False, "Prime before the first stroke.")


def test_a_group_lists_its_specs_with_their_types_and_defaults() -> None:
    by_name = {s.name: s for s in specs(Pump)}
    assert list(by_name) == ["rate_hz", "strokes", "pairs", "colour", "label", "primed"]
    assert [by_name[n].kind for n in by_name] == [float, int, int, str, str, bool]
    assert by_name["rate_hz"].required and by_name["rate_hz"].default is REQUIRED
    assert by_name["strokes"].default == 10 and not by_name["strokes"].required
    assert by_name["label"].optional and by_name["label"].default is None


@pytest.mark.parametrize(
    ("name", "words"),
    [
        ("rate_hz", "a number > 0 and <= 60 Hz"),
        ("strokes", "a whole number in 1..1000"),
        ("pairs", "an even whole number in 2..20"),
        ("colour", "one of red, blue"),
        ("label", "a text"),
        ("primed", "true or false"),
    ],
)
def test_each_spec_says_what_it_accepts(name: str, words: str) -> None:
    spec = next(s for s in specs(Pump) if s.name == name)
    assert spec.describe() == words


@pytest.mark.parametrize(
    ("spec", "good", "bad"),
    [
        (Param(float, low=0, high=60, low_open=True), [60, 0.5, 1e-9], [0, -1, 60.0001, math.nan, math.inf, True, "5"]),
        (Param(int, low=1, high=1000), [1, 1000], [0, 1001, 2.0, 10**30, False, None]),
        (Param(int, low=2, high=20, even=True), [2, 20], [3, 22]),
        (Param(str, choices=("red", "blue")), ["red"], ["green", "", 3, None]),
        (Param(str), ["x"], ["", "   ", 3]),
        (Param(bool), [True, False], [1, 0, "true"]),
        (Param(str, optional=True), [None, "x"], [""]),
        (Param(float, low=0), [0, 1e300], [-1e-300, math.nan]),
    ],
)
def test_what_a_spec_accepts_and_refuses(spec: Param, good: list, bad: list) -> None:
    assert all(spec.accepts(v) for v in good), good
    assert not any(spec.accepts(v) for v in bad), [v for v in bad if spec.accepts(v)]


def test_a_toml_table_and_a_flag_are_refused_in_the_same_words() -> None:
    with pytest.raises(ConfigError) as in_file:
        read_table(Pump, {"rate_hz": 0}, "pump.toml", "pump.")
    with pytest.raises(UsageError) as on_line:
        check_flag(specs(Pump)[0], 0)
    assert str(in_file.value) == "pump.toml: pump.rate_hz must be a number > 0 and <= 60 Hz, got 0"
    assert str(on_line.value) == "--rate-hz must be a number > 0 and <= 60 Hz, got 0"
    check_flag(specs(Pump)[0], None)  # not given on the command line: nothing to check


@pytest.mark.parametrize(
    ("table", "words"),
    [
        ({"rate_hz": 5, "strokess": 3}, "pump.toml: unknown key pump.strokess (did you mean pump.strokes?); allowed: "
                                        "rate_hz, strokes, pairs, colour, label, primed"),
        ({"rate_hz": 5, "volume": 3}, "pump.toml: unknown key pump.volume; allowed: rate_hz,"),
        ({"strokes": 3}, "pump.toml: missing key pump.rate_hz (a number > 0 and <= 60 Hz)"),
        ({"rate_hz": 5, "strokes": 2.5}, "pump.toml: pump.strokes must be a whole number in 1..1000, got 2.5"),
        ({"rate_hz": 5, "pairs": 3}, "pump.toml: pump.pairs must be an even whole number in 2..20, got 3"),
        ({"rate_hz": 5, "colour": "green"}, "pump.toml: pump.colour must be one of red, blue, got 'green'"),
        ({"rate_hz": 5, "primed": "yes"}, "pump.toml: pump.primed must be true or false, got 'yes'"),
        ({"rate_hz": {"nested": 1}}, "pump.toml: pump.rate_hz must be a number > 0 and <= 60 Hz, got {'nested': 1}"),
        ({"rate_hz": 5, "label": 7}, "pump.toml: pump.label must be a text, got 7"),
    ],
)
def test_each_refusal_of_a_table_is_one_line_naming_file_and_field(table: dict, words: str) -> None:
    with pytest.raises(ConfigError) as caught:
        read_table(Pump, table, "pump.toml", "pump.")
    message = str(caught.value)
    assert words in message and "\n" not in message


def test_a_hostile_value_is_shown_short_and_escaped() -> None:
    spec = Param(float, name="rate_hz")
    with pytest.raises(ConfigError) as caught:
        spec.check("\x1b[2J\x1b[31m" + "9" * 500, "pump.toml: pump.rate_hz", ConfigError)
    message = str(caught.value)
    assert "\x1b" not in message and "\\x1b" in message and len(message) < 140 and message.endswith("...")
    with pytest.raises(ConfigError) as key:
        read_table(Pump, {"rate_hz": 5, "\x1b[31mred\n": 1}, "pump.toml")
    assert "\x1b" not in str(key.value) and "\n" not in str(key.value)


def test_a_hostile_toml_file_is_refused_by_its_spec(tmp_path: Path) -> None:
    """A real file through a real loader: a 30-digit integer, nan and an escape sequence, each one line."""
    from gripkit.rig.config import load_rig_file

    text = _RIG
    for old, new, words in (
        ("slave_id = 9", "slave_id = 999999999999999999999999999999",
         "agent1.gripper.slave_id must be a whole number in 1..247, got 999999999999999999999999999999"),
        ("baud = 115200", "baud = nan", "agent1.gripper.baud must be a whole number in 1200..1000000 baud, got nan"),
        ("[agent2.sensor]", '[agent2.sensor]\n"\\u001b[31m" = 1',
         "unknown key agent2.sensor.'\\x1b[31m'; allowed: path, serial"),
    ):
        path = tmp_path / "rig.toml"
        path.write_text(text.replace(old, new, 1))
        with pytest.raises(ConfigError) as caught:
            load_rig_file(path)
        message = str(caught.value)
        assert message.startswith(f"{path}: ") and words in message and "\n" not in message and "\x1b" not in message


_RIG = """
[agent1.gripper]
port = "/dev/ttyUSB0"
slave_id = 9
baud = 115200
[agent1.sensor]
serial = "28J3-CWXU"
[agent2.gripper]
port = "/dev/ttyUSB1"
[agent2.sensor]
serial = "28J3-AAAA"
"""


def test_a_group_instance_is_checked_naming_its_flags() -> None:
    check_group(Pump(rate_hz=5))
    with pytest.raises(UsageError, match=r"^--strokes must be a whole number in 1\.\.1000, got 0$"):
        check_group(Pump(rate_hz=5, strokes=0))


def test_an_option_is_built_from_its_spec() -> None:
    by_name = {s.name: s for s in specs(Pump)}
    strokes = option(by_name["strokes"])
    assert strokes.default == 10 and strokes.param_decls == ("--strokes",)
    assert strokes.help == "Strokes per run. (a whole number in 1..1000) Default: 10."
    primed = option(by_name["primed"])
    assert primed.param_decls == ("--primed/--no-primed",) and primed.help.endswith("Default: off.")
    assert option(by_name["rate_hz"], given_default=None).default is None


def test_the_lift_table_is_its_spec() -> None:
    """`LiftConfig`'s defaults are the spec's and what `parse_lift` gives an empty table."""
    assert parse_lift({}, Path("lab.toml")) == LiftConfig()
    assert {s.name: s.default for s in specs(LiftConfig)} == {
        "mode": "prompt", "lift_command": None, "lower_command": None, "timeout_s": 30.0}


def _options(command: object) -> dict[str, object]:
    """The options (not the arguments) of a built command, by parameter name."""
    return {p.name: p for p in command.params if p.param_type_name == "option"}  # type: ignore[attr-defined]


def test_train_options_are_their_specs() -> None:
    """Every training setting is an option of `gripkit train` with the spec's flag, range and default in its
    help, and no training option exists that the spec does not declare."""
    from gripkit.cli import app
    from gripkit.train.settings import TrainConfig

    root = typer.main.get_command(app)
    train = root.commands["train"]  # type: ignore[attr-defined]
    options = _options(train)
    declared = specs(TrainConfig)
    fixed = {"out", "resume", "config_file", "force", "cache", "json_output", "help"}
    assert set(options) - fixed == {s.name for s in declared}
    for spec in declared:
        got = options[spec.name]
        assert spec.flag in got.opts, spec.name
        assert got.default is None, spec.name  # --config FILE, then the spec's default, fill it in
        assert got.help.startswith(spec.help), spec.name
        if spec.low is not None or spec.choices:
            assert f"({spec.describe()})" in got.help, spec.name
        if spec.show_default():
            assert got.help.endswith(f"Default: {spec.show_default()}."), spec.name


@pytest.mark.parametrize(
    ("command", "flags"),
    [
        ("run-controller", {"--hold": "duration_s", "--approach-speed": "approach_speed_mm_s",
                            "--grasp-timeout": "grasp_timeout_s", "--rate": "rate_hz"}),
        ("evaluate", {"--hold": "duration_s", "--grasp-timeout": "grasp_timeout_s"}),
    ],
)
def test_loop_options_are_the_loop_settings_specs(command: str, flags: dict[str, str]) -> None:
    """The loop's options of run-controller and evaluate show `LoopSettings`' default and range (both commands
    check the value with that spec: tests/test_cli_numbers.py and tests/test_cli_control.py refuse bad ones)."""
    from gripkit.cli import app
    from gripkit.control.loop.settings import LoopSettings

    built = typer.main.get_command(app).commands[command]  # type: ignore[attr-defined]
    by_flag = {opt: p for p in _options(built).values() for opt in p.opts}  # type: ignore[attr-defined]
    loop = {s.name: s for s in specs(LoopSettings)}
    for flag, name in flags.items():
        spec, got = loop[name], by_flag[flag]
        assert got.default == spec.default == getattr(LoopSettings(), name), flag
        assert f"({spec.describe()})" in got.help, flag
        assert spec.show_default() == "" or got.help.endswith(f"Default: {spec.show_default()}."), flag


def _spec(where: str) -> Param:
    """The spec `module:Group:field` (or `module:SPEC`) names (imported here: the test module stays light)."""
    import importlib

    from gripkit.params import spec_of

    module, name, *group_field = where.split(":")
    found = getattr(importlib.import_module(module), name)
    return spec_of(found, group_field[0]) if group_field else found


EVALUATE = "gripkit.evaluate.plan:Settings:"
PRESET = "gripkit.dataset.protocol:MaterialPreset:"
MEASURED = "Measured on this rig (overrides the preset): "
SPEC = "the spec's default"
BUILT_FROM_SPECS = [
    # (command, flag, spec, what the command's help puts first, the option's default)
    ("evaluate", "--runs", EVALUATE + "runs", "", SPEC),
    ("evaluate", "--seed", EVALUATE + "seed", "", SPEC),
    ("evaluate", "--jobs", EVALUATE + "jobs", "", SPEC),
    ("evaluate", "--hold", EVALUATE + "hold_s", "", SPEC),
    ("evaluate", "--grasp-timeout", EVALUATE + "grasp_timeout_s", "", SPEC),
    ("evaluate", "--frame-latency-ms", EVALUATE + "frame_latency_ms", "", SPEC),
    ("run-controller", "--frame-latency-ms", EVALUATE + "frame_latency_ms", "With --sim: ", SPEC),
    ("collect", "--initial-width", PRESET + "initial_width_mm", MEASURED, None),  # None: the preset's width
    ("collect", "--slip-width", PRESET + "slip_opening_mm", MEASURED, None),
    ("dataset export", "--val-fraction", "gripkit.commands.dataset:EXPORT_VAL_FRACTION", "", SPEC),
    *[(f"gripper {verb}", flag, f"gripkit.rig.bus:{name}", "", SPEC)
      for verb in ("activate", "calibrate", "move", "open", "close", "status")
      for flag, name in (("--slave-id", "SLAVE_ID"), ("--baud", "BAUD"))],
    ("sim gripper", "--slave-id", "gripkit.rig.bus:SLAVE_ID", "", SPEC),
    ("plot", "--dpi", "gripkit.figures.output:DPI", "", SPEC),
    ("replay", "--dpi", "gripkit.figures.output:DPI", "With --plot: ", SPEC),
    ("run-controller", "--seed", "gripkit.evaluate.defaults:RUN_SEED", "With --sim: ", SPEC),
    ("run-controller", "--vary", "gripkit.evaluate.defaults:RUN_VARY", "With --sim: ", SPEC),
    ("evaluate", "--vary", "gripkit.evaluate.defaults:VARY", "", SPEC),
    ("collect", "--trials", "gripkit.collect.settings:TRIALS", "", SPEC),
    ("collect", "--seed", "gripkit.collect.settings:SEED", "", SPEC),  # None: drawn at random, then recorded
    *[(f"gripper {verb}", "--timeout", "gripkit.rig.motion:TIMEOUT", "", SPEC)
      for verb in ("activate", "calibrate", "move", "open", "close")],
    *[(f"gripper {verb}", flag, f"gripkit.rig.motion:{name}", "", given)
      for verb in ("move", "open", "close")
      for flag, name, given in (("--speed", "SPEED", SPEC), ("--force-pct", "FORCE", None))],  # None: the driver's
    *[(f"gripper {verb}", "--model", "gripkit.rig.bus:MODEL", "Unless the rig file names this gripper's: ", None)
      for verb in ("activate", "calibrate", "move", "open", "close", "status")],  # None: the rig file's, else 2F-85
    ("sim gripper", "--model", "gripkit.rig.bus:MODEL", "", SPEC),
    ("sim gripper", "--stiffness", "gripkit.sim.settings:STIFFNESS", "", SPEC),
    ("sim snapshot", "--seed", "gripkit.sim.settings:SENSOR_SEED", "", SPEC),
    ("weights init", "--seed", "gripkit.control.defaults:DEMO_SEED", "", SPEC),
    ("weights init", "--kind", "gripkit.control.defaults:WEIGHTS_KIND", "", None),  # required: no default
    ("run-controller", "--controller", "gripkit.control.defaults:CONTROLLER", "", SPEC),
    ("dataset export", "--seed", "gripkit.commands.dataset:EXPORT_SEED", "", SPEC),
    ("view", "--duration", "gripkit.view.settings:WATCH_DURATION", "", SPEC),  # None: until stopped
]


@pytest.mark.parametrize(("command", "flag", "where", "lead", "given"), BUILT_FROM_SPECS,
                         ids=[f"{c} {f}" for c, f, *_ in BUILT_FROM_SPECS])
def test_each_converted_option_is_its_spec(command: str, flag: str, where: str, lead: str, given: object) -> None:
    """The built option's default and help (text, range, unit, shown default) are the spec's, word for word."""
    from gripkit.cli import app

    spec = _spec(where)
    built = typer.main.get_command(app)
    for word in command.split():
        built = built.commands[word]  # type: ignore[attr-defined]
    got = {opt: p for p in _options(built).values() for opt in p.opts}[flag]  # type: ignore[attr-defined]
    text = spec.option_help()
    assert got.help == (lead + text[:1].lower() + text[1:] if lead else text)
    assert got.default == (spec.default if given == SPEC else given)
    assert f"({spec.describe()})" in got.help or spec.kind in (bool, str)


def test_the_library_defaults_are_the_specs_the_options_are_built_from() -> None:
    """Where a library call has the default a converted option shows, it is the spec's own value: the driver's
    force, the codec's and the emulator's model, the emulator's object, the collection's request, the demo weights'
    and snapshot's seeds."""
    import inspect

    from gripkit.collect import settings as collect_settings
    from gripkit.collect.session import CollectionRequest
    from gripkit.control.bundle.contents import KINDS
    from gripkit.control.bundle.demo_weights import init_weights
    from gripkit.control.defaults import CONTROLLER, DEMO_SEED, WEIGHTS_KIND, ControllerKind
    from gripkit.drivers.robotiq import bus, codec, driver
    from gripkit.rig import bus as rig_bus
    from gripkit.rig import motion
    from gripkit.sim import settings as sim_settings
    from gripkit.sim.gripper_model import ElasticObject, GripperModel
    from gripkit.sim.snapshot import write_snapshot

    request = CollectionRequest(material="wood", out=Path("dataset"))
    assert (request.trials, request.seed) == (collect_settings.TRIALS.default, collect_settings.SEED.default)
    assert motion.FORCE.default == driver.DEFAULT_FORCE_PCT == bus.DEFAULT_FORCE_PCT
    assert tuple(codec.PROFILES) == bus.MODELS == rig_bus.MODEL.choices
    assert all(name == profile.model for name, profile in codec.PROFILES.items())
    assert inspect.signature(GripperModel).parameters["model"].default == rig_bus.MODEL.default == bus.DEFAULT_MODEL
    assert ElasticObject(30.0).stiffness_n_per_mm == sim_settings.STIFFNESS.default
    assert inspect.signature(write_snapshot).parameters["seed"].default == sim_settings.SENSOR_SEED.default
    assert inspect.signature(init_weights).parameters["seed"].default == DEMO_SEED.default
    assert set(WEIGHTS_KIND.choices) == set(KINDS) and CONTROLLER.choices == tuple(ControllerKind)


def test_the_varied_parts_named_in_the_vary_help_are_the_variations() -> None:
    from gripkit.evaluate.defaults import RUN_VARY, VARY, VARY_PARTS
    from gripkit.sim.variation import VaryPart, parse_vary

    assert VARY_PARTS == tuple(part.value for part in VaryPart)
    assert parse_vary(VARY.default) == frozenset(VaryPart) and parse_vary(RUN_VARY.default) == frozenset()
    assert all(", ".join(VARY_PARTS) in spec.help for spec in (VARY, RUN_VARY))


def test_the_export_split_shares_trainings_default_and_allows_no_validation() -> None:
    from gripkit.commands.dataset import EXPORT_VAL_FRACTION
    from gripkit.train.settings import TrainConfig

    assert EXPORT_VAL_FRACTION.default == TrainConfig().val_fraction
    assert EXPORT_VAL_FRACTION.accepts(0.0) and not EXPORT_VAL_FRACTION.accepts(0.95)


def test_the_rig_files_link_settings_are_the_light_specs_the_options_use() -> None:
    """The rig file's loader checks slave_id and baud with the specs --slave-id and --baud are built from."""
    from gripkit.drivers.robotiq import bus as robotiq_bus
    from gripkit.drivers.robotiq import transport
    from gripkit.rig import bus, config

    assert config.SLAVE_ID is bus.SLAVE_ID and config.BAUD is bus.BAUD
    assert (bus.SLAVE_ID.low, bus.SLAVE_ID.high, bus.SLAVE_ID.default) == (
        robotiq_bus.SLAVE_ID_LOW, robotiq_bus.SLAVE_ID_HIGH, robotiq_bus.DEFAULT_SLAVE_ID)
    assert transport.SerialAddress("/dev/ttyUSB0").baud == bus.BAUD.default


def test_evaluate_settings_are_checked_and_name_their_fields() -> None:
    """`Settings` takes its defaults from the specs its options are built from, and a refused value names the
    setting (a library caller, like benches/bench_table3.py, is checked as the command line is; the command checks
    its own flags first, test_evaluate.py)."""
    from gripkit.evaluate.defaults import JOBS, RUNS, SEED
    from gripkit.evaluate.plan import Settings
    from gripkit.sim.latency import FRAME_LATENCY_MS

    settings = Settings(objects=("banana",), controllers=(), parts=frozenset(), weights={})
    assert (settings.runs, settings.seed, settings.jobs, settings.frame_latency_ms) == (
        RUNS.default, SEED.default, JOBS.default, FRAME_LATENCY_MS.default)
    for change, words in (({"runs": 0}, "evaluation setting runs must be a whole number in 1..1000, got 0"),
                          ({"hold_s": 0.0}, "evaluation setting hold_s must be a number > 0 and <= 86400 s, got 0.0"),
                          ({"frame_latency_ms": 401.0},
                           "evaluation setting frame_latency_ms must be a number in 0..400 ms, got 401.0")):
        with pytest.raises(UsageError) as caught:
            Settings(objects=("banana",), controllers=(), parts=frozenset(), weights={}, **change)
        assert str(caught.value) == words
