"""`gripkit replay --plot` with matplotlib: the figure's data is the trial's, in PNG, PDF and SVG."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from gripkit.dataset import DatasetWriter, open_dataset
from gripkit.errors import UsageError
from gripkit.figures.trial import plot_trial, trial_figure, trial_series
from tests.dataset_builder import RIG, small_protocol, write_trial
from tests.figure_checks import check_figure, legend_texts
from tests.test_cli_control import run_in_process as run
from tests.test_letac_import import tree  # noqa: F401 - the fixture: a small LeTac-MPC tree

PAIRS = 4
MAGIC = {".png": b"\x89PNG\r\n\x1a\n", ".pdf": b"%PDF", ".svg": b"<svg"}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("trial_plot")
    writer = DatasetWriter.create(folder / "ds", rig=RIG, protocol=small_protocol(folder, pairs=PAIRS))
    write_trial(writer, "wood", seed=1)
    writer.close()
    return folder / "ds"


def frames_json(dataset: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((dataset / "trial_001").glob("sub_*/frames.json"))]


def lines_of(figure, axes_label: str) -> dict:
    (ax,) = [ax for ax in figure.axes if ax.get_label() == axes_label]
    return {line.get_label(): line for line in ax.get_lines()}


def lines_of_any(figure, axes_label: str) -> bool:
    return any(ax.get_label() == axes_label for ax in figure.axes)


def finite(values) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    return array[np.isfinite(array)]


def test_series_are_the_recorded_values_in_seconds_with_the_pauses_kept(dataset: Path) -> None:
    trial = open_dataset(dataset).trial("1")
    series = trial_series(trial)
    raw = [frame for sub in frames_json(dataset) for frame in sub["frames"]]
    stamps = np.array([f["sensor_timestamps_s"] for f in raw]).mean(axis=1)
    assert series.timed
    np.testing.assert_allclose(series.time_s, stamps - stamps[0])
    assert np.diff(series.time_s).max() > 9.0, "the 10 s between sub-trials is a gap, not squeezed out"
    np.testing.assert_allclose(series.opening_mm, [f["measured_opening_mm"] for f in raw])
    np.testing.assert_allclose(series.velocity_mm_s, [f["velocity_mm_s"] for f in raw])
    np.testing.assert_allclose(series.current_ma, [f["current_ma"] for f in raw])
    np.testing.assert_array_equal(series.slip, [f["slip"] for f in raw])
    np.testing.assert_allclose(series.target_mm, [f["target_mm"] for f in raw])  # each frame's, by the rule


def test_the_figure_draws_exactly_those_series(dataset: Path) -> None:
    trial = open_dataset(dataset).trial("1")
    series = trial_series(trial)
    figure = trial_figure(trial)
    openings = lines_of(figure, "openings")
    for agent in (1, 2):
        line = openings[f"agent {agent} opening"]
        np.testing.assert_allclose(finite(line.get_ydata()), series.opening_mm[:, agent - 1])
        np.testing.assert_allclose(finite(line.get_xdata()), series.time_s)
        assert np.isnan(line.get_ydata()).sum() == 3, "a break between each of the four sub-trials"
        np.testing.assert_allclose(finite(openings[f"agent {agent} target"].get_ydata()),
                                   series.target_mm[:, agent - 1])
        np.testing.assert_allclose(finite(lines_of(figure, "current")[f"agent {agent} current"].get_ydata()),
                                   series.current_ma[:, agent - 1])
    assert not series.velocity_mm_s.any() and not lines_of_any(figure, "velocity")  # 0 mm/s throughout: no panel
    assert figure._supxlabel.get_text() == "not drawn: velocity: 0 mm/s throughout"
    strip = {ax.get_label(): ax for ax in figure.axes if ax.get_label().startswith("frame ")}
    assert set(strip) == {f"frame {a} {n}" for a in (1, 2) for n in ("reference", "slip onset", "last")}
    reference = strip["frame 1 reference"].get_images()[0].get_array()
    np.testing.assert_array_equal(reference, trial.load_reference(1))
    last_sub = trial.sub_trials()[-1]
    np.testing.assert_array_equal(strip["frame 2 last"].get_images()[0].get_array(),
                                  last_sub.load_images(last_sub.frames[-1].index)[1])
    assert not series.slip.any()  # these trials record opening steps only: no slip frame to show
    assert [t.get_text() for t in strip["frame 1 slip onset"].texts] == ["no slip frame"]
    assert strip["frame 2 last"].get_title() == f"agent 2 · last frame\nsub-trial 4, frame " \
                                                f"{last_sub.frames[-1].index}, {series.time_s[-1]:.2f} s"
    check_figure(figure)


def test_a_trial_figure_passes_a_reviewers_checks(dataset: Path) -> None:
    """Agents named in legends and titles ("agent 1 opening", not "1 opening"), one colour per agent in every
    panel, units on every axis, no label printed over another, no file name in the title, thumbnails wide
    enough to see a gel's markers."""
    figure = trial_figure(open_dataset(dataset).trial("1"))
    check_figure(figure)
    assert "trial 1 · wood" in figure._suptitle.get_text()
    assert all(t.startswith(("agent 1", "agent 2")) for t in legend_texts(figure))


