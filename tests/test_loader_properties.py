"""Property-based tests of the file loaders (hypothesis): whatever a protocol file, a presets file, a rig file
or a weights file holds, loading it ends in a result or in one line (a `GripkitError`), never another exception;
and what a settings loader accepts is sane: every number finite and inside the range the rig can use (a
protocol's numbers within 0..1000, a preset's widths within a gripper's stroke, a rig's limits within its model's
stroke, speed and force), and a value nested past the reader's depth cap is refused, wherever it is.

Inputs are the shipped files mutated: keys dropped, added or given values of any TOML type (NaN, infinities and
1e308 included), tables replaced by values, bytes flipped, lines cut, text that is not UTF-8, arrays nested
33 to 50,000 deep; weights are npz archives with bytes flipped or cut, and archives whose arrays are replaced by
arrays of other types and shapes. `test_the_properties_catch_a_loader_that_accepts_nan_or_1e308` shows that the
properties fail for a loader that checks nothing. Derandomized with bounded example counts, so the suite stays
fast and the same on every run.
"""

from __future__ import annotations

import dataclasses
import enum
import io
import math
import tempfile
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gripkit.control.bundle.contents import KNOWN
from gripkit.control.bundle.demo_weights import init_weights
from gripkit.control.bundle.weights import load_weights, save_weights
from gripkit.dataset.protocol import load_materials, load_protocol
from gripkit.drivers.robotiq.codec import PROFILES
from gripkit.errors import GripkitError
from gripkit.files.safe_read import MAX_DEPTH
from gripkit.rig.config import load_rig_file

