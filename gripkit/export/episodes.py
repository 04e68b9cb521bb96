"""The sub-trials of a dataset as the episodes of an export: one per complete sub-trial, with every recorded
signal as a (frames, agents) array and the images read frame by frame (a dataset does not fit in memory)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.dataset import Dataset, SubTrial, SubTrialStatus, Trial, open_dataset
from gripkit.dataset.lock import refuse_while_written
from gripkit.dataset.validate import check_dataset
from gripkit.drivers.gelsight.sensor import CAPTURE_FPS
from gripkit.errors import DataError

SIGNALS = ("measured_opening_mm", "commanded_opening_mm", "velocity_mm_s", "current_ma", "sensor_timestamps_s")
"""The per-frame numbers every export carries, one value per agent (NaN where a device reported none)."""


@dataclass(frozen=True)
class Episode:
    """One complete sub-trial: what it is (trial, sub-trial, roles, labels) and its per-frame arrays."""

    trial: Trial
    sub: SubTrial
    signals: dict[str, np.ndarray]
    """SIGNALS by name, (frames, agents) float64."""
    slip: np.ndarray
    """(frames, agents) bool: the gripper's own slip flag per frame."""
    targets_mm: np.ndarray
    """(frames, agents) float64: each frame's terminal target by the labelling rule."""
    labels_mm: np.ndarray
    """(agents,) float64: the sub-trial's label per agent (NaN for `empty`, whose targets are displacements)."""

    @property
    def frames(self) -> int:
        return len(self.sub.frames)

    @property
    def task(self) -> str:
        """What was grasped: the material, and the catalog object where the rig was simulated."""
        obj = self.trial.meta.get("sim_object") or self.trial.meta.get("object")
        return f"{self.trial.material}/{obj}" if obj else self.trial.material

    def images(self) -> Iterator[tuple[np.ndarray, ...]]:
        """Each frame's RGB images, one per agent, in frame order."""
        for record in self.sub.frames:
            yield self.sub.load_images(record.index)

    def describe(self) -> dict[str, Any]:
        """The episode's identity, kept with it in every format so a sample can be traced to its folder."""
        return {
            "trial": self.trial.name,
            "sub_trial": self.sub.index,
            "folder": self.sub.folder,
            "material": self.trial.material,
            "task": self.task,
            "active_agent": int(self.sub.active_agent or 0),
            "labels_mm": [None if np.isnan(v) else float(v) for v in self.labels_mm],
        }


def open_checked(root: Path) -> Dataset:
    """The dataset at `root`, refused if validation finds a problem (as the pack is): an export must not carry
    a broken label or image into another stack."""
    refuse_while_written(root, "export")
    dataset = open_dataset(root)
    report = check_dataset(root)
    if report.problems:
        raise DataError(
            f"{root}: {len(report.problems)} validation problem(s), first: {report.problems[0]}; "
            "run the dataset's validation and fix them before exporting", settings=("the dataset's validation",)
        )
    return dataset


def episodes(dataset: Dataset) -> Iterator[Episode]:
    """The dataset's complete sub-trials with frames, by trial and sub-trial (interrupted ones carry no label)."""
    agents = dataset.agents
    for trial in dataset.kept_trials():
        for sub in trial.sub_trials():
            if sub.status != SubTrialStatus.COMPLETE or not sub.frames:
                continue
            targets = sub.targets_mm
            count = len(sub.frames)
            signals = {
                key: np.asarray([getattr(r, key) for r in sub.frames], dtype=np.float64).reshape(count, agents)
                for key in SIGNALS
            }
            yield Episode(
                trial=trial,
                sub=sub,
                signals=signals,
                slip=np.asarray([r.slip for r in sub.frames], dtype=np.bool_).reshape(count, agents),
                targets_mm=np.full((count, agents), np.nan) if targets is None else targets,
                labels_mm=np.asarray(sub.labels_mm if sub.labels_mm is not None else (np.nan,) * agents),
            )


def nominal_fps(dataset: Dataset) -> int:
    """The sensors' nominal frame rate as recorded with the rig (a simulated sensor records it), else the Mini's
    capture rate. Pairs are recorded once per gripper step, so the real times are the sensor timestamps."""
    rig = dataset.meta.get("rig")
    agents = rig.get("agents") if isinstance(rig, dict) else None
    rates = [a.get("sensor", {}).get("fps") for a in agents or [] if isinstance(a, dict)]
    rates = [float(r) for r in rates if isinstance(r, int | float) and not isinstance(r, bool) and r > 0]
    return max(1, round(min(rates) if rates else CAPTURE_FPS))


def frame_sizes(dataset: Dataset) -> tuple[tuple[int, int], ...] | None:
    """(height, width) of each agent's frames, from the first frame exported; None for a dataset with no episode."""
    for episode in episodes(dataset):
        return tuple((shot.shape[0], shot.shape[1]) for shot in next(episode.images()))
    return None
