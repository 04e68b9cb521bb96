"""The figure of one recorded trial (`gripkit replay --plot`): what the lab looks at to judge a trial.

Both grippers on one time axis in seconds, from the sensors' capture times, so the pauses between sub-trials
(the return, the roles swapping) show as gaps rather than being squeezed out; each frame's target (the label),
the slip frames shaded, the controller's predicted target and its error, velocities and motor currents, the
replay on a rig where there was one, and beside them each sensor's reference, slip-onset and last frame.

`trial_series` holds every plotted number and `trial_figure` draws exactly those, so tests compare the figure
with the trial, not pixels. matplotlib is imported by `gripkit.figures` only when a figure is drawn.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .figures import DEFAULT_DPI, new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .collect.dataset import Trial
    from .replay import RigReplayResult, TrialFrame, TrialPredictions

UNTIMED_GAP_FRAMES = 3
"""Without capture times (an imported dataset) frames are placed by index, sub-trials this many apart."""
COLOURS = {1: "tab:blue", 2: "tab:orange"}
PREDICTION_COLOURS = {1: "tab:cyan", 2: "tab:red"}
RIG_COLOURS = {1: "tab:purple", 2: "tab:brown"}


@dataclass(frozen=True)
class TrialSeries:
    """Every number the figure draws, per frame in recording order; (F, A) arrays in the dataset's agent order."""

    agents: tuple[int, ...]
    time_s: np.ndarray
    """(F,) seconds since the first frame (mean of the sensors' capture times), or positions when `timed` is false."""
    timed: bool
    sub_trial: np.ndarray
    """(F,) the sub-trial index of each frame."""
    active_agent: dict[int, int | None]
    """Sub-trial index -> its active agent."""
    opening_mm: np.ndarray
    target_mm: np.ndarray
    """Each frame's target by the dataset's rule (NaN where a sub-trial has none)."""
    slip: np.ndarray
    velocity_mm_s: np.ndarray
    current_ma: np.ndarray
    predicted_mm: np.ndarray | None = None
    prediction_error_mm: np.ndarray | None = None
    rig_opening_mm: np.ndarray | None = None
    rig_difference_mm: np.ndarray | None = None


def trial_series(
    trial: Trial, predictions: TrialPredictions | None = None, rig_result: RigReplayResult | None = None
) -> TrialSeries:
    from .replay import frame_targets_mm, trial_frames

    frames = trial_frames(trial)
    agents = tuple(range(1, trial.dataset.agents + 1))
    subs = list(dict.fromkeys(f.sub for f in frames))
    per_agent = lambda key: np.array([getattr(f.record, key) for f in frames], dtype=float).reshape(-1, len(agents))  # noqa: E731
    targets = np.concatenate([frame_targets_mm(s) for s in subs]) if subs else np.zeros((0, len(agents)))
    time_s, timed = _times(frames, per_agent("sensor_timestamps_s"))
    rig_opening = rig_difference = None
    if rig_result is not None:
        by_frame = {(r.sub_trial, r.frame): r for r in rig_result.frames}
        rows = [by_frame.get((f.sub.index, f.record.index)) for f in frames]
        rig_opening = np.array([r.opening_mm if r else (np.nan, np.nan) for r in rows], dtype=float).reshape(-1, 2)
        rig_difference = np.array([r.opening_error_mm if r else (np.nan, np.nan) for r in rows], dtype=float)
        rig_difference = rig_difference.reshape(-1, 2)
    return TrialSeries(
        agents=agents,
        time_s=time_s,
        timed=timed,
        sub_trial=np.array([f.sub.index for f in frames], dtype=int),
        active_agent={s.index: s.active_agent for s in subs},
        opening_mm=per_agent("measured_opening_mm"),
        target_mm=targets,
        slip=np.array([f.record.slip for f in frames], dtype=bool).reshape(-1, len(agents)),
        velocity_mm_s=per_agent("velocity_mm_s"),
        current_ma=per_agent("current_ma"),
        predicted_mm=None if predictions is None else predictions.target_mm,
        prediction_error_mm=None if predictions is None else predictions.error_mm,
        rig_opening_mm=rig_opening,
        rig_difference_mm=rig_difference,
    )