ROOT = Path(__file__).resolve().parents[1]
PROTOCOL = (ROOT / "protocols" / "slippage.toml").read_text()
MATERIALS = (ROOT / "protocols" / "materials.toml").read_text()
RIG = """\
[rig]
safe_state = "hold"
[agent1.gripper]
tcp = "127.0.0.1:50001"
slave_id = 9
model = "2F-85"
serial = "G1"
min_opening_mm = 6.0
max_opening_mm = 85.0
max_speed_mm_s = 50.0
max_force_pct = 50.0
[agent1.sensor]
serial = "28J3-CWXU"
[agent2.gripper]
port = "/dev/ttyUSB1"
[agent2.sensor]
serial = "28J3-ABCD"
"""
SETTINGS = settings(
    derandomize=True, max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


# ----------------------------------------------------------------------------------------- TOML
def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + value.encode("unicode_escape").decode("ascii").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return "{" + ", ".join(f'"{k}" = {toml_value(v)}' for k, v in value.items()) + "}"  # an inline table


def to_toml(data: dict[str, Any]) -> str:
    """A small TOML writer: scalars and lists first, then each table under its dotted header."""
    lines: list[str] = []

    def write(table: dict[str, Any], prefix: str) -> None:
        tables = {k: v for k, v in table.items() if isinstance(v, dict)}
        for key, value in table.items():
            if key not in tables:
                lines.append(f'"{key}" = {toml_value(value)}')
        for key, value in tables.items():
            lines.append(f'[{prefix}"{key}"]')
            write(value, f'{prefix}"{key}".')

    write(data, "")
    return "\n".join(lines) + "\n"


scalars = st.one_of(
    st.integers(-(2**40), 2**40), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
    st.booleans(), st.sampled_from([0, 1, 2, -1, 0.0, 85.0, 1e308, "", "hold", "open", "2F-140", "/dev/ttyUSB0"]),
)
values = st.one_of(scalars, st.lists(scalars, max_size=3), st.dictionaries(st.text(max_size=5), scalars, max_size=2))


def mutate_dict(base: dict[str, Any], data: st.DataObject, edits: int) -> dict[str, Any]:
    """The parsed file with up to `edits` keys dropped, added or set to any value (tables included)."""
    import copy

    out = copy.deepcopy(base)
    for _ in range(data.draw(st.integers(1, edits))):
        table = out
        while True:  # walk down into a random table
            keys = [k for k, v in table.items() if isinstance(v, dict)]
            if not keys or data.draw(st.booleans()):
                break
            table = table[data.draw(st.sampled_from(keys))]
        action = data.draw(st.sampled_from(["drop", "set", "add"]))
        if action == "add" or not table:
            table[data.draw(st.text(min_size=1, max_size=8))] = data.draw(values)
        elif action == "drop":
            del table[data.draw(st.sampled_from(sorted(table)))]
        else:
            table[data.draw(st.sampled_from(sorted(table)))] = data.draw(values)
    return out


def mutate_bytes(base: bytes, data: st.DataObject) -> bytes:
    """The file with bytes flipped, cut or inserted (invalid UTF-8 and broken syntax included)."""
    out = bytearray(base)
    for _ in range(data.draw(st.integers(1, 4))):
        position = data.draw(st.integers(0, max(0, len(out) - 1)))
        action = data.draw(st.sampled_from(["flip", "cut", "insert", "truncate"]))
        if action == "flip" and out:
            out[position] ^= data.draw(st.integers(1, 255))
        elif action == "cut":
            del out[position : position + data.draw(st.integers(1, 40))]
        elif action == "insert":
            out[position:position] = data.draw(st.binary(min_size=1, max_size=8))
        else:
            del out[position:]
    return bytes(out)


def ends_in_result_or_one_line(load: Callable[[Path], Any], content: bytes, suffix: str) -> Any:
    """What `load` returned for a file of `content`, or None where it refused the file in one line naming it."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"file{suffix}"
        path.write_bytes(content)
        try:
            return load(path)
        except GripkitError as exc:
            message = str(exc)
            assert message and "\n" not in message, repr(message)
            assert str(path) in message or path.name in message, f"the error does not name the file: {message}"
            return None


# ---------------------------------------------------------------------------------- what is accepted
def numbers_in(value: Any, where: str = "") -> Iterator[tuple[str, float]]:
    """Every number (not a bool) inside a loaded value: dataclasses, dicts, lists and tuples walked."""
    if isinstance(value, bool) or value is None or isinstance(value, str | Path | enum.Enum):
        return
    if isinstance(value, int | float):
        yield where, value
    elif dataclasses.is_dataclass(value):
        for item in dataclasses.fields(value):
            yield from numbers_in(getattr(value, item.name), f"{where}.{item.name}")
    elif isinstance(value, dict):
        for key, item in value.items():
            yield from numbers_in(item, f"{where}.{key}")
    elif isinstance(value, list | tuple):
        for position, item in enumerate(value):
            yield from numbers_in(item, f"{where}[{position}]")


def assert_finite(value: Any) -> None:
    for where, number in numbers_in(value):
        assert math.isfinite(number), f"{where} = {number} was accepted"


def assert_sane_protocol(protocol: Any) -> None:
    """Finite, and every physical number (widths, speeds, times, counts) within 0..1000: no routine needs more
    (the version is a name, not a quantity)."""
    assert_finite(protocol)
    for where, number in numbers_in(protocol):
        if where != ".version":
            assert 0 <= number <= 1000, f"{where} = {number} was accepted"
    assert protocol.sub_trials % 2 == 0 and protocol.first_active_agent in (1, 2)


def assert_sane_presets(presets: Any) -> None:
    """Each preset's widths are positive and at most 300 mm (the presets' own bound, about twice the widest
    Robotiq 2F: the rig's limits then apply)."""
    assert_finite(presets)
    widest = 300.0
    for name, preset in presets.items():
        for where in ("initial_width_mm", "slip_opening_mm"):
            width = getattr(preset, where)
            assert 0 < width <= widest, f"{name}.{where} = {width} was accepted"


def assert_sane_rig(rig: Any) -> None:
    """Each gripper's limits stay inside its model (stroke, top speed, force) and its address is one a bus or a
    socket can have; the lift waits a finite, positive time."""
    assert_finite(rig)
    for gripper in rig.grippers:
        model, limits = PROFILES[gripper.model], gripper.limits
        assert 0 <= limits.min_opening_mm < limits.max_opening_mm <= model.stroke_mm, gripper
        assert 0 < limits.max_speed_mm_s <= model.max_speed_mm_s and 0 < limits.max_force_pct <= 100, gripper
        assert 1 <= gripper.slave_id <= 247 and gripper.baud > 0, gripper
        assert gripper.tcp is None or 0 < gripper.tcp[1] < 65536, gripper
    assert 0 < rig.lift.timeout_s < math.inf


def _rig_loader(path: Path) -> Any:
    return load_rig_file(path)


LOADERS = {
    "protocol": (PROTOCOL, load_protocol, assert_sane_protocol),
    "materials": (MATERIALS, load_materials, assert_sane_presets),
    "rig": (RIG, _rig_loader, assert_sane_rig),
}


@pytest.mark.parametrize("which", sorted(LOADERS))
def test_the_unmutated_files_load_and_are_sane(which: str) -> None:
    text, load, sane = LOADERS[which]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "file.toml"
        path.write_text(text)
        loaded = load(path)
    assert loaded
    sane(loaded)


@pytest.mark.parametrize("which", sorted(LOADERS))
@SETTINGS
@given(data=st.data())
def test_what_an_edited_settings_file_loads_is_sane(which: str, data: st.DataObject) -> None:
    text, load, sane = LOADERS[which]
    loaded = ends_in_result_or_one_line(load, to_toml(mutate_dict(tomllib.loads(text), data, 4)).encode(), ".toml")
    if loaded is not None:
        sane(loaded)


def numeric_leaves(table: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """The key paths of every number (not a bool) in a parsed file."""
    found: list[tuple[str, ...]] = []
    for key, value in table.items():
        if isinstance(value, dict):
            found.extend(numeric_leaves(value, (*prefix, key)))
        elif isinstance(value, int | float) and not isinstance(value, bool):
            found.append((*prefix, key))
    return found


any_number = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-(2**62), 2**62),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e6, -1.0, 0, 0.0, 5e-324]),
)


