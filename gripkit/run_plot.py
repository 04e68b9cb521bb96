"""The figure of one closed-loop run (`gripkit plot RUN.jsonl`): what the controller saw, asked and got.

Per tick, on the run's clock in seconds from its start: each gripper's reported opening, the clamped command
and the controller's predicted target (its last planned opening p_N), the phases shaded (approach, grasp,
hold) and the events marked (first contact, hand-over, stable grasp); the command velocities, the tactile
contact area against the loop's thresholds, the motor currents, and on the simulated rig the world's truth
(slip and normal force), which the controller never sees.

`run_series` holds every plotted number and `run_figure` draws exactly those, so tests compare the figure with
the log. matplotlib is imported by `gripkit.figures` only when a figure is drawn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .figures import DEFAULT_DPI, new_figure, save_figure
from .run_log import RunLog

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

COLOURS = {1: "tab:blue", 2: "tab:orange"}
PHASE_COLOURS = {"start": "0.85", "approach": "tab:olive", "grasp": "tab:green", "hold": "tab:purple"}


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
    """The figure of `run_series`; each axes is labelled ("openings", "velocity", "contact", "current",
    "slip", "force") and each line carries its series' name, so callers can find them."""
    series = run_series(log)
    panels = ["openings", "velocity", "contact", "current"] + (["slip", "force"] if series.slip_mm is not None else [])
    ratios = [2.2] + [1.0] * (len(panels) - 1)
    figure = new_figure(12.0, 1.2 + 1.3 * sum(ratios))
    grid = figure.add_gridspec(len(panels), 1, height_ratios=ratios)
    axes = [figure.add_subplot(grid[0])]
    axes += [figure.add_subplot(grid[k], sharex=axes[0]) for k in range(1, len(panels))]
    name = log.start.get("sim_object") or ("simulated rig" if (log.start.get("rig") or {}).get("simulated") else "")
    figure.suptitle(f"{log.path.name}  {log.start.get('controller', '?')} controller"
                    f"{'  ' + str(name) if name else ''}  ({log.outcome})", x=0.01, ha="left", fontsize=11)
    agents = range(1, series.opening_mm.shape[1] + 1)
    top = axes[0]
    top.set_label("openings")
    for agent in agents:
        i, colour = agent - 1, COLOURS.get(agent, "k")
        top.plot(series.time_s, series.opening_mm[:, i], color=colour, lw=1.6, label=f"{agent} opening")
        top.plot(series.time_s, series.command_mm[:, i], color=colour, lw=1.0, ls="--", label=f"{agent} command")
        top.plot(series.time_s, series.predicted_mm[:, i], color=colour, lw=1.0, ls=":", label=f"{agent} predicted")
    top.set_ylabel("opening (mm)")
    values = {"velocity": series.velocity_mm_s, "contact": series.contact_px, "current": series.current_ma,
              "slip": series.slip_mm, "force": series.force_n}
    units = {"velocity": "velocity (mm/s)", "contact": "contact (px)", "current": "current (mA)",
             "slip": "true slip (mm)", "force": "true force (N)"}
    for ax, panel in zip(axes[1:], panels[1:], strict=True):
        ax.set_label(panel)
        for agent in agents:
            ax.plot(series.time_s, values[panel][:, agent - 1], color=COLOURS.get(agent, "k"), lw=1.2,
                    label=f"{agent} {panel}")
        ax.set_ylabel(units[panel], fontsize=8)
        if not np.isfinite(values[panel]).any():
            ax.text(0.5, 0.5, "not logged", transform=ax.transAxes, ha="center", va="center", color="0.5")
    for label, px in series.thresholds_px.items():
        axes[2].axhline(px, color="0.4", lw=0.8, ls="--", label=f"{label} {px:g} px")
    for ax in axes:
        _phases(ax, series)
        for t, _text in series.events:
            ax.axvline(t, color="0.35", lw=0.8, ls=":")
        ax.grid(True, color="0.9")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False)
        if ax is not axes[-1]:
            ax.tick_params(labelbottom=False)
    for t, text in _merged(series.events):
        top.text(t, 1.01, text, transform=top.get_xaxis_transform(), fontsize=7, rotation=20, va="bottom")
    axes[-1].set_xlabel("time since the run started (s)")
    return figure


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
        ax.axvspan(series.time_s[start], end, color=PHASE_COLOURS.get(phase, "0.8"), alpha=0.08, lw=0, label=label)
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


def _merged(events: list[tuple[float, str]]) -> list[tuple[float, str]]:
    """Events of one tick as one label ("first contact 1, 2"), so their texts do not overprint."""
    merged: dict[float, list[str]] = {}
    for t, text in events:
        merged.setdefault(t, []).append(text)
    out = []
    for t, texts in merged.items():
        head = texts[0].rsplit(" ", 1)[0]
        same = len(texts) > 1 and all(x.rsplit(" ", 1)[0] == head and x[-1].isdigit() for x in texts)
        out.append((t, head + " " + ", ".join(x.rsplit(" ", 1)[1] for x in texts) if same else "; ".join(texts)))
    return out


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