def _times(frames: list[TrialFrame], stamps: np.ndarray) -> tuple[np.ndarray, bool]:
    """Capture times from the first frame when every frame has one; else frame positions with gaps."""
    if len(frames) and np.isfinite(stamps).any(axis=1).all():
        mean = np.nanmean(stamps, axis=1)
        return mean - mean[0], True
    positions, position, previous = [], 0, None
    for f in frames:
        if previous is not None:
            position += 1 if f.sub is previous else 1 + UNTIMED_GAP_FRAMES
        positions.append(position)
        previous = f.sub
    return np.array(positions, dtype=float), False


def plot_trial(
    trial: Trial,
    path: Path,
    *,
    predictions: TrialPredictions | None = None,
    rig_result: RigReplayResult | None = None,
    dpi: int = DEFAULT_DPI,
) -> Path:
    """Draw the trial (as `trial_figure`) to `path`: .png, .pdf or .svg by its extension."""
    return save_figure(trial_figure(trial, predictions=predictions, rig_result=rig_result), path, dpi=dpi)


def trial_figure(
    trial: Trial, *, predictions: TrialPredictions | None = None, rig_result: RigReplayResult | None = None
) -> Figure:
    """The figure of `trial_series`; each axes is labelled ("openings", "velocity", "current", "error",
    "rig", "frame 1 reference" ...) and each line carries its series' name, so callers can find them."""
    series = trial_series(trial, predictions, rig_result)
    extras = [name for name, data in (("error", series.prediction_error_mm), ("rig", series.rig_difference_mm))
              if data is not None]
    figure = new_figure(12.0, 4.8 + 2.0 * len(extras))
    columns = figure.add_gridspec(1, 2, width_ratios=(2.6, 1.0))
    ratios = (2.2, 1.0, 1.0, *([1.2] * len(extras)))
    left = columns[0].subgridspec(len(ratios), 1, height_ratios=ratios)
    axes = [figure.add_subplot(left[0])]
    axes += [figure.add_subplot(left[k], sharex=axes[0]) for k in range(1, len(ratios))]
    title = f"{trial.name}  {trial.material}"
    if predictions is not None:
        title += f"  ({predictions.kind} controller {Path(predictions.weights).name})"
    figure.suptitle(title, x=0.01, ha="left", fontsize=11)
    _openings(axes[0], series)
    _per_agent(axes[1], series, series.velocity_mm_s, "velocity", "velocity (mm/s)")
    _per_agent(axes[2], series, series.current_ma, "current", "current (mA)")
    for ax, name in zip(axes[3:], extras, strict=True):
        if name == "error":
            _per_agent(ax, series, series.prediction_error_mm, "error", "predicted − label (mm)", PREDICTION_COLOURS)
        else:
            _per_agent(ax, series, series.rig_difference_mm, "rig", "rig − recording (mm)", RIG_COLOURS, (1, 2))
    for ax in axes:
        _sub_trial_marks(ax, series, labelled=ax is axes[0])
        ax.grid(True, color="0.9")
        if ax is not axes[-1]:
            ax.tick_params(labelbottom=False)
    axes[-1].set_xlabel("time (s)" if series.timed else "frame (no capture times; sub-trials set apart)")
    _frame_strip(figure, columns[1], trial, series)
    return figure


