"""The training settings' one declaration: the command's options, the run's config.toml and its checks; the
verdict against the baselines; the progress lines a run prints off a terminal."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest

from gripkit.console import NOTE
from gripkit.errors import UsageError
from gripkit.train.config_file import config_text, read_config
from gripkit.train.metrics import Outcome, verdict
from gripkit.train.settings import TrainConfig, declared, default_of, flag
from tests.train_data import FAST, one_error_line, run, sim_data


def test_every_setting_is_an_option_with_its_declared_default(capsys: pytest.CaptureFixture[str]) -> None:
    import inspect

    from gripkit.commands import train

    parameters = inspect.signature(train.train).parameters
    for spec in declared():
        option = parameters[spec.name].default
        assert flag(spec.name) in option.param_decls[0], spec.name
        assert option.default is None  # "not given": the declaration's default applies
        default = default_of(spec.name)
        if default is not None and spec.kind is not bool:
            assert f"Default: {spec.show_default()}." in option.help, spec.name
        if spec.low is not None or spec.choices:
            assert f"({spec.describe()})" in option.help, spec.name
    code, out, _ = run(capsys, "train", "--help")
    assert code == 0 and "--early-stop" in out and "--fed-velocity" in out and "--device" in out


def test_a_config_file_round_trips(tmp_path: Path) -> None:
    config = TrainConfig(kind="single", image_px=64, lr=3e-4, augment="all", input="difference", val_material="gel",
                         backbone_weights="/data/resnet18-f37072fd.pth", seed=2**32 - 1)
    path = tmp_path / "config.toml"
    path.write_text(config_text(config, ["/data/letac", "/data/my rig's \"wood\""]))
    values, datasets = read_config(path)
    assert TrainConfig(**values) == config
    assert datasets == [Path("/data/letac"), Path("/data/my rig's \"wood\"")]
    path.write_text(config_text(TrainConfig(), ["/d"]))
    assert TrainConfig(**read_config(path)[0]) == TrainConfig()  # None settings are left out, read back as None


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("lrr = 0.001\n", "unknown key lrr (did you mean lr?)"),
        ('lr = "fast"\n', "lr must be a number in 1e-12..10, got 'fast'"),
        ("epochs = 2.5\n", "epochs must be a whole number in 1..100000"),
        ('augment = true\n', "augment must be one of none, photometric, all"),
        ('kind = "triple"\n', "kind must be one of two-agent, single"),
        ("lr = nan\n", "lr must be a number"),
        ("lr = 0\n", "lr must be a number in 1e-12..10, got 0"),
        ('datasets = "wood"\n', "datasets must be a list of dataset paths"),
        ("[train]\nlr = 1\n", "unknown key train;"),
        ("lr = \n", "invalid TOML"),
        ("x = " + "[" * 50_000 + "]" * 50_000 + "\n", "larger than 64 KB"),
        ("x = " + "[" * 20_000 + "]" * 20_000 + "\n", "invalid TOML"),
    ],
)
def test_a_bad_config_file_is_one_line_naming_the_key(tmp_path: Path, text: str, words: str) -> None:
    path = tmp_path / "config.toml"
    path.write_text(text)
    with pytest.raises(UsageError) as caught:
        read_config(path)
    assert words in str(caught.value) and str(path) in str(caught.value)


def test_a_config_that_is_not_a_small_text_file(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"lr = 1\n\xff\xfe")
    for path, words in ((fifo, "not a regular file"), (binary, "not UTF-8"), (tmp_path / "none.toml", "no such"),
                        (tmp_path, "not a regular file")):
        with pytest.raises(UsageError, match=words):
            read_config(path)


def test_a_bad_config_given_to_train_changes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("torch")
    config = tmp_path / "config.toml"
    config.write_text('datasets = ["/nowhere"]\nlearning_rate = 0.1\n')
    code, _, err = run(capsys, "train", "--config", str(config), "--out", str(tmp_path / "run"))
    assert code == 2 and f"config file (--config) {config}: unknown key learning_rate" in one_error_line(err)
    assert not (tmp_path / "run").exists()


def test_a_resumed_runs_own_config_is_named_as_its_file_not_as_a_flag(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """Only a file given as --config is named by that flag; a resumed run's own config.toml was never one."""
    pytest.importorskip("torch")
    run_folder = tmp_path / "run"
    run_folder.mkdir()
    (run_folder / "config.toml").write_text("lrr = 0.001\n")
    code, _, err = run(capsys, "train", "--resume", str(run_folder))
    line = one_error_line(err)
    assert code == 2 and f"config file {run_folder / 'config.toml'}: unknown key lrr" in line and "--config" not in line


def _metrics(model: dict[str, float], target: dict[str, float], displacement: dict[str, float]) -> dict:
    def table(values: dict[str, float]) -> dict:
        return {key: {"mae_mm": value, "rmse_mm": value} for key, value in values.items() if key != "overall"}

    out: dict = {"rows": 10, "overall": {}, "per_material": {}, "per_agent": {}}
    for name, values in (("model", model), ("constant_target", target), ("constant_displacement", displacement)):
        out["overall"][name] = {"mae_mm": values["overall"], "rmse_mm": values["overall"]}
        out["per_material"][name] = table(values)
        out["per_agent"][name] = {"agent 1": {"mae_mm": values["overall"], "rmse_mm": values["overall"]}}
    return out


