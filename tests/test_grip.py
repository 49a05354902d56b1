"""Tests of the grip judgement from the finger joints: empty after closing, slipped carrying."""

import numpy as np
import pytest

from shelfpick.models.humanoid import GRIPPER_OPEN_M
from shelfpick.planning.grip import (
    after_retries_detail,
    empty_grip_detail,
    finger_gap_m,
    grip_fits_item,
    no_contact_detail,
    release_opening_m,
    slip_detail,
)


def test_finger_gap_is_the_sum_of_the_fingers_openings():
    q = np.array([9.0, 0.05, 9.0, 0.025])
    assert finger_gap_m(q, (1, 3)) == pytest.approx(0.075)


def test_closed_on_nothing_is_reported_with_the_gap():
    assert empty_grip_detail(0.002, 0.008) == (
        "the fingers closed to a 2.0 mm gap: nothing between them"
    )
    assert empty_grip_detail(0.15, 0.008) == ""


def test_fingers_that_reach_their_command_touch_nothing():
    # Commanded to 73 mm (a squeeze past an item planned 113 mm wide): stopping at 76 mm is
    # reaching the command; stopping at 90 mm is resting on something.
    assert no_contact_detail(0.076, 0.073, 0.006) == (
        "the fingers closed to 76.0 mm, their command 73.0 mm: they touch nothing"
    )
    assert no_contact_detail(0.090, 0.073, 0.006) == ""
    # Fingers commanded fully shut are judged by the empty-grip check instead.
    assert no_contact_detail(0.004, 0.0, 0.006) == ""


def test_a_slip_is_a_closing_beyond_the_settling_of_a_firm_grip():
    # Settling by 13 mm is no slip; closing by 30 mm is, and so is a nearly closed gap.
    assert slip_detail(0.137, 0.150, 0.025, 0.008, "LIFT") == ""
    assert slip_detail(0.120, 0.150, 0.025, 0.008, "LIFT") == (
        "the finger gap closed from 150.0 to 120.0 mm during LIFT"
    )
    assert slip_detail(0.005, 0.010, 0.025, 0.008, "PLACE") == (
        "the finger gap closed from 10.0 to 5.0 mm during PLACE"
    )



def test_fingers_that_reach_their_command_while_carrying_hold_nothing():
    # A loose grip on a light item: the gap closes only 8 mm, but to the command.
    assert slip_detail(0.1005, 0.1082, 0.025, 0.008, "PLACE", commanded_gap_m=0.100) == (
        "the finger gap closed from 108.2 to 100.5 mm (their command 100.0 mm) during PLACE"
    )
    # Still pressing 5 mm short of the command: held.
    assert slip_detail(0.105, 0.1082, 0.025, 0.008, "PLACE", commanded_gap_m=0.100) == ""


def test_after_retries_names_the_first_slip_then_the_end():
    detail = after_retries_detail("first", 1, "then this")
    assert detail == "first; after 1 retry grasp(s) then this"


def test_a_grip_fits_the_item_within_the_tolerance_either_way():
    assert grip_fits_item(0.0346, 0.0353, 0.025)
    assert grip_fits_item(0.060, 0.0353, 0.025)
    assert not grip_fits_item(0.061, 0.0353, 0.025)  # wider: something else
    assert not grip_fits_item(0.0967, 0.045, 0.025)
    assert not grip_fits_item(0.010, 0.0353, 0.025)  # narrower: not the item's width


def test_fingers_that_stopped_wide_open_past_their_stop_to_let_go():
    # Two items wedged 14 cm apart: opening to the approach's 6 cm per finger keeps them wedged.
    assert release_opening_m(0.14, 0.06, 0.015) == pytest.approx(0.085)
    # A grip narrower than the approach's opening opens to that opening.
    assert release_opening_m(0.05, 0.06, 0.015) == pytest.approx(0.06)
    # Never past the gripper's travel.
    assert release_opening_m(0.24, 0.06, 0.015) == pytest.approx(GRIPPER_OPEN_M)
    with pytest.raises(ValueError, match="margin_m must be finite and >= 0, got -0.01"):
        release_opening_m(0.1, 0.06, -0.01)
    with pytest.raises(ValueError, match="gap_m"):
        release_opening_m(float("nan"), 0.06, 0.01)