def test_a_panel_with_nothing_in_it_is_not_drawn_and_the_figure_says_so(tmp_path: Path, capsys) -> None:
    """The simulated rig reports no motor current: a flat 0 mA panel is left out, and named at the foot."""
    code, _, err = run(capsys, "collect", "--sim", "--material", "foam", "--trials", "1", "--seed", "2",
                       "--out", tmp_path / "ds", "-q")
    assert code == 0, err
    trial = open_dataset(tmp_path / "ds").trial("1")
    assert not any(c for sub in trial.sub_trials() for f in sub.frames for c in f.current_ma)
    figure = trial_figure(trial)
    assert [ax.get_label() for ax in figure.axes if not ax.get_label().startswith("frame ")] == ["openings",
                                                                                                "velocity"]
    assert figure._supxlabel.get_text() == "not drawn: current: 0 mA throughout"
    onset = next(ax for ax in figure.axes if ax.get_label() == "frame 1 slip onset").get_title()
    assert re.fullmatch(r"agent 1 · slip onset\nsub-trial 1, frame \d+, \d+\.\d\d s", onset), onset
    check_figure(figure)


def test_an_imported_one_sensor_trial_without_times_says_frame_not_at(tree: Path, tmp_path: Path) -> None:  # noqa: F811
    """A LeTac-MPC import: one sensor, no capture times, no current. Frames are named by number ("frame 2"),
    never "at 2.00" without a unit, and the empty current panel is left out."""
    from gripkit.collect.letac.importer import import_letac

    figure = trial_figure(open_dataset(import_letac(tree, tmp_path / "ds").out).trial(1))
    panels = [ax.get_label() for ax in figure.axes if not ax.get_label().startswith("frame ")]
    assert panels == ["openings"]  # no velocity, no current
    assert figure._supxlabel.get_text() == "not drawn: velocity: 0 mm/s throughout; current: not recorded"
    titles = [ax.get_title() for ax in figure.axes if ax.get_label().startswith("frame ")]
    assert len(titles) == 3 and not any(" at " in t or re.search(r"\d\.\d\d", t) for t in titles)
    assert titles[2] == "agent 1 · last frame\nsub-trial 1, frame 2"
    assert figure.axes[0].get_xlabel().startswith("frame (no capture times")
    check_figure(figure)


def test_sub_trial_labels_shorten_where_a_sub_trial_is_short() -> None:
    from gripkit.figures.trial import sub_trial_label

    assert sub_trial_label(2, 1, 0.25) == "sub-trial 2 · agent 1 active"
    assert sub_trial_label(2, 1, 0.1) == "2 · agent 1"
    assert sub_trial_label(2, 1, 0.02) == "2"


@pytest.mark.parametrize("suffix", [".png", ".pdf", ".svg"])
def test_each_format_is_written_by_its_extension(dataset: Path, tmp_path: Path, suffix: str) -> None:
    path = plot_trial(open_dataset(dataset).trial("1"), tmp_path / f"t{suffix}", predictions=None, rig_result=None)
    head = path.read_bytes()[:400]
    assert MAGIC[suffix] in (head[:8] if suffix != ".svg" else head)
    assert not list(tmp_path.glob(".*partial")), "no temporary file left behind"


def test_dpi_sets_the_png_size(dataset: Path, tmp_path: Path) -> None:
    trial = open_dataset(dataset).trial("1")
    for dpi, width in ((100, 1200), (50, 600)):
        data = plot_trial(trial, tmp_path / f"d{dpi}.png", dpi=dpi).read_bytes()
        assert int.from_bytes(data[16:20], "big") == width


def test_bad_plot_files_are_one_line_before_anything_runs(dataset: Path, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "old.png").write_bytes(b"keep")
    base = ("replay", "1", "--dataset", dataset, "--plot")
    cases = [
        ((*base, tmp_path / "t.jpg"), "must end in .png, .pdf or .svg"),
        ((*base, tmp_path / "no" / "t.png"), "does not exist"),
        ((*base, tmp_path / "old.png"), "already exists; pass --force"),
        ((*base, tmp_path / "t.png", "--dpi", "5"), "--dpi must be a whole number in 20..1200 dpi, got 5"),
    ]
    for args, needle in cases:
        code, _, err = run(capsys, *args)
        assert code == 2 and err.count("\n") == 1 and needle in err, err
    assert (tmp_path / "old.png").read_bytes() == b"keep"
    with pytest.raises(UsageError, match="must end in"):
        plot_trial(open_dataset(dataset).trial("1"), tmp_path / "t.gif")


def test_replay_plot_writes_svg_with_force(dataset: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "t.svg"
    target.write_text("old")
    code, out, err = run(capsys, "replay", "1", "--dataset", dataset, "--plot", target, "--force", "--dpi", "72")
    assert code == 0, err
    assert "<svg" in target.read_text()[:400] and f"plot written to {target}" in out


def test_missing_matplotlib_is_one_line_naming_the_extra(dataset: Path, tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    code, _, err = run(capsys, "replay", "1", "--dataset", dataset, "--plot", tmp_path / "t.png")
    assert code == 2 and err.count("\n") == 1
    assert "pip install 'gripkit[plot]'" in err
    assert not (tmp_path / "t.png").exists()
