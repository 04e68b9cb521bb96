"""A dataset as a LeRobotDataset v3.0, written with LeRobot's own dataset API (`LeRobotDataset.create`,
`add_frame`, `save_episode`, `finalize`) so that LeRobot reads it back: one episode per complete sub-trial,
the two sensors as lossless image features (PNG inside the parquet files; no video), the task the material.

    observation.images.agent1, .agent2   (H, W, 3) image
    observation.state                    measured openings, mm (float32, one per agent)
    action                               commanded openings, mm
    observation.velocity_mm_s, observation.current_ma, observation.slip (1.0 where that gripper flagged slip)
    observation.sensor_timestamps_s      the sensors' own capture times (float64; `timestamp` is frame / fps)
    target_mm, label_mm                  the labels: each frame's target and the sub-trial's label per agent
    source                               trial number, sub-trial, active agent: where it came from

LeRobot is not a dependency of gripkit: it is installed beside the `export` extra, in the torch range the `train`
extra shares with it (docs/export.md gives the exact install). Nothing is fetched from the hub: the dataset is
written and read under a local root only.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.dataset.lock import OutputLock
from gripkit.errors import DataError, UsageError, one_line
from gripkit.export.episodes import Episode, episodes, frame_sizes, nominal_fps, open_checked
from gripkit.export.staging import check_outside, staged
from gripkit.export.written import Written
from gripkit.interrupts import check_stop, deferred_stop

LEROBOT_VERSION = "0.4.4"
INSTALL_HINT = f"pip install 'gripkit[export]' 'lerobot=={LEROBOT_VERSION}' (beside training: docs/export.md)"


def load_lerobot() -> Any:
    """LeRobot's `LeRobotDataset` class, or a `UsageError` saying in one line why it cannot be imported here."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # a local root only: never the hub
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ModuleNotFoundError as exc:
        raise UsageError(f"the LeRobot format needs LeRobot ({exc.name} is not installed): {INSTALL_HINT}",
                         settings=("the LeRobot format",)) from None
    except Exception as exc:  # noqa: BLE001 - a broken third-party stack must still be one line
        why = one_line(exc)
        if "torchvision::" in why:
            why += (" (torchvision was built for another torch: PyPI's torchvision is a CUDA build that does not "
                    "load beside a CPU torch; install the torchvision made for your torch)")
        raise UsageError(f"the LeRobot format: LeRobot's dataset API cannot be imported here: {why}",
                         settings=("the LeRobot format",)) from None
    import datasets

    datasets.disable_progress_bars()
    return LeRobotDataset


def features(sizes: tuple[tuple[int, int], ...]) -> dict[str, dict[str, Any]]:
    """The LeRobot feature table of a gripkit dataset whose agents' frames are `sizes` (height, width) each."""
    agents = len(sizes)
    per_agent = [f"agent{k}" for k in range(1, agents + 1)]

    def numbers(dtype: str, unit: str) -> dict[str, Any]:
        return {"dtype": dtype, "shape": (agents,), "names": [f"{a}_{unit}" for a in per_agent]}

    table: dict[str, dict[str, Any]] = {
        f"observation.images.{a}": {"dtype": "image", "shape": (height, width, 3),
                                    "names": ["height", "width", "channels"]}
        for a, (height, width) in zip(per_agent, sizes, strict=True)
    }
    table.update({
        "observation.state": numbers("float32", "measured_opening_mm"),
        "action": numbers("float32", "commanded_opening_mm"),
        "observation.velocity_mm_s": numbers("float32", "velocity_mm_s"),
        "observation.current_ma": numbers("float32", "current_ma"),
        "observation.slip": numbers("float32", "slip"),
        "observation.sensor_timestamps_s": numbers("float64", "sensor_timestamp_s"),
        "target_mm": numbers("float32", "target_mm"),
        "label_mm": numbers("float32", "label_mm"),
        # one feature of three: LeRobot 0.4.4 cannot save a (1,) array feature under numpy 2
        "source": {"dtype": "int64", "shape": (3,), "names": ["trial", "sub_trial", "active_agent"]},
    })
    return table


