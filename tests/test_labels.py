"""The target rule on its own: both agents target S; empty frames target their own opening - 1.5 mm."""

from __future__ import annotations

import numpy as np
import pytest

from gripkit.dataset import labels


def test_slippage_opening_is_the_active_opening_to_a_hundredth() -> None:
    assert labels.slippage_opening_mm(19.4951) == 19.5
    assert labels.slippage_opening_mm(19.494) == 19.49
    assert f"{labels.slippage_opening_mm(23.075):.2f}" == f"{23.075:.2f}"  # the folder name says the same


def test_both_agents_share_the_slippage_opening() -> None:
    assert labels.sub_trial_labels_mm("wood", 19.5, 2) == {"1": 19.5, "2": 19.5}
    assert labels.sub_trial_labels_mm("gel", 10.05, 1) == {"1": 10.05}
    openings = [[18.7, 18.2], [18.7, 19.5]]
    assert labels.frame_targets_mm("wood", openings, 19.5).tolist() == [[19.5, 19.5], [19.5, 19.5]]
    assert labels.rule_fields("wood") == {"target_rule": "slippage_opening"}


def test_empty_targets_are_a_displacement_of_each_frame() -> None:
    openings = np.array([[40.0, 39.0], [30.0, 28.0]])
    assert labels.sub_trial_labels_mm("empty", 29.9, 2) is None
    assert labels.frame_targets_mm("empty", openings, None).tolist() == [[38.5, 37.5], [28.5, 26.5]]
    assert labels.rule_fields("empty") == {"target_rule": "empty_displacement", "empty_target_displacement_mm": -1.5}
    assert labels.target_rule("empty") == labels.EMPTY_RULE and labels.target_rule("foam") == labels.SLIPPAGE_RULE


def test_targets_as_read_back() -> None:
    openings = [[18.0, 19.5]] * 3
    assert labels.sub_trial_targets_mm("wood", True, openings, 19.5).shape == (3, 2)
    assert labels.sub_trial_targets_mm("wood", False, openings, 19.5) is None  # interrupted: no slippage opening
    assert labels.sub_trial_targets_mm("wood", True, openings, None) is None
    assert labels.sub_trial_targets_mm("wood", True, [], 19.5) is None
    assert labels.sub_trial_targets_mm("empty", True, openings, None).tolist() == [[16.5, 18.0]] * 3
    with pytest.raises(ValueError, match="needs a finite slippage opening"):
        labels.frame_targets_mm("wood", openings, float("nan"))


def test_the_stored_slippage_opening_is_the_active_agents_label_in_either_format() -> None:
    format_1 = {"1": 18.7, "2": 19.5}  # agent 2 active; agent 1 kept its own held opening
    assert labels.stored_slip_opening_mm(format_1, 2) == 19.5
    assert labels.stored_slip_opening_mm({"1": 19.5, "2": 19.5}, 1) == 19.5
    assert labels.stored_slip_opening_mm(None, 1) is None
    for broken in ({}, {"2": None}, [19.5], {"2": float("inf")}):
        with pytest.raises((ValueError, TypeError)):
            labels.stored_slip_opening_mm(broken, 2)


@pytest.mark.parametrize(
    ("material", "agent", "active", "opening", "slips"),
    [
        ("wood", 1, 1, 19.45, True),
        ("wood", 1, 1, 19.44, False),
        ("wood", 2, 1, 25.0, False),  # the stationary gripper never slips
        ("empty", 1, 1, 50.0, False),  # nothing to slip
    ],
)
def test_slip_flags(material: str, agent: int, active: int, opening: float, slips: bool) -> None:
    assert labels.expected_slip(material, agent, active, opening, 19.5) is slips
