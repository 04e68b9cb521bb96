"""The figure of one closed-loop run (`gripkit plot RUN.jsonl`): what the controller saw, asked and got.

Per tick, on the run's clock in seconds from its start: each gripper's reported opening, the clamped command
and the controller's predicted target (its last planned opening p_N), the phases shaded (approach, grasp,
hold) and the events marked (first contact, hand-over, stable grasp); the command velocities, the tactile
contact area against the loop's thresholds, the motor currents, and on the simulated rig the world's truth
(slip and normal force), which the controller never sees.

`run_series` holds every plotted number and `run_figure` draws exactly those, so tests compare the figure with
the log. Only what the run has is drawn: no "predicted" line for a controller that plans nothing (PD), no panel of
zeros (the foot of the figure names what was left out and why). The look is `gripkit.figures.style`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gripkit.control.loop.run_log import RunLog
from gripkit.figures import style
from gripkit.figures.output import DEFAULT_DPI, new_figure, save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

PANELS = {"velocity": ("velocity (mm/s)", "mm/s"), "contact": ("contact area (px)", "px"),
          "current": ("current (mA)", "mA"), "slip": ("true slip (mm)", "mm"), "force": ("true normal force (N)", "N")}
"""The panels under the openings, in order: y label and unit. slip and force are the simulated world's truth."""


@dataclass(frozen=True)
class RunSeries:
    """Every number the figure draws, one row a tick; (T, A) arrays in the rig's agent order."""

    time_s: np.ndarray
    """(T,) each tick's start on the run's clock, seconds after the log's clock_start_s."""
    phase: list[str]
    opening_mm: np.ndarray
    """What each gripper reported (its status), falling back to the openings fed to the controller."""
    command_mm: np.ndarray
    """The clamped openings sent; NaN where none was (a gripper stopped at first contact)."""
    predicted_mm: np.ndarray
    """The controller's last planned opening p_N; NaN in ticks without a plan (the approach)."""
    velocity_mm_s: np.ndarray
    contact_px: np.ndarray
    current_ma: np.ndarray
    slip_mm: np.ndarray | None
    """The world's truth on the simulated rig; None when no tick has any (a real rig)."""
    force_n: np.ndarray | None
    events: list[tuple[float, str]]
    """(time, text) of each event."""
    thresholds_px: dict[str, float]


def run_series(log: RunLog) -> RunSeries:
    agents = log.agents
    ticks = log.ticks
    origin = _number(log.start.get("clock_start_s"))
    origin = origin if math.isfinite(origin) else _number(ticks[0]["start_s"])
    times = np.array([_number(t["start_s"]) - origin for t in ticks])
    reported = _rows(ticks, lambda t: [s.get("opening_mm") if isinstance(s, dict) else None for s in t["status"]],
                     agents)
    fed = _rows(ticks, lambda t: t["openings_mm"], agents)
    truths = [t.get("truth") for t in ticks]
    has_truth = any(isinstance(truth, dict) for truth in truths)
    criteria = log.start.get("criteria") if isinstance(log.start.get("criteria"), dict) else {}
    thresholds = {name: _number(criteria.get(key)) for name, key in
                  (("contact", "contact_min_px"), ("first touch", "approach_contact_px"))}
    return RunSeries(
        time_s=times,
        phase=[str(t["phase"]) for t in ticks],
        opening_mm=np.where(np.isfinite(reported), reported, fed),
        command_mm=_rows(ticks, lambda t: t["commands_mm"], agents),
        predicted_mm=_rows(ticks, _plan_end, agents),
        velocity_mm_s=_rows(ticks, lambda t: t.get("velocities_mm_s"), agents),
        contact_px=_rows(ticks, lambda t: t["contact_px"], agents),
        current_ma=_rows(ticks, lambda t: [s.get("current_ma") if isinstance(s, dict) else None
                                           for s in t["status"]], agents),
        slip_mm=_rows(ticks, lambda t: _truth(t, "slip_mm"), agents) if has_truth else None,
        force_n=_rows(ticks, lambda t: _truth(t, "normal_force_n"), agents) if has_truth else None,
        events=_events(log, times),
        thresholds_px={k: v for k, v in thresholds.items() if math.isfinite(v)},
    )


def plot_run(log: RunLog, path: Path, *, dpi: int = DEFAULT_DPI) -> Path:
    """Draw the run (as `run_figure`) to `path`: .png, .pdf or .svg by its extension."""
    return save_figure(run_figure(log), path, dpi=dpi)


