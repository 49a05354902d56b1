"""Tests of where the open hand fits in a bin: the fingers' room to the walls, the palm and the
wrist inside them."""

import numpy as np
import pytest

from shelfpick.models.humanoid import FINGER_PAD_THICKNESS_M, FINGER_PAD_WIDTH_M
from shelfpick.planning.finger_room import (
    FingerMargins,
    FrontTrim,
    HandPoint,
    finger_placement,
    hand_shift_range,
    max_inner_distance_m,
    pad_contact_m,
    place_fingers,
)

MARGINS = FingerMargins(gap_m=0.02, least_m=0.004, wall_clearance_m=0.004)
# A bin 0.30 m wide (y within +-0.15) and 0.40 m deep (the back wall at x = -0.20).
WALLS = [(np.array([0.0, 1.0]), 0.15), (np.array([0.0, -1.0]), 0.15), (np.array([1.0, 0.0]), 0.20)]
CLOSING, APPROACH = np.array([0.0, 1.0]), np.array([-1.0, 0.0])
PALM = [HandPoint(lateral, back) for lateral in (0.07, -0.07) for back in (0.03, 0.07)]


def test_finger_placement_takes_the_margin_from_the_wall_side():
    free = finger_placement(0.03, (np.inf, np.inf), MARGINS)
    assert free == pytest.approx((0.05, 0.0))
    # 8 mm of room on the + side: that finger gets 8 mm, the tool shifts toward -.
    opening, shift = finger_placement(0.03, (0.038, np.inf), MARGINS)
    assert opening == pytest.approx((0.038 + 0.05) / 2)
    assert shift == pytest.approx((0.038 - 0.05) / 2)
    flush = finger_placement(0.03, (0.031, np.inf), MARGINS)
    assert isinstance(flush, str) and "no room for a finger" in flush and "+ side" in flush
    too_wide = finger_placement(0.13, (np.inf, np.inf), MARGINS)
    assert isinstance(too_wide, str) and "0.260 m wide" in too_wide


def test_max_inner_distance_counts_the_pad_thickness_and_its_extent():
    walls = [(np.array([0.0, 1.0]), 0.10)]
    straight = max_inner_distance_m(np.zeros(2), np.array([0.0, 1.0]), np.array([1.0, 0.0]),
                                    0.04, walls)
    assert straight == pytest.approx(0.10 - FINGER_PAD_THICKNESS_M)
    # A finger turned 30 deg reaches the wall with its corner first.
    c = np.array([np.sin(np.pi / 6), np.cos(np.pi / 6)])
    p = np.array([c[1], -c[0]])
    turned = max_inner_distance_m(np.zeros(2), c, p, 0.04, walls)
    assert turned == pytest.approx((0.10 - 0.04 * abs(p[1])) / c[1] - FINGER_PAD_THICKNESS_M)
    away = max_inner_distance_m(np.zeros(2), np.array([0.0, -1.0]), p, 0.04, walls)
    assert away == np.inf


def test_the_palm_bounds_the_tool_shift_by_the_walls():
    low, high = hand_shift_range(np.zeros(2), CLOSING, APPROACH, PALM, WALLS)
    assert (low, high) == pytest.approx((-0.08, 0.08))
    # A wrist sphere 10 mm in radius on the tool's axis takes 10 mm more from neither side.
    wrist = [HandPoint(0.0, 0.10, 0.01)]
    assert hand_shift_range(np.zeros(2), CLOSING, APPROACH, wrist, WALLS) == pytest.approx(
        (-0.14, 0.14)
    )
    # A hand turned 30 deg: its palm's far corner swings toward the + wall.
    c = np.array([np.sin(np.pi / 6), np.cos(np.pi / 6)])
    a = np.array([-c[1], c[0]])  # the approach, perpendicular to the closing axis
    low_t, high_t = hand_shift_range(np.zeros(2), c, a, PALM, WALLS)
    corner_y = max(lateral * c[1] - back * a[1] for lateral in (0.07, -0.07)
                   for back in (0.03, 0.07))
    assert high_t == pytest.approx((0.15 - corner_y) / c[1])
    narrow = [(np.array([0.0, 1.0]), 0.05), (np.array([0.0, -1.0]), 0.05)]
    refusal = hand_shift_range(np.zeros(2), CLOSING, APPROACH, PALM, narrow)
    assert isinstance(refusal, str) and "does not fit between the walls" in refusal


def test_a_small_item_by_a_wall_moves_the_tool_off_the_wall_for_the_palm():
    # A 40 mm item 60 mm from the + wall: the fingers fit (each wants 20 mm past the item), but
    # the 0.14 m palm centered on the item would reach 10 mm past the wall.
    p = np.array([0.0, 0.09])
    opening, shift = place_fingers(p, CLOSING, APPROACH, 0.04, 0.04, WALLS, MARGINS, PALM)
    assert opening == pytest.approx(0.04)
    assert shift == pytest.approx(-0.01)
    assert p[1] + shift + 0.07 == pytest.approx(0.15)
    # 40 mm from the wall the shift would press the - finger onto the item.
    crowded = place_fingers(np.array([0.0, 0.11]), CLOSING, APPROACH, 0.04, 0.04, WALLS,
                            MARGINS, PALM)
    assert crowded == "no room for the palm beside the wall with the fingers around the item"


