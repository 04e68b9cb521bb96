"""Every bench still imports what it uses: a renamed or moved name breaks a bench nobody runs in CI
(`bench_table3.py` imported `CONTROLLERS` from where it had left for a long time). Nothing is timed here."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

BENCHES = sorted((Path(__file__).resolve().parents[1] / "benches").glob("*.py"))


@pytest.mark.parametrize("path", BENCHES, ids=[p.stem for p in BENCHES])
def test_a_bench_imports(path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if path.stem == "bench_train" or "torch" in path.read_text(encoding="utf-8").split("if __name__")[0]:
        pytest.importorskip("torch")
    spec = importlib.util.spec_from_file_location(f"bench_under_test_{path.stem}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    monkeypatch.syspath_prepend(str(path.parent))  # as when run as a script: its helpers (`_timing`) beside it
    monkeypatch.setitem(sys.modules, spec.name, module)  # dataclasses look their module up there
    spec.loader.exec_module(module)  # top-level imports only: each bench runs under `if __name__ == "__main__"`
