"""Tests of the grasp candidates on a fitted model: front and top pinches, a neighbour blocking
a candidate, rotated items, the palm by a wall, and the plan trying them in order."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from shelfpick.models.humanoid import FINGER_PAD_THICKNESS_M, GRIPPER_OPEN_M
from shelfpick.models.shelf import bin_inner_box_W
from shelfpick.planning.grasp import GraspConfig
from shelfpick.planning.grasp_candidates import (
    FRONT,
    TOP,
    GraspCandidatesConfig,
    TargetBox,
    box_from_points,
    grasp_candidates,
    horizontal_axes_Bin,
)
from shelfpick.planning.grasp_layout import between_pads_voxels, blocked_voxels, held_box_Tool

X_WShelf = RigidTransform()
BIN = "bin_K"
X_WBase = RigidTransform(RollPitchYaw(0, 0, np.pi), [1.15, 0.0, 0.0])


def bin_frame():
    box = bin_inner_box_W(BIN, X_WShelf)
    return box.X_ShelfBin, box.half_size_m


def item_on_floor(p_xy_Bin, size_m, yaw_rad=0.0) -> TargetBox:
    """A box lying on the bin's floor at bin-frame (x, y), turned by ``yaw_rad``."""
    X_WBin, half = bin_frame()
    p_Bin = np.array([p_xy_Bin[0], p_xy_Bin[1], -half[2] + size_m[2] / 2])
    X_BinItem = RigidTransform(RotationMatrix.MakeZRotation(yaw_rad), p_Bin)
    return TargetBox(X_WItem=X_WBin @ X_BinItem, size_m=np.asarray(size_m, dtype=float))


def usable(candidates):
    return [c for c in candidates if not c.refused]


def test_an_item_in_the_middle_gets_a_front_pinch_across_the_width_first():
    box = item_on_floor((0.05, 0.0), (0.12, 0.06, 0.05))
    candidates = grasp_candidates(box, X_WShelf, BIN, X_WBase)
    best = candidates[0]
    assert best.kind == FRONT and not best.refused
    assert "the bin's width" in best.name
    assert best.decision.item_width_m == pytest.approx(0.06)
    assert best.decision.finger_open_m == pytest.approx(0.03 + GraspConfig().finger_gap_margin_m)
    assert best.arm == best.decision.arm
    # Both arms are offered; the far one scores less.
    arms = {c.arm for c in candidates}
    assert arms == {"left", "right"}
    record = best.record()
    assert record["kind"] == FRONT and record["item_width_m"] == pytest.approx(0.06)


def test_an_item_flush_against_a_side_wall_is_pinched_from_above_across_the_depth():
    _, half = bin_frame()
    width = 0.06
    # 10 mm from the wall: a finger needs 12 mm plus margins; the wrist above fits.
    box = item_on_floor((0.0, half[1] - width / 2 - 0.010), (0.10, width, 0.04))
    candidates = grasp_candidates(box, X_WShelf, BIN, X_WBase)
    fronts = [c for c in candidates if c.kind == FRONT]
    assert fronts and all("no room for a finger" in c.refused for c in fronts)
    assert "(10 mm, a finger needs 20 mm)" in fronts[0].refused
    best = usable(candidates)[0]
    assert best.kind == TOP and "the bin's depth" in best.name
    assert best.decision.item_width_m == pytest.approx(0.10)
    # The fingers point down.
    z_W = best.decision.X_WToolGrasp.rotation().matrix()[:, 2]
    assert z_W[2] == pytest.approx(-1.0)


