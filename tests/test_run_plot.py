"""`gripkit plot RUN.jsonl`: the tick log read back, drawn as logged, and every bad log refused in one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gripkit.control.loop.run_log import read_run_log
from gripkit.figures.run import run_figure, run_series
from tests.figure_checks import check_figure, check_title, legend_texts
from tests.test_cli_control import run_in_process as run


def tick(n: int, t: float, phase: str, opening: float, *, plan: bool = True, truth: bool = True) -> dict:
    return {
        "type": "tick", "tick": n, "phase": phase, "planned_s": t, "start_s": t, "latency_ms": {}, "frames": [],
        "openings_mm": [opening, opening + 1], "velocities_mm_s": [-1.0 * n, -2.0 * n],
        "plan_mm": [[opening, opening - 0.5], [opening + 1, opening + 0.25]] if plan else None,
        "targets_mm": [opening, opening + 1], "commands_mm": [opening - 0.1, None], "speeds_mm_s": [20, 20],
        "status": [{"opening_mm": opening + 0.01, "current_ma": 100.0 + n}, {"opening_mm": opening + 1.01,
                                                                             "current_ma": None}],
        "contact_px": [10 * n, 20 * n], "contact": [True, True],
        "truth": {"held": True, "dropped": False, "damaged": False,
                  "agents": [{"slip_mm": 0.01 * n, "normal_force_n": 1.0 * n}, {"slip_mm": 0.0, "normal_force_n": 2.0}]}
        if truth else None,
    }


def write_log(path: Path, records: list[dict], tail: str = "") -> Path:
    path.write_text("".join(json.dumps(r) + "\n" for r in records) + tail)
    return path


START = {"type": "start", "controller": "pd", "clock_start_s": 5.0, "criteria": {"contact_min_px": 300,
                                                                                 "approach_contact_px": 100}}
TICKS = [tick(0, 5.0, "approach", 40.0, plan=False), tick(1, 5.04, "approach", 39.0, plan=False),
         tick(2, 5.14, "grasp", 38.0), tick(3, 5.24, "hold", 37.5)]
EVENTS = [{"type": "event", "event": "first_contact", "tick": 1, "agent": 1},
          {"type": "event", "event": "stable_grasp", "tick": 3}]
END = {"type": "end", "result": {"ending": "held"}}


def test_series_are_the_logged_values(tmp_path: Path) -> None:
    log = read_run_log(write_log(tmp_path / "run.jsonl", [START, TICKS[0], TICKS[1], EVENTS[0], *TICKS[2:],
                                                          EVENTS[1], END]))
    series = run_series(log)
    np.testing.assert_allclose(series.time_s, [0.0, 0.04, 0.14, 0.24])
    assert series.phase == ["approach", "approach", "grasp", "hold"]
    np.testing.assert_allclose(series.opening_mm[:, 0], [t["status"][0]["opening_mm"] for t in TICKS])
    np.testing.assert_allclose(series.command_mm[:, 0], [t["commands_mm"][0] for t in TICKS])
    assert np.isnan(series.command_mm[:, 1]).all(), "a gripper stopped at contact has no command"
    np.testing.assert_allclose(series.predicted_mm[2:], [[37.5, 38.25], [37.0, 37.75]])
    assert np.isnan(series.predicted_mm[:2]).all(), "no plan in the approach"
    np.testing.assert_allclose(series.contact_px, [t["contact_px"] for t in TICKS])
    np.testing.assert_allclose(series.slip_mm[:, 0], [0.0, 0.01, 0.02, 0.03])
    assert series.events == [(pytest.approx(0.04), "first contact 1"), (pytest.approx(0.24), "stable grasp")]
    assert series.thresholds_px == {"contact": 300, "first touch": 100}
    assert log.outcome == "held"


def test_the_figure_draws_those_series_and_a_real_rig_has_no_truth_panels(tmp_path: Path) -> None:
    log = read_run_log(write_log(tmp_path / "run.jsonl", [START, *TICKS, END]))
    figure = run_figure(log)
    axes = {ax.get_label(): ax for ax in figure.axes}
    assert list(axes) == ["openings", "velocity", "contact", "current", "slip", "force"]
    lines = {line.get_label(): line for line in axes["openings"].get_lines()}
    np.testing.assert_allclose(lines["agent 2 opening"].get_ydata(), [t["status"][1]["opening_mm"] for t in TICKS])
    np.testing.assert_allclose(lines["agent 1 command"].get_ydata(), [t["commands_mm"][0] for t in TICKS])
    np.testing.assert_allclose(lines["agent 2 planned (end of horizon)"].get_ydata()[2:], [38.25, 37.75])
    force = {line.get_label(): line for line in axes["force"].get_lines()}
    np.testing.assert_allclose(force["agent 1 force"].get_ydata(), [0, 1, 2, 3])
    check_figure(figure)
    real = read_run_log(write_log(tmp_path / "real.jsonl", [START, *[{**t, "truth": None} for t in TICKS], END]))
    assert [ax.get_label() for ax in run_figure(real).axes] == ["openings", "velocity", "contact", "current"]


def test_a_pd_run_has_no_predicted_line_and_a_flat_panel_is_left_out(tmp_path: Path) -> None:
    """PD plans nothing: its figure listed "1 predicted" lines it did not have. A world that never slipped gives
    a panel of zeros: left out, and named at the foot."""
    pd = [{**t, "plan_mm": None, "truth": {**t["truth"], "agents": [{"slip_mm": 0.0, "normal_force_n": 1.0 * k},
                                                                     {"slip_mm": 0.0, "normal_force_n": 2.0}]}}
          for k, t in enumerate(TICKS)]
    figure = run_figure(read_run_log(write_log(tmp_path / "pd.jsonl", [START, *pd, END])))
    axes = {ax.get_label(): ax for ax in figure.axes}
    assert list(axes) == ["openings", "velocity", "contact", "current", "force"]
    assert not any("planned" in line.get_label() or "predicted" in line.get_label()
                   for line in axes["openings"].get_lines())
    assert not any("planned" in text or "predicted" in text for text in legend_texts(figure))
    assert figure._supxlabel.get_text() == "not drawn: true slip: 0 mm throughout"
    check_figure(figure)


def test_events_close_together_share_one_numbered_mark_whose_key_names_them(tmp_path: Path) -> None:
    """Rotated labels of events a tick apart printed over each other; now each group of close events is one
    number over the openings, and the legend says what it was and when."""
    events = [{"type": "event", "event": "first_contact", "tick": 1, "agent": 1},
              {"type": "event", "event": "first_contact", "tick": 1, "agent": 2},
              {"type": "event", "event": "approach_done", "tick": 1},
              {"type": "event", "event": "stable_grasp", "tick": 3}]
    figure = run_figure(read_run_log(write_log(tmp_path / "run.jsonl", [START, *TICKS, *events, END])))
    top = next(ax for ax in figure.axes if ax.get_label() == "openings")
    assert [t.get_text() for t in top.texts] == ["1", "2"]
    assert "event 1 at 0.04 s: first contact (agents 1, 2); approach done" in legend_texts(figure)
    assert "event 2 at 0.24 s: stable grasp" in legend_texts(figure)
    check_figure(figure)
    assert check_title(figure) == "pd controller · held"  # no file name


def test_plot_of_a_real_run_in_three_formats(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "run.jsonl"
    result = subprocess.run(
        [sys.executable, "-m", "gripkit.cli", "run-controller", "--sim", "--object", "banana", "--controller", "pd",
         "--hold", "1", "--log", str(log)], capture_output=True, text=True, timeout=180,
    )
    assert log.exists() and json.loads(log.read_text().splitlines()[-1])["type"] in ("end", "error"), result.stderr
    for suffix, magic in ((".png", b"\x89PNG"), (".pdf", b"%PDF"), (".svg", b"<svg")):
        code, out, err = run(capsys, "plot", log, "--out", tmp_path / f"run{suffix}", "--dpi", "60")
        assert code == 0, err
        assert magic in (tmp_path / f"run{suffix}").read_bytes()[:400] and "written to" in out
    ticks = [json.loads(line) for line in log.read_text().splitlines() if '"type":"tick"' in line]
    series = run_series(read_run_log(log))
    np.testing.assert_allclose(series.contact_px, [t["contact_px"] for t in ticks])


def test_bad_input_is_one_line_each(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = write_log(tmp_path / "good.jsonl", [START, *TICKS, END])
    (tmp_path / "old.png").write_bytes(b"keep")
    cut = good.read_text()
    cases = {
        "not a log": (write_log(tmp_path / "other.jsonl", [{"type": "epoch", "loss": 1.0}]),
                      "is not a gripkit tick log"),
        "not JSON": (write_log(tmp_path / "text.jsonl", [], "hello\n"), "is not a gripkit tick log"),
        "empty": (write_log(tmp_path / "empty.jsonl", []), "is not a gripkit tick log"),
        "cut mid-line": (write_log(tmp_path / "cut.jsonl", [], cut[: cut.rindex("\n", 0, -1) - 30]),
                         "is truncated: its last line"),
        "no end record": (write_log(tmp_path / "killed.jsonl", [START, *TICKS]), "is truncated: it stops after tick 3"),
        "no ticks": (write_log(tmp_path / "noticks.jsonl", [START, END]), "has no tick records"),
        "bad tick": (write_log(tmp_path / "badtick.jsonl", [START, {"type": "tick", "tick": 0}, END]),
                     "tick record without"),
        "missing": (tmp_path / "missing.jsonl", "does not exist"),
    }
    for name, (path, needle) in cases.items():
        code, _, err = run(capsys, "plot", path, "--out", tmp_path / f"{name}.png")
        assert code == 2 and err.count("\n") == 1 and needle in err, (name, err)
        assert not (tmp_path / f"{name}.png").exists()
    outputs = [(tmp_path / "p.jpg", "must end in .png, .pdf or .svg"), (tmp_path / "no" / "p.png", "does not exist"),
               (tmp_path / "old.png", "already exists; pass --force")]
    for out, needle in outputs:
        code, _, err = run(capsys, "plot", good, "--out", out)
        assert code == 2 and err.count("\n") == 1 and needle in err, err
    assert (tmp_path / "old.png").read_bytes() == b"keep"


def test_partial_plots_a_killed_run_up_to_its_last_tick(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    killed = write_log(tmp_path / "killed.jsonl", [START, *TICKS], '{"type":"tick","tick":4,"pha')
    code, out, err = run(capsys, "plot", killed, "--out", tmp_path / "k.png", "--partial")
    assert code == 0, err
    assert "4 ticks" in out and "without an end record" in out
