"""The simulated world and its object catalog: contact force, load sharing, slip, drop, damage."""

from __future__ import annotations

import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gripkit.clock import SimClock
from gripkit.drivers.robotiq.codec import Command, encode_command
from gripkit.errors import ConfigError, UsageError
from gripkit.sim.catalog import DEFAULT_CATALOG, ObjectSpec, default_gel, get_object, load_catalog
from gripkit.sim.grip import ContactModel, lever_shares_n, slip_opening_mm
from gripkit.sim.gripper_model import GripperModel
from gripkit.sim.world import World

BLOCKS = ("wood_block", "gel_block", "foam_block", "hard_rubber_block")
TEST_OBJECTS = ("banana", "pepperoni_stick", "pringles_can", "pvc_pipe", "coffee_bean_bag")


def held_world(obj: ObjectSpec, opening_1: float, opening_2: float) -> tuple[World, SimClock]:
    """A world whose grippers sit at fixed openings (callers may re-attach)."""
    clock = SimClock()
    world = World(obj, clock, lift_after_s=0.0)  # lifted the moment the grip carries it: the slip tests' timing
    world.attach_opening(1, lambda _t: opening_1)
    world.attach_opening(2, lambda _t: opening_2)
    return world, clock


def stepped(first: float, then: float, at_s: float):
    """An opening that holds `first` until `at_s`, then `then`."""
    return lambda t: first if t < at_s else then


# -- catalog -------------------------------------------------------------------------------------------------


def test_catalog_has_the_paper_objects_and_blocks() -> None:
    catalog = load_catalog()
    for name in (*BLOCKS, *TEST_OBJECTS, "empty"):
        assert name in catalog.objects
    for name in (*BLOCKS, *TEST_OBJECTS):
        obj = catalog.objects[name]
        assert obj.mass_kg > 0 and obj.width_mm > 0 and 0 < obj.friction < 2
        assert abs(obj.com_offset_mm) < obj.length_mm / 2
    assert all(catalog.objects[n].curvature_radius_mm for n in ("pvc_pipe", "pringles_can", "pepperoni_stick"))
    assert catalog.objects["empty"].is_empty
    gel = catalog.gel
    assert 1.0 <= gel.max_indentation_mm <= 2.0 < gel.thickness_mm <= 6.0


def test_unknown_object_lists_valid_names() -> None:
    with pytest.raises(UsageError) as excinfo:
        get_object("anvil")
    message = str(excinfo.value)
    assert "anvil" in message and "\n" not in message
    for name in ("wood_block", "foam_block", "pvc_pipe", "coffee_bean_bag", "empty"):
        assert name in message


def write_catalog(tmp_path: Path, replace_text: tuple[str, str] | None = None, extra: str = "") -> Path:
    text = DEFAULT_CATALOG.read_text(encoding="utf-8")
    if replace_text is not None:
        assert replace_text[0] in text
        text = text.replace(replace_text[0], replace_text[1], 1)
    path = tmp_path / "lab_objects.toml"
    path.write_text(text + extra, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (('mass_kg = 0.28', 'mass_kg = -0.28'), ("objects.wood_block.mass_kg must be a number > 0, got -0.28",)),
        (('shape = "block"', 'shape = "sphere"'), ("wood_block", "shape", "sphere")),
        (('friction = 0.5\n', 'friction = "high"\n'), ("wood_block", "friction", "number")),
        (('com_offset_mm = 10.0', 'com_offset_mm = 500.0'), ("banana", "com_offset_mm")),
        (('curvature_radius_mm = 11.0\n', ''), ("pepperoni_stick", "curvature_radius_mm")),
        (('damage_force_n = 2000.0\n', 'damage_force_n = 2000.0\ncolour = "red"\n'), ("wood_block", "colour")),
        (('stiffness_n_per_mm = 22.0', 'stiffness_n_per_mm = 0'),
         ("gel.stiffness_n_per_mm must be a number > 0 N/mm, got 0",)),
    ],
)
def test_catalog_errors_name_file_entry_and_key(tmp_path: Path, change: tuple[str, str], words: tuple) -> None:
    path = write_catalog(tmp_path, change)
    with pytest.raises(ConfigError) as excinfo:
        load_catalog(path)
    message = str(excinfo.value)
    assert "lab_objects.toml" in message and "\n" not in message
    for word in words:
        assert word in message