def export_lerobot(root: Path, out: Path, *, repo_id: str | None = None, force: bool = False) -> Written:
    """Write the dataset at `root` as a LeRobotDataset under the folder `out` (atomically, replacing what is
    there only with `force`) and check that LeRobot reads back its episode and frame counts. `out` is claimed
    from the start: a second run writing it is refused."""
    root, out = Path(root), Path(out)
    check_outside(out, root)
    with OutputLock(out):
        return _export(root, out, repo_id, force)


def _export(root: Path, out: Path, repo_id: str | None, force: bool) -> Written:
    lerobot_dataset = load_lerobot()  # before the validation: a missing LeRobot is said at once
    dataset = open_checked(root)
    sizes = frame_sizes(dataset)
    if sizes is None:
        raise DataError(f"{root}: no complete sub-trial to export")
    if len(sizes) == 1 and not _one_element_arrays_are_scalars():
        raise UsageError(
            f"{root}: a one-sensor dataset has one opening per frame, and LeRobot {LEROBOT_VERSION} saves a "
            f"one-value feature with float(array), which numpy {np.__version__} refuses; use the robomimic format",
            settings=("the robomimic format",),
        )
    repo_id = repo_id or f"gripkit/{root.resolve().name}"
    count = frames = 0
    with deferred_stop(), staged(out, force=force) as tmp:  # a stop is taken between frames, never inside LeRobot
        written = lerobot_dataset.create(
            repo_id, nominal_fps(dataset), features(sizes), root=tmp, use_videos=False,
            robot_type="gripkit-bimanual-2f",
        )
        try:
            for episode in episodes(dataset):
                for frame in _frames(episode):
                    check_stop()
                    written.add_frame(frame)
                written.save_episode()
                count, frames = count + 1, frames + episode.frames
        except (ValueError, TypeError, RuntimeError) as exc:  # LeRobot refusing a frame: one line, not a trace
            raise DataError(f"{out}: LeRobot refused {root}: {one_line(exc)}") from None
        finally:
            written.finalize()
        _check_counts(lerobot_dataset, repo_id, tmp, count, frames)
    return Written(out, count, frames)


def _one_element_arrays_are_scalars() -> bool:
    """Whether this numpy still turns a (1,) array into a float, as LeRobot needs for a (1,) feature."""
    try:
        float(np.zeros(1))
    except TypeError:
        return False
    return True


def _frames(episode: Episode) -> Any:
    signals, trial = episode.signals, episode.trial
    for position, shots in enumerate(episode.images()):
        frame: dict[str, Any] = {f"observation.images.agent{k}": shot for k, shot in enumerate(shots, start=1)}
        frame.update({
            "observation.state": signals["measured_opening_mm"][position].astype(np.float32),
            "action": signals["commanded_opening_mm"][position].astype(np.float32),
            "observation.velocity_mm_s": signals["velocity_mm_s"][position].astype(np.float32),
            "observation.current_ma": signals["current_ma"][position].astype(np.float32),
            "observation.slip": episode.slip[position].astype(np.float32),
            "observation.sensor_timestamps_s": signals["sensor_timestamps_s"][position],
            "target_mm": episode.targets_mm[position].astype(np.float32),
            "label_mm": episode.labels_mm.astype(np.float32),
            "source": np.asarray([trial.number, episode.sub.index, int(episode.sub.active_agent or 0)], np.int64),
            "task": episode.task,
        })
        yield frame


def _check_counts(lerobot_dataset: Any, repo_id: str, root: Path, episodes_written: int, frames: int) -> None:
    """Read the written dataset back with LeRobot before it becomes the export."""
    back = lerobot_dataset(repo_id, root=root)
    if (back.num_episodes, back.num_frames) != (episodes_written, frames):
        raise DataError(
            f"{root}: LeRobot reads {back.num_episodes} episodes and {back.num_frames} frames back, "
            f"{episodes_written} and {frames} were written"
        )
