"""The learning options of `gripkit train`: the frame minus the sensor's no-contact reference as input (one
preprocessing for training and runtime, the references handed over by the loop and by replay), the fed
velocity drawn U(±1 mm/s), and image augmentation for end-to-end backbones."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the training extra (torch) is not installed")

from gripkit.cli import main  # noqa: E402
from gripkit.control.bundle.weights import load_weights  # noqa: E402
from gripkit.control.encoder import Preprocessing, TactileEncoder  # noqa: E402
from gripkit.control.encoder_input import EncoderInput  # noqa: E402
from gripkit.errors import UsageError  # noqa: E402
from tests.train_data import FAST, one_error_line, run, sim_data  # noqa: E402


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return sim_data(tmp_path_factory)


@pytest.fixture(scope="module")
def difference(data: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A two-agent bundle whose encoder takes the frame minus the no-contact reference."""
    out = tmp_path_factory.mktemp("diff") / "run"
    main(["train", str(data["wood"]), str(data["empty"]), "--out", str(out), *FAST, "--input", "difference"])
    return out / "weights.npz"


def test_the_difference_is_normalised_like_a_frame() -> None:
    rng = np.random.default_rng(0)
    frame, reference = (rng.integers(0, 256, (24, 32, 3), dtype=np.uint8) for _ in range(2))
    plain = Preprocessing((24, 32), (0.0,), (0.2,))
    diff = Preprocessing((24, 32), (0.0,), (0.2,), EncoderInput.DIFFERENCE)
    expected = (frame.astype(np.float32) - reference.astype(np.float32)) / 255.0 / 0.2
    np.testing.assert_allclose(diff([frame], references=[reference])[0], expected.transpose(2, 0, 1), atol=1e-5)
    np.testing.assert_allclose(plain([frame])[0], frame.transpose(2, 0, 1) / 255.0 / 0.2, atol=1e-5)
    with pytest.raises(UsageError, match="no reference was given"):
        diff([frame])


def test_a_difference_bundle_records_its_input_and_encodes_against_the_reference(difference: Path) -> None:
    bundle = load_weights(difference)
    assert bundle.encoder_input == "difference" and bundle.model_card["preprocessing"] == {"input": "difference"}
    encoder = TactileEncoder.from_bundle(bundle)
    frames = [np.full((240, 320, 3), 90, np.uint8), np.full((240, 320, 3), 140, np.uint8)]
    with pytest.raises(UsageError, match="none was taken"):
        encoder.encode(frames)
    encoder.set_references(frames)  # each frame is its own reference: the input is all zeros
    zeros = encoder._run(np.zeros((2, 3, *bundle.image_size), np.float32))
    np.testing.assert_allclose(encoder.encode(frames), zeros, atol=1e-6)
    encoder.set_references([frames[1], frames[0]])
    assert not np.allclose(encoder.encode(frames), zeros, atol=1e-3)


def test_a_bundle_says_what_its_encoder_takes(difference: Path, tmp_path: Path) -> None:
    """Old bundles have no encoder_input (a frame); a value gripkit does not know is refused on load."""
    with np.load(difference, allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files}
    assert str(arrays["encoder_input"]) == "difference"
    np.savez(tmp_path / "edges.npz", **{**arrays, "encoder_input": np.array("edges")})
    from gripkit.errors import ConfigError

    with pytest.raises(ConfigError, match="array 'encoder_input' is 'edges', expected frame or difference"):
        load_weights(tmp_path / "edges.npz")
    del arrays["encoder_input"]
    np.savez(tmp_path / "old.npz", **arrays)
    assert load_weights(tmp_path / "old.npz").encoder_input == "frame"


def test_the_loop_hands_the_references_to_a_learned_controller_that_asks(difference: Path) -> None:
    from gripkit.control.defaults import ControllerKind
    from gripkit.control.factory import make_controller
    from gripkit.control.loop.step import build_controller

    controller = make_controller(ControllerKind.TWO_AGENT, weights=load_weights(difference))
    references = [np.full((240, 320, 3), 100, np.uint8)] * 2
    assert build_controller(controller, references) is controller
    targets = controller.step(references, np.array([30.0, 30.0]), np.zeros(2))
    assert targets.shape == (2,) and np.isfinite(targets).all()