def test_catalog_file_problems_are_one_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_catalog(tmp_path / "missing.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[objects.wood\nmass = ", encoding="utf-8")
    with pytest.raises(ConfigError, match="broken.toml is not valid TOML"):
        load_catalog(broken)


def test_a_lab_catalog_can_add_objects(tmp_path: Path) -> None:
    extra = (
        '\n[objects.steel_bar]\ndescription = "Steel bar"\nshape = "block"\nlength_mm = 300.0\nwidth_mm = 20.0\n'
        "height_mm = 20.0\nmass_kg = 0.94\nstiffness_n_per_mm = 50000.0\nfriction = 0.3\ndamage_force_n = 1e5\n"
        "com_offset_mm = 0.0\n"
    )
    catalog = load_catalog(write_catalog(tmp_path, extra=extra))
    assert catalog.get("steel_bar").mass_kg == pytest.approx(0.94)


# -- contact force ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", (*BLOCKS, *TEST_OBJECTS))
def test_force_grows_with_closure(name: str) -> None:
    obj = get_object(name)
    model = ContactModel(obj, default_gel())
    closures = [0.0, 0.1, 0.3, 0.6, 1.0, 1.5, 2.0, 3.0]
    forces = [model.force_n(c) for c in closures]
    assert forces[0] == 0.0
    assert all(b > a for a, b in zip(forces, forces[1:], strict=False))
    for force in forces[1:]:
        assert model.closure_mm(force) == pytest.approx(closures[forces.index(force)])
    assert model.compression_mm(forces[4]) == pytest.approx(forces[4] / obj.stiffness_n_per_mm)
    depths = [model.imprint(force, 0.0).gel_depth_mm for force in forces]
    assert depths[0] == 0.0 and all(b > a for a, b in zip(depths, depths[1:], strict=False))
    world, clock = held_world(obj, obj.width_mm - 0.5, obj.width_mm - 0.5)
    world.attach_opening(1, lambda t: obj.width_mm - 0.5 - t)  # closing at 1 mm/s
    seen = [world.state(t).agent(1).normal_force_n for t in (0.5, 1.0, 1.5)]
    assert seen[0] < seen[1] < seen[2]


def test_no_force_without_touching() -> None:
    obj = get_object("wood_block")
    world, _ = held_world(obj, 45.0, 45.0)
    state = world.state(0.5)
    assert not state.held and not state.dropped
    assert all(not a.in_contact and a.normal_force_n == 0 for a in state.agents)
    assert world.jaw(1).force_n(40.0) == 0.0 and world.jaw(2).force_n(39.0) > 0.0


def test_soft_objects_take_the_squeeze_and_leave_fainter_imprints() -> None:
    """The grip mechanics: a soft block takes nearly all of the closure itself. The imprint (elastic contact): at
    the same force a soft object spreads it wider and marks the gel less steeply than a rigid one."""
    closure = 2.0
    for name in ("foam_block", "gel_block"):
        obj = get_object(name)
        world, _ = held_world(obj, obj.width_mm - closure, obj.width_mm - closure)
        contact = world.state(0.5).agent(1)
        assert contact.in_contact
        assert contact.gel_indentation_mm < 0.1 * closure
        assert contact.object_compression_mm > 0.9 * closure

    def pressed(name: str, force_n: float):
        obj = get_object(name)
        closure_mm = ContactModel(obj, default_gel()).closure_mm(force_n)
        world, _ = held_world(obj, obj.width_mm - closure_mm, obj.width_mm - closure_mm)
        contact = world.state(0.05).agent(1)
        assert contact.normal_force_n == pytest.approx(force_n)
        return contact

    def steepest(contact) -> float:
        return 2 * contact.gel_indentation_mm * (1 - contact.imprint_edge_fraction) / contact.imprint_half_width_mm

    pipe, banana = pressed("pvc_pipe", 1.0), pressed("banana", 1.0)  # R 16.7 and 18 mm, rigid and softer than the gel
    assert banana.imprint_half_width_mm > 1.5 * pipe.imprint_half_width_mm
    assert steepest(banana) < 0.7 * steepest(pipe)
    assert pressed("banana", 4.0).imprint_half_width_mm > 1.8 * banana.imprint_half_width_mm  # grows with force
    wood, foam = pressed("wood_block", 1.0), pressed("foam_block", 1.0)
    assert wood.contact_width_mm < 0.8 * foam.contact_width_mm  # the tilted rigid face touches along a band
    assert wood.gel_indentation_mm > 2.5 * foam.gel_indentation_mm  # which it presses deeper
    assert wood.peak_pressure_mpa > 2 * foam.peak_pressure_mpa


