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
from gripkit.control.bundle.weights import load_weights  # noqa: E402
from tests.train_data import FAST, one_error_line, run, sim_data  # noqa: E402


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return sim_data(tmp_path_factory)


@pytest.fixture(scope="module")
def trained(data: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished run folder (the bundle is run/weights.npz)."""
    out = tmp_path_factory.mktemp("trained") / "run"
    main(["train", str(data["wood"]), str(data["empty"]), "--out", str(out), *FAST])
    return out


def test_train_writes_a_run_folder_the_runtime_loads(trained: Path, data: dict[str, Path]) -> None:
    bundle = load_weights(trained / "weights.npz")
    card = bundle.model_card
    assert bundle.kind == "two-agent" and bundle.embedding_size == 20 and bundle.horizon == 15
    assert bundle.dt == pytest.approx(0.1) and bundle.image_size == (48, 48)
    assert card["sensor_serials"] == ["SIM1-0001", "SIM2-0002"]
    assert card["backbone"] == "small" and card["epochs"] == 2 and card["seed"] == 0 and card["exported_epoch"] == 2
    assert card["device"]["type"] == "cpu" and card["preprocessing"] == {"input": "difference"}
    split = card["split"]
    assert split["val_trials"] and not set(split["val_trials"]) & set(split["train_trials"])
    assert len(split["val_trials"]) + len(split["train_trials"]) == 6  # whole trials, never frames
    # drawn per material: wood (4 trials) and empty (2) each validate at least one
    assert {t.split("::")[0] for t in split["val_trials"]} == {str(data["wood"]), str(data["empty"])}
    metrics = card["validation"]
    assert set(metrics["overall"]) == {"model", "constant_target", "constant_displacement"}
    assert card["verdict"]["outcome"] in ("better", "not better")
    assert card["onnx_max_difference"] < 1e-3
    assert sorted(p.name for p in trained.iterdir()) == [
        ".lock", "checkpoints", "config.toml", "loss.png", "train.jsonl", "weights.npz"]
    epochs = [json.loads(line) for line in (trained / "train.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in epochs if r["type"] == "epoch"] == [1, 2]
    assert epochs[-1]["type"] == "result" and epochs[-1]["verdict"] == card["verdict"]
    assert [p.name for p in (trained / "checkpoints").iterdir()] == ["epoch_0002.pt"]  # the last one only


def test_the_config_as_run_repeats_the_run(
    trained: Path, data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """config.toml names the data and every setting: `--config` alone trains the same weights again."""
    text = (trained / "config.toml").read_text()
    assert f'"{data["wood"].resolve()}"' in text and "image_px = 48" in text and "epochs = 2" in text
    assert text.startswith("# gripkit train: the configuration this run was trained with.\n# Repeat it with: gripkit "
                           "train --config config.toml --out NEW_RUN"), "the command says how to repeat it"
    code, _, err = run(capsys, "train", "--config", str(trained / "config.toml"), "--out", str(tmp_path / "again"))
    assert code == 0, err
    first, again = load_weights(trained / "weights.npz"), load_weights(tmp_path / "again" / "weights.npz")
    np.testing.assert_allclose(again.L_q, first.L_q, atol=1e-10)
    assert (tmp_path / "again" / "config.toml").read_text() == text
    # an option given beside --config overrides the file's value
    code, _, err = run(capsys, "train", "--config", str(trained / "config.toml"), "--out", str(tmp_path / "more"),
                       "--epochs", "3")
    assert code == 0, err
    assert load_weights(tmp_path / "more" / "weights.npz").model_card["epochs"] == 3


def test_the_bundle_runs_in_weights_info_replay_and_run_controller(
    trained: Path, data: dict[str, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    weights = trained / "weights.npz"
    code, out, err = run(capsys, "weights", "info", str(weights))
    assert code == 0, err
    assert "constant_displacement" in out and "two-agent weights" in out
    assert "verdict: " in out  # the card's verdict, as training printed it
    code, out, err = run(capsys, "replay", "trial_001", "--dataset", str(data["wood"]), "--weights", str(weights))
    assert code == 0, err
    code, out, err = run(
        capsys, "run-controller", "--weights", str(weights), "--sim", "--object", "wood_block", "--hold", "1",
        "--grasp-timeout", "3", "--log", str(tmp_path / "run.jsonl"), "--json",
    )
    assert code in (0, 10, 11, 12, 13), err  # a 2-epoch model's verdict is not the point: it ran the bundle
    result = json.loads(out)
    assert result["controller"] == "two-agent"


def test_the_authors_batch_norm_head_trains_and_exports(data: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "bn"
    main(["train", str(data["wood"]), "--head-norm", "batch", "--out", str(out), *FAST])
    bundle = load_weights(out / "weights.npz")
    assert bundle.model_card["config"]["head_norm"] == "batch" and bundle.model_card["onnx_max_difference"] < 1e-3


def test_single_agent_training_learns_from_each_gripper(data: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "single"
    main(["train", str(data["wood"]), "--kind", "single", "--out", str(out), *FAST, "--json"])
    bundle = load_weights(out / "weights.npz")
    assert bundle.kind == "single" and bundle.model_card["sensor_serials"] == []
    # each frame of both sensors is a sample of its own
    from gripkit.dataset import open_dataset

    frames = sum(len(sub.frames) for trial in open_dataset(data["wood"]).trials() for sub in trial.sub_trials()
                 if sub.status == "complete")
    samples = bundle.model_card["samples"]
    assert samples["train"] + samples["validation"] == 2 * frames


def test_json_summary(data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "train", str(data["wood"]), "--out", str(tmp_path / "w"), *FAST, "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["epochs"] == 2 and summary["weights"] == str(tmp_path / "w" / "weights.npz")
    assert summary["config"] == str(tmp_path / "w" / "config.toml")
    assert summary["validation"]["overall"]["model"]["mae_mm"] >= 0
    assert summary["verdict"]["overall"]["scope"] == "overall"


def test_runs_are_never_overwritten_unasked(
    trained: Path, data: dict[str, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    before = {p.name: p.read_bytes() for p in trained.iterdir() if p.is_file()}
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(trained), *FAST)
    assert code == 2 and "already holds a finished run" in one_error_line(err)
    assert {p.name: p.read_bytes() for p in trained.iterdir() if p.is_file()} == before
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    for extra in ([], ["--force"]):
        code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(mine), *FAST, *extra)
        assert code == 2 and "not a training run's" in one_error_line(err)
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(tmp_path / "w.npz"), *FAST)
    assert code == 2 and "a run writes a folder" in one_error_line(err)
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(tmp_path / "no" / "w"), *FAST)
    assert code == 2 and "does not exist" in one_error_line(err)
    assert not (tmp_path / "no").exists()


def test_force_replaces_a_finished_run_only_once_the_new_one_finished(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "run"
    assert run(capsys, "train", str(data["wood"]), "--out", str(out), *FAST)[0] == 0
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}

    from gripkit.train import trainer

    real = trainer.paper_loss
    monkeypatch.setattr(trainer, "paper_loss", lambda o, t: real(o, t) * float("nan"))  # the new run diverges
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(out), *FAST, "--seed", "4", "--force")
    line = one_error_line(err)
    assert code == 6 and "diverged" in line and f"the run in {out} is untouched" in line
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # the staging folder is gone
    monkeypatch.setattr(trainer, "paper_loss", real)
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(out), *FAST, "--seed", "4", "--force")
    assert code == 0, err
    assert load_weights(out / "weights.npz").model_card["seed"] == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_resume_continues_exactly_where_a_run_stopped(data: dict[str, Path], tmp_path: Path) -> None:
    straight, split = tmp_path / "straight", tmp_path / "split"
    args = [str(data["wood"]), "--batch-size", "32", "--image-px", "48", "--threads", "1", "--early-stop", "0"]
    main(["train", *args, "--epochs", "2", "--out", str(straight)])
    main(["train", *args, "--epochs", "1", "--out", str(split)])
    main(["train", "--resume", str(split), "--epochs", "2"])  # the data and settings come from its config.toml
    a, b = load_weights(straight / "weights.npz"), load_weights(split / "weights.npz")
    for name in ("A_f", "L_q", "C_f", "L_qc"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-10)
    log = [json.loads(line) for line in (split / "train.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in log if r["type"] == "epoch"] == [1, 2]
    assert "epochs = 2" in (split / "config.toml").read_text()  # the configuration as run, extended


def test_resume_refuses_another_runs_folder_and_changes_nothing(
    trained: Path, data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    before = {p.relative_to(trained): p.read_bytes() for p in trained.rglob("*") if p.is_file()}
    cases = [
        (["--resume", str(trained), "--seed", "5"], "its run has --seed 0, not 5"),
        (["--resume", str(trained), "--lr", "0.5"], "that would be another run"),
        ([str(data["empty"]), "--resume", str(trained)], "its run trains on"),
        (["--resume", str(tmp_path)], "not a training run's folder"),
        (["--resume", str(trained), "--force"], "no --force or --config"),
        (["--resume", str(trained), "--out", str(tmp_path / "x")], "not both"),
    ]
    for args, words in cases:
        code, _, err = run(capsys, "train", *args)
        assert code == 2 and words in one_error_line(err), (args, err)
    assert {p.relative_to(trained): p.read_bytes() for p in trained.rglob("*") if p.is_file()} == before
    # the same paths holding other data: the checkpoint's fingerprint refuses it, before anything is written
    wood = tmp_path / "wood"
    shutil.copytree(data["wood"], wood)
    assert run(capsys, "train", str(wood), "--out", str(tmp_path / "run"), *FAST)[0] == 0
    sub = sorted(wood.glob("trial_001/sub_1_slip_*"))[0]
    frames = json.loads((sub / "frames.json").read_text())
    frames["frames"][1]["commanded_opening_mm"][0] += 0.01  # another fed velocity: other data
    (sub / "frames.json").write_text(json.dumps(frames))
    log = (tmp_path / "run" / "train.jsonl").read_bytes()
    code, _, err = run(capsys, "train", "--resume", str(tmp_path / "run"), "--epochs", "3")
    assert code == 2 and "belongs to another run (its training data differs)" in one_error_line(err)
    assert (tmp_path / "run" / "train.jsonl").read_bytes() == log


def test_bad_inputs_end_in_one_line(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "w")
    wood = str(data["wood"])
    cases = [
        ([str(tmp_path / "missing"), "--out", out], [], 5, "no such dataset"),
        ([wood, "--out", out], ["--val-material", "steel"], 2, "not in the data"),
        ([wood, "--out", out], ["--kind", "triple"], 2, "--kind"),
        ([wood, "--out", out], ["--backbone", "vgg"], 2, "--backbone"),
        ([wood, "--out", out], ["--head-norm", "group"], 2, "--head-norm"),
        ([wood, "--out", out], ["--input", "edges"], 2, "--input"),
        ([wood, "--out", out], ["--fed-velocity", "fast"], 2, "--fed-velocity"),
        ([wood, "--out", out], ["--device", "tpu"], 2, "--device"),
        ([wood, "--out", out], ["--epochs", "0"], 2, "--epochs"),
        ([wood, "--out", out], ["--lr", "nan"], 2, "--lr"),
        ([wood, "--out", out], ["--image-px", "8"], 2, "--image-px"),
        ([wood, "--out", out], ["--val-material", "wood"], 2, "leaves no trial to train on"),
        ([wood, wood, "--out", out], [], 5, "named twice"),
        ([wood], [], 2, "give --out DIR"),
        (["--out", out], [], 2, "no dataset given"),
        ([wood, "--out", out], ["--backbone", "resnet18", "--backbone-weights", str(tmp_path / "x.pth")],
         2, "no such file"),
        ([wood, "--out", out], ["--backbone", "resnet18", "--augment", "photometric"], 2,
         "augmentation (--augment) is for backbones trained end to end; resnet18's features are cached"),
        ([wood, "--out", out], ["--augment", "rotate"], 2, "--augment"),
    ]
    for args, extra, code, words in cases:
        got, _, err = run(capsys, "train", *args, *FAST, *extra)
        assert got == code, (args, extra, err)
        assert words in one_error_line(err), (args, extra, err)
    assert not (tmp_path / "w").exists(), "a refused run left its folder behind"


def test_device_cuda_without_a_gpu_is_refused_before_anything_is_written(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA: the refusal cannot happen here")
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(tmp_path / "w"), *FAST, "--device", "cuda")
    line = one_error_line(err)
    assert code == 2 and line.startswith("gripkit: error: the device cuda (--device cuda): torch ") and \
        line.endswith("sees no CUDA device here; use the device cpu (--device cpu)")
    assert not (tmp_path / "w").exists()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_a_cuda_run_agrees_with_a_cpu_run_of_the_same_seed(data: dict[str, Path], tmp_path: Path) -> None:
    for device in ("cpu", "cuda"):
        main(["train", str(data["wood"]), "--out", str(tmp_path / device), *FAST, "--device", device])
    cpu, cuda = (load_weights(tmp_path / d / "weights.npz") for d in ("cpu", "cuda"))
    assert cuda.model_card["device"]["type"] == "cuda" and cpu.model_card["device"]["type"] == "cpu"
    for name in ("A_f", "L_q", "C_f", "L_qc"):
        np.testing.assert_allclose(getattr(cuda, name), getattr(cpu, name), rtol=1e-3, atol=1e-4)
    mae = [b.model_card["validation"]["overall"]["model"]["mae_mm"] for b in (cpu, cuda)]
    assert mae[1] == pytest.approx(mae[0], abs=1e-3)


def test_datasets_of_different_rigs_are_refused(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "other"
    shutil.copytree(data["empty"], other)
    meta = json.loads((other / "dataset.json").read_text())
    sensors = [agent["sensor"] for agent in meta["rig"]["agents"]]
    sensors[0]["serial"], sensors[1]["serial"] = "SIM2-0002", "SIM1-0001"
    (other / "dataset.json").write_text(json.dumps(meta))
    code, _, err = run(capsys, "train", str(data["wood"]), str(other), "--out", str(tmp_path / "w"), *FAST)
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
    code, _, err = run(capsys, "train", str(broken), "--out", str(tmp_path / "w"), *FAST)
    assert code == 5 and "no complete sub-trial" in one_error_line(err)


def test_a_non_finite_loss_stops_the_run_and_keeps_the_last_checkpoint(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Adam's bounded steps do not diverge on demand, so the loss is made NaN once epoch 1 is checkpointed."""
    from gripkit.train import trainer

    real_loss = trainer.paper_loss
    out = tmp_path / "w"

    def failing(openings, target):
        loss = real_loss(openings, target)
        return loss * float("nan") if (out / "checkpoints" / "epoch_0001.pt").exists() else loss

    monkeypatch.setattr(trainer, "paper_loss", failing)
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(out), *FAST)
    line = one_error_line(err)
    assert code == 6 and "diverged at epoch 2" in line and "nan" in line
    assert line.endswith(f"is kept; continue it by resuming (--resume) {out}"), line
    assert "(try a smaller learning rate (--lr) than " in line
    assert not (out / "weights.npz").exists()
    assert [p.name for p in (out / "checkpoints").iterdir()] == ["epoch_0001.pt"]


