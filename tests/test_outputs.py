"""No command overwrites a file unasked or creates missing folders: weights init, dataset pack, replay --plot
(train, evaluate and run-controller --log have their own tests)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.test_cli_control import assert_one_line_error, run_in_process


@pytest.fixture(scope="module")
def one_trial(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("ds")
    out = folder / "wood"
    from gripkit.cli import main
    from tests.dataset_builder import small_protocol

    protocol = small_protocol(folder).source  # five pairs a sub-trial: what is refused here is the output file
    try:
        main(["collect", "--sim", "--material", "wood", "--trials", "1", "--out", str(out), "-q", "--seed", "2",
              "--protocol", str(protocol)])
    except SystemExit as exited:
        assert not exited.code
    return out


def commands(tmp: Path, dataset: Path, out: Path) -> dict[str, tuple[str, ...]]:
    return {
        "weights init": ("weights", "init", "--kind", "single", "--out", str(out.with_suffix(".npz"))),
        "dataset pack": ("dataset", "pack", str(dataset), "--out", str(out.with_suffix(".h5"))),
        "replay --plot": ("replay", "trial_001", "--dataset", str(dataset), "--plot", str(out.with_suffix(".png"))),
    }


@pytest.mark.parametrize("which", ["weights init", "dataset pack", "replay --plot"])
def test_an_existing_output_is_refused_until_force(
    which: str, one_trial: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = commands(tmp_path, one_trial, tmp_path / "precious")[which]
    target = Path(args[args.index("--out" if "--out" in args else "--plot") + 1])
    target.write_text("a week of work")
    code, _, err = run_in_process(capsys, *args)
    assert_one_line_error(code, err, str(target), "already exists", "--force")
    assert target.read_text() == "a week of work"
    code, _, err = run_in_process(capsys, *args, "--force")
    assert code == 0, err
    assert target.read_bytes() != b"a week of work"


@pytest.mark.parametrize("which", ["weights init", "dataset pack", "replay --plot"])
def test_a_missing_folder_is_refused_not_created(
    which: str, one_trial: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = commands(tmp_path, one_trial, tmp_path / "typo" / "out")[which]
    code, _, err = run_in_process(capsys, *args)
    assert_one_line_error(code, err, "typo", "does not exist")
    assert not (tmp_path / "typo").exists()
