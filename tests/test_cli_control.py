"""`gripkit run-controller` as a user runs it: on the simulated rig, with weights from `gripkit weights init`.

End-to-end runs and Ctrl-C go through a subprocess; the refusals and the device lost mid-run call the CLI's
entry point in this process (the same code, no interpreter start-up), the latter with a thread that cuts an
emulated gripper's line once the run's log shows it is under way.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import gripkit.commands.control as control_command
import gripkit.sim.rig as sim_rig_module
from gripkit.cli import main
from gripkit.control.bundle.demo_weights import init_weights
from gripkit.control.bundle.weights import save_weights
from gripkit.control.loop import DEFAULT_APPROACH_SPEED_MM_S
from gripkit.drivers.base import ObjectState, Rig

SIM = ("--sim", "--object", "wood_block", "--start-width", "42")


def gripkit(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "gripkit.cli", *args], capture_output=True, text=True, cwd=cwd, timeout=180
    )


def run_in_process(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, str, str]:
    """The CLI entry point in this process: (exit code, stdout, stderr)."""
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exited:
        code = int(exited.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, stderr: str, *fragments: str) -> None:
    assert code != 0
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gripkit: error: "), stderr
    assert "Traceback" not in stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


LOOP_OVERRIDDEN = {"success", "outcome", "time_to_stable_grasp_s", "held_s"}
"""What the world's verdict replaces in run-controller --sim --json (the loop's own values stay in the log)."""


def read_log(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.fixture(scope="module")
def weights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("weights")
    paths = {}
    for kind in ("two-agent", "single"):
        paths[kind] = folder / f"{kind}.npz"
        result = gripkit("weights", "init", "--kind", kind, "--out", str(paths[kind]))
        assert result.returncode == 0, result.stderr
    return paths


def test_two_agent_grasps_holds_and_reports_json(weights: dict[str, Path], tmp_path: Path) -> None:
    log = tmp_path / "run.jsonl"
    result = gripkit(
        "run-controller", "--weights", str(weights["two-agent"]), *SIM, "--hold", "1", "--log", str(log), "--json"
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1
    report = json.loads(lines[0])
    assert report["controller"] == "two-agent" and report["rate_hz"] == 10.0
    # on the simulated rig the world judges, as evaluate does; the loop's own view is kept beside it
    assert report["success"] is True and report["outcome"] == "success" and report["loop_outcome"] == "held"
    assert 0 < report["time_to_stable_grasp_s"] < 5 and report["held_s"] >= 1.0 - 1e-6
    assert report["slip_observable"] is True and report["ground_truth"]["object_name"] == "wood_block"
    assert report["ticks"] > 10 and report["clock"] == "simulated" and report["missed_ticks"] is None
    assert {"read", "encode", "plan", "command", "total"} <= set(report["latency_ms"])
    assert report["log_path"] == str(log)
    records = read_log(log)
    assert records[0]["type"] == "start" and records[0]["weights"] == str(weights["two-agent"])
    assert records[0]["model_card"]["agent_order"] == ["agent 1", "agent 2"]
    ticks = [r for r in records if r["type"] == "tick"]
    assert sum(t["phase"] == "approach" for t in ticks) == report["approach"]["ticks"] > 0
    assert sum(t["phase"] != "approach" for t in ticks) == report["ticks"]
    end = records[-1]
    assert end["type"] == "end" and end["verdict"]["outcome"] == "success" and end["verdict"]["success"] is True
    assert {k: v for k, v in report.items() if k in end["result"] and k not in LOOP_OVERRIDDEN} == {
        k: v for k, v in end["result"].items() if k not in LOOP_OVERRIDDEN}


def test_a_baseline_needs_no_weights_and_writes_no_log_unless_asked(tmp_path: Path) -> None:
    result = gripkit(
        "run-controller", "--controller", "pd", *SIM, "--hold", "1", "--grasp-timeout", "1", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr
    for row in ("run-controller: pd at 25 Hz", "success", "approach", "first contact at", "time to stable grasp",
                "slip during hold", "not measured (simulated clock)",
                "tick latency median / p99 (wall)"):
        assert row in result.stdout, result.stdout
    assert list(tmp_path.iterdir()) == [], "nothing dropped into the current folder"
    log = tmp_path / "pd.jsonl"
    args = ("run-controller", "--controller", "pd", *SIM, "--hold", "1", "--grasp-timeout", "1", "--log", str(log))
    assert gripkit(*args).returncode == 0
    records = read_log(log)
    assert records[0]["controller"] == "pd" and records[0]["period_s"] == 0.04 and records[-1]["type"] == "end"
    again = gripkit(*args)
    assert again.returncode == 2 and "already exists; pass --force" in again.stderr, again.stderr
    assert read_log(log) == records, "the refused run left the log alone"
    assert gripkit(*args, "--force").returncode == 0


def test_a_sim_object_starts_5_mm_wider_than_it_and_the_approach_hands_over(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    log = tmp_path / "near.jsonl"
    code, out, err = run_in_process(
        capsys, "run-controller", "--controller", "pd", "--sim", "--object", "wood_block", "--hold", "1",
        "--grasp-timeout", "1", "--log", str(log), "--json",
    )
    assert code == 0, err
    report = json.loads(out)
    records = read_log(log)
    assert records[0]["start_width_mm"] == [45.0, 45.0]  # the 40 mm block + 5 mm
    assert records[0]["approach_speed_mm_s"] == 20.0 and report["start_width_mm"] == [45.0, 45.0]
    approach = report["approach"]
    assert approach["reached_contact"] is True and approach["speed_mm_s"] == [20.0, 20.0]
    assert all(38.5 < mm < 40.0 for mm in approach["contact_openings_mm"])
    ticks = [r for r in records if r["type"] == "tick"]
    assert sum(t["phase"] == "approach" for t in ticks) == approach["ticks"] > 0
    assert sum(t["phase"] != "approach" for t in ticks) == report["ticks"]


def test_approach_speed_0_hands_the_start_opening_to_the_controller(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    log = tmp_path / "off.jsonl"
    code, out, err = run_in_process(
        capsys, "run-controller", "--controller", "pd", *SIM, "--approach-speed", "0", "--hold", "1",
        "--grasp-timeout", "0.5", "--log", str(log), "--json",
    )
    assert code in (0, 10), err  # held, or no stable grasp in the short time-out: its own exit code
    assert json.loads(out)["approach"] is None
    records = read_log(log)
    ticks = [r for r in records if r["type"] == "tick"]
    assert ticks and all(t["phase"] != "approach" for t in ticks)
    assert ticks[0]["openings_mm"] == pytest.approx(records[0]["start_openings_mm"])


def test_the_cli_approach_speed_is_the_loops() -> None:
    import inspect

    option = inspect.signature(control_command.run_controller).parameters["approach_speed"].default
    assert option.default == DEFAULT_APPROACH_SPEED_MM_S, "the CLI's default is the loop's"


def test_misbehaving_weights_through_the_cli_stay_inside_the_limits(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    bundle = init_weights("two-agent")
    A_f = np.zeros_like(bundle.A_f)
    A_f[0] = 1e-4
    L_q = bundle.L_q.copy()
    L_q[0, 0] = 1e4
    wild = replace(bundle, A_f=A_f, C_f=-0.5 * A_f, L_q=L_q, L_qc=L_q, Q_v=1e-6, Q_a=1e-6,
                   a_max=None, v_max=None, p_min=None, p_max=None)
    path = save_weights(tmp_path / "wild.npz", wild)
    log = tmp_path / "wild.jsonl"
    code, out, err = run_in_process(
        capsys, "run-controller", "--weights", str(path), *SIM, "--hold", "1", "--grasp-timeout", "2",
        "--log", str(log), "--json",
    )
    assert code in (0, 10, 11, 13), err  # whatever the wild weights did to the grasp, the run ended normally
    records = read_log(log)
    limits = [a["gripper"]["limits"] for a in records[0]["rig"]["agents"]]
    before = records[0]["start_openings_mm"]
    for tick in (r for r in records if r["type"] == "tick"):
        approaching = tick["phase"] == "approach"
        period = 1 / records[0]["approach_rate_hz"] if approaching else records[0]["period_s"]
        for i, lim in enumerate(limits):
            command = tick["commands_mm"][i]
            if command is None:  # stopped at first contact in the approach
                assert approaching and tick["contact"][i]
                continue
            assert lim["min_opening_mm"] <= command <= lim["max_opening_mm"]
            assert abs(command - before[i]) <= lim["max_speed_mm_s"] * period + 1e-9
        before = [s["opening_mm"] for s in tick["status"]]


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (("--controller", "two-agent"), ("'two-agent' needs a weights file on a real rig", "--weights", "--sim")),
        (("--controller", "single"), ("'single' needs a weights file on a real rig",)),
        (("--controller", "three-agent", "--sim"), ("--controller 'three-agent'", "two-agent, single, pd")),
        (("--controller", "pd", "--sim", "--object", "nope"), ("unknown object 'nope'", "wood_block")),
        (("--controller", "pd", "--object", "wood_block"), ("--object needs --sim",)),
        (("--controller", "pd", "--realtime"), ("--realtime needs --sim",)),
        (("--controller", "pd"), ("no rig to run on: give a rig file (--rig RIG.toml), or use the simulated rig "
                                  "(--sim), or put a gripkit.toml in this folder: a rig draft (`gripkit devices "
                                  "--write-rig FILE`) writes one",)),
        (("--controller", "pd", "--sim", "--object", "wood_block", "--start-width", "120"),
         ("start width 120 mm is outside its limits",)),
        (("--controller", "pd", "--sim", "--object", "wood_block", "--hold", "0"), ("--hold", "> 0")),
        (("--controller", "pd", "--sim", "--object", "wood_block", "--rate", "0"), ("--rate", "1..60 Hz")),
        (("--controller", "pd", "--sim", "--object", "wood_block", "--rate", "1e6"), ("--rate", "1..60 Hz")),
        (("--controller", "pd", "--sim", "--object", "wood_block", "--grasp-timeout", "nan"), ("--grasp-timeout",)),
        (("--controller", "pd", "--sim", "--object", "wood_block", "--hold", "1e300"), ("--hold",)),
        (("--controller", "pd", "--sim", "--object", "wood_block", "--approach-speed", "-1"),
         ("--approach-speed must be >= 0 mm/s",)),
        (("--controller", "pd", "--sim", "--object", "wood_block", "--approach-speed", "nan"),
         ("--approach-speed must be >= 0 mm/s",)),
    ],
)
def test_bad_requests_are_one_line_errors(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, args: tuple[str, ...],
    fragments: tuple[str, ...],
) -> None:
    monkeypatch.chdir(tmp_path)  # no gripkit.toml here
    code, _, err = run_in_process(capsys, "run-controller", *args)
    assert_one_line_error(code, err, *fragments)
    assert not list(tmp_path.glob("control-*.jsonl")), "refused before the run: no log"


def test_bad_weights_files_are_one_line_errors(
    capsys: pytest.CaptureFixture[str], weights: dict[str, Path], tmp_path: Path
) -> None:
    wrong_kind = ("run-controller", "--weights", str(weights["single"]), "--controller", "two-agent", *SIM)
    assert_one_line_error(*run_in_process(capsys, *wrong_kind)[::2], "needs two-agent weights", "holds single")
    learned_rate = ("run-controller", "--weights", str(weights["single"]), "--controller", "single", "--rate", "25")
    assert_one_line_error(*run_in_process(capsys, *learned_rate, *SIM)[::2], "--rate is for the baselines")
    missing = ("run-controller", "--weights", str(tmp_path / "nope.npz"), *SIM)
    assert_one_line_error(*run_in_process(capsys, *missing)[::2], "nope.npz", "does not exist")

    with np.load(weights["two-agent"], allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files}
    nan = dict(arrays, A_f=np.full(20, np.nan))
    small = dict(arrays, A_f=arrays["A_f"][:10], C_f=arrays["C_f"][:10], L_q=arrays["L_q"][:10, :10],
                 L_qc=arrays["L_qc"][:10, :10])
    misshapen = dict(arrays, L_q=arrays["L_q"][:5])
    for name, content, fragments in (
        ("nan", nan, ("'A_f'", "NaN")),
        ("small", small, ("'encoder_onnx'", "size 20", "M=10")),
        ("misshapen", misshapen, ("'L_q'", "shape (5, 20)")),
    ):
        path = tmp_path / f"{name}.npz"
        with open(path, "wb") as handle:
            np.savez(handle, **content)
        code, _, err = run_in_process(capsys, "run-controller", "--weights", str(path), *SIM)
        assert_one_line_error(code, err, str(path), *fragments)


def test_a_gripper_lost_mid_run_is_one_line_and_the_other_is_safe(
    capsys: pytest.CaptureFixture[str], weights: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log = tmp_path / "lost.jsonl"
    opened: list[Rig] = []
    real_build = sim_rig_module.build_sim_rig

    def cut_when_running(rig: Rig) -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if log.is_file() and log.read_text().count('"type":"tick"') >= 6:
                rig.simulation.emulators[1].go_silent()
                return
            time.sleep(0.001)

    def open_and_arm(*args: Any, **options: Any) -> Rig:
        rig = real_build(*args, **options)
        opened.append(rig)
        threading.Thread(target=cut_when_running, args=(rig,), daemon=True).start()
        return rig

    monkeypatch.setattr(sim_rig_module, "build_sim_rig", open_and_arm)
    code, _, err = run_in_process(
        capsys, "run-controller", "--weights", str(weights["two-agent"]), *SIM, "--hold", "5", "--log", str(log)
    )
    assert code == 3
    assert_one_line_error(code, err, "closed loop at tick", "agent 2 gripper", "failed after", "safe state")
    records = read_log(log)
    assert records[-1]["type"] == "error" and "agent 2 gripper" in records[-1]["message"]
    model = opened[0].simulation.emulators[0].model  # agent 1: stopped, or holding its grip
    assert model.command().rGTO == 0 or opened[0].grippers[0].status().object is ObjectState.CONTACT_CLOSING


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_stop_signal_from_outside_is_one_line_and_the_log_stays_valid(
    weights: dict[str, Path], tmp_path: Path, signum: int
) -> None:
    log = tmp_path / "stopped.jsonl"
    process = subprocess.Popen(
        [sys.executable, "-m", "gripkit.cli", "run-controller", "--weights", str(weights["two-agent"]), *SIM,
         "--hold", "600", "--log", str(log)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 60
    while not (log.is_file() and log.read_text().count('"type":"tick"') >= 20):
        assert process.poll() is None and time.monotonic() < deadline, "the run ended before it could be stopped"
        time.sleep(0.01)
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130
    cause = {signal.SIGINT: "stopped by the user (Ctrl-C)", signal.SIGTERM: "stopped by SIGTERM",
             signal.SIGHUP: "stopped by SIGHUP"}[signum]  # the signal it was, not always "Ctrl-C" (issue 19)
    assert_one_line_error(process.returncode, stderr, cause, "'hold' safe state")
    records = read_log(log)
    assert records[0]["type"] == "start" and records[-1]["type"] == "error"
    assert {r["type"] for r in records[1:-1]} <= {"tick", "event"}


def _weights_trained_with(serials: list[str], source: Path, out: Path) -> Path:
    from dataclasses import replace

    from gripkit.control.bundle.weights import load_weights, save_weights

    bundle = load_weights(source)
    save_weights(out, replace(bundle, model_card={**bundle.model_card, "sensor_serials": serials}))
    return out


def test_weights_trained_with_the_sensors_swapped_are_refused(weights: dict[str, Path], tmp_path: Path) -> None:
    swapped = _weights_trained_with(["SIM2-0002", "SIM1-0001"], weights["two-agent"], tmp_path / "swapped.npz")
    result = gripkit("run-controller", "--weights", str(swapped), *SIM, "--hold", "1", "--log",
                     str(tmp_path / "log.jsonl"))
    assert_one_line_error(result.returncode, result.stderr, "agent 1 = sensor SIM2-0002", "swap agent1 and agent2")


def test_weights_trained_on_other_sensors_warn_and_run(weights: dict[str, Path], tmp_path: Path) -> None:
    other = _weights_trained_with(["AAAA-AAAA", "BBBB-BBBB"], weights["two-agent"], tmp_path / "other.npz")
    result = gripkit("run-controller", "--weights", str(other), *SIM, "--hold", "1", "--json", "--log",
                     str(tmp_path / "log.jsonl"))
    assert result.returncode == 0, result.stderr
    assert "trained with sensors AAAA-AAAA, BBBB-BBBB; this rig has SIM1-0001, SIM2-0002" in result.stderr


def test_simulated_weights_on_a_real_rig_warn_then_open_the_rig(tmp_path: Path, capsys) -> None:
    """The warning was logged through the --log option's value (a parameter named like the module's logger):
    an internal error, exit 70, and weights trained in simulation could never be run on a real rig."""
    from gripkit.control.bundle.shipped import demo_weights_path

    rig_file = tmp_path / "none.toml"
    for log in ((), ("--log", tmp_path / "ticks.jsonl")):
        code, _, stderr = run_in_process(capsys, "run-controller", "--weights", demo_weights_path("two-agent"),
                                         "--rig", rig_file, "--hold", "1", *log)
        warning, error = stderr.strip().splitlines()
        assert warning.startswith("gripkit: warning: ") and "trained on simulated frames only" in warning
        assert error.startswith("gripkit: error: ") and str(rig_file) in error and "internal error" not in error
        assert code not in (0, 70) and not (tmp_path / "ticks.jsonl").exists()


def test_each_outcome_has_its_own_exit_code() -> None:
    from types import SimpleNamespace

    from gripkit.commands.control import RunExit, run_exit_code
    from gripkit.control.loop import Outcome

    def code(success: bool, ending: Outcome) -> RunExit:
        return run_exit_code(SimpleNamespace(success=success, ending=ending))

    assert code(True, Outcome.HELD) is RunExit.HELD and int(RunExit.HELD) == 0
    assert code(False, Outcome.HELD) is RunExit.DROPPED_DAMAGED_OR_SLIPPED  # the world dropped what the loop held
    assert code(False, Outcome.NO_STABLE_GRASP) is RunExit.NO_STABLE_GRASP
    assert code(False, Outcome.GRASP_LOST) is RunExit.GRASP_LOST
    assert code(False, Outcome.APPROACH_SAFE_MINIMUM) is code(False, Outcome.APPROACH_TIMED_OUT) is RunExit.NO_CONTACT
    assert len({int(c) for c in RunExit}) == len(RunExit) and not {int(c) for c in RunExit} & {1, 2, 3, 4, 5, 6, 130}


def test_a_failed_grasp_exits_non_zero_with_the_json_still_on_stdout(tmp_path: Path) -> None:
    result = gripkit("run-controller", "--controller", "pd", *SIM, "--grasp-timeout", "0.2", "--json")
    assert result.returncode == 10, result.stderr
    report = json.loads(result.stdout)
    assert report["outcome"] == "no stable grasp" and report["loop_outcome"].startswith("no stable grasp")
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gripkit: run-controller: no stable grasp: ")
    assert lines[0].endswith("(loop: no stable grasp within 0.2 s) (exit 10)")