def test_a_non_finite_validation_loss_is_divergence_too(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Training batches finite, validation NaN (evaluated without gradients): exit 6 naming it, not a log
    that cannot be written."""
    from gripkit.train import trainer

    real_loss = trainer.paper_loss

    def failing(openings, target):
        loss = real_loss(openings, target)
        return loss if torch.is_grad_enabled() else loss * float("nan")

    monkeypatch.setattr(trainer, "paper_loss", failing)
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(tmp_path / "w"), *FAST)
    line = one_error_line(err)
    assert code == 6 and "diverged at epoch 1: the validation loss is nan" in line
    assert not (tmp_path / "w").exists()  # no epoch finished: nothing is left


def test_absurd_recorded_values_are_refused_naming_the_frame(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(data["wood"], broken)
    sub = sorted(broken.glob("trial_002/sub_1_slip_*"))[0]
    frames = json.loads((sub / "frames.json").read_text())
    frames["frames"][3]["commanded_opening_mm"][0] = 1e300
    (sub / "frames.json").write_text(json.dumps(frames))
    code, _, err = run(capsys, "train", str(broken), "--out", str(tmp_path / "w"), *FAST)
    line = one_error_line(err)
    assert code == 5 and "trial_002" in line and "velocity" in line


def _cli(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", "from gripkit.cli import main; main()", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs,
    )


def test_ctrl_c_keeps_the_last_checkpoint_and_resume_finishes(data: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "w"
    args = ["train", str(data["wood"]), "--out", str(out), "--batch-size", "32", "--image-px", "48", "--threads", "1"]
    proc = _cli(*args, "--epochs", "500", "--early-stop", "0")
    deadline = time.monotonic() + 240
    while not list((out / "checkpoints").glob("epoch_*.pt")) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130
    line = one_error_line(err)
    assert f"continue it by resuming (--resume) {out}" in line and "no bundle written" in line
    assert not (out / "weights.npz").exists()
    kept = sorted((out / "checkpoints").glob("epoch_*.pt"))
    assert len(kept) == 1 and not list((out / "checkpoints").glob(".*.tmp"))
    torch.load(kept[-1], weights_only=True)  # loadable
    last = int(kept[-1].stem.split("_")[1])
    main(["train", "--resume", str(out), "--epochs", str(last + 1)])
    assert load_weights(out / "weights.npz").model_card["epochs"] == last + 1


def test_a_killed_forced_run_leaves_the_old_run_whole(data: dict[str, Path], tmp_path: Path) -> None:
    """kill -9 in the middle of a --force run: the old run is untouched, and the next --force clears the staging
    folder the killed run left."""
    out = tmp_path / "run"
    main(["train", str(data["wood"]), "--out", str(out), *FAST])
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    args = ["train", str(data["wood"]), "--out", str(out), "--batch-size", "32", "--image-px", "48", "--threads", "1",
            "--force", "--seed", "7"]
    proc = _cli(*args, "--epochs", "500", "--early-stop", "0")
    staging = tmp_path / ".run.replacing"
    deadline = time.monotonic() + 240
    while not list((staging / "checkpoints").glob("epoch_*.pt")) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    proc.kill()
    proc.communicate(timeout=60)
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    main([*args, "--epochs", "1"])
    assert load_weights(out / "weights.npz").model_card["seed"] == 7
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_forced_run_killed_between_its_renames_gets_the_old_run_back(
    trained: Path, data: dict[str, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """kill -9 after the old run was moved aside and before the new one took its name: the next command puts the
    old run back before it looks, so without --force it is refused and the old run is whole."""
    out = tmp_path / "run"
    shutil.copytree(trained, out)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    os.replace(out, tmp_path / ".run.replaced")
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(out), *FAST)
    assert code == 2 and "already holds a finished run" in one_error_line(err)
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_run_moved_aside_by_a_replacement_still_finishing_is_left_alone(
    trained: Path, data: dict[str, Path], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """Between a finishing --force run's two renames its lock travels with the old run: another command meets it
    held and is refused, rather than putting the old run back under the finishing one."""
    import fcntl

    out = tmp_path / "run"
    shutil.copytree(trained, out)
    aside = tmp_path / ".run.replaced"
    os.replace(out, aside)
    fd = os.open(aside / ".lock", os.O_RDWR | os.O_CREAT, 0o644)  # the finishing run's claim
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(out), *FAST)
    finally:
        os.close(fd)
    assert code == 2 and "another gripkit train is running" in one_error_line(err)
    assert aside.is_dir() and not out.exists()


def test_two_runs_in_one_folder_are_refused(data: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "w"
    proc = _cli("train", str(data["wood"]), "--out", str(out), "--batch-size", "32", "--image-px", "48",
                "--threads", "1", "--epochs", "500", "--early-stop", "0")
    try:
        deadline = time.monotonic() + 240
        while not list((out / "checkpoints").glob("epoch_*.pt")) and time.monotonic() < deadline:
            time.sleep(0.1)
        second = subprocess.run(
            [sys.executable, "-c", "from gripkit.cli import main; main()", "train", "--resume", str(out)],
            capture_output=True, text=True, timeout=120,
        )
        assert second.returncode == 2 and "another gripkit train is running" in one_error_line(second.stderr)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=120)


def test_a_full_disk_while_checkpointing_is_one_line(data: dict[str, Path], tiny_disk: Path) -> None:
    out = tiny_disk / "w"
    proc = _cli("train", str(data["wood"]), "--out", str(out), *FAST, "--epochs", "5")
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 5, err
    line = one_error_line(err)
    assert "cannot write" in line and "No space left on device" in line
    assert not (out / "weights.npz").exists() and not list(out.rglob(".*.tmp"))
    kept = sorted((out / "checkpoints").glob("epoch_*.pt"))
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
        [sys.executable, "-c", hide, "train", str(data["wood"]), "--out", str(tmp_path / "w")],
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
    from gripkit.dataset import open_dataset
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
    cache, out = tmp_path / "cache", tmp_path / "w"
    args = ["train", str(data["wood"]), "--backbone", "resnet18", "--backbone-weights", str(resnet18_file),
            "--cache", str(cache), "--out", str(out), "--input", "frame", *FAST]  # the frames themselves are cached
    main(args)
    shards = sorted(cache.rglob("shard_*.npz"))
    assert shards
    cached = sum(len(np.load(s)["keys"]) for s in shards)
    assert cached == len(distinct_images(data["wood"]))  # every image of the dataset, once
    first = load_weights(out / "weights.npz")
    assert first.model_card["backbone"] == "resnet18"
    assert first.model_card["backbone_weights"]["file"] == resnet18_file.name
    main([*args, "--force"])
    assert sorted(cache.rglob("shard_*.npz")) == shards  # the second run computed nothing
    second = load_weights(out / "weights.npz")
    assert second.model_card["training_data_hash"] == first.model_card["training_data_hash"]
    np.testing.assert_allclose(second.A_f, first.A_f, atol=1e-10)  # same features, same seed: same run


def test_a_resnet_is_found_in_torchs_cache_and_never_downloaded(
    data: dict[str, Path], resnet18_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    home = tmp_path / "torch-home"
    monkeypatch.setenv("TORCH_HOME", str(home))
    base = ["train", str(data["wood"]), "--backbone", "resnet18", "--cache", str(tmp_path / "c"), *FAST]
    code, _, err = run(capsys, *base, "--out", str(tmp_path / "a"))
    line = one_error_line(err)
    assert code == 2 and "nothing is downloaded" in line and str(home / "hub" / "checkpoints") in line
    assert "resnet18-f37072fd.pth" in line  # the file torchvision's ImageNet weights come as, by name
    (home / "hub" / "checkpoints").mkdir(parents=True)
    shutil.copy(resnet18_file, home / "hub" / "checkpoints" / resnet18_file.name)
    code, _, err = run(capsys, *base, "--out", str(tmp_path / "b"))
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
            "--out", str(tmp_path / "w"), *FAST,
        )
        assert code == 2 and words in one_error_line(err), err


def test_a_pack_trains_like_its_folder(data: dict[str, Path], tmp_path: Path) -> None:
    pack = tmp_path / "wood.h5"
    main(["dataset", "pack", str(data["wood"]), "--out", str(pack)])
    main(["train", str(pack), "--out", str(tmp_path / "p"), *FAST])
    main(["train", str(data["wood"]), "--out", str(tmp_path / "f"), *FAST])
    from_pack, from_folder = load_weights(tmp_path / "p" / "weights.npz"), load_weights(tmp_path / "f" / "weights.npz")
    assert from_pack.model_card["training_data_hash"] == from_folder.model_card["training_data_hash"]
    np.testing.assert_allclose(from_pack.L_q, from_folder.L_q, atol=1e-10)


def test_run_controller_warns_when_the_encoder_cannot_keep_up(trained: Path) -> None:
    from gripkit.commands.control import _warn_if_encoder_slow
    from gripkit.control.encoder import TactileEncoder

    encoder = TactileEncoder.from_bundle(load_weights(trained / "weights.npz"))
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
        (("--target-rule", "median"), "--target-rule must be one of margin, paper, got 'median'"),
        (("--target-margin-counts", "11"), "--target-margin-counts must be a number in 0..10 counts, got 11.0"),
        (("--target-margin-counts", "-1"), "--target-margin-counts must be a number in 0..10 counts, got -1.0"),
        (("--target-margin-counts", "nan"), "--target-margin-counts must be a number in 0..10 counts, got nan"),
    ],
)
def test_a_bad_target_rule_is_one_line_and_writes_nothing(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str], args: tuple[str, ...], words: str
) -> None:
    out = tmp_path / "w"
    code, _, err = run(capsys, "train", str(data["wood"]), "--out", str(out), *FAST, *args)
    assert code == 2 and words in one_error_line(err)
    assert list(tmp_path.iterdir()) == []


def test_the_target_rule_and_margin_reach_the_model_card(data: dict[str, Path], tmp_path: Path) -> None:
    """The default rule trains toward the slippage opening less two counts; the paper's toward it; both are
    written in the card, and the train command's default margin is the labels' one."""
    import inspect

    from gripkit.commands import train as train_command
    from gripkit.dataset.labels import DEFAULT_MARGIN_COUNTS
    from gripkit.train.settings import default_of

    options = inspect.signature(train_command.train).parameters
    assert "--target-margin-counts" in options["target_margin_counts"].default.param_decls
    assert default_of("target_margin_counts") == DEFAULT_MARGIN_COUNTS
    out = tmp_path / "paper"
    main(["train", str(data["wood"]), "--out", str(out), *FAST, "--target-rule", "paper"])
    card = load_weights(out / "weights.npz").model_card
    assert card["targets"] == {"target_rule": "paper", "target_margin_counts": 2.0}
