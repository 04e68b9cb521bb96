"""Protocol and material preset files: the built-ins, every validation path, and the jitter draw."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from gripkit.collect.plan import draw_trial_widths
from gripkit.dataset.protocol import (
    MaterialPreset,
    Protocol,
    get_material,
    load_materials,
    load_protocol,
    sub_trial_active_agent,
)
from gripkit.errors import ConfigError, UsageError

BUILTIN_TEXT = (resources.files("gripkit.protocols") / "slippage.toml").read_text()
MATERIALS_TEXT = (resources.files("gripkit.protocols") / "materials.toml").read_text()


def replace_line(text: str, key: str, new: str) -> str:
    """`text` with its first line that sets `key` (or is the table header `key`) replaced by `new`."""
    lines = text.splitlines()
    at = next(n for n, line in enumerate(lines) if line == key or line.split("=")[0].strip() == key)
    lines[at] = new
    return "\n".join(lines) + "\n"


def variant(tmp_path: Path, key: str, new: str, name: str = "x.toml") -> Path:
    """The built-in protocol with one line replaced, as a file of its own."""
    path = tmp_path / name
    path.write_text(replace_line(BUILTIN_TEXT, key, new))
    return path


def test_builtin_protocol_is_the_papers_routine() -> None:
    protocol = load_protocol()
    assert (protocol.name, protocol.sub_trials, protocol.pairs_per_sub_trial) == ("slippage", 4, 25)
    assert (protocol.jitter.initial_width_mm, protocol.jitter.slip_opening_mm) == (0.7, 0.35)
    assert protocol.motion.stationary_relax_mm > 0
    assert protocol.empty.floor_width_mm < protocol.empty.start_width_mm
    assert protocol.source.endswith("slippage.toml")


def test_sha256_hashes_content_not_comments_or_path(tmp_path: Path) -> None:
    builtin = load_protocol()
    commented = variant(tmp_path, "name", f'# a comment a lab added\nname = "{builtin.name}"')
    assert load_protocol(commented).sha256 == builtin.sha256
    changed = variant(tmp_path, "force_pct", f"force_pct = {builtin.motion.force_pct + 5}", name="y.toml")
    assert load_protocol(changed).sha256 != builtin.sha256
    assert len(builtin.sha256) == 64


def test_to_dict_round_trips_through_from_dict() -> None:
    protocol = load_protocol()
    again = Protocol.from_dict(protocol.to_dict(), "dataset.json")
    assert again == protocol and again.sha256 == protocol.sha256
    assert "source" not in protocol.to_dict()


def test_missing_protocol_file_names_it(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.toml: no such protocol file"):
        load_protocol(tmp_path / "nope.toml")


def test_toml_syntax_error_is_one_line_with_file_and_line(tmp_path: Path) -> None:
    path = variant(tmp_path, "sub_trials", "sub_trials = = 4")
    with pytest.raises(ConfigError) as caught:
        load_protocol(path)
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: invalid TOML")
    line = next(n for n, text in enumerate(BUILTIN_TEXT.splitlines(), start=1) if text.startswith("sub_trials ="))
    assert f"at line {line}," in message


@pytest.mark.parametrize(
    ("key", "new", "expected"),
    [
        ("step_speed_mm_s", 'step_speed_mm_s = "fast"',
         "motion.step_speed_mm_s must be a number > 0 and <= 250 mm/s, got 'fast'"),
        ("step_speed_mm_s", "step_speed_mm_s = 0",
         "motion.step_speed_mm_s must be a number > 0 and <= 250 mm/s, got 0"),
        ("step_speed_mm_s", "step_speed_mm_s = true",
         "motion.step_speed_mm_s must be a number > 0 and <= 250 mm/s, got True"),
        ("step_speed_mm_s", "step_speed_mm_s = nan",
         "motion.step_speed_mm_s must be a number > 0 and <= 250 mm/s, got nan"),
        ("step_speed_mm_s", "step_sped_mm_s = 5.0",
         "unknown key motion.step_sped_mm_s (did you mean motion.step_speed_mm_s?); allowed:"),
        ("sub_trials", "sub_trials = 3", "sub_trials must be an even whole number in 2..20, got 3"),
        ("sub_trials", "sub_trials = 4.0", "sub_trials must be an even whole number in 2..20, got 4.0"),
        ("pairs_per_sub_trial", "pairs_per_sub_trial = 1", "pairs_per_sub_trial must be a whole number in 2..100"),
        ("pairs_per_sub_trial", "pairs_per_sub_trial = 101", "pairs_per_sub_trial must be a whole number in 2..100"),
        ("first_active_agent", "first_active_agent = 3", "first_active_agent must be a whole number in 1..2, got 3"),
        ("alternate_first_active", "alternate_first_active = 1", "must be true or false, got 1"),
        ("name", 'name = ""', "name must be a text, got ''"),
        ("version", "version = 0", "version must be a whole number >= 1, got 0"),
        ("initial_width_mm", "initial_width_mm = -0.7", "jitter.initial_width_mm must be a number in 0..5"),
        ("force_pct", "force_pct = 0", "motion.force_pct must be a number > 0 and <= 100 %, got 0"),
        ("force_pct", "force_pct = 101", "motion.force_pct must be a number > 0 and <= 100 %, got 101"),
        ("settle_after_step_s", "settle_after_step_s = -1",
         "motion.settle_after_step_s must be a number in 0..60"),
        ("floor_width_mm", "floor_width_mm = 1000", "empty.floor_width_mm must be a number in 0..300 mm, got 1000"),
        ("floor_width_mm", "floor_width_mm = 200",
         "empty.floor_width_mm must be below empty.start_width_mm ("),
        ("stop_on_contact", 'stop_on_contact = "yes"', "empty.stop_on_contact must be true or false"),
        ("reference_frames", "", "missing key reference_frames (a whole number in 1..1000)"),
        ("reference_frames", "reference_frame = 10",
         "unknown key reference_frame (did you mean reference_frames?); allowed: name, version"),
        ("move_timeout_s", "", "missing key motion.move_timeout_s (a number > 0 and <= 600 s)"),
        ("[jitter]", "jitter = 3\n[jitter_]", "unknown key jitter_"),
    ],
)
def test_each_bad_value_names_file_key_and_allowed_values(tmp_path: Path, key: str, new: str, expected: str) -> None:
    path = variant(tmp_path, key, new)
    with pytest.raises(ConfigError) as caught:
        load_protocol(path)
    assert str(caught.value).startswith(f"{path}: ")
    assert expected in str(caught.value)


def test_a_section_that_is_not_a_table_or_is_missing(tmp_path: Path) -> None:
    text = BUILTIN_TEXT.split("[jitter]")[0] + "jitter = 3\n[motion]" + BUILTIN_TEXT.split("[motion]")[1]
    path = tmp_path / "x.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"x\.toml: jitter must be a table \[jitter\], got 3"):
        load_protocol(path)
    path.write_text(BUILTIN_TEXT.split("[empty]")[0])
    with pytest.raises(ConfigError, match=r"x\.toml: missing table \[empty\]"):
        load_protocol(path)


def test_from_dict_refuses_a_non_table() -> None:
    with pytest.raises(ConfigError, match="dataset.json: a protocol must be a table of keys, got list"):
        Protocol.from_dict([1, 2], "dataset.json")


def test_builtin_materials_cover_the_papers_blocks() -> None:
    materials = load_materials()
    # the paper's four blocks and empty, and a dowel, a soft rod and a bag so each contact shape has training data
    assert set(materials) == {"wood", "gel", "foam", "hard_rubber", "empty", "dowel", "soft_rod", "bag"}
    jitter = load_protocol().jitter
    for name in ("wood", "gel", "foam", "hard_rubber"):
        preset = materials[name]
        assert preset.sim_object == f"{name}_block"
        assert preset.provisional and preset.description
        # every jittered draw still has the active gripper open from the initial width to the slippage opening
        assert preset.slip_opening_mm - preset.initial_width_mm > jitter.initial_width_mm + jitter.slip_opening_mm
    assert materials["empty"].sim_object == "empty"


def test_a_lab_presets_file_replaces_the_builtin(tmp_path: Path) -> None:
    path = tmp_path / "lab.toml"
    path.write_text('[felt]\ndescription = "our felt pad"\ninitial_width_mm = 8.0\nslip_opening_mm = 9.5\n')
    materials = load_materials(path)
    assert list(materials) == ["felt"]
    assert materials["felt"] == MaterialPreset("felt", "our felt pad", 8.0, 9.5, None, False)
    assert materials["felt"].source == str(path)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('[wood]\ndescription = "w"\ninitial_width_mm = 18\nslip_opening_mm = 19\nsim_objet = "x"\n',
         "unknown key wood.sim_objet (did you mean wood.sim_object?); allowed: description, initial_width_mm, "
         "slip_opening_mm"),
        ("[wood]\ninitial_width_mm = 18\nslip_opening_mm = 19\n", "missing key wood.description (a text)"),
        ('[wood]\ndescription = "w"\ninitial_width_mm = "18"\nslip_opening_mm = 19\n',
         "wood.initial_width_mm must be a number > 0 and <= 300 mm, got '18'"),
        ('[wood]\ndescription = "w"\ninitial_width_mm = 19\nslip_opening_mm = 18\n',
         "wood.slip_opening_mm must be larger than wood.initial_width_mm (19), got 18"),
        ('[Wood]\ndescription = "w"\ninitial_width_mm = 18\nslip_opening_mm = 19\n',
         "material name 'Wood' must be lower-case letters, digits and _"),
        ("wood = 3\n", "wood must be a table [wood], got 3"),
        ("", "no materials defined"),
    ],
)
def test_bad_material_files_name_file_and_key(tmp_path: Path, text: str, expected: str) -> None:
    path = tmp_path / "lab.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as caught:
        load_materials(path)
    assert str(caught.value).startswith(f"{path}: ")
    assert expected in str(caught.value)


def test_missing_materials_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such materials file"):
        load_materials(tmp_path / "none.toml")


def test_empty_may_have_a_slip_label_below_its_start_width(tmp_path: Path) -> None:
    path = tmp_path / "lab.toml"
    path.write_text('[empty]\ndescription = "nothing"\ninitial_width_mm = 40\nslip_opening_mm = 30\n')
    assert load_materials(path)["empty"].slip_opening_mm == 30.0


def test_unknown_material_lists_valid_names() -> None:
    materials = load_materials()
    assert get_material("foam", materials).name == "foam"
    with pytest.raises(UsageError) as caught:
        get_material("fom", materials)
    valid = "(valid: bag, dowel, empty, foam, gel, hard_rubber, soft_rod, wood)"
    assert str(caught.value) == f"unknown material 'fom' {valid}; did you mean foam?"
    with pytest.raises(UsageError) as caught:
        get_material("steel", materials)
    assert str(caught.value) == f"unknown material 'steel' {valid}"


def test_jitter_is_uniform_within_its_half_ranges_and_seeded() -> None:
    protocol, wood = load_protocol(), load_materials()["wood"]
    draws = np.array([draw_trial_widths(wood, protocol, np.random.default_rng(seed)) for seed in range(400)])
    initial, slip = draws[:, 0] - wood.initial_width_mm, draws[:, 1] - wood.slip_opening_mm
    assert np.all(np.abs(initial) <= 0.7) and np.all((-0.35 <= slip) & (slip <= 0))
    # The initial width uniform over both sides; the slippage opening only inward (never past the measured one).
    assert initial.min() < -0.6 and initial.max() > 0.6 and slip.min() < -0.3 and slip.max() > -0.05
    assert abs(initial.mean()) < 0.1 and abs(slip.mean() + 0.175) < 0.05
    same = [draw_trial_widths(wood, protocol, np.random.default_rng(7)) for _ in range(2)]
    assert same[0] == same[1]


def test_zero_jitter_draws_the_nominal_widths(tmp_path: Path) -> None:
    path = tmp_path / "still.toml"  # the jitter table holds the first initial_width_mm and slip_opening_mm keys
    path.write_text(replace_line(replace_line(BUILTIN_TEXT, "initial_width_mm", "initial_width_mm = 0"),
                                 "slip_opening_mm", "slip_opening_mm = 0"))
    protocol = load_protocol(path)
    assert (protocol.jitter.initial_width_mm, protocol.jitter.slip_opening_mm) == (0.0, 0.0)
    gel = load_materials()["gel"]
    assert draw_trial_widths(gel, protocol, np.random.default_rng(1)) == (gel.initial_width_mm, gel.slip_opening_mm)


def test_draw_refuses_a_gap_smaller_than_the_jitter() -> None:
    tight = MaterialPreset("gel", "measured by a lab", initial_width_mm=8.70, slip_opening_mm=9.07)
    with pytest.raises(ConfigError, match=r"material gel: slip_opening_mm 9\.07 must exceed initial_width_mm 8\.7 by"):
        draw_trial_widths(tight, load_protocol(), np.random.default_rng(0))
    empty = MaterialPreset("empty", "nothing", initial_width_mm=40.0, slip_opening_mm=30.0)
    assert draw_trial_widths(empty, load_protocol(), np.random.default_rng(0))[0] == pytest.approx(40.0, abs=0.7)


def test_roles_swap_every_sub_trial_and_the_first_active_between_trials(tmp_path: Path) -> None:
    assert [sub_trial_active_agent(1, k) for k in (1, 2, 3, 4)] == [1, 2, 1, 2]
    assert [sub_trial_active_agent(2, k) for k in (1, 2, 3, 4)] == [2, 1, 2, 1]
    protocol = load_protocol()
    assert protocol.next_first_active_agent(None) == 1
    assert protocol.next_first_active_agent(1) == 2 and protocol.next_first_active_agent(2) == 1
    fixed = load_protocol(variant(tmp_path, "alternate_first_active", "alternate_first_active = false"))
    assert fixed.next_first_active_agent(1) == 1 and fixed.next_first_active_agent(2) == 1