def test_run_controller_and_replay_run_a_difference_bundle(
    difference: Path, data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run(capsys, "run-controller", "--weights", str(difference), "--sim", "--object", "wood_block",
                         "--duration", "1", "--grasp-timeout", "3", "--json")
    assert code in (0, 10, 11, 12, 13), err  # the loop ran it: the references were taken before the first step
    assert json.loads(out)["controller"] == "two-agent"
    code, out, err = run(capsys, "replay", "trial_001", "--dataset", str(data["wood"]), "--weights", str(difference))
    assert code == 0, err
    bare = tmp_path / "bare"
    import shutil

    shutil.copytree(data["wood"], bare)
    (bare / "trial_001" / "reference_1.png").unlink()
    code, _, err = run(capsys, "replay", "trial_001", "--dataset", str(bare), "--weights", str(difference))
    assert code == 5 and "reference_1.png" in one_error_line(err)


def test_training_on_a_difference_needs_every_trials_references(
    data: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    bare = tmp_path / "bare"
    shutil.copytree(data["wood"], bare)
    meta = json.loads((bare / "trial_002" / "trial.json").read_text())
    meta["reference_images"] = ["reference_1.png"]
    (bare / "trial_002" / "trial.json").write_text(json.dumps(meta))
    code, _, err = run(capsys, "train", str(bare), "--out", str(tmp_path / "w"), *FAST, "--input", "difference")
    assert code == 5 and "trial_002 has no no-contact reference" in one_error_line(err)


def _samples(n: int = 6):
    from gripkit.train.samples import SampleSet

    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0:32, 0:32]
    smooth = (60 + 3 * xx + 2 * yy)[None, None, :, :, None] + 10 * np.arange(n)[:, None, None, None, None]
    frames = np.broadcast_to(smooth, (n, 2, 32, 32, 3)).astype(np.uint8)  # gel-like shading, not pixel noise
    return SampleSet(
        inputs=frames, opening_mm=rng.uniform(20, 40, (n, 2)),
        velocity_mm_s=rng.normal(0, 3, (n, 2)), target_mm=rng.uniform(20, 40, (n, 2)),
        trial_key=np.array(["t"] * n), material=np.array(["wood"] * n), sub_trial=np.ones(n, int),
        frame=np.arange(n), data_hash="x",
    )


def test_random_fed_velocity_is_drawn_for_training_batches_only() -> None:
    from gripkit.train.batches import Batcher, Draws
    from gripkit.train.settings import FedVelocity

    samples, rows = _samples(), np.arange(6)
    batcher = Batcher(samples, Preprocessing((32, 32)), frozen=False, device=torch.device("cpu"),
                      velocity=FedVelocity.RANDOM)
    _, _, v, _ = batcher.get(rows, Draws.of(0, 1))
    assert v.abs().max() <= 1.0 and not np.allclose(v.numpy(), samples.velocity_mm_s)
    _, _, again, _ = batcher.get(rows, Draws.of(0, 1))
    np.testing.assert_array_equal(again.numpy(), v.numpy())  # from (seed, epoch): a resume draws the same
    _, _, other, _ = batcher.get(rows, Draws.of(0, 2))
    assert not np.allclose(other.numpy(), v.numpy())
    _, _, measured, _ = batcher.get(rows)  # validation: what the loop feeds
    np.testing.assert_array_equal(measured.numpy(), samples.velocity_mm_s)


def test_augmentation_changes_training_images_a_little_and_never_validation() -> None:
    from gripkit.train.batches import Batcher, Draws
    from gripkit.train.settings import Augment

    samples, rows, cpu = _samples(), np.arange(6), torch.device("cpu")
    clean = Batcher(samples, Preprocessing((32, 32)), frozen=False, device=cpu).get(rows)[0]
    for kind in (Augment.PHOTOMETRIC, Augment.ALL):
        augmented = Batcher(samples, Preprocessing((32, 32)), frozen=False, device=cpu, augment=kind)
        changed = augmented.get(rows, Draws.of(0, 1))[0]
        assert changed.shape == clean.shape and not torch.allclose(changed, clean)
        assert float((changed - clean).abs().mean()) < 0.15 * float(clean.abs().mean())  # a perturbation
        torch.testing.assert_close(augmented.get(rows)[0], clean)  # validation batches are never augmented
    frozen = Batcher(samples, Preprocessing((32, 32)), frozen=True, device=cpu, augment=Augment.ALL)
    assert frozen.augment is Augment.NONE  # cached features are computed once


def test_a_shift_moves_a_frame_and_its_reference_together() -> None:
    """With a difference input the shift is applied to the difference: a frame equal to its reference stays
    all zeros however it is shifted (a shifted frame minus an unshifted reference would not)."""
    from gripkit.train.batches import _shifted

    samples = _samples()
    diff = Preprocessing((32, 32), (0.0,), (0.2,), EncoderInput.DIFFERENCE)
    offsets = diff.reference_offsets(list(samples.inputs[:, 0]))
    difference = diff.normalise(samples.inputs[:, 0], None, offsets)
    shifted = _shifted(difference, np.random.default_rng(0))
    np.testing.assert_allclose(shifted, 0.0, atol=1e-5)
    ramp = Preprocessing((32, 32)).normalise(samples.inputs[:, 0])
    moved = _shifted(ramp, np.random.default_rng(3))
    assert not np.allclose(moved, ramp) and np.abs(moved - ramp).max() <= 2 * np.abs(np.diff(ramp, axis=3)).max() + 1e-6