@pytest.mark.parametrize("empty", [None, "empty"])
def test_empty_world_has_no_contact(empty: str | None) -> None:
    clock = SimClock()
    world = World(get_object(empty) if empty else None, clock)
    world.attach_opening(1, lambda t: max(0.0, 30.0 - 20 * t))
    world.attach_opening(2, lambda t: 0.0)
    for t in (0.2, 0.8, 2.0):
        state = world.state(t)
        assert state.object_name == "empty" and not state.held and not state.dropped and not state.damaged
        assert all(not a.in_contact and a.normal_force_n == 0 and a.gel_indentation_mm == 0 for a in state.agents)
    assert world.jaw(1).force_n(0.0) == 0.0


# -- load sharing, slip and drop ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", BLOCKS)
@pytest.mark.parametrize("agent", [1, 2])
def test_slip_appears_past_the_slip_opening(name: str, agent: int) -> None:
    obj = get_object(name)
    grip = obj.width_mm - 2.0
    slip_at = slip_opening_mm(obj, agent, other_opening_mm=grip)
    assert grip < slip_at < obj.width_mm
    other = 3 - agent
    for offset, slips in ((-0.03, False), (+0.03, True)):
        world, clock = held_world(obj, grip, grip)
        world.attach_opening(agent, stepped(grip, slip_at + offset, 0.2))
        world.attach_opening(other, lambda _t: grip)
        assert world.state(0.19).held
        state = world.state(0.6)
        contact = state.agent(agent)
        assert contact.in_contact
        assert contact.slipping is slips
        assert (contact.slip_mm > 0.0) is slips
        assert state.agent(other).slip_mm == 0.0 and state.held


@pytest.mark.parametrize("name", BLOCKS)
def test_heavier_objects_slip_earlier(name: str) -> None:
    obj = get_object(name)
    heavy = replace(obj, mass_kg=obj.mass_kg * 1.5)
    grip = obj.width_mm - 4.0  # firm enough for the heavy soft blocks too
    light_at, heavy_at = slip_opening_mm(obj, 1, grip), slip_opening_mm(heavy, 1, grip)
    assert heavy_at < light_at  # an opening gripper reaches the heavy block's slip opening first
    between = (light_at + heavy_at) / 2
    results = {}
    for label, spec in (("light", obj), ("heavy", heavy)):
        world, _ = held_world(spec, grip, grip)
        world.attach_opening(1, stepped(grip, between, 0.2))
        results[label] = world.state(0.6).agent(1).slipping
    assert results == {"light": False, "heavy": True}


def test_uneven_load_slips_the_loaded_gripper_first() -> None:
    banana = get_object("banana")
    share_1, share_2 = lever_shares_n(banana)
    assert share_1 + share_2 == pytest.approx(banana.weight_n)
    assert share_2 > share_1  # its centre of mass sits towards agent 2
    assert slip_opening_mm(banana, 2) < slip_opening_mm(banana, 1)
    even = replace(banana, com_offset_mm=0.0)
    assert lever_shares_n(even) == pytest.approx((even.weight_n / 2, even.weight_n / 2))


def test_a_weak_other_gripper_makes_the_active_one_carry_more() -> None:
    obj = get_object("hard_rubber_block")
    firm = slip_opening_mm(obj, 1, other_opening_mm=obj.width_mm - 2.0)
    assert slip_opening_mm(obj, 1) == pytest.approx(firm)
    weak_other = slip_opening_mm(obj, 2, obj.width_mm - 2.0) + 0.02  # the other cannot carry its share
    assert slip_opening_mm(obj, 1, other_opening_mm=weak_other) < firm


