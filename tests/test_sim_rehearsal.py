"""`--sim --rig FILE`: a rehearsal in simulation under the lab's rig file (its limits and safe state), and the
files it cannot rehearse, refused in one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.test_collect_sim import assert_one_line_error, gripkit


def rig_file(folder: Path, agent1_max_mm: float, model: str = "2F-85", safe: str = "open") -> Path:
    path = folder / "lab.toml"
    path.write_text(
        f'[rig]\nsafe_state = "{safe}"\n'
        f'[agent1.gripper]\nport = "/dev/ttyUSB0"\nmodel = "{model}"\nmin_opening_mm = 6.0\n'
        f'max_opening_mm = {agent1_max_mm}\nmax_speed_mm_s = 50.0\n[agent1.sensor]\nserial = "AAAA-AAAA"\n'
        '[agent2.gripper]\nport = "/dev/ttyUSB1"\n[agent2.sensor]\nserial = "BBBB-BBBB"\n'
    )
    return path


def test_a_rehearsal_in_simulation_applies_the_rig_files_limits_and_safe_state(tmp_path: Path) -> None:
    from gripkit.drivers.base import SafeState
    from gripkit.rig.assembly import open_rig

    rig = open_rig(rig_file=rig_file(tmp_path, 60.0), sim=True, sim_object="wood_block")
    try:
        assert rig.describe()["simulated"] and rig.safe_state is SafeState.OPEN
        assert rig.grippers[0].limits.max_opening_mm == 60.0 and rig.grippers[0].limits.min_opening_mm == 6.0
        assert rig.grippers[1].limits.max_opening_mm == 85.0  # agent 2 keeps the model's defaults
    finally:
        rig.close()
    # a slippage opening past the lab's limit is refused before the dataset exists, as on the real rig
    out = tmp_path / "ds"
    result = gripkit("collect", "--sim", "--rig", str(rig_file(tmp_path, 39.0)), "--material", "wood", "--trials",
                     "1", "--out", str(out), "-q")
    assert_one_line_error(result, "agent 1", "39")
    assert not out.exists()


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda folder: folder / "missing.toml", "missing.toml"),
        (lambda folder: rig_file(folder, 85.0, model="2F-140"), "2F-140"),
    ],
)
def test_a_rig_file_the_simulation_cannot_rehearse_is_one_line(tmp_path: Path, make, needle: str) -> None:
    result = gripkit("collect", "--sim", "--rig", str(make(tmp_path)), "--material", "wood", "--trials", "1",
                     "--out", str(tmp_path / "ds"), "-q")
    assert_one_line_error(result, needle)
    assert not (tmp_path / "ds").exists()


def test_closing_the_simulated_rig_stops_the_emulated_grippers() -> None:
    """The simulated rig's close releases the drivers like any rig's, then stops the emulators they talked to:
    nothing answers at their addresses afterwards."""
    import re

    from gripkit.drivers.robotiq.driver import RobotiqGripper, TcpAddress
    from gripkit.errors import DeviceNotFound
    from gripkit.sim.rig import build_sim_rig

    rig = build_sim_rig("wood_block")
    addresses = []
    for gripper in rig.grippers:
        found = re.search(r"at tcp (\S+):(\d+) ", gripper.where)
        assert found, gripper.where
        addresses.append(TcpAddress(found[1], int(found[2])))
    with RobotiqGripper.connect(addresses[0], timeout_s=0.5) as other:  # the emulator answers while the rig is open
        assert other.status().activated
    rig.close()
    for address in addresses:
        with pytest.raises(DeviceNotFound, match="connection refused"):
            RobotiqGripper.connect(address, timeout_s=0.5)