def test_a_candidate_blocked_by_a_neighbour_loses():
    X_WBin, _ = bin_frame()
    box = item_on_floor((0.05, 0.0), (0.12, 0.06, 0.05))
    clear = grasp_candidates(box, X_WShelf, BIN, X_WBase)[0]
    assert clear.kind == FRONT
    # A neighbour's voxels exactly where the + finger of that pinch closes.
    tool_Bin = X_WBin.inverse() @ clear.decision.X_WToolGrasp.translation()
    finger_y = tool_Bin[1] + clear.decision.finger_open_m + FINGER_PAD_THICKNESS_M / 2
    # A neighbour's side, 5 mm voxels over 2 cm by 1.5 cm of the pad's place: more than a
    # few stray labels.
    grid = np.stack(np.meshgrid(
        tool_Bin[0] + np.arange(-0.01, 0.0101, 0.005), [finger_y],
        tool_Bin[2] + np.arange(-0.0075, 0.0076, 0.005), indexing="ij"), -1).reshape(-1, 3)
    obstacles_W = X_WBin.multiply(grid.T).T
    blocked = grasp_candidates(box, X_WShelf, BIN, X_WBase, obstacle_points_W=obstacles_W)
    same = [c for c in blocked if c.name == clear.name][0]
    assert same.blocked_voxels > GraspCandidatesConfig().max_blocked_voxels
    assert "voxels of another item in the open hand's way at the grasp" in same.refused
    assert same.score < clear.score
    assert blocked[0].name != clear.name


def test_a_rotated_item_is_pinched_across_its_own_axis():
    yaw = np.deg2rad(25.0)
    box = item_on_floor((0.05, 0.0), (0.17, 0.05, 0.04), yaw_rad=yaw)
    X_WBin, _ = bin_frame()
    axes = horizontal_axes_Bin(box, X_WBin)
    assert len(axes) == 4  # the bin's width and depth, and the item's two horizontal axes
    candidates = usable(grasp_candidates(box, X_WShelf, BIN, X_WBase))
    best = candidates[0]
    assert best.kind == FRONT and "item's axis" in best.name
    assert best.decision.item_width_m == pytest.approx(0.05, abs=1e-9)
    # Across the bin's width the same item spans much more.
    across_width = [c for c in candidates if "the bin's width" in c.name and c.kind == FRONT][0]
    assert across_width.decision.item_width_m > 0.1
    assert across_width.score < best.score


def test_an_item_wider_than_the_gripper_in_every_direction_is_refused():
    box = item_on_floor((0.0, 0.0), (0.27, 0.25, 0.05))
    candidates = grasp_candidates(box, X_WShelf, BIN, X_WBase)
    assert not usable(candidates)
    assert any(f"{2 * GRIPPER_OPEN_M:.3f} m" in c.refused for c in candidates)


def test_a_tall_item_leaves_no_room_for_a_top_pinch():
    box = item_on_floor((0.05, 0.0), (0.06, 0.06, 0.2))
    tops = [c for c in grasp_candidates(box, X_WShelf, BIN, X_WBase) if c.kind == TOP]
    assert tops and all("no room above the item" in c.refused for c in tops)


def test_box_from_points_is_the_bounding_box_in_bin_axes():
    X_WBin, _ = bin_frame()
    points_Bin = np.array([[0.0, 0.0, -0.1], [0.1, 0.04, -0.05]])
    box = box_from_points(X_WBin.multiply(points_Bin.T).T, X_WBin)
    np.testing.assert_allclose(box.size_m, [0.1, 0.04, 0.05], atol=1e-12)
    np.testing.assert_allclose(X_WBin.inverse() @ box.X_WItem.translation(), [0.05, 0.02, -0.075],
                               atol=1e-12)
    assert box.source == "segment"


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="max_front_yaw_deg must be <= 60"):
        GraspCandidatesConfig(max_front_yaw_deg=80.0).validate()
    with pytest.raises(ValueError, match=r"GraspCandidatesConfig.wall_clearance_m must be >= 0"):
        GraspCandidatesConfig(wall_clearance_m=-1.0).validate()


