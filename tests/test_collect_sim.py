"""`gripkit collect` end to end on the simulated rig: layout, labels, alternation, jitter, and every fault path.

The rig here is the real one from the collection's point of view: the production Robotiq driver speaks Modbus
RTU over TCP to emulated grippers, the sensors render the shared world, the writer writes real PNGs.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import pytest

from gripkit.collect.session import CollectionRequest, run_collection
from gripkit.commands._flags import with_flags
from gripkit.control.contact_area import contact_area_px
from gripkit.dataset import open_dataset
from gripkit.dataset.protocol import load_materials, load_protocol
from gripkit.dataset.validate import validate_dataset
from gripkit.drivers.base import SafeState
from gripkit.errors import GripperFault, Interrupted, SensorError
from gripkit.guard import ActivityStopped
from gripkit.sim.catalog import get_object
from gripkit.sim.grip import slip_opening_mm
from gripkit.sim.rig import build_sim_rig

SUB_FOLDER = re.compile(r"^sub_(\d)_slip_(\d+\.\d\d)mm$")
FRAME_FILE = re.compile(r"^([12])_w(\d+\.\d\d)mm_f(\d\d)\.png$")


def gripkit(*args: str, cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gripkit.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=timeout
    )


def assert_one_line_error(result: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("gripkit: error:")]
    assert len(lines) == 1, result.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def collect_in_process(out: Path, material: str = "wood", trials: int = 1, **rig_options) -> None:
    preset = load_materials()[material]
    rig = build_sim_rig(preset.sim_object, seed=1, **rig_options)
    try:
        run_collection(rig, CollectionRequest(material=material, out=out, trials=trials, seed=7),
                       place_object=rig.place_object)
    finally:
        rig.close()


def write_rig_file(folder: Path, port_1: str, port_2: str) -> Path:
    """A rig file naming two serial ports (and two sensors): enough to be parsed, never to be opened here."""
    rig = folder / "rig.toml"
    rig.write_text(
        f'[agent1.gripper]\nport = "{port_1}"\n[agent1.sensor]\nserial = "AAAA-AAAA"\n'
        f'[agent2.gripper]\nport = "{port_2}"\n[agent2.sensor]\nserial = "BBBB-BBBB"\n'
    )
    return rig


@pytest.fixture(scope="module")
def two_wood_trials(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wood") / "dataset"
    result = gripkit("collect", "--sim", "--material", "wood", "--trials", "2", "--out", str(out), "--seed", "5", "-q")
    assert result.returncode == 0, result.stderr
    assert "trial_001" in result.stdout and "trial_002" in result.stdout and "complete 4/4" in result.stdout
    return out


def test_layout_labels_and_alternation(two_wood_trials: Path) -> None:
    protocol = load_protocol()
    preset = load_materials()["wood"]
    index = json.loads((two_wood_trials / "dataset.json").read_text())
    assert [t["name"] for t in index["trials"]] == ["trial_001", "trial_002"]
    assert index["rig"]["simulated"] is True
    assert [a["sensor"]["serial"] for a in index["rig"]["agents"]] == ["SIM1-0001", "SIM2-0002"]
    first_active = []
    for trial_name in ("trial_001", "trial_002"):
        folder = two_wood_trials / trial_name
        trial = json.loads((folder / "trial.json").read_text())
        assert trial["status"] == "complete"
        assert abs(trial["initial_width_mm"] - preset.initial_width_mm) <= protocol.jitter.initial_width_mm
        assert 0 <= preset.slip_opening_mm - trial["slip_opening_mm"] <= protocol.jitter.slip_opening_mm  # inward
        assert (folder / "reference_1.png").is_file() and (folder / "reference_2.png").is_file()
        first_active.append(trial["first_active_agent"])
        subs = sorted(p for p in folder.iterdir() if p.is_dir())
        assert len(subs) == protocol.sub_trials
        for sub in subs:
            match = SUB_FOLDER.match(sub.name)
            assert match, sub.name
            frames = json.loads((sub / "frames.json").read_text())
            active = frames["active_agent"]
            k = int(match.group(1))
            assert active == (trial["first_active_agent"] if k % 2 == 1 else 3 - trial["first_active_agent"])
            # The folder carries the observed slippage opening S: the widest opening step of the active gripper,
            # every one of which the world said still held. It is both agents' label; every frame's target lies
            # the default margin of gripper counts inside it.
            phases = [f["phase"] for f in frames["frames"]]
            steps = [f for f in frames["frames"] if f["phase"] == "open"]
            slip = round(max(f["measured_opening_mm"][active - 1] for f in steps), 2)
            assert float(match.group(2)) == slip and frames["labels_mm"] == {"1": slip, "2": slip}
            assert frames["slip_opening_source"] == "world" and frames["target_rule"] == "margin"
            count = frames["mm_per_count"]
            assert count == pytest.approx([85 / 227] * 2)
            assert [f["target_mm"] for f in frames["frames"]] == [[slip - 2 * count[0], slip - 2 * count[1]]] * len(
                phases)
            assert abs(slip - preset.slip_opening_mm) <= 0.5, "within a count of the world's slip opening"
            # light contact first (the grasp, sub-trial 1 only), then the opening steps, then past slip
            grasped = phases.count("grasp")
            assert (1 <= grasped <= protocol.supervision.light_contact_frames) if k == 1 else grasped == 0
            past = phases.count("past_slip")
            assert phases == ["grasp"] * grasped + ["open"] * len(steps) + ["past_slip"] * past
            assert 1 <= past <= protocol.supervision.past_slip_counts and len(steps) >= protocol.pairs_per_sub_trial
            openings = [f["measured_opening_mm"][active - 1] for f in steps]
            assert openings[-1] > openings[0] + 0.3, "the active gripper opens toward the slippage opening"
            assert all(f["measured_opening_mm"][active - 1] > slip for f in frames["frames"][-past:])
            stationary = [f["measured_opening_mm"][2 - active] for f in steps]
            assert max(stationary) - min(stationary) < 0.5, "the stationary gripper holds"
            # velocities are over each frame's own step: the stationary gripper, at rest since the roles
            # swapped, has none (not the return motion between sub-trials)
            assert [f["velocity_mm_s"][2 - active] for f in steps] == [0.0] * len(stationary)
            for f in frames["frames"]:
                assert f["slip"][2 - active] is False
                assert f["slip"][active - 1] == (f["phase"] == "past_slip")
                for agent, name in enumerate(f["files"], start=1):
                    m = FRAME_FILE.match(name)
                    assert m and int(m.group(1)) == agent and int(m.group(3)) == f["index"]
                    assert float(m.group(2)) == pytest.approx(f["measured_opening_mm"][agent - 1], abs=0.005)
                    assert (sub / name).is_file()
                assert f["sensor_timestamps_s"][0] > 0 and f["sensor_counters"][0] >= 0
    assert first_active == [1, 2], "the first active gripper alternates between trials"
    assert validate_dataset(two_wood_trials) == []


def test_trial_found_by_name_and_images_readable(two_wood_trials: Path) -> None:
    dataset = open_dataset(two_wood_trials)
    trial = dataset.trial("trial_002")
    sub = trial.sub_trials()[0]
    first, second = sub.load_images(0)
    assert first.shape == second.shape == (240, 320, 3)
    assert (first != second).any(), "two sensors never give the same image"


def test_dataset_info_and_pack_commands(two_wood_trials: Path, tmp_path: Path) -> None:
    info = gripkit("dataset", "info", str(two_wood_trials))
    assert info.returncode == 0 and "wood" in info.stdout
    packed = gripkit("dataset", "pack", str(two_wood_trials), "--out", str(tmp_path / "wood.h5"))
    assert packed.returncode == 0, packed.stderr
    assert (tmp_path / "wood.h5").stat().st_size > 0


@pytest.mark.parametrize("material", ["foam", "empty"])
def test_other_materials(material: str, tmp_path: Path) -> None:
    out = tmp_path / material
    collect_in_process(out, material)
    assert validate_dataset(out) == []
    trial = json.loads((out / "trial_001" / "trial.json").read_text())
    assert trial["status"] == "complete" and trial["material"] == material
    frames = [json.loads(p.read_text()) for p in sorted((out / "trial_001").glob("sub_*/frames.json"))]
    assert len(frames) == 4
    if material == "empty":
        for sub in frames:
            widths = [f["measured_opening_mm"] for f in sub["frames"]]
            assert widths[-1][0] < widths[0][0] and widths[-1][1] < widths[0][1], "both close gradually"
            assert not any(any(f["slip"]) for f in sub["frames"])
            # no slippage opening: no label, and each frame's target is its own opening minus 1.5 mm
            assert sub["labels_mm"] is None and sub["target_rule"] == "empty_displacement"
            assert [f["target_mm"] for f in sub["frames"]] == [[w[0] - 1.5, w[1] - 1.5] for w in widths]


def test_every_trial_grasps_the_object(two_wood_trials: Path) -> None:
    """Opening both grippers between trials drops the simulated object; the CLI puts it back, as the operator
    does. Without that every trial after the first recorded empty fingers under slippage labels."""
    for trial in ("trial_001", "trial_002"):
        folder = two_wood_trials / trial
        references = [cv2.imread(str(folder / f"reference_{a}.png"))[:, :, ::-1] for a in (1, 2)]
        sub = json.loads(next(folder.glob("sub_1_*/frames.json")).read_text())
        first = sub["frames"][0]  # both grippers at the initial width, inside the 40 mm block
        for agent in (1, 2):
            image = cv2.imread(str(next(folder.glob("sub_1_*")) / first["files"][agent - 1]))[:, :, ::-1]
            assert contact_area_px(image, references[agent - 1]) >= 300, (trial, agent)


def test_presets_match_the_simulated_slip_openings() -> None:
    """The sim presets are the world's ground truth: a wrong one would mislabel every simulated trial."""
    for name, preset in load_materials().items():
        if name == "empty":
            continue
        obj = get_object(preset.sim_object)
        truth = slip_opening_mm(obj, 1, preset.initial_width_mm)
        assert abs(truth - preset.slip_opening_mm) < 0.1, (name, truth)


