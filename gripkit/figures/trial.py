"""The figure of one recorded trial (`gripkit replay --plot`): what the lab looks at to judge a trial.

Both grippers on one time axis in seconds, from the sensors' capture times, so the pauses between sub-trials
(the return, the roles swapping) show as gaps rather than being squeezed out; each frame's target (the label),
the slip frames shaded, the controller's predicted target and its error, velocities and motor currents, the
replay on a rig where there was one, and beside them each sensor's reference, slip-onset and last frame.

`trial_series` holds every plotted number and `trial_figure` draws exactly those, so tests compare the figure
with the trial, not pixels; a panel with nothing in it (no current on the simulated rig or an imported dataset) is
not drawn, and the foot of the figure says so. The look is `gripkit.figures.style`'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gripkit.figures import style
from gripkit.figures.output import DEFAULT_DPI, new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from gripkit.dataset import Trial
    from gripkit.replay import RigReplayResult, TrialFrame, TrialPredictions

UNTIMED_GAP_FRAMES = 3
"""Without capture times (an imported dataset) frames are placed by index, sub-trials this many apart."""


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
    from gripkit.replay import frame_targets_mm, trial_frames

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
    """The figure of `trial_series`; each axes is labelled ("openings", "velocity", "current", "error", "rig",
    "frame 1 reference" ...) and each line carries its legend entry ("agent 1 opening"), so callers can find them."""
    series = trial_series(trial, predictions, rig_result)
    panels = [("velocity", series.velocity_mm_s, "velocity (mm/s)", "mm/s"),
              ("current", series.current_ma, "current (mA)", "mA")]
    if series.prediction_error_mm is not None:
        panels.append(("error", series.prediction_error_mm, "predicted −\nlabel (mm)", "mm"))
    if series.rig_difference_mm is not None:
        panels.append(("rig", series.rig_difference_mm, "rig −\nrecording (mm)", "mm"))
    left_out = [f"{name}: {style.why_left_out(values, unit)}" for name, values, _, unit in panels
                if not style.has_values(values) and name in ("velocity", "current")]
    panels = [p for p in panels if style.has_values(p[1]) or p[0] not in ("velocity", "current")]
    ratios = (2.4, *([1.0] * len(panels)))
    thumbs = len(series.agents) * 3
    figure = new_figure(12.0, 1.0 + 1.25 * sum(ratios) + 2.1)
    rows = figure.add_gridspec(2, 1, height_ratios=(1.25 * sum(ratios), 2.1))
    plots = rows[0].subgridspec(len(ratios), 1, height_ratios=ratios)
    axes = [figure.add_subplot(plots[0])]
    axes += [figure.add_subplot(plots[k], sharex=axes[0]) for k in range(1, len(ratios))]
    figure.suptitle(_title(trial, predictions), x=0.01, ha="left", fontsize=11)
    _openings(axes[0], series)
    for ax, (name, values, y_label, _) in zip(axes[1:], panels, strict=True):
        _per_agent(ax, series, values, name, y_label)
    for ax in axes:
        _sub_trial_marks(ax, series, labelled=ax is axes[0])
        style.grid(ax)
        if ax is not axes[-1]:
            ax.tick_params(labelbottom=False)
    axes[-1].set_xlabel("time since the first frame (s)" if series.timed
                        else "frame (no capture times were recorded; sub-trials set apart)", fontsize=style.LABEL_FONT)
    _frame_strip(figure, rows[1].subgridspec(1, max(thumbs, 3)), trial, series)
    style.not_drawn(figure, left_out)
    return figure


def _title(trial: Trial, predictions: TrialPredictions | None) -> str:
    held = trial.meta.get("sim_object")
    title = f"trial {trial.number} · {trial.material}" + (f" ({held})" if held and held != trial.material else "")
    if predictions is not None:
        title += f" · with the predictions of the {predictions.kind} controller"
    return title


def with_breaks(series: TrialSeries, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x and y with a NaN between sub-trials, so a line never bridges the pause between two of them."""
    if len(values) == 0:
        return series.time_s.astype(float), np.asarray(values, dtype=float)
    cuts = np.flatnonzero(np.diff(series.sub_trial) != 0) + 1
    return np.insert(series.time_s.astype(float), cuts, np.nan), np.insert(np.asarray(values, float), cuts, np.nan)


