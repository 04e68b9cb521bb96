"""A dataset as robomimic's HDF5 layout (its "Dataset Structure"), one demo per complete sub-trial:

    data                 attrs: total (frames), env_args (JSON: no simulator to roll out in; the rig and fps)
      demo_0             attrs: num_samples, trial, sub_trial, folder, material, task, active_agent, labels_mm
        obs/agent1_image, obs/agent2_image   (F, H, W, 3) uint8, one frame per chunk, gzip (lossless)
        obs/measured_opening_mm, velocity_mm_s, current_ma, sensor_timestamps_s   (F, A) f8
        obs/slip                             (F, A) f4, 1.0 where that gripper flagged slip
        actions                              (F, A) f8: the commanded openings
        target_mm                            (F, A) f8: the labels, per frame (add it to `dataset_keys`)
        rewards, dones                       (F,): no reward is defined (zeros); done on the last frame
    mask/train, mask/valid   the demo names, split by trial per material (`gripkit.dataset.split`, as
                             training splits)

There is no next_obs (train with `hdf5_load_next_obs` off): images are most of the bytes and it would double them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.dataset.lock import OutputLock
from gripkit.dataset.split import split_by_trial
from gripkit.errors import DataError
from gripkit.export.episodes import Episode, episodes, nominal_fps, open_checked
from gripkit.export.staging import check_outside, staged
from gripkit.export.written import Written
from gripkit.interrupts import check_stop, deferred_stop

ENV_NAME = "gripkit-slippage"


def export_robomimic(
    root: Path, out: Path, *, valid_fraction: float, seed: int, force: bool = False
) -> Written:
    """Write the dataset at `root` as the robomimic file `out` (atomically, replacing what is there only with
    `force`); split train/valid by trial. `out` is claimed from the start: a second run writing it is refused."""
    root, out = Path(root), Path(out)
    check_outside(out, root)
    with OutputLock(out):
        return _export(root, out, valid_fraction, seed, force)


def _export(root: Path, out: Path, valid_fraction: float, seed: int, force: bool) -> Written:
    import h5py

    dataset = open_checked(root)
    exported = {episode.trial.name: episode.trial.material for episode in episodes(dataset)}
    if not exported:
        raise DataError(f"{root}: no complete sub-trial to export")
    valid_trials = set(split_by_trial(exported, seed=seed, val_fraction=valid_fraction).val_trials)
    names: dict[str, list[str]] = {"train": [], "valid": []}
    total = 0
    with deferred_stop(), staged(out, force=force) as tmp, h5py.File(tmp, "w") as h5:
        data = h5.create_group("data")
        for number, episode in enumerate(episodes(dataset)):
            name = f"demo_{number}"
            _write_demo(data.create_group(name), episode)
            names["valid" if episode.trial.name in valid_trials else "train"].append(name)
            total += episode.frames
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps(
            {"env_name": ENV_NAME, "type": None,
             "env_kwargs": {"agents": dataset.agents, "fps": nominal_fps(dataset), "source": str(root),
                            "valid_trials": sorted(valid_trials)}}
        )
        mask = h5.create_group("mask")
        for split, demos in names.items():
            mask.create_dataset(split, data=np.asarray(demos, dtype="S"))
    split = (len(names["train"]), len(names["valid"]), tuple(sorted(valid_trials)))
    return Written(out, split[0] + split[1], total, split)


def _write_demo(group: Any, episode: Episode) -> None:
    count = episode.frames
    group.attrs["num_samples"] = count
    for key, value in episode.describe().items():
        group.attrs[key] = json.dumps(value) if isinstance(value, list) else value
    obs = group.create_group("obs")
    images: list[Any] = []
    for position, shots in enumerate(episode.images()):
        check_stop()
        if not images:
            images = [
                obs.create_dataset(f"agent{agent}_image", shape=(count, *shot.shape), dtype=np.uint8,
                                   chunks=(1, *shot.shape), compression="gzip", compression_opts=1)
                for agent, shot in enumerate(shots, start=1)
            ]
        for dataset, shot in zip(images, shots, strict=True):
            dataset[position] = shot
    for key, values in episode.signals.items():
        if key != "commanded_opening_mm":
            obs.create_dataset(key, data=values)
    obs.create_dataset("slip", data=episode.slip.astype(np.float32))
    group.create_dataset("actions", data=episode.signals["commanded_opening_mm"])
    group.create_dataset("target_mm", data=episode.targets_mm)
    group.create_dataset("rewards", data=np.zeros(count, dtype=np.float64))
    dones = np.zeros(count, dtype=np.int64)
    dones[-1] = 1
    group.create_dataset("dones", data=dones)