def test_an_opening_gripper_shifts_load_to_the_other() -> None:
    obj = get_object("hard_rubber_block")
    grip = obj.width_mm - 2.0
    slip_at = slip_opening_mm(obj, 1, grip)
    world, clock = held_world(obj, grip, grip)
    schedule = {0.0: grip, 0.5: slip_at + 0.04, 1.0: obj.width_mm + 5.0}
    world.attach_opening(1, lambda t: schedule[max(k for k in schedule if k <= t)])
    world.attach_opening(2, lambda _t: grip)
    even = world.state(0.4)
    half = obj.weight_n / 2
    assert even.agent(1).tangential_load_n == pytest.approx(half)
    assert even.agent(2).tangential_load_n == pytest.approx(half)
    partial = world.state(0.6)
    carried_1, carried_2 = partial.agent(1).tangential_load_n, partial.agent(2).tangential_load_n
    assert 0 < carried_1 < half < carried_2
    assert carried_1 + carried_2 == pytest.approx(obj.weight_n)
    assert partial.agent(1).slipping and not partial.agent(2).slipping and partial.held
    released = world.state(1.2)
    assert not released.agent(1).in_contact
    assert released.agent(2).tangential_load_n == pytest.approx(obj.weight_n)
    assert released.held and not released.dropped


def test_too_little_grip_drops_the_object() -> None:
    obj = get_object("wood_block")
    grip = obj.width_mm - 2.0
    loose = slip_opening_mm(obj, 1) + 0.03
    world, _ = held_world(obj, grip, grip)
    for agent in (1, 2):
        world.attach_opening(agent, stepped(grip, loose, 0.2))
    assert world.state(0.19).held
    sliding = world.state(0.25)
    assert all(a.slipping for a in sliding.agents) and not sliding.dropped
    dropped = world.state(3.0)
    assert dropped.dropped and not dropped.held
    assert all(not a.in_contact for a in dropped.agents)
    assert world.jaw(1).force_n(grip) == 0.0  # nothing left between the fingers
    world.reset()
    assert world.jaw(1).force_n(grip) > 0.0 and not world.state(3.1).dropped


def test_both_grippers_open_at_once_drop_it_at_once() -> None:
    obj = get_object("pvc_pipe")
    world, _ = held_world(obj, obj.width_mm - 1.0, obj.width_mm - 1.0)
    for agent in (1, 2):
        world.attach_opening(agent, stepped(obj.width_mm - 1.0, obj.width_mm + 10.0, 0.3))
    assert world.state(0.29).held
    assert world.state(0.31).dropped


def test_an_unlifted_object_rests_without_slipping() -> None:
    obj = get_object("wood_block")
    world, _ = held_world(obj, obj.width_mm - 0.01, obj.width_mm + 1.0)  # a touch on one side only
    state = world.state(2.0)
    assert state.agent(1).in_contact and not state.agent(1).slipping and state.agent(1).slip_mm == 0
    assert not state.held and not state.dropped


# -- damage ----------------------------------------------------------------------------------------------------


def test_damage_above_the_limit_is_latched() -> None:
    banana = get_object("banana")
    model = ContactModel(banana, default_gel())
    gentle, crushing = model.closure_mm(0.8 * banana.damage_force_n), model.closure_mm(1.2 * banana.damage_force_n)
    world, _ = held_world(banana, banana.width_mm - gentle, banana.width_mm - gentle)
    assert not world.state(0.5).damaged
    world.attach_opening(1, stepped(banana.width_mm - gentle, banana.width_mm - crushing, 0.6))
    state = world.state(0.7)
    assert state.damaged and state.agent(1).damaged and not state.agent(2).damaged
    world.attach_opening(1, lambda _t: banana.width_mm - gentle)
    assert world.state(1.5).damaged  # a bruise stays


# -- time, threads and the gripper model -----------------------------------------------------------------------


def test_state_is_monotonic_and_thread_safe() -> None:
    obj = get_object("hard_rubber_block")
    world, clock = held_world(obj, 38.0, 38.0)
    world.attach_opening(1, lambda t: 38.0 + 0.5 * t)
    late = world.state(1.0)
    assert world.state(0.5).time_s == pytest.approx(0.5)  # the recorded past, for a sensor's late frame...
    assert world.state().time_s == late.time_s == 1.0  # ...which does not run the world backwards
    clock.advance(2.0)
    assert world.state().time_s == 2.0  # default: the clock's now
    errors: list[BaseException] = []

    def advance(offset: float) -> None:
        try:
            previous = 0.0
            for k in range(200):
                now = world.state(2.0 + offset + k * 0.004).time_s
                assert now >= previous
                previous = now
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=advance, args=(i * 0.001,)) for i in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors


def test_gripper_model_closes_on_the_world_until_its_force_limit() -> None:
    """The emulated gripper and the world call each other (JawLoad and the opening function) without deadlock."""
    obj = get_object("hard_rubber_block")
    clock = SimClock()
    world = World(obj, clock)
    models = [GripperModel("2F-85", clock, load=world.jaw(agent), activation_s=0.2) for agent in (1, 2)]
    for agent, model in zip((1, 2), models, strict=True):
        world.attach_opening(agent, model.opening_mm)
        model.write_command(encode_command(Command(rACT=1)))
    clock.advance(0.5)
    for model in models:
        model.write_command(encode_command(Command(rACT=1, rGTO=1, rPR=255, rSP=128, rFR=0)))
    stop = threading.Event()

    def poll_status() -> None:
        while not stop.is_set():
            models[0].status()

    poller = threading.Thread(target=poll_status)
    poller.start()
    try:
        for _ in range(100):
            clock.advance(0.02)
            state = world.state()
    finally:
        stop.set()
        poller.join()
    limit_n = models[0].profile.min_force_n  # rFR 0 is the lowest force
    for agent in (1, 2):
        contact = state.agent(agent)
        assert contact.in_contact
        assert contact.normal_force_n == pytest.approx(limit_n, rel=0.05)
    assert state.held and not state.dropped


def test_bad_agent_and_span_are_usage_errors() -> None:
    obj = get_object("wood_block")
    world, _ = held_world(obj, 38.0, 38.0)
    with pytest.raises(UsageError, match="agent must be 1 or 2"):
        world.attach_opening(3, lambda _t: 0.0)
    with pytest.raises(UsageError, match="agent must be 1 or 2"):
        world.jaw(0)
    with pytest.raises(UsageError, match="grasp span"):
        World(obj, SimClock(), grasp_span_mm=400.0)
    with pytest.raises(UsageError, match="outside the grasp span"):
        World(get_object("banana"), SimClock(), grasp_span_mm=15.0)
    with pytest.raises(UsageError, match="no slip opening"):
        slip_opening_mm(get_object("empty"))
    with pytest.raises(UsageError, match="opening"):
        slip_opening_mm(obj, 1, other_opening_mm=float("nan"))


def test_state_to_json_names_both_agents() -> None:
    obj = get_object("pvc_pipe")
    world, _ = held_world(obj, 32.0, 32.0)
    data = world.state(0.3).to_json()
    assert data["object_name"] == "pvc_pipe" and data["held"] is True
    assert [a["agent"] for a in data["agents"]] == [1, 2]
    assert data["agents"][0]["normal_force_n"] > 0


# -- partial and gross slip (Cattaneo-Mindlin, static and kinetic friction) ----------------------------------


@pytest.mark.parametrize("name", ("gel_block", "wood_block", "banana", "coffee_bean_bag"))
def test_partial_slip_shrinks_the_stick_zone_before_the_whole_contact_slides(name: str) -> None:
    """Opening the active gripper from a firm grasp toward its slip opening: the grip sticks in part (PARTIAL),
    its stick zone shrinking with the load ratio, and nothing slides until the load passes the static capacity
    (GROSS, then slip grows)."""
    from gripkit.sim.world import SlipState

    obj = get_object(name)
    grip = obj.width_mm - ContactModel(obj, default_gel()).closure_mm(min(obj.damage_force_n / 2, 20.0))
    slip_at = slip_opening_mm(obj, 1, other_opening_mm=grip)
    clock = SimClock()
    world = World(obj, clock)
    ramp_s, start = 2.0, grip + 0.3 * (slip_at - grip)
    world.attach_opening(1, lambda t: start + (slip_at + 0.02 - start) * min(t / ramp_s, 1.0))
    world.attach_opening(2, lambda _t: grip)
    states = [world.state(t).agent(1) for t in np.linspace(0.01, ramp_s * 0.999, 200)]
    partial = [s for s in states if s.slip_state is SlipState.PARTIAL]
    assert len(partial) > 100 and all(s.slip_mm == 0.0 and not s.slipping for s in partial)
    sticks = [s.stick_fraction for s in partial]
    assert all(b <= a + 1e-12 for a, b in zip(sticks, sticks[1:], strict=False)), "the stick zone only shrinks"
    assert sticks[0] > 0.5 > sticks[-1] and partial[-1].load_ratio > 0.9
    later = world.state(ramp_s + 0.3).agent(1)
    assert later.slip_state is SlipState.GROSS and later.slipping and later.slip_mm > 0 and later.stick_fraction == 0


