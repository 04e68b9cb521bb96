"""The simulated GelSight Mini: frames on the sim clock's frame times, latest-frame reads, faults."""

from __future__ import annotations

import numpy as np
import pytest

from gripkit.clock import SimClock
from gripkit.errors import SensorError, UsageError
from gripkit.sim.catalog import get_object
from gripkit.sim.sensor import SimTactileSensor
from gripkit.sim.tactile import RenderEffects, TactileRenderer
from gripkit.sim.world import World

PERIOD = 1 / 25


def rig(opening_fn=None, *, effects: RenderEffects = RenderEffects(), **kwargs):  # noqa: B008
    """A world holding the hard rubber block and agent 1's sensor on a fresh sim clock (not started)."""
    obj = get_object("hard_rubber_block")
    clock = SimClock(start_s=3.0)
    world = World(obj, clock)
    world.attach_opening(1, opening_fn or (lambda _t: obj.width_mm - 1.0))
    world.attach_opening(2, lambda _t: obj.width_mm - 1.0)
    renderer = TactileRenderer("SIMA-0001", effects=effects)
    sensor = SimTactileSensor("SIMA-0001", world, 1, clock, renderer=renderer, **kwargs)
    return sensor, world, clock


def test_start_discards_warmup_frames_and_frames_sit_on_frame_times() -> None:
    sensor, _, clock = rig(phase_s=0.01, warmup_frames=5)
    sensor.start()
    first = sensor.read_latest()
    assert first.serial == "SIMA-0001" and first.image.shape == (240, 320, 3)
    assert first.counter == round((3.0 - 0.01) / PERIOD) + 5
    assert first.timestamp_s == pytest.approx(sensor.frame_time_s(first.counter))
    assert clock.now() == pytest.approx(first.timestamp_s)  # start waited the warm-up out on the clock
    later = sensor.read_next(first.counter)
    assert later.counter == first.counter + 1
    assert clock.now() == pytest.approx(later.timestamp_s)  # read_next slept exactly to the next frame
    assert later.timestamp_s - first.timestamp_s == pytest.approx(PERIOD)


def test_read_latest_is_never_older_than_a_period() -> None:
    sensor, _, clock = rig()
    sensor.start()
    rng = np.random.default_rng(1)
    for step in rng.uniform(0, 3 * PERIOD, 60):
        clock.advance(float(step))
        frame = sensor.read_latest()
        assert 0 <= clock.now() - frame.timestamp_s <= PERIOD + 1e-9


def test_reads_count_duplicates_and_drops() -> None:
    sensor, _, clock = rig()
    sensor.start()
    first = sensor.read_latest()
    assert sensor.read_latest().counter == first.counter  # no time passed: the same frame again
    assert sensor.duplicate_frames == 1
    clock.advance(5 * PERIOD)
    skipped = sensor.read_latest()
    assert skipped.counter == first.counter + 5
    assert sensor.skipped_frames == 4  # overwritten unread, as a latest-frame reader means to
    assert sensor.dropped_frames == 0  # none was lost


def test_injected_drops_and_duplicates() -> None:
    sensor, _, clock = rig()
    sensor.start()
    sensor.inject_faults(drop_every=3)
    frame = sensor.read_latest()
    counters = [frame.counter]
    for _ in range(9):
        frame = sensor.read_next(frame.counter)
        counters.append(frame.counter)
    assert not any(c % 3 == 0 for c in counters)
    never_delivered = [k for k in range(counters[0] + 1, counters[-1]) if k % 3 == 0]
    assert len(never_delivered) >= 3
    assert sensor.dropped_frames == len(never_delivered)  # lost: the device delivered nothing in those slots
    assert sensor.skipped_frames == 0  # read_next read every frame that came
    for _ in range(6):  # read_latest waits past a dropped slot rather than return a stale frame
        clock.advance(PERIOD)
        latest = sensor.read_latest()
        assert clock.now() - latest.timestamp_s <= PERIOD + 1e-9
    sensor.inject_faults(duplicate_every=2)
    before = sensor.duplicate_frames
    seen = [latest.counter]
    for _ in range(6):
        clock.advance(PERIOD)
        seen.append(sensor.read_latest().counter)
    assert all(c % 2 for c in seen[1:])  # every even slot delivers the frame before it again
    assert sensor.duplicate_frames - before == len(seen) - len(set(seen)) >= 2
    sensor.inject_faults()
    with pytest.raises(UsageError, match="drop_every"):
        sensor.inject_faults(drop_every=1)


def test_stall_raises_naming_the_serial_after_the_timeout() -> None:
    sensor, _, clock = rig()
    sensor.start()
    last = sensor.read_latest()
    sensor.stall()
    started = clock.now()
    with pytest.raises(SensorError, match="SIMA-0001") as excinfo:
        sensor.read_next(last.counter, timeout_s=0.5)
    assert "\n" not in str(excinfo.value)
    assert clock.now() == pytest.approx(started + 0.5)  # waited the timeout, on the injected clock
    clock.advance(1.0)
    with pytest.raises(SensorError, match="SIMA-0001"):
        sensor.read_latest(timeout_s=0.2)
    sensor.resume()
    assert sensor.read_latest().counter > last.counter


