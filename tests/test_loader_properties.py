"""Property-based tests of the file loaders (hypothesis): whatever a protocol file, a presets file, a rig file
or a weights file holds, loading it ends in a result or in one line (a `GripkitError`), never another exception.

Inputs are the shipped files mutated: keys dropped, added or given values of any TOML type (NaN and
infinities included), tables replaced by values, bytes flipped, lines cut, text that is not UTF-8; weights are
npz archives with bytes flipped or cut, and archives whose arrays are replaced by arrays of other types and
shapes. Derandomized with bounded example counts, so the suite stays fast and the same on every run.
"""

from __future__ import annotations

import io
import math
import tempfile
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gripkit.collect.protocol import load_materials, load_protocol
from gripkit.config import load_rig_file
from gripkit.control.bundle import KNOWN
from gripkit.control.demo_weights import init_weights
from gripkit.control.weights import load_weights, save_weights
from gripkit.errors import GripkitError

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


def ends_in_result_or_one_line(load: Callable[[Path], Any], content: bytes, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"file{suffix}"
        path.write_bytes(content)
        try:
            load(path)
        except GripkitError as exc:
            message = str(exc)
            assert message and "\n" not in message, repr(message)
            assert str(path) in message or path.name in message, f"the error does not name the file: {message}"


def _rig_loader(path: Path) -> Any:
    return load_rig_file(path)


LOADERS = {
    "protocol": (PROTOCOL, load_protocol),
    "materials": (MATERIALS, load_materials),
    "rig": (RIG, _rig_loader),
}


@pytest.mark.parametrize("which", sorted(LOADERS))
def test_the_unmutated_files_load(which: str) -> None:
    text, load = LOADERS[which]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "file.toml"
        path.write_text(text)
        assert load(path)


@pytest.mark.parametrize("which", ["protocol", "materials"])
@SETTINGS
@given(data=st.data())
def test_any_edited_protocol_or_presets_file_loads_or_is_refused_in_one_line(which: str, data: st.DataObject) -> None:
    text, load = LOADERS[which]
    ends_in_result_or_one_line(load, to_toml(mutate_dict(tomllib.loads(text), data, 4)).encode(), ".toml")


@pytest.mark.parametrize("which", ["protocol", "materials"])
@SETTINGS
@given(data=st.data())
def test_any_damaged_protocol_or_presets_file_loads_or_is_refused_in_one_line(which: str, data: st.DataObject) -> None:
    text, load = LOADERS[which]
    ends_in_result_or_one_line(load, mutate_bytes(text.encode(), data), ".toml")


@SETTINGS
@given(data=st.data())
def test_any_edited_rig_file_loads_or_is_refused_in_one_line(data: st.DataObject) -> None:
    ends_in_result_or_one_line(_rig_loader, to_toml(mutate_dict(tomllib.loads(RIG), data, 4)).encode(), ".toml")


@SETTINGS
@given(data=st.data())
def test_any_damaged_rig_file_loads_or_is_refused_in_one_line(data: st.DataObject) -> None:
    ends_in_result_or_one_line(_rig_loader, mutate_bytes(RIG.encode(), data), ".toml")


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
