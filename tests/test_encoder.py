"""The encoder runtime: preprocessing, one batched call in agent order, size checks, the demo contact channel."""

from __future__ import annotations

import glob
from pathlib import Path

import cv2
import numpy as np
import pytest

from gripkit.control.bundle.demo_encoder import demo_encoder_onnx
from gripkit.control.bundle.demo_weights import DEMO_CONTACT_TARGET, init_weights
from gripkit.control.encoder import TactileEncoder
from gripkit.errors import ConfigError, UsageError
from tests.test_weights import tiny_encoder


def gel_frame(depth_mm: float = 0.0, radius_px: float = 40.0, *, gains=(1.0, 1.0, 1.0), seed: int = 0) -> np.ndarray:
    """A 320×240 Mini-like frame: teal gel with darker corners, a 7×9 marker grid, and a pressed sphere
    shaded by three coloured lights (red, green, blue from 30°, 150°, 270°) plus noise."""
    rng = np.random.default_rng(seed)
    h, w = 240, 320
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    vignette = 1.0 - 0.18 * (((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (h / 2)) ** 2)
    image = np.array([72, 105, 112], np.float32) * np.array(gains, np.float32) * vignette[..., None]
    distance = np.hypot(xx - w / 2, yy - h / 2)
    height = cv2.GaussianBlur(np.clip(1 - (distance / radius_px) ** 2, 0, None) * depth_mm, (0, 0), 3)
    gy, gx = np.gradient(height)
    for angle, colour in ((30, (1, 0, 0)), (150, (0, 1, 0)), (270, (0, 0, 1))):
        light = gx * np.cos(np.radians(angle)) + gy * np.sin(np.radians(angle))
        image += light[..., None] * np.array(colour, np.float32) * 600
    image += height[..., None] * 20
    for row in range(7):
        for col in range(9):
            cv2.circle(image, (25 + 33 * col, 19 + 33 * row), 8, (35, 45, 40), -1, lineType=cv2.LINE_AA)
    image += rng.normal(0, 3, image.shape)
    return np.clip(image, 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def encoder() -> TactileEncoder:
    return TactileEncoder.from_bundle(init_weights("two-agent"))


def test_one_batched_call_in_agent_order(encoder: TactileEncoder) -> None:
    a, b = gel_frame(), gel_frame(1.0, 60)
    both = encoder.encode([a, b])
    assert both.shape == (2, 20) and both.dtype == np.float64
    np.testing.assert_allclose(encoder.encode([b, a]), both[::-1], atol=1e-6)  # order is kept, not sorted
    np.testing.assert_allclose(encoder.encode_batch([a]), both[:1], atol=1e-6)
    np.testing.assert_allclose(encoder.encode_batch([b, b, a]), both[[1, 1, 0]], atol=1e-6)


def test_preprocessing_is_resize_unit_range_and_configured_normalisation() -> None:
    frame = gel_frame(0.8, 50, seed=4)
    resized = cv2.resize(frame, (224, 224), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    default = TactileEncoder.from_bundle(init_weights("single"))
    batch = default.preprocess([frame])
    assert batch.shape == (1, 3, 224, 224) and batch.dtype == np.float32
    np.testing.assert_allclose(batch[0], resized.transpose(2, 0, 1) / 0.2, rtol=1e-5, atol=1e-5)
    custom = TactileEncoder(
        demo_encoder_onnx(20), agents=1, embedding_size=20, norm_mean=(0.1, 0.2, 0.3), norm_std=(0.5, 0.25, 0.2)
    )
    expected = (resized - np.array([0.1, 0.2, 0.3])) / np.array([0.5, 0.25, 0.2])
    np.testing.assert_allclose(custom.preprocess([frame])[0], expected.transpose(2, 0, 1), rtol=1e-5, atol=1e-5)
    small = cv2.resize(frame, (224, 224), interpolation=cv2.INTER_AREA)
    np.testing.assert_allclose(default.preprocess([small])[0], batch[0], atol=1e-6)  # already 224×224: as is


def test_demo_contact_channel_rises_with_contact_and_ignores_sensor_gains(encoder: TactileEncoder) -> None:
    levels = []
    for depth, radius in ((0.0, 40), (0.3, 35), (0.6, 45), (1.0, 60), (1.5, 80)):
        frames = [gel_frame(depth, radius), gel_frame(depth, radius, gains=(0.85, 1.1, 1.0), seed=1)]
        f = encoder.encode(frames)
        assert abs(f[0, 0] - f[1, 0]) < 0.1 * (1 + abs(f[0, 0]))  # two sensors' colour gains barely matter
        levels.append(f[0, 0])
    assert levels == sorted(levels) and len(set(levels)) == len(levels)
    assert levels[0] < -0.8 * DEMO_CONTACT_TARGET  # no contact: well below the target
    assert levels[-1] > 0  # a firm contact: past it


def test_demo_contact_channel_on_real_frames(encoder: TactileEncoder, letac_sample: Path) -> None:
    def first_frames(material: str) -> list[np.ndarray]:
        paths = [sorted(glob.glob(f"{d}/*.jpg"))[0] for d in sorted(glob.glob(f"{letac_sample}/{material}/*dp_1*"))]
        return [cv2.cvtColor(cv2.imread(p), cv2.COLOR_BGR2RGB) for p in paths]

    empty = encoder.encode_batch(first_frames("empty"))[:, 0]
    pressed = encoder.encode_batch(first_frames("hard_rubber") + first_frames("3D_printing_1"))[:, 0]
    assert empty.max() < pressed.min()


def test_embedding_size_must_match_the_mpc() -> None:
    with pytest.raises(ConfigError, match=r"expects \(2, 20\)"):
        TactileEncoder(demo_encoder_onnx(19), agents=2, embedding_size=20, source="W.npz")


def test_a_model_made_for_other_frames_is_refused_before_onnxruntime_builds_it() -> None:
    """A model made for 200×200 frames would fail inside onnxruntime when fed the configured 224×224: refused
    by the graph check before a session exists, naming the source, never an onnxruntime exception."""
    expected = r"^W\.npz: array 'encoder_onnx' takes images of 200x200 px but 'image_size' is 224x224$"
    with pytest.raises(ConfigError, match=expected):
        TactileEncoder(tiny_encoder(200, 200), agents=1, embedding_size=20, source="W.npz")
    free = TactileEncoder(tiny_encoder("h", "w"), agents=1, embedding_size=20, image_size=(200, 200), source="W.npz")
    assert free.encode([gel_frame()]).shape == (1, 20)


def test_bad_models_and_frames_are_refused(encoder: TactileEncoder) -> None:
    with pytest.raises(ConfigError, match="not a valid ONNX model"):
        TactileEncoder(b"garbage", agents=1, embedding_size=20)
    with pytest.raises(UsageError, match="threads"):
        TactileEncoder(demo_encoder_onnx(20), agents=1, embedding_size=20, threads=4)
    with pytest.raises(UsageError, match="2 frame"):
        encoder.encode([gel_frame()])
    with pytest.raises(UsageError, match="uint8"):
        encoder.encode([gel_frame(), gel_frame().astype(np.float32)])
    with pytest.raises(UsageError, match=r"\(H, W, 3\)"):
        encoder.encode([gel_frame(), gel_frame()[..., 0]])
    two_threads = TactileEncoder.from_bundle(init_weights("two-agent"), threads=2)
    frames = [gel_frame(), gel_frame(1.0, 60)]
    np.testing.assert_allclose(two_threads.encode(frames), encoder.encode(frames), atol=1e-6)