def test_a_voxel_above_the_finger_blocks_the_way_down():
    _, half = bin_frame()
    X_WBin, _ = bin_frame()
    # Flush against the wall: only top pinches across the depth remain.
    box = item_on_floor((0.0, half[1] - 0.03 - 0.010), (0.10, 0.06, 0.04))
    top = usable(grasp_candidates(box, X_WShelf, BIN, X_WBase))[0]
    assert top.kind == TOP and top.blocked_voxels == 0
    tool_Bin = X_WBin.inverse() @ top.decision.X_WToolGrasp.translation()
    closing_Bin = X_WBin.rotation().inverse() @ top.decision.X_WToolGrasp.rotation().col(1)
    finger_Bin = tool_Bin + (top.decision.finger_open_m + FINGER_PAD_THICKNESS_M / 2) * closing_Bin
    # Voxels of something resting over the finger's place, 2 to 3 cm above the grasp.
    above = finger_Bin + np.array([[0.0, 0.0, dz] for dz in (0.02, 0.025, 0.03)]) + [0, 0, 0.04]
    blocked = grasp_candidates(box, X_WShelf, BIN, X_WBase,
                               obstacle_points_W=X_WBin.multiply(above.T).T)
    same = [c for c in blocked if c.name == top.name][0]
    assert same.blocked_voxels == 3


def test_a_flat_item_is_not_pinched_from_above_by_the_fingertips():
    # The pencils' box lies flat, 12 mm thick: fingertips 8 mm above the floor would hold 4 mm
    # of its sides.
    box = item_on_floor((0.0, 0.0), (0.095, 0.215, 0.012), yaw_rad=np.pi / 2)
    candidates = grasp_candidates(box, X_WShelf, BIN, X_WBase)
    # Across its 95 mm width (its 215 mm length does not fit the open gripper).
    tops = [c for c in candidates if c.kind == TOP and "0.215 m wide" not in c.refused]
    assert tops
    for top in tops:
        assert top.refused.startswith("the pads would touch the item on a strip"), top.refused
    # A 50 mm tall box in the same place keeps its top pinches.
    tall = item_on_floor((0.0, 0.0), (0.095, 0.215, 0.05), yaw_rad=np.pi / 2)
    assert any(c.kind == TOP and not c.refused for c in grasp_candidates(tall, X_WShelf, BIN,
                                                                         X_WBase))


