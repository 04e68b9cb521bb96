"""`gripkit weights init|info` end to end, as a user runs them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from gripkit.control.bundle.weights import load_weights


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gripkit.cli", "weights", *args], capture_output=True, text=True)


def one_line_error(result: subprocess.CompletedProcess[str], *fragments: str) -> None:
    assert result.returncode != 0
    assert result.stderr.startswith("gripkit: error: ")
    assert result.stderr.strip().count("\n") == 0
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in result.stderr, result.stderr


def test_init_then_info(tmp_path: Path) -> None:
    path = tmp_path / "W.npz"
    result = run("init", "--kind", "two-agent", "--out", str(path), "--seed", "4")
    assert result.returncode == 0, result.stderr
    assert str(path) in result.stdout
    bundle = load_weights(path)
    assert bundle.kind == "two-agent" and "seed=4" in bundle.model_card["notes"]
    info = run("info", str(path))
    assert info.returncode == 0, info.stderr
    for text in ("two-agent weights, M=20, N=15, dt=0.1 s", "agent_order", "training_data_hash", "L_qc: (20, 20)"):
        assert text in info.stdout
    single = tmp_path / "S.npz"
    assert run("init", "--kind", "single", "--out", str(single)).returncode == 0
    info = run("info", str(single))
    assert "single weights" in info.stdout and "L_qc" not in info.stdout


def test_info_refuses_bad_files_in_one_line(tmp_path: Path) -> None:
    one_line_error(run("info", str(tmp_path / "nope.npz")), "does not exist")
    path = tmp_path / "W.npz"
    assert run("init", "--kind", "single", "--out", str(path)).returncode == 0
    with np.load(path, allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files}
    arrays["A_f"] = np.full(20, np.nan)
    bad = tmp_path / "bad.npz"
    with open(bad, "wb") as handle:
        np.savez(handle, **arrays)
    one_line_error(run("info", str(bad)), str(bad), "'A_f'", "NaN")


def test_info_builds_the_mpc_as_the_controller_would(tmp_path: Path) -> None:
    """A file whose arrays load but whose QP overflows is refused by info, not only later by run-controller."""
    path = tmp_path / "W.npz"
    assert run("init", "--kind", "two-agent", "--out", str(path)).returncode == 0
    with np.load(path, allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files}
    arrays["dt"] = np.array(1e300)
    bad = tmp_path / "huge_dt.npz"
    with open(bad, "wb") as handle:
        np.savez(handle, **arrays)
    one_line_error(run("info", str(bad)), str(bad), "overflows")


def test_init_refuses_bad_options(tmp_path: Path) -> None:
    one_line_error(run("init", "--kind", "three-agent", "--out", str(tmp_path / "W.npz")), "--kind")
    blocker = tmp_path / "file"
    blocker.write_text("")
    one_line_error(run("init", "--kind", "single", "--out", str(blocker / "W.npz")), f"{blocker} is not a folder")
    one_line_error(run("init", "--kind", "single", "--out", str(tmp_path)), f"{tmp_path} is a folder")
    one_line_error(run("init", "--kind", "single", "--out", ""), "is a folder")
    one_line_error(run("init", "--kind", "single", "--out", str(tmp_path / "W.txt")), "must end in .npz")
    one_line_error(run("init", "--kind", "single", "--out", str(tmp_path / "S.npz"), "--seed", "-1"), "--seed")
    one_line_error(run("init", "--out", str(tmp_path / "W.npz")), "--kind")
    assert not list(tmp_path.glob(".*.tmp"))


def test_info_json_of_a_card_with_an_undefined_metric_is_null(tmp_path: Path) -> None:
    """A card is JSON that may hold NaN (a metric over no rows; `json.dumps` writes it), and the bundle loads; the
    strict `--json` output then failed as an internal error instead of writing null, as replay's JSON does."""
    import json
    from dataclasses import replace

    from gripkit.control.bundle.weights import save_weights

    path = tmp_path / "W.npz"
    assert run("init", "--kind", "single", "--out", str(path)).returncode == 0
    bundle = load_weights(path)
    card = {**bundle.model_card, "validation": {"rows": 0, "overall": {"model": {"mae_mm": float("nan")}}}}
    save_weights(path, replace(bundle, model_card=card))
    result = run("info", str(path), "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["model_card"]["validation"] == {"rows": 0, "overall": {"model": {"mae_mm": None}}}
    assert info["model_card"]["notes"] == bundle.model_card["notes"]
