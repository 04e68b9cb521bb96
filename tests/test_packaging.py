"""A wheel holds what an editable install finds: every package under gripkit/ is listed in pyproject.toml,
and the shipped demo weights are package data."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_every_package_is_listed() -> None:
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "gripkit").rglob("__init__.py")}
    listed = set(setuptools["packages"]) - set(setuptools["package-dir"])
    assert found == listed


def test_the_demo_weights_are_package_data() -> None:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    shipped = sorted(p.name for p in (ROOT / "gripkit" / "control" / "bundle" / "demo").glob("*.npz"))
    assert shipped == ["single.npz", "two_agent.npz"]
    assert all(any(Path("demo", name).match(g) for g in data["gripkit.control.bundle"]) for name in shipped)