def test_frames_render_the_world_at_their_time() -> None:
    obj = get_object("hard_rubber_block")
    sensor, world, clock = rig(lambda t: obj.width_mm + 1.0 - 1.0 * (t - 3.0), effects=RenderEffects.none())
    sensor.start()
    reference = sensor.renderer.reference_image().astype(np.float64)
    changes, forces = [], []
    frame = sensor.read_latest()
    for _ in range(12):  # the gripper closes at 1 mm/s onto the block
        clock.advance(0.2)
        frame = sensor.read_next(frame.counter)
        truth = sensor.last_ground_truth
        assert truth is not None and truth.counter == frame.counter and truth.timestamp_s == frame.timestamp_s
        assert np.array_equal(truth.rendered.image, frame.image)
        assert truth.contact == truth.world.agent(1)
        forces.append(truth.contact.normal_force_n)
        changes.append(np.abs(frame.image - reference).mean())
    assert forces[0] == 0 and forces[-1] > 10
    assert all(b >= a for a, b in zip(forces, forces[1:], strict=False))
    assert changes[-1] > changes[0] + 5
    assert world.state().agent(1).normal_force_n >= forces[-1]


def test_capture_reference_averages_frames() -> None:
    sensor, _, clock = rig(lambda _t: 50.0)  # fingers clear of the block
    sensor.start()
    with pytest.raises(SensorError, match="no reference"):
        _ = sensor.reference
    start = clock.now()
    reference = sensor.capture_reference(frames=8)
    assert clock.now() == pytest.approx(start + 7 * PERIOD, abs=PERIOD)
    clean = sensor.renderer.reference_image().astype(np.float64)
    assert reference.dtype == np.uint8 and reference.shape == (240, 320, 3)
    single = sensor.read_latest().image.astype(np.float64)
    assert np.abs(reference - clean).std() < np.abs(single - clean).std()  # averaging beats the noise down
    assert np.array_equal(sensor.reference, reference)
    with pytest.raises(UsageError, match="at least 1"):
        sensor.capture_reference(0)


def test_two_sensors_on_one_world_differ_in_phase_and_look() -> None:
    obj = get_object("pvc_pipe")
    clock = SimClock()
    world = World(obj, clock)
    for agent in (1, 2):
        world.attach_opening(agent, lambda _t: obj.width_mm - 1.0)
    one = SimTactileSensor("SIM1-0001", world, 1, clock)
    two = SimTactileSensor("SIM2-0002", world, 2, clock)
    one.start()
    two.start()
    a, b = one.read_latest(), two.read_latest()
    assert a.serial != b.serial
    assert (a.timestamp_s - b.timestamp_s) % PERIOD != pytest.approx(0.0, abs=1e-6)
    assert np.abs(a.image.astype(np.float64) - b.image).mean() > 5
    assert one.describe()["agent"] == 1 and two.describe()["frame_size"] == [320, 240]


def test_misuse_is_a_one_line_error() -> None:
    sensor, world, clock = rig()
    with pytest.raises(SensorError, match="not started"):
        sensor.read_latest()
    with pytest.raises(UsageError, match="agent"):
        SimTactileSensor("SIMA-0001", world, 3, clock)
    with pytest.raises(UsageError, match="fps"):
        SimTactileSensor("SIMA-0001", world, 1, clock, fps=0)
    sensor.start()
    sensor.read_latest()
    sensor.close()
    with pytest.raises(SensorError, match="not started"):
        sensor.read_next(0)


def test_a_frame_latency_shows_the_world_that_long_before_its_delivery() -> None:
    obj = get_object("hard_rubber_block")
    closing = lambda t: obj.width_mm + 1.0 - 2.0 * (t - 3.0)  # noqa: E731 - closes at 2 mm/s from t = 3 s
    on_time, _, on_time_clock = rig(closing)
    late, _, late_clock = rig(closing, latency_s=0.1)
    for sensor in (on_time, late):
        sensor.start()
    on_time_clock.advance(1.5)
    late_clock.advance(1.5)
    now_frame, late_frame = on_time.read_latest(), late.read_latest()
    assert late_frame.timestamp_s == now_frame.timestamp_s  # delivered on the same frame times
    now_truth, late_truth = on_time.last_ground_truth, late.last_ground_truth
    assert now_truth is not None and late_truth is not None
    assert now_truth.world.time_s == pytest.approx(now_frame.timestamp_s)
    assert late_truth.world.time_s == pytest.approx(late_frame.timestamp_s - 0.1, abs=0.0021)  # a world step
    assert 0 < late_truth.contact.normal_force_n < now_truth.contact.normal_force_n  # 0.2 mm less closed


@pytest.mark.parametrize("latency_s", [-0.01, 0.5, float("nan")])
def test_a_frame_latency_out_of_range_is_refused(latency_s: float) -> None:
    with pytest.raises(UsageError, match="latency must be 0 to 400 ms"):
        rig(latency_s=latency_s)


def test_the_world_answers_for_its_recent_past_after_moving_on() -> None:
    obj = get_object("hard_rubber_block")
    _, world, clock = rig(lambda t: obj.width_mm + 1.0 - 2.0 * (t - 3.0))
    clock.advance(1.5)
    latest = world.state()
    earlier = world.state(clock.now() - 0.2)
    assert earlier.time_s == pytest.approx(clock.now() - 0.2, abs=0.0021) and earlier.time_s <= clock.now() - 0.2
    assert earlier.agent(1).normal_force_n < latest.agent(1).normal_force_n
    assert world.state().time_s == latest.time_s  # asking about the past does not move the world back