def test_a_sliding_grip_needs_more_than_the_static_force_to_stop_sliding() -> None:
    """Static friction starts the slide, kinetic friction (lower) governs it: closing back to a force that held
    before the slide does not stop it while the kinetic capacity falls short of the load."""
    from gripkit.sim.world import SlipState

    obj = get_object("gel_block")
    model = ContactModel(obj, default_gel())
    gel = default_gel()
    grip = obj.width_mm - model.closure_mm(10.0)
    share = lever_shares_n(obj)[0]
    static_holds = obj.width_mm - model.closure_mm(share / (2 * obj.friction) * 1.05)  # holds when sticking
    kinetic_holds = obj.width_mm - model.closure_mm(share / (2 * obj.kinetic_mu(gel)) * 1.05)
    assert kinetic_holds < static_holds
    world, clock = held_world(obj, grip, grip)
    world.attach_opening(1, lambda t: grip if t < 0.2 else (obj.width_mm - 0.05 if t < 0.3 else
                                                           (static_holds if t < 0.6 else kinetic_holds)))
    assert world.state(0.19).agent(1).slip_state is SlipState.PARTIAL
    assert world.state(0.29).agent(1).slipping
    assert world.state(0.59).agent(1).slip_state is SlipState.GROSS, "kinetic friction cannot stop it here"
    stopped = world.state(0.9).agent(1)
    assert stopped.slip_state is SlipState.PARTIAL and world.state(1.2).agent(1).slip_mm == stopped.slip_mm


def test_the_kinetic_coefficient_comes_from_the_entry_or_the_gel(tmp_path: Path) -> None:
    gel = default_gel()
    wood = get_object("wood_block")
    assert wood.kinetic_mu(gel) == pytest.approx(wood.friction * gel.kinetic_friction_ratio)
    assert replace(wood, kinetic_friction=0.3).kinetic_mu(gel) == 0.3
    with pytest.raises(ConfigError, match=r"objects\.wood_block\.kinetic_friction \(0.9\) must not exceed 'friction'"):
        load_catalog(write_catalog(tmp_path, ("friction = 0.5\n", "friction = 0.5\nkinetic_friction = 0.9\n")))


def test_textures_need_their_keys(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"wood_block: texture 'cells' needs key 'texture_contact_radius_mm'"):
        load_catalog(write_catalog(tmp_path, ('texture = "grain"', 'texture = "cells"')))
    with pytest.raises(ConfigError, match=r"\.texture must be one of smooth, grain, print, peel, cells, got"):
        load_catalog(write_catalog(tmp_path, ('texture = "grain"', 'texture = "velvet"')))
    with pytest.raises(ConfigError, match=r"objects\.pvc_pipe\.texture_pitch_mm does not apply to texture 'smooth'"):
        load_catalog(write_catalog(tmp_path, ("surface_modulus_mpa = 3000.0\n",
                                              "surface_modulus_mpa = 3000.0\ntexture_pitch_mm = 1.0\n")))


def test_the_rig_lifts_once_the_grasp_has_carried_the_weight_a_while() -> None:
    """The object stays on its support (no tangential load, nothing slides) until both grips together have been
    able to carry its weight for `LIFT_AFTER_S`; a grip that loosens before then restarts the wait."""
    from gripkit.sim.world import LIFT_AFTER_S, SlipState

    obj = get_object("coffee_bean_bag")
    firm = obj.width_mm - ContactModel(obj, default_gel()).closure_mm(1.6)  # together they carry it, alone not
    clock = SimClock()
    world = World(obj, clock)
    world.attach_opening(1, lambda t: firm if t < 0.2 or t >= 0.4 else obj.width_mm + 1)
    world.attach_opening(2, lambda _t: firm)
    assert not world.state(0.19).held and world.state(0.19).agent(1).slip_state is SlipState.STICK
    world.state(0.3)  # agent 1 let go: the wait starts again when it grips
    assert not world.state(0.4 + LIFT_AFTER_S - 0.01).held
    lifted = world.state(0.4 + LIFT_AFTER_S + 0.01)
    assert lifted.held and lifted.agent(1).slip_state is SlipState.PARTIAL and lifted.agent(1).tangential_load_n > 0