def _openings(ax: Axes, series: TrialSeries) -> None:
    """Per agent: the measured opening, its target, the controller's prediction, the replay on a rig, and the
    frames it slipped in shaded, all in the agent's colour."""
    ax.set_label("openings")
    for agent in series.agents:
        i = agent - 1
        style.plot_agent(ax, *with_breaks(series, series.opening_mm[:, i]), agent, "measured",
                         label=style.series_label(agent, "opening"))
        style.plot_agent(ax, *with_breaks(series, series.target_mm[:, i]), agent, "target")
        if series.predicted_mm is not None:
            style.plot_agent(ax, *with_breaks(series, series.predicted_mm[:, i]), agent, "predicted")
        if series.rig_opening_mm is not None and i < series.rig_opening_mm.shape[1]:
            style.plot_agent(ax, *with_breaks(series, series.rig_opening_mm[:, i]), agent, "on rig")
        runs = _runs(series.slip[:, i])
        for first, last in runs:
            ax.axvspan(*_span(series, first, last), color=style.agent_colour(agent), alpha=0.16, lw=0,
                       label=style.series_label(agent, "slipping") if first == runs[0][0] else "_nolegend_")
    style.axis_label(ax, "opening (mm)")
    style.legend_beside(ax)


def _per_agent(ax: Axes, series: TrialSeries, values: np.ndarray, name: str, y_label: str) -> None:
    ax.set_label(name)
    for agent in series.agents:
        if agent - 1 < values.shape[1]:
            style.plot_agent(ax, *with_breaks(series, values[:, agent - 1]), agent, "measured",
                             label=style.series_label(agent, name))
    if not np.isfinite(values).any():
        ax.text(0.5, 0.5, "not recorded", transform=ax.transAxes, ha="center", va="center", color="0.5")
    elif name in ("error", "rig"):
        ax.axhline(0.0, color="0.6", lw=0.8)
    style.axis_label(ax, y_label)


def sub_trial_label(index: int, active: int | None, share: float) -> str:
    """What fits over a sub-trial that takes `share` of the time axis: the whole label, a short one, or its
    number alone, so neighbouring labels never print over each other."""
    if share >= 0.16:
        return f"sub-trial {index} · agent {active} active" if active else f"sub-trial {index}"
    if share >= 0.07:
        return f"{index} · agent {active}" if active else str(index)
    return str(index)


def _sub_trial_marks(ax: Axes, series: TrialSeries, *, labelled: bool) -> None:
    """A dotted line where each sub-trial starts; on the top panel, over each sub-trial, which one and who was
    active (the active agent opens, the other holds)."""
    starts = [0, *(np.flatnonzero(np.diff(series.sub_trial) != 0) + 1)] if len(series.sub_trial) else []
    t = series.time_s
    span = float(t[-1] - t[0]) if len(t) > 1 else 1.0
    for n, k in enumerate(starts):
        ax.axvline(t[k], color="0.55", lw=0.8, ls=":")
        if labelled:
            end = t[starts[n + 1]] if n + 1 < len(starts) else t[-1] + 0.05 * span  # the axes' margin
            index = int(series.sub_trial[k])
            text = sub_trial_label(index, series.active_agent.get(index), float(end - t[k]) / max(span, 1e-9))
            ax.text(t[k], 1.01, text, transform=ax.get_xaxis_transform(), fontsize=7, va="bottom")


def _frame_strip(figure: Figure, grid: object, trial: Trial, series: TrialSeries) -> None:
    """Each sensor's no-contact reference, its first slip frame and the trial's last frame, in one row along the
    foot, framed in the agent's colour."""
    from gripkit.replay import trial_frames

    frames = trial_frames(trial)
    column = 0
    for agent in series.agents:
        i = agent - 1
        onset = np.flatnonzero(series.slip[:, i])
        picks = [("reference", None), ("slip onset", int(onset[0]) if onset.size else -1),
                 ("last frame", len(frames) - 1 if frames else -1)]
        for name, k in picks:
            ax = figure.add_subplot(grid[0, column])  # type: ignore[index]
            column += 1
            ax.set_label(f"frame {agent} {name.removesuffix(' frame')}")
            ax.set_xticks([])
            ax.set_yticks([])
            for spine in ax.spines.values():
                spine.set_edgecolor(style.agent_colour(agent))
                spine.set_linewidth(1.5)
            image, caption = _strip_image(trial, frames, series, agent, k)
            if image is None:
                ax.text(0.5, 0.5, caption, ha="center", va="center", fontsize=8, color="0.4", transform=ax.transAxes)
                caption = ""
            else:
                ax.imshow(image)
            ax.set_title(f"{style.agent_name(agent)} · {name}" + (f"\n{caption}" if caption else "\nbefore the grasp"
                                                                  if k is None else ""), fontsize=8)


def _strip_image(trial: Trial, frames: list[TrialFrame], series: TrialSeries, agent: int,
                 k: int | None) -> tuple[np.ndarray | None, str]:
    from gripkit.errors import DataError

    try:
        if k is None:
            return trial.load_reference(agent), ""
        if k < 0:
            return None, "no slip frame" if frames else "no frames"
        frame = frames[k]
        image = frame.sub.load_images(frame.record.index)[agent - 1]
    except (DataError, OSError):
        return None, "not recorded"
    where = f"sub-trial {frame.sub.index}, frame {frame.record.index}"
    return image, where + (f", {series.time_s[k]:.2f} s" if series.timed else "")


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
