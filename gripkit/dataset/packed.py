"""An `.h5` pack (`gripkit dataset pack`) read as the dataset it was packed from: the reader's `Dataset`, `Trial`
and `SubTrial` over the pack's copies of dataset.json, trial.json and frames.json, images from its arrays. So
`dataset info`, `replay` and `dataset view` take a pack wherever they take a folder; only complete sub-trials are
there unless the pack was made with interrupted ones."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from gripkit.dataset.frame_record import FrameRecord
from gripkit.dataset.reader import Dataset, SubTrial, Trial, read_dataset_meta_dict
from gripkit.errors import DataError

PACK_FORMAT = "gripkit-slippage-h5"


def open_pack(path: Path) -> PackedDataset:
    import h5py

    try:
        with h5py.File(path, "r") as h5:
            if h5.attrs.get("format") != PACK_FORMAT:
                raise DataError(f"{path}: not a gripkit pack (format {h5.attrs.get('format')!r})")
            meta = _json_attr(path, h5.attrs, "dataset_json")
            trials = {name: _json_attr(path, group.attrs, "trial_json") for name, group in h5["trials"].items()}
            subs = {name: [(key, _json_attr(path, sub.attrs, "frames_json"), str(sub.attrs.get("folder", key)))
                           for key, sub in group.items() if key.startswith("sub_")]
                    for name, group in h5["trials"].items()}
    except OSError as exc:
        raise DataError(f"{path}: not a readable HDF5 pack ({exc})") from None
    except KeyError as exc:
        raise DataError(f"{path}: not a gripkit pack (no {exc})") from None
    return PackedDataset(path, read_dataset_meta_dict(meta, f"{path} (its dataset.json)"), trials, subs)


class PackedDataset(Dataset):
    """A pack as a dataset: `root` is the pack file."""

    def __init__(self, path: Path, meta: dict[str, Any], trials: dict[str, dict[str, Any]],
                 subs: dict[str, list[tuple[str, dict[str, Any], str]]]) -> None:
        super().__init__(path, meta)
        self._trials, self._subs = trials, subs

    def trial_names(self) -> list[str]:
        return sorted(self._trials)

    def _trial_named(self, name: str) -> Trial:
        return PackedTrial(self, name)


class PackedTrial(Trial):
    def __init__(self, dataset: PackedDataset, name: str) -> None:
        super().__init__(dataset, dataset.root / name, dataset._trials[name])
        self._pack = dataset

    def sub_trials(self) -> list[SubTrial]:
        out = []
        for key, meta, folder in sorted(self._pack._subs[self.name], key=lambda item: int(item[0].split("_")[1])):
            try:
                frames = [FrameRecord.from_json(f) for f in meta["frames"]]
            except (KeyError, TypeError, ValueError) as exc:
                raise DataError(f"{self._pack.root}: trials/{self.name}/{key}: malformed frames ({exc})") from None
            out.append(PackedSubTrial(self, key, folder, meta, frames))
        return out

    def load_reference(self, agent: int) -> np.ndarray:
        return _read_array(self._pack.root, f"trials/{self.name}/reference_{agent}")


class PackedSubTrial(SubTrial):
    def __init__(
        self, trial: PackedTrial, key: str, folder: str, meta: dict[str, Any], frames: list[FrameRecord]
    ) -> None:
        super().__init__(trial, trial.path / folder, (dict(meta), frames))
        self._group = f"trials/{trial.name}/{key}"
        self._root = trial.dataset.root

    def load_images(self, index: int) -> tuple[np.ndarray, ...]:
        position = next((i for i, r in enumerate(self.frames) if r.index == index), None)
        if position is None:
            raise DataError(f"{self._root}: {self._group} has no frame {index}")
        return tuple(_read_array(self._root, f"{self._group}/images_{a}", position) for a in range(1, self.agents + 1))


def _json_attr(path: Path, attrs: Any, key: str) -> dict[str, Any]:
    try:
        value = json.loads(attrs[key])
    except (KeyError, TypeError, ValueError) as exc:
        raise DataError(f"{path}: the pack's {key} is missing or not JSON ({exc})") from None
    if not isinstance(value, dict):
        raise DataError(f"{path}: the pack's {key} is not a JSON object")
    return value


def _read_array(path: Path, name: str, row: int | None = None) -> np.ndarray:
    import h5py

    try:
        with h5py.File(path, "r") as h5:
            data = h5[name]
            return np.asarray(data if row is None else data[row])
    except (OSError, KeyError) as exc:
        raise DataError(f"{path}: cannot read {name} ({exc})") from None
