"""One judge on the simulated rig: `run-controller --sim` is an evaluation run, so for the same object, seed and
variation it gives the verdict `evaluate` gives; and a lab's own catalog joins both, each bad entry one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from gripkit.errors import ConfigError
from gripkit.sim.catalog import catalog_for
from tests.test_collect_sim import assert_one_line_error, gripkit

STEEL_BAR = """
[objects.steel_bar]
description = "Steel bar, 20 mm square"
shape = "block"
length_mm = 300.0
width_mm = 20.0
height_mm = 20.0
mass_kg = 0.94
stiffness_n_per_mm = 5000.0
friction = 0.3
damage_force_n = 1e5
com_offset_mm = 0.0
"""


ALU_BAR = (STEEL_BAR.replace("steel_bar", "alu_bar").replace("Steel bar", "Aluminium bar")
           .replace("mass_kg = 0.94", "mass_kg = 0.32")
           .replace("stiffness_n_per_mm = 5000.0", "stiffness_n_per_mm = 3000.0"))


def test_run_controller_and_evaluate_agree_run_by_run(tmp_path: Path) -> None:
    """A small grid (an object of the packaged catalog and one of a lab's, two controllers, varied runs):
    every evaluate run, repeated by run-controller with its seed, gets the same outcome."""
    catalog = tmp_path / "lab.toml"
    catalog.write_text(STEEL_BAR)
    short = ("--hold", "3", "--grasp-timeout", "8")
    grid = gripkit("evaluate", "--sim", "--objects", "pvc_pipe,steel_bar", "--controllers", "pd,two-agent",
                   "--runs", "1", "--catalog", str(catalog), *short, "--json", timeout=600)
    assert grid.returncode == 0, grid.stderr
    runs = json.loads(grid.stdout)["runs"]
    assert len(runs) == 4 and {r["object_name"] for r in runs} == {"pvc_pipe", "steel_bar"}
    for run in runs:
        again = gripkit("run-controller", "--sim", "--object", run["object_name"], "--controller", run["controller"],
                        "--seed", str(run["seed"]), "--vary", ",".join(run["parts"]), "--catalog", str(catalog),
                        "--hold", "3", "--grasp-timeout", "8", "--json", timeout=300)
        verdict = json.loads(again.stdout)
        assert (verdict["outcome"], verdict["success"]) == (run["outcome"], run["outcome"] == "success"), run
        assert again.returncode == (0 if verdict["success"] else again.returncode) and again.returncode in (
            0, 10, 11, 12, 13)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[gel]\nthickness_mm = 4\n" + STEEL_BAR, "a lab catalog holds [objects.NAME] tables only"),
        (STEEL_BAR.replace("steel_bar", "banana"), "[objects.banana] is a packaged object; give yours another name"),
        (STEEL_BAR.replace("mass_kg = 0.94", "mass_kg = -1"), "objects.steel_bar.mass_kg must be a number > 0, got -1"),
        (STEEL_BAR.replace('shape = "block"', 'shape = "torus"'),
         "objects.steel_bar.shape must be one of block, cylinder, bag, none, got 'torus'"),
        ("[objects]\n", "[objects] has no entries"),
        ("[objects.x\n", "is not valid TOML"),
        ("a = " + "[" * 50_000 + "]" * 50_000, "nested more than 32 levels deep"),
    ],
)
def test_a_bad_lab_catalog_is_refused_in_one_line(tmp_path: Path, text: str, words: str) -> None:
    path = tmp_path / "lab.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        catalog_for(path)
    assert words in str(info.value) and "\n" not in str(info.value)


def test_a_lab_catalog_through_the_commands(tmp_path: Path) -> None:
    good, bad = tmp_path / "lab.toml", tmp_path / "bad.toml"
    good.write_text(STEEL_BAR)
    bad.write_text(STEEL_BAR.replace("friction = 0.3", "friction = 'grippy'"))
    assert "steel_bar" in catalog_for(good).objects and "banana" in catalog_for(good).objects
    for args in (("evaluate", "--sim", "--objects", "steel_bar", "--catalog", str(bad)),
                 ("run-controller", "--sim", "--object", "steel_bar", "--controller", "pd", "--catalog", str(bad)),
                 ("run-controller", "--sim", "--object", "steel_bar", "--controller", "pd"),
                 ("run-controller", "--sim", "--object", "banana", "--catalog", str(tmp_path / "missing.toml"))):
        result = gripkit(*args)
        assert result.returncode == 2, (args, result.stderr)
        assert_one_line_error(result)
    assert tmp_path.joinpath("missing.toml").exists() is False
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    with pytest.raises(ConfigError, match="not a regular file"):
        catalog_for(folder)


def test_collect_holds_a_lab_object_and_refuses_a_bad_catalog(tmp_path: Path) -> None:
    good, bad = tmp_path / "lab.toml", tmp_path / "bad.toml"
    good.write_text(STEEL_BAR)
    bad.write_text(STEEL_BAR.replace("com_offset_mm = 0.0", "com_offset_mm = 900.0"))
    refused = gripkit("collect", "--sim", "--material", "wood", "--object", "steel_bar", "--catalog", str(bad),
                      "--trials", "1", "--out", str(tmp_path / "never"), "-q")
    assert refused.returncode == 2 and not (tmp_path / "never").exists()
    assert_one_line_error(refused, "bad.toml: objects.steel_bar.com_offset_mm")
    # a lighter bar than the steel one to collect on: at its widths the 0.94 kg steel bar shears the gel so far
    # that the frame check may read a moved camera, and sliding it past slip can drop it (docs/simulator.md)
    good.write_text(STEEL_BAR + ALU_BAR)
    made = gripkit("collect", "--sim", "--material", "wood", "--object", "alu_bar", "--catalog", str(good),
                   "--initial-width", "18.6", "--slip-width", "19.8", "--trials", "1", "--seed", "1",
                   "--out", str(tmp_path / "ds"), "-q", timeout=300)
    assert made.returncode == 0, made.stderr
    trial = json.loads((tmp_path / "ds" / "trial_001" / "trial.json").read_text())
    assert trial["sim_object"] == "alu_bar" and trial["status"] == "complete"
