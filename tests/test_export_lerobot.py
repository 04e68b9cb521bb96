"""`gripkit dataset export --format lerobot`: written with LeRobot's dataset API and read back by LeRobot itself,
offline, under a local root. Where LeRobot's dataset API cannot be imported (not installed, or a torchvision
built for another torch: PyPI's torchvision next to the CPU torch this lab uses), the export must say so in one
line and write nothing; exactly one of the two tests below runs on a given machine."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gripkit.dataset import DatasetWriter, open_dataset
from gripkit.errors import UsageError
from gripkit.export.lerobot import _one_element_arrays_are_scalars
from tests.dataset_builder import RIG, begin, commit_sub_trial, small_protocol, write_sub_trial, write_trial
from tests.test_letac_import import tree  # noqa: F401 - the fixture: a small LeTac-MPC tree


def _lerobot_imports() -> bool:
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: F401
    except Exception:  # noqa: BLE001 - any failure means the API is unusable here
        return False
    return True


LEROBOT = _lerobot_imports()


@pytest.fixture
def root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    for name, value in (("HF_HOME", str(tmp_path / "hf")), ("HF_HUB_OFFLINE", "1"), ("HF_DATASETS_OFFLINE", "1")):
        monkeypatch.setenv(name, value)
    writer = DatasetWriter.create(tmp_path / "ds", rig=RIG, protocol=small_protocol(tmp_path, pairs=5))
    write_trial(writer, "wood", seed=1)
    write_trial(writer, "empty", seed=2)
    trial = begin(writer, "foam", seed=3)
    commit_sub_trial(trial, write_sub_trial(trial, 1, np.random.default_rng(3)))
    write_sub_trial(trial, 2, np.random.default_rng(4), pairs=3).abort("interrupted by the user (Ctrl-C)")
    trial.finish("interrupted", "interrupted by the user (Ctrl-C)")
    return tmp_path / "ds"


@pytest.mark.skipif(not LEROBOT, reason="LeRobot's dataset API does not import here; the refusal is tested instead")
def test_lerobot_export_loads_back_with_its_episode_and_frame_counts(root: Path, tmp_path: Path) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from gripkit.export.lerobot import export_lerobot

    written = export_lerobot(root, tmp_path / "lr")
    subs = [(t, s) for t in open_dataset(root).trials() for s in t.sub_trials() if s.status == "complete"]
    assert (written.episodes, written.frames) == (9, 45) == (len(subs), 5 * len(subs))
    back = LeRobotDataset("gripkit/ds", root=tmp_path / "lr")
    assert (back.num_episodes, back.num_frames, back.fps) == (9, 45, 25)
    assert sorted(back.meta.tasks.index) == ["empty/empty", "foam/foam_block", "wood/wood_block"]
    for episode, (trial, sub) in enumerate(subs):
        for frame in (0, 4):
            item = back[episode * 5 + frame]
            record = sub.frames[frame]
            assert int(item["episode_index"]) == episode and int(item["frame_index"]) == frame
            assert item["source"].tolist() == [trial.number, sub.index, sub.active_agent]
            np.testing.assert_allclose(item["observation.state"].numpy(), record.measured_opening_mm, rtol=1e-6)
            np.testing.assert_allclose(item["action"].numpy(), record.commanded_opening_mm, rtol=1e-6)
            np.testing.assert_allclose(item["observation.sensor_timestamps_s"].numpy(), record.sensor_timestamps_s,
                                       rtol=1e-6)
            np.testing.assert_allclose(item["target_mm"].numpy(), sub.targets_mm[frame], rtol=1e-6)
            for agent, image in enumerate(sub.load_images(record.index), start=1):
                pixels = item[f"observation.images.agent{agent}"].numpy()  # (3, H, W) in 0..1: lossless PNG
                assert np.array_equal(np.rint(pixels * 255).astype(np.uint8).transpose(1, 2, 0), image)
            assert item["task"] == f"{trial.material}/{trial.meta['sim_object']}"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


@pytest.mark.skipif(not LEROBOT, reason="LeRobot's dataset API does not import here; the refusal is tested instead")
def test_a_one_sensor_import_exports_one_image_feature_or_is_refused(tree: Path, tmp_path: Path,  # noqa: F811
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from gripkit.collect.letac.importer import import_letac
    from gripkit.export.lerobot import export_lerobot

    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    import_letac(tree, tmp_path / "one")
    if not _one_element_arrays_are_scalars():  # numpy 2: LeRobot 0.4.4 cannot save a (1,) feature
        with pytest.raises(UsageError, match=r"a one-sensor dataset has one opening per frame, and LeRobot 0\.4\.4 "
                                             r"saves a one-value feature with float\(array\), which numpy .* refuses"):
            export_lerobot(tmp_path / "one", tmp_path / "lr", repo_id="gripkit/one")
        assert not (tmp_path / "lr").exists() and not (tmp_path / ".lr.partial").exists()
        return
    subs = [s for t in open_dataset(tmp_path / "one").trials() for s in t.sub_trials() if s.status == "complete"]
    written = export_lerobot(tmp_path / "one", tmp_path / "lr", repo_id="gripkit/one")
    back = LeRobotDataset("gripkit/one", root=tmp_path / "lr")
    assert (back.num_episodes, back.num_frames) == (written.episodes, written.frames) == (
        len(subs), sum(len(s.frames) for s in subs))
    assert [k for k in back.features if k.startswith("observation.images.")] == ["observation.images.agent1"]
    first = subs[0].frames[0]
    state = back[0]["observation.state"]  # LeRobot 0.4.4 hands a one-value feature back as a scalar tensor
    assert state.numel() == 1 and float(state) == pytest.approx(first.measured_opening_mm[0])
    assert np.isnan(back[0]["observation.sensor_timestamps_s"].numpy()).all()  # an import has none: NaN


@pytest.mark.skipif(LEROBOT, reason="LeRobot's dataset API imports here; the export itself is tested instead")
def test_without_a_working_lerobot_the_export_is_one_line_and_writes_nothing(root: Path, tmp_path: Path) -> None:
    from gripkit.export.lerobot import export_lerobot

    with pytest.raises(UsageError, match=r"^the LeRobot format( needs LeRobot|: LeRobot's dataset API cannot be "
                                         r"imported here: )"):
        export_lerobot(root, tmp_path / "lr")
    result = subprocess.run(
        [sys.executable, "-m", "gripkit", "dataset", "export", str(root), "--format", "lerobot", "--out",
         str(tmp_path / "lr")], capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 2 and result.stdout == "" and result.stderr.count("\n") == 1
    assert result.stderr.startswith("gripkit: error: the LeRobot format (--format lerobot)")
    assert "pip install" in result.stderr or "torchvision" in result.stderr
    assert not (tmp_path / "lr").exists() and not (tmp_path / ".lr.partial").exists()
