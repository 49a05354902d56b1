"""Tests of the grasp decision: arm by side, approach, tool depth/height, finger gap, place."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from shelfpick.models.humanoid import GRIPPER_OPEN_M
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.planning.grasp import (
    FOREARM_RADIUS_M,
    WRIST_TO_TOOL_M,
    GraspConfig,
    GraspDecisionError,
    ItemExtent,
    bin_lip_height_W,
    choose_arm,
    decide_grasp,
    finger_openings_m,
    hand_drop_below_tool_m,
    item_extent_Bin,
    item_top_z,
    lift_height_m,
    palm_drop_below_tool_m,
    place_tool_position_W,
    tool_depth_x_Bin,
    tool_height_and_pitch,
)

# The robot stands at x = 1.15 facing the shelf (-x): its left (+y of its base) is world -y.
X_WBase = RigidTransform(RollPitchYaw(0.0, 0.0, np.pi), [1.15, 0.0, 0.0])
X_WShelf = RigidTransform()


def box_points(center, size, num=7):
    axes = [np.linspace(-s / 2, s / 2, num) for s in size]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3) + np.asarray(center)


def on_floor(bin_name, p_xy_Bin, size):
    box = bin_inner_box_W(bin_name, X_WShelf)
    floor_z = box.X_ShelfBin.translation()[2] - box.half_size_m[2]
    p = box.X_ShelfBin.translation() + np.array([p_xy_Bin[0], p_xy_Bin[1], 0.0])
    p[2] = floor_z + size[2] / 2
    return p, floor_z


def test_arm_is_chosen_by_the_centroids_side_in_the_robots_frame():
    assert choose_arm([0.2, -0.3, 1.1], X_WBase) == "left"
    assert choose_arm([0.2, 0.3, 1.1], X_WBase) == "right"
    # Turned around (facing +x) the same world point is on the other side.
    X_WTurned = RigidTransform(RollPitchYaw(0.0, 0.0, 0.0), [-1.0, 0.0, 0.0])
    assert choose_arm([0.2, -0.3, 1.1], X_WTurned) == "right"


def test_standing_item_is_grasped_in_front_of_its_centroid_with_squeezing_fingers():
    size = (0.11, 0.11, 0.14)  # a pencil cup standing
    centroid, floor_z = on_floor("bin_H", (0.0, 0.0), size)
    grasp = decide_grasp(box_points(centroid, size), centroid, X_WShelf, "bin_H", X_WBase)
    p_grasp = grasp.X_WToolGrasp.translation()
    # The palm cannot pass over a 0.14 m tall item: the tool stops 0.03 m past its front face,
    # which is 0.055 m in front of the centroid (+x toward the opening).
    assert p_grasp[0] == pytest.approx(centroid[0] + 0.055 - 0.03)
    assert p_grasp[1] == pytest.approx(centroid[1])
    assert p_grasp[2] == pytest.approx(centroid[2])  # high enough already
    # Fingers: open 2 cm clear of each side, commanded the squeeze past each face.
    assert grasp.finger_open_m == pytest.approx(0.11 / 2 + 0.02)
    assert grasp.finger_closed_m == pytest.approx(0.11 / 2 - GraspConfig().squeeze_m)
    # The approach is into the bin (-x), pitched down just enough that the forearm (radius 0.04)
    # clears the lip (0.029 m above this bin's floor) by 0.012: sin(pitch) = (0.081 - 0.07) / 0.1.
    lip_above_floor = bin_lip_height_W("bin_H", X_WShelf) - floor_z
    assert lip_above_floor == pytest.approx(0.029)
    expected_pitch = np.arcsin((lip_above_floor + 0.04 + 0.012 - 0.07) / 0.10)
    assert grasp.pitch_rad == pytest.approx(expected_pitch, abs=1e-9)
    R = grasp.X_WToolGrasp.rotation().matrix()
    np.testing.assert_allclose(
        R[:, 2], [-np.cos(expected_pitch), 0.0, -np.sin(expected_pitch)], atol=1e-12
    )
    np.testing.assert_allclose(R[:, 1], [0.0, 1.0, 0.0], atol=1e-12)  # closing across the bin
    # The lift takes the item's bottom 0.012 m over the lip; pre-grasp is outside the bin.
    assert grasp.lift_m == pytest.approx(lip_above_floor + 0.012)
    assert grasp.p_WToolAbove[2] == pytest.approx(p_grasp[2] + grasp.lift_m)
    assert grasp.p_WToolPregrasp[0] > 0.436 + 0.04
    assert grasp.arm == "left"  # bin_H's center is at y = 0: ties go left


def test_flat_item_is_grasped_at_its_centroid_under_a_pitched_hand():
    size = (0.24, 0.17, 0.03)  # the folded tee shirt lying
    centroid, floor_z = on_floor("bin_H", (-0.04, -0.035), size)
    grasp = decide_grasp(box_points(centroid, size), centroid, X_WShelf, "bin_H", X_WBase)
    p_grasp = grasp.X_WToolGrasp.translation()
    # Too low for a level hand: the tool rises until the fingertips clear the floor by 6 mm.
    assert p_grasp[2] == pytest.approx(
        floor_z + hand_drop_below_tool_m(grasp.pitch_rad) + 0.006, abs=1e-6
    )
    assert grasp.pitch_rad > np.deg2rad(20)
    # ... and the palm then passes over the shirt, so the tool goes to the centroid's depth.
    assert p_grasp[0] == pytest.approx(centroid[0])
    assert grasp.finger_open_m == pytest.approx(0.17 / 2 + GraspConfig().finger_gap_margin_m)


def test_a_few_stray_voxels_above_a_flat_item_do_not_move_its_grasp():
    size = (0.24, 0.17, 0.03)
    centroid, _ = on_floor("bin_H", (-0.04, -0.035), size)
    points = box_points(centroid, size)  # 343 points in 7 layers
    clean = decide_grasp(points, centroid, X_WShelf, "bin_H", X_WBase)
    # One stray point 5 mm above the top (under 0.5 % of the segment): the same grasp.
    stray = np.vstack([points, centroid + [0.0, 0.0, size[2] / 2 + 0.005]])
    noisy = decide_grasp(stray, centroid, X_WShelf, "bin_H", X_WBase)
    np.testing.assert_allclose(noisy.X_WToolGrasp.translation(), clean.X_WToolGrasp.translation())
    assert noisy.item_height_m == pytest.approx(clean.item_height_m)


def test_item_top_is_the_highest_layer_holding_enough_voxels():
    layers = np.repeat([0.0, 0.005, 0.010], [100, 100, 100])
    assert item_top_z(layers) == pytest.approx(0.010)  # a full top layer is the top
    assert item_top_z(np.append(layers, 0.015)) == pytest.approx(0.010)  # 1 of 301: stray
    # Within a millimeter is one layer: its highest voxel is the top.
    assert item_top_z(np.append(layers, [0.0101, 0.0102])) == pytest.approx(0.0102)
    assert item_top_z(np.append(layers, np.full(5, 0.015))) == pytest.approx(0.015)  # 5 of 305
    assert item_top_z(np.array([0.02])) == pytest.approx(0.02)


def test_item_wider_than_the_open_gripper_is_refused_with_its_width():
    size = (0.10, 0.25, 0.05)
    centroid, _ = on_floor("bin_H", (0.0, 0.0), size)
    with pytest.raises(GraspDecisionError, match="0.250 m wide"):
        decide_grasp(box_points(centroid, size), centroid, X_WShelf, "bin_H", X_WBase)


def test_bad_input_names_the_bad_value():
    with pytest.raises(ValueError, match="target_points_W"):
        decide_grasp(np.zeros((0, 3)), np.zeros(3), X_WShelf, "bin_H", X_WBase)
    with pytest.raises(ValueError, match="centroid_W"):
        decide_grasp(np.zeros((3, 3)), [np.nan, 0, 0], X_WShelf, "bin_H", X_WBase)
    with pytest.raises(ValueError, match="closing_axis"):
        decide_grasp(
            np.zeros((3, 3)),
            np.zeros(3),
            X_WShelf,
            "bin_H",
            X_WBase,
            GraspConfig(closing_axis="diagonal"),
        )


def test_place_releases_the_item_just_above_the_totes_rim():
    size = (0.11, 0.11, 0.14)
    centroid, _ = on_floor("bin_H", (0.0, 0.0), size)
    grasp = decide_grasp(box_points(centroid, size), centroid, X_WShelf, "bin_H", X_WBase)
    p = place_tool_position_W([1.0, -0.6, 0.7], [0.3, 0.4, 0.12], grasp)
    # Rim at 0.82; item bottom 3 cm above it; the tool holds the item 0.07 m above its bottom.
    np.testing.assert_allclose(p, [1.0, -0.6, 0.82 + 0.03 + 0.07], atol=1e-9)


def test_item_extent_is_measured_in_the_bin_frame():
    box = bin_inner_box_W("bin_H", X_WShelf)
    X_WBin = box.X_ShelfBin
    size = (0.10, 0.06, 0.04)
    center_W = X_WBin @ np.array([0.02, -0.01, -0.05])
    item = item_extent_Bin(box_points(center_W, size), center_W, X_WBin, np.array([0, 1.0, 0]))
    np.testing.assert_allclose(item.centroid_Bin, [0.02, -0.01, -0.05], atol=1e-12)
    assert item.width_m == pytest.approx(0.06)  # along the closing axis (world y)
    assert item.height_m == pytest.approx(0.04)
    assert item.bottom_z_Bin == pytest.approx(-0.07)
    assert item.top_z_Bin == pytest.approx(-0.03)
    assert item.front_x_Bin == pytest.approx(0.07)  # toward the opening


def test_finger_openings_clear_the_item_and_squeeze_past_it():
    config = GraspConfig(squeeze_m=0.02)
    assert finger_openings_m(0.11, config) == pytest.approx((0.075, 0.035))
    assert finger_openings_m(0.11, GraspConfig(squeeze_m=0.035)) == pytest.approx((0.075, 0.02))
    # Narrow items: the opening's floor; the squeeze never commands a negative opening.
    assert finger_openings_m(0.01, config) == pytest.approx((0.03, 0.0))
    assert finger_openings_m(0.23, config) == pytest.approx((GRIPPER_OPEN_M, 0.095))  # capped
    with pytest.raises(GraspDecisionError, match="0.245 m wide"):
        finger_openings_m(0.245, config)


def test_a_high_tool_is_level_and_a_low_one_pitches_down_over_the_lip():
    config = GraspConfig()
    floor, lip = -0.1, -0.071
    tool_z, pitch = tool_height_and_pitch(0.0, floor, lip, config)
    assert (tool_z, pitch) == (0.0, 0.0)  # the wrist passes over the lip level
    tool_z, pitch = tool_height_and_pitch(floor, floor, lip, config)
    # The hand's lowest point clears the floor, and the wrist then clears the lip.
    assert tool_z == pytest.approx(
        floor + hand_drop_below_tool_m(pitch) + config.palm_floor_clearance_m, abs=1e-6
    )
    wrist_rise = WRIST_TO_TOOL_M * np.sin(pitch)
    assert tool_z + wrist_rise == pytest.approx(
        lip + FOREARM_RADIUS_M + config.wrist_lip_clearance_m, abs=1e-6
    )


def test_tool_depth_is_the_centroids_only_when_the_palm_passes_over_the_item():
    config = GraspConfig()
    flat = ItemExtent(np.array([-0.05, 0.0, -0.085]), 0.1, -0.1, 0.03, 0.07)
    tall = ItemExtent(np.array([-0.05, 0.0, -0.03]), 0.1, -0.1, 0.14, 0.005)
    pitch = np.deg2rad(30)
    high_tool = flat.top_z_Bin + palm_drop_below_tool_m(pitch) + 0.01
    assert tool_depth_x_Bin(flat, high_tool, pitch, config) == pytest.approx(-0.05)
    # The palm would hit the tall item: the tool stops 3 cm past its front face.
    assert tool_depth_x_Bin(tall, -0.03, 0.0, config) == pytest.approx(0.005 - 0.03)


def test_lift_clears_the_lip_and_stops_under_the_ceiling():
    config = GraspConfig()
    item = ItemExtent(np.array([0.0, 0.0, -0.07]), 0.1, -0.1, 0.06, 0.05)
    lift = lift_height_m(item, -0.07, 0.0, -0.07, 0.1, config)
    assert lift == pytest.approx(-0.07 + config.lip_clearance_m + 0.1)  # the item's bottom
    # The forearm's top is at -0.03: under a ceiling at 0.03 the lift stops 3 cm below it.
    assert lift_height_m(item, -0.07, 0.0, -0.07, 0.03, config) == pytest.approx(0.03)
    assert lift_height_m(item, -0.07, 0.0, -0.07, -0.05, config) == 0.0  # no room at all


def test_grasp_config_errors_name_the_prefix_the_field_and_the_value():
    with pytest.raises(ValueError, match=r"controller.grasp.lip_clearance_m must be >= 0, got -1"):
        GraspConfig(lip_clearance_m=-1).validate("controller.grasp")
