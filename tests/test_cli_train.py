"""`gripkit train` end to end: real simulated datasets, a real (small) model trained for a few epochs, its bundle
loaded by `weights info`, `replay` and `run-controller`; every bad input and stop ends in one line."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the training extra (torch) is not installed")

from gripkit.cli import main  # noqa: E402
from gripkit.collect.protocol import load_protocol  # noqa: E402
from gripkit.control.weights import load_weights  # noqa: E402

FAST = ["--epochs", "2", "--batch-size", "32", "--image-px", "48", "--threads", "1"]


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("gripkit: error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Wood (4 trials) and empty (2 trials) recorded on the simulated rig with 5 pairs per sub-trial."""
    root = tmp_path_factory.mktemp("train-data")
    protocol = root / "five.toml"
    text = Path(load_protocol().source).read_text().replace("pairs_per_sub_trial = 25", "pairs_per_sub_trial = 5")
    protocol.write_text(text)
    out = {}
    for material, trials in (("wood", 4), ("empty", 2)):
        folder = root / material
        main(["collect", "--sim", "--material", material, "--trials", str(trials), "--seed", "3",
              "--protocol", str(protocol), "--out", str(folder), "--quiet"])
        out[material] = folder
    return out


@pytest.fixture(scope="module")
def trained(data: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("trained") / "w.npz"
    main(["train", str(data["wood"]), str(data["empty"]), "--out", str(out), *FAST])
    return out


def test_train_writes_a_bundle_the_runtime_loads(trained: Path, data: dict[str, Path]) -> None:
    bundle = load_weights(trained)
    card = bundle.model_card
    assert bundle.kind == "two-agent" and bundle.embedding_size == 20 and bundle.horizon == 15
    assert bundle.dt == pytest.approx(0.1) and bundle.image_size == (48, 48)
    assert card["sensor_serials"] == ["SIM1-0001", "SIM2-0002"]
    assert card["backbone"] == "small" and card["epochs"] == 2 and card["seed"] == 0
    split = card["split"]
    assert split["val_trials"] and not set(split["val_trials"]) & set(split["train_trials"])
    assert len(split["val_trials"]) + len(split["train_trials"]) == 6  # whole trials, never frames
    metrics = card["validation"]
    assert set(metrics["overall"]) == {"model", "constant_target", "constant_displacement"}
    assert card["onnx_max_difference"] < 1e-3
    for name in ("w.train.jsonl", "w.loss.png"):
        assert (trained.parent / name).stat().st_size > 0
    epochs = [json.loads(line) for line in (trained.parent / "w.train.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in epochs if r["type"] == "epoch"] == [1, 2]
    assert sorted(p.name for p in (trained.parent / "w.ckpt").iterdir()) == ["epoch_0001.pt", "epoch_0002.pt"]


def test_the_bundle_runs_in_weights_info_replay_and_run_controller(
    trained: Path, data: dict[str, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, out, err = run(capsys, "weights", "info", str(trained))
    assert code == 0, err
    assert "constant_displacement" in out and "two-agent weights" in out
    code, out, err = run(capsys, "replay", "trial_001", "--dataset", str(data["wood"]), "--weights", str(trained))
    assert code == 0, err
    code, out, err = run(
        capsys, "run-controller", "--weights", str(trained), "--sim", "--object", "wood_block", "--hold", "1",
        "--grasp-timeout", "3", "--log", str(tmp_path / "run.jsonl"), "--json",
    )
    assert code in (0, 10, 11, 12, 13), err  # a 2-epoch model's verdict is not the point: it ran the bundle
    result = json.loads(out)
    assert result["controller"] == "two-agent"


def test_the_authors_batch_norm_head_trains_and_exports(data: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "bn.npz"
    main(["train", str(data["wood"]), "--head-norm", "batch", "--out", str(out), *FAST])
    bundle = load_weights(out)
    assert bundle.model_card["config"]["head_norm"] == "batch" and bundle.model_card["onnx_max_difference"] < 1e-3


def test_single_agent_training_learns_from_each_gripper(data: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "single.npz"
    main(["train", str(data["wood"]), "--kind", "single", "--out", str(out), *FAST, "--json"])
    bundle = load_weights(out)
    assert bundle.kind == "single" and bundle.model_card["sensor_serials"] == []
    # each frame of both sensors is a sample: every frame of the 4 trials' complete sub-trials, twice
    from gripkit.collect.dataset import open_dataset

    frames = sum(len(s.frames) for t in open_dataset(data["wood"]).trials() for s in t.sub_trials())
    samples = bundle.model_card["samples"]
    assert frames >= 4 * 4 * 5 and samples["train"] + samples["validation"] == 2 * frames


def test_json_summary(data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "train", str(data["wood"]), "--out", str(tmp_path / "w.npz"), *FAST, "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["epochs"] == 2 and summary["weights"].endswith("w.npz")
    assert summary["validation"]["overall"]["model"]["mae_mm"] >= 0


def test_outputs_are_never_overwritten_unasked(
    trained: Path, data: dict[str, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    before = trained.read_bytes()
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(trained), *FAST)
    assert code == 2 and "already exists" in one_error_line(err)
    assert trained.read_bytes() == before
    other = tmp_path / "notes.npz"
    other.write_text("mine")
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(other), *FAST)
    assert code == 2 and other.read_text() == "mine"
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(other), *FAST, "--force")
    assert code == 0, err
    assert load_weights(other).kind == "two-agent"
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(tmp_path / "no" / "w.npz"), *FAST)
    assert code == 2 and "does not exist" in one_error_line(err)
    assert not (tmp_path / "no").exists()


def test_resume_continues_exactly_where_a_run_stopped(data: dict[str, Path], tmp_path: Path) -> None:
    straight, split = tmp_path / "straight.npz", tmp_path / "split.npz"
    args = [str(data["wood"]), "--batch-size", "32", "--image-px", "48", "--threads", "1"]
    main(["train", *args, "--epochs", "2", "--out", str(straight)])
    main(["train", *args, "--epochs", "1", "--out", str(split)])
    main(["train", *args, "--epochs", "2", "--out", str(split), "--resume"])
    a, b = load_weights(straight), load_weights(split)
    for name in ("A_f", "L_q", "C_f", "L_qc"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-10)
    log = [json.loads(line) for line in (tmp_path / "split.train.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in log if r["type"] == "epoch"] == [1, 2]


def test_resume_refuses_another_runs_checkpoints(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "w.npz"
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(out), *FAST, "--resume")
    assert code == 6 and "no checkpoint" in one_error_line(err)
    main(["train", str(data["wood"]), "--out", str(out), *FAST])
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(out), *FAST, "--seed", "5", "--resume")
    assert code == 6 and "belongs to another run" in one_error_line(err)


def test_bad_inputs_end_in_one_line(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "w.npz")
    wood = str(data["wood"])
    cases = [
        ([str(tmp_path / "missing"), "--out", out], [], 5, "no such dataset"),
        ([wood, "--out", out], ["--val-material", "steel"], 2, "not in the data"),
        ([wood, "--out", out], ["--kind", "triple"], 2, "--kind"),
        ([wood, "--out", out], ["--backbone", "vgg"], 2, "--backbone"),
        ([wood, "--out", out], ["--head-norm", "group"], 2, "--head-norm"),
        ([wood, "--out", out], ["--epochs", "0"], 2, "--epochs"),
        ([wood, "--out", out], ["--lr", "nan"], 2, "--lr"),
        ([wood, "--out", out], ["--image-px", "8"], 2, "--image-px"),
        ([wood, "--out", out], ["--val-fraction", "0.01"], 2, "validation or training would be empty"),
        ([wood, "--out", out], ["--val-material", "wood"], 2, "leaves no trial to train on"),
        ([wood, wood, "--out", out], [], 5, "named twice"),
        ([wood, "--out", str(tmp_path / "w.txt")], [], 2, ".npz"),
        ([wood, "--out", out], ["--backbone", "resnet18", "--backbone-weights", str(tmp_path / "x.pth")],
         2, "no such file"),
    ]
    for args, extra, code, words in cases:
        got, _, err = run(capsys, "train", *args, *FAST, *extra)
        assert got == code, (args, extra, err)
        assert words in one_error_line(err), (args, extra, err)
    assert not list(tmp_path.glob("w.*")), "a refused run left files behind"


def test_datasets_of_different_rigs_are_refused(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "other"
    shutil.copytree(data["empty"], other)
    meta = json.loads((other / "dataset.json").read_text())
    sensors = [agent["sensor"] for agent in meta["rig"]["agents"]]
    sensors[0]["serial"], sensors[1]["serial"] = "SIM2-0002", "SIM1-0001"
    (other / "dataset.json").write_text(json.dumps(meta))
    code, _, err = run(capsys, "train", str(data["wood"]), str(other), "--out", str(tmp_path / "w.npz"), *FAST)
    line = one_error_line(err)
    assert code == 5 and "agent 1 = SIM2-0002" in line and "agent 1 = SIM1-0001" in line


def test_only_interrupted_data_is_refused(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(data["wood"], broken)
    for sub in broken.glob("trial_*/sub_*_slip_*"):
        frames = json.loads((sub / "frames.json").read_text())
        frames["status"] = "interrupted"
        (sub / "frames.json").write_text(json.dumps(frames))
        sub.rename(sub.with_name(f"sub_{frames['sub_trial']}_interrupted"))
    code, _, err = run(capsys, "train", str(broken), "--out", str(tmp_path / "w.npz"), *FAST)
    assert code == 5 and "no complete sub-trial" in one_error_line(err)


def test_a_non_finite_loss_stops_the_run_and_keeps_the_last_checkpoint(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Adam's bounded steps do not diverge on demand, so the loss is made NaN from epoch 2 on."""
    from gripkit.train import trainer

    real_loss, real_epoch, epochs = trainer.paper_loss, trainer._train_epoch, {"n": 0}

    def counted(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        epochs["n"] += 1
        return real_epoch(*args, **kwargs)

    def failing(openings, target):  # noqa: ANN001, ANN202
        loss = real_loss(openings, target)
        return loss * float("nan") if epochs["n"] >= 2 else loss

    monkeypatch.setattr(trainer, "_train_epoch", counted)
    monkeypatch.setattr(trainer, "paper_loss", failing)
    out = tmp_path / "w.npz"
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(out), *FAST)
    line = one_error_line(err)
    assert code == 6 and "diverged at epoch 2" in line and "nan" in line
    assert not out.exists()
    assert [p.name for p in (tmp_path / "w.ckpt").iterdir()] == ["epoch_0001.pt"]


def test_absurd_recorded_values_are_refused_naming_the_frame(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(data["wood"], broken)
    sub = sorted(broken.glob("trial_002/sub_1_slip_*"))[0]
    frames = json.loads((sub / "frames.json").read_text())
    frames["frames"][3]["commanded_opening_mm"][0] = 1e300
    (sub / "frames.json").write_text(json.dumps(frames))
    code, _, err = run(capsys, "train", str(broken), "--out", str(tmp_path / "w.npz"), *FAST)
    line = one_error_line(err)
    assert code == 5 and "trial_002" in line and "velocity" in line


def _cli(*args: str, **kwargs) -> subprocess.Popen:  # noqa: ANN003
    return subprocess.Popen(
        [sys.executable, "-c", "from gripkit.cli import main; main()", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs,
    )


def test_ctrl_c_keeps_the_last_checkpoint_and_resume_finishes(data: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "w.npz"
    args = ["train", str(data["wood"]), "--out", str(out), "--batch-size", "32", "--image-px", "48", "--threads", "1"]
    proc = _cli(*args, "--epochs", "500")
    deadline = time.monotonic() + 240
    while not list((tmp_path / "w.ckpt").glob("epoch_*.pt")) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    line = one_error_line(err)
    assert "--resume" in line and "no bundle written" in line
    assert not out.exists()
    kept = sorted((tmp_path / "w.ckpt").glob("epoch_*.pt"))
    assert kept and not list((tmp_path / "w.ckpt").glob(".*.tmp"))
    torch.load(kept[-1], weights_only=True)  # loadable
    last = int(kept[-1].stem.split("_")[1])
    main([*args, "--epochs", str(last + 1), "--resume"])
    assert load_weights(out).model_card["epochs"] == last + 1


def test_a_full_disk_while_checkpointing_is_one_line(data: dict[str, Path], tiny_disk: Path) -> None:
    out = tiny_disk / "w.npz"
    proc = _cli("train", str(data["wood"]), "--out", str(out), *FAST, "--epochs", "5")
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 5, err
    line = one_error_line(err)
    assert "cannot write checkpoint" in line and "No space left on device" in line
    assert not out.exists() and not list((tiny_disk / "w.ckpt").glob(".*.tmp"))
    kept = sorted((tiny_disk / "w.ckpt").glob("epoch_*.pt"))
    if kept:  # whatever fitted is whole
        assert "is intact" in line
        torch.load(kept[-1], weights_only=True)


def test_without_torch_the_command_names_the_extra(data: dict[str, Path], tmp_path: Path) -> None:
    hide = (
        "import sys\n"
        "class Hide:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'torch' or name.startswith('torch.'):\n"
        "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
        "sys.meta_path.insert(0, Hide())\n"
        "from gripkit.cli import main; main()\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", hide, "train", str(data["wood"]), "--out", str(tmp_path / "w.npz")],
        capture_output=True, text=True, timeout=60, env={**os.environ},
    )
    assert proc.returncode == 2
    assert "pip install 'gripkit[train]'" in one_error_line(proc.stderr)


def test_the_runtime_never_imports_torch() -> None:
    code = (
        "import sys\n"
        "import gripkit.cli, gripkit.commands.weights, gripkit.control.baselines, gripkit.control.loop\n"
        "import gripkit.replay, gripkit.train.metrics\n"
        "print('torch' in sys.modules)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.stdout.strip() == "False", proc.stderr


@pytest.fixture(scope="module")
def resnet18_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ResNet-18 checkpoint in torchvision's layout (random weights: no ImageNet file may be downloaded here)."""
    from gripkit.train.backbones import SPECS

    torch.manual_seed(0)
    state = SPECS["resnet18"].build().state_dict()
    state["fc.weight"], state["fc.bias"] = torch.zeros(1000, 512), torch.zeros(1000)
    path = tmp_path_factory.mktemp("hub") / "resnet18-f37072fd.pth"
    torch.save(state, path)
    return path


def distinct_images(root: Path) -> set[bytes]:
    from gripkit.collect.dataset import open_dataset
    from gripkit.train.features import image_key

    keys = set()
    for trial in open_dataset(root).trials():
        for sub in trial.sub_trials():
            for record in sub.frames:
                keys.update(image_key(image) for image in sub.load_images(record.index))
    return keys


def test_frozen_resnet_features_are_cached_and_reused(
    data: dict[str, Path], resnet18_file: Path, tmp_path: Path
) -> None:
    cache, out = tmp_path / "cache", tmp_path / "w.npz"
    args = ["train", str(data["wood"]), "--backbone", "resnet18", "--backbone-weights", str(resnet18_file),
            "--cache", str(cache), "--out", str(out), *FAST]
    main(args)
    shards = sorted(cache.rglob("shard_*.npz"))
    assert shards
    cached = sum(len(np.load(s)["keys"]) for s in shards)
    assert cached == len(distinct_images(data["wood"]))  # every image of the dataset, once
    first = load_weights(out)
    assert first.model_card["backbone"] == "resnet18"
    assert first.model_card["backbone_weights"]["file"] == resnet18_file.name
    main([*args, "--force"])
    assert sorted(cache.rglob("shard_*.npz")) == shards  # the second run computed nothing
    second = load_weights(out)
    assert second.model_card["training_data_hash"] == first.model_card["training_data_hash"]
    np.testing.assert_allclose(second.A_f, first.A_f, atol=1e-10)  # same features, same seed: same run


def test_a_resnet_is_found_in_torchs_cache_and_never_downloaded(
    data: dict[str, Path], resnet18_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    home = tmp_path / "torch-home"
    monkeypatch.setenv("TORCH_HOME", str(home))
    base = ["train", str(data["wood"]), "--backbone", "resnet18", "--cache", str(tmp_path / "c"), *FAST]
    code, _, err = run(capsys, *base, "--out", str(tmp_path / "a.npz"))
    line = one_error_line(err)
    assert code == 2 and "nothing is downloaded" in line and str(home / "hub" / "checkpoints") in line
    (home / "hub" / "checkpoints").mkdir(parents=True)
    shutil.copy(resnet18_file, home / "hub" / "checkpoints" / resnet18_file.name)
    code, _, err = run(capsys, *base, "--out", str(tmp_path / "b.npz"))
    assert code == 0, err


def test_backbone_weights_of_the_wrong_kind_are_refused(
    data: dict[str, Path], resnet18_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    not_torch = tmp_path / "notes.pth"
    not_torch.write_text("not a checkpoint")
    for given, words in ((resnet18_file, "not resnet152 weights"), (not_torch, "cannot be read")):
        backbone = "resnet152" if given == resnet18_file else "resnet18"
        code, _, err = run(
            capsys, "train", str(data["wood"]), "--backbone", backbone, "--backbone-weights", str(given),
            "--out", str(tmp_path / "w.npz"), *FAST,
        )
        assert code == 2 and words in one_error_line(err), err


def test_a_pack_trains_like_its_folder(data: dict[str, Path], tmp_path: Path) -> None:
    pack = tmp_path / "wood.h5"
    main(["dataset", "pack", str(data["wood"]), "--out", str(pack)])
    main(["train", str(pack), "--out", str(tmp_path / "p.npz"), *FAST])
    main(["train", str(data["wood"]), "--out", str(tmp_path / "f.npz"), *FAST])
    from_pack, from_folder = load_weights(tmp_path / "p.npz"), load_weights(tmp_path / "f.npz")
    assert from_pack.model_card["training_data_hash"] == from_folder.model_card["training_data_hash"]
    np.testing.assert_allclose(from_pack.L_q, from_folder.L_q, atol=1e-10)


def test_run_controller_warns_when_the_encoder_cannot_keep_up(trained: Path) -> None:
    from gripkit.commands.control import _warn_if_encoder_slow
    from gripkit.control.encoder import TactileEncoder

    encoder = TactileEncoder.from_bundle(load_weights(trained))
    proc_err = []

    class Err:
        def write(self, text: str) -> None:
            proc_err.append(text)

    stderr, sys.stderr = sys.stderr, Err()
    try:
        _warn_if_encoder_slow(encoder, 1.0)  # a 1 s period: any encoder keeps up
        assert not proc_err
        _warn_if_encoder_slow(encoder, 1e-6)
    finally:
        sys.stderr = stderr
    assert len(proc_err) == 1 and proc_err[0].startswith("gripkit: warning: the encoder takes")


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--target-rule", "median"), "target rule 'median' is not one of margin, paper"),
        (("--target-margin-counts", "11"), "target margin must be 0 to 10 gripper counts, got 11.0"),
        (("--target-margin-counts", "-1"), "target margin must be 0 to 10 gripper counts, got -1.0"),
        (("--target-margin-counts", "nan"), "target margin must be 0 to 10 gripper counts, got nan"),
    ],
)
def test_a_bad_target_rule_is_one_line_and_writes_nothing(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], args: tuple[str, ...], words: str
) -> None:
    out = tmp_path / "w.npz"
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(out), *FAST, *args)
    assert code == 2 and words in one_error_line(err)
    assert list(tmp_path.iterdir()) == []


def test_the_target_rule_and_margin_reach_the_model_card(data: dict[str, Path], tmp_path: Path) -> None:
    """The default rule trains toward the slippage opening less two counts; the paper's toward it; both are
    written in the card, and the train command's default margin is the labels' one."""
    import inspect

    from gripkit.collect.labels import DEFAULT_MARGIN_COUNTS
    from gripkit.commands import train as train_command

    options = inspect.signature(train_command.train).parameters
    assert options["target_margin_counts"].default.default == DEFAULT_MARGIN_COUNTS
    out = tmp_path / "paper.npz"
    main(["train", str(data["wood"]), "--out", str(out), *FAST, "--target-rule", "paper"])
    card = load_weights(out).model_card
    assert card["targets"] == {"target_rule": "paper", "target_margin_counts": 2.0}