def _voxel_slab_Bin(x_range, y_range, z_range, step=0.005):
    """5 mm voxel centers filling a box in the bin frame."""
    axes = [np.arange(lo, hi + 1e-9, step) for lo, hi in (x_range, y_range, z_range)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def test_a_front_pinch_enters_over_a_low_neighbour_in_front_of_the_target():
    X_WBin, half = bin_frame()
    box = item_on_floor((-0.10, 0.0), (0.12, 0.06, 0.05))
    clear = grasp_candidates(box, X_WShelf, BIN, X_WBase)
    assert clear[0].kind == FRONT and clear[0].decision.way_voxels == 0
    # A neighbour 5 cm tall lying on the floor between the opening and the target (a few cm in
    # front of where the palm stops), as wide as the open hand: the hand at the usual lift would
    # sweep through its top.
    floor = -half[2]
    front_Bin = _voxel_slab_Bin((0.03, 0.10), (-0.08, 0.08), (floor + 0.005, floor + 0.05))
    obstacles_W = X_WBin.multiply(front_Bin.T).T
    over = grasp_candidates(box, X_WShelf, BIN, X_WBase, obstacle_points_W=obstacles_W)
    config = GraspCandidatesConfig()
    # Pitched down as usual, the forearm under the fascia lets the hand rise too little: its
    # way in stays blocked, so it is tried only after the others (not refused).
    pitched = [c for c in over if c.name == clear[0].name][0]
    assert not pitched.refused and pitched.decision.way_voxels > config.max_blocked_voxels
    excess = pitched.decision.way_voxels - config.max_blocked_voxels
    assert pitched.score == pytest.approx(
        clear[0].score - config.blocked_way_penalty - config.way_voxel_penalty * excess
    )
    # Pitched less, the same pinch enters higher, over the neighbour.
    best = over[0]
    assert "low pitch" in best.name and not best.refused
    assert best.decision.way_voxels <= config.max_blocked_voxels
    low = [c for c in clear if c.name == best.name][0]
    np.testing.assert_allclose(best.decision.X_WToolGrasp.translation(),
                               low.decision.X_WToolGrasp.translation())
    assert best.decision.lift_m > low.decision.lift_m
    assert best.record()["way_voxels"] == best.decision.way_voxels


def test_a_way_in_through_fewer_voxels_of_a_neighbour_scores_higher():
    X_WBin, half = bin_frame()
    box = item_on_floor((-0.10, 0.0), (0.12, 0.06, 0.05))
    floor = -half[2]
    name = grasp_candidates(box, X_WShelf, BIN, X_WBase)[0].name

    def way_in_score(height_m: float) -> tuple[float, int]:
        # A neighbour in front of the target, as wide as the open hand, ``height_m`` tall: the
        # usual pinch's way in meets more of it the taller it stands.
        front_Bin = _voxel_slab_Bin((0.03, 0.10), (-0.08, 0.08),
                                    (floor + 0.005, floor + height_m))
        over = grasp_candidates(box, X_WShelf, BIN, X_WBase,
                                obstacle_points_W=X_WBin.multiply(front_Bin.T).T)
        pitched = [c for c in over if c.name == name][0]
        assert not pitched.refused
        return pitched.score, pitched.decision.way_voxels

    low_score, low_voxels = way_in_score(0.05)
    high_score, high_voxels = way_in_score(0.07)
    config = GraspCandidatesConfig()
    assert config.max_blocked_voxels < low_voxels < high_voxels
    assert high_score == pytest.approx(
        low_score - config.way_voxel_penalty * (high_voxels - low_voxels)
    )


def test_a_neighbour_where_the_palm_comes_down_blocks_the_grasp():
    X_WBin, _ = bin_frame()
    box = item_on_floor((-0.05, 0.0), (0.12, 0.06, 0.05))
    clear = grasp_candidates(box, X_WShelf, BIN, X_WBase)[0]
    assert clear.kind == FRONT
    R_BinTool = (X_WBin.rotation().inverse() @ clear.decision.X_WToolGrasp.rotation()).matrix()
    tool_Bin = X_WBin.inverse() @ clear.decision.X_WToolGrasp.translation()
    # Voxels of something standing where the palm sits behind the fingers (2 cm behind their
    # root), not between the fingers.
    palm_Bin = tool_Bin + R_BinTool @ np.array([0.0, 0.0, -0.06])
    block_Bin = palm_Bin + _voxel_slab_Bin((-0.01, 0.01), (-0.02, 0.02), (-0.01, 0.01))
    blocked = grasp_candidates(box, X_WShelf, BIN, X_WBase,
                               obstacle_points_W=X_WBin.multiply(block_Bin.T).T)
    same = [c for c in blocked if c.name == clear.name][0]
    assert same.blocked_voxels > GraspCandidatesConfig().max_blocked_voxels
    assert "in the open hand's way at the grasp" in same.refused


def test_the_held_item_carried_out_counts_what_it_would_sweep_along():
    # The tool pointing into the bin (-x), closing along y (its x is the bin's z); the item, a
    # 5 cm box turned 30 deg about the vertical, held 5.5 cm ahead of the tool, its center 1.5 cm
    # below it.
    R_BinTool = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    p_grasp = np.array([-0.10, 0.0, 0.0])
    item = TargetBox(RigidTransform(RotationMatrix.MakeZRotation(np.pi / 6),
                                    p_grasp + [-0.055, 0.0, -0.015]), np.full(3, 0.05))
    p_ToolItem, R_ToolItem, half = held_box_Tool(item, RigidTransform(), p_grasp, R_BinTool,
                                                 shrink_m=0.0)
    np.testing.assert_allclose(p_ToolItem, [-0.015, 0.0, 0.055], atol=1e-12)
    np.testing.assert_allclose(half, [0.025] * 3)
    np.testing.assert_allclose(R_BinTool @ R_ToolItem, item.X_WItem.rotation().matrix(),
                               atol=1e-12)
    held = (p_ToolItem, R_ToolItem, half)
    way_out = np.array([p_grasp, [0.30, 0.0, 0.0]])
    # A neighbour's voxel on the way out, 3 cm below the tool: under the open hand (its palm
    # reaches 2 cm down), in the item's way.
    low = np.array([[0.05, 0.0, -0.03]])
    assert blocked_voxels(low, way_out, R_BinTool, 0.03) == 0
    assert blocked_voxels(low, way_out, R_BinTool, 0.03, held_Tool=held) == 1
    # Beside the way (10 cm across) the item does not meet it, nor what lies inside the item
    # where it was grasped (its own mislabelled voxels, or what rides on it).
    aside = low + [0.0, 0.10, 0.0]
    own = np.array([p_grasp + [-0.055, 0.0, -0.015]])
    assert blocked_voxels(np.concatenate([aside, own]), way_out, R_BinTool, 0.03,
                          held_Tool=held) == 0


def test_an_item_lying_on_a_flat_target_refuses_the_pinches_that_would_close_on_it():
    # A 30 mm flat box with a 35 mm card lying on its middle: a top pinch across the box's
    # width has the card between its pads above the box, and closes on it.
    X_WBin, half = bin_frame()
    box = item_on_floor((0.0, 0.0), (0.16, 0.08, 0.03))
    alone = grasp_candidates(box, X_WShelf, BIN, X_WBase)
    floor = -half[2]
    card_Bin = _voxel_slab_Bin((-0.05, 0.05), (-0.035, 0.035), (floor + 0.035, floor + 0.065))
    with_card = grasp_candidates(box, X_WShelf, BIN, X_WBase,
                                 obstacle_points_W=X_WBin.multiply(card_Bin.T).T)
    assert any(c.kind == TOP for c in usable(alone))
    assert not usable(with_card)
    reason = "between the pads, off the target: the fingers would close on it too"
    assert any(reason in c.refused for c in with_card if c.kind == TOP)
    # Without the rule, the card's voxels leave the upright top pinches planned.
    lax = GraspCandidatesConfig(max_between_pads_voxels=10**6)
    assert any(c.kind == TOP for c in usable(grasp_candidates(
        box, X_WShelf, BIN, X_WBase, obstacle_points_W=X_WBin.multiply(card_Bin.T).T,
        config=lax)))
    # The same card by the bin's far wall, clear of the pads, refuses none of them so.
    away_Bin = card_Bin + np.array([0.0, half[1] - 0.05, 0.0])
    away = grasp_candidates(box, X_WShelf, BIN, X_WBase,
                            obstacle_points_W=X_WBin.multiply(away_Bin.T).T)
    assert not any("between the pads" in c.refused for c in away)


def test_between_pads_voxels_counts_only_what_lies_off_the_target_between_the_pads():
    # The tool at the origin closing along world y, the pads 40 mm out, the fingers along z;
    # the target a 60 mm cube at the origin.
    box = TargetBox(X_WItem=RigidTransform(), size_m=np.array([0.06, 0.06, 0.06]))
    X_WTool = RigidTransform()
    margin = 0.01
    opening = 0.04

    def count(points):
        return between_pads_voxels(np.array(points), X_WTool, opening, box, margin)

    assert count([[0.0, 0.0, 0.0], [0.0, 0.02, 0.02]]) == 0  # the target itself
    assert count([[0.0, 0.035, 0.0], [0.0, 0.0, 0.038]]) == 0  # its border, within the margin
    assert count([[0.0, 0.0, 0.039], [0.0, 0.0, -0.039]]) == 0  # but past the pads' length
    assert count([[0.0, 0.0, 0.0], [0.0, 0.039, 0.0], [0.0, 0.0, 0.0]]) == 0
    # Between the pads, off the target by more than the margin.
    outside = [[0.0, 0.0, 0.0]]
    assert count(outside) == 0
    wide = TargetBox(X_WItem=RigidTransform(), size_m=np.array([0.06, 0.02, 0.06]))
    assert between_pads_voxels(np.array([[0.0, 0.03, 0.0], [0.0, -0.035, 0.01]]), X_WTool,
                               opening, wide, margin) == 2
    # Beside the pads (past the opening, or wider than the pad's width): not between them.
    assert between_pads_voxels(np.array([[0.0, 0.045, 0.0], [0.02, 0.03, 0.0]]), X_WTool,
                               opening, wide, margin) == 0
    assert count(np.zeros((0, 3))) == 0