@pytest.mark.parametrize("which", sorted(LOADERS))
@settings(derandomize=True, max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_whatever_number_a_setting_is_given_what_loads_is_sane(which: str, data: st.DataObject) -> None:
    """One number of the shipped file set to anything (NaN, infinities, 1e308, huge or negative integers): the
    file is refused, or what it loads is finite and in range."""
    text, load, sane = LOADERS[which]
    parsed = tomllib.loads(text)
    *path, key = data.draw(st.sampled_from(numeric_leaves(parsed)))
    table = parsed
    for part in path:
        table = table[part]
    table[key] = data.draw(any_number)
    loaded = ends_in_result_or_one_line(load, to_toml(parsed).encode(), ".toml")
    if loaded is not None:
        sane(loaded)


@pytest.mark.parametrize("which", sorted(LOADERS))
@SETTINGS
@given(data=st.data())
def test_what_a_damaged_settings_file_loads_is_sane(which: str, data: st.DataObject) -> None:
    text, load, sane = LOADERS[which]
    loaded = ends_in_result_or_one_line(load, mutate_bytes(text.encode(), data), ".toml")
    if loaded is not None:
        sane(loaded)


@pytest.mark.parametrize("which", sorted(LOADERS))
@settings(derandomize=True, max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_a_value_nested_past_the_cap_is_refused_wherever_it_is(which: str, data: st.DataObject) -> None:
    """An array nested MAX_DEPTH + 1 to 50,000 deep, under any table of the file (50,000 was RecursionError)."""
    text, load, _ = LOADERS[which]
    lines = text.splitlines()
    headers = [0] + [n + 1 for n, line in enumerate(lines) if line.startswith("[")]
    at = data.draw(st.sampled_from(headers))
    depth = data.draw(st.one_of(st.integers(MAX_DEPTH + 1, 2000), st.just(50_000)))
    lines.insert(at, '"deep" = ' + "[" * depth + "]" * depth)
    content = "\n".join(lines).encode() + b"\n"
    assert ends_in_result_or_one_line(load, content, ".toml") is None, "a nest past the cap was loaded"
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "file.toml"
        path.write_bytes(content)
        with pytest.raises(GripkitError, match=f"nested more than {MAX_DEPTH} levels deep"):
            load(path)


@pytest.mark.parametrize("bad", [math.nan, math.inf, 1e308, -1e308])
def test_the_properties_catch_a_loader_that_accepts_nan_or_1e308(bad: float) -> None:
    """The properties above are not constants: a loader that only parses (checks nothing) fails them."""
    def parse_only(path: Path) -> Any:
        return tomllib.loads(path.read_text())

    data = tomllib.loads(PROTOCOL)
    data["motion"]["grasp_speed_mm_s"] = bad
    loaded = ends_in_result_or_one_line(parse_only, to_toml(data).encode(), ".toml")
    with pytest.raises(AssertionError, match="grasp_speed_mm_s"):
        assert_sane_protocol(loaded)  # fails on the number, before it would look at a Protocol's attributes
    presets = tomllib.loads(MATERIALS)
    presets["wood"]["initial_width_mm"] = bad
    with pytest.raises(AssertionError, match="initial_width_mm"):
        assert_sane_presets({name: SimpleNamespace(**p) for name, p in presets.items()})
    assert ends_in_result_or_one_line(load_protocol, to_toml(data).encode(), ".toml") is None  # the real loader


# -------------------------------------------------------------------------------------- weights
def _weights_bytes(kind: str) -> bytes:
    with tempfile.TemporaryDirectory() as folder:
        return save_weights(Path(folder) / "w.npz", init_weights(kind)).read_bytes()


WEIGHTS = {kind: _weights_bytes(kind) for kind in ("two-agent", "single")}


@settings(derandomize=True, max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(WEIGHTS)), st.data())
def test_any_damaged_weights_file_loads_or_is_refused_in_one_line(kind: str, data: st.DataObject) -> None:
    ends_in_result_or_one_line(load_weights, mutate_bytes(WEIGHTS[kind], data), ".npz")


arrays = st.one_of(
    st.builds(np.array, scalars.filter(lambda v: not isinstance(v, dict))),
    st.builds(lambda shape, fill: np.full(shape, fill), st.lists(st.integers(0, 4), max_size=3).map(tuple),
              st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-9, 9), st.booleans())),
    st.binary(max_size=64).map(lambda b: np.frombuffer(b, dtype=np.uint8)),
    st.sampled_from([np.array("two-agent"), np.array("single"), np.array("{}"), np.array('{"rig": 1}'),
                     np.zeros((0,)), np.eye(3), np.array([1.0, 2.0, 3.0])]),
)


@settings(derandomize=True, max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(WEIGHTS)), st.data())
def test_weights_whose_arrays_are_replaced_load_or_are_refused_in_one_line(kind: str, data: st.DataObject) -> None:
    with np.load(io.BytesIO(WEIGHTS[kind]), allow_pickle=False) as archive:
        members = {name: archive[name] for name in archive.files}
    for _ in range(data.draw(st.integers(1, 3))):
        name = data.draw(st.sampled_from(sorted(set(KNOWN) | set(members))))
        if data.draw(st.booleans()) and name in members:
            del members[name]
        else:
            members[name] = data.draw(arrays)
    buffer = io.BytesIO()
    np.savez(buffer, **members)
    ends_in_result_or_one_line(load_weights, buffer.getvalue(), ".npz")
