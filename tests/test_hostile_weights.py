"""Hostile weights (issue 19): crafted ONNX encoders that would allocate gigabytes or loop for ever are refused in
one line by the one graph check, before onnxruntime builds a session, by every command that loads weights."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gripkit.control.bundle.demo_weights import init_weights
from gripkit.control.bundle.graph import ALLOWED_OPS
from gripkit.control.bundle.weights import load_weights, save_weights
from gripkit.control.encoder import TactileEncoder
from gripkit.errors import ConfigError
from tests.hostile_onnx import HOSTILE

REFUSALS = {
    "loop": "node 'count' is a Loop, which an encoder may not use",
    "constant_of_shape": "node 'big' is a ConstantOfShape, which an encoder may not use",
    "padded_conv": "tensor 'wide' would hold 1252401152 elements, more than the 67108864 an encoder may compute",
    "sparse_constant": "node 'dense' holds a subgraph or a sparse tensor",
    "hollow_initializer": "is not a valid ONNX model",
    "thin_initializer": "raw_data size (4 bytes) is too small for the declared shape",
    "thin_constant": "raw_data size (4 bytes) is too small for the declared shape",
}


def hostile_bundle(folder: Path, kind: str) -> Path:
    """A single-agent weights file, valid in every array but its encoder."""
    valid = save_weights(folder / "valid.npz", init_weights("single"))
    with np.load(valid, allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files}
    arrays["encoder_onnx"] = np.frombuffer(HOSTILE[kind](), dtype=np.uint8)
    path = folder / f"{kind}.npz"
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)
    return path


@pytest.mark.parametrize("kind", sorted(HOSTILE))
def test_a_hostile_encoder_is_refused_on_load_and_by_the_runtime(tmp_path: Path, kind: str) -> None:
    path = hostile_bundle(tmp_path, kind)
    with pytest.raises(ConfigError) as on_load:
        load_weights(path)
    assert f"weights file {path}: array 'encoder_onnx'" in str(on_load.value)
    assert REFUSALS[kind] in str(on_load.value) and "\n" not in str(on_load.value)
    with pytest.raises(ConfigError, match="array 'encoder_onnx'") as built:  # a caller that skips the loader
        TactileEncoder(HOSTILE[kind](), agents=1, embedding_size=20, source="crafted")
    assert REFUSALS[kind] in str(built.value)


def test_what_the_exporter_and_the_demo_write_passes(tmp_path: Path) -> None:
    """The check refuses the attacks, not gripkit's own encoders: both shipped bundles and a fresh demo bundle."""
    from gripkit.control.bundle.shipped import demo_weights_path

    for kind in ("single", "two-agent"):
        assert load_weights(demo_weights_path(kind)).kind == kind
        assert load_weights(save_weights(tmp_path / f"{kind}.npz", init_weights(kind))).kind == kind
    assert {"Loop", "Scan", "If", "ConstantOfShape", "Expand", "Tile", "Range", "Resize"}.isdisjoint(ALLOWED_OPS)


_PEAK = (
    "import sys\n"
    "from gripkit.cli import main\n"
    "try:\n"
    "    main(sys.argv[1:])\n"
    "finally:\n"
    "    peak = next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM')) // 1024\n"
    "    print(f'peak {peak}', file=sys.stderr)\n"
)


@pytest.mark.parametrize("kind", ["loop", "constant_of_shape", "padded_conv"])
def test_every_command_that_loads_weights_refuses_in_one_line_and_bounded_memory(tmp_path: Path, kind: str) -> None:
    path = hostile_bundle(tmp_path, kind)
    commands = {
        "weights info": ["weights", "info", str(path)],
        "run-controller": ["run-controller", "--sim", "--object", "banana", "--controller", "single",
                           "--weights", str(path)],
        "evaluate": ["evaluate", "--sim", "--controllers", "single", "--single-weights", str(path), "--runs", "1"],
    }
    for name, argv in commands.items():
        result = subprocess.run([sys.executable, "-c", _PEAK, *argv], capture_output=True, text=True, timeout=120)
        *lines, peak = result.stderr.splitlines()
        assert result.returncode == 2, (name, result.stderr)
        assert len(lines) == 1 and lines[0].startswith(f"gripkit: error: weights file {path}: "), (name, lines)
        assert REFUSALS[kind] in lines[0], (name, lines)
        assert int(peak.split()[1]) < 400, f"{name}: peak {peak} MB"  # 2.6 GB before the check, or no end at all
