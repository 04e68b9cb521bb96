"""LeTac's baselines (contact area, PD, model-based MPC) and the common controller interface."""

from __future__ import annotations

import glob
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from gripkit.control.baselines import LETAC_AREA_SCALE, ContactAreaMPC, ContactAreaPD, rescaled_constants
from gripkit.control.bundle.demo_encoder import demo_encoder_onnx
from gripkit.control.bundle.demo_weights import init_weights
from gripkit.control.contact_area import contact_area_px, contact_mask
from gripkit.control.defaults import ControllerKind
from gripkit.control.encoder import TactileEncoder
from gripkit.control.factory import make_controller
from gripkit.control.learned import LearnedMPCController
from gripkit.control.mpc.controller import TactileMPC
from gripkit.control.opening import OpeningController
from gripkit.drivers.base import GripperLimits
from gripkit.errors import ConfigError, UsageError

TEAL = (72, 105, 112)


def teal(seed: int = 0, noise: float = 3.0, size=(320, 240)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    w, h = size
    image = np.empty((h, w, 3), np.float32)
    image[:] = TEAL
    for row in range(7):
        for col in range(9):
            cv2.circle(image, (25 + 33 * col, 19 + 33 * row), 8, (35, 45, 40), -1)
    return np.clip(image + rng.normal(0, noise, image.shape), 0, 255).astype(np.uint8)


def with_blob(image: np.ndarray, radius: int, centre=(160, 120), colour=(150, 170, 160)) -> np.ndarray:
    out = image.copy()
    cv2.circle(out, centre, radius, colour, -1)
    return out


@pytest.fixture(scope="module")
def reference() -> np.ndarray:
    return teal(seed=100)


def test_contact_area_of_a_drawn_blob(reference: np.ndarray) -> None:
    assert contact_area_px(teal(seed=1), reference) == 0  # noise alone is not contact
    areas = [contact_area_px(with_blob(teal(seed=2), r), reference) for r in (10, 20, 40, 60)]
    for r, area in zip((10, 20, 40, 60), areas, strict=True):
        assert abs(area - math.pi * r * r) < 0.15 * math.pi * r * r + 60
    assert areas == sorted(areas)
    line = teal(seed=3)
    cv2.line(line, (20, 200), (300, 200), (150, 170, 160), 1)  # thinner than the 7×7 opening
    assert contact_area_px(line, reference) == 0
    shifted = np.roll(reference, 2, axis=1)  # every marker moved by 2 px (shear): thin crescents only
    assert contact_area_px(shifted, reference) == 0
    mask = contact_mask(with_blob(teal(seed=4), 30, centre=(80, 60)), reference)
    assert mask.shape == (240, 320) and mask[60, 80] and not mask[200, 280]


def test_contact_area_is_in_mini_pixels_at_320x240(reference: np.ndarray) -> None:
    frame = with_blob(teal(seed=5), 30)
    big = cv2.resize(frame, (640, 480), interpolation=cv2.INTER_NEAREST)
    assert abs(contact_area_px(big, reference) - contact_area_px(frame, reference)) < 40


def test_contact_area_on_real_frames(letac_sample: Path) -> None:
    def frames(pattern: str) -> list[np.ndarray]:
        return [cv2.cvtColor(cv2.imread(p), cv2.COLOR_BGR2RGB) for p in sorted(glob.glob(str(letac_sample / pattern)))]

    empty = frames("empty/tr_1*/*.jpg")
    reference = np.mean(empty[:5], axis=0).astype(np.uint8)  # the run's no-contact reference
    idle = [contact_area_px(f, reference) for f in frames("empty/tr_[23]*/*.jpg")]
    pressed = [contact_area_px(f, reference) for f in frames("hard_rubber/tr_*_dp_1_*/*.jpg")]
    assert max(idle) < 50
    assert min(pressed) > 500


def test_baseline_controllers_and_the_loop_measure_the_same_contact(letac_sample: Path) -> None:
    """The contact-area baselines and the closed loop's contact watch (stable grasp, first touch) must count
    the same pixels, or a PD at its target could be 'out of contact' for the loop."""
    from gripkit.control.loop import TactileContact

    paths = sorted(glob.glob(str(letac_sample / "*" / "tr_*" / "*.jpg")))[::3]
    frames = [cv2.cvtColor(cv2.imread(p), cv2.COLOR_BGR2RGB) for p in paths]
    references = [frames[0], np.mean(frames[:5], axis=0)]  # a frame, and an averaged (float) reference
    pd = ContactAreaPD(references, dt_s=0.1)
    watch = TactileContact(references)
    areas = [pd.contact_areas([frame, frame]) for frame in frames]
    assert max(a.max() for a in areas) > 1000, "some frames are in firm contact"
    for frame, area in zip(frames, areas, strict=True):
        assert area.tolist() == [watch.area_px(0, frame), watch.area_px(1, frame)]
        assert area[0] == contact_area_px(frame, references[0])


def test_constants_rescale_letac_to_the_mini() -> None:
    original = rescaled_constants(60.0, area_scale=1.0)  # no rescaling: LeTac's own numbers
    assert (original.c_ref_px, original.k_c_px_per_mm, original.q_c) == (1000.0, 36000.0, 36.0)
    assert original.k_p_mm_per_px == pytest.approx(1 / 40000) and original.k_d_mm_per_px == pytest.approx(1 / 6000)
    mini = rescaled_constants(10.0)
    s = LETAC_AREA_SCALE
    assert mini.c_ref_px == pytest.approx(1000 * s) and mini.k_c_px_per_mm == pytest.approx(36000 * s)
    assert mini.q_c == pytest.approx(36 / s**2) and mini.k_d_mm_per_px == pytest.approx(1 / (6000 * s))
    # the PD closes at the same speed (mm/s) with no contact, whatever the rate
    for rate in (10.0, 25.0, 60.0):
        k = rescaled_constants(rate)
        assert k.c_ref_px * k.k_p_mm_per_px * rate == pytest.approx(1000 / 40000 * 60)
    with pytest.raises(UsageError):
        rescaled_constants(0.0)


def test_pd_law_signs_and_independence(reference: np.ndarray) -> None:
    k = rescaled_constants(10.0)
    pd = ContactAreaPD([reference, reference], dt_s=0.1)
    none, big = teal(seed=6), with_blob(teal(seed=7), 60)
    c_big = contact_area_px(big, reference)
    assert c_big > k.c_ref_px
    openings = np.array([40.0, 50.0])
    first = pd.step([none, big], openings, np.zeros(2))
    np.testing.assert_allclose(first, openings + (np.array([0.0, c_big]) - k.c_ref_px) * k.k_p_mm_per_px)
    assert first[0] < 40.0 and first[1] > 50.0  # too little contact closes, too much opens
    second = pd.step([big, big], first, np.zeros(2))
    expected_0 = first[0] + (c_big - k.c_ref_px) * k.k_p_mm_per_px + (c_big - 0.0) * k.k_d_mm_per_px
    assert second[0] == pytest.approx(expected_0)
    assert second[1] == pytest.approx(first[1] + (c_big - k.c_ref_px) * k.k_p_mm_per_px)  # unaffected by gripper 1
    limited = ContactAreaPD([reference], dt_s=0.1, limits=[GripperLimits(39.9, 85.0, 50.0, 50.0)])
    assert limited.step([none], [40.0], [0.0])[0] == 39.9


def independent_contact_mpc_first_opening(k, dt, c, p, v):
    """LeTac's contact-area MPC, unconstrained, solved from its cost by evaluating it (quadratic)."""
    N = k.horizon

    def cost(u):
        area, velocity, total = c, v, k.q_a * float(u @ u)
        for i in range(N):
            area = area - k.k_c_px_per_mm * dt * velocity  # closing (v < 0) raises the area
            velocity = velocity + dt * u[i]
            w = k.terminal if i == N - 1 else 1.0
            total += w * (k.q_c * (area - k.c_ref_px) ** 2 + k.q_v * velocity**2)
        return total

    e, j0 = np.eye(N), cost(np.zeros(N))
    g = np.array([(cost(e[i]) - cost(-e[i])) / 2 for i in range(N)])
    H = np.array([[cost(e[i] + e[j]) - cost(e[i]) - cost(e[j]) + j0 for j in range(N)] for i in range(N)])
    u = np.linalg.solve(H, -g)
    return p + dt * v + 0.5 * dt * dt * u[0]


def test_model_mpc_matches_its_cost_when_unconstrained_and_respects_bounds(reference: np.ndarray) -> None:
    k = rescaled_constants(10.0)
    mpc = ContactAreaMPC([reference], dt_s=0.1)
    frame = with_blob(teal(seed=8), 33)  # close to c_ref: a small correction, no bound active
    c = contact_area_px(frame, reference)
    assert abs(c - k.c_ref_px) < 600
    target = mpc.step([frame], [40.0], [0.0])[0]
    assert target == pytest.approx(independent_contact_mpc_first_opening(k, 0.1, c, 40.0, 0.0), abs=1e-3)
    # no contact: closes; far too much contact: opens; |v| stays within 10 mm/s over the plan
    limits = [GripperLimits(30.0, 85.0, 50.0, 50.0), GripperLimits(30.0, 85.0, 50.0, 50.0)]
    both = ContactAreaMPC([reference, reference], dt_s=0.1, limits=limits)
    out = both.step([teal(seed=9), with_blob(teal(seed=10), 90)], [40.0, 40.0], [0.0, 0.0])
    assert out[0] < 40.0 < out[1]
    steps = np.diff(np.concatenate([[[40.0], [40.0]], both.last_plan_mm], axis=1), axis=1) / 0.1
    assert np.abs(steps).max() <= k.v_max_mm_s + 1e-2
    near = both.step([teal(seed=11), teal(seed=12)], [30.2, 30.2], [-10.0, -10.0])  # rushing at the stroke end
    assert (near >= 30.0).all()


def test_learned_controller_two_agent_and_single_agent_per_gripper() -> None:
    frames = [teal(seed=13), with_blob(teal(seed=14), 50)]
    openings, velocities = np.array([45.0, 47.0]), np.array([-1.0, 0.0])
    bundle = init_weights("two-agent")
    encoder, mpc = TactileEncoder.from_bundle(bundle), TactileMPC(bundle)
    controller = LearnedMPCController(encoder, mpc)
    targets = controller.step(frames, openings, velocities)
    expected = TactileMPC(bundle).plan(encoder.encode(frames), openings, velocities, bounded=True)[:, 0]
    np.testing.assert_allclose(targets, expected, atol=1e-9)
    assert controller.last_plan_mm.shape == (2, 15) and controller.name == "two-agent"

    single = init_weights("single")
    per_gripper = LearnedMPCController(TactileEncoder.from_bundle(single), TactileMPC(single))
    targets = per_gripper.step(frames, openings, velocities)
    alone = TactileMPC(single)
    embeddings = TactileEncoder.from_bundle(single).encode_batch(frames)
    for i in range(2):
        first = alone.plan(embeddings[i : i + 1], openings[i : i + 1], velocities[i : i + 1], bounded=True)[0, 0]
        assert targets[i] == pytest.approx(first, abs=1e-9)
    assert per_gripper.name == "single" and per_gripper.last_plan_mm.shape == (2, 15)


def test_learned_controller_stays_inside_gripper_limits() -> None:
    bundle = init_weights("two-agent")
    limits = [GripperLimits(44.9, 85.0, 20.0, 50.0), GripperLimits(10.0, 85.0, 20.0, 50.0)]
    controller = LearnedMPCController(TactileEncoder.from_bundle(bundle), TactileMPC(bundle), limits=limits)
    targets = controller.step([teal(seed=15), teal(seed=16)], [45.0, 45.0], [-5.0, -5.0])  # wants to close
    assert targets[0] >= 44.9 and targets[1] < 45.0
    with pytest.raises(ConfigError, match="embedding size"):
        LearnedMPCController(TactileEncoder(demo_encoder_onnx(19), agents=2, embedding_size=19), TactileMPC(bundle))
    with pytest.raises(ConfigError, match="cannot drive 3"):
        LearnedMPCController(TactileEncoder.from_bundle(bundle), TactileMPC(bundle), grippers=3)
    with pytest.raises(UsageError, match="2 frames"):
        controller.step([teal()], [45.0, 45.0], [0.0, 0.0])
    with pytest.raises(UsageError, match="non-finite"):
        controller.step([teal(), teal()], [45.0, math.nan], [0.0, 0.0])


def test_make_controller_builds_every_kind_behind_one_interface(reference: np.ndarray) -> None:
    two, single = init_weights("two-agent"), init_weights("single")
    frames = [teal(seed=17), teal(seed=18)]
    kinds = ControllerKind
    for kind, weights in ((kinds.TWO_AGENT, two), (kinds.SINGLE, single), (kinds.PD, None), (kinds.MODEL_MPC, two)):
        controller = make_controller(kind, weights=weights, references=[reference, reference])
        assert isinstance(controller, OpeningController)
        assert controller.name == kind and controller.dt == pytest.approx(0.1)
        targets = controller.step(frames, np.array([50.0, 50.0]), np.zeros(2))
        assert targets.shape == (2,) and (targets < 50.0).all()  # no contact: every controller closes
    with pytest.raises(ConfigError, match="needs single weights"):
        make_controller(kinds.SINGLE, weights=two)
    with pytest.raises(ConfigError, match="weights file"):
        make_controller(kinds.TWO_AGENT)
    with pytest.raises(ConfigError, match="reference"):
        make_controller(kinds.PD)
    with pytest.raises(ConfigError, match="run the loop at 10 Hz"):
        make_controller(kinds.TWO_AGENT, weights=two, dt_s=0.04)
    with pytest.raises(UsageError, match="controller kind 'bang-bang' is not one of two-agent, single, pd, model-mpc"):
        ControllerKind.parse("bang-bang")
    with pytest.raises(UsageError, match="^--controller 'bang-bang' is not one of"):
        ControllerKind.parse("bang-bang", "--controller")  # as the command names it
