"""The live view through the CLI on the simulated rig: what `--save` records is read back from the .rrd with
rerun's own reader and checked against what the rig, the dataset and the tick log say."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

rr = pytest.importorskip("rerun", reason="the view extra (rerun-sdk) is not installed")

from tests.test_cli_control import assert_one_line_error, run_in_process  # noqa: E402

FRAME_SHAPE = (240, 320, 3)


def read_rrd(path: Path) -> dict[str, list[dict]]:
    """Every logged row of the recording, by entity path, in log order."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    rows: dict[str, list[dict]] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if "log_time" in batch.schema.names:  # wall-clock stamps in ns: not what is checked
            batch = batch.drop_columns(["log_time"])
        if "sensor_time" in batch.schema.names:  # a duration in ns, as seconds (timedelta would round to µs)
            nanoseconds = batch.column("sensor_time").cast(pa.int64()).to_numpy(zero_copy_only=False)
            seconds = pa.array(nanoseconds / 1e9)
            batch = batch.set_column(batch.schema.get_field_index("sensor_time"), "sensor_time", seconds)
        rows[chunk.entity_path].extend(batch.to_pylist())
    for entity in rows:
        rows[entity].sort(key=lambda row: row.get("frame") or 0)
    return rows


def images(rows: list[dict]) -> list[np.ndarray]:
    import cv2

    decoded = []
    for row in rows:
        blob = np.frombuffer(bytes(row["EncodedImage:blob"][0]), np.uint8)
        decoded.append(cv2.cvtColor(cv2.imdecode(blob, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB))
    return decoded


def scalars(rows: list[dict]) -> list[float]:
    return [row["Scalars:scalars"][0] for row in rows]


def test_view_sim_records_both_sensors_their_differences_and_the_openings(tmp_path: Path, capsys) -> None:
    """Unpaced, the simulation outruns the encoder: the file still holds every pair the view counts (it said 76
    pairs and held 61, "15 dropped (the viewer fell behind)" with no viewer open)."""
    out = tmp_path / "view.rrd"
    code, stdout, stderr = run_in_process(capsys, "view", "--sim", "--display-save", out, "--duration", "1",
                                           "--no-realtime")
    assert code == 0, stderr
    rows = read_rrd(out)
    assert [r["serial"] for r in rows["/agent1"]] == [["SIM1-0001"]]
    assert [r["serial"] for r in rows["/agent2"]] == [["SIM2-0002"]]
    shown = len(rows["/agent1/tactile"])
    assert "viewed 26 pair(s)" in stdout and shown == 26  # 1 s at 25 Hz, and the first frame: all in the file
    assert stderr == f"gripkit: note: 26 frame(s) recorded to {out}\n"  # no viewer: nothing "shown" or "dropped"
    for agent in (1, 2):
        frames = images(rows[f"/agent{agent}/tactile"])
        assert len(frames) == shown and frames[0].shape == FRAME_SHAPE
        assert frames[0].std() > 5  # a gel with its markers, not a blank
        # nothing touches the gels: the difference from the reference taken at the start is noise only
        assert max(d.mean() for d in images(rows[f"/agent{agent}/difference"])) < 8
        openings = scalars(rows[f"/openings_mm/agent{agent}"])
        assert len(openings) == shown and all(80 < o <= 85.5 for o in openings)  # the simulated rig starts open
    assert not np.array_equal(images(rows["/agent1/tactile"])[0], images(rows["/agent2/tactile"])[0])
    times = [r["sensor_time"] for r in rows["/agent1/tactile"]]
    assert times == sorted(times) and len(set(times)) == shown
    assert scalars(rows["/rate_hz"])[-1] == pytest.approx(25, rel=0.05)


def test_view_paces_the_simulation_by_default_even_with_a_duration(tmp_path: Path, capsys) -> None:
    """--duration used to turn the pacing off silently. Paced, the wall clock cannot run ahead of the sensors'
    (a lower bound: a busy machine only makes the wall time longer)."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    out = tmp_path / "paced.rrd"
    code, stdout, stderr = run_in_process(capsys, "view", "--sim", "--display-save", out, "--duration", "0.5")
    assert code == 0, stderr
    import re

    pairs = int(re.search(r"viewed (\d+) pair", stdout).group(1))
    logged, sensed = [], []
    for chunk in RrdReader(out).stream():
        if chunk.entity_path == "/agent1/tactile":
            batch = chunk.to_record_batch()
            logged += list(batch.column("log_time").cast(pa.int64()).to_numpy(zero_copy_only=False) / 1e9)
            sensed += list(batch.column("sensor_time").cast(pa.int64()).to_numpy(zero_copy_only=False) / 1e9)
    assert len(logged) == pairs >= 12  # 0.5 s at 25 Hz: every pair in the file
    assert max(logged) - min(logged) >= 0.9 * (max(sensed) - min(sensed)) > 0.4


def test_no_realtime_needs_the_simulated_rig(capsys) -> None:
    code, _, stderr = run_in_process(capsys, "view", "--no-realtime", "--duration", "1")
    assert_one_line_error(code, stderr, "--no-realtime needs --sim")
    assert code == 2


@pytest.fixture(scope="module")
def collected(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from gripkit.cli import main

    root = tmp_path_factory.mktemp("collected")
    ds, rrd = root / "ds", root / "collect.rrd"
    try:
        main(["collect", "--sim", "--material", "foam", "--trials", "1", "--out", str(ds), "--seed", "3",
              "--display-save", str(rrd), "-q"])
    except SystemExit as exited:
        assert not exited.code
    return {"dataset": ds, "rrd": rrd}


def recorded_frames(ds: Path) -> list[dict]:
    frames = []
    for sub in sorted((ds / "trial_001").glob("sub_*")):
        frames += json.loads((sub / "frames.json").read_text())["frames"]
    return frames


def test_collect_display_shows_the_pairs_it_records(collected: dict[str, Path]) -> None:
    rows = read_rrd(collected["rrd"])
    recorded = recorded_frames(collected["dataset"])
    shown = rows["/agent1/tactile"]
    # a whole trial was recorded: its four sub-trials, each complete (how many pairs each holds is the routine's:
    # light contact, the opening steps until the object slides, the frames past slip)
    subs = [json.loads(p.read_text()) for p in sorted((collected["dataset"] / "trial_001").glob("sub_*/frames.json"))]
    assert [s["status"] for s in subs] == ["complete"] * 4 and all(s["frames"] for s in subs)
    # on the simulated rig the routine waits for the file: it holds every recorded pair, in order
    assert len(shown) == len(rows["/agent2/tactile"]) == len(recorded)
    for agent in (1, 2):
        assert scalars(rows[f"/openings_mm/agent{agent}"]) == pytest.approx(
            [f["measured_opening_mm"][agent - 1] for f in recorded])
        # the grasped foam presses into the gel: the difference from the trial's reference shows it
        assert max(d.mean() for d in images(rows[f"/agent{agent}/difference"])) > 2
    assert [r["sensor_time"] for r in shown] == pytest.approx([f["sensor_timestamps_s"][0] for f in recorded],
                                                             abs=1e-6)
    assert any("sub-trial 1" in r["TextLog:text"][0] for r in rows["/status"])


def test_dataset_view_replays_a_trial_on_its_recorded_timestamps(collected, tmp_path: Path, capsys) -> None:
    out = tmp_path / "trial.rrd"
    code, stdout, stderr = run_in_process(capsys, "dataset", "view", "1", "--dataset", collected["dataset"],
                                           "--display-save", out)
    assert code == 0, stderr
    rows = read_rrd(out)
    recorded = recorded_frames(collected["dataset"])
    assert f"trial_001: {len(recorded)} pair(s)" in stdout
    assert len(rows["/agent1/tactile"]) == len(rows["/agent2/tactile"]) == len(recorded)  # nothing dropped
    for agent in (1, 2):
        assert scalars(rows[f"/openings_mm/agent{agent}"]) == pytest.approx(
            [f["measured_opening_mm"][agent - 1] for f in recorded])
    assert [r["sensor_time"] for r in rows["/agent1/tactile"]] == pytest.approx(
        [f["sensor_timestamps_s"][0] for f in recorded], abs=1e-6)
    from gripkit.dataset.png import load_png

    first = recorded[0]["files"][1]
    sub = sorted((collected["dataset"] / "trial_001").glob("sub_*"))[0]
    png = load_png(sub / first).astype(int)
    assert np.abs(images(rows["/agent2/tactile"])[0].astype(int) - png).mean() < 3  # JPEG of the same frame


def test_dataset_view_unknown_trial_is_one_line(collected, tmp_path: Path, capsys) -> None:
    out = tmp_path / "x.rrd"
    code, _, stderr = run_in_process(capsys, "dataset", "view", "trial_099", "--dataset", collected["dataset"],
                                     "--display-save", out)
    assert_one_line_error(code, stderr, "no trial 'trial_099'")
    assert code == 5


def test_run_controller_display_shows_each_tick(tmp_path: Path, capsys) -> None:
    out, log = tmp_path / "run.rrd", tmp_path / "run.jsonl"
    code, _, stderr = run_in_process(capsys, "run-controller", "--sim", "--object", "foam_block", "--controller", "pd",
                                     "--hold", "1", "--grasp-timeout", "3", "--log", log, "--display-save", out)
    assert code in (0, 10, 11, 12, 13), stderr  # a completed run, whatever its outcome (`RunExit`)
    ticks = [json.loads(line) for line in log.read_text().splitlines()]
    ticks = [t for t in ticks if t["type"] == "tick"]
    rows = read_rrd(out)
    assert 0 < len(rows["/agent1/tactile"]) == len(rows["/agent2/tactile"]) <= len(ticks)
    for agent in (1, 2):
        logged = {round(t["status"][agent - 1]["opening_mm"], 6) for t in ticks}
        assert {round(o, 6) for o in scalars(rows[f"/openings_mm/agent{agent}"])} <= logged
    assert {r["frame"] for r in rows["/agent1/tactile"]} <= {t["tick"] for t in ticks}


def free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the receiving viewer is stopped, not closed
def test_connect_streams_to_a_viewer_elsewhere(tmp_path: Path, capsys) -> None:
    """A real rerun viewer process, headless because it only records what it receives (`rerun --save`)."""
    import socket
    import time

    from gripkit.view.target import viewer_program

    port, received = free_port(), tmp_path / "received.rrd"
    quiet = {**os.environ, "RUST_LOG": "off"}
    viewer = subprocess.Popen([viewer_program(), "--port", str(port), "--save", str(received)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=quiet,
                              start_new_session=True)  # `rerun` runs the native viewer as its child: one group
    try:
        for _ in range(300):  # the viewer takes a few seconds to listen on a loaded machine
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.1)
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        code, stdout, stderr = run_in_process(capsys, "view", "--sim", "--display-connect", url, "--duration", "0.5")
        assert code == 0, stderr
        assert f"sent to {url}" in stdout
    finally:
        time.sleep(1)  # what was flushed is written by the viewer
        os.killpg(viewer.pid, signal.SIGTERM)  # the wrapper and the viewer it started, or the viewer outlives CI
        viewer.wait(10)
    rows = read_rrd(received)
    assert rows["/agent1/tactile"] and len(rows["/agent2/tactile"]) == len(rows["/agent1/tactile"])
    assert scalars(rows["/openings_mm/agent1"])


# ---- refusals ----------------------------------------------------------------------------------------------------


def test_save_refuses_an_existing_file_unless_forced(tmp_path: Path, capsys) -> None:
    out = tmp_path / "kept.rrd"
    out.write_bytes(b"weeks of work")
    code, _, stderr = run_in_process(capsys, "view", "--sim", "--display-save", out, "--duration", "0.2")
    assert_one_line_error(code, stderr, str(out), "already exists", "--force")
    assert out.read_bytes() == b"weeks of work"
    code, _, stderr = run_in_process(capsys, "view", "--sim", "--display-save", out, "--duration", "0.2", "--force")
    assert code == 0, stderr
    assert read_rrd(out)["/agent1/tactile"]


@pytest.mark.parametrize("args, fragment", [
    (["view", "--sim", "--display-save", "{tmp}/missing/v.rrd", "--duration", "1"], "does not exist"),
    (["view", "--sim", "--display-save", "{tmp}/v.png", "--duration", "1"], "must end in .rrd"),
    (["view", "--sim", "--display-save", "{tmp}/v.rrd", "--duration", "0"],
     "--duration must be a number > 0 and <= 86400 s, got 0.0"),
    (["view", "--sim", "--display-save", "{tmp}/v.rrd", "--duration", "-1"],
     "--duration must be a number > 0 and <= 86400 s, got -1.0"),
    (["view", "--sim", "--display-save", "{tmp}/v.rrd", "--duration", "nan"],
     "--duration must be a number > 0 and <= 86400 s, got nan"),
    (["view", "--sim", "--display-connect", "http://example.org", "--duration", "1"], "not a rerun viewer's address"),
    (["view", "--sim", "--display-connect", "rerun+http://127.0.0.1:{port}/proxy"], "no rerun viewer answers there"),
    (["collect", "--sim", "--material", "foam", "--out", "{tmp}/ds", "--display-save", "{tmp}/no/d.rrd"],
     "--display-save"),
    (["run-controller", "--sim", "--object", "wood_block", "--controller", "pd", "--display-save", "{tmp}/no/r.rrd"],
     "--display-save"),
    (["collect", "--sim", "--material", "foam", "--out", "{tmp}/ds", "--display-save", "{tmp}/kept.rrd"],
     "already exists; pass --force"),
    (["run-controller", "--sim", "--object", "wood_block", "--controller", "pd", "--display-save", "{tmp}/kept.rrd"],
     "already exists; pass --force"),
    (["dataset", "view", "--dataset", "{tmp}", "--display-save", "{tmp}/kept.rrd"], "already exists; pass --force"),
    (["collect", "--sim", "--material", "foam", "--out", "{tmp}/ds", "--display-connect", "localhost:9876"],
     "--display-connect 'localhost:9876': not a rerun viewer's address"),
])
def test_bad_view_input_is_one_line_before_anything_runs(args, fragment, tmp_path: Path, capsys) -> None:
    kept = tmp_path / "kept.rrd"
    kept.write_bytes(b"an earlier recording")
    code, _, stderr = run_in_process(capsys, *[a.format(tmp=tmp_path, port=free_port()) for a in args])
    assert_one_line_error(code, stderr, fragment)
    assert code == 2
    assert not (tmp_path / "ds").exists() and not (tmp_path / "v.rrd").exists()
    assert kept.read_bytes() == b"an earlier recording"


def test_a_save_file_that_cannot_be_created_is_one_line(capsys) -> None:
    code, _, stderr = run_in_process(capsys, "view", "--sim", "--display-save", "/proc/gripkit-view.rrd",
                                     "--duration", "0.2")
    assert_one_line_error(code, stderr, "/proc/gripkit-view.rrd: cannot be created")
    assert code == 5


def test_ctrl_c_ends_the_view_and_keeps_what_was_recorded(tmp_path: Path) -> None:
    import signal
    import time

    out = tmp_path / "stopped.rrd"
    process = subprocess.Popen([sys.executable, "-m", "gripkit", "view", "--sim", "--realtime", "--display-save",
                                str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out.exists() and out.stat().st_size > 50_000):  # frames are being written
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=60)
    finally:
        process.kill()  # a no-op once it has ended; never left running when the test fails
    assert process.returncode == 130
    assert_one_line_error(process.returncode, stderr, "view stopped by the user", "the grippers were not moved",
                          f"recorded to {out}")
    rows = read_rrd(out)  # closed properly: the whole recording reads back
    assert len(rows["/agent1/tactile"]) > 1 and len(rows["/openings_mm/agent2"]) == len(rows["/agent2/tactile"])


def _cli(*args: str, env: dict[str, str] | None = None, prelude: str = "") -> subprocess.CompletedProcess[str]:
    code = f"import sys\n{prelude}from gripkit.cli import main\nmain(sys.argv[1:])\n"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120,
                          env=env or dict(os.environ))


def test_without_rerun_the_view_names_the_extra(tmp_path: Path) -> None:
    proc = _cli("view", "--sim", "--display-save", str(tmp_path / "v.rrd"), "--duration", "1",
                prelude="sys.modules['rerun'] = None\n")
    assert proc.returncode == 2
    assert_one_line_error(proc.returncode, proc.stderr, "pip install 'gripkit[view]'")
    assert not (tmp_path / "v.rrd").exists()


def test_without_a_display_the_viewer_is_not_spawned(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = _cli("view", "--sim", "--duration", "1", env=env)
    assert_one_line_error(proc.returncode, proc.stderr, "no display", "--display-save FILE.rrd",
                          "--display-connect URL")
    assert proc.returncode == 2


def test_help_and_the_runtime_never_import_rerun() -> None:
    code = (
        "import sys\n"
        "import gripkit.cli, gripkit.commands.view, gripkit.commands.dataset_view, gripkit.view.live\n"
        "import gripkit.view.recorded, gripkit.view.sink, gripkit.view.snapshot\n"
        "print('rerun' in sys.modules)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip() == "False", proc.stderr


# ---- devices --snapshot --------------------------------------------------------------------------------------------


def test_devices_snapshot_saves_one_labelled_frame_per_sensor(tmp_path: Path, capsys) -> None:
    from gripkit.dataset.png import load_png

    code, stdout, stderr = run_in_process(capsys, "devices", "--snapshot", tmp_path, "--sim")
    assert code == 0, stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["SIM1-0001.png", "SIM2-0002.png"]
    assert "agent 1 - sensor SIM1-0001" in stdout and "agent 2 - sensor SIM2-0002" in stdout
    image = load_png(tmp_path / "SIM1-0001.png")
    assert image.shape == FRAME_SHAPE
    band, below = image[:16].astype(int), image[40:].astype(int)
    assert (band > 200).any() and band.mean() < below.mean()  # white text on a darkened band
    before = {p: p.read_bytes() for p in tmp_path.iterdir()}
    code, _, stderr = run_in_process(capsys, "devices", "--snapshot", tmp_path, "--sim")
    assert_one_line_error(code, stderr, "SIM1-0001.png already exists")
    assert {p: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_devices_snapshot_needs_an_existing_folder(tmp_path: Path, capsys) -> None:
    code, _, stderr = run_in_process(capsys, "devices", "--snapshot", tmp_path / "nope", "--sim")
    assert_one_line_error(code, stderr, "no such folder")


def test_devices_snapshot_with_write_rig_is_refused_not_half_done(tmp_path: Path, capsys) -> None:
    """--snapshot returned before --write-rig was looked at: the rig file asked for was silently not drafted."""
    shots = tmp_path / "shots"
    shots.mkdir()
    code, stdout, stderr = run_in_process(capsys, "devices", "--snapshot", shots, "--sim",
                                          "--write-rig", tmp_path / "rig.toml")
    assert_one_line_error(code, stderr, "--write-rig and --snapshot are separate runs")
    assert stdout == "" and not list(shots.iterdir()) and not (tmp_path / "rig.toml").exists()


def test_devices_snapshot_without_a_mini_is_one_line(tmp_path: Path, capsys) -> None:
    from gripkit.drivers.gelsight.sensor import list_sensors

    if list_sensors():
        pytest.skip("a GelSight Mini is plugged in here")
    code, _, stderr = run_in_process(capsys, "devices", "--snapshot", tmp_path)
    assert_one_line_error(code, stderr, "no GelSight Mini found")
    assert code == 3 and not list(tmp_path.iterdir())


def test_dataset_view_of_an_imported_one_sensor_dataset_without_timestamps(tmp_path: Path, capsys) -> None:
    """A LeTac-MPC import has one sensor, no serial, no reference and no timestamps: shown by frame number."""
    from gripkit.collect.letac.importer import import_letac
    from tests.test_letac_import import GEL, save_npy_dict, write_folder

    src = tmp_path / "letac"
    write_folder(src, "gel", GEL.format(t=1, k=1, gp=8.7), [8.7, 8.9, 9.15], np.random.default_rng(0))
    save_npy_dict(src / "gel.npy", {1: np.float32(9.451)})
    dataset = import_letac(src, tmp_path / "ds").out
    out = tmp_path / "letac.rrd"
    code, stdout, stderr = run_in_process(capsys, "dataset", "view", "--dataset", dataset, "--display-save", out)
    assert code == 0, stderr
    rows = read_rrd(out)
    assert "/agent2/tactile" not in rows and [r["serial"] for r in rows["/agent1"]] == [["?"]]
    shown = rows["/agent1/tactile"]
    assert len(shown) == 3 and all(r.get("sensor_time") is None for r in shown)
    assert [r["frame"] for r in shown] == [0, 1, 2]
    assert scalars(rows["/openings_mm/agent1"]) == pytest.approx([8.7, 8.9, 9.15])


def test_the_old_names_of_the_view_still_work_and_say_their_new_ones(collected, tmp_path: Path, capsys) -> None:
    """`dataset view DS TRIAL --save F`, the order and names before replay's and run-controller's were taken."""
    out = tmp_path / "old.rrd"
    code, stdout, stderr = run_in_process(capsys, "dataset", "view", collected["dataset"], "1", "--save", out)
    assert code == 0, stderr
    assert "trial_001:" in stdout and out.stat().st_size > 0
    assert "dataset view TRIAL --dataset DS" in stderr and "--save is now --display-save" in stderr