def with_breaks(series: TrialSeries, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x and y with a NaN between sub-trials, so a line never bridges the pause between two of them."""
    if len(values) == 0:
        return series.time_s.astype(float), np.asarray(values, dtype=float)
    cuts = np.flatnonzero(np.diff(series.sub_trial) != 0) + 1
    return np.insert(series.time_s.astype(float), cuts, np.nan), np.insert(np.asarray(values, float), cuts, np.nan)


def _openings(ax: Axes, series: TrialSeries) -> None:
    ax.set_label("openings")
    for agent in series.agents:
        i, colour = agent - 1, COLOURS[agent]
        ax.plot(*with_breaks(series, series.opening_mm[:, i]), color=colour, lw=1.6, label=f"{agent} opening")
        ax.plot(*with_breaks(series, series.target_mm[:, i]), color=colour, lw=1.0, ls="--", label=f"{agent} target")
        if series.predicted_mm is not None:
            ax.plot(*with_breaks(series, series.predicted_mm[:, i]), color=PREDICTION_COLOURS[agent], lw=1.0,
                    ls=":", label=f"{agent} predicted")
        for first, last in _runs(series.slip[:, i]):
            ax.axvspan(*_span(series, first, last), color=colour, alpha=0.18, lw=0,
                       label=f"{agent} slip" if first == _runs(series.slip[:, i])[0][0] else "_nolegend_")
    if series.rig_opening_mm is not None:
        for agent in (1, 2):
            ax.plot(*with_breaks(series, series.rig_opening_mm[:, agent - 1]), color=RIG_COLOURS[agent], lw=1.0,
                    ls="-.", label=f"{agent} on rig")
    ax.set_ylabel("opening (mm)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False)


def _per_agent(ax: Axes, series: TrialSeries, values: np.ndarray, name: str, y_label: str,
               colours: dict[int, str] = COLOURS, agents: tuple[int, ...] | None = None) -> None:
    ax.set_label(name)
    agents = agents or series.agents
    for agent in agents:
        ax.plot(*with_breaks(series, values[:, agent - 1]), color=colours[agent], lw=1.2, label=f"{agent} {name}")
    if not np.isfinite(values).any():
        ax.text(0.5, 0.5, "not recorded", transform=ax.transAxes, ha="center", va="center", color="0.5")
    elif name in ("error", "rig"):
        ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_ylabel(y_label, fontsize=8)


def _sub_trial_marks(ax: Axes, series: TrialSeries, *, labelled: bool) -> None:
    """A dotted line where each sub-trial starts; on the top panel, which sub-trial and who was active."""
    starts = [0, *(np.flatnonzero(np.diff(series.sub_trial) != 0) + 1)] if len(series.sub_trial) else []
    for k in starts:
        x = series.time_s[k]
        ax.axvline(x, color="0.55", lw=0.8, ls=":")
        if labelled:
            index = int(series.sub_trial[k])
            active = series.active_agent.get(index)
            text = f"sub {index}" + (f", {active} active" if active else "")
            ax.text(x, 1.01, text, transform=ax.get_xaxis_transform(), fontsize=7, va="bottom")


def _frame_strip(figure: Figure, cell: object, trial: Trial, series: TrialSeries) -> None:
    """Each sensor's no-contact reference, its first slip frame and the trial's last frame, one row a sensor."""
    from .replay import trial_frames

    frames = trial_frames(trial)
    grid = cell.subgridspec(max(2, len(series.agents)), 3)  # type: ignore[attr-defined]
    for row, agent in enumerate(series.agents):
        i = agent - 1
        onset = np.flatnonzero(series.slip[:, i])
        picks = [("reference", None), ("slip onset", int(onset[0]) if onset.size else -1),
                 ("last", len(frames) - 1 if frames else -1)]
        for col, (name, k) in enumerate(picks):
            ax = figure.add_subplot(grid[row, col])
            ax.set_label(f"frame {agent} {name}")
            ax.set_xticks([])
            ax.set_yticks([])
            image, caption = _strip_image(trial, frames, series, agent, k)
            if image is None:
                ax.text(0.5, 0.5, caption, ha="center", va="center", fontsize=7, color="0.4", transform=ax.transAxes)
                caption = ""
            else:
                ax.imshow(image)
            ax.set_title(f"{agent} {name}" + (f"\n{caption}" if caption else ""), fontsize=7)


def _strip_image(trial: Trial, frames: list[TrialFrame], series: TrialSeries, agent: int,
                 k: int | None) -> tuple[np.ndarray | None, str]:
    from .errors import DataError

    try:
        if k is None:
            return trial.load_reference(agent), ""
        if k < 0:
            return None, "no slip frame" if frames else "no frames"
        frame = frames[k]
        image = frame.sub.load_images(frame.record.index)[agent - 1]
    except (DataError, OSError):
        return None, "not recorded"
    unit = "s" if series.timed else ""
    return image, f"sub {frame.sub.index} f{frame.record.index:02d} at {series.time_s[k]:.2f}{unit}"


def _span(series: TrialSeries, first: int, last: int) -> tuple[float, float]:
    """A run of frames as an x interval reaching half a frame spacing either side."""
    t = series.time_s
    spacing = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    return float(t[first]) - spacing / 2, float(t[last]) + spacing / 2


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of each run of consecutive true flags."""
    runs: list[tuple[int, int]] = []
    for k, flag in enumerate(flags):
        if flag and runs and runs[-1][1] == k - 1:
            runs[-1] = (runs[-1][0], k)
        elif flag:
            runs.append((k, k))
    return runs
