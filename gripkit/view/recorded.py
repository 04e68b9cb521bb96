"""A recorded trial as the live view showed it: every pair of every sub-trial, on the recorded sensor timestamps,
with that trial's references and measured openings. Read through the dataset reader, written straight to the
stream (nothing here has a loop to keep up with, so no frame is dropped)."""

from __future__ import annotations

import math

import numpy as np

from gripkit.dataset.reader import Dataset, Trial
from gripkit.errors import DataError
from gripkit.view.frame import ViewFrame
from gripkit.view.sink import FrameWriter


def sensor_serials(dataset: Dataset) -> list[str]:
    """Each agent's sensor serial as the dataset recorded it ("?" where it did not)."""
    rig = dataset.meta.get("rig") if isinstance(dataset.meta.get("rig"), dict) else {}
    agents = rig.get("agents") if isinstance(rig.get("agents"), list) else []
    serials = []
    for agent in range(dataset.agents):
        entry = agents[agent] if agent < len(agents) and isinstance(agents[agent], dict) else {}
        sensor = entry.get("sensor") if isinstance(entry.get("sensor"), dict) else {}
        serials.append(str(sensor.get("serial") or "?"))
    return serials


def trial_frames(trial: Trial, agents: int):  # noqa: ANN201 - Iterator[ViewFrame]
    """The trial's pairs in order, as `ViewFrame`s (a pair without a finite timestamp is placed by number only)."""
    references = tuple(_reference(trial, agent) for agent in range(1, agents + 1))
    index = 0
    for sub in trial.sub_trials():
        for record in sub.frames:
            stamp = record.sensor_timestamps_s[0] if record.sensor_timestamps_s else math.nan
            note = (f"{trial.name} sub-trial {sub.index} ({sub.status}) frame {record.index}: "
                    f"agent {sub.active_agent} active")
            yield ViewFrame(index, stamp if math.isfinite(stamp) else None, sub.load_images(record.index),
                            references, tuple(record.measured_opening_mm), note)
            index += 1


def show_trial(trial: Trial, agents: int, writer: FrameWriter) -> int:
    """Write every pair of `trial` to `writer`; returns the pairs written."""
    written = 0
    for frame in trial_frames(trial, agents):
        writer.write(frame)
        written += 1
    return written


def _reference(trial: Trial, agent: int) -> np.ndarray | None:
    """A trial interrupted before its references were taken has none: its frames are shown without differences."""
    try:
        return trial.load_reference(agent)
    except (DataError, OSError):
        return None
