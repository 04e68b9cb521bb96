"""The simulated outcome does not depend on the clock mode: `--realtime` paces the same run to the wall."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from tests.test_cli_control import assert_one_line_error, read_log, run_in_process

WALL_ONLY = ("latency_ms", "clock", "wall_lag_max_ms", "log_path")
"""What a tick log records of this machine, its clock and the command line rather than of the simulated run."""


def without_wall(record: dict[str, Any]) -> dict[str, Any]:
    return {k: without_wall(v) if isinstance(v, dict) else v for k, v in record.items() if k not in WALL_ONLY}


def simulated_run(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The log without this machine's part: tick latencies, the clock, and the start record (the emulators'
    TCP ports)."""
    return [without_wall(r) for r in records if r.get("type") != "start"]


def run(capsys: pytest.CaptureFixture[str], log: Path, *extra: str) -> dict[str, Any]:
    code, out, err = run_in_process(capsys, "run-controller", "--sim", "-c", "pd", "--object", "banana",
                                    "--hold", "0.5", "--grasp-timeout", "2", "--log", log, "--json", *extra)
    assert code in (0, 10), err
    return json.loads(out)


def test_realtime_paces_the_same_simulated_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    free = run(capsys, tmp_path / "free.jsonl")
    paced = run(capsys, tmp_path / "paced.jsonl", "--realtime")
    free_log, paced_log = read_log(tmp_path / "free.jsonl"), read_log(tmp_path / "paced.jsonl")
    assert len(free_log) > 20
    assert simulated_run(free_log) == simulated_run(paced_log)  # tick for tick: openings, commands, frames, truth
    assert free["outcome"] == paced["outcome"] and free["ground_truth"] == paced["ground_truth"]
    # rates and missed ticks would only describe the simulated clock: not reported as measurements
    assert free["clock"] == "simulated" and paced["clock"] == "simulated, paced to the wall"
    assert free["missed_ticks"] is None and free["achieved_rate_hz"] is None
    assert paced["wall_lag_max_ms"] >= 0 and "wall_lag_max_ms" not in free
    assert free["latency_ms"]["control"]["median"] > 0  # the wall latency of a tick is this machine's: kept


def test_a_frame_latency_changes_what_the_controller_sees(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run(capsys, tmp_path / "now.jsonl")
    run(capsys, tmp_path / "late.jsonl", "--frame-latency-ms", "40")
    now, late = simulated_run(read_log(tmp_path / "now.jsonl")), simulated_run(read_log(tmp_path / "late.jsonl"))
    first_contact = [[r["tick"] for r in log if r.get("event") == "first_contact"] for log in (now, late)]
    assert first_contact[1] and min(first_contact[1]) > min(first_contact[0])  # it sees the touch later


@pytest.mark.parametrize(("args", "fragment"), [
    (("--frame-latency-ms", "40"), "--frame-latency-ms needs --sim"),
    (("--sim", "--object", "banana", "--frame-latency-ms", "-1"),
     "--frame-latency-ms must be a number in 0..400 ms, got -1.0"),
    (("--sim", "--object", "banana", "--frame-latency-ms", "nan"),
     "--frame-latency-ms must be a number in 0..400 ms, got nan"),
    (("--sim", "--object", "banana", "--frame-latency-ms", "500"),
     "--frame-latency-ms must be a number in 0..400 ms, got 500.0"),
])
def test_bad_frame_latency_is_one_line(
    capsys: pytest.CaptureFixture[str], args: tuple[str, ...], fragment: str
) -> None:
    code, _, err = run_in_process(capsys, "run-controller", "-c", "pd", *args)
    assert_one_line_error(code, err, fragment)


@pytest.mark.parametrize("value", ["-1", "nan", "500"])
def test_evaluate_refuses_a_bad_frame_latency_in_one_line(capsys: pytest.CaptureFixture[str], value: str) -> None:
    code, _, err = run_in_process(capsys, "evaluate", "--sim", "--runs", "1", "--frame-latency-ms", value)
    assert_one_line_error(code, err, f"--frame-latency-ms must be a number in 0..400 ms, got {float(value)}")
