"""`gripkit evaluate --sim` as a user runs it, and the worker pool under a crash and Ctrl-C.

Runs are the real thing (spawned worker processes, each building a simulated rig and running the closed loop)
kept short: one object, short holds and time-outs. The refusals call the CLI's entry point in this process.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from gripkit.cli import main
from gripkit.control.bundle.demo_weights import init_weights
from gripkit.control.bundle.weights import save_weights
from gripkit.evaluate.judge import Outcome
from gripkit.evaluate.plan import Settings, make_specs, run_seed
from gripkit.evaluate.pool import run_all
from gripkit.sim.variation import ALL_PARTS

SHORT = ("--hold", "1", "--grasp-timeout", "2")


def run_cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    try:
        main(["evaluate", *args])
        code = 0
    except SystemExit as exited:
        code = int(exited.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, stderr: str, *fragments: str) -> None:
    lines = stderr.strip().splitlines()
    assert code != 0 and len(lines) == 1 and lines[0].startswith("gripkit: error: "), stderr
    assert "Traceback" not in stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


@pytest.fixture(scope="module")
def weights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("weights")
    paths = {kind: folder / f"{kind}.npz" for kind in ("two-agent", "single")}
    for kind, path in paths.items():
        save_weights(path, init_weights(kind))
    return paths


def test_evaluate_writes_the_table_the_traces_and_the_whole_result(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, weights: dict[str, Path]
) -> None:
    md, png = tmp_path / "table3.md", tmp_path / "fig4.png"
    code, out, err = run_cli(
        capsys, "--sim", "--objects", "pvc_pipe", "--controllers", "two-agent,pd", "--runs", "2", "--jobs", "2",
        "--weights", str(weights["two-agent"]), *SHORT, "--markdown", str(md), "--traces", str(png), "--json",
    )
    assert code == 0, err
    assert "demo" not in err, "weights were given: no demo note"
    report = json.loads(out)
    assert report["settings"]["weights"] == {"two-agent": str(weights["two-agent"])}
    assert report["finished_runs"] == report["planned_runs"] == 4 and not report["interrupted"]
    runs = report["runs"]
    assert sorted((r["controller"], r["index"]) for r in runs) == [("pd", 0), ("pd", 1), ("two-agent", 0),
                                                                    ("two-agent", 1)]
    outcomes = {o.value for o in Outcome}
    for run in runs:
        assert run["object_name"] == "pvc_pipe" and run["outcome"] in outcomes and run["reason"]
        assert run["seed"] == run_seed(0, "pvc_pipe", run["index"]), "the same draw for every controller"
        assert run["variation"]["seed"] == run["seed"] and run["variation"]["parts"] == sorted(
            p.value for p in ALL_PARTS)
        trace = run["trace"]
        assert len(trace["time_s"]) == len(trace["opening_1_mm"]) == len(trace["opening_2_mm"]) > 3
        assert trace["handover_s"] is not None and trace["handover_s"] > 0  # after the approach
        if run["outcome"] == "success":
            assert run["time_to_stable_grasp_s"] is not None and run["held_s"] >= 0.5
    pairs = {(r["index"], r["controller"]): r["variation"] for r in runs}
    assert pairs[(0, "pd")] == pairs[(0, "two-agent")] and pairs[(0, "pd")] != pairs[(1, "pd")]
    cells = {(c["object"], c["controller"]): c for c in report["cells"]}
    assert cells[("pvc_pipe", "pd")]["runs"] == 2 and cells[("pvc_pipe", "pd")]["paper_successes"] == 6
    text = md.read_text()
    assert "| object | two-agent MPC | PD (contact area) |" in text and "| pvc_pipe |" in text
    assert "(10/10)" in text and "(6/10)" in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # the same again refuses to overwrite, then --force does
    code, _, err = run_cli(capsys, "--sim", "--objects", "pvc_pipe", "--runs", "1", "--markdown", str(md))
    assert_one_line_error(code, err, str(md), "exists", "--force")


def test_the_table_in_the_terminal_and_the_demo_weights_note(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cli(capsys, "--sim", "--objects", "coffee_bean_bag", "--controllers", "single", "--runs",
                             "1", "--jobs", "1", "--vary", "none", *SHORT)
    assert code == 0
    assert err.strip().splitlines() == ["gripkit: note: no weights given: single runs the shipped demo weights "
                                        "(trained on simulated frames by scripts/build_demo_weights.py; they will "
                                        "not transfer to a real Mini)"]
    assert "single-agent MPC" in out and "coffee_bean_bag" in out and "(7/10)" in out


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (("--objects", "bananna"), ("unknown object 'bananna'", "did you mean banana", "valid objects")),
        (("--objects", "anvil"), ("unknown object 'anvil' in objects.toml (valid objects: banana,",)),
        (("--controllers", "pid"), ("unknown controller 'pid'", "did you mean pd")),
        (("--controllers", "two-agents,pd"), ("unknown controller 'two-agents'", "two-agent")),
        (("--controllers", ","), ("no controllers given (--controllers); valid controllers: two-agent, single,",)),
        (("--controllers", "pd,pd"), ("the controllers given (--controllers) name one controller twice: pd,pd",)),
        (("--runs", "0"), ("--runs must be a whole number in 1..1000, got 0",)),
        (("--jobs", "0"), ("--jobs must be a whole number in 1..256, got 0",)),
        (("--vary", "colour"), ("the varied parts (--vary) 'colour' are not all, none or a list of",)),
        (("--hold", "0"), ("--hold",)),
    ],
)
def test_bad_input_is_one_line(capsys: pytest.CaptureFixture[str], args: tuple[str, ...], fragments) -> None:
    code, out, err = run_cli(capsys, "--sim", *args)
    assert_one_line_error(code, err, *fragments)
    assert out == ""


def test_weights_of_the_wrong_kind_are_refused(capsys: pytest.CaptureFixture[str], weights: dict[str, Path]) -> None:
    code, _, err = run_cli(capsys, "--sim", "--controllers", "two-agent", "--weights", str(weights["single"]))
    assert_one_line_error(code, err, "--weights", "holds single weights", "needs two-agent", "--single-weights")
    code, _, err = run_cli(capsys, "--sim", "--controllers", "single", "--single-weights", str(weights["two-agent"]))
    assert_one_line_error(code, err, "--single-weights", "holds two-agent weights", "needs single")
    code, _, err = run_cli(capsys, "--sim", "--weights", str(weights["two-agent"].with_name("missing.npz")))
    assert_one_line_error(code, err, "missing.npz")


def test_output_files_are_checked_before_anything_runs(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, _, err = run_cli(capsys, "--sim", "--markdown", str(tmp_path / "no" / "such" / "t.md"))
    assert_one_line_error(code, err, "folder", "does not exist")
    code, _, err = run_cli(capsys, "--sim", "--traces", str(tmp_path / "fig4.jpg"))
    assert_one_line_error(code, err, "--traces must be a .png")
    code, _, err = run_cli(capsys, "--objects", "wood", "--traces", str(tmp_path / "fig4.jpg"))  # --sim is implied
    assert_one_line_error(code, err, "--traces must be a .png")
    assert not list(tmp_path.iterdir())


def test_a_material_names_its_object(capsys: pytest.CaptureFixture[str]) -> None:
    """`wood` is the material whose object is `wood_block`: accepted (said with -v); an unknown name lists both."""
    from gripkit.commands._names import object_name

    assert object_name("wood") == "wood_block" and object_name("banana") == "banana"
    code, _, err = run_cli(capsys, "--objects", "woood")
    assert_one_line_error(code, err, "unknown object 'woood'", "wood_block")


def specs(runs: int, hold: str = "1") -> list:
    settings = Settings(objects=("pvc_pipe",), controllers=("pd",), runs=runs, seed=3, parts=ALL_PARTS,
                        hold_s=float(hold), grasp_timeout_s=2.0, jobs=1, weights={})
    return make_specs(settings)


def test_a_run_whose_process_dies_is_that_runs_failure_and_the_others_go_on() -> None:
    killed: list[int] = []

    def kill_the_first_worker() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            for child in multiprocessing.active_children():
                if child.name.startswith(("SpawnProcess", "Process")) and child.pid:
                    os.kill(child.pid, signal.SIGKILL)
                    killed.append(child.pid)
                    return
            time.sleep(0.01)

    killer = threading.Thread(target=kill_the_first_worker)
    killer.start()
    batch = run_all(specs(3), jobs=1)
    killer.join()
    assert killed and not batch.interrupted
    assert [r.spec.index for r in batch.results] == [0, 1, 2], "every run has a result, in order"
    first, *others = batch.results
    assert first.outcome is Outcome.CRASHED
    assert first.reason == f"the run's process died (exit code {-signal.SIGKILL})"
    assert all(r.outcome is not Outcome.CRASHED and r.reason for r in others), "a new worker ran the rest"


def test_ctrl_c_keeps_what_finished() -> None:
    seen = []

    def interrupt_after_the_first(result) -> None:
        seen.append(result)
        if len(seen) == 1:
            os.kill(os.getpid(), signal.SIGINT)

    batch = run_all(specs(6), jobs=1, on_result=interrupt_after_the_first)
    assert batch.interrupted
    assert 1 <= len(batch.results) < 6 and batch.results[0] is seen[0]
    assert not multiprocessing.active_children(), "the workers were ended"


# SIGTERM takes the same path (its name in the line: tests/test_guard.py); two signals keep CI in its 15 minutes
@pytest.mark.parametrize(("signum", "cause"), [(signal.SIGINT, "stopped by the user (Ctrl-C)"),
                                               (signal.SIGHUP, "stopped by SIGHUP (the terminal closed)")],
                         ids=["INT", "HUP"])
def test_a_stop_signal_to_the_process_group_writes_what_finished_and_exits_130(tmp_path: Path, signum: int,
                                                                                cause: str) -> None:
    """Sent to the whole process group, as a terminal (Ctrl-C, a closed window) or a job scheduler sends it: the
    workers leave it to the parent, which ends them, writes the partial table and says so in one line."""
    md = tmp_path / "partial.md"
    process = subprocess.Popen(
        [sys.executable, "-m", "gripkit.cli", "evaluate", "--sim", "--objects", "pvc_pipe", "--controllers", "pd",
         "--runs", "40", "--jobs", "2", *SHORT, "--markdown", str(md)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    time.sleep(8)  # the workers start (about 3 s) and run some of the short runs
    os.killpg(process.pid, signum)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    lines = err.strip().splitlines()
    assert lines == [lines[-1]], err  # one line: no worker's traceback, no BrokenPipeError
    assert lines[-1].startswith(f"gripkit: error: interrupted: {cause}; ")
    assert "of 40 runs finished and were kept" in lines[-1] and f"written to {md}" in lines[-1]
    assert "## Table III on the simulated rig" in md.read_text()
    assert "pvc_pipe" in out  # the table of what finished
    deadline = time.monotonic() + 10  # multiprocessing's helper processes see the parent gone within moments
    while _alive_in_group(process.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _alive_in_group(process.pid) == [], "no worker outlived it"


def _alive_in_group(pgid: int) -> list[str]:
    """The processes of a process group still running (zombies, dead but not yet reaped, do not count)."""
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # it ended as we looked
        if int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(stat.parent.name)
    return alive


def test_logs_are_one_per_run_named_and_plottable(tmp_path: Path) -> None:
    """`--logs DIR` writes each run's tick log (object-controller-run.jsonl), ending in the world's verdict, which
    `gripkit plot` reads; an earlier evaluation's logs are overwritten only with --force; the files are named."""
    from gripkit.control.loop.run_log import read_run_log
    from tests.test_collect_sim import gripkit

    logs = tmp_path / "logs"
    args = ("evaluate", "--sim", "--objects", "banana", "--controllers", "pd", "--runs", "2", "--hold", "1",
            "--grasp-timeout", "4", "--logs", str(logs), "--json")
    made = gripkit(*args, timeout=300)
    assert made.returncode == 0, made.stderr
    assert sorted(p.name for p in logs.iterdir()) == ["banana-pd-000.jsonl", "banana-pd-001.jsonl"]
    assert f"wrote 2 tick logs into {logs}" in made.stderr
    runs = json.loads(made.stdout)["runs"]
    for run in runs:
        log = read_run_log(logs / f"banana-pd-{run['index']:03d}.jsonl")
        assert log.last is not None and log.last["verdict"]["outcome"] == run["outcome"]
        assert log.start["seed"] == run["seed"] and log.start["sim_object"] == "banana"
    again = gripkit(*args)
    assert again.returncode == 2 and "already holds banana-pd-000.jsonl and 1 more; pass --force" in again.stderr
    assert gripkit("evaluate", "--sim", "--objects", "banana", "--logs", str(logs / "x" / "y")).returncode == 2