def test_ctrl_c_keeps_data_and_opens_grippers(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    rig = build_sim_rig("wood_block", safe_state=SafeState.OPEN)

    def interrupt(progress) -> None:
        if progress.sub_trial == 2 and progress.frame == 10:
            raise KeyboardInterrupt

    try:
        with pytest.raises(Interrupted, match="collection in trial_001 sub-trial 2: stopped by the user") as info:
            run_collection(rig, CollectionRequest(material="wood", out=out, seed=3), progress=interrupt)
        assert info.value.exit_code == 130 and "'open' safe state" in str(info.value)
        rig.clock.sleep(4.0)  # the safe opening runs at the rig's slow safe speed
        for gripper in rig.grippers:
            assert gripper.status().opening_mm == pytest.approx(gripper.limits.max_opening_mm, abs=0.5)
    finally:
        rig.close()
    trial = json.loads((out / "trial_001" / "trial.json").read_text())
    assert trial["status"] == "interrupted" and "Ctrl-C" in trial["interruption"]
    names = sorted(p.name for p in (out / "trial_001").iterdir() if p.is_dir())
    assert names[0].startswith("sub_1_slip_") and names[1] == "sub_2_interrupted"
    assert validate_dataset(out) == []


def test_a_second_ctrl_c_while_going_safe_still_makes_both_grippers_safe() -> None:
    rig = build_sim_rig("empty", safe_state=SafeState.OPEN)
    first = rig.grippers[0]
    original = first.move

    def move_then_ctrl_c(*args, **kwargs):
        status = original(*args, **kwargs)
        signal.raise_signal(signal.SIGINT)  # the user presses Ctrl-C again while agent 1 is sent its safe command
        return status

    try:
        for gripper in rig.grippers:
            gripper.move_and_wait(40.0, speed_mm_s=150.0)
        first.move = move_then_ctrl_c
        with pytest.raises(KeyboardInterrupt):
            rig.go_safe()
        first.move = original
        rig.clock.sleep(4.0)  # the safe opening runs at the rig's slow safe speed
        for gripper in rig.grippers:
            assert gripper.status().opening_mm == pytest.approx(gripper.limits.max_opening_mm, abs=0.5)
    finally:
        rig.close()


def test_gripper_fault_mid_sub_trial(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    rig = build_sim_rig("wood_block")

    def overcurrent(progress) -> None:
        if progress.sub_trial == 1 and progress.frame == 10:
            rig.simulation.emulators[0].raise_fault(0x0E)

    try:
        with pytest.raises(ActivityStopped, match="collection in trial_001 sub-trial 1: .*agent 1 gripper") as info:
            run_collection(rig, CollectionRequest(material="wood", out=out, seed=3), progress=overcurrent)
        assert isinstance(info.value.cause, GripperFault) and info.value.exit_code == GripperFault.exit_code
        assert "grippers put in the 'hold' safe state" in str(info.value)
    finally:
        rig.close()
    trial = json.loads((out / "trial_001" / "trial.json").read_text())
    assert trial["status"] == "interrupted" and "overcurrent" in trial["interruption"].lower()
    assert (out / "trial_001" / "sub_1_interrupted" / "frames.json").is_file()
    assert validate_dataset(out) == []


def test_a_gripper_that_cannot_reach_the_slippage_opening_is_not_labelled_complete(tmp_path: Path) -> None:
    """Limits whose top sits between two position counts just above the slippage opening: the last step ends
    more than the slip tolerance short of it. The folder must not claim a slippage opening never reached."""
    from dataclasses import replace

    from gripkit.collect.plan import plan_trial
    from gripkit.errors import DeviceError
    from gripkit.sim.rig import sim_limits

    protocol, preset = load_protocol(), load_materials()["wood"]
    grid = [85.0 * (230 - c) / 227 for c in range(231)]  # the 2F-85's openings, one per position count
    for seed in range(100):
        plan = plan_trial(1, seed=seed, material="wood", preset=preset, protocol=protocol, first_active_agent=1)
        if plan.slip_opening_mm - max(o for o in grid if o <= plan.slip_opening_mm) > 0.1:
            break
    out = tmp_path / "ds"
    rig = build_sim_rig("wood_block", limits=replace(sim_limits(), max_opening_mm=plan.slip_opening_mm))
    try:
        short = "agent 1 gripper: stopped at .* short of the slippage opening"
        with pytest.raises(ActivityStopped, match=short) as info:
            run_collection(rig, CollectionRequest(material="wood", out=out, seed=seed))
        assert isinstance(info.value.cause, DeviceError)
    finally:
        rig.close()
    assert not list((out / "trial_001").glob("sub_*_slip_*"))
    assert (out / "trial_001" / "sub_1_interrupted").is_dir()
    assert validate_dataset(out) == []


def test_sensor_that_stops_mid_sub_trial(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    rig = build_sim_rig("wood_block")

    def unplug(progress) -> None:
        if progress.sub_trial == 3 and progress.frame == 2:
            rig.simulation.sensors[1].stall()

    try:
        with pytest.raises(ActivityStopped, match="SIM2-0002") as info:
            run_collection(rig, CollectionRequest(material="wood", out=out, seed=3), progress=unplug)
        assert isinstance(info.value.cause, SensorError)
    finally:
        rig.close()
    assert len(list((out / "trial_001").glob("sub_*_slip_*"))) == 2
    assert (out / "trial_001" / "sub_3_interrupted").is_dir()
    assert validate_dataset(out) == []


@pytest.mark.parametrize("trouble", ["latched fault", "not activated"])
def test_a_gripper_that_cannot_move_is_refused_before_the_dataset(tmp_path: Path, trouble: str) -> None:
    out = tmp_path / "ds"
    rig = build_sim_rig("wood_block")
    emulator = rig.simulation.emulators[1]
    try:
        if trouble == "latched fault":
            emulator.raise_fault(0x0E)
        else:
            emulator.model.write_command([0, 0, 0])  # rACT 0: a power-cycled or reset gripper
        requests = emulator.requests
        with pytest.raises(GripperFault, match=f"agent 2 gripper.*{trouble}") as info:
            run_collection(rig, CollectionRequest(material="wood", out=out, seed=3))
        assert "gripkit gripper activate" in with_flags(info.value)
        assert emulator.requests == requests + 1, "one status read, no command"
    finally:
        rig.close()
    assert not out.exists()


def _wait_for(path_glob: str, root: Path, process: subprocess.Popen, timeout_s: float = 60) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if list(root.glob(path_glob)):
            return
        if process.poll() is not None:
            pytest.fail(f"collection ended before {path_glob} appeared: {process.stderr.read()}")
        time.sleep(0.005)
    pytest.fail(f"{path_glob} never appeared")


def _start_collection(out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "gripkit.cli", "collect", "--sim", "--material", "wood", "--out", str(out),
         "--seed", "11", "-q", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def test_kill_9_mid_sub_trial_then_resume(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    process = _start_collection(out, "--trials", "3")
    _wait_for("trial_001/.sub_2*partial", out, process)
    time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert validate_dataset(out) == [], "a killed run leaves valid data"
    complete_before = sorted(p.name for p in (out / "trial_001").glob("sub_*_slip_*"))
    assert complete_before and complete_before[0].startswith("sub_1_")

    resumed = gripkit("collect", "--sim", "--material", "wood", "--out", str(out), "--seed", "11", "--resume", "-q")
    assert resumed.returncode == 0, resumed.stderr
    assert "trial_002" in resumed.stdout
    assert sorted(p.name for p in (out / "trial_001").glob("sub_*_slip_*")) == complete_before
    first = json.loads((out / "trial_001" / "trial.json").read_text())
    assert first["status"] == "interrupted"
    second = json.loads((out / "trial_002" / "trial.json").read_text())
    assert second["status"] == "complete"
    assert second["first_active_agent"] == 1, "an interrupted trial does not count for the alternation"
    assert validate_dataset(out) == []


def test_sigint_from_outside_is_one_line_and_data_stays(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    process = _start_collection(out, "--trials", "2")
    _wait_for("trial_001/.sub_1*partial", out, process)
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130
    assert "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("gripkit: error: collection in trial_") and "stopped by the user (Ctrl-C)" in last
    assert validate_dataset(out) == []


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_or_a_closed_terminal_stops_like_ctrl_c(tmp_path: Path, signum: int) -> None:
    out = tmp_path / "ds"
    process = _start_collection(out, "--trials", "2")
    _wait_for("trial_001/.sub_1*partial", out, process)
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    cause = {signal.SIGTERM: "stopped by SIGTERM", signal.SIGHUP: "stopped by SIGHUP"}[signum]  # not "Ctrl-C"
    assert cause in stderr and "is kept; continue it by resuming (--resume)" in stderr
    trial = json.loads((out / "trial_001" / "trial.json").read_text())
    assert trial["status"] == "interrupted" and "Ctrl-C" in trial["interruption"]
    assert validate_dataset(out) == []


def test_resume_refuses_another_protocol(two_wood_trials: Path, tmp_path: Path) -> None:
    text = (Path(__file__).resolve().parents[1] / "protocols" / "slippage.toml").read_text()
    other = tmp_path / "other.toml"
    other.write_text(text.replace("settle_after_step_s = 0.04", "settle_after_step_s = 0.08"))
    before = sorted(p.name for p in two_wood_trials.iterdir())
    result = gripkit("collect", "--sim", "--material", "wood", "--out", str(two_wood_trials), "--resume",
                     "--protocol", str(other), "-q")
    assert_one_line_error(result, "protocol differs")
    assert sorted(p.name for p in two_wood_trials.iterdir()) == before


def test_new_collection_refuses_an_existing_dataset(two_wood_trials: Path) -> None:
    result = gripkit("collect", "--sim", "--material", "wood", "--out", str(two_wood_trials), "-q")
    assert_one_line_error(
        result, "already a dataset; continue it by resuming (--resume) or choose another output folder (--out)"
    )
    assert result.returncode == 2  # an existing output is bad input, in every command


def test_bad_out_or_rig_file_is_reported_before_the_widths_are_asked_for(two_wood_trials: Path, tmp_path: Path) -> None:
    """On a real rig the widths are measured by hand: refuse bad input before asking for them (or opening
    anything). Without --initial-width here, a check made later would be hidden behind the request for them."""
    rig = write_rig_file(tmp_path, "/dev/ttyNOPE0", "/dev/ttyNOPE1")
    existing = gripkit("collect", "--material", "foam", "--rig", str(rig), "--out", str(two_wood_trials))
    assert_one_line_error(existing, "already a dataset")
    no_rig_file = gripkit("collect", "--material", "foam", "--rig", str(tmp_path / "nope.toml"),
                          "--out", str(tmp_path / "x"))
    assert_one_line_error(no_rig_file, "nope.toml", "does not exist")
    resumed = gripkit("collect", "--material", "foam", "--rig", str(rig), "--out", str(tmp_path / "x"), "--resume")
    assert_one_line_error(resumed, "no dataset to resume (folder missing); start one without resuming (no --resume)")


def test_unknown_material_lists_the_valid_ones(tmp_path: Path) -> None:
    result = gripkit("collect", "--sim", "--material", "marble", "--out", str(tmp_path / "x"))
    assert_one_line_error(result, "marble", "foam", "wood")
    assert not (tmp_path / "x").exists()


def test_no_rig_never_falls_back_to_simulation(tmp_path: Path) -> None:
    result = gripkit("collect", "--material", "foam", "--initial-width", "37", "--slip-width", "39",
                     "--out", str(tmp_path / "x"), cwd=tmp_path)
    assert_one_line_error(result, "--rig", "--sim")
    assert not (tmp_path / "x").exists()


def test_rig_file_with_a_missing_device(tmp_path: Path) -> None:
    rig = write_rig_file(tmp_path, "/dev/ttyNOPE0", "/dev/ttyNOPE1")
    result = gripkit("collect", "--material", "foam", "--rig", str(rig), "--initial-width", "37",
                     "--slip-width", "39", "--out", str(tmp_path / "x"))
    assert_one_line_error(result, "/dev/ttyNOPE0")


def test_rig_file_with_a_duplicated_port(tmp_path: Path) -> None:
    rig = write_rig_file(tmp_path, "/dev/ttyUSB0", "/dev/ttyUSB0")
    result = gripkit("collect", "--material", "foam", "--rig", str(rig), "--initial-width", "37",
                     "--slip-width", "39", "--out", str(tmp_path / "x"))
    assert_one_line_error(result, "both use /dev/ttyUSB0")


def test_widths_outside_the_limits_move_nothing(tmp_path: Path) -> None:
    result = gripkit("collect", "--sim", "--material", "wood", "--initial-width", "80", "--slip-width", "90",
                     "--out", str(tmp_path / "x"))
    assert_one_line_error(result, "outside its limits")
    assert not (tmp_path / "x").exists()


def test_a_protocol_speed_the_gripper_cannot_go_is_refused_before_the_dataset(tmp_path: Path) -> None:
    """A 2F-85 moves no slower than 20 mm/s (a 2F-140: 30): found on the dry plan, not at the first move of
    trial_001 after the dataset was created."""
    text = (Path(__file__).resolve().parents[1] / "protocols" / "slippage.toml").read_text()
    slow = tmp_path / "slow.toml"
    slow.write_text(re.sub(r"(?m)^step_speed_mm_s = [0-9.]+", "step_speed_mm_s = 15.0", text))
    result = gripkit("collect", "--sim", "--material", "wood", "--protocol", str(slow), "--out", str(tmp_path / "x"))
    assert_one_line_error(result, "step speed 15 mm/s", "minimum of 20 mm/s")
    assert not (tmp_path / "x").exists()


def test_full_disk_stops_in_one_line_and_keeps_what_was_written(tmp_path: Path) -> None:
    mount = tmp_path / "tiny"
    mount.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mount)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        out = mount / "ds"
        result = gripkit("collect", "--sim", "--material", "wood", "--trials", "3", "--out", str(out), "-q")
        assert_one_line_error(result, "No space left")
        assert validate_dataset(out) == []
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)


def test_a_stationary_relax_past_the_slippage_opening_is_refused(tmp_path: Path) -> None:
    text = (Path(__file__).resolve().parents[1] / "protocols" / "slippage.toml").read_text()
    relaxed = tmp_path / "relaxed.toml"
    relaxed.write_text(re.sub(r"(?m)^stationary_relax_mm = [0-9.]+", "stationary_relax_mm = 3.0", text))
    result = gripkit("collect", "--sim", "--material", "wood", "--protocol", str(relaxed), "--out", str(tmp_path / "x"))
    assert_one_line_error(result, "stationary_relax_mm")
    assert not (tmp_path / "x").exists()


def test_a_rig_with_a_latched_fault_is_refused_before_anything_moves() -> None:
    rig = build_sim_rig("wood_block")
    try:
        rig.simulation.emulators[1].raise_fault(0x0E)
        with pytest.raises(GripperFault, match="agent 2 gripper.*latched fault 0x0E"):
            rig.check_ready()
    finally:
        rig.close()