def run_figure(log: RunLog) -> Figure:
    """The figure of `run_series`; each axes is labelled ("openings", "velocity", "contact", "current", "slip",
    "force") and each line carries its legend entry ("agent 1 opening"), so callers can find them."""
    series = run_series(log)
    values = {"velocity": series.velocity_mm_s, "contact": series.contact_px, "current": series.current_ma,
              "slip": series.slip_mm, "force": series.force_n}
    wanted = [name for name in PANELS if name not in ("slip", "force") or series.slip_mm is not None]
    panels = [name for name in wanted if style.has_values(values[name])]
    left_out = [f"{PANELS[name][0].split(' (')[0]}: {style.why_left_out(values[name], PANELS[name][1])}"
                for name in wanted if name not in panels]
    ratios = [2.4] + [1.0] * len(panels)
    figure = new_figure(12.0, 1.4 + 1.3 * sum(ratios))
    grid = figure.add_gridspec(len(ratios), 1, height_ratios=ratios)
    axes = [figure.add_subplot(grid[0])]
    axes += [figure.add_subplot(grid[k], sharex=axes[0]) for k in range(1, len(ratios))]
    figure.suptitle(_title(log), x=0.01, ha="left", fontsize=11)
    agents = range(1, series.opening_mm.shape[1] + 1)
    top = axes[0]
    top.set_label("openings")
    planned = np.isfinite(series.predicted_mm).any()
    for agent in agents:
        i = agent - 1
        style.plot_agent(top, series.time_s, series.opening_mm[:, i], agent, "measured",
                         label=style.series_label(agent, "opening"))
        style.plot_agent(top, series.time_s, series.command_mm[:, i], agent, "command")
        if planned:  # a PD or model-MPC run plans nothing: no line, no legend entry
            style.plot_agent(top, series.time_s, series.predicted_mm[:, i], agent, "predicted",
                             label=style.series_label(agent, "planned (end of horizon)"))
    style.axis_label(top, "opening (mm)")
    for ax, panel in zip(axes[1:], panels, strict=True):
        ax.set_label(panel)
        for agent in agents:
            style.plot_agent(ax, series.time_s, values[panel][:, agent - 1], agent, "measured",
                             label=style.series_label(agent, panel))
        style.axis_label(ax, PANELS[panel][0])
        if panel == "contact":
            for label, px in series.thresholds_px.items():
                ax.axhline(px, color=style.OTHER_COLOUR, lw=0.8, ls="--", label=f"{label} threshold {px:g} px")
            style.legend_beside(ax)
    span = float(series.time_s[-1] - series.time_s[0]) if len(series.time_s) > 1 else 1.0
    groups = [(t, _named(texts)) for t, texts in style.event_groups(series.events, span)]
    key = style.mark_events(axes, groups)
    for ax in axes:
        _phases(ax, series)
        style.grid(ax)
        if ax is not axes[-1]:
            ax.tick_params(labelbottom=False)
    for line in key:  # the events' numbers, explained beside the openings
        top.plot([], [], " ", label=line)
    style.legend_beside(top)
    axes[-1].set_xlabel("time since the run started (s)", fontsize=style.LABEL_FONT)
    style.not_drawn(figure, left_out)
    return figure


def _title(log: RunLog) -> str:
    """Controller, object and outcome; never the log's file name (a figure outlives its file)."""
    held = log.start.get("sim_object") or ("simulated rig" if (log.start.get("rig") or {}).get("simulated") else "")
    parts = [f"{log.start.get('controller', '?')} controller", str(held) if held else "", str(log.outcome)]
    return " · ".join(p for p in parts if p)


def _phases(ax: Axes, series: RunSeries) -> None:
    """Each run of ticks in one phase shaded, from its first tick to the next phase's first tick."""
    labelled = ax.get_label() == "openings"
    seen: set[str] = set()
    start = 0
    for k in range(1, len(series.phase) + 1):
        if k < len(series.phase) and series.phase[k] == series.phase[start]:
            continue
        phase = series.phase[start]
        end = series.time_s[k] if k < len(series.phase) else series.time_s[-1]
        label = phase if labelled and phase not in seen else "_nolegend_"
        seen.add(phase)
        ax.axvspan(series.time_s[start], end, color=style.PHASE_COLOURS.get(phase, "0.8"), alpha=0.08, lw=0,
                   label=label if label == "_nolegend_" else f"{phase} phase")
        start = k


def _events(log: RunLog, times: np.ndarray) -> list[tuple[float, str]]:
    """Events at their tick's time (a first contact names its agent)."""
    at = {int(t["tick"]): time for t, time in zip(log.ticks, times, strict=True) if isinstance(t["tick"], int)}
    found = []
    for event in log.events:
        tick = event.get("tick")
        if not isinstance(tick, int) or tick not in at:
            continue
        text = str(event.get("event", "event")).replace("_", " ")
        if event.get("agent") is not None:
            text += f" {event['agent']}"
        found.append((float(at[tick]), text))
    return found


def _named(texts: list[str]) -> list[str]:
    """One group's events with their agents named once: "first contact (agents 1, 2)", "stable grasp"."""
    by_what: dict[str, list[str]] = {}
    for text in texts:
        what, _, agent = text.rpartition(" ")
        if what and agent.isdigit():
            by_what.setdefault(what, []).append(agent)
        else:
            by_what.setdefault(text, [])
    return [what if not agents else f"{what} (agent{'s' if len(agents) > 1 else ''} {', '.join(agents)})"
            for what, agents in by_what.items()]


def _plan_end(tick: dict[str, Any]) -> list[Any] | None:
    plan = tick.get("plan_mm")
    if not isinstance(plan, list):
        return None
    return [row[-1] if isinstance(row, list) and row else None for row in plan]


def _truth(tick: dict[str, Any], key: str) -> list[Any] | None:
    truth = tick.get("truth")
    if not isinstance(truth, dict) or not isinstance(truth.get("agents"), list):
        return None
    return [a.get(key) if isinstance(a, dict) else None for a in truth["agents"]]


def _rows(ticks: list[dict[str, Any]], pick: Any, agents: int) -> np.ndarray:
    """(T, agents) floats; a missing, null or non-numeric value is NaN."""
    out = np.full((len(ticks), agents), np.nan)
    for row, tick in enumerate(ticks):
        values = pick(tick)
        if isinstance(values, list):
            for col, value in enumerate(values[:agents]):
                out[row, col] = _number(value)
    return out


def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return math.nan
    return float(value)