def test_pad_contact_is_the_overlap_of_the_pad_with_the_items_outline():
    # A box 60 mm across the pad's width, 30 mm along the fingers, its near edge 25 mm past the
    # tool along them: the pad (25 mm wide, 80 mm long, centered on the tool) meets it on
    # 25 x 15 mm.
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners = signs * np.array([0.03, 0.02, 0.015]) + np.array([0.0, 0.0, 0.04])
    width_m, area_m2 = pad_contact_m(corners)
    assert width_m == pytest.approx(0.015)
    assert area_m2 == pytest.approx(FINGER_PAD_WIDTH_M * 0.015)
    assert pad_contact_m(corners + [0.0, 0.0, 0.2]) == (0.0, 0.0)


def test_a_pitched_pad_on_a_flat_item_meets_its_whole_thin_side_or_a_sliver_of_it():
    # A 12 mm thick item 95 mm deep, seen along the closing axis, under a pad pitched 25 deg.
    pitch = np.deg2rad(25.0)
    rotation = np.array([[np.cos(pitch), -np.sin(pitch)], [np.sin(pitch), np.cos(pitch)]])

    def corners(center_z):
        outline = np.array([[x, z] for x in (-0.006, 0.006) for z in (-0.0475, 0.0475)])
        outline = outline @ rotation.T + [0.0, center_z]
        return np.array([[p[0], y, p[1]] for p in outline for y in (-0.03, 0.03)])

    # Centered on the pad: the patch is the item's whole 12 mm thickness, a long strip.
    width_m, area_m2 = pad_contact_m(corners(0.0))
    assert width_m == pytest.approx(0.012, abs=1e-4)
    assert area_m2 > 5e-4
    # The item's far end just reaching the fingertips: a sliver.
    sliver_m, _ = pad_contact_m(corners(0.082))
    assert sliver_m < 0.005


# The bin of WALLS (x toward its opening) with its front plane at x = +0.20, and the walls 4 mm
# nearer (the clearance); a flange narrows the opening's + side from 0.15 to 0.127.
INNER = [(np.array([0.0, 1.0]), 0.146), (np.array([0.0, -1.0]), 0.146),
         (np.array([-1.0, 0.0]), 0.196)]
FRONT = FrontTrim(0.196, [(np.array([0.0, 1.0]), 0.123), (np.array([0.0, -1.0]), 0.146)])


def test_a_finger_reaching_the_front_trim_stays_inside_the_opening():
    # Deep in the bin the finger's back end (0.04 behind the tool) is far from the front.
    deep = max_inner_distance_m(np.array([0.0, 0.0]), CLOSING, APPROACH, 0.04, INNER, FRONT)
    assert deep == pytest.approx(0.146 - FINGER_PAD_THICKNESS_M)
    # 1 cm short of the front plane the bin's wall still holds it; 2 mm short, the flange does.
    clear = max_inner_distance_m(np.array([0.15, 0.0]), CLOSING, APPROACH, 0.04, INNER, FRONT)
    assert clear == pytest.approx(0.146 - FINGER_PAD_THICKNESS_M)
    shallow = max_inner_distance_m(np.array([0.158, 0.0]), CLOSING, APPROACH, 0.04, INNER, FRONT)
    assert shallow == pytest.approx(0.123 - FINGER_PAD_THICKNESS_M)
    # The - side has no flange: the same room there.
    other = max_inner_distance_m(np.array([0.158, 0.0]), -CLOSING, APPROACH, 0.04, INNER, FRONT)
    assert other == pytest.approx(0.146 - FINGER_PAD_THICKNESS_M)
    # A 0.13 m item 50 mm right of the middle: its + finger fits deep, not by the flange.
    args = (CLOSING, APPROACH, 0.04, 0.13, INNER, MARGINS, [])
    assert not isinstance(place_fingers(np.array([0.10, 0.05]), *args, FRONT), str)
    refusal = place_fingers(np.array([0.158, 0.05]), *args, FRONT)
    assert isinstance(refusal, str) and "no room for a finger" in refusal and "+ side" in refusal
    # Without the trim the same shallow grasp is laid out (where the IK then met the flange).
    assert not isinstance(place_fingers(np.array([0.158, 0.05]), *args), str)


def test_a_palm_corner_past_the_front_plane_stays_inside_the_opening():
    palm = [HandPoint(lateral, 0.07) for lateral in (0.07, -0.07)]
    low, high = hand_shift_range(np.array([0.10, 0.0]), CLOSING, APPROACH, palm, INNER, FRONT)
    assert (low, high) == pytest.approx((-(0.146 - 0.07), 0.146 - 0.07))
    # The tool at 0.15: the palm's corners at x = 0.22, past the front plane, between the flange
    # on the + side and the wall on the - side.
    low, high = hand_shift_range(np.array([0.15, 0.0]), CLOSING, APPROACH, palm, INNER, FRONT)
    assert (low, high) == pytest.approx((-(0.146 - 0.07), 0.123 - 0.07))
