"""The top pinch: the hand enters above the item, fingers pointing down, descends onto it and
closes across one of its horizontal axes (an item flush against a side wall has no room for a
finger beside it, but it has room in front and behind).

Upright, the wrist and the forearm stand a tool offset above the fingers, and the pinch needs
that much room under the bin's ceiling besides the lift over the lip. Turned about the closing
axis (``tilt_rad``, the wrist toward the opening, or toward the bin's middle when the fingers
close along its depth) the pads stay vertical on the item's sides while the wrist stands
lower: the same grip under a lower ceiling, the fingertips reaching a little sideways.

Frames: ``*_Bin`` is the bin's inner box frame (x toward the opening, y across, z up).
"""

import numpy as np
from pydrake.math import RigidTransform

from shelfpick.models.humanoid import (
    FINGER_LENGTH_M,
    FINGER_PAD_THICKNESS_M,
    FINGER_PAD_WIDTH_M,
    PALM_SIZE_M,
)
from shelfpick.planning.finger_room import HandPoint, max_inner_distance_m, place_fingers
from shelfpick.planning.grasp import (
    FOREARM_RADIUS_M,
    PALM_NEAR_M,
    WRIST_TO_TOOL_M,
    GraspConfig,
    GraspDecision,
    tool_rotation_W,
)
from shelfpick.planning.grasp_layout import (
    WRIST_RADIUS_M,
    BinFrame,
    GraspCandidatesConfig,
    TargetBox,
    clear_way_in,
    entry_points,
    extent_along,
    finger_margins,
    held_box_Tool,
)

_UP = np.array([0.0, 0.0, 1.0])


def tilt_direction_Bin(closing_Bin: np.ndarray, center_Bin: np.ndarray) -> np.ndarray:
    """The horizontal direction across the closing axis that a tilted top pinch's wrist leans
    toward: the opening's side, or the bin's middle when the fingers close along its depth."""
    across = np.cross(_UP, closing_Bin)
    across[2] = 0.0
    across /= np.linalg.norm(across)
    if abs(across[0]) > 0.3:
        return across if across[0] > 0 else -across
    return across if across[1] * center_Bin[1] <= 0 else -across


def _hand_points(tilt_rad: float) -> list[HandPoint]:
    """The palm's corners and (tilted) the wrist, leaning ``back_m`` toward the tilt."""
    lean = np.sin(tilt_rad)
    points = [
        HandPoint(lateral, PALM_NEAR_M * lean + across * np.cos(tilt_rad))
        for lateral in (PALM_SIZE_M[1] / 2, -PALM_SIZE_M[1] / 2)
        for across in (PALM_SIZE_M[0] / 2, -PALM_SIZE_M[0] / 2)
    ]
    if tilt_rad > 0:
        points.append(HandPoint(0.0, WRIST_TO_TOOL_M * lean, WRIST_RADIUS_M))
    return points