def test_the_verdict_names_every_scope_where_the_model_is_not_better() -> None:
    metrics = _metrics({"overall": 0.34, "wood": 0.569, "gel": 0.2, "foam": 0.5},
                       {"overall": 4.1, "wood": 2.9, "gel": 0.8, "foam": 0.4},
                       {"overall": 0.88, "wood": 0.578, "gel": 0.7, "foam": 0.5})
    judged = verdict(metrics)
    assert judged.overall.outcome is Outcome.BETTER and judged.overall.baseline == "constant_displacement"
    assert judged.overall.ratio == pytest.approx(0.34 / 0.88)
    assert [j.scope for j in judged.failing] == ["foam"]  # 0.5 against 0.4 (constant target): not better
    assert judged.outcome is Outcome.NOT_BETTER
    assert "on 2 of 3 material(s)" in judged.line()
    assert judged.warning() == ("the model is not better than the better naive baseline: foam 0.500 against "
                                "0.400 mm constant target")
    tie = verdict(_metrics({"overall": 0.5, "wood": 0.5}, {"overall": 0.9, "wood": 0.9}, {"overall": 0.5, "wood": 0.5}))
    assert [j.scope for j in tie.failing] == ["overall", "wood"]  # level is not better
    assert verdict(_metrics({"overall": 0.1, "wood": 0.1}, {"overall": 1, "wood": 1}, {"overall": 1, "wood": 1})
                   ).warning() is None


def test_weights_info_shows_the_cards_verdict_and_warns(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from dataclasses import replace

    from gripkit.control.bundle.demo_weights import init_weights
    from gripkit.control.bundle.weights import save_weights

    bundle = init_weights("single")
    card = {**bundle.model_card, "validation": _metrics(
        {"overall": 0.648, "wood": 0.648}, {"overall": 0.190, "wood": 0.190}, {"overall": 0.7, "wood": 0.7})}
    path = save_weights(tmp_path / "w.npz", replace(bundle, model_card=card))
    code, out, err = run(capsys, "weights", "info", str(path))
    assert code == 0, err
    assert "verdict: NOT better than the better baseline overall (0.648 against 0.190 mm constant target" in out
    warnings = [line for line in err.splitlines() if line.startswith("gripkit: warning:")]
    assert warnings == ["gripkit: warning: the model is not better than the better naive baseline: overall 0.648 "
                        "against 0.190 mm constant target; wood 0.648 against 0.190 mm constant target"]
    code, out, _ = run(capsys, "weights", "info", str(path), "--json")
    import json

    assert json.loads(out)["verdict"]["not_better"] == ["overall", "wood"]


class _Record:
    def __init__(self, epoch: int, best: bool, seconds: float = 1.0) -> None:
        self.epoch, self.best, self.seconds = epoch, best, seconds
        self.train_loss, self.val_loss, self.val_error_mm = 1.0, 2.0, 0.5


def test_progress_lines_every_30_s_and_at_every_improving_epoch(caplog: pytest.LogCaptureFixture) -> None:
    from gripkit.commands._train_progress import TrainProgress

    now = [0.0]
    progress = TrainProgress(live=False, early_stop=0, clock=lambda: now[0])
    caplog.set_level(logging.DEBUG, logger="gripkit.train")
    shown = []
    for epoch, best, at in ((1, True, 1), (2, False, 5), (3, False, 20), (4, False, 31.5), (5, False, 40),
                            (6, True, 41), (7, False, 72)):
        now[0] = at
        caplog.clear()
        progress.update("epoch", {"record": _Record(epoch, best), "epochs": 10, "elapsed_s": at,
                                  "best_epoch": 1, "best_error_mm": 0.5})
        (record,) = caplog.records
        if record.levelno == NOTE:
            shown.append(epoch)
        else:
            assert record.levelno == logging.INFO  # -v and --log-file still get it
    assert shown == [1, 4, 6, 7]  # improving (1, 6) or 30 s after the last shown line (4: 31.5 s, 7: 72 - 41 s)
    assert "epoch 7/10: train loss 1, val loss 2, error 0.500 mm, elapsed 1m12s, ETA 3s" in caplog.records[0].message
    live = TrainProgress(live=True, early_stop=0, clock=lambda: now[0])
    live._display = None  # a terminal's live display replaces the NOTE lines; the INFO line stays
    caplog.clear()
    live.update("epoch", {"record": _Record(1, True), "epochs": 10, "elapsed_s": 1, "best_epoch": 1,
                          "best_error_mm": 0.5})
    assert [r.levelno for r in caplog.records] == [logging.INFO]


def test_a_run_off_a_terminal_prints_its_progress(
    tmp_path_factory: pytest.TempPathFactory, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("torch")
    data = sim_data(tmp_path_factory)
    log_file = tmp_path / "train.log"
    code, _, err = run(capsys, "--log-file", str(log_file), "train", str(data["wood"]), "--out", str(tmp_path / "w"),
                       *FAST, "--epochs", "3")
    assert code == 0, err
    epochs = [line for line in err.splitlines() if line.startswith("gripkit: note: epoch ")]
    assert epochs and epochs[0].startswith("gripkit: note: epoch 1/3: train loss ")  # the first is always best
    assert all("elapsed" in line and "ETA" in line for line in epochs)
    assert sum(" epoch " in line for line in log_file.read_text().splitlines()) == 3  # every epoch in the file


def test_the_trainer_names_a_bad_setting_and_the_command_its_flag(capsys: pytest.CaptureFixture[str]) -> None:
    """The library speaks of settings (the trainer checks a config again, whoever made it); `gripkit train`
    checks its options first and names the flag."""
    from gripkit.cli import main

    with pytest.raises(UsageError, match=r"^training setting lr must be a number in 1e-12\.\.10, got 0$"):
        TrainConfig(lr=0).check()
    with pytest.raises(SystemExit) as stopped:
        main(["train", "nowhere", "--out", "nowhere-run", "--lr", "0"])
    assert stopped.value.code == 2
    assert "--lr must be a number in 1e-12..10, got 0" in capsys.readouterr().err