def top_candidate(
    box: TargetBox, frame: BinFrame, closing_Bin: np.ndarray, obstacles_Bin: np.ndarray,
    grasp_config: GraspConfig, config: GraspCandidatesConfig, pregrasp_standoff_m: float,
    tilt_rad: float = 0.0,
) -> tuple[GraspDecision | None, str, int]:
    """A top pinch closing along ``closing_Bin``, turned ``tilt_rad`` about it:
    (decision, refusal, blocked voxels)."""
    corners = frame.X_WBin.inverse().multiply(box.corners_W().T).T
    center = frame.X_WBin.inverse() @ box.X_WItem.translation()
    width = extent_along(corners, closing_Bin)
    half = frame.half_m
    cos_t, sin_t = float(np.cos(tilt_rad)), float(np.sin(tilt_rad))
    lean_Bin = tilt_direction_Bin(closing_Bin, center)
    # From the tool down to the fingers' lowest corner, and up to the palm's lowest edge.
    finger_drop = FINGER_LENGTH_M / 2 * cos_t + FINGER_PAD_WIDTH_M / 2 * sin_t
    palm_rise = PALM_NEAR_M * cos_t - PALM_SIZE_M[0] / 2 * sin_t
    floor, bottom, top = -half[2], float(corners[:, 2].min()), float(corners[:, 2].max())
    tool_z = max(
        floor + config.top_fingertip_floor_clearance_m + finger_drop,
        top + grasp_config.palm_item_clearance_m - palm_rise,
        bottom + FINGER_LENGTH_M / 2 * cos_t,
    )
    over_lip_z = frame.lip_z_Bin + grasp_config.lip_clearance_m + finger_drop
    if abs(closing_Bin[1]) > 0.95:
        # Closing across the width, the open fingers straddle the item on the way in.
        travel_z = max(tool_z, over_lip_z)
    else:
        # The fingertips pass over the item's own top; the reach IK keeps the hand off the shelf.
        travel_z = max(top + config.min_finger_margin_m + finger_drop, over_lip_z)
    lift = max(travel_z - tool_z, frame.lip_z_Bin + grasp_config.lip_clearance_m - bottom, 0.02)
    hand_top = (tool_z + lift + WRIST_TO_TOOL_M * cos_t + FOREARM_RADIUS_M
                + config.ceiling_clearance_m)
    if hand_top > half[2] + 1e-4:
        return None, (
            f"no room above the item: the lifted hand would reach {hand_top - half[2]:.3f} m "
            f"past the bin's ceiling"
        ), 0
    walls = frame.walls_2d(config.wall_clearance_m)
    # The palm and the wrist above the fingers are wider than a pad across the closing axis
    # (the forearm behind the wrist may come in at an angle; the reach IK checks it).
    hand_half_m = max(PALM_SIZE_M[0] / 2, WRIST_RADIUS_M)
    for sign in (1.0, -1.0):
        reach = max_inner_distance_m(center[:2], sign * lean_Bin[:2], closing_Bin[:2], 0.0,
                                     walls)
        if reach + FINGER_PAD_THICKNESS_M < hand_half_m:
            return None, "the hand does not fit between the item's center and a wall", 0
    # The pads' footprint across the closing axis: their width, and (tilted) their length.
    pad_half_extent = FINGER_PAD_WIDTH_M / 2 * cos_t + FINGER_LENGTH_M / 2 * sin_t
    placement = place_fingers(center[:2], closing_Bin[:2], -lean_Bin[:2], pad_half_extent, width,
                              walls, finger_margins(grasp_config, config), _hand_points(tilt_rad),
                              frame.front_trim(config.wall_clearance_m))
    if isinstance(placement, str):
        return None, placement, 0
    opening, shift = placement
    p_grasp = np.array([center[0], center[1], tool_z]) + shift * closing_Bin
    # The open hand's half extents in the opening; the wrist's lean counted on both sides.
    hand_across_m = hand_half_m + WRIST_TO_TOOL_M * sin_t
    hand_half_x, hand_half_y = ((opening + FINGER_PAD_THICKNESS_M) * np.abs(closing_Bin[:2])
                                + hand_across_m * np.abs(lean_Bin[:2]))
    R_WBin = frame.X_WBin.rotation()
    R_WTool = tool_rotation_W(R_WBin @ (-cos_t * _UP - sin_t * lean_Bin), R_WBin @ closing_Bin,
                              R_WBin @ _UP, 0.0)
    R_BinTool = (R_WBin.inverse() @ R_WTool).matrix()
    lift, p_above, entry, blocked, way = clear_way_in(
        obstacles_Bin, p_grasp, lift, lift + half[2] + 1e-4 - hand_top, R_BinTool, opening,
        lambda p: entry_points(frame, p, hand_half_y, hand_half_x, config, pregrasp_standoff_m),
        config.max_blocked_voxels, held_box_Tool(box, frame.X_WBin, p_grasp, R_BinTool),
    )
    if isinstance(entry, str):
        return None, entry, 0
    p_pregrasp, p_entry = entry
    decision = GraspDecision(
        arm="", X_WToolGrasp=RigidTransform(R_WTool, frame.X_WBin @ p_grasp),
        p_WToolAbove=frame.X_WBin @ p_above, p_WToolPregrasp=frame.X_WBin @ p_pregrasp,
        finger_open_m=opening, finger_closed_m=max(0.0, width / 2 - grasp_config.squeeze_m),
        item_width_m=width, item_height_m=top - bottom, lift_m=lift, pitch_rad=0.0,
        tool_above_item_bottom_m=float(tool_z - bottom),
        p_WToolEntry=None if p_entry is None else frame.X_WBin @ p_entry, way_voxels=way,
    )
    return decision, "", blocked


__all__ = ["tilt_direction_Bin", "top_candidate"]
